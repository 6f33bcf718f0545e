//! Instructions per step on an emulated Cortex-M4F: mpc-gen's f32 controller beside
//! DAQP 0.11.0 (single precision) on the same QPs, in one run (`bench/cortex_m/run.sh`,
//! BENCHMARKS.md "On the target: Cortex-M4F under qemu").
//!
//! ```text
//! cortex-m-bench --daqp <DAQP 0.11.0 sources> [--out DIR] [--opt Os|O2|...] spec.yaml...
//! ```
//!
//! For each spec (without estimator or measured disturbances):
//!
//! 1. On the host: the spec's reference closed loop with the f64 reference engine
//!    (Clarabel with its active-set polish, `sim::simulate`), recorded as x(k) and the
//!    reference window per step, rounded to float (`replay.h`). Both programs are fed
//!    these same inputs, each keeping its own u(k-1): the same sequence of QPs, which
//!    neither solver's own rounding can move onto another trajectory.
//! 2. The controller's f32 C (`codegen.scalar: f32`) with `examples/cortex_m/measure.c`;
//!    DAQP's C sources with `-DDAQP_SINGLE_PRECISION` and `bench/cortex_m/daqp_step.c`
//!    (DAQP's field form of the same QP, `field_form.rs`; per step θ, f = f0 + Fθ and
//!    the bounds, `daqp_update_ldp` for v and d, then `daqp_solve` warm-started from the
//!    previous working set) with `bench/cortex_m/daqp_main.c`. Both with
//!    arm-none-eabi-gcc, `-mcpu=cortex-m4 -mthumb -mfpu=fpv4-sp-d16 -mfloat-abi=hard
//!    -ffp-contract=off -<opt> -ffunction-sections -fdata-sections`, linked with
//!    `--gc-sections` and `examples/cortex_m/{startup.c,link.ld}`.
//! 3. Both run under `qemu-system-arm -M mps2-an386 -icount shift=0`: SysTick gives the
//!    instructions of every step (to ±40, see `examples/cortex_m/measure.h`), painting
//!    the stack its peak.
//! 4. Flash and RAM from the linker's map: the input sections kept from the
//!    controller's object (resp. DAQP's objects, `daqp_step.o` and `daqp_qp.o`) only,
//!    not newlib's or libgcc's; RAM adds the workspace (ours), the heap DAQP's malloc
//!    holds at its peak (DAQP) and each one's measured stack peak.
//! 5. Accuracy: every u(k) of each program against the f64 reference engine's solution
//!    of the QP at the θ that program saw (x(k) and the window as the floats it was
//!    given, its own u(k-1)): max |u - u_ref| / max(1, |u_ref|) over the loop.
//!
//! The tables go to stdout and `<out>/table.md`; the per-step figures to
//! `<out>/<name>/steps.csv`.

mod field_form;

use std::fmt::Write as _;
use std::path::{Path, PathBuf};
use std::process::{Command, Stdio};
use std::time::{Duration, Instant};

use mpc_codegen::bake::{Baked, TargetEstimate, bake};
use mpc_codegen::emit::c;
use mpc_codegen::engine::reference::ReferenceEngine;
use mpc_codegen::pipeline;
use mpc_codegen::problem::{Footprint, Scalar};
use mpc_codegen::qp::ParametricQp;
use mpc_codegen::sim::simulate;
use nalgebra::DVector;

use field_form::{FieldForm, field_form};

/// The Cortex-M4F with its single-precision FPU, floats in FPU registers.
const M4F: &[&str] = &[
    "-mcpu=cortex-m4",
    "-mthumb",
    "-mfpu=fpv4-sp-d16",
    "-mfloat-abi=hard",
];

/// No fused multiply-add: each product and sum rounded as on the host (and as
/// tests/cortex_m.rs builds the controllers).
const IDENTITY: &[&str] = &["-ffp-contract=off"];

/// DAQP 0.11.0's C files (api.c refers to all of them).
const DAQP_FILES: &[&str] = &[
    "api",
    "daqp",
    "auxiliary",
    "factorization",
    "utils",
    "bnb",
    "hierarchical",
    "avi",
    "daqp_prox",
    "presolve",
    "eq_elim",
];

/// Instructions per SysTick tick under `-icount shift=0` (examples/cortex_m/measure.h).
const INSN_PER_TICK: u64 = 40;

/// The calibration loop's instructions (measure.h's tick_calibration).
const CALIBRATION_INSN: u64 = 2_000_003;

const QEMU_TIMEOUT: Duration = Duration::from_secs(1200);

/// DAQP_INF.
const DAQP_INF: f64 = 1e30;

struct Args {
    out: PathBuf,
    daqp: PathBuf,
    opt: String,
    /// Extra flags for DAQP's sources.
    daqp_cflags: Vec<String>,
    specs: Vec<PathBuf>,
}

fn usage() -> String {
    "usage: cortex-m-bench --daqp <DIR with DAQP 0.11.0's include/ and src/> [--out DIR] \
     [--opt Os] [--daqp-cflag FLAG]... spec.yaml..."
        .into()
}

fn parse_args() -> Result<Args, String> {
    let mut it = std::env::args().skip(1);
    let (mut out, mut daqp, mut opt, mut specs) = (None, None, "Os".to_string(), Vec::new());
    let mut daqp_cflags = Vec::new();
    while let Some(a) = it.next() {
        match a.as_str() {
            "--out" => out = it.next().map(PathBuf::from),
            "--daqp" => daqp = it.next().map(PathBuf::from),
            "--opt" => opt = it.next().ok_or_else(usage)?,
            "--daqp-cflag" => daqp_cflags.push(it.next().ok_or_else(usage)?),
            "-h" | "--help" => return Err(usage()),
            s if s.starts_with('-') => return Err(format!("unknown option {s}\n{}", usage())),
            s => specs.push(PathBuf::from(s)),
        }
    }
    let daqp = daqp
        .or_else(|| std::env::var_os("DAQP_SRC").map(PathBuf::from))
        .ok_or_else(|| format!("--daqp (or DAQP_SRC) is required\n{}", usage()))?;
    if !daqp.join("src/daqp.c").is_file() || !daqp.join("include/api.h").is_file() {
        return Err(format!(
            "{} does not hold DAQP's include/api.h and src/daqp.c (sh bench/fetch_daqp.sh)",
            daqp.display()
        ));
    }
    if specs.is_empty() {
        return Err(usage());
    }
    if !opt.chars().all(|c| c.is_ascii_alphanumeric()) {
        return Err(format!(
            "--opt {opt}: give the level without the dash, e.g. Os or O2"
        ));
    }
    Ok(Args {
        out: out.unwrap_or_else(|| repo().join("target/cortex_m_bench")),
        daqp,
        opt,
        daqp_cflags,
        specs,
    })
}

fn repo() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("..")
}

fn main() {
    if let Err(e) = run_all() {
        eprintln!("cortex-m-bench: {e}");
        std::process::exit(1);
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

/// Runs `elf` under qemu-system-arm (mps2-an386, -icount shift=0, semihosting); its stdout.
fn qemu(elf: &Path) -> Result<String, String> {
    let mut child = Command::new("qemu-system-arm")
        .args(["-M", "mps2-an386", "-nographic", "-monitor", "none"])
        .args(["-serial", "none", "-icount", "shift=0,align=off,sleep=off"])
        .args(["-semihosting-config", "enable=on,target=native"])
        .arg("-kernel")
        .arg(elf)
        .stdin(Stdio::null())
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .map_err(|e| format!("cannot start qemu-system-arm: {e}"))?;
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
        Some(st) => Err(format!("qemu {}: {st}\n{out}{err}", elf.display())),
        None => Err(format!(
            "qemu {}: no exit within {QEMU_TIMEOUT:?}",
            elf.display()
        )),
    }
}

/// One example, prepared on the host.
struct Example {
    label: String,
    name: String,
    qp: ParametricQp,
    form: FieldForm,
    /// x(k) and the window as the floats both programs are given.
    xs: Vec<Vec<f32>>,
    rs: Vec<Vec<f32>>,
    u_prev0: Vec<f32>,
}

/// The f32 C (header, source) of the example's controller with `codegen.footprint: small`,
/// named `<name>_small`, and its baked data (the same QP, the small tables).
fn prepare_small(spec: &Path) -> Result<(String, String, String, Baked), String> {
    let compiled = pipeline::compile_file(spec).map_err(|e| format!("{}: {e}", spec.display()))?;
    let mut problem = compiled.problem.clone();
    problem.codegen.scalar = Scalar::F32;
    problem.codegen.footprint = Footprint::Small;
    problem.name = format!("{}_small", problem.name);
    let baked =
        bake(&compiled.qp, &problem).map_err(|e| format!("{}: bake: {e}", spec.display()))?;
    let (header, source) =
        c::emit(&problem, &baked).map_err(|e| format!("{}: emit C: {e}", spec.display()))?;
    Ok((problem.name, header, source, baked))
}

/// The example, its f32 C (header, source) and its baked data.
fn prepare(spec: &Path) -> Result<(Example, String, String, Baked), String> {
    let compiled = pipeline::compile_file(spec).map_err(|e| format!("{}: {e}", spec.display()))?;
    let mut problem = compiled.problem.clone();
    let qp = compiled.qp.clone();
    if problem.estimator.is_some() || problem.nv() > 0 || qp.n_state() != qp.n {
        return Err(format!(
            "{}: specs with an estimator or measured disturbances are not supported here",
            spec.display()
        ));
    }
    let steps = problem.simulation.steps;
    let mut reference = ReferenceEngine::controller(qp.clone(), &problem)
        .map_err(|e| format!("{}: reference engine: {e}", spec.display()))?;
    let trace = simulate(&problem, steps, &mut reference);
    let f32s = |v: &DVector<f64>| v.iter().map(|x| *x as f32).collect::<Vec<f32>>();
    let xs = trace.rows.iter().map(|r| f32s(&r.x)).collect();
    let rs = (0..steps as u64)
        .map(|k| f32s(&problem.reference_window(k)))
        .collect();
    let u_prev0 = f32s(&problem.simulation.u_prev);
    problem.codegen.scalar = Scalar::F32;
    let baked = bake(&qp, &problem).map_err(|e| format!("{}: bake: {e}", spec.display()))?;
    let (header, source) =
        c::emit(&problem, &baked).map_err(|e| format!("{}: emit C: {e}", spec.display()))?;
    let form = field_form(&qp);
    let label = spec
        .file_name()
        .map(|s| s.to_string_lossy().into_owned())
        .unwrap_or_default();
    Ok((
        Example {
            label,
            name: problem.name.clone(),
            qp,
            form,
            xs,
            rs,
            u_prev0,
        },
        header,
        source,
        baked,
    ))
}

/// A float as a C literal that reads back as the same float.
fn flit(v: f32) -> String {
    if v == 0.0 {
        "0.0f".into()
    } else {
        format!("{v:e}f")
    }
}

fn float_list(v: &[f32]) -> String {
    if v.is_empty() {
        "0.0f".into()
    } else {
        v.iter().map(|x| flit(*x)).collect::<Vec<_>>().join(", ")
    }
}

fn int_list<T: std::fmt::Display>(v: &[T]) -> String {
    if v.is_empty() {
        "0".into()
    } else {
        v.iter()
            .map(|x| x.to_string())
            .collect::<Vec<_>>()
            .join(", ")
    }
}

fn replay_h(ex: &Example) -> String {
    let steps = ex.xs.len();
    let (nx, win) = (ex.xs[0].len(), ex.rs[0].len());
    let rows = |v: &[Vec<f32>]| {
        v.iter()
            .map(|r| format!("    {{{}}},\n", float_list(r)))
            .collect::<String>()
    };
    format!(
        "/* The reference closed loop of `{}` (f64 reference engine), rounded to float:\n   \
         x(k) and the reference window per step (written by bench/cortex_m). */\n\
         #ifndef REPLAY_H\n#define REPLAY_H\n\n\
         #define REPLAY_STEPS {steps}ul\n#define REPLAY_NX {nx}\n#define REPLAY_WINDOW {win}\n\n\
         static const float replay_x[{steps}][{nx}] = {{\n{}}};\n\
         static const float replay_r[{steps}][{win}] = {{\n{}}};\n\n#endif\n",
        ex.name,
        rows(&ex.xs),
        rows(&ex.rs)
    )
}

fn measure_data_h(ex: &Example, header: &str) -> String {
    let name = &ex.name;
    let ws = if header.contains("    int nact[3];") {
        "#define MEASURE_WORKING_SET 1\n"
    } else {
        ""
    };
    format!(
        "/* examples/cortex_m/measure.c's data for `{name}` (written by bench/cortex_m). */\n\
         #ifndef MEASURE_DATA_H\n#define MEASURE_DATA_H\n\n#include \"{name}.h\"\n\n\
         #define CTRL(s) {name}##s\n#define CTRL_M(s) {}##s\n{ws}\n#include \"replay.h\"\n\n#endif\n",
        name.to_uppercase()
    )
}

/// Compressed rows of the maps (`c`, the dense row over θ): constants, row starts,
/// columns and values of the nonzero entries as floats.
struct Csr {
    c: Vec<f32>,
    start: Vec<u32>,
    col: Vec<u16>,
    val: Vec<f32>,
}

fn csr(rows: &[(f64, &[f64])]) -> Csr {
    let mut m = Csr {
        c: Vec::new(),
        start: vec![0],
        col: Vec::new(),
        val: Vec::new(),
    };
    for (c, r) in rows {
        m.c.push(*c as f32);
        for (j, v) in r.iter().enumerate() {
            let v = *v as f32;
            if v != 0.0 {
                m.col.push(u16::try_from(j).expect("θ fits 16-bit columns"));
                m.val.push(v);
            }
        }
        m.start.push(m.val.len() as u32);
    }
    m
}

/// daqp_qp.h and daqp_qp.c: DAQP's problem and its θ-maps as constant data.
fn daqp_qp(ex: &Example) -> (String, String) {
    let ff = &ex.form;
    let qp = &ex.qp;
    let (n, m, ms) = (ff.n, ff.m(), ff.ms);
    let zeros = vec![0.0; qp.ntheta];
    let side = |s: &field_form::Affine, inf: f64| -> (f64, Vec<f64>) {
        match s {
            Some((c, e)) => (*c, e.clone()),
            None => (inf, zeros.clone()),
        }
    };
    let up: Vec<(f64, Vec<f64>)> = ff.upper.iter().map(|s| side(s, DAQP_INF)).collect();
    let lo: Vec<(f64, Vec<f64>)> = ff.lower.iter().map(|s| side(s, -DAQP_INF)).collect();
    let as_rows = |v: &[(f64, Vec<f64>)]| -> Csr {
        let r: Vec<(f64, &[f64])> = v.iter().map(|(c, e)| (*c, e.as_slice())).collect();
        csr(&r)
    };
    let fm = as_rows(&ff.f);
    let eu = as_rows(&up);
    let el = as_rows(&lo);
    let u_pos: Vec<usize> = (0..qp.m)
        .map(|j| ff.perm.iter().position(|&k| k == j).expect("u in z"))
        .collect();
    let h = format!(
        "/* DAQP's field form of `{}` and its theta-maps (written by bench/cortex_m; see\n   \
         bench/cortex_m/daqp_step.c). */\n#ifndef DAQP_QP_H\n#define DAQP_QP_H\n\n#include <stdint.h>\n\n\
         #define DQ_N {n}\n#define DQ_M {m}\n#define DQ_MS {ms}\n#define DQ_NX {}\n#define DQ_NU {}\n\
         #define DQ_WINDOW {}\n#define DQ_NTHETA {}\n\n\
         extern const float dq_h[], dq_a[], dq_f0[], dq_f_val[], dq_wu[], dq_eu_val[], dq_wl[], dq_el_val[], dq_u_prev0[];\n\
         extern const int dq_sense[];\nextern const uint32_t dq_f_start[], dq_eu_start[], dq_el_start[];\n\
         extern const uint16_t dq_f_col[], dq_eu_col[], dq_el_col[], dq_u_pos[];\n\n#endif\n",
        ex.name,
        qp.n_state(),
        qp.m,
        qp.ntheta - qp.n_state() - qp.m,
        qp.ntheta
    );
    let fl = |v: &[f64]| float_list(&v.iter().map(|x| *x as f32).collect::<Vec<_>>());
    let mut s = String::from("#include \"daqp_qp.h\"\n\n");
    let _ = writeln!(s, "const float dq_h[] = {{{}}};", fl(&ff.h));
    let _ = writeln!(s, "const float dq_a[] = {{{}}};", fl(&ff.a));
    let _ = writeln!(s, "const int dq_sense[] = {{{}}};", int_list(&ff.sense));
    for (nm, c) in [("f", &fm), ("eu", &eu), ("el", &el)] {
        let cname = match nm {
            "f" => "f0",
            "eu" => "wu",
            _ => "wl",
        };
        let _ = writeln!(s, "const float dq_{cname}[] = {{{}}};", float_list(&c.c));
        let _ = writeln!(
            s,
            "const uint32_t dq_{nm}_start[] = {{{}}};",
            int_list(&c.start)
        );
        let _ = writeln!(
            s,
            "const uint16_t dq_{nm}_col[] = {{{}}};",
            int_list(&c.col)
        );
        let _ = writeln!(s, "const float dq_{nm}_val[] = {{{}}};", float_list(&c.val));
    }
    let _ = writeln!(
        s,
        "const float dq_u_prev0[] = {{{}}};",
        float_list(&ex.u_prev0)
    );
    let _ = writeln!(s, "const uint16_t dq_u_pos[] = {{{}}};", int_list(&u_pos));
    (h, s)
}

/// Sizes of the input sections kept from some objects, from a GNU ld map file.
#[derive(Default, Clone, Copy, Debug)]
struct Sizes {
    text: u64,
    rodata: u64,
    data: u64,
    bss: u64,
}

impl Sizes {
    fn flash(&self) -> u64 {
        self.text + self.rodata + self.data
    }
    fn static_ram(&self) -> u64 {
        self.data + self.bss
    }
}

/// The sizes of the sections the linker kept from the objects whose path ends with
/// one of `objs` (section lines of "Linker script and memory map": ` .name addr size
/// object`, or the name alone on its line and the rest on the next).
fn map_sizes(map: &str, objs: &[PathBuf]) -> Sizes {
    let mut s = Sizes::default();
    let Some(start) = map.find("Linker script and memory map") else {
        return s;
    };
    let ours = |p: &str| objs.iter().any(|o| Path::new(p) == o.as_path());
    let mut pending: Option<String> = None;
    for line in map[start..].lines() {
        let input = line.starts_with(' ') && !line.starts_with("  ");
        let t: Vec<&str> = line.split_whitespace().collect();
        let (name, rest): (String, Vec<&str>) = if input && !t.is_empty() {
            if t.len() == 1 {
                pending = Some(t[0].to_string());
                continue;
            }
            (t[0].to_string(), t[1..].to_vec())
        } else if let Some(nm) = pending.take() {
            (nm, t.clone())
        } else {
            continue;
        };
        if rest.len() != 3 || !rest[0].starts_with("0x") || !rest[1].starts_with("0x") {
            continue;
        }
        if !ours(rest[2]) {
            continue;
        }
        let Ok(size) = u64::from_str_radix(rest[1].trim_start_matches("0x"), 16) else {
            continue;
        };
        if name.starts_with(".text") {
            s.text += size;
        } else if name.starts_with(".rodata") {
            s.rodata += size;
        } else if name.starts_with(".data") {
            s.data += size;
        } else if name.starts_with(".bss") || name == "COMMON" {
            s.bss += size;
        }
    }
    s
}

fn gcc(opt: &str) -> Command {
    let mut c = Command::new("arm-none-eabi-gcc");
    c.args(M4F)
        .args(IDENTITY)
        .arg(format!("-{opt}"))
        .args(["-ffunction-sections", "-fdata-sections"]);
    c
}

fn link(c: &mut Command, map: &Path) {
    let h = repo().join("examples/cortex_m");
    c.args(["-nostartfiles", "--specs=nosys.specs", "-Wl,--gc-sections"])
        .arg(format!("-Wl,-Map={}", map.display()))
        .arg("-T")
        .arg(h.join("link.ld"))
        .arg("-I")
        .arg(&h)
        .arg(h.join("startup.c"));
}

/// DAQP's objects for the target, compiled once.
fn build_daqp(args: &Args) -> Result<Vec<PathBuf>, String> {
    let dir = args.out.join("daqp-obj");
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).map_err(|e| e.to_string())?;
    let mut objs = Vec::new();
    for f in DAQP_FILES {
        let o = dir.join(format!("{f}.o"));
        run(gcc(&args.opt)
            .arg("-DDAQP_SINGLE_PRECISION")
            .args(&args.daqp_cflags)
            .arg("-w")
            .arg("-I")
            .arg(args.daqp.join("include"))
            .arg("-c")
            .arg(args.daqp.join("src").join(format!("{f}.c")))
            .arg("-o")
            .arg(&o))?;
        objs.push(o);
    }
    Ok(objs)
}

/// The two programs of one example: (ours.elf, its objects, daqp.elf, DAQP's objects).
struct Built {
    ours: PathBuf,
    ours_objs: Vec<PathBuf>,
    daqp: PathBuf,
    daqp_objs: Vec<PathBuf>,
}

fn build(
    args: &Args,
    ex: &Example,
    header: &str,
    source: &str,
    daqp: &[PathBuf],
) -> Result<Built, String> {
    let (ours, ours_objs) = build_ours(&args.out, &args.opt, ex, header, source)?;
    let d = args.out.join(&ex.name);
    let (qh, qc) = daqp_qp(ex);
    std::fs::write(d.join("daqp_qp.h"), qh).map_err(|e| e.to_string())?;
    std::fs::write(d.join("daqp_qp.c"), qc).map_err(|e| e.to_string())?;
    let here = repo().join("bench/cortex_m");
    // DAQP: its state and steps, its constant data, its objects, then the driver.
    let inc = args.daqp.join("include");
    let mut objs = Vec::new();
    for (src, o) in [
        (here.join("daqp_step.c"), d.join("daqp_step.o")),
        (d.join("daqp_qp.c"), d.join("daqp_qp.o")),
    ] {
        run(gcc(&args.opt)
            .args(["-DDAQP_SINGLE_PRECISION", "-Wall", "-Wextra", "-I"])
            .arg(&inc)
            .arg("-I")
            .arg(&d)
            .arg("-c")
            .arg(&src)
            .arg("-o")
            .arg(&o))?;
        objs.push(o);
    }
    objs.extend(daqp.iter().cloned());
    let elf = d.join("daqp.elf");
    let mut c = gcc(&args.opt);
    c.args(["-Wall", "-Wextra"]);
    link(&mut c, &d.join("daqp.map"));
    run(c
        .arg("-Wl,--wrap=malloc,--wrap=calloc,--wrap=realloc,--wrap=free")
        .arg("-I")
        .arg(&d)
        .arg(here.join("daqp_main.c"))
        .args(&objs)
        .arg("-lm")
        .arg("-o")
        .arg(&elf))?;
    Ok(Built {
        ours,
        ours_objs,
        daqp: elf,
        daqp_objs: objs,
    })
}

/// The example's folder under `out` (emptied), with the controller, replay.h and
/// measure_data.h, and the measuring program of the controller: (ours.elf, [its object]).
fn build_ours(
    out: &Path,
    opt: &str,
    ex: &Example,
    header: &str,
    source: &str,
) -> Result<(PathBuf, Vec<PathBuf>), String> {
    let d = out.join(&ex.name);
    let _ = std::fs::remove_dir_all(&d);
    std::fs::create_dir_all(&d).map_err(|e| e.to_string())?;
    let w = |f: &str, s: &str| std::fs::write(d.join(f), s).map_err(|e| e.to_string());
    let name = &ex.name;
    w(&format!("{name}.h"), header)?;
    w(&format!("{name}.c"), source)?;
    w("replay.h", &replay_h(ex))?;
    w("measure_data.h", &measure_data_h(ex, header))?;
    let cm = repo().join("examples/cortex_m");
    let ctrl = d.join(format!("{name}.o"));
    run(gcc(opt)
        .args(["-std=c99", "-Wall", "-Wextra", "-c"])
        .arg(d.join(format!("{name}.c")))
        .arg("-o")
        .arg(&ctrl))?;
    let ours = d.join("ours.elf");
    let mut c = gcc(opt);
    c.args(["-std=c99", "-Wall", "-Wextra"]);
    link(&mut c, &d.join("ours.map"));
    run(c
        .arg("-I")
        .arg(&d)
        .arg(cm.join("measure.c"))
        .arg(&ctrl)
        .arg("-o")
        .arg(&ours))?;
    Ok((ours, vec![ctrl]))
}

/// One step of a program's output.
#[derive(Clone, Debug, Default)]
struct Step {
    /// Instructions of the measured region (DAQP: map + update + solve).
    insn: u64,
    /// DAQP's parts: map, update, solve.
    parts: [u64; 3],
    status: i32,
    iterations: i64,
    stack: u64,
    u: Vec<f32>,
    /// Ours: the working set's kept factor size and updates since it was built, after
    /// the step (when measure.c prints them).
    ws: Option<(i64, i64)>,
}

/// A program's parsed output.
#[derive(Default, Debug)]
struct Output {
    steps: Vec<Step>,
    /// init / setup: instructions, stack.
    init: (u64, u64),
    setup_flag: i32,
    /// ours: sizeof(workspace).
    ws: u64,
    /// DAQP: peak bytes held, bytes asked, frees, sbrk.
    heap: [u64; 4],
}

fn field<T: std::str::FromStr>(t: &[&str], i: usize, line: &str) -> Result<T, String> {
    t.get(i)
        .and_then(|s| s.parse().ok())
        .ok_or_else(|| format!("bad line {line:?}"))
}

fn hex_float(s: &str, line: &str) -> Result<f32, String> {
    u32::from_str_radix(s, 16)
        .map(f32::from_bits)
        .map_err(|_| format!("bad float in {line:?}"))
}

/// Parses measure.c's (`daqp = false`) or daqp_main.c's output.
fn parse(out: &str, daqp: bool, nu: usize, steps: usize) -> Result<Output, String> {
    let mut o = Output::default();
    let mut end = false;
    for line in out.lines() {
        let t: Vec<&str> = line.split_whitespace().collect();
        match t.first().copied() {
            Some("calib") => {
                let ticks: u64 = field(&t, 1, line)?;
                let insn = ticks * INSN_PER_TICK;
                if insn.abs_diff(CALIBRATION_INSN) > 2 * INSN_PER_TICK {
                    return Err(format!(
                        "calibration: {ticks} ticks for {CALIBRATION_INSN} instructions: \
                         is qemu running with -icount shift=0?"
                    ));
                }
            }
            Some("init") => {
                o.init = (
                    field::<u64>(&t, 1, line)? * INSN_PER_TICK,
                    field(&t, 2, line)?,
                )
            }
            Some("setup") => {
                o.setup_flag = field(&t, 1, line)?;
                o.init = (
                    field::<u64>(&t, 2, line)? * INSN_PER_TICK,
                    field(&t, 3, line)?,
                );
            }
            Some("step") => {
                let k: usize = field(&t, 1, line)?;
                if k != o.steps.len() {
                    return Err(format!("step {k} out of order"));
                }
                let mut s = Step::default();
                let base = if daqp {
                    for i in 0..3 {
                        s.parts[i] = field::<u64>(&t, 2 + i, line)? * INSN_PER_TICK;
                    }
                    s.insn = s.parts.iter().sum();
                    5
                } else {
                    s.insn = field::<u64>(&t, 2, line)? * INSN_PER_TICK;
                    3
                };
                s.status = field(&t, base, line)?;
                s.iterations = field(&t, base + 1, line)?;
                s.stack = field(&t, base + 2, line)?;
                s.u = t
                    .get(base + 3..base + 3 + nu)
                    .ok_or_else(|| format!("bad line {line:?}"))?
                    .iter()
                    .map(|h| hex_float(h, line))
                    .collect::<Result<_, _>>()?;
                if t.get(base + 3 + nu) == Some(&"ws") {
                    s.ws = Some((
                        field(&t, base + 4 + nu, line)?,
                        field(&t, base + 5 + nu, line)?,
                    ));
                }
                o.steps.push(s);
            }
            Some("ws") => o.ws = field(&t, 1, line)?,
            Some("heap") => {
                for i in 0..4 {
                    o.heap[i] = field(&t, 1 + i, line)?;
                }
            }
            Some("end") => end = true,
            _ => return Err(format!("unexpected line {line:?}")),
        }
    }
    if !end || o.steps.len() != steps {
        return Err(format!(
            "{} steps{}, expected {steps}",
            o.steps.len(),
            if end { "" } else { " and no end line" }
        ));
    }
    Ok(o)
}

/// max |u - u_ref| / max(1, |u_ref|) of a program's inputs against the reference
/// engine at the θ it saw (its own u(k-1)).
/// Per step.
fn accuracy(ex: &Example, reference: &mut ReferenceEngine, out: &Output) -> Vec<f64> {
    let mut errs = Vec::new();
    let mut u_prev: Vec<f64> = ex.u_prev0.iter().map(|v| f64::from(*v)).collect();
    for (k, s) in out.steps.iter().enumerate() {
        let x = DVector::from_iterator(ex.xs[k].len(), ex.xs[k].iter().map(|v| f64::from(*v)));
        let r = DVector::from_iterator(ex.rs[k].len(), ex.rs[k].iter().map(|v| f64::from(*v)));
        let theta = ex.qp.theta(&x, &DVector::from_vec(u_prev.clone()), &r);
        let sol = reference.solve(&theta);
        let mut worst: f64 = 0.0;
        for (got, want) in s.u.iter().zip(sol.u.iter()) {
            let d = (f64::from(*got) - want).abs() / want.abs().max(1.0);
            worst = worst.max(if d.is_nan() { f64::INFINITY } else { d });
        }
        errs.push(worst);
        u_prev = s.u.iter().map(|v| f64::from(*v)).collect();
    }
    errs
}

fn max_of(v: &[f64]) -> f64 {
    v.iter().copied().fold(0.0, f64::max)
}

fn median(v: &[u64]) -> f64 {
    let mut s = v.to_vec();
    s.sort_unstable();
    let n = s.len();
    if n == 0 {
        0.0
    } else if n % 2 == 1 {
        s[n / 2] as f64
    } else {
        (s[n / 2 - 1] + s[n / 2]) as f64 / 2.0
    }
}

/// (max, the first k where it is reached).
fn max_at(v: &[u64]) -> (u64, usize) {
    let mut best = (0, 0);
    for (k, &x) in v.iter().enumerate() {
        if x > best.0 {
            best = (x, k);
        }
    }
    best
}

fn kb(b: u64) -> String {
    format!("{:.1}", b as f64 / 1024.0)
}

/// The figures of one example.
/// The small-footprint controller of an example, measured in the same run.
struct SmallRow {
    out: Output,
    size: Sizes,
    err: Vec<f64>,
    /// `check`'s estimates (fast, small).
    estimate: (TargetEstimate, TargetEstimate),
}

struct Row {
    small: SmallRow,
    ex: Example,
    ours: Output,
    daqp: Output,
    ours_size: Sizes,
    daqp_size: Sizes,
    ours_err: Vec<f64>,
    daqp_err: Vec<f64>,
}

fn run_all() -> Result<(), String> {
    let args = parse_args()?;
    for tool in ["arm-none-eabi-gcc", "qemu-system-arm"] {
        if !mpc_codegen::engine::compiled::have_tool(tool) {
            return Err(format!(
                "{tool} is not installed (Debian: gcc-arm-none-eabi libnewlib-arm-none-eabi qemu-system-arm)"
            ));
        }
    }
    std::fs::create_dir_all(&args.out).map_err(|e| e.to_string())?;
    let t0 = Instant::now();
    let daqp_objs = build_daqp(&args)?;
    let mut rows = Vec::new();
    for spec in &args.specs {
        let (ex, header, source, baked) = prepare(spec)?;
        let built = build(&args, &ex, &header, &source, &daqp_objs)?;
        let (small_name, sh, ss, small_baked) = prepare_small(spec)?;
        let ex_small = Example {
            label: ex.label.clone(),
            name: small_name,
            qp: ex.qp.clone(),
            form: field_form(&ex.qp),
            xs: ex.xs.clone(),
            rs: ex.rs.clone(),
            u_prev0: ex.u_prev0.clone(),
        };
        let (small_elf, small_objs) = build_ours(&args.out, &args.opt, &ex_small, &sh, &ss)?;
        let (ours_elf, daqp_elf) = (built.ours.clone(), built.daqp.clone());
        let t = std::thread::spawn(move || qemu(&daqp_elf));
        let ours_out = qemu(&ours_elf);
        let small_out = qemu(&small_elf);
        let daqp_out = t.join().map_err(|_| "qemu thread".to_string())?;
        let (nu, steps) = (ex.qp.m, ex.xs.len());
        let ours =
            parse(&ours_out?, false, nu, steps).map_err(|e| format!("{}: ours: {e}", ex.label))?;
        let daqp =
            parse(&daqp_out?, true, nu, steps).map_err(|e| format!("{}: DAQP: {e}", ex.label))?;
        let d = args.out.join(&ex.name);
        let read = |f: &str| std::fs::read_to_string(d.join(f)).map_err(|e| e.to_string());
        let ours_size = map_sizes(&read("ours.map")?, &built.ours_objs);
        let daqp_size = map_sizes(&read("daqp.map")?, &built.daqp_objs);
        let mut reference = ReferenceEngine::new(ex.qp.clone()).map_err(|e| e.to_string())?;
        let ours_err = accuracy(&ex, &mut reference, &ours);
        let daqp_err = accuracy(&ex, &mut reference, &daqp);
        let small_out = parse(&small_out?, false, nu, steps)
            .map_err(|e| format!("{}: ours (small): {e}", ex.label))?;
        let small_map = std::fs::read_to_string(args.out.join(&ex_small.name).join("ours.map"))
            .map_err(|e| e.to_string())?;
        let small = SmallRow {
            size: map_sizes(&small_map, &small_objs),
            err: accuracy(&ex, &mut reference, &small_out),
            out: small_out,
            estimate: (
                baked.target_estimate(Scalar::F32),
                small_baked.target_estimate(Scalar::F32),
            ),
        };
        write_steps_csv(
            &d.join("steps.csv"),
            &ex,
            (&ours, &ours_err),
            (&daqp, &daqp_err),
        )?;
        eprintln!(
            "{}: {} steps measured ({:.0} s so far)",
            ex.label,
            steps,
            t0.elapsed().as_secs_f64()
        );
        rows.push(Row {
            small,
            ex,
            ours,
            daqp,
            ours_size,
            daqp_size,
            ours_err,
            daqp_err,
        });
    }
    let table = tables(&args, &rows);
    print!("{table}");
    std::fs::write(args.out.join("table.md"), &table).map_err(|e| e.to_string())?;
    eprintln!(
        "tables in {} ({:.0} s)",
        args.out.join("table.md").display(),
        t0.elapsed().as_secs_f64()
    );
    Ok(())
}

fn write_steps_csv(
    path: &Path,
    ex: &Example,
    (ours, ours_err): (&Output, &[f64]),
    (daqp, daqp_err): (&Output, &[f64]),
) -> Result<(), String> {
    let mut s = String::from(
        "k,ours_insn,ours_iter,ours_status,daqp_insn,daqp_map,daqp_update,daqp_solve,daqp_iter,daqp_exit,window_changed,ours_rel_err,daqp_rel_err,ours_ws_size,ours_ws_updates\n",
    );
    for (k, (a, b)) in ours.steps.iter().zip(&daqp.steps).enumerate() {
        let changed = k > 0 && ex.rs[k] != ex.rs[k - 1];
        let _ = writeln!(
            s,
            "{k},{},{},{},{},{},{},{},{},{},{},{:.3e},{:.3e},{},{}",
            a.insn,
            a.iterations,
            a.status,
            b.insn,
            b.parts[0],
            b.parts[1],
            b.parts[2],
            b.iterations,
            b.status,
            u8::from(changed),
            ours_err[k],
            daqp_err[k],
            a.ws.map_or(String::new(), |w| w.0.to_string()),
            a.ws.map_or(String::new(), |w| w.1.to_string()),
        );
    }
    std::fs::write(path, s).map_err(|e| e.to_string())
}

/// Why a step may be expensive: the cold start, or a change of the reference window.
fn what(ex: &Example, k: usize) -> &'static str {
    if k == 0 {
        "cold start"
    } else if ex.rs[k] != ex.rs[k - 1] && (k < 2 || ex.rs[k - 1] == ex.rs[k - 2]) {
        "the window starts to change"
    } else if ex.rs[k] != ex.rs[k - 1] {
        "the window changes"
    } else {
        "constant window"
    }
}

/// The measured RAM of a program of ours: workspace + static + stack peak.
fn ours_ram(o: &Output, size: &Sizes) -> u64 {
    let stack = o
        .steps
        .iter()
        .map(|s| s.stack)
        .chain([o.init.1])
        .max()
        .unwrap_or(0);
    o.ws + size.static_ram() + stack
}

/// DAQP's measured RAM: static + heap peak + stack peak.
fn daqp_ram(o: &Output, size: &Sizes) -> u64 {
    let stack = o
        .steps
        .iter()
        .map(|s| s.stack)
        .chain([o.init.1])
        .max()
        .unwrap_or(0);
    size.static_ram() + o.heap[0] + stack
}

/// `codegen.footprint: small` beside `fast` (the same run, the same QPs and drivers), with
/// `check`'s estimates.
fn small_table(t: &mut String, rows: &[Row]) {
    let _ = writeln!(
        t,
        "\n`codegen.footprint: small` beside `fast` (the same steps; flash and RAM as above, KB; check's estimate in brackets):\n"
    );
    let _ = writeln!(
        t,
        "| problem | median fast / small / DAQP | small median / DAQP | max fast / small / DAQP | small max / DAQP | flash fast / small / DAQP | small flash / DAQP | RAM fast / small / DAQP | small RAM / DAQP | small max rel error | small statuses ≠ 0 | iterations small median / max |"
    );
    let _ = writeln!(t, "|---|---|---|---|---|---|---|---|---|---|---|---|");
    for r in rows {
        let ins = |o: &Output| o.steps.iter().map(|s| s.insn).collect::<Vec<u64>>();
        let (fi, si, di) = (ins(&r.ours), ins(&r.small.out), ins(&r.daqp));
        let (fm, sm, dm) = (median(&fi), median(&si), median(&di));
        let (fx, sx, dx) = (max_at(&fi).0, max_at(&si).0, max_at(&di).0);
        let (ff, sf, df) = (
            r.ours_size.flash(),
            r.small.size.flash(),
            r.daqp_size.flash(),
        );
        let (fr, sr, dr) = (
            ours_ram(&r.ours, &r.ours_size),
            ours_ram(&r.small.out, &r.small.size),
            daqp_ram(&r.daqp, &r.daqp_size),
        );
        let (ef, es) = r.small.estimate;
        let iters: Vec<u64> = r
            .small
            .out
            .steps
            .iter()
            .map(|s| s.iterations.max(0) as u64)
            .collect();
        let bad = r.small.out.steps.iter().filter(|s| s.status != 0).count();
        let _ = writeln!(
            t,
            "| {} | {fm:.0} / {sm:.0} / {dm:.0} | {:.3} | {fx} / {sx} / {dx} | {:.3} | {} [{}] / {} [{}] / {} | {:.2} | {} [{}] / {} [{}] / {} | {:.2} | {:.1e} | {bad} | {:.0} / {} |",
            r.ex.label,
            sm / dm,
            sx as f64 / dx as f64,
            kb(ff),
            kb(ef.flash as u64),
            kb(sf),
            kb(es.flash as u64),
            kb(df),
            sf as f64 / df as f64,
            kb(fr),
            kb(ef.ram as u64),
            kb(sr),
            kb(es.ram as u64),
            kb(dr),
            sr as f64 / dr as f64,
            max_of(&r.small.err),
            median(&iters),
            iters.iter().max().copied().unwrap_or(0),
        );
    }
}

fn tables(args: &Args, rows: &[Row]) -> String {
    let mut t = String::new();
    let _ = writeln!(
        t,
        "Instructions per step on the Cortex-M4F (qemu mps2-an386, -icount shift=0, SysTick; ±40), -{}; \
         DAQP = θ-map + daqp_update_ldp + daqp_solve, warm-started:\n",
        args.opt
    );
    let _ = writeln!(
        t,
        "| problem | steps | nz / DAQP rows (ms + general) | ours median | ours max (k, iter) | DAQP median | DAQP max (k, iter) | median ours / DAQP | max ours / DAQP | DAQP solve alone median / max | iterations ours median / max | iterations DAQP median / max |"
    );
    let _ = writeln!(t, "|---|---|---|---|---|---|---|---|---|---|---|---|");
    for r in rows {
        let oi: Vec<u64> = r.ours.steps.iter().map(|s| s.insn).collect();
        let di: Vec<u64> = r.daqp.steps.iter().map(|s| s.insn).collect();
        let ds: Vec<u64> = r
            .daqp
            .steps
            .iter()
            .map(|s| s.parts[1] + s.parts[2])
            .collect();
        let it = |o: &Output| -> (f64, i64) {
            let v: Vec<u64> = o.steps.iter().map(|s| s.iterations.max(0) as u64).collect();
            (
                median(&v),
                o.steps.iter().map(|s| s.iterations).max().unwrap_or(0),
            )
        };
        let (om, (ox, ok)) = (median(&oi), max_at(&oi));
        let (dm, (dx, dk)) = (median(&di), max_at(&di));
        let (oim, oix) = it(&r.ours);
        let (dim, dix) = it(&r.daqp);
        let ff = &r.ex.form;
        let _ = writeln!(
            t,
            "| {} | {} | {} / {} ({} + {}) | {:.0} | {} ({ok}, {}) | {:.0} | {} ({dk}, {}) | {:.3} | {:.3} | {:.0} / {} | {oim:.0} / {oix} | {dim:.0} / {dix} |",
            r.ex.label,
            oi.len(),
            ff.n,
            ff.m(),
            ff.ms,
            ff.m() - ff.ms,
            om,
            ox,
            r.ours.steps[ok].iterations,
            dm,
            dx,
            r.daqp.steps[dk].iterations,
            om / dm,
            ox as f64 / dx as f64,
            median(&ds),
            max_at(&ds).0,
        );
    }
    let _ = writeln!(
        t,
        "\nFlash (text + rodata + data of the kept sections of the controller's object; of DAQP's objects, daqp_step.o and daqp_qp.o) and RAM (static data + bss; ours: + the workspace; DAQP: + its heap at the peak; both: + the measured stack peak), KB; accuracy: max |u - u_ref| / max(1, |u_ref|) against the f64 reference engine at the θ each program saw:\n"
    );
    let _ = writeln!(
        t,
        "| problem | ours flash | DAQP flash (code + data) | flash ours / DAQP | ours RAM (workspace + static + stack) | DAQP RAM (static + heap + stack) | RAM ours / DAQP | ours max rel error | DAQP max rel error | statuses ≠ 0 ours / DAQP exit ≠ 1 |"
    );
    let _ = writeln!(t, "|---|---|---|---|---|---|---|---|---|---|");
    for r in rows {
        let ostack = r
            .ours
            .steps
            .iter()
            .map(|s| s.stack)
            .chain([r.ours.init.1])
            .max()
            .unwrap_or(0);
        let dstack = r
            .daqp
            .steps
            .iter()
            .map(|s| s.stack)
            .chain([r.daqp.init.1])
            .max()
            .unwrap_or(0);
        let oram = r.ours.ws + r.ours_size.static_ram() + ostack;
        let dram = r.daqp_size.static_ram() + r.daqp.heap[0] + dstack;
        let dcode = r.daqp_size.text;
        let ddata = r.daqp_size.rodata + r.daqp_size.data;
        let bad_ours = r.ours.steps.iter().filter(|s| s.status != 0).count();
        let bad_daqp = r.daqp.steps.iter().filter(|s| s.status != 1).count();
        let _ = writeln!(
            t,
            "| {} | {} | {} ({} + {}) | {:.2} | {} ({} + {} + {}) | {} ({} + {} + {}) | {:.2} | {:.1e} | {:.1e} | {bad_ours} / {bad_daqp} |",
            r.ex.label,
            kb(r.ours_size.flash()),
            kb(r.daqp_size.flash()),
            kb(dcode),
            kb(ddata),
            r.ours_size.flash() as f64 / r.daqp_size.flash() as f64,
            kb(oram),
            kb(r.ours.ws),
            kb(r.ours_size.static_ram()),
            kb(ostack),
            kb(dram),
            kb(r.daqp_size.static_ram()),
            kb(r.daqp.heap[0]),
            kb(dstack),
            oram as f64 / dram as f64,
            max_of(&r.ours_err),
            max_of(&r.daqp_err),
        );
    }
    small_table(&mut t, rows);
    let _ = writeln!(
        t,
        "\nThe most expensive steps (ours; DAQP at the same step):\n"
    );
    for r in rows {
        let mut idx: Vec<usize> = (0..r.ours.steps.len()).collect();
        idx.sort_by_key(|&k| std::cmp::Reverse(r.ours.steps[k].insn));
        let list: Vec<String> = idx
            .iter()
            .take(4)
            .map(|&k| {
                let (a, b) = (&r.ours.steps[k], &r.daqp.steps[k]);
                let ws = a.ws.map_or(String::new(), |(n, u)| {
                    if u == 0 {
                        format!(", working set {n} rows, its factor rebuilt")
                    } else {
                        format!(", working set {n} rows, {u} updates of its factor")
                    }
                });
                format!(
                    "k = {k} ({}): {} insn, {} iter{ws} / DAQP {} insn, {} iter",
                    what(&r.ex, k),
                    a.insn,
                    a.iterations,
                    b.insn,
                    b.iterations
                )
            })
            .collect();
        let _ = writeln!(t, "- {}: {}.", r.ex.label, list.join("; "));
        let ff = &r.ex.form;
        let _ = writeln!(
            t,
            "  DAQP's rows: {} simple bounds ({} two-sided) + {} general ({} two-sided, {} single, {} equality; {} unit rows kept general). \
             Init {} insn; DAQP setup {} insn (flag {}), heap {} B held ({} B asked, {} frees, sbrk {} B).",
            ff.ms,
            ff.simple_two_sided,
            ff.m() - ff.ms,
            ff.two_sided,
            ff.single,
            ff.equality,
            ff.extra_unit,
            r.ours.init.0,
            r.daqp.init.0,
            r.daqp.setup_flag,
            r.daqp.heap[0],
            r.daqp.heap[1],
            r.daqp.heap[2],
            r.daqp.heap[3]
        );
    }
    t
}

#[cfg(test)]
mod tests {
    //! `cargo test --release -p mpc-bench --bin cortex-m-bench`: the map parser, the
    //! field form, and the measuring driver on the emulator (skipped without
    //! arm-none-eabi-gcc and qemu-system-arm; a failure under CI=true).
    use super::*;
    use mpc_codegen::engine::baked::BakedEngineF32;
    use mpc_codegen::engine::compiled::{have_tool, optional_tool};
    use mpc_codegen::sim::StepEngine;

    #[test]
    fn map_sizes_count_the_kept_sections_of_the_named_objects_only() {
        let map = "Discarded input sections\n\n .text.unused   0x00000000       0x40 out/a.o\n\n\
                   Memory Configuration\n\nLinker script and memory map\n\n\
                   .text           0x00000000     0x1000\n \
                   .text          0x00000040       0x34 out/a.o\n                \
                   0x00000040                a_fn\n \
                   .text.a_long_function_name\n                \
                   0x00000074      0x120 out/a.o\n \
                   .text.other    0x00000194       0x10 out/b.o\n \
                   .rodata.tab    0x000001a4       0x80 out/a.o\n \
                   .data.x        0x20000000        0x8 out/a.o\n \
                   .bss.ws        0x20000008      0x100 out/a.o\n \
                   COMMON         0x20000108        0x4 out/a.o\n \
                   *fill*         0x2000010c        0x4 \n";
        let s = map_sizes(map, &[PathBuf::from("out/a.o")]);
        assert_eq!(
            (s.text, s.rodata, s.data, s.bss),
            (0x34 + 0x120, 0x80, 0x8, 0x104)
        );
        assert_eq!(s.flash(), 0x34 + 0x120 + 0x80 + 0x8);
    }

    /// A deterministic pseudo-random number in [-1, 1).
    fn next(state: &mut u64) -> f64 {
        *state = state
            .wrapping_mul(6364136223846793005)
            .wrapping_add(1442695040888963407);
        ((*state >> 11) as f64 / (1u64 << 53) as f64) * 2.0 - 1.0
    }

    /// Every row of G z <= w + Eθ (and both sides of each equality) is one side of one
    /// DAQP row, with the same residual, at random z and θ.
    #[test]
    fn the_field_form_holds_every_row_of_the_qp_once() {
        for spec in ["examples/dc_servo.yaml", "examples/quadcopter.yaml"] {
            let compiled = pipeline::compile_file(&repo().join(spec)).expect("compiles");
            let qp = &compiled.qp;
            let ff = field_form(qp);
            let mut seed = 7;
            for _ in 0..5 {
                let z = DVector::from_fn(qp.nz, |_, _| next(&mut seed) * 3.0);
                let th = DVector::from_fn(qp.ntheta, |_, _| next(&mut seed) * 3.0);
                let mut want: Vec<f64> =
                    (&qp.g * &z - &qp.w - &qp.e * &th).iter().copied().collect();
                let eq = &qp.g_eq * &z - &qp.w_eq - &qp.e_eq * &th;
                want.extend(eq.iter().copied());
                want.extend(eq.iter().map(|v| -v));
                let zp: Vec<f64> = ff.perm.iter().map(|&k| z[k]).collect();
                let mut got = Vec::new();
                for i in 0..ff.m() {
                    let value: f64 = if i < ff.ms {
                        zp[i]
                    } else {
                        let a = &ff.a[(i - ff.ms) * ff.n..(i - ff.ms + 1) * ff.n];
                        a.iter().zip(&zp).map(|(x, y)| x * y).sum()
                    };
                    let at = |s: &field_form::Affine| {
                        s.as_ref().map(|(c, e)| {
                            c + e.iter().zip(th.iter()).map(|(x, y)| x * y).sum::<f64>()
                        })
                    };
                    if let Some(b) = at(&ff.upper[i]) {
                        got.push(value - b);
                    }
                    if let Some(b) = at(&ff.lower[i]) {
                        got.push(b - value);
                    }
                }
                want.sort_by(f64::total_cmp);
                got.sort_by(f64::total_cmp);
                assert_eq!(want.len(), got.len(), "{spec}: row count");
                for (a, b) in want.iter().zip(&got) {
                    assert!(
                        (a - b).abs() <= 1e-9 * (1.0 + a.abs()),
                        "{spec}: {a} vs {b}"
                    );
                }
            }
        }
    }

    /// The measuring driver on the emulator gives, at every step, the inputs of the
    /// in-process f32 engine fed the same replay (bit for bit: the same kernel on the
    /// same floats), passes its calibration, and measures positive counts and stacks.
    #[test]
    fn the_measuring_driver_steps_as_the_f32_engine() {
        let tools = optional_tool(
            have_tool("arm-none-eabi-gcc"),
            "arm-none-eabi-gcc",
            "Debian: gcc-arm-none-eabi libnewlib-arm-none-eabi",
        ) && optional_tool(
            have_tool("qemu-system-arm"),
            "qemu-system-arm",
            "Debian: qemu-system-arm",
        );
        if !tools {
            return;
        }
        let (ex, header, source, baked) =
            prepare(&repo().join("examples/dc_servo.yaml")).expect("prepares");
        let out = std::env::temp_dir().join(format!("cortex-m-bench-{}", std::process::id()));
        let (elf, _) = build_ours(&out, "Os", &ex, &header, &source).expect("builds");
        let text = qemu(&elf);
        let _ = std::fs::remove_dir_all(&out);
        let o = parse(&text.expect("runs"), false, ex.qp.m, ex.xs.len()).expect("parses");
        let mut eng = BakedEngineF32::new(&baked);
        let mut u_prev =
            DVector::from_iterator(ex.u_prev0.len(), ex.u_prev0.iter().map(|v| f64::from(*v)));
        let f64s = |v: &[f32]| DVector::from_iterator(v.len(), v.iter().map(|x| f64::from(*x)));
        for (k, s) in o.steps.iter().enumerate() {
            let (u, status, iterations) = eng.step(&f64s(&ex.xs[k]), &u_prev, &f64s(&ex.rs[k]));
            let got: Vec<f64> = s.u.iter().map(|v| f64::from(*v)).collect();
            assert_eq!(got, u.iter().copied().collect::<Vec<_>>(), "step {k}: u");
            assert_eq!(
                (s.status, s.iterations),
                (status, i64::from(iterations)),
                "step {k}"
            );
            assert!(
                s.insn > 0 && s.stack > 0 && s.stack < 49152,
                "step {k}: {s:?}"
            );
            u_prev = u;
        }
        assert!(o.ws > 0 && o.init.0 > 0);
    }
}
