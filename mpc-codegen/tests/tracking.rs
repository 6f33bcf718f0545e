//! MPC for tracking (`constraints.terminal: tracking`): recursive feasibility under
//! setpoint jumps, hard constraints met at every step, and convergence to the
//! admissible steady state whose output is closest to the setpoint in the offset
//! weight — checked against an independent small QP (Clarabel on the steady-state
//! equations directly), with the reference engine and the baked routine.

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
/// on `[A - I, B] (xs, us) = 0` directly (a tiny `1e-9 ‖(xs, us)‖²` keeps it strictly
/// convex). Returns ys.
fn expected_output(
    pb: &Problem,
    t: &DMatrix<f64>,
    lambda: f64,
    wc: &DVector<f64>,
    r: &DVector<f64>,
) -> DVector<f64> {
    let (n, m, p) = (pb.nx(), pb.nu(), pb.ny());
    let nv = n + m;
    // ys = Cy v, v = (xs, us).
    let mut cy = DMatrix::zeros(p, nv);
    cy.view_mut((0, 0), (p, n)).copy_from(&pb.c);
    cy.view_mut((0, n), (p, m)).copy_from(&pb.d);
    let h = cy.transpose() * t * &cy * 2.0 + DMatrix::identity(nv, nv) * 1e-9;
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
    let settings = DefaultSettingsBuilder::default()
        .verbose(false)
        .tol_gap_abs(1e-12)
        .tol_gap_rel(1e-12)
        .tol_feas(1e-12)
        .build()
        .expect("settings");
    let cones = [ZeroConeT(n), NonnegativeConeT(nr - n)];
    let qv: Vec<f64> = q.iter().copied().collect();
    let mut solver = DefaultSolver::new(
        &csc(&h, true),
        &qv,
        &csc(&a, false),
        &b_rows,
        &cones,
        settings,
    )
    .expect("solver");
    solver.solve();
    assert_eq!(solver.solution.status, SolverStatus::Solved);
    let v = DVector::from_column_slice(&solver.solution.x);
    cy * v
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
