//! Test data of the mpc-gen workspace.
//!
//! * `tests/malformed/`: specs that must be rejected, each with the message it must
//!   give (`# expect:` lines); read by `mpc-codegen/tests/malformed.rs`.
//! * `tests/golden/`: closed loops and emitted code produced by the code and
//!   reviewed, compared by the golden-output tests.
