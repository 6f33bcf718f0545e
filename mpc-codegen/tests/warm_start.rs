//! The stage-shifted warm start along nominal closed loops.
//!
//! Between two steps of a closed loop whose plant is the model, the optimal input
//! sequence moves one stage on, and so does its active set: the constraint that was
//! active at stage s is active at stage s - 1 now. The kernel starts each solve from
//! the last working set shifted that way (`shift_map`), so after the first, cold
//! step every step of such a loop should need one iteration (the check that the
//! shifted set is optimal), or two where a new row enters at the end of the horizon.
//! Without the shift the oscillating masses need 24 iterations at step 1 (the
//! working set of 32 rows sits one stage off).

use mpc_codegen::bake::bake;
use mpc_codegen::engine::baked::BakedEngine;
use mpc_codegen::pipeline;
use mpc_codegen::sim::StepEngine;
use std::path::Path;

/// Iterations of each step of the spec's simulation, run on the baked kernel with its
/// warm start (the plant is the spec's simulation model), and per step whether the
/// reference window is the last one moved on by one stage with nothing new at its end
/// (a setpoint change breaks that, previewed or not).
fn loop_iterations(example: &str) -> (Vec<u32>, Vec<bool>) {
    let path = Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("../examples")
        .join(format!("{example}.yaml"));
    let c = pipeline::compile_file(&path).expect("compiles");
    let b = bake(&c.qp, &c.problem).expect("bakes");
    let mut eng = BakedEngine::new(&b);
    let sim = &c.problem.simulation;
    let (mut x, mut u_prev) = (sim.x0.clone(), sim.u_prev.clone());
    let p = c.problem.c.nrows();
    let mut its = Vec::new();
    let mut nominal = Vec::new();
    let mut last: Option<nalgebra::DVector<f64>> = None;
    for k in 0..sim.steps {
        let window = c.problem.reference_window(k as u64);
        nominal.push(last.as_ref().is_some_and(|w| {
            let n = w.len() - p;
            // Moved on by one stage, and the stage entering the window repeats the
            // last one: nothing new came into view.
            w.rows(p, n) == window.rows(0, n) && w.rows(n, p) == window.rows(n, p)
        }));
        let (u, status, it) = eng.step(&x, &u_prev, &window);
        last = Some(window);
        assert!(status >= 0, "{example} step {k}: status {status}");
        its.push(it);
        x = &sim.plant_a * &x + &sim.plant_b * &u;
        u_prev = u;
    }
    (its, nominal)
}

#[test]
fn shifted_warm_start_needs_one_iteration_on_nominal_loops() {
    // Regulation from a state that saturates the actuators over much of the horizon.
    // Steps at which a setpoint change comes into view are left out.
    for example in ["oscillating_masses", "quadcopter", "afti16"] {
        let (its, nominal) = loop_iterations(example);
        let worst_warm = its
            .iter()
            .zip(&nominal)
            .skip(1)
            .filter(|(_, n)| **n)
            .map(|(i, _)| *i)
            .max()
            .unwrap_or(0);
        println!(
            "{example}: cold first step {} iterations, worst warm step {worst_warm}",
            its[0]
        );
        assert!(its[0] > 2, "{example}: the first step starts cold");
        assert!(
            worst_warm <= 2,
            "{example}: a warm step took {worst_warm} iterations: {its:?}"
        );
    }
}

#[test]
fn a_moved_warm_start_updates_the_kept_factor() {
    // At step 1 of the oscillating masses the shifted working set (32 rows) differs from
    // the last one: the kept factor is updated for the rows the shift dropped and added
    // (`factor_updates` counts them since the factor was last built) instead of being
    // factored again from scratch (which would leave the count at 0), and the step's
    // solution is the cold-started one.
    let path = Path::new(env!("CARGO_MANIFEST_DIR")).join("../examples/oscillating_masses.yaml");
    let c = pipeline::compile_file(&path).expect("compiles");
    let b = bake(&c.qp, &c.problem).expect("bakes");
    let mut warm = BakedEngine::new(&b);
    let mut cold = BakedEngine::new(&b);
    cold.set_cold(true);
    let sim = &c.problem.simulation;
    let (mut x, mut u_prev) = (sim.x0.clone(), sim.u_prev.clone());
    let mut updated = 0;
    // (Steps 1 and 2: then the count of updates since the cold start's factor reaches
    // REFRESH_UPDATES and the warm start refactors by design.)
    for k in 0..3u64 {
        let window = c.problem.reference_window(k);
        let before = warm.active_rows();
        let (u, status, it) = warm.step(&x, &u_prev, &window);
        let (uc, status_c, _) = cold.step(&x, &u_prev, &window);
        assert_eq!((status, status_c), (0, 0), "step {k}");
        let err = (&u - &uc).amax();
        assert!(
            err < 1e-8 * (1.0 + uc.amax()),
            "step {k}: warm and cold differ by {err}"
        );
        if k > 0 && before > 0 && it == 1 {
            let upd = warm.factor_updates();
            println!("step {k}: {before} rows kept, {upd} factor updates, {it} iteration");
            assert!(
                upd > 0,
                "step {k}: the moved working set was factored from scratch"
            );
            updated += 1;
        }
        x = &sim.plant_a * &x + &sim.plant_b * &u;
        u_prev = u;
    }
    assert!(updated >= 2, "only {updated} warm steps kept a moved set");
}
