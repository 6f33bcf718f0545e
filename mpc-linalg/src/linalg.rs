//! Dense linear-algebra helpers: panic-free wrappers around nalgebra's
//! decompositions, eigenvalues, numerical rank, definiteness tests.
//!
//! Every wrapper returns `None` (or a conservative value) instead of panicking
//! when a decomposition fails or the input is not finite.

use nalgebra::{Complex, DMatrix, DVector};

use crate::tol::{DECOMP_EPS, DECOMP_MAX_ITER_PER_DIM, PD_RTOL, PSD_RTOL, RANK_EPS, SYM_RTOL};

/// True when every entry of `m` is finite.
pub fn all_finite(m: &DMatrix<f64>) -> bool {
    m.iter().all(|v| v.is_finite())
}

/// Iteration cap for a decomposition of a matrix with the given dimensions.
fn max_iter(rows: usize, cols: usize) -> usize {
    DECOMP_MAX_ITER_PER_DIM * rows.max(cols).max(1)
}

/// Frobenius norm (0 for an empty matrix).
pub fn fro(m: &DMatrix<f64>) -> f64 {
    m.norm()
}

/// `(M + M') / 2`.
pub fn symmetrize(m: &DMatrix<f64>) -> DMatrix<f64> {
    (m + m.transpose()) * 0.5
}

/// Singular values of a real matrix, in descending order; `None` when the input is
/// not finite or the SVD does not converge. An empty matrix has no singular values.
pub fn singular_values(m: &DMatrix<f64>) -> Option<DVector<f64>> {
    if m.nrows() == 0 || m.ncols() == 0 {
        return Some(DVector::zeros(0));
    }
    if !all_finite(m) {
        return None;
    }
    let it = max_iter(m.nrows(), m.ncols());
    m.clone()
        .try_svd(false, false, DECOMP_EPS, it)
        .map(|s| s.singular_values)
}

/// A thin singular value decomposition `M = U Σ Vᵀ` (k = min(rows, cols)).
#[derive(Debug, Clone, PartialEq)]
pub struct Svd {
    /// Left singular vectors (rows × k, orthonormal columns where σ > 0, a zero
    /// column where σ = 0 and rows >= cols).
    pub u: DMatrix<f64>,
    /// Singular values, descending (k).
    pub s: DVector<f64>,
    /// Right singular vectors (cols × k, orthonormal columns where σ > 0, a zero
    /// column where σ = 0 and rows < cols).
    pub v: DMatrix<f64>,
}

/// Sweeps of [`svd`] before it gives up (it converges quadratically; 60 is far more
/// than any matrix here needs).
const JACOBI_MAX_SWEEPS: usize = 60;

/// The thin SVD by one-sided Jacobi rotations (Hestenes; Demmel & Veselić 1992): the
/// columns of a tall matrix are rotated in pairs until they are mutually orthogonal
/// to ε; their norms are the singular values, the accumulated rotations V. It is
/// accurate to ε relative to each singular value (not only to σ_max), and it is used
/// instead of nalgebra's `svd(true, _)`, which in nalgebra 0.35 returns wrong
/// singular values on some inputs once vectors are requested (nalgebra issue #1172;
/// found here by the differential tests: a 36 × 5 matrix of full rank came back with a
/// reconstruction error of 0.1). Every result is checked: `None` unless
/// `‖U Σ Vᵀ - M‖_F <= 1e-12 ‖M‖_F` (scaled by the size) and the input is finite.
pub fn svd(m: &DMatrix<f64>) -> Option<Svd> {
    let (rows, cols) = m.shape();
    if !all_finite(m) {
        return None;
    }
    if rows < cols {
        let t = svd(&m.transpose())?;
        return Some(Svd {
            u: t.v,
            s: t.s,
            v: t.u,
        });
    }
    let n = cols;
    let mut w = m.clone();
    let mut v = DMatrix::<f64>::identity(n, n);
    for _sweep in 0..JACOBI_MAX_SWEEPS {
        let mut rotated = false;
        for p in 0..n {
            for q in p + 1..n {
                let alpha = w.column(p).norm_squared();
                let beta = w.column(q).norm_squared();
                let gamma = w.column(p).dot(&w.column(q));
                if gamma == 0.0 || gamma.abs() <= f64::EPSILON * (alpha * beta).sqrt() {
                    continue;
                }
                rotated = true;
                let zeta = (beta - alpha) / (2.0 * gamma);
                let t = zeta.signum() / (zeta.abs() + (1.0 + zeta * zeta).sqrt());
                let c = 1.0 / (1.0 + t * t).sqrt();
                let sn = c * t;
                for mat in [&mut w, &mut v] {
                    for r in 0..mat.nrows() {
                        let (a, b) = (mat[(r, p)], mat[(r, q)]);
                        mat[(r, p)] = c * a - sn * b;
                        mat[(r, q)] = sn * a + c * b;
                    }
                }
            }
        }
        if !rotated {
            break;
        }
    }
    let norms: Vec<f64> = (0..n).map(|j| w.column(j).norm()).collect();
    let mut order: Vec<usize> = (0..n).collect();
    order.sort_by(|&a, &b| norms[b].total_cmp(&norms[a]));
    let mut u = DMatrix::zeros(rows, n);
    let mut vs = DMatrix::zeros(n, n);
    let mut s = DVector::zeros(n);
    for (k, &j) in order.iter().enumerate() {
        s[k] = norms[j];
        if norms[j] > 0.0 {
            u.set_column(k, &(w.column(j) / norms[j]));
        }
        vs.set_column(k, &v.column(j));
    }
    let recon = &u * DMatrix::from_diagonal(&s) * vs.transpose();
    let err = (recon - m).norm();
    let scale = m.norm() * (rows.max(cols).max(1) as f64);
    if !err.is_finite() || err > 1e-12 * scale {
        return None;
    }
    Some(Svd { u, s, v: vs })
}

/// Minimum-norm least-squares solution of `M X = B` through [`svd`], singular
/// values at most `rel_tol · σ_max` treated as zero; `None` when the SVD fails.
pub fn lstsq(m: &DMatrix<f64>, b: &DMatrix<f64>, rel_tol: f64) -> Option<DMatrix<f64>> {
    let d = svd(m)?;
    let smax = d.s.iter().fold(0.0f64, |a, v| a.max(*v));
    let mut x = DMatrix::zeros(m.ncols(), b.ncols());
    let utb = d.u.transpose() * b;
    for k in 0..d.s.len() {
        if d.s[k] > rel_tol * smax && d.s[k] > 0.0 {
            x += d.v.column(k) * (utb.row(k) / d.s[k]);
        }
    }
    Some(x)
}

/// Singular values of a complex matrix, in descending order; `None` on failure.
pub fn complex_singular_values(m: &DMatrix<Complex<f64>>) -> Option<DVector<f64>> {
    if m.nrows() == 0 || m.ncols() == 0 {
        return Some(DVector::zeros(0));
    }
    if !m.iter().all(|z| z.re.is_finite() && z.im.is_finite()) {
        return None;
    }
    let it = max_iter(m.nrows(), m.ncols());
    m.clone()
        .try_svd(false, false, DECOMP_EPS, it)
        .map(|s| s.singular_values)
}

/// The REFERENCE §2 rank threshold `max(rows, cols) · ε · σ_max`.
pub fn rank_threshold(rows: usize, cols: usize, sigma_max: f64) -> f64 {
    rows.max(cols) as f64 * RANK_EPS * sigma_max
}

/// Number of singular values that do not count as zero: REFERENCE §2 zeroes those
/// *below* the threshold, and a zero singular value is always zero (so the zero
/// matrix, whose threshold is 0, has rank 0).
pub fn count_above(sv: &DVector<f64>, threshold: f64) -> usize {
    sv.iter().filter(|&&s| s >= threshold && s > 0.0).count()
}

/// Numerical rank via the SVD: the number of singular values above
/// `max(rows, cols) · ε · σ_max` ([`rank_threshold`], ε = `f64::EPSILON`).
///
/// The zero matrix and empty matrices have rank 0. Non-finite input (or an SVD
/// that fails to converge) gives rank 0, the conservative answer for every
/// "is it full rank?" question asked in this module.
pub fn numerical_rank(m: &DMatrix<f64>) -> usize {
    match singular_values(m) {
        Some(sv) if !sv.is_empty() => {
            let thr = rank_threshold(m.nrows(), m.ncols(), sv[0]);
            count_above(&sv, thr)
        }
        _ => 0,
    }
}

/// Orthonormal basis of the range of `m` (columns of U for singular values above
/// the [`rank_threshold`]); `None` on failure.
pub fn orth(m: &DMatrix<f64>) -> Option<DMatrix<f64>> {
    let rows = m.nrows();
    if rows == 0 || m.ncols() == 0 {
        return Some(DMatrix::zeros(rows, 0));
    }
    if !all_finite(m) {
        return None;
    }
    let d = svd(m)?;
    let thr = rank_threshold(rows, m.ncols(), d.s[0]);
    let r = count_above(&d.s, thr);
    Some(d.u.columns(0, r).into_owned())
}

/// Eigenvalues of a general real square matrix (real Schur form), sorted by
/// descending modulus, then descending real part, then descending imaginary
/// part (so a conjugate pair lists `+im` first).
///
/// Non-finite input, or a Schur iteration that does not converge, gives `n`
/// NaN eigenvalues: every stability test treats them as "not stable".
pub fn eigenvalues(a: &DMatrix<f64>) -> Vec<Complex<f64>> {
    let n = a.nrows();
    let nan = || vec![Complex::new(f64::NAN, f64::NAN); n];
    if n == 0 {
        return Vec::new();
    }
    if !a.is_square() || !all_finite(a) {
        return nan();
    }
    let Some(schur) = a.clone().try_schur(DECOMP_EPS, max_iter(n, n)) else {
        return nan();
    };
    let mut ev: Vec<Complex<f64>> = schur.complex_eigenvalues().iter().copied().collect();
    if ev.iter().any(|z| !z.re.is_finite() || !z.im.is_finite()) {
        return nan();
    }
    ev.sort_by(|x, y| {
        y.norm()
            .total_cmp(&x.norm())
            .then(y.re.total_cmp(&x.re))
            .then(y.im.total_cmp(&x.im))
    });
    ev
}

/// Spectral radius `max |λ|`; `+inf` when the eigenvalues cannot be computed
/// (so that `spectral_radius(a) < 1` is false, the conservative answer). The
/// empty matrix has spectral radius 0.
pub fn spectral_radius(a: &DMatrix<f64>) -> f64 {
    let mut rho = 0.0_f64;
    for z in eigenvalues(a) {
        let r = z.norm();
        if !r.is_finite() {
            return f64::INFINITY;
        }
        rho = rho.max(r);
    }
    rho
}

/// Solves `H X = rhs` for a symmetric positive definite `H`: Cholesky, falling
/// back to LU when Cholesky fails. `None` if neither gives a finite solution.
pub fn solve_spd(h: &DMatrix<f64>, rhs: &DMatrix<f64>) -> Option<DMatrix<f64>> {
    if !all_finite(h) || !all_finite(rhs) {
        return None;
    }
    if let Some(ch) = symmetrize(h).cholesky() {
        let x = ch.solve(rhs);
        if all_finite(&x) {
            return Some(x);
        }
    }
    solve_lu(h, rhs)
}

/// Solves `M X = rhs` by LU with partial pivoting; `None` when `M` is singular
/// or the solution is not finite.
pub fn solve_lu(m: &DMatrix<f64>, rhs: &DMatrix<f64>) -> Option<DMatrix<f64>> {
    if !m.is_square() || m.nrows() != rhs.nrows() || !all_finite(m) || !all_finite(rhs) {
        return None;
    }
    let x = m.clone().lu().solve(rhs)?;
    all_finite(&x).then_some(x)
}

/// Result of a definiteness test ([`check_psd`], [`check_pd`]).
#[derive(Debug, Clone, PartialEq)]
pub enum Definiteness {
    /// The matrix is symmetric and (semi)definite within tolerance.
    Ok,
    /// The matrix is not symmetric: the largest `|m_ij - m_ji|` and where it is
    /// (`i < j`).
    NotSymmetric {
        /// `max |m_ij - m_ji|`.
        max_asym: f64,
        /// Row of the worst entry.
        i: usize,
        /// Column of the worst entry.
        j: usize,
    },
    /// Symmetric, but the smallest eigenvalue violates the bound: negative beyond
    /// tolerance for [`check_psd`], not safely positive for [`check_pd`]. NaN when
    /// the eigenvalues could not be computed (non-finite input).
    Negative {
        /// The offending (smallest) eigenvalue.
        min_eig: f64,
    },
}

/// Eigenvalues of the symmetric part of `m`, ascending; `None` on failure.
pub fn symmetric_eigenvalues(m: &DMatrix<f64>) -> Option<Vec<f64>> {
    let n = m.nrows();
    if n == 0 {
        return Some(Vec::new());
    }
    if !m.is_square() || !all_finite(m) {
        return None;
    }
    let eig = symmetrize(m).try_symmetric_eigen(DECOMP_EPS, max_iter(n, n))?;
    let mut v: Vec<f64> = eig.eigenvalues.iter().copied().collect();
    v.sort_by(f64::total_cmp);
    v.iter().all(|x| x.is_finite()).then_some(v)
}

/// Symmetry check with the relative tolerance [`SYM_RTOL`] (relative to the
/// largest absolute entry).
fn check_symmetric(m: &DMatrix<f64>) -> Definiteness {
    let n = m.nrows();
    if !m.is_square() {
        return Definiteness::NotSymmetric {
            max_asym: f64::INFINITY,
            i: 0,
            j: 0,
        };
    }
    let scale = m.iter().fold(0.0_f64, |acc, v| acc.max(v.abs()));
    let (mut worst, mut wi, mut wj) = (0.0_f64, 0, 0);
    for i in 0..n {
        for j in (i + 1)..n {
            let d = (m[(i, j)] - m[(j, i)]).abs();
            if d > worst || d.is_nan() {
                (worst, wi, wj) = (d, i, j);
            }
        }
    }
    if worst > SYM_RTOL * scale {
        Definiteness::NotSymmetric {
            max_asym: worst,
            i: wi,
            j: wj,
        }
    } else {
        Definiteness::Ok
    }
}

/// Shared body of the two definiteness checks: `pd` selects the strict test.
fn check_definite(m: &DMatrix<f64>, pd: bool) -> Definiteness {
    if !all_finite(m) {
        return Definiteness::Negative { min_eig: f64::NAN };
    }
    let sym = check_symmetric(m);
    if sym != Definiteness::Ok {
        return sym;
    }
    let Some(ev) = symmetric_eigenvalues(m) else {
        return Definiteness::Negative { min_eig: f64::NAN };
    };
    let Some(&min_eig) = ev.first() else {
        return Definiteness::Ok; // 0 × 0
    };
    let scale = ev.iter().fold(0.0_f64, |acc, v| acc.max(v.abs()));
    let ok = if pd {
        min_eig > PD_RTOL * scale && min_eig > 0.0
    } else {
        min_eig >= -PSD_RTOL * scale
    };
    if ok {
        Definiteness::Ok
    } else {
        Definiteness::Negative { min_eig }
    }
}

/// Symmetric positive semidefinite test: symmetric within [`SYM_RTOL`] (relative to
/// the largest entry) and smallest eigenvalue `>= -PSD_RTOL · max |λ|`.
pub fn check_psd(m: &DMatrix<f64>) -> Definiteness {
    check_definite(m, false)
}

/// Symmetric positive definite test: symmetric within [`SYM_RTOL`] and smallest
/// eigenvalue `> PD_RTOL · max |λ|` (so the zero matrix is not PD).
pub fn check_pd(m: &DMatrix<f64>) -> Definiteness {
    check_definite(m, true)
}

/// Symmetric square root `M^{1/2} = V diag(sqrt(max(λ, 0))) V'` of the symmetric
/// part of `m` (negative eigenvalues are clamped to 0).
///
/// When the eigen-decomposition fails (non-finite input), returns the zero
/// matrix: as a detectability output matrix it makes the test conservative.
pub fn psd_sqrt(m: &DMatrix<f64>) -> DMatrix<f64> {
    let n = m.nrows();
    if n == 0 || !m.is_square() || !all_finite(m) {
        return DMatrix::zeros(n, n);
    }
    match symmetrize(m).try_symmetric_eigen(DECOMP_EPS, max_iter(n, n)) {
        Some(eig) => {
            let v = &eig.eigenvectors;
            let d = DMatrix::from_diagonal(&eig.eigenvalues.map(|l| l.max(0.0).sqrt()));
            symmetrize(&(v * d * v.transpose()))
        }
        None => DMatrix::zeros(n, n),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn m(rows: usize, cols: usize, v: &[f64]) -> DMatrix<f64> {
        DMatrix::from_row_slice(rows, cols, v)
    }

    #[test]
    fn eigenvalues_sorted_and_conjugate_pairs() {
        // Rotation by 90 degrees scaled by 2, plus a real eigenvalue 0.5 and -3.
        let a = m(
            4,
            4,
            &[
                0.0, -2.0, 0.0, 0.0, 2.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.5, 0.0, 0.0, 0.0, 0.0, -3.0,
            ],
        );
        let ev = eigenvalues(&a);
        assert_eq!(ev.len(), 4);
        assert!((ev[0].re + 3.0).abs() < 1e-14 && ev[0].im == 0.0);
        assert!(ev[1].re.abs() < 1e-14 && (ev[1].im - 2.0).abs() < 1e-14);
        assert!(ev[2].re.abs() < 1e-14 && (ev[2].im + 2.0).abs() < 1e-14);
        assert!((ev[3].re - 0.5).abs() < 1e-14);
        assert!((spectral_radius(&a) - 3.0).abs() < 1e-14);
    }

    #[test]
    fn eigenvalues_non_finite_is_nan_not_panic() {
        let a = m(3, 3, &[f64::NAN, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0]);
        assert!(eigenvalues(&a).iter().all(|z| z.re.is_nan()));
        assert_eq!(spectral_radius(&a), f64::INFINITY);
        assert_eq!(numerical_rank(&a), 0);
        assert!(matches!(check_psd(&a), Definiteness::Negative { .. }));
    }

    #[test]
    fn numerical_rank_basic() {
        assert_eq!(numerical_rank(&m(2, 2, &[1.0, 2.0, 2.0, 4.0])), 1);
        assert_eq!(
            numerical_rank(&m(2, 3, &[1.0, 0.0, 0.0, 0.0, 1e-3, 0.0])),
            2
        );
        assert_eq!(numerical_rank(&DMatrix::zeros(3, 3)), 0);
        assert_eq!(numerical_rank(&DMatrix::zeros(0, 3)), 0);
        // Scale invariance of the relative threshold.
        assert_eq!(numerical_rank(&m(2, 2, &[1e-200, 0.0, 0.0, 1e-201])), 2);
        assert_eq!(numerical_rank(&m(2, 2, &[1.0, 0.0, 0.0, 1e-17])), 1);
    }

    #[test]
    fn check_psd_pd_cases() {
        // Indefinite: eigenvalues 3 and -1.
        match check_psd(&m(2, 2, &[1.0, 2.0, 2.0, 1.0])) {
            Definiteness::Negative { min_eig } => assert!((min_eig + 1.0).abs() < 1e-12),
            other => panic!("{other:?}"),
        }
        // Asymmetric.
        match check_psd(&m(3, 3, &[1.0, 0.0, 0.0, 0.0, 1.0, 0.5, 0.0, 0.4, 1.0])) {
            Definiteness::NotSymmetric { max_asym, i, j } => {
                assert!((max_asym - 0.1).abs() < 1e-12);
                assert_eq!((i, j), (1, 2));
            }
            other => panic!("{other:?}"),
        }
        assert!(matches!(
            check_pd(&m(2, 2, &[1.0, 1.0, 0.0, 1.0])),
            Definiteness::NotSymmetric { .. }
        ));
        // PSD but singular: [1 2; 2 4] = c'c with c = [1 2].
        let s = m(2, 2, &[1.0, 2.0, 2.0, 4.0]);
        assert_eq!(check_psd(&s), Definiteness::Ok);
        match check_pd(&s) {
            Definiteness::Negative { min_eig } => assert!(min_eig.abs() < 1e-14),
            other => panic!("{other:?}"),
        }
        assert_eq!(check_pd(&m(2, 2, &[2.0, 1.0, 1.0, 2.0])), Definiteness::Ok);
        assert_eq!(check_psd(&DMatrix::zeros(2, 2)), Definiteness::Ok);
        assert!(matches!(
            check_pd(&DMatrix::zeros(2, 2)),
            Definiteness::Negative { .. }
        ));
        // Tiny symmetric perturbation at rounding level is accepted.
        let t = m(2, 2, &[1.0, 0.3, 0.3 + 1e-16, 2.0]);
        assert_eq!(check_pd(&t), Definiteness::Ok);
        // Non-finite input never panics.
        let nan = m(1, 1, &[f64::NAN]);
        assert!(matches!(check_pd(&nan), Definiteness::Negative { .. }));
    }

    #[test]
    fn psd_sqrt_squares_back() {
        let q = m(3, 3, &[4.0, 2.0, 0.0, 2.0, 2.0, 0.0, 0.0, 0.0, 0.0]);
        let r = psd_sqrt(&q);
        assert!((&r * &r - &q).norm() < 1e-12);
        assert!((&r - r.transpose()).norm() == 0.0);
        // Negative eigenvalues are clamped: diag(1, -1) -> diag(1, 0).
        let r = psd_sqrt(&m(2, 2, &[1.0, 0.0, 0.0, -1.0]));
        assert!((r - m(2, 2, &[1.0, 0.0, 0.0, 0.0])).norm() < 1e-14);
    }

    fn check_svd(a: &DMatrix<f64>) {
        let d = svd(a).expect("svd");
        let k = a.nrows().min(a.ncols());
        assert_eq!(d.s.len(), k);
        for i in 1..k {
            assert!(d.s[i - 1] >= d.s[i], "descending");
        }
        let rec = &d.u * DMatrix::from_diagonal(&d.s) * d.v.transpose();
        assert!((rec - a).norm() <= 1e-13 * a.norm().max(1e-300) * k as f64);
        // Orthonormal columns where σ > 0.
        let r = d.s.iter().filter(|&&x| x > 1e-14 * d.s[0]).count();
        for (w, name) in [(&d.u, "U"), (&d.v, "V")] {
            let g = w.columns(0, r).transpose() * w.columns(0, r);
            assert!(
                (g - DMatrix::<f64>::identity(r, r)).amax() < 1e-13,
                "{name} orthonormal"
            );
        }
        // Σσ² = ‖A‖_F², the identity nalgebra 0.35's SVD with vectors breaks.
        let ss: f64 = d.s.iter().map(|x| x * x).sum();
        assert!((ss - a.norm_squared()).abs() <= 1e-13 * a.norm_squared().max(1e-300));
    }

    #[test]
    fn jacobi_svd_on_inputs_that_break_nalgebra() {
        // nalgebra issue #1172: all-ones matrices (rank one, σ = sqrt(rows cols)) and a
        // small full-rank integer matrix come back with wrong singular values from
        // nalgebra 0.35's `svd(true, true)`.
        for (r, c) in [(3, 5), (5, 3), (6, 21), (2, 2), (30, 7)] {
            let a = DMatrix::from_element(r, c, 1.0);
            check_svd(&a);
            let d = svd(&a).unwrap();
            assert!((d.s[0] - ((r * c) as f64).sqrt()).abs() < 1e-13 * d.s[0]);
            assert!(d.s.iter().skip(1).all(|&x| x < 1e-13));
        }
        let a = m(3, 3, &[1.0, 2.0, 2.0, 2.0, -1.0, -1.0, 2.0, 1.0, -1.0]);
        check_svd(&a);
        // The 36 x 5 active-row matrix the differential tests found: a deterministic
        // stand-in with the same shape and structure (bound rows plus one dense row).
        let mut b = DMatrix::zeros(36, 5);
        for i in 0..36 {
            b[(i, 0)] = 1.0 + (i as f64).sin();
        }
        b[(3, 1)] = 1.0;
        b[(4, 2)] = -1.0;
        b[(7, 3)] = 1.0;
        b[(7, 4)] = 1.0;
        b[(8, 4)] = 1.0;
        check_svd(&b);
    }

    #[test]
    fn jacobi_svd_random_and_graded() {
        let mut seed = 0x9e37_79b9_7f4a_7c15u64;
        let mut next = || {
            seed ^= seed << 13;
            seed ^= seed >> 7;
            seed ^= seed << 17;
            (seed >> 11) as f64 / (1u64 << 53) as f64 - 0.5
        };
        for case in 0..60 {
            let (r, c) = (1 + case % 9, 1 + (case * 7) % 11);
            let mut a = DMatrix::from_fn(r, c, |_, _| next());
            // Graded columns: singular values over many decades.
            for j in 0..c {
                let g = 10f64.powi(-((j * 3) as i32 % 13));
                a.column_mut(j).scale_mut(g);
            }
            check_svd(&a);
            // Same singular values as nalgebra's values-only path (which is correct).
            let ours = svd(&a).unwrap().s;
            let theirs = singular_values(&a).unwrap();
            let mut t: Vec<f64> = theirs.iter().copied().collect();
            t.sort_by(|x, y| y.total_cmp(x));
            for (x, y) in ours.iter().zip(t.iter()) {
                assert!((x - y).abs() <= 1e-12 * ours[0]);
            }
        }
        // Non-finite input and the least-squares helper.
        assert!(svd(&m(1, 2, &[f64::NAN, 1.0])).is_none());
        let a = m(3, 2, &[1.0, 0.0, 0.0, 1.0, 1.0, 1.0]);
        let b = m(3, 1, &[1.0, 2.0, 3.0]);
        let x = lstsq(&a, &b, 1e-13).unwrap();
        // Normal equations: [[2, 1], [1, 2]] x = [4, 5] -> x = [1, 2].
        assert!((x - m(2, 1, &[1.0, 2.0])).amax() < 1e-14);
    }
}
