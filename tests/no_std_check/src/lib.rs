//! Emitted controllers in a `#![no_std]`, `#![forbid(unsafe_code)]` crate: this crate
//! building at all is the test (it links no `std`, so any use of it, of allocation or of
//! `unsafe` in the generated code fails the build). Two controllers side by side, one
//! f64 with a trajectory and an invariant terminal set, one with linear interpolation.
#![no_std]
#![forbid(unsafe_code)]

mpc_macros::mpc!("../../examples/double_integrator.yaml");
mpc_macros::mpc!("../../examples/dc_motor.yaml");

/// One step of each controller from the origin (keeps both modules used).
pub fn step_both() -> (f64, f64) {
    let mut a = double_integrator::Controller::new();
    let mut b = dc_motor::Controller::new();
    let ra = [0.0; double_integrator::WINDOW];
    let mut rb = [0.0; dc_motor::WINDOW];
    dc_motor::reference(50, &mut rb);
    let (ua, _) = a.step(&[1.0, 0.0], &ra);
    let (ub, _) = b.step(&[0.0; dc_motor::NX], &rb);
    (ua[0], ub[0])
}

#[cfg(test)]
mod tests {
    #[test]
    fn both_controllers_step() {
        let (ua, ub) = super::step_both();
        assert!(
            (-1.0..0.0).contains(&ua),
            "pushes back towards the origin: {ua}"
        );
        assert!(ub > 0.0 && ub <= 12.0, "drives towards the ramp: {ub}");
    }
}
