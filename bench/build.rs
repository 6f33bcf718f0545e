//! Generates every example's controller (Rust and C) with the mpc-codegen library,
//! compiles the C with `-O2` through the `cc` crate (one static library per
//! controller, plus a dense reference pass over the same QP's matrices), and writes
//! `controllers.rs` (the Rust modules and the C bindings) and `sizes.rs` (the `size`
//! figures of each controller's object file) into OUT_DIR.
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
    let mut rs = String::new();
    let mut sizes = String::from(
        "/// (name, text, data, bss) of each controller's C object file (-O2).\npub const C_SIZES: &[(&str, u64, u64, u64)] = &[\n",
    );
    let mut list = String::from(
        "/// The controllers: name and spec path.\npub const CONTROLLERS: &[(&str, &str)] = &[\n",
    );
    // Controller names in spec order, for the dispatch functions below.
    let mut names: Vec<String> = Vec::with_capacity(specs.len());
    let mut nvs: Vec<usize> = Vec::with_capacity(specs.len());
    for spec in &specs {
        println!("cargo:rerun-if-changed={}", spec.display());
        let compiled = mpc_codegen::pipeline::compile_file(spec).expect("example compiles");
        let name = compiled.problem.name.clone();
        names.push(name.clone());
        nvs.push(compiled.problem.nv());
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
        let qp = &compiled.qp;
        let constrained = qp.n_ineq() + qp.n_eq() > 0;
        // The dense pass: F θ, E θ and G z with the QP's own (uncondensed-free) matrices.
        let mut dense = String::from("#include <stddef.h>\n");
        dense += &c_array("dp_f", &row_major(&qp.f));
        dense += &c_array("dp_e", &row_major(&qp.e));
        dense += &c_array("dp_g", &row_major(&qp.g));
        let (nz, nt, nc) = (qp.nz, qp.ntheta, qp.n_ineq());
        write!(
            dense,
            "double {name}_dense_pass(const double *theta, const double *z, double *out)\n{{\n    \
             int i, j; double acc = 0.0;\n    \
             for (i = 0; i < {nz}; ++i) {{ double s = 0.0; for (j = 0; j < {nt}; ++j) s += dp_f[i * {nt} + j] * theta[j]; out[i] = s; acc += s; }}\n    \
             for (i = 0; i < {nc}; ++i) {{ double s = 0.0; for (j = 0; j < {nt}; ++j) s += dp_e[i * {nt} + j] * theta[j]; \
             for (j = 0; j < {nz}; ++j) s += dp_g[i * {nz} + j] * z[j]; out[{nz} + i] = s; acc += s; }}\n    \
             return acc;\n}}\n\
             size_t {name}_ws_size(void);\n"
        )
        .expect("write");
        let helper = out.join(format!("{name}_bench.c"));
        // The bench's step: the measurement (x, or y with an estimator) followed by v
        // (measured disturbances, given to _set_measured first).
        let upper = name.to_uppercase();
        std::fs::write(
            &helper,
            format!(
                "{dense}#include \"{name}.h\"\nsize_t {name}_ws_size(void) {{ return sizeof({name}_workspace); }}\n\
                 #if {upper}_HAS_ESTIMATOR\n#define MEAS {upper}_NY\n#else\n#define MEAS {upper}_NX\n#endif\n\
                 int {name}_bench_step({name}_workspace *ws, const double *xv, const double *r, double *u)\n{{\n\
                 #if {upper}_NV > 0\n    {name}_set_measured(ws, xv + MEAS);\n#endif\n    return {name}_step(ws, xv, r, u);\n}}\n"
            ),
        )
        .expect("write");
        let (_, module) = mpc_codegen::build::rust_module(spec).expect("rust module");
        std::fs::write(out.join(format!("{name}_mod.rs")), module).expect("write");
        let csrc = out.join(format!("{name}.c"));
        let mut b = cc::Build::new();
        b.file(&csrc)
            .include(&out)
            .opt_level(2)
            .flag_if_supported("-std=c99");
        let objs = b.clone().compile_intermediates();
        let (t, d, bss) = objs.first().map(|o| size_of(o)).unwrap_or((0, 0, 0));
        b.compile(&format!("mpcc_{name}"));
        cc::Build::new()
            .file(&helper)
            .include(&out)
            .opt_level(2)
            .compile(&format!("mpcb_{name}"));
        writeln!(sizes, "    (\"{name}\", {t}, {d}, {bss}),").expect("write");
        writeln!(list, "    (\"{name}\", \"{}\"),", spec.display()).expect("write");
        // The step's first argument: the measurement (x, or y with an estimator) then v.
        let nx = if compiled.problem.estimator.is_some() {
            qp.p
        } else {
            qp.n
        } + qp.nv;
        let nu = qp.m;
        let win = qp.ntheta - qp.n_state() - qp.m;
        write!(
            rs,
            "include!(concat!(env!(\"OUT_DIR\"), \"/{name}_mod.rs\"));\n\
             /// The C controller `{name}` (bindings).\npub mod {name}_c {{\n    \
             unsafe extern \"C\" {{\n        \
             pub fn {name}_init(ws: *mut u8);\n        \
             #[link_name = \"{name}_bench_step\"]\n        pub fn {name}_step(ws: *mut u8, x: *const f64, r: *const f64, u: *mut f64) -> i32;\n        \
             pub fn {name}_ws_size() -> usize;\n        \
             pub fn {name}_dense_pass(theta: *const f64, z: *const f64, out: *mut f64) -> f64;\n    }}\n    \
             /// the measurement and v, NU, window, nz, nc, constrained.\n    pub const DIMS: (usize, usize, usize, usize, usize, bool) = ({nx}, {nu}, {win}, {nz}, {nc}, {constrained});\n}}\n"
        )
        .expect("write");
    }
    rs += "/// The C controller and dense pass of `name`.\npub fn c_controller(name: &str) -> Option<(crate::CController, crate::DensePass)> {\n    match name {\n";
    for n in &names {
        write!(
            rs,
            "        \"{n}\" => {{\n            let size = unsafe {{ {n}_c::{n}_ws_size() }};\n            \
             let mut c = crate::CController {{ ws: vec![0u64; size / 8 + 1], size, init: {n}_c::{n}_init, step: {n}_c::{n}_step }};\n            \
             c.reset();\n            Some((c, {n}_c::{n}_dense_pass as crate::DensePass))\n        }}\n"
        )
        .expect("write");
    }
    rs += "        _ => None,\n    }\n}\n";
    rs += "/// A Rust controller step `(x, r, u, reset) -> status` and its size in bytes.\npub fn rust_controller(name: &str) -> Option<(Box<dyn FnMut(&[f64], &[f64], &mut [f64], bool) -> i32>, usize)> {\n    match name {\n";
    for (n, nv) in names.iter().zip(nvs.iter()) {
        let set_v = if *nv > 0 {
            format!("let mut va = [0.0; {n}::NV]; va.copy_from_slice(&x[MEAS..]); c.set_measured(&va);")
        } else {
            String::new()
        };
        write!(
            rs,
            "        \"{n}\" => {{\n            let mut c = {n}::Controller::new();\n            \
             let f = move |x: &[f64], r: &[f64], u: &mut [f64], reset: bool| -> i32 {{\n                \
             if reset {{ c = {n}::Controller::new(); }}\n                \
             const MEAS: usize = if {n}::HAS_ESTIMATOR {{ {n}::NY }} else {{ {n}::NX }};\n                \
             let mut xa = [0.0; MEAS]; xa.copy_from_slice(&x[..MEAS]);\n                \
             {set_v}\n                \
             let mut ra = [0.0; {n}::WINDOW]; ra.copy_from_slice(r);\n                \
             let (uu, s) = c.step(&xa, &ra);\n                u.copy_from_slice(&uu);\n                s\n            }};\n            \
             Some((Box::new(f), core::mem::size_of::<{n}::Controller>()))\n        }}\n"
        )
        .expect("write");
    }
    rs += "        _ => None,\n    }\n}\n";
    rs += "/// (NX, NU, window, nz, nc, constrained) of `name`.\npub fn dims(name: &str) -> Option<(usize, usize, usize, usize, usize, bool)> {\n    match name {\n";
    for n in &names {
        writeln!(rs, "        \"{n}\" => Some({n}_c::DIMS),").expect("write");
    }
    rs += "        _ => None,\n    }\n}\n";
    sizes += "];\n";
    list += "];\n";
    std::fs::write(out.join("controllers.rs"), rs).expect("write");
    std::fs::write(out.join("sizes.rs"), sizes + &list).expect("write");
}
