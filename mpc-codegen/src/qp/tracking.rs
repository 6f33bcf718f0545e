//! MPC for tracking (REFERENCE §6, `constraints.terminal: tracking`): an artificial steady
//! state θ_s among the decision variables (Limon, Alvarado, Alamo & Camacho,
//! Automatica 44, 2008; the output form of Ferramosca et al., 2009).
//!
//! **The steady-state manifold.** Every steady state of the model is
//! `(xs, us) = M θ_s + m_0`, with M an orthonormal basis of the null space of
//! `[A - I, B]` ((n + m) × n_s, n_s = m for a stabilisable pair) and m_0 the
//! minimum-norm solution of `(A - I) xs + B us = -(Bv v + Bd d̂)` (affine in θ's d̂ and
//! v, zero without REFERENCE §5); `ys = C xs + D us + Dv v + Cd d̂`.
//!
//! **The QP.** `z = (u_0, ..., u_{N-1}, θ_s, slacks)`. Every stage's target and the
//! terminal target are `(xs, us)` (now linear in z and affine in θ), and the offset
//! cost `(ys - r(k))' T (ys - r(k))` is added; no back end learns anything new.
//!
//! **The admissible steady states and w_c.** With `w = (θ_s, d̂, v)`, every hard
//! constraint row `a'(x, u, y) <= b` met by the steady state reads `s' w <= b`. The
//! interior point w_c is the steady state whose smallest relative slack
//! `(b - s'w) / (1 + |b|)` over the rows that depend on w is largest (capped at 1),
//! and, among those, the one of least norm (a small QP; so w_c is unique and does not
//! depend on the solver's path). Each row is then contracted about it:
//! `s' w <= b - (1 - λ)(b - s' w_c)`. These contracted rows are rows of the QP
//! ([`super::RowKind::TrackSteady`]): θ_s never leaves the contracted set.
//!
//! **The terminal set.** The maximal admissible set of the extended closed loop
//! `e+ = (A + BK) e`, `w+ = w` under every hard x, u, du (the LQR tail's moves) and y
//! constraint, with w in the contracted set: exactly the construction of REFERENCE §5's
//! moving targets (`qp::invariant`), with the target map `M θ_s + m_0`. Finitely
//! determined thanks to λ < 1; when it is not within the work limits the terminal
//! constraint falls back to `x_N = xs` (the equality form of the same paper).

use nalgebra::{DMatrix, DVector};

use super::invariant::{self, BaseRow, InvariantSet};
use super::lp::{LP_TOL, lp_argmax, qp_ineq};
use super::{ADMISSIBLE_MARGIN, QpError};
use crate::analysis;
use crate::problem::{Problem, Tracking, TrackingTerminal};

/// The terminal constraint a tracking QP uses.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum TrackingForm {
    /// `(x_N - xs, w)` in the invariant set for tracking.
    Invariant,
    /// `x_N = xs`, as `tracking.terminal: equality` asks.
    Equality,
    /// `x_N = xs` because the invariant set is not finitely determined within
    /// [`super::MAX_INVARIANT_INDEX`] steps.
    EqualityFallback,
}

impl TrackingForm {
    /// The name `check` prints.
    pub fn name(&self) -> &'static str {
        match self {
            TrackingForm::Invariant => "invariant",
            TrackingForm::Equality => "equality",
            TrackingForm::EqualityFallback => "equality (fallback)",
        }
    }
}

/// Everything the QP and `check` need of REFERENCE §6.
#[derive(Debug, Clone, PartialEq)]
pub struct TrackingData {
    /// Dimension n_s of θ_s.
    pub ns: usize,
    /// M: orthonormal basis of the null space of `[A - I, B]` ((n + m) × n_s).
    pub basis: DMatrix<f64>,
    /// m_0 as a map of `(d̂, v)`: `(xs, us) = M θ_s + offset (d̂, v)` ((n + m) × (nd + nv)).
    pub offset: DMatrix<f64>,
    /// The interior point w_c = (θ_s, d̂, v) of the admissible steady states.
    pub centre: DVector<f64>,
    /// Its smallest relative slack (capped at 1).
    pub centre_slack: f64,
    /// λ.
    pub contraction: f64,
    /// Offset weight T (p × p).
    pub offset_weight: DMatrix<f64>,
    /// The contracted steady-state rows `s' w <= bt` on w = (θ_s, d̂, v).
    pub steady_rows: Vec<(DVector<f64>, f64)>,
    /// The terminal constraint in use.
    pub form: TrackingForm,
    /// The invariant set for tracking (rows on e = x_N - xs with shifts on xs, us and
    /// the output offset), when `form` is `Invariant`.
    pub set: Option<InvariantSet>,
    /// Per output, the range of ys over the contracted steady states at d̂ = v = 0
    /// (infinite where unbounded).
    pub output_range: Vec<(f64, f64)>,
}

impl TrackingData {
    /// The target maps on w = (θ_s, d̂, v): `xs = mx w`, `us = mu w`, `yo = mo w`
    /// (yo = Cd d̂ + Dv v the output offset).
    pub fn maps(&self, problem: &Problem) -> (DMatrix<f64>, DMatrix<f64>, DMatrix<f64>) {
        w_maps(problem, &self.basis, &self.offset)
    }

    /// The steady state `(xs, us, ys)` of θ_s at d̂ = v = 0.
    pub fn steady_state(
        &self,
        problem: &Problem,
        theta_s: &DVector<f64>,
    ) -> (DVector<f64>, DVector<f64>, DVector<f64>) {
        let (n, m) = (problem.nx(), problem.nu());
        let t = &self.basis * theta_s;
        let xs = t.rows(0, n).into_owned();
        let us = t.rows(n, m).into_owned();
        let ys = &problem.c * &xs + &problem.d * &us;
        (xs, us, ys)
    }
}

/// M and m_0 (see the module documentation); `None` when an SVD fails.
pub fn manifold(problem: &Problem) -> Option<(DMatrix<f64>, DMatrix<f64>)> {
    let (n, m) = (problem.nx(), problem.nu());
    let mut x = DMatrix::zeros(n, n + m);
    x.view_mut((0, 0), (n, n))
        .copy_from(&(&problem.a - DMatrix::identity(n, n)));
    x.view_mut((0, n), (n, m)).copy_from(&problem.b);
    // Range of X' and its orthogonal complement (the null space of X).
    let d = analysis::svd(&x.transpose())?;
    let smax = d.s.iter().fold(0.0f64, |a, v| a.max(*v));
    let thr = analysis::rank_threshold(n + m, n, smax);
    let r = d.s.iter().filter(|&&s| s >= thr && s > 0.0).count();
    let ur = d.u.columns(0, r).into_owned();
    let proj = DMatrix::identity(n + m, n + m) - &ur * ur.transpose();
    let ns = n + m - r;
    let basis = if ns == 0 {
        DMatrix::zeros(n + m, 0)
    } else {
        let pd = analysis::svd(&proj)?;
        let mut b = pd.u.columns(0, ns).into_owned();
        // A sign convention: each column's largest entry is positive.
        for mut col in b.column_iter_mut() {
            let big = col
                .iter()
                .fold(0.0f64, |a, v| if v.abs() > a.abs() { *v } else { a });
            if big < 0.0 {
                col.neg_mut();
            }
        }
        b
    };
    let (nd, nv) = (problem.nd(), problem.nv());
    let mut rhs = DMatrix::zeros(n, nd + nv);
    rhs.view_mut((0, 0), (n, nd)).copy_from(&(-problem.bd()));
    rhs.view_mut((0, nd), (n, nv)).copy_from(&(-problem.bv()));
    let offset = if nd + nv == 0 {
        DMatrix::zeros(n + m, 0)
    } else {
        let tol = (n + m) as f64 * f64::EPSILON;
        analysis::lstsq(&x, &rhs, tol)?
    };
    Some((basis, offset))
}

/// The target maps on w = (θ_s, d̂, v) for the manifold (M, m_0).
fn w_maps(
    problem: &Problem,
    basis: &DMatrix<f64>,
    offset: &DMatrix<f64>,
) -> (DMatrix<f64>, DMatrix<f64>, DMatrix<f64>) {
    let (n, m, p) = (problem.nx(), problem.nu(), problem.ny());
    let (nd, nv) = (problem.nd(), problem.nv());
    let ns = basis.ncols();
    let nw = ns + nd + nv;
    let mut full = DMatrix::zeros(n + m, nw);
    full.view_mut((0, 0), (n + m, ns)).copy_from(basis);
    full.view_mut((0, ns), (n + m, nd + nv)).copy_from(offset);
    let mut mo = DMatrix::zeros(p, nw);
    mo.view_mut((0, ns), (p, nd)).copy_from(&problem.cd());
    mo.view_mut((0, ns + nd), (p, nv)).copy_from(&problem.dv());
    (
        full.rows(0, n).into_owned(),
        full.rows(n, m).into_owned(),
        mo,
    )
}

/// The rows of the admissible steady states that depend on w: `(s_i, b_i)`. A row that
/// does not depend on w reads `0 <= b_i` at every steady state: when it fails (e.g. a
/// velocity bound that excludes 0), no steady state is admissible,
/// [`QpError::InvariantSetNoAdmissibleTarget`].
fn steady_constraints(
    base: &[BaseRow],
    shifts: &[DVector<f64>],
) -> Result<Vec<(DVector<f64>, f64)>, QpError> {
    let mut out: Vec<(DVector<f64>, f64)> = Vec::new();
    for (br, s) in base.iter().zip(shifts.iter()) {
        if s.iter().any(|v| *v != 0.0) {
            let row = (s.clone(), br.b);
            if !out.contains(&row) {
                out.push(row);
            }
        } else if br.b.is_nan() || br.b <= ADMISSIBLE_MARGIN * (1.0 + br.b.abs()) {
            return Err(QpError::InvariantSetNoAdmissibleTarget);
        }
    }
    Ok(out)
}

/// The interior point w_c (see the module documentation) and its smallest relative
/// slack; [`QpError::InvariantSetNoAdmissibleTarget`] when no steady state lies
/// strictly inside the constraints.
fn centre(rows: &[(DVector<f64>, f64)], nw: usize) -> Result<(DVector<f64>, f64), QpError> {
    if rows.is_empty() {
        return Ok((DVector::zeros(nw), 1.0));
    }
    let nb = rows.len();
    let mut a = DMatrix::zeros(nb + 1, nw + 1);
    let mut b = DVector::zeros(nb + 1);
    for (i, (s, bi)) in rows.iter().enumerate() {
        a.view_mut((i, 0), (1, nw)).copy_from(&s.transpose());
        a[(i, nw)] = 1.0 + bi.abs();
        b[i] = *bi;
    }
    a[(nb, nw)] = 1.0;
    b[nb] = 1.0;
    let mut c = DVector::zeros(nw + 1);
    c[nw] = 1.0;
    let (slack, arg) = lp_argmax(&c, &a, &b).map_err(QpError::Lp)?;
    if !slack.is_finite() || slack <= ADMISSIBLE_MARGIN {
        return Err(QpError::InvariantSetNoAdmissibleTarget);
    }
    // Least norm among the points that keep (almost) that slack.
    let t1 = slack * (1.0 - CENTRE_SLACK_GIVE);
    let sa = DMatrix::from_fn(nb, nw, |i, j| rows[i].0[j]);
    let sb = DVector::from_fn(nb, |i, _| rows[i].1 - (1.0 + rows[i].1.abs()) * t1);
    let wc = match least_norm(&sa, &sb) {
        Some(w) => w,
        None => arg.rows(0, nw).into_owned(),
    };
    Ok((wc, slack))
}

/// The share of the largest smallest-slack the least-norm centre may give up, so that
/// its QP has an interior.
const CENTRE_SLACK_GIVE: f64 = 1e-6;

/// `argmin ½‖w‖² s.t. A w <= b`; `None` unless solved.
fn least_norm(a: &DMatrix<f64>, b: &DVector<f64>) -> Option<DVector<f64>> {
    let nw = a.ncols();
    let p = DMatrix::identity(nw, nw);
    qp_ineq(Some(&p), &DVector::zeros(nw), a, b, LP_TOL).ok()
}

/// The admissible steady states only: M, m_0, the constraint rows on w and w_c. Used
/// by the front end to reject a model without any steady state strictly inside the
/// constraints (the error is [`QpError::InvariantSetNoAdmissibleTarget`]).
pub fn admissible_centre(problem: &Problem) -> Result<(DVector<f64>, f64), QpError> {
    let (basis, offset) = manifold(problem).ok_or_else(|| QpError::Lp("SVD failed".into()))?;
    let maps = w_maps(problem, &basis, &offset);
    let base = invariant::base_rows(problem);
    let shifts = invariant::target_shifts(&base, &maps);
    centre(&steady_constraints(&base, &shifts)?, maps.0.ncols())
}

/// The whole REFERENCE §6 construction for a problem whose terminal is `tracking`.
pub fn tracking_data(problem: &Problem, cfg: &Tracking) -> Result<TrackingData, QpError> {
    let (basis, offset) = manifold(problem).ok_or_else(|| QpError::Lp("SVD failed".into()))?;
    let ns = basis.ncols();
    let maps = w_maps(problem, &basis, &offset);
    let nw = maps.0.ncols();
    let base = invariant::base_rows(problem);
    let shifts = invariant::target_shifts(&base, &maps);
    let cons = steady_constraints(&base, &shifts)?;
    let (wc, centre_slack) = centre(&cons, nw)?;
    let lambda = cfg.contraction;
    let steady_rows: Vec<(DVector<f64>, f64)> = cons
        .iter()
        .map(|(s, b)| (s.clone(), b - (1.0 - lambda) * (b - s.dot(&wc))))
        .collect();
    let (form, set) = match cfg.terminal {
        TrackingTerminal::Equality => (TrackingForm::Equality, None),
        TrackingTerminal::Invariant if base.is_empty() => (
            TrackingForm::Invariant,
            Some(InvariantSet {
                rows: DMatrix::zeros(0, problem.nx()),
                rhs: DVector::zeros(0),
                shift_x: DMatrix::zeros(0, problem.nx()),
                shift_u: DMatrix::zeros(0, problem.nu()),
                shift_o: DMatrix::zeros(0, problem.ny()),
                index: 0,
                origin: Vec::new(),
                base_rows: 0,
                candidates: 0,
                extended: true,
            }),
        ),
        TrackingTerminal::Invariant => {
            match invariant::extended_set_with(problem, &base, &shifts, &wc, lambda) {
                Ok(set) => (TrackingForm::Invariant, Some(set)),
                Err(QpError::InvariantSetNotFinite { .. }) => {
                    (TrackingForm::EqualityFallback, None)
                }
                Err(e) => return Err(e),
            }
        }
    };
    let output_range = output_range(problem, &maps, &steady_rows, ns);
    Ok(TrackingData {
        ns,
        basis,
        offset,
        centre: wc,
        centre_slack,
        contraction: lambda,
        offset_weight: cfg.offset_weight.clone(),
        steady_rows,
        form,
        set,
        output_range,
    })
}

/// Per output, min and max of ys over the contracted steady states at d̂ = v = 0.
fn output_range(
    problem: &Problem,
    maps: &(DMatrix<f64>, DMatrix<f64>, DMatrix<f64>),
    steady_rows: &[(DVector<f64>, f64)],
    ns: usize,
) -> Vec<(f64, f64)> {
    let p = problem.ny();
    let my = (&problem.c * &maps.0 + &problem.d * &maps.1)
        .columns(0, ns)
        .into_owned();
    let nr = steady_rows.len();
    let a = DMatrix::from_fn(nr, ns, |i, j| steady_rows[i].0[j]);
    let b = DVector::from_fn(nr, |i, _| steady_rows[i].1);
    (0..p)
        .map(|i| {
            let c = my.row(i).transpose();
            if c.iter().all(|v| *v == 0.0) {
                return (0.0, 0.0);
            }
            let hi = lp_argmax(&c, &a, &b).map_or(f64::INFINITY, |(v, _)| v);
            let lo = lp_argmax(&(-&c), &a, &b).map_or(f64::NEG_INFINITY, |(v, _)| -v);
            (lo, hi)
        })
        .collect()
}

/// The steady state the closed loop settles on for a constant r at d̂ = v = 0: the
/// θ_s that minimises `(ys - r)' T (ys - r)` over the contracted rows (with a tiny
/// ‖θ_s‖² tie-break). For tests and `check`; `None` unless solved.
pub fn optimal_steady_state(
    problem: &Problem,
    data: &TrackingData,
    r: &DVector<f64>,
) -> Option<DVector<f64>> {
    let ns = data.ns;
    let maps = data.maps(problem);
    let my = (&problem.c * &maps.0 + &problem.d * &maps.1)
        .columns(0, ns)
        .into_owned();
    let t = &data.offset_weight;
    let h = my.transpose() * t * &my * 2.0 + DMatrix::identity(ns, ns) * 1e-12;
    let h = (&h + h.transpose()) * 0.5;
    let q = -(my.transpose() * t * r) * 2.0;
    let nr = data.steady_rows.len();
    let a = DMatrix::from_fn(nr, ns, |i, j| data.steady_rows[i].0[j]);
    let b: Vec<f64> = data.steady_rows.iter().map(|(_, b)| *b).collect();
    qp_ineq(Some(&h), &q, &a, &DVector::from_vec(b), 1e-12).ok()
}

/// The tracking targets as maps of (z, θ): `xs = lx z + mx θ`, `us = lu z + mu θ`,
/// `ys = ly z + my θ` (z's θ_s block sits after the m N inputs), and the output offset
/// `oy θ = Cd d̂ + Dv v`.
pub(super) struct TrackSel {
    pub lx: DMatrix<f64>,
    pub lu: DMatrix<f64>,
    pub ly: DMatrix<f64>,
    pub mx: DMatrix<f64>,
    pub mu: DMatrix<f64>,
    pub my: DMatrix<f64>,
    pub oy: DMatrix<f64>,
    /// Where z's θ_s block starts (m N).
    pub nu: usize,
}

impl TrackSel {
    pub(super) fn new(problem: &Problem, data: &TrackingData, nu: usize, ntheta: usize) -> Self {
        let (n, m, p) = (problem.nx(), problem.nu(), problem.ny());
        let (nd, nv) = (problem.nd(), problem.nv());
        let ns = data.ns;
        let nuc = nu + ns;
        let mut lx = DMatrix::zeros(n, nuc);
        lx.view_mut((0, nu), (n, ns))
            .copy_from(&data.basis.rows(0, n));
        let mut lu = DMatrix::zeros(m, nuc);
        lu.view_mut((0, nu), (m, ns))
            .copy_from(&data.basis.rows(n, m));
        let mut mx = DMatrix::zeros(n, ntheta);
        mx.view_mut((0, n), (n, nd + nv))
            .copy_from(&data.offset.rows(0, n));
        let mut mu = DMatrix::zeros(m, ntheta);
        mu.view_mut((0, n), (m, nd + nv))
            .copy_from(&data.offset.rows(n, m));
        let mut oy = DMatrix::zeros(p, ntheta);
        oy.view_mut((0, n), (p, nd)).copy_from(&problem.cd());
        oy.view_mut((0, n + nd), (p, nv)).copy_from(&problem.dv());
        let ly = &problem.c * &lx + &problem.d * &lu;
        let my = &problem.c * &mx + &problem.d * &mu + &oy;
        TrackSel {
            lx,
            lu,
            ly,
            mx,
            mu,
            my,
            oy,
            nu,
        }
    }
}

/// Appends `ns` zero columns (θ_s) to every z map of the prediction.
pub(super) fn pad_prediction(pred: &mut super::prestab::Prediction, ns: usize) {
    let pad = |m: &DMatrix<f64>| {
        let mut out = DMatrix::zeros(m.nrows(), m.ncols() + ns);
        out.view_mut((0, 0), m.shape()).copy_from(m);
        out
    };
    for g in pred.gx.iter_mut() {
        *g = pad(g);
    }
    for s in pred.su.iter_mut() {
        *s = pad(s);
    }
}

/// The equality block of the terminal constraint, when it is one.
pub(super) type EqBlock = (
    DMatrix<f64>,
    DVector<f64>,
    DMatrix<f64>,
    Vec<super::RowKind>,
);

/// The terminal rows of REFERENCE §6: the set (or `x_N = xs`, returned as the equality
/// block), the hand-over move of the LQR tail against the du bounds, and the
/// contracted steady-state rows. `gx_n`, `px_n`: x_N's maps; `su_l`, `pu_l`: u_{N-1}'s.
#[allow(clippy::too_many_arguments)]
pub(super) fn push_terminal(
    rows: &mut Vec<super::RowBuild>,
    problem: &Problem,
    data: &TrackingData,
    t: &TrackSel,
    gx_n: &DMatrix<f64>,
    px_n: &DMatrix<f64>,
    su_l: &DMatrix<f64>,
    pu_l: &DMatrix<f64>,
) -> Option<EqBlock> {
    use super::RowKind;
    let n = problem.nx();
    let el = gx_n - &t.lx;
    let em = px_n - &t.mx;
    let mut eq = None;
    match (&data.set, data.form) {
        (Some(set), TrackingForm::Invariant) => {
            let l = &set.rows * &el + &set.shift_x * &t.lx + &set.shift_u * &t.lu;
            let mm = &set.rows * &em
                + &set.shift_x * &t.mx
                + &set.shift_u * &t.mu
                + &set.shift_o * &t.oy;
            super::push_upper(rows, &l, &mm, &set.rhs, None, |i| RowKind::TermInv { i });
        }
        _ => {
            eq = Some((
                el.clone(),
                DVector::zeros(n),
                -em.clone(),
                (0..n).map(|i| RowKind::TermEq { i }).collect(),
            ));
        }
    }
    if let Some(db) = &problem.constraints.du {
        let k = &problem.k_lqr;
        let l = &t.lu + k * &el - su_l;
        let mm = &t.mu + k * &em - pu_l;
        super::push_bounds(
            rows,
            &l,
            &mm,
            db,
            None,
            |i| RowKind::TermDuMin { i },
            |i| RowKind::TermDuMax { i },
        );
    }
    let (nd, nv) = (problem.nd(), problem.nv());
    let (nuc, ntheta) = (t.lx.ncols(), t.mx.ncols());
    for (i, (s, bt)) in data.steady_rows.iter().enumerate() {
        let mut l = DMatrix::zeros(1, nuc);
        l.view_mut((0, t.nu), (1, data.ns))
            .copy_from(&s.rows(0, data.ns).transpose());
        let mut mm = DMatrix::zeros(1, ntheta);
        mm.view_mut((0, n), (1, nd + nv))
            .copy_from(&s.rows(data.ns, nd + nv).transpose());
        super::push_upper(rows, &l, &mm, &DVector::from_element(1, *bt), None, |_| {
            RowKind::TrackSteady { i }
        });
    }
    eq
}

#[cfg(test)]
mod tests {
    use super::super::testutil::*;
    use super::super::{RowKind, build};
    use super::*;
    use crate::problem::Terminal;

    fn tracking_problem(rng: &mut Rng, seed: usize) -> Problem {
        let (n, m, p) = (2 + seed % 2, 1 + seed % 2, 1 + (seed / 2) % 2);
        let mut pb = random_problem(rng, n, m, p, 3 + seed % 3, true, false, false);
        pb.constraints.u = Some(bounds(&vec![-2.0; m], &vec![2.0; m]));
        pb.constraints.x = Some(bounds(&vec![-4.0; n], &vec![4.0; n]));
        pb.constraints.y = Some(bounds(&vec![-3.0; p], &vec![3.0; p]));
        pb.constraints.du = Some(bounds(&vec![-1.5; m], &vec![1.5; m]));
        let mut cfg = Tracking::defaults(p);
        cfg.offset_weight = DMatrix::identity(p, p) * (1.0 + seed as f64);
        pb.constraints.terminal = Terminal::Tracking(cfg);
        pb
    }

    /// M spans the steady states and is orthonormal; m_0 solves the offset equation.
    #[test]
    fn manifold_is_the_steady_state_null_space() {
        let mut rng = Rng::new(61);
        for seed in 0..8 {
            let mut pb = tracking_problem(&mut rng, seed);
            add_disturbances(&mut pb, &mut rng, 1, 1 + seed % 2);
            let (n, m) = (pb.nx(), pb.nu());
            let (basis, offset) = manifold(&pb).expect("manifold");
            assert_eq!(basis.ncols(), m, "stabilisable: n_s = m");
            let mut x = DMatrix::zeros(n, n + m);
            x.view_mut((0, 0), (n, n))
                .copy_from(&(&pb.a - DMatrix::identity(n, n)));
            x.view_mut((0, n), (n, m)).copy_from(&pb.b);
            assert!((&x * &basis).amax() <= 1e-12);
            assert!((basis.transpose() * &basis - DMatrix::identity(m, m)).amax() <= 1e-12);
            let mut bdv = DMatrix::zeros(n, pb.nd() + pb.nv());
            bdv.view_mut((0, 0), (n, pb.nd())).copy_from(&pb.bd());
            bdv.view_mut((0, pb.nd()), (n, pb.nv())).copy_from(&pb.bv());
            assert!((&x * &offset + &bdv).amax() <= 1e-12);
            // Minimum norm: orthogonal to the null space.
            assert!((basis.transpose() * &offset).amax() <= 1e-12);
        }
    }

    /// The condensed tracking objective is the stage-by-stage cost with the artificial
    /// steady state as every target plus the offset cost, also with REFERENCE §5's d̂ and v
    /// and soft output bounds; the contracted rows read `s' w - bt`.
    #[test]
    fn objective_is_the_tracking_cost() {
        let mut rng = Rng::new(62);
        for seed in 0..8 {
            let mut pb = tracking_problem(&mut rng, seed);
            if seed % 2 == 1 {
                add_disturbances(&mut pb, &mut rng, 1, 1);
                pb.constraints.soft.y = Some(1e3);
            }
            let qp = build(&pb).expect("build");
            let data = qp.tracking.clone().expect("tracking data");
            let (n, m, p) = (pb.nx(), pb.nu(), pb.ny());
            let (nd, nv, big_n) = (pb.nd(), pb.nv(), pb.horizon);
            assert_eq!(qp.nz, m * big_n + data.ns + qp.nslack);
            assert!(qp.h.clone().cholesky().is_some());
            for _ in 0..5 {
                let theta = rng.vector(qp.ntheta, 1.5);
                let mut z = rng.vector(qp.nz, 1.5);
                for s in 0..qp.nslack {
                    z[qp.nz - 1 - s] = 0.0;
                }
                let ts = z.rows(m * big_n, data.ns).into_owned();
                let dv = theta.rows(n, nd + nv).into_owned();
                let st = &data.basis * &ts + &data.offset * &dv;
                let (xs, us) = (st.rows(0, n).into_owned(), st.rows(n, m).into_owned());
                let d = theta.rows(n, nd).into_owned();
                let v = theta.rows(n + nd, nv).into_owned();
                let yo = pb.cd() * &d + pb.dv() * &v;
                let ys = &pb.c * &xs + &pb.d * &us + &yo;
                let r0 = theta.rows(n + nd + nv + m, p).into_owned();
                let mut x = theta.rows(0, n).into_owned();
                let mut ul = theta.rows(n + nd + nv, m).into_owned();
                let mut cost = (&ys - &r0).dot(&(&data.offset_weight * (&ys - &r0)));
                for j in 0..big_n {
                    let u = z.rows(j * m, m).into_owned();
                    let (ex, eu, du) = (&x - &xs, &u - &us, &u - &ul);
                    cost +=
                        ex.dot(&(&pb.q * &ex)) + eu.dot(&(&pb.r * &eu)) + du.dot(&(&pb.s * &du));
                    x = &pb.a * &x + &pb.b * &u + pb.bd() * &d + pb.bv() * &v;
                    ul = u;
                }
                cost += (&x - &xs).dot(&(&pb.p * (&x - &xs)));
                let cond = qp.objective(&z, &theta);
                assert!(
                    (cost - cond).abs() <= 1e-9 * (1.0 + cost.abs()),
                    "seed {seed}: {cost} vs {cond}"
                );
                let gz = &qp.g * &z - qp.rhs(&theta);
                let mut w = DVector::zeros(data.ns + nd + nv);
                w.rows_mut(0, data.ns).copy_from(&ts);
                w.rows_mut(data.ns, nd + nv).copy_from(&dv);
                for (r, kind) in qp.rows.iter().enumerate() {
                    if let RowKind::TrackSteady { i } = kind {
                        let (s, bt) = &data.steady_rows[*i];
                        assert!((gz[r] - (s.dot(&w) - bt)).abs() <= 1e-9);
                    }
                }
            }
        }
    }

    /// For held θ_s in the contracted set, every sampled e in the slice of the tracking
    /// set is admissible (u, x, y of xs + e under the LQR law) and A_K e stays inside.
    #[test]
    fn tracking_set_is_invariant_for_every_admissible_steady_state() {
        let mut rng = Rng::new(63);
        let mut pb = double_integrator(5);
        pb.constraints.u = Some(bounds(&[-1.0], &[1.0]));
        pb.constraints.x = Some(bounds(&[-5.0, -2.0], &[5.0, 2.0]));
        pb.constraints.y = Some(bounds(&[-3.0], &[4.0]));
        pb.constraints.terminal = Terminal::Tracking(Tracking::defaults(1));
        let cfg = Tracking::defaults(1);
        let data = tracking_data(&pb, &cfg).expect("data");
        assert_eq!(data.form, TrackingForm::Invariant);
        let set = data.set.clone().expect("set");
        let (mx, mu, mo) = data.maps(&pb);
        let ak = &pb.a + &pb.b * &pb.k_lqr;
        let (mut tested, mut inside) = (0, 0);
        for _ in 0..300 {
            let w = rng.vector(data.ns, 4.0);
            if data.steady_rows.iter().any(|(s, bt)| s.dot(&w) > *bt) {
                continue;
            }
            tested += 1;
            let (xs, us, yo) = (&mx * &w, &mu * &w, &mo * &w);
            let rhs = &set.rhs - &set.shift_x * &xs - &set.shift_u * &us - &set.shift_o * &yo;
            for _ in 0..30 {
                let e = rng.vector(2, 2.0);
                if (&set.rows * &e - &rhs).max() > 0.0 {
                    continue;
                }
                inside += 1;
                let x = &xs + &e;
                let u = &us + &pb.k_lqr * &e;
                assert!(u[0].abs() <= 1.0 + 1e-9, "u {u}");
                assert!(x[0].abs() <= 5.0 + 1e-9 && x[1].abs() <= 2.0 + 1e-9);
                let y = x[0];
                assert!((-3.0 - 1e-9..=4.0 + 1e-9).contains(&y));
                assert!(
                    (&set.rows * (&ak * &e) - &rhs).max() <= 1e-8,
                    "not invariant"
                );
            }
        }
        assert!(
            tested > 20 && inside > 100,
            "{tested} steady states, {inside} points"
        );
        // The contracted output range about the centre.
        let (lo, hi) = data.output_range[0];
        let yc = (&pb.c * (&mx * &data.centre))[0];
        assert!((hi - (4.0 - 0.01 * (4.0 - yc))).abs() <= 1e-7, "{hi}");
        assert!((lo - (-3.0 + 0.01 * (3.0 + yc))).abs() <= 1e-7, "{lo}");
    }
}
