//! The steady-state Kalman filter of REFERENCE §5, in filter form, on the augmented model
//! `z = [x; d]`.
//!
//! `Pp` is the stabilising solution of the filter Riccati equation
//!
//! ```text
//! Pp = Aa Pp Aa' - Aa Pp Ca' (Ca Pp Ca' + Rn)^-1 Ca Pp Aa' + Qn
//! ```
//!
//! the dual of the control DARE of [`super::dare`] with `(A, B, Q, R) = (Aa', Ca', Qn,
//! Rn)`, and `L = Pp Ca' (Ca Pp Ca' + Rn)^-1` is the gain of the update
//! `z = z⁻ + L (y - Ca z⁻)`. The estimation error of the filtered estimate then moves
//! by `Aa - L Ca Aa`, which has the spectrum of the dual closed loop `Aa' + Ca' K`
//! (`Aa (I - L Ca)` and `(I - L Ca) Aa` have the same eigenvalues).
//!
//! With Rn > 0 a stabilising solution exists iff (Ca, Aa) is detectable and no mode of
//! Aa on the unit circle is left without process noise ((Aa, Qn^{1/2}) has no
//! uncontrollable mode with |λ| = 1); [`kalman`] tests both up front so that its error
//! says which one fails.

use nalgebra::{Complex, DMatrix};
use thiserror::Error;

use super::dare::{DareError, dare};
use super::rank::{detectable, unobservable_on_unit_circle};
use mpc_linalg::tol::CL_RADIUS_TOL;
use mpc_linalg::{all_finite, eigenvalues, psd_sqrt, solve_spd, symmetrize};

/// A verified steady-state Kalman filter.
#[derive(Debug, Clone, PartialEq)]
pub struct KalmanFilter {
    /// The stabilising solution Pp of the filter Riccati equation (the covariance of
    /// the prediction error), symmetric ((n + nd) × (n + nd)).
    pub pp: DMatrix<f64>,
    /// The filter gain `L = Pp Ca' (Ca Pp Ca' + Rn)^-1` ((n + nd) × p).
    pub l: DMatrix<f64>,
    /// The eigenvalues of `Aa - L Ca Aa`, the estimation error's dynamics.
    pub eig_estimator: Vec<Complex<f64>>,
    /// Whether (Ca, Aa) is detectable (always true for a filter that was returned:
    /// an undetectable pair is [`KalmanError::NotDetectable`]).
    pub augmented_detectable: bool,
    /// Relative residual of Pp in the Riccati equation (the
    /// [`super::DareSolution::residual`] of the dual problem).
    pub residual: f64,
    /// The method that solved the Riccati equation (see [`super::DareSolution`]).
    pub method: &'static str,
}

impl KalmanFilter {
    /// The largest modulus of the estimator's eigenvalues (< 1).
    pub fn spectral_radius(&self) -> f64 {
        self.eig_estimator
            .iter()
            .map(|l| l.norm())
            .fold(0.0, f64::max)
    }
}

/// Why [`kalman`] found no steady-state filter.
#[derive(Debug, Clone, PartialEq, Error)]
pub enum KalmanError {
    /// The matrices' shapes disagree.
    #[error("the filter's matrices do not fit together: {0}")]
    Shape(String),
    /// An input contains NaN or an infinity.
    #[error("non-finite input to the Kalman filter: {0} has a non-finite entry")]
    NonFinite(&'static str),
    /// (Ca, Aa) is not detectable: the listed modes with |λ| >= 1 cannot be seen in y.
    #[error("the augmented pair (Ca, Aa) is not detectable")]
    NotDetectable {
        /// The undetectable eigenvalues of Aa.
        failing: Vec<Complex<f64>>,
    },
    /// The listed modes of Aa on the unit circle get no process noise from Qn, so the
    /// filter would never correct them: no stabilising solution exists.
    #[error("modes of Aa on the unit circle get no process noise from Qn")]
    NoiseFree {
        /// The noise-free eigenvalues of Aa on the unit circle.
        modes: Vec<Complex<f64>>,
    },
    /// The Riccati solver failed on the dual problem.
    #[error("{0}")]
    Riccati(DareError),
    /// `Ca Pp Ca' + Rn` could not be factored.
    #[error("Ca Pp Ca' + Rn is not positive definite")]
    Singular,
    /// The solution does not make `Aa - L Ca Aa` stable (a numerical failure).
    #[error("the filter is not stable: spectral radius {radius} of Aa - L Ca Aa")]
    Unstable {
        /// The spectral radius found.
        radius: f64,
    },
}

/// The steady-state Kalman filter (filter form) for the model
/// `z(k+1) = Aa z(k) + w`, `y = Ca z + e` with `cov(w) = Qn`, `cov(e) = Rn`.
///
/// Qn must be symmetric positive semidefinite and Rn symmetric positive definite (the
/// caller checks). Returns the stabilising Pp, the gain L, the estimator's
/// eigenvalues, or a typed error; never panics.
pub fn kalman(
    aa: &DMatrix<f64>,
    ca: &DMatrix<f64>,
    qn: &DMatrix<f64>,
    rn: &DMatrix<f64>,
) -> Result<KalmanFilter, KalmanError> {
    let na = aa.nrows();
    let p = ca.nrows();
    if !aa.is_square() || ca.ncols() != na || qn.shape() != (na, na) || rn.shape() != (p, p) {
        return Err(KalmanError::Shape(format!(
            "Aa is {}×{}, Ca {}×{}, Qn {}×{}, Rn {}×{}",
            aa.nrows(),
            aa.ncols(),
            ca.nrows(),
            ca.ncols(),
            qn.nrows(),
            qn.ncols(),
            rn.nrows(),
            rn.ncols()
        )));
    }
    for (name, m) in [("Aa", aa), ("Ca", ca), ("Qn", qn), ("Rn", rn)] {
        if !all_finite(m) {
            return Err(KalmanError::NonFinite(name));
        }
    }
    let det = detectable(ca, aa);
    if !det.ok {
        return Err(KalmanError::NotDetectable {
            failing: det.failing,
        });
    }
    // (Aa, Qn^{1/2}) uncontrollable on the unit circle = (Qn^{1/2}, Aa') unobservable
    // there (Qn^{1/2} is symmetric).
    let modes = unobservable_on_unit_circle(&psd_sqrt(qn), &aa.transpose());
    if !modes.is_empty() {
        return Err(KalmanError::NoiseFree { modes });
    }
    let sol = dare(&aa.transpose(), &ca.transpose(), qn, rn).map_err(KalmanError::Riccati)?;
    let pp = symmetrize(&sol.p);
    let l = if p == 0 {
        DMatrix::zeros(na, 0)
    } else {
        let s = symmetrize(&(ca * &pp * ca.transpose() + rn));
        // S X = Ca Pp, so X' = Pp Ca' S^-1 (S and Pp symmetric).
        solve_spd(&s, &(ca * &pp))
            .ok_or(KalmanError::Singular)?
            .transpose()
    };
    if !all_finite(&l) {
        return Err(KalmanError::Singular);
    }
    let f = aa - &l * ca * aa;
    let eig_estimator = eigenvalues(&f);
    let radius = eig_estimator
        .iter()
        .map(|z| z.norm())
        .fold(
            0.0,
            |acc: f64, v| if v.is_nan() { f64::NAN } else { acc.max(v) },
        );
    if radius.is_nan() || radius > 1.0 - CL_RADIUS_TOL {
        return Err(KalmanError::Unstable { radius });
    }
    Ok(KalmanFilter {
        pp,
        l,
        eig_estimator,
        augmented_detectable: true,
        residual: sol.residual,
        method: sol.method,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The augmented model of an output (Cd = I) or input (Bd = B) disturbance.
    fn augment(
        a: &DMatrix<f64>,
        bd: &DMatrix<f64>,
        c: &DMatrix<f64>,
        cd: &DMatrix<f64>,
    ) -> (DMatrix<f64>, DMatrix<f64>) {
        let (n, nd, p) = (a.nrows(), bd.ncols(), c.nrows());
        let mut aa = DMatrix::identity(n + nd, n + nd);
        aa.view_mut((0, 0), (n, n)).copy_from(a);
        aa.view_mut((0, n), (n, nd)).copy_from(bd);
        let mut ca = DMatrix::zeros(p, n + nd);
        ca.view_mut((0, 0), (p, n)).copy_from(c);
        ca.view_mut((0, n), (p, nd)).copy_from(cd);
        (aa, ca)
    }

    /// Riccati recursion of the prediction covariance from `p0`, until the relative
    /// change is below 1e-14.
    fn iterate(
        aa: &DMatrix<f64>,
        ca: &DMatrix<f64>,
        qn: &DMatrix<f64>,
        rn: &DMatrix<f64>,
        p0: DMatrix<f64>,
    ) -> DMatrix<f64> {
        let mut p = p0;
        for _ in 0..1_000_000 {
            let s = ca * &p * ca.transpose() + rn;
            let g = s.lu().solve(&(ca * &p * aa.transpose())).expect("S > 0");
            let next = aa * &p * aa.transpose() - aa * &p * ca.transpose() * g + qn;
            let next = (&next + next.transpose()) * 0.5;
            let change = (&next - &p).norm() / next.norm().max(1e-300);
            p = next;
            if change < 1e-14 {
                return p;
            }
        }
        panic!("the Kalman iteration did not converge");
    }

    fn rel(a: &DMatrix<f64>, b: &DMatrix<f64>) -> f64 {
        (a - b).amax() / b.amax().max(1.0)
    }

    #[test]
    fn matches_the_kalman_iteration() {
        // A stable two-state plant with an output disturbance, and an unstable one with
        // an input disturbance.
        let a = DMatrix::from_row_slice(2, 2, &[0.9, 0.2, -0.1, 0.7]);
        let c = DMatrix::from_row_slice(1, 2, &[1.0, 0.5]);
        let cases = [
            augment(&a, &DMatrix::zeros(2, 1), &c, &DMatrix::identity(1, 1)),
            augment(
                &DMatrix::from_row_slice(2, 2, &[1.1, 0.1, 0.0, 0.8]),
                &DMatrix::from_row_slice(2, 1, &[0.0, 1.0]),
                &c,
                &DMatrix::zeros(1, 1),
            ),
        ];
        for (k, (aa, ca)) in cases.iter().enumerate() {
            let qn = DMatrix::from_diagonal(&nalgebra::DVector::from_vec(vec![1e-2, 2e-2, 1e-3]));
            let rn = DMatrix::from_element(1, 1, 0.05);
            let f = kalman(aa, ca, &qn, &rn).expect("a stabilising solution");
            for p0 in [qn.clone(), DMatrix::identity(3, 3)] {
                let pi = iterate(aa, ca, &qn, &rn, p0);
                assert!(
                    rel(&f.pp, &pi) < 1e-9,
                    "case {k}: Pp off by {}",
                    rel(&f.pp, &pi)
                );
                let s = ca * &pi * ca.transpose() + &rn;
                let l_ref = &pi * ca.transpose() * s.try_inverse().expect("S > 0");
                assert!(rel(&f.l, &l_ref) < 1e-9, "case {k}: L off");
            }
            assert!(f.augmented_detectable);
            assert!(f.residual < 1e-12, "case {k}: residual {}", f.residual);
        }
    }

    #[test]
    fn scalar_closed_form() {
        // Pp = a² Pp - a² c² Pp² / (c² Pp + r) + q  ⇔  c² Pp² + (r (1 - a²) - q c²) Pp - q r = 0.
        for &(a, c, q, r) in &[
            (0.9, 1.0, 0.1, 1.0),
            (1.0, 2.0, 1e-3, 1e-2),
            (1.5, 0.5, 2.0, 0.3),
            (-0.4, 1.0, 1.0, 10.0),
        ] {
            let (a, c, q, r): (f64, f64, f64, f64) = (a, c, q, r);
            let bq = r * (1.0 - a * a) - q * c * c;
            let pp = (-bq + (bq * bq + 4.0 * c * c * q * r).sqrt()) / (2.0 * c * c);
            let l = pp * c / (c * c * pp + r);
            let f = kalman(
                &DMatrix::from_element(1, 1, a),
                &DMatrix::from_element(1, 1, c),
                &DMatrix::from_element(1, 1, q),
                &DMatrix::from_element(1, 1, r),
            )
            .expect("solvable");
            assert!((f.pp[(0, 0)] - pp).abs() < 1e-12 * pp.max(1.0), "a = {a}");
            assert!(
                (f.l[(0, 0)] - l).abs() < 1e-12 * l.abs().max(1.0),
                "a = {a}"
            );
            let eig = a - l * c * a;
            assert!((f.eig_estimator[0].re - eig).abs() < 1e-12);
            assert!(f.spectral_radius() < 1.0);
        }
    }

    #[test]
    fn the_filter_closed_loop_is_stable() {
        // Unstable oscillating plant, two outputs, output disturbances (nd = p = 2).
        let a = DMatrix::from_row_slice(3, 3, &[1.02, 0.3, 0.0, -0.3, 1.02, 0.1, 0.0, 0.0, 0.5]);
        let c = DMatrix::from_row_slice(2, 3, &[1.0, 0.0, 0.0, 0.0, 0.0, 1.0]);
        let (aa, ca) = augment(&a, &DMatrix::zeros(3, 2), &c, &DMatrix::identity(2, 2));
        let f = kalman(
            &aa,
            &ca,
            &(DMatrix::identity(5, 5) * 1e-3),
            &DMatrix::identity(2, 2),
        )
        .expect("solvable");
        let direct = eigenvalues(&(&aa - &f.l * &ca * &aa));
        assert_eq!(direct.len(), 5);
        assert!(direct.iter().all(|z| z.norm() < 1.0));
        assert!(f.spectral_radius() < 1.0);
        // The error of the filtered estimate decays: e(k+1) = (Aa - L Ca Aa) e(k).
        let fm = &aa - &f.l * &ca * &aa;
        let mut e = nalgebra::DVector::from_element(5, 1.0);
        for _ in 0..2000 {
            e = &fm * e;
        }
        assert!(e.norm() < 1e-6);
    }

    #[test]
    fn typed_errors() {
        // Output disturbance on an integrator: rank [[A - I, 0], [C, I]] = 1 < n + nd = 2.
        let (aa, ca) = augment(
            &DMatrix::identity(1, 1),
            &DMatrix::zeros(1, 1),
            &DMatrix::identity(1, 1),
            &DMatrix::identity(1, 1),
        );
        let q2 = DMatrix::identity(2, 2);
        let r1 = DMatrix::identity(1, 1);
        assert!(matches!(
            kalman(&aa, &ca, &q2, &r1),
            Err(KalmanError::NotDetectable { .. })
        ));
        // An input disturbance with no process noise on d.
        let (aa, ca) = augment(
            &DMatrix::from_element(1, 1, 0.9),
            &DMatrix::from_element(1, 1, 1.0),
            &DMatrix::identity(1, 1),
            &DMatrix::zeros(1, 1),
        );
        let qn = DMatrix::from_diagonal(&nalgebra::DVector::from_vec(vec![1.0, 0.0]));
        match kalman(&aa, &ca, &qn, &r1) {
            Err(KalmanError::NoiseFree { modes }) => {
                assert_eq!(modes.len(), 1);
                assert!((modes[0].re - 1.0).abs() < 1e-9);
            }
            other => panic!("expected NoiseFree, got {other:?}"),
        }
        assert!(kalman(&aa, &ca, &q2, &r1).is_ok());
        // Shapes and non-finite input.
        assert!(matches!(
            kalman(&aa, &ca, &r1, &r1),
            Err(KalmanError::Shape(_))
        ));
        let nan = DMatrix::from_element(2, 2, f64::NAN);
        assert!(matches!(
            kalman(&nan, &ca, &q2, &r1),
            Err(KalmanError::NonFinite("Aa"))
        ));
        // No states at all.
        let f = kalman(
            &DMatrix::zeros(0, 0),
            &DMatrix::zeros(1, 0),
            &DMatrix::zeros(0, 0),
            &r1,
        )
        .expect("trivial");
        assert_eq!(f.l.shape(), (0, 1));
    }
}
