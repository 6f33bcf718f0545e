//! The emitted C under valgrind on every example, and two different controllers run
//! concurrently on four threads (two workspaces each) with results identical, bit
//! for bit, to a sequential run. Skips with a message when valgrind or a C compiler
//! is missing (`.ci/run` installs them).

use std::fmt::Write as _;
use std::path::{Path, PathBuf};
use std::process::Command;

use mpc_codegen::emit::{self, Langs};
use mpc_codegen::engine::compiled::optional_tool;
use mpc_codegen::pipeline::{self, Compiled};

use crate::common;
use crate::reuse;
use common::examples;

fn have(tool: &str) -> bool {
    Command::new(tool)
        .arg("--version")
        .output()
        .is_ok_and(|o| o.status.success())
}

fn tmp(label: &str) -> PathBuf {
    let p = std::env::temp_dir().join(format!("mpc-gen-{label}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&p);
    std::fs::create_dir_all(&p).expect("temp dir");
    p
}

fn c_array(name: &str, v: impl Iterator<Item = f64>) -> String {
    let body: Vec<String> = v.map(|x| format!("{x:?}")).collect();
    format!(
        "static const double {name}[] = {{{}}};\n",
        if body.is_empty() {
            "0.0".into()
        } else {
            body.join(", ")
        }
    )
}

/// A closed-loop function `run_<name>(steps, out)` in C: x(0) = simulation.x0, the
/// spec's reference, the plant of the spec; writes every u into `out`.
fn loop_fn(c: &Compiled) -> String {
    let p = &c.problem;
    let (n, m, name, up) = (p.nx(), p.nu(), &p.name, p.name.to_uppercase());
    let flat = |a: &nalgebra::DMatrix<f64>| -> Vec<f64> {
        (0..a.nrows())
            .flat_map(|i| (0..a.ncols()).map(move |j| a[(i, j)]))
            .collect()
    };
    let mut s = String::new();
    s.push_str(&c_array(
        &format!("{name}_pa"),
        flat(&p.simulation.plant_a).into_iter(),
    ));
    s.push_str(&c_array(
        &format!("{name}_pb"),
        flat(&p.simulation.plant_b).into_iter(),
    ));
    s.push_str(&c_array(
        &format!("{name}_x0"),
        p.simulation.x0.iter().copied(),
    ));
    s.push_str(&c_array(&format!("{name}_cy"), flat(&p.c).into_iter()));
    // With an estimator the step reads y = C x (REFERENCE §5); measured disturbances stay 0.
    let meas = if p.estimator.is_some() {
        format!(
            "for (i = 0; i < {up}_NY; ++i) {{ double acc = 0.0; for (j = 0; j < {n}; ++j) acc += {name}_cy[i * {n} + j] * xd[j]; y[i] = ({name}_real)acc; }}\n        (void){name}_step(&ws, y, r, u);"
        )
    } else {
        format!("(void){name}_step(&ws, x, r, u);")
    };
    let _ = write!(
        s,
        r#"
static void run_{name}(unsigned long steps, double *out)
{{
    {name}_workspace ws;
    {name}_real x[{up}_NX], y[{up}_NY], r[{up}_WINDOW], u[{up}_NU];
    double xd[{n}], xn[{n}];
    unsigned long k;
    int i, j;
    {name}_init(&ws);
    (void)y;
    for (i = 0; i < {n}; ++i) xd[i] = {name}_x0[i];
    for (k = 0; k < steps; ++k) {{
        for (i = 0; i < {n}; ++i) x[i] = ({name}_real)xd[i];
        {name}_reference(k, r);
        {meas}
        for (i = 0; i < {m}; ++i) out[k * {m} + (unsigned long)i] = (double)u[i];
        for (i = 0; i < {n}; ++i) {{
            double acc = 0.0;
            for (j = 0; j < {n}; ++j) acc += {name}_pa[i * {n} + j] * xd[j];
            for (j = 0; j < {m}; ++j) acc += {name}_pb[i * {m} + j] * (double)u[j];
            xn[i] = acc;
        }}
        for (i = 0; i < {n}; ++i) xd[i] = xn[i];
    }}
}}
"#
    );
    s
}

fn generate(c: &Compiled, dir: &Path) {
    let files = emit::generate(
        c,
        Langs {
            rust: false,
            c: true,
        },
    )
    .expect("emits");
    for f in files {
        std::fs::write(dir.join(&f.name), f.contents).expect("write");
    }
}

#[test]
fn emitted_c_runs_clean_under_valgrind_on_every_example() {
    if !optional_tool(have("valgrind"), "valgrind", "Debian: valgrind")
        || !optional_tool(have("cc"), "cc", "a C compiler")
    {
        return;
    }
    let dir = tmp("valgrind");
    // The examples are independent (each writes and builds files of its own name in
    // `dir`): valgrind's slow runs go side by side on the machine's cores.
    let results = reuse::par_map(&examples(), |spec| {
        let c = pipeline::compile_file(spec).expect("example compiles");
        generate(&c, &dir);
        let name = &c.problem.name;
        let steps = c.problem.simulation.steps.min(60);
        let m = c.problem.nu();
        let src = format!(
            "#include <stdio.h>\n#include \"{name}.h\"\n{}\nint main(void)\n{{\n    static double out[{}];\n    run_{name}({steps}UL, out);\n    printf(\"%.17g\\n\", out[{}]);\n    return 0;\n}}\n",
            loop_fn(&c),
            steps * m,
            steps * m - 1
        );
        let main = dir.join(format!("vg_{name}.c"));
        std::fs::write(&main, src).expect("write");
        let exe = dir.join(format!("vg_{name}"));
        let build = Command::new("cc")
            .args(["-std=c99", "-O1", "-g", "-I"])
            .arg(&dir)
            .arg(&main)
            .arg(dir.join(format!("{name}.c")))
            .arg("-o")
            .arg(&exe)
            .output()
            .expect("cc runs");
        if !build.status.success() {
            return Err(format!(
                "{name}: build failed: {}",
                String::from_utf8_lossy(&build.stderr)
            ));
        }
        let run = Command::new("valgrind")
            .args([
                "--error-exitcode=1",
                "--leak-check=full",
                "--errors-for-leak-kinds=all",
                "-q",
            ])
            .arg(&exe)
            .output()
            .expect("valgrind runs");
        if !run.status.success() {
            Err(format!(
                "{name}: valgrind: {}",
                String::from_utf8_lossy(&run.stderr)
            ))
        } else {
            Ok(format!("{name}: valgrind clean over {steps} steps"))
        }
    });
    let _ = std::fs::remove_dir_all(&dir);
    let mut failures = Vec::new();
    for r in results {
        match r {
            Ok(line) => println!("{line}"),
            Err(e) => failures.push(e),
        }
    }
    assert!(failures.is_empty(), "{}", failures.join("\n"));
}

#[test]
fn two_controllers_on_four_threads_match_a_sequential_run() {
    if !optional_tool(have("cc"), "cc", "a C compiler") {
        return;
    }
    let dir = tmp("threads");
    let specs = ["dc_servo.yaml", "afti16.yaml"];
    let compiled: Vec<Compiled> = specs
        .iter()
        .map(|s| {
            pipeline::compile_file(
                &Path::new(env!("CARGO_MANIFEST_DIR"))
                    .join("../examples")
                    .join(s),
            )
            .expect("compiles")
        })
        .collect();
    let mut src = String::from("#include <pthread.h>\n#include <stdio.h>\n#include <string.h>\n");
    for c in &compiled {
        generate(c, &dir);
        let _ = writeln!(src, "#include \"{}.h\"", c.problem.name);
    }
    for c in &compiled {
        src.push_str(&loop_fn(c));
    }
    let steps = 150usize;
    let (a, b) = (&compiled[0].problem, &compiled[1].problem);
    let _ = write!(
        src,
        r#"
#define STEPS {steps}UL
static double seq_a[STEPS * {ma}], seq_b[STEPS * {mb}];
static double par[4][STEPS * 4];
static void *job(void *arg)
{{
    int t = *(int *)arg;
    if (t % 2 == 0) run_{na}(STEPS, par[t]); else run_{nb}(STEPS, par[t]);
    return NULL;
}}
int main(void)
{{
    pthread_t th[4];
    int ids[4] = {{0, 1, 2, 3}}, t;
    run_{na}(STEPS, seq_a);
    run_{nb}(STEPS, seq_b);
    for (t = 0; t < 4; ++t) if (pthread_create(&th[t], NULL, job, &ids[t]) != 0) return 3;
    for (t = 0; t < 4; ++t) pthread_join(th[t], NULL);
    for (t = 0; t < 4; ++t) {{
        const double *want = t % 2 == 0 ? seq_a : seq_b;
        size_t len = STEPS * (t % 2 == 0 ? {ma} : {mb}) * sizeof(double);
        if (memcmp(par[t], want, len) != 0) {{ printf("thread %d differs\n", t); return 1; }}
    }}
    printf("identical\n");
    return 0;
}}
"#,
        ma = a.nu(),
        mb = b.nu(),
        na = a.name,
        nb = b.name
    );
    assert!(a.nu() <= 4 && b.nu() <= 4);
    let main = dir.join("threads.c");
    std::fs::write(&main, src).expect("write");
    let exe = dir.join("threads");
    let mut cmd = Command::new("cc");
    cmd.args(["-std=c99", "-O2", "-pthread", "-I"])
        .arg(&dir)
        .arg(&main);
    for c in &compiled {
        cmd.arg(dir.join(format!("{}.c", c.problem.name)));
    }
    let build = cmd.arg("-o").arg(&exe).output().expect("cc runs");
    assert!(
        build.status.success(),
        "{}",
        String::from_utf8_lossy(&build.stderr)
    );
    let run = Command::new(&exe).output().expect("runs");
    let _ = std::fs::remove_dir_all(&dir);
    assert!(
        run.status.success(),
        "{}",
        String::from_utf8_lossy(&run.stdout)
    );
    assert_eq!(String::from_utf8_lossy(&run.stdout).trim(), "identical");
}
