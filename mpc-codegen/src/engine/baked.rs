//! The in-process engines on the baked kernel: [`BakedEngine`] (f64) and
//! [`BakedEngineF32`] (f32, converting at the boundary).
//!
//! They own `Vec` storage for the kernel's `Data` and `Work`, built from a
//! [`Baked`], and call the kernel's `step` — by construction what the emitted Rust
//! controller computes. The warm start carries over from step to step (unless
//! [`BakedEngine::set_cold`]).

use nalgebra::DVector;

use super::frontend::{Frontend, FrontendF32};
use crate::bake::{BakeError, Baked, bake};
use crate::kernel::{f32k, f64k};
use crate::problem::Problem;
use crate::qp::ParametricQp;
use crate::sim::StepEngine;

/// The outcome of one [`BakedEngine::solve`].
#[derive(Debug, Clone, PartialEq)]
pub struct BakedSolution {
    /// The kernel's z (zeros after an error).
    pub z: DVector<f64>,
    /// Kernel status (see [`crate::bake::status`]).
    pub status: i32,
    /// Dual active-set iterations.
    pub iterations: u32,
}

macro_rules! baked_engine {
    ($(#[$doc:meta])* $name:ident, $real:ty, $k:ident, $front:ident, $ill:expr) => {
        $(#[$doc])*
        #[derive(Debug, Clone)]
        pub struct $name {
            idx: [Vec<usize>; 6],
            reals: [Vec<$real>; 14],
            w_idx: [Vec<usize>; 4],
            w_reals: [Vec<$real>; 12],
            cold: bool,
            nu: usize,
            /// cond(H) above the scalar's threshold: "solved" is reported as
            /// [`crate::bake::status::ILL_CONDITIONED`].
            ill: bool,
            /// The measurement side (REFERENCE §5): the filter and v, or x passed through.
            frontend: $front,
        }

        impl $name {
            /// An engine on the baked arrays (zeroed work: the first step is cold).
            pub fn new(baked: &Baked) -> Self {
                let find = |name: &str| -> Vec<$real> {
                    baked
                        .reals
                        .iter()
                        .find(|a| a.name == name)
                        .map(|a| a.values.iter().map(|v| *v as $real).collect())
                        .unwrap_or_default()
                };
                let work = |list: &[crate::bake::WorkArray], name: &str| -> usize {
                    list.iter().find(|a| a.name == name).map_or(0, |a| a.len)
                };
                let idx = $k::DATA_INDEX_FIELDS.map(|name| {
                    baked
                        .indices
                        .iter()
                        .find(|a| a.name == name)
                        .map(|a| a.values.clone())
                        .unwrap_or_default()
                });
                let reals = $k::DATA_REAL_FIELDS.map(find);
                let w_idx = $k::WORK_INDEX_FIELDS.map(|n| vec![0usize; work(&baked.work_indices, n)]);
                let w_reals =
                    $k::WORK_REAL_FIELDS.map(|n| vec![0.0 as $real; work(&baked.work_reals, n)]);
                $name {
                    idx,
                    reals,
                    w_idx,
                    w_reals,
                    cold: false,
                    nu: baked.dims.nu,
                    ill: baked.ill_conditioned($ill),
                    frontend: $front::new(baked.filter.as_ref(), baked.dims.nv),
                }
            }

            /// Bakes the QP and builds the engine.
            pub fn from_qp(qp: &ParametricQp, problem: &Problem) -> Result<Self, BakeError> {
                Ok(Self::new(&bake(qp, problem)?))
            }

            /// The bare QP routine: `step` then takes the whole state part of θ (x, and
            /// with REFERENCE §5 d̂ and v) instead of what the controller's step takes.
            pub fn theta_level(mut self) -> Self {
                self.frontend = $front::passthrough(0);
                self
            }

            /// Cold start every solve (`true`) or warm start from the last working set.
            pub fn set_cold(&mut self, cold: bool) {
                self.cold = cold;
            }

            /// Overrides the baked iteration cap used by `step`.
            pub fn set_max_iter(&mut self, max_iter: usize) {
                if let Some(v) = self.idx[0].get_mut(f64k::DIM_MAX_ITER) {
                    *v = max_iter;
                }
            }

            /// Forgets the warm start (and puts the estimator, if any, back to its start).
            pub fn reset(&mut self) {
                for a in self.w_idx.iter_mut() {
                    a.iter_mut().for_each(|v| *v = 0);
                }
                self.frontend.reset();
            }

            /// The factor up- and downdates of the last solve (`nact[1]`: counted from
            /// the last time the working set was factored from scratch, which a cold or
            /// fresh solve does first).
            pub fn factor_updates(&self) -> usize {
                self.w_idx[2].get(1).copied().unwrap_or(0)
            }

            /// The rows of the working set the last solve ended on, by position
            /// (`active[..nact[0]]`).
            pub fn working_set(&self) -> &[usize] {
                let k = self.w_idx[2].first().copied().unwrap_or(0);
                &self.w_idx[0][..k.min(self.w_idx[0].len())]
            }

            /// The number of rows in the current working set.
            pub fn active_rows(&self) -> usize {
                self.w_idx[1].iter().filter(|v| **v != 0).count()
            }

            fn run<T>(&mut self, f: impl FnOnce(&$k::Data, &mut $k::Work) -> T) -> T {
                let [z0_c, z0_m, z0_lo, d_c, d_lo, d_m, d_prim, gram, t_mat, u_min, u_max, du_min, du_max, err_c] =
                    &self.reals;
                let [dims, row_map, col_cnt, prim_len, cols, shift_map] = &self.idx;
                let data = $k::Data {
                    dims,
                    row_map,
                    col_cnt,
                    prim_len,
                    cols,
                    shift_map,
                    z0_c,
                    z0_m,
                    z0_lo,
                    d_c,
                    d_lo,
                    d_m,
                    d_prim,
                    gram,
                    t_mat,
                    u_min,
                    u_max,
                    du_min,
                    du_max,
                    err_c,
                };
                let [active, flags, nact, tcol] = &mut self.w_idx;
                let [z, z0, d, v, lam, lam_star, dir, l, dl, sp, th, tval] = &mut self.w_reals;
                let mut work = $k::Work {
                    active,
                    flags,
                    nact,
                    tcol,
                    z,
                    z0,
                    d,
                    v,
                    lam,
                    lam_star,
                    dir,
                    l,
                    dl,
                    sp,
                    th,
                    tval,
                };
                f(&data, &mut work)
            }

            /// Solves the QP at θ with the given cap (warm or cold as set).
            pub fn solve_capped(&mut self, theta: &DVector<f64>, max_iter: usize) -> BakedSolution {
                let th: Vec<$real> = theta.iter().map(|v| *v as $real).collect();
                let cold = self.cold;
                let (status, iterations, z) = self.run(|data, work| {
                    let (s, i) = $k::solve(data, work, &th, max_iter, cold);
                    (s, i, work.z.iter().map(|v| *v as f64).collect::<Vec<f64>>())
                });
                BakedSolution {
                    z: DVector::from_vec(z),
                    status,
                    iterations,
                }
            }

            /// Solves the QP at θ with the baked cap.
            pub fn solve(&mut self, theta: &DVector<f64>) -> BakedSolution {
                let cap = self.idx[0].get(f64k::DIM_MAX_ITER).copied().unwrap_or(0);
                self.solve_capped(theta, cap)
            }
        }

        impl StepEngine for $name {
            fn step(
                &mut self,
                x: &DVector<f64>,
                u_prev: &DVector<f64>,
                window: &DVector<f64>,
            ) -> (DVector<f64>, i32, u32) {
                let conv = |v: &DVector<f64>| -> Vec<$real> { v.iter().map(|a| *a as $real).collect() };
                let (meas, up, r) = (conv(x), conv(u_prev), conv(window));
                let x = self.frontend.state_part(&meas, &up);
                let mut u = vec![0.0 as $real; self.nu];
                let cold = self.cold;
                let (s, i) = self.run(|data, work| $k::step(data, work, &x, &up, &r, &mut u, cold));
                let s = if self.ill && s == crate::bake::status::SOLVED {
                    crate::bake::status::ILL_CONDITIONED
                } else {
                    s
                };
                (DVector::from_iterator(u.len(), u.iter().map(|v| *v as f64)), s, i)
            }

            fn set_measured(&mut self, v: &DVector<f64>) {
                let v: Vec<$real> = v.iter().map(|a| *a as $real).collect();
                self.frontend.set_measured(&v);
            }

            fn estimate(&self) -> Option<DVector<f64>> {
                self.frontend
                    .estimate()
                    .map(|z| DVector::from_iterator(z.len(), z.iter().map(|v| f64::from(*v))))
            }
        }
    };
}

baked_engine!(
    /// The baked kernel in f64: what the emitted `scalar: f64` controller computes.
    BakedEngine,
    f64,
    f64k,
    Frontend,
    crate::problem::Scalar::F64
);
baked_engine!(
    /// The baked kernel in f32 (inputs rounded to f32, outputs widened): what the
    /// emitted `scalar: f32` controller computes.
    BakedEngineF32,
    f32,
    f32k,
    FrontendF32,
    crate::problem::Scalar::F32
);

#[cfg(test)]
mod tests {
    use std::path::PathBuf;

    use nalgebra::DVector;

    use super::*;
    use crate::bake::status;
    use crate::engine::ReferenceEngine;
    use crate::pipeline;
    use crate::problem::{Polyhedron, Soft, Terminal};
    use crate::qp::{self, testutil::*};
    use crate::sim::simulate;

    const TOL: f64 = 1e-8;

    #[test]
    fn baked_indices_are_checked_once_and_again_after_a_reset() {
        let (_, c) = examples()
            .into_iter()
            .find(|(n, _)| n == "dc_servo.yaml")
            .expect("dc_servo");
        let mut e = BakedEngine::from_qp(&c.qp, &c.problem).expect("bakes");
        let th = c.qp.theta(
            &c.problem.simulation.x0,
            &c.problem.simulation.u_prev,
            &c.problem.reference_window(0),
        );
        assert_eq!(e.solve(&th).status, status::SOLVED);
        // Corrupt one row index: the check already passed, so it is not seen...
        let npr = e.idx[0][f64k::DIM_NPR];
        let saved = e.idx[1][0];
        e.idx[1][0] = 2 * npr + 7;
        assert_ne!(e.solve(&th).status, status::BAD_DIMENSION);
        // ...until the work is zeroed, which checks the indices again.
        e.reset();
        assert_eq!(e.solve(&th).status, status::BAD_DIMENSION);
        e.idx[1][0] = saved;
        e.reset();
        assert_eq!(e.solve(&th).status, status::SOLVED);
    }

    fn examples() -> Vec<(String, pipeline::Compiled)> {
        let dir = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../examples");
        let mut files: Vec<PathBuf> = std::fs::read_dir(&dir)
            .expect("examples")
            .filter_map(|e| e.ok().map(|e| e.path()))
            .filter(|p| p.extension().is_some_and(|x| x == "yaml"))
            .collect();
        files.sort();
        files
            .into_iter()
            .map(|p| {
                let c = pipeline::compile_file(&p).expect("compile");
                (p.file_name().unwrap().to_string_lossy().into_owned(), c)
            })
            .collect()
    }

    /// Agreement statistics of the baked engine against the reference.
    #[derive(Debug, Default)]
    struct Stats {
        states: usize,
        solved: usize,
        errors_both: usize,
        max_du: f64,
        max_dz: f64,
        max_active: usize,
        unpolished: usize,
        error_kind_differs: usize,
        reference_worse: usize,
        loop_du: f64,
        mismatches: Vec<String>,
    }

    impl Stats {
        fn add(&mut self, o: &Stats) {
            self.states += o.states;
            self.solved += o.solved;
            self.errors_both += o.errors_both;
            self.max_du = self.max_du.max(o.max_du);
            self.max_dz = self.max_dz.max(o.max_dz);
            self.max_active = self.max_active.max(o.max_active);
            self.unpolished += o.unpolished;
            self.error_kind_differs += o.error_kind_differs;
            self.reference_worse += o.reference_worse;
            self.loop_du = self.loop_du.max(o.loop_du);
            self.mismatches.extend(o.mismatches.iter().cloned());
        }
    }

    fn rel(a: &DVector<f64>, b: &DVector<f64>) -> f64 {
        a.iter()
            .zip(b.iter())
            .map(|(x, y)| (x - y).abs() / 1f64.max(y.abs()))
            .fold(0.0, f64::max)
    }

    /// One state: the baked engine's step and solve against the reference.
    #[allow(clippy::too_many_arguments)]
    fn compare_at(
        qp: &ParametricQp,
        reference: &mut ReferenceEngine,
        baked: &mut BakedEngine,
        x: &DVector<f64>,
        u_prev: &DVector<f64>,
        window: &DVector<f64>,
        st: &mut Stats,
        what: &str,
    ) {
        let theta = qp.theta(x, u_prev, window);
        let rs = reference.solve(&theta);
        let (u, s, _) = baked.step(x, u_prev, window);
        let bs = baked.solve(&theta);
        st.states += 1;
        if (s < 0) != (bs.status < 0) {
            st.mismatches.push(format!(
                "{what}: step {s} but solve {} ({} it)",
                bs.status, bs.iterations
            ));
        }
        let ok_r = rs.status >= 0;
        let ok_b = s >= 0;
        if !ok_r && !ok_b && rs.status != s {
            st.error_kind_differs += 1;
        }
        if ok_r != ok_b || (ok_r && (rs.status == 0) != (s == 0)) {
            st.mismatches.push(format!(
                "{what}: reference {} ({}), baked {s}",
                rs.status, rs.solver_status
            ));
            return;
        }
        let du = rel(&u, &rs.u);
        if ok_r && !rs.polished {
            // Clarabel's own point (no exact polish): the baked z must be at least as
            // good, feasible and no worse in the objective.
            st.unpolished += 1;
            let (viol, _) = qp.max_violation(&bs.z, &theta);
            let (ob, or) = (qp.objective(&bs.z, &theta), qp.objective(&rs.z, &theta));
            let scale = 1.0 + qp.rhs(&theta).abs().max() + (&qp.g * &bs.z).abs().max();
            if viol > 1e-9 * scale || ob > or + 1e-9 * (1.0 + or.abs()) {
                st.mismatches.push(format!(
                    "{what}: unpolished reference better: viol {viol:e}, obj {ob} vs {or}"
                ));
            }
            return;
        }
        if ok_r {
            st.solved += 1;
            st.max_dz = st.max_dz.max(rel(&bs.z, &rs.z));
            st.max_active = st
                .max_active
                .max(rs.lambda.iter().filter(|l| **l > 0.0).count());
        } else {
            st.errors_both += 1;
        }
        st.max_du = st.max_du.max(du);
        if du > TOL {
            // The polish accepts multipliers down to -1e-9 (1 + max|λ|), so it can be
            // slightly suboptimal: the baked point wins when it is feasible and lower.
            let (vb, _) = qp.max_violation(&bs.z, &theta);
            let (ob, or) = (qp.objective(&bs.z, &theta), qp.objective(&rs.z, &theta));
            if vb <= 1e-9 && ob <= or {
                st.reference_worse += 1;
                return;
            }
            let (vb, _) = qp.max_violation(&bs.z, &theta);
            let (vr, _) = qp.max_violation(&rs.z, &theta);
            st.mismatches.push(format!(
                "{what}: du {du:e}: baked viol {vb:e} obj {:.17e}, reference viol {vr:e} obj {:.17e}",
                qp.objective(&bs.z, &theta),
                qp.objective(&rs.z, &theta)
            ));
        }
    }

    /// The reference closed loop, the baked engine at every state of it, then random
    /// states (about the constraint boxes) and random u(k-1), windows.
    fn compare_problem(
        qp: &ParametricQp,
        pb: &Problem,
        steps: usize,
        random: usize,
        seed: u64,
    ) -> Stats {
        // The bare QP routines (their step takes θ's whole state part), compared at the
        // states of the reference controller's closed loop.
        let mut reference = ReferenceEngine::new(qp.clone()).expect("reference");
        let mut baked = BakedEngine::from_qp(qp, pb).expect("bake").theta_level();
        let mut controller = ReferenceEngine::controller(qp.clone(), pb).expect("reference");
        let trace = simulate(pb, steps, &mut controller);
        let mut st = Stats::default();
        let mut u_prev = pb.simulation.u_prev.clone();
        // Every other state of the loop (neighbours are alike; the random states below and
        // tests/differential.rs cover the rest), u(k-1) always the previous step's.
        for (i, row) in trace.rows.iter().enumerate() {
            if i % 2 == 1 {
                u_prev = row.u.clone();
                continue;
            }
            let w = pb.reference_window(row.k);
            let state: Vec<f64> = match &row.estimate {
                Some(e) => e.iter().chain(row.v.iter()).copied().collect(),
                None => row.x.iter().chain(row.v.iter()).copied().collect(),
            };
            compare_at(
                qp,
                &mut reference,
                &mut baked,
                &DVector::from_vec(state),
                &u_prev,
                &w,
                &mut st,
                &format!("loop k {}", row.k),
            );
            u_prev = row.u.clone();
        }
        // The baked closed loop itself agrees with the reference one.
        let mut baked_loop = BakedEngine::from_qp(qp, pb).expect("bake");
        let tb = simulate(pb, steps, &mut baked_loop);
        for (a, b) in trace.rows.iter().zip(tb.rows.iter()) {
            if (a.status < 0) != (b.status < 0) {
                st.mismatches.push(format!(
                    "baked loop k {}: status {} vs {}",
                    a.k, b.status, a.status
                ));
            } else {
                // Not held to TOL: the reference is not exact where it is unpolished.
                st.loop_du = st.loop_du.max(rel(&b.u, &a.u));
            }
        }
        let mut rng = Rng::new(seed);
        let n = pb.nx();
        let xscale: Vec<f64> = (0..n)
            .map(|i| {
                pb.constraints
                    .x
                    .as_ref()
                    .map(|b| b.max[i].abs().min(b.min[i].abs()))
                    .filter(|v| v.is_finite())
                    .unwrap_or(2.0)
            })
            .collect();
        let steps_total = pb.simulation.steps.max(1) as u64;
        let extra = pb.nd() + pb.nv();
        for t in 0..random {
            let x = DVector::from_fn(n, |i, _| 1.1 * rng.uniform(xscale[i]));
            // θ's d̂ and v (REFERENCE §5) in ±1.
            let x = if extra > 0 {
                let more = DVector::from_fn(extra, |_, _| rng.uniform(1.0));
                DVector::from_iterator(n + extra, x.iter().chain(more.iter()).copied())
            } else {
                x
            };
            let u_prev = DVector::from_fn(pb.nu(), |i, _| {
                let lo = qp.u_min[i].max(-3.0);
                let hi = qp.u_max[i].min(3.0);
                lo + (hi - lo) * 0.5 * (1.0 + rng.uniform(1.0))
            });
            let k = rng.next_u64() % steps_total;
            let w = pb.reference_window(k);
            compare_at(
                qp,
                &mut reference,
                &mut baked,
                &x,
                &u_prev,
                &w,
                &mut st,
                &format!("random {t}"),
            );
        }
        st
    }

    #[test]
    fn examples_agree_with_reference() {
        let mut total = Stats::default();
        for (name, c) in examples() {
            let steps = c.problem.simulation.steps;
            // 80 random states per example beside the whole closed loop (tests/differential.rs
            // is the long random comparison against Clarabel).
            let st = compare_problem(&c.qp, &c.problem, steps, 80, 17);
            eprintln!(
                "{name}: {} states, {} solved ({} unpolished reference), {} errors in both ({} of another kind), {} where the reference is feasible but worse, max rel du {:e}, max rel dz {:e}, max active rows {}, closed loops max rel du {:e}, mismatches {}",
                st.states,
                st.solved,
                st.unpolished,
                st.errors_both,
                st.error_kind_differs,
                st.reference_worse,
                st.max_du,
                st.max_dz,
                st.max_active,
                st.loop_du,
                st.mismatches.len()
            );
            for m in st.mismatches.iter().take(5) {
                eprintln!("  {m}");
            }
            total.add(&st);
        }
        assert!(total.mismatches.is_empty(), "{:?}", total.mismatches);
        assert!(total.max_du <= TOL && total.max_dz <= 1e-7);
        assert!(total.loop_du <= 1e-6);
    }

    pub(super) fn random_constrained(rng: &mut Rng, case: u64) -> Problem {
        let n = 1 + (rng.next_u64() % 6) as usize;
        let m = 1 + (rng.next_u64() % 3) as usize;
        let p = 1 + (rng.next_u64() % 2) as usize;
        let horizon = match case % 4 {
            0 => 1 + (rng.next_u64() % 4) as usize,
            1 | 2 => 5 + (rng.next_u64() % 10) as usize,
            _ => 15 + (rng.next_u64() % 16) as usize,
        };
        let with_s = rng.next_u64().is_multiple_of(2);
        let with_traj = rng.next_u64().is_multiple_of(2);
        let mut pb = random_problem(
            rng,
            n,
            m,
            p,
            horizon,
            with_s,
            with_traj,
            !case.is_multiple_of(3),
        );
        let flags = rng.next_u64();
        let wide = |rng: &mut Rng, k: usize, lo: f64, span: f64| -> Vec<f64> {
            (0..k)
                .map(|_| lo + span * 0.5 * (1.0 + rng.uniform(1.0)))
                .collect()
        };
        if flags & 1 != 0 {
            let b = wide(rng, m, 0.5, 1.5);
            let nb: Vec<f64> = b.iter().map(|v| -v).collect();
            pb.constraints.u = Some(bounds(&nb, &b));
        }
        if flags & 2 != 0 {
            let b = wide(rng, m, 0.2, 0.8);
            let nb: Vec<f64> = b.iter().map(|v| -v).collect();
            pb.constraints.du = Some(bounds(&nb, &b));
        }
        if flags & 4 != 0 {
            let b = wide(rng, n, 1.0, 3.0);
            let nb: Vec<f64> = b.iter().map(|v| -v).collect();
            pb.constraints.x = Some(bounds(&nb, &b));
        }
        if flags & 8 != 0 {
            let b = wide(rng, p, 1.0, 3.0);
            let nb: Vec<f64> = b.iter().map(|v| -v).collect();
            pb.constraints.y = Some(bounds(&nb, &b));
        }
        if flags & 16 != 0 {
            pb.constraints.x_poly = Some(Polyhedron {
                p: rng.matrix(2, n, 1.0),
                q: DVector::from_element(2, 3.0),
            });
        }
        pb.constraints.terminal = match (flags >> 5) % 5 {
            0 => Terminal::Equality,
            1 => Terminal::Invariant,
            _ => Terminal::None,
        };
        if flags & 256 != 0 {
            pb.constraints.soft = Soft {
                x: Some(50.0),
                y: Some(50.0),
            };
        }
        pb.simulation.x0 = rng.vector(n, 1.5);
        // Cold starts with hundreds of active rows need more than the default 100.
        pb.codegen.max_iter = 2000;
        pb
    }

    #[test]
    fn random_problems_agree_with_reference() {
        let mut rng = Rng::new(2024);
        let mut total = Stats::default();
        let (mut problems, mut skipped, mut ill) = (0, 0, 0);
        for case in 0..40u64 {
            let pb = random_constrained(&mut rng, case);
            let Ok(qp) = qp::build(&pb) else {
                skipped += 1;
                continue;
            };
            // The condensed least-distance form needs a reasonably conditioned H.
            let cond = crate::bake::bake(&qp, &pb).expect("bake").h_condition;
            if cond > 1e10 {
                eprintln!("case {case}: cond(H) {cond:e}, skipped");
                ill += 1;
                continue;
            }
            // A known defect, not yet fixed: case 3 (n 5, m 1, N 26, 156 rows), whose plain
            // cond(H) is above 1e10, is now built in the pre-stabilised basis, and there the
            // baked routine returns -3 (solver error, safe fallback) at the loop states where
            // Clarabel reports AlmostSolved. Pre-stabilised QPs are compared against sparse
            // Clarabel in tests/unstable.rs; here they are counted and skipped.
            if qp.u_map.is_some() {
                eprintln!("case {case}: pre-stabilised basis, skipped (see tests/unstable.rs)");
                ill += 1;
                continue;
            }
            problems += 1;
            let st = compare_problem(&qp, &pb, 25, 25, case);
            if !st.mismatches.is_empty() {
                eprintln!(
                    "case {case}: n {} m {} N {} nc {} neq {}: {:?}",
                    pb.nx(),
                    pb.nu(),
                    pb.horizon,
                    qp.n_ineq(),
                    qp.n_eq(),
                    &st.mismatches[..st.mismatches.len().min(4)]
                );
            }
            total.add(&st);
        }
        eprintln!(
            "random: {problems} problems ({skipped} not buildable, {ill} with cond(H) > 1e10 or pre-stabilised skipped), {} states, {} solved ({} unpolished reference), {} errors in both ({} of another kind), {} where the reference is feasible but worse, max rel du {:e}, max rel dz {:e}, max active {}, closed loops max rel du {:e}, mismatches {}",
            total.states,
            total.solved,
            total.unpolished,
            total.errors_both,
            total.error_kind_differs,
            total.reference_worse,
            total.max_du,
            total.max_dz,
            total.max_active,
            total.loop_du,
            total.mismatches.len()
        );
        assert!(total.mismatches.is_empty());
        assert!(
            problems >= 30,
            "only {problems} of 40 random problems compared"
        );
    }

    fn within(u: &DVector<f64>, qp: &ParametricQp) -> bool {
        u.iter()
            .enumerate()
            .all(|(i, v)| v.is_finite() && *v >= qp.u_min[i] && *v <= qp.u_max[i])
    }

    fn hard_di() -> Problem {
        let mut pb = double_integrator(10);
        pb.constraints.u = Some(bounds(&[-1.0], &[1.0]));
        pb.constraints.du = Some(bounds(&[-0.6], &[0.6]));
        pb.constraints.x = Some(bounds(&[-8.0, -2.0], &[8.0, 2.0]));
        pb
    }

    #[test]
    fn faults_return_bounded_inputs_and_recover() {
        let pb = hard_di();
        let qp = qp::build(&pb).expect("qp");
        for f32_engine in [false, true] {
            let mut e64 = BakedEngine::from_qp(&qp, &pb).expect("bake");
            let mut e32 = BakedEngineF32::from_qp(&qp, &pb).expect("bake");
            let mut step = |x: &[f64], up: &[f64], w: &DVector<f64>| {
                let (x, up) = (
                    DVector::from_column_slice(x),
                    DVector::from_column_slice(up),
                );
                if f32_engine {
                    e32.step(&x, &up, w)
                } else {
                    e64.step(&x, &up, w)
                }
            };
            let w = pb.reference_window(0);
            let rnd = |v: f64| if f32_engine { v as f32 as f64 } else { v };
            #[allow(clippy::type_complexity)]
            let clean = |step: &mut dyn FnMut(
                &[f64],
                &[f64],
                &DVector<f64>,
            ) -> (DVector<f64>, i32, u32)| {
                let (u, s, _) = step(&[1.0, 0.0], &[0.0], &w);
                assert_eq!(s, status::SOLVED);
                assert!(within(&u, &qp));
            };
            // NaN in x: u(k-1) clipped to the u bounds.
            let (u, s, _) = step(&[f64::NAN, 0.0], &[3.0], &w);
            assert_eq!((s, u[0]), (status::NON_FINITE, 1.0));
            clean(&mut step);
            // NaN in the reference window.
            let mut wn = w.clone();
            wn[3] = f64::NAN;
            let (u, s, _) = step(&[1.0, 0.0], &[0.25], &wn);
            assert_eq!((s, u[0]), (status::NON_FINITE, rnd(0.25)));
            clean(&mut step);
            // Infinite u(k-1): replaced by 0.
            let (u, s, _) = step(&[1.0, 0.0], &[f64::INFINITY], &w);
            assert_eq!((s, u[0]), (status::NON_FINITE, 0.0));
            clean(&mut step);
            // Infeasible: far outside the x box with hard constraints.
            let (u, s, _) = step(&[50.0, 1.9], &[0.4], &w);
            assert_eq!((s, u[0]), (status::INFEASIBLE, rnd(0.4)));
            clean(&mut step);
        }
        // The iteration cap: a state that needs many active rows, cap 1.
        let mut e = BakedEngine::from_qp(&qp, &pb).expect("bake");
        let (x, up) = (
            DVector::from_column_slice(&[4.0, 1.9]),
            DVector::from_element(1, 0.0),
        );
        let full = e.solve(&qp.theta(&x, &up, &pb.reference_window(0)));
        assert_eq!(full.status, status::SOLVED);
        assert!(full.iterations > 1, "{}", full.iterations);
        let mut e = BakedEngine::from_qp(&qp, &pb).expect("bake");
        e.set_max_iter(1);
        let (u, s, it) = e.step(&x, &up, &pb.reference_window(0));
        assert_eq!((s, it), (status::MAX_ITERATIONS, 1));
        assert!(within(&u, &qp) && (u[0] - up[0]).abs() <= 0.6 + 1e-15);
        e.set_max_iter(100);
        let (u2, s, _) = e.step(&x, &up, &pb.reference_window(0));
        assert_eq!(s, status::SOLVED);
        assert!((u2[0] - full.z[0]).abs() <= 1e-12);
    }

    #[test]
    fn warm_start_matches_cold_start_with_fewer_iterations() {
        let mut report = String::new();
        for (name, c) in examples() {
            let (qp, pb) = (&c.qp, &c.problem);
            let mut warm = BakedEngine::from_qp(qp, pb).expect("bake");
            let mut cold = BakedEngine::from_qp(qp, pb).expect("bake");
            cold.set_cold(true);
            let trace = simulate(pb, pb.simulation.steps, &mut warm.clone());
            let (mut iw, mut ic, mut maxdz) = (0u64, 0u64, 0.0f64);
            let mut u_prev = pb.simulation.u_prev.clone();
            for row in &trace.rows {
                let th = qp.theta(&row.x, &u_prev, &pb.reference_window(row.k));
                let a = warm.solve(&th);
                let b = cold.solve(&th);
                assert_eq!(a.status, b.status, "{name} k {}", row.k);
                maxdz = maxdz.max((&a.z - &b.z).abs().max());
                iw += u64::from(a.iterations);
                ic += u64::from(b.iterations);
                u_prev = row.u.clone();
            }
            report.push_str(&format!(
                "{name}: warm {iw} vs cold {ic} iterations, max |dz| {maxdz:e}\n"
            ));
            assert!(maxdz <= 1e-10, "{name}: {maxdz:e}");
            assert!(iw <= ic, "{name}: warm {iw} > cold {ic}");
        }
        eprint!("{report}");
    }

    #[test]
    fn deterministic_bits() {
        for (_, c) in examples() {
            let run = || {
                let mut e = BakedEngine::from_qp(&c.qp, &c.problem).expect("bake");
                let t = simulate(&c.problem, 150, &mut e);
                t.rows
                    .iter()
                    .flat_map(|r| {
                        r.u.iter()
                            .map(|v| v.to_bits())
                            .chain([r.status as u64, r.iterations as u64])
                    })
                    .collect::<Vec<u64>>()
            };
            assert_eq!(run(), run());
        }
    }

    /// The range check of θ (every |θ_i| <= THETA_MAX, else status -3 before any
    /// iteration) tests the sum of squares first and entry by entry only when that sum
    /// reaches THETA_MAX²/4: entries that pass the check one by one but not the sum
    /// are still accepted, and one entry beyond THETA_MAX is still refused, in f64 and
    /// in f32.
    #[test]
    fn the_range_check_of_theta_is_entry_by_entry_when_the_quick_sum_fails() {
        let (_, c) = examples()
            .into_iter()
            .find(|(n, _)| n == "dc_servo.yaml")
            .expect("dc_servo");
        let (qp, pb) = (&c.qp, &c.problem);
        let th0 = qp.theta(
            &pb.simulation.x0,
            &pb.simulation.u_prev,
            &pb.reference_window(0),
        );
        let refused = |st: i32, it: u32| st == status::SOLVER_ERROR && it == 0;
        for (label, tmax) in [
            ("f64", f64k::THETA_MAX),
            ("f32", f64::from(f32k::THETA_MAX)),
        ] {
            let run = |th: &DVector<f64>| -> (i32, u32) {
                if label == "f64" {
                    let s = BakedEngine::from_qp(qp, pb).expect("bakes").solve(th);
                    (s.status, s.iterations)
                } else {
                    let s = BakedEngineF32::from_qp(qp, pb).expect("bakes").solve(th);
                    (s.status, s.iterations)
                }
            };
            let (st, it) = run(&th0);
            assert!(!refused(st, it), "{label}: the nominal θ: {st} after {it}");
            // Three entries at 0.9 THETA_MAX and one at THETA_MAX itself: the sum of
            // squares is far beyond THETA_MAX²/4, every entry within the range.
            let mut big = th0.clone();
            big[0] = 0.9 * tmax;
            big[1] = -0.9 * tmax;
            big[2] = 0.9 * tmax;
            big[3] = tmax;
            let (st, it) = run(&big);
            assert!(
                !refused(st, it),
                "{label}: large entries within the range: {st} after {it}"
            );
            // One entry beyond THETA_MAX (the rest nominal, the sum of squares beyond the
            // quick bound too): refused.
            let mut over = th0.clone();
            over[2] = tmax * 1.01;
            assert_eq!(
                run(&over),
                (status::SOLVER_ERROR, 0),
                "{label}: beyond THETA_MAX"
            );
        }
    }

    #[test]
    fn f32_engine_agrees_with_f64() {
        const TOL32: f64 = 2e-3;
        for (name, c) in examples() {
            let (qp, pb) = (&c.qp, &c.problem);
            let mut e64 = BakedEngine::from_qp(qp, pb).expect("bake");
            let mut e32 = BakedEngineF32::from_qp(qp, pb).expect("bake");
            let trace = simulate(pb, pb.simulation.steps, &mut e64.clone());
            let (mut maxd, mut n, mut scale) = (0.0f64, 0, 0.0f64);
            let mut u_prev = pb.simulation.u_prev.clone();
            for row in &trace.rows {
                let w = pb.reference_window(row.k);
                let (a, sa, _) = e64.step(&row.x, &u_prev, &w);
                let (b, sb, _) = e32.step(&row.x, &u_prev, &w);
                assert_eq!(sa < 0, sb < 0, "{name} k {}", row.k);
                let umax = qp.u_max.iter().chain(qp.u_min.iter()).fold(1.0f64, |m, v| {
                    if v.is_finite() { m.max(v.abs()) } else { m }
                });
                scale = umax;
                maxd = maxd.max((&a - &b).abs().max() / umax);
                n += 1;
                u_prev = row.u.clone();
            }
            eprintln!(
                "{name}: f32 vs f64 over {n} states: max |du| / max(1, |u bounds|) = {maxd:e} (scale {scale})"
            );
            assert!(maxd <= TOL32, "{name}: {maxd:e}");
        }
    }

    /// The f32 kernel's inputs against the f64 kernel's at the same θ along the DC servo's
    /// closed loop (x(k) and the window rounded to f32, the f32 engine's own u(k-1)): the
    /// stiff shaft makes z0's input rows a sum of terms ~10² times |u| that cancel, and
    /// without the compensated sum (`Data::z0_lo`) the inputs were off by 3.7e-5
    /// relative (DAQP single precision: 1.2e-5). `PROFILE_EXAMPLE=<file> ... --nocapture`
    /// prints the error per stage (z0's inputs, the rhs sp, v) for another example.
    #[test]
    fn f32_inputs_of_the_dc_servo_are_accurate() {
        let want = std::env::var("PROFILE_EXAMPLE").unwrap_or_else(|_| "dc_servo.yaml".into());
        let (_, c) = examples()
            .into_iter()
            .find(|(n, _)| *n == want)
            .expect("example");
        let problem = c.problem.clone();
        let steps = problem.simulation.steps;
        let mut loop64 = BakedEngine::from_qp(&c.qp, &problem).expect("bake f64");
        let trace = simulate(&problem, steps, &mut loop64);
        let mut p32 = problem.clone();
        p32.codegen.scalar = crate::problem::Scalar::F32;
        let mut e32 = BakedEngineF32::new(&bake(&c.qp, &p32).expect("bake f32"));
        let mut e64 = BakedEngine::from_qp(&c.qp, &problem).expect("bake f64");
        let m = c.qp.m;
        let r32 = |v: &DVector<f64>| v.map(|a| f64::from(a as f32));
        let mut up = r32(&problem.simulation.u_prev);
        let idx = |n: &str| {
            f64k::WORK_REAL_FIELDS
                .iter()
                .position(|f| *f == n)
                .expect("field")
        };
        let amax = |a: &[f64], b: &[f64]| {
            a.iter()
                .zip(b)
                .map(|(x, y)| (x - y).abs())
                .fold(0.0, f64::max)
        };
        let (mut worst_u, mut worst_z0) = (0.0f64, 0.0f64);
        for k in 0..steps {
            let x = r32(&trace.rows[k].x);
            let w = r32(&problem.reference_window(k as u64));
            let (u32_, s32, it) = e32.step(&x, &up, &w);
            let (u64_, s64, _) = e64.step(&x, &up, &w);
            assert!(s64 == status::SOLVED && s32 >= 0, "k {k}: {s32} / {s64}");
            let g32 = |n: &str| {
                e32.w_reals[idx(n)]
                    .iter()
                    .map(|v| f64::from(*v))
                    .collect::<Vec<_>>()
            };
            let g64 = |n: &str| e64.w_reals[idx(n)].clone();
            let scale = 1.0f64.max(u64_.amax());
            let du = (&u32_ - &u64_).amax() / scale;
            let dz0 = amax(&g32("z0")[..m], &g64("z0")[..m]) / scale;
            worst_u = worst_u.max(du);
            worst_z0 = worst_z0.max(dz0);
            println!(
                "k {k:3} status {s32} iter {it} rows {} du {du:.2e} z0 {dz0:.2e} v {:.2e} sp {:.2e}",
                e32.active_rows(),
                amax(&g32("v"), &g64("v")),
                amax(&g32("sp"), &g64("sp")),
            );
            up = u32_;
        }
        println!("{want}: max relative input error {worst_u:.2e}, of z0's inputs {worst_z0:.2e}");
        if want == "dc_servo.yaml" {
            assert!(
                worst_z0 <= 1e-6 && worst_u <= 5e-6,
                "{worst_z0:e} {worst_u:e}"
            );
        }
    }
}
