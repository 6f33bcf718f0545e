//! # mpc-macros
//!
//! The `mpc!("path/to/spec.yaml")` proc-macro: a thin shell over `mpc-codegen` that
//! reads a spec relative to the calling crate's manifest folder and expands to the
//! same `no_std`, allocation-free controller module that `mpc-gen --lang rust`
//! writes, with a bad spec turned into a `compile_error!` carrying `check`'s message.
//!
//! Status: the macro arrives with the Rust emitter (issue 4); this crate is the
//! place it will live and holds no code yet.
