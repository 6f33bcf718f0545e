//! Generates the double-integrator controller into OUT_DIR (with the
//! `cargo:rerun-if-changed` line for the spec).
fn main() {
    if let Err(e) = mpc_codegen::build::compile("../double_integrator.yaml") {
        println!("cargo:warning={e}");
        std::process::exit(1);
    }
}
