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

use nalgebra::DMatrix;
use thiserror::Error;

use super::linalg::{all_finite, fro, solve_lu, solve_spd, spectral_radius, symmetrize};
use super::tol::{
    CL_RADIUS_TOL, DARE_ACCEPT_RTOL, DARE_TARGET_RTOL, NEWTON_MAX_ITER, QREG_RTOL, SDA_MAX_ITER,
    SDA_STEP_RTOL, STEIN_MAX_ITER, STEIN_RTOL,
};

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
        None => match h.clone().try_svd(true, true, f64::EPSILON, 1000 * h.nrows().max(1)) {
            Some(svd) if all_finite(&g) => match svd.solve(&g, f64::EPSILON) {
                Ok(x) if all_finite(&x) => -x,
                _ => DMatrix::from_element(b.ncols(), a.ncols(), f64::NAN),
            },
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
fn sda(
    a: &DMatrix<f64>,
    g: &DMatrix<f64>,
    q: &DMatrix<f64>,
) -> Option<(DMatrix<f64>, usize)> {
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
            best = Candidate {
                p: p_new,
                res,
                rel,
            };
        } else {
            break;
        }
    }
    (best, steps)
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
/// Errors: [`DareError::NoStabilizingSolution`] when no candidate makes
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
            return Err(DareError::NonFinite(format!("{name} has a non-finite entry")));
        }
    }
    let n = a.nrows();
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
