//! `mpc!` and the build-script API must stay light: neither `mpc-macros` nor a build
//! script's `mpc-codegen` (default features off) may depend on Clarabel (the reference
//! engine's solver, with its proc-macro dependencies), clap, tera or plotters. Checked on
//! the resolved dependency trees (`cargo tree`, offline, from the lock file).

use std::process::Command;

/// The crate names in `cargo tree -p <package> -e <edges>`.
fn tree(package: &str, edges: &str, extra: &[&str]) -> Vec<String> {
    let cargo = std::env::var("CARGO").unwrap_or_else(|_| "cargo".into());
    let out = Command::new(cargo)
        .args([
            "tree",
            "--offline",
            "--prefix",
            "none",
            "-p",
            package,
            "-e",
            edges,
        ])
        .args(extra)
        .current_dir(env!("CARGO_MANIFEST_DIR"))
        .output()
        .expect("cannot run cargo tree");
    assert!(
        out.status.success(),
        "cargo tree -p {package} failed: {}",
        String::from_utf8_lossy(&out.stderr)
    );
    let mut names: Vec<String> = String::from_utf8_lossy(&out.stdout)
        .lines()
        .filter_map(|l| l.split_whitespace().next().map(str::to_owned))
        .collect();
    names.sort();
    names.dedup();
    names
}

const HEAVY: [&str; 4] = ["clarabel", "clap", "tera", "plotters"];

fn assert_light(what: &str, names: &[String]) {
    // The tree is real: the generator's own dependencies are in it.
    assert!(
        names.iter().any(|n| n == "nalgebra"),
        "{what}: no nalgebra in {names:?}"
    );
    for h in HEAVY {
        assert!(
            !names.iter().any(|n| n == h),
            "{what} depends on {h} again: {names:?}"
        );
    }
}

#[test]
fn the_macro_does_not_build_clarabel() {
    assert_light("mpc-macros", &tree("mpc-macros", "normal", &[]));
}

#[test]
fn a_build_script_does_not_build_clarabel() {
    assert_light(
        "build-demo's build script",
        &tree("build-demo", "build,normal", &[]),
    );
}

#[test]
fn the_command_line_keeps_the_reference_engine() {
    // The check above can fail: with its default features mpc-codegen has Clarabel.
    let names = tree("mpc-codegen", "normal", &[]);
    assert!(names.iter().any(|n| n == "clarabel"), "{names:?}");
}
