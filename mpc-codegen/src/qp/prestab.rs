//! Pre-stabilised condensing: a better-conditioned basis for long horizons with
//! unstable plants.
//!
//! The plain condensed QP takes `z = (u_0, ..., u_{N-1})`, so `x_j` depends on `u_i`
//! through `A^{j-1-i} B`: with an unstable A and a long horizon these columns grow like
//! `|λ_max|^N`, the Hessian's condition number grows like `|λ_max|^{2N}` and the dual
//! active-set routine (which works on `L⁻ᵀ`-transformed data, accuracy ~ ε·cond(H))
//! loses digits.
//!
//! Pre-stabilisation changes the decision variables to
//!
//! ```text
//! z = (u_0, v_1, ..., v_{N-1}),     u_j = K x_j + v_j  (j >= 1),
//! ```
//!
//! with K the LQR gain of the problem, so that beyond the first move the prediction
//! runs on the stable closed loop `A + BK`: `x_j` depends on `u_0` through
//! `(A + BK)^{j-1} B` and on `v_i` through `(A + BK)^{j-1-i} B`. This is an invertible
//! affine change of variables `U = T z + T_θ θ` (T unit block lower triangular), so the
//! QP has exactly the same solutions in U: every cost and constraint term is written for
//! the affine input maps `u_j = S_j z + P_j θ` below instead of `u_j = e_j z`.
//!
//! **Why u_0 stays a variable.** The kernel and both emitters return the first m
//! entries of z as the input; keeping `u_0` itself as the first block means they need
//! no change at all (and the fallback clipping, the u(k-1) move bounds and the warm
//! start keep their meaning). The price is small: only `u_0`'s column of the
//! prediction is `A^{j-1} B`-free after the first step, which is what matters.
//!
//! **Consequences for the row layout.** With pre-stabilisation the rows `UMin`/`UMax`
//! of stages j >= 1 are `∓(K x_j + v_j) <= ∓bound`, general rows with a non-zero E
//! row; only stage 0's are still simple bounds. [`super::ParametricQp::u_map`] gives
//! the map back to the input sequence.
//!
//! **The rule** (applied automatically by [`super::build`]): the pre-stabilised QP is
//! built when A has an eigenvalue with `|λ| > 1` and the plain `cond(H)` exceeds
//! [`PRESTAB_MIN_COND`] (or the plain H is not positive definite in floating point,
//! cond = ∞), whatever the constraints: input, move, state, output, polyhedral, soft,
//! every terminal form and `terminal: tracking` (θ_s is not part of the change of
//! variables). It replaces the plain QP when its `cond(H)` is at least
//! [`PRESTAB_GAIN`] times smaller.
//!
//! **Input bounds and the conditioning that remains.** The change of variables is an
//! exact reformulation, and the least-distance data the kernel works on are those of
//! the plain QP up to a rotation (T_c H_pre⁻¹ T_cᵀ = H_plain⁻¹): in the new basis H, G
//! and the θ maps are well conditioned and computed accurately, but a working set that
//! holds the input rows of many stages has the Gram matrix of the plain QP's inputs,
//! cond ≈ cond(H_plain). That happens only from states the bounded inputs cannot hold
//! (every stage saturated); the usual working sets (a few early stages saturated, the
//! rest on the LQR law) are well conditioned. Hence pre-stabilised controllers check
//! every solved step against their own error estimate, in f64 too (see
//! `crate::bake::PRESTAB_PLAIN_LIMIT`), instead of a verdict from cond(H_plain) alone.
//! `tests/unstable.rs` measures them against Clarabel on the untransformed sparse
//! problem: N up to 200, |λ| up to 2, a complex unstable pair.

use nalgebra::{DMatrix, DVector};

/// The plain cond(H) above which pre-stabilisation is tried (for unstable plants).
///
/// Below 1e6 the routine keeps at least 10 significant digits in f64; there is no
/// reason to change the basis the user's spec implies.
pub const PRESTAB_MIN_COND: f64 = 1e10;

/// The improvement in cond(H) that makes the pre-stabilised QP the one in use.
///
/// Two orders of magnitude: a smaller gain is not worth the non-simple input rows.
pub const PRESTAB_GAIN: f64 = 100.0;

/// The condensed prediction: `x_j = px[j] θ + gx[j] z` (j = 0..N) and the input maps
/// `u_j = su[j] z + pu[j] θ` (j = 0..N-1).
#[derive(Debug, Clone)]
pub(crate) struct Prediction {
    pub px: Vec<DMatrix<f64>>,
    pub gx: Vec<DMatrix<f64>>,
    pub su: Vec<DMatrix<f64>>,
    pub pu: Vec<DMatrix<f64>>,
}

/// The condensed prediction of `x_{j+1} = A x_j + B u_j`, `x_0` = θ's first n entries,
/// over `nu = m N` decision variables; with `k = Some(K)` pre-stabilised
/// (`u_j = K x_j + z_j` for j >= 1), else plain (`u_j = z_j`). `offset` (n × nθ) is a
/// constant input of every step (REFERENCE §5: `Bd d̂ + Bv v`): `x_{j+1} = A x_j + B u_j +
/// offset θ`.
pub(crate) fn predict(
    a: &DMatrix<f64>,
    b: &DMatrix<f64>,
    k: Option<&DMatrix<f64>>,
    horizon: usize,
    ntheta: usize,
    offset: Option<&DMatrix<f64>>,
) -> Prediction {
    let n = a.nrows();
    let m = b.ncols();
    let nu = m * horizon;
    let unit = |j: usize| {
        let mut s = DMatrix::zeros(m, nu);
        for i in 0..m {
            s[(i, j * m + i)] = 1.0;
        }
        s
    };
    let mut px0 = DMatrix::zeros(n, ntheta);
    for i in 0..n.min(ntheta) {
        px0[(i, i)] = 1.0;
    }
    let mut pred = Prediction {
        px: vec![px0],
        gx: vec![DMatrix::zeros(n, nu)],
        su: Vec::with_capacity(horizon),
        pu: Vec::with_capacity(horizon),
    };
    for j in 0..horizon {
        let (su, pu) = match k {
            Some(k) if j >= 1 => (k * &pred.gx[j] + unit(j), k * &pred.px[j]),
            _ => (unit(j), DMatrix::zeros(m, ntheta)),
        };
        let mut pn = a * &pred.px[j] + b * &pu;
        if let Some(off) = offset {
            pn += off;
        }
        let gn = a * &pred.gx[j] + b * &su;
        pred.px.push(pn);
        pred.gx.push(gn);
        pred.su.push(su);
        pred.pu.push(pu);
    }
    pred
}

/// The spectral condition number of a symmetric positive definite matrix
/// (`inf` when it is not positive definite).
pub fn condition(h: &DMatrix<f64>) -> f64 {
    if h.nrows() == 0 {
        return 1.0;
    }
    let eig = h.clone().symmetric_eigenvalues();
    let (lo, hi) = (eig.min(), eig.max());
    if lo > 0.0 { hi / lo } else { f64::INFINITY }
}

/// Whether A has an eigenvalue with `|λ| > 1`.
pub fn is_unstable(a: &DMatrix<f64>) -> bool {
    a.complex_eigenvalues().iter().any(|l| l.norm() > 1.0)
}

/// The map from the QP variable back to the input sequence and what it bought.
#[derive(Debug, Clone, PartialEq)]
pub struct InputMap {
    /// `U = t_z z + t_theta θ`: t_z is (m N) × nz.
    pub t_z: DMatrix<f64>,
    /// (m N) × nθ.
    pub t_theta: DMatrix<f64>,
    /// cond(H) of the plain condensed QP.
    pub cond_plain: f64,
    /// cond(H) of the pre-stabilised QP (the one in use).
    pub cond_prestab: f64,
}

impl InputMap {
    /// The input sequence `(u_0, ..., u_{N-1})` of the QP point z at θ.
    pub fn inputs(&self, z: &DVector<f64>, theta: &DVector<f64>) -> DVector<f64> {
        if z.len() != self.t_z.ncols() || theta.len() != self.t_theta.ncols() {
            return DVector::from_element(self.t_z.nrows(), f64::NAN);
        }
        &self.t_z * z + &self.t_theta * theta
    }
}

/// The input map of a pre-stabilised prediction (nz = m N + nslack columns).
pub(crate) fn input_map(pred: &Prediction, nz: usize, ntheta: usize) -> InputMap {
    let horizon = pred.su.len();
    let m = pred.su.first().map_or(0, |s| s.nrows());
    let nu = m * horizon;
    let mut t_z = DMatrix::zeros(nu, nz);
    let mut t_theta = DMatrix::zeros(nu, ntheta);
    for j in 0..horizon {
        // su[j] has m N columns, or m N + n_s with `terminal: tracking` (θ_s padded).
        let cols = pred.su[j].ncols().min(nz);
        t_z.view_mut((j * m, 0), (m, cols))
            .copy_from(&pred.su[j].columns(0, cols));
        t_theta
            .view_mut((j * m, 0), (m, ntheta))
            .copy_from(&pred.pu[j]);
    }
    InputMap {
        t_z,
        t_theta,
        cond_plain: f64::NAN,
        cond_prestab: f64::NAN,
    }
}

#[cfg(test)]
mod tests {
    use super::super::testutil::*;
    use super::super::{build_with, stage_cost_bruteforce};

    /// The pre-stabilised QP is the plain QP under the change of variables: the same
    /// objective and the same row values at every (z, θ), row by row.
    #[test]
    fn same_qp_in_another_basis() {
        let mut rng = Rng::new(41);
        for seed in 0..10 {
            let (n, m, p, horizon) = (1 + seed % 3, 1 + seed % 2, 1 + seed % 2, 2 + seed % 5);
            let mut pb = random_problem(&mut rng, n, m, p, horizon, true, true, seed % 2 == 0);
            pb.constraints.u = Some(bounds(&vec![-1.0; m], &vec![1.0; m]));
            pb.constraints.du = Some(bounds(&vec![-0.5; m], &vec![0.5; m]));
            pb.constraints.y = Some(bounds(&vec![-3.0; p], &vec![3.0; p]));
            let plain = build_with(&pb, false).expect("plain");
            let pre = build_with(&pb, true).expect("pre");
            assert_eq!(plain.rows, pre.rows);
            for _ in 0..4 {
                let theta = rng.vector(pre.ntheta, 2.0);
                let z = rng.vector(pre.nz, 2.0);
                let u = pre.inputs(&z, &theta);
                assert_eq!(u[0], z[0], "u_0 is the first entry");
                let mut zu = z.clone();
                zu.rows_mut(0, u.len()).copy_from(&u);
                let (a, b) = (pre.objective(&z, &theta), plain.objective(&zu, &theta));
                assert!((a - b).abs() <= 1e-9 * (1.0 + b.abs()), "{a} vs {b}");
                let brute = stage_cost_bruteforce(&pb, &theta, &u);
                assert!((a - brute).abs() <= 1e-9 * (1.0 + brute.abs()) || pre.nslack > 0);
                let ra = &pre.g * &z - pre.rhs(&theta);
                let rb = &plain.g * &zu - plain.rhs(&theta);
                assert!((ra - rb).amax() <= 1e-9, "row values differ");
            }
        }
    }
}
