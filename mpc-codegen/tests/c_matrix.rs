//! The emitted C against compilers and engines, for every example in `examples/`:
//!
//! * strict builds: gcc at `-std=c99` (`-O2`, an object) and `-std=c11`
//!   (`-fsyntax-only`), clang the same, with
//!   `-Wall -Wextra -Werror -pedantic -Wshadow -Wconversion` (+ `-Wdouble-promotion`),
//!   g++ as C++ (`-x c++ -Wall -Wextra -Werror -fsyntax-only`), the header alone included twice, no
//!   allocation symbol and no unprefixed exported symbol (`nm`; functions `<name>_`, the
//!   model arrays `<NAME>_`), byte-identical text on
//!   a second emission; the same for an f32 build of every example. The default run
//!   builds every example in f64 and f32 with gcc (both standards, the object, `nm`) and
//!   each example once with clang (both standards) and once with g++, alternating the
//!   scalar ([`Matrix::Representative`]: every compiler, flag, standard and example, both
//!   scalars per compiler); `emitted_c_builds_strictly_full_matrix` (`--ignored`) runs
//!   every compiler on every example in both scalars;
//! * closed loops: the C engine (`engine::compiled_c`; the f32 build with
//!   `-fsanitize=address,undefined`, the f64 one plain, since the two-controller program
//!   runs every f64 controller sanitized) in `sim::simulate` against the in-process baked
//!   engine (1e-9, same statuses and iterations) and the reference engine's closed loop
//!   (1e-6), read from `tests/golden/<name>.csv`, which `golden.rs` holds to the
//!   reference engine within 1e-7 (so Clarabel does not run here again); the f32 build
//!   against the f32 baked engine;
//! * two different controllers linked into one program (`tests/c/two_controllers.c`),
//!   both loops interleaved, against the baked engine and the trajectory: every example
//!   in one pair, each pair built with one of the compilers in turn (every pair with
//!   every compiler: `two_controllers_with_every_compiler`, `--ignored`);
//! * the f32 build for Cortex-M4F with `arm-none-eabi-gcc`, with its size figures;
//! * a problem without constraints, which compiles to the gain law.
//!
//! A missing optional tool (clang, g++, arm-none-eabi-gcc, nm) prints a skip line.
//!
//! The examples are independent, so each test spreads them over the cores
//! (`reuse::par_map`; `MPC_TEST_THREADS=1` runs them one after the other).

use crate::reuse;

use std::io::Write;
use std::path::{Path, PathBuf};
use std::process::{Command, Stdio};

use mpc_codegen::bake::{Baked, bake};
use mpc_codegen::emit::{self, c};
use mpc_codegen::engine::baked::{BakedEngine, BakedEngineF32};
use mpc_codegen::engine::compiled::{has_c_library, have_tool, optional_tool};
use mpc_codegen::engine::compiled_c;
use mpc_codegen::pipeline::{self, Compiled};
use mpc_codegen::problem::{Constraints, Problem, Scalar, Soft, Terminal};
use mpc_codegen::sim::simulate;
use mpc_codegen::trace::Trace;

use reuse::{golden_diff, golden_xu, par_map};

/// The C engine against the in-process baked engine.
const TOL_BAKED: f64 = 1e-9;
/// The C engine against the reference engine.
const TOL_REFERENCE: f64 = 1e-6;
/// The f32 C engine against the f32 baked engine.
const TOL_F32: f64 = 1e-5;

const STRICT: &[&str] = &[
    "-Wall",
    "-Wextra",
    "-Werror",
    "-pedantic",
    "-Wshadow",
    "-Wconversion",
];
const SANITIZE: &[&str] = &[
    "-std=c99",
    "-O1",
    "-g",
    "-fno-omit-frame-pointer",
    "-fsanitize=address,undefined",
    "-fno-sanitize-recover=all",
];
/// The closed loop's f64 build (see `c_closed_loops_match_the_baked_and_reference_engines`).
const PLAIN: &[&str] = &["-std=c99", "-O1"];
const ALLOC: &[&str] = &[
    "malloc",
    "calloc",
    "realloc",
    "free",
    "aligned_alloc",
    "posix_memalign",
    "memalign",
    "valloc",
    "alloca",
    "__builtin_alloca",
    "sbrk",
    "brk",
    "mmap",
    "_Znwm",
    "_Znam",
    "_Znwj",
    "_Znaj",
];

fn examples() -> Vec<(String, Compiled)> {
    let dir = Path::new(env!("CARGO_MANIFEST_DIR")).join("../examples");
    let mut files: Vec<PathBuf> = std::fs::read_dir(&dir)
        .expect("examples/")
        .map(|e| e.expect("entry").path())
        .filter(|p| p.extension().and_then(|e| e.to_str()) == Some("yaml"))
        .collect();
    files.sort();
    files
        .into_iter()
        .map(|p| {
            let c = pipeline::compile_file(&p).expect("example compiles");
            let label = p.file_name().expect("name").to_string_lossy().into_owned();
            (label, c)
        })
        .collect()
}

/// The problem with `codegen.scalar` forced, baked, and its C text.
struct Generated {
    problem: Problem,
    baked: Baked,
    header: String,
    source: String,
}

fn generate(compiled: &Compiled, scalar: Scalar) -> Generated {
    let mut problem = compiled.problem.clone();
    problem.codegen.scalar = scalar;
    let baked = bake(&compiled.qp, &problem).expect("bakes");
    let (header, source) = c::emit(&problem, &baked).expect("emits C");
    Generated {
        problem,
        baked,
        header,
        source,
    }
}

/// A fresh scratch folder (removed on drop).
struct Scratch(PathBuf);

impl Scratch {
    fn new(label: &str) -> Self {
        let p = std::env::temp_dir().join(format!("c_matrix-{}-{label}", std::process::id()));
        let _ = std::fs::remove_dir_all(&p);
        std::fs::create_dir_all(&p).expect("scratch folder");
        Scratch(p)
    }
}

impl Drop for Scratch {
    fn drop(&mut self) {
        let _ = std::fs::remove_dir_all(&self.0);
    }
}

fn write_pair(dir: &Path, g: &Generated) -> PathBuf {
    let name = &g.problem.name;
    std::fs::write(dir.join(format!("{name}.h")), &g.header).expect("write .h");
    let src = dir.join(format!("{name}.c"));
    std::fs::write(&src, &g.source).expect("write .c");
    src
}

/// Runs a command; Err with its diagnostics when it fails.
fn run(cmd: &mut Command) -> Result<String, String> {
    let out = cmd
        .output()
        .map_err(|e| format!("cannot run {cmd:?}: {e}"))?;
    let text = format!(
        "{}{}",
        String::from_utf8_lossy(&out.stdout),
        String::from_utf8_lossy(&out.stderr)
    );
    if out.status.success() {
        Ok(String::from_utf8_lossy(&out.stdout).into_owned())
    } else {
        Err(format!("{cmd:?} failed:\n{text}"))
    }
}

/// The C compilers present (gcc required).
fn c_compilers() -> Vec<&'static str> {
    assert!(have_tool("gcc"), "gcc is required for the C tests");
    let mut v = vec!["gcc"];
    if optional_tool(have_tool("clang"), "clang", "Debian: clang") {
        v.push("clang");
    }
    v
}

/// Relative difference |a - b| / max(1, |b|) over x and u of two traces.
fn trace_diff(a: &Trace, b: &Trace) -> f64 {
    assert_eq!(a.rows.len(), b.rows.len(), "row counts");
    let mut worst: f64 = 0.0;
    for (ra, rb) in a.rows.iter().zip(&b.rows) {
        for (x, y) in
            ra.x.iter()
                .chain(ra.u.iter())
                .zip(rb.x.iter().chain(rb.u.iter()))
        {
            worst = worst.max((x - y).abs() / 1f64.max(y.abs()));
        }
    }
    worst
}

fn header_api_source(g: &Generated) -> String {
    let nm = &g.problem.name;
    let up = nm.to_uppercase();
    let d = &g.baked.dims;
    let real = match g.problem.codegen.scalar {
        Scalar::F64 => "double",
        Scalar::F32 => "float",
    };
    let mut s = format!("#include \"{nm}.h\"\n#include \"{nm}.h\"\n");
    for (mac, val) in [("NX", d.nx), ("NU", d.nu), ("NY", d.ny), ("N", d.horizon)] {
        s.push_str(&format!(
            "typedef char t_{}[(({up}_{mac}) == {val}) ? 1 : -1];\n",
            mac.to_lowercase()
        ));
    }
    s.push_str(&format!(
        "typedef char t_real[(sizeof({nm}_real) == sizeof({real})) ? 1 : -1];\n\
         void (*const p_init)({nm}_workspace *) = {nm}_init;\n\
         int (*const p_step)({nm}_workspace *, const {nm}_real *, const {nm}_real *, {nm}_real *) = {nm}_step;\n\
         void (*const p_reference)(unsigned long, {nm}_real *) = {nm}_reference;\n\
         {nm}_workspace ws_instance;\n"
    ));
    s
}

/// Every strict build of one generated controller; returns the failures.
fn strict_builds(g: &Generated, dir: &Path, compilers: &[&str], gxx: bool) -> Vec<String> {
    let mut failures = Vec::new();
    let src = write_pair(dir, g);
    let name = &g.problem.name;
    let f32 = g.problem.codegen.scalar == Scalar::F32;
    let api = dir.join("api.c");
    std::fs::write(&api, header_api_source(g)).expect("write api.c");
    let mut flags: Vec<&str> = STRICT.to_vec();
    if f32 {
        flags.push("-Wdouble-promotion");
    }
    for cc in compilers {
        for std in ["-std=c99", "-std=c11"] {
            // One optimised object per compiler (the warnings that need the optimiser's
            // data flow, e.g. -Wmaybe-uninitialized, and the object nm reads); the other
            // standard only changes what the front end accepts, which -fsyntax-only
            // checks with the same warnings at a fraction of the time.
            let obj = dir.join(format!("{name}-{cc}{std}.o"));
            let mut cmd = Command::new(cc);
            cmd.arg(std).args(&flags).arg("-I").arg(dir);
            if std == "-std=c99" {
                cmd.arg("-O2").arg("-c").arg(&src).arg("-o").arg(&obj);
            } else {
                cmd.arg("-fsyntax-only").arg(&src);
            }
            if let Err(e) = run(&mut cmd) {
                failures.push(e);
            }
            if let Err(e) = run(Command::new(cc)
                .arg(std)
                .args(&flags)
                .arg("-fsyntax-only")
                .arg("-I")
                .arg(dir)
                .arg(&api))
            {
                failures.push(e);
            }
        }
    }
    if gxx {
        for file in [&src, &api] {
            if let Err(e) = run(Command::new("g++")
                .args(["-x", "c++", "-Wall", "-Wextra", "-Werror", "-fsyntax-only"])
                .arg("-I")
                .arg(dir)
                .arg(file))
            {
                failures.push(e);
            }
        }
    }
    // Symbols of the gcc -std=c99 object.
    let obj = dir.join(format!("{name}-gcc-std=c99.o"));
    if have_tool("nm") && obj.exists() {
        match run(Command::new("nm").arg("-P").arg(&obj)) {
            Ok(out) => {
                for line in out.lines() {
                    let parts: Vec<&str> = line.split_whitespace().collect();
                    if parts.len() < 2 {
                        continue;
                    }
                    let (sym, kind) = (parts[0], parts[1]);
                    if kind == "U" && ALLOC.contains(&sym) {
                        failures.push(format!("{name}.c references {sym}"));
                    }
                    let exported = kind != "U" && kind.chars().all(|c| c.is_ascii_uppercase());
                    // Every exported symbol carries `<name>_`: the functions and the
                    // model's constant arrays (`<name>_model_a`, which the header's
                    // macro `<NAME>_MODEL_A` names).
                    let prefixed = sym.starts_with(&format!("{name}_"));
                    if exported && !prefixed {
                        failures.push(format!("{name}.c exports {sym} without the prefix"));
                    }
                }
            }
            Err(e) => failures.push(e),
        }
    }
    failures
}

/// Which strict builds run.
#[derive(Clone, Copy, PartialEq, Eq)]
enum Matrix {
    /// Every example in both scalars with gcc; clang and g++ on each example once, in
    /// alternating scalars (example i: clang in f64 and g++ in f32 when i is even, the
    /// other way round when i is odd), so every compiler sees both scalars.
    Representative,
    /// Every compiler on every example in both scalars.
    Full,
}

fn strict_matrix(matrix: Matrix) {
    let compilers = c_compilers();
    let gxx = optional_tool(have_tool("g++"), "g++", "the C++ builds; Debian: g++");
    optional_tool(have_tool("nm"), "nm", "the symbol checks; Debian: binutils");
    let mut jobs = Vec::new();
    for (i, (label, compiled)) in examples().into_iter().enumerate() {
        for (s, scalar) in [Scalar::F64, Scalar::F32].into_iter().enumerate() {
            let (clang, cxx) = match matrix {
                Matrix::Full => (true, true),
                Matrix::Representative => ((i + s) % 2 == 0, (i + s) % 2 == 1),
            };
            let ccs: Vec<&str> = compilers
                .iter()
                .copied()
                .filter(|cc| *cc == "gcc" || clang)
                .collect();
            jobs.push((label.clone(), compiled.clone(), scalar, ccs, gxx && cxx));
        }
    }
    let results = par_map(&jobs, |(label, compiled, scalar, ccs, gxx)| {
        let scalar = *scalar;
        let g = generate(compiled, scalar);
        let first_h = g.header.lines().next().unwrap_or("");
        let first_c = g.source.lines().next().unwrap_or("");
        assert!(first_h.contains(emit::MARKER), "{label}: {first_h}");
        assert!(first_c.contains(emit::MARKER), "{label}: {first_c}");
        let again = generate(compiled, scalar);
        assert_eq!(
            g.header, again.header,
            "{label}: the header is deterministic"
        );
        assert_eq!(
            g.source, again.source,
            "{label}: the source is deterministic"
        );
        assert!(!g.source.contains("malloc"), "{label}");
        let dir = Scratch::new(&format!("strict-{label}-{scalar:?}"));
        let f = strict_builds(&g, &dir.0, ccs, *gxx);
        println!(
            "{label} {scalar:?}: {} strict builds ({}{}) {}",
            ccs.len() * 4 + if *gxx { 2 } else { 0 },
            ccs.join(", "),
            if *gxx { ", g++" } else { "" },
            if f.is_empty() { "passed" } else { "FAILED" }
        );
        f.into_iter()
            .map(|e| format!("{label} {scalar:?}: {e}"))
            .collect::<Vec<_>>()
    });
    // What the run covered: a representative run that lost a compiler, a scalar or an
    // example would pass while proving less.
    let used = |cc: &str, scalar: Scalar| {
        jobs.iter()
            .any(|j| j.2 == scalar && (j.3.contains(&cc) || (cc == "g++" && j.4)))
    };
    let mut all = compilers.clone();
    if gxx {
        all.push("g++");
    }
    for cc in all {
        for scalar in [Scalar::F64, Scalar::F32] {
            assert!(
                used(cc, scalar),
                "{cc} never builds an {scalar:?} controller"
            );
        }
    }
    for (label, _) in examples() {
        for cc in &compilers {
            assert!(
                jobs.iter().any(|j| j.0 == label && j.3.contains(cc)),
                "{label} is never built with {cc}"
            );
        }
    }
    let failures: Vec<String> = results.into_iter().flatten().collect();
    assert!(failures.is_empty(), "{}", failures.join("\n\n"));
}

#[test]
fn emitted_c_builds_strictly_in_f64_and_f32() {
    strict_matrix(Matrix::Representative);
}

#[test]
#[ignore = "the full matrix (every compiler on every example in both scalars): cargo test --release -p mpc-codegen --test it c_matrix:: -- --ignored"]
fn emitted_c_builds_strictly_full_matrix() {
    strict_matrix(Matrix::Full);
}

#[test]
fn c_closed_loops_match_the_baked_and_reference_engines() {
    assert!(have_tool("gcc"), "gcc is required for the C tests");
    let all = examples();
    let results = par_map(&all, |(label, compiled)| {
        let mut failures = Vec::new();
        let problem = &compiled.problem;
        let steps = problem.simulation.steps;

        // f64: C vs baked vs the reference engine's loop (golden CSV). Built without the
        // sanitizers: `two_controllers_link_into_one_program` runs every example's f64
        // controller sanitized, and the f32 build below runs this driver sanitized.
        let g = generate(compiled, Scalar::F64);
        let mut c_eng = compiled_c::start_c_with(&g.problem, &g.header, &g.source, "gcc", PLAIN)
            .expect("the C driver builds");
        let tc = simulate(&g.problem, steps, &mut c_eng.engine);
        if let Some(f) = c_eng.engine.failure() {
            failures.push(format!("{label}: the C driver stopped answering: {f}"));
            return (String::new(), failures);
        }
        let mut baked = BakedEngine::new(&g.baked);
        let tb = simulate(&g.problem, steps, &mut baked);
        let golden = golden_xu(&problem.name, problem.nx(), problem.nu());
        let d_baked = trace_diff(&tc, &tb);
        let d_ref = golden_diff(&tc, &golden, true);
        let status_diff = tc
            .rows
            .iter()
            .zip(&tb.rows)
            .filter(|(a, b)| a.status != b.status || a.iterations != b.iterations)
            .count();
        let not_solved = tc.rows.iter().filter(|r| r.status != 0).count();
        let mut out = format!(
            "{label} f64, {steps} steps: C vs baked {d_baked:.1e}, C vs reference {d_ref:.1e}, \
             {status_diff} status/iteration differences, {not_solved} steps not solved\n"
        );
        if d_baked > TOL_BAKED || status_diff > 0 {
            failures.push(format!(
                "{label}: C vs baked {d_baked:e}, {status_diff} status differences"
            ));
        }
        if d_ref.is_nan() || d_ref > TOL_REFERENCE {
            failures.push(format!("{label}: C vs reference {d_ref:e}"));
        }

        // f32: C vs the f32 baked engine.
        let g32 = generate(compiled, Scalar::F32);
        let mut c32 =
            compiled_c::start_c_with(&g32.problem, &g32.header, &g32.source, "gcc", SANITIZE)
                .expect("the sanitized f32 C driver builds");
        let tc32 = simulate(&g32.problem, steps, &mut c32.engine);
        let mut b32 = BakedEngineF32::new(&g32.baked);
        let tb32 = simulate(&g32.problem, steps, &mut b32);
        let d32 = trace_diff(&tc32, &tb32);
        let d32_ref = golden_diff(&tc32, &golden, true);
        out.push_str(&format!(
            "{label} f32: C vs f32 baked {d32:.1e} (vs the f64 reference {d32_ref:.1e})"
        ));
        if c32.engine.failure().is_some() || d32 > TOL_F32 {
            failures.push(format!("{label}: f32 C vs f32 baked {d32:e}"));
        }
        (out, failures)
    });
    let mut failures = Vec::new();
    for (out, f) in results {
        println!("{out}");
        failures.extend(f);
    }
    assert!(failures.is_empty(), "{}", failures.join("\n"));
}

fn hex(v: f64) -> String {
    format!("{:016x}", v.to_bits())
}

fn unhex(s: &str) -> f64 {
    f64::from_bits(u64::from_str_radix(s, 16).expect("hex"))
}

/// Input block of `two_controllers.c` for one controller.
fn loop_input(p: &Problem) -> String {
    use mpc_codegen::problem::StepDisturbance;
    let sim = &p.simulation;
    let mut s = format!(
        "{} {} {}\n",
        sim.steps,
        i32::from(sim.input_disturbance.is_some()),
        i32::from(sim.output_disturbance.is_some())
    );
    let mut vals: Vec<f64> = sim.x0.iter().copied().collect();
    let rows = |m: &nalgebra::DMatrix<f64>, vals: &mut Vec<f64>| {
        for i in 0..m.nrows() {
            vals.extend(m.row(i).iter());
        }
    };
    rows(&sim.plant_a, &mut vals);
    rows(&sim.plant_b, &mut vals);
    rows(&p.c, &mut vals);
    rows(&p.bv(), &mut vals);
    rows(&p.dv(), &mut vals);
    for k in 0..sim.steps as u64 {
        vals.extend(p.measured_at(k).iter());
        vals.extend(StepDisturbance::at_step(&sim.input_disturbance, k, p.nu()).iter());
        vals.extend(StepDisturbance::at_step(&sim.output_disturbance, k, p.ny()).iter());
    }
    s.push_str(&vals.iter().map(|v| hex(*v)).collect::<Vec<_>>().join(" "));
    s.push('\n');
    s
}

/// Checks the lines tagged `tag` of the two-controller program against the baked engine
/// and the trajectory; returns (max difference of x and u, max window difference).
fn check_loop(out: &str, tag: &str, g: &Generated) -> Result<(f64, f64), String> {
    let p = &g.problem;
    let (n, m) = (p.nx(), p.nu());
    let win = g.baked.dims.window;
    let mut baked = BakedEngine::new(&g.baked);
    let tb = simulate(p, p.simulation.steps, &mut baked);
    let rows: Vec<Vec<&str>> = out
        .lines()
        .map(|l| l.split_whitespace().collect::<Vec<_>>())
        .filter(|f| f.first() == Some(&tag))
        .collect();
    if rows.len() != tb.rows.len() {
        return Err(format!("{} rows, expected {}", rows.len(), tb.rows.len()));
    }
    let (mut dxu, mut dr) = (0f64, 0f64);
    for (k, (f, b)) in rows.iter().zip(&tb.rows).enumerate() {
        if f.len() != 4 + n + m + win {
            return Err(format!("step {k}: {} fields", f.len()));
        }
        let status: i32 = f[2].parse().map_err(|_| "status")?;
        if status != b.status {
            return Err(format!("step {k}: status {status}, baked {}", b.status));
        }
        for (i, s) in f[4..4 + n + m].iter().enumerate() {
            let want = if i < n { b.x[i] } else { b.u[i - n] };
            dxu = dxu.max((unhex(s) - want).abs() / 1f64.max(want.abs()));
        }
        let window = p.reference_window(k as u64);
        for (i, s) in f[4 + n + m..].iter().enumerate() {
            dr = dr.max((unhex(s) - window[i]).abs() / 1f64.max(window[i].abs()));
        }
    }
    Ok((dxu, dr))
}

/// Two controllers linked into one program, for the pairs (0, 1), (2, 3), ... of the
/// examples (an odd one out pairs with the first); pair i is built with compiler
/// i mod (number of compilers), or with every compiler when `every_compiler`.
fn two_controllers(every_compiler: bool) {
    let compilers = c_compilers();
    let all: Vec<Generated> = examples()
        .iter()
        .map(|(_, c)| generate(c, Scalar::F64))
        .collect();
    assert!(all.len() >= 2, "two examples are needed");
    let tests_c = Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/c");
    // Pairs (0, 1), (2, 3), ...; an odd one out pairs with the first.
    let mut pairs: Vec<(usize, usize)> = (0..all.len() / 2).map(|i| (2 * i, 2 * i + 1)).collect();
    if all.len() % 2 == 1 {
        pairs.push((all.len() - 1, 0));
    }
    let mut jobs: Vec<(usize, usize, &str)> = Vec::new();
    for (i, &(ia, ib)) in pairs.iter().enumerate() {
        if every_compiler {
            jobs.extend(compilers.iter().map(|cc| (ia, ib, *cc)));
        } else {
            jobs.push((ia, ib, compilers[i % compilers.len()]));
        }
    }
    for cc in &compilers {
        assert!(
            jobs.iter().any(|j| j.2 == *cc),
            "no pair is built with {cc}"
        );
    }
    let results = par_map(&jobs, |&(ia, ib, cc)| {
        let mut failures = Vec::new();
        let mut out = String::new();
        let (a, b) = (&all[ia], &all[ib]);
        let (na, nb) = (&a.problem.name, &b.problem.name);
        let dir = Scratch::new(&format!("two-{na}-{nb}-{cc}"));
        let sa = write_pair(&dir.0, a);
        let sb = write_pair(&dir.0, b);
        let input = format!("{}{}", loop_input(&a.problem), loop_input(&b.problem));
        {
            let exe = dir.0.join(format!("two-{cc}"));
            let build = run(Command::new(cc)
                .args(SANITIZE)
                .args(STRICT)
                .arg(format!("-DCA={na}"))
                .arg(format!("-DCA_UPPER={}", na.to_uppercase()))
                .arg(format!("-DCA_HEADER=\"{na}.h\""))
                .arg(format!("-DCB={nb}"))
                .arg(format!("-DCB_UPPER={}", nb.to_uppercase()))
                .arg(format!("-DCB_HEADER=\"{nb}.h\""))
                .arg("-I")
                .arg(&dir.0)
                .arg("-I")
                .arg(&tests_c)
                .arg(tests_c.join("two_controllers.c"))
                .arg(&sa)
                .arg(&sb)
                .arg("-o")
                .arg(&exe));
            if let Err(e) = build {
                failures.push(e);
                return (out, failures);
            }
            let mut child = Command::new(&exe)
                .stdin(Stdio::piped())
                .stdout(Stdio::piped())
                .stderr(Stdio::piped())
                .spawn()
                .expect("starts");
            child
                .stdin
                .take()
                .expect("stdin")
                .write_all(input.as_bytes())
                .expect("input");
            let res = child.wait_with_output().expect("runs");
            if !res.status.success() {
                failures.push(format!(
                    "{na} + {nb} [{cc}]: {}\n{}",
                    res.status,
                    String::from_utf8_lossy(&res.stderr)
                ));
                return (out, failures);
            }
            let text = String::from_utf8_lossy(&res.stdout);
            for (tag, g) in [("A", a), ("B", b)] {
                match check_loop(&text, tag, g) {
                    Ok((dxu, dr)) => {
                        out.push_str(&format!(
                            "{na} + {nb} [{cc}]: {} vs baked {dxu:.1e}, reference window {dr:.1e}\n",
                            g.problem.name
                        ));
                        if dxu > TOL_BAKED || dr > 1e-12 {
                            failures.push(format!(
                                "{na} + {nb} [{cc}]: {} differs: {dxu:e}, window {dr:e}",
                                g.problem.name
                            ));
                        }
                    }
                    Err(e) => failures.push(format!("{na} + {nb} [{cc}] {tag}: {e}")),
                }
            }
        }
        (out, failures)
    });
    let mut failures = Vec::new();
    for (out, f) in results {
        print!("{out}");
        failures.extend(f);
    }
    assert!(failures.is_empty(), "{}", failures.join("\n"));
}

#[test]
fn two_controllers_link_into_one_program() {
    two_controllers(false);
}

#[test]
#[ignore = "every pair with every compiler: cargo test --release -p mpc-codegen --test it c_matrix:: -- --ignored"]
fn two_controllers_with_every_compiler() {
    two_controllers(true);
}

#[test]
fn f32_builds_for_cortex_m4f() {
    let m4f = [
        "-mcpu=cortex-m4",
        "-mthumb",
        "-mfloat-abi=hard",
        "-mfpu=fpv4-sp-d16",
    ];
    if !optional_tool(
        have_tool("arm-none-eabi-gcc"),
        "arm-none-eabi-gcc",
        "Debian: gcc-arm-none-eabi",
    ) || !optional_tool(
        has_c_library("arm-none-eabi-gcc", &m4f),
        "newlib for arm-none-eabi-gcc (no <math.h>)",
        "Debian: libnewlib-arm-none-eabi",
    ) {
        return;
    }
    let size = have_tool("arm-none-eabi-size");
    let all = examples();
    let results = par_map(&all, |(label, compiled)| {
        let mut failures = Vec::new();
        let mut line = String::new();
        let g = generate(compiled, Scalar::F32);
        let dir = Scratch::new(&format!("m4f-{label}"));
        let src = write_pair(&dir.0, &g);
        let obj = dir.0.join("m4f.o");
        let r = run(Command::new("arm-none-eabi-gcc")
            .arg("-std=c99")
            .args(m4f)
            .args(["-Os", "-c"])
            .args(STRICT)
            .arg("-Wdouble-promotion")
            .arg("-I")
            .arg(&dir.0)
            .arg(&src)
            .arg("-o")
            .arg(&obj));
        if let Err(e) = r {
            failures.push(format!("{label}: {e}"));
            return (line, failures);
        }
        if size {
            match run(Command::new("arm-none-eabi-size").arg(&obj)) {
                Ok(out) => {
                    let fig = out
                        .lines()
                        .nth(1)
                        .unwrap_or("")
                        .split_whitespace()
                        .collect::<Vec<_>>();
                    let ws = g.baked.work_reals.iter().map(|w| w.len * 4).sum::<usize>()
                        + g.baked.work_indices.iter().map(|w| w.len).sum::<usize>();
                    line = format!(
                        "{label} f32 Cortex-M4F -Os: text {} data {} bss {} (workspace ~{ws} bytes, on the caller's side)",
                        fig.first().unwrap_or(&"?"),
                        fig.get(1).unwrap_or(&"?"),
                        fig.get(2).unwrap_or(&"?")
                    );
                }
                Err(e) => failures.push(e),
            }
        } else {
            line = format!(
                "{label}: built for Cortex-M4F; skipping the size figures: arm-none-eabi-size not found"
            );
        }
        (line, failures)
    });
    let mut failures = Vec::new();
    for (line, f) in results {
        println!("{line}");
        failures.extend(f);
    }
    assert!(failures.is_empty(), "{}", failures.join("\n"));
}

#[test]
fn unconstrained_problem_compiles_to_the_gain_law() {
    let compilers = c_compilers();
    let (_, compiled) = examples()
        .into_iter()
        .find(|(l, _)| l.starts_with("speed_tracking"))
        .expect("the speed_tracking example");
    let mut problem = compiled.problem.clone();
    problem.constraints = Constraints {
        u: None,
        du: None,
        x: None,
        x_poly: None,
        y: None,
        terminal: Terminal::None,
        soft: Soft::default(),
    };
    let qp = mpc_codegen::qp::build(&problem).expect("qp");
    let steps = 150;
    for scalar in [Scalar::F64, Scalar::F32] {
        problem.codegen.scalar = scalar;
        let baked = bake(&qp, &problem).expect("bakes");
        assert!(baked.unconstrained());
        let (header, source) = c::emit(&problem, &baked).expect("emits");
        assert!(!source.contains("solve_parts"), "the gain law alone");
        let g = Generated {
            problem: problem.clone(),
            baked,
            header,
            source,
        };
        let dir = Scratch::new(&format!("gain-{scalar:?}"));
        let f = strict_builds(&g, &dir.0, &compilers, have_tool("g++"));
        assert!(f.is_empty(), "{}", f.join("\n\n"));
        let mut ce = compiled_c::start_c_with(&g.problem, &g.header, &g.source, "gcc", SANITIZE)
            .expect("builds");
        let tc = simulate(&g.problem, steps, &mut ce.engine);
        let tb = match scalar {
            Scalar::F64 => simulate(&g.problem, steps, &mut BakedEngine::new(&g.baked)),
            Scalar::F32 => simulate(&g.problem, steps, &mut BakedEngineF32::new(&g.baked)),
        };
        let d = trace_diff(&tc, &tb);
        println!("unconstrained speed_tracking {scalar:?}: gain law vs baked {d:.1e}");
        assert!(ce.engine.failure().is_none());
        assert!(
            d <= if scalar == Scalar::F64 {
                TOL_BAKED
            } else {
                TOL_F32
            },
            "{d:e}"
        );
    }
}

#[test]
fn default_c_engine_runs() {
    // start_c as `simulate --engine c` uses it: $CC (default cc) -std=c99 -O2.
    if !optional_tool(
        have_tool("cc") || std::env::var_os("CC").is_some(),
        "cc",
        "a C compiler",
    ) {
        return;
    }
    let (_, compiled) = examples().into_iter().next().expect("an example");
    let g = generate(&compiled, Scalar::F64);
    let mut ce = compiled_c::start_c(&g.problem, &g.header, &g.source).expect("builds");
    let tc = simulate(&g.problem, 50, &mut ce.engine);
    let tb = simulate(&g.problem, 50, &mut BakedEngine::new(&g.baked));
    assert!(ce.engine.failure().is_none());
    assert!(trace_diff(&tc, &tb) <= TOL_BAKED);
}

/// Builds, bakes and emits a modified problem.
fn generate_problem(problem: &Problem) -> Generated {
    let qp = mpc_codegen::qp::build(problem).expect("qp");
    let baked = bake(&qp, problem).expect("bakes");
    let (header, source) = c::emit(problem, &baked).expect("emits C");
    Generated {
        problem: problem.clone(),
        baked,
        header,
        source,
    }
}

#[test]
fn code_paths_the_examples_miss_match_the_baked_engine() {
    assert!(have_tool("gcc"), "gcc is required for the C tests");
    let all = examples();
    let find = |stem: &str| {
        all.iter()
            .find(|(l, _)| l.starts_with(stem))
            .map(|(_, c)| c.problem.clone())
            .expect("example")
    };
    let mut variants: Vec<(&str, Problem)> = Vec::new();
    // Equality rows (terminal equality).
    let mut p = find("double_integrator");
    p.constraints.terminal = Terminal::Equality;
    p.simulation.x0 = nalgebra::DVector::from_column_slice(&[1.0, 0.0]);
    variants.push(("double_integrator, terminal equality", p));
    let mut p = find("speed_tracking");
    p.constraints.terminal = Terminal::Equality;
    p.simulation.steps = 300;
    variants.push(("speed_tracking, terminal equality", p));
    // Infeasible starts: x0 outside the state bounds.
    let mut p = find("double_integrator");
    p.simulation.x0 = nalgebra::DVector::from_column_slice(&[12.0, 3.0]);
    p.simulation.steps = 40;
    variants.push(("double_integrator, infeasible x0", p));
    // Soft output constraints and an iteration cap that binds.
    let mut p = find("speed_tracking");
    p.constraints.soft.y = Some(1e4);
    p.codegen.max_iter = 3;
    p.simulation.steps = 300;
    variants.push(("speed_tracking, soft y, max_iter 3", p));
    // No preview.
    let mut p = find("speed_tracking");
    if let Some(t) = p.trajectory.as_mut() {
        t.preview = false;
    }
    p.simulation.steps = 300;
    variants.push(("speed_tracking, preview false", p));
    let jobs: Vec<(&str, Problem, Scalar)> = variants
        .into_iter()
        .flat_map(|(label, p)| [Scalar::F64, Scalar::F32].map(|s| (label, p.clone(), s)))
        .collect();
    let results = par_map(&jobs, |(label, p, scalar)| {
        let scalar = *scalar;
        {
            let mut p = p.clone();
            p.codegen.scalar = scalar;
            let g = generate_problem(&p);
            let mut ce =
                compiled_c::start_c_with(&g.problem, &g.header, &g.source, "gcc", SANITIZE)
                    .expect("builds");
            let steps = p.simulation.steps;
            let tc = simulate(&g.problem, steps, &mut ce.engine);
            let tb = match scalar {
                Scalar::F64 => simulate(&g.problem, steps, &mut BakedEngine::new(&g.baked)),
                Scalar::F32 => simulate(&g.problem, steps, &mut BakedEngineF32::new(&g.baked)),
            };
            let d = trace_diff(&tc, &tb);
            let statuses = |t: &Trace| {
                let mut v: Vec<i32> = t.rows.iter().map(|r| r.status).collect();
                v.sort_unstable();
                v.dedup();
                v
            };
            let same = tc
                .rows
                .iter()
                .zip(&tb.rows)
                .all(|(a, b)| a.status == b.status && a.iterations == b.iterations);
            let line = format!(
                "{label} {scalar:?}: C vs baked {d:.1e}, statuses {:?}, identical statuses and iterations: {same}",
                statuses(&tc)
            );
            let tol = if scalar == Scalar::F64 {
                TOL_BAKED
            } else {
                TOL_F32
            };
            let failed = ce.engine.failure().is_some() || d > tol || !same;
            (
                line,
                failed.then(|| format!("{label} {scalar:?}: {d:e}, same statuses {same}")),
            )
        }
    });
    let mut failures = Vec::new();
    for (line, f) in results {
        println!("{line}");
        failures.extend(f);
    }
    assert!(failures.is_empty(), "{}", failures.join("\n"));
}

#[test]
fn non_finite_inputs_give_a_bounded_fallback() {
    use mpc_codegen::sim::StepEngine;
    let (_, compiled) = examples()
        .into_iter()
        .find(|(l, _)| l.starts_with("speed_tracking"))
        .expect("example");
    let g = generate(&compiled, Scalar::F64);
    let mut ce = compiled_c::start_c_with(&g.problem, &g.header, &g.source, "gcc", SANITIZE)
        .expect("builds");
    let mut be = BakedEngine::new(&g.baked);
    let p = &g.problem;
    let window = p.reference_window(100);
    let x = nalgebra::DVector::from_column_slice(&[3.0, 0.5]);
    let nan = f64::NAN;
    let cases = [
        (
            nalgebra::DVector::from_column_slice(&[nan, 0.0]),
            nalgebra::DVector::from_element(1, 1.5),
            window.clone(),
        ),
        (
            x.clone(),
            nalgebra::DVector::from_element(1, f64::INFINITY),
            window.clone(),
        ),
        (
            x.clone(),
            nalgebra::DVector::from_element(1, 7.0),
            window.map(|v| if v > 4.0 { nan } else { v }),
        ),
        (x, nalgebra::DVector::from_element(1, 0.25), window),
    ];
    for (x, up, w) in cases {
        let (uc, sc, _) = ce.engine.step(&x, &up, &w);
        let (ub, sb, _) = be.step(&x, &up, &w);
        println!("u(k-1) {}: C {sc} {}, baked {sb} {}", up[0], uc[0], ub[0]);
        assert_eq!(sc, sb);
        assert_eq!(uc[0].to_bits(), ub[0].to_bits());
        assert!(uc[0].is_finite() && (-3.0..=2.0).contains(&uc[0]));
    }
}
