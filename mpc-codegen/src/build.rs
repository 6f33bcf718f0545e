//! Embedding a controller in a Rust crate: the library side of `mpc!` and a small
//! build-script API (in the manner of prost-build or cbindgen).
//!
//! Both produce the same text as `mpc-gen SPEC --lang rust`, wrapped in
//! `pub mod <name> { ... }` so that it can be `include!`d.
//!
//! In `build.rs`: `mpc_codegen::build::compile("speed_tracking.yaml")?;` and in the
//! crate: `include!(concat!(env!("OUT_DIR"), "/speed_tracking.rs"));` (see
//! `examples/build_demo`).
//!
//! Both report what `mpc-gen check` warns about the spec (an ill-conditioned QP in
//! f32, a workspace too large for a thread's stack, ...): `mpc!` as compiler
//! warnings at the macro call, [`compile`] as `cargo:warning=` lines, which cargo
//! shows as `warning: <crate>@<version>: mpc-gen check: ...`.

use std::path::{Path, PathBuf};

use crate::emit::{self, Langs};

/// The controller module of a spec: its name and `pub mod <name> { ... }` as text.
/// The error is the message `mpc-gen check` prints.
pub fn rust_module(spec: &Path) -> Result<(String, String), String> {
    let compiled = compile_spec(spec)?;
    let text = module_text(spec, &compiled)?;
    Ok((compiled.problem.name, text))
}

/// A spec's controller module with the warnings `mpc-gen check` gives for the spec.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Module {
    /// The module's (and the spec's) name.
    pub name: String,
    /// `pub mod <name> { ... }`.
    pub text: String,
    /// What `mpc-gen check` warns, one line each (`key (line l, column c): text`).
    pub warnings: Vec<String>,
    /// The data files the spec read (`trajectory.file`): the module embeds their
    /// contents, so a build must be redone when they change.
    pub files: Vec<PathBuf>,
}

/// [`rust_module`] with `check`'s warnings (which cost a second bake and the sampled
/// closed loop that `check` runs for its iteration count).
pub fn module(spec: &Path) -> Result<Module, String> {
    let compiled = compile_spec(spec)?;
    let text = module_text(spec, &compiled)?;
    let warnings =
        crate::report::check_warnings(&compiled.problem, &compiled.analysis, &compiled.qp)
            .iter()
            // A warning about the whole spec has no key: drop the empty key's ": ".
            .map(|w| one_line(w.to_string().trim_start_matches(": ")))
            .collect();
    Ok(Module {
        files: data_files(&compiled),
        name: compiled.problem.name,
        text,
        warnings,
    })
}

/// The lines a build script prints for the warnings of `spec` (cargo shows each as
/// `warning: <crate>@<version>: mpc-gen check: <spec>: <warning>`).
pub fn cargo_warning_lines(spec: &Path, warnings: &[String]) -> Vec<String> {
    warnings
        .iter()
        .map(|w| {
            format!(
                "cargo:warning=mpc-gen check: {}: {}",
                spec.display(),
                one_line(w)
            )
        })
        .collect()
}

/// The paths of the data files a compiled spec read, in the order read.
fn data_files(compiled: &crate::pipeline::Compiled) -> Vec<PathBuf> {
    compiled
        .problem
        .data_files
        .iter()
        .map(|f| f.path.clone())
        .collect()
}

/// The `cargo:rerun-if-changed=` lines of a spec and the data files it reads.
pub fn rerun_lines(spec: &Path, files: &[PathBuf]) -> Vec<String> {
    std::iter::once(spec)
        .chain(files.iter().map(PathBuf::as_path))
        .map(|p| format!("cargo:rerun-if-changed={}", p.display()))
        .collect()
}

/// A warning on one line (a `cargo:warning=` line ends at the newline).
fn one_line(text: &str) -> String {
    text.split_whitespace().collect::<Vec<_>>().join(" ")
}

fn compile_spec(spec: &Path) -> Result<crate::pipeline::Compiled, String> {
    crate::pipeline::compile_file(spec).map_err(|e| format!("{}: {e}", spec.display()))
}

fn module_text(spec: &Path, compiled: &crate::pipeline::Compiled) -> Result<String, String> {
    let files = emit::generate(
        compiled,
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
    let name = &compiled.problem.name;
    Ok(format!("pub mod {name} {{\n{text}}}\n"))
}

/// Compile `spec` (relative to the crate's manifest folder) into
/// `$OUT_DIR/<name>.rs`, tell cargo to rerun when the spec or a data file it reads
/// (`trajectory.file`) changes and print what
/// `mpc-gen check` warns about the spec as `cargo:warning=` lines. Returns the path
/// written.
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
    let m = module(&full)?;
    // The spec's line is printed first (also when it fails to compile); its data
    // files' lines follow.
    for line in rerun_lines(&full, &m.files).into_iter().skip(1) {
        println!("{line}");
    }
    let path = write_module(&m, &out_dir)?;
    for line in cargo_warning_lines(spec, &m.warnings) {
        println!("{line}");
    }
    Ok(path)
}

/// [`compile`] with an explicit output folder (no cargo environment needed, nothing
/// printed: [`module`] has the warnings).
pub fn compile_to(spec: &Path, out_dir: &Path) -> Result<PathBuf, String> {
    let (name, text) = rust_module(spec)?;
    write_module(
        &Module {
            name,
            text,
            warnings: Vec::new(),
            files: Vec::new(),
        },
        out_dir,
    )
}

fn write_module(m: &Module, out_dir: &Path) -> Result<PathBuf, String> {
    let (name, text) = (&m.name, &m.text);
    let path = out_dir.join(format!("{name}.rs"));
    std::fs::create_dir_all(out_dir)
        .map_err(|e| format!("cannot create {}: {e}", out_dir.display()))?;
    std::fs::write(&path, text).map_err(|e| format!("cannot write {}: {e}", path.display()))?;
    Ok(path)
}
