//! # mpc-linalg
//!
//! The dense linear algebra of mpc-gen's analysis, on `f64` nalgebra matrices: SVD and
//! rank with one threshold rule, eigenvalues and spectral radius, definiteness checks,
//! PSD square roots, SPD and LU solves, least squares, and every tolerance of the
//! analysis in [`tol`]. Nothing here panics on finite or non-finite input: failures
//! are `None` or a conservative answer.
//!
//! `mpc-analysis` (the control theory) is built on it and re-exports it; `mpc-codegen`
//! re-exports both as `mpc_codegen::analysis`. The generator is split into these
//! layers so that the first build of a crate that uses `mpc!` compiles them in a
//! pipeline and schedules the nalgebra chain first (see the repository's
//! ARCHITECTURE.md, "Crates").

pub mod tol;

mod linalg;

pub use linalg::*;
