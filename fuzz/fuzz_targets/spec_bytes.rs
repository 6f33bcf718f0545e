//! Arbitrary bytes into the whole front end and the QP compiler: must never panic,
//! hang or allocate without bound (the front end's budgets stop bombs).
#![no_main]
use libfuzzer_sys::fuzz_target;

fuzz_target!(|data: &[u8]| {
    let _ = mpc_codegen::pipeline::compile_bytes(data);
});
