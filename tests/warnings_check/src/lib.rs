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
