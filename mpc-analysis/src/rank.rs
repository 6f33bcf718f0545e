//! Controllability, observability, stabilisability and detectability.

use nalgebra::{Complex, DMatrix};

use mpc_linalg::tol::{PBH_RTOL, UNIT_CIRCLE_TOL};
use mpc_linalg::{all_finite, complex_singular_values, eigenvalues, fro, orth};

/// Rank of a controllability or observability test.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct RankReport {
    /// Dimension of the reachable (resp. observable) subspace.
    pub rank: usize,
    /// The state dimension n; the pair is controllable (observable) iff `rank == full`.
    pub full: usize,
}

impl RankReport {
    /// True when `rank == full`.
    pub fn is_full(&self) -> bool {
        self.rank == self.full
    }
}

/// Result of a PBH (Popov–Belevitch–Hautus) test on the not-stable modes.
#[derive(Debug, Clone, PartialEq)]
pub struct PbhReport {
    /// True when every tested eigenvalue passes.
    pub ok: bool,
    /// Eigenvalues with `|λ| >= 1` (within [`UNIT_CIRCLE_TOL`]) that fail the PBH
    /// rank test, in the order of [`eigenvalues`]. A NaN entry means the
    /// eigenvalues could not be computed (non-finite input).
    pub failing: Vec<Complex<f64>>,
}

/// Controllability matrix `[B, AB, A²B, ..., A^{n-1}B]` (n × nm).
pub fn controllability_matrix(a: &DMatrix<f64>, b: &DMatrix<f64>) -> DMatrix<f64> {
    let n = a.nrows();
    let m = b.ncols();
    let mut out = DMatrix::zeros(n, n * m);
    let mut blk = b.clone();
    for k in 0..n {
        out.view_mut((0, k * m), (n, m)).copy_from(&blk);
        if k + 1 < n {
            blk = a * &blk;
        }
    }
    out
}

/// Observability matrix `[C; CA; CA²; ...; CA^{n-1}]` (np × n).
pub fn observability_matrix(c: &DMatrix<f64>, a: &DMatrix<f64>) -> DMatrix<f64> {
    controllability_matrix(&a.transpose(), &c.transpose()).transpose()
}

/// `m / ‖m‖_F`, or `m` itself when it is zero.
fn normalised(m: &DMatrix<f64>) -> DMatrix<f64> {
    let s = fro(m);
    if s > 0.0 && s.is_finite() {
        m / s
    } else {
        m.clone()
    }
}

/// Dimension of the reachable subspace of (A, B), by orthonormalised Krylov
/// iteration: `V_0 = orth(B)`, `V_{k+1} = orth([V_k, Â V_k])` until the dimension
/// stops growing, with `Â = A / ‖A‖_F`. In exact arithmetic this is the rank of
/// [`controllability_matrix`]; numerically it avoids the growth or decay of the
/// powers `A^k` that make the raw Krylov matrix badly scaled. Each `orth` uses the
/// REFERENCE §2 rank threshold `max(rows, cols) · ε · σ_max`. Returns 0 on non-finite input.
fn reachable_dim(a: &DMatrix<f64>, b: &DMatrix<f64>) -> usize {
    let n = a.nrows();
    if !all_finite(a) || !all_finite(b) {
        return 0;
    }
    let ah = normalised(a);
    let Some(mut v) = orth(&normalised(b)) else {
        return 0;
    };
    for _ in 0..n {
        let r = v.ncols();
        if r == n || r == 0 {
            break;
        }
        let av = &ah * &v;
        let mut w = DMatrix::zeros(n, 2 * r);
        w.view_mut((0, 0), (n, r)).copy_from(&v);
        w.view_mut((0, r), (n, r)).copy_from(&av);
        let Some(next) = orth(&w) else {
            return 0;
        };
        if next.ncols() <= r {
            break;
        }
        v = next;
    }
    v.ncols().min(n)
}

/// Controllability of (A, B): the dimension of the reachable subspace (see the
/// module notes: orthonormalised Krylov iteration, REFERENCE §2 rank threshold).
pub fn controllability(a: &DMatrix<f64>, b: &DMatrix<f64>) -> RankReport {
    RankReport {
        rank: reachable_dim(a, b),
        full: a.nrows(),
    }
}

/// Observability of (C, A): the dimension of the observable subspace, i.e. the
/// reachable subspace of the dual pair (A', C').
pub fn observability(c: &DMatrix<f64>, a: &DMatrix<f64>) -> RankReport {
    RankReport {
        rank: reachable_dim(&a.transpose(), &c.transpose()),
        full: a.nrows(),
    }
}

/// True when λ counts as "not stable" for the PBH tests.
fn not_stable(z: &Complex<f64>) -> bool {
    let r = z.norm();
    r >= 1.0 - UNIT_CIRCLE_TOL || r.is_nan()
}

/// PBH test of `[A - λI, B]` (n × (n+m)) for every not-stable eigenvalue of A.
///
/// B is rescaled to the Frobenius norm of A first (the rank does not change, but
/// the relative threshold then weighs both blocks alike). The matrix is rank
/// deficient when `σ_min <= PBH_RTOL · σ_max` of the complex SVD. For a conjugate
/// pair only the member with `im >= 0` is factored; its partner shares the verdict.
fn pbh(a: &DMatrix<f64>, b: &DMatrix<f64>, tested: fn(&Complex<f64>) -> bool) -> PbhReport {
    let n = a.nrows();
    if !all_finite(a) || !all_finite(b) {
        return PbhReport {
            ok: false,
            failing: vec![Complex::new(f64::NAN, f64::NAN)],
        };
    }
    let (na, nb) = (fro(a), fro(b));
    let bs = if na > 0.0 && nb > 0.0 {
        b * (na / nb)
    } else {
        b.clone()
    };
    let m = b.ncols();
    let ev = eigenvalues(a);
    let mut failing = Vec::new();
    let mut verdicts: Vec<(Complex<f64>, bool)> = Vec::new();
    for z in ev {
        if z.re.is_nan() || z.im.is_nan() {
            failing.push(z);
            continue;
        }
        if !tested(&z) {
            continue;
        }
        // Reuse the verdict of the conjugate partner (bit-exact from the Schur form).
        if let Some(&(_, pass)) = verdicts.iter().find(|(w, _)| *w == z.conj() || *w == z) {
            if !pass {
                failing.push(z);
            }
            continue;
        }
        let mut mat = DMatrix::<Complex<f64>>::zeros(n, n + m);
        for i in 0..n {
            for j in 0..n {
                mat[(i, j)] = Complex::new(a[(i, j)], 0.0);
            }
            mat[(i, i)] -= z;
            for j in 0..m {
                mat[(i, n + j)] = Complex::new(bs[(i, j)], 0.0);
            }
        }
        let pass = match complex_singular_values(&mat) {
            Some(sv) if sv.len() == n && n > 0 => sv[n - 1] > PBH_RTOL * sv[0],
            Some(_) => false,
            None => false,
        };
        verdicts.push((z, pass));
        if !pass {
            failing.push(z);
        }
    }
    PbhReport {
        ok: failing.is_empty(),
        failing,
    }
}

/// Stabilisability of (A, B) by the PBH test: `rank [A - λI, B] = n` for every
/// eigenvalue with `|λ| >= 1` (REFERENCE §2: marginal modes count as not stable;
/// eigenvalues within [`UNIT_CIRCLE_TOL`] inside the circle are tested too).
/// Rank deficiency means `σ_min <= PBH_RTOL · σ_max` (complex SVD, B rescaled to
/// the norm of A).
pub fn stabilizable(a: &DMatrix<f64>, b: &DMatrix<f64>) -> PbhReport {
    pbh(a, b, not_stable)
}

/// Detectability of (C, A) by the PBH test: `rank [A - λI; C] = n` for every
/// eigenvalue with `|λ| >= 1` (same tolerances as [`stabilizable`]; computed as
/// the PBH test of the dual pair (A', C'), which has the same eigenvalues).
pub fn detectable(c: &DMatrix<f64>, a: &DMatrix<f64>) -> PbhReport {
    pbh(&a.transpose(), &c.transpose(), not_stable)
}

/// Eigenvalues with `|1 - |λ|| <= UNIT_CIRCLE_TOL` that fail the observability PBH
/// test of (C, A) (same tolerances as [`detectable`]). With R > 0 the DARE has a
/// stabilising solution iff (A, B) is stabilisable and this list is empty for
/// C = Q^{1/2}.
pub(crate) fn unobservable_on_unit_circle(c: &DMatrix<f64>, a: &DMatrix<f64>) -> Vec<Complex<f64>> {
    fn on_circle(z: &Complex<f64>) -> bool {
        let d = (1.0 - z.norm()).abs();
        d <= UNIT_CIRCLE_TOL || d.is_nan()
    }
    pbh(&a.transpose(), &c.transpose(), on_circle).failing
}

#[cfg(test)]
mod tests {
    use super::*;

    fn m(rows: usize, cols: usize, v: &[f64]) -> DMatrix<f64> {
        DMatrix::from_row_slice(rows, cols, v)
    }

    /// Hides a diagonal structure behind an orthogonal-ish similarity so the
    /// tests do not only exercise triangular matrices.
    fn mix(a: &DMatrix<f64>, b: &DMatrix<f64>) -> (DMatrix<f64>, DMatrix<f64>) {
        let n = a.nrows();
        let mut t = DMatrix::identity(n, n);
        for i in 0..n {
            for j in 0..n {
                t[(i, j)] += 0.3 * ((i * 7 + j * 3) % 5) as f64 - 0.6;
            }
        }
        let ti = t.clone().try_inverse().unwrap();
        (&t * a * &ti, &t * b)
    }

    #[test]
    fn matrices_have_the_krylov_layout() {
        let a = m(2, 2, &[1.0, 1.0, 0.0, 1.0]);
        let b = m(2, 1, &[0.0, 1.0]);
        assert_eq!(
            controllability_matrix(&a, &b),
            m(2, 2, &[0.0, 1.0, 1.0, 1.0])
        );
        let c = m(1, 2, &[1.0, 0.0]);
        assert_eq!(observability_matrix(&c, &a), m(2, 2, &[1.0, 0.0, 1.0, 1.0]));
        assert!(controllability(&a, &b).is_full());
        assert!(observability(&c, &a).is_full());
        assert!(stabilizable(&a, &b).ok);
        assert!(detectable(&c, &a).ok);
    }

    #[test]
    fn stabilizable_but_not_controllable() {
        // Mode 0.5 is not reachable; mode 1.2 is.
        let a = m(2, 2, &[1.2, 0.0, 0.0, 0.5]);
        let b = m(2, 1, &[1.0, 0.0]);
        let (a, b) = mix(&a, &b);
        let rep = controllability(&a, &b);
        assert_eq!(rep, RankReport { rank: 1, full: 2 });
        assert!(!rep.is_full());
        let p = stabilizable(&a, &b);
        assert!(p.ok, "{p:?}");
        assert!(p.failing.is_empty());
    }

    #[test]
    fn detectable_but_not_observable() {
        let a = m(3, 3, &[1.5, 0.0, 0.0, 0.0, -0.3, 0.0, 0.0, 0.0, 0.9]);
        let c = m(1, 3, &[1.0, 0.0, 0.0]);
        let (at, ct) = mix(&a.transpose(), &c.transpose());
        let (a, c) = (at.transpose(), ct.transpose());
        assert_eq!(observability(&c, &a).rank, 1);
        assert!(detectable(&c, &a).ok);
    }

    #[test]
    fn uncontrollable_unstable_mode_is_not_stabilizable() {
        let a = m(2, 2, &[0.5, 0.0, 0.0, 2.0]);
        let b = m(2, 1, &[1.0, 0.0]);
        let (a, b) = mix(&a, &b);
        let p = stabilizable(&a, &b);
        assert!(!p.ok);
        assert_eq!(p.failing.len(), 1);
        assert!((p.failing[0] - Complex::new(2.0, 0.0)).norm() < 1e-10);
        // Dual: an unobservable unstable mode.
        let c = b.transpose();
        let d = detectable(&c, &a.transpose());
        assert!(!d.ok);
    }

    #[test]
    fn uncontrollable_mode_on_unit_circle_is_not_stabilizable() {
        // Integrator (λ = 1) not reached by the input.
        let a = m(2, 2, &[1.0, 0.0, 0.0, 0.3]);
        let b = m(2, 1, &[0.0, 1.0]);
        let (a2, b2) = mix(&a, &b);
        for (a, b) in [(&a, &b), (&a2, &b2)] {
            let p = stabilizable(a, b);
            assert!(!p.ok);
            assert_eq!(p.failing.len(), 1);
            assert!((p.failing[0].norm() - 1.0).abs() < 1e-10);
        }
        // An uncontrollable oscillator on the unit circle (λ = e^{±iθ}).
        let (c, s) = (0.6_f64, 0.8_f64);
        let a = m(3, 3, &[c, -s, 0.0, s, c, 0.0, 0.0, 0.0, 1.1]);
        let b = m(3, 1, &[0.0, 0.0, 1.0]);
        let p = stabilizable(&a, &b);
        assert!(!p.ok);
        assert_eq!(p.failing.len(), 2, "{p:?}");
        // Same oscillator, controllable.
        let b = m(3, 1, &[1.0, 0.0, 1.0]);
        assert!(stabilizable(&a, &b).ok);
        assert!(controllability(&a, &b).is_full());
    }

    #[test]
    fn zero_input_and_non_finite() {
        let a = m(2, 2, &[0.5, 0.1, 0.0, 0.2]);
        let b = DMatrix::zeros(2, 1);
        assert_eq!(controllability(&a, &b).rank, 0);
        assert!(stabilizable(&a, &b).ok); // A is stable
        let bad = m(2, 2, &[f64::NAN, 0.0, 0.0, 1.0]);
        assert!(!stabilizable(&bad, &b).ok);
        assert_eq!(controllability(&bad, &b).rank, 0);
    }

    #[test]
    fn tiny_scales_do_not_fool_the_rank() {
        let a = m(2, 2, &[0.0, 1e-20, 0.0, 0.0]);
        let b = m(2, 1, &[0.0, 1e-30]);
        assert!(controllability(&a, &b).is_full());
    }
}
