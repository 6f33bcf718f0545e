//! Embedding a controller in a Rust crate: the library side of `mpc!` and a small
//! build-script API (in the manner of prost-build or cbindgen).
//!
//! Both produce the same text as `mpc-gen SPEC --lang rust`, wrapped in
//! `pub mod <name> { ... }` so that it can be `include!`d.
//!
//! In `build.rs`: `mpc_codegen::build::compile("speed_tracking.yaml")?;` and in the
//! crate: `include!(concat!(env!("OUT_DIR"), "/speed_tracking.rs"));` (see
//! `examples/build_demo`).

use std::path::{Path, PathBuf};

use crate::emit::{self, Langs};

/// The controller module of a spec: its name and `pub mod <name> { ... }` as text.
/// The error is the message `mpc-gen check` prints.
pub fn rust_module(spec: &Path) -> Result<(String, String), String> {
    let compiled =
        crate::pipeline::compile_file(spec).map_err(|e| format!("{}: {e}", spec.display()))?;
    let files = emit::generate(
        &compiled,
        Langs {
            rust: true,
            c: false,
        },
    )
    .map_err(|e| format!("{}: {e}", spec.display()))?;
    let text = files
        .into_iter()
        .next()
        .map(|f| f.contents)
        .unwrap_or_default();
    let name = compiled.problem.name;
    Ok((name.clone(), format!("pub mod {name} {{\n{text}}}\n")))
}

/// Compile `spec` (relative to the crate's manifest folder) into
/// `$OUT_DIR/<name>.rs` and tell cargo to rerun when the spec changes. Returns the
/// path written.
pub fn compile(spec: impl AsRef<Path>) -> Result<PathBuf, String> {
    let spec = spec.as_ref();
    let base = std::env::var_os("CARGO_MANIFEST_DIR")
        .map(PathBuf::from)
        .unwrap_or_default();
    let full = if spec.is_absolute() {
        spec.to_path_buf()
    } else {
        base.join(spec)
    };
    println!("cargo:rerun-if-changed={}", full.display());
    let out_dir = std::env::var_os("OUT_DIR")
        .map(PathBuf::from)
        .ok_or("OUT_DIR is not set: call mpc_codegen::build::compile from a build script")?;
    compile_to(&full, &out_dir)
}

/// [`compile`] with an explicit output folder (no cargo environment needed).
pub fn compile_to(spec: &Path, out_dir: &Path) -> Result<PathBuf, String> {
    let (name, text) = rust_module(spec)?;
    let path = out_dir.join(format!("{name}.rs"));
    std::fs::create_dir_all(out_dir)
        .map_err(|e| format!("cannot create {}: {e}", out_dir.display()))?;
    std::fs::write(&path, text).map_err(|e| format!("cannot write {}: {e}", path.display()))?;
    Ok(path)
}
