//! # mpc-analysis
//!
//! The control theory behind mpc-gen: discretisation, rank and PBH tests,
//! definiteness, the discrete algebraic Riccati equation, LQR and receding-horizon
//! gains, the steady-state target map of REFERENCE §2, and the steady-state Kalman
//! filter of REFERENCE §5 (REFERENCE is `docs/REFERENCE.md` of the mpc-gen repository).
//!
//! Everything works on dense `f64` nalgebra matrices and never panics on finite
//! input (nor on non-finite input, which gives conservative answers or errors).
//! Every tolerance is a named constant in [`tol`], re-exported here.
//!
//! The linear algebra and the tolerances are the crate `mpc-linalg`, re-exported here. `mpc-codegen`
//! re-exports this crate as `mpc_codegen::analysis` (with its own sanity checks of a
//! spec beside it). It is a crate of its own so that the generator compiles in
//! pipelined layers: the first build of a crate that uses `mpc!` generates this
//! crate's code while it type-checks the rest (see the repository's ARCHITECTURE.md,
//! "Crates").

mod dare;
mod gains;
mod kalman;
mod rank;
mod ssto;
mod zoh;

pub use nalgebra::{Complex, DMatrix, DVector};

pub use dare::{DareError, DareSolution, dare, lqr_gain};
pub use gains::horizon_gain;
pub use kalman::{KalmanError, KalmanFilter, kalman};
pub use mpc_linalg::tol;
pub use mpc_linalg::tol::*;
pub use mpc_linalg::{
    Definiteness, Svd, check_pd, check_psd, eigenvalues, lstsq, numerical_rank, psd_sqrt,
    rank_threshold, singular_values, spectral_radius, svd,
};
pub use rank::{
    PbhReport, RankReport, controllability, controllability_matrix, detectable, observability,
    observability_matrix, stabilizable,
};
pub use ssto::{Ssto, ssto};
pub use zoh::{expm, zoh, zoh_blocks};

#[cfg(test)]
mod tests {
    use super::*;

    /// Degenerate dimensions and non-finite data must never panic.
    #[test]
    fn degenerate_inputs_do_not_panic() {
        let z = |r: usize, c: usize| DMatrix::<f64>::zeros(r, c);
        let stable = DMatrix::from_row_slice(2, 2, &[0.5, 0.1, 0.0, 0.3]);
        // No inputs (m = 0): stable A is stabilisable, the DARE is the Lyapunov equation.
        assert!(stabilizable(&stable, &z(2, 0)).ok);
        assert_eq!(controllability(&stable, &z(2, 0)).rank, 0);
        let sol = dare(&stable, &z(2, 0), &DMatrix::identity(2, 2), &z(0, 0)).unwrap();
        assert!(sol.residual < 1e-12);
        let _ = horizon_gain(&stable, &z(2, 0), &z(2, 2), &z(0, 0), &z(0, 0), &z(2, 2), 3);
        // No outputs (p = 0).
        let st = ssto(&stable, &z(2, 1), &z(0, 2), &z(0, 1));
        assert_eq!(st.map.shape(), (3, 0));
        assert!(observability(&z(0, 2), &stable).rank == 0);
        assert!(detectable(&z(0, 2), &stable).ok);
        // n = 0.
        assert!(eigenvalues(&z(0, 0)).is_empty());
        assert!(dare(&z(0, 0), &z(0, 1), &z(0, 0), &DMatrix::identity(1, 1)).is_ok());
        let _ = zoh(&z(0, 0), &z(0, 1), 0.1);
        let _ = ssto(&z(0, 0), &z(0, 1), &z(1, 0), &z(1, 1));
        // Non-finite everywhere.
        let nan = DMatrix::from_element(2, 2, f64::NAN);
        let inf = DMatrix::from_element(2, 1, f64::INFINITY);
        let _ = zoh(&nan, &inf, 0.1);
        assert!(!stabilizable(&nan, &inf).ok);
        assert!(!detectable(&inf.transpose(), &nan).ok);
        assert!(dare(&nan, &inf, &nan, &DMatrix::identity(1, 1)).is_err());
        let _ = lqr_gain(&nan, &inf, &DMatrix::identity(1, 1), &nan);
        let _ = horizon_gain(
            &nan,
            &inf,
            &nan,
            &DMatrix::identity(1, 1),
            &z(1, 1),
            &nan,
            2,
        );
        let _ = ssto(&nan, &inf, &inf.transpose(), &z(1, 1));
        let _ = psd_sqrt(&nan);
        assert_eq!(numerical_rank(&nan), 0);
        // Huge but finite entries.
        let big = DMatrix::from_element(2, 2, 1e300);
        let _ = expm(&big);
        let _ = dare(&big, &inf.map(|_| 1e300), &big, &DMatrix::identity(1, 1));
        let _ = ssto(&big, &z(2, 1), &z(1, 2), &z(1, 1));
    }
}
