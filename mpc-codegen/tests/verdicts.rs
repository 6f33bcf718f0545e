//! Verdicts and resources of `check` and generation (issue 14, items 10, 12, 13):
//!
//! * soft constraints no longer make a cold start spend one iteration per slack (the
//!   kernel seeds its cold working set with the slack bounds), and `check` warns when
//!   sampled states reach the iteration cap;
//! * specs that could never solve (values beyond the QP routine's range, empty state or
//!   terminal polyhedra) are refused with the key;
//! * the largest specs the front end allows are refused with the key `N` before
//!   anything is built, and the estimate of the baked tables is conservative;
//! * the invariant terminal set stops within its work budget with the key
//!   `constraints.terminal` and a hint that fits a model whose states are all bounded.

use std::time::{Duration, Instant};

use mpc_codegen::bake::status;
use mpc_codegen::engine::baked::BakedEngine;
use mpc_codegen::pipeline::{self, Compiled};

fn compile(spec: &str) -> Compiled {
    pipeline::compile_bytes(spec.as_bytes()).expect("spec compiles")
}

fn refused(spec: &str) -> mpc_codegen::spec::SpecError {
    match pipeline::compile_bytes(spec.as_bytes()) {
        Ok(_) => panic!("accepted:\n{spec}"),
        Err(e) => e,
    }
}

/// examples/speed_tracking.yaml with soft output and state constraints, a state
/// polyhedron and a terminal polyhedron (N = 20): 80 slacks.
const SOFT: &str = "\
name: soft_speed
dt: 0.1
continuous: true
A: [[-0.05, 1.0], [0.0, -2.0]]
B: [[0.0], [2.0]]
C: [[1.0, 0.0]]
Q: {diag: [10.0, 0.1]}
R: 1.0
S: {diag: [2.0]}
N: 20
constraints:
  u:  {min: [-3.0], max: [2.0]}
  du: {min: [-0.3], max: [0.3]}
  x:  {P: [[1.0, 0.5], [-1.0, 0.5]], q: [22.0, 4.0]}
  y:  {min: [0.0], max: [20.0]}
  terminal: {P: [[1.0, 0.0], [-1.0, 0.0], [0.0, 1.0], [0.0, -1.0]], q: [21.0, 1.0, 3.0, 3.0]}
  soft: {x: 100.0, y: 1000.0}
trajectory:
  points: [[0.0], [5.0], [12.0], [8.0], [15.0], [10.0], [0.0]]
  hold: 80
simulation: {x0: [0.0, 0.0], steps: 600}
";

#[test]
fn cold_starts_with_soft_constraints_stay_well_below_the_cap() {
    let c = compile(SOFT);
    assert_eq!(c.qp.nslack, 80);
    let mut cold = BakedEngine::from_qp(&c.qp, &c.problem).expect("bake");
    cold.set_cold(true);
    let thetas = mpc_codegen::verify::random_thetas(
        &c,
        mpc_codegen::report::WORST_ITERATION_SAMPLES,
        mpc_codegen::report::WORST_ITERATION_SEED,
    );
    let (mut capped, mut worst) = (0, 0);
    for th in &thetas {
        let s = cold.solve(th);
        capped += usize::from(s.status == status::MAX_ITERATIONS);
        worst = worst.max(s.iterations);
    }
    // Before the seeded cold start: 165 of 200 at the cap of 100, every cold solve at
    // least 80 iterations (one per slack bound). Now at most 69.
    assert_eq!(
        capped,
        0,
        "{capped} of {} cold starts at the cap",
        thetas.len()
    );
    assert!(worst <= 75, "worst cold start {worst} iterations");
    // The closed loop of the spec: a fresh controller starts from the seed rows too.
    let mut warm = BakedEngine::from_qp(&c.qp, &c.problem).expect("bake");
    let trace = mpc_codegen::sim::simulate(&c.problem, c.problem.simulation.steps, &mut warm);
    let first = trace.rows.first().map_or(0, |r| r.iterations);
    let loop_worst = trace.rows.iter().map(|r| r.iterations).max().unwrap_or(0);
    assert!(first < 40, "first step {first} iterations");
    assert!(loop_worst < 40, "closed loop worst {loop_worst}");
    assert!(trace.rows.iter().all(|r| r.status == 0));
}

#[test]
fn check_warns_when_sampled_states_reach_the_cap() {
    let spec = format!("{SOFT}codegen: {{max_iter: 5}}\n");
    let c = compile(&spec);
    let v = mpc_codegen::report::json(&c.problem, &c.analysis, &c.qp);
    assert_eq!(v["worst_iterations"], 5);
    let warned = v["warnings"].as_array().expect("warnings").iter().any(|w| {
        w.as_str().is_some_and(|s| {
            s.starts_with("codegen.max_iter: sampled states reach the iteration cap")
        })
    });
    assert!(warned, "{}", v["warnings"]);
    let text = mpc_codegen::report::text(&c.problem, &c.analysis, &c.qp, "spec");
    assert!(!text.contains("warnings: none"), "{text}");
    // Within the cap: no such warning.
    let c = compile(SOFT);
    let v = mpc_codegen::report::json(&c.problem, &c.analysis, &c.qp);
    let w = v["worst_iterations"].as_u64().expect("worst");
    let warned = v["warnings"].as_array().expect("warnings").iter().any(|s| {
        s.as_str()
            .is_some_and(|s| s.starts_with("codegen.max_iter"))
    });
    assert_eq!(warned, w >= 100, "worst {w}: {}", v["warnings"]);
}

#[test]
fn check_warns_when_sampled_states_come_near_the_cap() {
    // AFTI-16's worst sampled count w at the default cap, then a cap of w + 1: near the
    // cap (within a fifth of it) but not at it.
    let path = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../examples/afti16.yaml");
    let mut c = mpc_codegen::pipeline::compile_file(&path).expect("afti16 compiles");
    let near = |v: &serde_json::Value| {
        v["warnings"].as_array().expect("warnings").iter().any(|s| {
            s.as_str()
                .is_some_and(|s| s.starts_with("codegen.max_iter: sampled states need up to"))
        })
    };
    let v = mpc_codegen::report::json(&c.problem, &c.analysis, &c.qp);
    let w = v["worst_iterations"].as_u64().expect("worst");
    assert!((4..80).contains(&w), "worst {w}");
    assert!(!near(&v), "{}", v["warnings"]);
    c.problem.codegen.max_iter = w as usize + 1;
    let v = mpc_codegen::report::json(&c.problem, &c.analysis, &c.qp);
    assert_eq!(v["worst_iterations"].as_u64(), Some(w), "{}", v["warnings"]);
    assert!(near(&v), "{}", v["warnings"]);
}

const BASE: &str = "\
name: base
A: [[1.0, 0.1], [0.0, 1.0]]
B: [[0.005], [0.1]]
C: [[1.0, 0.0]]
Q: {diag: [1.0, 0.1]}
R: 0.1
N: 10
";

#[test]
fn specs_that_could_never_solve_are_refused_with_the_key() {
    let cons = "constraints:\n  u: {min: [-1.0], max: [1.0]}\n";
    let cases: Vec<(String, &str, &str)> = vec![
        (
            format!("{BASE}{cons}simulation: {{x0: [1.0e101, 0.0]}}\n"),
            "simulation.x0[0]",
            "beyond",
        ),
        (
            format!("{BASE}{cons}simulation: {{u_prev: [-2.0e100]}}\n"),
            "simulation.u_prev[0]",
            "beyond",
        ),
        (
            format!("{BASE}{cons}trajectory: {{points: [[0.0], [1.0e300]], hold: 5}}\n"),
            "trajectory.points[1]",
            "beyond",
        ),
        (
            format!("{BASE}constraints:\n  x: {{P: [[1.0, 0.0], [-1.0, 0.0]], q: [1.0, -2.0]}}\n"),
            "constraints.x.P",
            "empty",
        ),
        (
            format!(
                "{BASE}constraints:\n  u: {{min: [-1.0], max: [1.0]}}\n  terminal: {{P: [[0.0, 1.0], [0.0, -1.0]], q: [-1.0, 0.5]}}\n"
            ),
            "constraints.terminal.P",
            "empty",
        ),
        (
            format!(
                "{BASE}constraints:\n  x: {{min: [-1.0, -1.0], max: [1.0, 1.0]}}\n  terminal: {{P: [[1.0, 0.0]], q: [-3.0]}}\n"
            ),
            "constraints.terminal",
            "in common",
        ),
        (
            format!(
                "{BASE}constraints:\n  x: {{min: [-1.0, -1.0], max: [1.0, 1.0], P: [[1.0, 1.0]], q: [-5.0]}}\n"
            ),
            "constraints.x",
            "in common",
        ),
    ];
    for (spec, path, word) in &cases {
        let e = refused(spec);
        assert!(
            e.path.starts_with(path),
            "expected the key {path}, got {e}\n{spec}"
        );
        assert!(e.loc.is_some(), "no line: {e}");
        assert!(e.message.contains(word), "{e}");
    }
    // The edges stay accepted: a value at the bound, a flat polyhedron, a soft state
    // polyhedron beside a box it misses (the slacks make it feasible).
    compile(&format!("{BASE}{cons}simulation: {{x0: [1.0e100, 0.0]}}\n"));
    compile(&format!(
        "{BASE}constraints:\n  x: {{P: [[1.0, 0.0], [-1.0, 0.0]], q: [2.0, -2.0]}}\n"
    ));
    compile(&format!(
        "{BASE}constraints:\n  x: {{min: [-1.0, -1.0], max: [1.0, 1.0], P: [[1.0, 1.0]], q: [-5.0]}}\n  soft: {{x: 100.0}}\n"
    ));
}

fn all_bounds(m: usize, horizon: usize) -> String {
    let b = |v: f64| {
        let x: Vec<String> = (0..m).map(|_| format!("{v:?}")).collect();
        x.join(", ")
    };
    let bcols: Vec<String> = (0..m)
        .map(|i| format!("{}", 0.005 * (i + 1) as f64))
        .collect();
    let bcols2: Vec<String> = (0..m)
        .map(|i| format!("{}", 0.1 / (i + 1) as f64))
        .collect();
    format!(
        "\
name: largest
A: [[1.0, 0.1], [0.0, 1.0]]
B: [[{}], [{}]]
C: [[1.0, 0.0]]
Q: {{diag: [1.0, 0.1]}}
R: {{diag: [{}]}}
N: {horizon}
constraints:
  u: {{min: [{}], max: [{}]}}
  du: {{min: [{}], max: [{}]}}
  x: {{min: [-10.0, -2.0], max: [10.0, 2.0]}}
  y: {{min: [-9.0], max: [9.0]}}
simulation: {{x0: [1.0, 0.0], steps: 5}}
",
        bcols.join(", "),
        bcols2.join(", "),
        b(0.1),
        b(-1.0),
        b(1.0),
        b(-0.5),
        b(0.5)
    )
}

#[test]
fn the_largest_specs_are_refused_before_anything_is_built() {
    // n = 2, m = 2, N = 1000 with every bound: 3 min 10 s and 14.3 GB before.
    let t = Instant::now();
    let e = refused(&all_bounds(2, 1000));
    assert_eq!(e.path, "N", "{e}");
    assert!(e.loc.is_some(), "{e}");
    assert!(e.message.contains("horizon N = 1000"), "{e}");
    assert!(t.elapsed() < Duration::from_secs(20), "{:?}", t.elapsed());
    // m = 1, N = 150 with every bound is accepted, and the estimate of the baked tables
    // is conservative but close.
    let c = compile(&all_bounds(1, 150));
    let (nz, _, _, _, est) = mpc_codegen::analysis::sanity::estimate(&c.problem);
    assert_eq!(nz, c.qp.nz);
    let baked = mpc_codegen::bake::bake(&c.qp, &c.problem).expect("bake");
    let actual: usize = baked.reals.iter().map(|a| a.values.len()).sum();
    assert!(est >= actual, "estimate {est} below the baked {actual}");
    assert!(
        est <= actual * 3 / 2,
        "estimate {est} far above the baked {actual}"
    );
    // Many rows and few variables: the baked-table limit (n = 50 bounded states,
    // m = 1, N = 150: 150 variables, 7650 distinct rows, about 2.7 million values).
    let e = refused(&chain(50, 150));
    assert_eq!(e.path, "N", "{e}");
    assert!(e.message.contains("million values"), "{e}");
    compile(&chain(50, 100));
}

/// n states in a chain, one input, every state bounded.
fn chain(n: usize, horizon: usize) -> String {
    let mut a = vec![vec![0.0f64; n]; n];
    for (i, row) in a.iter_mut().enumerate() {
        row[i] = 0.95;
        if i + 1 < n {
            row[i + 1] = 0.05;
        }
    }
    let mut b = vec![vec![0.0f64; 1]; n];
    b[n - 1][0] = 0.1;
    let mut c = vec![vec![0.0f64; n]; 1];
    c[0][0] = 1.0;
    let rep = |v: &str, k: usize| vec![v; k].join(", ");
    format!(
        "name: chain\nA: {}\nB: {}\nC: {}\nQ: {{diag: [{}]}}\nR: 0.1\nN: {horizon}\nconstraints:\n  u: {{min: [-1.0], max: [1.0]}}\n  x: {{min: [{}], max: [{}]}}\nsimulation: {{x0: [{}], steps: 5}}\n",
        mat(&a),
        mat(&b),
        mat(&c),
        rep("1.0", n),
        rep("-5.0", n),
        rep("5.0", n),
        rep("0.1", n)
    )
}

fn mat(m: &[Vec<f64>]) -> String {
    let rows: Vec<String> = m
        .iter()
        .map(|r| {
            let v: Vec<String> = r.iter().map(|x| format!("{x:?}")).collect();
            format!("[{}]", v.join(", "))
        })
        .collect();
    format!("[{}]", rows.join(", "))
}

/// n states as n/2 weakly coupled double integrators, every state and input bounded,
/// `terminal: invariant`.
fn invariant_spec(n: usize) -> String {
    let k = n / 2;
    let mut a = vec![vec![0.0f64; n]; n];
    let mut b = vec![vec![0.0f64; k]; n];
    for i in 0..k {
        a[2 * i][2 * i] = 1.0;
        a[2 * i][2 * i + 1] = 0.1;
        a[2 * i + 1][2 * i + 1] = 1.0;
        b[2 * i][i] = 0.005;
        b[2 * i + 1][i] = 0.1;
        if i + 1 < k {
            a[2 * i + 1][2 * i + 2] = 0.01;
        }
    }
    let rep = |v: &str, c: usize| vec![v; c].join(", ");
    let mut c = vec![vec![0.0f64; n]; 1];
    c[0][0] = 1.0;
    format!(
        "name: inv\nA: {}\nB: {}\nC: {}\nQ: {{diag: [{}]}}\nR: {{diag: [{}]}}\nN: 5\nconstraints:\n  u: {{min: [{}], max: [{}]}}\n  x: {{min: [{}], max: [{}]}}\n  terminal: invariant\nsimulation: {{x0: [{}], steps: 5}}\n",
        mat(&a),
        mat(&b),
        mat(&c),
        rep("1.0", n),
        rep("0.1", k),
        rep("-1.0", k),
        rep("1.0", k),
        rep("-5.0", n),
        rep("5.0", n),
        rep("0.1", n)
    )
}

#[test]
fn the_invariant_set_stops_within_its_budget_with_the_key_and_a_fitting_hint() {
    // Small: built as before.
    let c = compile(&invariant_spec(4));
    assert!(c.qp.invariant.as_ref().is_some_and(|s| !s.is_empty()));
    // n = 24 took 407 s before; now it stops at the work budget.
    let t = Instant::now();
    let e = refused(&invariant_spec(24));
    let took = t.elapsed();
    assert_eq!(e.path, "constraints.terminal", "{e}");
    assert!(e.message.contains("too costly"), "{e}");
    // Every state is bounded: "bound every state" would be wrong advice.
    assert!(!e.hint.contains("bound every state"), "{e}");
    assert!(e.hint.contains("terminal: equality"), "{e}");
    assert!(took < Duration::from_secs(120), "took {took:?}");
}
