//! f32 that tells the truth (issue 15, item 1): an f32 controller reports solved (0)
//! only when its own a-posteriori error bound is within `ERROR_TOL_F32 (1 + max|u|)`,
//! and wherever it does, its input is that close to the exact solution of the same QP
//! at the same θ (the f64 reference engine, Clarabel with its polish, on the f32-rounded
//! θ). Checked on every bundled example (its reference closed loop and random states)
//! and on the random specs of `tests/differential.rs`'s generator. The returned input
//! never leaves the spec's input box (the f32 bounds are rounded inward).
//! `MPC_F32_PROBLEMS=n` sets the number of random specs (24 by default).

use crate::common;

use common::{CI, add_section5, random_spec};
use mpc_codegen::bake::{ERROR_TOL_F32, bake};
use mpc_codegen::engine::baked::BakedEngineF32;
use mpc_codegen::engine::reference::ReferenceEngine;
use mpc_codegen::pipeline::{self, Compiled};
use mpc_codegen::problem::Scalar;
use mpc_codegen::sim::StepEngine;
use mpc_codegen::verify::{Rng, random_samples};
use nalgebra::DVector;

/// Closed-loop steps per problem.
const LOOP_STEPS: usize = 60;
/// Random states per problem.
const RANDOM_STATES: usize = 60;

#[derive(Default, Debug)]
struct Stats {
    problems: usize,
    points: usize,
    solved: usize,
    inaccurate: usize,
    max_err_solved: f64,
    max_err_inaccurate: f64,
    failures: Vec<String>,
}

/// `v` rounded to f32 and back.
fn f32_round(v: &DVector<f64>) -> DVector<f64> {
    v.map(|x| f64::from(x as f32))
}

/// max_i |a_i - b_i| / (1 + max_i |b_i|): the measure of the documented tolerance.
fn err(a: &DVector<f64>, b: &DVector<f64>) -> f64 {
    let d = (a - b).amax();
    let e = d / (1.0 + b.amax());
    if e.is_nan() { f64::INFINITY } else { e }
}

/// Runs the f32 routine (warm, as the controller) along the reference closed loop of
/// `compiled` and at random states, against the f64 reference at the same θ.
fn check(mut compiled: Compiled, tag: &str, st: &mut Stats) {
    compiled.problem.codegen.scalar = Scalar::F32;
    let Ok(baked) = bake(&compiled.qp, &compiled.problem) else {
        return;
    };
    let Ok(mut reference) = ReferenceEngine::new(compiled.qp.clone()) else {
        return;
    };
    st.problems += 1;
    let p = &compiled.problem;
    let qp = &compiled.qp;
    let (nd, nv) = (qp.nd, qp.nv);
    let mut engine = BakedEngineF32::new(&baked).theta_level();
    let mut x = p.simulation.x0.clone();
    let mut u_prev = p.simulation.u_prev.clone();
    let randoms = random_samples(&compiled, RANDOM_STATES, 0x00F3_2ACC);
    for k in 0..LOOP_STEPS + randoms.len() {
        let (xs, up, w) = if k < LOOP_STEPS {
            (x.clone(), u_prev.clone(), p.reference_window(k as u64))
        } else {
            let (meas, up, w) = randoms[k - LOOP_STEPS].clone();
            if p.estimator.is_some() {
                // A random measurement: use a state of the right length instead.
                (DVector::from_fn(p.nx(), |i, _| meas[i % meas.len()]), up, w)
            } else {
                (meas, up, w)
            }
        };
        // θ's state part (x̂, d̂, v) with d̂ = 0 and v = v(k).
        let v = p.measured_at(k as u64);
        let mut state: Vec<f64> = xs.iter().copied().collect();
        state.extend(std::iter::repeat_n(0.0, nd));
        state.extend(v.iter().take(nv).copied());
        let xk = f32_round(&DVector::from_vec(state));
        let uk = f32_round(&up);
        let wk = f32_round(&w);
        let theta = qp.theta(&xk, &uk, &wk);
        let rs = reference.solve(&theta);
        let (u32s, s32, _) = engine.step(&xk, &uk, &wk);
        st.points += 1;
        let inside = u32s
            .iter()
            .enumerate()
            .all(|(i, u)| u.is_finite() && *u >= qp.u_min[i] && *u <= qp.u_max[i]);
        if !inside {
            st.failures.push(format!(
                "{tag} point {k}: input {u32s} outside the spec's box"
            ));
        }
        if rs.status == 0 {
            let e = err(&u32s, &rs.u);
            if s32 == 0 {
                st.solved += 1;
                st.max_err_solved = st.max_err_solved.max(e);
                if e > ERROR_TOL_F32 {
                    st.failures.push(format!(
                        "{tag} point {k}: reported solved with error {e:.2e} > {ERROR_TOL_F32:e}"
                    ));
                }
            } else if s32 == 1 {
                st.inaccurate += 1;
                st.max_err_inaccurate = st.max_err_inaccurate.max(e);
            }
        }
        if k < LOOP_STEPS {
            // The loop moves on with the reference's input (plant = model).
            let u = if rs.status >= 0 {
                rs.u.clone()
            } else {
                u_prev.clone()
            };
            x = &p.a * &x + &p.b * &u;
            if let Some(md) = p.measured.as_ref() {
                x += &md.bv * &v;
            }
            u_prev = u;
        }
    }
}

fn report(st: &Stats, label: &str) {
    eprintln!(
        "{label}: {} problems, {} points, {} solved (max error {:.2e}), {} reported 1 (max error {:.2e}), {} failures",
        st.problems,
        st.points,
        st.solved,
        st.max_err_solved,
        st.inaccurate,
        st.max_err_inaccurate,
        st.failures.len()
    );
    for f in st.failures.iter().take(10) {
        eprintln!("  {f}");
    }
}

/// Every bundled example in f32.
#[test]
fn examples_in_f32() {
    let mut st = Stats::default();
    let mut per: Vec<String> = Vec::new();
    for path in common::examples() {
        let compiled = pipeline::compile_file(&path).expect("example compiles");
        let name = path.file_stem().unwrap().to_string_lossy().to_string();
        let mut one = Stats::default();
        check(compiled, &name, &mut one);
        per.push(format!(
            "{name}: solved {}/{} (max {:.1e}), 1: {} (max {:.1e})",
            one.solved, one.points, one.max_err_solved, one.inaccurate, one.max_err_inaccurate
        ));
        st.problems += one.problems;
        st.points += one.points;
        st.solved += one.solved;
        st.inaccurate += one.inaccurate;
        st.max_err_solved = st.max_err_solved.max(one.max_err_solved);
        st.max_err_inaccurate = st.max_err_inaccurate.max(one.max_err_inaccurate);
        st.failures.extend(one.failures);
    }
    for l in &per {
        eprintln!("{l}");
    }
    report(&st, "examples in f32");
    assert!(st.failures.is_empty(), "{} failures", st.failures.len());
    // The cases: AFTI-16 and the quadcopter no longer report 1 on every step, and
    // across the examples most solved steps say so.
    assert!(
        st.solved * 4 > 3 * (st.solved + st.inaccurate),
        "only {} of {} reported solved",
        st.solved,
        st.solved + st.inaccurate
    );
}

/// The random specs of the differential test's generator, in f32.
#[test]
fn random_specs_in_f32() {
    let count: usize = std::env::var("MPC_F32_PROBLEMS")
        .ok()
        .and_then(|v| v.parse().ok())
        .unwrap_or(24);
    let mut st = Stats::default();
    let mut rng = Rng::new(0x0F32_0F32);
    let mut drawn_count = 0usize;
    while st.problems < count && drawn_count < count * 4 {
        drawn_count += 1;
        let drawn = random_spec(&mut rng, &format!("p{drawn_count}"), CI);
        let mut rng5 = Rng::new(0x5555 ^ drawn_count as u64);
        let drawn = add_section5(&mut rng5, drawn, 0.25);
        let Ok(compiled) = pipeline::compile_bytes(drawn.yaml.as_bytes()) else {
            continue;
        };
        let tag = format!("random {drawn_count} [{}]", drawn.features);
        check(compiled, &tag, &mut st);
    }
    report(&st, "random specs in f32");
    assert!(st.failures.is_empty(), "{} failures", st.failures.len());
    // The estimate is not vacuous: most solved steps are reported solved.
    assert!(
        st.solved * 3 > 2 * (st.solved + st.inaccurate),
        "only {} of {} reported solved",
        st.solved,
        st.solved + st.inaccurate
    );
}

/// The reproduction: the quadcopter's f32 input bound 2.4084 is not an f32; the
/// controller's bound is the largest f32 below it, and the input never exceeds 2.4084.
#[test]
fn f32_bounds_are_rounded_inward() {
    let path = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../examples/quadcopter.yaml");
    let mut compiled = pipeline::compile_file(&path).expect("quadcopter compiles");
    compiled.problem.codegen.scalar = Scalar::F32;
    let baked = bake(&compiled.qp, &compiled.problem).expect("bakes");
    let u_max = &baked
        .reals
        .iter()
        .find(|a| a.name == "u_max")
        .unwrap()
        .values;
    let u_min = &baked
        .reals
        .iter()
        .find(|a| a.name == "u_min")
        .unwrap()
        .values;
    for (i, v) in u_max.iter().enumerate() {
        assert!(
            *v <= compiled.qp.u_max[i],
            "u_max[{i}] = {v} above the spec's"
        );
        assert_eq!(f64::from(*v as f32), *v, "u_max[{i}] is an f32");
        assert!(compiled.qp.u_max[i] - v < 1e-6 * (1.0 + v.abs()));
    }
    for (i, v) in u_min.iter().enumerate() {
        assert!(
            *v >= compiled.qp.u_min[i],
            "u_min[{i}] = {v} below the spec's"
        );
        assert_eq!(f64::from(*v as f32), *v, "u_min[{i}] is an f32");
    }
    // The 2.4084 of the spec is not representable: rounded to nearest it would be above.
    assert!(compiled.qp.u_max.iter().any(|b| f64::from(*b as f32) > *b));
    let mut engine = BakedEngineF32::new(&baked);
    let mut rng = Rng::new(7);
    for (x, up, w) in random_samples(&compiled, 2000, 11) {
        let x = x.map(|v| v * (1.0 + 3.0 * rng.unit()));
        let (u, _, _) = engine.step(&x, &up, &w);
        for i in 0..u.len() {
            assert!(
                u[i] <= compiled.qp.u_max[i] && u[i] >= compiled.qp.u_min[i],
                "{u}"
            );
        }
    }
}
