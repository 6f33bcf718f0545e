//! A dense primal-dual interior-point method for the generator's offline problems
//! (the redundancy and centring LPs of the terminal sets, the steady-state QPs of
//! tracking, `check`'s elastic LP, the certifier's Chebyshev fallback):
//!
//! ```text
//! min ½ x'Px + q'x   s.t.   A x <= b,   E x = d
//! ```
//!
//! These are small and dense (tens to a few hundred variables, up to a few thousand
//! rows), solved once per build, so a dense method is enough and keeps a sparse conic
//! solver (Clarabel, with its proc-macro dependencies) out of everything `mpc!` and
//! build scripts compile. Clarabel stays the independent solver of the reference engine
//! (`engine::reference`, feature `reference`), and the tests compare this method to it.
//!
//! The method is Mehrotra's predictor-corrector on the slack form `A x + s = b`,
//! `s, z >= 0`, from CVXOPT's starting point, with the rows of A and E scaled to unit
//! ∞-norm. Each Newton step solves the normal equations `(P + A'DA) dx + E'dy = r`
//! (D = Z/S) by Cholesky, with a tiny diagonal regularisation (the residuals are always
//! computed without it, so it only changes the path, never the accuracy of the answer).
//! Anything but a converged answer — infeasible, unbounded (the iterates diverge),
//! stalled or out of iterations — is an error, so callers take their conservative branch.

use nalgebra::{DMatrix, DVector};

/// The answer: the minimiser, the multipliers of `A x <= b` (`z >= 0`) and of `E x = d`
/// (`y`), with `P x + q + A'z + E'y = 0`.
#[derive(Clone, Debug)]
pub(crate) struct IpSolution {
    pub x: DVector<f64>,
    pub z: DVector<f64>,
    pub y: DVector<f64>,
    /// Newton iterations taken.
    #[cfg_attr(not(test), allow(dead_code))]
    pub iterations: usize,
}

/// Iterates larger than this (relative to the data) are taken as divergence: the
/// problem is infeasible (the multipliers grow) or unbounded (x grows).
const DIVERGENCE: f64 = 1e13;

/// The share of the distance to the boundary a step may go.
const STEP_SHARE: f64 = 0.99;

/// The normal equations' diagonal regularisation, relative to their largest diagonal
/// entry (about 100 ε: enough to factor a singular `A'DA`, which LPs whose A has fewer
/// independent rows than columns on the active face produce, and far below the
/// tolerances, since residuals are computed without it).
const REG: f64 = 1e-14;

/// Solves `min ½ x'Px + q'x s.t. A x <= b, E x = d` (P symmetric positive semidefinite,
/// `None` for an LP) to primal and dual feasibility `tol` (relative to the data's size)
/// and a duality gap of `tol · max(1, |objective|)`, in at most `max_iter` iterations.
/// Rows with `b = +∞` are dropped; a NaN anywhere is an error.
#[allow(clippy::too_many_arguments)]
pub(crate) fn solve(
    p: Option<&DMatrix<f64>>,
    q: &DVector<f64>,
    a: &DMatrix<f64>,
    b: &DVector<f64>,
    e: &DMatrix<f64>,
    d: &DVector<f64>,
    tol: f64,
    max_iter: usize,
) -> Result<IpSolution, String> {
    let n = q.len();
    if a.ncols() != n || e.ncols() != n || a.nrows() != b.len() || e.nrows() != d.len() {
        return Err("dimension mismatch".into());
    }
    if let Some(p) = p
        && p.shape() != (n, n)
    {
        return Err("dimension mismatch".into());
    }
    let finite = |m: &DMatrix<f64>| m.iter().all(|v| v.is_finite());
    if !finite(a)
        || !finite(e)
        || p.is_some_and(|p| !finite(p))
        || q.iter().any(|v| !v.is_finite())
        || d.iter().any(|v| !v.is_finite())
        || b.iter().any(|v| v.is_nan() || *v == f64::NEG_INFINITY)
    {
        return Err("non-finite data".into());
    }
    // Rows kept: finite rhs and a non-zero row (a zero row holds iff b >= 0).
    let mut rows = Vec::new();
    let mut row_scale = Vec::new();
    for i in 0..a.nrows() {
        if b[i] == f64::INFINITY {
            continue;
        }
        let s = a.row(i).amax();
        if s == 0.0 {
            if b[i] < -tol * (1.0 + b[i].abs()) {
                return Err("infeasible (a zero row with a negative bound)".into());
            }
            continue;
        }
        rows.push(i);
        row_scale.push(s);
    }
    let mut eq_rows = Vec::new();
    let mut eq_scale = Vec::new();
    for i in 0..e.nrows() {
        let s = e.row(i).amax();
        if s == 0.0 {
            if d[i].abs() > tol * (1.0 + d[i].abs()) {
                return Err("infeasible (a zero equality row with a non-zero rhs)".into());
            }
            continue;
        }
        eq_rows.push(i);
        eq_scale.push(s);
    }
    let m = rows.len();
    let me = eq_rows.len();
    let asc = DMatrix::from_fn(m, n, |i, j| a[(rows[i], j)] / row_scale[i]);
    let bsc = DVector::from_fn(m, |i, _| b[rows[i]] / row_scale[i]);
    let esc = DMatrix::from_fn(me, n, |i, j| e[(eq_rows[i], j)] / eq_scale[i]);
    let dsc = DVector::from_fn(me, |i, _| d[eq_rows[i]] / eq_scale[i]);
    let pz = DMatrix::zeros(n, n);
    let pm = p.unwrap_or(&pz);
    let sol = solve_scaled(pm, q, &asc, &bsc, &esc, &dsc, tol, max_iter)?;
    // Back to the caller's rows.
    let mut z = DVector::zeros(a.nrows());
    for (k, &i) in rows.iter().enumerate() {
        z[i] = sol.z[k] / row_scale[k];
    }
    let mut y = DVector::zeros(e.nrows());
    for (k, &i) in eq_rows.iter().enumerate() {
        y[i] = sol.y[k] / eq_scale[k];
    }
    Ok(IpSolution {
        x: sol.x,
        z,
        y,
        iterations: sol.iterations,
    })
}

/// The factored normal equations of one iteration.
struct Normal {
    /// `P + A'DA` without the regularisation (for the refinement).
    full: DMatrix<f64>,
    /// Cholesky factor of `P + A'DA + δI`.
    m: nalgebra::Cholesky<f64, nalgebra::Dyn>,
    /// `M⁻¹ E'` and the Cholesky factor of `E M⁻¹ E' + δI` (None without equalities).
    eq: Option<(DMatrix<f64>, nalgebra::Cholesky<f64, nalgebra::Dyn>)>,
}

/// Cholesky of `m + δI`, δ from `REG · base` up by factors of 100 until it factors
/// (None past `1e-6` times m's largest diagonal entry: near the optimum `A'DA` spans
/// many orders of magnitude and its rounding error grows with its largest entries).
fn chol_reg(m: &DMatrix<f64>, base: f64) -> Option<nalgebra::Cholesky<f64, nalgebra::Dyn>> {
    // Non-finite data (e.g. A'DA overflowing as slacks reach zero) never factors: without
    // this guard an infinite cap would let δ grow for ever.
    if !base.is_finite() || m.iter().any(|v| !v.is_finite()) {
        return None;
    }
    let cap = 1e-6 * m.diagonal().amax().max(base);
    let mut reg = REG * base;
    loop {
        let mut mm = m.clone();
        for j in 0..m.nrows() {
            mm[(j, j)] += reg;
        }
        if let Some(c) = mm.cholesky() {
            return Some(c);
        }
        reg *= 100.0;
        // False when `cap` is NaN, so non-finite data stops here too.
        let within_cap = reg <= cap;
        if !within_cap || !reg.is_finite() {
            return None;
        }
    }
}

/// `base`: the size of `P + A'A` (A's rows have unit ∞-norm), the scale of the
/// regularisation, fixed over the iterations (not the growing `A'DA`).
fn factor(
    p: &DMatrix<f64>,
    a: &DMatrix<f64>,
    e: &DMatrix<f64>,
    dw: &DVector<f64>,
    base: f64,
) -> Option<Normal> {
    // A'DA as (√D A)'(√D A).
    let mut sa = a.clone();
    for (i, w) in dw.iter().enumerate() {
        sa.row_mut(i).scale_mut(w.sqrt());
    }
    let full = p + sa.tr_mul(&sa);
    let chol = chol_reg(&full, base)?;
    let eq = if e.nrows() > 0 {
        let mie = chol.solve(&e.transpose());
        let s = e * &mie;
        let s = (&s + s.transpose()) * 0.5;
        let sc = (0..s.nrows())
            .map(|j| s[(j, j)].abs())
            .fold(0.0f64, f64::max);
        Some((mie, chol_reg(&s, sc.max(f64::MIN_POSITIVE))?))
    } else {
        None
    };
    Some(Normal { full, m: chol, eq })
}

/// Solves `[M E'; E 0] (dx, dy) = (r1, r2)` with the regularised factors, then refines
/// twice against the unregularised M.
fn block_solve(
    nm: &Normal,
    e: &DMatrix<f64>,
    r1: &DVector<f64>,
    r2: &DVector<f64>,
) -> (DVector<f64>, DVector<f64>) {
    let once = |r1: &DVector<f64>, r2: &DVector<f64>| {
        let mr1 = nm.m.solve(r1);
        match &nm.eq {
            Some((mie, c)) => {
                let dy = c.solve(&(e * &mr1 - r2));
                (mr1 - mie * &dy, dy)
            }
            None => (mr1, DVector::zeros(0)),
        }
    };
    let (mut dx, mut dy) = once(r1, r2);
    for _ in 0..2 {
        let res1 = r1 - &nm.full * &dx - e.tr_mul(&dy);
        let res2 = r2 - e * &dx;
        let (cx, cy) = once(&res1, &res2);
        dx += cx;
        dy += cy;
    }
    (dx, dy)
}

/// The Newton direction for residuals (rd, rp, re) and complementarity target rc:
/// `P dx + A'dz + E'dy = -rd`, `A dx + ds = -rp`, `E dx = -re`, `Z ds + S dz = -rc`.
#[allow(clippy::too_many_arguments)]
fn direction(
    nm: &Normal,
    a: &DMatrix<f64>,
    e: &DMatrix<f64>,
    s: &DVector<f64>,
    z: &DVector<f64>,
    rd: &DVector<f64>,
    rp: &DVector<f64>,
    re: &DVector<f64>,
    rc: &DVector<f64>,
) -> (DVector<f64>, DVector<f64>, DVector<f64>, DVector<f64>) {
    // dz = S⁻¹(Z rp - rc) + D A dx.
    let t = DVector::from_fn(s.len(), |i, _| (z[i] * rp[i] - rc[i]) / s[i]);
    let r1 = -rd - a.tr_mul(&t);
    let (dx, dy) = block_solve(nm, e, &r1, &(-re));
    let adx = a * &dx;
    let ds = -rp - &adx;
    let dz = DVector::from_fn(s.len(), |i, _| t[i] + z[i] / s[i] * adx[i]);
    (dx, ds, dz, dy)
}

/// The largest step in (0, 1] keeping `v + α dv >= 0`.
fn max_step(v: &DVector<f64>, dv: &DVector<f64>) -> f64 {
    v.iter()
        .zip(dv.iter())
        .filter(|(_, d)| **d < 0.0)
        .map(|(x, d)| -x / d)
        .fold(1.0, f64::min)
}

#[allow(clippy::too_many_arguments)]
fn solve_scaled(
    p: &DMatrix<f64>,
    q: &DVector<f64>,
    a: &DMatrix<f64>,
    b: &DVector<f64>,
    e: &DMatrix<f64>,
    d: &DVector<f64>,
    tol: f64,
    max_iter: usize,
) -> Result<IpSolution, String> {
    let m = a.nrows();
    let me = e.nrows();
    let amax = |v: &DVector<f64>| v.amax();
    let (bn, qn, dn) = (amax(b), amax(q), amax(d));
    // CVXOPT's start: the solution of the KKT system with D = I, shifted inside.
    let base = 1.0 + (p + a.tr_mul(a)).diagonal().amax();
    let ones = DVector::from_element(m, 1.0);
    let nm = factor(p, a, e, &ones, base).ok_or("the starting system is singular")?;
    let (x0, _, _, y0) = direction(&nm, a, e, &ones, &ones, q, &(-b), &(-d), &DVector::zeros(m));
    let mut x = x0;
    let mut y = y0;
    // With D = I: s = b - A x and z = A x - b.
    let mut s = b - a * &x;
    let mut z = -&s;
    let shift = |v: &mut DVector<f64>| {
        let lo = v.iter().copied().fold(f64::INFINITY, f64::min);
        if m > 0 && lo <= 0.0 {
            v.add_scalar_mut(1.0 - lo);
        }
        // Not too close to the boundary either.
        v.iter_mut().for_each(|x| *x = x.max(1e-8));
    };
    shift(&mut s);
    shift(&mut z);
    let mut stalled = 0;
    for it in 0..=max_iter {
        let px = p * &x;
        let rd = &px + q + a.tr_mul(&z) + e.tr_mul(&y);
        let rp = a * &x + &s - b;
        let re = e * &x - d;
        let gap = s.dot(&z);
        let pobj = 0.5 * x.dot(&px) + q.dot(&x);
        let scale_x = 1.0 + amax(&x);
        let scale_z = 1.0 + amax(&z).max(if me > 0 { amax(&y) } else { 0.0 });
        let prim_ok = amax(&rp) <= tol * (1.0 + bn) && (me == 0 || amax(&re) <= tol * (1.0 + dn));
        let dual_ok = amax(&rd) <= tol * (1.0 + qn);
        let gap_ok = gap <= tol * pobj.abs().max(1.0);
        if prim_ok && dual_ok && gap_ok {
            return Ok(IpSolution {
                x,
                z,
                y,
                iterations: it,
            });
        }
        if it == max_iter {
            break;
        }
        if scale_x > DIVERGENCE * (1.0 + bn + dn) || scale_z > DIVERGENCE * (1.0 + qn) {
            return Err("diverged: the problem is infeasible or unbounded".into());
        }
        let mu = if m > 0 { gap / m as f64 } else { 0.0 };
        let dw = DVector::from_fn(m, |i, _| z[i] / s[i]);
        let nm = factor(p, a, e, &dw, base).ok_or("singular normal equations")?;
        // Predictor.
        let rc = s.component_mul(&z);
        let (_, dsa, dza, _) = direction(&nm, a, e, &s, &z, &rd, &rp, &re, &rc);
        let alpha_a = max_step(&s, &dsa).min(max_step(&z, &dza));
        let sigma = if m > 0 {
            let mu_a = (&s + &dsa * alpha_a).dot(&(&z + &dza * alpha_a)) / m as f64;
            (mu_a / mu).clamp(0.0, 1.0).powi(3)
        } else {
            0.0
        };
        // Corrector.
        let rc = DVector::from_fn(m, |i, _| s[i] * z[i] + dsa[i] * dza[i] - sigma * mu);
        let (dx, ds, dz, dy) = direction(&nm, a, e, &s, &z, &rd, &rp, &re, &rc);
        let alpha = (STEP_SHARE * max_step(&s, &ds).min(max_step(&z, &dz))).min(1.0);
        if alpha < 1e-12 {
            stalled += 1;
            if stalled > 3 {
                return Err("stalled".into());
            }
        }
        x += &dx * alpha;
        s += &ds * alpha;
        z += &dz * alpha;
        y += &dy * alpha;
        // Keep strictly inside.
        s.iter_mut().for_each(|v| *v = v.max(f64::MIN_POSITIVE));
        z.iter_mut().for_each(|v| *v = v.max(f64::MIN_POSITIVE));
    }
    Err(format!("not converged in {max_iter} iterations"))
}

#[cfg(test)]
mod tests {
    use super::*;

    fn no_eq(n: usize) -> (DMatrix<f64>, DVector<f64>) {
        (DMatrix::zeros(0, n), DVector::zeros(0))
    }

    #[test]
    fn box_lp() {
        // max x + y in the unit box: (1, 1).
        let a = DMatrix::from_row_slice(4, 2, &[1., 0., -1., 0., 0., 1., 0., -1.]);
        let b = DVector::from_vec(vec![1., 1., 1., 1.]);
        let q = DVector::from_vec(vec![-1., -1.]);
        let (e, d) = no_eq(2);
        let s = solve(None, &q, &a, &b, &e, &d, 1e-10, 100).unwrap();
        assert!((s.x[0] - 1.0).abs() < 1e-9 && (s.x[1] - 1.0).abs() < 1e-9);
        assert!((s.z[0] - 1.0).abs() < 1e-9 && s.z[1].abs() < 1e-9);
    }

    #[test]
    fn infeasible_and_unbounded_are_errors() {
        let a = DMatrix::from_row_slice(2, 1, &[1., -1.]);
        let (e, d) = no_eq(1);
        let q = DVector::from_vec(vec![1.]);
        // x <= -1 and x >= 1.
        let b = DVector::from_vec(vec![-1., -1.]);
        assert!(solve(None, &q, &a, &b, &e, &d, 1e-10, 200).is_err());
        // min -x s.t. x >= 0 only.
        let a1 = DMatrix::from_row_slice(1, 1, &[-1.]);
        let b1 = DVector::from_vec(vec![0.]);
        let q1 = DVector::from_vec(vec![-1.]);
        assert!(solve(None, &q1, &a1, &b1, &e, &d, 1e-10, 200).is_err());
    }

    #[test]
    fn equality_qp() {
        // min ½‖x‖² s.t. x0 + x1 = 2, x1 <= 0.5: (1.5, 0.5).
        let p = DMatrix::identity(2, 2);
        let q = DVector::zeros(2);
        let a = DMatrix::from_row_slice(1, 2, &[0., 1.]);
        let b = DVector::from_vec(vec![0.5]);
        let e = DMatrix::from_row_slice(1, 2, &[1., 1.]);
        let d = DVector::from_vec(vec![2.]);
        let s = solve(Some(&p), &q, &a, &b, &e, &d, 1e-10, 100).unwrap();
        assert!(
            (s.x[0] - 1.5).abs() < 1e-9 && (s.x[1] - 0.5).abs() < 1e-9,
            "{}",
            s.x
        );
    }

    /// Overflowing or NaN normal equations are refused, not retried for ever (the
    /// differential test's random terminal sets hung here before the guard).
    #[test]
    fn non_finite_normal_equations_are_refused() {
        for bad in [f64::INFINITY, f64::NAN] {
            let mut m = DMatrix::<f64>::identity(3, 3);
            m[(1, 1)] = bad;
            assert!(super::chol_reg(&m, 1.0).is_none());
        }
        let m = DMatrix::<f64>::identity(3, 3);
        assert!(super::chol_reg(&m, f64::INFINITY).is_none());
        assert!(super::chol_reg(&m, 1.0).is_some());
    }
}
