//! The unconstrained receding-horizon gain.

use nalgebra::DMatrix;

use super::linalg::{solve_spd, symmetrize};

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
