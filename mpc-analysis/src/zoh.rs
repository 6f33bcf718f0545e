//! Matrix exponential and zero-order-hold discretisation.

use nalgebra::DMatrix;

use mpc_linalg::{all_finite, solve_lu};

/// Numerator coefficients `b_0 .. b_13` of the [13/13] Padé approximant of `e^x`
/// (Higham 2005, "The scaling and squaring method for the matrix exponential
/// revisited"), normalised so that `b_13 = 1`. They satisfy
/// `b_j = b_{j+1} (2m - j)(j + 1) / (m - j)` with m = 13 (checked in a test).
const PADE13: [f64; 14] = [
    64_764_752_532_480_000.0,
    32_382_376_266_240_000.0,
    7_771_770_303_897_600.0,
    1_187_353_796_428_800.0,
    129_060_195_264_000.0,
    10_559_470_521_600.0,
    670_442_572_800.0,
    33_522_128_640.0,
    1_323_241_920.0,
    40_840_800.0,
    960_960.0,
    16_380.0,
    182.0,
    1.0,
];

/// Largest 1-norm for which the [13/13] Padé approximant meets unit-roundoff
/// backward error in double precision (Higham 2005, Table 2.3, θ_13).
const THETA13: f64 = 5.371_920_351_148_152;

/// Maximum number of squarings. `‖A‖_1 ≤ θ_13 · 2^1100` covers every finite
/// matrix, so the cap is reached only by a non-finite norm, which is caught
/// first; it exists to keep the loop bounded by construction.
const MAX_SQUARINGS: i32 = 1100;

/// Induced 1-norm (max absolute column sum).
fn norm1(a: &DMatrix<f64>) -> f64 {
    a.column_iter()
        .map(|c| c.iter().map(|v| v.abs()).sum::<f64>())
        .fold(0.0, f64::max)
}

/// Matrix exponential `e^A` by scaling and squaring with the [13/13] Padé
/// approximant (Higham 2005): `A` is scaled by `2^-s` so that
/// `‖A 2^-s‖_1 ≤ θ_13`, the approximant is evaluated with the even/odd
/// splitting (six matrix products and one LU solve), and the result is squared
/// `s` times.
///
/// Never panics: a non-square or non-finite input (or a singular Padé
/// denominator, which cannot happen for finite input) gives a NaN matrix.
pub fn expm(a: &DMatrix<f64>) -> DMatrix<f64> {
    let n = a.nrows();
    let nan = DMatrix::from_element(n, a.ncols(), f64::NAN);
    if !a.is_square() || !all_finite(a) {
        return nan;
    }
    if n == 0 {
        return DMatrix::zeros(0, 0);
    }
    let nrm = norm1(a);
    if !nrm.is_finite() {
        return nan;
    }
    let s = if nrm > THETA13 {
        ((nrm / THETA13).log2().ceil() as i32).clamp(0, MAX_SQUARINGS)
    } else {
        0
    };
    let a = a * 2f64.powi(-s);
    let b = &PADE13;
    let id = DMatrix::<f64>::identity(n, n);
    let a2 = &a * &a;
    let a4 = &a2 * &a2;
    let a6 = &a4 * &a2;
    let u_inner = &a6 * (&a6 * b[13] + &a4 * b[11] + &a2 * b[9])
        + &a6 * b[7]
        + &a4 * b[5]
        + &a2 * b[3]
        + &id * b[1];
    let u = &a * u_inner;
    let v = &a6 * (&a6 * b[12] + &a4 * b[10] + &a2 * b[8])
        + &a6 * b[6]
        + &a4 * b[4]
        + &a2 * b[2]
        + &id * b[0];
    let Some(mut r) = solve_lu(&(&v - &u), &(&v + &u)) else {
        return nan;
    };
    for _ in 0..s {
        r = &r * &r;
    }
    r
}

/// Zero-order-hold discretisation of `x' = A x + B u` with sample time `dt`:
/// `exp([[A, B], [0, 0]] dt) = [[Ad, Bd], [0, I]]`, returns `(Ad, Bd)`.
///
/// `dt = 0` gives `(I, 0)`. Never panics (see [`expm`]).
pub fn zoh(a: &DMatrix<f64>, b: &DMatrix<f64>, dt: f64) -> (DMatrix<f64>, DMatrix<f64>) {
    let n = a.nrows();
    let m = b.ncols();
    if !a.is_square() || b.nrows() != n {
        return (
            DMatrix::from_element(n, a.ncols(), f64::NAN),
            DMatrix::from_element(b.nrows(), m, f64::NAN),
        );
    }
    let mut big = DMatrix::zeros(n + m, n + m);
    big.view_mut((0, 0), (n, n)).copy_from(&(a * dt));
    big.view_mut((0, n), (n, m)).copy_from(&(b * dt));
    let e = expm(&big);
    (
        e.view((0, 0), (n, n)).into_owned(),
        e.view((0, n), (n, m)).into_owned(),
    )
}

/// Zero-order hold of `x' = A x + B_1 u_1 + ... + B_k u_k`: one [`zoh`] of A with the
/// stacked input matrix `[B_1 ... B_k]`, split back into the discrete-time blocks
/// (REFERENCE §5: the model's B, Bv and Bd are discretised together).
///
/// A single block gives exactly `zoh(a, b, dt)`, bit for bit. Never panics: a block
/// whose row count differs from A's makes every result NaN (see [`zoh`]).
pub fn zoh_blocks(
    a: &DMatrix<f64>,
    blocks: &[&DMatrix<f64>],
    dt: f64,
) -> (DMatrix<f64>, Vec<DMatrix<f64>>) {
    if let [b] = blocks {
        let (ad, bd) = zoh(a, b, dt);
        return (ad, vec![bd]);
    }
    let n = a.nrows();
    let total: usize = blocks.iter().map(|b| b.ncols()).sum();
    if blocks.iter().any(|b| b.nrows() != n) {
        return (
            DMatrix::from_element(n, a.ncols(), f64::NAN),
            blocks
                .iter()
                .map(|b| DMatrix::from_element(b.nrows(), b.ncols(), f64::NAN))
                .collect(),
        );
    }
    let mut stacked = DMatrix::zeros(n, total);
    let mut col = 0;
    for b in blocks {
        stacked.view_mut((0, col), (n, b.ncols())).copy_from(b);
        col += b.ncols();
    }
    let (ad, bd) = zoh(a, &stacked, dt);
    let mut out = Vec::with_capacity(blocks.len());
    let mut col = 0;
    for b in blocks {
        out.push(bd.view((0, col), (bd.nrows(), b.ncols())).into_owned());
        col += b.ncols();
    }
    (ad, out)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn zoh_blocks_one_block_is_zoh_and_blocks_match_separate_holds() {
        let a = DMatrix::from_row_slice(2, 2, &[-0.3, 1.0, -2.0, -0.1]);
        let b = DMatrix::from_row_slice(2, 1, &[0.0, 1.0]);
        let bv = DMatrix::from_row_slice(2, 2, &[1.0, 0.5, -0.2, 0.0]);
        let (ad1, bd1) = zoh(&a, &b, 0.2);
        let (ad, blocks) = zoh_blocks(&a, &[&b], 0.2);
        assert_eq!(ad, ad1);
        assert_eq!(blocks[0], bd1);
        // Each block of the stacked hold is the hold of that block alone (up to rounding).
        let (ad2, blocks) = zoh_blocks(&a, &[&b, &bv], 0.2);
        let (_, bvd) = zoh(&a, &bv, 0.2);
        assert!((&ad2 - &ad1).norm() < 1e-14);
        assert!((&blocks[0] - &bd1).norm() < 1e-14);
        assert!((&blocks[1] - &bvd).norm() < 1e-14);
        assert_eq!(blocks[1].shape(), (2, 2));
        // Wrong rows: NaN, no panic.
        let bad = DMatrix::from_element(3, 1, 1.0);
        let (ad3, blocks) = zoh_blocks(&a, &[&b, &bad], 0.2);
        assert!(ad3.iter().all(|v| v.is_nan()));
        assert_eq!(blocks[1].shape(), (3, 1));
    }

    #[test]
    fn pade13_coefficients_follow_the_recurrence() {
        let m = 13.0;
        for j in 0..13 {
            let jf = j as f64;
            let want = PADE13[j + 1] * (2.0 * m - jf) * (jf + 1.0) / (m - jf);
            assert_eq!(PADE13[j], want, "b_{j}");
        }
    }

    #[test]
    fn expm_scalar_diagonal_and_rotation() {
        for &x in &[0.0, 1e-8, 0.5, -3.0, 7.0, 40.0, -40.0] {
            let e = expm(&DMatrix::from_element(1, 1, x));
            assert!(((e[(0, 0)] - x.exp()) / x.exp()).abs() < 1e-13, "x = {x}");
        }
        let w: f64 = 10.0;
        let a = DMatrix::from_row_slice(2, 2, &[0.0, w, -w, 0.0]);
        let e = expm(&a);
        let want = DMatrix::from_row_slice(2, 2, &[w.cos(), w.sin(), -w.sin(), w.cos()]);
        assert!((e - want).norm() < 1e-12);
        // Nilpotent: exp(N) = I + N + N^2/2.
        let nmat = DMatrix::from_row_slice(3, 3, &[0.0, 1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0]);
        let want = DMatrix::from_row_slice(3, 3, &[1.0, 1.0, 0.5, 0.0, 1.0, 1.0, 0.0, 0.0, 1.0]);
        assert!((expm(&nmat) - want).norm() < 1e-15);
    }

    #[test]
    fn expm_non_finite_does_not_panic() {
        let a = DMatrix::from_row_slice(2, 2, &[f64::INFINITY, 0.0, 0.0, 1.0]);
        assert!(expm(&a).iter().all(|v| v.is_nan()));
        let a = DMatrix::from_row_slice(1, 1, &[1e300]);
        let e = expm(&a);
        assert!(e[(0, 0)].is_infinite() || e[(0, 0)].is_nan());
        assert_eq!(expm(&DMatrix::zeros(0, 0)).nrows(), 0);
    }

    #[test]
    fn zoh_double_integrator_closed_form() {
        let a = DMatrix::from_row_slice(2, 2, &[0.0, 1.0, 0.0, 0.0]);
        let b = DMatrix::from_row_slice(2, 1, &[0.0, 1.0]);
        for &dt in &[0.0, 0.01, 0.1, 1.0, 25.0] {
            let (ad, bd) = zoh(&a, &b, dt);
            let ad_want = DMatrix::from_row_slice(2, 2, &[1.0, dt, 0.0, 1.0]);
            let bd_want = DMatrix::from_row_slice(2, 1, &[dt * dt / 2.0, dt]);
            let scale = 1.0 + dt * dt;
            assert!((ad - ad_want).norm() <= 1e-14 * scale, "dt = {dt}");
            assert!((bd - bd_want).norm() <= 1e-14 * scale, "dt = {dt}");
        }
    }

    #[test]
    fn zoh_first_order_closed_form() {
        for &(a, b, dt) in &[(-2.0, 3.0, 0.1), (0.7, -1.5, 0.5), (-50.0, 1.0, 0.2)] {
            let (ad, bd) = zoh(
                &DMatrix::from_element(1, 1, a),
                &DMatrix::from_element(1, 1, b),
                dt,
            );
            let ad_want = f64::exp(a * dt);
            let bd_want = (f64::exp(a * dt) - 1.0) / a * b;
            assert!((ad[(0, 0)] - ad_want).abs() < 1e-14 * ad_want.abs().max(1.0));
            assert!((bd[(0, 0)] - bd_want).abs() < 1e-14 * bd_want.abs().max(1.0));
        }
        // a = 0: pure integrator, Bd = b dt.
        let (ad, bd) = zoh(
            &DMatrix::zeros(1, 1),
            &DMatrix::from_element(1, 1, 2.0),
            0.3,
        );
        assert_eq!(ad[(0, 0)], 1.0);
        assert!((bd[(0, 0)] - 0.6).abs() < 1e-15);
    }
}
