//! Large workspaces (issue 14, item 2): a generated Rust controller whose workspace is
//! larger than a thread's stack. `let c = Controller::new();` in such a thread
//! overflows its stack in a debug build (the negative control below shows that this
//! test's setup reproduces it); `Controller::INIT` in a `static` (evaluated at compile
//! time) and `reset` (in place) run it without a stack copy. `check` reports the
//! workspace size (`WORKSPACE_BYTES` of the compiled module) and warns above 2 MiB.

use std::path::PathBuf;
use std::process::Command;

use mpc_codegen::emit::{self, Langs};
use mpc_codegen::engine::compiled::{have_tool, optional_tool};
use mpc_codegen::pipeline;
use mpc_codegen::problem::Scalar;

/// m = 1, N = 200: nz = 200, so the LDLᵀ factor alone is 201 · 200 · 8 bytes (~320 KB),
/// more than twice the 128 KiB stack the driver's thread gets.
fn spec(horizon: usize) -> String {
    format!(
        "\
name: wide
A: [[1.0, 0.1], [0.0, 1.0]]
B: [[0.005], [0.1]]
C: [[1.0, 0.0]]
Q: {{diag: [1.0, 0.1]}}
R: 0.1
N: {horizon}
constraints:
  u: {{min: [-1.0], max: [1.0]}}
simulation: {{x0: [1.0, 0.0], steps: 5}}
"
    )
}

const THREAD_STACK: usize = 128 << 10;

fn driver(mode: &str) -> String {
    let body = match mode {
        // The controller in a static, reached through a Mutex: no stack copy.
        "static" => {
            "static CTL: std::sync::Mutex<wide::Controller> =
                std::sync::Mutex::new(wide::Controller::INIT);
            let mut c = match CTL.lock() { Ok(g) => g, Err(p) => p.into_inner() };
            c.reset();
            let mut last = 0;
            for _ in 0..3 {
                let (u, st) = c.step(&[1.0, 0.0], &r);
                assert!(u[0].is_finite() && u[0].abs() <= 1.0);
                last = st;
            }
            last"
        }
        // The naive use: a local controller (the negative control: overflows).
        _ => {
            "let mut c = wide::Controller::new();
            let (_, st) = c.step(&[1.0, 0.0], &r);
            st"
        }
    };
    format!(
        "#[path = \"wide.rs\"]
mod wide;
fn main() {{
    let h = std::thread::Builder::new()
        .stack_size({THREAD_STACK})
        .spawn(|| {{
            let r = [0.0; wide::WINDOW];
            {body}
        }})
        .expect(\"spawn\");
    let st = h.join().expect(\"join\");
    println!(\"status {{st}} bytes {{}}\", wide::WORKSPACE_BYTES);
}}
"
    )
}

fn build_dir() -> PathBuf {
    let d = std::env::temp_dir().join(format!("mpc-gen-workspace-{}", std::process::id()));
    std::fs::create_dir_all(&d).expect("temp dir");
    d
}

#[test]
fn large_controller_in_static_storage_runs_in_a_small_debug_thread() {
    if !optional_tool(have_tool("rustc"), "rustc", "the debug-build stack test") {
        return;
    }
    let c = pipeline::compile_bytes(spec(200).as_bytes()).expect("compiles");
    let baked = mpc_codegen::bake::bake(&c.qp, &c.problem).expect("bake");
    let bytes = baked.workspace_bytes(Scalar::F64);
    assert!(bytes > 2 * THREAD_STACK, "workspace {bytes}");
    let files = emit::generate(
        &c,
        Langs {
            rust: true,
            c: false,
        },
    )
    .expect("generate");
    let rs = files
        .iter()
        .find(|f| f.name.ends_with(".rs"))
        .expect("rust file");
    let dir = build_dir();
    std::fs::write(dir.join("wide.rs"), &rs.contents).expect("write");
    let run = |mode: &str| {
        let main = dir.join(format!("{mode}.rs"));
        std::fs::write(&main, driver(mode)).expect("write driver");
        let exe = dir.join(mode);
        let out = Command::new("rustc")
            .args(["--edition=2021", "-C", "opt-level=0", "-C", "debuginfo=0"])
            .arg("-o")
            .arg(&exe)
            .arg(&main)
            .output()
            .expect("rustc");
        assert!(
            out.status.success(),
            "{mode}: rustc failed:\n{}",
            String::from_utf8_lossy(&out.stderr)
        );
        Command::new(&exe).output().expect("run")
    };
    // Negative control: the local controller overflows the thread's stack.
    let naive = run("local");
    assert!(
        !naive.status.success(),
        "a local controller of {bytes} bytes ran in a {THREAD_STACK}-byte stack: the test does not reproduce the overflow"
    );
    let ok = run("static");
    let text = String::from_utf8_lossy(&ok.stdout);
    assert!(
        ok.status.success(),
        "static controller: {}\n{}",
        text,
        String::from_utf8_lossy(&ok.stderr)
    );
    assert_eq!(
        text.trim(),
        format!("status 0 bytes {bytes}"),
        "status of the static controller and WORKSPACE_BYTES against Baked::workspace_bytes"
    );
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn check_prints_the_workspace_and_warns_above_a_thread_stack() {
    // N = 520: nz = 520, the factor is 521 · 520 · 8 bytes, above 2 MiB.
    for (horizon, warns) in [(40, false), (520, true)] {
        let c = pipeline::compile_bytes(spec(horizon).as_bytes()).expect("compiles");
        let baked = mpc_codegen::bake::bake(&c.qp, &c.problem).expect("bake");
        let bytes = baked.workspace_bytes(Scalar::F64);
        // Both reports from one computation (one bake and one sampled loop at N = 520).
        let (v, text, _) =
            mpc_codegen::report::json_and_text(&c.problem, &c.analysis, &c.qp, "spec");
        assert_eq!(v["workspace_bytes"]["f64"], bytes, "N = {horizon}");
        assert_eq!(v["workspace_bytes"]["bytes"], bytes, "N = {horizon}");
        // The same as each report on its own.
        if horizon == 40 {
            assert_eq!(v, mpc_codegen::report::json(&c.problem, &c.analysis, &c.qp));
            assert_eq!(
                text,
                mpc_codegen::report::text(&c.problem, &c.analysis, &c.qp, "spec")
            );
        }
        assert!(
            text.contains(&format!("workspace: {bytes} bytes")),
            "N = {horizon}: {text}"
        );
        let warned = v["warnings"].as_array().expect("warnings").iter().any(|w| {
            w.as_str()
                .is_some_and(|s| s.starts_with("N: the controller's workspace"))
        });
        assert_eq!(warned, warns, "N = {horizon}: {}", v["warnings"]);
        assert_eq!(text.contains("stack of a"), warns);
    }
}
