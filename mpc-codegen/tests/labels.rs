//! Issue 17, item 7: names and units of the states, inputs and outputs (REFERENCE §1
//! `names`, `units`): validated against the dimensions, refused when they hold line
//! breaks or invisible characters, reported by `check` (text and JSON) and written
//! into the comments of the emitted C and Rust, where no text can end a comment.

use std::process::Command;

use mpc_codegen::emit::{self, Langs};
use mpc_codegen::pipeline;

use crate::common;

const PLANT: &str = "name: labelled\ndt: 0.1\nA: [[1.0, 0.1], [0.0, 1.0]]\nB: [[0.0], [0.1]]\nC: [[1.0, 0.0]]\nQ: 1.0\nR: 1.0\nN: 5\nconstraints: {u: {min: [-1], max: [1]}}\n";

fn outputs(spec: &str) -> (String, String, String) {
    let c = pipeline::compile_bytes(spec.as_bytes()).expect("compiles");
    let files = emit::generate(
        &c,
        Langs {
            rust: true,
            c: true,
        },
    )
    .expect("emits");
    let text = |suffix: &str| {
        files
            .iter()
            .find(|f| f.name.ends_with(suffix))
            .map(|f| f.contents.clone())
            .expect("file")
    };
    (text(".rs"), text(".h"), text(".c"))
}

/// The text of `c` outside its comments (block and line comments, string literals
/// kept), to see what a compiler would read.
fn c_code(c: &str) -> String {
    let (mut out, mut rest) = (String::new(), c);
    loop {
        let block = rest.find("/*");
        let line = rest.find("//");
        match (block, line) {
            (Some(b), l) if l.is_none_or(|l| b < l) => {
                out.push_str(&rest[..b]);
                match rest[b + 2..].find("*/") {
                    Some(e) => rest = &rest[b + 2 + e + 2..],
                    None => return out,
                }
            }
            (_, Some(l)) => {
                out.push_str(&rest[..l]);
                rest = rest[l..].find('\n').map_or("", |e| &rest[l + e..]);
            }
            _ => {
                out.push_str(rest);
                return out;
            }
        }
    }
}

#[test]
fn names_and_units_reach_check_and_the_emitted_comments() {
    let spec = format!(
        "{PLANT}names: {{x: [position, speed], u: [force], y: [position]}}\nunits: {{x: [m, m/s], u: [N], y: [m]}}\n"
    );
    let (rs, h, _) = outputs(&spec);
    assert!(rs.contains("/// * x[1]: speed (m/s)"), "{}", &rs[..2000]);
    assert!(rs.contains("/// * u[0]: force (N)"));
    assert!(h.contains("x[1]: speed (m/s)") && h.contains("y[0]: position (m)"));
    // Without names the comments are what they were.
    let (rs, h, _) = outputs(PLANT);
    assert!(rs.contains("/// Number of states.\n") && h.contains("/** Number of states. */"));

    let dir = std::env::temp_dir().join(format!("mpc-gen-labels-{}", std::process::id()));
    std::fs::create_dir_all(&dir).expect("dir");
    let path = dir.join("spec.yaml");
    std::fs::write(&path, &spec).expect("spec");
    let exe = env!("CARGO_BIN_EXE_mpc-gen");
    let out = Command::new(exe)
        .arg("check")
        .arg(&path)
        .output()
        .expect("runs");
    let text = String::from_utf8_lossy(&out.stdout);
    assert!(
        text.contains("states       x0 position [m], x1 speed [m/s]"),
        "{text}"
    );
    assert!(text.contains("inputs       u0 force [N]"), "{text}");
    let out = Command::new(exe)
        .args(["check", "--json"])
        .arg(&path)
        .output()
        .expect("runs");
    let js: serde_json::Value = serde_json::from_slice(&out.stdout).expect("JSON");
    assert_eq!(js["names"]["x"], serde_json::json!(["position", "speed"]));
    assert_eq!(js["units"]["y"], serde_json::json!(["m"]));
    // The CSV header stays as REFERENCE §3 says.
    let csv = dir.join("loop.csv");
    let out = Command::new(exe)
        .args(["simulate"])
        .arg(&path)
        .arg("-o")
        .arg(&csv)
        .output()
        .expect("runs");
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let header = std::fs::read_to_string(&csv).expect("csv");
    assert!(header.starts_with("k,t,x0,x1,u0,y0,r0,"), "{header}");
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn no_name_can_end_a_comment_or_break_a_line() {
    // Accepted, but neutralised in every comment: `*/`, `/*`, quotes, a backslash.
    let evil = r#"a */ int pwned; /* "q" \"#;
    let spec = format!(
        "{PLANT}names: {{x: ['{evil}', b], u: [\"*/*/\"], y: [y]}}\nunits: {{y: ['*/']}}\n"
    );
    let (rs, h, c) = outputs(&spec);
    for (what, text) in [("header", &h), ("source", &c)] {
        let code = c_code(text);
        assert!(
            !code.contains("pwned"),
            "{what}: the name escaped its comment"
        );
        assert!(!code.contains("\"q\""), "{what}");
    }
    assert!(h.contains(r#"x[0]: a * / int pwned; / * "q" \"#), "{h}");
    // Rust: the text is a doc comment, and the module still parses.
    assert!(rs.contains("pwned"));
    let tokens: proc_macro2::TokenStream = rs.parse().expect("the module tokenizes");
    assert!(
        !tokens.to_string().contains("pwned ;"),
        "a name became code"
    );
    let code: String = rs
        .lines()
        .filter(|l| !l.trim_start().starts_with("//"))
        .collect();
    assert!(!code.contains("pwned"));
    // Line breaks, tabs and invisible characters are refused where they are written.
    for (bad, what) in [
        ("\"a\\nb\"", "U+000A"),
        ("\"a\\tb\"", "U+0009"),
        ("\"a\\u202Eb\"", "U+202E"),
        ("\"a\\u200Bb\"", "U+200B"),
    ] {
        let spec = format!("{PLANT}names: {{x: [p, {bad}]}}\n");
        let e = pipeline::compile_bytes(spec.as_bytes()).expect_err(bad);
        let msg = e.to_string();
        assert!(msg.starts_with("names.x[1] (line 10, column 16)"), "{msg}");
        assert!(msg.contains(what), "{msg}");
    }
    // Counts against the dimensions, empty names, long names, numbers.
    for (text, want) in [
        (
            "names: {y: [a, b]}",
            "names.y (line 10, column 12): has 2 entries, but the model has p = 1",
        ),
        (
            "units: {x: [m]}",
            "units.x (line 10, column 12): has 1 entry, but the model has n = 2",
        ),
        (
            "names: {u: ['  ']}",
            "names.u[0] (line 10, column 13): the name is empty",
        ),
        (
            "names: {u: [aaaaaaaaaaaaaaaaaaaaaaaaaaaaaaaaaaaaaaaaa]}",
            "more than the limit of 40",
        ),
        ("units: {u: [1]}", "expected a unit as text"),
        ("names: {z: [a]}", "unknown key `z`"),
    ] {
        let spec = format!("{PLANT}{text}\n");
        let e = pipeline::compile_bytes(spec.as_bytes()).expect_err(text);
        assert!(e.to_string().contains(want), "{text}: {e}");
    }
}

/// Every example gives its sample time, so that its CSV and figures are in seconds
/// (the quadcopter lacked it).
#[test]
fn every_example_gives_its_dt() {
    for spec in common::examples() {
        let c = pipeline::compile_file(&spec).expect("example compiles");
        assert!(c.problem.dt.is_some(), "{}: no dt", spec.display());
    }
}
