//! The theory checks of REFERENCE §1–2: a [`RawSpec`] → a [`Problem`] and its [`Analysis`].
//!
//! Rejected (with an error naming the key): Q, S or P not symmetric positive
//! semidefinite, R not positive definite, (A, B) not stabilisable, (Q^{1/2}, A) not
//! detectable, a Riccati equation that cannot be solved to its tolerance. Reported
//! but accepted: controllability and observability ranks, detectability of (C, A),
//! least-squares steady-state targets, an initial state outside its constraints, a
//! setpoint whose target violates the input or state bounds.
//!
//! REFERENCE §5 adds the estimator and the measured disturbances: Bv and an explicit Bd are
//! discretised with the model; rejected are D ≠ 0 with an estimator, Qn not symmetric
//! ≥ 0, Rn not symmetric > 0, an augmented pair (Ca, Aa) that is not detectable and a
//! filter Riccati equation without a stabilising solution; `check` warns when nd < p.

use nalgebra::{Complex, DMatrix, DVector};

use super::error::{Loc, SpecError, Warning, num};
use super::schema::{RawDisturbance, RawEstimator, RawSpec};
use crate::analysis::{self, Definiteness, KalmanError, PbhReport, RankReport, Ssto};
use crate::problem::{DisturbanceModel, Estimator, Measured, Problem, Simulation};

/// Relative tolerance for "a target violates a bound": a target this close to the
/// bound (relative to max(1, |bound|)) counts as inside, so that a setpoint exactly
/// at a bound, computed with rounding, gives no warning.
pub const TARGET_BOUND_RTOL: f64 = 1e-9;
/// Relative residual above which a least-squares steady-state target does not
/// reproduce its setpoint (‖T z − [0; r]‖ / max(1, ‖r‖)): the output would settle
/// with an offset. 1e-9 sits well above the rounding of a pseudo-inverse of a
/// well-conditioned T (≈ 1e-15) and well below any offset a user would notice.
pub const TARGET_RESIDUAL_RTOL: f64 = 1e-9;

/// The steady-state target of one trajectory point.
#[derive(Debug, Clone)]
pub struct Target {
    /// The setpoint r.
    pub r: DVector<f64>,
    /// The target state xs.
    pub xs: DVector<f64>,
    /// The target input us.
    pub us: DVector<f64>,
    /// Relative residual ‖T [xs; us] − [0; r]‖ / max(1, ‖r‖): 0 when reachable exactly.
    pub residual: f64,
}

/// What the theory says about the estimator of REFERENCE §5 (`check` reports it).
#[derive(Debug, Clone)]
pub struct EstimatorAnalysis {
    /// The disturbance model in use.
    pub model: DisturbanceModel,
    /// Number of disturbance states nd.
    pub nd: usize,
    /// The filter gain L ((n + nd) × p).
    pub l: DMatrix<f64>,
    /// The stabilising solution Pp of the filter Riccati equation.
    pub pp: DMatrix<f64>,
    /// Eigenvalues of Aa - L Ca Aa, the estimation error's dynamics.
    pub eig_estimator: Vec<Complex<f64>>,
    /// Whether (Ca, Aa) is detectable (true for every accepted spec).
    pub augmented_detectable: bool,
    /// nd = p: with constant disturbances the closed loop settles without offset on
    /// every output (where the targets are exact).
    pub offset_free: bool,
    /// Relative residual of Pp in the filter Riccati equation.
    pub residual: f64,
    /// The method that solved it.
    pub method: &'static str,
}

impl EstimatorAnalysis {
    /// The largest modulus of the estimator's eigenvalues.
    pub fn spectral_radius(&self) -> f64 {
        self.eig_estimator
            .iter()
            .map(|l| l.norm())
            .fold(0.0, f64::max)
    }
}

/// What the theory says about a spec; what `mpc-gen check` reports.
#[derive(Debug, Clone)]
pub struct Analysis {
    /// Rank of the controllability matrix of (A, B).
    pub controllability: RankReport,
    /// Rank of the observability matrix of (C, A).
    pub observability: RankReport,
    /// PBH test of (A, B) on the modes with |λ| ≥ 1.
    pub stabilizable: PbhReport,
    /// PBH test of (C, A).
    pub detectable: PbhReport,
    /// PBH test of (Q^{1/2}, A), the pair the rejection rule uses.
    pub cost_detectable: PbhReport,
    /// Eigenvalues of the discrete-time A.
    pub eig_a: Vec<Complex<f64>>,
    /// Eigenvalues of A + B K, the LQR closed loop.
    pub eig_cl: Vec<Complex<f64>>,
    /// The DARE solution for (A, B, Q, R).
    pub p_dare: DMatrix<f64>,
    /// Relative residual of the DARE solution.
    pub dare_residual: f64,
    /// The method that solved the DARE.
    pub dare_method: &'static str,
    /// Receding-horizon gain u_0 = K_N x + K_N_uprev u(-1), unconstrained, r = 0.
    pub k_n: DMatrix<f64>,
    /// The u(-1) part of the receding-horizon law (zero without S).
    pub k_n_uprev: DMatrix<f64>,
    /// The steady-state target map and its properties.
    pub ssto: Ssto,
    /// The target of each trajectory point (of r = 0 without a trajectory).
    pub targets: Vec<Target>,
    /// The estimator (REFERENCE §5); `None` without one.
    pub estimator: Option<EstimatorAnalysis>,
    /// Warnings: legal but worth a look.
    pub warnings: Vec<Warning>,
    /// Where each key path was written in the spec (the schema's record), so that
    /// errors found after validation (the QP, the bake) still point at the text.
    pub locs: std::collections::BTreeMap<String, Loc>,
}

impl Analysis {
    /// The location of a key path (or its nearest recorded parent), when the spec
    /// wrote it.
    pub fn loc(&self, path: &str) -> Option<Loc> {
        let mut p = path;
        loop {
            if let Some(l) = self.locs.get(p) {
                return Some(*l);
            }
            match p.rfind(['.', '[']) {
                Some(i) => p = &p[..i],
                None => return None,
            }
        }
    }
}

fn definiteness_error(raw: &RawSpec, key: &str, d: Definiteness, need: &str) -> Option<SpecError> {
    match d {
        Definiteness::Ok => None,
        Definiteness::NotSymmetric { max_asym, i, j } => Some(SpecError::new(
            key,
            raw.loc(key),
            format!(
                "{key} is not symmetric: {key}[{i}][{j}] and {key}[{j}][{i}] differ by {max_asym:.3e}"
            ),
            format!("make {key} symmetric (copy the upper triangle into the lower one)"),
        )),
        Definiteness::Negative { min_eig } => Some(SpecError::new(
            key,
            raw.loc(key),
            format!("{key} is not {need}: it has the eigenvalue {min_eig:.6e}"),
            if need == "positive definite" {
                format!(
                    "{key} must be symmetric positive definite: make every eigenvalue > 0 (e.g. a diagonal with positive entries)"
                )
            } else {
                format!("{key} must be symmetric positive semidefinite: make every eigenvalue >= 0")
            },
        )),
    }
}

/// How far R may sit from the scale of the input's cost through the state, ‖B'QB‖,
/// before a failed Riccati equation is blamed on R: beyond 1e12 either way the
/// equation's terms differ by more than the digits the solver has to spare.
pub const R_SCALE_SPREAD: f64 = 1e12;

/// The error of a Riccati equation that could not be solved, at the key most likely
/// responsible: R when its scale is far from ‖B'QB‖ (a tiny R makes the gain
/// singular, a huge one makes the inputs worthless to the cost), else Q.
fn dare_error(raw: &RawSpec, b: &DMatrix<f64>, disc: &str, why: &str) -> SpecError {
    let eig = raw.r.clone().symmetric_eigenvalues();
    let (r_lo, r_hi) = (eig.min(), eig.max());
    let through = (b.transpose() * &raw.q * b).norm();
    let base = format!(
        "the discrete algebraic Riccati equation for (A, B, Q, R){disc} could not be solved: {why}"
    );
    if through > 0.0 && (r_lo < through / R_SCALE_SPREAD || r_hi > through * R_SCALE_SPREAD) {
        let side = if r_lo < through / R_SCALE_SPREAD {
            format!("R's smallest eigenvalue {} is tiny", num(r_lo))
        } else {
            format!("R's largest eigenvalue {} is huge", num(r_hi))
        };
        return SpecError::new(
            "R",
            raw.loc("R"),
            format!(
                "{base} ({side} next to the input's cost through the state, ‖B'QB‖ = {})",
                num(through)
            ),
            "scale R to within a few orders of magnitude of B'QB (e.g. R: 1.0 with Q: 1.0 and unit-sized B)",
        );
    }
    SpecError::new(
        "Q",
        raw.loc("Q"),
        base,
        "check the scaling of A, B, Q and R (entries spanning many orders of magnitude)",
    )
}

fn fmt_modes(modes: &[Complex<f64>]) -> String {
    let list: Vec<String> = modes.iter().map(|l| fmt_complex(*l)).collect();
    list.join(", ")
}

/// A complex number for messages: `0.9`, `1.02 ± 0.3i`.
pub fn fmt_complex(l: Complex<f64>) -> String {
    if l.im.abs() <= 1e-12 * l.re.abs().max(1.0) {
        fixed6(l.re)
    } else {
        let im = fixed6(l.im);
        let sign = if im.starts_with('-') { "" } else { "+" };
        format!("{}{sign}{im}i", fixed6(l.re))
    }
}

/// `x` with 6 decimals, or 6 significant digits in e-notation when it is huge or
/// tiny (never hundreds of digits).
fn fixed6(x: f64) -> String {
    let a = x.abs();
    if !x.is_finite() || a == 0.0 || (1e-5..1e15).contains(&a) {
        format!("{x:.6}")
    } else {
        format!("{x:.6e}")
    }
}

fn inside(v: f64, lo: f64, hi: f64) -> bool {
    v >= lo - TARGET_BOUND_RTOL * lo.abs().max(1.0)
        && v <= hi + TARGET_BOUND_RTOL * hi.abs().max(1.0)
}

/// Run the theory checks and build the problem.
pub fn validate(mut raw: RawSpec) -> Result<(Problem, Analysis), SpecError> {
    let (n, m, p) = (raw.a.nrows(), raw.b.ncols(), raw.c.nrows());
    let mut warnings = std::mem::take(&mut raw.warnings);

    // Discretise (zero-order hold) when the model is continuous.
    let dt = raw.dt;
    let Discrete {
        a,
        b,
        bv,
        bd: bd_explicit,
    } = discretise(&raw);
    let extra = bv.iter().chain(bd_explicit.iter());
    if !a
        .iter()
        .chain(b.iter())
        .chain(extra.flat_map(|m| m.iter()))
        .all(|v| v.is_finite())
    {
        return Err(SpecError::new(
            "A",
            raw.loc("A"),
            "the zero-order-hold discretisation of A and B overflows (exp(A dt) is not finite)",
            "check the units of A and dt: the continuous-time model is far too fast for this sample time",
        ));
    }
    let plant_a_c = raw.plant_a.clone().unwrap_or_else(|| raw.a.clone());
    let plant_b_c = raw.plant_b.clone().unwrap_or_else(|| raw.b.clone());
    let (plant_a, plant_b) = match (raw.continuous, dt) {
        (true, Some(dt)) if raw.plant_a.is_some() || raw.plant_b.is_some() => {
            analysis::zoh(&plant_a_c, &plant_b_c, dt)
        }
        _ if raw.plant_a.is_none() && raw.plant_b.is_none() => (a.clone(), b.clone()),
        _ => (plant_a_c, plant_b_c),
    };
    if !plant_a.iter().chain(plant_b.iter()).all(|v| v.is_finite()) {
        return Err(SpecError::new(
            "simulation.plant",
            raw.loc("simulation.plant"),
            "the discretised plant is not finite",
            "check the plant's A and B against dt",
        ));
    }

    // Weights.
    if let Some(e) = definiteness_error(
        &raw,
        "Q",
        analysis::check_psd(&raw.q),
        "positive semidefinite",
    ) {
        return Err(e);
    }
    if let Some(e) = definiteness_error(&raw, "R", analysis::check_pd(&raw.r), "positive definite")
    {
        return Err(e);
    }
    if let Some(e) = definiteness_error(
        &raw,
        "S",
        analysis::check_psd(&raw.s),
        "positive semidefinite",
    ) {
        return Err(e);
    }
    if let Some(pm) = &raw.p
        && let Some(e) =
            definiteness_error(&raw, "P", analysis::check_psd(pm), "positive semidefinite")
    {
        return Err(e);
    }

    // Structure.
    let controllability = analysis::controllability(&a, &b);
    let observability = analysis::observability(&raw.c, &a);
    let stabilizable = analysis::stabilizable(&a, &b);
    let detectable = analysis::detectable(&raw.c, &a);
    let q_half = analysis::psd_sqrt(&raw.q);
    let cost_detectable = analysis::detectable(&q_half, &a);
    let disc = if raw.continuous {
        " (of the zero-order-hold discretisation)"
    } else {
        ""
    };
    if !stabilizable.ok {
        return Err(SpecError::new(
            "B",
            raw.loc("B"),
            format!(
                "(A, B){disc} is not stabilisable: the mode(s) λ = {} with |λ| >= 1 cannot be moved by the inputs",
                fmt_modes(&stabilizable.failing)
            ),
            "add an input that acts on those modes (a column of B), or stabilise them in the model",
        ));
    }
    if !cost_detectable.ok {
        return Err(SpecError::new(
            "Q",
            raw.loc("Q"),
            format!(
                "(Q^1/2, A){disc} is not detectable: the mode(s) λ = {} with |λ| >= 1 are invisible to the cost, so the optimal control need not stabilise them",
                fmt_modes(&cost_detectable.failing)
            ),
            "put weight in Q on the states of those modes (make Q larger where it is zero)",
        ));
    }
    if !detectable.ok {
        warnings.push(Warning {
            path: "C".into(),
            loc: raw.loc("C"),
            message: format!(
                "(C, A) is not detectable: the mode(s) λ = {} with |λ| >= 1 cannot be seen in y (the controller needs the full state)",
                fmt_modes(&detectable.failing)
            ),
        });
    }

    // Riccati equation, gains.
    let dare = analysis::dare(&a, &b, &raw.q, &raw.r)
        .map_err(|e| dare_error(&raw, &b, disc, &e.to_string()))?;
    let (p_term, p_is_dare) = match &raw.p {
        Some(pm) => (pm.clone(), false),
        None => (dare.p.clone(), true),
    };
    let k_lqr = dare.k.clone();
    let (k_n, k_n_uprev) =
        analysis::horizon_gain(&a, &b, &raw.q, &raw.r, &raw.s, &p_term, raw.horizon);
    let eig_a = analysis::eigenvalues(&a);
    let eig_cl = analysis::eigenvalues(&(&a + &b * &k_lqr));

    // Steady-state targets.
    let ssto = analysis::ssto(&a, &b, &raw.c, &raw.d);
    if !ssto.exact {
        warnings.push(Warning {
            path: "C".into(),
            loc: raw.loc("C"),
            message: format!(
                "the steady-state target matrix [[I - A, -B], [C, D]] is {}×{} of rank {}: targets are minimum-norm least-squares solutions",
                ssto.rows, ssto.cols, ssto.rank
            ),
        });
    }
    let mut tmat = DMatrix::zeros(n + p, n + m);
    tmat.view_mut((0, 0), (n, n))
        .copy_from(&(DMatrix::identity(n, n) - &a));
    tmat.view_mut((0, n), (n, m)).copy_from(&(-&b));
    tmat.view_mut((n, 0), (p, n)).copy_from(&raw.c);
    tmat.view_mut((n, n), (p, m)).copy_from(&raw.d);
    let setpoints: Vec<DVector<f64>> = match &raw.trajectory {
        Some(t) => t.points.clone(),
        None => vec![DVector::zeros(p)],
    };
    let mut targets = Vec::with_capacity(setpoints.len().min(1000));
    for (i, r) in setpoints.iter().enumerate() {
        let z = &ssto.map * r;
        let xs = z.rows(0, n).into_owned();
        let us = z.rows(n, m).into_owned();
        let mut rhs = DVector::zeros(n + p);
        rhs.rows_mut(n, p).copy_from(r);
        let residual = (&tmat * &z - rhs).norm() / r.norm().max(1.0);
        let (path, pre) = super::datafile::point_site(&raw.files, "trajectory", i);
        if raw.trajectory.is_some() && i < 1000 {
            if residual > TARGET_RESIDUAL_RTOL {
                warnings.push(Warning {
                    path: path.clone(),
                    loc: raw.loc(&path),
                    message: format!(
                        "{pre}this setpoint has no exact steady state (relative residual {residual:.2e}): y will settle with an offset"
                    ),
                });
            }
            if let Some(ub) = &raw.constraints.u {
                for j in 0..m {
                    if !inside(us[j], ub.min[j], ub.max[j]) {
                        warnings.push(Warning {
                            path: path.clone(),
                            loc: raw.loc(&path),
                            message: format!(
                                "{pre}this setpoint cannot be held within the input bounds: its steady input {} = {} is outside [{}, {}]",
                                raw.labels.named("u", j), fixed6(us[j]), num(ub.min[j]), num(ub.max[j])
                            ),
                        });
                    }
                }
            }
            if let Some(xb) = &raw.constraints.x {
                for j in 0..n {
                    if !inside(xs[j], xb.min[j], xb.max[j]) {
                        warnings.push(Warning {
                            path: path.clone(),
                            loc: raw.loc(&path),
                            message: format!(
                                "{pre}this setpoint's steady state {} = {} is outside the state bounds [{}, {}]",
                                raw.labels.named("x", j), fixed6(xs[j]), num(xb.min[j]), num(xb.max[j])
                            ),
                        });
                    }
                }
            }
        }
        // The steady output against the hard output bounds, with a trajectory or
        // without (the regulation target r = 0): the output can never settle there,
        // and a loop that reaches the bound stays infeasible or pinned on it.
        if let Some(yb) = raw
            .constraints
            .y
            .as_ref()
            .filter(|_| raw.constraints.soft.y.is_none())
            && (raw.trajectory.is_none() || i < 1000)
        {
            let ys = &raw.c * &xs + &raw.d * &us;
            for j in 0..p {
                if inside(ys[j], yb.min[j], yb.max[j]) {
                    continue;
                }
                let (at, what) = match &raw.trajectory {
                    Some(_) => (path.clone(), format!("{pre}this setpoint's")),
                    None => {
                        let side = if ys[j] < yb.min[j] { "min" } else { "max" };
                        (
                            format!("constraints.y.{side}[{j}]"),
                            "the regulation target's (r = 0, no trajectory)".to_owned(),
                        )
                    }
                };
                warnings.push(Warning {
                    loc: raw.loc(&at),
                    path: at,
                    message: format!(
                        "{what} steady output {} = {} is outside the hard output bounds [{}, {}]: the output can never settle there, and steps at which the bound cannot be met fail (status -1); soften it (constraints.soft: {{y: 1.0e4}}) or move the setpoint inside",
                        raw.labels.named("y", j), fixed6(ys[j]), num(yb.min[j]), num(yb.max[j])
                    ),
                });
            }
        }
        targets.push(Target {
            r: r.clone(),
            xs,
            us,
            residual,
        });
    }
    if setpoints.len() > 1000 {
        targets.truncate(1000);
    }

    // The initial state and input against their constraints.
    let x0 = &raw.x0;
    if let Some(xb) = &raw.constraints.x {
        for j in 0..n {
            if !inside(x0[j], xb.min[j], xb.max[j]) {
                warnings.push(Warning {
                    path: format!("simulation.x0[{j}]"),
                    loc: raw.loc(&format!("simulation.x0[{j}]")),
                    message: format!(
                        "the initial state {} = {} violates its bounds [{}, {}] (the constraints apply from step 1 on)",
                        raw.labels.named("x", j), num(x0[j]), num(xb.min[j]), num(xb.max[j])
                    ),
                });
            }
        }
    }
    if let Some(poly) = &raw.constraints.x_poly {
        let v = &poly.p * x0;
        for i in 0..v.len() {
            if v[i] > poly.q[i] + TARGET_BOUND_RTOL * poly.q[i].abs().max(1.0) {
                warnings.push(Warning {
                    path: format!("constraints.x.P[{i}]"),
                    loc: raw.loc(&format!("constraints.x.P[{i}]")),
                    message: format!(
                        "the initial state violates this row of the state polyhedron: {} > {}",
                        fixed6(v[i]),
                        num(poly.q[i])
                    ),
                });
            }
        }
    }
    if let Some(ub) = &raw.constraints.u {
        for j in 0..m {
            if !inside(raw.u_prev[j], ub.min[j], ub.max[j]) {
                warnings.push(Warning {
                    path: format!("simulation.u_prev[{j}]"),
                    loc: raw.loc(&format!("simulation.u_prev[{j}]")),
                    message: format!(
                        "u(-1) of {} = {} is outside the input bounds [{}, {}]",
                        raw.labels.named("u", j),
                        num(raw.u_prev[j]),
                        num(ub.min[j]),
                        num(ub.max[j])
                    ),
                });
            }
        }
    }

    // REFERENCE §5: the estimator and the measured disturbances.
    let (estimator, estimator_analysis) = match &raw.estimator {
        Some(re) => {
            let (e, ea) = build_estimator(&raw, re, &a, &b, bd_explicit, &mut warnings)?;
            (Some(e), Some(ea))
        }
        None => (None, None),
    };
    let measured = match (&raw.measured, bv) {
        (Some(rm), Some(bv)) => Some(Measured {
            bv,
            dv: rm.dv.clone(),
        }),
        _ => None,
    };

    let problem = Problem {
        name: raw.name.clone(),
        dt,
        continuous: raw.continuous,
        a,
        b,
        c: raw.c.clone(),
        d: raw.d.clone(),
        q: raw.q.clone(),
        r: raw.r.clone(),
        s: raw.s.clone(),
        p: p_term,
        p_is_dare,
        k_lqr,
        ssto_map: ssto.map.clone(),
        ssto_full: ssto.full.clone(),
        horizon: raw.horizon,
        constraints: raw.constraints.clone(),
        trajectory: raw.trajectory.clone(),
        estimator,
        measured,
        simulation: Simulation {
            x0: raw.x0.clone(),
            u_prev: raw.u_prev.clone(),
            steps: raw.steps,
            plant_a,
            plant_b,
            input_disturbance: raw.input_disturbance.clone(),
            output_disturbance: raw.output_disturbance.clone(),
            measured: raw.measured_signal.clone(),
        },
        codegen: raw.codegen,
        data_files: raw.files.clone(),
        labels: raw.labels.clone(),
        certify: raw.certify.clone(),
    };
    let analysis = Analysis {
        controllability,
        observability,
        stabilizable,
        detectable,
        cost_detectable,
        eig_a,
        eig_cl,
        p_dare: dare.p,
        dare_residual: dare.residual,
        dare_method: dare.method,
        k_n,
        k_n_uprev,
        ssto,
        targets,
        estimator: estimator_analysis,
        warnings,
        locs: raw.locs.clone(),
    };
    check_tracking(&raw, &problem)?;
    // Valid but never solvable: values beyond the QP routine's range, empty polyhedra.
    crate::analysis::sanity::check(&problem, &raw.locs)?;
    Ok((problem, analysis))
}

/// REFERENCE §6: the offset weight T symmetric > 0, and some steady state of the model
/// strictly inside the constraints (an LP over the steady-state manifold), so that the
/// artificial steady state has somewhere to go.
fn check_tracking(raw: &RawSpec, problem: &Problem) -> Result<(), SpecError> {
    let Some(cfg) = problem.tracking() else {
        return Ok(());
    };
    if let Some(e) = definiteness_error(
        raw,
        "tracking.offset_weight",
        analysis::check_pd(&cfg.offset_weight),
        "positive definite",
    ) {
        return Err(e);
    }
    match crate::qp::tracking::admissible_centre(problem) {
        Ok(_) => Ok(()),
        Err(crate::qp::QpError::InvariantSetNoAdmissibleTarget) => Err(SpecError::new(
            "constraints.terminal",
            raw.loc("constraints.terminal"),
            "no steady state of the model lies strictly inside the constraints, so the artificial steady state of terminal: tracking has nowhere to go",
            "relax the x, u or y bounds so that the plant can rest somewhere strictly inside all of them",
        )),
        Err(e) => Err(SpecError::new(
            "constraints.terminal",
            raw.loc("constraints.terminal"),
            format!("the admissible steady states could not be computed: {e}"),
            "check the scaling of A, B and the bounds",
        )),
    }
}

/// The discrete-time model matrices that the spec's `continuous` flag affects.
struct Discrete {
    /// A (n × n).
    a: DMatrix<f64>,
    /// B (n × m).
    b: DMatrix<f64>,
    /// Bv of `measured_disturbance` (n × nv).
    bv: Option<DMatrix<f64>>,
    /// An explicit Bd of `estimator.disturbance` (n × nd).
    bd: Option<DMatrix<f64>>,
}

/// The discrete-time model: A, B, Bv from `measured_disturbance` and Bd from an
/// explicit `estimator.disturbance`. With `continuous: true` one zero-order hold of A
/// with `[B Bv Bd]` (REFERENCE §5); without Bv and an explicit Bd that is exactly the hold
/// of (A, B) alone, bit for bit.
fn discretise(raw: &RawSpec) -> Discrete {
    let bv = raw.measured.as_ref().map(|m| &m.bv);
    let bd = match raw.estimator.as_ref().map(|e| &e.disturbance) {
        Some(RawDisturbance::Explicit { bd, .. }) => Some(bd),
        _ => None,
    };
    let dt = match (raw.continuous, raw.dt) {
        (true, Some(dt)) => dt,
        _ => {
            return Discrete {
                a: raw.a.clone(),
                b: raw.b.clone(),
                bv: bv.cloned(),
                bd: bd.cloned(),
            };
        }
    };
    let mut blocks = vec![&raw.b];
    blocks.extend(bv);
    blocks.extend(bd);
    let (a, held) = analysis::zoh_blocks(&raw.a, &blocks, dt);
    let nan = |m: &DMatrix<f64>| DMatrix::from_element(m.nrows(), m.ncols(), f64::NAN);
    let mut held = held.into_iter();
    let b = held.next().unwrap_or_else(|| nan(&raw.b));
    let bv = bv.map(|m| held.next().unwrap_or_else(|| nan(m)));
    let bd = bd.map(|m| held.next().unwrap_or_else(|| nan(m)));
    Discrete { a, b, bv, bd }
}

/// The name of a disturbance model in messages.
fn model_name(model: DisturbanceModel) -> &'static str {
    match model {
        DisturbanceModel::Output => "output",
        DisturbanceModel::Input => "input",
        DisturbanceModel::None => "none",
        DisturbanceModel::Explicit => "explicit {Bd, Cd}",
    }
}

/// The estimator of REFERENCE §5: D = 0, Qn ≥ 0, Rn > 0, Bd and Cd of the disturbance model,
/// (Ca, Aa) detectable, the steady-state Kalman filter; warns when nd < p.
fn build_estimator(
    raw: &RawSpec,
    re: &RawEstimator,
    a: &DMatrix<f64>,
    b: &DMatrix<f64>,
    bd_explicit: Option<DMatrix<f64>>,
    warnings: &mut Vec<Warning>,
) -> Result<(Estimator, EstimatorAnalysis), SpecError> {
    let (n, m, p) = (a.nrows(), b.ncols(), raw.c.nrows());
    let disc = if raw.continuous {
        " (of the zero-order-hold discretisation)"
    } else {
        ""
    };
    if let Some(((i, j), v)) = (0..raw.d.nrows())
        .flat_map(|i| (0..raw.d.ncols()).map(move |j| (i, j)))
        .map(|ij| (ij, raw.d[ij]))
        .find(|(_, v)| *v != 0.0)
    {
        return Err(SpecError::new(
            "D",
            raw.loc("D"),
            format!(
                "an estimator needs D = 0, but D[{i}][{j}] = {}: the input would feed through to the measured output y(k), which the estimator reads before u(k) is chosen",
                num(v)
            ),
            "set D to zero (or remove it), or remove `estimator` to give the controller the state",
        ));
    }
    if let Some(e) = definiteness_error(
        raw,
        "estimator.Qn",
        analysis::check_psd(&re.qn),
        "positive semidefinite",
    ) {
        return Err(e);
    }
    if let Some(e) = definiteness_error(
        raw,
        "estimator.Rn",
        analysis::check_pd(&re.rn),
        "positive definite",
    ) {
        return Err(e);
    }
    let model = re.disturbance.model();
    let (bd, cd) = match &re.disturbance {
        RawDisturbance::Output => (DMatrix::zeros(n, p), DMatrix::identity(p, p)),
        RawDisturbance::Input => (b.clone(), DMatrix::zeros(p, m)),
        RawDisturbance::None => (DMatrix::zeros(n, 0), DMatrix::zeros(p, 0)),
        RawDisturbance::Explicit { bd, cd } => {
            (bd_explicit.unwrap_or_else(|| bd.clone()), cd.clone())
        }
    };
    let nd = bd.ncols();
    let mut est = Estimator {
        model,
        bd,
        cd,
        qn: re.qn.clone(),
        rn: re.rn.clone(),
        x0: re.x0.clone(),
        pp: DMatrix::zeros(n + nd, n + nd),
        l: DMatrix::zeros(n + nd, p),
    };
    let aa = est.aa(a);
    let ca = est.ca(&raw.c);
    let filter = analysis::kalman(&aa, &ca, &est.qn, &est.rn)
        .map_err(|e| kalman_error(raw, &est, (a, b), e, disc))?;
    est.pp = filter.pp.clone();
    est.l = filter.l.clone();
    if nd < p {
        warnings.push(Warning {
            path: "estimator.disturbance".into(),
            loc: raw.loc("estimator.disturbance"),
            message: format!(
                "the {} disturbance model has nd = {nd} disturbance state(s) for p = {p} output(s): zero offset is then not guaranteed on every output",
                model_name(model)
            ),
        });
    }
    let ea = EstimatorAnalysis {
        model,
        nd,
        l: filter.l,
        pp: filter.pp,
        eig_estimator: filter.eig_estimator,
        augmented_detectable: filter.augmented_detectable,
        offset_free: nd == p,
        residual: filter.residual,
        method: filter.method,
    };
    Ok((est, ea))
}

/// The spec error of a failed Kalman filter: which key, what fails, what to change
/// (`a`, `b` are the discrete-time model).
fn kalman_error(
    raw: &RawSpec,
    est: &Estimator,
    (a, b): (&DMatrix<f64>, &DMatrix<f64>),
    e: KalmanError,
    disc: &str,
) -> SpecError {
    let (n, nd, p) = (a.nrows(), est.nd(), raw.c.nrows());
    let model = model_name(est.model);
    match e {
        KalmanError::NotDetectable { failing } => {
            let plain = analysis::detectable(&raw.c, a);
            if !plain.ok {
                return SpecError::new(
                    "C",
                    raw.loc("C"),
                    format!(
                        "an estimator needs (C, A){disc} detectable, but the mode(s) λ = {} with |λ| >= 1 cannot be seen in y",
                        fmt_modes(&distinct(&plain.failing))
                    ),
                    "measure those modes (add rows to C), or remove `estimator` to give the controller the state",
                );
            }
            let rank = disturbance_rank(a, &est.bd, &raw.c, &est.cd);
            // Would the other standard model pass the rank test?
            let m = b.ncols();
            let input_ok =
                || m <= p && disturbance_rank(a, b, &raw.c, &DMatrix::zeros(p, m)) == n + m;
            let output_ok = || {
                disturbance_rank(a, &DMatrix::zeros(n, p), &raw.c, &DMatrix::identity(p, p))
                    == n + p
            };
            let why = match est.model {
                DisturbanceModel::Output => {
                    " (an output disturbance cannot be told apart from a mode of A at λ = 1, e.g. an integrating plant)"
                }
                DisturbanceModel::Input => {
                    " (an input disturbance cannot be told apart from the state when the plant has a zero at 1, e.g. it differentiates its input)"
                }
                _ => "",
            };
            let hint = match est.model {
                DisturbanceModel::Output if input_ok() => {
                    "write `disturbance: input` (a constant load on the inputs, which an integrating plant can tell apart), or give an explicit {Bd, Cd}".to_owned()
                }
                DisturbanceModel::Input if output_ok() => {
                    "write `disturbance: output` (a constant offset on the outputs), or give an explicit {Bd, Cd}".to_owned()
                }
                _ => format!(
                    "choose Bd and Cd so that [[A - I, Bd], [C, Cd]] has full column rank n + nd = {}",
                    n + nd
                ),
            };
            SpecError::new(
                "estimator.disturbance",
                raw.loc("estimator.disturbance"),
                format!(
                    "the augmented pair (Ca, Aa) of the {model} disturbance model{disc} is not detectable: the mode(s) λ = {} cannot be seen in y. With (C, A) detectable this needs rank [[A - I, Bd], [C, Cd]] = n + nd = {} (so nd <= p = {p}), but the rank is {rank}{why}",
                    fmt_modes(&distinct(&failing)),
                    n + nd
                ),
                hint,
            )
        }
        KalmanError::NoiseFree { modes } => {
            // Disturbance states whose row of Qn is zero, or negligible next to the
            // largest entry (at the PBH test's relative threshold).
            let floor = analysis::PBH_RTOL * est.qn.amax();
            let silent: Vec<usize> = (0..nd)
                .filter(|&i| est.qn.row(n + i).iter().all(|&v| v.abs() <= floor))
                .collect();
            let (detail, hint) = if silent.is_empty() {
                (
                    String::new(),
                    "give those modes process noise in Qn (e.g. a positive diagonal)".to_owned(),
                )
            } else {
                let names: Vec<String> = silent.iter().map(|i| format!("d{i}")).collect();
                let entries: Vec<String> = silent
                    .iter()
                    .map(|i| {
                        let v = est.qn[(n + i, n + i)];
                        if v == 0.0 {
                            format!("Qn[{}][{}] = 0", n + i, n + i)
                        } else {
                            format!("Qn[{}][{}] = {v:e}", n + i, n + i)
                        }
                    })
                    .collect();
                let amount = if silent.iter().all(|&i| est.qn[(n + i, n + i)] == 0.0) {
                    "no"
                } else {
                    "next to no"
                };
                (
                    format!(
                        " (Qn has {amount} noise on the disturbance state(s) {}: {})",
                        names.join(", "),
                        entries.join(", ")
                    ),
                    format!(
                        "give every disturbance state a positive Qn entry: {}",
                        suggest_qn(&est.qn, n, &silent)
                    ),
                )
            };
            SpecError::new(
                "estimator.Qn",
                raw.loc("estimator.Qn"),
                format!(
                    "the Kalman filter's Riccati equation has no stabilising solution: the mode(s) λ = {} of the augmented model lie on the unit circle and get no process noise from Qn{detail}, so the filter would never correct them",
                    fmt_modes(&distinct(&modes))
                ),
                hint,
            )
        }
        other => SpecError::new(
            "estimator",
            raw.loc("estimator"),
            format!(
                "the steady-state Kalman filter could not be computed (its Riccati equation is the control DARE for (A, B, Q, R) = (Aa', Ca', Qn, Rn)): {other}"
            ),
            "check the scaling of A, C, Qn and Rn (entries spanning many orders of magnitude)",
        ),
    }
}

/// A concrete Qn with positive noise on the `silent` disturbance states (a diagonal Qn
/// with its zeros at those states replaced by 1.0e-3), or which entries to raise.
fn suggest_qn(qn: &DMatrix<f64>, n: usize, silent: &[usize]) -> String {
    let diagonal = (0..qn.nrows()).all(|i| (0..qn.ncols()).all(|j| i == j || qn[(i, j)] == 0.0));
    if diagonal && qn.nrows() <= 12 {
        let mut d: Vec<f64> = qn.diagonal().iter().copied().collect();
        for &i in silent {
            if let Some(v) = d.get_mut(n + i) {
                *v = 1e-3;
            }
        }
        let items: Vec<String> = d.iter().map(|v| format!("{v:?}")).collect();
        format!("e.g. Qn: {{diag: [{}]}}", items.join(", "))
    } else {
        let entries: Vec<String> = silent
            .iter()
            .map(|i| format!("Qn[{}][{}]", n + i, n + i))
            .collect();
        format!("make {} positive (e.g. 1.0e-3)", entries.join(", "))
    }
}

/// rank [[A - I, Bd], [C, Cd]], the rank test of an augmented disturbance model (the
/// REFERENCE §2 rank threshold): n + nd iff the disturbance modes are observable.
fn disturbance_rank(
    a: &DMatrix<f64>,
    bd: &DMatrix<f64>,
    c: &DMatrix<f64>,
    cd: &DMatrix<f64>,
) -> usize {
    let (n, nd, p) = (a.nrows(), bd.ncols(), c.nrows());
    if bd.nrows() != n || cd.shape() != (p, nd) || c.ncols() != n {
        return 0;
    }
    let mut t = DMatrix::zeros(n + p, n + nd);
    t.view_mut((0, 0), (n, n))
        .copy_from(&(a - DMatrix::identity(n, n)));
    t.view_mut((0, n), (n, nd)).copy_from(bd);
    t.view_mut((n, 0), (p, n)).copy_from(c);
    t.view_mut((n, n), (p, nd)).copy_from(cd);
    analysis::numerical_rank(&t)
}

/// Modes for messages, each listed once (repeated eigenvalues agree to about 1e-6
/// relative after rounding; a Jordan block's copies scatter by ε^(1/k)).
fn distinct(modes: &[Complex<f64>]) -> Vec<Complex<f64>> {
    let mut out: Vec<Complex<f64>> = Vec::new();
    for &z in modes {
        if !out
            .iter()
            .any(|w| (w - z).norm() <= 1e-6 * w.norm().max(1.0))
        {
            out.push(z);
        }
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::problem::Interpolate;

    const PLANT: &str = "name: t
A: [[0.9, 0.1], [0.0, 0.8]]
B: [[0.0], [0.1]]
C: [[1.0, 0.0]]
Q: {diag: [1.0, 1.0]}
R: 1.0
N: 5
";

    fn load(text: &str) -> (Problem, Analysis) {
        crate::spec::load_bytes(text.as_bytes()).expect("a valid spec")
    }

    #[test]
    fn estimator_defaults() {
        let (pb, an) = load(&format!("{PLANT}estimator: {{}}\n"));
        let est = pb.estimator.as_ref().expect("an estimator");
        assert_eq!(est.model, DisturbanceModel::Output);
        assert_eq!((pb.nd(), pb.nv()), (1, 0));
        assert_eq!(est.qn, DMatrix::identity(3, 3));
        assert_eq!(est.rn, DMatrix::identity(1, 1));
        assert_eq!(est.x0, DVector::zeros(2));
        assert_eq!(est.cd, DMatrix::identity(1, 1));
        assert_eq!(est.bd, DMatrix::zeros(2, 1));
        let ea = an.estimator.as_ref().expect("analysed");
        assert!(ea.offset_free && ea.augmented_detectable);
        assert_eq!(ea.l, est.l);
        assert!(ea.spectral_radius() < 1.0);
        assert!(an.warnings.is_empty(), "{:?}", an.warnings);
        // Without §5 keys nothing of it is there.
        let (pb, an) = load(PLANT);
        assert!(pb.estimator.is_none() && pb.measured.is_none() && an.estimator.is_none());
        assert!(pb.simulation.measured.is_none());
    }

    #[test]
    fn fewer_disturbances_than_outputs_warns_at_the_key() {
        let (pb, an) = load(&format!("{PLANT}estimator:\n  disturbance: none\n"));
        assert_eq!(pb.nd(), 0);
        let w = an
            .warnings
            .iter()
            .find(|w| w.path == "estimator.disturbance")
            .expect("the nd < p warning");
        assert!(
            w.message
                .contains("zero offset is then not guaranteed on every output")
        );
        assert_eq!(w.loc.map(|l| l.line), Some(9));
        assert!(!an.estimator.as_ref().expect("analysed").offset_free);
    }

    #[test]
    fn continuous_model_discretises_bv_and_bd_with_b() {
        let cont = "name: t
dt: 0.2
continuous: true
A: [[-0.3, 1.0], [-2.0, -0.1]]
B: [[0.0], [1.0]]
C: [[1.0, 0.0]]
Q: {diag: [1.0, 1.0]}
R: 1.0
N: 5
";
        let (a_c, b_c) = (
            DMatrix::from_row_slice(2, 2, &[-0.3, 1.0, -2.0, -0.1]),
            DMatrix::from_row_slice(2, 1, &[0.0, 1.0]),
        );
        // Without §5 keys: exactly the hold of (A, B).
        let (pb, _) = load(cont);
        let (ad, bd) = analysis::zoh(&a_c, &b_c, 0.2);
        assert_eq!((&pb.a, &pb.b), (&ad, &bd));
        // An input disturbance uses the discretised B, bit for bit.
        let (pb, _) = load(&format!("{cont}estimator: {{disturbance: input}}\n"));
        assert_eq!((&pb.a, &pb.b), (&ad, &bd));
        assert_eq!(pb.bd(), pb.b);
        // Bv and an explicit Bd are held with the model.
        let (pb, _) = load(&format!(
            "{cont}estimator:\n  disturbance: {{Bd: [[1.0], [0.0]], Cd: [[0.0]]}}\nmeasured_disturbance:\n  B: [[0.5, 0.0], [0.0, 2.0]]\n  D: [[0.0, 0.1]]\n"
        ));
        let bv_c = DMatrix::from_row_slice(2, 2, &[0.5, 0.0, 0.0, 2.0]);
        let bd_c = DMatrix::from_row_slice(2, 1, &[1.0, 0.0]);
        let (_, bvd) = analysis::zoh(&a_c, &bv_c, 0.2);
        let (_, bdd) = analysis::zoh(&a_c, &bd_c, 0.2);
        assert!((&pb.a - &ad).norm() < 1e-14);
        assert!((&pb.b - &bd).norm() < 1e-14);
        assert!((pb.bv() - bvd).norm() < 1e-14);
        assert!((pb.bd() - bdd).norm() < 1e-14);
        assert_eq!(pb.dv(), DMatrix::from_row_slice(1, 2, &[0.0, 0.1]));
        assert_eq!(pb.cd(), DMatrix::zeros(1, 1));
        // The plant defaults to the (discretised) model.
        assert_eq!(pb.simulation.plant_b, pb.b);
    }

    #[test]
    fn simulation_disturbances_and_the_measured_signal() {
        let (pb, _) = load(&format!(
            "{PLANT}measured_disturbance:\n  B: [[0.0], [1.0]]\nsimulation:\n  disturbance:\n    input: {{at: 3, value: [0.5]}}\n    output: {{at: 0, value: 0.1}}\n  measured: {{points: [0.0, 2.0], times: [0, 4], interpolate: linear}}\n"
        ));
        let sim = &pb.simulation;
        let wu = sim.input_disturbance.as_ref().expect("input step");
        assert_eq!((wu.at, wu.value[0]), (3, 0.5));
        assert_eq!(
            sim.output_disturbance.as_ref().map(|w| w.value[0]),
            Some(0.1)
        );
        let v = sim.measured.as_ref().expect("a signal");
        assert_eq!(v.interpolate, Interpolate::Linear);
        assert!(!v.preview);
        assert_eq!(pb.measured_at(2)[0], 1.0);
        assert_eq!(pb.measured_at(9)[0], 2.0);
        assert_eq!(pb.dv(), DMatrix::zeros(1, 1));
    }

    #[test]
    fn estimator_errors_name_their_keys() {
        let cases = [
            (
                format!("{PLANT}estimator:\n  Qn: {{diag: [1.0, 1.0, 0.0]}}\n"),
                "estimator.Qn",
            ),
            (
                format!("{PLANT}estimator:\n  disturbance: input\n  Rn: -1.0\n"),
                "estimator.Rn",
            ),
            (
                PLANT.replace("A: [[0.9, 0.1], [0.0, 0.8]]", "A: [[1.0, 0.1], [0.0, 0.8]]")
                    + "estimator: {}\n",
                "estimator.disturbance",
            ),
        ];
        for (text, key) in cases {
            let e = crate::spec::load_bytes(text.as_bytes()).expect_err("rejected");
            assert_eq!(e.path, key, "{e}");
            assert!(e.loc.is_some(), "{e}");
        }
    }
}
