//! Puts memory.x on the linker's path, links with cortex-m-rt's link.x and tells the
//! program where its controllers are: `$MPC_GEN_DIR/controllers.rs` (default:
//! `generated/controllers.rs` in this crate).
use std::path::PathBuf;

fn main() {
    let out = PathBuf::from(std::env::var_os("OUT_DIR").expect("OUT_DIR"));
    let here = PathBuf::from(std::env::var_os("CARGO_MANIFEST_DIR").expect("manifest dir"));
    std::fs::copy(here.join("memory.x"), out.join("memory.x")).expect("copy memory.x");
    println!("cargo:rustc-link-search={}", out.display());
    println!("cargo:rustc-link-arg=-Tlink.x");
    println!("cargo:rerun-if-changed=memory.x");
    println!("cargo:rerun-if-env-changed=MPC_GEN_DIR");
    let dir = std::env::var_os("MPC_GEN_DIR")
        .map(PathBuf::from)
        .unwrap_or_else(|| here.join("generated"));
    let list = dir.join("controllers.rs");
    if !list.is_file() {
        panic!(
            "{} is missing: set MPC_GEN_DIR to a folder with controllers.rs (the \
             controllers as modules and fn run_all(); mpc-codegen's tests/cortex_m.rs \
             writes one per run, kept with MPC_CORTEX_M_KEEP=<dir>: <dir>/rust)",
            list.display()
        );
    }
    println!("cargo:rerun-if-changed={}", list.display());
    println!("cargo:rustc-env=MPC_GEN_DIR={}", dir.display());
}
