//! The validated problem: what the front end hands to everything downstream.
//!
//! A [`Problem`] is the spec after parsing, shape checks, shorthand expansion,
//! zero-order-hold discretisation and the theory checks of REFERENCE §1–2. Every matrix
//! has the dimensions the spec promises, every number is finite (bounds may be
//! infinite), and the model is discrete time. Nothing downstream re-validates.

use nalgebra::{DMatrix, DVector};

/// Scalar type of the generated controller.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Scalar {
    /// 64-bit IEEE floats (`double`).
    F64,
    /// 32-bit IEEE floats (`float`).
    F32,
}

/// Lower and upper bounds of one constraint group; entries may be `±inf`.
#[derive(Debug, Clone, PartialEq)]
pub struct Bounds {
    /// Lower bounds (`-inf` where unbounded).
    pub min: DVector<f64>,
    /// Upper bounds (`+inf` where unbounded).
    pub max: DVector<f64>,
}

impl Bounds {
    /// True when every entry is infinite, so the group constrains nothing.
    pub fn is_void(&self) -> bool {
        self.min.iter().all(|v| v.is_infinite()) && self.max.iter().all(|v| v.is_infinite())
    }
}

/// The boxes of the `certify` key (REFERENCE §7): parameter ranges for `mpc-gen certify`
/// where the constraints leave a part of θ unbounded. Every group is optional; nothing
/// but `certify` reads them.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct CertifyBoxes {
    /// `certify.x`: the states (n).
    pub x: Option<Bounds>,
    /// `certify.u`: u(k-1) (m), where the input bounds leave it unbounded.
    pub u: Option<Bounds>,
    /// `certify.r`: every reference of the window (p).
    pub r: Option<Bounds>,
    /// `certify.d`: the estimated disturbance d̂ (nd, REFERENCE §5).
    pub d: Option<Bounds>,
    /// `certify.v`: the measured disturbance v (nv, REFERENCE §5).
    pub v: Option<Bounds>,
}

/// A polyhedron `{ v : P v <= q }`.
#[derive(Debug, Clone, PartialEq)]
pub struct Polyhedron {
    /// Row normals, one row per half-space.
    pub p: DMatrix<f64>,
    /// Right-hand sides.
    pub q: DVector<f64>,
}

/// The terminal constraint on `x_N`.
#[derive(Debug, Clone, PartialEq)]
pub enum Terminal {
    /// No terminal constraint.
    None,
    /// `x_N = xs_N`.
    Equality,
    /// `x_N - xs_N` in the maximal admissible invariant set of the LQR closed loop.
    Invariant,
    /// `P x_N <= q` on the absolute terminal state.
    Polyhedron(Polyhedron),
    /// MPC for tracking (REFERENCE §6): an artificial steady state θ_s among the decision
    /// variables, with its offset cost and terminal constraint.
    Tracking(Tracking),
}

/// The terminal constraint of `terminal: tracking` (`tracking.terminal`).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum TrackingTerminal {
    /// `(x_N - xs, θ_s)` in the maximal admissible invariant set for tracking (default).
    Invariant,
    /// `x_N = xs`.
    Equality,
}

/// The `tracking` block of REFERENCE §6 (with `constraints.terminal: tracking`).
#[derive(Debug, Clone, PartialEq)]
pub struct Tracking {
    /// Offset weight T (p × p), symmetric > 0.
    pub offset_weight: DMatrix<f64>,
    /// Contraction λ in (0, 1) of the admissible steady states.
    pub contraction: f64,
    /// The terminal constraint asked for.
    pub terminal: TrackingTerminal,
}

impl Tracking {
    /// Default offset weight `T = DEFAULT_OFFSET_WEIGHT · I`.
    pub const DEFAULT_OFFSET_WEIGHT: f64 = 100.0;
    /// Default contraction λ.
    pub const DEFAULT_CONTRACTION: f64 = 0.99;

    /// The defaults for p outputs: T = 100 I, λ = 0.99, the invariant terminal set.
    pub fn defaults(p: usize) -> Self {
        Tracking {
            offset_weight: DMatrix::identity(p, p) * Self::DEFAULT_OFFSET_WEIGHT,
            contraction: Self::DEFAULT_CONTRACTION,
            terminal: TrackingTerminal::Invariant,
        }
    }
}

/// Soft-constraint penalty weights; `None` means the group stays hard.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct Soft {
    /// Penalty weight of the state constraints (box and polyhedron).
    pub x: Option<f64>,
    /// Penalty weight of the output constraints.
    pub y: Option<f64>,
}

/// All constraint groups of REFERENCE §1 `constraints`.
#[derive(Debug, Clone, PartialEq)]
pub struct Constraints {
    /// Input bounds, at stages 0..N-1.
    pub u: Option<Bounds>,
    /// Input-move bounds `u(j) - u(j-1)`, at stages 0..N-1.
    pub du: Option<Bounds>,
    /// State box, at stages 1..N.
    pub x: Option<Bounds>,
    /// State polyhedron `P x <= q`, at stages 1..N.
    pub x_poly: Option<Polyhedron>,
    /// Output bounds on `C x + D u` at 1..N-1 and `C x_N` at N.
    pub y: Option<Bounds>,
    /// Terminal constraint.
    pub terminal: Terminal,
    /// Which groups are soft.
    pub soft: Soft,
}

/// How the reference moves between two trajectory points.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Interpolate {
    /// Hold each point until the next one starts.
    Step,
    /// Ramp linearly so that point i+1 is reached at its start step.
    Linear,
}

/// The reference trajectory of REFERENCE §1 `trajectory`.
#[derive(Debug, Clone, PartialEq)]
pub struct Trajectory {
    /// Setpoints for y, each of length p.
    pub points: Vec<DVector<f64>>,
    /// Step at which each point starts: 0 first, strictly increasing.
    pub starts: Vec<u64>,
    /// Step or linear interpolation.
    pub interpolate: Interpolate,
    /// Whether the controller sees the reference over the whole horizon.
    pub preview: bool,
}

impl Trajectory {
    /// The reference r(k) of REFERENCE §2.
    pub fn at(&self, k: u64) -> DVector<f64> {
        // Index of the last point whose start is <= k (starts[0] == 0).
        let i = self.starts.partition_point(|&s| s <= k).saturating_sub(1);
        let last = self.points.len() - 1;
        if i >= last {
            return self.points[last].clone();
        }
        match self.interpolate {
            Interpolate::Step => self.points[i].clone(),
            Interpolate::Linear => {
                let (s0, s1) = (self.starts[i] as f64, self.starts[i + 1] as f64);
                let f = (k as f64 - s0) / (s1 - s0);
                &self.points[i] + (&self.points[i + 1] - &self.points[i]) * f
            }
        }
    }
}

/// Which disturbance model the estimator augments the state with (REFERENCE §5).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum DisturbanceModel {
    /// `Bd = 0`, `Cd = I` (nd = p): a constant offset on every measured output.
    Output,
    /// `Bd = B`, `Cd = 0` (nd = m): a constant load on every input.
    Input,
    /// No disturbance state (nd = 0): a plain state estimator.
    None,
    /// `Bd`, `Cd` given in the spec.
    Explicit,
}

/// The steady-state Kalman filter of REFERENCE §5 on the augmented model `z = [x; d]`:
///
/// ```text
/// Aa = [[A, Bd], [0, I]],  Ba = [B; 0],  Bva = [Bv; 0],  Ca = [C, Cd]
/// z⁻(0) = [x0; 0],  z⁻(k) = Aa z(k-1) + Ba u(k-1) + Bva v(k-1)
/// z(k)  = z⁻(k) + L (y(k) - Ca z⁻(k) - Dv v(k))
/// ```
///
/// Validated: D = 0, Qn ≥ 0, Rn > 0, (Ca, Aa) detectable, and `pp` the stabilising
/// solution of the filter DARE, so `Aa - L Ca Aa` is stable.
#[derive(Debug, Clone, PartialEq)]
pub struct Estimator {
    /// The disturbance model the spec asked for.
    pub model: DisturbanceModel,
    /// Bd (n × nd), discrete time.
    pub bd: DMatrix<f64>,
    /// Cd (p × nd).
    pub cd: DMatrix<f64>,
    /// Process-noise covariance of [x; d] ((n + nd) × (n + nd)), symmetric ≥ 0.
    pub qn: DMatrix<f64>,
    /// Measurement-noise covariance (p × p), symmetric > 0.
    pub rn: DMatrix<f64>,
    /// The prediction of x before y(0) is seen (n); d's is 0.
    pub x0: DVector<f64>,
    /// The stabilising solution Pp of the filter DARE ((n + nd) × (n + nd)).
    pub pp: DMatrix<f64>,
    /// The filter gain L = Pp Ca' (Ca Pp Ca' + Rn)⁻¹ ((n + nd) × p).
    pub l: DMatrix<f64>,
}

impl Estimator {
    /// Number of disturbance states nd.
    pub fn nd(&self) -> usize {
        self.bd.ncols()
    }

    /// The augmented state matrix `Aa = [[A, Bd], [0, I]]` for the model's A.
    pub fn aa(&self, a: &DMatrix<f64>) -> DMatrix<f64> {
        let (n, nd) = (a.nrows(), self.nd());
        let mut aa = DMatrix::identity(n + nd, n + nd);
        aa.view_mut((0, 0), (n, n)).copy_from(a);
        aa.view_mut((0, n), (n, nd)).copy_from(&self.bd);
        aa
    }

    /// The augmented output matrix `Ca = [C, Cd]` for the model's C.
    pub fn ca(&self, c: &DMatrix<f64>) -> DMatrix<f64> {
        let (p, n, nd) = (c.nrows(), c.ncols(), self.nd());
        let mut ca = DMatrix::zeros(p, n + nd);
        ca.view_mut((0, 0), (p, n)).copy_from(c);
        ca.view_mut((0, n), (p, nd)).copy_from(&self.cd);
        ca
    }
}

/// Measured disturbances v(k) fed forward (REFERENCE §5 `measured_disturbance`).
#[derive(Debug, Clone, PartialEq)]
pub struct Measured {
    /// Bv (n × nv), discrete time.
    pub bv: DMatrix<f64>,
    /// Dv (p × nv).
    pub dv: DMatrix<f64>,
}

impl Measured {
    /// Number of measured disturbances nv.
    pub fn nv(&self) -> usize {
        self.bv.ncols()
    }
}

/// An unmeasured step disturbance of the simulated plant (REFERENCE §5
/// `simulation.disturbance`): zero before step `at`, `value` from it on.
#[derive(Debug, Clone, PartialEq)]
pub struct StepDisturbance {
    /// The first step at which the disturbance acts.
    pub at: u64,
    /// Its value (m values on the input, p on the output).
    pub value: DVector<f64>,
}

impl StepDisturbance {
    /// The disturbance at step k (zeros of `len` without one).
    pub fn at_step(step: &Option<StepDisturbance>, k: u64, len: usize) -> DVector<f64> {
        match step {
            Some(s) if k >= s.at && s.value.len() == len => s.value.clone(),
            _ => DVector::zeros(len),
        }
    }
}

/// The closed loop that `simulate` and `verify` run.
#[derive(Debug, Clone, PartialEq)]
pub struct Simulation {
    /// Initial state.
    pub x0: DVector<f64>,
    /// u(-1).
    pub u_prev: DVector<f64>,
    /// Number of steps.
    pub steps: usize,
    /// Plant A (discrete time, discretised like the model when continuous).
    pub plant_a: DMatrix<f64>,
    /// Plant B (discrete time).
    pub plant_b: DMatrix<f64>,
    /// Unmeasured step disturbance added to the plant's input (m values).
    pub input_disturbance: Option<StepDisturbance>,
    /// Unmeasured step disturbance added to the measured output (p values).
    pub output_disturbance: Option<StepDisturbance>,
    /// The measured disturbance signal v(k) (points of length nv, the reference rules of
    /// REFERENCE §2; `preview` is unused). Zeros without it.
    pub measured: Option<Trajectory>,
}

/// Code-generation options.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Codegen {
    /// Scalar type of the emitted controller.
    pub scalar: Scalar,
    /// Cap on QP iterations per step.
    pub max_iter: usize,
    /// Which baked tables the controller keeps (`codegen.footprint`).
    pub footprint: Footprint,
    /// How a warm-started step's iterations are bounded (`codegen.iteration_bound`).
    pub iteration_bound: IterationBound,
}

/// `codegen.iteration_bound` (REFERENCE §7).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum IterationBound {
    /// The cap `codegen.max_iter` alone (the default).
    #[default]
    Cap,
    /// The cold start is certified (`mpc-gen certify`) at generation; a warm solve that
    /// reaches the certified count C unsolved restarts cold: at most 2 C per step.
    Certified,
}

/// What the baked controller trades: speed for flash or flash for speed
/// (`codegen.footprint`, REFERENCE §1).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum Footprint {
    /// Every table that makes a step faster (the default): the Gram matrix of the
    /// constraint rows, the rhs map d(θ) precomputed, the full factor T.
    #[default]
    Fast,
    /// Only what a step needs: the constraint rows packed by their nonzero extent, the
    /// rhs recomputed from the constraint rows each step, the factor's input rows.
    Small,
}

/// A validated, discrete-time MPC problem (REFERENCE §2).
#[derive(Debug, Clone, PartialEq)]
pub struct Problem {
    /// Controller name, `[a-z][a-z0-9_]{0,62}`, not a keyword.
    pub name: String,
    /// Sample time in seconds, when the spec gives one.
    pub dt: Option<f64>,
    /// Whether A, B were given in continuous time (and discretised here).
    pub continuous: bool,
    /// Discrete-time A (n × n).
    pub a: DMatrix<f64>,
    /// Discrete-time B (n × m).
    pub b: DMatrix<f64>,
    /// C (p × n).
    pub c: DMatrix<f64>,
    /// D (p × m).
    pub d: DMatrix<f64>,
    /// State weight Q (n × n), symmetric ≥ 0.
    pub q: DMatrix<f64>,
    /// Input weight R (m × m), symmetric > 0.
    pub r: DMatrix<f64>,
    /// Input-move weight S (m × m), symmetric ≥ 0.
    pub s: DMatrix<f64>,
    /// Terminal weight in use (the DARE solution when `P: dare`).
    pub p: DMatrix<f64>,
    /// True when `p` is the DARE solution, false when the spec gave it.
    pub p_is_dare: bool,
    /// The LQR gain for (A, B, Q, R), u = K x (m × n), from the DARE solution
    /// (also when the spec gives P explicitly). Mode 2 of the dual-mode scheme.
    pub k_lqr: DMatrix<f64>,
    /// Steady-state target map: `[xs; us] = ssto_map · r` ((n + m) × p), exact
    /// where `[[I - A, -B], [C, D]]` is square and invertible, else the
    /// minimum-norm least-squares (pseudo-inverse) solution of REFERENCE §2.
    pub ssto_map: DMatrix<f64>,
    /// The full steady-state map: `[xs; us] = ssto_full · [e; r]` ((n + m) × (n + p))
    /// for `[[I - A, -B], [C, D]] [xs; us] = [e; r]`, by the rule of REFERENCE §2; its last p
    /// columns are `ssto_map`. With REFERENCE §5, `e = Bv v + Bd d̂` and `r - Dv v - Cd d̂`.
    pub ssto_full: DMatrix<f64>,
    /// Prediction horizon N ≥ 1.
    pub horizon: usize,
    /// Constraint groups.
    pub constraints: Constraints,
    /// Reference trajectory; `None` means r = 0.
    pub trajectory: Option<Trajectory>,
    /// The output-feedback estimator (REFERENCE §5); `None`: the controller is given x(k).
    pub estimator: Option<Estimator>,
    /// Measured disturbances fed forward (REFERENCE §5); `None`: nv = 0.
    pub measured: Option<Measured>,
    /// The closed loop to simulate.
    pub simulation: Simulation,
    /// Code-generation options.
    pub codegen: Codegen,
    /// The data files the spec read (REFERENCE §1 `trajectory.file`): their contents are
    /// part of the controller, so a build that embeds it depends on them.
    pub data_files: Vec<crate::spec::datafile::DataFile>,
    /// Names and units of the states, inputs and outputs (REFERENCE §1 `names`, `units`):
    /// for `check`, the figures and the comments of the emitted code only.
    pub labels: Labels,
    /// The parameter boxes of `mpc-gen certify` (`certify`; empty without it).
    pub certify: CertifyBoxes,
}

/// The name and unit of one state, input or output; empty when the spec gives none.
/// Validated text (REFERENCE §1 `names`): no control or invisible format characters, at
/// most [`Label::MAX_CHARS`] characters. Emitters still pass it through their own
/// comment sanitiser.
#[derive(Debug, Clone, Default, PartialEq, Eq)]
pub struct Label {
    /// The name, e.g. `speed`.
    pub name: String,
    /// The unit, e.g. `m/s`.
    pub unit: String,
}

impl Label {
    /// Longest name or unit, in characters.
    pub const MAX_CHARS: usize = 40;

    /// ` speed [m/s]`, ` speed`, ` [m/s]` or empty: what follows the symbol.
    pub fn suffix(&self) -> String {
        match (self.name.is_empty(), self.unit.is_empty()) {
            (true, true) => String::new(),
            (false, true) => format!(" {}", self.name),
            (true, false) => format!(" [{}]", self.unit),
            (false, false) => format!(" {} [{}]", self.name, self.unit),
        }
    }
}

/// Names and units of the signals (REFERENCE §1 `names`, `units`). Each list is empty
/// when the spec names none of that group, else one entry per signal.
#[derive(Debug, Clone, Default, PartialEq, Eq)]
pub struct Labels {
    /// One per state.
    pub x: Vec<Label>,
    /// One per input.
    pub u: Vec<Label>,
    /// One per output.
    pub y: Vec<Label>,
}

impl Labels {
    /// The group of the symbol `x`, `u` or `y` (empty for any other).
    pub fn group(&self, sym: &str) -> &[Label] {
        match sym {
            "x" => &self.x,
            "u" => &self.u,
            "y" => &self.y,
            _ => &[],
        }
    }

    /// Signal `i` of the group `sym` (`x`, `u`, `y`), when the spec labels it.
    pub fn get(&self, sym: &str, i: usize) -> Option<&Label> {
        self.group(sym).get(i)
    }

    /// The name of signal `i`, when the spec gives one.
    pub fn name(&self, sym: &str, i: usize) -> Option<&str> {
        self.get(sym, i)
            .map(|l| l.name.as_str())
            .filter(|n| !n.is_empty())
    }

    /// The unit of signal `i`, when the spec gives one.
    pub fn unit(&self, sym: &str, i: usize) -> Option<&str> {
        self.get(sym, i)
            .map(|l| l.unit.as_str())
            .filter(|n| !n.is_empty())
    }

    /// `x0 speed [m/s]`: the symbol with the signal's name and unit, as given.
    pub fn text(&self, sym: &str, i: usize) -> String {
        let suffix = self.get(sym, i).map(Label::suffix).unwrap_or_default();
        format!("{sym}{i}{suffix}")
    }

    /// `u0 (thrust)`: the symbol, then the signal's name in parentheses when the spec
    /// gives one (`u0` otherwise). Every message of `check` (its warnings and errors, and
    /// so those of `mpc!` and the build-script API) names a signal this way.
    pub fn named(&self, sym: &str, i: usize) -> String {
        match self.name(sym, i) {
            Some(name) => format!("{sym}{i} ({name})"),
            None => format!("{sym}{i}"),
        }
    }

    /// Whether the spec labels nothing.
    pub fn is_empty(&self) -> bool {
        self.x.is_empty() && self.u.is_empty() && self.y.is_empty()
    }
}

impl Problem {
    /// Number of states n.
    pub fn nx(&self) -> usize {
        self.a.nrows()
    }
    /// Number of inputs m.
    pub fn nu(&self) -> usize {
        self.b.ncols()
    }
    /// Number of outputs p.
    pub fn ny(&self) -> usize {
        self.c.nrows()
    }
    /// Number of disturbance states nd (0 without an estimator).
    pub fn nd(&self) -> usize {
        self.estimator.as_ref().map_or(0, Estimator::nd)
    }
    /// Number of measured disturbances nv (0 without them).
    pub fn nv(&self) -> usize {
        self.measured.as_ref().map_or(0, Measured::nv)
    }
    /// Bd (n × nd; n × 0 without an estimator).
    pub fn bd(&self) -> DMatrix<f64> {
        match &self.estimator {
            Some(e) => e.bd.clone(),
            None => DMatrix::zeros(self.nx(), 0),
        }
    }
    /// Cd (p × nd; p × 0 without an estimator).
    pub fn cd(&self) -> DMatrix<f64> {
        match &self.estimator {
            Some(e) => e.cd.clone(),
            None => DMatrix::zeros(self.ny(), 0),
        }
    }
    /// Bv (n × nv; n × 0 without measured disturbances).
    pub fn bv(&self) -> DMatrix<f64> {
        match &self.measured {
            Some(v) => v.bv.clone(),
            None => DMatrix::zeros(self.nx(), 0),
        }
    }
    /// Dv (p × nv; p × 0 without measured disturbances).
    pub fn dv(&self) -> DMatrix<f64> {
        match &self.measured {
            Some(v) => v.dv.clone(),
            None => DMatrix::zeros(self.ny(), 0),
        }
    }
    /// The measured disturbance v(k) of the simulated loop (zeros without a signal).
    pub fn measured_at(&self, k: u64) -> DVector<f64> {
        match &self.simulation.measured {
            Some(t) if self.nv() > 0 => t.at(k),
            _ => DVector::zeros(self.nv()),
        }
    }
    /// Whether the controller uses the reference over the whole horizon.
    pub fn preview(&self) -> bool {
        self.trajectory.as_ref().is_none_or(|t| t.preview)
    }
    /// The `tracking` block when the terminal constraint is `tracking` (REFERENCE §6).
    pub fn tracking(&self) -> Option<&Tracking> {
        match &self.constraints.terminal {
            Terminal::Tracking(t) => Some(t),
            _ => None,
        }
    }
    /// The reference r(k) (zeros without a trajectory).
    pub fn reference_at(&self, k: u64) -> DVector<f64> {
        match &self.trajectory {
            Some(t) => t.at(k),
            None => DVector::zeros(self.ny()),
        }
    }
    /// The reference window r(k), ..., r(k+N), stacked (length p (N+1)).
    pub fn reference_window(&self, k: u64) -> DVector<f64> {
        let p = self.ny();
        let mut w = DVector::zeros(p * (self.horizon + 1));
        for j in 0..=self.horizon {
            let r = self.reference_at(k.saturating_add(j as u64));
            w.rows_mut(j * p, p).copy_from(&r);
        }
        w
    }
}
