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

/// The most QP variables (m·N plus the slacks of soft constraints) a spec may have:
/// building and baking the QP costs O(nz³) (the condensed Hessian, the refined
/// unconstrained minimiser, the factor), about 20 s at 600 on the 2-core reference
/// machine (m = 1, N = 600: 24 s and 0.9 GB in all; m = 1, N = 1000 took 110 s).
pub const MAX_GENERATED_VARIABLES: usize = 600;

/// The most baked values (the emitted tables) a spec may produce: emitting them costs
/// about 8 µs and 600 bytes of memory per value at the peak (the Rust source as
/// tokens), and the source about 35 bytes per value for both languages, so 2.5 million
/// values are about 25 s, 1.5 GB and 90 MB of source (n = 2, m = 2, N = 300 with every
/// bound: 2.4 million values, 20 s, 1.3 GB, 85 MB). Together with
/// [`MAX_GENERATED_VARIABLES`] every accepted spec generates within a minute and 2 GB.
pub const MAX_BAKED_VALUES: usize = 2_500_000;

/// Every check of this module (see the module documentation).
pub fn check(problem: &Problem, locs: &BTreeMap<String, Loc>) -> Result<(), SpecError> {
    in_range(problem, locs)?;
    size(problem, locs)?;
    polyhedra(problem, locs)
}

/// The QP's size as the baker will see it, estimated from the problem's dimensions
/// before anything is built: (variables nz, rows, distinct rows up to sign, stored θ
/// columns, baked values). The invariant terminal set's rows are not known yet and are
/// not counted (a few hundred at most).
pub fn estimate(problem: &Problem) -> (usize, usize, usize, usize, usize) {
    let (n, m, p, big_n) = (problem.nx(), problem.nu(), problem.ny(), problem.horizon);
    let cons = &problem.constraints;
    // (rows, primaries) per stage of a box group.
    let boxed = |b: Option<&crate::problem::Bounds>| -> (usize, usize) {
        b.map_or((0, 0), |b| {
            let sides = b.min.iter().filter(|v| v.is_finite()).count()
                + b.max.iter().filter(|v| v.is_finite()).count();
            let prims = (0..b.min.len())
                .filter(|&i| b.min[i].is_finite() || b.max[i].is_finite())
                .count();
            (sides, prims)
        })
    };
    let (ur, up) = boxed(cons.u.as_ref());
    let (dr, dp) = boxed(cons.du.as_ref());
    let (xr, xp) = boxed(cons.x.as_ref());
    let (yr, yp) = boxed(cons.y.as_ref());
    let pr = cons.x_poly.as_ref().map_or(0, |pl| pl.p.nrows());
    let soft_x = if cons.soft.x.is_some() { xr + pr } else { 0 };
    let soft_y = if cons.soft.y.is_some() { yr } else { 0 };
    let nslack = big_n.saturating_mul(soft_x + soft_y);
    let nz = m.saturating_mul(big_n).saturating_add(nslack);
    let (tr, tp) = match &cons.terminal {
        Terminal::Polyhedron(pl) => (pl.p.nrows(), pl.p.nrows()),
        _ => (0, 0),
    };
    let rows = big_n
        .saturating_mul(ur + dr + xr + pr + yr)
        .saturating_add(tr)
        .saturating_add(nslack);
    let prims = big_n
        .saturating_mul(up + dp + xp + pr + yp)
        .saturating_add(tp)
        .saturating_add(nslack);
    let window = if problem.preview() {
        p.saturating_mul(big_n + 1)
    } else {
        p
    };
    let ncol = n + problem.nd() + problem.nv() + m + window;
    let values = nz
        .saturating_mul(ncol)
        .saturating_add(prims.saturating_mul(ncol))
        .saturating_add(nz.saturating_mul(prims))
        .saturating_add(nz.saturating_mul(nz))
        .saturating_add(rows);
    (nz, rows, prims, ncol, values)
}

fn size(problem: &Problem, locs: &BTreeMap<String, Loc>) -> Result<(), SpecError> {
    let (nz, _, prims, ncol, values) = estimate(problem);
    let big_n = problem.horizon;
    if nz > MAX_GENERATED_VARIABLES {
        return Err(SpecError::new(
            "N",
            loc(locs, "N"),
            format!(
                "the horizon N = {big_n} gives a QP of {nz} variables (m·N plus the slacks of soft constraints), more than the {MAX_GENERATED_VARIABLES} that generate within a minute (building the QP grows as the cube of the variables)"
            ),
            format!(
                "shorten N to at most {} (or soften fewer constraints)",
                (MAX_GENERATED_VARIABLES / problem.nu().max(1)).max(1)
            ),
        ));
    }
    if values > MAX_BAKED_VALUES {
        return Err(SpecError::new(
            "N",
            loc(locs, "N"),
            format!(
                "the horizon N = {big_n} would bake about {:.1} million values into the controller ({nz} variables, {prims} distinct constraint rows, {ncol} parameter columns: about {} MB of source), more than the {:.1} million that generate within a minute and 2 GB",
                values as f64 / 1e6,
                values.saturating_mul(35) / 1_000_000,
                MAX_BAKED_VALUES as f64 / 1e6
            ),
            "shorten N, bound fewer groups (constraints grow the tables by N rows each), or set trajectory.preview: false",
        ));
    }
    Ok(())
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
                    let (site, pre) =
                        crate::spec::datafile::point_site(&problem.data_files, "trajectory", i);
                    let path = format!("trajectory.points[{i}][{j}]");
                    let path = if !pre.is_empty() {
                        site
                    } else if locs.contains_key(&path) {
                        path
                    } else {
                        format!("trajectory.points[{i}]")
                    };
                    let what = format!("{pre}the reference is a parameter of the QP");
                    return Err(beyond(path, *v, &what));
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
