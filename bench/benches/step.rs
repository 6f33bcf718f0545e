//! Per-step time of the generated controllers along each example's closed loop.
//!
//! For every example in `examples/` (the four standard problems among them): the
//! generated C controller (`-O2`, through the `cc` crate) and the generated Rust
//! controller, stepping along the example's closed loop (warm start carried from step
//! to step as in the field); the reference engine (Clarabel, with its active-set
//! polish) solving the same parametric QP at the same states; and one dense pass over
//! the QP's θ-map and constraint matrix (`F θ`, `E θ + G z`, C at -O2) as a floor.
//! Criterion measures the mean step; the table (median and 99th percentile per step,
//! timed one step at a time, less the timer's own median cost) is printed at the end
//! and written to `$CARGO_TARGET_DIR/mpc-bench/table.md` with the QP data for
//! `bench/daqp_compare.py`.
//!
//! Run: `cargo bench -p mpc-bench -- --warm-up-time 1 --measurement-time 3`.

use std::fmt::Write as _;
use std::hint::black_box;
use std::path::PathBuf;
use std::time::{Duration, Instant};

use criterion::{Criterion, criterion_group, criterion_main};
use mpc_codegen::emit::{self, Langs};
use mpc_codegen::engine::baked::BakedEngine;
use mpc_codegen::engine::reference::ReferenceEngine;
use mpc_codegen::pipeline::{self, Compiled};
use mpc_codegen::sim::simulate;

struct Case {
    name: String,
    compiled: Compiled,
    xs: Vec<Vec<f64>>,
    windows: Vec<Vec<f64>>,
    thetas: Vec<nalgebra::DVector<f64>>,
    loop_worst_iter: u32,
}

fn cases() -> Vec<Case> {
    mpc_bench::CONTROLLERS
        .iter()
        .map(|(name, spec)| {
            let compiled = pipeline::compile_file(std::path::Path::new(spec)).expect("compiles");
            let pb = &compiled.problem;
            let mut eng = BakedEngine::from_qp(&compiled.qp, pb).expect("bakes");
            let trace = simulate(pb, pb.simulation.steps, &mut eng);
            let mut u_prev = pb.simulation.u_prev.clone();
            let (mut xs, mut windows, mut thetas) = (Vec::new(), Vec::new(), Vec::new());
            let mut worst = 0;
            for row in &trace.rows {
                let w = pb.reference_window(row.k);
                thetas.push(compiled.qp.theta(&row.x, &u_prev, &w));
                xs.push(row.x.iter().copied().collect());
                windows.push(w.iter().copied().collect());
                u_prev = row.u.clone();
                worst = worst.max(row.iterations);
            }
            Case {
                name: (*name).to_owned(),
                compiled,
                xs,
                windows,
                thetas,
                loop_worst_iter: worst,
            }
        })
        .collect()
}

/// Median cost of one `Instant::now()` pair.
fn timer_overhead() -> f64 {
    let mut v: Vec<f64> = (0..20_000)
        .map(|_| {
            let t = Instant::now();
            black_box(());
            t.elapsed().as_secs_f64()
        })
        .collect();
    v.sort_by(f64::total_cmp);
    v[v.len() / 2]
}

/// Per-step samples (seconds) of `step(k, reset)` over whole passes of the loop.
fn sample(
    steps: usize,
    budget: Duration,
    min_passes: usize,
    overhead: f64,
    mut step: impl FnMut(usize, bool),
) -> Vec<f64> {
    let mut out = Vec::new();
    let start = Instant::now();
    let mut passes = 0;
    while passes < min_passes || start.elapsed() < budget {
        for k in 0..steps {
            let t = Instant::now();
            step(k, k == 0);
            out.push((t.elapsed().as_secs_f64() - overhead).max(0.0));
        }
        passes += 1;
        if passes >= 2000 {
            break;
        }
    }
    out
}

fn stats(mut v: Vec<f64>) -> (f64, f64) {
    v.sort_by(f64::total_cmp);
    let q = |p: f64| v[((v.len() - 1) as f64 * p).round() as usize];
    (q(0.5), q(0.99))
}

fn us(x: f64) -> String {
    let u = x * 1e6;
    if u < 10.0 {
        format!("{u:.3}")
    } else if u < 1000.0 {
        format!("{u:.1}")
    } else {
        format!("{u:.0}")
    }
}

fn write_qp_json(dir: &std::path::Path, c: &Case) {
    let qp = &c.compiled.qp;
    let mat = |m: &nalgebra::DMatrix<f64>| -> String {
        let rows: Vec<String> = (0..m.nrows())
            .map(|i| {
                format!(
                    "[{}]",
                    (0..m.ncols())
                        .map(|j| format!("{:e}", m[(i, j)]))
                        .collect::<Vec<_>>()
                        .join(",")
                )
            })
            .collect();
        format!("[{}]", rows.join(","))
    };
    let vecs = |v: &nalgebra::DVector<f64>| {
        format!(
            "[{}]",
            v.iter()
                .map(|x| format!("{x:e}"))
                .collect::<Vec<_>>()
                .join(",")
        )
    };
    let thetas: Vec<String> = c.thetas.iter().map(vecs).collect();
    let text = format!(
        "{{\"name\":\"{}\",\"nz\":{},\"H\":{},\"f0\":{},\"F\":{},\"G\":{},\"w\":{},\"E\":{},\"G_eq\":{},\"w_eq\":{},\"E_eq\":{},\"m\":{},\"thetas\":[{}]}}",
        c.name,
        qp.nz,
        mat(&qp.h),
        vecs(&qp.f0),
        mat(&qp.f),
        mat(&qp.g),
        vecs(&qp.w),
        mat(&qp.e),
        mat(&qp.g_eq),
        vecs(&qp.w_eq),
        mat(&qp.e_eq),
        qp.m,
        thetas.join(",")
    );
    let _ = std::fs::write(dir.join(format!("{}.json", c.name)), text);
}

fn benches(cr: &mut Criterion) {
    let all = cases();
    let overhead = timer_overhead();
    let out_dir =
        PathBuf::from(std::env::var("CARGO_TARGET_DIR").unwrap_or_else(|_| "target".into()))
            .join("mpc-bench");
    let _ = std::fs::create_dir_all(&out_dir);
    let mut table = String::new();
    let _ = writeln!(
        table,
        "| problem | nz / rows | C median | C p99 | Rust median | Rust p99 | Clarabel median | dense pass | Clarabel / C | C / dense | max rel \\|u_C - u_ref\\| | worst iter (loop / sampled) | C text + const data (B) | workspace C / Rust (B) | generation (ms) |"
    );
    let _ = writeln!(
        table,
        "|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|"
    );
    for c in &all {
        let name = c.name.as_str();
        let steps = c.xs.len();
        let (nx, nu, _win, nz, nc, constrained) = dims(name);
        let (mut cc, dense) = mpc_bench::c_controller(name).expect("C controller");
        let (mut rc, rust_size) = mpc_bench::rust_controller(name).expect("Rust controller");
        let mut u = vec![0.0; nu];
        // Criterion: the mean step along the loop.
        let mut g = cr.benchmark_group(name);
        g.bench_function("c_step", |b| {
            b.iter_custom(|iters| {
                let t = Instant::now();
                for i in 0..iters as usize {
                    let k = i % steps;
                    if k == 0 {
                        cc.reset();
                    }
                    black_box(cc.step(&c.xs[k], &c.windows[k], &mut u));
                }
                t.elapsed()
            })
        });
        g.bench_function("rust_step", |b| {
            b.iter_custom(|iters| {
                let t = Instant::now();
                for i in 0..iters as usize {
                    let k = i % steps;
                    black_box(rc(&c.xs[k], &c.windows[k], &mut u, k == 0));
                }
                t.elapsed()
            })
        });
        let zbuf = vec![0.5; nz.max(1)];
        let mut dout = vec![0.0; nz + nc];
        g.bench_function("dense_pass", |b| {
            b.iter_custom(|iters| {
                let t = Instant::now();
                for i in 0..iters as usize {
                    let k = i % steps;
                    // SAFETY: theta has NTHETA values, z nz, out nz + nc.
                    black_box(unsafe {
                        dense(c.thetas[k].as_ptr(), zbuf.as_ptr(), dout.as_mut_ptr())
                    });
                }
                t.elapsed()
            })
        });
        g.finish();

        // The table: per-step samples.
        let budget = Duration::from_millis(400);
        let cs = sample(steps, budget, 3, overhead, |k, reset| {
            if reset {
                cc.reset();
            }
            black_box(cc.step(&c.xs[k], &c.windows[k], &mut u));
        });
        let rs = sample(steps, budget, 3, overhead, |k, reset| {
            black_box(rc(&c.xs[k], &c.windows[k], &mut u, reset));
        });
        let ds = sample(steps, budget, 3, overhead, |k, _| {
            // SAFETY: as above.
            black_box(unsafe { dense(c.thetas[k].as_ptr(), zbuf.as_ptr(), dout.as_mut_ptr()) });
        });
        // The reference engine at the same states, and the C inputs against it.
        let mut reference = ReferenceEngine::new(c.compiled.qp.clone()).expect("reference");
        let mut ref_t = Vec::new();
        let mut max_du = 0.0f64;
        cc.reset();
        let ref_steps = steps.min(if nz > 60 { 30 } else { 120 });
        for k in 0..steps {
            let st = cc.step(&c.xs[k], &c.windows[k], &mut u);
            if k < ref_steps {
                let t = Instant::now();
                let sol = reference.solve(&c.thetas[k]);
                ref_t.push(t.elapsed().as_secs_f64());
                if st == 0 && sol.status == 0 && constrained {
                    for (ui, ri) in u.iter().zip(sol.u.iter()) {
                        let d = (ui - ri).abs() / 1f64.max(ri.abs());
                        max_du = max_du.max(d);
                    }
                }
            }
        }
        let _ = nx;
        let (cm, cp) = stats(cs);
        let (rm, rp) = stats(rs);
        let (dm, _) = stats(ds);
        let (refm, _) = stats(ref_t);
        // Generation: spec → C and Rust text, in process (median of 3).
        let mut gens: Vec<f64> = (0..3)
            .map(|_| {
                let t = Instant::now();
                let compiled =
                    pipeline::compile_file(std::path::Path::new(spec_of(name))).expect("compiles");
                black_box(
                    emit::generate(
                        &compiled,
                        Langs {
                            rust: true,
                            c: true,
                        },
                    )
                    .expect("emits"),
                );
                t.elapsed().as_secs_f64()
            })
            .collect();
        gens.sort_by(f64::total_cmp);
        let sampled = mpc_codegen::report::worst_iterations(
            &c.compiled,
            mpc_codegen::report::WORST_ITERATION_SAMPLES,
            mpc_codegen::report::WORST_ITERATION_SEED,
        )
        .unwrap_or(0);
        let (text, data, _bss) = mpc_bench::C_SIZES
            .iter()
            .find(|s| s.0 == name)
            .map(|s| (s.1, s.2, s.3))
            .unwrap_or((0, 0, 0));
        let (cws, _, _) = c_ws(name, &mut cc);
        let rows = c.compiled.qp.n_ineq() + c.compiled.qp.n_eq();
        let _ = writeln!(
            table,
            "| {name} | {nz} / {rows} | {} | {} | {} | {} | {} | {} | {:.0}× | {:.2} | {:.1e} | {} / {} | {text} + {data} | {cws} / {rust_size} | {:.1} |",
            us(cm),
            us(cp),
            us(rm),
            us(rp),
            us(refm),
            us(dm),
            refm / cm.max(1e-12),
            cm / dm.max(1e-12),
            max_du,
            c.loop_worst_iter,
            sampled,
            gens[1] * 1e3,
        );
        write_qp_json(&out_dir, c);
    }
    let _ = writeln!(
        table,
        "\nTimes in µs per step (timer overhead {:.0} ns subtracted). Clarabel = the reference engine (Clarabel + active-set polish) at the first ≤ 120 (≤ 30 for nz > 60) loop states.",
        overhead * 1e9,
    );
    println!("\n{table}");
    let _ = std::fs::write(out_dir.join("table.md"), &table);
}

fn spec_of(name: &str) -> &'static str {
    mpc_bench::CONTROLLERS
        .iter()
        .find(|c| c.0 == name)
        .map(|c| c.1)
        .unwrap_or("")
}

fn dims(name: &str) -> (usize, usize, usize, usize, usize, bool) {
    mpc_bench::dims(name).unwrap_or((0, 0, 0, 0, 0, false))
}

fn c_ws(_name: &str, c: &mut mpc_bench::CController) -> (usize, (), ()) {
    (c.ws_bytes(), (), ())
}

criterion_group!(step, benches);
criterion_main!(step);
