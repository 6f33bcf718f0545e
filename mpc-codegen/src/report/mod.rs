//! `mpc-gen check`: the readable report (REFERENCE §3), the closed-loop verdict and
//! its diagnosis; the JSON objects are in `report::json` (feature `json`).

use nalgebra::{Complex, DMatrix, DVector};
use std::fmt::Write as _;

use crate::bake::TargetEstimate;
use crate::problem::{DisturbanceModel, Footprint, Problem, Scalar, Terminal};
use crate::qp::ParametricQp;
use crate::spec::validate::fmt_complex;
use crate::spec::{Analysis, Warning};

/// `check --json`, `verify --json` and the error object (feature `json`, part of `cli`:
/// `mpc!` and build scripts print no JSON and build without serde_json).
#[cfg(feature = "json")]
mod json;
#[cfg(feature = "json")]
pub use json::{error_json, json, json_and_text, loop_json};

fn qp_cond(qp: &ParametricQp) -> f64 {
    let ev = qp.h.clone().symmetric_eigen().eigenvalues;
    let (lo, hi) = ev.iter().fold((f64::INFINITY, 0.0f64), |(lo, hi), &v| {
        (lo.min(v), hi.max(v))
    });
    if lo > 0.0 { hi / lo } else { f64::INFINITY }
}

/// The tracking lines of the readable report (REFERENCE §6).
fn tracking_text(o: &mut String, qp: &ParametricQp, labels: &crate::problem::Labels) {
    let Some(t) = &qp.tracking else {
        return;
    };
    let _ = writeln!(
        o,
        "  tracking: artificial steady state θ_s of dimension {} (z's entries {}..{}), contraction λ = {}",
        t.ns,
        qp.nu_vars,
        qp.nu_vars + t.ns,
        t.contraction
    );
    for (j, col) in t.basis.column_iter().enumerate() {
        let _ = writeln!(
            o,
            "    manifold basis column {j}: (xs, us) = {}",
            vec_str(&col.into_owned())
        );
    }
    let _ = writeln!(
        o,
        "    interior point w_c = {} (smallest relative slack {:.4}), {} contracted steady-state rows",
        vec_str(&t.centre),
        t.centre_slack,
        t.steady_rows.len()
    );
    match (&t.set, t.form) {
        (Some(s), _) => {
            let _ = writeln!(
                o,
                "    terminal: invariant set for tracking, t* = {}, {} rows (from {} base rows)",
                s.index,
                s.len(),
                s.base_rows
            );
        }
        (None, crate::qp::TrackingForm::EqualityFallback) => {
            let _ = writeln!(
                o,
                "    terminal: x_N = xs (the invariant set is not finitely determined within {} steps)",
                crate::qp::MAX_INVARIANT_INDEX
            );
        }
        (None, _) => {
            let _ = writeln!(o, "    terminal: x_N = xs (equality form)");
        }
    }
    for (i, (lo, hi)) in t.output_range.iter().enumerate() {
        let _ = writeln!(
            o,
            "    admissible steady output {} in [{lo:.6}, {hi:.6}] (setpoints outside settle on the nearest admissible one)",
            labels.named("y", i)
        );
    }
}

/// A thread stack Rust's `std::thread::spawn` gives by default (2 MiB): a controller
/// whose workspace exceeds it cannot be a local variable of such a thread.
pub const THREAD_STACK_BYTES: usize = 2 << 20;
/// A typical main-thread stack (8 MiB, Linux's default `ulimit -s`).
pub const MAIN_STACK_BYTES: usize = 8 << 20;

/// What `check` computes beyond the analysis: the sampled worst iteration count, the
/// controller's workspace size and the warnings about both.
struct Extras {
    worst: Option<u32>,
    /// The spec's closed loop with the baked routine (None when the QP does not bake).
    verdict: Option<LoopVerdict>,
    /// Workspace bytes in f64 and in the spec's scalar (None when the QP does not bake).
    ws_f64: Option<usize>,
    ws_scalar: Option<usize>,
    /// The expected flash and RAM on a microcontroller of both footprints (fast, small),
    /// when the QP bakes in both.
    target: Option<(TargetEstimate, TargetEstimate)>,
    warnings: Vec<Warning>,
}

/// [`Baked::target_estimate`](crate::bake::Baked::target_estimate) of `problem`'s QP
/// baked with each footprint (fast, small): what `check` shows before a build.
fn target_estimates(
    problem: &Problem,
    qp: &ParametricQp,
    baked: Option<&crate::bake::Baked>,
) -> Option<(TargetEstimate, TargetEstimate)> {
    let of = |f: Footprint| {
        // The footprint in use is baked already.
        if f == problem.codegen.footprint {
            return baked.map(|b| b.target_estimate(problem.codegen.scalar));
        }
        let mut pb = problem.clone();
        pb.codegen.footprint = f;
        crate::bake::bake(qp, &pb)
            .ok()
            .map(|b| b.target_estimate(problem.codegen.scalar))
    };
    Some((of(Footprint::Fast)?, of(Footprint::Small)?))
}

fn extras(problem: &Problem, an: &Analysis, qp: &ParametricQp) -> Extras {
    let compiled = crate::pipeline::Compiled {
        problem: problem.clone(),
        analysis: an.clone(),
        qp: qp.clone(),
    };
    let baked = crate::bake::bake(qp, problem).ok();
    let run = baked
        .as_ref()
        .map(|b| worst_of(&compiled, b, WORST_ITERATION_SAMPLES, WORST_ITERATION_SEED));
    let worst = run.as_ref().map(|(w, _)| *w);
    let verdict = run
        .as_ref()
        .map(|(_, trace)| closed_loop_verdict(&compiled, trace));
    let ws_f64 = baked.as_ref().map(|b| b.workspace_bytes(Scalar::F64));
    let ws_scalar = baked
        .as_ref()
        .map(|b| b.workspace_bytes(problem.codegen.scalar));
    let mut warnings = an.warnings.clone();
    if let Some(bytes) = ws_scalar.filter(|b| *b > THREAD_STACK_BYTES) {
        warnings.push(Warning {
            path: "N".into(),
            loc: None,
            message: format!(
                "the controller's workspace is {} ({bytes} bytes), more than the {} stack of a \
                 spawned Rust thread{}: a `Controller` that is a local variable overflows it (a \
                 debug build may copy it more than once); place it in static storage \
                 (`static CTL: Mutex<Controller> = Mutex::new(Controller::INIT);`, see the \
                 README), and in C keep the workspace static, or shorten N",
                human_bytes(bytes),
                human_bytes(THREAD_STACK_BYTES),
                if bytes > MAIN_STACK_BYTES {
                    format!(
                        " and than a typical {} main-thread stack",
                        human_bytes(MAIN_STACK_BYTES)
                    )
                } else {
                    String::new()
                }
            ),
        });
    }
    if let Some(w) = worst.filter(|w| *w as usize >= problem.codegen.max_iter) {
        warnings.push(Warning {
            path: "codegen.max_iter".into(),
            loc: None,
            message: format!(
                "sampled states reach the iteration cap ({w} of {}): those steps return status \
                 2, a usable input that is not optimal; raise codegen.max_iter (the C and Rust \
                 step time grows with it) or simplify the constraints",
                problem.codegen.max_iter
            ),
        });
    }
    // A sample is not a bound: within a fifth of the cap, states the sample missed may
    // well reach it (seen with `terminal: tracking`, where proving a far state
    // infeasible took 104-115 iterations while the sample peaked at 86 of 100).
    if let Some(w) = worst.filter(|w| {
        let w = *w as usize;
        w < problem.codegen.max_iter && w * 5 >= problem.codegen.max_iter * 4
    }) {
        warnings.push(Warning {
            path: "codegen.max_iter".into(),
            loc: None,
            message: format!(
                "sampled states need up to {w} of the {} iterations the cap allows: states the \
                 sample missed may reach it (status 2, a usable input that is not optimal); \
                 raise codegen.max_iter with a margin",
                problem.codegen.max_iter
            ),
        });
    }
    Extras {
        worst,
        verdict,
        ws_f64,
        ws_scalar,
        target: target_estimates(problem, qp, baked.as_ref()),
        warnings,
    }
}

/// Every warning `mpc-gen check` prints for a spec: the analysis' (conditioning,
/// scaling, ...), the workspace size and the sampled iteration count. `mpc!` and the
/// build-script API (`crate::build`) report these too.
pub fn check_warnings(problem: &Problem, an: &Analysis, qp: &ParametricQp) -> Vec<Warning> {
    extras(problem, an, qp).warnings
}

/// The spec's word for a footprint.
fn footprint_name(f: Footprint) -> &'static str {
    match f {
        Footprint::Fast => "fast",
        Footprint::Small => "small",
    }
}

/// Bytes in KiB or MiB for messages (with the exact count beside where it matters).
fn human_bytes(b: usize) -> String {
    if b >= 1 << 20 {
        format!("{:.1} MiB", b as f64 / f64::from(1u32 << 20))
    } else if b >= 1 << 10 {
        format!("{:.1} KiB", b as f64 / 1024.0)
    } else {
        format!("{b} bytes")
    }
}

/// The name of a disturbance model in the report.
fn model_name(model: DisturbanceModel) -> &'static str {
    match model {
        DisturbanceModel::Output => "output",
        DisturbanceModel::Input => "input",
        DisturbanceModel::None => "none",
        DisturbanceModel::Explicit => "explicit",
    }
}

/// The estimator section of the `check` report (REFERENCE §5); nothing without one.
fn feedback_text(o: &mut String, problem: &Problem, an: &Analysis) {
    let (Some(est), Some(ea)) = (&problem.estimator, &an.estimator) else {
        return;
    };
    let (n, p) = (problem.nx(), problem.ny());
    let nd = ea.nd;
    let _ = writeln!(
        o,
        "\nestimator    steady-state Kalman filter (filter form) on z = [x; d]: {} disturbance model, nd = {nd}, {} state(s) in all",
        model_name(ea.model),
        n + nd
    );
    let _ = writeln!(
        o,
        "  augmented pair (Ca, Aa) detectable  {:3}  (rank [[A - I, Bd], [C, Cd]] = n + nd = {})",
        yes(ea.augmented_detectable),
        n + nd
    );
    let _ = writeln!(
        o,
        "  offset-free                         {:3}  ({})",
        yes(ea.offset_free),
        if ea.offset_free {
            format!("nd = p = {p}: no offset on any output for constant disturbances")
        } else {
            format!("nd = {nd} < p = {p}: zero offset is not guaranteed on every output")
        }
    );
    let _ = writeln!(
        o,
        "  eigenvalues of Aa - L Ca Aa  {}; largest |λ| = {:.6}",
        eig_str(&ea.eig_estimator),
        ea.spectral_radius()
    );
    let _ = writeln!(
        o,
        "  Riccati residual {:.2e} relative ({}); x0 = {}",
        ea.residual,
        ea.method,
        vec_str(&est.x0)
    );
    let _ = writeln!(o, "L, filter gain (z = z⁻ + L (y - Ca z⁻ - Dv v))");
    write_matrix(o, "  ", &ea.l);
}

fn yes(b: bool) -> &'static str {
    if b { "yes" } else { "no" }
}

/// A number in a fixed-width column: plain decimals in a sane range, else exponent form.
fn num(x: f64) -> String {
    let a = x.abs();
    if x == 0.0 {
        "0".into()
    } else if (1e-4..1e6).contains(&a) {
        format!("{x:.6}")
    } else {
        format!("{x:.6e}")
    }
}

fn write_matrix(out: &mut String, indent: &str, m: &DMatrix<f64>) {
    let cells: Vec<Vec<String>> = (0..m.nrows())
        .map(|i| (0..m.ncols()).map(|j| num(m[(i, j)])).collect())
        .collect();
    let width = cells.iter().flatten().map(|c| c.len()).max().unwrap_or(1);
    for row in cells {
        let line: Vec<String> = row.iter().map(|c| format!("{c:>width$}")).collect();
        let _ = writeln!(out, "{indent}[ {} ]", line.join("  "));
    }
}

fn vec_str(v: &DVector<f64>) -> String {
    let parts: Vec<String> = v.iter().map(|&x| num(x)).collect();
    format!("[{}]", parts.join(", "))
}

fn eig_str(e: &[Complex<f64>]) -> String {
    let parts: Vec<String> = e
        .iter()
        .map(|l| format!("{} (|λ| {:.4})", fmt_complex(*l), l.norm()))
        .collect();
    parts.join(", ")
}

/// The readable report of `check`.
pub fn text(problem: &Problem, an: &Analysis, qp: &ParametricQp, source: &str) -> String {
    text_verdict(problem, an, qp, source).0
}

/// [`text`], and whether the spec's closed loop ran without an error status (`check`
/// exits 1 when not).
pub fn text_verdict(
    problem: &Problem,
    an: &Analysis,
    qp: &ParametricQp,
    source: &str,
) -> (String, bool) {
    text_of(problem, an, qp, source, &extras(problem, an, qp))
}

fn text_of(
    problem: &Problem,
    an: &Analysis,
    qp: &ParametricQp,
    source: &str,
    ex: &Extras,
) -> (String, bool) {
    let mut o = String::new();
    spec_text(&mut o, problem, source);
    structure_text(&mut o, problem, an);
    feedback_text(&mut o, problem, an);
    targets_text(&mut o, an);
    qp_text(&mut o, qp);
    tracking_text(&mut o, qp, &problem.labels);
    let ok = extras_text(&mut o, problem, ex);
    (o, ok)
}

/// `check`'s first section: the model, the weights, the constraints, the trajectory.
fn spec_text(o: &mut String, problem: &Problem, source: &str) {
    let (n, m, p) = (problem.nx(), problem.nu(), problem.ny());
    let _ = writeln!(o, "mpc-gen check: {} ({source})", problem.name);
    let time = match problem.dt {
        Some(dt) if problem.continuous => {
            format!(", dt = {dt} s (continuous model, discretised by zero-order hold)")
        }
        Some(dt) => format!(", dt = {dt} s"),
        None => ", dt not given (time in steps)".into(),
    };
    let _ = writeln!(
        o,
        "\nmodel        n = {n} state(s), m = {m} input(s), p = {p} output(s), horizon N = {}{time}",
        problem.horizon
    );
    // The spec's names and units (REFERENCE §1), one line per group that has them.
    for (sym, what) in [("x", "states"), ("u", "inputs"), ("y", "outputs")] {
        let group = problem.labels.group(sym);
        if group.is_empty() {
            continue;
        }
        let all: Vec<String> = (0..group.len())
            .map(|i| problem.labels.text(sym, i))
            .collect();
        let _ = writeln!(
            o,
            "{what:<12} {}",
            crate::spec::error::escape(&all.join(", "))
        );
    }
    let c = &problem.constraints;
    let mut groups = Vec::new();
    if c.u.as_ref().is_some_and(|b| !b.is_void()) {
        groups.push("u");
    }
    if c.du.as_ref().is_some_and(|b| !b.is_void()) {
        groups.push("du");
    }
    if c.x.as_ref().is_some_and(|b| !b.is_void()) {
        groups.push("x box");
    }
    if c.x_poly.is_some() {
        groups.push("x polyhedron");
    }
    if c.y.as_ref().is_some_and(|b| !b.is_void()) {
        groups.push("y");
    }
    let terminal = match &c.terminal {
        Terminal::None => "none".to_owned(),
        Terminal::Equality => "equality (x_N = xs_N)".to_owned(),
        Terminal::Invariant => "invariant (maximal admissible set of the LQR law)".to_owned(),
        Terminal::Polyhedron(pl) => format!("polyhedron ({} rows)", pl.p.nrows()),
        Terminal::Tracking(_) => "tracking (artificial steady state)".to_owned(),
    };
    let mut soft = Vec::new();
    if let Some(w) = c.soft.x {
        soft.push(format!("x (weight {w})"));
    }
    if let Some(w) = c.soft.y {
        soft.push(format!("y (weight {w})"));
    }
    let _ = writeln!(
        o,
        "constraints  {}; terminal: {terminal}{}",
        if groups.is_empty() {
            "none".to_owned()
        } else {
            groups.join(", ")
        },
        if soft.is_empty() {
            String::new()
        } else {
            format!("; soft: {}", soft.join(", "))
        }
    );
    match &problem.trajectory {
        Some(t) => {
            let _ = writeln!(
                o,
                "trajectory   {} point(s){}, {} interpolation, preview {}",
                t.points.len(),
                match problem
                    .data_files
                    .iter()
                    .find(|f| f.key == "trajectory.file")
                {
                    Some(f) => format!(
                        " from {}",
                        crate::spec::error::escape(&crate::spec::error::shorten(&f.written, 80))
                    ),
                    None => String::new(),
                },
                if t.interpolate == crate::problem::Interpolate::Linear {
                    "linear"
                } else {
                    "step"
                },
                if t.preview { "on" } else { "off" }
            );
        }
        None => {
            let _ = writeln!(o, "trajectory   none (regulation to r = 0)");
        }
    }
    if let Some(md) = &problem.measured {
        let _ = writeln!(
            o,
            "measured     nv = {} measured disturbance(s) fed forward (Bv {n}×{nv}, Dv {p}×{nv}){}",
            md.nv(),
            if problem.simulation.measured.is_some() {
                "; simulated signal from simulation.measured"
            } else {
                "; simulated as v = 0"
            },
            nv = md.nv()
        );
    }
}

/// `check`'s structure section: controllability, stabilisability, detectability, the
/// eigenvalues, the LQR gain and the terminal weight.
fn structure_text(o: &mut String, problem: &Problem, an: &Analysis) {
    let _ = writeln!(o, "\nstructure (|λ| >= 1 counts as not stable)");
    let _ = writeln!(
        o,
        "  controllable     {:3}  rank {} of {} (controllability matrix of (A, B))",
        yes(an.controllability.rank == an.controllability.full),
        an.controllability.rank,
        an.controllability.full
    );
    let _ = writeln!(
        o,
        "  stabilisable     {:3}  PBH test of (A, B) on every mode with |λ| >= 1",
        yes(an.stabilizable.ok)
    );
    let _ = writeln!(
        o,
        "  observable       {:3}  rank {} of {} (observability matrix of (C, A))",
        yes(an.observability.rank == an.observability.full),
        an.observability.rank,
        an.observability.full
    );
    let _ = writeln!(
        o,
        "  detectable       {:3}  PBH test of (C, A)",
        yes(an.detectable.ok)
    );
    let _ = writeln!(
        o,
        "  cost-detectable  {:3}  PBH test of (Q^1/2, A), which decides acceptance",
        yes(an.cost_detectable.ok)
    );
    let _ = writeln!(o, "\neigenvalues of A        {}", eig_str(&an.eig_a));
    let _ = writeln!(o, "eigenvalues of A + B K  {}", eig_str(&an.eig_cl));
    if problem.continuous {
        let _ = writeln!(o, "\ndiscretised A (zero-order hold)");
        write_matrix(o, "  ", &problem.a);
        let _ = writeln!(o, "discretised B");
        write_matrix(o, "  ", &problem.b);
    }
    let _ = writeln!(
        o,
        "\nP, terminal weight ({}; DARE residual {:.2e} relative, {})",
        if problem.p_is_dare {
            "the DARE solution"
        } else {
            "given in the spec"
        },
        an.dare_residual,
        an.dare_method
    );
    write_matrix(o, "  ", &problem.p);
    let _ = writeln!(o, "K, LQR gain (u = K x)");
    write_matrix(o, "  ", &problem.k_lqr);
    let _ = writeln!(
        o,
        "K_N, receding-horizon gain (u = K_N x for r = 0, constraints dropped)"
    );
    write_matrix(o, "  ", &an.k_n);
    if an.k_n_uprev.iter().any(|&v| v != 0.0) {
        let _ = writeln!(
            o,
            "K_N_uprev, the u(k-1) part of that law (from the move weight S)"
        );
        write_matrix(o, "  ", &an.k_n_uprev);
    }
}

/// `check`'s steady-state targets (SSTO) section.
fn targets_text(o: &mut String, an: &Analysis) {
    let s = &an.ssto;
    let _ = writeln!(
        o,
        "\nsteady-state targets: T = [[I - A, -B], [C, D]] is {}×{}, rank {}, condition {}, {}",
        s.rows,
        s.cols,
        s.rank,
        if s.cond.is_finite() {
            format!("{:.4e}", s.cond)
        } else {
            "inf".into()
        },
        if s.exact {
            "exact solve"
        } else {
            "least squares (pseudo-inverse)"
        }
    );
    let shown = an.targets.len().min(20);
    for t in &an.targets[..shown] {
        let _ = writeln!(
            o,
            "  r = {}  ->  xs = {}, us = {}{}",
            vec_str(&t.r),
            vec_str(&t.xs),
            vec_str(&t.us),
            if t.residual > crate::spec::validate::TARGET_RESIDUAL_RTOL {
                format!("  (residual {:.2e}: offset)", t.residual)
            } else {
                String::new()
            }
        );
    }
    if an.targets.len() > shown {
        let _ = writeln!(o, "  ... and {} more", an.targets.len() - shown);
    }
}

/// `check`'s parametric-QP section: sizes, rows by kind, the terminal set.
fn qp_text(o: &mut String, qp: &ParametricQp) {
    // Pre-stabilised, the input rows of stages >= 1 are general rows (K x_j + v_j).
    let input_bounds = qp
        .rows
        .iter()
        .filter(|r| r.is_input_bound() && (qp.u_map.is_none() || r.stage() == Some(0)))
        .count();
    let _ = writeln!(
        o,
        "\nparametric QP  min ½ z'Hz + (f0 + F θ)'z  s.t.  G z <= w + E θ{}",
        if qp.n_eq() > 0 {
            ",  G_eq z = w_eq + E_eq θ"
        } else {
            ""
        }
    );
    let _ = writeln!(
        o,
        "  z: {} variables ({} inputs{}), θ: {} parameters (x, {}u(k-1), r(k..k+N))",
        qp.nz,
        qp.nu_vars,
        if qp.nslack > 0 {
            format!(", {} slacks", qp.nslack)
        } else {
            String::new()
        },
        qp.ntheta,
        match (qp.nd > 0, qp.nv > 0) {
            (true, true) => "d, v, ",
            (true, false) => "d, ",
            (false, true) => "v, ",
            (false, false) => "",
        }
    );
    let _ = writeln!(
        o,
        "  {} inequality rows ({} of them simple input bounds), {} equality rows; cond(H) = {:.3e}",
        qp.n_ineq(),
        input_bounds,
        qp.n_eq(),
        qp_cond(qp)
    );
    if let Some(set) = &qp.invariant {
        let _ = writeln!(
            o,
            "  invariant terminal set: determination index t* = {}, {} rows (from {} base rows)",
            set.index,
            set.len(),
            set.base_rows
        );
    }
}

/// `check`'s closing sections: the workspace, the worst sampled iteration count, the
/// warnings, the closed loop's verdict; whether that loop ran without an error status.
fn extras_text(o: &mut String, problem: &Problem, ex: &Extras) -> bool {
    if let (Some(f), Some(b)) = (ex.ws_f64, ex.ws_scalar) {
        let _ = writeln!(
            o,
            "  workspace: {} bytes ({}) in {}{}; one Rust `Controller` (WORKSPACE_BYTES), the C workspace about as much",
            b,
            human_bytes(b),
            scalar_name(problem.codegen.scalar),
            if problem.codegen.scalar == Scalar::F64 {
                String::new()
            } else {
                format!(", {f} bytes in f64")
            }
        );
    }
    if let Some((fast, small)) = ex.target {
        let _ = writeln!(
            o,
            "  on a microcontroller (C, -Os, {}; an estimate from the baked tables): fast {} flash, {} RAM; small {} flash, {} RAM (codegen.footprint: {} in use)",
            scalar_name(problem.codegen.scalar),
            human_bytes(fast.flash),
            human_bytes(fast.ram),
            human_bytes(small.flash),
            human_bytes(small.ram),
            footprint_name(problem.codegen.footprint),
        );
    }
    match ex.worst {
        Some(w) => {
            let _ = writeln!(
                o,
                "  worst QP iterations: {w} (cap {}) over the closed loop and {WORST_ITERATION_SAMPLES} seeded random states, warm and cold",
                problem.codegen.max_iter
            );
        }
        None => {
            let _ = writeln!(
                o,
                "  worst QP iterations: not available (the QP does not bake)"
            );
        }
    }
    if ex.warnings.is_empty() {
        let _ = writeln!(o, "\nwarnings: none");
    } else {
        let _ = writeln!(o, "\nwarnings:");
        for w in &ex.warnings {
            let _ = writeln!(o, "  - {w}");
        }
    }
    let ok = ex.verdict.as_ref().is_none_or(LoopVerdict::ok);
    if let Some(v) = &ex.verdict {
        loop_text(o, v);
    }
    if ok {
        let _ = writeln!(o, "\nok: the spec can be compiled");
    } else {
        let _ = writeln!(
            o,
            "\nerror: the spec can be compiled, but its controller fails on the spec's own closed loop (see above)"
        );
    }
    ok
}

/// Seeded random states (and u(k-1), reference windows) that `check` samples for the
/// worst iteration count (the same sampler as `verify`).
pub const WORST_ITERATION_SAMPLES: usize = 200;
/// Seed of those samples.
pub const WORST_ITERATION_SEED: u64 = 0x5eed_17e2;

/// The largest QP iteration count of the baked kernel (what the generated controllers
/// run) over the spec's closed loop and over `count` seeded random states, each random
/// state solved warm from the previous one and cold. `None` when the QP cannot be
/// baked.
pub fn worst_iterations(
    compiled: &crate::pipeline::Compiled,
    count: usize,
    seed: u64,
) -> Option<u32> {
    let baked = crate::bake::bake(&compiled.qp, &compiled.problem).ok()?;
    Some(worst_of(compiled, &baked, count, seed).0)
}

/// The spec's closed loop run with the baked routine (what the generated controllers
/// run) and its verdict, as `check` reports it. `None` when the QP cannot be baked.
pub fn closed_loop(compiled: &crate::pipeline::Compiled) -> Option<LoopVerdict> {
    let baked = crate::bake::bake(&compiled.qp, &compiled.problem).ok()?;
    let mut engine = crate::engine::baked::BakedEngine::new(&baked);
    let pb = &compiled.problem;
    let trace = crate::sim::simulate(pb, pb.simulation.steps, &mut engine);
    Some(closed_loop_verdict(compiled, &trace))
}

/// [`worst_iterations`] on the baked QP, with the closed loop it ran.
fn worst_of(
    compiled: &crate::pipeline::Compiled,
    baked: &crate::bake::Baked,
    count: usize,
    seed: u64,
) -> (u32, crate::trace::Trace) {
    use crate::engine::baked::BakedEngine;
    let pb = &compiled.problem;
    let mut warm = BakedEngine::new(baked);
    let mut cold = warm.clone();
    cold.set_cold(true);
    let mut worst = 0u32;
    let trace = crate::sim::simulate(pb, pb.simulation.steps, &mut warm.clone());
    worst = worst.max(trace.rows.iter().map(|r| r.iterations).max().unwrap_or(0));
    // The bare routine on random parameters (with REFERENCE §5, d̂ and v in θ too).
    for th in crate::verify::random_thetas(compiled, count, seed) {
        worst = worst.max(warm.solve(&th).iterations);
        worst = worst.max(cold.solve(&th).iterations);
    }
    (worst, trace)
}

fn scalar_name(s: Scalar) -> &'static str {
    match s {
        Scalar::F64 => "f64",
        Scalar::F32 => "f32",
    }
}

// ---- the spec's own closed loop (REFERENCE §3 `check`) ------------------------------

/// How the closed loop of the spec's `simulation` went, as `check` runs it with the
/// baked routine the generated controllers run.
#[derive(Debug, Clone, PartialEq)]
pub struct LoopVerdict {
    /// Steps run (`simulation.steps`).
    pub steps: usize,
    /// Steps that ended with an error status (< 0).
    pub failed_steps: usize,
    /// The first of them, diagnosed (`None` when every step solved).
    pub first: Option<LoopFailure>,
}

impl LoopVerdict {
    /// True when no step of the loop ended with an error status.
    pub fn ok(&self) -> bool {
        self.failed_steps == 0
    }
}

/// The first failing step of a closed loop and why it failed.
#[derive(Debug, Clone, PartialEq)]
pub struct LoopFailure {
    /// The step k.
    pub step: u64,
    /// Its status (< 0, REFERENCE §4).
    pub status: i32,
    /// The plant's state x(k).
    pub x: DVector<f64>,
    /// u(k-1).
    pub u_prev: DVector<f64>,
    /// r(k).
    pub r: DVector<f64>,
    /// Whether the step's QP has a point that satisfies every row (in f64, by a
    /// general-purpose LP); `None` when that LP could not decide.
    pub qp_feasible: Option<bool>,
    /// The constraint rows that cannot hold together at this step (empty when the QP
    /// is feasible or undecided), grouped by the bound the user wrote.
    pub conflict: Vec<ConflictRow>,
    /// What to change.
    pub help: String,
}

/// One bound of the spec among the rows that cannot hold together: which bound of
/// which input, state or output (the key as the user wrote it), at which stages of the
/// prediction.
#[derive(Debug, Clone, PartialEq)]
pub struct ConflictRow {
    /// The spec key, e.g. `constraints.y.min[0]`.
    pub key: String,
    /// Its line and column, where known.
    pub loc: Option<crate::spec::Loc>,
    /// The bound as an inequality, e.g. `y0 >= 0.5`.
    pub bound: String,
    /// The prediction stages j (x_j, y_j from 1, u_j from 0) of the rows; empty for the
    /// terminal rows, which belong to stage N.
    pub stages: Vec<usize>,
    /// The largest amount by which the rows are missed at the point closest to
    /// feasibility (the input and move bounds kept, the sum of the other rows'
    /// violations minimal), in the bound's units; 0 for rows that hold there but are
    /// part of the conflict.
    pub violation: f64,
}

impl ConflictRow {
    /// `constraints.y.min[0] (line 9, column 16): y0 >= 0.5 at stages 1..20, missed by
    /// up to 0.5`.
    pub fn describe(&self) -> String {
        let mut s = crate::spec::error::escape(&self.key);
        if let Some(l) = self.loc {
            let _ = write!(s, " (line {}, column {})", l.line, l.column);
        }
        let _ = write!(s, ": {}", self.bound);
        if !self.stages.is_empty() {
            let _ = write!(s, " at {}", stage_list(&self.stages));
        }
        if self.violation > 0.0 {
            let _ = write!(
                s,
                ", missed by up to {}",
                crate::spec::error::num(round_sig(self.violation))
            );
        }
        s
    }
}

/// A number rounded to 6 significant digits (messages only).
fn round_sig(x: f64) -> f64 {
    if x == 0.0 || !x.is_finite() {
        return x;
    }
    format!("{x:.5e}").parse().unwrap_or(x)
}

/// `stage 3`, `stages 1..20`, `stages 1, 4..6`.
fn stage_list(stages: &[usize]) -> String {
    let mut parts = Vec::new();
    let mut i = 0;
    while i < stages.len() {
        let mut j = i;
        while j + 1 < stages.len() && stages[j + 1] == stages[j] + 1 {
            j += 1;
        }
        parts.push(if j == i {
            stages[i].to_string()
        } else {
            format!("{}..{}", stages[i], stages[j])
        });
        i = j + 1;
    }
    format!(
        "{} {}",
        if stages.len() == 1 { "stage" } else { "stages" },
        parts.join(", ")
    )
}

/// The meaning of an error status (REFERENCE §4).
pub fn status_meaning(status: i32) -> &'static str {
    match status {
        -1 => "infeasible: no input sequence satisfies every hard constraint",
        -2 => "a non-finite x (or y), r, v or u(k-1)",
        -3 => "a numerical breakdown, or a value beyond the routine's range",
        -4 => "a table or buffer of the wrong size",
        -5 => "the compiled controller stopped answering",
        _ => "an error",
    }
}

/// The verdict on a closed loop of `compiled` (the rows of `trace`, which ran from
/// `simulation.x0` and `simulation.u_prev`): the failed steps, and for the first one the
/// rows of its QP that cannot hold together and what to change.
pub fn closed_loop_verdict(
    compiled: &crate::pipeline::Compiled,
    trace: &crate::trace::Trace,
) -> LoopVerdict {
    let failed_steps = trace.rows.iter().filter(|r| r.status < 0).count();
    let first = trace
        .rows
        .iter()
        .position(|r| r.status < 0)
        .map(|at| diagnose(compiled, trace, at));
    LoopVerdict {
        steps: trace.rows.len(),
        failed_steps,
        first,
    }
}

/// Rows of an elastic LP's dual above this weight (of at most 1) are part of the
/// conflict: an optimal dual's support is a set of rows that cannot hold together
/// (Farkas), and Clarabel's duals of inactive rows are ~1e-9.
const CONFLICT_DUAL_MIN: f64 = 1e-6;
/// A row counts as left violated above this amount relative to max(1, |rhs|).
const CONFLICT_VIOLATION_RTOL: f64 = 1e-7;

fn diagnose(
    compiled: &crate::pipeline::Compiled,
    trace: &crate::trace::Trace,
    at: usize,
) -> LoopFailure {
    let (pb, qp) = (&compiled.problem, &compiled.qp);
    let row = &trace.rows[at];
    let u_prev = if at == 0 {
        pb.simulation.u_prev.clone()
    } else {
        trace.rows[at - 1].u.clone()
    };
    // θ as the controller formed it: (x or the estimate, v), u(k-1), the window.
    let mut state: Vec<f64> = match &row.estimate {
        Some(e) => e.iter().copied().collect(),
        None => row.x.iter().copied().collect(),
    };
    state.extend(row.v.iter().copied());
    let theta = qp.theta(
        &DVector::from_vec(state),
        &u_prev,
        &pb.reference_window(row.k),
    );
    let (qp_feasible, conflict) = match elastic(qp, &theta) {
        Some((true, _)) => (Some(true), Vec::new()),
        Some((false, rows)) => (Some(false), group_rows(compiled, &rows)),
        None => (None, Vec::new()),
    };
    let help = failure_help(compiled, row.status, row.k, &conflict, qp_feasible);
    LoopFailure {
        step: row.k,
        status: row.status,
        x: row.x.clone(),
        u_prev,
        r: row.r.clone(),
        qp_feasible,
        conflict,
        help,
    }
}

/// The elastic LP of the QP's rows at θ: min Σ s over G_i z − s_i <= b_i, s >= 0 (and
/// G_eq z − s⁺ + s⁻ = b_eq), each row scaled to unit ∞-norm. The input, move and slack
/// bounds are kept hard first (the inputs cannot leave their bounds, so what is left
/// violated is what the inputs cannot reach); only when those alone conflict is every
/// row elastic. `(true, _)` when the least total violation is within tolerance; else
/// `(false, rows)`: the rows of an optimal dual's support (rows that cannot hold
/// together, by Farkas), each with its violation at the primal optimum in the row's
/// own units (inequality rows by index i, equality rows as `n_ineq + i`). `None` when
/// the LP fails.
fn elastic(qp: &ParametricQp, theta: &DVector<f64>) -> Option<(bool, Vec<(usize, f64)>)> {
    let hard = |k: &crate::qp::RowKind| {
        use crate::qp::RowKind as K;
        matches!(
            k,
            K::UMin { .. }
                | K::UMax { .. }
                | K::DuMin { .. }
                | K::DuMax { .. }
                | K::SlackNonneg { .. }
        )
    };
    match elastic_lp(qp, theta, &hard) {
        Some(r) => Some(r),
        None => elastic_lp(qp, theta, &|_| false),
    }
}

/// [`elastic`] with the rows for which `hard` holds kept hard; `None` when the LP fails
/// (e.g. the hard rows alone have no common point).
fn elastic_lp(
    qp: &ParametricQp,
    theta: &DVector<f64>,
    hard: &dyn Fn(&crate::qp::RowKind) -> bool,
) -> Option<(bool, Vec<(usize, f64)>)> {
    let b_all = qp.rhs(theta);
    let beq = qp.rhs_eq(theta);
    if b_all.iter().any(|v| v.is_nan()) || beq.iter().any(|v| !v.is_finite()) {
        return None;
    }
    // Rows whose rhs is +inf constrain nothing.
    let keep: Vec<usize> = (0..qp.n_ineq()).filter(|&i| b_all[i].is_finite()).collect();
    let (nz, ni, ne) = (qp.nz, keep.len(), qp.n_eq());
    if ni + ne == 0 {
        return Some((true, Vec::new()));
    }
    // The elastic rows' slack columns.
    let mut slack_of = vec![None; ni];
    let mut ns = 0;
    for (r, &i) in keep.iter().enumerate() {
        if !hard(&qp.rows[i]) {
            slack_of[r] = Some(nz + ns);
            ns += 1;
        }
    }
    let scale = |g: DVector<f64>| {
        let s = g.amax();
        if s > 0.0 { s } else { 1.0 }
    };
    let nvar = nz + ns + 2 * ne;
    let nrow = ne + ni + ns + 2 * ne;
    let mut a = DMatrix::zeros(nrow, nvar);
    let mut b = DVector::zeros(nrow);
    let mut scales = Vec::with_capacity(ne + ni);
    for i in 0..ne {
        let s = scale(qp.g_eq.row(i).transpose());
        a.view_mut((i, 0), (1, nz)).copy_from(&(qp.g_eq.row(i) / s));
        a[(i, nz + ns + i)] = -1.0;
        a[(i, nz + ns + ne + i)] = 1.0;
        b[i] = beq[i] / s;
        scales.push(s);
    }
    for (r, &i) in keep.iter().enumerate() {
        let s = scale(qp.g.row(i).transpose());
        a.view_mut((ne + r, 0), (1, nz))
            .copy_from(&(qp.g.row(i) / s));
        if let Some(c) = slack_of[r] {
            a[(ne + r, c)] = -1.0;
        }
        b[ne + r] = b_all[i] / s;
        scales.push(s);
    }
    for j in 0..ns + 2 * ne {
        a[(ne + ni + j, nz + j)] = -1.0;
    }
    let mut q = DVector::zeros(nvar);
    q.rows_mut(nz, nvar - nz).fill(1.0);
    // Equalities first, then the inequalities (the multipliers in that order, as y).
    let sol = crate::qp::ipm::solve(
        None,
        &q,
        &a.rows(ne, nrow - ne).into_owned(),
        &b.rows(ne, nrow - ne).into_owned(),
        &a.rows(0, ne).into_owned(),
        &b.rows(0, ne).into_owned(),
        1e-10,
        400,
    )
    .ok()?;
    let x = sol.x.as_slice();
    let y: Vec<f64> = sol.y.iter().chain(sol.z.iter()).copied().collect();
    let bscale = b.iter().fold(1.0f64, |m, v| m.max(v.abs()));
    let total: f64 = x[nz..].iter().map(|v| v.max(0.0)).sum();
    if total <= CONFLICT_VIOLATION_RTOL * bscale {
        return Some((true, Vec::new()));
    }
    let mut rows = Vec::new();
    for (r, &i) in keep.iter().enumerate() {
        let viol = slack_of[r].map_or(0.0, |c| x[c].max(0.0) * scales[ne + r]);
        let viol = if viol > CONFLICT_VIOLATION_RTOL * b_all[i].abs().max(1.0) {
            viol
        } else {
            0.0
        };
        if y[ne + r] > CONFLICT_DUAL_MIN || viol > 0.0 {
            rows.push((i, viol));
        }
    }
    for i in 0..ne {
        let viol = (x[nz + ns + i] + x[nz + ns + ne + i]).max(0.0) * scales[i];
        let viol = if viol > CONFLICT_VIOLATION_RTOL * beq[i].abs().max(1.0) {
            viol
        } else {
            0.0
        };
        if y[i].abs() > CONFLICT_DUAL_MIN || viol > 0.0 {
            rows.push((qp.n_ineq() + i, viol));
        }
    }
    Some((false, rows))
}

/// The spec key, the bound as an inequality and the stage of a QP row.
fn row_key(problem: &Problem, kind: crate::qp::RowKind) -> (String, String, Option<usize>) {
    use crate::qp::RowKind as K;
    use crate::spec::error::num as n;
    let c = &problem.constraints;
    let lab = |sym: &str, i: usize| problem.labels.named(sym, i);
    // `, of u0 (force)` after a bound written on the symbol alone, when it has a name.
    let of = |sym: &str, i: usize| match problem.labels.name(sym, i) {
        Some(_) => format!(", of {}", lab(sym, i)),
        None => String::new(),
    };
    let bound = |b: &Option<crate::problem::Bounds>, lower: bool, i: usize| {
        b.as_ref()
            .map_or(f64::NAN, |b| if lower { b.min[i] } else { b.max[i] })
    };
    match kind {
        K::UMin { stage, i } => (
            format!("constraints.u.min[{i}]"),
            format!("{} >= {}", lab("u", i), n(bound(&c.u, true, i))),
            Some(stage),
        ),
        K::UMax { stage, i } => (
            format!("constraints.u.max[{i}]"),
            format!("{} <= {}", lab("u", i), n(bound(&c.u, false, i))),
            Some(stage),
        ),
        K::DuMin { stage, i } => (
            format!("constraints.du.min[{i}]"),
            format!(
                "u{i}(j) - u{i}(j-1) >= {}{}",
                n(bound(&c.du, true, i)),
                of("u", i)
            ),
            Some(stage),
        ),
        K::DuMax { stage, i } => (
            format!("constraints.du.max[{i}]"),
            format!(
                "u{i}(j) - u{i}(j-1) <= {}{}",
                n(bound(&c.du, false, i)),
                of("u", i)
            ),
            Some(stage),
        ),
        K::XMin { stage, i } => (
            format!("constraints.x.min[{i}]"),
            format!("{} >= {}", lab("x", i), n(bound(&c.x, true, i))),
            Some(stage),
        ),
        K::XMax { stage, i } => (
            format!("constraints.x.max[{i}]"),
            format!("{} <= {}", lab("x", i), n(bound(&c.x, false, i))),
            Some(stage),
        ),
        K::XPoly { stage, i } => (
            format!("constraints.x.P[{i}]"),
            format!(
                "row {i} of the state polyhedron P x <= q (q{i} = {})",
                c.x_poly.as_ref().map_or(f64::NAN, |p| p.q[i])
            ),
            Some(stage),
        ),
        K::YMin { stage, i } => (
            format!("constraints.y.min[{i}]"),
            format!("{} >= {}", lab("y", i), n(bound(&c.y, true, i))),
            Some(stage),
        ),
        K::YMax { stage, i } => (
            format!("constraints.y.max[{i}]"),
            format!("{} <= {}", lab("y", i), n(bound(&c.y, false, i))),
            Some(stage),
        ),
        K::TermEq { i } => (
            "constraints.terminal".into(),
            format!("the terminal equality x{i}(N) = xs{i}{}", of("x", i)),
            None,
        ),
        K::TermPoly { i } => (
            format!("constraints.terminal.P[{i}]"),
            format!("row {i} of the terminal polyhedron P x_N <= q"),
            None,
        ),
        K::TermInv { .. } => (
            "constraints.terminal".into(),
            "x_N in the invariant terminal set".into(),
            None,
        ),
        K::TermDuMin { i } => (
            format!("constraints.du.min[{i}]"),
            format!(
                "the hand-over move of {} after stage N >= {} (invariant terminal set)",
                lab("u", i),
                n(bound(&c.du, true, i))
            ),
            None,
        ),
        K::TermDuMax { i } => (
            format!("constraints.du.max[{i}]"),
            format!(
                "the hand-over move of {} after stage N <= {} (invariant terminal set)",
                lab("u", i),
                n(bound(&c.du, false, i))
            ),
            None,
        ),
        K::SlackNonneg { .. } => (
            "constraints.soft".into(),
            "a soft constraint's slack >= 0".into(),
            None,
        ),
        K::TrackSteady { .. } => (
            "constraints.terminal".into(),
            "the admissible steady states of terminal: tracking".into(),
            None,
        ),
    }
}

/// The location of a key, else of the nearest enclosing key that has one.
fn key_loc(an: &Analysis, key: &str) -> Option<crate::spec::Loc> {
    let mut k = key.to_owned();
    loop {
        if let Some(l) = an.locs.get(&k) {
            return Some(*l);
        }
        let cut = match (k.rfind('['), k.rfind('.')) {
            (Some(b), Some(d)) => b.max(d),
            (Some(b), None) => b,
            (None, Some(d)) => d,
            (None, None) => return None,
        };
        k.truncate(cut);
    }
}

/// The conflicting rows grouped by spec key and bound, in the order of the QP's rows.
fn group_rows(compiled: &crate::pipeline::Compiled, rows: &[(usize, f64)]) -> Vec<ConflictRow> {
    let qp = &compiled.qp;
    let mut out: Vec<ConflictRow> = Vec::new();
    for &(r, viol) in rows {
        let kind = if r < qp.n_ineq() {
            qp.rows[r]
        } else {
            qp.rows_eq[r - qp.n_ineq()]
        };
        let (key, bound, stage) = row_key(&compiled.problem, kind);
        let at = out.iter().position(|g| g.key == key && g.bound == bound);
        let g = match at {
            Some(i) => &mut out[i],
            None => {
                out.push(ConflictRow {
                    loc: key_loc(&compiled.analysis, &key),
                    key,
                    bound,
                    stages: Vec::new(),
                    violation: 0.0,
                });
                out.last_mut().expect("just pushed")
            }
        };
        if let Some(s) = stage
            && !g.stages.contains(&s)
        {
            g.stages.push(s);
        }
        g.violation = g.violation.max(viol);
    }
    for g in &mut out {
        g.stages.sort_unstable();
    }
    out
}

/// What to change when the closed loop fails (`check`'s and `simulate`'s help line).
fn failure_help(
    compiled: &crate::pipeline::Compiled,
    status: i32,
    step: u64,
    conflict: &[ConflictRow],
    qp_feasible: Option<bool>,
) -> String {
    let c = &compiled.problem.constraints;
    if status != crate::bake::status::INFEASIBLE || qp_feasible == Some(true) {
        return "the step's QP itself has a feasible point: see the conditioning warnings \
                (scale states and inputs to similar magnitudes, shorten N or raise R), or \
                use scalar: f64"
            .into();
    }
    let has = |prefix: &str| conflict.iter().any(|g| g.key.starts_with(prefix));
    let mut fixes = Vec::new();
    let (x_rows, y_rows) = (has("constraints.x"), has("constraints.y"));
    if (x_rows && c.soft.x.is_none()) || (y_rows && c.soft.y.is_none()) {
        let groups = match (x_rows && c.soft.x.is_none(), y_rows && c.soft.y.is_none()) {
            (true, true) => "{x: 1.0e4, y: 1.0e4}",
            (true, false) => "{x: 1.0e4}",
            _ => "{y: 1.0e4}",
        };
        fixes.push(format!(
            "soften the state or output bounds (`soft: {groups}` under constraints, REFERENCE \
             §2: kept whenever they can be, left as little as needed otherwise)"
        ));
    }
    if step == 0 || has("constraints.x") {
        fixes.push(
            "start from a feasible simulation.x0 (one the inputs can bring inside the bounds)"
                .into(),
        );
    }
    let outside = |r: &DVector<f64>| {
        c.y.as_ref().is_some_and(|b| {
            (0..r.len().min(b.min.len())).any(|i| r[i] < b.min[i] || r[i] > b.max[i])
        })
    };
    if has("constraints.y") && compiled.analysis.targets.iter().any(|t| outside(&t.r)) {
        fixes.push("move the setpoints inside the output bounds".into());
    }
    if has("constraints.terminal") && !matches!(c.terminal, Terminal::Tracking(_)) {
        fixes.push(
            "use `terminal: tracking` (REFERENCE §6), which stays feasible when the setpoint \
             moves, or drop the terminal constraint"
                .into(),
        );
    }
    if has("constraints.u") || has("constraints.du") {
        fixes.push("widen the input or move bounds".into());
    }
    if fixes.is_empty() {
        fixes.push("widen the bounds named above".into());
    }
    fixes.join("; or ")
}

/// The error section of the readable report (nothing when the loop is fine).
pub fn loop_text(o: &mut String, v: &LoopVerdict) {
    let Some(f) = &v.first else {
        return;
    };
    let _ = writeln!(
        o,
        "\nerror: the closed loop of `simulation` fails: {} of {} steps end with an error status, the first at step {} (status {}: {})",
        v.failed_steps,
        v.steps,
        f.step,
        f.status,
        status_meaning(f.status)
    );
    let _ = writeln!(
        o,
        "  at step {}: x = {}, u(k-1) = {}, r = {}",
        f.step,
        vec_str(&f.x),
        vec_str(&f.u_prev),
        vec_str(&f.r)
    );
    if !f.conflict.is_empty() {
        let _ = writeln!(o, "  these constraints cannot hold together at that step:");
        for g in &f.conflict {
            let _ = writeln!(o, "    - {}", g.describe());
        }
    } else if f.qp_feasible == Some(true) {
        let _ = writeln!(
            o,
            "  that step's QP has a feasible point (an LP in f64 finds one): the routine failed on it numerically"
        );
    }
    let _ = writeln!(
        o,
        "  on such steps the controller returns u(k-1) clipped to the input bounds (REFERENCE §4), and the plant goes where that takes it"
    );
    let _ = writeln!(o, "  help: {}", f.help);
}
