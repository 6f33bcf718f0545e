//! `mpc-gen SPEC -o DIR` and `simulate --engine rust|c` through the command line:
//! the files of REFERENCE §3, byte-identical on a second run, a foreign file never
//! overwritten without --force, and the compiled engines against the reference.

use std::path::{Path, PathBuf};
use std::process::Command;

const EXE: &str = env!("CARGO_BIN_EXE_mpc-gen");

fn example(name: &str) -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("../examples")
        .join(name)
}

fn tmp(label: &str) -> PathBuf {
    let p = std::env::temp_dir().join(format!("mpc-gen-cli-{label}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&p);
    p
}

fn names(dir: &Path) -> Vec<String> {
    let mut v: Vec<String> = std::fs::read_dir(dir)
        .expect("dir")
        .map(|e| e.expect("entry").file_name().to_string_lossy().into_owned())
        .collect();
    v.sort();
    v
}

#[test]
fn generation_writes_the_three_files_deterministically() {
    let (a, b) = (tmp("gen-a"), tmp("gen-b"));
    for d in [&a, &b] {
        let out = Command::new(EXE)
            .arg(example("speed_tracking.yaml"))
            .arg("-o")
            .arg(d)
            .output()
            .expect("runs");
        assert!(
            out.status.success(),
            "{}",
            String::from_utf8_lossy(&out.stderr)
        );
    }
    assert_eq!(
        names(&a),
        ["speed_tracking.c", "speed_tracking.h", "speed_tracking.rs"]
    );
    for f in names(&a) {
        assert_eq!(
            std::fs::read(a.join(&f)).expect("a"),
            std::fs::read(b.join(&f)).expect("b"),
            "{f} differs"
        );
    }
    let rust_only = tmp("gen-rust");
    let out = Command::new(EXE)
        .arg(example("speed_tracking.yaml"))
        .args(["--lang", "rust", "-o"])
        .arg(&rust_only)
        .output()
        .expect("runs");
    assert!(out.status.success());
    assert_eq!(names(&rust_only), ["speed_tracking.rs"]);
    // A foreign file is kept, and --force replaces it.
    std::fs::write(rust_only.join("speed_tracking.rs"), "// my own code\n").expect("write");
    let out = Command::new(EXE)
        .arg(example("speed_tracking.yaml"))
        .args(["--lang", "rust", "-o"])
        .arg(&rust_only)
        .output()
        .expect("runs");
    assert_eq!(out.status.code(), Some(1));
    assert!(String::from_utf8_lossy(&out.stderr).contains("--force"));
    assert_eq!(
        std::fs::read_to_string(rust_only.join("speed_tracking.rs")).expect("read"),
        "// my own code\n"
    );
    let out = Command::new(EXE)
        .arg(example("speed_tracking.yaml"))
        .args(["--lang", "rust", "--force", "-o"])
        .arg(&rust_only)
        .output()
        .expect("runs");
    assert!(out.status.success());
    for d in [a, b, rust_only] {
        let _ = std::fs::remove_dir_all(d);
    }
}

fn csv(path: &Path) -> Vec<Vec<f64>> {
    std::fs::read_to_string(path)
        .expect("csv")
        .lines()
        .skip(1)
        .map(|l| l.split(',').map(|f| f.parse().expect("number")).collect())
        .collect()
}

#[test]
fn compiled_engines_match_the_reference_engine() {
    let dir = tmp("engines");
    std::fs::create_dir_all(&dir).expect("dir");
    for spec in ["dc_motor.yaml", "double_integrator.yaml"] {
        let reference = dir.join(format!("{spec}.ref.csv"));
        let out = Command::new(EXE)
            .arg("simulate")
            .arg(example(spec))
            .arg("-o")
            .arg(&reference)
            .output()
            .expect("runs");
        assert!(out.status.success());
        for engine in ["rust", "c"] {
            let path = dir.join(format!("{spec}.{engine}.csv"));
            let out = Command::new(EXE)
                .arg("simulate")
                .arg(example(spec))
                .args(["--engine", engine, "-o"])
                .arg(&path)
                .output()
                .expect("runs");
            assert!(
                out.status.success(),
                "{engine}: {}",
                String::from_utf8_lossy(&out.stderr)
            );
            let (a, b) = (csv(&path), csv(&reference));
            assert_eq!(a.len(), b.len());
            for (ra, rb) in a.iter().zip(&b) {
                for (x, y) in ra.iter().zip(rb).take(ra.len() - 2) {
                    assert!(
                        (x - y).abs() <= 1e-8 * y.abs().max(1.0),
                        "{spec} {engine}: {x} vs {y}"
                    );
                }
            }
        }
    }
    let _ = std::fs::remove_dir_all(dir);
}
