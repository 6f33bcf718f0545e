//! Structured specs: the first byte picks a bundled example, the rest is spliced into
//! it at a position given by the next two bytes (so the fuzzer explores specs that are
//! almost valid: wrong numbers, shapes, keys, YAML structure).
#![no_main]
use libfuzzer_sys::fuzz_target;

const EXAMPLES: &[&str] = &[
    include_str!("../../examples/speed_tracking.yaml"),
    include_str!("../../examples/double_integrator.yaml"),
    include_str!("../../examples/dc_motor.yaml"),
    include_str!("../../examples/inverted_pendulum.yaml"),
    include_str!("../../examples/mass_spring.yaml"),
];

fuzz_target!(|data: &[u8]| {
    if data.len() < 4 {
        return;
    }
    let base = EXAMPLES[data[0] as usize % EXAMPLES.len()].as_bytes();
    let at = u16::from_le_bytes([data[1], data[2]]) as usize % (base.len() + 1);
    let cut = (data[3] as usize).min(base.len() - at);
    let mut spec = Vec::with_capacity(base.len() + data.len());
    spec.extend_from_slice(&base[..at]);
    spec.extend_from_slice(&data[4..]);
    spec.extend_from_slice(&base[at + cut..]);
    if let Ok(c) = mpc_codegen::pipeline::compile_bytes(&spec) {
        // A spec that compiles must also bake and emit without panicking.
        let _ = mpc_codegen::emit::generate(&c, mpc_codegen::emit::Langs { rust: true, c: true });
    }
});
