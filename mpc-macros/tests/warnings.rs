//! Issue 17, item 2: what `mpc-gen check` warns about a spec reaches the user through
//! `mpc!` (a compiler warning at the macro call) and through the build-script API (a
//! `cargo:warning=` line), in a real cargo build of the fixture crate
//! `tests/warnings_check` (an f32 spec whose cond(H) is far above 1e4).
//!
//! The fixture compiles its warning spec only when asked (`--cfg mpc_warnings_check`
//! through `cargo rustc`, `MPC_WARNINGS_CHECK=1` for its build script), so the
//! dependencies built for the workspace are reused and the test takes seconds.

use std::path::PathBuf;
use std::process::Command;

fn root() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR"))
        .parent()
        .expect("the workspace")
        .to_path_buf()
}

/// `check`'s warnings for the fixture's spec, through the library.
fn expected() -> Vec<String> {
    let spec = root().join("tests/warnings_check/ill_conditioned.yaml");
    let m = mpc_codegen::build::module(&spec).expect("the fixture's spec compiles");
    assert!(
        m.warnings.iter().any(|w| w.contains("ill-conditioned")),
        "the fixture's spec no longer warns: {:?}",
        m.warnings
    );
    m.warnings
}

#[test]
fn check_warnings_reach_the_compiler_output() {
    let warnings = expected();
    let cargo = std::env::var("CARGO").unwrap_or_else(|_| "cargo".into());
    let mut cmd = Command::new(cargo);
    cmd.args(["rustc", "-p", "warnings-check", "--lib"]);
    if !cfg!(debug_assertions) {
        cmd.arg("--release");
    }
    let out = cmd
        .args(["--", "--cfg", "mpc_warnings_check"])
        .env("MPC_WARNINGS_CHECK", "1")
        .current_dir(root())
        .output()
        .expect("cargo runs");
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(out.status.success(), "the fixture does not build:\n{err}");
    for w in &warnings {
        // mpc!: a compiler warning whose text is the warning, at the macro call.
        let compiler = format!("mpc-gen check: ill_conditioned.yaml: {w}");
        let at = err
            .find(&compiler)
            .unwrap_or_else(|| panic!("no compiler warning `{compiler}` in:\n{err}"));
        let after = &err[at..];
        assert!(
            after
                .lines()
                .take(3)
                .any(|l| l.contains("tests/warnings_check/src/lib.rs:")),
            "the warning does not point at the macro call:\n{after}"
        );
        // The build script: cargo's `warning: <crate>@<version>: ...` line.
        let script = format!(
            "warning: warnings-check@{}: mpc-gen check: ill_conditioned.yaml: {w}",
            env!("CARGO_PKG_VERSION")
        );
        assert!(
            err.lines().any(|l| l == script),
            "no build-script warning `{script}` in:\n{err}"
        );
    }
    assert_eq!(
        err.matches("use of deprecated constant").count(),
        warnings.len(),
        "one compiler warning per `check` warning:\n{err}"
    );
}

/// A spec `check` has nothing to say about expands without warnings (the workspace's
/// `clippy -D warnings` builds examples/macro_demo too); the build-script lines are
/// one per warning and on one line each.
#[test]
fn quiet_specs_stay_quiet_and_lines_are_single() {
    let spec = root().join("examples/speed_tracking.yaml");
    let m = mpc_codegen::build::module(&spec).expect("compiles");
    assert_eq!(m.warnings, Vec::<String>::new());
    let lines = mpc_codegen::build::cargo_warning_lines(
        std::path::Path::new("s.yaml"),
        &["a\nb  c".to_owned(), "d".to_owned()],
    );
    assert_eq!(
        lines,
        [
            "cargo:warning=mpc-gen check: s.yaml: a b c",
            "cargo:warning=mpc-gen check: s.yaml: d"
        ]
    );
}
