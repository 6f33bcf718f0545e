//! `simulate --engine rust|c`: the emitted code plus a small driver, compiled with
//! the system's compiler, run as an [`ExternalEngine`].
//!
//! The drivers only translate the line protocol of [`super::external`] into calls of
//! the generated API (`Controller::set_u_prev` + `step` in Rust; the workspace's
//! u(k-1) + `<name>_step` in C). The closed loop stays in [`crate::sim`].

use std::process::Command;

use super::external::{BuildDir, ExternalEngine, ExternalError, Layout, run_build};
use crate::problem::{Problem, Scalar};

/// A compiled engine and the folder that holds its build (removed on drop).
pub struct CompiledEngine {
    /// The running driver.
    pub engine: ExternalEngine,
    /// The build folder, removed when the engine is dropped.
    pub(crate) _dir: BuildDir,
}

fn rust_driver(problem: &Problem) -> String {
    let name = &problem.name;
    let real = match problem.codegen.scalar {
        Scalar::F64 => "f64",
        Scalar::F32 => "f32",
    };
    let set_measured = if problem.nv() > 0 {
        format!(
            "let mut vm = [0.0 as {real}; NV];\n        \
             for (d, s) in vm.iter_mut().zip(&v[MEAS..MEAS + NV]) {{ *d = *s as {real}; }}\n        \
             c.set_measured(&vm);"
        )
    } else {
        String::new()
    };
    let estimate = if problem.estimator.is_some() {
        "let (xh, dh) = c.estimate();\n        \
         for e in xh.iter().chain(dh.iter()) {\n            \
         let _ = write!(out, \" {:016x}\", (*e as f64).to_bits());\n        }"
            .to_string()
    } else {
        String::new()
    };
    format!(
        r#"// Closed-loop driver of mpc-gen's rust engine: reads requests, answers steps.
#[path = "{name}.rs"]
mod {name};
use std::io::{{BufRead, Write}};

fn bits(s: &str) -> f64 {{
    f64::from_bits(u64::from_str_radix(s, 16).unwrap_or(0x7ff8_0000_0000_0000))
}}

fn main() {{
    use {name}::{{NX, NU, NV, WINDOW}};
    const MEAS: usize = if {name}::HAS_ESTIMATOR {{ {name}::NY }} else {{ NX }};
    let stdin = std::io::stdin();
    let mut out = std::io::BufWriter::new(std::io::stdout().lock());
    let mut c = {name}::Controller::new();
    for line in stdin.lock().lines() {{
        let Ok(line) = line else {{ break }};
        let v: Vec<f64> = line.split_whitespace().map(bits).collect();
        if v.len() != MEAS + NV + NU + WINDOW {{
            break;
        }}
        let mut x = [0.0 as {real}; MEAS];
        let mut up = [0.0 as {real}; NU];
        let mut r = [0.0 as {real}; WINDOW];
        for (d, s) in x.iter_mut().zip(&v[..MEAS]) {{ *d = *s as {real}; }}
        {set_measured}
        for (d, s) in up.iter_mut().zip(&v[MEAS + NV..MEAS + NV + NU]) {{ *d = *s as {real}; }}
        for (d, s) in r.iter_mut().zip(&v[MEAS + NV + NU..]) {{ *d = *s as {real}; }}
        c.set_u_prev(&up);
        let (u, status) = c.step(&x, &r);
        let _ = write!(out, "{{}} {{}}", status, c.last_iterations());
        for ui in u {{
            let _ = write!(out, " {{:016x}}", (ui as f64).to_bits());
        }}
        {estimate}
        let _ = writeln!(out);
        let _ = out.flush();
    }}
}}
"#
    )
}

/// Build the emitted Rust `source` of `problem` with `rustc -O` and start it.
pub fn start_rust(problem: &Problem, source: &str) -> Result<CompiledEngine, ExternalError> {
    let dir = BuildDir::new("rust")?;
    std::fs::write(dir.path.join(format!("{}.rs", problem.name)), source)?;
    let main = dir.path.join("driver.rs");
    std::fs::write(&main, rust_driver(problem))?;
    let exe = dir.path.join("driver");
    let rustc = std::env::var("RUSTC").unwrap_or_else(|_| "rustc".into());
    let mut cmd = Command::new(&rustc);
    cmd.arg("--edition=2021")
        .arg("-O")
        .arg("--crate-name")
        .arg("mpc_gen_driver")
        .arg("-o")
        .arg(&exe)
        .arg(&main)
        .current_dir(&dir.path);
    run_build(cmd, &rustc)?;
    let engine = ExternalEngine::start(&exe, Layout::of(problem))?;
    Ok(CompiledEngine { engine, _dir: dir })
}

/// Whether a program can be started (for tests that need a tool the machine may lack).
pub fn have_tool(tool: &str) -> bool {
    Command::new(tool)
        .arg("--version")
        .output()
        .is_ok_and(|o| o.status.success())
}

/// Whether the tests run under CI (`CI=true`), where a missing tool is a failure.
pub fn under_ci() -> bool {
    std::env::var("CI").is_ok_and(|v| v.eq_ignore_ascii_case("true") || v == "1")
}

/// For a test that needs an optional tool: `true` when `available`; otherwise it
/// says `skipping: <what> (<why>)` and returns `false`, except under `CI=true`,
/// where `.ci/run` has installed every tool and a missing one is a failure (panic).
///
/// The line goes to the process's standard error itself, not through `println!`, which
/// the test harness captures and shows only for failing tests: a passing test that
/// skipped says so in `cargo test`'s output.
pub fn optional_tool(available: bool, what: &str, why: &str) -> bool {
    if available {
        return true;
    }
    assert!(
        !under_ci(),
        "{what} is missing under CI=true ({why}); .ci/run installs it"
    );
    say_skipping(&format!("{what} ({why})"));
    false
}

/// Writes `skipping: <what>` where the user sees it: straight to the standard error
/// (the test harness captures `print!` and `eprint!` of passing tests, not this).
pub fn say_skipping(what: &str) {
    use std::io::Write;
    let mut err = std::io::stderr().lock();
    let _ = writeln!(err, "skipping: {what}");
    let _ = err.flush();
}

/// Whether `compiler` can compile a C file that includes `<math.h>` and `<stdint.h>`
/// (a cross compiler without its C library cannot).
pub fn has_c_library(compiler: &str, flags: &[&str]) -> bool {
    static PROBES: std::sync::atomic::AtomicUsize = std::sync::atomic::AtomicUsize::new(0);
    let probe = PROBES.fetch_add(1, std::sync::atomic::Ordering::Relaxed);
    let dir =
        std::env::temp_dir().join(format!("mpc-gen-libc-probe-{}-{probe}", std::process::id()));
    if std::fs::create_dir_all(&dir).is_err() {
        return false;
    }
    let src = dir.join("probe.c");
    let ok = std::fs::write(
        &src,
        "#include <math.h>\n#include <stdint.h>\nint probe(void) { return (int)INFINITY > 0; }\n",
    )
    .is_ok()
        && Command::new(compiler)
            .args(flags)
            .arg("-c")
            .arg(&src)
            .arg("-o")
            .arg(dir.join("probe.o"))
            .output()
            .is_ok_and(|o| o.status.success());
    let _ = std::fs::remove_dir_all(&dir);
    ok
}
