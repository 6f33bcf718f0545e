//! Steady-state target optimisation (SPEC §2).

use nalgebra::DMatrix;

use super::linalg::{all_finite, count_above, rank_threshold, solve_lu};
use super::tol::{DECOMP_EPS, DECOMP_MAX_ITER_PER_DIM};

/// The steady-state target map of SPEC §2.
#[derive(Debug, Clone, PartialEq)]
pub struct Ssto {
    /// `[xs; us] = map · r`, (n + m) × p.
    pub map: DMatrix<f64>,
    /// Numerical rank of `T = [[I - A, -B], [C, D]]` (threshold
    /// `max(rows, cols) · ε · σ_max`).
    pub rank: usize,
    /// Rows of T (n + p).
    pub rows: usize,
    /// Columns of T (n + m).
    pub cols: usize,
    /// 2-norm condition number `σ_max / σ_min` of T over all `min(rows, cols)`
    /// singular values (for a full-rank non-square T, that of its pseudo-inverse
    /// solution); `+inf` when T is rank deficient (`rank < min(rows, cols)`), zero
    /// or empty.
    pub cond: f64,
    /// True when T is square and invertible (by the rank test), so `map` is the
    /// exact solution (LU with partial pivoting).
    pub exact: bool,
}

/// Steady-state target map for `T [xs; us] = [0; r]`, `T = [[I - A, -B], [C, D]]`
/// ((n + p) × (n + m)).
///
/// Per SPEC §2: exact (LU solve) where T is square and invertible; otherwise the
/// minimum-norm least-squares solution `T^+ [0; I_p]`, where singular values below
/// `max(rows, cols) · ε · σ_max` (ε = `f64::EPSILON`) count as zero, both for the
/// invertibility test and in the pseudo-inverse.
///
/// Never panics; for non-finite input (or an SVD that does not converge) returns a
/// NaN map with rank 0, `cond = inf`, `exact = false`.
pub fn ssto(a: &DMatrix<f64>, b: &DMatrix<f64>, c: &DMatrix<f64>, d: &DMatrix<f64>) -> Ssto {
    let n = a.nrows();
    let m = b.ncols();
    let p = c.nrows();
    let (rows, cols) = (n + p, n + m);
    let mut t = DMatrix::zeros(rows, cols);
    t.view_mut((0, 0), (n, n))
        .copy_from(&(DMatrix::<f64>::identity(n, n) - a));
    t.view_mut((0, n), (n, m)).copy_from(&(-b));
    t.view_mut((n, 0), (p, n)).copy_from(c);
    t.view_mut((n, n), (p, m)).copy_from(d);
    let mut rhs = DMatrix::zeros(rows, p);
    rhs.view_mut((n, 0), (p, p)).fill_with_identity();

    let failed = Ssto {
        map: DMatrix::from_element(cols, p, f64::NAN),
        rank: 0,
        rows,
        cols,
        cond: f64::INFINITY,
        exact: false,
    };
    if rows == 0 || cols == 0 {
        return Ssto {
            map: DMatrix::zeros(cols, p),
            rank: 0,
            rows,
            cols,
            cond: f64::INFINITY,
            exact: rows == cols,
        };
    }
    if !all_finite(&t) {
        return failed;
    }
    let it = DECOMP_MAX_ITER_PER_DIM * rows.max(cols);
    let Some(svd) = t.clone().try_svd(true, true, DECOMP_EPS, it) else {
        return failed;
    };
    let sv = &svd.singular_values;
    let smax = sv[0];
    let thr = rank_threshold(rows, cols, smax);
    let rank = count_above(sv, thr);
    let smin = sv[sv.len() - 1];
    let cond = if rank == rows.min(cols) && smin > 0.0 {
        smax / smin
    } else {
        f64::INFINITY
    };
    let exact = rows == cols && rank == rows;
    if exact && let Some(map) = solve_lu(&t, &rhs) {
        return Ssto {
            map,
            rank,
            rows,
            cols,
            cond,
            exact,
        };
    }
    // Minimum-norm least squares: V Σ^+ U' rhs over the singular values above thr.
    let (Some(u), Some(vt)) = (svd.u.as_ref(), svd.v_t.as_ref()) else {
        return failed;
    };
    let utr = u.columns(0, rank).transpose() * &rhs;
    let mut scaled = utr;
    for i in 0..rank {
        let inv = 1.0 / sv[i];
        scaled.row_mut(i).scale_mut(inv);
    }
    let map = vt.rows(0, rank).transpose() * scaled;
    Ssto {
        map,
        rank,
        rows,
        cols,
        cond,
        exact: false,
    }
}
