//! The reference engine: each step's QP solved by Clarabel, then polished.
//!
//! 1. θ is checked (length nθ, every entry finite).
//! 2. A QP without any row is solved directly, `z = -H^{-1}(f0 + Fθ)` by Cholesky
//!    (status 0, 0 iterations).
//! 3. Otherwise Clarabel solves `min ½z'Hz + q'z, [G_eq; G] z + s = [b_eq; b]`,
//!    `s ∈ {0}^neq × R+^nc`, at the tolerances [`TOL_GAP_ABS`], [`TOL_GAP_REL`],
//!    [`TOL_FEAS`], [`TOL_KTRATIO`] with equilibration on.
//! 4. **Polish.** The active set is guessed from Clarabel's point (row i active when
//!    its multiplier exceeds its slack), and the equality-constrained KKT system of
//!    those rows (plus the equality rows) is solved exactly by Cholesky of H and of the
//!    Schur complement. The polished point is accepted only when it is primal feasible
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

use super::status;
use crate::problem::Problem;
use crate::qp::lp::dense_to_csc;
use crate::qp::{self, ParametricQp, QpError};
use crate::sim::StepEngine;

/// Clarabel's absolute duality-gap tolerance (`tol_gap_abs`).
pub const TOL_GAP_ABS: f64 = 1e-10;
/// Clarabel's relative duality-gap tolerance (`tol_gap_rel`).
pub const TOL_GAP_REL: f64 = 1e-10;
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
pub const POLISH_ROUNDS: usize = 8;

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
    chol: Cholesky<f64, Dyn>,
    p_csc: CscMatrix<f64>,
    a_csc: CscMatrix<f64>,
    cones: Vec<SupportedConeT<f64>>,
}

impl std::fmt::Debug for ReferenceEngine {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("ReferenceEngine").field("qp", &self.qp).finish_non_exhaustive()
    }
}

impl ReferenceEngine {
    /// An engine for the given QP (fails only if H is not positive definite).
    pub fn new(qp: ParametricQp) -> Result<Self, QpError> {
        let chol = qp
            .h
            .clone()
            .cholesky()
            .ok_or(QpError::HessianNotPositiveDefinite)?;
        let p_csc = dense_to_csc(&qp.h, true);
        let mut a = DMatrix::zeros(qp.n_eq() + qp.n_ineq(), qp.nz);
        if qp.n_eq() > 0 {
            a.view_mut((0, 0), (qp.n_eq(), qp.nz)).copy_from(&qp.g_eq);
        }
        if qp.n_ineq() > 0 {
            a.view_mut((qp.n_eq(), 0), (qp.n_ineq(), qp.nz)).copy_from(&qp.g);
        }
        let a_csc = dense_to_csc(&a, false);
        let mut cones = Vec::new();
        if qp.n_eq() > 0 {
            cones.push(ZeroConeT(qp.n_eq()));
        }
        if qp.n_ineq() > 0 {
            cones.push(NonnegativeConeT(qp.n_ineq()));
        }
        Ok(ReferenceEngine {
            qp,
            chol,
            p_csc,
            a_csc,
            cones,
        })
    }

    /// Builds the QP of the problem and an engine for it.
    pub fn from_problem(problem: &Problem) -> Result<Self, QpError> {
        Self::new(qp::build(problem)?)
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
        let finite = sol.x.iter().chain(sol.z.iter()).chain(sol.s.iter()).all(|v| v.is_finite());
        if !finite || sol.x.len() != qp.nz || sol.z.len() != neq + nc || sol.s.len() != neq + nc {
            let mut f = self.failure(theta, status::SOLVER_ERROR, &format!("{cl_status:?}"));
            f.iterations = iterations;
            return f;
        }
        let z_cl = DVector::from_column_slice(&sol.x);
        let lam_eq_cl = DVector::from_column_slice(&sol.z[..neq]);
        let lam_cl = DVector::from_column_slice(&sol.z[neq..]);
        let active: Vec<bool> = (0..nc).map(|i| sol.z[neq + i] > sol.s[neq + i]).collect();
        if let Some((z, lam, lam_eq)) = self.polish(&q, &b, &beq, active) {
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
            let act: Vec<usize> = (0..nc).filter(|&i| active[i]).collect();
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
                let hinv_at = self.chol.solve(&a.transpose());
                let s = &a * &hinv_at;
                let s = (&s + s.transpose()) * 0.5;
                let sc = s.cholesky()?;
                let nu = -sc.solve(&(&rhs + &a * &hinv_q));
                let z = -(&hinv_q + &hinv_at * &nu);
                (z, nu)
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
            let mut changed = false;
            let mut new_active = active.clone();
            for (r, &i) in act.iter().enumerate() {
                if nu[neq + r] < -POLISH_DUAL_TOL * (1.0 + numax) {
                    new_active[i] = false;
                    changed = true;
                }
            }
            for i in 0..nc {
                if !active[i] && viol[i] > POLISH_FEAS_TOL * (1.0 + b[i].abs()) {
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

    /// u(k-1) from θ where available, with non-finite entries replaced by 0.
    fn u_prev_of(&self, theta: &DVector<f64>) -> DVector<f64> {
        let (n, m) = (self.qp.n, self.qp.m);
        DVector::from_fn(m, |i, _| {
            let v = if theta.len() >= n + m { theta[n + i] } else { 0.0 };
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
        let theta = self.qp.theta(x, u_prev, window);
        let s = self.solve(&theta);
        (s.u, s.status, s.iterations)
    }
}
