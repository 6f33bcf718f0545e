//! Issue 17, item 8: `trajectory: {file: ref.csv, ...}` (REFERENCE §1, "Trajectories
//! from a file"). A file gives exactly the trajectory its rows would give written as
//! `points` (with `hold`, or with `times` from a `step` or `t` column), found relative
//! to the spec's folder; errors name the key, the file, its line and column.

use std::path::{Path, PathBuf};

use mpc_codegen::emit::{self, Langs};
use mpc_codegen::pipeline::{self, Compiled};

const PLANT: &str = "name: file_ref\ndt: 0.5\nA: [[1.0, 0.1], [0.0, 1.0]]\nB: [[0.0], [0.1]]\nC: [[1.0, 0.0], [0.0, 1.0]]\nQ: 1.0\nR: 1.0\nN: 8\nsimulation: {steps: 30}\n";

/// A fresh folder holding `files` (name, contents).
fn folder(label: &str, files: &[(&str, &str)]) -> PathBuf {
    let dir = std::env::temp_dir().join(format!("mpc-gen-trajfile-{}-{label}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).expect("temp folder");
    for (name, text) in files {
        std::fs::write(dir.join(name), text).expect("write");
    }
    dir
}

fn compile(dir: &Path, spec: &str) -> Result<Compiled, String> {
    let path = dir.join("spec.yaml");
    std::fs::write(&path, spec).expect("write spec");
    pipeline::compile_file(&path).map_err(|e| e.to_string())
}

fn rust(c: &Compiled) -> String {
    let files = emit::generate(
        c,
        Langs {
            rust: true,
            c: true,
        },
    )
    .expect("emits");
    files.into_iter().map(|f| f.contents).collect()
}

#[test]
fn a_file_gives_the_trajectory_its_rows_give_as_points() {
    let inline = format!(
        "{PLANT}trajectory: {{points: [[0.0, 0.0], [1.0, 0.5], [-1.0, 0.0]], times: [0, 4, 10], interpolate: linear}}\n"
    );
    let dir = folder(
        "same",
        &[
            (
                "steps.csv",
                "step,position,speed\n0,0.0,0\n4,1.0,0.5\n10,-1,0.0\n",
            ),
            // Seconds with dt = 0.5 (1.99999 s is step 4 within the rounding), a
            // comment, blank lines and CRLF line ends.
            (
                "seconds.csv",
                "# recorded\r\nt, position, speed\r\n0, 0, 0\r\n\r\n1.99999, 1, 0.5\r\n5.0, -1, 0\r\n",
            ),
        ],
    );
    let base = compile(&dir, &inline).expect("inline compiles");
    let want = base.problem.trajectory.clone().expect("a trajectory");
    for file in ["steps.csv", "seconds.csv"] {
        let spec = format!("{PLANT}trajectory: {{file: {file}, interpolate: linear}}\n");
        let c = compile(&dir, &spec).unwrap_or_else(|e| panic!("{file}: {e}"));
        assert_eq!(c.problem.trajectory.as_ref(), Some(&want), "{file}");
        assert_eq!(rust(&c), rust(&base), "{file}: the emitted code differs");
        assert_eq!(c.problem.data_files.len(), 1);
        assert_eq!(c.problem.data_files[0].path, dir.join(file));
    }
    // One row per step (no time column), and `hold`.
    let dir = folder("rows", &[("rows.csv", "0,0\n1,0.5\n-1,0\n")]);
    for (extra, times) in [("", "[0, 1, 2]"), (", hold: 3", "[0, 3, 6]")] {
        let inline =
            format!("{PLANT}trajectory: {{points: [[0, 0], [1, 0.5], [-1, 0]], times: {times}}}\n");
        let spec = format!("{PLANT}trajectory: {{file: rows.csv{extra}}}\n");
        let (a, b) = (
            compile(&dir, &inline).expect("inline"),
            compile(&dir, &spec).expect("file"),
        );
        assert_eq!(a.problem.trajectory, b.problem.trajectory, "{extra}");
    }
}

#[test]
fn the_path_is_relative_to_the_spec_folder_not_the_working_directory() {
    let dir = folder("relative", &[]);
    std::fs::create_dir_all(dir.join("data")).expect("sub folder");
    std::fs::write(dir.join("data/r.csv"), "1,2\n").expect("csv");
    let spec = format!("{PLANT}trajectory: {{file: data/r.csv}}\n");
    let c = compile(&dir, &spec).expect("found beside the spec");
    let t = c.problem.trajectory.expect("trajectory");
    assert_eq!(t.points[0].as_slice(), &[1.0, 2.0]);
    // The CLI, run from another folder.
    let out = std::process::Command::new(env!("CARGO_BIN_EXE_mpc-gen"))
        .arg("check")
        .arg(dir.join("spec.yaml"))
        .current_dir(std::env::temp_dir())
        .output()
        .expect("runs");
    let text = String::from_utf8_lossy(&out.stdout);
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    assert!(text.contains("1 point(s) from data/r.csv"), "{text}");
    // Without a folder (spec text from memory) a file is a located error.
    let e = pipeline::compile_bytes(spec.as_bytes()).expect_err("no folder");
    assert!(e.to_string().contains("trajectory.file (line 10"), "{e}");
    assert!(e.to_string().contains("not read from a file"), "{e}");
    // With one given explicitly, it is found.
    assert!(pipeline::compile_bytes_in(spec.as_bytes(), Some(&dir)).is_ok());
}

#[test]
fn file_errors_name_the_key_the_file_the_line_and_the_column() {
    let dir = folder(
        "errors",
        &[
            ("bad.csv", "t,pos,speed\n0,0,0\n0.5,1,x1\n"),
            ("short.csv", "0,0\n1\n"),
            ("off.csv", "t,pos,speed\n0,0,0\n0.7,1,1\n"),
            ("late.csv", "step,pos,speed\n2,0,0\n"),
            ("empty.csv", "# nothing\n\n"),
            ("header.csv", "pos\n1\n"),
            ("ok.csv", "0,0\n1,1\n"),
            ("timed.csv", "t,pos,speed\n0,0,0\n1,1,1\n"),
        ],
    );
    std::fs::create_dir_all(dir.join("folder.csv")).expect("a folder");
    for (file, extra, want) in [
        (
            "bad.csv",
            "",
            "trajectory.file (line 10, column 20): bad.csv line 3, column 3 (`speed`): `x1` is not a number",
        ),
        (
            "short.csv",
            "",
            "short.csv line 2: 1 column, but each row needs 2 (p = 2 outputs)",
        ),
        ("off.csv", "", "not a whole number of steps of dt = 0.5 s"),
        (
            "late.csv",
            "",
            "late.csv line 2, column 1 (`step`): the first row starts at 2",
        ),
        ("empty.csv", "", "empty.csv has no data rows"),
        (
            "header.csv",
            "",
            "the header has 1 column, but the file needs 2",
        ),
        ("missing.csv", "", "cannot read missing.csv"),
        ("folder.csv", "", "is not a regular file"),
        (
            "bad.csv",
            ", points: [[0, 0]]",
            "give either points or file",
        ),
        ("ok.csv", ", times: [0, 1]", "trajectory.times"),
        (
            "timed.csv",
            ", times: [0, 1]",
            "the file's time column already gives",
        ),
        ("timed.csv", ", hold: 2", "trajectory.hold"),
    ] {
        let spec = format!("{PLANT}trajectory: {{file: {file}{extra}}}\n");
        let e = compile(&dir, &spec).expect_err(file);
        assert!(e.contains(want), "{file}{extra}: {e}");
    }
    // A time column in seconds needs dt.
    let spec = format!(
        "{}trajectory: {{file: off.csv}}\n",
        PLANT.replace("dt: 0.5\n", "")
    );
    let e = compile(&dir, &spec).expect_err("no dt");
    assert!(e.contains("the spec has no dt"), "{e}");
}

#[test]
fn warnings_about_a_setpoint_name_its_row() {
    let spec = format!(
        "{PLANT}constraints: {{x: {{min: [-5, -0.2], max: [5, 0.2]}}}}\ntrajectory: {{file: w.csv}}\n"
    );
    let dir = folder("warn", &[("w.csv", "pos,speed\n0,0\n1,0.5\n")]);
    let c = compile(&dir, &spec).expect("compiles");
    let w: Vec<String> = c.analysis.warnings.iter().map(|w| w.to_string()).collect();
    assert!(
        w.iter()
            .any(|w| w
                .starts_with("trajectory.file (line 11, column 20): w.csv line 3: this setpoint")),
        "{w:?}"
    );
}

#[test]
fn the_measured_signal_takes_a_file_too() {
    let spec = format!(
        "{PLANT}measured_disturbance: {{B: [[0.0], [0.1]]}}\nsimulation: {{steps: 10, measured: {{file: v.csv}}}}\n"
    )
    .replace("simulation: {steps: 30}\n", "");
    let dir = folder("measured", &[("v.csv", "step,v\n0,0\n5,1.5\n")]);
    let c = compile(&dir, &spec).expect("compiles");
    let v = c.problem.simulation.measured.expect("a measured signal");
    assert_eq!(v.starts, vec![0, 5]);
    assert_eq!(v.points[1].as_slice(), &[1.5]);
}
