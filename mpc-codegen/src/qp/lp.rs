//! Small helpers around Clarabel: dense-to-CSC conversion and a tiny LP.

use clarabel::algebra::CscMatrix;
use clarabel::solver::{
    DefaultSettingsBuilder, DefaultSolver, IPSolver, NonnegativeConeT, SolverStatus,
};
use nalgebra::{DMatrix, DVector};

/// Feasibility and gap tolerance of the redundancy LPs.
pub(crate) const LP_TOL: f64 = 1e-10;

/// Converts a dense matrix to CSC, keeping exact non-zeros; with `upper_only` only the
/// entries on or above the diagonal (Clarabel's P).
pub(crate) fn dense_to_csc(a: &DMatrix<f64>, upper_only: bool) -> CscMatrix<f64> {
    let (nr, nc) = a.shape();
    let mut colptr = Vec::with_capacity(nc + 1);
    let mut rowval = Vec::new();
    let mut nzval = Vec::new();
    colptr.push(0);
    for j in 0..nc {
        let last = if upper_only { (j + 1).min(nr) } else { nr };
        for i in 0..last {
            let v = a[(i, j)];
            if v != 0.0 {
                rowval.push(i);
                nzval.push(v);
            }
        }
        colptr.push(rowval.len());
    }
    CscMatrix::new(nr, nc, colptr, rowval, nzval)
}

/// Maximises `c'e` subject to `A e <= b`; returns the attained value. The caller makes
/// sure the LP is bounded and feasible; anything else is an error.
pub(crate) fn lp_max(c: &DVector<f64>, a: &DMatrix<f64>, b: &DVector<f64>) -> Result<f64, String> {
    lp_argmax(c, a, b).map(|(v, _)| v)
}

/// [`lp_max`] with the maximiser.
pub(crate) fn lp_argmax(
    c: &DVector<f64>,
    a: &DMatrix<f64>,
    b: &DVector<f64>,
) -> Result<(f64, DVector<f64>), String> {
    let n = c.len();
    let q: Vec<f64> = c.iter().map(|v| -v).collect();
    let x = qp_ineq(&CscMatrix::zeros((n, n)), &q, a, b, LP_TOL)?;
    Ok((c.dot(&x), x))
}

/// `argmin ½ x'Px + q'x  s.t.  A x <= b` by Clarabel (`p` upper triangle, CSC), with gap
/// and feasibility tolerance `tol` and at most 400 iterations. Reduced-accuracy answers
/// are refused (an error naming the status): callers then take the conservative branch.
pub(crate) fn qp_ineq(
    p: &CscMatrix<f64>,
    q: &[f64],
    a: &DMatrix<f64>,
    b: &DVector<f64>,
    tol: f64,
) -> Result<DVector<f64>, String> {
    let acsc = dense_to_csc(a, false);
    let bv: Vec<f64> = b.iter().copied().collect();
    let cones = [NonnegativeConeT(a.nrows())];
    let settings = DefaultSettingsBuilder::default()
        .verbose(false)
        .tol_gap_abs(tol)
        .tol_gap_rel(tol)
        .tol_feas(tol)
        .max_iter(400)
        .build()
        .map_err(|e| e.to_string())?;
    let mut solver =
        DefaultSolver::new(p, q, &acsc, &bv, &cones, settings).map_err(|e| e.to_string())?;
    solver.solve();
    match solver.solution.status {
        SolverStatus::Solved => Ok(DVector::from_column_slice(&solver.solution.x)),
        s => Err(format!("{s:?}")),
    }
}
