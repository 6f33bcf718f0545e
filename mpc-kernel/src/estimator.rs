// The state estimator of an mpc-gen controller with `estimator:` in its spec: the
// steady-state Kalman filter, in filter form, of the model augmented with the
// disturbance states, z = [x; d] (n + nd values):
//
//   z⁻(0) = [x0; 0]                                  (set by the controller's init)
//   z⁻(k) = [A z_x + Bd z_d + B u(k-1) + Bv v(k-1); z_d]   for k >= 1, z = z(k-1)
//   z(k)  = z⁻(k) + L (y(k) - [C, Cd] z⁻(k) - Dv v(k))
//
// u(k-1) is the input the controller applied (its own u(k-1)), v(k-1) the measured
// disturbance of the last step. The disturbance block of the augmented A is the
// identity, so only its top n rows [A, Bd] are stored and multiplied: the update is
// one pass over [A, Bd] (with B, Bv) and one over L (with [C, Cd], Dv).
//
// Like the QP routine, this file is written once and used twice (compiled into the
// generator, emitted verbatim into every Rust controller with an estimator) and
// translated line by line to C (`templates/estimator.c.in`) with the same operation
// order: every sum starts at 0 and adds its terms in index order. It is
// self-contained: no `use`, no std, no allocation, no `unsafe`, no indexing that can
// panic, no float function beyond `+ - * /` and `is_finite`. The includer defines
// `type Real`.

/// Position of n in [`EstData::edims`].
pub const EDIM_N: usize = 0;
/// Position of nd (disturbance states) in [`EstData::edims`].
pub const EDIM_ND: usize = 1;
/// Position of nv (measured disturbances) in [`EstData::edims`].
pub const EDIM_NV: usize = 2;
/// Position of m (inputs) in [`EstData::edims`].
pub const EDIM_M: usize = 3;
/// Position of p (measured outputs) in [`EstData::edims`].
pub const EDIM_P: usize = 4;
/// Length of [`EstData::edims`].
pub const EDIMS_LEN: usize = 5;

/// The baked filter (all row-major).
pub struct EstData<'a> {
    /// [n, nd, nv, m, p].
    pub edims: &'a [usize],
    /// [A, Bd]: n × (n + nd).
    pub est_a: &'a [Real],
    /// B: n × m.
    pub est_b: &'a [Real],
    /// Bv: n × nv.
    pub est_bv: &'a [Real],
    /// [C, Cd]: p × (n + nd).
    pub est_c: &'a [Real],
    /// Dv: p × nv.
    pub est_dv: &'a [Real],
    /// L: (n + nd) × p.
    pub est_l: &'a [Real],
    /// [estimator.x0; 0]: n + nd.
    pub est_z0: &'a [Real],
}

/// The filter's state.
pub struct EstWork<'a> {
    /// z(k) after a step, [x0; 0] before the first (n + nd).
    pub zhat: &'a mut [Real],
    /// z⁻ and the update being formed (n + nd).
    pub zpred: &'a mut [Real],
    /// The innovation y - [C, Cd] z⁻ - Dv v (p).
    pub innov: &'a mut [Real],
    /// v of the last step (nv).
    pub v_last: &'a mut [Real],
    /// `started[0]` is 1 once a step has been taken (then z⁻ is predicted from zhat).
    pub started: &'a mut [usize],
}

#[inline(always)]
fn e_at(a: &[Real], i: usize) -> Real {
    match a.get(i) {
        Some(v) => *v,
        None => 0.0,
    }
}

#[inline(always)]
fn e_put(a: &mut [Real], i: usize, v: Real) {
    if let Some(o) = a.get_mut(i) {
        *o = v;
    }
}

fn e_finite(a: &[Real]) -> bool {
    a.iter().all(|v| v.is_finite())
}

/// The sizes (n, nd, nv, m, p) of `edims` when every length is what they say.
#[inline(always)]
fn est_dims(
    data: &EstData,
    work: &EstWork,
    y: &[Real],
    u_prev: &[Real],
    v: &[Real],
) -> Option<(usize, usize, usize, usize, usize)> {
    if data.edims.len() != EDIMS_LEN {
        return None;
    }
    let n = e_dim(data, EDIM_N);
    let nd = e_dim(data, EDIM_ND);
    let nv = e_dim(data, EDIM_NV);
    let m = e_dim(data, EDIM_M);
    let p = e_dim(data, EDIM_P);
    let na = n + nd;
    let ok = data.est_a.len() == n * na
        && data.est_b.len() == n * m
        && data.est_bv.len() == n * nv
        && data.est_c.len() == p * na
        && data.est_dv.len() == p * nv
        && data.est_l.len() == na * p
        && data.est_z0.len() == na
        && work.zhat.len() == na
        && work.zpred.len() == na
        && work.innov.len() == p
        && work.v_last.len() == nv
        && !work.started.is_empty()
        && y.len() == p
        && u_prev.len() == m
        && v.len() == nv;
    if ok { Some((n, nd, nv, m, p)) } else { None }
}

#[inline(always)]
fn e_dim(data: &EstData, i: usize) -> usize {
    match data.edims.get(i) {
        Some(v) => *v,
        None => 0,
    }
}

/// Sets the filter to its start: zhat = [x0; 0], v_last = 0, not started.
pub fn est_init(data: &EstData, work: &mut EstWork) {
    for (o, s) in work.zhat.iter_mut().zip(data.est_z0.iter()) {
        *o = *s;
    }
    for o in work.v_last.iter_mut() {
        *o = 0.0;
    }
    for o in work.started.iter_mut() {
        *o = 0;
    }
}

/// One filter step for the measurement `y` (p), the controller's u(k-1) (m) and the
/// measured disturbance v(k) (nv). Returns true when zhat now holds z(k). A length
/// that does not fit, a non-finite y, u(k-1) or v, or an update that is not finite
/// leaves the filter exactly as it was and returns false.
///
/// Always inlined: in a generated controller the sizes and lengths are those of its
/// `static` tables, so the compiler folds every length check and bound away and
/// unrolls the tiny loops (measured: 900 instructions per update on `servo_load`
/// called, 60 inlined; the in-process engines pay nothing for it).
#[inline(always)]
pub fn est_update(
    data: &EstData,
    work: &mut EstWork,
    y: &[Real],
    u_prev: &[Real],
    v: &[Real],
) -> bool {
    let (n, nd, nv, m, p) = match est_dims(data, work, y, u_prev, v) {
        Some(d) => d,
        None => return false,
    };
    if !e_finite(y) || !e_finite(u_prev) || !e_finite(v) {
        return false;
    }
    let na = n + nd;
    let started = match work.started.first() {
        Some(s) => *s != 0,
        None => false,
    };
    // The prediction z⁻.
    for i in 0..na {
        let mut s: Real = 0.0;
        if started && i < n {
            for j in 0..na {
                s += e_at(data.est_a, i * na + j) * e_at(work.zhat, j);
            }
            for j in 0..m {
                s += e_at(data.est_b, i * m + j) * e_at(u_prev, j);
            }
            for j in 0..nv {
                s += e_at(data.est_bv, i * nv + j) * e_at(work.v_last, j);
            }
        } else {
            s = e_at(work.zhat, i);
        }
        e_put(work.zpred, i, s);
    }
    // The innovation y - [C, Cd] z⁻ - Dv v.
    for i in 0..p {
        let mut s: Real = 0.0;
        for j in 0..na {
            s += e_at(data.est_c, i * na + j) * e_at(work.zpred, j);
        }
        for j in 0..nv {
            s += e_at(data.est_dv, i * nv + j) * e_at(v, j);
        }
        e_put(work.innov, i, e_at(y, i) - s);
    }
    // The update z⁻ + L innov, kept only when finite.
    for i in 0..na {
        let mut s: Real = 0.0;
        for j in 0..p {
            s += e_at(data.est_l, i * p + j) * e_at(work.innov, j);
        }
        let zi = e_at(work.zpred, i) + s;
        e_put(work.zpred, i, zi);
    }
    if !e_finite(work.zpred) {
        return false;
    }
    for (o, s) in work.zhat.iter_mut().zip(work.zpred.iter()) {
        *o = *s;
    }
    for (o, s) in work.v_last.iter_mut().zip(v.iter()) {
        *o = *s;
    }
    for o in work.started.iter_mut() {
        *o = 1;
    }
    true
}

/// The state part of the QP parameter, [zhat; v] (n + nd + nv values), into `out`.
#[inline(always)]
pub fn est_state_part(work: &EstWork, v: &[Real], out: &mut [Real]) {
    let na = work.zhat.len();
    for (i, o) in out.iter_mut().enumerate() {
        *o = if i < na {
            e_at(work.zhat, i)
        } else {
            e_at(v, i - na)
        };
    }
}
