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
//! and written to `$CARGO_TARGET_DIR/mpc-bench/table.md`, with each loop's QP data as
//! JSON beside it (for trying other solvers outside the suite).
//!
//! With the cargo feature `osqp` (off by default: the `osqp` crate builds OSQP's C
//! sources with CMake), OSQP solves the same QP at the same closed-loop states too: set
//! up once per example, then per step q = f0 + F θ and the bounds are written and the
//! QP solved, warm-started from the previous step (eps_abs = eps_rel = 1e-4, polish
//! off). The table gains its median and p99 per step (update + solve, timed as the
//! others), the ratio to the C controller and the largest |u_OSQP - u_ref| of the
//! first move against the reference engine; without the feature those columns read —.
//!
//! With the cargo feature `daqp` (off by default; DAQP 0.11.0's C sources are not in
//! the repository: `bench/fetch_daqp.sh` downloads the PyPI sdist with pip, checks its
//! sha256 and extracts them, and build.rs compiles them at -O2 from `DAQP_SRC`), DAQP
//! solves the same QP at the same closed-loop states in its field form: the rows of G
//! that are ± a unit vector on z are its simple bounds, ± row pairs (G_j = -G_i) are
//! merged into two-sided rows, single rows get blower = -DAQP_INF, equality rows are
//! DAQP equalities. Set up once per example (default settings); per step f = f0 + F θ
//! and the bounds are computed outside the timed region and the time is DAQP's update
//! of the linear term and bounds (`daqp_update_ldp` with the v and d masks only, the
//! factor of H kept) plus its solve, warm-started from the previous step's working set
//! (dropped at the start of each pass). The table gains its median and p99, the ratios
//! C / DAQP of both, and the largest |u_DAQP - u_ref|; the notes give its row counts,
//! iterations and any exit flag other than optimal. Without the feature those columns
//! read —.
//!
//! After the main table, for every example with an estimator (REFERENCE §5), the estimator's
//! cost: the C and Rust steps on y against the same generated code handed θ's state
//! part (build.rs's twin `<name>_gx`: the same QP and kernel, the filter cut out), the
//! filter alone, and the spec without `estimator` given x̂, all along the example's
//! closed loop in interleaved passes (see `ESTIMATOR_NOTE`).
//!
//! `MPC_BENCH_EXAMPLES=a,b` restricts the examples (and criterion's benchmarks with
//! them) to those named.
//!
//! Run: `cargo bench -p mpc-bench -- --warm-up-time 1 --measurement-time 3`, or with
//! OSQP (needs `cmake`):
//! `cargo bench -p mpc-bench --features osqp -- --warm-up-time 1 --measurement-time 3`,
//! or with OSQP and DAQP:
//!
//! ```text
//! sh bench/fetch_daqp.sh            # into $CARGO_TARGET_DIR/daqp-0.11.0 (or a DIR argument)
//! export DAQP_SRC=$CARGO_TARGET_DIR/daqp-0.11.0
//! cargo bench -p mpc-bench --features osqp,daqp -- --warm-up-time 1 --measurement-time 3
//! ```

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

/// DAQP on the same parametric QP, in its field form: the rows of G that are ± a unit
/// vector on z become DAQP's simple bounds (one upper and one lower row per variable;
/// the variables with one are ordered first, as DAQP bounds x_0..x_{ms-1}), each other
/// row i is paired with a row j with G_j = -G_i exactly into one two-sided row
/// (bupper = w_i + E_i θ, blower = -(w_j + E_j θ)), the rows left single get
/// blower = -DAQP_INF, and the equality rows (w_eq + E_eq θ on both sides) are
/// DAQP's equality rows (sense DAQP_ACTIVE | DAQP_IMMUTABLE). Set up once with
/// DAQP's default settings; per step the caller writes f = f0 + F θ and the bounds,
/// then DAQP updates v and d only (the factor of H and M are kept) and solves from the
/// working set of the previous step.
#[cfg(feature = "daqp")]
mod daqp_qp {
    use std::collections::HashMap;

    use mpc_bench::daqp::{self, Daqp};
    use mpc_codegen::qp::ParametricQp;
    use nalgebra::{DMatrix, DVector};

    /// Where a DAQP bound comes from: `w_i + E_i θ`, its negation, or none (±DAQP_INF).
    #[derive(Clone, Copy)]
    enum Src {
        Row(usize),
        NegRow(usize),
        Eq(usize),
        Inf,
    }

    /// The counts of the field form.
    #[derive(Clone, Copy, Debug, Default)]
    pub struct Counts {
        /// Simple bounds (ms).
        pub simple: usize,
        /// Of those, with both sides.
        pub simple_two_sided: usize,
        /// General rows (m - ms).
        pub general: usize,
        /// Of those, two-sided (± pairs), single, equality.
        pub two_sided: usize,
        pub single: usize,
        pub equality: usize,
        /// Unit-vector rows beyond the first per variable and side (kept as general rows).
        pub extra_unit: usize,
    }

    pub struct DaqpQp {
        pub solver: Daqp,
        pub counts: Counts,
        /// DAQP variable i is z[perm[i]].
        perm: Vec<usize>,
        upper: Vec<Src>,
        lower: Vec<Src>,
        f0: DVector<f64>,
        f: DMatrix<f64>,
        w: DVector<f64>,
        e: DMatrix<f64>,
        w_eq: DVector<f64>,
        e_eq: DMatrix<f64>,
        lin: DVector<f64>,
        rhs: DVector<f64>,
        rhs_eq: DVector<f64>,
        inf: f64,
    }

    /// The row as a key that compares exactly (-0 as +0).
    fn key(g: &DMatrix<f64>, i: usize, sign: f64) -> Vec<u64> {
        g.row(i)
            .iter()
            .map(|x| (sign * x + 0.0).to_bits())
            .collect()
    }

    /// The variable k and sign when row i of g is ± e_k'.
    fn unit(g: &DMatrix<f64>, i: usize) -> Option<(usize, bool)> {
        let mut hit = None;
        for (k, &x) in g.row(i).iter().enumerate() {
            if x != 0.0 {
                if hit.is_some() || x.abs() != 1.0 {
                    return None;
                }
                hit = Some((k, x > 0.0));
            }
        }
        hit
    }

    impl DaqpQp {
        pub fn new(qp: &ParametricQp) -> Result<Self, i32> {
            let (nz, nc, neq) = (qp.nz, qp.n_ineq(), qp.n_eq());
            let inf = daqp::inf();
            // Simple bounds: the first +e_k row is the upper bound of z_k, the first -e_k
            // row its lower bound.
            let mut up_of = vec![None; nz];
            let mut lo_of = vec![None; nz];
            let mut general: Vec<usize> = Vec::new();
            let mut extra_unit = 0;
            for i in 0..nc {
                match unit(&qp.g, i) {
                    Some((k, true)) if up_of[k].is_none() => up_of[k] = Some(i),
                    Some((k, false)) if lo_of[k].is_none() => lo_of[k] = Some(i),
                    Some(_) => {
                        extra_unit += 1;
                        general.push(i);
                    }
                    None => general.push(i),
                }
            }
            let bounded: Vec<usize> = (0..nz)
                .filter(|&k| up_of[k].is_some() || lo_of[k].is_some())
                .collect();
            let perm: Vec<usize> = bounded
                .iter()
                .copied()
                .chain((0..nz).filter(|&k| up_of[k].is_none() && lo_of[k].is_none()))
                .collect();
            let ms = bounded.len();
            let mut upper = Vec::new();
            let mut lower = Vec::new();
            let mut counts = Counts {
                simple: ms,
                extra_unit,
                ..Counts::default()
            };
            for &k in &bounded {
                upper.push(up_of[k].map_or(Src::Inf, Src::Row));
                lower.push(lo_of[k].map_or(Src::Inf, Src::NegRow));
                if up_of[k].is_some() && lo_of[k].is_some() {
                    counts.simple_two_sided += 1;
                }
            }
            // General rows: the equalities, then the other rows of G, ± pairs merged.
            let mut a_rows: Vec<Vec<f64>> = Vec::new();
            let mut sense = vec![0i32; ms];
            let permuted = |row: Vec<f64>| -> Vec<f64> { perm.iter().map(|&k| row[k]).collect() };
            for r in 0..neq {
                a_rows.push(permuted(qp.g_eq.row(r).iter().copied().collect()));
                upper.push(Src::Eq(r));
                lower.push(Src::Eq(r));
                sense.push(daqp::sense_eq());
                counts.equality += 1;
            }
            let mut open: HashMap<Vec<u64>, Vec<usize>> = HashMap::new();
            for &i in &general {
                open.entry(key(&qp.g, i, 1.0)).or_default().push(i);
            }
            let mut used = vec![false; nc];
            for &i in &general {
                if used[i] {
                    continue;
                }
                used[i] = true;
                let partner = open
                    .get_mut(&key(&qp.g, i, -1.0))
                    .and_then(|v| v.iter().position(|&j| !used[j]).map(|p| v.remove(p)));
                a_rows.push(permuted(qp.g.row(i).iter().copied().collect()));
                upper.push(Src::Row(i));
                sense.push(0);
                match partner {
                    Some(j) => {
                        used[j] = true;
                        lower.push(Src::NegRow(j));
                        counts.two_sided += 1;
                    }
                    None => {
                        lower.push(Src::Inf);
                        counts.single += 1;
                    }
                }
            }
            counts.general = a_rows.len();
            let h: Vec<f64> = perm
                .iter()
                .flat_map(|&i| perm.iter().map(move |&j| qp.h[(i, j)]))
                .collect();
            let a: Vec<f64> = a_rows.into_iter().flatten().collect();
            let m = upper.len();
            let mut s = DaqpQp {
                solver: Daqp::new(
                    nz,
                    ms,
                    &h,
                    &a,
                    &sense,
                    vec![0.0; nz],
                    vec![inf; m],
                    vec![-inf; m],
                )?,
                counts,
                perm,
                upper,
                lower,
                f0: qp.f0.clone(),
                f: qp.f.clone(),
                w: qp.w.clone(),
                e: qp.e.clone(),
                w_eq: qp.w_eq.clone(),
                e_eq: qp.e_eq.clone(),
                lin: DVector::zeros(nz),
                rhs: DVector::zeros(nc),
                rhs_eq: DVector::zeros(neq),
                inf,
            };
            s.prepare(&DVector::zeros(qp.ntheta));
            Ok(s)
        }

        /// Writes f = f0 + F θ and the bounds at θ into DAQP's arrays (not timed).
        pub fn prepare(&mut self, theta: &DVector<f64>) {
            self.lin.copy_from(&self.f0);
            self.lin.gemv(1.0, &self.f, theta, 1.0);
            self.rhs.copy_from(&self.w);
            self.rhs.gemv(1.0, &self.e, theta, 1.0);
            self.rhs_eq.copy_from(&self.w_eq);
            self.rhs_eq.gemv(1.0, &self.e_eq, theta, 1.0);
            let d = &mut self.solver;
            for (fi, &k) in d.f.iter_mut().zip(&self.perm) {
                *fi = self.lin[k];
            }
            let val = |s: Src, inf: f64| match s {
                Src::Row(i) => self.rhs[i],
                Src::NegRow(i) => -self.rhs[i],
                Src::Eq(i) => self.rhs_eq[i],
                Src::Inf => inf,
            };
            for (b, &s) in d.bupper.iter_mut().zip(&self.upper) {
                *b = val(s, self.inf);
            }
            for (b, &s) in d.blower.iter_mut().zip(&self.lower) {
                *b = val(s, -self.inf);
            }
        }

        /// z (in the QP's order) of the last solve.
        pub fn z(&self) -> DVector<f64> {
            let mut z = DVector::zeros(self.perm.len());
            for (i, &k) in self.perm.iter().enumerate() {
                z[k] = self.solver.x[i];
            }
            z
        }
    }
}

struct Case {
    name: String,
    compiled: Compiled,
    /// The controllers' measurement argument per step: x (or y with an estimator), then v.
    xs: Vec<Vec<f64>>,
    /// θ's state part per step: x (or the estimate [x̂; d̂]), then v.
    states: Vec<Vec<f64>>,
    windows: Vec<Vec<f64>>,
    thetas: Vec<nalgebra::DVector<f64>>,
    loop_worst_iter: u32,
}

/// The examples to run: all, or those named in `MPC_BENCH_EXAMPLES` (comma-separated).
fn selected(name: &str) -> bool {
    match std::env::var("MPC_BENCH_EXAMPLES") {
        Ok(list) if !list.trim().is_empty() => list.split(',').any(|n| n.trim() == name),
        _ => true,
    }
}

fn cases() -> Vec<Case> {
    mpc_bench::CONTROLLERS
        .iter()
        .filter(|(name, _)| selected(name))
        .map(|(name, spec)| {
            let compiled = pipeline::compile_file(std::path::Path::new(spec)).expect("compiles");
            let pb = &compiled.problem;
            let mut eng = BakedEngine::from_qp(&compiled.qp, pb).expect("bakes");
            let trace = simulate(pb, pb.simulation.steps, &mut eng);
            let mut u_prev = pb.simulation.u_prev.clone();
            let (mut xs, mut states, mut windows, mut thetas) =
                (Vec::new(), Vec::new(), Vec::new(), Vec::new());
            let mut worst = 0;
            for row in &trace.rows {
                let w = pb.reference_window(row.k);
                // θ's state part: x (or the estimate) then v; the controllers' step takes
                // the measurement (x, or y with an estimator) then v.
                let (state, meas): (Vec<f64>, Vec<f64>) = match &row.estimate {
                    Some(e) => (
                        e.iter().chain(row.v.iter()).copied().collect(),
                        row.y.iter().chain(row.v.iter()).copied().collect(),
                    ),
                    None => {
                        let s: Vec<f64> = row.x.iter().chain(row.v.iter()).copied().collect();
                        (s.clone(), s)
                    }
                };
                thetas.push(compiled.qp.theta(
                    &nalgebra::DVector::from_vec(state.clone()),
                    &u_prev,
                    &w,
                ));
                states.push(state);
                xs.push(meas);
                windows.push(w.iter().copied().collect());
                u_prev = row.u.clone();
                worst = worst.max(row.iterations);
            }
            Case {
                name: (*name).to_owned(),
                compiled,
                xs,
                states,
                windows,
                thetas,
                loop_worst_iter: worst,
            }
        })
        .collect()
}

/// `" (a, b, c)"` for a non-empty list, `""` for an empty one.
#[cfg(any(feature = "osqp", feature = "daqp"))]
fn paren_list(items: &[String]) -> String {
    if items.is_empty() {
        String::new()
    } else {
        format!(" ({})", items.join(", "))
    }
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

/// As [`sample`], for a `step(k, reset)` that times its own region and returns it.
#[cfg_attr(not(feature = "daqp"), allow(dead_code))]
fn sample_timed(
    steps: usize,
    budget: Duration,
    min_passes: usize,
    overhead: f64,
    mut step: impl FnMut(usize, bool) -> Duration,
) -> Vec<f64> {
    let mut out = Vec::new();
    let start = Instant::now();
    let mut passes = 0;
    while passes < min_passes || start.elapsed() < budget {
        for k in 0..steps {
            let t = step(k, k == 0);
            out.push((t.as_secs_f64() - overhead).max(0.0));
        }
        passes += 1;
        if passes >= 2000 {
            break;
        }
    }
    out
}

/// max |a_i - b_i| over the pairs (a baseline's first move against the reference's);
/// infinite when a difference is NaN.
#[cfg(any(feature = "osqp", feature = "daqp"))]
fn max_abs_diff<'a>(a: impl Iterator<Item = &'a f64>, b: &[f64]) -> f64 {
    a.zip(b.iter())
        .map(|(x, y)| {
            let d = (x - y).abs();
            if d.is_nan() { f64::INFINITY } else { d }
        })
        .fold(0.0, f64::max)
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
    let mut daqp_notes = String::new();
    let _ = writeln!(
        table,
        "| problem | nz / rows | C median | C p99 | Rust median | Rust p99 | Clarabel median | dense pass | Clarabel / C | OSQP median | OSQP p99 | OSQP / C | max \\|u_OSQP - u_ref\\| | DAQP median | DAQP p99 | C / DAQP (median) | C / DAQP (p99) | max \\|u_DAQP - u_ref\\| | C / dense | max rel \\|u_C - u_ref\\| | worst iter (loop / sampled) | C text + const data (B) | workspace C / Rust (B) | generation (ms) |"
    );
    let _ = writeln!(
        table,
        "|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|"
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
        let daqp_cols = daqp_columns(c, &ref_u, budget, overhead, (cm, cp), &mut daqp_notes);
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
            "| {name} | {nz} / {rows} | {} | {} | {} | {} | {} | {} | {:.0}× | {osqp_cols} | {daqp_cols} | {:.2} | {:.1e} | {} / {} | {text} + {data} | {cws} / {rust_size} | {:.1} |",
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
    if cfg!(feature = "daqp") {
        let _ = writeln!(
            table,
            "\nDAQP = DAQP 0.11.0 (its C sources from the PyPI sdist, -O2, default settings) on the same QP in its field form (unit-vector rows as simple bounds, ± row pairs as two-sided rows, the others with blower = -DAQP_INF), set up once; per step f = f0 + F θ and the bounds are computed outside the timed region, and the time is DAQP's update of v and d (the factor of H kept) plus its solve, warm-started from the previous step's working set (dropped at the start of each pass); C / DAQP > 1 means DAQP is faster; max \\|u_DAQP - u_ref\\| is absolute, over the first move at the Clarabel states.\n"
        );
        table += &daqp_notes;
    }
    // The estimator's cost, in its own passes after the main table.
    let with_est: Vec<&Case> = all
        .iter()
        .filter(|c| c.compiled.problem.estimator.is_some())
        .collect();
    if !with_est.is_empty() {
        table += "\n### Estimator cost\n\n";
        table += ESTIMATOR_HEADER;
        for c in with_est {
            estimator_row(c, overhead, &mut table);
        }
        table += ESTIMATOR_NOTE;
    }
    println!("\n{table}");
    let _ = std::fs::write(out_dir.join("table.md"), &table);
}

const ESTIMATOR_HEADER: &str = "| problem | n / nd / p / nv | filter multiply-adds | C with estimator (y) | C given [x̂; d̂; v] | ratio (medians) | ratio (means) | C filter alone (median / mean) | Rust with estimator / given | Rust ratio (medians / means) | Rust filter alone (median / mean) | C without `estimator`, given x̂ | with / without | inputs equal (C, with / given) |\n|---|---|---|---|---|---|---|---|---|---|---|---|---|---|\n";

const ESTIMATOR_NOTE: &str = "\nMedians per step in µs (per-step samples, timer overhead subtracted), means per step from whole passes timed without a timer inside; every variant stepped along the example's closed loop in interleaved passes (one of each in turn, per-step then whole, for 1.5 s). *With estimator*: the controller as generated, stepping on y(k) (then v(k)). *Given [x̂; d̂; v]*: the same generated code with the step's one call of the filter cut out (build.rs, twin `<name>_gx`), handed θ's state part of the same loop: the same QP, the same θ, the same kernel and warm start, so the ratio is the filter's share alone. *Filter alone*: the twin's filter update and the copy of [x̂; d̂; v] (`<name>_gx_filter`). *Without `estimator`*: the spec with its `estimator` block removed (twin `<name>_noest`), given x̂(k) of the same loop (θ without d̂, its own u(k-1)). Filter multiply-adds: n(n+nd+m+nv) + p(n+nd+nv) + (n+nd)p (the prediction's top n rows [A Bd B Bv], the innovation's [C Cd Dv], the update's L).\n";

/// One row of the estimator-cost table of an example with an estimator (see
/// `ESTIMATOR_NOTE`): the C and Rust steps on y against the twins of build.rs at the
/// states of the example's closed loop, timed in interleaved passes.
fn estimator_row(c: &Case, overhead: f64, table: &mut String) {
    let name = c.name.as_str();
    let qp = &c.compiled.qp;
    let (n, nd, nv, m, p) = (qp.n, qp.nd, qp.nv, qp.m, qp.p);
    let steps = c.xs.len();
    let gx = format!("{name}_gx");
    let gf = format!("{gx}_filter");
    let twins = (
        mpc_bench::c_twin(&gx),
        mpc_bench::c_twin(&gf),
        mpc_bench::rust_twin(&gx),
        mpc_bench::rust_twin(&gf),
    );
    let (Some(mut cg), Some(mut cf), Some(mut rg), Some(mut rf)) = twins else {
        let _ = writeln!(
            table,
            "| {name} | no given-state twin (see the warnings of the bench's build) | | | | | | | | | | | | |"
        );
        return;
    };
    let (mut ce, _) = mpc_bench::c_controller(name).expect("C controller");
    let (mut re, _) = mpc_bench::rust_controller(name).expect("Rust controller");
    let mut cn = mpc_bench::c_twin(&format!("{name}_noest"));
    // x̂ then v: the measurement of the spec without its estimator.
    let noest_meas: Vec<Vec<f64>> = c
        .states
        .iter()
        .map(|s| s[..n].iter().chain(s[n + nd..].iter()).copied().collect())
        .collect();
    // The step on y and the twin on θ's state part give the same inputs (bit for bit
    // when the generated filter's estimate is the loop's).
    let (mut ue, mut ug) = (vec![0.0; m], vec![0.0; m]);
    ce.reset();
    cg.reset();
    let mut differ = 0usize;
    for k in 0..steps {
        let se = ce.step(&c.xs[k], &c.windows[k], &mut ue);
        let sg = cg.step(&c.states[k], &c.windows[k], &mut ug);
        if se != sg || ue.iter().zip(&ug).any(|(a, b)| a.to_bits() != b.to_bits()) {
            differ += 1;
        }
    }
    let mut bufs = vec![vec![0.0; m.max(1)]; 7];
    let [b0, b1, b2, b3, b4, b5, b6] = &mut bufs[..] else {
        unreachable!()
    };
    let mut variants: Vec<Box<dyn FnMut(usize, bool) + '_>> = vec![
        Box::new(|k, reset| {
            if reset {
                ce.reset();
            }
            black_box(ce.step(&c.xs[k], &c.windows[k], b0));
        }),
        Box::new(|k, reset| {
            if reset {
                cg.reset();
            }
            black_box(cg.step(&c.states[k], &c.windows[k], b1));
        }),
        Box::new(|k, reset| {
            if reset {
                cf.reset();
            }
            black_box(cf.step(&c.xs[k], &c.windows[k], b2));
        }),
        Box::new(|k, reset| {
            black_box(re(&c.xs[k], &c.windows[k], b3, reset));
        }),
        Box::new(|k, reset| {
            black_box(rg(&c.states[k], &c.windows[k], b4, reset));
        }),
        Box::new(|k, reset| {
            black_box(rf(&c.xs[k], &c.windows[k], b5, reset));
        }),
    ];
    if let Some(cn) = cn.as_mut() {
        variants.push(Box::new(|k, reset| {
            if reset {
                cn.reset();
            }
            black_box(cn.step(&noest_meas[k], &c.windows[k], b6));
        }));
    }
    let res = interleaved(
        steps,
        Duration::from_millis(1500),
        5,
        overhead,
        &mut variants,
    );
    drop(variants);
    let fig: Vec<(f64, f64)> = res
        .into_iter()
        .map(|(per_step, means)| (stats(per_step).0, stats(means).0))
        .collect();
    let (ce_m, ce_a) = fig[0];
    let (cg_m, cg_a) = fig[1];
    let (cf_m, cf_a) = fig[2];
    let ((re_m, re_a), (rg_m, rg_a), (rf_m, rf_a)) = (fig[3], fig[4], fig[5]);
    let macs = n * (n + nd + m + nv) + p * (n + nd + nv) + (n + nd) * p;
    let (noest, noest_ratio) = match fig.get(6) {
        Some(&(cn_m, _)) => (us(cn_m), format!("{:.2}", ce_m / cn_m.max(1e-12))),
        None => ("—".into(), "—".into()),
    };
    let _ = writeln!(
        table,
        "| {name} | {n} / {nd} / {p} / {nv} | {macs} | {} | {} | {:.3} | {:.3} | {} / {} | {} / {} | {:.3} / {:.3} | {} / {} | {noest} | {noest_ratio} | {} |",
        us(ce_m),
        us(cg_m),
        ce_m / cg_m.max(1e-12),
        ce_a / cg_a.max(1e-12),
        us(cf_m),
        us(cf_a),
        us(re_m),
        us(rg_m),
        re_m / rg_m.max(1e-12),
        re_a / rg_a.max(1e-12),
        us(rf_m),
        us(rf_a),
        if differ == 0 {
            format!("yes, all {steps} steps")
        } else {
            format!("no: {differ} of {steps} steps differ")
        },
    );
}

/// Per-step samples and per-pass means (seconds) of several `step(k, reset)` variants,
/// measured in turns so that a slow spell of the machine falls on all of them: each
/// round times one pass of every variant step by step (less the timer's `overhead`),
/// then one whole pass of every variant with no timer inside, until `budget` has passed
/// and at least `min_rounds` rounds are done.
fn interleaved(
    steps: usize,
    budget: Duration,
    min_rounds: usize,
    overhead: f64,
    variants: &mut [Box<dyn FnMut(usize, bool) + '_>],
) -> Vec<(Vec<f64>, Vec<f64>)> {
    let mut out: Vec<(Vec<f64>, Vec<f64>)> = variants.iter().map(|_| Default::default()).collect();
    let start = Instant::now();
    let mut rounds = 0;
    while rounds < min_rounds || start.elapsed() < budget {
        for (v, o) in variants.iter_mut().zip(out.iter_mut()) {
            for k in 0..steps {
                let t = Instant::now();
                v(k, k == 0);
                o.0.push((t.elapsed().as_secs_f64() - overhead).max(0.0));
            }
        }
        for (v, o) in variants.iter_mut().zip(out.iter_mut()) {
            let t = Instant::now();
            for k in 0..steps {
                v(k, k == 0);
            }
            o.1.push(t.elapsed().as_secs_f64() / steps.max(1) as f64);
        }
        rounds += 1;
        if rounds >= 5000 {
            break;
        }
    }
    out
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
            max_du = max_du.max(max_abs_diff(eng.u0.iter(), r.as_slice()));
        }
    }
    let compared = ref_u.iter().filter(|r| r.is_some()).count();
    let (med_iter, _) = stats(iters);
    let _ = writeln!(
        notes,
        "- OSQP {}: iterations median {med_iter:.0} / max {worst_iter} along one fresh pass of {steps} steps; inputs compared at {compared} states; not solved: {} of {steps} in that pass{}, {timed_unsolved} of {timed_solves} timed solves.",
        c.name,
        unsolved.len(),
        paren_list(&unsolved),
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

/// The DAQP cells of one row (median, p99, C / DAQP for both, max |u_DAQP - u_ref|)
/// and a note line on its rows, iterations and exit flags.
#[cfg(feature = "daqp")]
fn daqp_columns(
    c: &Case,
    ref_u: &[Option<nalgebra::DVector<f64>>],
    budget: Duration,
    overhead: f64,
    (c_median, c_p99): (f64, f64),
    notes: &mut String,
) -> String {
    use daqp_qp::DaqpQp;
    use mpc_bench::daqp::EXIT_OPTIMAL;
    let qp = &c.compiled.qp;
    let steps = c.thetas.len();
    let mut eng = match DaqpQp::new(qp) {
        Ok(e) => e,
        Err(flag) => {
            let _ = writeln!(notes, "- DAQP {}: setup failed (flag {flag}).", c.name);
            return "setup failed | — | — | — | —".into();
        }
    };
    let mut timed_flags: std::collections::BTreeMap<i32, usize> = Default::default();
    let ts = sample_timed(steps, budget, 3, overhead, |k, reset| {
        if reset {
            eng.solver.reset();
        }
        eng.prepare(&c.thetas[k]);
        let t = Instant::now();
        let flag = black_box(eng.solver.solve());
        let el = t.elapsed();
        if flag != EXIT_OPTIMAL {
            *timed_flags.entry(flag).or_default() += 1;
        }
        el
    });
    let timed_solves = ts.len();
    let (m, p) = stats(ts);
    // One pass of a fresh instance: the first move against the reference engine at
    // the states it solved, the rows' violation and the exit flags.
    let mut eng = DaqpQp::new(qp).expect("DAQP setup");
    let (mut max_du, mut max_viol, mut iters) = (0.0f64, f64::NEG_INFINITY, Vec::new());
    let mut odd: Vec<String> = Vec::new();
    for (k, theta) in c.thetas.iter().enumerate() {
        eng.prepare(theta);
        let flag = eng.solver.solve();
        iters.push(eng.solver.iterations as f64);
        if flag != EXIT_OPTIMAL {
            odd.push(format!("k={k} flag {flag}"));
        }
        let z = eng.z();
        if qp.n_ineq() + qp.n_eq() > 0 {
            max_viol = max_viol.max(qp.max_violation(&z, theta).0);
        }
        if let Some(Some(r)) = ref_u.get(k) {
            max_du = max_du.max(max_abs_diff(z.iter().take(qp.m), r.as_slice()));
        }
    }
    let compared = ref_u.iter().filter(|r| r.is_some()).count();
    let (med_iter, _) = stats(iters.clone());
    let worst_iter = iters.iter().copied().fold(0.0, f64::max);
    let n = eng.counts;
    let timed: Vec<String> = timed_flags
        .iter()
        .map(|(f, n)| format!("flag {f}: {n}"))
        .collect();
    let _ = writeln!(
        notes,
        "- DAQP {}: {} simple bounds ({} two-sided) + {} general rows ({} ± pairs, {} single, {} equality{}) from {} + {} rows of G, G_eq; iterations median {med_iter:.0} / max {worst_iter:.0} along one fresh pass of {steps} steps; max row violation {}; inputs compared at {compared} states; exit flags other than optimal (1): {} in that pass{}, {} of {timed_solves} timed solves{}.",
        c.name,
        n.simple,
        n.simple_two_sided,
        n.general,
        n.two_sided,
        n.single,
        n.equality,
        if n.extra_unit > 0 {
            format!(
                "; {} of the rows are unit-vector rows beyond the first per variable and side",
                n.extra_unit
            )
        } else {
            String::new()
        },
        qp.n_ineq(),
        qp.n_eq(),
        if max_viol.is_finite() {
            format!("{:.1e}", max_viol.max(0.0))
        } else {
            "— (no rows)".into()
        },
        odd.len(),
        paren_list(&odd),
        timed_flags.values().sum::<usize>(),
        paren_list(&timed),
    );
    format!(
        "{} | {} | {:.2} | {:.2} | {:.1e}",
        us(m),
        us(p),
        c_median / m.max(1e-12),
        c_p99 / p.max(1e-12),
        max_du
    )
}

#[cfg(not(feature = "daqp"))]
fn daqp_columns(
    _c: &Case,
    _ref_u: &[Option<nalgebra::DVector<f64>>],
    _budget: Duration,
    _overhead: f64,
    _c_times: (f64, f64),
    _notes: &mut String,
) -> String {
    "— | — | — | — | —".into()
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
