//! Named tolerances and iteration caps of the analysis module.
//!
//! Every numerical decision the analysis makes (rank, definiteness, stability,
//! convergence) compares against one of these constants, so that the whole
//! policy can be read and audited in one place.

/// Machine epsilon used in the rank threshold `max(rows, cols) · ε · σ_max`.
///
/// REFERENCE §2 fixes this rule (with ε the f64 machine epsilon) for the steady-state
/// target matrix; [`crate::numerical_rank`] and the Krylov rank tests use the same
/// rule so that every "rank" in the analysis means the same thing. It is the
/// classic LAPACK/NumPy `matrix_rank` default: singular values below it are at
/// the level of the rounding error of the SVD itself.
pub const RANK_EPS: f64 = f64::EPSILON;

/// Convergence tolerance handed to nalgebra's iterative decompositions (SVD,
/// real Schur, symmetric eigen).
///
/// Machine epsilon: an off-diagonal entry that small relative to its
/// neighbours is exactly what a backward-stable QR sweep cannot resolve further.
pub const DECOMP_EPS: f64 = f64::EPSILON;

/// Cap on the total number of QR sweeps of one decomposition (SVD, Schur,
/// symmetric eigen), per unit of matrix dimension.
///
/// Implicit-shift QR needs two to three sweeps per eigenvalue in practice; 1000
/// per row is far beyond that, and only guarantees that pathological or
/// non-finite input ends in a conservative answer instead of an endless loop.
pub const DECOMP_MAX_ITER_PER_DIM: usize = 1000;

/// Eigenvalues with `|λ| >= 1 - UNIT_CIRCLE_TOL` are treated as "not stable" and
/// therefore PBH-tested by `mpc_analysis::stabilizable` / `detectable`.
///
/// REFERENCE §2 counts `|λ| >= 1` as not stable, so marginal modes must be tested. A
/// computed eigenvalue of a mode that is exactly on the unit circle can land
/// slightly inside it: the error of an eigenvalue in a Jordan block of size k
/// is of order ε^(1/k) (≈ 1.5e-8 for k = 2, ≈ 6e-6 for k = 3). 1e-6 catches
/// marginal modes in Jordan blocks up to size 2 with a wide margin and most of
/// size 3. The price is conservatism only: a mode within 1e-6 of the circle (a
/// time constant above a million samples) must also be controllable/observable.
pub const UNIT_CIRCLE_TOL: f64 = 1e-6;

/// Relative rank threshold of the PBH tests: `[A - λI, B]` (with B rescaled to
/// the norm of A) is rank deficient when `σ_min <= PBH_RTOL · σ_max`.
///
/// The eigenvalue λ is itself computed, with a backward error of order
/// `n · ε · ‖A‖`, so for a truly uncontrollable mode `σ_min` is of that order,
/// not zero: the rank threshold of REFERENCE §2 `max(rows, cols) · ε · σ_max` would be too
/// tight and could call an uncontrollable mode controllable. 1e-10 leaves four
/// to five orders of magnitude of margin above that rounding level, while a
/// mode whose PBH margin is below 1e-10 is so weakly controllable that the
/// Riccati solution would be numerically meaningless anyway (conservative).
pub const PBH_RTOL: f64 = 1e-10;

/// Relative symmetry tolerance of [`crate::check_psd`] / [`crate::check_pd`]:
/// a matrix is symmetric when `max |m_ij - m_ji| <= SYM_RTOL · max |m_ij|`.
///
/// Weights are written by hand or printed from another tool; both give exactly
/// symmetric data or data that agree to the printed digits (typically 10 to 17).
/// 1e-9 accepts round-trips through 10 significant digits and still rejects any
/// asymmetry that is a genuine typo.
pub const SYM_RTOL: f64 = 1e-9;

/// Relative semidefiniteness tolerance: a symmetric matrix is PSD when its
/// smallest eigenvalue is `>= -PSD_RTOL · max |λ|`.
///
/// A singular PSD matrix (e.g. `C'C`) has computed eigenvalues `0 ± O(n ε ‖M‖)`;
/// data written with ~10 significant digits perturbs them by about `1e-10 ‖M‖`.
/// Anything more negative than that is a real negative direction.
pub const PSD_RTOL: f64 = 1e-10;

/// Relative definiteness tolerance: a symmetric matrix is positive definite
/// when its smallest eigenvalue is `> PD_RTOL · max |λ|`.
///
/// R must be safely invertible: `R + B'PB` is factored by Cholesky in every gain
/// computation, and a condition number above 1e12 would leave fewer than four
/// significant digits in the gain. Such an R is rejected as "numerically not
/// positive definite".
pub const PD_RTOL: f64 = 1e-12;

/// Maximum number of doubling steps of the structure-preserving doubling
/// algorithm (SDA) for the DARE.
///
/// Step k accounts for 2^k steps of the Riccati difference equation; the error
/// decays like `ρ(A + BK)^(2^(k+1))`, so even a closed-loop spectral radius of
/// `1 - 1e-12` converges in ~45 steps. 100 is a safety cap, not a tuning knob.
pub const SDA_MAX_ITER: usize = 100;

/// SDA stops when the relative change of the iterate, in Frobenius norm, falls
/// below this.
///
/// Quadratic convergence means the step after a change of ~1e-8 is already at
/// rounding level; 1e-14 (≈ 50 ε) is the smallest change that rounding noise in
/// an n ≤ 30 problem reliably gets below. The Newton refinement takes over from
/// there if the residual is not yet at [`DARE_TARGET_RTOL`].
pub const SDA_STEP_RTOL: f64 = 1e-14;

/// Newton (Kleinman/Hewer) refinement of the DARE solution runs while the
/// relative residual is above this.
///
/// About 500 ε: what a backward-stable solver can attain on a moderately
/// conditioned n ≤ 30 Riccati equation. Going lower only burns iterations on
/// rounding noise.
pub const DARE_TARGET_RTOL: f64 = 1e-13;

/// Maximum number of Newton refinement steps.
///
/// From an SDA starting point Newton needs one or two steps; from the
/// regularised fallback a few more (it converges quadratically once close).
/// 50 bounds the work when the problem has no stabilising solution.
pub const NEWTON_MAX_ITER: usize = 50;

/// A DARE solution is accepted only when its relative residual (see
/// `mpc_analysis::DareSolution::residual`) is at most this.
///
/// 1e-8 is loose on purpose: a badly conditioned but genuine stabilising
/// solution may not reach rounding level, and the downstream QP is built with
/// far less accuracy than this. Anything above means the solver did not
/// converge.
pub const DARE_ACCEPT_RTOL: f64 = 1e-8;

/// A DARE solution is stabilising when `ρ(A + BK) <= 1 - CL_RADIUS_TOL`.
///
/// A closed-loop eigenvalue exactly on the unit circle (an unobservable marginal
/// mode) is computed as `1 ± O(ε)`; requiring a margin of 1e-10 (far above
/// rounding, far below any useful closed-loop decay rate) makes sure such a
/// solution is rejected as not stabilising.
pub const CL_RADIUS_TOL: f64 = 1e-10;

/// Relative size of the `δ I` added to Q in the fallback DARE solve, used only
/// to obtain a stabilising initial gain for Newton's method when the plain SDA
/// did not yield a stabilising solution (e.g. Q only PSD with an unobservable
/// unstable mode).
///
/// 1e-6 makes `(Q + δI)^{1/2}` clearly full rank (so the regularised problem is
/// always detectable) while keeping its solution close to the wanted one, so
/// Newton starts within its quadratic-convergence region.
pub const QREG_RTOL: f64 = 1e-6;

/// Maximum number of doubling steps of the Smith iteration for the Stein
/// equation `X = A' X A + M` inside each Newton step.
///
/// Like SDA, step k sums 2^k terms of the series; 64 steps cover any closed-loop
/// spectral radius that passes [`CL_RADIUS_TOL`].
pub const STEIN_MAX_ITER: usize = 64;

/// The Smith iteration stops when the newest term is below this, relative to
/// the accumulated sum (Frobenius norm).
///
/// Rounding level of the sum (a few ε): further terms cannot change it.
pub const STEIN_RTOL: f64 = 1e-16;
