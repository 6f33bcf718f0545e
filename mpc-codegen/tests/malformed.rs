//! The malformed-spec corpus (`tests/malformed/*.yaml`): every file must be rejected (by
//! the library pipeline `check` and generation share, and by the CLI)
//! with exit status 1, a message containing each of its `# expect:` lines, no panic,
//! and nothing written to the output folder.

use std::path::{Path, PathBuf};
use std::process::Command;

fn corpus() -> Vec<(PathBuf, Vec<String>)> {
    let dir = Path::new(env!("CARGO_MANIFEST_DIR")).join("../tests/malformed");
    let mut out = Vec::new();
    for entry in std::fs::read_dir(&dir).expect("tests/malformed exists") {
        let path = entry.expect("readable entry").path();
        if path.extension().and_then(|e| e.to_str()) != Some("yaml") {
            continue;
        }
        let bytes = std::fs::read(&path).expect("readable spec");
        let sidecar = path.with_extension("expect");
        let text = if sidecar.exists() {
            std::fs::read(&sidecar).expect("readable sidecar")
        } else {
            bytes
        };
        let expects: Vec<String> = String::from_utf8_lossy(&text)
            .lines()
            .filter_map(|l| l.strip_prefix("# expect: ").map(str::to_owned))
            .collect();
        assert!(
            !expects.is_empty(),
            "{} has no `# expect:` line",
            path.display()
        );
        out.push((path, expects));
    }
    out.sort();
    assert!(out.len() >= 25, "the corpus must hold at least 25 specs");
    out
}

#[test]
fn library_rejects_every_malformed_spec_with_its_message() {
    let mut failures = Vec::new();
    for (path, expects) in corpus() {
        let bytes = std::fs::read(&path).expect("readable");
        match mpc_codegen::pipeline::compile_bytes_in(&bytes, path.parent()) {
            Ok(_) => failures.push(format!("{}: accepted", path.display())),
            Err(e) => {
                let msg = e.to_string();
                for x in &expects {
                    if !msg.contains(x.as_str()) {
                        failures.push(format!(
                            "{}: message lacks {x:?}:\n    {msg}",
                            path.display()
                        ));
                    }
                }
            }
        }
    }
    assert!(failures.is_empty(), "{}", failures.join("\n"));
}

#[test]
fn cli_rejects_every_malformed_spec_and_writes_nothing() {
    let exe = env!("CARGO_BIN_EXE_mpc-gen");
    let tmp = std::env::temp_dir().join(format!("mpc-gen-malformed-{}", std::process::id()));
    let out = tmp.join("out");
    std::fs::create_dir_all(&out).expect("temp dir");
    std::fs::write(out.join("keep.txt"), "the user's file\n").expect("sentinel");
    let before = snapshot(&out);
    let mut failures = Vec::new();
    for (path, expects) in corpus() {
        let check = Command::new(exe)
            .arg("check")
            .arg(&path)
            .output()
            .expect("runs");
        let stderr = String::from_utf8_lossy(&check.stderr);
        if check.status.code() != Some(1) {
            failures.push(format!(
                "{}: check exit {:?}",
                path.display(),
                check.status.code()
            ));
        }
        if stderr.contains("panicked") {
            failures.push(format!("{}: check panicked: {stderr}", path.display()));
        }
        // What the spec holds is echoed escaped (no terminal control sequences) and
        // numbers are short (no hundreds of digits).
        if stderr.chars().any(|c| c.is_control() && c != '\n') {
            failures.push(format!(
                "{}: control characters in {stderr:?}",
                path.display()
            ));
        }
        let longest_digits = stderr
            .split(|c: char| !c.is_ascii_digit())
            .map(str::len)
            .max()
            .unwrap_or(0);
        if longest_digits > 24 {
            failures.push(format!(
                "{}: a number of {longest_digits} digits in {stderr}",
                path.display()
            ));
        }
        for x in &expects {
            if !stderr.contains(x.as_str()) {
                failures.push(format!("{}: stderr lacks {x:?}: {stderr}", path.display()));
            }
        }
        let json = Command::new(exe)
            .args(["check", "--json"])
            .arg(&path)
            .output()
            .expect("runs");
        // One JSON error object on stdout (issue 17), the message on stderr as before.
        let object: Option<serde_json::Value> = serde_json::from_slice(&json.stdout).ok();
        let is_error = object.as_ref().is_some_and(|v| {
            v["ok"] == false
                && v["error"]["message"]
                    .as_str()
                    .is_some_and(|m| !m.is_empty())
        });
        if json.status.code() != Some(1) || !is_error {
            failures.push(format!(
                "{}: check --json must exit 1 and print one JSON error object, printed {:?}",
                path.display(),
                String::from_utf8_lossy(&json.stdout)
            ));
        }
        let generate = Command::new(exe)
            .arg(&path)
            .arg("-o")
            .arg(&out)
            .output()
            .expect("runs");
        if generate.status.success()
            || String::from_utf8_lossy(&generate.stderr).contains("panicked")
        {
            failures.push(format!(
                "{}: generation did not fail cleanly",
                path.display()
            ));
        }
        if snapshot(&out) != before {
            failures.push(format!(
                "{}: generation changed the output folder",
                path.display()
            ));
        }
    }
    let _ = std::fs::remove_dir_all(&tmp);
    assert!(failures.is_empty(), "{}", failures.join("\n"));
}

fn snapshot(dir: &Path) -> Vec<(PathBuf, Vec<u8>)> {
    let mut v: Vec<(PathBuf, Vec<u8>)> = std::fs::read_dir(dir)
        .expect("readable")
        .map(|e| {
            let p = e.expect("entry").path();
            let b = std::fs::read(&p).unwrap_or_default();
            (p, b)
        })
        .collect();
    v.sort();
    v
}
