//! `mpc!` and the build-script API must stay light: neither `mpc-macros` nor a build
//! script's `mpc-codegen` (default features off) may depend on Clarabel (the reference
//! engine's solver, with its proc-macro dependencies), clap, tera, plotters, serde_json,
//! or nalgebra's `std` extras (simba's SIMD types in `wide`, and `matrixmultiply`), and
//! `mpc!` leaves out the certifier unless its `certify` feature is on. Checked on the
//! resolved dependency trees (`cargo tree`, offline, from the lock file).
use std::process::Command;

/// What `cargo tree --offline <args>` prints, run from this crate's folder.
fn cargo_tree(args: &[&str]) -> String {
    let cargo = std::env::var("CARGO").unwrap_or_else(|_| "cargo".into());
    let out = Command::new(cargo)
        .arg("tree")
        .arg("--offline")
        .args(args)
        .current_dir(env!("CARGO_MANIFEST_DIR"))
        .output()
        .expect("cannot run cargo tree");
    assert!(
        out.status.success(),
        "cargo tree {args:?} failed: {}",
        String::from_utf8_lossy(&out.stderr)
    );
    String::from_utf8_lossy(&out.stdout).into_owned()
}

/// The crate names in `cargo tree -p <package> -e <edges>`.
fn tree(package: &str, edges: &str) -> Vec<String> {
    let text = cargo_tree(&["--prefix", "none", "-p", package, "-e", edges]);
    let mut names: Vec<String> = text
        .lines()
        .filter_map(|l| l.split_whitespace().next().map(str::to_owned))
        .collect();
    names.sort();
    names.dedup();
    names
}

const HEAVY: [&str; 7] = [
    "clarabel",
    "clap",
    "tera",
    "plotters",
    "wide",
    "matrixmultiply",
    // The JSON objects are the command line's (feature `json`).
    "serde_json",
];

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
    assert_light("mpc-macros", &tree("mpc-macros", "normal"));
}

#[test]
fn a_build_script_does_not_build_clarabel() {
    assert_light(
        "build-demo's build script",
        &tree("build-demo", "build,normal"),
    );
}

#[test]
fn the_command_line_keeps_the_reference_engine() {
    // The check above can fail: with its default features mpc-codegen has Clarabel.
    let names = tree("mpc-codegen", "normal");
    assert!(names.iter().any(|n| n == "clarabel"), "{names:?}");
}

#[test]
fn no_package_turns_on_nalgebras_std() {
    // With `std`, nalgebra multiplies large matrices with matrixmultiply, whose kernels are
    // chosen at run time (FMA or not) and sum in another order: the baked numbers would then
    // depend on which packages a build includes and on the machine. Cargo unifies features
    // over a build, so one package asking for `std` would change `mpc-gen`'s bits but not
    // `mpc!`'s. Every package of the workspace is checked.
    let text = cargo_tree(&[
        "--workspace",
        "--all-targets",
        "-e",
        "all,features",
        "-i",
        "nalgebra",
    ]);
    // The tree is real: nalgebra's features are listed.
    assert!(text.contains("nalgebra feature \"alloc\""), "{text}");
    assert!(
        !text.contains("nalgebra feature \"std\""),
        "a package turns on nalgebra's std:\n{text}"
    );
}

/// Whether mpc-macros, built with `extra` arguments, turns on mpc-codegen's `certify`
/// (`cargo tree -e features`, inverted on mpc-codegen: the features asked of it).
fn macro_certifies(extra: &[&str]) -> bool {
    let mut args = vec![
        "-p",
        "mpc-macros",
        "-e",
        "normal,features",
        "-i",
        "mpc-codegen",
    ];
    args.extend_from_slice(extra);
    let text = cargo_tree(&args);
    // The tree is real: mpc-codegen is in it.
    assert!(text.contains("mpc-codegen v"), "{text}");
    text.contains("mpc-codegen feature \"certify\"")
}

#[test]
fn the_macro_leaves_out_the_certifier_unless_asked() {
    // The certifier is the largest module of the generator: `mpc!` compiles it only
    // with its `certify` feature (for `codegen.iteration_bound: certified`).
    assert!(
        !macro_certifies(&[]),
        "mpc! builds the certifier by default"
    );
    assert!(
        macro_certifies(&["--features", "certify"]),
        "mpc-macros' `certify` feature does not turn on mpc-codegen's"
    );
}
