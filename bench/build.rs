//! Generates every example's controller (Rust and C) with the mpc-codegen library,
//! compiles the C with `-O2` through the `cc` crate (one static library per
//! controller, plus a dense reference pass over the same QP's matrices), and writes
//! `controllers.rs` (the Rust modules and the C bindings) and `sizes.rs` (the `size`
//! figures of each controller's object file) into OUT_DIR.
//!
//! For each example with an estimator it also builds two twins for the bench's
//! estimator-cost table: `<name>_gx`, the same generated C and Rust with the step's one
//! call of the filter cut out (the step is handed θ's state part [x̂; d̂; v], and the
//! filter alone is exported as well), and `<name>_noest`, the spec without its
//! `estimator` block. A twin that cannot be made (the generated text changed) is left
//! out with a cargo warning; the bench's row then says so.
//!
//! With the feature `daqp`, it also compiles DAQP's C sources (`-O2`) from the
//! directory in the environment variable `DAQP_SRC` (its `include/` and `src/`, as
//! `bench/fetch_daqp.sh` extracts them from the PyPI sdist), with the bench's wrapper
//! `daqp_shim.c`.

use std::fmt::Write as _;
use std::path::{Path, PathBuf};
use std::process::Command;

use mpc_codegen::emit::{self, Langs};

fn c_array(name: &str, v: &[f64]) -> String {
    let body: Vec<String> = v.iter().map(|x| format!("{x:e}")).collect();
    format!(
        "static const double {name}[{}] = {{{}}};\n",
        v.len().max(1),
        if body.is_empty() {
            "0".into()
        } else {
            body.join(",")
        }
    )
}

fn row_major(m: &nalgebra::DMatrix<f64>) -> Vec<f64> {
    (0..m.nrows())
        .flat_map(|i| (0..m.ncols()).map(move |j| m[(i, j)]))
        .collect()
}

/// text, data, bss of an object file by `size` (zeros when it is not there).
fn size_of(obj: &Path) -> (u64, u64, u64) {
    let out = Command::new("size").arg(obj).output();
    let Ok(out) = out else { return (0, 0, 0) };
    let text = String::from_utf8_lossy(&out.stdout);
    let Some(line) = text.lines().nth(1) else {
        return (0, 0, 0);
    };
    let f: Vec<u64> = line
        .split_whitespace()
        .take(3)
        .filter_map(|t| t.parse().ok())
        .collect();
    if f.len() == 3 {
        (f[0], f[1], f[2])
    } else {
        (0, 0, 0)
    }
}

/// DAQP's C files. api.c refers to the branch-and-bound, hierarchical, AVI,
/// proximal-point, presolve and equality-elimination code, so all of them link in.
const DAQP_FILES: &[&str] = &[
    "api.c",
    "daqp.c",
    "auxiliary.c",
    "factorization.c",
    "utils.c",
    "bnb.c",
    "hierarchical.c",
    "avi.c",
    "daqp_prox.c",
    "presolve.c",
    "eq_elim.c",
];

/// Compiles DAQP (from `DAQP_SRC`) and the wrapper into the static library `mpcb_daqp`.
fn build_daqp(manifest: &Path) {
    println!("cargo:rerun-if-env-changed=DAQP_SRC");
    let shim = manifest.join("daqp_shim.c");
    println!("cargo:rerun-if-changed={}", shim.display());
    let fetch = "sh bench/fetch_daqp.sh [DIR]";
    let dir = match std::env::var_os("DAQP_SRC") {
        Some(d) if !d.is_empty() => PathBuf::from(d),
        _ => panic!(
            "feature `daqp`: set DAQP_SRC to the directory with DAQP 0.11.0's include/ and src/ \
             (fetch them with `{fetch}`, which prints the export line)"
        ),
    };
    if !dir.is_dir() {
        panic!(
            "feature `daqp`: DAQP_SRC={} is not a directory (fetch DAQP 0.11.0's sources with `{fetch}`)",
            dir.display()
        );
    }
    let missing: Vec<String> = DAQP_FILES
        .iter()
        .map(|f| dir.join("src").join(f))
        .chain(std::iter::once(dir.join("include").join("api.h")))
        .filter(|p| !p.is_file())
        .map(|p| p.display().to_string())
        .collect();
    if !missing.is_empty() {
        panic!(
            "feature `daqp`: DAQP_SRC={} lacks {} (fetch DAQP 0.11.0's sources with `{fetch}`)",
            dir.display(),
            missing.join(", ")
        );
    }
    let mut b = cc::Build::new();
    for f in DAQP_FILES {
        let p = dir.join("src").join(f);
        println!("cargo:rerun-if-changed={}", p.display());
        b.file(p);
    }
    b.file(&shim)
        .include(dir.join("include"))
        .opt_level(2)
        .warnings(false)
        .compile("mpcb_daqp");
}

/// The bench's C wrapper of a controller `sym`: `<sym>_ws_size` and `<sym>_bench_step`,
/// whose measurement argument is the controller's own (x, or y with an estimator)
/// followed by v (given to `_set_measured` first).
fn step_helper(sym: &str) -> String {
    let upper = sym.to_uppercase();
    format!(
        "#include <stddef.h>\n#include \"{sym}.h\"\nsize_t {sym}_ws_size(void);\n\
         size_t {sym}_ws_size(void) {{ return sizeof({sym}_workspace); }}\n\
         #if {upper}_HAS_ESTIMATOR\n#define MEAS {upper}_NY\n#else\n#define MEAS {upper}_NX\n#endif\n\
         int {sym}_bench_step({sym}_workspace *ws, const double *xv, const double *r, double *u);\n\
         int {sym}_bench_step({sym}_workspace *ws, const double *xv, const double *r, double *u)\n{{\n\
         #if {upper}_NV > 0\n    {sym}_set_measured(ws, xv + MEAS);\n#endif\n    return {sym}_step(ws, xv, r, u);\n}}\n"
    )
}

/// The wrapper of the estimator twin `gx` (see [`given_state_c`]): `<gx>_bench_step`
/// hands θ's state part [x̂; d̂; v] to the step as it is; `<gx>_bench_filter` runs the
/// filter alone for y followed by v (the same signature, u[0] receives x̂_0).
fn given_state_helper(gx: &str) -> String {
    let upper = gx.to_uppercase();
    format!(
        "#include <stddef.h>\n#include \"{gx}.h\"\nsize_t {gx}_ws_size(void);\n\
         size_t {gx}_ws_size(void) {{ return sizeof({gx}_workspace); }}\n\
         {gx}_real {gx}_filter_only({gx}_workspace *ws, const {gx}_real *y);\n\
         int {gx}_bench_step({gx}_workspace *ws, const double *xv, const double *r, double *u);\n\
         int {gx}_bench_step({gx}_workspace *ws, const double *xv, const double *r, double *u)\n{{\n    \
         return {gx}_step(ws, xv, r, u);\n}}\n\
         int {gx}_bench_filter({gx}_workspace *ws, const double *yv, const double *r, double *u);\n\
         int {gx}_bench_filter({gx}_workspace *ws, const double *yv, const double *r, double *u)\n{{\n    \
         (void)r;\n#if {upper}_NV > 0\n    {gx}_set_measured(ws, yv + {upper}_NY);\n#endif\n    \
         u[0] = {gx}_filter_only(ws, yv);\n    return 0;\n}}\n"
    )
}

/// `text` with `from` replaced by `to` where it starts an identifier (not preceded by a
/// letter, digit or `_`), so that a short controller name does not hit other words.
fn prefix_rename(text: &str, from: &str, to: &str) -> String {
    let mut out = String::with_capacity(text.len() + text.len() / 8);
    let mut rest = text;
    let mut prev: Option<char> = None;
    while let Some(i) = rest.find(from) {
        let before = rest[..i].chars().next_back().or(prev);
        out += &rest[..i];
        if before.is_some_and(|c| c.is_ascii_alphanumeric() || c == '_') {
            out += from;
        } else {
            out += to;
        }
        prev = from.chars().next_back();
        rest = &rest[i + from.len()..];
    }
    out + rest
}

/// The estimator twin of `name` in C: the generated `<name>.c` and `<name>.h` with every
/// `<name>_` / `<NAME>_` identifier renamed `<name>_gx_` / `<NAME>_GX_`, and the step's
/// one call of the filter (`xq = ... <name>_state_part(ws, x);`) replaced by `xq = x`, so
/// that the step is handed θ's state part [x̂; d̂; v] and solves the very same QP with
/// the very same code; the filter alone is exported as `<name>_gx_filter_only`. An
/// error when the generated text does not hold that call exactly once.
fn given_state_c(name: &str, c: &str, h: &str) -> Result<(String, String), String> {
    let gx = format!("{name}_gx");
    let (up, gup) = (name.to_uppercase(), gx.to_uppercase());
    let rename = |t: &str| {
        let t = prefix_rename(t, &format!("{name}_"), &format!("{gx}_"));
        prefix_rename(&t, &format!("{up}_"), &format!("{gup}_"))
            .replace(&format!("\"{name}.h\""), &format!("\"{gx}.h\""))
    };
    let (c, h) = (rename(c), rename(h));
    let call = format!("xq = (x == NULL || r == NULL) ? NULL : {gx}_state_part(ws, x);");
    if c.matches(&call).count() != 1 {
        return Err(format!(
            "{name}.c: the step's call of the filter `{call}` (after renaming) is not there exactly once"
        ));
    }
    let mut c = c.replace(
        &call,
        "xq = x; /* mpc-bench twin: x is the state part [x^; d^; v]; the filter does not run */",
    );
    write!(
        c,
        "\n/* mpc-bench twin: the filter alone (its update for y, the copy of [x^; d^; v] into ws->xs). */\n\
         {gx}_real {gx}_filter_only({gx}_workspace *ws, const {gx}_real *y);\n\
         {gx}_real {gx}_filter_only({gx}_workspace *ws, const {gx}_real *y)\n{{\n    \
         return {gx}_state_part(ws, y)[0];\n}}\n"
    )
    .expect("write");
    Ok((c, h))
}

/// The estimator twin of `name` in Rust (module `<name>_gx`): the generated module with
/// `step` taking θ's state part (`&[Real; NS]`) in place of y and the filter call cut
/// out, plus `filter_only(y)`, the filter alone. An error when the text does not hold
/// the expected pieces exactly once.
fn given_state_rust(name: &str, text: &str) -> Result<String, String> {
    let sig = "meas: &[Real; NY], r: &[Real; WINDOW]) -> ([Real; NU], i32) {";
    let call = "self.state_part(meas);";
    let read = "let xs = self.xs;";
    for piece in [sig, call, read] {
        if text.matches(piece).count() != 1 {
            return Err(format!("{name}.rs: `{piece}` is not there exactly once"));
        }
    }
    let body = text
        .replace(
            sig,
            "meas: &[Real; NS], r: &[Real; WINDOW]) -> ([Real; NU], i32) {",
        )
        .replace(call, "")
        .replace(read, "let xs = *meas;");
    Ok(format!(
        "pub mod {name}_gx {{\n{body}\n\
         impl Controller {{\n    \
         /// mpc-bench twin: the filter alone (its update for y, the copy of [x̂; d̂; v]).\n    \
         pub fn filter_only(&mut self, y: &[Real; NY]) -> Real {{\n        \
         self.state_part(y);\n        self.xs[0]\n    }}\n}}\n}}\n"
    ))
}

/// The spec text without its top-level `estimator` block and with the name `<name>_noest`
/// (None when it has no such block).
fn without_estimator(text: &str, name: &str) -> Option<String> {
    let mut out = String::new();
    let (mut skipping, mut found) = (false, false);
    for line in text.lines() {
        let top = !line.trim().is_empty() && !line.starts_with([' ', '\t', '#']);
        if top {
            skipping = line.starts_with("estimator:");
            found |= skipping;
        }
        if skipping {
            continue;
        }
        if line.starts_with("name:") {
            writeln!(out, "name: {name}_noest").expect("write");
        } else {
            out += line;
            out += "\n";
        }
    }
    found.then_some(out)
}

/// Compiles a controller's C (`-O2`) into `mpcc_<lib>` and its bench helper into
/// `mpcb_<lib>`; the object's (text, data, bss) when `sizes`.
fn compile_c(out: &Path, csrc: &Path, helper: &Path, lib: &str, sizes: bool) -> (u64, u64, u64) {
    let mut b = cc::Build::new();
    b.file(csrc)
        .include(out)
        .opt_level(2)
        .flag_if_supported("-std=c99");
    let size = if sizes {
        let objs = b.clone().compile_intermediates();
        objs.first().map(|o| size_of(o)).unwrap_or((0, 0, 0))
    } else {
        (0, 0, 0)
    };
    b.compile(&format!("mpcc_{lib}"));
    cc::Build::new()
        .file(helper)
        .include(out)
        .opt_level(2)
        .compile(&format!("mpcb_{lib}"));
    size
}

/// The Rust bindings module `<sym>_c` of a C controller (with the dense pass and DIMS
/// for an example, with the filter for an estimator twin).
fn c_bindings(sym: &str, dense: bool, filter: bool, dims: Option<String>) -> String {
    let mut s = format!(
        "/// The C controller `{sym}` (bindings).\npub mod {sym}_c {{\n    unsafe extern \"C\" {{\n        \
         pub fn {sym}_init(ws: *mut u8);\n        \
         #[link_name = \"{sym}_bench_step\"]\n        pub fn {sym}_step(ws: *mut u8, x: *const f64, r: *const f64, u: *mut f64) -> i32;\n        \
         pub fn {sym}_ws_size() -> usize;\n"
    );
    if dense {
        writeln!(
            s,
            "        pub fn {sym}_dense_pass(theta: *const f64, z: *const f64, out: *mut f64) -> f64;"
        )
        .expect("write");
    }
    if filter {
        writeln!(
            s,
            "        pub fn {sym}_bench_filter(ws: *mut u8, y: *const f64, r: *const f64, u: *mut f64) -> i32;"
        )
        .expect("write");
    }
    s += "    }\n";
    if let Some(d) = dims {
        write!(
            s,
            "    /// the measurement and v, NU, window, nz, nc, constrained.\n    pub const DIMS: (usize, usize, usize, usize, usize, bool) = {d};\n"
        )
        .expect("write");
    }
    s += "}\n";
    s
}

/// A match arm building a `crate::CController` `c` from `<sym>_c` with the step `step`,
/// returning `Some(ret)`.
fn c_arm(key: &str, sym: &str, step: &str, ret: &str) -> String {
    format!(
        "        \"{key}\" => {{\n            let size = unsafe {{ {sym}_c::{sym}_ws_size() }};\n            \
         let mut c = crate::CController {{ ws: vec![0u64; size / 8 + 1], size, init: {sym}_c::{sym}_init, step: {sym}_c::{step} }};\n            \
         c.reset();\n            Some({ret})\n        }}\n"
    )
}

/// A match arm of a Rust controller closure `(meas, r, u, reset) -> status` of module
/// `module`: `meas` holds `meas_len` values (a const expression in the module) then v
/// when `set_v`; `body` computes the status from `c`, `xa` and `ra`.
fn rust_arm(
    key: &str,
    module: &str,
    meas_len: &str,
    set_v: bool,
    body: &str,
    size: bool,
) -> String {
    let set_v = if set_v {
        format!(
            "let mut va = [0.0; {module}::NV]; va.copy_from_slice(&x[MEAS..]); c.set_measured(&va);"
        )
    } else {
        String::new()
    };
    let ret = if size {
        format!("Some((Box::new(f), core::mem::size_of::<{module}::Controller>()))")
    } else {
        "Some(Box::new(f))".into()
    };
    format!(
        "        \"{key}\" => {{\n            let mut c = {module}::Controller::new();\n            \
         let f = move |x: &[f64], r: &[f64], u: &mut [f64], reset: bool| -> i32 {{\n                \
         if reset {{ c = {module}::Controller::new(); }}\n                \
         const MEAS: usize = {meas_len};\n                \
         let mut xa = [0.0; MEAS]; xa.copy_from_slice(&x[..MEAS]);\n                \
         {set_v}\n                \
         let mut ra = [0.0; {module}::WINDOW]; ra.copy_from_slice(r);\n                \
         {body}\n            }};\n            {ret}\n        }}\n"
    )
}

const RUST_STEP: &str =
    "let (uu, s) = c.step(&xa, &ra);\n                u.copy_from_slice(&uu);\n                s";

fn main() {
    let manifest = PathBuf::from(std::env::var("CARGO_MANIFEST_DIR").expect("manifest dir"));
    if std::env::var_os("CARGO_FEATURE_DAQP").is_some() {
        build_daqp(&manifest);
    }
    let out = PathBuf::from(std::env::var("OUT_DIR").expect("OUT_DIR"));
    let examples = manifest.join("../examples");
    println!("cargo:rerun-if-changed={}", examples.display());
    let mut specs: Vec<PathBuf> = std::fs::read_dir(&examples)
        .expect("examples/")
        .filter_map(|e| e.ok().map(|e| e.path()))
        .filter(|p| p.extension().is_some_and(|x| x == "yaml"))
        .collect();
    specs.sort();
    // `MPC_BENCH_SPECS=DIR`: the specs in DIR too (for example the twins that
    // bench/tracking.sh writes: a tracking controller and its `terminal: invariant` twin).
    println!("cargo:rerun-if-env-changed=MPC_BENCH_SPECS");
    if let Some(dir) = std::env::var_os("MPC_BENCH_SPECS").filter(|d| !d.is_empty()) {
        let dir = PathBuf::from(dir);
        println!("cargo:rerun-if-changed={}", dir.display());
        let mut extra: Vec<PathBuf> = std::fs::read_dir(&dir)
            .expect("MPC_BENCH_SPECS names a folder")
            .filter_map(|e| e.ok().map(|e| e.path()))
            .filter(|p| p.extension().is_some_and(|x| x == "yaml"))
            .collect();
        extra.sort();
        specs.extend(extra);
    }
    let mut rs = String::new();
    let mut sizes = String::from(
        "/// (name, text, data, bss) of each controller's C object file (-O2).\npub const C_SIZES: &[(&str, u64, u64, u64)] = &[\n",
    );
    let mut list = String::from(
        "/// The controllers: name and spec path.\npub const CONTROLLERS: &[(&str, &str)] = &[\n",
    );
    // The dispatch functions' match arms.
    let (mut c_arms, mut rust_arms, mut dim_arms) = (String::new(), String::new(), String::new());
    let (mut c_twin_arms, mut rust_twin_arms) = (String::new(), String::new());
    for spec in &specs {
        println!("cargo:rerun-if-changed={}", spec.display());
        let compiled = mpc_codegen::pipeline::compile_file(spec).expect("example compiles");
        // A spec's data files (trajectory.file) are part of its controller.
        for f in &compiled.problem.data_files {
            println!("cargo:rerun-if-changed={}", f.path.display());
        }
        let name = compiled.problem.name.clone();
        let has_est = compiled.problem.estimator.is_some();
        let files = emit::generate(
            &compiled,
            Langs {
                rust: true,
                c: true,
            },
        )
        .expect("emits");
        for f in &files {
            std::fs::write(out.join(&f.name), &f.contents).expect("write");
        }
        let text_of = |ext: &str| {
            files
                .iter()
                .find(|f| f.name == format!("{name}.{ext}"))
                .map(|f| f.contents.clone())
                .expect("emitted file")
        };
        let qp = &compiled.qp;
        let constrained = qp.n_ineq() + qp.n_eq() > 0;
        // The dense pass: F θ, E θ and G z with the QP's own (uncondensed-free) matrices.
        let mut dense = String::new();
        dense += &c_array("dp_f", &row_major(&qp.f));
        dense += &c_array("dp_e", &row_major(&qp.e));
        dense += &c_array("dp_g", &row_major(&qp.g));
        let (nz, nt, nc) = (qp.nz, qp.ntheta, qp.n_ineq());
        write!(
            dense,
            "double {name}_dense_pass(const double *theta, const double *z, double *out);\n\
             double {name}_dense_pass(const double *theta, const double *z, double *out)\n{{\n    \
             int i, j; double acc = 0.0;\n    \
             for (i = 0; i < {nz}; ++i) {{ double s = 0.0; for (j = 0; j < {nt}; ++j) s += dp_f[i * {nt} + j] * theta[j]; out[i] = s; acc += s; }}\n    \
             for (i = 0; i < {nc}; ++i) {{ double s = 0.0; for (j = 0; j < {nt}; ++j) s += dp_e[i * {nt} + j] * theta[j]; \
             for (j = 0; j < {nz}; ++j) s += dp_g[i * {nz} + j] * z[j]; out[{nz} + i] = s; acc += s; }}\n    \
             return acc;\n}}\n"
        )
        .expect("write");
        let helper = out.join(format!("{name}_bench.c"));
        std::fs::write(&helper, step_helper(&name) + &dense).expect("write");
        let module = format!("pub mod {name} {{\n{}}}\n", text_of("rs"));
        std::fs::write(out.join(format!("{name}_mod.rs")), module).expect("write");
        let (t, d, bss) = compile_c(&out, &out.join(format!("{name}.c")), &helper, &name, true);
        writeln!(sizes, "    (\"{name}\", {t}, {d}, {bss}),").expect("write");
        writeln!(list, "    (\"{name}\", \"{}\"),", spec.display()).expect("write");
        // The step's first argument: the measurement (x, or y with an estimator) then v.
        let nx = if has_est { qp.p } else { qp.n } + qp.nv;
        let win = qp.ntheta - qp.n_state() - qp.m;
        writeln!(
            rs,
            "include!(concat!(env!(\"OUT_DIR\"), \"/{name}_mod.rs\"));"
        )
        .expect("write");
        rs += &c_bindings(
            &name,
            true,
            false,
            Some(format!(
                "({nx}, {}, {win}, {nz}, {nc}, {constrained})",
                qp.m
            )),
        );
        c_arms += &c_arm(
            &name,
            &name,
            &format!("{name}_step"),
            &format!("(c, {name}_c::{name}_dense_pass as crate::DensePass)"),
        );
        let meas = format!("if {name}::HAS_ESTIMATOR {{ {name}::NY }} else {{ {name}::NX }}");
        rust_arms += &rust_arm(&name, &name, &meas, qp.nv > 0, RUST_STEP, true);
        writeln!(dim_arms, "        \"{name}\" => Some({name}_c::DIMS),").expect("write");
        if !has_est {
            continue;
        }
        // The estimator's twins (see the bench's "Estimator cost" table).
        // 1. `<name>_gx`: the same code handed θ's state part, and the filter alone.
        let gx = format!("{name}_gx");
        match given_state_c(&name, &text_of("c"), &text_of("h"))
            .and_then(|ch| given_state_rust(&name, &text_of("rs")).map(|r| (ch, r)))
        {
            Ok(((c, h), module)) => {
                std::fs::write(out.join(format!("{gx}.c")), c).expect("write");
                std::fs::write(out.join(format!("{gx}.h")), h).expect("write");
                std::fs::write(out.join(format!("{gx}_mod.rs")), module).expect("write");
                let helper = out.join(format!("{gx}_bench.c"));
                std::fs::write(&helper, given_state_helper(&gx)).expect("write");
                compile_c(&out, &out.join(format!("{gx}.c")), &helper, &gx, false);
                writeln!(
                    rs,
                    "include!(concat!(env!(\"OUT_DIR\"), \"/{gx}_mod.rs\"));"
                )
                .expect("write");
                rs += &c_bindings(&gx, false, true, None);
                c_twin_arms += &c_arm(&gx, &gx, &format!("{gx}_step"), "c");
                c_twin_arms += &c_arm(
                    &format!("{gx}_filter"),
                    &gx,
                    &format!("{gx}_bench_filter"),
                    "c",
                );
                rust_twin_arms +=
                    &rust_arm(&gx, &gx, &format!("{gx}::NS"), false, RUST_STEP, false);
                rust_twin_arms += &rust_arm(
                    &format!("{gx}_filter"),
                    &gx,
                    &format!("{gx}::NY"),
                    qp.nv > 0,
                    "let _ = ra;\n                u[0] = c.filter_only(&xa);\n                0",
                    false,
                );
            }
            Err(e) => println!("cargo:warning=mpc-bench: no given-state twin of {name}: {e}"),
        }
        // 2. `<name>_noest`: the spec without its `estimator` block, given x (then v).
        let noest = format!("{name}_noest");
        let twin = std::fs::read_to_string(spec)
            .ok()
            .and_then(|t| without_estimator(&t, &name))
            .ok_or_else(|| "no top-level `estimator:` block".to_string())
            .and_then(|t| {
                mpc_codegen::pipeline::compile_bytes(t.as_bytes()).map_err(|e| e.to_string())
            })
            .and_then(|c| {
                emit::generate(
                    &c,
                    Langs {
                        rust: true,
                        c: true,
                    },
                )
                .map_err(|e| e.to_string())
                .map(|f| (c.qp.nv, f))
            });
        match twin {
            Ok((nv, files)) => {
                for f in &files {
                    if f.name.ends_with(".rs") {
                        let module = format!("pub mod {noest} {{\n{}}}\n", f.contents);
                        std::fs::write(out.join(format!("{noest}_mod.rs")), module).expect("write");
                    } else {
                        std::fs::write(out.join(&f.name), &f.contents).expect("write");
                    }
                }
                let helper = out.join(format!("{noest}_bench.c"));
                std::fs::write(&helper, step_helper(&noest)).expect("write");
                compile_c(
                    &out,
                    &out.join(format!("{noest}.c")),
                    &helper,
                    &noest,
                    false,
                );
                writeln!(
                    rs,
                    "include!(concat!(env!(\"OUT_DIR\"), \"/{noest}_mod.rs\"));"
                )
                .expect("write");
                rs += &c_bindings(&noest, false, false, None);
                c_twin_arms += &c_arm(&noest, &noest, &format!("{noest}_step"), "c");
                rust_twin_arms += &rust_arm(
                    &noest,
                    &noest,
                    &format!("{noest}::NX"),
                    nv > 0,
                    RUST_STEP,
                    false,
                );
            }
            Err(e) => {
                println!("cargo:warning=mpc-bench: no twin of {name} without its estimator: {e}")
            }
        }
    }
    write!(
        rs,
        "/// The C controller and dense pass of `name`.\npub fn c_controller(name: &str) -> Option<(crate::CController, crate::DensePass)> {{\n    match name {{\n{c_arms}        _ => None,\n    }}\n}}\n\
         /// A Rust controller step `(x, r, u, reset) -> status` and its size in bytes.\npub fn rust_controller(name: &str) -> Option<(Box<dyn FnMut(&[f64], &[f64], &mut [f64], bool) -> i32>, usize)> {{\n    match name {{\n{rust_arms}        _ => None,\n    }}\n}}\n\
         /// (NX, NU, window, nz, nc, constrained) of `name`.\npub fn dims(name: &str) -> Option<(usize, usize, usize, usize, usize, bool)> {{\n    match name {{\n{dim_arms}        _ => None,\n    }}\n}}\n\
         /// The twins of an example `<name>` with an estimator, in C: `<name>_gx` (the same\n\
         /// generated code with the filter cut out, stepping on θ's state part [x̂; d̂; v]),\n\
         /// `<name>_gx_filter` (the filter alone, on y then v; u[0] receives x̂_0) and\n\
         /// `<name>_noest` (the spec without `estimator`, stepping on x then v).\n\
         pub fn c_twin(key: &str) -> Option<crate::CController> {{\n    match key {{\n{c_twin_arms}        _ => None,\n    }}\n}}\n\
         /// The same twins in Rust, as closures like [`rust_controller`]'s.\n\
         pub fn rust_twin(key: &str) -> Option<Box<dyn FnMut(&[f64], &[f64], &mut [f64], bool) -> i32>> {{\n    match key {{\n{rust_twin_arms}        _ => None,\n    }}\n}}\n"
    )
    .expect("write");
    sizes += "];\n";
    list += "];\n";
    std::fs::write(out.join("controllers.rs"), rs).expect("write");
    std::fs::write(out.join("sizes.rs"), sizes + &list).expect("write");
}
