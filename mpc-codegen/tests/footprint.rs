//! `codegen.footprint: small` (REFERENCE §1): on examples, the small controller's C and
//! Rust agree with the in-process small engine bit for bit (inputs, statuses,
//! iterations) in f64 and f32, and all of them with the reference engine's closed loop
//! (read from `tests/golden/<name>.csv`, which `golden.rs` holds to the reference engine
//! within 1e-7, so Clarabel does not run here again); a spec with `footprint: small`
//! compiles to the small tables. The examples run in parallel (`reuse::par_map`).

use crate::reuse;

use reuse::{golden_diff, golden_xu, par_map};

use mpc_codegen::bake::bake;
use mpc_codegen::emit::{c, rust};
use mpc_codegen::engine::baked::{BakedEngine, BakedEngineF32};
use mpc_codegen::engine::compiled::{self, optional_tool};
use mpc_codegen::engine::compiled_c;
use mpc_codegen::pipeline;
use mpc_codegen::problem::{Footprint, Scalar};
use mpc_codegen::sim::{StepEngine, simulate};
use mpc_codegen::trace::Trace;
use std::path::Path;

/// Examples with input, state and output bounds, move bounds, soft constraints, terminal
/// sets, tracking and an estimator among them.
const EXAMPLES: &[&str] = &[
    "afti16.yaml",
    "dc_servo.yaml",
    "quadcopter.yaml",
    "servo_load.yaml",
    "tracking_jump.yaml",
];

/// The largest relative difference of the inputs (relative to max(1, |b|)).
fn diff(a: &Trace, b: &Trace) -> f64 {
    let mut worst: f64 = 0.0;
    for (ra, rb) in a.rows.iter().zip(&b.rows) {
        for (x, y) in ra.u.iter().zip(rb.u.iter()) {
            worst = worst.max((x - y).abs() / 1f64.max(y.abs()));
        }
    }
    worst
}

/// Same bits of every input, same statuses and iterations.
fn identical(a: &Trace, b: &Trace) -> bool {
    a.rows.len() == b.rows.len()
        && a.rows.iter().zip(&b.rows).all(|(x, y)| {
            x.status == y.status
                && x.iterations == y.iterations
                && x.u
                    .iter()
                    .zip(y.u.iter())
                    .all(|(p, q)| p.to_bits() == q.to_bits())
        })
}

#[test]
fn small_controllers_agree_bit_for_bit_and_with_the_reference() {
    let have_cc = optional_tool(
        compiled::have_tool("gcc"),
        "the small-footprint C builds",
        "gcc is not installed",
    );
    let dir = Path::new(env!("CARGO_MANIFEST_DIR")).join("../examples");
    // One job per example and scalar: each builds and runs its own C (and Rust).
    let jobs: Vec<(&str, Scalar)> = EXAMPLES
        .iter()
        .flat_map(|n| [(*n, Scalar::F64), (*n, Scalar::F32)])
        .collect();
    let results = par_map(&jobs, |&(name, scalar)| {
        let mut failures = Vec::new();
        let compiled = pipeline::compile_file(&dir.join(name)).expect("example compiles");
        let steps = compiled.problem.simulation.steps;
        let p = &compiled.problem;
        let golden = golden_xu(&p.name, p.nx(), p.nu());
        {
            let mut problem = compiled.problem.clone();
            problem.codegen.scalar = scalar;
            problem.codegen.footprint = Footprint::Small;
            let baked = bake(&compiled.qp, &problem).expect("bakes");
            assert_eq!(baked.footprint(), Footprint::Small, "{name}");
            let mut engine: Box<dyn StepEngine> = match scalar {
                Scalar::F64 => Box::new(BakedEngine::new(&baked)),
                Scalar::F32 => Box::new(BakedEngineF32::new(&baked)),
            };
            let tb = simulate(&problem, steps, engine.as_mut());
            let tol = match scalar {
                Scalar::F64 => 1e-6,
                Scalar::F32 => 2e-3,
            };
            let d_ref = golden_diff(&tb, &golden, false);
            println!("{name} {scalar:?} small: vs reference {d_ref:.1e}");
            if d_ref.is_nan() || d_ref > tol {
                failures.push(format!("{name} {scalar:?}: small vs reference {d_ref:e}"));
            }
            if tb.rows.iter().any(|r| r.status < 0) {
                failures.push(format!("{name} {scalar:?}: an error status along the loop"));
            }
            if have_cc {
                let (h, s) = c::emit(&problem, &baked).expect("emits C");
                assert!(s.contains("_SMALL 1"), "{name}: the C is the small one");
                let mut ce = compiled_c::start_c_with(
                    &problem,
                    &h,
                    &s,
                    "gcc",
                    &["-O2", "-ffp-contract=off"],
                )
                .expect("the small C builds");
                let tc = simulate(&problem, steps, &mut ce.engine);
                if !identical(&tc, &tb) {
                    failures.push(format!(
                        "{name} {scalar:?}: small C differs from the small engine ({:e})",
                        diff(&tc, &tb)
                    ));
                }
            }
            if scalar == Scalar::F32 {
                let src = rust::emit(&problem, &baked).expect("emits Rust");
                let mut re = compiled::start_rust(&problem, &src).expect("the small Rust builds");
                let tru = simulate(&problem, steps, &mut re.engine);
                if !identical(&tru, &tb) {
                    failures.push(format!(
                        "{name} f32: small Rust differs from the small engine ({:e})",
                        diff(&tru, &tb)
                    ));
                }
            }
        }
        failures
    });
    let failures: Vec<String> = results.into_iter().flatten().collect();
    assert!(failures.is_empty(), "{}", failures.join("\n"));
}

#[test]
fn the_spec_key_selects_the_small_tables() {
    let base = "name: fp\nA: [[1.0, 0.1], [0.0, 1.0]]\nB: [[0.0], [0.1]]\nC: [[1.0, 0.0]]\nQ: 1.0\nR: 1.0\nN: 8\nconstraints:\n  u: {min: [-1.0], max: [1.0]}\n";
    let fast = pipeline::compile_bytes(base.as_bytes()).expect("compiles");
    let small = pipeline::compile_bytes(format!("{base}codegen:\n  footprint: small\n").as_bytes())
        .expect("compiles");
    assert_eq!(fast.problem.codegen.footprint, Footprint::Fast);
    assert_eq!(small.problem.codegen.footprint, Footprint::Small);
    let bf = bake(&fast.qp, &fast.problem).expect("bakes");
    let bs = bake(&small.qp, &small.problem).expect("bakes");
    assert_eq!(bf.footprint(), Footprint::Fast);
    assert_eq!(bs.footprint(), Footprint::Small);
    assert!(bs.target_estimate(Scalar::F32).tables < bf.target_estimate(Scalar::F32).tables);
}
