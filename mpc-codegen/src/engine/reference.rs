//! The reference engine: each step's QP solved by Clarabel, then polished.
//!
//! 1. θ is checked (length nθ, every entry finite).
//! 2. A QP without any row is solved directly, `z = -H^{-1}(f0 + Fθ)` by Cholesky
//!    (status 0, 0 iterations).
//! 3. Otherwise Clarabel solves `min ½z'Hz + q'z, [G_eq; G] z + s = [b_eq; b]`,
//!    `s ∈ {0}^neq × R+^nc`, at the tolerances [`TOL_GAP_ABS`], [`TOL_GAP_REL`],
//!    [`TOL_FEAS`], [`TOL_KTRATIO`] with equilibration on.
//! 4. **Polish.** The active set is guessed from Clarabel's point (row i active when
//!    its multiplier exceeds its slack), and the equality-constrained QP of those rows
//!    (plus the equality rows) is solved exactly by the orthogonal method (Cholesky of
//!    H, QR of the whitened rows; `equality_qp`). The polished point is accepted only when it is primal feasible
//!    (every row within [`POLISH_FEAS_TOL`]·(1 + |rhs|)) and its inequality multipliers
//!    are non-negative (down to -[`POLISH_DUAL_TOL`]·(1 + max|λ|)); otherwise the guess
//!    is corrected (negative-multiplier rows dropped, violated rows added) up to
//!    [`POLISH_ROUNDS`] times. An accepted polish satisfies the KKT conditions to
//!    rounding error, so it *is* the optimum (the QP is strictly convex): the status is
//!    then 0 even when Clarabel itself stopped short. If no polish is accepted,
//!    Clarabel's point is kept with its own status.
//!
//! The applied input is always finite and inside the input bounds: the first move is
//! clipped to `[u_min, u_max] ∩ [u(k-1) + du_min, u(k-1) + du_max]` (to the u bounds
//! alone if that intersection is empty). On an error (status < 0) the engine applies
//! the **previous input u(k-1) clipped to the u bounds** (non-finite entries replaced
//! by 0 first); that input also satisfies the du bounds whenever u(k-1) was inside
//! the u bounds, since its move is then zero.

use clarabel::algebra::CscMatrix;
use clarabel::solver::{
    DefaultSettingsBuilder, DefaultSolver, IPSolver, NonnegativeConeT, SolverStatus,
    SupportedConeT, ZeroConeT,
};
use nalgebra::{Cholesky, DMatrix, DVector, Dyn};

use super::frontend::Frontend;
use super::status;
use crate::problem::Problem;
use crate::qp::lp::dense_to_csc;
use crate::qp::{self, ParametricQp, QpError};
use crate::sim::StepEngine;

/// Clarabel's absolute duality-gap tolerance (`tol_gap_abs`). 1e-12, not 1e-10: where
/// the polish fails (a near-degenerate active set), Clarabel's own point is the answer,
/// and on a flat objective a 1e-10 gap left input errors of ~2e-6 (quadcopter example,
/// random states); 1e-12 brings them to ~3e-8, still reachable in Clarabel's iterations.
pub const TOL_GAP_ABS: f64 = 1e-12;
/// Clarabel's relative duality-gap tolerance (`tol_gap_rel`); see [`TOL_GAP_ABS`].
pub const TOL_GAP_REL: f64 = 1e-12;
/// Clarabel's feasibility tolerance (`tol_feas`).
pub const TOL_FEAS: f64 = 1e-10;
/// Clarabel's κ/τ ratio tolerance (`tol_ktratio`).
pub const TOL_KTRATIO: f64 = 1e-8;
/// Clarabel's iteration cap (`max_iter`).
pub const MAX_ITER: u32 = 500;
/// Relative primal feasibility tolerance of an accepted polish.
pub const POLISH_FEAS_TOL: f64 = 1e-9;
/// Relative dual (multiplier sign) tolerance of an accepted polish.
pub const POLISH_DUAL_TOL: f64 = 1e-9;
/// Number of active-set corrections the polish may try.
pub const POLISH_ROUNDS: usize = 200;
/// A row whose component orthogonal to the rows already kept (in the H⁻¹ metric) is
/// below this fraction of its length counts as linearly dependent on them: 1e-9 sits
/// far above the ~1e-15 rounding of the Gram-Schmidt step and far below the angle of
/// any two genuinely different constraints of a sane problem.
pub const POLISH_DEPENDENT_TOL: f64 = 1e-9;
/// A row whose slack at Clarabel's point is below this (relative to 1 + |rhs|) is
/// tight, for the polish's second guess of the active set: Clarabel stops at gap and
/// feasibility 1e-10, so active rows have slacks far below 1e-7 and inactive ones of a
/// well-posed problem far above it.
pub const POLISH_TIGHT_TOL: f64 = 1e-7;

/// The answer of one step.
#[derive(Debug, Clone, PartialEq)]
pub struct Solution {
    /// The input to apply (first move, m), finite and inside the input bounds.
    pub u: DVector<f64>,
    /// The full decision vector (nz); zeros on error.
    pub z: DVector<f64>,
    /// Multipliers of the inequality rows (nc); zeros on error.
    pub lambda: DVector<f64>,
    /// Multipliers of the equality rows (neq); zeros on error.
    pub lambda_eq: DVector<f64>,
    /// 0 solved, > 0 usable but not optimal, < 0 error (see [`status`]).
    pub status: i32,
    /// Interior-point iterations (0 for the direct unconstrained solve).
    pub iterations: u32,
    /// Human-readable solver outcome, e.g. `Solved (polished)`.
    pub solver_status: String,
    /// True when the returned z is the exact KKT polish.
    pub polished: bool,
}

/// Clarabel-based reference engine over one [`ParametricQp`].
pub struct ReferenceEngine {
    qp: ParametricQp,
    /// The measurement side (REFERENCE §5): the filter and v, or x passed through.
    frontend: Frontend,
    chol: Cholesky<f64, Dyn>,
    p_csc: CscMatrix<f64>,
    a_csc: CscMatrix<f64>,
    cones: Vec<SupportedConeT<f64>>,
}

impl std::fmt::Debug for ReferenceEngine {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("ReferenceEngine")
            .field("qp", &self.qp)
            .finish_non_exhaustive()
    }
}

impl ReferenceEngine {
    /// An engine for the given QP (fails only if H is not positive definite). Its
    /// `step` takes the whole state part of θ (x, and with REFERENCE §5 d̂ and v).
    pub fn new(qp: ParametricQp) -> Result<Self, QpError> {
        let chol =
            qp.h.clone()
                .cholesky()
                .ok_or(QpError::HessianNotPositiveDefinite)?;
        let p_csc = dense_to_csc(&qp.h, true);
        let mut a = DMatrix::zeros(qp.n_eq() + qp.n_ineq(), qp.nz);
        if qp.n_eq() > 0 {
            a.view_mut((0, 0), (qp.n_eq(), qp.nz)).copy_from(&qp.g_eq);
        }
        if qp.n_ineq() > 0 {
            a.view_mut((qp.n_eq(), 0), (qp.n_ineq(), qp.nz))
                .copy_from(&qp.g);
        }
        let a_csc = dense_to_csc(&a, false);
        let mut cones = Vec::new();
        if qp.n_eq() > 0 {
            cones.push(ZeroConeT(qp.n_eq()));
        }
        if qp.n_ineq() > 0 {
            cones.push(NonnegativeConeT(qp.n_ineq()));
        }
        // θ-level: `step`'s x is the whole state part of θ (see `controller`).
        let frontend = Frontend::passthrough(0);
        Ok(ReferenceEngine {
            qp,
            frontend,
            chol,
            p_csc,
            a_csc,
            cones,
        })
    }

    /// Builds the QP of the problem and an engine for it.
    /// The engine is a controller of `problem` (see [`ReferenceEngine::controller`]).
    pub fn from_problem(problem: &Problem) -> Result<Self, QpError> {
        Self::controller(qp::build(problem)?, problem)
    }

    /// An engine for the QP `qp` of `problem` that is a whole controller, as the
    /// generated code is: `step` takes what the generated step takes — x(k), or with an
    /// estimator (REFERENCE §5) y(k), for which it runs the controller's Kalman filter (the
    /// generated controllers' own routine, in f64) — and `set_measured` gives v(k).
    /// [`ReferenceEngine::new`] is the bare QP solver, whose `step` takes the whole
    /// state part (x, d̂, v) of θ.
    pub fn controller(qp: ParametricQp, problem: &Problem) -> Result<Self, QpError> {
        let mut engine = Self::new(qp)?;
        let filter =
            crate::bake::bake_filter(problem).map_err(|e| QpError::Estimator(e.to_string()))?;
        engine.frontend = Frontend::new(filter.as_ref(), problem.nv());
        Ok(engine)
    }

    /// The QP this engine solves.
    pub fn qp(&self) -> &ParametricQp {
        &self.qp
    }

    /// Solves the QP at θ (see the module documentation). Never panics.
    pub fn solve(&mut self, theta: &DVector<f64>) -> Solution {
        let qp = &self.qp;
        if theta.len() != qp.ntheta {
            return self.failure(theta, status::BAD_DIMENSION, "theta has the wrong length");
        }
        if theta.iter().any(|v| !v.is_finite()) {
            return self.failure(theta, status::NON_FINITE, "theta is not finite");
        }
        let q = qp.linear_term(theta);
        let b = qp.rhs(theta);
        let beq = qp.rhs_eq(theta);
        if qp.is_unconstrained() {
            let z = -self.chol.solve(&q);
            return self.finish(
                theta,
                z,
                DVector::zeros(0),
                DVector::zeros(0),
                status::SOLVED,
                0,
                "unconstrained (Cholesky)".into(),
                false,
            );
        }

        let neq = qp.n_eq();
        let nc = qp.n_ineq();
        let bvec: Vec<f64> = beq.iter().chain(b.iter()).copied().collect();
        let qvec: Vec<f64> = q.iter().copied().collect();
        let settings = match DefaultSettingsBuilder::default()
            .verbose(false)
            .equilibrate_enable(true)
            .tol_gap_abs(TOL_GAP_ABS)
            .tol_gap_rel(TOL_GAP_REL)
            .tol_feas(TOL_FEAS)
            .tol_ktratio(TOL_KTRATIO)
            .max_iter(MAX_ITER)
            .build()
        {
            Ok(s) => s,
            Err(e) => return self.failure(theta, status::SOLVER_ERROR, &e.to_string()),
        };
        let mut solver = match DefaultSolver::new(
            &self.p_csc,
            &qvec,
            &self.a_csc,
            &bvec,
            &self.cones,
            settings,
        ) {
            Ok(s) => s,
            Err(e) => return self.failure(theta, status::SOLVER_ERROR, &e.to_string()),
        };
        solver.solve();
        let sol = &solver.solution;
        let iterations = sol.iterations;
        let cl_status = sol.status;
        let (code, usable) = match cl_status {
            SolverStatus::Solved => (status::SOLVED, true),
            SolverStatus::AlmostSolved => (status::ALMOST_SOLVED, true),
            SolverStatus::MaxIterations | SolverStatus::MaxTime => (status::MAX_ITERATIONS, true),
            SolverStatus::PrimalInfeasible | SolverStatus::AlmostPrimalInfeasible => {
                let mut f = self.failure(theta, status::INFEASIBLE, &format!("{cl_status:?}"));
                f.iterations = iterations;
                return f;
            }
            _ => (status::SOLVER_ERROR, false),
        };
        let finite = sol
            .x
            .iter()
            .chain(sol.z.iter())
            .chain(sol.s.iter())
            .all(|v| v.is_finite());
        if !finite || sol.x.len() != qp.nz || sol.z.len() != neq + nc || sol.s.len() != neq + nc {
            let mut f = self.failure(theta, status::SOLVER_ERROR, &format!("{cl_status:?}"));
            f.iterations = iterations;
            return f;
        }
        let z_cl = DVector::from_column_slice(&sol.x);
        let lam_eq_cl = DVector::from_column_slice(&sol.z[..neq]);
        let lam_cl = DVector::from_column_slice(&sol.z[neq..]);
        let active: Vec<bool> = (0..nc).map(|i| sol.z[neq + i] > sol.s[neq + i]).collect();
        // Second guess when the first fails (a near-degenerate point where multipliers
        // and slacks are both tiny): every row that is tight at Clarabel's point.
        let tight: Vec<bool> = (0..nc)
            .map(|i| sol.s[neq + i] <= POLISH_TIGHT_TOL * (1.0 + b[i].abs()))
            .collect();
        let polished = self
            .polish(&q, &b, &beq, active)
            .or_else(|| self.polish(&q, &b, &beq, tight));
        if let Some((z, lam, lam_eq)) = polished {
            return self.finish(
                theta,
                z,
                lam,
                lam_eq,
                status::SOLVED,
                iterations,
                format!("{cl_status:?} (polished)"),
                true,
            );
        }
        if !usable {
            let mut f = self.failure(theta, code, &format!("{cl_status:?}"));
            f.iterations = iterations;
            return f;
        }
        self.finish(
            theta,
            z_cl,
            lam_cl,
            lam_eq_cl,
            code,
            iterations,
            format!("{cl_status:?}"),
            false,
        )
    }

    /// Exact KKT solve on a guessed active set; `None` unless verified optimal.
    fn polish(
        &self,
        q: &DVector<f64>,
        b: &DVector<f64>,
        beq: &DVector<f64>,
        mut active: Vec<bool>,
    ) -> Option<(DVector<f64>, DVector<f64>, DVector<f64>)> {
        let qp = &self.qp;
        let neq = qp.n_eq();
        let nc = qp.n_ineq();
        let hinv_q = self.chol.solve(q);
        for _ in 0..POLISH_ROUNDS {
            // Keep only active rows that are linearly independent of the equality rows
            // and of the rows kept before them (in the H⁻¹ metric): a degenerate active
            // set (more active rows than the solution needs, e.g. a bound reached by
            // several stages at once) makes the KKT matrix singular otherwise. Dropped
            // rows stay satisfied with equality by the others; their multiplier is 0.
            let act = self.independent_rows(&active);
            let k = neq + act.len();
            if k > qp.nz {
                return None;
            }
            let mut a = DMatrix::zeros(k, qp.nz);
            let mut rhs = DVector::zeros(k);
            for i in 0..neq {
                a.row_mut(i).copy_from(&qp.g_eq.row(i));
                rhs[i] = beq[i];
            }
            for (r, &i) in act.iter().enumerate() {
                a.row_mut(neq + r).copy_from(&qp.g.row(i));
                rhs[neq + r] = b[i];
            }
            let (z, nu) = if k == 0 {
                (-&hinv_q, DVector::zeros(0))
            } else {
                self.equality_qp(q, &a, &rhs)?
            };
            if z.iter().chain(nu.iter()).any(|v| !v.is_finite()) {
                return None;
            }
            // Equality residual of the rows we imposed.
            let res = &a * &z - &rhs;
            if res
                .iter()
                .zip(rhs.iter())
                .any(|(r, h)| r.abs() > POLISH_FEAS_TOL * (1.0 + h.abs()))
            {
                return None;
            }
            let viol = &qp.g * &z - b;
            let numax = nu.iter().fold(0.0f64, |acc, v| acc.max(v.abs()));
            // One change per round (dropping every negative row and adding every violated
            // one at once cycles on near-degenerate points): first the most negative
            // multiplier leaves, else the most violated row enters.
            let mut changed = false;
            let mut new_active = active.clone();
            let worst_neg = act
                .iter()
                .enumerate()
                .filter(|(r, _)| nu[neq + r] < -POLISH_DUAL_TOL * (1.0 + numax))
                .min_by(|a, b| nu[neq + a.0].total_cmp(&nu[neq + b.0]));
            if let Some((_, &i)) = worst_neg {
                new_active[i] = false;
                changed = true;
            } else {
                let worst_viol = (0..nc)
                    .filter(|&i| !active[i] && viol[i] > POLISH_FEAS_TOL * (1.0 + b[i].abs()))
                    .max_by(|&a, &c| {
                        (viol[a] / (1.0 + b[a].abs())).total_cmp(&(viol[c] / (1.0 + b[c].abs())))
                    });
                if let Some(i) = worst_viol {
                    new_active[i] = true;
                    changed = true;
                }
            }
            if !changed {
                let mut lam = DVector::zeros(nc);
                for (r, &i) in act.iter().enumerate() {
                    lam[i] = nu[neq + r].max(0.0);
                }
                let lam_eq = nu.rows(0, neq).into_owned();
                return Some((z, lam, lam_eq));
            }
            active = new_active;
        }
        None
    }

    /// The solution of `min ½z'Hz + q'z s.t. A z = rhs` and its multipliers ν
    /// (`Hz + q + Aᵀν = 0`), by the orthogonal (null-space) method: with H = LLᵀ,
    /// y = Lᵀz, c = L⁻¹q and W = A L⁻ᵀ = Rᵀ Qᵀ (QR of Wᵀ), the problem is
    /// `min ½‖y + c‖² s.t. W y = rhs`, so `y = -c + Q R⁻ᵀ (rhs + W c)` and
    /// `ν = -R⁻¹ R⁻ᵀ (rhs + W c)`. Its error grows like ε·cond(W); the Schur complement
    /// A H⁻¹ Aᵀ used before squared that, and on nearly dependent terminal equalities
    /// (cond(W) ~ 1e6) it was off by 1e-6 where this is exact to 1e-11 (checked against
    /// a 50-digit solution of the same KKT system).
    fn equality_qp(
        &self,
        q: &DVector<f64>,
        a: &DMatrix<f64>,
        rhs: &DVector<f64>,
    ) -> Option<(DVector<f64>, DVector<f64>)> {
        let l = self.chol.l();
        let c = l.solve_lower_triangular(q)?;
        // Wᵀ = L⁻¹ Aᵀ.
        let wt = l.solve_lower_triangular(&a.transpose())?;
        let qr = wt.clone().qr();
        let (qm, r) = (qr.q(), qr.r());
        let t = rhs + wt.transpose() * &c;
        let w = r.transpose().solve_lower_triangular(&t)?;
        let y = &qm * &w - &c;
        let nu = -r.solve_upper_triangular(&w)?;
        let z = l.transpose().solve_upper_triangular(&y)?;
        Some((z, nu))
    }

    /// The active inequality rows (in index order) that are linearly independent of
    /// the equality rows and of the rows kept before them, in the H⁻¹ metric.
    fn independent_rows(&self, active: &[bool]) -> Vec<usize> {
        let qp = &self.qp;
        let neq = qp.n_eq();
        // Rows in the metric of H⁻¹: w_i = L⁻¹ g_i, so that w_i'w_j = g_i' H⁻¹ g_j.
        let l = self.chol.l();
        let whiten = |row: DVector<f64>| l.solve_lower_triangular(&row).unwrap_or(row);
        let mut basis: Vec<DVector<f64>> = Vec::new();
        let push = |w: DVector<f64>, basis: &mut Vec<DVector<f64>>| -> bool {
            let norm0 = w.norm();
            if norm0 == 0.0 {
                return false;
            }
            let mut r = w;
            // Twice-iterated Gram-Schmidt for stability.
            for _ in 0..2 {
                for q in basis.iter() {
                    let c = q.dot(&r);
                    r -= q * c;
                }
            }
            let norm = r.norm();
            if norm <= POLISH_DEPENDENT_TOL * norm0 {
                return false;
            }
            basis.push(r / norm);
            true
        };
        for i in 0..neq {
            let _ = push(whiten(qp.g_eq.row(i).transpose()), &mut basis);
        }
        let mut out = Vec::new();
        for (i, &a) in active.iter().enumerate() {
            if a && push(whiten(qp.g.row(i).transpose()), &mut basis) {
                out.push(i);
            }
        }
        out
    }

    /// u(k-1) from θ where available, with non-finite entries replaced by 0.
    fn u_prev_of(&self, theta: &DVector<f64>) -> DVector<f64> {
        let (n, m) = (self.qp.n_state(), self.qp.m);
        DVector::from_fn(m, |i, _| {
            let v = if theta.len() >= n + m {
                theta[n + i]
            } else {
                0.0
            };
            if v.is_finite() { v } else { 0.0 }
        })
    }

    /// u(k-1) clipped to the u bounds.
    fn fallback_input(&self, theta: &DVector<f64>) -> DVector<f64> {
        let up = self.u_prev_of(theta);
        DVector::from_fn(self.qp.m, |i, _| {
            clamp(up[i], self.qp.u_min[i], self.qp.u_max[i])
        })
    }

    fn failure(&self, theta: &DVector<f64>, code: i32, what: &str) -> Solution {
        Solution {
            u: self.fallback_input(theta),
            z: DVector::zeros(self.qp.nz),
            lambda: DVector::zeros(self.qp.n_ineq()),
            lambda_eq: DVector::zeros(self.qp.n_eq()),
            status: code,
            iterations: 0,
            solver_status: what.to_string(),
            polished: false,
        }
    }

    #[allow(clippy::too_many_arguments)]
    fn finish(
        &self,
        theta: &DVector<f64>,
        z: DVector<f64>,
        lambda: DVector<f64>,
        lambda_eq: DVector<f64>,
        code: i32,
        iterations: u32,
        what: String,
        polished: bool,
    ) -> Solution {
        let qp = &self.qp;
        let m = qp.m;
        if z.len() < m || z.rows(0, m).iter().any(|v| !v.is_finite()) {
            let mut f = self.failure(theta, status::SOLVER_ERROR, "non-finite solution");
            f.iterations = iterations;
            return f;
        }
        let up = self.u_prev_of(theta);
        let u = DVector::from_fn(m, |i, _| {
            let lo = qp.u_min[i].max(up[i] + qp.du_min[i]);
            let hi = qp.u_max[i].min(up[i] + qp.du_max[i]);
            if lo <= hi {
                clamp(z[i], lo, hi)
            } else {
                clamp(z[i], qp.u_min[i], qp.u_max[i])
            }
        });
        Solution {
            u,
            z,
            lambda,
            lambda_eq,
            status: code,
            iterations,
            solver_status: what,
            polished,
        }
    }
}

/// `v` clipped to `[lo, hi]` without panicking (lo > hi gives lo).
fn clamp(v: f64, lo: f64, hi: f64) -> f64 {
    v.min(hi).max(lo)
}

impl StepEngine for ReferenceEngine {
    fn step(
        &mut self,
        x: &DVector<f64>,
        u_prev: &DVector<f64>,
        window: &DVector<f64>,
    ) -> (DVector<f64>, i32, u32) {
        let meas: Vec<f64> = x.iter().copied().collect();
        let up: Vec<f64> = u_prev.iter().copied().collect();
        let state = DVector::from_vec(self.frontend.state_part(&meas, &up));
        let theta = self.qp.theta(&state, u_prev, window);
        let s = self.solve(&theta);
        (s.u, s.status, s.iterations)
    }

    fn set_measured(&mut self, v: &DVector<f64>) {
        let v: Vec<f64> = v.iter().copied().collect();
        self.frontend.set_measured(&v);
    }

    fn estimate(&self) -> Option<DVector<f64>> {
        self.frontend.estimate().map(DVector::from_vec)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::problem::{Polyhedron, Terminal};
    use crate::qp::testutil::*;
    use crate::sim::simulate;

    /// Independent backward Riccati recursion: the first-stage gain K_0 (u = K_0 x).
    fn finite_horizon_gain(pb: &Problem) -> DMatrix<f64> {
        let mut p = pb.p.clone();
        let mut k = DMatrix::zeros(pb.nu(), pb.nx());
        for _ in 0..pb.horizon {
            k = lqr_gain(&pb.a, &pb.b, &pb.r, &p);
            let next = &pb.q + pb.a.transpose() * &p * (&pb.a + &pb.b * &k);
            p = (&next + next.transpose()) * 0.5;
        }
        k
    }

    fn theta_for(pb: &Problem, x: &DVector<f64>, u_prev: &DVector<f64>, k: u64) -> DVector<f64> {
        let qp = qp::build(pb).expect("build");
        qp.theta(x, u_prev, &pb.reference_window(k))
    }

    #[test]
    fn unconstrained_matches_riccati_gain() {
        let mut rng = Rng::new(5);
        let mut cases = vec![double_integrator(8)];
        for i in 0..4 {
            cases.push(random_problem(
                &mut rng,
                1 + i % 3,
                1 + i % 2,
                1,
                2 + i,
                false,
                false,
                true,
            ));
        }
        for mut pb in cases {
            // An explicit terminal weight makes the recursion non-stationary.
            pb.p = DMatrix::identity(pb.nx(), pb.nx()) * 3.0;
            pb.p_is_dare = false;
            let kn = finite_horizon_gain(&pb);
            let mut eng = ReferenceEngine::from_problem(&pb).expect("engine");
            let (gain, offset) = eng.qp().unconstrained_gain().expect("gain");
            let n = pb.nx();
            assert!((gain.columns(0, n) - &kn).abs().max() <= 1e-9);
            assert!(offset.abs().max() == 0.0);
            for _ in 0..5 {
                let x = rng.vector(n, 3.0);
                let theta = eng
                    .qp()
                    .theta(&x, &DVector::zeros(pb.nu()), &pb.reference_window(0));
                let sol = eng.solve(&theta);
                assert_eq!(sol.status, 0);
                assert_eq!(sol.iterations, 0);
                let expect = &kn * &x;
                assert!(
                    (&sol.u - expect).abs().max() <= 1e-9,
                    "{} vs {}",
                    sol.u,
                    &kn * &x
                );
            }
        }
    }

    #[test]
    fn unconstrained_gain_matches_engine_with_s_and_reference() {
        let mut rng = Rng::new(9);
        for i in 0..4 {
            let pb = random_problem(&mut rng, 2, 1 + i % 2, 1 + i % 2, 3, true, true, i % 2 == 0);
            let mut eng = ReferenceEngine::from_problem(&pb).expect("engine");
            let (gain, offset) = eng.qp().unconstrained_gain().expect("gain");
            let theta = rng.vector(eng.qp().ntheta, 2.0);
            let sol = eng.solve(&theta);
            let expect = &gain * &theta + offset;
            assert!((&sol.u - expect).abs().max() <= 1e-9);
        }
    }

    fn constrained_di(horizon: usize) -> Problem {
        let mut pb = double_integrator(horizon);
        pb.constraints.u = Some(bounds(&[-1.0], &[1.0]));
        pb.constraints.du = Some(bounds(&[-0.6], &[0.6]));
        pb.constraints.x = Some(bounds(&[-8.0, -2.0], &[8.0, 2.0]));
        pb.constraints.y = Some(bounds(&[-7.5], &[7.5]));
        pb
    }

    #[test]
    fn closed_loop_respects_hard_constraints() {
        let mut pb = constrained_di(10);
        pb.constraints.x_poly = Some(Polyhedron {
            p: DMatrix::from_row_slice(1, 2, &[1.0, 1.0]),
            q: DVector::from_element(1, 7.0),
        });
        pb.simulation.x0 = DVector::from_column_slice(&[-7.0, 1.5]);
        let qp = qp::build(&pb).expect("build");
        let mut eng = ReferenceEngine::new(qp.clone()).expect("engine");
        // Step by step: every predicted plan satisfies every row.
        let mut x = pb.simulation.x0.clone();
        let mut u_prev = pb.simulation.u_prev.clone();
        let mut polished = 0;
        for k in 0..40u64 {
            let theta = qp.theta(&x, &u_prev, &pb.reference_window(k));
            let sol = eng.solve(&theta);
            assert_eq!(sol.status, 0, "step {k}: {}", sol.solver_status);
            let (viol, row) = qp.max_violation(&sol.z, &theta);
            assert!(viol <= 1e-9, "step {k}: {viol} at {row:?}");
            assert!(sol.lambda.iter().all(|l| *l >= 0.0));
            polished += usize::from(sol.polished);
            x = &pb.a * &x + &pb.b * &sol.u;
            u_prev = sol.u;
        }
        assert!(polished >= 35, "only {polished} polished");
        // The same loop through `simulate`: the realised trajectory is admissible.
        let trace = simulate(&pb, 40, &mut eng);
        let mut last_u = 0.0;
        for row in &trace.rows {
            let (x0, x1, u, y) = (row.x[0], row.x[1], row.u[0], row.y[0]);
            let tol = 1e-9;
            assert!(u.abs() <= 1.0 + tol && (u - last_u).abs() <= 0.6 + tol);
            assert!(x0.abs() <= 8.0 + tol && x1.abs() <= 2.0 + tol && x0 + x1 <= 7.0 + tol);
            assert!(y.abs() <= 7.5 + tol);
            assert_eq!(row.status, 0);
            last_u = u;
        }
        assert!(trace.rows[39].x.abs().max() < 1e-3);
    }

    #[test]
    fn polish_agrees_with_clarabel() {
        let pb = constrained_di(8);
        let qp = qp::build(&pb).expect("build");
        let mut eng = ReferenceEngine::new(qp.clone()).expect("engine");
        let mut rng = Rng::new(21);
        let mut checked = 0;
        for _ in 0..30 {
            let x = DVector::from_column_slice(&[rng.uniform(7.0), rng.uniform(1.8)]);
            let theta = qp.theta(
                &x,
                &DVector::from_element(1, rng.uniform(1.0)),
                &pb.reference_window(0),
            );
            let sol = eng.solve(&theta);
            if sol.status != 0 || !sol.polished {
                continue;
            }
            // KKT: H z + q + G'λ + G_eq'ν = 0, λ >= 0, complementarity.
            let grad = &qp.h * &sol.z + qp.linear_term(&theta) + qp.g.transpose() * &sol.lambda;
            assert!(
                grad.abs().max() <= 1e-9,
                "stationarity {}",
                grad.abs().max()
            );
            let slack = qp.rhs(&theta) - &qp.g * &sol.z;
            for i in 0..qp.n_ineq() {
                assert!(slack[i] >= -1e-9);
                assert!((sol.lambda[i] * slack[i]).abs() <= 1e-9);
            }
            checked += 1;
        }
        assert!(checked >= 20, "only {checked} polished solves");
    }

    #[test]
    fn invariant_terminal_recursive_feasibility() {
        let mut pb = constrained_di(5);
        pb.constraints.terminal = Terminal::Invariant;
        let qp = qp::build(&pb).expect("build");
        assert!(qp.invariant.as_ref().is_some_and(|s| !s.is_empty()));
        let mut eng = ReferenceEngine::new(qp.clone()).expect("engine");
        let mut rng = Rng::new(1234);
        let mut starts = 0;
        let mut tries = 0;
        while starts < 20 && tries < 2000 {
            tries += 1;
            let x0 = DVector::from_column_slice(&[rng.uniform(8.0), rng.uniform(2.0)]);
            let u0 = DVector::from_element(1, rng.uniform(1.0));
            let theta = qp.theta(&x0, &u0, &pb.reference_window(0));
            if eng.solve(&theta).status != 0 {
                continue;
            }
            starts += 1;
            let (mut x, mut u_prev) = (x0, u0);
            for k in 0..30 {
                let theta = qp.theta(&x, &u_prev, &pb.reference_window(k));
                let sol = eng.solve(&theta);
                assert_eq!(
                    sol.status, 0,
                    "start {starts} step {k}: {}",
                    sol.solver_status
                );
                let (viol, row) = qp.max_violation(&sol.z, &theta);
                assert!(viol <= 1e-9, "{viol} at {row:?}");
                x = &pb.a * &x + &pb.b * &sol.u;
                u_prev = sol.u;
            }
        }
        assert_eq!(starts, 20);
    }

    #[test]
    fn soft_solves_what_hard_cannot() {
        let mut pb = double_integrator(6);
        pb.constraints.u = Some(bounds(&[-1.0], &[1.0]));
        pb.constraints.x = Some(bounds(&[f64::NEG_INFINITY, -1.0], &[f64::INFINITY, 1.0]));
        let x0 = DVector::from_column_slice(&[0.0, 3.0]);
        let u0 = DVector::zeros(1);
        let theta = theta_for(&pb, &x0, &u0, 0);
        let mut hard = ReferenceEngine::from_problem(&pb).expect("hard");
        let sh = hard.solve(&theta);
        assert_eq!(sh.status, status::INFEASIBLE, "{}", sh.solver_status);
        assert!(sh.u[0].abs() <= 1.0);
        pb.constraints.soft.x = Some(1e3);
        let mut soft = ReferenceEngine::from_problem(&pb).expect("soft");
        let ss = soft.solve(&theta);
        assert_eq!(ss.status, 0, "{}", ss.solver_status);
        // Full braking, and the first-stage velocity violation is as small as possible.
        assert!((ss.u[0] + 1.0).abs() <= 1e-9);
    }

    #[test]
    fn soft_equals_hard_when_feasible() {
        let mut pb = double_integrator(8);
        pb.constraints.u = Some(bounds(&[-1.0], &[1.0]));
        pb.constraints.x = Some(bounds(&[f64::NEG_INFINITY, -1.0], &[f64::INFINITY, 1.0]));
        pb.constraints.y = Some(bounds(&[-6.0], &[6.0]));
        pb.simulation.x0 = DVector::from_column_slice(&[5.5, 0.0]);
        let mut hard = ReferenceEngine::from_problem(&pb).expect("hard");
        let th = simulate(&pb, 30, &mut hard);
        // The exactness condition: ρ above every hard multiplier of the softened rows.
        let qp = hard.qp().clone();
        let mut lam_max: f64 = 0.0;
        for row in &th.rows {
            let theta = qp.theta(&row.x, &DVector::zeros(1), &pb.reference_window(row.k));
            let s = hard.solve(&theta);
            lam_max = lam_max.max(s.lambda.max());
        }
        assert!(lam_max > 0.0);
        pb.constraints.soft.x = Some(10.0 * lam_max + 1.0);
        pb.constraints.soft.y = Some(10.0 * lam_max + 1.0);
        let mut soft = ReferenceEngine::from_problem(&pb).expect("soft");
        assert!(soft.qp().nslack > 0);
        let ts = simulate(&pb, 30, &mut soft);
        for (a, b) in th.rows.iter().zip(ts.rows.iter()) {
            assert_eq!(b.status, 0);
            assert!(
                (&a.u - &b.u).abs().max() <= 1e-8,
                "k {}: {} vs {}",
                a.k,
                a.u,
                b.u
            );
        }
        assert!(
            th.rows.iter().any(|r| (r.x[1].abs() - 1.0).abs() < 1e-6),
            "x1 bound never active"
        );
    }

    #[test]
    fn tracking_constant_setpoint_without_offset() {
        let mut pb = constrained_di(10);
        set_trajectory(&mut pb, &[&[3.0]], 1, true);
        let mut eng = ReferenceEngine::from_problem(&pb).expect("engine");
        let trace = simulate(&pb, 80, &mut eng);
        let last = &trace.rows[79];
        assert!((last.y[0] - 3.0).abs() <= 1e-7, "y = {}", last.y[0]);
        assert!(last.u[0].abs() <= 1e-7);
        assert!(trace.rows.iter().all(|r| r.status == 0));
        // Without preview too.
        set_trajectory(&mut pb, &[&[0.0], &[-2.0]], 10, false);
        let mut eng = ReferenceEngine::from_problem(&pb).expect("engine");
        let trace = simulate(&pb, 80, &mut eng);
        assert!((trace.rows[79].y[0] + 2.0).abs() <= 1e-7);
        // With the invariant terminal set, which moves with the target.
        pb.constraints.terminal = Terminal::Invariant;
        set_trajectory(&mut pb, &[&[0.0], &[3.0]], 10, true);
        let mut eng = ReferenceEngine::from_problem(&pb).expect("engine");
        let trace = simulate(&pb, 80, &mut eng);
        assert!(trace.rows.iter().all(|r| r.status == 0));
        assert!((trace.rows[79].y[0] - 3.0).abs() <= 1e-7);
    }

    #[test]
    fn terminal_equality_reaches_target() {
        let mut pb = constrained_di(6);
        pb.constraints.terminal = Terminal::Equality;
        set_trajectory(&mut pb, &[&[2.0]], 1, true);
        let qp = qp::build(&pb).expect("build");
        assert_eq!(qp.n_eq(), 2);
        let mut eng = ReferenceEngine::new(qp.clone()).expect("engine");
        let x0 = DVector::from_column_slice(&[0.5, 0.0]);
        let theta = qp.theta(&x0, &DVector::zeros(1), &pb.reference_window(0));
        let sol = eng.solve(&theta);
        assert_eq!(sol.status, 0, "{}", sol.solver_status);
        let mut x = x0;
        for j in 0..pb.horizon {
            x = &pb.a * &x + &pb.b * sol.z.rows(j, 1);
        }
        let xs = pb.ssto_map.rows(0, 2) * DVector::from_element(1, 2.0);
        assert!((&x - &xs).abs().max() <= 1e-9, "x_N = {x}, xs = {xs}");
        // The K_N map with the equality kept agrees with the solver where nothing else binds.
        let (gain, off) = qp.first_move_map(true).expect("map");
        let x0 = DVector::from_column_slice(&[1.9, 0.0]);
        let theta = qp.theta(&x0, &DVector::zeros(1), &pb.reference_window(0));
        let sol = eng.solve(&theta);
        assert_eq!(sol.status, 0);
        if sol.lambda.max() == 0.0 {
            assert!((&sol.u - (&gain * &theta + off)).abs().max() <= 1e-9);
        }
    }

    #[test]
    fn errors_return_bounded_inputs() {
        let pb = constrained_di(5);
        let mut eng = ReferenceEngine::from_problem(&pb).expect("engine");
        let nt = eng.qp().ntheta;
        let mut theta = DVector::zeros(nt);
        theta[0] = f64::NAN;
        theta[2] = 3.0; // u(k-1) outside the u bounds
        let s = eng.solve(&theta);
        assert_eq!(s.status, status::NON_FINITE);
        assert_eq!(s.u[0], 1.0);
        let s = eng.solve(&DVector::zeros(nt + 1));
        assert_eq!(s.status, status::BAD_DIMENSION);
        assert_eq!(s.u[0], 0.0);
        // Infeasible: far outside the x box.
        let mut theta = DVector::zeros(nt);
        theta[1] = 50.0;
        theta[2] = 0.4;
        let s = eng.solve(&theta);
        assert_eq!(s.status, status::INFEASIBLE);
        assert_eq!(s.u[0], 0.4);
    }
}
