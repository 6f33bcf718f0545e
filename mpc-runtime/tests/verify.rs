//! The runtime's verifier on a macro-built controller: it agrees with the reference
//! engine and violates no constraint.

mpc_macros::mpc!("../examples/double_integrator.yaml");
mpc_macros::mpc!("../examples/speed_tracking.yaml");
mpc_runtime::impl_controller!(double_integrator);
mpc_runtime::impl_controller!(speed_tracking);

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
