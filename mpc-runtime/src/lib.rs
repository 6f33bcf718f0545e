//! # mpc-runtime
//!
//! The small runtime that generated controllers plug into.
//!
//! * `no_std` core (always): the [`Controller`] trait every generated controller
//!   implements, and the status convention of SPEC §4.
//! * `std` feature (with the Rust emitter, issue 4): the closed-loop runner, the
//!   constraint checker and the verifier that runs a generated controller beside the
//!   reference engine and reports the largest difference.
//!
//! Generated code depends on nothing, not even on this crate: implementing the trait
//! is an option the emitter offers, so nalgebra and clarabel never reach a target.
#![no_std]
#![forbid(unsafe_code)]

/// Status of one controller step (SPEC §4): 0 solved, > 0 a usable input that is not
/// optimal (e.g. the iteration cap), < 0 an error (non-finite input, infeasible).
pub type Status = i32;

/// A generated MPC controller.
pub trait Controller {
    /// The scalar type (`f64` or `f32`).
    type Real: Copy;
    /// Number of states.
    const NX: usize;
    /// Number of inputs.
    const NU: usize;
    /// Number of outputs.
    const NY: usize;
    /// Prediction horizon.
    const N: usize;
    /// One step: the state x (NX values) and the reference window r(k..k+N)
    /// (NY·(N+1) values) give the input u (NU values). The applied u becomes u(k-1)
    /// of the next step.
    fn step(&mut self, x: &[Self::Real], r: &[Self::Real], u: &mut [Self::Real]) -> Status;
}
