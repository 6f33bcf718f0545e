//! Engines that solve the per-step QP in-process.
//!
//! * `reference::ReferenceEngine` (feature `reference`, part of `cli`): Clarabel
//!   (interior point) with an exact active-set polish; the yardstick the generated
//!   controllers are compared to.
//!
//! Status convention (REFERENCE §4): 0 solved, > 0 usable but not optimal, < 0 error; see
//! [`status`].

pub mod baked;
pub mod compiled;
pub mod compiled_c;
pub mod external;
pub mod frontend;
#[cfg(feature = "reference")]
pub mod reference;

#[cfg(feature = "reference")]
pub use reference::{ReferenceEngine, Solution};

/// Status codes returned by the engines.
pub mod status {
    /// Solved to full accuracy.
    pub const SOLVED: i32 = 0;
    /// Solved to reduced accuracy (Clarabel `AlmostSolved`); the input is usable.
    pub const ALMOST_SOLVED: i32 = 1;
    /// Iteration or time limit reached; the (clipped) last iterate is applied.
    pub const MAX_ITERATIONS: i32 = 2;
    /// The QP is infeasible (primal infeasibility certificate).
    pub const INFEASIBLE: i32 = -1;
    /// θ contains a non-finite number.
    pub const NON_FINITE: i32 = -2;
    /// The solver failed numerically (or reported something impossible).
    pub const SOLVER_ERROR: i32 = -3;
    /// θ has the wrong length.
    pub const BAD_DIMENSION: i32 = -4;
}
