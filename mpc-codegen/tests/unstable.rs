//! Unstable plants with long horizons (issue 17, item 3): the pre-stabilised basis
//! u_j = K x_j + v_j applies with every constraint kind, so such specs compile and
//! solve with status 0; where they still cannot, the error names the horizon N and the
//! unstable modes.
//!
//! The yardstick is Clarabel on the *untransformed* problem in its sparse form
//! (states and inputs as variables, the model as equality rows): unlike the condensed
//! plain QP, whose cond(H) grows like |λ|^{2N} (1e120 at λ = 2, N = 200), it is well
//! conditioned whatever the horizon, and it shares nothing with the change of basis.

use clarabel::algebra::CscMatrix;
use clarabel::solver::{
    DefaultSettingsBuilder, DefaultSolver, IPSolver, NonnegativeConeT, SolverStatus, ZeroConeT,
};
use mpc_codegen::bake::{bake, status};
use mpc_codegen::engine::baked::{BakedEngine, BakedEngineF32};
use mpc_codegen::engine::reference::ReferenceEngine;
use mpc_codegen::pipeline::{self, Compiled};
use mpc_codegen::problem::Problem;
use mpc_codegen::qp::{self, prestab};
use mpc_codegen::sim::StepEngine;
use nalgebra::{DMatrix, DVector};

/// Dense to CSC (upper triangle only when `upper`).
fn csc(m: &DMatrix<f64>, upper: bool) -> CscMatrix<f64> {
    let (mut colptr, mut rowval, mut nzval) = (vec![0usize], Vec::new(), Vec::new());
    for c in 0..m.ncols() {
        for r in 0..m.nrows() {
            if (!upper || r <= c) && m[(r, c)] != 0.0 {
                rowval.push(r);
                nzval.push(m[(r, c)]);
            }
        }
        colptr.push(rowval.len());
    }
    CscMatrix::new(m.nrows(), m.ncols(), colptr, rowval, nzval)
}

/// u_0 of the spec's MPC problem at (x0, u_prev, constant r), solved by Clarabel in the
/// sparse form over w = (u_0..u_{N-1}, x_1..x_N): the REFERENCE §2 cost with Q, R, S
/// and the terminal weight P, the targets (xs, us) of r, the u, du, x and y bounds
/// (hard) and no terminal constraint. None unless Clarabel reports `Solved`.
fn sparse_u0(
    p: &Problem,
    x0: &DVector<f64>,
    u_prev: &DVector<f64>,
    r: &DVector<f64>,
) -> Option<DVector<f64>> {
    let (n, m, ny, big_n) = (p.nx(), p.nu(), p.ny(), p.horizon);
    let nw = m * big_n + n * big_n;
    let ui = |j: usize| j * m;
    let xi = |j: usize| m * big_n + (j - 1) * n; // j = 1..N
    let xs = p.ssto_map.rows(0, n) * r;
    let us = p.ssto_map.rows(n, m) * r;
    let mut hh = DMatrix::zeros(nw, nw);
    let mut q = DVector::zeros(nw);
    let add = |hh: &mut DMatrix<f64>,
               q: &mut DVector<f64>,
               at: usize,
               w: &DMatrix<f64>,
               target: &DVector<f64>| {
        let k = w.nrows();
        let mut blk = hh.view_mut((at, at), (k, k));
        blk += w * 2.0;
        let mut qv = q.rows_mut(at, k);
        qv -= w * target * 2.0;
    };
    for j in 0..big_n {
        if j >= 1 {
            add(&mut hh, &mut q, xi(j), &p.q, &xs);
        }
        add(&mut hh, &mut q, ui(j), &p.r, &us);
        // (u_j - u_{j-1})' S (u_j - u_{j-1})
        if j == 0 {
            add(&mut hh, &mut q, ui(0), &p.s, u_prev);
        } else {
            let (a, b) = (ui(j), ui(j - 1));
            for r0 in 0..m {
                for c0 in 0..m {
                    let s = 2.0 * p.s[(r0, c0)];
                    hh[(a + r0, a + c0)] += s;
                    hh[(b + r0, b + c0)] += s;
                    hh[(a + r0, b + c0)] -= s;
                    hh[(b + r0, a + c0)] -= s;
                }
            }
        }
    }
    add(&mut hh, &mut q, xi(big_n), &p.p, &xs);
    // Equalities x_{j+1} - A x_j - B u_j = 0 (x_0 given).
    let mut aeq = DMatrix::zeros(n * big_n, nw);
    let mut beq = DVector::zeros(n * big_n);
    for j in 0..big_n {
        let row = j * n;
        aeq.view_mut((row, xi(j + 1)), (n, n))
            .copy_from(&DMatrix::identity(n, n));
        let mut bv = aeq.view_mut((row, ui(j)), (n, m));
        bv -= &p.b;
        if j == 0 {
            beq.rows_mut(row, n).copy_from(&(&p.a * x0));
        } else {
            let mut av = aeq.view_mut((row, xi(j)), (n, n));
            av -= &p.a;
        }
    }
    // Inequalities g w <= h.
    let mut g_rows: Vec<(DVector<f64>, f64)> = Vec::new();
    let bound =
        |coef: DVector<f64>, c0: f64, lo: f64, hi: f64, rows: &mut Vec<(DVector<f64>, f64)>| {
            if hi.is_finite() {
                rows.push((coef.clone(), hi - c0));
            }
            if lo.is_finite() {
                rows.push((-coef, c0 - lo));
            }
        };
    let c = &p.constraints;
    for j in 0..big_n {
        for i in 0..m {
            let mut e = DVector::zeros(nw);
            e[ui(j) + i] = 1.0;
            if let Some(b) = &c.u {
                bound(e.clone(), 0.0, b.min[i], b.max[i], &mut g_rows);
            }
            if let Some(b) = &c.du {
                let c0 = if j == 0 { u_prev[i] } else { 0.0 };
                if j >= 1 {
                    e[ui(j - 1) + i] = -1.0;
                }
                bound(e, -c0, b.min[i], b.max[i], &mut g_rows);
            }
        }
    }
    for j in 1..=big_n {
        for i in 0..n {
            if let Some(b) = &c.x {
                let mut e = DVector::zeros(nw);
                e[xi(j) + i] = 1.0;
                bound(e, 0.0, b.min[i], b.max[i], &mut g_rows);
            }
        }
        if let Some(b) = &c.y {
            for i in 0..ny {
                let mut e = DVector::zeros(nw);
                for k in 0..n {
                    e[xi(j) + k] = p.c[(i, k)];
                }
                if j < big_n {
                    for k in 0..m {
                        e[ui(j) + k] += p.d[(i, k)];
                    }
                }
                bound(e, 0.0, b.min[i], b.max[i], &mut g_rows);
            }
        }
    }
    let nin = g_rows.len();
    let mut a = DMatrix::zeros(n * big_n + nin, nw);
    let mut b = DVector::zeros(n * big_n + nin);
    a.rows_mut(0, n * big_n).copy_from(&aeq);
    b.rows_mut(0, n * big_n).copy_from(&beq);
    for (k, (e, h)) in g_rows.iter().enumerate() {
        a.row_mut(n * big_n + k).copy_from(&e.transpose());
        b[n * big_n + k] = *h;
    }
    let mut cones = vec![ZeroConeT(n * big_n)];
    if nin > 0 {
        cones.push(NonnegativeConeT(nin));
    }
    let settings = DefaultSettingsBuilder::default()
        .verbose(false)
        .tol_gap_abs(1e-12)
        .tol_gap_rel(1e-12)
        .tol_feas(1e-12)
        .max_iter(200)
        .build()
        .ok()?;
    let qv: Vec<f64> = q.iter().copied().collect();
    let bv: Vec<f64> = b.iter().copied().collect();
    let mut solver =
        DefaultSolver::new(&csc(&hh, true), &qv, &csc(&a, false), &bv, &cones, settings).ok()?;
    solver.solve();
    if !matches!(
        solver.solution.status,
        SolverStatus::Solved | SolverStatus::AlmostSolved
    ) {
        return None;
    }
    Some(DVector::from_column_slice(&solver.solution.x[..m]))
}

/// A one-state (or n-state) spec: A, B, C as YAML matrices, N, the constraints block.
fn spec(
    name: &str,
    a: &str,
    b: &str,
    c: &str,
    horizon: usize,
    constraints: &str,
    x0: &str,
) -> String {
    format!(
        "name: {name}\nA: {a}\nB: {b}\nC: {c}\nQ: 1.0\nR: 1.0\nN: {horizon}\n\
         constraints:\n{constraints}\ntrajectory: {{points: [[2.0], [-3.0]], hold: 15}}\n\
         simulation: {{x0: {x0}, steps: 30}}\ncodegen: {{max_iter: 500}}\n"
    )
}

/// The closed loop of the baked engine (what the emitted code computes) against the
/// sparse Clarabel solution at every step: (steps, worst |Δu| / (1 + |u|), statuses).
fn closed_loop(compiled: &Compiled, f32: bool) -> (usize, f64, Vec<i32>) {
    let p = &compiled.problem;
    let qp = &compiled.qp;
    let baked = bake(qp, p).expect("bakes");
    let mut engine: Box<dyn StepEngine> = if f32 {
        Box::new(BakedEngineF32::new(&baked))
    } else {
        Box::new(BakedEngine::new(&baked))
    };
    let (n, m, ny) = (p.nx(), p.nu(), p.ny());
    let mut x = p.simulation.x0.clone();
    let mut u_prev = DVector::zeros(m);
    let traj = p.trajectory.as_ref().expect("trajectory");
    let (mut worst, mut statuses) = (0.0f64, Vec::new());
    let steps = 30;
    for k in 0..steps {
        let point = traj.points[(k / 15).min(traj.points.len() - 1)].clone();
        let r = point;
        let window = DVector::from_fn(ny * (p.horizon + 1), |i, _| r[i % ny]);
        let (u, st, _) = engine.step(&x, &u_prev, &window);
        statuses.push(st);
        if let Some(c) = &p.constraints.u {
            for i in 0..m {
                assert!(
                    u[i] >= c.min[i] && u[i] <= c.max[i],
                    "u {u} leaves the input box"
                );
            }
        }
        let want = sparse_u0(p, &x, &u_prev, &r).expect("Clarabel solves the sparse problem");
        let d = (&u - &want).amax() / (1.0 + want.amax());
        worst = worst.max(d);
        x = &p.a * &x + &p.b * &u;
        u_prev = u;
        assert_eq!(x.len(), n);
    }
    (steps, worst, statuses)
}

const SCALAR_UNSTABLE: &str = "[[1.3]]";

fn scalar_spec(horizon: usize, constraints: &str) -> String {
    spec(
        "unstable",
        SCALAR_UNSTABLE,
        "[[1.0]]",
        "[[1.0]]",
        horizon,
        constraints,
        "[1.0]",
    )
}

const Y_ONLY: &str = "  y: {min: [-10.0], max: [10.0]}";
const Y_AND_U: &str = "  y: {min: [-10.0], max: [10.0]}\n  u: {min: [-2.5], max: [2.5]}";
const Y_U_DU: &str = "  y: {min: [-10.0], max: [10.0]}\n  u: {min: [-2.5], max: [2.5]}\n  du: {min: [-1.0], max: [1.0]}";

/// Compiles `text`, checks that the QP is pre-stabilised and runs the baked closed loop
/// against Clarabel: every step within 1e-6 (1 + |u|) and at most `flagged` steps
/// reporting status 1 (the step's own error estimate; never a wrong answer).
fn solves_like_clarabel(text: &str, label: &str) {
    solves_like_clarabel_flagged(text, label, 0, false);
}

fn solves_like_clarabel_flagged(text: &str, label: &str, flagged: usize, f32: bool) {
    let compiled =
        pipeline::compile_bytes(text.as_bytes()).unwrap_or_else(|e| panic!("{label}: {e}"));
    let map = compiled.qp.u_map.as_ref().expect("pre-stabilised");
    let (steps, worst, statuses) = closed_loop(&compiled, f32);
    println!(
        "{label}: cond(H) {:.2e} (plain {:.2e}), {steps} steps, worst |du|/(1+|u|) {worst:.2e}, statuses {:?}",
        map.cond_prestab, map.cond_plain, statuses
    );
    let tol = if f32 { 1e-3 } else { 1e-6 };
    assert!(
        statuses
            .iter()
            .all(|s| *s == status::SOLVED || *s == status::ILL_CONDITIONED),
        "{label}: {statuses:?}"
    );
    let ill = statuses
        .iter()
        .filter(|s| **s == status::ILL_CONDITIONED)
        .count();
    assert!(
        ill <= flagged,
        "{label}: {ill} steps report status 1: {statuses:?}"
    );
    assert!(worst <= tol, "{label}: {worst:e}");
}

#[test]
fn scalar_unstable_plant_with_every_bound_kind_and_long_horizons() {
    for horizon in [60, 100, 200] {
        for (cons, what) in [(Y_ONLY, "y"), (Y_AND_U, "y+u"), (Y_U_DU, "y+u+du")] {
            solves_like_clarabel(
                &scalar_spec(horizon, cons),
                &format!("A = 1.3, N = {horizon}, {what}"),
            );
        }
    }
}

#[test]
fn lambda_two_and_a_complex_unstable_pair() {
    let l2 = spec("l2", "[[2.0]]", "[[1.0]]", "[[1.0]]", 200, Y_AND_U, "[0.5]");
    solves_like_clarabel(&l2, "A = 2, N = 200, y+u");
    // An unstable complex pair |λ| = 1.5 (rotation by 0.5 rad) and a stable mode.
    let (s, c) = (0.5f64.sin() * 1.5, 0.5f64.cos() * 1.5);
    let a = format!("[[{c}, {s}, 0.0], [{}, {c}, 0.0], [0.1, 0.0, 0.5]]", -s);
    let cons = "  y: {min: [-10.0], max: [10.0]}\n  u: {min: [-4.0], max: [4.0]}\n  du: {min: [-2.0], max: [2.0]}\n  x: {min: [-8.0, -8.0, -8.0], max: [8.0, 8.0, 8.0]}";
    let pair = spec(
        "pair",
        &a,
        "[[0.0], [1.0], [0.0]]",
        "[[1.0, 0.0, 0.0]]",
        100,
        cons,
        "[0.3, 0.0, 0.0]",
    );
    // One warm-started step (right after the setpoint change) may report status 1: its
    // error estimate fails (a cold start solves it with 0); its input is exact.
    solves_like_clarabel_flagged(&pair, "complex pair |λ| = 1.5, N = 100, x+y+u+du", 1, false);
}

#[test]
fn f32_controllers_of_long_unstable_horizons() {
    // The plain basis cannot even be built (H is not positive definite in f64); in the
    // new one an f32 controller keeps its 1e-3 (1 + |u|) accuracy.
    let text = scalar_spec(100, Y_AND_U).replace("codegen: {", "codegen: {scalar: f32, ");
    solves_like_clarabel_flagged(&text, "f32, A = 1.3, N = 100, y+u", 0, true);
}

/// Every other constraint kind compiles pre-stabilised and its QP matches the plain
/// one where the plain one is still usable (N = 40: plain cond(H) ~ 1e9 .. 1e10).
#[test]
fn every_constraint_kind_is_pre_stabilised() {
    let two = "[[1.3, 0.1], [0.0, 0.9]]";
    let kinds = [
        (
            "soft y",
            "  y: {min: [-10.0], max: [10.0]}\n  u: {min: [-3.0], max: [3.0]}\n  soft: {y: 100.0}",
        ),
        (
            "terminal equality",
            "  u: {min: [-3.0], max: [3.0]}\n  terminal: equality",
        ),
        (
            "terminal invariant",
            "  u: {min: [-3.0], max: [3.0]}\n  x: {min: [-10.0, -10.0], max: [10.0, 10.0]}\n  terminal: invariant",
        ),
        (
            "terminal polyhedron",
            "  du: {min: [-1.0], max: [1.0]}\n  terminal: {P: [[1.0, 0.0], [-1.0, 0.0]], q: [5.0, 5.0]}",
        ),
        (
            "terminal tracking",
            "  u: {min: [-3.0], max: [3.0]}\n  x: {min: [-10.0, -10.0], max: [10.0, 10.0]}\n  terminal: tracking",
        ),
    ];
    for (label, cons) in kinds {
        let text = spec(
            "kinds",
            two,
            "[[0.0], [1.0]]",
            "[[1.0, 0.0]]",
            80,
            cons,
            "[0.5, 0.0]",
        );
        let compiled =
            pipeline::compile_bytes(text.as_bytes()).unwrap_or_else(|e| panic!("{label}: {e}"));
        let qp = &compiled.qp;
        let map = qp
            .u_map
            .as_ref()
            .unwrap_or_else(|| panic!("{label}: not pre-stabilised"));
        assert!(map.cond_prestab < 1e6, "{label}: {:e}", map.cond_prestab);
        // The baked routine against the reference engine on the same QP (Clarabel),
        // over the closed loop and random states.
        let p = &compiled.problem;
        let mut reference = ReferenceEngine::new(qp.clone()).expect("reference");
        let mut baked = BakedEngine::new(&bake(qp, p).expect("bakes")).theta_level();
        let (mut solved, mut worst) = (0, 0.0f64);
        for (x, u, w) in mpc_codegen::verify::random_samples(&compiled, 60, 5) {
            let theta = qp.theta(&x, &u, &w);
            let rs = reference.solve(&theta);
            let (ub, sb, _) = baked.step(&x, &u, &w);
            if rs.status != 0 || sb != 0 {
                continue;
            }
            solved += 1;
            worst = worst.max((&ub - &rs.u).amax() / (1.0 + rs.u.amax()));
        }
        println!(
            "{label}: cond(H) {:.2e} (plain {:.2e}), {solved} solved, worst {worst:.2e}",
            map.cond_prestab, map.cond_plain
        );
        assert!(solved >= 10, "{label}: {solved}");
        assert!(worst <= 1e-6, "{label}: {worst:e}");
    }
}

#[test]
fn the_returned_input_stays_in_the_box_pre_stabilised() {
    // Far from the origin with tight bounds: the QP is infeasible or saturated on
    // most steps; every input returned (solved or fallback) is inside [-0.5, 0.5].
    let text = scalar_spec(
        100,
        "  u: {min: [-0.5], max: [0.5]}\n  du: {min: [-0.2], max: [0.2]}\n  y: {min: [-10.0], max: [10.0]}",
    );
    let compiled = pipeline::compile_bytes(text.as_bytes()).expect("compiles");
    assert!(compiled.qp.u_map.is_some());
    let baked = bake(&compiled.qp, &compiled.problem).expect("bakes");
    let mut e64 = BakedEngine::new(&baked);
    let mut e32 = BakedEngineF32::new(&baked);
    for (x, u, w) in mpc_codegen::verify::random_samples(&compiled, 200, 3) {
        let x = x * 20.0;
        for (label, (out, _, _)) in [("f64", e64.step(&x, &u, &w)), ("f32", e32.step(&x, &u, &w))] {
            assert!(out[0] >= -0.5 && out[0] <= 0.5, "{label}: {out}");
        }
    }
}

#[test]
fn the_plain_basis_fails_where_the_new_one_solves() {
    // What the change of basis buys (and what failed before it applied with input
    // bounds): at N = 100 the plain H is not positive definite in floating point.
    let c = pipeline::compile_bytes(scalar_spec(100, Y_AND_U).as_bytes()).expect("compiles");
    assert!(qp::build_with(&c.problem, false).is_err());
    assert!(
        c.qp.u_map
            .as_ref()
            .is_some_and(|m| m.cond_plain.is_infinite())
    );
    let plain = prestab::condition(&qp::build_with(&c.problem, true).expect("pre").h);
    assert!(plain < 10.0, "{plain}");
}

#[test]
fn the_warnings_read_as_one_sentence() {
    let c = pipeline::compile_bytes(scalar_spec(60, Y_AND_U).as_bytes()).expect("compiles");
    let msgs: Vec<&str> = c
        .analysis
        .warnings
        .iter()
        .map(|w| w.message.as_str())
        .collect();
    println!("{msgs:#?}");
    assert!(msgs.iter().any(|m| m.contains("pre-stabilised")));
    let plain = msgs
        .iter()
        .find(|m| m.contains("plain conditioning"))
        .expect("the plain-conditioning note");
    assert!(
        plain.contains("λ = 1.3000"),
        "names the unstable mode: {plain}"
    );
    for m in &msgs {
        assert!(
            !m.contains("  ") && !m.contains('\n'),
            "a broken continuation: {m:?}"
        );
        assert!(!m.contains("scaling of the model"), "{m}");
    }
    // Every step checks its error estimate instead of a static status 1.
    let baked = bake(&c.qp, &c.problem).expect("bakes");
    assert!(!baked.ill_conditioned(c.problem.codegen.scalar));
}
