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
//! With the cargo feature `osqp` (off by default: the `osqp` crate builds OSQP's C
//! sources with CMake), OSQP solves the same QP at the same closed-loop states too: set
//! up once per example, then per step q = f0 + F θ and the bounds are written and the
//! QP solved, warm-started from the previous step (eps_abs = eps_rel = 1e-4, polish
//! off). The table gains its median and p99 per step (update + solve, timed as the
//! others), the ratio to the C controller and the largest |u_OSQP - u_ref| of the
//! first move against the reference engine; without the feature those columns read —.
//!
//! Run: `cargo bench -p mpc-bench -- --warm-up-time 1 --measurement-time 3`, or with
//! OSQP (needs `cmake`):
//! `cargo bench -p mpc-bench --features osqp -- --warm-up-time 1 --measurement-time 3`.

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

/// OSQP on the same parametric QP: `P` = the upper triangle of H, `A = [G; G_eq]` with
/// `l = -∞` on the inequality rows and `l = u` on the equality rows, set up once;
/// every step writes `q = f0 + F θ` and `u = w + E θ` (and `w_eq + E_eq θ`) and solves,
/// warm-started from the previous step's solution (OSQP's own warm start).
///
/// The `osqp` crate is pinned to 0.6.3 (OSQP 0.6.3's C library, which `osqp-sys` builds
/// from the sources it ships, with CMake): osqp 1.0.1's CMake fetches QDLDL with git
/// at configure time, which fails on a machine without access to GitHub.
#[cfg(feature = "osqp")]
mod osqp_qp {
    use mpc_codegen::qp::ParametricQp;
    use nalgebra::{DMatrix, DVector};

    /// OSQP's infinity (`OSQP_INFTY`).
    const INF: f64 = 1e30;

    /// The outcome of one solve.
    #[derive(Debug, Clone, Copy, PartialEq, Eq)]
    pub enum Outcome {
        Solved,
        SolvedInaccurate,
        MaxIterations,
        /// Time limit, infeasible, non-convex.
        Failed,
    }

    pub struct Osqp {
        prob: osqp::Problem,
        f0: DVector<f64>,
        f: DMatrix<f64>,
        w: DVector<f64>,
        e: DMatrix<f64>,
        w_eq: DVector<f64>,
        e_eq: DMatrix<f64>,
        nc: usize,
        q: DVector<f64>,
        l: Vec<f64>,
        u: DVector<f64>,
        x0: Vec<f64>,
        y0: Vec<f64>,
        /// The first move of the last solve (m values; NaN when there is no solution).
        pub u0: Vec<f64>,
        /// OSQP's iteration count of the last solve.
        pub iterations: u32,
    }

    fn csc(m: &DMatrix<f64>) -> osqp::CscMatrix<'static> {
        // nalgebra stores column-major; exact zeros are left out.
        osqp::CscMatrix::from_column_iter(m.nrows(), m.ncols(), m.iter().copied())
    }

    impl Osqp {
        pub fn new(qp: &ParametricQp) -> Self {
            let (nz, nc, neq) = (qp.nz, qp.n_ineq(), qp.n_eq());
            let mut a = DMatrix::zeros(nc + neq, nz);
            a.view_mut((0, 0), (nc, nz)).copy_from(&qp.g);
            a.view_mut((nc, 0), (neq, nz)).copy_from(&qp.g_eq);
            let p = csc(&qp.h).into_upper_tri();
            // The bounds at θ = 0, replaced at every step.
            let mut l = vec![-INF; nc + neq];
            let u: Vec<f64> = qp.w.iter().chain(qp.w_eq.iter()).copied().collect();
            l[nc..].copy_from_slice(&u[nc..]);
            let settings = osqp::Settings::default()
                .eps_abs(1e-4)
                .eps_rel(1e-4)
                .polish(false)
                .warm_start(true)
                .verbose(false);
            let prob = osqp::Problem::new(p, qp.f0.as_slice(), csc(&a), &l, &u, &settings)
                .expect("OSQP setup");
            Osqp {
                prob,
                f0: qp.f0.clone(),
                f: qp.f.clone(),
                w: qp.w.clone(),
                e: qp.e.clone(),
                w_eq: qp.w_eq.clone(),
                e_eq: qp.e_eq.clone(),
                nc,
                q: DVector::zeros(nz),
                l,
                u: DVector::from_vec(u),
                x0: vec![0.0; nz],
                y0: vec![0.0; nc + neq],
                u0: vec![f64::NAN; qp.m],
                iterations: 0,
            }
        }

        /// Drops the warm start (x = 0, y = 0), as at the start of a loop pass; the
        /// adapted ρ and its factor are kept.
        pub fn reset(&mut self) {
            self.prob.warm_start(&self.x0, &self.y0);
        }

        /// Updates q, l, u for θ and solves.
        pub fn solve(&mut self, theta: &DVector<f64>) -> Outcome {
            let nc = self.nc;
            let neq = self.u.len() - nc;
            self.q.copy_from(&self.f0);
            self.q.gemv(1.0, &self.f, theta, 1.0);
            {
                let mut ui = self.u.rows_mut(0, nc);
                ui.copy_from(&self.w);
                ui.gemv(1.0, &self.e, theta, 1.0);
            }
            if neq > 0 {
                let mut ue = self.u.rows_mut(nc, neq);
                ue.copy_from(&self.w_eq);
                ue.gemv(1.0, &self.e_eq, theta, 1.0);
                self.l[nc..].copy_from_slice(&self.u.as_slice()[nc..]);
            }
            self.prob.update_lin_cost(self.q.as_slice());
            self.prob.update_bounds(&self.l, self.u.as_slice());
            let status = self.prob.solve();
            self.iterations = status.iter();
            let (outcome, sol) = match &status {
                osqp::Status::Solved(s) => (Outcome::Solved, Some(s.x())),
                osqp::Status::SolvedInaccurate(s) => (Outcome::SolvedInaccurate, Some(s.x())),
                osqp::Status::MaxIterationsReached(s) => (Outcome::MaxIterations, Some(s.x())),
                _ => (Outcome::Failed, None),
            };
            match sol {
                Some(x) => {
                    let m = self.u0.len();
                    self.u0.copy_from_slice(&x[..m]);
                }
                None => self.u0.fill(f64::NAN),
            }
            outcome
        }
    }
}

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
    let mut notes = String::new();
    let _ = writeln!(
        table,
        "| problem | nz / rows | C median | C p99 | Rust median | Rust p99 | Clarabel median | dense pass | Clarabel / C | OSQP median | OSQP p99 | OSQP / C | max \\|u_OSQP - u_ref\\| | C / dense | max rel \\|u_C - u_ref\\| | worst iter (loop / sampled) | C text + const data (B) | workspace C / Rust (B) | generation (ms) |"
    );
    let _ = writeln!(
        table,
        "|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|"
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
        let mut ref_u = Vec::new();
        let mut max_du = 0.0f64;
        cc.reset();
        let ref_steps = steps.min(if nz > 60 { 30 } else { 120 });
        for k in 0..steps {
            let st = cc.step(&c.xs[k], &c.windows[k], &mut u);
            if k < ref_steps {
                let t = Instant::now();
                let sol = reference.solve(&c.thetas[k]);
                ref_t.push(t.elapsed().as_secs_f64());
                ref_u.push((sol.status == 0).then(|| sol.u.clone()));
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
        let osqp_cols = osqp_columns(c, &ref_u, budget, overhead, cm, &mut notes);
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
            "| {name} | {nz} / {rows} | {} | {} | {} | {} | {} | {} | {:.0}× | {osqp_cols} | {:.2} | {:.1e} | {} / {} | {text} + {data} | {cws} / {rust_size} | {:.1} |",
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
    if cfg!(feature = "osqp") {
        let _ = writeln!(
            table,
            "\nOSQP = OSQP 0.6.3 (the `osqp` crate, its C library) on the same QP at every loop state: q and the bounds updated, then solved, warm-started from the previous step (reset to x = y = 0 at the start of each pass), eps_abs = eps_rel = 1e-4, polish off; max \\|u_OSQP - u_ref\\| is absolute, over the first move at the Clarabel states.\n"
        );
        table += &notes;
    }
    println!("\n{table}");
    let _ = std::fs::write(out_dir.join("table.md"), &table);
}

/// The OSQP cells of one row (median, p99, OSQP / C, max |u_OSQP - u_ref|) and a note
/// line on its iterations and any step it did not solve.
#[cfg(feature = "osqp")]
fn osqp_columns(
    c: &Case,
    ref_u: &[Option<nalgebra::DVector<f64>>],
    budget: Duration,
    overhead: f64,
    c_median: f64,
    notes: &mut String,
) -> String {
    use osqp_qp::{Osqp, Outcome};
    let steps = c.thetas.len();
    let mut eng = Osqp::new(&c.compiled.qp);
    let mut timed_unsolved = 0usize;
    let ts = sample(steps, budget, 3, overhead, |k, reset| {
        if reset {
            eng.reset();
        }
        if black_box(eng.solve(&c.thetas[k])) != Outcome::Solved {
            timed_unsolved += 1;
        }
    });
    let timed_solves = ts.len();
    let (m, p) = stats(ts);
    // One pass of a fresh instance: the first move against the reference engine at
    // the states it solved (every step OSQP returned a point for, solved or not).
    let mut eng = Osqp::new(&c.compiled.qp);
    let (mut max_du, mut worst_iter, mut iters) = (0.0f64, 0u32, Vec::new());
    let mut unsolved: Vec<String> = Vec::new();
    for (k, theta) in c.thetas.iter().enumerate() {
        let outcome = eng.solve(theta);
        worst_iter = worst_iter.max(eng.iterations);
        iters.push(eng.iterations as f64);
        if outcome != Outcome::Solved {
            unsolved.push(format!("k={k} {outcome:?}"));
        }
        if let Some(Some(r)) = ref_u.get(k) {
            for (a, b) in eng.u0.iter().zip(r.iter()) {
                let d = (a - b).abs();
                max_du = if d.is_nan() {
                    f64::INFINITY
                } else {
                    max_du.max(d)
                };
            }
        }
    }
    let compared = ref_u.iter().filter(|r| r.is_some()).count();
    let (med_iter, _) = stats(iters);
    let _ = writeln!(
        notes,
        "- OSQP {}: iterations median {med_iter:.0} / max {worst_iter} along one fresh pass of {steps} steps; inputs compared at {compared} states; not solved: {} of {steps} in that pass{}, {timed_unsolved} of {timed_solves} timed solves.",
        c.name,
        unsolved.len(),
        if unsolved.is_empty() {
            String::new()
        } else {
            format!(" ({})", unsolved.join(", "))
        },
    );
    format!(
        "{} | {} | {:.0}× | {:.1e}",
        us(m),
        us(p),
        m / c_median.max(1e-12),
        max_du
    )
}

#[cfg(not(feature = "osqp"))]
fn osqp_columns(
    _c: &Case,
    _ref_u: &[Option<nalgebra::DVector<f64>>],
    _budget: Duration,
    _overhead: f64,
    _c_median: f64,
    _notes: &mut String,
) -> String {
    "— | — | — | —".into()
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
