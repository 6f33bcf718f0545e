//! Issue 17, item 8: a spec whose trajectory comes from a CSV file (REFERENCE §1,
//! "Trajectories from a file") makes the file a build input: `mpc!` embeds it with
//! `include_bytes!`, so rustc's dep-info lists it and cargo rebuilds the crate when it
//! changes, and the build-script API prints `cargo:rerun-if-changed` for it. Checked
//! in a real cargo build of the fixture crate `tests/warnings_check` (with `--cfg
//! mpc_datafile_check` and MPC_DATAFILE_CHECK=1, which expand
//! `examples/recorded_reference.yaml`).

use std::path::{Path, PathBuf};
use std::process::Command;

fn root() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR"))
        .parent()
        .expect("the workspace")
        .to_path_buf()
}

#[test]
fn data_files_are_build_inputs_of_mpc_and_the_build_script() {
    let spec = root().join("examples/recorded_reference.yaml");
    let csv = root().join("examples/recorded_reference.csv");
    // The library reports the file it read.
    let m = mpc_codegen::build::module(&spec).expect("the example compiles");
    assert_eq!(m.files.len(), 1, "{:?}", m.files);
    assert_eq!(
        m.files[0].canonicalize().expect("exists"),
        csv.canonicalize().expect("exists")
    );
    let lines = mpc_codegen::build::rerun_lines(&spec, &m.files);
    assert_eq!(lines.len(), 2, "{lines:?}");
    assert!(lines[1].starts_with("cargo:rerun-if-changed="), "{lines:?}");
    assert!(lines[1].ends_with("recorded_reference.csv"), "{lines:?}");

    // Two builds, so that each check sees only its own side: cargo's dep-info merges
    // rustc's with the build script's rerun-if-changed files.
    // mpc!: rustc depends on the CSV (read before the second build rewrites the file).
    let (dep_info, _) = build(true, false);
    let dep_info = dep_info.expect("the fixture's library artifact");
    let deps = std::fs::read_to_string(&dep_info)
        .unwrap_or_else(|e| panic!("{}: {e}", dep_info.display()));
    assert!(
        deps.contains("recorded_reference.csv"),
        "{} does not list the CSV:\n{deps}",
        dep_info.display()
    );
    let (_, script_out) = build(false, true);
    // The build script: a rerun-if-changed line for the CSV.
    let script_out = script_out.expect("the fixture's build script ran");
    let printed = std::fs::read_to_string(&script_out)
        .unwrap_or_else(|e| panic!("{}: {e}", script_out.display()));
    assert!(
        printed
            .lines()
            .any(|l| l.starts_with("cargo:rerun-if-changed=")
                && l.ends_with("recorded_reference.csv")),
        "{} has no rerun line for the CSV:\n{printed}",
        script_out.display()
    );
}

/// Builds the fixture with the `mpc!` spec (`macro_spec`) and/or the build script's
/// (`script_spec`); returns the library's dep-info file and the build script's output
/// file, from cargo's JSON messages.
fn build(macro_spec: bool, script_spec: bool) -> (Option<PathBuf>, Option<PathBuf>) {
    let cargo = std::env::var("CARGO").unwrap_or_else(|_| "cargo".into());
    let mut cmd = Command::new(cargo);
    cmd.args([
        "rustc",
        "-p",
        "warnings-check",
        "--lib",
        "--message-format=json",
    ]);
    if !cfg!(debug_assertions) {
        cmd.arg("--release");
    }
    if macro_spec {
        cmd.args(["--", "--cfg", "mpc_datafile_check"]);
    }
    if script_spec {
        cmd.env("MPC_DATAFILE_CHECK", "1");
    } else {
        cmd.env_remove("MPC_DATAFILE_CHECK");
    }
    let out = cmd
        .env_remove("MPC_WARNINGS_CHECK")
        .current_dir(root())
        .output()
        .expect("cargo runs");
    let stdout = String::from_utf8_lossy(&out.stdout);
    assert!(
        out.status.success(),
        "the fixture does not build:\n{}\n{stdout}",
        String::from_utf8_lossy(&out.stderr)
    );
    let (mut dep_info, mut script_out) = (None, None);
    for line in stdout.lines() {
        let Ok(msg) = serde_json::from_str::<serde_json::Value>(line) else {
            continue;
        };
        let package = msg["package_id"].as_str().unwrap_or("");
        if !package.contains("warnings-check") && !package.contains("warnings_check") {
            continue;
        }
        match msg["reason"].as_str() {
            Some("compiler-artifact") if msg["target"]["kind"][0] == "lib" => {
                let rlib = msg["filenames"][0].as_str().expect("a file name");
                // Cargo writes the dep-info beside the (uplifted) library.
                dep_info = Some(Path::new(rlib).with_extension("d"));
            }
            Some("build-script-executed") => {
                let dir = PathBuf::from(msg["out_dir"].as_str().expect("out_dir"));
                script_out = Some(dir.parent().expect("build folder").join("output"));
            }
            _ => {}
        }
    }
    (dep_info, script_out)
}
