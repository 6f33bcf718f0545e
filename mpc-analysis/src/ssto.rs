//! Steady-state target optimisation (REFERENCE §2).

use nalgebra::DMatrix;

use mpc_linalg::{all_finite, count_above, rank_threshold, solve_lu, svd};

/// The steady-state target map of REFERENCE §2.
#[derive(Debug, Clone, PartialEq)]
pub struct Ssto {
    /// `[xs; us] = map · r`, (n + m) × p.
    pub map: DMatrix<f64>,
    /// `[xs; us] = full · [e; r]` for `T [xs; us] = [e; r]`, (n + m) × (n + p), by the
    /// same rule (REFERENCE §5 moves the steady state with `e = Bv v + Bd d̂`). Its last p
    /// columns equal `map` up to rounding (`map` is computed on its own, so that specs
    /// without §5 keep their exact bits).
    pub full: DMatrix<f64>,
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
/// Per REFERENCE §2: exact (LU solve) where T is square and invertible; otherwise the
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
        full: DMatrix::from_element(cols, rows, f64::NAN),
        rank: 0,
        rows,
        cols,
        cond: f64::INFINITY,
        exact: false,
    };
    if rows == 0 || cols == 0 {
        return Ssto {
            map: DMatrix::zeros(cols, p),
            full: DMatrix::zeros(cols, rows),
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
    // One-sided Jacobi, not nalgebra's SVD with vectors (see `linalg::svd`).
    let Some(svd) = svd(&t) else {
        return failed;
    };
    let sv = &svd.s;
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
    let eye = DMatrix::identity(rows, rows);
    if exact
        && let Some(map) = solve_lu(&t, &rhs)
        && let Some(full) = solve_lu(&t, &eye)
    {
        return Ssto {
            map,
            full,
            rank,
            rows,
            cols,
            cond,
            exact,
        };
    }
    // Minimum-norm least squares: V Σ^+ U' rhs over the singular values above thr.
    let utr = svd.u.columns(0, rank).transpose() * &rhs;
    let mut scaled = utr;
    for i in 0..rank {
        let inv = 1.0 / sv[i];
        scaled.row_mut(i).scale_mut(inv);
    }
    let map = svd.v.columns(0, rank) * scaled;
    let mut scaled_full = svd.u.columns(0, rank).transpose();
    for i in 0..rank {
        let inv = 1.0 / sv[i];
        scaled_full.row_mut(i).scale_mut(inv);
    }
    let full = svd.v.columns(0, rank) * scaled_full;
    Ssto {
        map,
        full,
        rank,
        rows,
        cols,
        cond,
        exact: false,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn m(rows: usize, cols: usize, v: &[f64]) -> DMatrix<f64> {
        DMatrix::from_row_slice(rows, cols, v)
    }

    fn t_matrix(
        a: &DMatrix<f64>,
        b: &DMatrix<f64>,
        c: &DMatrix<f64>,
        d: &DMatrix<f64>,
    ) -> DMatrix<f64> {
        let (n, nu, p) = (a.nrows(), b.ncols(), c.nrows());
        let mut t = DMatrix::zeros(n + p, n + nu);
        t.view_mut((0, 0), (n, n))
            .copy_from(&(DMatrix::identity(n, n) - a));
        t.view_mut((0, n), (n, nu)).copy_from(&(-b));
        t.view_mut((n, 0), (p, n)).copy_from(c);
        t.view_mut((n, n), (p, nu)).copy_from(d);
        t
    }

    #[test]
    fn square_invertible_is_exact() {
        let a = m(2, 2, &[0.9, 0.1, 0.0, 0.8]);
        let b = m(2, 1, &[0.0, 1.0]);
        let c = m(1, 2, &[1.0, 0.0]);
        let d = m(1, 1, &[0.0]);
        let st = ssto(&a, &b, &c, &d);
        assert!(st.exact);
        assert_eq!((st.rank, st.rows, st.cols), (3, 3, 3));
        assert!(st.cond.is_finite() && st.cond >= 1.0);
        let t = t_matrix(&a, &b, &c, &d);
        let want = t.try_inverse().unwrap().columns(2, 1).into_owned();
        assert!((&st.map - want).norm() < 1e-14);
        // Steady state for r = 1: xs = (1, 1), us = 0.2.
        assert!((st.map - m(3, 1, &[1.0, 1.0, 0.2])).norm() < 1e-14);
    }

    #[test]
    fn fewer_outputs_than_inputs_is_minimum_norm() {
        // n = 1, m = 2, p = 1: xs = r, us1 + us2 = 0.5 r, minimum norm splits evenly.
        let a = m(1, 1, &[0.5]);
        let b = m(1, 2, &[1.0, 1.0]);
        let c = m(1, 1, &[1.0]);
        let d = m(1, 2, &[0.0, 0.0]);
        let st = ssto(&a, &b, &c, &d);
        assert!(!st.exact);
        assert_eq!((st.rank, st.rows, st.cols), (2, 2, 3));
        assert!(st.cond.is_finite());
        assert!((&st.map - m(3, 1, &[1.0, 0.25, 0.25])).norm() < 1e-14);
        let t = t_matrix(&a, &b, &c, &d);
        let pinv = t.clone().pseudo_inverse(1e-12).unwrap();
        assert!((&st.map - pinv.columns(1, 1)).norm() < 1e-14);
    }

    #[test]
    fn singular_t_uses_pseudo_inverse() {
        // Integrator mode neither driven nor seen: T = [[0,0,0],[0,0.5,-1],[0,1,0]].
        let a = m(2, 2, &[1.0, 0.0, 0.0, 0.5]);
        let b = m(2, 1, &[0.0, 1.0]);
        let c = m(1, 2, &[0.0, 1.0]);
        let d = m(1, 1, &[0.0]);
        let st = ssto(&a, &b, &c, &d);
        assert!(!st.exact);
        assert_eq!(st.rank, 2);
        assert_eq!(st.cond, f64::INFINITY);
        assert!((&st.map - m(3, 1, &[0.0, 1.0, 0.5])).norm() < 1e-14);
        // Integrator with D = 0 and an input that cannot reach the output:
        // T = [[0, -1], [0, 0]], inconsistent, least squares gives zero.
        let st = ssto(
            &m(1, 1, &[1.0]),
            &m(1, 1, &[1.0]),
            &m(1, 1, &[0.0]),
            &m(1, 1, &[0.0]),
        );
        assert!(!st.exact);
        assert_eq!(st.rank, 1);
        assert!(st.map.norm() == 0.0);
        // Zero T (A = I, B = 0, C = 0): rank 0, map 0, no panic.
        let st = ssto(
            &m(1, 1, &[1.0]),
            &m(1, 1, &[0.0]),
            &m(1, 1, &[0.0]),
            &m(1, 1, &[0.0]),
        );
        assert_eq!(st.rank, 0);
        assert_eq!(st.map, DMatrix::zeros(2, 1));
    }

    #[test]
    fn non_finite_does_not_panic() {
        let st = ssto(
            &m(1, 1, &[f64::NAN]),
            &m(1, 1, &[1.0]),
            &m(1, 1, &[1.0]),
            &m(1, 1, &[0.0]),
        );
        assert!(!st.exact);
        assert!(st.map.iter().all(|v| v.is_nan()));
    }
}
