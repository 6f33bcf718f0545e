//! The JSON side of the report: `check --json` (REFERENCE §3), the closed-loop verdict
//! and the error object. Its own module so that it can be left out with serde_json
//! (feature `json`).

use nalgebra::{Complex, DMatrix, DVector};
use serde_json::{Map, Value, json};

use super::*;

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

/// The JSON object of `check --json`.
pub fn json(problem: &Problem, an: &Analysis, qp: &ParametricQp) -> Value {
    json_of(problem, an, qp, &extras(problem, an, qp))
}

/// [`json()`] and [`text_verdict`] of one spec, baking and sampling its closed loop once
/// for both (what `check` computes is the costly part for long horizons).
pub fn json_and_text(
    problem: &Problem,
    an: &Analysis,
    qp: &ParametricQp,
    source: &str,
) -> (Value, String, bool) {
    let ex = extras(problem, an, qp);
    let (text, ok) = text_of(problem, an, qp, source, &ex);
    (json_of(problem, an, qp, &ex), text, ok)
}

fn json_of(problem: &Problem, an: &Analysis, qp: &ParametricQp, ex: &Extras) -> Value {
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
    if let Some((fast, small)) = ex.target {
        let one = |t: TargetEstimate| json!({"flash_bytes": t.flash, "ram_bytes": t.ram, "tables_bytes": t.tables});
        o.insert(
            "footprint".into(),
            json!({
                "in_use": footprint_name(problem.codegen.footprint),
                "scalar": scalar_name(problem.codegen.scalar),
                "fast": one(fast),
                "small": one(small),
            }),
        );
    }
    let loop_ok = ex.verdict.as_ref().is_none_or(LoopVerdict::ok);
    o.insert("ok".into(), json!(loop_ok));
    o.insert(
        "closed_loop".into(),
        ex.verdict.as_ref().map_or(Value::Null, loop_json),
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
    // The spec's names and units (REFERENCE §1): only the groups it labels, one string
    // per signal ("" where a name or unit is not given).
    let l = &problem.labels;
    if !l.is_empty() {
        let mut names = serde_json::Map::new();
        let mut units = serde_json::Map::new();
        for (sym, group) in [("x", &l.x), ("u", &l.u), ("y", &l.y)] {
            if group.is_empty() {
                continue;
            }
            names.insert(
                sym.into(),
                json!(group.iter().map(|g| &g.name).collect::<Vec<_>>()),
            );
            units.insert(
                sym.into(),
                json!(group.iter().map(|g| &g.unit).collect::<Vec<_>>()),
            );
        }
        o.insert("names".into(), Value::Object(names));
        o.insert("units".into(), Value::Object(units));
    }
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

/// The `closed_loop` object of `check --json`.
pub fn loop_json(v: &LoopVerdict) -> Value {
    let first = v.first.as_ref().map(|f| {
        json!({
            "step": f.step,
            "status": f.status,
            "meaning": status_meaning(f.status),
            "x": jvec(&f.x),
            "u_prev": jvec(&f.u_prev),
            "r": jvec(&f.r),
            "qp_feasible": f.qp_feasible,
            "conflict": f.conflict.iter().map(|g| json!({
                "key": g.key,
                "line": g.loc.map(|l| l.line),
                "column": g.loc.map(|l| l.column),
                "bound": g.bound,
                "stages": g.stages,
                "violation": jnum(g.violation),
            })).collect::<Vec<_>>(),
            "help": f.help,
        })
    });
    json!({
        "steps": v.steps,
        "failed_steps": v.failed_steps,
        "ok": v.ok(),
        "first_failure": first,
    })
}

/// The JSON object `check --json` and `verify --json` print for a rejected spec:
/// `{"ok": false, "error": {"file", "path", "line", "column", "message", "hint"}}`
/// (line and column null where unknown, path empty for the whole file).
pub fn error_json(e: &crate::spec::SpecError, file: &str) -> Value {
    json!({
        "ok": false,
        "error": {
            "file": file,
            "path": e.path,
            "line": e.loc.map(|l| l.line),
            "column": e.loc.map(|l| l.column),
            "message": e.message,
            "hint": e.hint,
        }
    })
}
