//! The discrete algebraic Riccati equation and the LQR gain.
//!
//! `P = Q + A'PA - A'PB (R + B'PB)^{-1} B'PA`, stabilising solution (ρ(A + BK) < 1
//! with `K = -(R + B'PB)^{-1} B'PA`).
//!
//! Strategy of [`dare`]:
//! 1. structure-preserving doubling (SDA) from `(A, G = B R^{-1} B', H = Q)`; it
//!    never inverts A, so singular A is fine;
//! 2. if the SDA result is not stabilising (e.g. Q only PSD with an unobservable
//!    unstable mode, where SDA finds the minimal rather than the stabilising
//!    solution), SDA again with `Q + δI` to get a stabilising starting gain;
//! 3. Newton (Kleinman/Hewer) refinement in residual-correction form from the
//!    stabilising candidate, while the residual is above [`DARE_TARGET_RTOL`];
//! 4. verification: finite, residual ≤ [`DARE_ACCEPT_RTOL`], `ρ(A + BK) ≤ 1 -
//!    CL_RADIUS_TOL`.

use nalgebra::{Complex, DMatrix};
use thiserror::Error;

use super::rank::{stabilizable, unobservable_on_unit_circle};
use mpc_linalg::tol::{
    CL_RADIUS_TOL, DARE_ACCEPT_RTOL, DARE_TARGET_RTOL, NEWTON_MAX_ITER, QREG_RTOL, SDA_MAX_ITER,
    SDA_STEP_RTOL, STEIN_MAX_ITER, STEIN_RTOL,
};
use mpc_linalg::{all_finite, fro, psd_sqrt, solve_lu, solve_spd, spectral_radius, symmetrize};

/// A verified stabilising solution of the DARE.
#[derive(Debug, Clone, PartialEq)]
pub struct DareSolution {
    /// The stabilising solution P (symmetric).
    pub p: DMatrix<f64>,
    /// The LQR gain, `u = K x`, `K = -(R + B'PB)^{-1} B'PA` (m × n).
    pub k: DMatrix<f64>,
    /// Relative residual `‖Q + A'PA - A'PB(R+B'PB)^{-1}B'PA - P‖_F /
    /// max(1, ‖P‖_F, ‖Q‖_F, ‖A'PA‖_F)`.
    pub residual: f64,
    /// Total iterations: SDA doubling steps plus Newton steps (both phases of the
    /// regularised fallback included).
    pub iterations: usize,
    /// Which path produced P: `"sda"`, `"sda+newton"`, `"regularised-sda+newton"`.
    pub method: &'static str,
}

/// Why [`dare`] found no stabilising solution.
#[derive(Debug, Clone, PartialEq, Error)]
pub enum DareError {
    /// The iteration converged (or could be refined) but the result does not
    /// stabilise `A + BK`: typically (A, B) not stabilisable, or a mode on the unit
    /// circle that Q does not see.
    #[error("no stabilising solution of the Riccati equation: {0}")]
    NoStabilizingSolution(String),
    /// The iterations overflowed or did not reach the accepted residual.
    #[error("the Riccati iteration diverged: {0}")]
    Diverged(String),
    /// An input matrix contains NaN or an infinity.
    #[error("non-finite input to the Riccati solver: {0}")]
    NonFinite(String),
    /// A linear solve failed (R + B'PB not invertible).
    #[error("singular system in the Riccati solver: {0}")]
    Singular(String),
}

/// LQR gain `K = -(R + B'PB)^{-1} B'PA` for `u = K x`, via a Cholesky solve of
/// `R + B'PB` (LU fallback, then the SVD least-squares solution); never an
/// explicit inverse. Returns a NaN matrix only for non-finite input.
pub fn lqr_gain(
    a: &DMatrix<f64>,
    b: &DMatrix<f64>,
    r: &DMatrix<f64>,
    p: &DMatrix<f64>,
) -> DMatrix<f64> {
    let bp = b.transpose() * p;
    let h = symmetrize(&(r + &bp * b));
    let g = &bp * a;
    match solve_spd(&h, &g) {
        Some(x) => -x,
        None => match mpc_linalg::lstsq(&h, &g, f64::EPSILON) {
            Some(x) if all_finite(&x) => -x,
            _ => DMatrix::from_element(b.ncols(), a.ncols(), f64::NAN),
        },
    }
}

/// Riccati residual `Q + A'PA - A'PB(R+B'PB)^{-1}B'PA - P` and its relative norm
/// (the [`DareSolution::residual`] formula). `None` when a solve fails.
fn residual(
    a: &DMatrix<f64>,
    b: &DMatrix<f64>,
    q: &DMatrix<f64>,
    r: &DMatrix<f64>,
    p: &DMatrix<f64>,
) -> Option<(DMatrix<f64>, f64)> {
    let apa = a.transpose() * p * a;
    let bpa = b.transpose() * p * a;
    let h = symmetrize(&(r + b.transpose() * p * b));
    let x = solve_spd(&h, &bpa)?;
    let res = symmetrize(&(q + &apa - bpa.transpose() * x - p));
    let scale = 1f64.max(fro(p)).max(fro(q)).max(fro(&apa));
    let rel = fro(&res) / scale;
    rel.is_finite().then_some((res, rel))
}

/// Structure-preserving doubling: `A_{k+1} = A_k W^{-1} A_k`,
/// `G_{k+1} = G_k + A_k W^{-1} G_k A_k'`, `H_{k+1} = H_k + A_k' H_k W^{-1} A_k`
/// with `W = I + G_k H_k`; `H_k → P`. Returns `(P, steps)` or `None` when it
/// overflows or a solve fails.
fn sda(a: &DMatrix<f64>, g: &DMatrix<f64>, q: &DMatrix<f64>) -> Option<(DMatrix<f64>, usize)> {
    let n = a.nrows();
    let id = DMatrix::<f64>::identity(n, n);
    let (mut ak, mut gk, mut hk) = (a.clone(), symmetrize(g), symmetrize(q));
    for it in 1..=SDA_MAX_ITER {
        let w = &id + &gk * &hk;
        // One LU of W for all three right-hand sides [A_k, G_k].
        let mut rhs = DMatrix::zeros(n, 2 * n);
        rhs.view_mut((0, 0), (n, n)).copy_from(&ak);
        rhs.view_mut((0, n), (n, n)).copy_from(&gk);
        let sol = solve_lu(&w, &rhs)?;
        let wa = sol.view((0, 0), (n, n)).into_owned(); // W^{-1} A_k
        let wg = sol.view((0, n), (n, n)).into_owned(); // W^{-1} G_k
        let h_next = symmetrize(&(&hk + ak.transpose() * &hk * &wa));
        let g_next = symmetrize(&(&gk + &ak * &wg * ak.transpose()));
        let a_next = &ak * &wa;
        if !all_finite(&h_next) || !all_finite(&g_next) || !all_finite(&a_next) {
            return None;
        }
        let change = fro(&(&h_next - &hk));
        let size = fro(&h_next);
        hk = h_next;
        gk = g_next;
        ak = a_next;
        if change <= SDA_STEP_RTOL * size || fro(&ak) == 0.0 {
            return Some((hk, it));
        }
    }
    Some((hk, SDA_MAX_ITER))
}

/// Stein equation `X = F' X F + M` by Smith doubling (`X ← X + F_k' X F_k`,
/// `F_k ← F_k²`); requires ρ(F) < 1. `None` when it does not converge.
fn stein(f: &DMatrix<f64>, m: &DMatrix<f64>) -> Option<DMatrix<f64>> {
    let mut x = m.clone();
    let mut fk = f.clone();
    for _ in 0..STEIN_MAX_ITER {
        let term = fk.transpose() * &x * &fk;
        if !all_finite(&term) {
            return None;
        }
        let tn = fro(&term);
        x += term;
        if tn <= STEIN_RTOL * fro(&x) {
            return Some(symmetrize(&x));
        }
        fk = &fk * &fk;
        if fro(&fk) == 0.0 {
            return Some(symmetrize(&x));
        }
    }
    None
}

/// State of a candidate solution during refinement.
struct Candidate {
    p: DMatrix<f64>,
    res: DMatrix<f64>,
    rel: f64,
}

/// Newton refinement in residual-correction form: with `K = K(P)`,
/// `A_cl = A + BK`, solve `Δ = A_cl' Δ A_cl + Res(P)` and set `P ← P + Δ`. Keeps
/// the best iterate; stops at [`DARE_TARGET_RTOL`], when a step does not improve
/// the residual, or after [`NEWTON_MAX_ITER`] steps. Returns the candidate and
/// the number of steps taken.
fn newton(
    a: &DMatrix<f64>,
    b: &DMatrix<f64>,
    q: &DMatrix<f64>,
    r: &DMatrix<f64>,
    start: Candidate,
) -> (Candidate, usize) {
    let mut best = start;
    let mut steps = 0;
    while best.rel > DARE_TARGET_RTOL && steps < NEWTON_MAX_ITER {
        steps += 1;
        let k = lqr_gain(a, b, r, &best.p);
        let acl = a + b * &k;
        if !all_finite(&acl) {
            break;
        }
        let Some(delta) = stein(&acl, &best.res) else {
            break;
        };
        let p_new = symmetrize(&(&best.p + delta));
        let Some((res, rel)) = residual(a, b, q, r, &p_new) else {
            break;
        };
        if rel < best.rel {
            best = Candidate { p: p_new, res, rel };
        } else {
            break;
        }
    }
    (best, steps)
}

/// `a+bi` list for error messages.
fn fmt_eigs(z: &[Complex<f64>]) -> String {
    z.iter()
        .map(|z| format!("{:.6}{:+.6}i", z.re, z.im))
        .collect::<Vec<_>>()
        .join(", ")
}

/// `ρ(A + BK)` for the gain of `p`.
fn closed_loop_radius(
    a: &DMatrix<f64>,
    b: &DMatrix<f64>,
    r: &DMatrix<f64>,
    p: &DMatrix<f64>,
) -> f64 {
    let k = lqr_gain(a, b, r, p);
    spectral_radius(&(a + b * k))
}

/// Stabilising solution of the DARE for (A, B, Q, R), see the module notes for
/// the algorithm. Q must be symmetric PSD and R symmetric PD (the caller checks);
/// A may be singular, marginally stable or unstable.
///
/// Errors: [`DareError::NoStabilizingSolution`] when the PBH pre-checks fail
/// ((A, B) not stabilisable, or a mode of (Q^{1/2}, A) with `|1 - |λ|| <=
/// UNIT_CIRCLE_TOL` unobservable: then no stabilising solution exists) or no
/// candidate makes
/// `ρ(A + BK) ≤ 1 - CL_RADIUS_TOL` (e.g. (A, B) not stabilisable, or an
/// unobservable mode of (Q^{1/2}, A) on the unit circle);
/// [`DareError::Diverged`] when the best stabilising candidate has a residual
/// above [`DARE_ACCEPT_RTOL`]; [`DareError::NonFinite`] / [`DareError::Singular`]
/// for non-finite input or a singular R.
pub fn dare(
    a: &DMatrix<f64>,
    b: &DMatrix<f64>,
    q: &DMatrix<f64>,
    r: &DMatrix<f64>,
) -> Result<DareSolution, DareError> {
    for (name, mat) in [("A", a), ("B", b), ("Q", q), ("R", r)] {
        if !all_finite(mat) {
            return Err(DareError::NonFinite(format!(
                "{name} has a non-finite entry"
            )));
        }
    }
    let n = a.nrows();
    // Existence (with R > 0): (A, B) stabilisable and no mode of (Q^{1/2}, A) on the
    // unit circle unobservable. Checked up front for a clear message; the final
    // verification below would reject these cases too, but an unobservable
    // marginal mode makes Newton converge only linearly towards ρ = 1, so the
    // closed-loop test alone would need a margin no tolerance can fix.
    let stab = stabilizable(a, b);
    if !stab.ok {
        return Err(DareError::NoStabilizingSolution(format!(
            "(A, B) is not stabilisable: uncontrollable eigenvalue(s) {}",
            fmt_eigs(&stab.failing)
        )));
    }
    let hidden = unobservable_on_unit_circle(&psd_sqrt(q), a);
    if !hidden.is_empty() {
        return Err(DareError::NoStabilizingSolution(format!(
            "eigenvalue(s) {} of A on the unit circle are not seen by Q",
            fmt_eigs(&hidden)
        )));
    }
    if n == 0 {
        return Ok(DareSolution {
            p: DMatrix::zeros(0, 0),
            k: DMatrix::zeros(b.ncols(), 0),
            residual: 0.0,
            iterations: 0,
            method: "sda",
        });
    }
    // G = B R^{-1} B'.
    let rinv_bt = solve_spd(&symmetrize(r), &b.transpose())
        .ok_or_else(|| DareError::Singular("R is not invertible".into()))?;
    let g = symmetrize(&(b * rinv_bt));
    let q = symmetrize(q);
    let stable = |p: &DMatrix<f64>| closed_loop_radius(a, b, r, p) <= 1.0 - CL_RADIUS_TOL;

    let mut iterations = 0;
    let mut method = "sda";
    // Phase 1: plain SDA.
    let mut start: Option<Candidate> = None;
    if let Some((p, it)) = sda(a, &g, &q) {
        iterations += it;
        if stable(&p)
            && let Some((res, rel)) = residual(a, b, &q, r, &p)
        {
            start = Some(Candidate { p, res, rel });
        }
    }
    // Phase 2: regularised SDA for a stabilising starting point.
    if start.is_none() {
        let scale = fro(&q).max(1.0);
        let delta = QREG_RTOL * scale;
        let qreg = &q + DMatrix::<f64>::identity(n, n) * delta;
        let Some((p0, it)) = sda(a, &g, &qreg) else {
            return Err(DareError::NoStabilizingSolution(
                "the doubling iteration overflowed even with a regularised Q; \
                 (A, B) is most likely not stabilisable"
                    .into(),
            ));
        };
        iterations += it;
        if !stable(&p0) {
            return Err(DareError::NoStabilizingSolution(format!(
                "no gain stabilises A + BK (spectral radius {:.6} with the regularised \
                 solution); (A, B) is not stabilisable",
                closed_loop_radius(a, b, r, &p0)
            )));
        }
        let (res, rel) = residual(a, b, &q, r, &p0)
            .ok_or_else(|| DareError::Singular("R + B'PB is not invertible".into()))?;
        start = Some(Candidate { p: p0, res, rel });
        method = "regularised-sda+newton";
    }
    let Some(start) = start else {
        return Err(DareError::Diverged("no candidate solution".into()));
    };
    // Phase 3: Newton refinement.
    let (best, steps) = newton(a, b, &q, r, start);
    iterations += steps;
    if steps > 0 && method == "sda" {
        method = "sda+newton";
    }
    // Phase 4: verification.
    let p = best.p;
    let k = lqr_gain(a, b, r, &p);
    let rho = spectral_radius(&(a + b * &k));
    if !all_finite(&p) || !all_finite(&k) {
        return Err(DareError::Diverged("the solution is not finite".into()));
    }
    if rho > 1.0 - CL_RADIUS_TOL || rho.is_nan() {
        return Err(DareError::NoStabilizingSolution(format!(
            "the closed loop A + BK has spectral radius {rho:.12} (needs < 1); a mode on \
             or outside the unit circle is uncontrollable or not seen by Q"
        )));
    }
    if best.rel > DARE_ACCEPT_RTOL {
        return Err(DareError::Diverged(format!(
            "relative residual {:.3e} above the accepted {:.0e}",
            best.rel, DARE_ACCEPT_RTOL
        )));
    }
    Ok(DareSolution {
        p,
        k,
        residual: best.rel,
        iterations,
        method,
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::detectable;
    use proptest::prelude::*;

    fn m(rows: usize, cols: usize, v: &[f64]) -> DMatrix<f64> {
        DMatrix::from_row_slice(rows, cols, v)
    }

    fn s(v: f64) -> DMatrix<f64> {
        DMatrix::from_element(1, 1, v)
    }

    /// Stabilising root of `b² p² - (a² r + q b² - r) p - q r = 0`, written to
    /// avoid cancellation.
    fn scalar_p(a: f64, b: f64, q: f64, r: f64) -> f64 {
        if b == 0.0 {
            return q / (1.0 - a * a);
        }
        let c1 = a * a * r + q * b * b - r;
        let disc = (c1 * c1 + 4.0 * b * b * q * r).sqrt();
        if c1 >= 0.0 {
            (c1 + disc) / (2.0 * b * b)
        } else {
            2.0 * q * r / (disc - c1)
        }
    }

    /// Plain Riccati difference iteration from P = Q (independent of the solver).
    fn riccati_iteration(
        a: &DMatrix<f64>,
        b: &DMatrix<f64>,
        q: &DMatrix<f64>,
        r: &DMatrix<f64>,
        steps: usize,
    ) -> DMatrix<f64> {
        let mut p = q.clone();
        for _ in 0..steps {
            let h = r + b.transpose() * &p * b;
            let hi = h.try_inverse().unwrap();
            let bpa = b.transpose() * &p * a;
            p = q + a.transpose() * &p * a - bpa.transpose() * hi * &bpa;
            p = (&p + p.transpose()) * 0.5;
        }
        p
    }

    fn assert_good(sol: &DareSolution, a: &DMatrix<f64>, b: &DMatrix<f64>) {
        assert!(sol.residual < 1e-12, "residual {}", sol.residual);
        assert!(spectral_radius(&(a + b * &sol.k)) < 1.0);
        assert_eq!(sol.p, sol.p.transpose());
    }

    #[test]
    fn scalar_closed_forms() {
        let cases = [
            (0.5, 1.0, 1.0, 1.0),  // stable
            (0.9, 0.3, 2.0, 0.1),  // stable
            (2.0, 1.0, 1.0, 1.0),  // unstable
            (-3.0, 0.5, 0.1, 4.0), // unstable, negative
            (1.0, 1.0, 1.0, 1.0),  // marginal
            (0.7, 0.0, 1.0, 1.0),  // b = 0, |a| < 1: p = q / (1 - a²)
            (0.3, 2.0, 0.0, 1.0),  // q = 0, stable: p = 0
            (2.0, 1.0, 0.0, 1.0),  // q = 0, unstable: p = r (a² - 1) / b²
        ];
        for &(a, b, q, r) in &cases {
            let sol = dare(&s(a), &s(b), &s(q), &s(r)).unwrap_or_else(|e| panic!("{a} {b}: {e}"));
            let want = scalar_p(a, b, q, r);
            assert!(
                (sol.p[(0, 0)] - want).abs() <= 1e-12 * want.abs().max(1.0),
                "a={a} b={b} q={q} r={r}: {} vs {want} ({})",
                sol.p[(0, 0)],
                sol.method
            );
            let k_want = -(b * want * a) / (r + b * b * want);
            assert!((sol.k[(0, 0)] - k_want).abs() <= 1e-12 * k_want.abs().max(1.0));
            assert_good(&sol, &s(a), &s(b));
        }
        // q = 0, a = 2 must come from the regularised path: SDA alone finds p = 0.
        let sol = dare(&s(2.0), &s(1.0), &s(0.0), &s(1.0)).unwrap();
        assert_eq!(sol.method, "regularised-sda+newton");
        assert!((sol.p[(0, 0)] - 3.0).abs() < 1e-12);
    }

    #[test]
    fn double_integrator_vs_riccati_iteration() {
        let a = m(2, 2, &[1.0, 1.0, 0.0, 1.0]);
        let b = m(2, 1, &[0.0, 1.0]);
        let q = DMatrix::identity(2, 2);
        let r = s(1.0);
        let sol = dare(&a, &b, &q, &r).unwrap();
        assert_good(&sol, &a, &b);
        // Independent check: the Riccati difference equation run to convergence.
        let want = riccati_iteration(&a, &b, &q, &r, 5000);
        assert!((&sol.p - &want).norm() < 1e-10 * want.norm(), "{}", sol.p);
        // Regression of the 4-digit values (P ≈ [[2.9471, 2.3692], [2.3692, 4.6131]]).
        assert!((sol.p[(0, 0)] - 2.9471).abs() < 1e-4);
        assert!((sol.p[(0, 1)] - 2.3692).abs() < 1e-4);
        assert!((sol.p[(1, 1)] - 4.6131).abs() < 1e-4);
        // The scalar integrator a = b = q = r = 1 has the golden ratio as solution.
        let sol = dare(&s(1.0), &s(1.0), &s(1.0), &s(1.0)).unwrap();
        assert!((sol.p[(0, 0)] - (1.0 + 5f64.sqrt()) / 2.0).abs() < 1e-14);
    }

    #[test]
    fn singular_a() {
        // A = 0: P = Q, K = 0.
        let q = m(2, 2, &[2.0, 0.5, 0.5, 1.0]);
        let b = m(2, 1, &[1.0, 2.0]);
        let sol = dare(&DMatrix::zeros(2, 2), &b, &q, &s(1.0)).unwrap();
        assert!((&sol.p - &q).norm() < 1e-14);
        assert!(sol.k.norm() < 1e-14);
        // Nilpotent chain with an unstable, singular block.
        let a = m(3, 3, &[0.0, 1.0, 0.0, 0.0, 0.0, 0.0, 0.0, 1.0, 1.4]);
        let b = m(3, 1, &[0.0, 1.0, 0.0]);
        let q = DMatrix::identity(3, 3);
        let r = s(0.5);
        let sol = dare(&a, &b, &q, &r).unwrap();
        assert_good(&sol, &a, &b);
        let want = riccati_iteration(&a, &b, &q, &r, 3000);
        assert!((&sol.p - want).norm() < 1e-9 * sol.p.norm());
    }

    #[test]
    fn q_psd_rank_deficient_but_detectable() {
        // Unstable mode 1.2 seen by Q, stable mode 0.5 unobservable.
        let a = m(2, 2, &[1.2, 0.3, 0.0, 0.5]);
        let b = m(2, 1, &[1.0, 1.0]);
        let q = m(2, 2, &[1.0, 0.0, 0.0, 0.0]);
        let r = s(1.0);
        assert!(detectable(&psd_sqrt(&q), &a).ok);
        let sol = dare(&a, &b, &q, &r).unwrap();
        assert_good(&sol, &a, &b);
        let want = riccati_iteration(&a, &b, &q, &r, 3000);
        assert!((&sol.p - want).norm() < 1e-10 * sol.p.norm());
        // Rank-one Q = c'c on a 3-state observable chain.
        let a = m(3, 3, &[1.0, 1.0, 0.0, 0.0, 1.0, 1.0, 0.0, 0.0, 1.0]);
        let b = m(3, 1, &[0.0, 0.0, 1.0]);
        let c = m(1, 3, &[1.0, 0.0, 0.0]);
        let q = c.transpose() * &c;
        let sol = dare(&a, &b, &q, &s(0.1)).unwrap();
        assert_good(&sol, &a, &b);
    }

    #[test]
    fn unstabilisable_is_an_error() {
        // Uncontrollable unstable mode seen by Q.
        let a = m(2, 2, &[2.0, 0.0, 0.0, 0.5]);
        let b = m(2, 1, &[0.0, 1.0]);
        let e = dare(&a, &b, &DMatrix::identity(2, 2), &s(1.0)).unwrap_err();
        assert!(matches!(e, DareError::NoStabilizingSolution(_)), "{e}");
        // ... and not seen by Q: P finite but not stabilising.
        let q = m(2, 2, &[0.0, 0.0, 0.0, 1.0]);
        let e = dare(&a, &b, &q, &s(1.0)).unwrap_err();
        assert!(matches!(e, DareError::NoStabilizingSolution(_)), "{e}");
        // Uncontrollable mode on the unit circle.
        let a = m(2, 2, &[1.0, 0.0, 0.0, 0.5]);
        let e = dare(&a, &b, &DMatrix::identity(2, 2), &s(1.0)).unwrap_err();
        assert!(matches!(e, DareError::NoStabilizingSolution(_)), "{e}");
        // Controllable but unobservable mode on the unit circle: no stabilising
        // solution exists either (the closed loop keeps λ = 1).
        let b = m(2, 1, &[1.0, 1.0]);
        let e = dare(&a, &b, &q, &s(1.0)).unwrap_err();
        assert!(matches!(e, DareError::NoStabilizingSolution(_)), "{e}");
        // Same with an oscillator on the unit circle hidden from Q.
        let (c, sn) = (0.6_f64, 0.8_f64);
        let a = m(3, 3, &[c, -sn, 0.0, sn, c, 0.0, 0.0, 0.0, 0.5]);
        let b = m(3, 1, &[1.0, 0.0, 1.0]);
        let q = m(3, 3, &[0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 1.0]);
        assert!(dare(&a, &b, &q, &s(1.0)).is_err());
        // b = 0 with |a| > 1.
        assert!(dare(&s(1.5), &s(0.0), &s(1.0), &s(1.0)).is_err());
        // Non-finite input.
        assert!(matches!(
            dare(&s(f64::NAN), &s(1.0), &s(1.0), &s(1.0)),
            Err(DareError::NonFinite(_))
        ));
    }

    #[test]
    fn larger_system_n30() {
        // Deterministic pseudo-random 30-state system with a few unstable modes.
        let n = 30;
        let mut seed = 12345u64;
        let mut rnd = || {
            seed = seed
                .wrapping_mul(6364136223846793005)
                .wrapping_add(1442695040888963407);
            ((seed >> 11) as f64 / (1u64 << 53) as f64) * 2.0 - 1.0
        };
        let mut a = DMatrix::from_fn(n, n, |_, _| rnd());
        let rho = spectral_radius(&a);
        a *= 1.3 / rho;
        let b = DMatrix::from_fn(n, 3, |_, _| rnd());
        let q = DMatrix::identity(n, n);
        let r = DMatrix::identity(3, 3);
        let sol = dare(&a, &b, &q, &r).unwrap();
        assert!(sol.residual < 1e-11, "{}", sol.residual);
        assert!(spectral_radius(&(&a + &b * &sol.k)) < 1.0);
    }

    /// (A, B, C, R) of a random test system.
    type System = (DMatrix<f64>, DMatrix<f64>, DMatrix<f64>, DMatrix<f64>);

    /// Random system with spectral radius `rho` built from the flat entries.
    fn build(n: usize, m: usize, p: usize, rho: f64, v: &[f64]) -> Option<System> {
        let mut it = v.iter().copied();
        let mut take = |r: usize, c: usize| DMatrix::from_fn(r, c, |_, _| it.next().unwrap_or(0.3));
        let a0 = take(n, n);
        let r0 = spectral_radius(&a0);
        if r0.is_nan() || r0 <= 1e-3 {
            return None;
        }
        let a = a0 * (rho / r0);
        let b = take(n, m);
        let c = take(p, n);
        let l = take(m, m);
        let r = &l * l.transpose() + DMatrix::identity(m, m) * 0.1;
        Some((a, b, c, r))
    }

    proptest! {
        #![proptest_config(ProptestConfig::with_cases(64))]
        #[test]
        fn prop_random_stabilisable_detectable(
            n in 1usize..=12,
            m in 1usize..=4,
            p in 1usize..=12,
            rho in 0.5f64..1.5,
            small in prop_oneof![Just(0.0), Just(1e-6), Just(1e-2)],
            v in proptest::collection::vec(-1.0f64..1.0, 12 * 12 + 12 * 4 + 12 * 12 + 16),
        ) {
            let p = p.min(n);
            let built = build(n, m, p, rho, &v);
            prop_assume!(built.is_some());
            let (a, b, c, r) = built.unwrap();
            let q = c.transpose() * &c + DMatrix::identity(n, n) * small;
            prop_assume!(stabilizable(&a, &b).ok);
            prop_assume!(detectable(&psd_sqrt(&q), &a).ok);
            let sol = dare(&a, &b, &q, &r);
            prop_assert!(sol.is_ok(), "{:?}", sol.err());
            let sol = sol.unwrap();
            prop_assert!(sol.residual < 1e-9, "residual {} ({})", sol.residual, sol.method);
            // Independent recomputation of the residual and the closed loop.
            let (_, rel) = residual(&a, &b, &q, &r, &sol.p).unwrap();
            prop_assert!(rel < 1e-9);
            prop_assert!(spectral_radius(&(&a + &b * &sol.k)) < 1.0);
        }
    }
}
