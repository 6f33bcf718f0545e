//! # mpc-runtime
//!
//! The small runtime that generated controllers plug into.
//!
//! * `no_std` core (always): the [`Controller`] trait, the [`Scalar`] conversions and
//!   the status convention of SPEC §4, plus [`impl_controller!`], which implements the
//!   trait for a module emitted by `mpc-gen` or `mpc!` (the emitted code itself depends
//!   on nothing, not even on this crate).
//! * `std` feature: [`std_support`] — the closed-loop runner, the constraint checker
//!   and the verifier that runs a generated controller beside the reference engine and
//!   reports the largest difference. This part uses the generator (nalgebra, clarabel);
//!   the core never does.
#![no_std]
#![forbid(unsafe_code)]

#[cfg(feature = "std")]
extern crate std;

#[cfg(feature = "std")]
pub mod std_support;

/// Status of one controller step (SPEC §4): 0 solved, > 0 a usable input that is not
/// optimal (e.g. the iteration cap), < 0 an error (non-finite input, infeasible).
pub type Status = i32;

/// Status returned by [`Controller::step`] for slices of the wrong length.
pub const STATUS_BAD_DIMENSION: Status = -4;

/// The scalar types of generated controllers.
pub trait Scalar: Copy + Default + PartialOrd {
    /// Convert from f64 (rounding for f32).
    fn from_f64(v: f64) -> Self;
    /// Convert to f64 (exact).
    fn to_f64(self) -> f64;
}

impl Scalar for f64 {
    fn from_f64(v: f64) -> Self {
        v
    }
    fn to_f64(self) -> f64 {
        self
    }
}

impl Scalar for f32 {
    fn from_f64(v: f64) -> Self {
        v as f32
    }
    fn to_f64(self) -> f64 {
        f64::from(self)
    }
}

/// A generated MPC controller.
pub trait Controller {
    /// The scalar type (`f64` or `f32`).
    type Real: Scalar;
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
    /// of the next step. Slices of the wrong length give [`STATUS_BAD_DIMENSION`] and
    /// leave u unchanged.
    fn step(&mut self, x: &[Self::Real], r: &[Self::Real], u: &mut [Self::Real]) -> Status;
    /// Overrides u(k-1) (NU values; other lengths are ignored).
    fn set_u_prev(&mut self, u: &[Self::Real]);
    /// The spec's reference window for step k (NY·(N+1) values).
    fn reference(k: u64, r: &mut [Self::Real]);
    /// QP iterations of the last step.
    fn last_iterations(&self) -> u32;
}

/// Implements [`Controller`] for the `Controller` type of a generated module:
/// `mpc_runtime::impl_controller!(speed_tracking);`.
#[macro_export]
macro_rules! impl_controller {
    ($m:ident) => {
        impl $crate::Controller for $m::Controller {
            type Real = $m::Real;
            const NX: usize = $m::NX;
            const NU: usize = $m::NU;
            const NY: usize = $m::NY;
            const N: usize = $m::N;
            fn step(
                &mut self,
                x: &[$m::Real],
                r: &[$m::Real],
                u: &mut [$m::Real],
            ) -> $crate::Status {
                let (Ok(x), Ok(r)) = (
                    <&[$m::Real; $m::NX]>::try_from(x),
                    <&[$m::Real; $m::WINDOW]>::try_from(r),
                ) else {
                    return $crate::STATUS_BAD_DIMENSION;
                };
                if u.len() != $m::NU {
                    return $crate::STATUS_BAD_DIMENSION;
                }
                let (out, status) = $m::Controller::step(self, x, r);
                for (d, s) in u.iter_mut().zip(out.iter()) {
                    *d = *s;
                }
                status
            }
            fn set_u_prev(&mut self, u: &[$m::Real]) {
                if let Ok(u) = <&[$m::Real; $m::NU]>::try_from(u) {
                    $m::Controller::set_u_prev(self, u);
                }
            }
            fn reference(k: u64, r: &mut [$m::Real]) {
                if let Ok(r) = <&mut [$m::Real; $m::WINDOW]>::try_from(r) {
                    $m::reference(k, r);
                }
            }
            fn last_iterations(&self) -> u32 {
                $m::Controller::last_iterations(self)
            }
        }
    };
}
