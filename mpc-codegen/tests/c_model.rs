//! Issue 17, item 5: the C output carries the controller's model, as the Rust module
//! does with `MODEL_A`..`MODEL_D`: `<NAME>_MODEL_A`..`<NAME>_MODEL_D` (with measured
//! disturbances `_MODEL_BV`, `_MODEL_DV`; with an estimator `_EST_BD`, `_EST_CD`,
//! `_EST_L`), declared in the header with lengths in its dimension macros.
//!
//! A C program linked with the generated `.c` prints every array and simulates the
//! plant with them; the values must be bit for bit those of `mpc-gen check --json`
//! (A_d, B_d, the estimator's Bd, Cd, L) and of the validated problem (C, D, Bv, Dv),
//! rounded to the controller's scalar type, and the C simulation must equal the same
//! recursion computed here from `check --json`'s A_d and B_d.

use std::path::{Path, PathBuf};
use std::process::Command;

use mpc_codegen::engine::compiled::{have_tool, optional_tool};
use mpc_codegen::problem::{Problem, Scalar};
use nalgebra::DMatrix;
use serde_json::Value;

const STEPS: usize = 25;

fn examples() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../examples")
}

/// A fresh scratch folder.
fn scratch(label: &str) -> PathBuf {
    let dir = std::env::temp_dir().join(format!("mpc-gen-c-model-{label}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).expect("scratch folder");
    dir
}

/// `mpc-gen check --json` on a spec file.
fn check_json(spec: &Path) -> Value {
    let out = Command::new(env!("CARGO_BIN_EXE_mpc-gen"))
        .args(["check", "--json"])
        .arg(spec)
        .output()
        .expect("mpc-gen runs");
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    serde_json::from_slice(&out.stdout).expect("JSON")
}

fn json_rows(v: &Value) -> Vec<f64> {
    v.as_array()
        .expect("a matrix")
        .iter()
        .flat_map(|row| {
            row.as_array()
                .expect("a row")
                .iter()
                .map(|x| x.as_f64().expect("a number"))
                .collect::<Vec<_>>()
        })
        .collect()
}

fn row_major(m: &DMatrix<f64>) -> Vec<f64> {
    (0..m.nrows())
        .flat_map(|i| (0..m.ncols()).map(move |j| m[(i, j)]))
        .collect()
}

/// A value rounded to the controller's scalar, as f64.
fn round(x: f64, s: Scalar) -> f64 {
    match s {
        Scalar::F64 => x,
        Scalar::F32 => f64::from(x as f32),
    }
}

/// The C driver: prints each model array (`<field> <len> v...`) and a simulation of
/// the plant with inputs and measured disturbances that are exact in any scalar type.
fn driver(p: &Problem, fields: &[&str]) -> String {
    let (name, up) = (p.name.as_str(), p.name.to_uppercase());
    let nv = p.measured.as_ref().map_or(0, |m| m.bv.ncols());
    let mut s = format!(
        "#include <stdio.h>\n#include \"{name}.h\"\n\
         static void show(const char *f, const {name}_real *a, size_t n)\n{{\n    \
         size_t i;\n    printf(\"%s %u\", f, (unsigned)n);\n    \
         for (i = 0; i < n; i++) printf(\" %.17g\", (double)a[i]);\n    printf(\"\\n\");\n}}\n\
         int main(void)\n{{\n    {name}_real x[{up}_NX], xn[{up}_NX], u[{up}_NU], y[{up}_NY];\n    \
         int i, j, k;\n"
    );
    if nv > 0 {
        s += &format!("    {name}_real v[{nv}];\n");
    }
    for f in fields {
        s += &format!("    show(\"{f}\", {up}_{f}, sizeof {up}_{f} / sizeof {up}_{f}[0]);\n");
    }
    s += &format!(
        "    for (i = 0; i < {up}_NX; i++) x[i] = ({name}_real)(i + 1) * ({name}_real)0.5;\n    \
         for (k = 0; k < {STEPS}; k++) {{\n        \
         for (j = 0; j < {up}_NU; j++) u[j] = ({name}_real)((k + j) % 7 - 3) * ({name}_real)0.25;\n        \
         for (i = 0; i < {up}_NY; i++) {{\n            {name}_real s = 0;\n            \
         for (j = 0; j < {up}_NX; j++) s += {up}_MODEL_C[i * {up}_NX + j] * x[j];\n            \
         for (j = 0; j < {up}_NU; j++) s += {up}_MODEL_D[i * {up}_NU + j] * u[j];\n"
    );
    if nv > 0 {
        s += &format!(
            "            for (j = 0; j < {nv}; j++) v[j] = ({name}_real)((k + j) % 3) * ({name}_real)0.5;\n            \
             for (j = 0; j < {nv}; j++) s += {up}_MODEL_DV[i * {nv} + j] * v[j];\n"
        );
    }
    s += &format!(
        "            y[i] = s;\n        }}\n        \
         for (i = 0; i < {up}_NX; i++) {{\n            {name}_real s = 0;\n            \
         for (j = 0; j < {up}_NX; j++) s += {up}_MODEL_A[i * {up}_NX + j] * x[j];\n            \
         for (j = 0; j < {up}_NU; j++) s += {up}_MODEL_B[i * {up}_NU + j] * u[j];\n"
    );
    if nv > 0 {
        s += &format!(
            "            for (j = 0; j < {nv}; j++) s += {up}_MODEL_BV[i * {nv} + j] * v[j];\n"
        );
    }
    s += &format!(
        "            xn[i] = s;\n        }}\n        \
         show(\"y\", y, {up}_NY);\n        \
         for (i = 0; i < {up}_NX; i++) x[i] = xn[i];\n        show(\"x\", x, {up}_NX);\n    }}\n    \
         return 0;\n}}\n"
    );
    s
}

/// The same recursion in the scalar type (every product and sum rounded to it, in
/// the C program's order).
fn simulate(p: &Problem, a: &[f64], b: &[f64], s: Scalar) -> Vec<(Vec<f64>, Vec<f64>)> {
    let (nx, nu, ny) = (p.a.nrows(), p.b.ncols(), p.c.nrows());
    let r = |x: f64| round(x, s);
    let (c, d) = (row_major(&p.c), row_major(&p.d));
    let (bv, dv, nv) = match &p.measured {
        Some(m) => (row_major(&m.bv), row_major(&m.dv), m.bv.ncols()),
        None => (Vec::new(), Vec::new(), 0),
    };
    let (a, b): (Vec<f64>, Vec<f64>) = (
        a.iter().map(|&v| r(v)).collect(),
        b.iter().map(|&v| r(v)).collect(),
    );
    let (c, d, bv, dv): (Vec<f64>, Vec<f64>, Vec<f64>, Vec<f64>) = (
        c.iter().map(|&v| r(v)).collect(),
        d.iter().map(|&v| r(v)).collect(),
        bv.iter().map(|&v| r(v)).collect(),
        dv.iter().map(|&v| r(v)).collect(),
    );
    let mut x: Vec<f64> = (0..nx).map(|i| r((i + 1) as f64 * 0.5)).collect();
    let mut out = Vec::new();
    for k in 0..STEPS {
        let u: Vec<f64> = (0..nu)
            .map(|j| ((k + j) % 7) as f64 * 0.25 - 0.75)
            .collect();
        let v: Vec<f64> = (0..nv).map(|j| ((k + j) % 3) as f64 * 0.5).collect();
        let dot = |m: &[f64], w: &[f64], row: usize, init: f64| {
            let n = w.len();
            (0..n).fold(init, |acc, j| r(acc + r(m[row * n + j] * w[j])))
        };
        let y: Vec<f64> = (0..ny)
            .map(|i| dot(&dv, &v, i, dot(&d, &u, i, dot(&c, &x, i, 0.0))))
            .collect();
        x = (0..nx)
            .map(|i| dot(&bv, &v, i, dot(&b, &u, i, dot(&a, &x, i, 0.0))))
            .collect();
        out.push((y, x.clone()));
    }
    out
}

fn run(spec: &Path, scalar: Scalar) {
    let text = std::fs::read_to_string(spec).expect("spec");
    let compiled = mpc_codegen::pipeline::compile_bytes(text.as_bytes()).expect("compiles");
    let mut p = compiled.problem.clone();
    p.codegen.scalar = scalar;
    let baked = mpc_codegen::bake::bake(&compiled.qp, &p).expect("bakes");
    let (h, c) = mpc_codegen::emit::c::emit(&p, &baked).expect("emits C");
    let json = check_json(spec);
    // What each array must hold (f64 values, rounded to the scalar below).
    let mut want: Vec<(&str, Vec<f64>)> = vec![
        ("MODEL_A", json_rows(&json["A_d"])),
        ("MODEL_B", json_rows(&json["B_d"])),
        ("MODEL_C", row_major(&p.c)),
        ("MODEL_D", row_major(&p.d)),
    ];
    if let Some(m) = &p.measured {
        want.push(("MODEL_BV", row_major(&m.bv)));
        want.push(("MODEL_DV", row_major(&m.dv)));
    }
    if p.estimator.is_some() {
        let e = &json["estimator"];
        want.push(("EST_BD", json_rows(&e["Bd"])));
        want.push(("EST_CD", json_rows(&e["Cd"])));
        want.push(("EST_L", json_rows(&e["L"])));
    }
    let up = p.name.to_uppercase();
    for (f, _) in &want {
        // Declared under the lower-case prefix (`<name>_model_a`, `<name>_model_l` for
        // EST_L), named by the documented macro `<NAME>_MODEL_A`, `<NAME>_EST_L`.
        let word = f
            .rsplit_once('_')
            .map_or(*f, |(_, w)| w)
            .to_ascii_lowercase();
        let sym = format!("{}_model_{word}", p.name);
        assert!(
            h.contains(&format!("extern const {}_real {sym}[", p.name))
                && h.contains(&format!("#define {up}_{f} {sym}\n")),
            "{}: the header does not declare {sym} and name it {up}_{f}",
            p.name
        );
    }
    let fields: Vec<&str> = want.iter().map(|(f, _)| *f).collect();
    let dir = scratch(&format!("{}-{scalar:?}", p.name));
    std::fs::write(dir.join(format!("{}.h", p.name)), &h).expect("write");
    std::fs::write(dir.join(format!("{}.c", p.name)), &c).expect("write");
    std::fs::write(dir.join("main.c"), driver(&p, &fields)).expect("write");
    let exe = dir.join("main");
    let out = Command::new("cc")
        .args([
            "-std=c99",
            "-O1",
            "-ffp-contract=off",
            "-Wall",
            "-Wextra",
            "-pedantic",
            "-Werror",
            "-I",
        ])
        .arg(&dir)
        .arg(dir.join("main.c"))
        .arg(dir.join(format!("{}.c", p.name)))
        .arg("-o")
        .arg(&exe)
        .output()
        .expect("cc runs");
    assert!(
        out.status.success(),
        "{}: {}",
        p.name,
        String::from_utf8_lossy(&out.stderr)
    );
    let run = Command::new(&exe).output().expect("runs");
    assert!(run.status.success());
    let stdout = String::from_utf8_lossy(&run.stdout).into_owned();
    let mut lines = stdout.lines();
    let parse = |line: &str| -> (String, Vec<f64>) {
        let mut it = line.split(' ');
        let f = it.next().expect("field").to_owned();
        let n: usize = it.next().expect("len").parse().expect("len");
        let v: Vec<f64> = it.map(|t| t.parse().expect("number")).collect();
        assert_eq!(v.len(), n, "{line}");
        (f, v)
    };
    for (f, values) in &want {
        let (got_f, got) = parse(lines.next().expect("an array line"));
        assert_eq!(&got_f, f);
        let want: Vec<u64> = values.iter().map(|&v| round(v, scalar).to_bits()).collect();
        let got: Vec<u64> = got.iter().map(|v| v.to_bits()).collect();
        assert_eq!(got, want, "{} {scalar:?}: {up}_{f}", p.name);
    }
    let sim = simulate(&p, &want[0].1, &want[1].1, scalar);
    for (k, (y, x)) in sim.iter().enumerate() {
        let (fy, gy) = parse(lines.next().expect("y"));
        let (fx, gx) = parse(lines.next().expect("x"));
        assert_eq!((fy.as_str(), fx.as_str()), ("y", "x"));
        let bits = |v: &[f64]| v.iter().map(|x| x.to_bits()).collect::<Vec<_>>();
        assert_eq!(bits(&gy), bits(y), "{} {scalar:?}: y({k})", p.name);
        assert_eq!(bits(&gx), bits(x), "{} {scalar:?}: x({})", p.name, k + 1);
    }
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn the_c_model_arrays_are_the_discretised_model() {
    if !optional_tool(have_tool("cc"), "cc", "the C model arrays' program") {
        return;
    }
    // Continuous (zero-order hold), f64 and f32; an estimator; measured disturbances.
    run(&examples().join("speed_tracking.yaml"), Scalar::F64);
    run(&examples().join("speed_tracking.yaml"), Scalar::F32);
    run(&examples().join("servo_load.yaml"), Scalar::F64);
    run(&examples().join("room_feedforward.yaml"), Scalar::F32);
}
