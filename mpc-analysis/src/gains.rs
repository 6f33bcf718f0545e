//! The unconstrained receding-horizon gain.

use nalgebra::DMatrix;

use mpc_linalg::{solve_spd, symmetrize};

/// Unconstrained receding-horizon gain for r = 0 with every constraint dropped
/// (terminal equality included) and input-move weight S.
///
/// Cost `Σ_{j=0}^{N-1} x_j'Qx_j + u_j'Ru_j + (u_j - u_{j-1})'S(u_j - u_{j-1}) +
/// x_N'Px_N` with `u_{-1}` given. Returns `(K_N, K_N_uprev)` (m × n, m × m) with
/// `u_0 = K_N x + K_N_uprev u_{-1}`.
///
/// Computed by the backward Riccati recursion on the augmented state
/// `z = (x, u_prev)`: `z+ = [A 0; 0 0] z + [B; I] u`, stage cost
/// `z'diag(Q, S)z + u'(R + S)u - 2u'S u_prev`, terminal weight `diag(P, 0)`;
/// each step solves `(R + S + B_z'P_zB_z) K = -(B_z'P_zA_z + [0, -S])` by
/// Cholesky (LU fallback). With `S = 0`, `K_N_uprev = 0`.
///
/// `n = 0` (no decisions) returns zero gains; a failed solve (only possible for
/// an R that is not positive definite or non-finite data) returns NaN gains.
pub fn horizon_gain(
    a: &DMatrix<f64>,
    b: &DMatrix<f64>,
    q: &DMatrix<f64>,
    r: &DMatrix<f64>,
    s: &DMatrix<f64>,
    p: &DMatrix<f64>,
    n: usize,
) -> (DMatrix<f64>, DMatrix<f64>) {
    let nx = a.nrows();
    let m = b.ncols();
    let nz = nx + m;
    if n == 0 {
        return (DMatrix::zeros(m, nx), DMatrix::zeros(m, m));
    }
    let mut az = DMatrix::zeros(nz, nz);
    az.view_mut((0, 0), (nx, nx)).copy_from(a);
    let mut bz = DMatrix::zeros(nz, m);
    bz.view_mut((0, 0), (nx, m)).copy_from(b);
    bz.view_mut((nx, 0), (m, m)).fill_with_identity();
    let mut qz = DMatrix::zeros(nz, nz);
    qz.view_mut((0, 0), (nx, nx)).copy_from(q);
    qz.view_mut((nx, nx), (m, m)).copy_from(s);
    let qz = symmetrize(&qz);
    let rz = symmetrize(&(r + s));
    // Cross term N_z' = [0, -S] (m × nz).
    let mut nzt = DMatrix::zeros(m, nz);
    nzt.view_mut((0, nx), (m, m)).copy_from(&(-s));
    let mut pz = DMatrix::zeros(nz, nz);
    pz.view_mut((0, 0), (nx, nx)).copy_from(&symmetrize(p));

    let nan = || {
        (
            DMatrix::from_element(m, nx, f64::NAN),
            DMatrix::from_element(m, m, f64::NAN),
        )
    };
    let mut kz = DMatrix::zeros(m, nz);
    for _ in 0..n {
        let btp = bz.transpose() * &pz;
        let h = symmetrize(&(&rz + &btp * &bz));
        let g = &btp * &az + &nzt;
        let Some(x) = solve_spd(&h, &g) else {
            return nan();
        };
        kz = -x;
        pz = symmetrize(&(&qz + az.transpose() * &pz * &az + g.transpose() * &kz));
    }
    (
        kz.view((0, 0), (m, nx)).into_owned(),
        kz.view((0, nx), (m, m)).into_owned(),
    )
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::dare;

    fn m(rows: usize, cols: usize, v: &[f64]) -> DMatrix<f64> {
        DMatrix::from_row_slice(rows, cols, v)
    }

    /// Batch (condensed) solution of the same finite-horizon problem, written
    /// independently: the cost is a quadratic form in w = (x, u_prev, u_0..u_{N-1}),
    /// minimised over the u's by the normal equations.
    #[allow(clippy::too_many_arguments)]
    fn batch_gain(
        a: &DMatrix<f64>,
        b: &DMatrix<f64>,
        q: &DMatrix<f64>,
        r: &DMatrix<f64>,
        s: &DMatrix<f64>,
        p: &DMatrix<f64>,
        n: usize,
    ) -> DMatrix<f64> {
        let (nx, nu) = (a.nrows(), b.ncols());
        let nw = nx + nu + n * nu;
        let sel_u = |j: usize| {
            let mut e = DMatrix::zeros(nu, nw);
            e.view_mut((0, nx + nu + j * nu), (nu, nu))
                .fill_with_identity();
            e
        };
        let mut uprev = DMatrix::zeros(nu, nw);
        uprev.view_mut((0, nx), (nu, nu)).fill_with_identity();
        let mut x = DMatrix::zeros(nx, nw);
        x.view_mut((0, 0), (nx, nx)).fill_with_identity();
        let mut w = DMatrix::zeros(nw, nw);
        for j in 0..n {
            let u = sel_u(j);
            let du = &u - &uprev;
            w += x.transpose() * q * &x + u.transpose() * r * &u + du.transpose() * s * &du;
            x = a * &x + b * &u;
            uprev = u;
        }
        w += x.transpose() * p * &x;
        let nz = nx + nu;
        let wuu = w.view((nz, nz), (n * nu, n * nu)).into_owned();
        let wuz = w.view((nz, 0), (n * nu, nz)).into_owned();
        let sol = -wuu.try_inverse().unwrap() * wuz;
        sol.rows(0, nu).into_owned()
    }

    fn example() -> [DMatrix<f64>; 4] {
        let a = m(2, 2, &[1.0, 0.1, 0.0, 0.9]);
        let b = m(2, 1, &[0.0, 0.1]);
        let q = m(2, 2, &[10.0, 0.0, 0.0, 1.0]);
        let r = m(1, 1, &[0.1]);
        [a, b, q, r]
    }

    #[test]
    fn n1_closed_form() {
        let [a, b, q, r] = example();
        let p = m(2, 2, &[3.0, 0.5, 0.5, 2.0]);
        let s = DMatrix::zeros(1, 1);
        let (k, ku) = horizon_gain(&a, &b, &q, &r, &s, &p, 1);
        let want = -(&r + b.transpose() * &p * &b).try_inverse().unwrap() * b.transpose() * &p * &a;
        assert!((k - want).norm() < 1e-14);
        assert_eq!(ku, DMatrix::zeros(1, 1));
        // With S: u = -(R + S + B'PB)^{-1} (B'PA x - S u_prev).
        let s = m(1, 1, &[0.7]);
        let (k, ku) = horizon_gain(&a, &b, &q, &r, &s, &p, 1);
        let hinv = (&r + &s + b.transpose() * &p * &b).try_inverse().unwrap();
        assert!((k - -&hinv * b.transpose() * &p * &a).norm() < 1e-14);
        assert!((ku - &hinv * &s).norm() < 1e-14);
    }

    #[test]
    fn long_horizon_tends_to_lqr() {
        let [a, b, q, r] = example();
        let sol = dare(&a, &b, &q, &r).unwrap();
        let s = DMatrix::zeros(1, 1);
        let (k, _) = horizon_gain(&a, &b, &q, &r, &s, &DMatrix::zeros(2, 2), 2000);
        assert!((k - &sol.k).norm() < 1e-9 * sol.k.norm());
    }

    #[test]
    fn dare_terminal_weight_gives_lqr_for_every_n() {
        let [a, b, q, r] = example();
        let sol = dare(&a, &b, &q, &r).unwrap();
        let s = DMatrix::zeros(1, 1);
        for n in [1, 2, 5, 20, 100] {
            let (k, ku) = horizon_gain(&a, &b, &q, &r, &s, &sol.p, n);
            assert!((k - &sol.k).norm() < 1e-9, "N = {n}");
            assert!(ku.norm() < 1e-12);
        }
    }

    #[test]
    fn move_weight_matches_batch_solution() {
        let a = m(3, 3, &[1.0, 0.2, 0.0, 0.0, 0.95, 0.1, 0.3, 0.0, 1.05]);
        let b = m(3, 2, &[0.0, 0.1, 0.1, 0.0, 0.05, 0.2]);
        let q = m(3, 3, &[2.0, 0.1, 0.0, 0.1, 1.0, 0.0, 0.0, 0.0, 0.5]);
        let r = m(2, 2, &[0.1, 0.02, 0.02, 0.2]);
        let s = m(2, 2, &[1.0, 0.3, 0.3, 0.5]);
        let p = dare(&a, &b, &q, &r).unwrap().p;
        for n in [1, 3, 8] {
            let (k, ku) = horizon_gain(&a, &b, &q, &r, &s, &p, n);
            let want = batch_gain(&a, &b, &q, &r, &s, &p, n);
            assert!((&k - want.columns(0, 3)).norm() < 1e-9, "N = {n}");
            assert!((&ku - want.columns(3, 2)).norm() < 1e-9, "N = {n}");
            assert!(ku.norm() > 1e-3);
        }
        // N = 0: no decisions, zero gains.
        let (k, ku) = horizon_gain(&a, &b, &q, &r, &s, &p, 0);
        assert_eq!((k.shape(), ku.shape()), ((2, 3), (2, 2)));
        assert_eq!(k.norm() + ku.norm(), 0.0);
    }
}
