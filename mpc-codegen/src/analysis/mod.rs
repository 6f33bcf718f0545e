//! Control-theory analysis: the crate `mpc-analysis` (discretisation, rank and PBH
//! tests, definiteness, the DARE, LQR and receding-horizon gains, the steady-state
//! target map of REFERENCE §2 and the steady-state Kalman filter of REFERENCE §5),
//! re-exported here, and [`sanity`], the checks of a whole spec that need the rest of
//! the generator.

pub use mpc_analysis::*;

pub mod sanity;
