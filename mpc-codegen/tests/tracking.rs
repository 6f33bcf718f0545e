//! MPC for tracking (`constraints.terminal: tracking`): recursive feasibility under
//! setpoint jumps, hard constraints met at every step, and convergence to the
//! admissible steady state whose output is closest to the setpoint in the offset
//! weight — checked against an independent small QP (Clarabel on the steady-state
//! equations directly), with the reference engine and the baked routine.

use crate::reuse;
use clarabel::algebra::CscMatrix;
use clarabel::solver::{
    DefaultSettingsBuilder, DefaultSolver, IPSolver, NonnegativeConeT, SolverStatus, ZeroConeT,
};

use mpc_codegen::engine::baked::BakedEngine;
use mpc_codegen::engine::reference::ReferenceEngine;
use mpc_codegen::pipeline::{Compiled, compile_bytes};
use mpc_codegen::problem::Problem;
use mpc_codegen::sim::simulate;
use mpc_codegen::trace::Trace;
use nalgebra::{DMatrix, DVector};

/// The double integrator of the issue (setpoints 0, 4.5, -4.5, 7 held 25 steps).
fn double_integrator(terminal: &str, extra: &str) -> String {
    format!(
        "name: tracking_jump
dt: 1.0
A: [[1.0, 1.0], [0.0, 1.0]]
B: [[0.5], [1.0]]
C: [[1.0, 0.0]]
Q: {{diag: [1.0, 0.1]}}
R: 1.0
N: 5
constraints:
  u: {{min: [-0.5], max: [0.5]}}
  x: {{min: [-5.0, -1.0], max: [5.0, 1.0]}}
  terminal: {terminal}
trajectory:
  points: [[0.0], [4.5], [-4.5], [7.0]]
  hold: 25
  preview: false
simulation:
  steps: 100
{extra}"
    )
}

fn compile(text: &str) -> Compiled {
    match compile_bytes(text.as_bytes()) {
        Ok(c) => c,
        Err(e) => panic!("spec rejected: {e}\n{text}"),
    }
}

fn reference_trace(c: &Compiled, steps: usize) -> Trace {
    let mut eng = ReferenceEngine::controller(c.qp.clone(), &c.problem).expect("reference engine");
    simulate(&c.problem, steps, &mut eng)
}

fn baked_trace(c: &Compiled, steps: usize) -> Trace {
    let mut eng = BakedEngine::from_qp(&c.qp, &c.problem).expect("bake");
    simulate(&c.problem, steps, &mut eng)
}

/// Largest violation of a hard x, u or y bound along the trace (<= 0 when all met).
fn worst_violation(pb: &Problem, tr: &Trace) -> f64 {
    let mut worst = f64::NEG_INFINITY;
    let cons = &pb.constraints;
    let mut check = |v: &DVector<f64>, b: &Option<mpc_codegen::problem::Bounds>| {
        if let Some(b) = b {
            for i in 0..v.len() {
                worst = worst.max(b.min[i] - v[i]).max(v[i] - b.max[i]);
            }
        }
    };
    for (k, row) in tr.rows.iter().enumerate() {
        check(&row.u, &cons.u);
        if k > 0 {
            check(&row.x, &cons.x);
            check(&row.y, &cons.y);
        }
    }
    worst
}

/// `argmin (ys - r)' T (ys - r)` over the steady states (xs, us) of the model, with every
/// hard x, u, y bound `a'w <= b` contracted to `a'w <= b - (1 - λ)(b - a'w_c)` about
/// the steady state `w_c` the controller documents (from `check`), solved by Clarabel
/// on `[A - I, B] (xs, us) = 0` directly. Returns ys (unique: T > 0). No regulariser
/// on (xs, us): a `1e-9 ‖(xs, us)‖²` term, used before, moved AFTI-16's optimum by
/// ~1e-5 (its steady states reach forward speeds of thousands of ft/s).
fn expected_output(
    pb: &Problem,
    t: &DMatrix<f64>,
    lambda: f64,
    wc: &DVector<f64>,
    r: &DVector<f64>,
) -> DVector<f64> {
    expected_steady(pb, t, lambda, wc, r).0
}

/// [`expected_output`]'s ys with the steady state (xs, us) that gives it.
fn expected_steady(
    pb: &Problem,
    t: &DMatrix<f64>,
    lambda: f64,
    wc: &DVector<f64>,
    r: &DVector<f64>,
) -> (DVector<f64>, DVector<f64>) {
    let (n, m, p) = (pb.nx(), pb.nu(), pb.ny());
    let nv = n + m;
    // ys = Cy v, v = (xs, us).
    let mut cy = DMatrix::zeros(p, nv);
    cy.view_mut((0, 0), (p, n)).copy_from(&pb.c);
    cy.view_mut((0, n), (p, m)).copy_from(&pb.d);
    let h = cy.transpose() * t * &cy * 2.0;
    let q = -(cy.transpose() * t * r) * 2.0;
    // Rows: equalities first, then the contracted bounds.
    let mut a_rows: Vec<DVector<f64>> = Vec::new();
    let mut b_rows: Vec<f64> = Vec::new();
    for i in 0..n {
        let mut row = DVector::zeros(nv);
        for j in 0..n {
            row[j] = pb.a[(i, j)] - if i == j { 1.0 } else { 0.0 };
        }
        for j in 0..m {
            row[n + j] = pb.b[(i, j)];
        }
        a_rows.push(row);
        b_rows.push(0.0);
    }
    let mut push = |sel: DVector<f64>, b: f64| {
        if b.is_finite() {
            let bt = b - (1.0 - lambda) * (b - sel.dot(wc));
            a_rows.push(sel);
            b_rows.push(bt);
        }
    };
    let cons = &pb.constraints;
    let unit = |k: usize| {
        let mut e = DVector::zeros(nv);
        e[k] = 1.0;
        e
    };
    if let Some(b) = &cons.x {
        for i in 0..n {
            push(unit(i), b.max[i]);
            push(-unit(i), -b.min[i]);
        }
    }
    if let Some(b) = &cons.u {
        for i in 0..m {
            push(unit(n + i), b.max[i]);
            push(-unit(n + i), -b.min[i]);
        }
    }
    if let Some(b) = &cons.y {
        for i in 0..p {
            let row = cy.row(i).transpose();
            push(row.clone(), b.max[i]);
            push(-row, -b.min[i]);
        }
    }
    let nr = a_rows.len();
    let a = DMatrix::from_fn(nr, nv, |i, j| a_rows[i][j]);
    let csc = |m: &DMatrix<f64>, upper: bool| {
        let (nr, nc) = m.shape();
        let mut colptr = vec![0];
        let (mut rowval, mut nzval) = (Vec::new(), Vec::new());
        for j in 0..nc {
            for i in 0..if upper { j + 1 } else { nr } {
                if m[(i, j)] != 0.0 {
                    rowval.push(i);
                    nzval.push(m[(i, j)]);
                }
            }
            colptr.push(rowval.len());
        }
        CscMatrix::new(nr, nc, colptr, rowval, nzval)
    };
    // Tight tolerances first; where Clarabel stalls on them (InsufficientProgress, seen
    // on the quadcopter's steady states, whose Hessian is singular on the manifold) it is
    // asked again with looser ones. Either way the answer is checked below: the
    // equalities and the contracted bounds must hold to 1e-8, well inside the test's
    // 1e-6 settling tolerance.
    let cones = [ZeroConeT(n), NonnegativeConeT(nr - n)];
    let qv: Vec<f64> = q.iter().copied().collect();
    let (hc, ac) = (csc(&h, true), csc(&a, false));
    let mut found = None;
    let mut seen = Vec::new();
    for tol in [1e-11, 1e-10, 1e-9] {
        let settings = DefaultSettingsBuilder::default()
            .verbose(false)
            .tol_gap_abs(tol)
            .tol_gap_rel(tol)
            .tol_feas(tol)
            .max_iter(500)
            .build()
            .expect("settings");
        let mut solver =
            DefaultSolver::new(&hc, &qv, &ac, &b_rows, &cones, settings).expect("solver");
        solver.solve();
        seen.push((tol, solver.solution.status));
        if matches!(
            solver.solution.status,
            SolverStatus::Solved | SolverStatus::AlmostSolved
        ) {
            found = Some(DVector::from_column_slice(&solver.solution.x));
            break;
        }
    }
    let v = found.unwrap_or_else(|| panic!("the steady-state QP: {seen:?}"));
    let res = &a * &v - DVector::from_column_slice(&b_rows);
    let scale = 1.0 + v.amax();
    for (i, r) in res.iter().enumerate() {
        let bad = if i < n { r.abs() } else { *r };
        assert!(
            bad <= 1e-8 * scale,
            "the steady-state QP's answer misses row {i} by {r:e}"
        );
    }
    (&cy * &v, v)
}

/// The documented interior point w_c as (xs, us) (d̂ = v = 0 here).
fn centre_xu(c: &Compiled) -> DVector<f64> {
    let t = c.qp.tracking.as_ref().expect("tracking data");
    &t.basis * t.centre.rows(0, t.ns)
}

#[test]
fn issue_double_integrator_invariant_fails_tracking_does_not() {
    let inv = compile(&double_integrator("invariant", ""));
    let tr_inv = reference_trace(&inv, 100);
    let infeasible = tr_inv.rows.iter().filter(|r| r.status < 0).count();
    eprintln!("terminal: invariant: {infeasible} of 100 steps with status < 0");
    assert!(
        infeasible >= 25,
        "the classic form should fail here ({infeasible})"
    );

    let trk = compile(&double_integrator("tracking", ""));
    let data = trk.qp.tracking.as_ref().expect("tracking data");
    assert_eq!(data.ns, 1);
    let lambda = data.contraction;
    let t = data.offset_weight.clone();
    let wc = centre_xu(&trk);
    for (name, tr) in [
        ("reference", reference_trace(&trk, 100)),
        ("baked", baked_trace(&trk, 100)),
    ] {
        let bad: Vec<_> = tr
            .rows
            .iter()
            .filter(|r| r.status < 0)
            .map(|r| r.k)
            .collect();
        assert!(bad.is_empty(), "{name}: infeasible at steps {bad:?}");
        let viol = worst_violation(&trk.problem, &tr);
        assert!(viol <= 1e-9, "{name}: a hard bound is violated by {viol}");
        for (hold, r) in [0.0, 4.5, -4.5, 7.0].iter().enumerate() {
            let k = 25 * hold + 24;
            let want =
                expected_output(&trk.problem, &t, lambda, &wc, &DVector::from_element(1, *r));
            let y = tr.rows[k].y[0];
            eprintln!("{name}: r = {r}: y({k}) = {y:.9}, expected {:.9}", want[0]);
            assert!(
                (y - want[0]).abs() <= 1e-3,
                "{name}: r = {r}: y = {y}, want {}",
                want[0]
            );
        }
    }
}

/// The spec with `terminal: invariant` in place of `terminal: tracking`, without its
/// top-level `tracking` block, and with `preview: false` (as in
/// `mpc-codegen/examples/tracking_figure.rs`, which draws the README figure).
fn invariant_twin(text: &str) -> String {
    let mut out = String::new();
    let mut in_block = false;
    for line in text.lines() {
        if !line.starts_with([' ', '#']) && !line.is_empty() {
            in_block = line.starts_with("tracking:");
        }
        if in_block {
            continue;
        }
        out.push_str(&line.replace("terminal: tracking", "terminal: invariant"));
        out.push('\n');
        if line.starts_with("trajectory:") && !text.contains("preview:") {
            out.push_str("  preview: false\n");
        }
    }
    out
}

/// `examples/tracking_unreachable.yaml`: the DC motor speed with |i| <= 10 A, setpoints
/// 0.6, 1.5 (beyond the admissible 0.99) and -0.6 held 40 steps. With `terminal:
/// invariant` the steps of the unreachable hold, and only those, are infeasible and the
/// speed stays at 0.6; with `tracking` every step is solved, no bound is violated and
/// the speed ends every hold within 1e-6 of the independent steady-state optimum
/// (0.6, 0.99, -0.6).
#[test]
fn unreachable_example_invariant_fails_tracking_settles_on_the_nearest_admissible() {
    let text = example("tracking_unreachable.yaml");
    let twin = invariant_twin(&text);
    assert!(twin.contains("terminal: invariant") && !twin.contains("tracking:"));
    let inv = compile(&twin);
    assert!(inv.qp.tracking.is_none());
    let tr_inv = reference_trace(&inv, 120);
    let bad: Vec<usize> = tr_inv
        .rows
        .iter()
        .filter(|r| r.status < 0)
        .map(|r| r.k as usize)
        .collect();
    eprintln!("terminal: invariant: infeasible at steps {bad:?}");
    assert!(
        bad.len() >= 35,
        "the classic form should fail here: {bad:?}"
    );
    assert!(bad.iter().all(|k| (40..80).contains(k)), "{bad:?}");
    let stuck = tr_inv.rows[79].y[0];
    assert!((stuck - 0.6).abs() < 1e-3, "y(79) = {stuck}");

    let trk = compile(&text);
    let data = trk.qp.tracking.as_ref().expect("tracking data");
    assert_eq!(data.output_range.len(), 1);
    let (lo, hi) = data.output_range[0];
    assert!(
        (lo + 0.99).abs() < 1e-9 && (hi - 0.99).abs() < 1e-9,
        "{lo} {hi}"
    );
    let wc = centre_xu(&trk);
    for (name, tr) in [
        ("reference", reference_trace(&trk, 120)),
        ("baked", baked_trace(&trk, 120)),
    ] {
        let bad: Vec<_> = tr
            .rows
            .iter()
            .filter(|r| r.status != 0)
            .map(|r| r.k)
            .collect();
        assert!(bad.is_empty(), "{name}: status != 0 at steps {bad:?}");
        let viol = worst_violation(&trk.problem, &tr);
        assert!(viol <= 1e-9, "{name}: a hard bound is violated by {viol}");
        for (hold, r) in [0.6, 1.5, -0.6].iter().enumerate() {
            let k = 40 * hold + 39;
            let want = expected_output(
                &trk.problem,
                &data.offset_weight,
                data.contraction,
                &wc,
                &DVector::from_element(1, *r),
            );
            let y = tr.rows[k].y[0];
            eprintln!("{name}: r = {r}: y({k}) = {y:.9}, expected {:.9}", want[0]);
            assert!(
                (y - want[0]).abs() <= 1e-6,
                "{name}: r = {r}: y = {y}, want {}",
                want[0]
            );
        }
    }
}

/// The front end: with `terminal: tracking` a trajectory without `preview` is not
/// previewed (the default is off, where every other terminal previews), `preview: false`
/// is accepted, and `preview: true` is refused with the key and its line.
#[test]
fn tracking_defaults_preview_to_false() {
    let read = |terminal: &str, extra: &str| {
        let text = double_integrator(terminal, "").replace("  preview: false\n", extra);
        mpc_codegen::spec::read_bytes(text.as_bytes())
    };
    let preview = |r: Result<mpc_codegen::spec::schema::RawSpec, _>| {
        r.expect("accepted")
            .trajectory
            .expect("a trajectory")
            .preview
    };
    assert!(!preview(read("tracking", "")), "tracking: default off");
    assert!(preview(read("invariant", "")), "invariant: default on");
    assert!(!preview(read("tracking", "  preview: false\n")));
    let err = read("tracking", "  preview: true\n").expect_err("refused");
    assert_eq!(err.path, "trajectory.preview");
    let loc = err.loc.expect("located");
    assert_eq!(loc.line, 16, "{err:?}");
    assert!(
        err.message.contains("terminal: tracking"),
        "{}",
        err.message
    );
}

/// AFTI-16's settling to 1e-6 cannot be asserted on random sequences (its slow forward
/// speed mode: measured with `print_one_sequence`, FAM=1 HOLD=8000, the distance to the
/// optimum shrinks by about e every 2900 steps, so 1e-6 needs some 40 000 steps per hold).
/// What the property test leaves unasserted there is checked here directly: the optimal
/// admissible steady state of the independent QP is an equilibrium of the closed loop.
/// Started at it (x0 = xs*, u(-1) = us*) with the setpoint held, the controller (baked and
/// reference) keeps y within 1e-6 of ys* for 300 steps, for 20 random setpoints across
/// and beyond the admissible outputs; a controller steering to any other steady state
/// would move away from it.
#[test]
fn afti16_optimal_steady_state_is_a_fixed_point() {
    let fam = families().into_iter().nth(1).expect("afti16");
    assert_eq!(fam.name, "afti16");
    let c = compile(&fam.spec);
    let data = c.qp.tracking.as_ref().expect("tracking data");
    let wc = centre_xu(&c);
    let (n, m) = (c.problem.nx(), c.problem.nu());
    let mut rng = Rng(0x5eed_af71);
    // The 20 loops are independent: built here in order (same setpoints as a sequential
    // run), run on the machine's cores.
    let mut cases = Vec::new();
    for s in 0..20 {
        let r = DVector::from_iterator(
            fam.draw.len(),
            fam.draw.iter().map(|&(lo, hi)| rng.uniform(lo, hi)),
        );
        let (ys, v) = expected_steady(&c.problem, &data.offset_weight, data.contraction, &wc, &r);
        let mut pb = c.problem.clone();
        pb.trajectory = Some(mpc_codegen::problem::Trajectory {
            points: vec![r.clone()],
            starts: vec![0],
            interpolate: mpc_codegen::problem::Interpolate::Step,
            preview: false,
        });
        pb.simulation.x0 = v.rows(0, n).into_owned();
        pb.simulation.u_prev = v.rows(n, m).into_owned();
        pb.simulation.steps = 300;
        if s % 5 == 0 {
            cases.push((s, r.clone(), ys.clone(), pb.clone(), "reference"));
        }
        cases.push((s, r, ys, pb, "baked"));
    }
    let traces = reuse::par_map(&cases, |(_, _, _, pb, name)| {
        if *name == "baked" {
            let mut baked = BakedEngine::from_qp(&c.qp, pb).expect("bake");
            simulate(pb, 300, &mut baked)
        } else {
            let mut eng = ReferenceEngine::controller(c.qp.clone(), pb).expect("reference");
            simulate(pb, 300, &mut eng)
        }
    });
    let mut worst = 0.0f64;
    for ((s, r, ys, _, name), tr) in cases.iter().zip(&traces) {
        {
            for row in &tr.rows {
                assert!(
                    row.status >= 0,
                    "{name}: setpoint {s}: status {}",
                    row.status
                );
                let err = (&row.y - ys).amax() / ys.amax().max(1.0);
                worst = worst.max(err);
                assert!(
                    err <= 1e-6,
                    "{name}: setpoint {s} r = {:?}: y({}) = {:?}, ys* = {:?}",
                    r.as_slice(),
                    row.k,
                    row.y.as_slice(),
                    ys.as_slice()
                );
            }
        }
    }
    eprintln!("afti16: worst distance from the optimal steady output: {worst:.3e}");
}

/// A tiny seeded generator (xorshift64*), so that the sequences are reproducible.
struct Rng(u64);

impl Rng {
    fn next(&mut self) -> f64 {
        self.0 ^= self.0 >> 12;
        self.0 ^= self.0 << 25;
        self.0 ^= self.0 >> 27;
        let v = self.0.wrapping_mul(0x2545_f491_4f6c_dd1d);
        (v >> 11) as f64 / (1u64 << 53) as f64
    }
    fn uniform(&mut self, lo: f64, hi: f64) -> f64 {
        lo + (hi - lo) * self.next()
    }
}

/// One problem of the property test: its tracking spec, the box the setpoints are drawn
/// from (wider than the admissible outputs where those are bounded, so that some
/// setpoints are unreachable), and how long each setpoint is held.
#[derive(Clone)]
struct Family {
    name: &'static str,
    spec: String,
    draw: Vec<(f64, f64)>,
    hold: usize,
    holds: usize,
    /// Whether y must be within 1e-6 of the optimal admissible steady output at the end
    /// of every hold (see [`families`] for the one problem where it is not asserted).
    settles: bool,
    /// Whether `terminal: invariant` must fail on some of these sequences (the
    /// quadcopter's classic form, with its long horizon and no bound on position,
    /// follows every one of them: printed, not asserted).
    classic_fails: bool,
}

fn example(name: &str) -> String {
    let path = std::path::Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("../examples")
        .join(name);
    std::fs::read_to_string(path).expect("example")
}

/// The three problems of the issue with `terminal: tracking`: the double integrator,
/// AFTI-16 with hard output bounds (angle of attack within ±0.5°, pitch within ±20°)
/// besides its ±25° surfaces, and the quadcopter with its thrust, attitude and floor
/// bounds.
///
/// AFTI-16's settling is measured and printed but not asserted: its forward-speed mode
/// (continuous-time pole -0.0151, a 66 s time constant; weighting it in Q did not help
/// in a trial with 1e-4 and 1e-2) must move by
/// thousands of ft/s to hold most (angle of attack, pitch) pairs, while the horizon
/// spans 0.5 s, so the artificial steady state creeps towards the optimum over
/// thousands of steps (feasibility and the hard bounds are asserted as for the others).
fn families() -> Vec<Family> {
    let afti = example("afti16.yaml").replace(
        "  u: {min: [-25.0, -25.0], max: [25.0, 25.0]}",
        "  u: {min: [-25.0, -25.0], max: [25.0, 25.0]}\n  y: {min: [-0.5, -20.0], max: [0.5, 20.0]}\n  terminal: tracking",
    );
    let quad =
        example("quadcopter.yaml").replace("trajectory:", "  terminal: tracking\ntrajectory:");
    assert!(afti.contains("terminal: tracking") && quad.contains("terminal: tracking"));
    vec![
        Family {
            name: "double_integrator",
            spec: double_integrator("tracking", ""),
            draw: vec![(-8.0, 8.0)],
            hold: 60,
            holds: 5,
            settles: true,
            classic_fails: true,
        },
        Family {
            name: "afti16",
            spec: afti,
            draw: vec![(-0.8, 0.8), (-30.0, 30.0)],
            hold: 200,
            holds: 4,
            settles: false,
            classic_fails: true,
        },
        Family {
            name: "quadcopter",
            spec: quad,
            draw: vec![(-2.0, 2.0), (-2.0, 2.0), (-1.5, 2.0), (-1.0, 1.0)],
            hold: 300,
            holds: 4,
            settles: true,
            classic_fails: false,
        },
    ]
}

/// The problem with a random piecewise-constant reference of `holds` setpoints.
fn with_sequence(pb: &Problem, fam: &Family, rng: &mut Rng) -> Problem {
    let mut pb = pb.clone();
    let points: Vec<DVector<f64>> = (0..fam.holds)
        .map(|_| {
            DVector::from_iterator(
                fam.draw.len(),
                fam.draw.iter().map(|&(lo, hi)| rng.uniform(lo, hi)),
            )
        })
        .collect();
    pb.trajectory = Some(mpc_codegen::problem::Trajectory {
        points,
        starts: (0..fam.holds as u64).map(|i| i * fam.hold as u64).collect(),
        interpolate: mpc_codegen::problem::Interpolate::Step,
        preview: false,
    });
    pb.simulation.steps = fam.hold * fam.holds;
    pb
}

/// What one closed loop showed: infeasible steps, the worst bound violation, the worst
/// distance of y at the end of a hold from the optimal admissible steady output.
#[derive(Debug, Default)]
struct Outcome {
    infeasible: usize,
    violation: f64,
    settle: f64,
}

fn judge(c: &Compiled, pb: &Problem, fam: &Family, tr: &Trace) -> Outcome {
    let data = c.qp.tracking.as_ref().expect("tracking data");
    let wc = centre_xu(c);
    let mut settle = 0.0f64;
    for h in 0..fam.holds {
        let k = (h + 1) * fam.hold - 1;
        let r = pb.reference_at(k as u64);
        let want = expected_output(pb, &data.offset_weight, data.contraction, &wc, &r);
        let err = (&tr.rows[k].y - &want).amax() / want.amax().max(1.0);
        settle = settle.max(err);
    }
    Outcome {
        infeasible: tr.rows.iter().filter(|r| r.status < 0).count(),
        violation: worst_violation(pb, tr),
        settle,
    }
}

/// Recursive feasibility, hard bounds and convergence on `count` random sequences per
/// problem, with the baked routine (what the generated controllers run) on every
/// sequence and the reference engine on every `reference_every`-th.
fn property(count: usize, reference_every: usize, seed: u64) {
    // `MPC_TRACKING_REFERENCE_EVERY=n` runs the (slow) reference engine on every n-th.
    let reference_every = std::env::var("MPC_TRACKING_REFERENCE_EVERY")
        .ok()
        .and_then(|v| v.parse().ok())
        .unwrap_or(reference_every)
        .max(1);
    // `MPC_TRACKING_FAMILIES=quadcopter,afti16` runs only those problems.
    let only = std::env::var("MPC_TRACKING_FAMILIES").ok();
    let mut selected = Vec::new();
    for fam in families() {
        if let Some(only) = &only
            && !only.split(',').any(|f| f.trim() == fam.name)
        {
            eprintln!("{}: not selected by MPC_TRACKING_FAMILIES", fam.name);
            continue;
        }
        selected.push(fam);
    }
    // The problems are independent (each has its own engines and random sequence): they
    // run on the machine's cores, the reference loops (most of the time) side by side.
    let results = reuse::par_map(&selected, |fam| {
        let mut failures = Vec::new();
        let fam = fam.clone();
        let c = compile(&fam.spec);
        // The classic form on the same sequences: `terminal: invariant`, same problem.
        let classic = compile(&invariant_twin(&fam.spec));
        let mut classic_eng = BakedEngine::from_qp(&classic.qp, &classic.problem).expect("bake");
        let (mut classic_steps, mut classic_sequences) = (0usize, 0usize);
        let mut rng = Rng(seed ^ 0x9e37_79b9_7f4a_7c15);
        let mut worst = Outcome::default();
        let mut baked = BakedEngine::from_qp(&c.qp, &c.problem).expect("bake");
        for s in 0..count {
            let twin = with_sequence(&classic.problem, &fam, &mut Rng(rng.0));
            let pb = with_sequence(&c.problem, &fam, &mut rng);
            let failed = simulate(&twin, twin.simulation.steps, &mut classic_eng)
                .rows
                .iter()
                .filter(|r| r.status < 0)
                .count();
            classic_steps += failed;
            classic_sequences += usize::from(failed > 0);
            let mut engines: Vec<(&str, Trace)> = Vec::new();
            let mut eng = baked.clone();
            engines.push(("baked", simulate(&pb, pb.simulation.steps, &mut eng)));
            if s % reference_every == 0 {
                let mut eng = ReferenceEngine::controller(c.qp.clone(), &pb).expect("reference");
                engines.push(("reference", simulate(&pb, pb.simulation.steps, &mut eng)));
            }
            for (name, tr) in &engines {
                let o = judge(&c, &pb, &fam, tr);
                if o.infeasible > 0 || o.violation > 1e-6 || (fam.settles && o.settle > 1e-6) {
                    failures.push(format!(
                        "{} sequence {s} ({name}): {o:?}, points {:?}",
                        fam.name,
                        pb.trajectory.as_ref().map(|t| t
                            .points
                            .iter()
                            .map(|p| p.as_slice().to_vec())
                            .collect::<Vec<_>>())
                    ));
                }
                worst.infeasible = worst.infeasible.max(o.infeasible);
                worst.violation = worst.violation.max(o.violation);
                worst.settle = worst.settle.max(o.settle);
            }
            baked = eng;
        }
        let line = format!(
            "{}: {count} sequences of {} setpoints held {} steps: worst {worst:?}; \
             with terminal: invariant {classic_steps} infeasible steps in \
             {classic_sequences} sequences",
            fam.name, fam.holds, fam.hold
        );
        // The sequences reach setpoints the classic form cannot follow: it must fail
        // somewhere, or the property above shows nothing about tracking.
        if fam.classic_fails && classic_sequences == 0 {
            failures.push(format!(
                "{}: terminal: invariant never failed on these sequences",
                fam.name
            ));
        }
        (line, failures)
    });
    let mut failures = Vec::new();
    for (line, f) in results {
        eprintln!("{line}");
        failures.extend(f);
    }
    assert!(
        failures.is_empty(),
        "{} failures:\n{}",
        failures.len(),
        failures.join("\n")
    );
}

/// The reference engine (Clarabel, tight tolerances) needs 30-45 ms per step on AFTI-16
/// and the quadcopter against about 30 µs for the baked routine, so here it runs one
/// sequence per problem (the 1000-sequence run below runs it on every 50th).
#[test]
fn random_setpoint_sequences_stay_feasible_and_settle() {
    property(50, 50, 16);
}

#[test]
#[ignore = "long: 1000 sequences per problem (run with --ignored)"]
fn random_setpoint_sequences_1000_per_problem() {
    property(1000, 50, 1016);
}

/// Prints one closed loop of family `FAM` (0, 1, 2) with holds of `HOLD` steps.
#[test]
#[ignore = "a diagnostic print, not a test"]
fn print_one_sequence() {
    let which: usize = std::env::var("FAM")
        .ok()
        .and_then(|v| v.parse().ok())
        .unwrap_or(1);
    let mut fam = families().into_iter().nth(which).unwrap();
    if let Some(h) = std::env::var("HOLD").ok().and_then(|v| v.parse().ok()) {
        fam.hold = h;
    }
    let c = compile(&fam.spec);
    let data = c.qp.tracking.as_ref().unwrap();
    let wc = centre_xu(&c);
    let mut rng = Rng(16 ^ 0x9e37_79b9_7f4a_7c15);
    let pb = with_sequence(&c.problem, &fam, &mut rng);
    let mut eng = BakedEngine::from_qp(&c.qp, &c.problem).expect("bake");
    let tr = simulate(&pb, pb.simulation.steps, &mut eng);
    for h in 0..fam.holds {
        let r = pb.reference_at((h * fam.hold) as u64);
        let want = expected_output(&pb, &data.offset_weight, data.contraction, &wc, &r);
        eprintln!(
            "hold {h}: r = {:?} want {:?}",
            r.as_slice(),
            want.as_slice()
        );
        for k in (h * fam.hold..(h + 1) * fam.hold).step_by(fam.hold / 10) {
            eprintln!(
                "  y({k}) = {:?} status {} it {}",
                tr.rows[k].y.as_slice(),
                tr.rows[k].status,
                tr.rows[k].iterations
            );
        }
    }
}
