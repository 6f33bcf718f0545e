//! Test fixture for `mpc-macros/tests/warnings.rs`: with `--cfg mpc_warnings_check`,
//! `mpc!` expands a spec that `mpc-gen check` warns about (cond(H) far above 1e4 in
//! f32: every step would report status 1), and each warning must reach the compiler
//! output.
#![no_std]

#[cfg(mpc_warnings_check)]
mpc_macros::mpc!("ill_conditioned.yaml");

/// The state dimension of the fixture's controller (keeps the module used).
#[cfg(mpc_warnings_check)]
pub const NX: usize = ill_conditioned::NX;

// Issue 17, item 8 (`mpc-macros/tests/datafile.rs`): with `--cfg mpc_datafile_check`,
// a spec whose trajectory comes from a CSV file; the file must become a dependency of
// this crate (rustc's dep-info lists it).
#[cfg(mpc_datafile_check)]
mpc_macros::mpc!("../../examples/recorded_reference.yaml");

/// The output dimension of the file-trajectory controller (keeps the module used).
#[cfg(mpc_datafile_check)]
pub const NY: usize = recorded_reference::NY;
