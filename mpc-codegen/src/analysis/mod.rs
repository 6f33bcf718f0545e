//! Control-theory analysis: discretisation, rank and PBH tests, definiteness,
//! the discrete algebraic Riccati equation, LQR and receding-horizon gains, and
//! the steady-state target map of SPEC §2.
//!
//! Everything works on dense `f64` nalgebra matrices and never panics on finite
//! input (nor on non-finite input, which gives conservative answers or errors).
//! Every tolerance is a named constant in [`tol`], re-exported here.

mod dare;
mod gains;
mod linalg;
mod rank;
mod ssto;
pub mod tol;
mod zoh;

pub use nalgebra::{Complex, DMatrix, DVector};

pub use dare::{DareError, DareSolution, dare, lqr_gain};
pub use gains::horizon_gain;
pub use linalg::{
    Definiteness, check_pd, check_psd, eigenvalues, numerical_rank, psd_sqrt, rank_threshold,
    singular_values, spectral_radius,
};
pub use rank::{
    PbhReport, RankReport, controllability, controllability_matrix, detectable, observability,
    observability_matrix, stabilizable,
};
pub use ssto::{Ssto, ssto};
pub use tol::*;
pub use zoh::{expm, zoh};
