//! The runtime's verifier on a macro-built controller: it agrees with the reference
//! engine and violates no constraint.

mpc_macros::mpc!("../examples/double_integrator.yaml");
mpc_macros::mpc!("../examples/speed_tracking.yaml");
mpc_macros::mpc!("../examples/servo_load.yaml");
mpc_macros::mpc!("../examples/room_feedforward.yaml");
mpc_runtime::impl_controller!(double_integrator);
mpc_runtime::impl_controller!(speed_tracking);
mpc_runtime::impl_controller!(servo_load, estimator);
mpc_runtime::impl_controller!(room_feedforward, measured);

use std::path::Path;

fn spec(name: &str) -> std::path::PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("../examples")
        .join(name)
}

#[test]
fn verifier_finds_the_generated_controllers_equal_to_the_reference() {
    let r = mpc_runtime::std_support::verify(
        &spec("double_integrator.yaml"),
        double_integrator::Controller::new(),
    )
    .expect("verifies");
    assert!(r.max_input_diff < 1e-8, "{r:?}");
    assert_eq!(r.status_mismatches, 0);
    assert!(r.violations.is_empty(), "{:?}", r.violations);
    let r = mpc_runtime::std_support::verify(
        &spec("speed_tracking.yaml"),
        speed_tracking::Controller::new(),
    )
    .expect("verifies");
    assert!(r.max_input_diff < 1e-6, "{r:?}");
    assert!(r.violations.is_empty(), "{:?}", r.violations);
}

/// `mpc!` on REFERENCE §5 specs: an estimator (step on y, the estimate read back) and a
/// measured disturbance (set_measured), run by the runtime's verifier in the spec's own
/// closed loop (plant, load step, measured signal) beside the reference engine.
#[test]
fn macro_controllers_with_an_estimator_and_measured_disturbances_verify() {
    use mpc_runtime::Controller;
    const _: () = assert!(servo_load::HAS_ESTIMATOR && servo_load::ND == 1 && servo_load::NV == 0);
    const _: () = assert!(!room_feedforward::HAS_ESTIMATOR && room_feedforward::NV == 1);
    let r =
        mpc_runtime::std_support::verify(&spec("servo_load.yaml"), servo_load::Controller::new())
            .expect("verifies");
    assert!(r.max_input_diff < 1e-8, "{r:?}");
    assert_eq!(r.status_mismatches, 0);
    assert!(r.violations.is_empty(), "{:?}", r.violations);
    let r = mpc_runtime::std_support::verify(
        &spec("room_feedforward.yaml"),
        room_feedforward::Controller::new(),
    )
    .expect("verifies");
    assert!(r.max_input_diff < 1e-8, "{r:?}");
    assert!(r.violations.is_empty(), "{:?}", r.violations);
    // Through the trait: the step takes y (NY values), the estimate is [x^; d^] and
    // starts at [estimator.x0; 0].
    let mut c = servo_load::Controller::new();
    let mut est = [1.0; servo_load::NX + servo_load::ND];
    assert!(Controller::estimate(&c, &mut est));
    assert!(est.iter().all(|v| *v == 0.0));
    let mut u = [0.0; 1];
    let y = [0.1];
    let r0 = [0.0; servo_load::WINDOW];
    assert_eq!(
        Controller::step(&mut c, &[0.0; 3], &r0, &mut u),
        mpc_runtime::STATUS_BAD_DIMENSION
    );
    assert_eq!(Controller::step(&mut c, &y, &r0, &mut u), 0);
    assert!(Controller::estimate(&c, &mut est));
    assert!(est[0] > 0.0, "the filter moved x^0 towards y: {est:?}");
    // A non-finite y leaves the estimate as it was and returns the non-finite status.
    let before = est;
    assert_eq!(
        Controller::step(&mut c, &[f64::NAN], &r0, &mut u),
        servo_load::STATUS_NON_FINITE
    );
    assert!(Controller::estimate(&c, &mut est));
    assert_eq!(est, before);
    assert!(u[0].is_finite());
}

#[test]
fn trait_rejects_wrong_lengths() {
    use mpc_runtime::Controller;
    let mut c = double_integrator::Controller::new();
    let mut u = [0.0; 1];
    assert_eq!(
        Controller::step(&mut c, &[0.0; 3], &[0.0; double_integrator::WINDOW], &mut u),
        mpc_runtime::STATUS_BAD_DIMENSION
    );
    assert_eq!(
        Controller::step(
            &mut c,
            &[1.0, 0.0],
            &[0.0; double_integrator::WINDOW],
            &mut u
        ),
        0
    );
    assert!(u[0] < 0.0);
}

/// Two different generated controllers on four threads give bit-identical inputs to a
/// sequential run (no shared state: every controller owns its workspace).
#[test]
fn controllers_on_threads_match_a_sequential_run() {
    fn run_di(steps: usize) -> Vec<u64> {
        let mut c = double_integrator::Controller::new();
        let mut x = [3.0, 0.0];
        let r = [0.0; double_integrator::WINDOW];
        let (a, b) = (&double_integrator::MODEL_A, &double_integrator::MODEL_B);
        (0..steps)
            .map(|_| {
                let (u, _) = c.step(&x, &r);
                x = [
                    a[0] * x[0] + a[1] * x[1] + b[0] * u[0],
                    a[2] * x[0] + a[3] * x[1] + b[1] * u[0],
                ];
                u[0].to_bits()
            })
            .collect()
    }
    fn run_st(steps: usize) -> Vec<u64> {
        let mut c = speed_tracking::Controller::new();
        let mut x = [0.0; 2];
        let mut r = [0.0; speed_tracking::WINDOW];
        let (a, b) = (&speed_tracking::MODEL_A, &speed_tracking::MODEL_B);
        (0..steps as u64)
            .map(|k| {
                speed_tracking::reference(k, &mut r);
                let (u, _) = c.step(&x, &r);
                x = [
                    a[0] * x[0] + a[1] * x[1] + b[0] * u[0],
                    a[2] * x[0] + a[3] * x[1] + b[1] * u[0],
                ];
                u[0].to_bits()
            })
            .collect()
    }
    let (seq_di, seq_st) = (run_di(120), run_st(300));
    let handles: Vec<_> = (0..4)
        .map(|t| std::thread::spawn(move || if t % 2 == 0 { run_di(120) } else { run_st(300) }))
        .collect();
    for (t, h) in handles.into_iter().enumerate() {
        let got = h.join().expect("thread");
        assert_eq!(
            got,
            if t % 2 == 0 {
                seq_di.clone()
            } else {
                seq_st.clone()
            },
            "thread {t}"
        );
    }
}
