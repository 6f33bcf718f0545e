//! # mpc-runtime
//!
//! The small runtime that generated controllers plug into.
//!
//! * `no_std` core (always): the [`Controller`] trait, the [`Scalar`] conversions and
//!   the status convention of REFERENCE §4, plus [`impl_controller!`], which implements the
//!   trait for a module emitted by `mpc-gen` or `mpc!` (the emitted code itself depends
//!   on nothing, not even on this crate).
//! * `std` feature: `std_support` — the closed-loop runner, the constraint checker
//!   and the verifier that runs a generated controller beside the reference engine and
//!   reports the largest difference. This part uses the generator (nalgebra, clarabel);
//!   the core never does.
#![no_std]
#![forbid(unsafe_code)]

#[cfg(feature = "std")]
extern crate std;

#[cfg(feature = "std")]
pub mod std_support;

/// Status of one controller step (REFERENCE §4): 0 solved, > 0 a usable input that is not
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
    /// Disturbance states the controller's estimator tracks (0 without an estimator).
    const ND: usize = 0;
    /// Measured disturbances fed forward (0 without them).
    const NV: usize = 0;
    /// Whether the controller estimates its state from the measured output: then
    /// [`Controller::step`] takes y(k) (NY values) instead of x(k).
    const HAS_ESTIMATOR: bool = false;
    /// One step: the state x (NX values; with an estimator the measured output y, NY
    /// values) and the reference window r(k..k+N) (NY·(N+1) values) give the input u
    /// (NU values). The applied u becomes u(k-1) of the next step. Slices of the wrong
    /// length give [`STATUS_BAD_DIMENSION`] and leave u unchanged.
    fn step(&mut self, x: &[Self::Real], r: &[Self::Real], u: &mut [Self::Real]) -> Status;
    /// Gives the measured disturbance v(k) (NV values) for the next step; ignored by
    /// controllers without measured disturbances and for other lengths.
    fn set_measured(&mut self, v: &[Self::Real]) {
        let _ = v;
    }
    /// The current estimate [x̂; d̂] into `out` (NX + ND values); false (and `out`
    /// untouched) without an estimator or for another length.
    fn estimate(&self, out: &mut [Self::Real]) -> bool {
        let _ = out;
        false
    }
    /// Overrides u(k-1) (NU values; other lengths are ignored).
    fn set_u_prev(&mut self, u: &[Self::Real]);
    /// The spec's reference window for step k (NY·(N+1) values).
    fn reference(k: u64, r: &mut [Self::Real]);
    /// QP iterations of the last step.
    fn last_iterations(&self) -> u32;
}

/// Implements [`Controller`] for the `Controller` type of a generated module:
/// `mpc_runtime::impl_controller!(speed_tracking);`. For a controller with measured
/// disturbances and/or an estimator, name them:
/// `impl_controller!(room, measured)`, `impl_controller!(motor, estimator)`,
/// `impl_controller!(plant, estimator, measured)`.
#[macro_export]
macro_rules! impl_controller {
    ($m:ident) => {
        $crate::impl_controller!(@impl $m, {}, {});
    };
    ($m:ident, measured) => {
        $crate::impl_controller!(@impl $m, {}, { $crate::impl_controller!(@measured $m); });
    };
    ($m:ident, estimator) => {
        $crate::impl_controller!(@impl $m, { $crate::impl_controller!(@estimate $m); }, {});
    };
    ($m:ident, estimator, measured) => {
        $crate::impl_controller!(
            @impl $m,
            { $crate::impl_controller!(@estimate $m); },
            { $crate::impl_controller!(@measured $m); }
        );
    };
    (@measured $m:ident) => {
        fn set_measured(&mut self, v: &[$m::Real]) {
            if let Ok(v) = <&[$m::Real; $m::NV]>::try_from(v) {
                $m::Controller::set_measured(self, v);
            }
        }
    };
    (@estimate $m:ident) => {
        fn estimate(&self, out: &mut [$m::Real]) -> bool {
            if out.len() != $m::NX + $m::ND {
                return false;
            }
            let (xhat, dhat) = $m::Controller::estimate(self);
            for (d, s) in out.iter_mut().zip(xhat.iter().chain(dhat.iter())) {
                *d = *s;
            }
            true
        }
    };
    (@impl $m:ident, { $($est:tt)* }, { $($meas:tt)* }) => {
        impl $crate::Controller for $m::Controller {
            type Real = $m::Real;
            const NX: usize = $m::NX;
            const NU: usize = $m::NU;
            const NY: usize = $m::NY;
            const N: usize = $m::N;
            const ND: usize = $m::ND;
            const NV: usize = $m::NV;
            const HAS_ESTIMATOR: bool = $m::HAS_ESTIMATOR;
            fn step(
                &mut self,
                x: &[$m::Real],
                r: &[$m::Real],
                u: &mut [$m::Real],
            ) -> $crate::Status {
                const MEAS: usize = if $m::HAS_ESTIMATOR { $m::NY } else { $m::NX };
                let (Ok(x), Ok(r)) = (
                    <&[$m::Real; MEAS]>::try_from(x),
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
            $($est)*
            $($meas)*
        }
    };
}
