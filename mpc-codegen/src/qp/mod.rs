//! The offline compilation of a [`Problem`] into one parametric QP.
//!
//! At every step k the controller solves (REFERENCE §2)
//!
//! ```text
//! min_z  ½ z'Hz + (f0 + F θ)'z
//! s.t.   G z    <= w    + E θ        (inequality rows, tagged by RowKind)
//!        G_eq z  = w_eq + E_eq θ     (equality rows: only the terminal equality)
//! ```
//!
//! with the parameter `θ = (x(k) [n], d̂(k) [nd], v(k) [nv], u(k-1) [m], r(k), ...,
//! r(k+N) [p (N+1)])`, always this layout (with `preview: false` the columns of
//! r(k+1..k+N) are simply zero; nd = nv = 0 without REFERENCE §5, so θ is then
//! `(x, u(k-1), r)`). The first `n + nd + nv` entries are the "state part" of θ that
//! the engines fill: x (or the estimate x̂), the disturbance estimate d̂ and the
//! measured disturbance v, both held over the horizon. They enter the prediction
//! `x_{j+1} = A x_j + B u_j + Bd d̂ + Bv v`, every predicted output (an offset
//! `Cd d̂ + Dv v`) and the targets of REFERENCE §5; no back end knows what they mean. And
//! the decision `z = (u_0, ..., u_{N-1} [m N], s [nslack])`, `s` the slacks of the soft
//! rows. The model is condensed: `x_j = A^j x(k) + Σ_{i<j} A^{j-1-i} B u_i`.
//! With `terminal: tracking` (REFERENCE §6) z is `(u_0, ..., u_{N-1}, θ_s, s)`: the artificial
//! steady state θ_s sits between the inputs and the slacks, every target is
//! `M θ_s + m_0(θ)` and the offset cost is added (see [`tracking`]).
//!
//! **Objective scale.** `½ z'Hz + (f0 + Fθ)'z + θ' C_θ θ` equals the REFERENCE §2 cost
//! *exactly* (not half of it) plus the slack penalty, so `H = 2 (Γ'Q̃Γ + R̃ + move terms)`.
//! Multipliers of the rows are therefore multipliers for the spec's cost.
//!
//! **Equality rows.** The terminal equality `x_N = xs_N` is a separate equality block
//! (`g_eq`, `w_eq`, `e_eq`, `rows_eq`), never a pair of opposite inequalities. A dual
//! active-set solver adds these rows first and never drops them. They are the only
//! equality rows. If `(A, B)` cannot reach an arbitrary state in N steps, the block
//! is rank deficient; it stays as written (the QP is infeasible for the θ it cannot
//! satisfy).
//!
//! **Soft constraints (exact ℓ1 penalty).** Each row of a softened group (`XMin`,
//! `XMax`, `XPoly` for `soft.x`; `YMin`, `YMax` for `soft.y`) gets its own slack
//! `s_i >= 0`: `G_i z - s_i <= w_i + E_i θ`. The penalty added to the spec's cost is
//!
//! ```text
//! ρ Σ_i s_i  +  ½ ε_s Σ_i s_i²,    ε_s = SLACK_QUAD_REL · ρ,
//! ```
//!
//! ρ the group's weight. The quadratic part keeps H positive definite; its gradient
//! vanishes at s = 0, so it does not change exactness: with λ_i the multipliers of the
//! hard problem (for the spec's cost and the rows as written: `x_i <= max_i`,
//! `-(x_i) <= -min_i`, `(P x)_i <= q_i`, `y_i <= max_i`, ...), the hard solution
//! `(z*, s = 0)` satisfies the soft problem's KKT conditions iff `ρ >= λ_i` for every
//! softened row i, and since the soft QP is strictly convex it is then *the* soft
//! solution. So: **the soft problem has the hard problem's solution whenever the hard
//! problem is feasible and ρ ≥ ‖λ_soft‖∞** (the largest hard multiplier on a softened
//! row; with ρ > ‖λ_soft‖∞ the slacks are also strictly complementary). Slack
//! non-negativity is a row `-s_i <= 0` tagged [`RowKind::SlackNonneg`]. The terminal
//! rows (equality, polyhedron, invariant set) always stay hard.
//!
//! **Invariant terminal set.** See [`invariant_set`]. In the QP its rows read
//! `H_O (x_N - xs_N) <= h_O - Sx xs_N - Su us_N`. When du bounds exist, the hand-over
//! move `us_N + K (x_N - xs_N) - u_{N-1}` is also bounded by them (rows `TermDuMin`,
//! `TermDuMax`) so that the shifted sequence with the LQR tail stays du-feasible.
//!
//! **Dropped rows.** Infinite bounds give no row; a row whose G and E rows are exactly
//! zero and whose rhs is `>= 0` is dropped as well.

use std::fmt;

use nalgebra::{DMatrix, DVector};

use crate::problem::{Bounds, Problem, Terminal};

mod invariant;
pub(crate) mod ipm;
pub(crate) mod lp;
pub mod prestab;
#[cfg(test)]
pub(crate) mod testutil;
pub mod tracking;

pub use invariant::{
    ADMISSIBLE_MARGIN, INVARIANT_WORK_BUDGET, InvariantSet, MAX_INVARIANT_INDEX, REDUNDANCY_TOL,
    invariant_set,
};
pub use tracking::{TrackingData, TrackingForm};

/// The hint of an invariant terminal set that could not be built (not finitely
/// determined, or beyond the work budget): bounding every state only helps when some
/// state is unbounded.
pub fn invariant_hint(problem: &Problem) -> &'static str {
    let n = problem.nx();
    let all_bounded = problem
        .constraints
        .x
        .as_ref()
        .is_some_and(|b| (0..n).all(|i| b.min[i].is_finite() && b.max[i].is_finite()));
    if all_bounded {
        "use `terminal: equality` or an explicit `terminal: {P: [[..]], q: [..]}` polyhedron \
         (e.g. a box around the target), or a smaller model (fewer states) or a faster \
         closed loop (larger Q or smaller R), whose set needs fewer steps and rows"
    } else {
        "bound every state the LQR law can drift in (x, u or y constraints), or use \
         `terminal: equality` or an explicit `terminal: {P: [[..]], q: [..]}` polyhedron"
    }
}

/// Quadratic slack weight relative to the linear one: `ε_s = SLACK_QUAD_REL · ρ`.
///
/// A violation of `s` units costs `ρ s (1 + SLACK_QUAD_REL s / 2)`, so the quadratic
/// part only matters for violations of the order of `1 / SLACK_QUAD_REL` = 1000 units.
pub const SLACK_QUAD_REL: f64 = 1e-3;

/// The origin of one constraint row of the [`ParametricQp`].
///
/// `stage` is the prediction stage j, `i` the component (or the polyhedron / set row).
/// `UMin`/`UMax` rows are exactly `∓ z_{stage·m + i} <= ∓ bound` with zero E row (at
/// stage 0 always; at stages >= 1 only when the QP is not pre-stabilised, see
/// [`prestab`] and [`ParametricQp::u_map`]), and
/// `SlackNonneg` rows are `-z_{m N + slack} <= 0` (`-z_{m N + n_s + slack}` with
/// tracking): back ends may treat both as simple bounds.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum RowKind {
    /// `u_j,i >= min_i`.
    UMin {
        /// Stage j (0..N-1).
        stage: usize,
        /// Input component.
        i: usize,
    },
    /// `u_j,i <= max_i`.
    UMax {
        /// Stage j (0..N-1).
        stage: usize,
        /// Input component.
        i: usize,
    },
    /// `u_j,i - u_{j-1},i >= min_i`.
    DuMin {
        /// Stage j (0..N-1); stage 0 uses u(k-1) from θ.
        stage: usize,
        /// Input component.
        i: usize,
    },
    /// `u_j,i - u_{j-1},i <= max_i`.
    DuMax {
        /// Stage j (0..N-1); stage 0 uses u(k-1) from θ.
        stage: usize,
        /// Input component.
        i: usize,
    },
    /// `x_j,i >= min_i`.
    XMin {
        /// Stage j (1..N).
        stage: usize,
        /// State component.
        i: usize,
    },
    /// `x_j,i <= max_i`.
    XMax {
        /// Stage j (1..N).
        stage: usize,
        /// State component.
        i: usize,
    },
    /// Row i of the state polyhedron `P x_j <= q`.
    XPoly {
        /// Stage j (1..N).
        stage: usize,
        /// Polyhedron row.
        i: usize,
    },
    /// `y_j,i >= min_i` (`C x_j + D u_j`, and `C x_N` at j = N).
    YMin {
        /// Stage j (1..N).
        stage: usize,
        /// Output component.
        i: usize,
    },
    /// `y_j,i <= max_i` (`C x_j + D u_j`, and `C x_N` at j = N).
    YMax {
        /// Stage j (1..N).
        stage: usize,
        /// Output component.
        i: usize,
    },
    /// Terminal equality `x_N,i = xs_N,i` (only in the equality block).
    TermEq {
        /// State component.
        i: usize,
    },
    /// Row i of the terminal polyhedron `P x_N <= q`.
    TermPoly {
        /// Polyhedron row.
        i: usize,
    },
    /// Row i of the invariant terminal set (see [`InvariantSet`]).
    TermInv {
        /// Row of the set.
        i: usize,
    },
    /// Hand-over move `us_N + K (x_N - xs_N) - u_{N-1} >= du_min` (invariant terminal).
    TermDuMin {
        /// Input component.
        i: usize,
    },
    /// Hand-over move `us_N + K (x_N - xs_N) - u_{N-1} <= du_max` (invariant terminal).
    TermDuMax {
        /// Input component.
        i: usize,
    },
    /// Slack non-negativity `s >= 0`.
    SlackNonneg {
        /// Slack index (0..nslack).
        slack: usize,
    },
    /// Row i of the contracted admissible steady states `s' (θ_s, d̂, v) <= bt`
    /// (`terminal: tracking`, see [`tracking`]).
    TrackSteady {
        /// Row of the contracted set.
        i: usize,
    },
}

impl RowKind {
    /// True for the input-bound rows `UMin`/`UMax`, which are `∓ e_{stage·m+i}' z`.
    pub fn is_input_bound(&self) -> bool {
        matches!(self, RowKind::UMin { .. } | RowKind::UMax { .. })
    }

    /// True for rows that are a simple bound on one decision variable
    /// (input bounds and slack non-negativity).
    pub fn is_simple_bound(&self) -> bool {
        self.is_input_bound() || matches!(self, RowKind::SlackNonneg { .. })
    }

    /// The prediction stage of the row, where it has one.
    pub fn stage(&self) -> Option<usize> {
        match *self {
            RowKind::UMin { stage, .. }
            | RowKind::UMax { stage, .. }
            | RowKind::DuMin { stage, .. }
            | RowKind::DuMax { stage, .. }
            | RowKind::XMin { stage, .. }
            | RowKind::XMax { stage, .. }
            | RowKind::XPoly { stage, .. }
            | RowKind::YMin { stage, .. }
            | RowKind::YMax { stage, .. } => Some(stage),
            _ => None,
        }
    }
}

impl fmt::Display for RowKind {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match *self {
            RowKind::UMin { stage, i } => write!(f, "u{i} >= min at stage {stage}"),
            RowKind::UMax { stage, i } => write!(f, "u{i} <= max at stage {stage}"),
            RowKind::DuMin { stage, i } => write!(f, "du{i} >= min at stage {stage}"),
            RowKind::DuMax { stage, i } => write!(f, "du{i} <= max at stage {stage}"),
            RowKind::XMin { stage, i } => write!(f, "x{i} >= min at stage {stage}"),
            RowKind::XMax { stage, i } => write!(f, "x{i} <= max at stage {stage}"),
            RowKind::XPoly { stage, i } => write!(f, "x polyhedron row {i} at stage {stage}"),
            RowKind::YMin { stage, i } => write!(f, "y{i} >= min at stage {stage}"),
            RowKind::YMax { stage, i } => write!(f, "y{i} <= max at stage {stage}"),
            RowKind::TermEq { i } => write!(f, "terminal equality x{i} = xs{i}"),
            RowKind::TermPoly { i } => write!(f, "terminal polyhedron row {i}"),
            RowKind::TermInv { i } => write!(f, "invariant terminal set row {i}"),
            RowKind::TermDuMin { i } => write!(f, "terminal hand-over du{i} >= min"),
            RowKind::TermDuMax { i } => write!(f, "terminal hand-over du{i} <= max"),
            RowKind::SlackNonneg { slack } => write!(f, "slack {slack} >= 0"),
            RowKind::TrackSteady { i } => write!(f, "contracted steady-state row {i}"),
        }
    }
}

/// Errors of the QP compilation.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum QpError {
    /// The maximal admissible set was not finitely determined within `limit` steps.
    #[error(
        "the invariant terminal set is not finitely determined within {limit} steps; \
         use `terminal: equality` or a polyhedron instead"
    )]
    InvariantSetNotFinite {
        /// The cap on the determination index ([`MAX_INVARIANT_INDEX`]).
        limit: usize,
    },
    /// The construction of the invariant set exceeded its work budget
    /// ([`INVARIANT_WORK_BUDGET`]).
    #[error(
        "the invariant terminal set is too costly to construct: at step {step} of its \
         determination it already has {rows} rows, and its redundancy LPs (in {dim} \
         dimensions) have used up the work budget (about 20 s of computation)"
    )]
    InvariantSetTooCostly {
        /// The step t reached.
        step: usize,
        /// The rows kept so far.
        rows: usize,
        /// The dimension of the LPs (n, or n plus the held target's size).
        dim: usize,
    },
    /// No candidate target (r = 0 or a trajectory point) lies strictly inside the
    /// constraints, so the invariant set would be empty or degenerate.
    #[error(
        "no steady-state target (r = 0 or a trajectory point) lies strictly inside the \
         constraints, so the invariant terminal set is empty; relax the constraints"
    )]
    InvariantSetNoAdmissibleTarget,
    /// The QP Hessian is not positive definite (should not happen with R > 0).
    #[error("the QP Hessian is not positive definite")]
    HessianNotPositiveDefinite,
    /// The equality rows are linearly dependent, so the requested map is not unique.
    #[error("the terminal equality rows are linearly dependent (x_N cannot reach every target)")]
    SingularEquality,
    /// The estimator's data cannot be baked (a value not finite or too large).
    #[error("the estimator cannot be baked: {0}")]
    Estimator(String),
    /// An auxiliary LP (redundancy removal) failed.
    #[error("linear program failed: {0}")]
    Lp(String),
}

/// The parametric QP of one MPC problem (see the module documentation).
#[derive(Debug, Clone, PartialEq)]
pub struct ParametricQp {
    /// Number of states n.
    pub n: usize,
    /// Number of inputs m.
    pub m: usize,
    /// Number of outputs p.
    pub p: usize,
    /// Number of disturbance states nd in θ (0 without an estimator's disturbance model).
    pub nd: usize,
    /// Number of measured disturbances nv in θ.
    pub nv: usize,
    /// Horizon N.
    pub horizon: usize,
    /// Number of decision variables `m N + nslack` (`m N + n_s + nslack` with
    /// `terminal: tracking`, whose θ_s block follows the inputs).
    pub nz: usize,
    /// Number of input variables `m N` (the first entries of z).
    pub nu_vars: usize,
    /// Number of slack variables (the last entries of z).
    pub nslack: usize,
    /// Parameter length `n + nd + nv + m + p (N + 1)`.
    pub ntheta: usize,
    /// Hessian (nz × nz), symmetric positive definite.
    pub h: DMatrix<f64>,
    /// Constant linear term (nz): the slack penalties ρ, zero elsewhere.
    pub f0: DVector<f64>,
    /// Parametric linear term (nz × nθ).
    pub f: DMatrix<f64>,
    /// θ-only part of the cost: the spec's cost is `½z'Hz + (f0+Fθ)'z + θ' cost_theta θ`
    /// (minus the slack penalty). Symmetric, nθ × nθ.
    pub cost_theta: DMatrix<f64>,
    /// Inequality rows (nc × nz).
    pub g: DMatrix<f64>,
    /// Inequality constant rhs (nc).
    pub w: DVector<f64>,
    /// Inequality parametric rhs (nc × nθ).
    pub e: DMatrix<f64>,
    /// Origin of each inequality row.
    pub rows: Vec<RowKind>,
    /// For each inequality row, the slack that relaxes it (soft rows), if any.
    pub row_slack: Vec<Option<usize>>,
    /// Equality rows (neq × nz): the terminal equality, else empty.
    pub g_eq: DMatrix<f64>,
    /// Equality constant rhs (neq).
    pub w_eq: DVector<f64>,
    /// Equality parametric rhs (neq × nθ).
    pub e_eq: DMatrix<f64>,
    /// Origin of each equality row.
    pub rows_eq: Vec<RowKind>,
    /// Input lower bounds (m, `-inf` where none): for fallback inputs.
    pub u_min: DVector<f64>,
    /// Input upper bounds (m, `+inf` where none).
    pub u_max: DVector<f64>,
    /// Input-move lower bounds (m, `-inf` where none).
    pub du_min: DVector<f64>,
    /// Input-move upper bounds (m, `+inf` where none).
    pub du_max: DVector<f64>,
    /// The invariant terminal set, when `terminal: invariant`.
    pub invariant: Option<InvariantSet>,
    /// `None`: z is `(u_0, ..., u_{N-1}, s)` (plain condensing). `Some`: the QP is
    /// pre-stabilised ([`prestab`]): z = `(u_0, v_1, ..., v_{N-1}, s)` with
    /// `u_j = K x_j + v_j`, and the map gives the input sequence back. Either way the
    /// first m entries of z are u_0, the input to apply.
    pub u_map: Option<prestab::InputMap>,
    /// With `terminal: tracking` (REFERENCE §6): the steady-state manifold, the contracted
    /// admissible steady states and the terminal set in use; z's entries
    /// `m N .. m N + n_s` are θ_s.
    pub tracking: Option<TrackingData>,
}

impl ParametricQp {
    /// Number of inequality rows.
    pub fn n_ineq(&self) -> usize {
        self.g.nrows()
    }

    /// Number of equality rows.
    pub fn n_eq(&self) -> usize {
        self.g_eq.nrows()
    }

    /// True when the QP has no rows at all (solved by one linear solve).
    pub fn is_unconstrained(&self) -> bool {
        self.n_ineq() == 0 && self.n_eq() == 0
    }

    /// Length of the state part of θ, `n + nd + nv`: where u(k-1) starts.
    pub fn n_state(&self) -> usize {
        self.n + self.nd + self.nv
    }

    /// Stacks θ = (state part, u_prev, window), the state part being `(x, d̂, v)`
    /// (just x without REFERENCE §5). Wrong lengths give a θ of the wrong length (which the
    /// engines reject), never a panic.
    pub fn theta(
        &self,
        x: &DVector<f64>,
        u_prev: &DVector<f64>,
        window: &DVector<f64>,
    ) -> DVector<f64> {
        DVector::from_iterator(
            x.len() + u_prev.len() + window.len(),
            x.iter().chain(u_prev.iter()).chain(window.iter()).copied(),
        )
    }

    /// The linear term `f0 + F θ` (all NaN when θ does not have length nθ).
    pub fn linear_term(&self, theta: &DVector<f64>) -> DVector<f64> {
        if theta.len() != self.ntheta {
            return DVector::from_element(self.nz, f64::NAN);
        }
        &self.f0 + &self.f * theta
    }

    /// The inequality rhs `w + E θ` (all NaN when θ does not have length nθ).
    pub fn rhs(&self, theta: &DVector<f64>) -> DVector<f64> {
        if theta.len() != self.ntheta {
            return DVector::from_element(self.n_ineq(), f64::NAN);
        }
        &self.w + &self.e * theta
    }

    /// The equality rhs `w_eq + E_eq θ` (all NaN when θ does not have length nθ).
    pub fn rhs_eq(&self, theta: &DVector<f64>) -> DVector<f64> {
        if theta.len() != self.ntheta {
            return DVector::from_element(self.n_eq(), f64::NAN);
        }
        &self.w_eq + &self.e_eq * theta
    }

    /// The input sequence `(u_0, ..., u_{N-1})` of the QP point z at θ (the first
    /// m N entries of z without pre-stabilisation; NaN when a length does not fit).
    pub fn inputs(&self, z: &DVector<f64>, theta: &DVector<f64>) -> DVector<f64> {
        match &self.u_map {
            Some(map) => map.inputs(z, theta),
            None if z.len() == self.nz => z.rows(0, self.nu_vars).into_owned(),
            None => DVector::from_element(self.nu_vars, f64::NAN),
        }
    }

    /// The full objective `½ z'Hz + (f0 + Fθ)'z + θ' cost_theta θ`: the spec's cost of the
    /// inputs in z plus the slack penalty.
    /// NaN when a length does not fit.
    pub fn objective(&self, z: &DVector<f64>, theta: &DVector<f64>) -> f64 {
        if z.len() != self.nz || theta.len() != self.ntheta {
            return f64::NAN;
        }
        0.5 * z.dot(&(&self.h * z))
            + self.linear_term(theta).dot(z)
            + theta.dot(&(&self.cost_theta * theta))
    }

    /// The largest violation of any row at (z, θ): `max_i (G z - w - E θ)_i` over the
    /// inequality rows and `|G_eq z - w_eq - E_eq θ|` over the equality rows, with the
    /// offending row (`None` when there are no rows; the value is then `-inf`).
    /// A length that does not fit gives `(+inf, None)`.
    pub fn max_violation(&self, z: &DVector<f64>, theta: &DVector<f64>) -> (f64, Option<RowKind>) {
        if z.len() != self.nz || theta.len() != self.ntheta {
            return (f64::INFINITY, None);
        }
        let mut worst = (f64::NEG_INFINITY, None);
        let r = &self.g * z - self.rhs(theta);
        for (i, v) in r.iter().enumerate() {
            if *v > worst.0 {
                worst = (*v, Some(self.rows[i]));
            }
        }
        let r = &self.g_eq * z - self.rhs_eq(theta);
        for (i, v) in r.iter().enumerate() {
            if v.abs() > worst.0 {
                worst = (v.abs(), Some(self.rows_eq[i]));
            }
        }
        worst
    }

    /// The unconstrained first move: `u_0 = gain θ + offset`, i.e. the first m
    /// entries of `-H^{-1} (f0 + F θ)` with every row (equalities included) dropped.
    /// For r = 0 the gain's first n columns are K_N and the next m the u(k-1) gain.
    pub fn unconstrained_gain(&self) -> Result<(DMatrix<f64>, DVector<f64>), QpError> {
        self.first_move_map(false)
    }

    /// The first move as an affine map of θ when all inequality rows are dropped;
    /// with `keep_equality` the terminal equality rows are kept.
    pub fn first_move_map(
        &self,
        keep_equality: bool,
    ) -> Result<(DMatrix<f64>, DVector<f64>), QpError> {
        let chol = self
            .h
            .clone()
            .cholesky()
            .ok_or(QpError::HessianNotPositiveDefinite)?;
        // z = Zθ θ + z0 with H z = -(f0 + Fθ) - G_eq' ν.
        let mut z_theta = -chol.solve(&self.f);
        let mut z0 = -chol.solve(&self.f0);
        if keep_equality && self.n_eq() > 0 {
            let hinv_at = chol.solve(&self.g_eq.transpose());
            let s = &self.g_eq * &hinv_at;
            let s_chol = s.cholesky().ok_or(QpError::SingularEquality)?;
            // G_eq z = w_eq + E_eq θ  ⇒  S ν = G_eq z_free - rhs.
            let nu_theta = s_chol.solve(&(&self.g_eq * &z_theta - &self.e_eq));
            let nu0 = s_chol.solve(&(&self.g_eq * &z0 - &self.w_eq));
            z_theta -= &hinv_at * nu_theta;
            z0 -= &hinv_at * nu0;
        }
        let m = self.m.min(self.nz);
        Ok((z_theta.rows(0, m).into_owned(), z0.rows(0, m).into_owned()))
    }
}

/// One row under construction (in the input variables only).
struct RowBuild {
    kind: RowKind,
    g: DVector<f64>,
    e: DVector<f64>,
    w: f64,
    /// Penalty weight when the row is soft.
    soft: Option<f64>,
}

/// Adds `expr_i = l_i z + m_i θ <= max_i` and `>= min_i` rows for finite bounds.
fn push_bounds(
    out: &mut Vec<RowBuild>,
    l: &DMatrix<f64>,
    m: &DMatrix<f64>,
    b: &Bounds,
    soft: Option<f64>,
    kind_min: impl Fn(usize) -> RowKind,
    kind_max: impl Fn(usize) -> RowKind,
) {
    for i in 0..l.nrows().min(b.min.len()).min(b.max.len()) {
        let lo = b.min[i];
        if lo.is_finite() {
            push_row(
                out,
                kind_min(i),
                -l.row(i).transpose(),
                m.row(i).transpose(),
                -lo,
                soft,
            );
        }
        let hi = b.max[i];
        if hi.is_finite() {
            push_row(
                out,
                kind_max(i),
                l.row(i).transpose(),
                -m.row(i).transpose(),
                hi,
                soft,
            );
        }
    }
}

/// Adds `l_i z + m_i θ <= q_i` for every finite q_i.
fn push_upper(
    out: &mut Vec<RowBuild>,
    l: &DMatrix<f64>,
    m: &DMatrix<f64>,
    q: &DVector<f64>,
    soft: Option<f64>,
    kind: impl Fn(usize) -> RowKind,
) {
    for i in 0..l.nrows().min(q.len()) {
        if q[i].is_finite() {
            push_row(
                out,
                kind(i),
                l.row(i).transpose(),
                -m.row(i).transpose(),
                q[i],
                soft,
            );
        }
    }
}

/// Adds `g z <= w + e θ` unless it is structurally void (g = 0, e = 0, w >= 0).
fn push_row(
    out: &mut Vec<RowBuild>,
    kind: RowKind,
    g: DVector<f64>,
    e: DVector<f64>,
    w: f64,
    soft: Option<f64>,
) {
    let void = g.iter().all(|v| *v == 0.0) && e.iter().all(|v| *v == 0.0) && w >= 0.0;
    if !void {
        out.push(RowBuild {
            kind,
            g,
            e,
            w,
            soft,
        });
    }
}

/// `H += 2 L'WL`, `F += 2 L'W M`, `C += M'WM` for the cost term `(Lz + Mθ)' W (Lz + Mθ)`.
fn add_quad(
    h: &mut DMatrix<f64>,
    f: &mut DMatrix<f64>,
    c: &mut DMatrix<f64>,
    l: &DMatrix<f64>,
    m: &DMatrix<f64>,
    w: &DMatrix<f64>,
) {
    if w.iter().all(|v| *v == 0.0) {
        return;
    }
    let wl = w * l;
    let wm = w * m;
    *h += (l.transpose() * &wl) * 2.0;
    *f += (l.transpose() * &wm) * 2.0;
    *c += m.transpose() * &wm;
}

/// Compiles the problem into its parametric QP (see the module documentation).
///
/// For an unstable A whose plain QP has cond(H) > [`prestab::PRESTAB_MIN_COND`] (or
/// whose plain H is not even positive definite in floating point), the
/// pre-stabilised QP ([`prestab`]) is built as well and used when its cond(H) is at
/// least [`prestab::PRESTAB_GAIN`] times smaller, whatever the constraints (input,
/// move, state, output, terminal, soft rows, `terminal: tracking`): every row and the
/// cost are written in the new variables, so no back end knows.
pub fn build(problem: &Problem) -> Result<ParametricQp, QpError> {
    let plain = build_with(problem, false);
    if !prestab::is_unstable(&problem.a) {
        return plain;
    }
    let cond_plain = match &plain {
        Ok(qp) => prestab::condition(&qp.h),
        // H_plain = 2 (Γ'QΓ + R̃ + ...) lost its definiteness in rounding: the columns
        // of Γ grow like |λ|^N. The new basis does not have them.
        Err(QpError::HessianNotPositiveDefinite) => f64::INFINITY,
        Err(_) => return plain,
    };
    if cond_plain <= prestab::PRESTAB_MIN_COND {
        return plain;
    }
    let mut pre = match build_with(problem, true) {
        Ok(pre) => pre,
        Err(e) => return if plain.is_ok() { plain } else { Err(e) },
    };
    let cond_pre = prestab::condition(&pre.h);
    if cond_pre * prestab::PRESTAB_GAIN <= cond_plain {
        if let Some(map) = pre.u_map.as_mut() {
            map.cond_plain = cond_plain;
            map.cond_prestab = cond_pre;
        }
        Ok(pre)
    } else {
        plain
    }
}

/// The θ selections of one problem: the targets of every stage, u(k-1) and, with
/// REFERENCE §5, the constant offsets of the prediction and of the outputs.
struct Selectors {
    n: usize,
    m: usize,
    p: usize,
    ntheta: usize,
    n_state: usize,
    preview: bool,
    /// `[xs; us] = T⁺ [e; r]`, as the REFERENCE §2 map on r alone without REFERENCE §5 (so that
    /// such specs keep their exact bits).
    mx: DMatrix<f64>,
    mu: DMatrix<f64>,
    /// With REFERENCE §5: the offset columns of the targets, `[xs; us] += off θ` for
    /// `e = Bd d̂ + Bv v` and `r -= Cd d̂ + Dv v`.
    target_offset: Option<DMatrix<f64>>,
    /// With REFERENCE §5: `Bd d̂ + Bv v` as n × nθ (added to every predicted step).
    offset_x: Option<DMatrix<f64>>,
    /// With REFERENCE §5: `Cd d̂ + Dv v` as p × nθ (added to every predicted output).
    offset_y: Option<DMatrix<f64>>,
    /// u(k-1) from θ (m × nθ).
    uprev: DMatrix<f64>,
}

impl Selectors {
    fn new(problem: &Problem, ntheta: usize) -> Self {
        let (n, m, p) = (problem.nx(), problem.nu(), problem.ny());
        let (nd, nv) = (problem.nd(), problem.nv());
        let n_state = n + nd + nv;
        let mut uprev = DMatrix::zeros(m, ntheta);
        for i in 0..m {
            uprev[(i, n_state + i)] = 1.0;
        }
        let (mut target_offset, mut offset_x, mut offset_y) = (None, None, None);
        let (mx, mu);
        if nd + nv > 0 {
            let mut ox = DMatrix::zeros(n, ntheta);
            ox.view_mut((0, n), (n, nd)).copy_from(&problem.bd());
            ox.view_mut((0, n + nd), (n, nv)).copy_from(&problem.bv());
            let mut oy = DMatrix::zeros(p, ntheta);
            oy.view_mut((0, n), (p, nd)).copy_from(&problem.cd());
            oy.view_mut((0, n + nd), (p, nv)).copy_from(&problem.dv());
            let full = &problem.ssto_full;
            let (fe, fr) = (full.columns(0, n), full.columns(n, p));
            target_offset = Some(fe * &ox - fr * &oy);
            offset_x = Some(ox);
            offset_y = Some(oy);
            mx = fr.rows(0, n).into_owned();
            mu = fr.rows(n, m).into_owned();
        } else {
            mx = problem.ssto_map.rows(0, n).into_owned();
            mu = problem.ssto_map.rows(n, m).into_owned();
        }
        Selectors {
            n,
            m,
            p,
            ntheta,
            n_state,
            preview: problem.preview(),
            mx,
            mu,
            target_offset,
            offset_x,
            offset_y,
            uprev,
        }
    }

    /// r(k+j) (r(k) without preview) from θ, p × nθ.
    fn r(&self, j: usize) -> DMatrix<f64> {
        let mut s = DMatrix::zeros(self.p, self.ntheta);
        let blk = if self.preview { j } else { 0 };
        for i in 0..self.p {
            s[(i, self.n_state + self.m + self.p * blk + i)] = 1.0;
        }
        s
    }

    /// xs of stage j from θ, n × nθ.
    fn xs(&self, j: usize) -> DMatrix<f64> {
        let t = &self.mx * self.r(j);
        match &self.target_offset {
            Some(off) => t + off.rows(0, self.n),
            None => t,
        }
    }

    /// us of stage j from θ, m × nθ.
    fn us(&self, j: usize) -> DMatrix<f64> {
        let t = &self.mu * self.r(j);
        match &self.target_offset {
            Some(off) => t + off.rows(self.n, self.m),
            None => t,
        }
    }

    /// A predicted output's θ part `mm` plus the REFERENCE §5 output offset.
    fn with_y_offset(&self, mm: DMatrix<f64>) -> DMatrix<f64> {
        match &self.offset_y {
            Some(oy) => mm + oy,
            None => mm,
        }
    }
}

/// [`build`] in the plain (`prestabilise = false`) or the pre-stabilised basis.
pub fn build_with(problem: &Problem, prestabilise: bool) -> Result<ParametricQp, QpError> {
    // REFERENCE §6: θ_s joins the decision variables after the inputs (pre-stabilised
    // or not: u_j = K x_j + v_j does not involve θ_s, whose columns are padded).
    let trk_data = match problem.tracking() {
        Some(cfg) => Some(tracking::tracking_data(problem, cfg)?),
        None => None,
    };
    let n = problem.nx();
    let m = problem.nu();
    let p = problem.ny();
    let (nd, nv) = (problem.nd(), problem.nv());
    let big_n = problem.horizon;
    let nu = m * big_n;
    let n_state = n + nd + nv;
    let ntheta = n_state + m + p * (big_n + 1);

    let a = &problem.a;
    let b = &problem.b;
    let sel = Selectors::new(problem, ntheta);
    let ns = trk_data.as_ref().map_or(0, |t| t.ns);
    let nuc = nu + ns;
    let trk = trk_data
        .as_ref()
        .map(|t| tracking::TrackSel::new(problem, t, nu, ntheta));
    // Targets: θ maps, plus a z map (θ_s) with tracking: the deviation maps `dx`, `du`.
    let xs_sel = |j: usize| match &trk {
        Some(t) => t.mx.clone(),
        None => sel.xs(j),
    };
    let us_sel = |j: usize| match &trk {
        Some(t) => t.mu.clone(),
        None => sel.us(j),
    };
    let dx = |l: &DMatrix<f64>| match &trk {
        Some(t) => l - &t.lx,
        None => l.clone(),
    };
    let du = |l: &DMatrix<f64>| match &trk {
        Some(t) => l - &t.lu,
        None => l.clone(),
    };
    let uprev_sel = sel.uprev.clone();

    // Condensed prediction x_j = px[j] θ + gx[j] z, inputs u_j = su[j] z + pu[j] θ.
    let mut pred = prestab::predict(
        a,
        b,
        prestabilise.then_some(&problem.k_lqr),
        big_n,
        ntheta,
        sel.offset_x.as_ref(),
    );
    if ns > 0 {
        tracking::pad_prediction(&mut pred, ns);
    }
    let (px, gx) = (&pred.px, &pred.gx);
    let su = |j: usize| pred.su[j].clone();
    let pu = |j: usize| pred.pu[j].clone();

    // ---- Cost ----
    let mut h = DMatrix::zeros(nuc, nuc);
    let mut f = DMatrix::zeros(nuc, ntheta);
    let mut cost_theta = DMatrix::zeros(ntheta, ntheta);
    for j in 0..big_n {
        let ex_m = &px[j] - xs_sel(j);
        add_quad(
            &mut h,
            &mut f,
            &mut cost_theta,
            &dx(&gx[j]),
            &ex_m,
            &problem.q,
        );
        let eu_m = pu(j) - us_sel(j);
        add_quad(
            &mut h,
            &mut f,
            &mut cost_theta,
            &du(&su(j)),
            &eu_m,
            &problem.r,
        );
        if j == 0 {
            let du_m = -&uprev_sel;
            add_quad(&mut h, &mut f, &mut cost_theta, &su(0), &du_m, &problem.s);
        } else {
            let du_l = su(j) - su(j - 1);
            let du_m = pu(j) - pu(j - 1);
            add_quad(&mut h, &mut f, &mut cost_theta, &du_l, &du_m, &problem.s);
        }
    }
    let en_m = &px[big_n] - xs_sel(big_n);
    add_quad(
        &mut h,
        &mut f,
        &mut cost_theta,
        &dx(&gx[big_n]),
        &en_m,
        &problem.p,
    );
    // REFERENCE §6: the offset cost (ys - r(k))' T (ys - r(k)).
    if let (Some(t), Some(d)) = (&trk, &trk_data) {
        let m_off = &t.my - sel.r(0);
        add_quad(
            &mut h,
            &mut f,
            &mut cost_theta,
            &t.ly,
            &m_off,
            &d.offset_weight,
        );
    }

    // ---- Constraints ----
    let cons = &problem.constraints;
    let soft_x = cons.soft.x;
    let soft_y = cons.soft.y;
    let mut rows: Vec<RowBuild> = Vec::new();
    if let Some(ub) = &cons.u {
        for j in 0..big_n {
            push_bounds(
                &mut rows,
                &su(j),
                &pu(j),
                ub,
                None,
                |i| RowKind::UMin { stage: j, i },
                |i| RowKind::UMax { stage: j, i },
            );
        }
    }
    if let Some(db) = &cons.du {
        for j in 0..big_n {
            let (l, mm) = if j == 0 {
                (su(0), -&uprev_sel)
            } else {
                (su(j) - su(j - 1), pu(j) - pu(j - 1))
            };
            push_bounds(
                &mut rows,
                &l,
                &mm,
                db,
                None,
                |i| RowKind::DuMin { stage: j, i },
                |i| RowKind::DuMax { stage: j, i },
            );
        }
    }
    if let Some(xb) = &cons.x {
        for j in 1..=big_n {
            push_bounds(
                &mut rows,
                &gx[j],
                &px[j],
                xb,
                soft_x,
                |i| RowKind::XMin { stage: j, i },
                |i| RowKind::XMax { stage: j, i },
            );
        }
    }
    if let Some(poly) = &cons.x_poly {
        for j in 1..=big_n {
            push_upper(
                &mut rows,
                &(&poly.p * &gx[j]),
                &(&poly.p * &px[j]),
                &poly.q,
                soft_x,
                |i| RowKind::XPoly { stage: j, i },
            );
        }
    }
    if let Some(yb) = &cons.y {
        for j in 1..=big_n {
            let (l, mm) = if j < big_n {
                (
                    &problem.c * &gx[j] + &problem.d * su(j),
                    &problem.c * &px[j] + &problem.d * pu(j),
                )
            } else {
                (&problem.c * &gx[j], &problem.c * &px[j])
            };
            let mm = sel.with_y_offset(mm);
            push_bounds(
                &mut rows,
                &l,
                &mm,
                yb,
                soft_y,
                |i| RowKind::YMin { stage: j, i },
                |i| RowKind::YMax { stage: j, i },
            );
        }
    }

    let mut g_eq = DMatrix::zeros(0, nuc);
    let mut w_eq = DVector::zeros(0);
    let mut e_eq = DMatrix::zeros(0, ntheta);
    let mut rows_eq = Vec::new();
    let mut inv_set = None;
    match &cons.terminal {
        Terminal::None => {}
        Terminal::Equality => {
            // x_N - xs_N = gx z + (px - xs_sel) θ = 0.
            g_eq = gx[big_n].clone();
            w_eq = DVector::zeros(n);
            e_eq = -(&px[big_n] - xs_sel(big_n));
            rows_eq = (0..n).map(|i| RowKind::TermEq { i }).collect();
        }
        Terminal::Polyhedron(poly) => {
            push_upper(
                &mut rows,
                &(&poly.p * &gx[big_n]),
                &(&poly.p * &px[big_n]),
                &poly.q,
                None,
                |i| RowKind::TermPoly { i },
            );
        }
        Terminal::Invariant => {
            let set = invariant_set(problem)?;
            let hm = &set.rows;
            let l = hm * &gx[big_n];
            let mut mm = hm * &en_m + &set.shift_x * xs_sel(big_n) + &set.shift_u * us_sel(big_n);
            if let Some(oy) = &sel.offset_y {
                mm += &set.shift_o * oy;
            }
            push_upper(&mut rows, &l, &mm, &set.rhs, None, |i| RowKind::TermInv {
                i,
            });
            if let (Some(db), true) = (&cons.du, big_n >= 1) {
                let k = &problem.k_lqr;
                let l = k * &gx[big_n] - su(big_n - 1);
                let mm = us_sel(big_n) + k * &en_m - pu(big_n - 1);
                push_bounds(
                    &mut rows,
                    &l,
                    &mm,
                    db,
                    None,
                    |i| RowKind::TermDuMin { i },
                    |i| RowKind::TermDuMax { i },
                );
            }
            inv_set = Some(set);
        }
        Terminal::Tracking(_) => {
            if let (Some(t), Some(d), true) = (&trk, &trk_data, big_n >= 1) {
                let eq = tracking::push_terminal(
                    &mut rows,
                    problem,
                    d,
                    t,
                    &gx[big_n],
                    &px[big_n],
                    &su(big_n - 1),
                    &pu(big_n - 1),
                );
                if let Some((ge, we, ee, re)) = eq {
                    (g_eq, w_eq, e_eq, rows_eq) = (ge, we, ee, re);
                }
            }
        }
    }

    // ---- Slacks and assembly ----
    let soft_rows: Vec<usize> = rows
        .iter()
        .enumerate()
        .filter(|(_, r)| r.soft.is_some())
        .map(|(i, _)| i)
        .collect();
    let nslack = soft_rows.len();
    let nz = nuc + nslack;
    let nc = rows.len() + nslack;
    let mut g = DMatrix::zeros(nc, nz);
    let mut w = DVector::zeros(nc);
    let mut e = DMatrix::zeros(nc, ntheta);
    let mut kinds = Vec::with_capacity(nc);
    let mut row_slack = vec![None; nc];
    let mut hz = DMatrix::zeros(nz, nz);
    hz.view_mut((0, 0), (nuc, nuc)).copy_from(&h);
    let mut f0 = DVector::zeros(nz);
    let mut fz = DMatrix::zeros(nz, ntheta);
    fz.view_mut((0, 0), (nuc, ntheta)).copy_from(&f);
    for (r, row) in rows.iter().enumerate() {
        g.view_mut((r, 0), (1, nuc)).copy_from(&row.g.transpose());
        e.view_mut((r, 0), (1, ntheta))
            .copy_from(&row.e.transpose());
        w[r] = row.w;
        kinds.push(row.kind);
    }
    for (s, &r) in soft_rows.iter().enumerate() {
        let rho = rows[r].soft.unwrap_or(0.0);
        g[(r, nuc + s)] = -1.0;
        row_slack[r] = Some(s);
        let rr = rows.len() + s;
        g[(rr, nuc + s)] = -1.0;
        kinds.push(RowKind::SlackNonneg { slack: s });
        hz[(nuc + s, nuc + s)] = SLACK_QUAD_REL * rho;
        f0[nuc + s] = rho;
    }
    // Exact symmetrisation.
    let hz = (&hz + hz.transpose()) * 0.5;
    let cost_theta = (&cost_theta + cost_theta.transpose()) * 0.5;
    if hz.clone().cholesky().is_none() {
        return Err(QpError::HessianNotPositiveDefinite);
    }
    let g_eq_z = {
        let mut ge = DMatrix::zeros(g_eq.nrows(), nz);
        ge.view_mut((0, 0), (g_eq.nrows(), nuc)).copy_from(&g_eq);
        ge
    };

    let inf_vec = |v: f64| DVector::from_element(m, v);
    let (u_min, u_max) = match &cons.u {
        Some(bd) => (bd.min.clone(), bd.max.clone()),
        None => (inf_vec(f64::NEG_INFINITY), inf_vec(f64::INFINITY)),
    };
    let (du_min, du_max) = match &cons.du {
        Some(bd) => (bd.min.clone(), bd.max.clone()),
        None => (inf_vec(f64::NEG_INFINITY), inf_vec(f64::INFINITY)),
    };

    Ok(ParametricQp {
        n,
        m,
        p,
        nd,
        nv,
        horizon: big_n,
        nz,
        nu_vars: nu,
        nslack,
        ntheta,
        h: hz,
        f0,
        f: fz,
        cost_theta,
        g,
        w,
        e,
        rows: kinds,
        row_slack,
        g_eq: g_eq_z,
        w_eq,
        e_eq,
        rows_eq,
        u_min,
        u_max,
        du_min,
        du_max,
        invariant: inv_set,
        u_map: prestabilise.then(|| prestab::input_map(&pred, nz, ntheta)),
        tracking: trk_data,
    })
}

/// The REFERENCE §2 cost of the input sequence `u_sequence = (u_0, ..., u_{N-1})` at θ,
/// evaluated stage by stage by simulating the model (a reference for tests; slacks
/// are not part of it). Returns NaN when a length does not fit.
pub fn stage_cost_bruteforce(
    problem: &Problem,
    theta: &DVector<f64>,
    u_sequence: &DVector<f64>,
) -> f64 {
    let n = problem.nx();
    let m = problem.nu();
    let p = problem.ny();
    let (nd, nv) = (problem.nd(), problem.nv());
    let ns = n + nd + nv;
    let big_n = problem.horizon;
    if theta.len() != ns + m + p * (big_n + 1) || u_sequence.len() < m * big_n {
        return f64::NAN;
    }
    let d = theta.rows(n, nd).into_owned();
    let v = theta.rows(n + nd, nv).into_owned();
    let x_offset = problem.bd() * &d + problem.bv() * &v;
    let y_offset = problem.cd() * &d + problem.dv() * &v;
    let target = |j: usize| {
        let blk = if problem.preview() { j } else { 0 };
        let r = theta.rows(ns + m + p * blk, p).into_owned();
        let t = if nd + nv == 0 {
            &problem.ssto_map * r
        } else {
            let mut rhs = DVector::zeros(n + p);
            rhs.rows_mut(0, n).copy_from(&x_offset);
            rhs.rows_mut(n, p).copy_from(&(r - &y_offset));
            &problem.ssto_full * rhs
        };
        (t.rows(0, n).into_owned(), t.rows(n, m).into_owned())
    };
    let mut x = theta.rows(0, n).into_owned();
    let mut u_last = theta.rows(ns, m).into_owned();
    let mut cost = 0.0;
    for j in 0..big_n {
        let (xs, us) = target(j);
        let u = u_sequence.rows(j * m, m).into_owned();
        let ex = &x - xs;
        let eu = &u - us;
        let du = &u - &u_last;
        cost +=
            ex.dot(&(&problem.q * &ex)) + eu.dot(&(&problem.r * &eu)) + du.dot(&(&problem.s * &du));
        x = &problem.a * x + &problem.b * &u + &x_offset;
        u_last = u;
    }
    let (xs, _) = target(big_n);
    let ex = &x - xs;
    cost + ex.dot(&(&problem.p * &ex))
}

#[cfg(test)]
mod tests {
    use super::testutil::*;
    use super::*;

    #[test]
    fn condensed_cost_matches_bruteforce() {
        let mut rng = Rng::new(7);
        for seed in 0..12 {
            let n = 1 + seed % 3;
            let m = 1 + (seed / 3) % 2;
            let p = 1 + seed % 2;
            let horizon = 1 + seed % 4;
            let preview = seed % 2 == 0;
            let pb = random_problem(&mut rng, n, m, p, horizon, true, true, preview);
            let qp = build(&pb).expect("build");
            assert_eq!(qp.ntheta, n + m + p * (horizon + 1));
            let h_sym = (&qp.h - qp.h.transpose()).abs().max();
            assert_eq!(h_sym, 0.0);
            for _ in 0..5 {
                let theta = rng.vector(qp.ntheta, 2.0);
                let z = rng.vector(qp.nz, 2.0);
                let brute = stage_cost_bruteforce(&pb, &theta, &qp.inputs(&z, &theta));
                let cond = qp.objective(&z, &theta);
                assert!(
                    (brute - cond).abs() <= 1e-9 * (1.0 + brute.abs()),
                    "seed {seed}: {brute} vs {cond}"
                );
            }
        }
    }

    /// With REFERENCE §5's d̂ and v in θ: the condensed cost is the stage-by-stage cost of
    /// the model with the offsets held, and every output row is `C x_j + D u_j + Cd d̂
    /// + Dv v` against its bound.
    #[test]
    fn disturbances_enter_prediction_targets_and_outputs() {
        let mut rng = Rng::new(17);
        for seed in 0..10 {
            let (n, m, p) = (1 + seed % 3, 1 + seed % 2, 1 + (seed / 2) % 2);
            let horizon = 2 + seed % 3;
            let mut pb = random_problem(&mut rng, n, m, p, horizon, true, true, seed % 2 == 0);
            add_disturbances(&mut pb, &mut rng, 1 + seed % 2, seed % 3);
            pb.constraints.y = Some(bounds(&vec![-2.0; p], &vec![2.0; p]));
            let qp = build(&pb).expect("build");
            let (nd, nv) = (pb.nd(), pb.nv());
            assert_eq!((qp.nd, qp.nv), (nd, nv));
            assert_eq!(qp.ntheta, n + nd + nv + m + p * (horizon + 1));
            for _ in 0..5 {
                let theta = rng.vector(qp.ntheta, 2.0);
                let z = rng.vector(qp.nz, 2.0);
                let u = qp.inputs(&z, &theta);
                let brute = stage_cost_bruteforce(&pb, &theta, &u);
                let cond = qp.objective(&z, &theta);
                assert!(
                    (brute - cond).abs() <= 1e-9 * (1.0 + brute.abs()),
                    "seed {seed}: {brute} vs {cond}"
                );
                // Simulate the outputs and compare with the y rows.
                let d = theta.rows(n, nd).into_owned();
                let v = theta.rows(n + nd, nv).into_owned();
                let mut x = theta.rows(0, n).into_owned();
                let rhs = qp.rhs(&theta);
                let gz = &qp.g * &z;
                for j in 0..=horizon {
                    let y = if j < horizon {
                        &pb.c * &x + &pb.d * u.rows(j * m, m) + pb.cd() * &d + pb.dv() * &v
                    } else {
                        &pb.c * &x + pb.cd() * &d + pb.dv() * &v
                    };
                    for (r, kind) in qp.rows.iter().enumerate() {
                        if let RowKind::YMax { stage, i } = kind
                            && *stage == j
                        {
                            let got = gz[r] - rhs[r];
                            let want = y[*i] - 2.0;
                            assert!((got - want).abs() <= 1e-9, "y row {kind}");
                        }
                    }
                    if j < horizon {
                        x = &pb.a * &x + &pb.b * u.rows(j * m, m) + pb.bd() * &d + pb.bv() * &v;
                    }
                }
            }
        }
    }

    #[test]
    fn no_preview_ignores_future_references() {
        let mut rng = Rng::new(3);
        let pb = random_problem(&mut rng, 2, 1, 1, 4, true, true, false);
        let qp = build(&pb).expect("build");
        let later = qp.n + qp.m + qp.p;
        assert!(
            qp.f.columns(later, qp.ntheta - later)
                .iter()
                .all(|v| *v == 0.0)
        );
    }

    #[test]
    fn row_layout_and_dropping() {
        let mut pb = double_integrator(5);
        pb.constraints.u = Some(bounds(&[-1.0], &[f64::INFINITY]));
        pb.constraints.x = Some(bounds(&[f64::NEG_INFINITY, -2.0], &[f64::INFINITY, 2.0]));
        pb.constraints.soft.x = Some(100.0);
        let qp = build(&pb).expect("build");
        // 5 u-min rows, 2 x rows per stage 1..5, one slack per soft row.
        let nu_rows = qp.rows.iter().filter(|r| r.is_input_bound()).count();
        assert_eq!(nu_rows, 5);
        assert_eq!(qp.nslack, 10);
        assert_eq!(qp.n_ineq(), 5 + 10 + 10);
        for (r, kind) in qp.rows.iter().enumerate() {
            if let RowKind::UMin { stage, i } = kind {
                let col = stage * qp.m + i;
                for c in 0..qp.nz {
                    assert_eq!(qp.g[(r, c)], if c == col { -1.0 } else { 0.0 });
                }
                assert!(qp.e.row(r).iter().all(|v| *v == 0.0));
            }
        }
        assert_eq!(qp.f0.rows(qp.nu_vars, qp.nslack).min(), 100.0);
    }
}
