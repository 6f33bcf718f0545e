//! With MPC_WARNINGS_CHECK set, generates the ill-conditioned f32 controller into
//! OUT_DIR through the build-script API, which prints `check`'s warnings as
//! `cargo:warning=` lines; with MPC_DATAFILE_CHECK set, a spec that reads a CSV file.
fn main() {
    println!("cargo:rerun-if-env-changed=MPC_WARNINGS_CHECK");
    if std::env::var_os("MPC_WARNINGS_CHECK").is_some()
        && let Err(e) = mpc_codegen::build::compile("ill_conditioned.yaml")
    {
        println!("cargo:warning={e}");
        std::process::exit(1);
    }
    // With MPC_DATAFILE_CHECK set, a spec whose trajectory is a CSV file: the build
    // script must print a rerun-if-changed line for the file too.
    println!("cargo:rerun-if-env-changed=MPC_DATAFILE_CHECK");
    if std::env::var_os("MPC_DATAFILE_CHECK").is_some()
        && let Err(e) = mpc_codegen::build::compile("../../examples/recorded_reference.yaml")
    {
        println!("cargo:warning={e}");
        std::process::exit(1);
    }
}
