//! Puts memory.x on the linker's path, links with cortex-m-rt's link.x and declares the
//! generated controller: `mod servo` at `$MPC_GEN_DIR/servo.rs` (default: `build/` in
//! this folder, where `make` and `mpc-gen servo.yaml -o build` write it).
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
        .unwrap_or_else(|| here.join("build"));
    let ctrl = dir.join("servo.rs");
    if !ctrl.is_file() {
        panic!(
            "{} is missing: generate the controller first (`mpc-gen servo.yaml -o build` \
             in {}), or set MPC_GEN_DIR to the folder that holds servo.rs",
            ctrl.display(),
            here.display()
        );
    }
    println!("cargo:rerun-if-changed={}", ctrl.display());
    std::fs::write(
        out.join("controller.rs"),
        // The module's whole API is public; an application uses part of it.
        format!(
            "#[allow(dead_code)]\n#[path = {:?}]\nmod servo;\n",
            ctrl.display().to_string()
        ),
    )
    .expect("write controller.rs");
}
