//! # mpc-kernel
//!
//! The QP routine of the controllers mpc-gen generates, and their state estimator, as
//! the generator compiles them: [`kernel.rs`](KERNEL_SOURCE) and
//! [`estimator.rs`](ESTIMATOR_SOURCE) are written once, without `use`, std,
//! allocation, `unsafe` or panicking indexing, and without their scalar type: the
//! includer defines `Real`, [`f64k::EPS_ZERO`], [`f64k::EPS_FEAS`] and
//! [`f64k::THETA_MAX`] and then `include!`s them. This crate instantiates them twice
//! ([`f64k`], [`f32k`]) under lints that forbid every panicking construct; the emitters
//! of `mpc-codegen` (which re-exports this crate as `mpc_codegen::kernel`) write
//! [`KERNEL_SOURCE`] verbatim into each generated Rust controller after the same four
//! definitions, so the generator's in-process engine runs the code the controllers
//! contain.
//!
//! See the comment at the top of `kernel.rs` for the algorithm (a DAQP-style dual
//! active-set method on the least-distance form of the QP, with square-root-free
//! LDLᵀ updates) and `mpc_codegen::bake` for the data it reads.
//!
//! The crate has no dependencies so that it compiles beside nalgebra rather than after
//! it when a crate that uses `mpc!` is first built.

#![no_std]

/// The kernel's source text, for the emitters (included verbatim after `type Real`,
/// `EPS_ZERO`, `EPS_FEAS` and `THETA_MAX` are defined).
pub const KERNEL_SOURCE: &str = include_str!("kernel.rs");

/// The state estimator's source text (REFERENCE §5), emitted verbatim into controllers with
/// an `estimator` (after `type Real` is defined).
pub const ESTIMATOR_SOURCE: &str = include_str!("estimator.rs");

/// The kernel in f64.
#[deny(
    clippy::indexing_slicing,
    clippy::unwrap_used,
    clippy::expect_used,
    clippy::panic,
    clippy::unreachable,
    clippy::todo,
    clippy::unimplemented,
    unsafe_code
)]
pub mod f64k {
    /// The scalar type.
    pub type Real = f64;
    /// Pivot threshold for a linearly dependent working-set row. The rows of D have unit
    /// length, so the pivot is the squared sine of the angle between the new row and
    /// the span of the working set; computed as `1 - rᵀΔr` it carries an absolute
    /// rounding error of a few k·ε ≈ 1e-14 for k up to ~50 rows, and 1e-12 leaves a
    /// factor ~100 above that while still accepting rows at angles above 1e-6 rad.
    pub const EPS_ZERO: Real = 1e-9;
    /// Primal feasibility tolerance in the unit-row (least-distance) metric, relative to
    /// `1 + |d_i| + max|v|`: the rounding of `D_i v - d_i` is at most ~√nz·ε times that
    /// scale (≈ 1e-15), and 1e-10 is well inside the 1e-9 relative feasibility the
    /// reference engine's polish accepts.
    pub const EPS_FEAS: Real = 1e-10;
    /// The largest |θ_i| the routine accepts (and, by the baker's check, the largest
    /// baked value): products stay below 1e200 and sums over any nθ below 1e300.
    pub const THETA_MAX: Real = 1e100;
    include!("kernel.rs");
    include!("estimator.rs");
}

/// The kernel in f32.
#[deny(
    clippy::indexing_slicing,
    clippy::unwrap_used,
    clippy::expect_used,
    clippy::panic,
    clippy::unreachable,
    clippy::todo,
    clippy::unimplemented,
    unsafe_code
)]
pub mod f32k {
    /// The scalar type.
    pub type Real = f32;
    /// Pivot threshold (see [`super::f64k::EPS_ZERO`]): with ε = 1.2e-7 the rounding of
    /// the pivot is a few k·ε ≈ 1e-6 for k ~ 10..50, so 1e-5 (angles above ~3e-3 rad).
    pub const EPS_ZERO: Real = 1e-5;
    /// Feasibility tolerance (see [`super::f64k::EPS_FEAS`]): the rounding of
    /// `D_i v - d_i` is ~√nz·ε ≈ 1e-6 of the scale for nz ~ 50, so 1e-5.
    pub const EPS_FEAS: Real = 1e-5;
    /// The f32 counterpart of [`super::f64k::THETA_MAX`]: products below 1e30, sums over
    /// nθ <= 1e4 below 1e34 (f32 overflows at 3.4e38).
    pub const THETA_MAX: Real = 1e15;
    include!("kernel.rs");
    include!("estimator.rs");
}
