//! A new user's first hour (issue 17, items 1 and 9).
//!
//! Item 1, no silent failure: a spec whose closed loop cannot solve makes `check` exit
//! 1 with the first failing step and the bounds that cannot hold (as the user wrote
//! them), `simulate` exit 3 with the whole CSV written, and `verify` count the
//! violations of the steps that failed; a setpoint whose steady output is outside the
//! hard output bounds is flagged.
//!
//! Item 7, names in messages: where the spec names its states, inputs and outputs,
//! every warning and error of `check` (and so of `mpc!` and the build-script API) says
//! `x1 (speed)`, the symbol and then the name.
//!
//! Item 9, the command line's rough edges: the usage line, `--lang` and `--engines`
//! checked first and in any case, a missing compiler, JSON errors and `verify --json`,
//! no warning without a key, "did you mean `interpolate`", the plural of a count, and
//! skipped tests that say so where the user sees it.

use std::path::{Path, PathBuf};
use std::process::{Command, Output};

use mpc_codegen::engine::compiled::{have_tool, optional_tool};
use mpc_codegen::engine::reference::ReferenceEngine;
use mpc_codegen::pipeline::{self, Compiled};

const EXE: &str = env!("CARGO_BIN_EXE_mpc-gen");

fn example(name: &str) -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("../examples")
        .join(name)
}

fn tmp(label: &str) -> PathBuf {
    let p = std::env::temp_dir().join(format!("mpc-gen-first-{label}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&p);
    std::fs::create_dir_all(&p).expect("tmp");
    p
}

/// Writes `text` as `<dir>/<name>.yaml`.
fn spec_file(dir: &Path, name: &str, text: &str) -> PathBuf {
    let p = dir.join(format!("{name}.yaml"));
    std::fs::write(&p, text).expect("write spec");
    p
}

fn run(args: &[&str]) -> Output {
    Command::new(EXE).args(args).output().expect("runs")
}

fn out(o: &Output) -> String {
    String::from_utf8_lossy(&o.stdout).into_owned()
}

fn err(o: &Output) -> String {
    String::from_utf8_lossy(&o.stderr).into_owned()
}

fn compile(spec: &str) -> Compiled {
    pipeline::compile_bytes(spec.as_bytes()).expect("spec compiles")
}

fn refused(spec: &str) -> String {
    match pipeline::compile_bytes(spec.as_bytes()) {
        Ok(_) => panic!("accepted:\n{spec}"),
        Err(e) => e.to_string(),
    }
}

/// The double integrator starting at a speed of 3 with |v| <= 2 and |u| <= 1: no input
/// brings the speed inside its bound in one step, and the fallback input (u(k-1)
/// clipped, 0) never does; the position drifts without end.
const FAST_START: &str = "\
name: fast_start
dt: 0.1
A: [[1.0, 0.1], [0.0, 1.0]]
B: [[0.005], [0.1]]
C: [[1.0, 0.0]]
Q: {diag: [1.0, 0.1]}
R: 0.1
N: 20
constraints:
  u: {min: [-1.0], max: [1.0]}
  x: {min: [-10.0, -2.0], max: [10.0, 2.0]}
simulation:
  x0: [0.0, 3.0]
  steps: 300
";

/// The output bound excludes the regulation target r = 0, and the loop starts at y = 0.
const Y_EXCLUDES_R: &str = "\
name: y_excludes_r
dt: 0.1
A: [[1.0, 0.1], [0.0, 1.0]]
B: [[0.005], [0.1]]
C: [[1.0, 0.0]]
Q: {diag: [1.0, 0.1]}
R: 0.1
N: 20
constraints:
  u: {min: [-1.0], max: [1.0]}
  y: {min: [0.5]}
simulation:
  x0: [0.0, 0.0]
  steps: 300
";

/// A heater: the room's temperature x0 follows the element's x1, which follows the
/// power u0; at steady state y = x0 = x1 = u0. The setpoint 3 needs u0 = 3 (above its
/// bound 2), x1 = 3 (above 2.5) and y0 = 3 (above 2.8); the element starts at 4 (above
/// 2.5) and u(-1) = 5 (above 2).
const HEATER: &str = "\
name: heater
A: [[0.9, 0.1], [0.0, 0.5]]
B: [[0.0], [0.5]]
C: [[1.0, 0.0]]
Q: {diag: [1.0, 0.0]}
R: 0.1
N: 10
names: {x: [room, element], u: [power], y: [room temperature]}
constraints:
  u: {min: [-2.0], max: [2.0]}
  x: {min: [-10.0, -10.0], max: [10.0, 2.5]}
  y: {max: [2.8]}
trajectory:
  points: [[0.0], [3.0]]
  hold: 20
simulation:
  x0: [0.0, 4.0]
  u_prev: [5.0]
  steps: 40
";

/// Every mention of a signal in `text` (`x1`, `u0`, `y0` followed by a space and not part
/// of a longer word) that is not followed by ` (`: a symbol shown without its name.
fn bare_symbols(text: &str) -> Vec<String> {
    let b = text.as_bytes();
    let mut out = Vec::new();
    for i in 0..b.len() {
        let starts = (i == 0 || !(b[i - 1].is_ascii_alphanumeric() || b[i - 1] == b'_'))
            && matches!(b[i], b'x' | b'u' | b'y');
        if !starts {
            continue;
        }
        let mut j = i + 1;
        while j < b.len() && b[j].is_ascii_digit() {
            j += 1;
        }
        if j == i + 1 || j >= b.len() || b[j] != b' ' {
            continue;
        }
        if !text[j..].starts_with(" (") {
            out.push(text[i..(j + 12).min(text.len())].to_owned());
        }
    }
    out
}

// ---- item 7 --------------------------------------------------------------------------

#[test]
fn check_names_the_signals_in_its_warnings_and_errors() {
    let c = compile(HEATER);
    let shown: Vec<String> = c.analysis.warnings.iter().map(|w| w.to_string()).collect();
    let all = shown.join("\n");
    for want in [
        "its steady input u0 (power) = 3.000000 is outside [-2, 2]",
        "this setpoint's steady state x1 (element) = 3.000000 is outside the state bounds",
        "this setpoint's steady output y0 (room temperature) = 3.000000 is outside the hard output bounds",
        "the initial state x1 (element) = 4 violates its bounds",
        "u(-1) of u0 (power) = 5 is outside the input bounds",
    ] {
        assert!(all.contains(want), "no {want:?} in\n{all}");
    }
    assert_eq!(bare_symbols(&all), Vec::<String>::new(), "{all}");
    // What `mpc!` and the build-script API print: the same texts.
    let mac = mpc_codegen::report::check_warnings(&c.problem, &c.analysis, &c.qp)
        .iter()
        .map(|w| w.to_string())
        .collect::<Vec<_>>()
        .join("\n");
    assert!(mac.contains("steady input u0 (power) = 3"), "{mac}");
    assert_eq!(bare_symbols(&mac), Vec::<String>::new(), "{mac}");
    let dir = tmp("names");
    let path = spec_file(&dir, "heater", HEATER);
    let m = mpc_codegen::build::module(&path).expect("module");
    let lines = mpc_codegen::build::cargo_warning_lines(&path, &m.warnings).join("\n");
    assert!(
        lines.contains("the initial state x1 (element) = 4"),
        "{lines}"
    );

    // Without names: the symbols alone, as before.
    let plain = HEATER.replace(
        "names: {x: [room, element], u: [power], y: [room temperature]}\n",
        "",
    );
    let all = compile(&plain)
        .analysis
        .warnings
        .iter()
        .map(|w| w.to_string())
        .collect::<Vec<_>>()
        .join("\n");
    assert!(all.contains("steady input u0 = 3.000000"), "{all}");
    assert!(all.contains("the initial state x1 = 4 violates"), "{all}");

    // The error section of a failing loop: the bounds that cannot hold, by name, in the
    // text and in the JSON.
    let named = FAST_START.replace(
        "simulation:",
        "names: {x: [position, speed], u: [force]}\nsimulation:",
    );
    let spec = spec_file(&dir, "fast_start", &named);
    let spec_s = spec.to_str().expect("utf-8");
    let o = run(&["check", spec_s]);
    let text = out(&o);
    assert_eq!(o.status.code(), Some(1), "{text}");
    assert!(
        text.contains("- constraints.x.max[1] (line 11, column 39): x1 (speed) <= 2 at stages 1.."),
        "{text}"
    );
    assert!(text.contains("u0 (force) >= -1"), "{text}");
    assert!(
        text.contains("the initial state x1 (speed) = 3 violates"),
        "{text}"
    );
    let errors = &text[text.find("error:").expect("an error section")..];
    assert_eq!(bare_symbols(errors), Vec::<String>::new(), "{errors}");
    let o = run(&["check", "--json", spec_s]);
    let v: serde_json::Value = serde_json::from_slice(&o.stdout).expect("one JSON object");
    let conflict = v["closed_loop"]["first_failure"]["conflict"]
        .as_array()
        .expect("conflict");
    assert!(
        conflict.iter().any(|g| g["bound"] == "x1 (speed) <= 2"),
        "{conflict:?}"
    );
    // A move bound names its input too.
    let moves = named.replace(
        "  u: {min: [-1.0], max: [1.0]}\n",
        "  u: {min: [-1.0], max: [1.0]}\n  du: {min: [-0.5], max: [0.5]}\n",
    );
    let c = compile(&moves);
    let v = mpc_codegen::report::closed_loop(&c).expect("bakes");
    let f = v.first.expect("a failure");
    let bounds: Vec<&str> = f.conflict.iter().map(|g| g.bound.as_str()).collect();
    assert!(
        bounds.iter().any(|b| b.contains("x1 (speed) <= 2")),
        "{bounds:?}"
    );
    // |du| <= 0.5 from u(-1) = 0 is tighter than u >= -1 at the first stage.
    assert!(
        bounds.contains(&"u0(j) - u0(j-1) >= -0.5, of u0 (force)"),
        "{bounds:?}"
    );
    for b in &bounds {
        assert_eq!(bare_symbols(b), Vec::<String>::new(), "{bounds:?}");
    }
    // The terminal equality names its states too.
    let terminal = named
        .replace(
            "  x: {min: [-10.0, -2.0], max: [10.0, 2.0]}\n",
            "  terminal: equality\n",
        )
        .replace("x0: [0.0, 3.0]", "x0: [5.0, 0.0]")
        .replace("N: 20", "N: 5");
    let v = mpc_codegen::report::closed_loop(&compile(&terminal)).expect("bakes");
    let f = v.first.expect("a failure");
    let bounds: Vec<&str> = f.conflict.iter().map(|g| g.bound.as_str()).collect();
    assert!(
        bounds
            .iter()
            .any(|b| b.starts_with("the terminal equality x") && b.contains(", of x")),
        "{bounds:?}"
    );
    for b in &bounds {
        assert_eq!(bare_symbols(b), Vec::<String>::new(), "{bounds:?}");
    }
    let _ = std::fs::remove_dir_all(dir);
}

// ---- item 1 --------------------------------------------------------------------------

#[test]
fn check_names_the_first_failing_step_and_the_bounds_that_cannot_hold() {
    let dir = tmp("check");
    let spec = spec_file(&dir, "fast_start", FAST_START);
    let spec_s = spec.to_str().expect("utf-8");
    let o = run(&["check", spec_s]);
    let text = out(&o);
    assert_eq!(o.status.code(), Some(1), "{text}\n{}", err(&o));
    assert!(
        text.contains("error: the closed loop of `simulation` fails: 300 of 300 steps"),
        "{text}"
    );
    assert!(text.contains("the first at step 0 (status -1"), "{text}");
    // The speed bound, as the user wrote it, with its line, at the stages it binds.
    assert!(
        text.contains("- constraints.x.max[1] (line 11, column 39): x1 <= 2 at stages 1.."),
        "{text}"
    );
    assert!(text.contains("constraints.u.min[0]"), "{text}");
    assert!(text.contains("help: soften"), "{text}");
    assert!(text.contains("soft: {x: 1.0e4}"), "{text}");
    assert!(text.contains("feasible simulation.x0"), "{text}");
    assert!(!text.contains("ok: the spec can be compiled"), "{text}");

    let o = run(&["check", "--json", spec_s]);
    assert_eq!(o.status.code(), Some(1), "{}", err(&o));
    let v: serde_json::Value = serde_json::from_slice(&o.stdout).expect("one JSON object");
    assert_eq!(v["ok"], false);
    let cl = &v["closed_loop"];
    assert_eq!(cl["steps"], 300);
    assert_eq!(cl["failed_steps"], 300);
    assert_eq!(cl["ok"], false);
    let f = &cl["first_failure"];
    assert_eq!(f["step"], 0);
    assert_eq!(f["status"], -1);
    assert_eq!(f["qp_feasible"], false);
    let conflict = f["conflict"].as_array().expect("conflict");
    let speed = conflict
        .iter()
        .find(|g| g["key"] == "constraints.x.max[1]")
        .unwrap_or_else(|| panic!("no speed bound in {conflict:?}"));
    assert_eq!(speed["line"], 11);
    assert_eq!(speed["bound"], "x1 <= 2");
    assert_eq!(speed["stages"][0], 1);
    // 3 - 0.1 = 2.9 at best after one step: missed by 0.9.
    let missed = speed["violation"].as_f64().expect("violation");
    assert!((missed - 0.9).abs() < 1e-6, "{missed}");
    assert!(err(&o).contains("error:"), "{}", err(&o));
    let _ = std::fs::remove_dir_all(dir);
}

#[test]
fn an_output_bound_that_excludes_the_setpoint_is_flagged_and_diagnosed() {
    let c = compile(Y_EXCLUDES_R);
    let flagged: Vec<String> = c
        .analysis
        .warnings
        .iter()
        .filter(|w| w.message.contains("steady output y0"))
        .map(|w| w.to_string())
        .collect();
    assert_eq!(flagged.len(), 1, "{:?}", c.analysis.warnings);
    assert!(
        flagged[0].starts_with("constraints.y.min[0] (line 11, column 13): "),
        "{flagged:?}"
    );
    let v = mpc_codegen::report::closed_loop(&c).expect("bakes");
    assert!(!v.ok());
    let f = v.first.expect("a failure");
    assert_eq!((f.step, f.status), (0, -1));
    let y = f
        .conflict
        .iter()
        .find(|g| g.key == "constraints.y.min[0]")
        .unwrap_or_else(|| panic!("{:?}", f.conflict));
    assert_eq!(y.bound, "y0 >= 0.5");
    assert_eq!(y.stages.first(), Some(&1));
    assert!(f.help.contains("soft: {y: 1.0e4}"), "{}", f.help);
    assert!(
        f.help.contains("setpoints inside the output bounds"),
        "{}",
        f.help
    );

    // With a trajectory: the point whose steady output is beyond the bound, by its key.
    let traj = Y_EXCLUDES_R
        .replace("  y: {min: [0.5]}\n", "  y: {min: [-1.0], max: [1.0]}\n")
        .replace(
            "simulation:",
            "trajectory:\n  points: [[0.5], [2.0]]\n  hold: 100\nsimulation:",
        );
    let c = compile(&traj);
    let flagged: Vec<String> = c
        .analysis
        .warnings
        .iter()
        .filter(|w| w.message.contains("steady output"))
        .map(|w| w.to_string())
        .collect();
    assert_eq!(flagged.len(), 1, "{flagged:?}");
    assert!(
        flagged[0].starts_with("trajectory.points[1]"),
        "{flagged:?}"
    );
    assert!(flagged[0].contains("y0 = 2.000000"), "{flagged:?}");
    // Soft output bounds are not hard: no such warning.
    let soft = traj.replace(
        "  y: {min: [-1.0], max: [1.0]}\n",
        "  y: {min: [-1.0], max: [1.0]}\n  soft: {y: 1000.0}\n",
    );
    let c = compile(&soft);
    assert!(
        !c.analysis
            .warnings
            .iter()
            .any(|w| w.message.contains("steady output")),
        "{:?}",
        c.analysis.warnings
    );
}

#[test]
fn a_terminal_constraint_in_the_conflict_suggests_terminal_tracking() {
    // Far from the origin with a short horizon: x_N = 0 is out of reach.
    let spec = FAST_START
        .replace(
            "  x: {min: [-10.0, -2.0], max: [10.0, 2.0]}\n",
            "  terminal: equality\n",
        )
        .replace("x0: [0.0, 3.0]", "x0: [5.0, 0.0]")
        .replace("N: 20", "N: 5");
    let c = compile(&spec);
    let v = mpc_codegen::report::closed_loop(&c).expect("bakes");
    let f = v.first.expect("a failure");
    assert!(
        f.conflict.iter().any(|g| g.key == "constraints.terminal"),
        "{:?}",
        f.conflict
    );
    assert!(f.help.contains("terminal: tracking"), "{}", f.help);
}

#[test]
fn a_feasible_loop_passes_check() {
    let c = pipeline::compile_file(&example("double_integrator.yaml")).expect("compiles");
    let v = mpc_codegen::report::closed_loop(&c).expect("bakes");
    assert!(v.ok() && v.first.is_none(), "{v:?}");
    assert_eq!(v.steps, 120);
    let (text, ok) =
        mpc_codegen::report::text_verdict(&c.problem, &c.analysis, &c.qp, "double_integrator");
    assert!(ok);
    assert!(text.ends_with("ok: the spec can be compiled\n"), "{text}");
}

#[test]
fn simulate_exits_3_when_a_step_fails_and_still_writes_the_csv() {
    let dir = tmp("simulate");
    let spec = spec_file(&dir, "fast_start", FAST_START);
    let csv = dir.join("loop.csv");
    let o = run(&[
        "simulate",
        spec.to_str().expect("utf-8"),
        "-o",
        csv.to_str().expect("utf-8"),
    ]);
    assert_eq!(o.status.code(), Some(3), "{}", err(&o));
    assert!(
        err(&o).contains("300 of 300 steps end with an error status, the first at step 0"),
        "{}",
        err(&o)
    );
    assert!(err(&o).contains("help:"), "{}", err(&o));
    let text = std::fs::read_to_string(&csv).expect("the CSV is written");
    assert_eq!(text.lines().count(), 301);
    assert!(text.lines().skip(1).all(|l| l.contains(",-1,")));
    // On standard output too.
    let o = run(&["simulate", spec.to_str().expect("utf-8"), "--steps", "5"]);
    assert_eq!(o.status.code(), Some(3), "{}", err(&o));
    assert_eq!(out(&o).lines().count(), 6);
    // A loop that solves exits 0.
    let o = run(&[
        "simulate",
        example("double_integrator.yaml").to_str().expect("utf-8"),
    ]);
    assert_eq!(o.status.code(), Some(0), "{}", err(&o));
    let _ = std::fs::remove_dir_all(dir);
}

#[test]
fn verify_counts_the_violations_of_failing_steps() {
    let c = compile(FAST_START);
    let mut reference = ReferenceEngine::controller(c.qp.clone(), &c.problem).expect("engine");
    let trace = mpc_codegen::sim::simulate(&c.problem, c.problem.simulation.steps, &mut reference);
    assert!(trace.rows.iter().all(|r| r.status < 0));
    let viol = mpc_codegen::verify::check_constraints(&c, &trace, 1e-7);
    // The speed stays at 3 and the position passes 10 after about 33 steps: every step
    // from 1 on breaks x1 <= 2, and the later ones x0 <= 10 as well.
    let speed = viol.iter().filter(|v| v.what == "x1 <= 2").count();
    let position = viol.iter().filter(|v| v.what == "x0 <= 10").count();
    assert_eq!(speed, 299, "{:?}", &viol[..viol.len().min(5)]);
    assert!(position > 200, "{position}");
    // The CLI says so, without compiling anything (`--engines` lists none it runs
    // before the reference's verdict matters): the reference line counts them.
    let dir = tmp("verify");
    let spec = spec_file(&dir, "fast_start", FAST_START);
    if optional_tool(have_tool("cc"), "verify --engines c", "no C compiler") {
        let o = run(&[
            "verify",
            spec.to_str().expect("utf-8"),
            "--engines",
            "c",
            "--samples",
            "5",
            "--json",
        ]);
        assert_eq!(o.status.code(), Some(1), "{}", err(&o));
        let v: serde_json::Value = serde_json::from_slice(&o.stdout).expect("JSON");
        assert_eq!(v["ok"], false);
        assert_eq!(v["reference"]["failed_steps"], 300);
        assert_eq!(
            v["reference"]["violations"].as_u64(),
            Some(viol.len() as u64)
        );
        assert_eq!(v["engines"][0]["engine"], "c");
        // The C controller fails the same way: it agrees with the reference.
        assert_eq!(v["engines"][0]["agree"], true);
    }
    let _ = std::fs::remove_dir_all(dir);
}

// ---- item 9 --------------------------------------------------------------------------

/// The subcommands `--help` lists.
fn subcommands() -> Vec<String> {
    let help = out(&run(&["--help"]));
    let section = help
        .split("Commands:")
        .nth(1)
        .expect("a Commands section")
        .split("\n\n")
        .next()
        .expect("its lines")
        .to_owned();
    section
        .lines()
        .filter_map(|l| l.split_whitespace().next())
        .filter(|c| *c != "help")
        .map(str::to_owned)
        .collect()
}

#[test]
fn the_usage_lines_list_every_subcommand() {
    let subs = subcommands();
    assert_eq!(subs, ["check", "simulate", "verify", "certify"], "{subs:?}");
    let help = out(&run(&["--help"]));
    let usage = help
        .split("Usage:")
        .nth(1)
        .expect("usage")
        .split("\n\n")
        .next()
        .expect("lines");
    let o = run(&[]);
    assert_eq!(o.status.code(), Some(2));
    for sub in &subs {
        assert!(usage.contains(&format!("mpc-gen {sub} SPEC")), "{usage}");
        assert!(
            err(&o).contains(&format!("mpc-gen {sub} SPEC")),
            "{}",
            err(&o)
        );
    }
    // Generation is a form of its own.
    assert!(err(&o).contains("mpc-gen SPEC -o DIR"), "{}", err(&o));
    // The exit codes are in --help, simulate's 3 among them.
    assert!(
        help.contains("Exit codes:") && help.contains("  3  simulate"),
        "{help}"
    );
}

#[test]
fn lang_and_engines_are_checked_before_any_work_and_in_any_case() {
    let missing = "/nonexistent/mpc-gen-first-hour/spec.yaml";
    let o = run(&[missing, "-o", "/nonexistent/out", "--lang", "rust,cobol"]);
    assert_eq!(o.status.code(), Some(2));
    assert!(
        err(&o).contains("--lang") && err(&o).contains("cobol"),
        "{}",
        err(&o)
    );
    assert!(
        !err(&o).contains("spec.yaml"),
        "read the spec first: {}",
        err(&o)
    );
    // Generation without -o says so before reading the spec.
    let o = run(&[missing]);
    assert_eq!(o.status.code(), Some(2));
    assert!(err(&o).contains("add -o DIR"), "{}", err(&o));
    let o = run(&["verify", missing, "--engines", "fortran"]);
    assert_eq!(o.status.code(), Some(2));
    assert!(
        err(&o).contains("--engines") && err(&o).contains("fortran"),
        "{}",
        err(&o)
    );
    // Any case, spaces around the names: the flags parse, and the missing spec is what
    // the error is about.
    for args in [
        &["verify", missing, "--engines", "RUST, C"][..],
        &["simulate", missing, "--engine", "Reference"][..],
        &[missing, "-o", "/nonexistent/out", "--lang", "Rust,C"][..],
    ] {
        let o = run(args);
        assert_eq!(o.status.code(), Some(1), "{args:?}: {}", err(&o));
        assert!(err(&o).contains("spec.yaml"), "{args:?}: {}", err(&o));
    }
    let dir = tmp("lang");
    let o = run(&[
        example("dc_motor.yaml").to_str().expect("utf-8"),
        "-o",
        dir.to_str().expect("utf-8"),
        "--lang",
        "C",
    ]);
    assert!(o.status.success(), "{}", err(&o));
    assert!(dir.join("dc_motor.c").exists() && !dir.join("dc_motor.rs").exists());
    let _ = std::fs::remove_dir_all(dir);
}

#[test]
fn a_missing_compiler_is_exit_2_and_says_so() {
    let spec = example("dc_motor.yaml");
    let spec = spec.to_str().expect("utf-8");
    for (engine, var, tool) in [("rust", "RUSTC", "rustc"), ("c", "CC", "cc")] {
        let path = format!("/nonexistent/{tool}");
        let o = Command::new(EXE)
            .args(["verify", spec, "--engines", engine, "--samples", "0"])
            .env(var, &path)
            .output()
            .expect("runs");
        assert_eq!(o.status.code(), Some(2), "{engine}: {}{}", out(&o), err(&o));
        assert!(
            err(&o).contains(&format!("cannot run {path}")),
            "{engine}: {}",
            err(&o)
        );
        assert!(!out(&o).contains("disagree"), "{engine}: {}", out(&o));
        let o = Command::new(EXE)
            .args(["simulate", spec, "--engine", engine, "--steps", "2"])
            .env(var, &path)
            .output()
            .expect("runs");
        assert_eq!(o.status.code(), Some(2), "{engine}: {}", err(&o));
        assert!(err(&o).contains("cannot run"), "{engine}: {}", err(&o));
    }
}

#[test]
fn check_and_verify_json_print_an_error_object_for_a_bad_spec() {
    let bad = Path::new(env!("CARGO_MANIFEST_DIR")).join("../tests/malformed/traj_bad_interp.yaml");
    let bad = bad.to_str().expect("utf-8");
    for args in [
        &["check", "--json", bad][..],
        &["verify", "--json", bad][..],
    ] {
        let o = run(args);
        assert_eq!(o.status.code(), Some(1), "{args:?}");
        let v: serde_json::Value = serde_json::from_slice(&o.stdout)
            .unwrap_or_else(|e| panic!("{args:?}: not JSON ({e}): {}", out(&o)));
        assert_eq!(v["ok"], false);
        let e = &v["error"];
        assert_eq!(e["path"], "trajectory.interpolate", "{v}");
        assert!(e["line"].as_u64().is_some(), "{v}");
        assert!(e["message"].as_str().is_some_and(|m| !m.is_empty()), "{v}");
        assert!(
            e["hint"]
                .as_str()
                .is_some_and(|h| h.contains("step or linear")),
            "{v}"
        );
        // The human message stays on stderr.
        assert!(err(&o).contains("trajectory.interpolate"), "{}", err(&o));
    }
    // A file that cannot be read.
    let o = run(&["check", "--json", "/nonexistent/mpc-gen-first-hour.yaml"]);
    assert_eq!(o.status.code(), Some(1));
    let v: serde_json::Value = serde_json::from_slice(&o.stdout).expect("JSON");
    assert!(v["error"]["message"].as_str().is_some(), "{v}");
}

#[test]
fn verify_json_is_one_object_per_run() {
    if !optional_tool(have_tool("cc"), "verify --json", "no C compiler") {
        return;
    }
    let spec = example("dc_motor.yaml");
    let o = run(&[
        "verify",
        spec.to_str().expect("utf-8"),
        "--engines",
        "C",
        "--samples",
        "3",
        "--json",
    ]);
    assert_eq!(o.status.code(), Some(0), "{}", err(&o));
    let v: serde_json::Value = serde_json::from_slice(&o.stdout).expect("only JSON on stdout");
    assert_eq!(v["ok"], true);
    assert_eq!(v["spec"], "dc_motor");
    assert_eq!(v["samples"], 3);
    assert_eq!(v["reference"]["violations"], 0);
    let engines = v["engines"].as_array().expect("engines");
    assert_eq!(engines.len(), 1);
    assert_eq!(engines[0]["engine"], "c");
    assert_eq!(engines[0]["agree"], true);
    assert!(
        engines[0]["closed_loop"]["max_diff"]
            .as_f64()
            .is_some_and(|d| d <= 1e-6)
    );
}

#[test]
fn no_warning_has_an_empty_key() {
    // The model and weights badly scaled, the Hessian ill-conditioned: warnings about
    // the whole problem.
    let spec = "\
name: badly_scaled
A: [[0.9, 1.0e5], [0.0, 0.5]]
B: [[0.0], [1.0e-4]]
C: [[1.0, 0.0]]
Q: {diag: [1.0, 1.0e-6]}
R: 1.0e-6
N: 30
constraints:
  u: {min: [-1.0], max: [1.0]}
";
    let c = compile(spec);
    assert!(
        c.analysis
            .warnings
            .iter()
            .any(|w| w.message.contains("badly scaled")),
        "{:?}",
        c.analysis.warnings
    );
    for w in &c.analysis.warnings {
        assert!(!w.path.is_empty(), "{w:?}");
        let shown = w.to_string();
        assert!(
            !shown.starts_with(':') && !shown.starts_with(' '),
            "{shown}"
        );
    }
    // A warning about the whole file names the spec, as an error does.
    let w = mpc_codegen::spec::Warning {
        path: String::new(),
        loc: None,
        message: "about everything".into(),
    };
    assert_eq!(w.to_string(), "spec: about everything");
}

// ---- item 6 --------------------------------------------------------------------------

/// What a new user looks for in the README before anything else: the minimum Rust
/// version (the workspace's `rust-version`, read here, not copied), how to install the
/// binary, the `Cargo.toml` lines for `mpc!`, that `hold` and `times` count steps, that
/// a continuous plant is discretised like the model, and one meaning per status code.
#[test]
fn the_readme_says_what_a_new_user_needs_first() {
    let root = Path::new(env!("CARGO_MANIFEST_DIR")).join("..");
    let readme = std::fs::read_to_string(root.join("README.md")).expect("README.md");
    let flat = readme.split_whitespace().collect::<Vec<_>>().join(" ");
    let cargo = std::fs::read_to_string(root.join("Cargo.toml")).expect("Cargo.toml");
    let msrv = cargo
        .lines()
        .find_map(|l| l.trim().strip_prefix("rust-version = "))
        .expect("the workspace's rust-version")
        .trim_matches('"');
    assert!(
        flat.contains(&format!("needs Rust {msrv} or newer")),
        "the README does not give the minimum Rust version {msrv}"
    );
    assert!(flat.contains("cargo install --path mpc-codegen"));
    assert!(
        flat.contains("mpc-macros = { path = "),
        "the Cargo.toml lines for mpc!"
    );
    assert!(flat.contains("(hold and times count steps, not seconds)"));
    assert!(
        flat.contains(
            "# optional model mismatch (continuous: true # discretises it like the model)"
        )
    );
    assert!(
        !flat.contains("1 almost solved,"),
        "status 1 has one meaning"
    );
    assert!(flat.contains("one meaning for every engine in the CSV's `status` column"));
    // The README's citations point at the reference in the repository, never at a SPEC
    // file that is not there.
    assert!(!readme.contains("SPEC §"));
    assert!(root.join("docs/REFERENCE.md").is_file());
}

#[test]
fn the_messages_read_right() {
    let base = "\
name: words
A: [[1.0, 0.1], [0.0, 1.0]]
B: [[0.0], [0.1]]
C: [[1.0, 0.0]]
Q: {diag: [1.0, 1.0]}
R: 1.0
N: 10
";
    // `interpolation:` is another form of `interpolate`.
    let e = refused(&format!(
        "{base}trajectory:\n  points: [[0.0], [1.0]]\n  interpolation: linear\n"
    ));
    assert!(e.contains("did you mean `interpolate`?"), "{e}");
    // The value: no "unknown interpolation the string".
    let e = refused(&format!(
        "{base}trajectory:\n  points: [[0.0], [1.0]]\n  interpolate: Lineer\n"
    ));
    assert!(
        e.contains("the string \"Lineer\" is not an interpolation"),
        "{e}"
    );
    assert!(e.contains("did you mean `linear`?"), "{e}");
    assert!(!e.contains("interpolation the string"), "{e}");
    // One input: "1 number", "2 entries".
    let e = refused(&format!("{base}constraints:\n  u: {{min: [-1.0, -2.0]}}\n"));
    assert!(e.contains("has 2 entries, expected 1"), "{e}");
    assert!(e.contains("give exactly 1 number, one per entry"), "{e}");
    assert!(!e.contains("1 numbers"), "{e}");
    let e = refused(&base.replace("B: [[0.0], [0.1]]", "B: [[0.0, 1.0], [0.1]]"));
    assert!(e.contains("has 1 entry, but B must be 2×2"), "{e}");
    assert!(!e.contains("1 numbers") && !e.contains("1 entries"), "{e}");
    let e = refused(&format!("{base}codegen: {{scalar: f16}}\n"));
    assert!(e.contains("the string \"f16\" is not a scalar type"), "{e}");
}

/// Run by [`skipped_tests_say_so_and_fail_under_ci`] in a child process: a test whose
/// tool is missing.
#[test]
#[ignore = "run by skipped_tests_say_so_and_fail_under_ci"]
fn child_with_a_missing_tool() {
    if !optional_tool(
        false,
        "child_with_a_missing_tool",
        "a tool this machine lacks",
    ) {
        return;
    }
    unreachable!("the tool is missing");
}

#[test]
fn skipped_tests_say_so_and_fail_under_ci() {
    let me = std::env::current_exe().expect("the test binary");
    let child = |ci: Option<&str>| {
        let mut cmd = Command::new(&me);
        // The child test's name in this binary: its module path without the crate's.
        let path = concat!(module_path!(), "::child_with_a_missing_tool");
        let name = path.split_once("::").map_or(path, |(_, name)| name);
        cmd.args(["--exact", name, "--ignored"]);
        cmd.env_remove("CI");
        if let Some(v) = ci {
            cmd.env("CI", v);
        }
        cmd.output().expect("runs")
    };
    // Passing, but saying so in what `cargo test` shows for a passing test.
    let o = child(None);
    assert!(o.status.success(), "{}{}", out(&o), err(&o));
    assert!(
        err(&o).contains("skipping: child_with_a_missing_tool (a tool this machine lacks)"),
        "stdout:\n{}\nstderr:\n{}",
        out(&o),
        err(&o)
    );
    // Under CI=true a missing tool is a failure.
    let o = child(Some("true"));
    assert!(!o.status.success(), "{}", out(&o));
    assert!(out(&o).contains("missing under CI=true"), "{}", out(&o));
}
