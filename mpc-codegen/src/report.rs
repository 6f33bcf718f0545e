//! `mpc-gen check`: the readable report and the JSON object (REFERENCE §3).

use nalgebra::{Complex, DMatrix, DVector};
use serde_json::{Map, Value, json};
use std::fmt::Write as _;

use crate::problem::{DisturbanceModel, Problem, Scalar, Terminal};
use crate::qp::ParametricQp;
use crate::spec::validate::fmt_complex;
use crate::spec::{Analysis, Warning};

fn jmat(m: &DMatrix<f64>) -> Value {
    Value::Array(
        (0..m.nrows())
            .map(|i| Value::Array((0..m.ncols()).map(|j| jnum(m[(i, j)])).collect()))
            .collect(),
    )
}

fn jvec(v: &DVector<f64>) -> Value {
    Value::Array(v.iter().map(|&x| jnum(x)).collect())
}

/// A number for JSON: non-finite values (which JSON cannot hold) become null.
fn jnum(x: f64) -> Value {
    serde_json::Number::from_f64(x).map_or(Value::Null, Value::Number)
}

fn jeig(e: &[Complex<f64>]) -> Value {
    Value::Array(e.iter().map(|l| json!([jnum(l.re), jnum(l.im)])).collect())
}

fn qp_cond(qp: &ParametricQp) -> f64 {
    let ev = qp.h.clone().symmetric_eigen().eigenvalues;
    let (lo, hi) = ev.iter().fold((f64::INFINITY, 0.0f64), |(lo, hi), &v| {
        (lo.min(v), hi.max(v))
    });
    if lo > 0.0 { hi / lo } else { f64::INFINITY }
}

fn qp_json(qp: &ParametricQp) -> Value {
    let input_bounds = qp.rows.iter().filter(|r| r.is_input_bound()).count();
    json!({
        "variables": qp.nz,
        "input_variables": qp.nu_vars,
        "slack_variables": qp.nslack,
        "parameters": qp.ntheta,
        "inequality_rows": qp.n_ineq(),
        "input_bound_rows": input_bounds,
        "equality_rows": qp.n_eq(),
        "hessian_condition": jnum(qp_cond(qp)),
        "invariant_set": qp.invariant.as_ref().map(|s| json!({
            "determination_index": s.index,
            "rows": s.len(),
            "base_rows": s.base_rows,
        })),
    })
}

/// The `tracking` object of `check --json` (REFERENCE §6), `None` without tracking.
fn tracking_json(qp: &ParametricQp) -> Option<Value> {
    let t = qp.tracking.as_ref()?;
    let range: Vec<Value> = t
        .output_range
        .iter()
        .map(|(lo, hi)| json!([jnum(*lo), jnum(*hi)]))
        .collect();
    Some(json!({
        "theta_s_dim": t.ns,
        "manifold_basis": jmat(&t.basis),
        "manifold_offset": jmat(&t.offset),
        "centre": jvec(&t.centre),
        "centre_slack": jnum(t.centre_slack),
        "contraction": jnum(t.contraction),
        "offset_weight": jmat(&t.offset_weight),
        "terminal_form": t.form.name(),
        "steady_state_rows": t.steady_rows.len(),
        "invariant_set": t.set.as_ref().map(|s| json!({
            "rows": s.len(),
            "determination_index": s.index,
            "base_rows": s.base_rows,
        })),
        "output_range": range,
    }))
}

/// The tracking lines of the readable report (REFERENCE §6).
fn tracking_text(o: &mut String, qp: &ParametricQp) {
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
            "    admissible steady output y{i} in [{lo:.6}, {hi:.6}] (setpoints outside settle on the nearest admissible one)"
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
    /// Workspace bytes in f64 and in the spec's scalar (None when the QP does not bake).
    ws_f64: Option<usize>,
    ws_scalar: Option<usize>,
    warnings: Vec<Warning>,
}

fn extras(problem: &Problem, an: &Analysis, qp: &ParametricQp) -> Extras {
    let compiled = crate::pipeline::Compiled {
        problem: problem.clone(),
        analysis: an.clone(),
        qp: qp.clone(),
    };
    let baked = crate::bake::bake(qp, problem).ok();
    let worst = baked
        .as_ref()
        .map(|b| worst_of(&compiled, b, WORST_ITERATION_SAMPLES, WORST_ITERATION_SEED));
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
    Extras {
        worst,
        ws_f64,
        ws_scalar,
        warnings,
    }
}

/// Every warning `mpc-gen check` prints for a spec: the analysis' (conditioning,
/// scaling, ...), the workspace size and the sampled iteration count. `mpc!` and the
/// build-script API (`crate::build`) report these too.
pub fn check_warnings(problem: &Problem, an: &Analysis, qp: &ParametricQp) -> Vec<Warning> {
    extras(problem, an, qp).warnings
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

/// The JSON object of `check --json`.
pub fn json(problem: &Problem, an: &Analysis, qp: &ParametricQp) -> Value {
    let ex = extras(problem, an, qp);
    let mut o = Map::new();
    o.insert(
        "worst_iterations".into(),
        ex.worst.map_or(Value::Null, |w| json!(w)),
    );
    o.insert(
        "workspace_bytes".into(),
        json!({
            "f64": ex.ws_f64,
            "scalar": scalar_name(problem.codegen.scalar),
            "bytes": ex.ws_scalar,
            "thread_stack": THREAD_STACK_BYTES,
            "exceeds_thread_stack": ex.ws_scalar.map(|b| b > THREAD_STACK_BYTES),
        }),
    );
    o.insert("qp".into(), qp_json(qp));
    if let Some(t) = tracking_json(qp) {
        o.insert("tracking".into(), t);
    }
    o.insert("name".into(), json!(problem.name));
    o.insert("n".into(), json!(problem.nx()));
    o.insert("m".into(), json!(problem.nu()));
    o.insert("p".into(), json!(problem.ny()));
    o.insert("N".into(), json!(problem.horizon));
    o.insert("dt".into(), problem.dt.map_or(Value::Null, jnum));
    o.insert("continuous".into(), json!(problem.continuous));
    o.insert(
        "controllable".into(),
        json!(an.controllability.rank == an.controllability.full),
    );
    o.insert("stabilizable".into(), json!(an.stabilizable.ok));
    o.insert(
        "observable".into(),
        json!(an.observability.rank == an.observability.full),
    );
    o.insert("detectable".into(), json!(an.detectable.ok));
    o.insert("cost_detectable".into(), json!(an.cost_detectable.ok));
    o.insert(
        "controllability_rank".into(),
        json!(an.controllability.rank),
    );
    o.insert("observability_rank".into(), json!(an.observability.rank));
    o.insert("A_d".into(), jmat(&problem.a));
    o.insert("B_d".into(), jmat(&problem.b));
    o.insert("P".into(), jmat(&problem.p));
    o.insert(
        "P_source".into(),
        json!(if problem.p_is_dare { "dare" } else { "spec" }),
    );
    o.insert("P_dare".into(), jmat(&an.p_dare));
    o.insert("dare_residual".into(), jnum(an.dare_residual));
    o.insert("dare_method".into(), json!(an.dare_method));
    o.insert("K".into(), jmat(&problem.k_lqr));
    o.insert("K_N".into(), jmat(&an.k_n));
    o.insert("K_N_uprev".into(), jmat(&an.k_n_uprev));
    o.insert("eig_A".into(), jeig(&an.eig_a));
    o.insert("eig_closed_loop".into(), jeig(&an.eig_cl));
    o.insert(
        "ssto".into(),
        json!({
            "rows": an.ssto.rows,
            "cols": an.ssto.cols,
            "rank": an.ssto.rank,
            "cond": jnum(an.ssto.cond),
            "exact": an.ssto.exact,
            "map": jmat(&an.ssto.map),
        }),
    );
    o.insert(
        "targets".into(),
        Value::Array(
            an.targets
                .iter()
                .map(|t| json!({"r": jvec(&t.r), "xs": jvec(&t.xs), "us": jvec(&t.us), "residual": jnum(t.residual)}))
                .collect(),
        ),
    );
    if let Some(v) = feedback_json(problem, an) {
        o.insert("estimator".into(), v);
    }
    if let Some(md) = &problem.measured {
        o.insert(
            "measured_disturbance".into(),
            json!({
                "nv": md.nv(),
                "Bv": jmat(&md.bv),
                "Dv": jmat(&md.dv),
            }),
        );
    }
    o.insert(
        "warnings".into(),
        Value::Array(ex.warnings.iter().map(|w| json!(w.to_string())).collect()),
    );
    Value::Object(o)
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

/// The `estimator` object of `check --json` (REFERENCE §5); `None` without an estimator.
fn feedback_json(problem: &Problem, an: &Analysis) -> Option<Value> {
    let (est, ea) = (problem.estimator.as_ref()?, an.estimator.as_ref()?);
    Some(json!({
        "model": model_name(ea.model),
        "nd": ea.nd,
        "Bd": jmat(&est.bd),
        "Cd": jmat(&est.cd),
        "Qn": jmat(&est.qn),
        "Rn": jmat(&est.rn),
        "x0": jvec(&est.x0),
        "L": jmat(&ea.l),
        "Pp": jmat(&ea.pp),
        "eig_estimator": jeig(&ea.eig_estimator),
        "spectral_radius": jnum(ea.spectral_radius()),
        "augmented_detectable": ea.augmented_detectable,
        "offset_free": ea.offset_free,
        "riccati_residual": jnum(ea.residual),
        "riccati_method": ea.method,
    }))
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
    let mut o = String::new();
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
                "trajectory   {} point(s), {} interpolation, preview {}",
                t.points.len(),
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
        write_matrix(&mut o, "  ", &problem.a);
        let _ = writeln!(o, "discretised B");
        write_matrix(&mut o, "  ", &problem.b);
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
    write_matrix(&mut o, "  ", &problem.p);
    let _ = writeln!(o, "K, LQR gain (u = K x)");
    write_matrix(&mut o, "  ", &problem.k_lqr);
    let _ = writeln!(
        o,
        "K_N, receding-horizon gain (u = K_N x for r = 0, constraints dropped)"
    );
    write_matrix(&mut o, "  ", &an.k_n);
    if an.k_n_uprev.iter().any(|&v| v != 0.0) {
        let _ = writeln!(
            o,
            "K_N_uprev, the u(k-1) part of that law (from the move weight S)"
        );
        write_matrix(&mut o, "  ", &an.k_n_uprev);
    }
    feedback_text(&mut o, problem, an);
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
    let input_bounds = qp.rows.iter().filter(|r| r.is_input_bound()).count();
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
    tracking_text(&mut o, qp);
    let ex = extras(problem, an, qp);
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
    let _ = writeln!(o, "\nok: the spec can be compiled");
    o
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
    Some(worst_of(compiled, &baked, count, seed))
}

/// [`worst_iterations`] on the baked QP.
fn worst_of(
    compiled: &crate::pipeline::Compiled,
    baked: &crate::bake::Baked,
    count: usize,
    seed: u64,
) -> u32 {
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
    worst
}

fn scalar_name(s: Scalar) -> &'static str {
    match s {
        Scalar::F64 => "f64",
        Scalar::F32 => "f32",
    }
}
