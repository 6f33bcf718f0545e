//! The emitted f32 controllers running on an emulated Cortex-M4F, for every example in
//! `examples/`:
//!
//! * C: each example's f32 C with the bare-metal harness of `examples/cortex_m/` (its own
//!   start-up code and linker script, output and exit by semihosting), built with
//!   `arm-none-eabi-gcc` for the Cortex-M4F and run under `qemu-system-arm -M mps2-an386`;
//!   the same driver and controller built for the host with `gcc`. The two outputs
//!   (status, iterations, every input as its bits, the plant's state as its bits, at
//!   every step of the closed loop) must be identical, and the host's inputs must follow
//!   the in-process f32 engine's closed loop (so that the driver is the spec's loop);
//! * Rust: the same examples' f32 Rust in the `no_std` crate `examples/cortex_m_rust/`,
//!   one binary running every closed loop, built for `thumbv7em-none-eabihf` and run under
//!   the same emulator: its output must be identical to the C's.
//!
//! What makes the bits agree: `-ffp-contract=off` for both C builds (GCC's default for
//! GNU C, `-ffp-contract=fast`, fuses a*b+c into the M4F's `vfma.f32`, rounded once
//! instead of twice; x86-64 without `-march` has no FMA, but the flag keeps the host
//! honest too), IEEE single precision on both sides (SSE on x86-64, the FPv4-SP unit on
//! the target, round to nearest, subnormals kept: FPSCR's reset value), and the plant in
//! double, which the M4F computes with libgcc's (or Rust's compiler-builtins') correctly
//! rounded soft-float routines. Rust never fuses. Neither `-ffast-math` nor
//! `-funsafe-math-optimizations` may be used.
//!
//! The loops are cut at [`MAX_STEPS`] steps. A missing tool (arm-none-eabi-gcc with
//! newlib, qemu-system-arm, the thumbv7em-none-eabihf Rust target) prints a skip line;
//! under `CI=true` it is a failure. `MPC_CORTEX_M_KEEP=<dir>` keeps the build folders.

use std::fmt::Write as _;
use std::path::{Path, PathBuf};
use std::process::Command;
use std::time::{Duration, Instant};

use mpc_codegen::bake::{Baked, bake};
use mpc_codegen::emit::{c, rust};
use mpc_codegen::engine::baked::BakedEngineF32;
use mpc_codegen::engine::compiled::{has_c_library, have_tool, optional_tool};
use mpc_codegen::pipeline;
use mpc_codegen::problem::{Problem, Scalar, StepDisturbance};
use mpc_codegen::sim::simulate;
use nalgebra::DMatrix;

/// The longest closed loop run on the emulator (the examples run 100 to 600 steps; the
/// first 200 hold every example's reference steps but the last of three or four).
const MAX_STEPS: usize = 200;

/// The Cortex-M4F: Thumb-2, the single-precision FPU, floats passed in FPU registers.
const M4F: &[&str] = &[
    "-mcpu=cortex-m4",
    "-mthumb",
    "-mfpu=fpv4-sp-d16",
    "-mfloat-abi=hard",
];

/// Flags of both C builds that the bit identity needs.
const IDENTITY: &[&str] = &["-ffp-contract=off"];

/// The host's inputs against the in-process f32 engine's closed loop (relative to
/// max(1, |u|)): both are the same f32 routine, apart from the order of a few sums of
/// the plant, so this only shows that the driver runs the spec's loop.
const TOL_LOOP: f64 = 1e-4;

/// The emulator's time limit per run.
const QEMU_TIMEOUT: Duration = Duration::from_secs(120);

fn repo() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("..")
}

/// One example, in f32.
struct Case {
    label: String,
    problem: Problem,
    baked: Baked,
    header: String,
    source: String,
    steps: usize,
}

fn cases() -> Vec<Case> {
    let dir = repo().join("examples");
    let mut files: Vec<PathBuf> = std::fs::read_dir(&dir)
        .expect("examples/")
        .map(|e| e.expect("entry").path())
        .filter(|p| p.extension().and_then(|e| e.to_str()) == Some("yaml"))
        .collect();
    files.sort();
    files
        .into_iter()
        .map(|p| {
            let compiled = pipeline::compile_file(&p).expect("example compiles");
            let mut problem = compiled.problem.clone();
            problem.codegen.scalar = Scalar::F32;
            let baked = bake(&compiled.qp, &problem).expect("bakes");
            let (header, source) = c::emit(&problem, &baked).expect("emits C");
            let steps = problem.simulation.steps.min(MAX_STEPS);
            Case {
                label: p.file_name().expect("name").to_string_lossy().into_owned(),
                problem,
                baked,
                header,
                source,
                steps,
            }
        })
        .collect()
}

/// A build folder: removed on drop unless `MPC_CORTEX_M_KEEP` names a folder to keep
/// it in.
struct Scratch(PathBuf, bool);

impl Scratch {
    fn new(label: &str) -> Self {
        let (p, keep) = match std::env::var_os("MPC_CORTEX_M_KEEP") {
            Some(d) => (PathBuf::from(d).join(label), true),
            None => (
                std::env::temp_dir().join(format!("cortex_m-{}-{label}", std::process::id())),
                false,
            ),
        };
        let _ = std::fs::remove_dir_all(&p);
        std::fs::create_dir_all(&p).expect("scratch folder");
        Scratch(p, keep)
    }
}

impl Drop for Scratch {
    fn drop(&mut self) {
        if !self.1 {
            let _ = std::fs::remove_dir_all(&self.0);
        }
    }
}

/// Runs a command; its stdout, or Err with its diagnostics.
fn run(cmd: &mut Command) -> Result<String, String> {
    let out = cmd
        .output()
        .map_err(|e| format!("cannot run {cmd:?}: {e}"))?;
    if out.status.success() {
        Ok(String::from_utf8_lossy(&out.stdout).into_owned())
    } else {
        Err(format!(
            "{cmd:?} failed ({}):\n{}{}",
            out.status,
            String::from_utf8_lossy(&out.stdout),
            String::from_utf8_lossy(&out.stderr)
        ))
    }
}

/// Runs `elf` under qemu-system-arm on the mps2-an386 board (a Cortex-M4F), with
/// semihosting for its output and exit; its stdout.
fn qemu(elf: &Path) -> Result<String, String> {
    let mut child = Command::new("qemu-system-arm")
        .args([
            "-M",
            "mps2-an386",
            "-nographic",
            "-monitor",
            "none",
            "-serial",
            "none",
        ])
        .args(["-semihosting-config", "enable=on,target=native"])
        .arg("-kernel")
        .arg(elf)
        .stdin(std::process::Stdio::null())
        .stdout(std::process::Stdio::piped())
        .stderr(std::process::Stdio::piped())
        .spawn()
        .map_err(|e| format!("cannot start qemu-system-arm: {e}"))?;
    // Read the pipes on their own threads so that a full pipe cannot stall the guest.
    let mut so = child.stdout.take().expect("stdout");
    let mut se = child.stderr.take().expect("stderr");
    let ho = std::thread::spawn(move || {
        let mut s = String::new();
        let _ = std::io::Read::read_to_string(&mut so, &mut s);
        s
    });
    let he = std::thread::spawn(move || {
        let mut s = String::new();
        let _ = std::io::Read::read_to_string(&mut se, &mut s);
        s
    });
    let start = Instant::now();
    let status = loop {
        if let Some(st) = child.try_wait().map_err(|e| e.to_string())? {
            break Some(st);
        }
        if start.elapsed() > QEMU_TIMEOUT {
            let _ = child.kill();
            let _ = child.wait();
            break None;
        }
        std::thread::sleep(Duration::from_millis(20));
    };
    let out = ho.join().unwrap_or_default();
    let err = he.join().unwrap_or_default();
    match status {
        Some(st) if st.success() => Ok(out),
        Some(st) => Err(format!("qemu {}: {st}\n{}{err}", elf.display(), tail(&out))),
        None => Err(format!(
            "qemu {}: no exit within {QEMU_TIMEOUT:?}\n{}{err}",
            elf.display(),
            tail(&out)
        )),
    }
}

fn tail(s: &str) -> String {
    let lines: Vec<&str> = s.lines().collect();
    lines[lines.len().saturating_sub(5)..].join("\n") + "\n"
}

/// Row-major entries of a matrix.
fn rows(m: &DMatrix<f64>) -> Vec<f64> {
    (0..m.nrows())
        .flat_map(|i| m.row(i).iter().copied().collect::<Vec<_>>())
        .collect()
}

/// A number as text that parses back to the same double in C and in Rust (the
/// shortest round-trip digits; both compilers round decimal literals correctly).
fn lit(v: f64) -> String {
    assert!(v.is_finite(), "loop data must be finite");
    format!("{v:e}")
}

fn list(v: &[f64]) -> String {
    v.iter().map(|x| lit(*x)).collect::<Vec<_>>().join(", ")
}

/// The closed loop's data: (name, values) of the arrays the drivers read, each present
/// only when the loop has that term, as in `sim::simulate`.
struct LoopData {
    has_wu: bool,
    has_wy: bool,
    x0: Vec<f64>,
    ap: Vec<f64>,
    bp: Vec<f64>,
    cy: Vec<f64>,
    bv: Vec<f64>,
    dv: Vec<f64>,
    v: Vec<Vec<f64>>,
    wu: Vec<Vec<f64>>,
    wy: Vec<Vec<f64>>,
}

fn loop_data(p: &Problem, steps: usize) -> LoopData {
    let sim = &p.simulation;
    let ks = 0..steps as u64;
    LoopData {
        has_wu: sim.input_disturbance.is_some(),
        has_wy: sim.output_disturbance.is_some(),
        x0: sim.x0.iter().copied().collect(),
        ap: rows(&sim.plant_a),
        bp: rows(&sim.plant_b),
        cy: rows(&p.c),
        bv: rows(&p.bv()),
        dv: rows(&p.dv()),
        v: ks
            .clone()
            .map(|k| p.measured_at(k).iter().copied().collect())
            .collect(),
        wu: ks
            .clone()
            .map(|k| {
                StepDisturbance::at_step(&sim.input_disturbance, k, p.nu())
                    .iter()
                    .copied()
                    .collect()
            })
            .collect(),
        wy: ks
            .map(|k| {
                StepDisturbance::at_step(&sim.output_disturbance, k, p.ny())
                    .iter()
                    .copied()
                    .collect()
            })
            .collect(),
    }
}

/// `loop_data.h` of `examples/cortex_m/main.c` for one controller.
fn loop_data_h(p: &Problem, steps: usize) -> String {
    let name = &p.name;
    let d = loop_data(p, steps);
    let mut s = format!(
        "/* The closed loop of `{name}` for examples/cortex_m/main.c (written by\n   \
         mpc-codegen/tests/cortex_m.rs from the spec's simulation). */\n\
         #ifndef LOOP_DATA_H\n#define LOOP_DATA_H\n\n#include \"{name}.h\"\n\n\
         #define CTRL(s) {name}##s\n#define CTRL_M(s) {}##s\n\
         #define LOOP_STEPS {steps}ul\n#define LOOP_HAS_WU {}\n#define LOOP_HAS_WY {}\n\n",
        name.to_uppercase(),
        u8::from(d.has_wu),
        u8::from(d.has_wy)
    );
    let arr = |s: &mut String, n: &str, v: &[f64]| {
        let _ = writeln!(s, "static const double {n}[] = {{{}}};", list(v));
    };
    let arr2 = |s: &mut String, n: &str, v: &[Vec<f64>]| {
        let _ = writeln!(
            s,
            "static const double {n}[][{}] = {{\n{}}};",
            v[0].len(),
            v.iter()
                .map(|r| format!("    {{{}}},\n", list(r)))
                .collect::<String>()
        );
    };
    arr(&mut s, "loop_x0", &d.x0);
    arr(&mut s, "loop_ap", &d.ap);
    arr(&mut s, "loop_bp", &d.bp);
    if p.estimator.is_some() {
        arr(&mut s, "loop_cy", &d.cy);
    }
    if p.nv() > 0 {
        if p.estimator.is_some() {
            arr(&mut s, "loop_dv", &d.dv);
        }
        arr(&mut s, "loop_bv", &d.bv);
        arr2(&mut s, "loop_v", &d.v);
    }
    if d.has_wu {
        arr2(&mut s, "loop_wu", &d.wu);
    }
    if d.has_wy && p.estimator.is_some() {
        arr2(&mut s, "loop_wy", &d.wy);
    }
    s.push_str("\n#endif\n");
    s
}

/// The Rust data module of one closed loop for `examples/cortex_m_rust` (every array
/// present; the empty ones have no rows).
fn loop_data_rs(p: &Problem, steps: usize) -> String {
    let d = loop_data(p, steps);
    let (m, ny, nv) = (p.nu(), p.ny(), p.nv());
    let mut s = format!(
        "    pub const STEPS: usize = {steps};\n    pub const HAS_WU: bool = {};\n    \
         pub const HAS_WY: bool = {};\n",
        d.has_wu, d.has_wy
    );
    let arr = |s: &mut String, nm: &str, v: &[f64]| {
        let _ = writeln!(
            s,
            "    pub static {nm}: [f64; {}] = [{}];",
            v.len(),
            list(v)
        );
    };
    let arr2 = |s: &mut String, nm: &str, width: usize, v: &[Vec<f64>], used: bool| {
        let body: String = if used {
            v.iter().map(|r| format!("[{}], ", list(r))).collect()
        } else {
            String::new()
        };
        let len = if used { v.len() } else { 0 };
        let _ = writeln!(
            s,
            "    pub static {nm}: [[f64; {width}]; {len}] = [{body}];"
        );
    };
    arr(&mut s, "X0", &d.x0);
    arr(&mut s, "AP", &d.ap);
    arr(&mut s, "BP", &d.bp);
    arr(&mut s, "CY", &d.cy);
    arr(&mut s, "BV", &d.bv);
    arr(&mut s, "DV", &d.dv);
    arr2(&mut s, "V", nv, &d.v, nv > 0);
    arr2(&mut s, "WU", m, &d.wu, d.has_wu);
    arr2(&mut s, "WY", ny, &d.wy, d.has_wy);
    s
}

/// The parsed lines of one closed loop: (status, u bits) per step.
fn parse_loop(out: &str, steps: usize, nu: usize) -> Result<Vec<(i32, Vec<u64>)>, String> {
    let mut v = Vec::new();
    let mut end = false;
    for (k, line) in out.lines().enumerate() {
        let f: Vec<&str> = line.split_whitespace().collect();
        if f.first() == Some(&"end") {
            if f.get(1) != Some(&steps.to_string().as_str()) {
                return Err(format!("bad end line {line:?}"));
            }
            end = true;
            break;
        }
        if f.len() < 3 + nu || f[0] != k.to_string() {
            return Err(format!("bad line {k}: {line:?}"));
        }
        let st: i32 = f[1].parse().map_err(|_| format!("status {line:?}"))?;
        let u = f[3..3 + nu]
            .iter()
            .map(|h| u64::from_str_radix(h, 16).map_err(|_| format!("hex {line:?}")))
            .collect::<Result<Vec<_>, _>>()?;
        v.push((st, u));
    }
    if !end || v.len() != steps {
        return Err(format!(
            "{} steps and no end line, expected {steps}",
            v.len()
        ));
    }
    Ok(v)
}

/// The first line where two outputs differ.
fn first_difference(a: &str, b: &str) -> Option<String> {
    let (la, lb): (Vec<&str>, Vec<&str>) = (a.lines().collect(), b.lines().collect());
    for i in 0..la.len().max(lb.len()) {
        let (x, y) = (la.get(i), lb.get(i));
        if x != y {
            return Some(format!(
                "line {i}:\n  target {}\n  host   {}",
                x.unwrap_or(&"<none>"),
                y.unwrap_or(&"<none>")
            ));
        }
    }
    None
}

/// Whether the Cortex-M4F cross compiler, its C library and the emulator are present
/// (a skip line when not; a failure under CI=true). Probed once: `has_c_library`'s
/// scratch folder is per process, so two tests must not probe at the same time.
fn have_cross_c() -> bool {
    static HAVE: std::sync::OnceLock<bool> = std::sync::OnceLock::new();
    *HAVE.get_or_init(probe_cross_c)
}

fn probe_cross_c() -> bool {
    optional_tool(
        have_tool("arm-none-eabi-gcc"),
        "arm-none-eabi-gcc",
        "Debian: gcc-arm-none-eabi",
    ) && optional_tool(
        has_c_library("arm-none-eabi-gcc", M4F),
        "newlib for arm-none-eabi-gcc",
        "Debian: libnewlib-arm-none-eabi",
    ) && optional_tool(
        have_tool("qemu-system-arm"),
        "qemu-system-arm",
        "Debian: qemu-system-arm",
    )
}

/// The target's and the host's output of one example's C closed loop, and the size
/// line of the target's program.
fn c_outputs(case: &Case) -> Result<(String, String, String), String> {
    let h = repo().join("examples/cortex_m");
    let dir = Scratch::new(&format!("c-{}", case.problem.name));
    let d = &dir.0;
    let name = &case.problem.name;
    std::fs::write(d.join(format!("{name}.h")), &case.header).map_err(|e| e.to_string())?;
    let src = d.join(format!("{name}.c"));
    std::fs::write(&src, &case.source).map_err(|e| e.to_string())?;
    std::fs::write(
        d.join("loop_data.h"),
        loop_data_h(&case.problem, case.steps),
    )
    .map_err(|e| e.to_string())?;
    let elf = d.join("loop.elf");
    run(Command::new("arm-none-eabi-gcc")
        .args(M4F)
        .args(IDENTITY)
        .args(["-std=c99", "-Os", "-Wall", "-Wextra"])
        .args(["-nostartfiles", "--specs=nosys.specs", "-Wl,--gc-sections"])
        .arg("-T")
        .arg(h.join("link.ld"))
        .arg("-I")
        .arg(d)
        .arg("-I")
        .arg(&h)
        .arg(h.join("startup.c"))
        .arg(h.join("main.c"))
        .arg(&src)
        .arg("-o")
        .arg(&elf))?;
    let size = if have_tool("arm-none-eabi-size") {
        run(Command::new("arm-none-eabi-size").arg(&elf))?
            .lines()
            .nth(1)
            .unwrap_or("")
            .split_whitespace()
            .take(3)
            .collect::<Vec<_>>()
            .join(" ")
    } else {
        "?".into()
    };
    let exe = d.join("loop-host");
    run(Command::new("gcc")
        .args(IDENTITY)
        .args(["-std=c99", "-O2", "-Wall", "-Wextra"])
        .arg("-I")
        .arg(d)
        .arg("-I")
        .arg(&h)
        .arg(h.join("host.c"))
        .arg(h.join("main.c"))
        .arg(&src)
        .arg("-o")
        .arg(&exe))?;
    let target = qemu(&elf)?;
    let host = run(&mut Command::new(&exe))?;
    Ok((target, host, size))
}

/// The host's inputs against the f32 engine's loop in `sim::simulate`.
fn check_against_engine(case: &Case, host: &str) -> Result<f64, String> {
    let p = &case.problem;
    let rows = parse_loop(host, case.steps, p.nu())?;
    let trace = simulate(p, case.steps, &mut BakedEngineF32::new(&case.baked));
    let mut worst: f64 = 0.0;
    for (k, ((st, u), row)) in rows.iter().zip(&trace.rows).enumerate() {
        if *st < 0 || *st != row.status {
            return Err(format!(
                "step {k}: status {st}, the f32 engine's {}",
                row.status
            ));
        }
        for (b, want) in u.iter().zip(row.u.iter()) {
            let got = f64::from(f32::from_bits(*b as u32));
            worst = worst.max((got - want).abs() / 1f64.max(want.abs()));
        }
    }
    if worst > TOL_LOOP {
        return Err(format!("inputs differ from the f32 engine's by {worst:e}"));
    }
    Ok(worst)
}

/// What one example's C closed loop gave: (target output, host output, size line).
type COutput = Result<(String, String, String), String>;

/// Every example's f32 case and its C outputs, computed once for both tests (two
/// workers: the builds of the large examples dominate).
fn c_results() -> &'static (Vec<Case>, Vec<COutput>) {
    static RESULTS: std::sync::OnceLock<(Vec<Case>, Vec<COutput>)> = std::sync::OnceLock::new();
    RESULTS.get_or_init(|| {
        let all = cases();
        let next = std::sync::atomic::AtomicUsize::new(0);
        let mut results: Vec<(usize, COutput)> = std::thread::scope(|s| {
            let workers: Vec<_> = (0..2)
                .map(|_| {
                    s.spawn(|| {
                        let mut out = Vec::new();
                        loop {
                            let i = next.fetch_add(1, std::sync::atomic::Ordering::SeqCst);
                            let Some(case) = all.get(i) else { break };
                            out.push((i, c_outputs(case)));
                        }
                        out
                    })
                })
                .collect();
            workers
                .into_iter()
                .flat_map(|w| w.join().expect("worker"))
                .collect()
        });
        results.sort_by_key(|r| r.0);
        let outputs = results.into_iter().map(|r| r.1).collect();
        (all, outputs)
    })
}

#[test]
fn c_on_cortex_m4f_matches_the_host_bit_for_bit() {
    assert!(have_tool("gcc"), "gcc is required for the C tests");
    if !have_cross_c() {
        return;
    }
    let start = Instant::now();
    let (all, outputs) = c_results();
    let mut failures = Vec::new();
    for (case, out) in all.iter().zip(outputs) {
        match out.clone().and_then(|o| one_c_case(case, o)) {
            Ok(line) => println!("{line}"),
            Err(e) => failures.push(format!("{}: {e}", case.label)),
        }
    }
    println!(
        "{} examples on the Cortex-M4F in {:.1} s",
        all.len(),
        start.elapsed().as_secs_f64()
    );
    assert!(failures.is_empty(), "{}", failures.join("\n\n"));
}

fn one_c_case(
    case: &Case,
    (target, host, size): (String, String, String),
) -> Result<String, String> {
    if let Some(d) = first_difference(&target, &host) {
        return Err(format!("the Cortex-M4F and the host differ at {d}"));
    }
    let worst = check_against_engine(case, &host)?;
    let rows = parse_loop(&host, case.steps, case.problem.nu())?;
    let nonzero = rows.iter().filter(|r| r.0 != 0).count();
    Ok(format!(
        "{}: {} steps bit-identical on the Cortex-M4F and the host (vs the f32 engine \
         {worst:.1e}; {nonzero} steps with status != 0); program text data bss: {size}",
        case.label, case.steps
    ))
}

/// Whether the Rust target for the Cortex-M4F is installed (and the emulator present).
fn have_cross_rust() -> bool {
    let sysroot = Command::new(std::env::var("RUSTC").unwrap_or_else(|_| "rustc".into()))
        .args([
            "--print",
            "target-libdir",
            "--target",
            "thumbv7em-none-eabihf",
        ])
        .output()
        .ok()
        .filter(|o| o.status.success())
        .map(|o| PathBuf::from(String::from_utf8_lossy(&o.stdout).trim()));
    let has_core = sysroot
        .and_then(|d| std::fs::read_dir(d).ok())
        .is_some_and(|mut it| {
            it.any(|e| e.is_ok_and(|e| e.file_name().to_string_lossy().starts_with("libcore-")))
        });
    optional_tool(
        has_core,
        "the thumbv7em-none-eabihf Rust target",
        "rustup target add thumbv7em-none-eabihf",
    ) && optional_tool(
        have_tool("qemu-system-arm"),
        "qemu-system-arm",
        "Debian: qemu-system-arm",
    )
}

/// `controllers.rs` of `examples/cortex_m_rust` for the cases, their controllers
/// written beside it.
fn write_rust_controllers(dir: &Path, all: &[&Case]) -> String {
    let mut s =
        String::from("// The controllers and closed loops of mpc-codegen/tests/cortex_m.rs.\n");
    let mut calls = String::new();
    for case in all {
        let name = &case.problem.name;
        let src = rust::emit(&case.problem, &case.baked).expect("emits Rust");
        let file = dir.join(format!("{name}.rs"));
        std::fs::write(&file, src).expect("write the controller");
        let _ = writeln!(
            s,
            "#[allow(dead_code)]\n#[path = {:?}]\nmod {name};\n#[allow(dead_code)]\nmod {name}_loop {{\n{}}}",
            file.display().to_string(),
            loop_data_rs(&case.problem, case.steps)
        );
        let measured = if case.problem.nv() > 0 {
            "measured"
        } else {
            "unmeasured"
        };
        let _ = writeln!(calls, "    closed_loop!({name}, {name}_loop, {measured});");
    }
    let _ = write!(s, "fn run_all() {{\n{calls}}}\n");
    s
}

/// The output of the C target program of the examples `names`, each loop headed
/// `ctrl <name>`.
fn c_target_outputs(names: &[String]) -> Result<String, String> {
    let (all, outputs) = c_results();
    let mut s = String::new();
    for name in names {
        let i = all
            .iter()
            .position(|c| &c.problem.name == name)
            .expect("a case");
        let (target, host, _) = outputs[i].clone()?;
        if target != host {
            return Err(format!("{name}: the C target and host differ"));
        }
        let _ = write!(s, "ctrl {name}\n{target}");
    }
    Ok(s)
}

#[test]
fn rust_on_cortex_m4f_matches_the_c_bit_for_bit() {
    if !have_cross_rust() || !have_cross_c() {
        return;
    }
    let all = cases();
    let subset: Vec<&Case> = all.iter().collect();
    let names: Vec<String> = subset.iter().map(|c| c.problem.name.clone()).collect();
    let start = Instant::now();
    // The C side builds and runs (on two workers) while cargo builds the Rust.
    let c_side = std::thread::spawn(|| {
        let _ = c_results();
    });
    let dir = Scratch::new("rust");
    std::fs::write(
        dir.0.join("controllers.rs"),
        write_rust_controllers(&dir.0, &subset),
    )
    .expect("write controllers.rs");
    let krate = repo().join("examples/cortex_m_rust");
    let target_dir = repo().join("target/cortex_m_rust");
    let cargo = std::env::var("CARGO").unwrap_or_else(|_| "cargo".into());
    run(Command::new(&cargo)
        .args(["build", "--release", "--target", "thumbv7em-none-eabihf"])
        .current_dir(&krate)
        .env("MPC_GEN_DIR", &dir.0)
        .env("CARGO_TARGET_DIR", &target_dir))
    .expect("the Cortex-M crate builds");
    let elf = target_dir.join("thumbv7em-none-eabihf/release/mpc-cortex-m-demo");
    let built = start.elapsed();
    let rust_out = qemu(&elf).expect("runs under qemu");
    c_side.join().expect("the C side");
    let c_out = c_target_outputs(&names).expect("the C runs");
    if let Some(d) = first_difference(&rust_out, &c_out) {
        panic!("the Rust and the C on the Cortex-M4F differ at {d}");
    }
    println!(
        "{} examples in Rust on the Cortex-M4F bit-identical to the C (built in {:.1} s, \
         {:.1} s in all)",
        subset.len(),
        built.as_secs_f64(),
        start.elapsed().as_secs_f64()
    );
}
