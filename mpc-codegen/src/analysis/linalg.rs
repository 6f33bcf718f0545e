//! Dense linear-algebra helpers: panic-free wrappers around nalgebra's
//! decompositions, eigenvalues, numerical rank, definiteness tests.
//!
//! Every wrapper returns `None` (or a conservative value) instead of panicking
//! when a decomposition fails or the input is not finite.

use nalgebra::{Complex, DMatrix, DVector};

use super::tol::{DECOMP_EPS, DECOMP_MAX_ITER_PER_DIM, PD_RTOL, PSD_RTOL, RANK_EPS, SYM_RTOL};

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

/// The SPEC §2 rank threshold `max(rows, cols) · ε · σ_max`.
pub fn rank_threshold(rows: usize, cols: usize, sigma_max: f64) -> f64 {
    rows.max(cols) as f64 * RANK_EPS * sigma_max
}

/// Number of singular values that do not count as zero: SPEC §2 zeroes those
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
    let svd = m
        .clone()
        .try_svd(true, false, DECOMP_EPS, max_iter(rows, m.ncols()))?;
    let u = svd.u.as_ref()?;
    let sv = &svd.singular_values;
    let thr = rank_threshold(rows, m.ncols(), sv[0]);
    let r = count_above(sv, thr);
    Some(u.columns(0, r).into_owned())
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
}
