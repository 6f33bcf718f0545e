//! Specs that are valid but whose controller could never solve a step: a start state,
//! u(-1) or trajectory point beyond the QP routine's range (every step would end in
//! status −3), and an empty state or terminal polyhedron (every step −1). Run by
//! `spec::validate` after the problem is built, so `check` and generation refuse them
//! alike, each with the key and line of the offending value.

use std::collections::BTreeMap;

use nalgebra::{DMatrix, DVector};

use crate::problem::{Problem, Scalar, Terminal};
use crate::spec::{Loc, SpecError};

/// The largest |θ_i| the QP routine accepts for the scalar (its `THETA_MAX`): an x,
/// u(k-1) or reference entry beyond it makes every step report −3.
pub fn theta_max(scalar: Scalar) -> f64 {
    match scalar {
        Scalar::F64 => crate::kernel::f64k::THETA_MAX,
        Scalar::F32 => f64::from(crate::kernel::f32k::THETA_MAX),
    }
}

/// A polyhedron `P v <= q` is empty when the largest uniform slack t with
/// `P v + t·1 <= q` is below `-EMPTY_TOL · (1 + max|q_i|)` (t is capped at 1, so the
/// LP is bounded; a flat but non-empty set has t = 0).
pub const EMPTY_TOL: f64 = 1e-9;

/// Every check of this module (see the module documentation).
pub fn check(problem: &Problem, locs: &BTreeMap<String, Loc>) -> Result<(), SpecError> {
    in_range(problem, locs)?;
    polyhedra(problem, locs)
}

fn loc(locs: &BTreeMap<String, Loc>, path: &str) -> Option<Loc> {
    locs.get(path).copied()
}

fn in_range(problem: &Problem, locs: &BTreeMap<String, Loc>) -> Result<(), SpecError> {
    let limit = theta_max(problem.codegen.scalar);
    let scalar = match problem.codegen.scalar {
        Scalar::F64 => "f64",
        Scalar::F32 => "f32",
    };
    let beyond = |path: String, v: f64, what: &str| {
        SpecError::new(
            path.clone(),
            loc(locs, &path),
            format!(
                "{v:e} is beyond ±{limit:e}, the largest value the generated QP routine accepts in {scalar} ({what}): every step would end in status -3"
            ),
            format!(
                "give a value of magnitude at most {limit:e} (rescale the units if the model needs such numbers)"
            ),
        )
    };
    let sim = &problem.simulation;
    for (i, v) in sim.x0.iter().enumerate() {
        if v.abs() > limit {
            return Err(beyond(
                format!("simulation.x0[{i}]"),
                *v,
                "the state is a parameter of the QP",
            ));
        }
    }
    for (i, v) in sim.u_prev.iter().enumerate() {
        if v.abs() > limit {
            return Err(beyond(
                format!("simulation.u_prev[{i}]"),
                *v,
                "u(k-1) is a parameter of the QP",
            ));
        }
    }
    if let Some(t) = &problem.trajectory {
        for (i, pt) in t.points.iter().enumerate() {
            for (j, v) in pt.iter().enumerate() {
                if v.abs() > limit {
                    let path = format!("trajectory.points[{i}][{j}]");
                    let path = if locs.contains_key(&path) {
                        path
                    } else {
                        format!("trajectory.points[{i}]")
                    };
                    return Err(beyond(path, *v, "the reference is a parameter of the QP"));
                }
            }
        }
    }
    Ok(())
}

/// The largest uniform slack `t <= 1` with `p v + t <= q` (None when the LP fails).
fn largest_slack(p: &DMatrix<f64>, q: &DVector<f64>) -> Option<f64> {
    let (rows, n) = p.shape();
    // Rows with q = +inf constrain nothing.
    let keep: Vec<usize> = (0..rows).filter(|&i| q[i].is_finite()).collect();
    if keep.is_empty() {
        return Some(1.0);
    }
    let mut a = DMatrix::zeros(keep.len() + 1, n + 1);
    let mut b = DVector::zeros(keep.len() + 1);
    for (r, &i) in keep.iter().enumerate() {
        a.view_mut((r, 0), (1, n)).copy_from(&p.row(i));
        a[(r, n)] = 1.0;
        b[r] = q[i];
    }
    a[(keep.len(), n)] = 1.0;
    b[keep.len()] = 1.0;
    let mut c = DVector::zeros(n + 1);
    c[n] = 1.0;
    crate::qp::lp::lp_max(&c, &a, &b).ok()
}

/// True when `p v <= q` has no point (an LP failure counts as not empty).
fn empty(p: &DMatrix<f64>, q: &DVector<f64>) -> bool {
    let scale = q
        .iter()
        .filter(|v| v.is_finite())
        .fold(0.0f64, |a, v| a.max(v.abs()));
    largest_slack(p, q).is_some_and(|t| t < -EMPTY_TOL * (1.0 + scale))
}

/// `P x <= q` with the rows of the x box appended (finite bounds only).
fn with_box(p: &DMatrix<f64>, q: &DVector<f64>, problem: &Problem) -> (DMatrix<f64>, DVector<f64>) {
    let n = problem.nx();
    let Some(xb) = problem.constraints.x.as_ref() else {
        return (p.clone(), q.clone());
    };
    let mut rows: Vec<(DVector<f64>, f64)> = (0..p.nrows())
        .map(|i| (p.row(i).transpose(), q[i]))
        .collect();
    for i in 0..n {
        let mut e = DVector::zeros(n);
        e[i] = 1.0;
        if xb.max[i].is_finite() {
            rows.push((e.clone(), xb.max[i]));
        }
        if xb.min[i].is_finite() {
            rows.push((-e, -xb.min[i]));
        }
    }
    let mut pm = DMatrix::zeros(rows.len(), n);
    let mut qv = DVector::zeros(rows.len());
    for (r, (row, b)) in rows.iter().enumerate() {
        pm.row_mut(r).copy_from(&row.transpose());
        qv[r] = *b;
    }
    (pm, qv)
}

fn polyhedra(problem: &Problem, locs: &BTreeMap<String, Loc>) -> Result<(), SpecError> {
    let cons = &problem.constraints;
    let x_hard = cons.soft.x.is_none();
    if let Some(poly) = &cons.x_poly {
        if empty(&poly.p, &poly.q) {
            return Err(SpecError::new(
                "constraints.x.P",
                loc(locs, "constraints.x.P"),
                "the state polyhedron P x <= q is empty: no state satisfies it, so every step would be infeasible (status -1)",
                "check the signs and bounds of its rows (q_i bounds row i from above)",
            ));
        }
        if x_hard && cons.x.is_some() {
            let (p, q) = with_box(&poly.p, &poly.q, problem);
            if empty(&p, &q) {
                return Err(SpecError::new(
                    "constraints.x",
                    loc(locs, "constraints.x"),
                    "the state polyhedron P x <= q and the state bounds min <= x <= max have no point in common: every step would be infeasible (status -1)",
                    "widen the bounds or the polyhedron so that they overlap",
                ));
            }
        }
    }
    if let Terminal::Polyhedron(tp) = &cons.terminal {
        if empty(&tp.p, &tp.q) {
            return Err(SpecError::new(
                "constraints.terminal.P",
                loc(locs, "constraints.terminal.P"),
                "the terminal polyhedron P x_N <= q is empty: no terminal state satisfies it, so every step would be infeasible (status -1)",
                "check the signs and bounds of its rows (q_i bounds row i from above)",
            ));
        }
        if x_hard && (cons.x.is_some() || cons.x_poly.is_some()) {
            let (mut p, mut q) = with_box(&tp.p, &tp.q, problem);
            if let Some(poly) = &cons.x_poly {
                let (r0, n) = p.shape();
                p = p.resize_vertically(r0 + poly.p.nrows(), 0.0);
                p.view_mut((r0, 0), (poly.p.nrows(), n)).copy_from(&poly.p);
                q = q.resize_vertically(r0 + poly.q.len(), 0.0);
                q.rows_mut(r0, poly.q.len()).copy_from(&poly.q);
            }
            if empty(&p, &q) {
                return Err(SpecError::new(
                    "constraints.terminal",
                    loc(locs, "constraints.terminal"),
                    "the terminal polyhedron has no point in common with the state constraints: every step would be infeasible (status -1)",
                    "make the terminal polyhedron overlap the state bounds and polyhedron",
                ));
            }
        }
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn empty_and_non_empty_polyhedra() {
        // x <= 1 and -x <= -2 (x >= 2): empty.
        let p = DMatrix::from_row_slice(2, 1, &[1.0, -1.0]);
        assert!(empty(&p, &DVector::from_vec(vec![1.0, -2.0])));
        // x <= 2 and x >= 2: a point, not empty.
        assert!(!empty(&p, &DVector::from_vec(vec![2.0, -2.0])));
        // An unbounded half-plane is not empty.
        let h = DMatrix::from_row_slice(1, 2, &[1.0, 1.0]);
        assert!(!empty(&h, &DVector::from_vec(vec![-1e6])));
        // Rows with q = +inf constrain nothing.
        assert!(!empty(&p, &DVector::from_vec(vec![f64::INFINITY, -2.0])));
    }
}
