//! # mpc-codegen
//!
//! The generator behind `mpc-gen`: it reads a linear MPC problem written in YAML,
//! checks it against the theory, compiles it offline into one parametric QP and
//! (in later stages) bakes that QP into dependency-free Rust and C controllers.
//!
//! Data flows one way:
//!
//! ```text
//! spec (YAML) --spec--> Problem --qp--> ParametricQp --engine/emit--> controller
//!                   \--analysis (DARE, PBH, ZOH, SSTO)--/
//! ```
//!
//! * [`spec`] parses and validates the YAML, with key paths, lines and columns in
//!   every error, and produces a [`problem::Problem`].
//! * [`analysis`] holds the control theory: discretisation, rank and PBH tests,
//!   the DARE and the gains, steady-state target optimisation.
//! * [`qp`] compiles a problem into the one [`qp::ParametricQp`] every back end reads,
//!   including the invariant terminal set of the LQR law.
//! * [`engine`] solves that QP per step: the Clarabel reference engine.
//! * [`sim`] runs closed loops and writes the CSV of REFERENCE §3; [`plot`] draws them.
//! * [`report`] formats `mpc-gen check`.
//! * [`trace`] is the closed-loop record that every engine produces.
//!
//! Cargo features (all on by default): `cli` (the `mpc-gen` binary; implies the
//! others), `c` (the C emitter, [`emit::c`]), `certify` (the certifier, `certify`, and
//! `codegen.iteration_bound: certified`; implies `json`), `json` (the JSON objects of
//! [`report`], serde_json), `plot` (the figures, `plot`), `pretty` (emitted Rust laid
//! out by prettyplease) and `reference` (the Clarabel engine).
//! `mpc!` and build scripts use `default-features = false`: parsing, validation, the
//! QP, baking, the in-process engines and the Rust emitter, without clap, tera,
//! plotters, syn, prettyplease, serde_json or the certifier. The QP routine itself is
//! the crate `mpc-kernel`, re-exported as [`kernel`], and the control theory the crate
//! `mpc-analysis`, re-exported as [`analysis`].

pub mod analysis;
pub mod bake;
pub mod build;
#[cfg(feature = "certify")]
pub mod certify;
pub mod emit;
pub mod engine;
pub mod kernel;
pub mod pipeline;
#[cfg(feature = "plot")]
pub mod plot;
pub mod problem;
pub mod qp;
pub mod report;
pub mod sim;
pub mod spec;
pub mod trace;
pub mod verify;
