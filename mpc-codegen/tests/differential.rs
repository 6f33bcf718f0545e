//! Randomised differential testing (issue #7, part 1).
//!
//! A seeded generator (`common::random_spec`) draws the problems users write: stable,
//! marginally stable and unstable plants (n 1–12, m 1–4, p 1–4, N 1–50), box, rate,
//! state, polyhedral, output and terminal constraints (equality, invariant set,
//! polyhedron), tracking with and without preview, non-square SSTO, soft constraints,
//! D ≠ 0, move weights and badly scaled models (the same problem in states scaled by
//! up to 10^±2.5). Every spec goes through the whole front end (`compile_bytes`).
//!
//! For each problem, along the reference engine's closed loop and at random states
//! (`verify::random_samples`):
//!
//! * the baked engine (by construction the emitted Rust) against the reference engine:
//!   where cond(H) ≤ 1e8, the inputs agree within 1e-8 (relative to max(1, |u|)), the
//!   statuses agree (solved / error), and the baked z has a KKT residual ≤ 1e-9
//!   (see `common::kkt_residual`); above 1e8, a baked status 0 must still come with a
//!   KKT residual ≤ 1e-6 (never a wrong answer reported as solved);
//! * always: the input is finite and inside the input bounds;
//! * for every `COMPILED_EVERY`-th problem, the emitted C and Rust, batched into ONE C
//!   program and ONE Rust program, must answer bit-identically to the baked engine.
//!
//! REFERENCE §5: a share (`SECTION5_SHARE`) of the specs also get an estimator (output, input,
//! explicit {Bd, Cd} or no disturbance model) and/or measured disturbances (Bv, Dv, a
//! `simulation.measured` signal; `common::add_section5`), so θ carries d̂ and v. For
//! those, the bare-QP comparisons above run at θ-level (the state part (x̂, d̂, v) of θ
//! built from the controller's own estimate), the controller (`BakedEngine` at
//! controller level: y and v in) must answer exactly what the routine answers at that
//! θ, its estimate must follow the REFERENCE §5 filter replayed in the test to 1e-9, and the
//! compiled C and Rust are given y and v and answer the estimate too (bit-identical).
//!
//! `cargo test --release --test it differential::` runs `CI_PROBLEMS` problems, drawn as one
//! seeded sequence and checked in two tests that run side by side (the even-numbered
//! problems and the odd-numbered ones: `run`'s `shard`); the large
//! run is `MPC_DIFF_COUNT=20000 cargo test --release --test it differential:: -- --ignored
//! --nocapture` (also `MPC_DIFF_SEED`, `MPC_DIFF_COMPILED_EVERY`, and `MPC_DIFF_DUMP=<dir>`
//! to keep the specs of the problems that fail, `MPC_DIFF_S5_SHARE` for the share of
//! REFERENCE §5 specs).

use crate::common;

use std::fmt::Write as _;
use std::io::Write as _;
use std::process::{Command, Stdio};

use common::{CI, FULL, Plant, Sizes, add_section5, kkt_residual, random_spec, refined_optimum};
use mpc_codegen::bake::bake;
use mpc_codegen::emit::{self, Langs};
use mpc_codegen::engine::baked::BakedEngine;
use mpc_codegen::engine::compiled::{have_tool, optional_tool};
use mpc_codegen::engine::reference::ReferenceEngine;
use mpc_codegen::pipeline::{self, Compiled};
use mpc_codegen::problem::Problem;
use mpc_codegen::sim::StepEngine;
use mpc_codegen::verify::{Rng, random_samples};
use nalgebra::{DMatrix, DVector};

/// Problems in the CI run.
const CI_PROBLEMS: usize = 300;
/// Random states per problem (besides the closed loop).
const RANDOM_STATES: usize = 8;
/// Closed-loop steps per problem.
const LOOP_STEPS: usize = 12;
/// Input agreement (relative to max(1, |u|)) where cond(H) ≤ COND_LIMIT.
const TOL_U: f64 = 1e-8;
/// KKT residual where cond(H) ≤ COND_LIMIT.
const TOL_KKT: f64 = 1e-9;
/// The hard ceiling on the KKT residual where cond(H) ≤ COND_LIMIT: residuals between
/// TOL_KKT and this are counted and listed (the kernel's z beyond u_0 can be slightly
/// less accurate than u_0 itself), above it they fail the test.
const TOL_KKT_CEILING: f64 = 1e-6;
/// KKT residual a "solved" answer must meet above COND_LIMIT.
const TOL_KKT_ILL: f64 = 1e-6;
/// The conditioning limit of the accuracy promise.
const COND_LIMIT: f64 = 1e8;
/// Every how many problems the emitted C and Rust are compiled (CI run).
const COMPILED_EVERY: usize = 25;
/// The share of drawn specs that get REFERENCE §5 keys (an estimator and/or measured
/// disturbances, `common::add_section5`).
const SECTION5_SHARE: f64 = 0.35;
/// [`SECTION5_SHARE`], or `MPC_DIFF_S5_SHARE` when set (0 gives exactly the specs of
/// `common::random_spec`).
fn section5_share() -> f64 {
    std::env::var("MPC_DIFF_S5_SHARE")
        .ok()
        .and_then(|v| v.parse().ok())
        .unwrap_or(SECTION5_SHARE)
}

/// The controller's estimate against the REFERENCE §5 filter replayed in the test
/// (relative to max(1, |z|∞)).
const TOL_EST: f64 = 1e-9;

/// The REFERENCE §5 steady-state Kalman filter, written here from the spec's formulas on
/// the problem's matrices (Aa, Ba, Bva, Ca built here; L from the problem):
/// z⁻(0) = [x0; 0], z⁻(k) = Aa z(k-1) + Ba u(k-1) + Bva v(k-1),
/// z(k) = z⁻(k) + L (y(k) - Ca z⁻(k) - Dv v(k)).
struct Filter {
    aa: DMatrix<f64>,
    ba: DMatrix<f64>,
    bva: DMatrix<f64>,
    ca: DMatrix<f64>,
    dv: DMatrix<f64>,
    l: DMatrix<f64>,
    z: DVector<f64>,
    v_last: DVector<f64>,
    started: bool,
}

impl Filter {
    /// The filter of `p`'s estimator (`None` without one).
    fn new(p: &Problem) -> Option<Filter> {
        let est = p.estimator.as_ref()?;
        let (n, m, ny, nd, nv) = (p.nx(), p.nu(), p.ny(), est.bd.ncols(), p.nv());
        let na = n + nd;
        let mut aa = DMatrix::identity(na, na);
        aa.view_mut((0, 0), (n, n)).copy_from(&p.a);
        aa.view_mut((0, n), (n, nd)).copy_from(&est.bd);
        let mut ba = DMatrix::zeros(na, m);
        ba.view_mut((0, 0), (n, m)).copy_from(&p.b);
        let mut bva = DMatrix::zeros(na, nv);
        bva.view_mut((0, 0), (n, nv)).copy_from(&p.bv());
        let mut ca = DMatrix::zeros(ny, na);
        ca.view_mut((0, 0), (ny, n)).copy_from(&p.c);
        ca.view_mut((0, n), (ny, nd)).copy_from(&est.cd);
        let mut z = DVector::zeros(na);
        z.rows_mut(0, n).copy_from(&est.x0);
        Some(Filter {
            aa,
            ba,
            bva,
            ca,
            dv: p.dv(),
            l: est.l.clone(),
            z,
            v_last: DVector::zeros(nv),
            started: false,
        })
    }

    /// One step for y(k), the u(k-1) the controller is given and v(k): z(k).
    fn update(
        &mut self,
        y: &DVector<f64>,
        u_prev: &DVector<f64>,
        v: &DVector<f64>,
    ) -> DVector<f64> {
        let pred = if self.started {
            &self.aa * &self.z + &self.ba * u_prev + &self.bva * &self.v_last
        } else {
            self.z.clone()
        };
        let innov = y - &self.ca * &pred - &self.dv * v;
        self.z = &pred + &self.l * innov;
        self.v_last = v.clone();
        self.started = true;
        self.z.clone()
    }
}

#[derive(Debug, Default)]
struct Stats {
    drawn: usize,
    rejected: usize,
    rejected_examples: Vec<String>,
    problems: usize,
    by_plant: [usize; 3],
    ill: usize,
    ill_points: usize,
    ill_solved: usize,
    ill_errors: usize,
    points: usize,
    both_solved: usize,
    both_error: usize,
    baked_capped: usize,
    ref_unreliable: usize,
    max_du: f64,
    max_kkt: f64,
    max_kkt_ill: f64,
    max_cond: f64,
    failures: Vec<String>,
    compiled_problems: usize,
    compiled_points: usize,
    compiled_mismatch: usize,
    slow: Vec<String>,
    prestab: usize,
    kkt_over: Vec<String>,
    ill_wrong: Vec<String>,
    ref_failed_baked_ok: usize,
    /// Points where the reference reported solved with a point that fails the KKT
    /// check (> TOL_KKT_CEILING) and the routine disagreed on the status.
    ref_unverified: usize,
    /// Specs that compiled but whose QP the baker refused (H not numerically PD).
    rejected_at_bake: usize,
    /// Both solved, inputs apart, the routine's answer a verified KKT point (<= 1e-9)
    /// and the reference's not, or the routine's input within 1e-8 of the optimum
    /// refined in double-double and the reference's not.
    ref_less_accurate: Vec<String>,
    /// Of those, the ones decided by the refined optimum.
    ref_refuted_by_refined: usize,
    /// Of `ref_failed_baked_ok`, the points verified by the refined optimum (the f64
    /// KKT residual above 1e-9 on a nearly infeasible QP).
    ref_failed_by_refined: usize,
    beyond_1e8: usize,
    beyond_1e8_max_cond: f64,
    /// Of `beyond_1e8`: the routine's input within 1e-8 of the refined optimum, the
    /// reference's, and the points where the refinement did not give an optimum.
    beyond_1e8_ours_exact: usize,
    beyond_1e8_ref_exact: usize,
    beyond_1e8_unrefined: usize,
    /// REFERENCE §5: problems with an estimator and/or measured disturbances, of them with an
    /// estimator and with measured disturbances, their points, and the largest distance
    /// of a controller's estimate from the replayed filter.
    s5_problems: usize,
    s5_estimator: usize,
    s5_measured: usize,
    s5_points: usize,
    s5_max_est_diff: f64,
    s5_compiled: usize,
}

/// What a controller is given at one point: x (or y with an estimator), v, u(k-1) and
/// the reference window.
type Request = (DVector<f64>, DVector<f64>, DVector<f64>, DVector<f64>);

/// One compiled-subset problem: its files and the requests (what the controller is
/// given: x or y, v, u(k-1), the window) with the baked controller's answers (status;
/// u, then with an estimator x̂ and d̂).
struct Batch {
    name: String,
    /// REFERENCE §5: the step takes y (NY values) and the estimate is answered too.
    has_estimator: bool,
    /// REFERENCE §5: measured disturbances in each request.
    nv: usize,
    files: Vec<emit::OutputFile>,
    requests: Vec<Request>,
    answers: Vec<(i32, Vec<f64>)>,
}

fn within_bounds(c: &Compiled, u: &DVector<f64>) -> bool {
    let qp = &c.qp;
    u.len() == qp.m
        && u.iter()
            .enumerate()
            .all(|(i, v)| v.is_finite() && *v >= qp.u_min[i] && *v <= qp.u_max[i])
}

fn rel_diff(a: &DVector<f64>, b: &DVector<f64>) -> f64 {
    a.iter()
        .zip(b.iter())
        .map(|(p, q)| {
            let d = (p - q).abs() / q.abs().max(1.0);
            if d.is_nan() { f64::INFINITY } else { d }
        })
        .fold(0.0, f64::max)
}

/// Draws `count` problems (every one compiled, so that the sequence and the numbering do
/// not depend on `shard`) and checks those whose number `idx` has `idx % shard.1 ==
/// shard.0`.
fn run(
    count: usize,
    seed: u64,
    compiled_every: usize,
    sizes: Sizes,
    shard: (usize, usize),
) -> (Stats, Vec<Batch>) {
    let mut st = Stats::default();
    let mut batches = Vec::new();
    let mut rng = Rng::new(seed);
    while st.problems < count && st.drawn < count * 4 {
        st.drawn += 1;
        let name = format!("p{}", st.problems);
        let drawn = random_spec(&mut rng, &name, sizes);
        // REFERENCE §5 on a share of them, from a generator of its own (the base specs stay
        // the same sequence).
        let mut rng5 =
            Rng::new(seed.rotate_left(17) ^ (st.drawn as u64).wrapping_mul(0x9E37_79B9_7F4A_7C15));
        let drawn = add_section5(&mut rng5, drawn, section5_share());
        let compiled = match pipeline::compile_bytes(drawn.yaml.as_bytes()) {
            Ok(c) => c,
            Err(e) => {
                st.rejected += 1;
                if st.rejected_examples.len() < 5 {
                    st.rejected_examples
                        .push(format!("{} ({})", e.message, drawn.features));
                }
                continue;
            }
        };
        let idx = st.problems;
        st.problems += 1;
        st.by_plant[match drawn.plant {
            Plant::Stable => 0,
            Plant::Marginal => 1,
            Plant::Unstable => 2,
        }] += 1;
        if idx % shard.1 != shard.0 {
            continue;
        }
        let tag = format!("problem {idx} [{}]", drawn.features);
        let t_problem = std::time::Instant::now();
        let failures_before = st.failures.len() + st.kkt_over.len() + st.ill_wrong.len();
        let baked = match bake(&compiled.qp, &compiled.problem) {
            Ok(b) => b,
            Err(e) => {
                // The generator refuses the spec with an error (a Hessian that is not
                // numerically positive definite): no controller, so nothing to compare.
                st.rejected_at_bake += 1;
                if st.rejected_examples.len() < 5 {
                    st.rejected_examples
                        .push(format!("bake: {e} ({})", drawn.features));
                }
                continue;
            }
        };
        // The problem's intrinsic conditioning: cond(H) of the plain condensed QP (when
        // the QP in use is pre-stabilised, its own cond(H) says little about the
        // constraint rows, which carry the change of basis).
        let cond = match &compiled.qp.u_map {
            Some(map) => map.cond_plain.max(baked.h_condition),
            None => baked.h_condition,
        };
        if compiled.qp.u_map.is_some() {
            st.prestab += 1;
        }
        st.max_cond = st.max_cond.max(cond);
        let ill = cond > COND_LIMIT;
        if ill {
            st.ill += 1;
        }
        let Ok(mut reference) = ReferenceEngine::new(compiled.qp.clone()) else {
            st.failures.push(format!("{tag}: no reference engine"));
            continue;
        };
        let p = &compiled.problem;
        // REFERENCE §5: θ's state part is (x̂, d̂, v). The bare-QP engines work on θ (the
        // θ-level baked engine takes the whole state part); `ctrl` is the controller
        // the generated code is (it takes y with an estimator, and v), and `filter`
        // the REFERENCE §5 Kalman filter replayed here, independently of the library.
        let s5 = p.estimator.is_some() || p.nv() > 0;
        if s5 {
            st.s5_problems += 1;
            st.s5_estimator += usize::from(p.estimator.is_some());
            st.s5_measured += usize::from(p.nv() > 0);
        }
        let mut warm = BakedEngine::new(&baked).theta_level();
        let mut ctrl = BakedEngine::new(&baked);
        let mut filter = Filter::new(p);
        let mut rng_v = Rng::new(seed ^ 0x0005_0005 ^ idx as u64);
        let mut cold = BakedEngine::new(&baked);
        cold.set_cold(true);
        // The warm engine's whole z: `warm.step` returns the first move only, and
        // `warm_full` solves the same θ sequence from the same warm starts, so its z is
        // the step's solution (the one whose status `sb` is).
        let mut warm_full = BakedEngine::new(&baked);
        let with_compiled = compiled_every > 0 && idx % compiled_every == 0;
        let mut requests = Vec::new();
        let mut answers = Vec::new();

        // The points: the reference closed loop, then random states (with an
        // estimator: random measurements, through which the filters step).
        let mut x = p.simulation.x0.clone();
        let mut u_prev = p.simulation.u_prev.clone();
        let randoms = random_samples(&compiled, RANDOM_STATES, seed ^ (idx as u64 + 1));
        for k in 0..LOOP_STEPS + randoms.len() {
            // What the controller is given: x(k), or y(k) with an estimator; v(k).
            let (meas, uk, wk, v) = if k < LOOP_STEPS {
                let v = p.measured_at(k as u64);
                let meas = if p.estimator.is_some() {
                    // D = 0 with an estimator.
                    &p.c * &x + p.dv() * &v
                } else {
                    x.clone()
                };
                (meas, u_prev.clone(), p.reference_window(k as u64), v)
            } else {
                let (meas, uk, wk) = randoms[k - LOOP_STEPS].clone();
                let v = DVector::from_fn(p.nv(), |_, _| rng_v.range(-1.5, 1.5));
                (meas, uk, wk, v)
            };
            // The state part of θ: the controller's own estimate (and v).
            let (xk, ctrl_answer) = if s5 {
                ctrl.set_measured(&v);
                let (uc, sc, _) = ctrl.step(&meas, &uk, &wk);
                let est = ctrl.estimate();
                if let Some(f) = filter.as_mut() {
                    let z = f.update(&meas, &uk, &v);
                    let e = est.clone().unwrap_or_else(|| DVector::zeros(0));
                    let d = if e.len() == z.len() {
                        (&e - &z).amax() / z.amax().max(1.0)
                    } else {
                        f64::INFINITY
                    };
                    st.s5_max_est_diff = st.s5_max_est_diff.max(d);
                    if d.is_nan() || d > TOL_EST {
                        st.failures.push(format!(
                            "{tag} point {k}: the controller's estimate is {d:.2e} from the replayed REFERENCE §5 filter\n{}",
                            drawn.yaml
                        ));
                    }
                }
                let state_part: Vec<f64> = match &est {
                    Some(e) => e.iter().chain(v.iter()).copied().collect(),
                    None => meas.iter().chain(v.iter()).copied().collect(),
                };
                let mut answer: Vec<f64> = uc.iter().copied().collect();
                answer.extend(est.iter().flat_map(|e| e.iter().copied()));
                (DVector::from_vec(state_part), Some((sc, uc, answer)))
            } else {
                (meas.clone(), None)
            };
            let theta = compiled.qp.theta(&xk, &uk, &wk);
            let rs = reference.solve(&theta);
            let (ub, sb, _) = warm.step(&xk, &uk, &wk);
            let zs = cold.solve(&theta);
            let wf = warm_full.solve(&theta);
            st.points += 1;
            if ill {
                st.ill_points += 1;
            }
            // The controller is the θ-level routine on its own estimate, bit for bit.
            let answer = match ctrl_answer {
                Some((sc, uc, answer)) => {
                    st.s5_points += 1;
                    if sc != sb
                        || uc
                            .iter()
                            .zip(ub.iter())
                            .any(|(a, b)| a.to_bits() != b.to_bits())
                    {
                        st.failures.push(format!(
                            "{tag} point {k}: the controller answers {sc} {uc} but the routine at its θ {sb} {ub}"
                        ));
                    }
                    (sc, answer)
                }
                None => (sb, ub.iter().copied().collect()),
            };
            if with_compiled {
                requests.push((meas.clone(), v.clone(), uk.clone(), wk.clone()));
                answers.push(answer);
            }
            if !within_bounds(&compiled, &ub) {
                st.failures.push(format!(
                    "{tag} point {k}: input {ub} not finite or out of bounds"
                ));
            }
            if sb == 2 || zs.status == 2 {
                st.baked_capped += 1;
            }
            let ref_ok = rs.status == 0;
            if rs.status > 0 {
                st.ref_unreliable += 1;
            }
            if ill {
                if sb == 0 {
                    st.ill_solved += 1;
                    let kkt = kkt_residual(&compiled.qp, &theta, &zs.z);
                    st.max_kkt_ill = st.max_kkt_ill.max(kkt);
                    if zs.status == 0 && kkt > TOL_KKT_ILL {
                        st.ill_wrong.push(format!(
                            "{tag} point {k}: cond {cond:.2e}, reported solved with KKT residual {kkt:.2e}"
                        ));
                    }
                } else if sb < 0 {
                    st.ill_errors += 1;
                }
            } else if sb < 0 && rs.status < 0 {
                st.both_error += 1;
            } else if sb == 0 && ref_ok {
                st.both_solved += 1;
                let d = rel_diff(&ub, &rs.u);
                st.max_du = st.max_du.max(d);
                // Both of the routine's claims: the warm step's and the cold solve's.
                let kkt_of = |z: &nalgebra::DVector<f64>| kkt_residual(&compiled.qp, &theta, z);
                let kkt = match (wf.status == 0, zs.status == 0) {
                    (true, true) => kkt_of(&wf.z).max(kkt_of(&zs.z)),
                    (true, false) => kkt_of(&wf.z),
                    (false, true) => kkt_of(&zs.z),
                    (false, false) => 0.0,
                };
                st.max_kkt = st.max_kkt.max(kkt);
                if d > TOL_U {
                    st.beyond_1e8 += 1;
                    st.beyond_1e8_max_cond = st.beyond_1e8_max_cond.max(cond);
                    // Which of the two is within 1e-8 of the optimum refined in
                    // double-double (on the routine's active set)?
                    match refined_optimum(&compiled.qp, &theta, &wf.z) {
                        Some(t) => {
                            let tu = t.rows(0, rs.u.len()).into_owned();
                            st.beyond_1e8_ours_exact += usize::from(rel_diff(&ub, &tu) <= TOL_U);
                            st.beyond_1e8_ref_exact += usize::from(rel_diff(&rs.u, &tu) <= TOL_U);
                        }
                        None => st.beyond_1e8_unrefined += 1,
                    }
                }
                // Agreement within 1e-8, or within what the conditioning allows
                // (4 ε cond(H)) when the baked answer is itself a KKT point.
                let tol_u = TOL_U.max(4.0 * f64::EPSILON * cond);
                if kkt > TOL_KKT {
                    st.kkt_over.push(format!(
                        "{tag} point {k}: cond {cond:.2e}, |du| {d:.2e}, KKT {kkt:.2e}"
                    ));
                }
                // A difference where the routine's answer is a verified KKT point and
                // the reference's is not: the independent certificate sides with the
                // routine (the reference's polish fell back to Clarabel's point).
                let mut ref_worse = d > tol_u
                    && kkt <= TOL_KKT
                    && kkt_residual(&compiled.qp, &theta, &rs.z) > TOL_KKT;
                // Both KKT points to their f64 residuals (badly scaled data): the
                // optimum refined in double-double on the routine's active set decides.
                if !ref_worse
                    && d > tol_u
                    && kkt <= TOL_KKT
                    && let Some(t) = refined_optimum(&compiled.qp, &theta, &zs.z)
                {
                    let tu = t.rows(0, rs.u.len()).into_owned();
                    let (e_ours, e_ref) = (rel_diff(&ub, &tu), rel_diff(&rs.u, &tu));
                    if e_ours <= TOL_U && e_ref > tol_u {
                        ref_worse = true;
                        st.ref_refuted_by_refined += 1;
                    }
                }
                if ref_worse {
                    st.ref_less_accurate.push(format!(
                        "{tag} point {k}: cond {cond:.2e}, |du| {d:.2e}, baked KKT {kkt:.2e}"
                    ));
                } else if d > tol_u || kkt > TOL_KKT_CEILING {
                    st.failures.push(format!(
                        "{tag} point {k}: cond {cond:.2e}, |du| {d:.2e}, KKT {kkt:.2e}, ref '{}' \n{}",
                        rs.solver_status, drawn.yaml
                    ));
                }
            } else if sb == 0 && (rs.status == -3 || rs.status == -1) {
                // The reference failed numerically or claims infeasibility: the baked
                // answer must be a KKT point (its primal feasibility to 1e-9 then also
                // refutes the infeasibility claim, seen from Clarabel on badly scaled
                // soft-constrained QPs, which are always feasible).
                let kkt = kkt_residual(&compiled.qp, &theta, &wf.z);
                st.max_kkt = st.max_kkt.max(kkt);
                // On a nearly infeasible QP (|z| ~ 1e6) the f64 residual can miss 1e-9
                // where the answer is the optimum: the refined optimum then decides.
                let refined_ok = kkt > TOL_KKT
                    && refined_optimum(&compiled.qp, &theta, &wf.z)
                        .is_some_and(|t| rel_diff(&ub, &t.rows(0, ub.len()).into_owned()) <= TOL_U);
                if kkt <= TOL_KKT || refined_ok {
                    st.ref_failed_baked_ok += 1;
                    st.ref_failed_by_refined += usize::from(refined_ok);
                } else {
                    st.failures.push(format!(
                        "{tag} point {k}: cond {cond:.2e}, reference failed ('{}'), baked KKT {kkt:.2e}",
                        rs.solver_status
                    ));
                }
            } else if rs.status > 0 || sb > 0 {
                // The reference is only almost solved, or the baked cap (2000) bound.
            } else if rs.status == 0 && kkt_residual(&compiled.qp, &theta, &rs.z) > TOL_KKT_CEILING
            {
                // The reference says solved but its own point is not a KKT point (a
                // nearly infeasible QP, |z| huge): no ground truth to hold the routine to.
                st.ref_unverified += 1;
            } else {
                st.failures.push(format!(
                    "{tag} point {k}: cond {cond:.2e}, status baked {sb} vs reference {} ('{}')\n{}",
                    rs.status, rs.solver_status, drawn.yaml
                ));
            }
            if k < LOOP_STEPS {
                let u_apply = if rs.status >= 0 {
                    rs.u.clone()
                } else {
                    ub.clone()
                };
                x = &p.simulation.plant_a * &x + &p.simulation.plant_b * &u_apply;
                if p.nv() > 0 {
                    x += p.bv() * &v;
                }
                u_prev = u_apply;
            }
        }
        // `MPC_DIFF_DUMP=<dir>` keeps the spec of every problem with a failure or a
        // KKT residual above 1e-9, for replaying it alone (`mpc-gen verify <dir>/pN.yaml`).
        if st.failures.len() + st.kkt_over.len() + st.ill_wrong.len() > failures_before
            && let Ok(dir) = std::env::var("MPC_DIFF_DUMP")
        {
            let _ = std::fs::create_dir_all(&dir);
            let _ = std::fs::write(format!("{dir}/p{idx}.yaml"), &drawn.yaml);
        }
        let el = t_problem.elapsed().as_secs_f64();
        if el > 1.0 {
            st.slow.push(format!(
                "{tag}: {el:.1} s, nz {}, rows {}, cond {cond:.1e}",
                compiled.qp.nz,
                compiled.qp.n_ineq()
            ));
        }
        if with_compiled {
            match emit::generate(
                &compiled,
                Langs {
                    rust: true,
                    c: true,
                },
            ) {
                Ok(files) => {
                    st.s5_compiled += usize::from(s5);
                    batches.push(Batch {
                        name: p.name.clone(),
                        has_estimator: p.estimator.is_some(),
                        nv: p.nv(),
                        files,
                        requests,
                        answers,
                    })
                }
                Err(e) => st.failures.push(format!("{tag}: generate failed: {e}")),
            }
        }
    }
    (st, batches)
}

fn hex(v: f64) -> String {
    format!("{:016x}", v.to_bits())
}

fn request_text(batches: &[Batch]) -> String {
    let mut s = String::new();
    for (i, b) in batches.iter().enumerate() {
        for (x, v, u, w) in &b.requests {
            let _ = write!(s, "{i}");
            for v in x.iter().chain(v.iter()).chain(u.iter()).chain(w.iter()) {
                let _ = write!(s, " {}", hex(*v));
            }
            s.push('\n');
        }
    }
    s
}

fn c_batch_source(batches: &[Batch]) -> String {
    let mut s = String::from(
        "/* mpc-codegen tests/differential.rs: several controllers in one program. */\n\
         #include <stdio.h>\n#include <string.h>\n",
    );
    for b in batches {
        let _ = writeln!(s, "#include \"{}.h\"", b.name);
    }
    s.push_str(
        "static int rd(double *v) { unsigned long long b; if (scanf(\"%llx\", &b) != 1) return 1; memcpy(v, &b, sizeof *v); return 0; }\n\
         static void wr(double v) { unsigned long long b; memcpy(&b, &v, sizeof b); printf(\" %016llx\", b); }\n",
    );
    for b in batches {
        let n = &b.name;
        let up = n.to_uppercase();
        // REFERENCE §5: y instead of x with an estimator; v before the step; the estimate
        // after it.
        let meas = if b.has_estimator { "NY" } else { "NX" };
        let (v_decl, v_read) = if b.nv > 0 {
            (
                format!(" {n}_real vm[{up}_NV];"),
                format!(
                    "for (i = 0; i < {up}_NV; ++i) {{ if (rd(&v)) return 1; vm[i] = v; }}\n\
                     {n}_set_measured(&ws_{n}, vm);\n"
                ),
            )
        } else {
            (String::new(), String::new())
        };
        let (e_decl, e_write) = if b.has_estimator {
            (
                format!(" {n}_real xh[{up}_NX], dh[{up}_ND + 1];"),
                format!(
                    "{n}_estimate(&ws_{n}, xh, dh);\n\
                     for (i = 0; i < {up}_NX; ++i) wr(xh[i]);\n\
                     for (i = 0; i < {up}_ND; ++i) wr(dh[i]);\n"
                ),
            )
        } else {
            (String::new(), String::new())
        };
        let _ = write!(
            s,
            "static {n}_workspace ws_{n};\n\
             static int run_{n}(void) {{\n\
             static int init = 0; {n}_real x[{up}_{meas}], r[{up}_WINDOW], u[{up}_NU];{v_decl}{e_decl} double v; int i, st;\n\
             if (!init) {{ {n}_init(&ws_{n}); init = 1; }}\n\
             for (i = 0; i < {up}_{meas}; ++i) {{ if (rd(&v)) return 1; x[i] = v; }}\n\
             {v_read}\
             for (i = 0; i < {up}_NU; ++i) {{ if (rd(&v)) return 1; ws_{n}.u_prev[i] = v; }}\n\
             for (i = 0; i < {up}_WINDOW; ++i) {{ if (rd(&v)) return 1; r[i] = v; }}\n\
             st = {n}_step(&ws_{n}, x, r, u);\n\
             printf(\"%d\", st);\n\
             for (i = 0; i < {up}_NU; ++i) wr(u[i]);\n\
             {e_write}\
             printf(\"\\n\");\n\
             return 0;\n}}\n"
        );
    }
    s.push_str("int main(void) {\n int id;\n while (scanf(\"%d\", &id) == 1) {\n  switch (id) {\n");
    for (i, b) in batches.iter().enumerate() {
        let _ = writeln!(s, "  case {i}: if (run_{}()) return 1; break;", b.name);
    }
    s.push_str("  default: return 1;\n  }\n }\n return 0;\n}\n");
    s
}

fn rust_batch_source(batches: &[Batch]) -> String {
    let mut s =
        String::from("// mpc-codegen tests/differential.rs: several controllers in one program.\n");
    for b in batches {
        let _ = writeln!(s, "#[path = \"{0}.rs\"]\nmod {0};", b.name);
    }
    s.push_str(
        "use std::io::{BufRead, Write};\n\
         fn bits(s: &str) -> f64 { f64::from_bits(u64::from_str_radix(s, 16).unwrap_or(0x7ff8_0000_0000_0000)) }\n\
         fn main() {\n\
         let stdin = std::io::stdin();\n\
         let mut out = std::io::BufWriter::new(std::io::stdout().lock());\n",
    );
    for b in batches {
        let _ = writeln!(s, "let mut c_{0} = {0}::Controller::new();", b.name);
    }
    s.push_str(
        "for line in stdin.lock().lines() {\n\
         let Ok(line) = line else { break };\n\
         let mut it = line.split_whitespace();\n\
         let id: usize = it.next().and_then(|t| t.parse().ok()).unwrap_or(usize::MAX);\n\
         let v: Vec<f64> = it.map(bits).collect();\n\
         match id {\n",
    );
    for (i, b) in batches.iter().enumerate() {
        let n = &b.name;
        // REFERENCE §5: y instead of x with an estimator; v before the step; the estimate
        // after it.
        let meas = if b.has_estimator { "NY" } else { "NX" };
        let v_read = if b.nv > 0 {
            format!(
                "let mut vm = [0.0; {n}::NV];\n\
                 vm.copy_from_slice(&v[{n}::{meas}..{n}::{meas} + {n}::NV]);\n\
                 c_{n}.set_measured(&vm);\n"
            )
        } else {
            String::new()
        };
        let e_write = if b.has_estimator {
            format!(
                "let (xh, dh) = c_{n}.estimate();\n\
                 for e in xh.iter().chain(dh.iter()) {{ let _ = write!(out, \" {{:016x}}\", e.to_bits()); }}\n"
            )
        } else {
            String::new()
        };
        let _ = write!(
            s,
            "{i} => {{\n\
             const O: usize = {n}::{meas} + {n}::NV;\n\
             let mut x = [0.0; {n}::{meas}]; let mut up = [0.0; {n}::NU]; let mut r = [0.0; {n}::WINDOW];\n\
             x.copy_from_slice(&v[..{n}::{meas}]);\n\
             {v_read}\
             up.copy_from_slice(&v[O..O + {n}::NU]);\n\
             r.copy_from_slice(&v[O + {n}::NU..]);\n\
             c_{n}.set_u_prev(&up);\n\
             let (u, st) = c_{n}.step(&x, &r);\n\
             let _ = write!(out, \"{{}}\", st);\n\
             for ui in u {{ let _ = write!(out, \" {{:016x}}\", ui.to_bits()); }}\n\
             {e_write}\
             let _ = writeln!(out);\n\
             }}\n"
        );
    }
    s.push_str("_ => break,\n}\n}\nlet _ = out.flush();\n}\n");
    s
}

/// Builds and runs one batch program; returns (points compared, mismatches).
fn run_batch(batches: &[Batch], lang: &str) -> Result<(usize, usize), String> {
    // One folder per call: the shards run side by side in this process, so the pid
    // alone does not separate them.
    static NEXT: std::sync::atomic::AtomicUsize = std::sync::atomic::AtomicUsize::new(0);
    let dir = std::env::temp_dir().join(format!(
        "mpc-diff-{lang}-{}-{}",
        std::process::id(),
        NEXT.fetch_add(1, std::sync::atomic::Ordering::SeqCst)
    ));
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).map_err(|e| e.to_string())?;
    for b in batches {
        for f in &b.files {
            std::fs::write(dir.join(&f.name), &f.contents).map_err(|e| e.to_string())?;
        }
    }
    let exe = dir.join("batch");
    let status = if lang == "c" {
        let main = dir.join("main.c");
        std::fs::write(&main, c_batch_source(batches)).map_err(|e| e.to_string())?;
        let cc = std::env::var("CC").unwrap_or_else(|_| "cc".into());
        let mut cmd = Command::new(&cc);
        cmd.args(["-std=c99", "-O2", "-I"])
            .arg(&dir)
            .arg("-o")
            .arg(&exe)
            .arg(&main);
        for b in batches {
            cmd.arg(dir.join(format!("{}.c", b.name)));
        }
        cmd.output()
    } else {
        let main = dir.join("main.rs");
        std::fs::write(&main, rust_batch_source(batches)).map_err(|e| e.to_string())?;
        Command::new(std::env::var("RUSTC").unwrap_or_else(|_| "rustc".into()))
            .args([
                "--edition=2021",
                "-O",
                "--crate-name",
                "mpc_diff_batch",
                "-o",
            ])
            .arg(&exe)
            .arg(&main)
            .output()
    }
    .map_err(|e| e.to_string())?;
    if !status.status.success() {
        return Err(format!(
            "{lang} batch build failed:\n{}",
            String::from_utf8_lossy(&status.stderr)
        ));
    }
    let mut child = Command::new(&exe)
        .stdin(Stdio::piped())
        .stdout(Stdio::piped())
        .spawn()
        .map_err(|e| e.to_string())?;
    let input = request_text(batches);
    let mut stdin = child.stdin.take().ok_or("stdin")?;
    let writer = std::thread::spawn(move || {
        let _ = stdin.write_all(input.as_bytes());
    });
    let out = child.wait_with_output().map_err(|e| e.to_string())?;
    let _ = writer.join();
    let text = String::from_utf8_lossy(&out.stdout).into_owned();
    let mut lines = text.lines();
    let (mut points, mut mismatches) = (0, 0);
    for b in batches {
        for (k, (s_exp, u_exp)) in b.answers.iter().enumerate() {
            points += 1;
            let Some(line) = lines.next() else {
                mismatches += 1;
                continue;
            };
            let mut it = line.split_whitespace();
            let s: i32 = it.next().and_then(|t| t.parse().ok()).unwrap_or(i32::MIN);
            let u: Vec<u64> = it.filter_map(|t| u64::from_str_radix(t, 16).ok()).collect();
            let exp: Vec<u64> = u_exp.iter().map(|v| v.to_bits()).collect();
            if s != *s_exp || u != exp {
                mismatches += 1;
                eprintln!(
                    "{lang} {} point {k}: {s} {u:x?} vs baked {s_exp} {exp:x?}",
                    b.name
                );
            }
        }
    }
    let _ = std::fs::remove_dir_all(&dir);
    Ok((points, mismatches))
}

fn report(st: &Stats, label: &str) {
    println!("differential testing ({label})");
    println!(
        "  problems {} (drawn {}, rejected by the front end {}, refused by the baker {}), stable/marginal/unstable {:?}",
        st.problems, st.drawn, st.rejected, st.rejected_at_bake, st.by_plant
    );
    for r in &st.rejected_examples {
        println!("    rejected e.g.: {r}");
    }
    println!(
        "  points {} (closed loop {} + random {} per problem)",
        st.points, LOOP_STEPS, RANDOM_STATES
    );
    println!(
        "  cond(H) <= 1e8: both solved {}, both error {}, max |du| {:.2e}, max KKT residual {:.2e}",
        st.both_solved, st.both_error, st.max_du, st.max_kkt
    );
    println!(
        "  inputs differing by more than 1e-8: {} (largest cond(H) among them {:.2e}, all within 4 eps cond(H)); within 1e-8 of the optimum refined in double-double: the routine {}, the reference {} (no refined optimum at {})",
        st.beyond_1e8,
        st.beyond_1e8_max_cond,
        st.beyond_1e8_ours_exact,
        st.beyond_1e8_ref_exact,
        st.beyond_1e8_unrefined
    );
    println!(
        "  reference only almost solved {}, reference failed but baked a verified KKT point {} ({} verified by the refined optimum), reference 'solved' without a KKT point where baked disagrees {}, iteration cap bound {}",
        st.ref_unreliable,
        st.ref_failed_baked_ok,
        st.ref_failed_by_refined,
        st.ref_unverified,
        st.baked_capped
    );
    println!(
        "  cond(H) > 1e8: {} problems, {} points ({} solved, max KKT residual {:.2e}; {} errors); max cond {:.2e}",
        st.ill, st.ill_points, st.ill_solved, st.max_kkt_ill, st.ill_errors, st.max_cond
    );
    println!(
        "  REFERENCE §5: {} problems ({} with an estimator, {} with measured disturbances), {} points; controller estimate vs the replayed filter max {:.2e}",
        st.s5_problems, st.s5_estimator, st.s5_measured, st.s5_points, st.s5_max_est_diff
    );
    println!(
        "  compiled (C and Rust batches): {} problems ({} with REFERENCE §5), {} points per language, {} mismatches",
        st.compiled_problems, st.s5_compiled, st.compiled_points, st.compiled_mismatch
    );
    println!(
        "  pre-stabilised QPs {}; above cond 1e8, answers reported solved with KKT residual > 1e-6: {}",
        st.prestab,
        st.ill_wrong.len()
    );
    for w in st.ill_wrong.iter().take(10) {
        println!("    ill: {w}");
    }
    println!(
        "  cond(H) <= 1e8, KKT residual above 1e-9 (below the 1e-6 ceiling): {}",
        st.kkt_over.len()
    );
    for w in st.kkt_over.iter().take(10) {
        println!("    kkt: {w}");
    }
    println!(
        "  inputs apart where only the routine's answer is a verified KKT point, or only it matches the refined optimum (reference less accurate): {} ({} by the refined optimum)",
        st.ref_less_accurate.len(),
        st.ref_refuted_by_refined
    );
    for w in st.ref_less_accurate.iter().take(10) {
        println!("    ref: {w}");
    }
    println!("  failures {}", st.failures.len());
    for f in st.failures.iter().take(40) {
        println!("  FAIL {}", f.lines().next().unwrap_or(""));
    }
    if let Some(f) = st.failures.first() {
        println!("first failure in full:\n{f}");
    }
    for s in &st.slow {
        println!("  slow: {s}");
    }
}

fn full_run(
    count: usize,
    seed: u64,
    compiled_every: usize,
    sizes: Sizes,
    shard: (usize, usize),
    label: &str,
) {
    let t0 = std::time::Instant::now();
    let (mut st, batches) = run(count, seed, compiled_every, sizes, shard);
    // Batches of at most 12 controllers per program.
    for lang in ["c", "rust"] {
        let tool = if lang == "c" {
            std::env::var("CC").unwrap_or_else(|_| "cc".into())
        } else {
            "rustc".into()
        };
        if !optional_tool(have_tool(&tool), &tool, "the compiled engines of this test") {
            continue;
        }
        for chunk in batches.chunks(12) {
            match run_batch(chunk, lang) {
                Ok((pts, mis)) => {
                    st.compiled_points += if lang == "c" { pts } else { 0 };
                    st.compiled_mismatch += mis;
                }
                Err(e) => st.failures.push(e),
            }
        }
    }
    st.compiled_problems = batches.len();
    report(&st, label);
    println!("  time {:.1} s", t0.elapsed().as_secs_f64());
    assert!(st.problems >= count * 9 / 10, "too many specs rejected");
    // A shard that checked nothing would pass: each one checks its share of the points
    // (every problem has LOOP_STEPS closed-loop points at least) and compiles some.
    assert!(
        st.points >= LOOP_STEPS * count / shard.1 * 8 / 10,
        "only {} points checked",
        st.points
    );
    assert!(
        compiled_every == 0 || !batches.is_empty(),
        "no problem was compiled"
    );
    assert!(st.failures.is_empty(), "{} failures", st.failures.len());
    // Above cond(H) 1e8 a controller never reports "solved" (status 0): it reports
    // STATUS_ILL_CONDITIONED (1), so no wrong answer is ever reported as solved.
    assert!(
        st.ill_wrong.is_empty(),
        "{} ill-conditioned wrong answers reported as solved",
        st.ill_wrong.len()
    );
}

/// The CI run's even-numbered problems (`differential_ci_odd` checks the others: the
/// two together are the whole sequence of `CI_PROBLEMS`).
#[test]
fn differential_ci_even() {
    full_run(
        CI_PROBLEMS,
        0x5eed_0007,
        COMPILED_EVERY,
        CI,
        (0, 2),
        "CI run, even-numbered problems",
    );
}

/// The CI run's odd-numbered problems.
#[test]
fn differential_ci_odd() {
    full_run(
        CI_PROBLEMS,
        0x5eed_0007,
        COMPILED_EVERY,
        CI,
        (1, 2),
        "CI run, odd-numbered problems",
    );
}

#[test]
#[ignore = "large run: MPC_DIFF_COUNT=20000 cargo test --release --test it differential:: -- --ignored --nocapture"]
fn differential_large() {
    let env = |k: &str, d: u64| {
        std::env::var(k)
            .ok()
            .and_then(|v| v.parse().ok())
            .unwrap_or(d)
    };
    let count = env("MPC_DIFF_COUNT", 20_000) as usize;
    let seed = env("MPC_DIFF_SEED", 0xb16_5eed);
    let every = env("MPC_DIFF_COMPILED_EVERY", 200) as usize;
    let sizes = if env("MPC_DIFF_FULL", 0) == 1 {
        FULL
    } else {
        CI
    };
    full_run(
        count,
        seed,
        every,
        sizes,
        (0, 1),
        &format!("large run, seed {seed:#x}"),
    );
}
