//! Every integration test of mpc-codegen in one test binary, each file of `tests/` a
//! module (`c_matrix::c_closed_loops_match_the_baked_and_reference_engines`).
//!
//! One binary instead of one per file: cargo links the library, nalgebra, Clarabel and
//! the rest once instead of some thirty times, and the harness runs the tests of all
//! files on every core at once instead of one file after the other (a file whose last
//! test is long no longer leaves the other core idle). Run one file's tests with a
//! filter: `cargo test --release -p mpc-codegen --test it golden::`.
//!
//! The tests share one process: each uses its own scratch folder (named by the file,
//! the test and the process id), none changes the environment or the current folder.

mod common;
mod reuse;

mod c_matrix;
mod c_model;
mod c_valgrind_threads;
mod certify;
mod check_cli;
mod cli_hardening;
mod conditioning;
mod cortex_m;
mod differential;
mod emitted;
mod emitted_safety;
mod f32_accuracy;
mod faults;
mod first_hour;
mod footprint;
mod fuzz_props;
mod generate_cli;
mod golden;
mod labels;
mod malformed;
mod offset_free;
mod tracking;
mod trajectory_file;
mod unstable;
mod verdicts;
mod warm_start;
mod workspace;
