//! Baking: everything the QP kernel reads that does not depend on θ, computed offline
//! in f64.
//!
//! From the [`ParametricQp`] `min ½z'Hz + (f0 + Fθ)'z, G z <= w + Eθ, G_eq z = w_eq +
//! E_eq θ`:
//!
//! * `T` (`t_mat`), lower triangular with `Tᵀ H T = I` (from the "reversed" Cholesky
//!   factorisation `H = U Uᵀ`, U upper triangular, `T = U⁻ᵀ`), so that a row of G that
//!   only involves the first inputs keeps trailing zeros in `G T`;
//! * the unconstrained minimiser `z0(θ) = -H⁻¹(f0 + Fθ) = z0_c + z0_m θ`;
//! * the least-distance rows `D = [G_eq; G] T` and rhs
//!   `d(θ) = [w_eq; w] + [E_eq; E] θ - [G_eq; G] z0(θ) = d_c + d_m θ`, each row (of D, d_c
//!   and d_m together) divided by the Euclidean norm of the D row (rows whose D row is
//!   exactly zero are left as they are);
//! * the structure the kernel exploits: rows equal up to sign (in D and d_m, e.g. the
//!   two sides of a box bound) share one primary row (`row_map`), primaries are sorted
//!   by their nonzero extent (`prim_len`, `col_cnt`), and the θ columns that enter d
//!   and z0 (`cols`); the matrices are packed column-major on those. The maps are
//!   stored on θ̃, with the reference window as r(0) and its stage-to-stage changes
//!   (`window_pairs`), so that a window whose stages are equal costs the kernel only
//!   its first stage's columns.
//! * the fallback bounds `u_min`, `u_max`, `du_min`, `du_max` (possibly infinite);
//! * the dimensions and the iteration cap (`codegen.max_iter`).
//!
//! [`Baked`] lists the arrays by the exact field names of [`crate::kernel::f64k::Data`] and
//! [`crate::kernel::f64k::Work`], in declaration order (index fields first, then real
//! fields), so an emitter writes one `static NAME: [Real; LEN]` per array and the
//! struct literals without knowing the algorithm.

use nalgebra::{DMatrix, DVector};

use crate::kernel::f64k;
use crate::problem::Problem;
use crate::qp::ParametricQp;

/// Status codes of the kernel (the same values as [`crate::engine::status`]).
pub mod status {
    use crate::kernel::f64k;
    /// Solved.
    pub const SOLVED: i32 = f64k::STATUS_SOLVED;
    /// Iteration cap reached; the input is usable but not optimal.
    pub const MAX_ITERATIONS: i32 = f64k::STATUS_MAX_ITERATIONS;
    /// The QP is infeasible.
    pub const INFEASIBLE: i32 = f64k::STATUS_INFEASIBLE;
    /// x, u(k-1) or the reference window is not finite.
    pub const NON_FINITE: i32 = f64k::STATUS_NON_FINITE;
    /// Numerical failure.
    pub const SOLVER_ERROR: i32 = f64k::STATUS_SOLVER_ERROR;
    /// A slice has the wrong length.
    pub const BAD_DIMENSION: i32 = f64k::STATUS_BAD_DIMENSION;
    /// Solved by the routine, but its accuracy is not guaranteed: in f64 cond(H) is above
    /// [`super::ILL_CONDITIONED_F64`] (the routine works in the factor's coordinates,
    /// where accuracy degrades like ε·cond(H)); in f32 the step's own error bound
    /// exceeds [`super::ERROR_TOL_F32`] `(1 + max|u|)`. The answer is usable but not
    /// guaranteed optimal. Never reported as solved (0).
    pub const ILL_CONDITIONED: i32 = 1;
}

/// cond(H) above which an f64 controller reports [`status::ILL_CONDITIONED`] instead of
/// solved: at 1e8 the transformed data keep about 1e-8 relative accuracy (ε·cond), the
/// agreement the differential tests require; above it randomised tests found answers
/// with KKT residuals up to 1 reported as solved.
pub const ILL_CONDITIONED_F64: f64 = 1e8;
/// cond(H) of the plain QP above which `check` notes that a pre-stabilised controller
/// checks every step against its own error estimate.
///
/// In the new basis H, G and the θ maps are well conditioned, but the least-distance
/// rows are those of the plain QP up to a rotation: a working set holding the input
/// rows of many stages (a state from which the bounded inputs cannot hold the unstable
/// modes, all stages saturated) is as ill-conditioned as the plain H, whatever the
/// basis. Such steps must not report solved, while the usual ones (a few early stages
/// saturated, the rest on the LQR law) are exact to ~1e-13 at a plain cond(H) of 1e120.
/// So pre-stabilised controllers, f64 ones too, end every solved step with the
/// kernel's `accuracy` (`dims[DIM_ERR_BOUND]` = 1, tolerance `err_c[4]`: 1e-8 (1 +
/// max|u|) in f64) instead of a verdict from cond(H) alone; above this limit `check`
/// says so.
pub const PRESTAB_PLAIN_LIMIT: f64 = 1e14;

/// Errors of the baking step.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum BakeError {
    /// H is not positive definite.
    #[error("the QP Hessian is not positive definite")]
    HessianNotPositiveDefinite,
    /// A baked number came out non-finite (badly scaled problem).
    #[error("baked array `{0}` is not finite; check the scaling of the model and weights")]
    NonFinite(&'static str),
    /// The QP's matrices do not have consistent dimensions.
    #[error("inconsistent QP dimensions: {0}")]
    Dimension(String),
    /// `codegen.iteration_bound: certified` without a complete certificate: (what, hint).
    #[error("{0}")]
    Certify(String, String),
}

/// Code of an emitted C controller at `-Os` for a Cortex-M4F (arm-none-eabi-gcc 12.2,
/// f32): the step, the QP routine and the API functions measured 5.8–5.9 KB on the
/// quadcopter and oscillating-masses examples in both footprints (the routine's code does
/// not grow with the problem; the tables do). An estimate: f64 on a processor without a
/// double-precision unit adds the soft-float calls.
pub const TARGET_CODE_BYTES: usize = 6 * 1024;
/// Stack of a step, measured 0.1–0.2 KB on the same examples (bench/cortex_m).
pub const TARGET_STACK_BYTES: usize = 256;

/// What `check` says about the emitted C controller on a microcontroller before it is
/// built: flash = the baked tables (real arrays at the scalar's size, index arrays as
/// 4-byte `int`) + [`TARGET_CODE_BYTES`]; RAM = the workspace struct (reals, `int`
/// indices, 1-byte flags) + [`TARGET_STACK_BYTES`]. BENCHMARKS.md ("On the target")
/// compares it with the measured `-Os` sizes.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct TargetEstimate {
    /// Bytes of the baked tables.
    pub tables: usize,
    /// Expected flash bytes (tables + code).
    pub flash: usize,
    /// Expected RAM bytes (workspace + stack).
    pub ram: usize,
}

/// The dimensions of a baked controller.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Dims {
    /// Number of states n.
    pub nx: usize,
    /// Number of disturbance states nd in θ (REFERENCE §5; 0 without).
    pub nd: usize,
    /// Number of measured disturbances nv in θ (REFERENCE §5; 0 without).
    pub nv: usize,
    /// Length of the state part of θ, n + nd + nv (the kernel's `DIM_N`).
    pub n_state: usize,
    /// Number of inputs m.
    pub nu: usize,
    /// Number of outputs p.
    pub ny: usize,
    /// Horizon N.
    pub horizon: usize,
    /// Number of decision variables (m N + slacks).
    pub nz: usize,
    /// Number of inequality rows.
    pub nc: usize,
    /// Number of equality rows.
    pub neq: usize,
    /// neq + nc: the rows of D.
    pub nrow: usize,
    /// Parameter length n + nd + nv + m + p (N + 1).
    pub ntheta: usize,
    /// Reference window length p (N + 1).
    pub window: usize,
}

/// One real array of [`kernel::f64k::Data`](f64k::Data).
#[derive(Debug, Clone, PartialEq)]
pub struct BakedArray {
    /// The field name in `Data`.
    pub name: &'static str,
    /// What it holds.
    pub doc: &'static str,
    /// The values (row-major for matrices). Only `u_min`, `u_max`, `du_min`, `du_max`
    /// may hold `±inf` (no bound); every other value is finite.
    pub values: Vec<f64>,
}

/// One index array of [`kernel::f64k::Data`](f64k::Data).
#[derive(Debug, Clone, PartialEq)]
pub struct BakedIndexArray {
    /// The field name in `Data`.
    pub name: &'static str,
    /// What it holds.
    pub doc: &'static str,
    /// The values.
    pub values: Vec<usize>,
}

/// One array of [`kernel::f64k::Work`](f64k::Work): its name, length and meaning.
/// The initial contents are zeros (a cold start).
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct WorkArray {
    /// The field name in `Work`.
    pub name: &'static str,
    /// Its length.
    pub len: usize,
    /// What it holds.
    pub doc: &'static str,
}

/// Everything a controller needs besides the kernel source.
#[derive(Debug, Clone, PartialEq)]
pub struct Baked {
    /// The dimensions.
    pub dims: Dims,
    /// Index fields of `Data`, in declaration order.
    pub indices: Vec<BakedIndexArray>,
    /// Real fields of `Data`, in declaration order.
    pub reals: Vec<BakedArray>,
    /// Index fields of `Work`, in declaration order.
    pub work_indices: Vec<WorkArray>,
    /// Real fields of `Work`, in declaration order.
    pub work_reals: Vec<WorkArray>,
    /// The iteration cap (`codegen.max_iter`), also in `dims` of `Data`.
    pub max_iter: usize,
    /// u(-1) of the simulation (`simulation.u_prev`), for the controller's init.
    pub u_prev0: Vec<f64>,
    /// The spectral condition number of H. The kernel works on `L⁻ᵀ`-transformed
    /// data, so its accuracy degrades like ε·cond(H): above ~1e10 (f64) or ~1e4 (f32)
    /// expect visibly inexact inputs; callers may warn.
    pub h_condition: f64,
    /// σ_max/σ_min of the (row-normalised) equality block of the least-distance form,
    /// 1 without equalities: how nearly dependent the equalities are (the kernel sees
    /// them orthonormalised, see `orthonormal_equalities`).
    pub eq_condition: f64,
    /// cond(H) of the plain (not pre-stabilised) condensed QP when the QP in use is
    /// pre-stabilised (infinite when the plain H is not positive definite in floating
    /// point), else 1: what a working set of many input rows can inherit (see
    /// [`PRESTAB_PLAIN_LIMIT`]); informational, the status comes from each step's
    /// error estimate.
    pub basis_condition: f64,
    /// The state estimator (REFERENCE §5 `estimator`), when the spec has one.
    pub filter: Option<BakedFilter>,
}

/// The baked Kalman filter of a controller with an estimator: the data of
/// `kernel::estimator` (`EstData`, `EstWork`), in declaration order.
#[derive(Debug, Clone, PartialEq)]
pub struct BakedFilter {
    /// `edims` = [n, nd, nv, m, p].
    pub edims: Vec<usize>,
    /// The real fields of `EstData` after `edims`.
    pub reals: Vec<BakedArray>,
    /// The real fields of `EstWork`.
    pub work_reals: Vec<WorkArray>,
    /// The index fields of `EstWork`.
    pub work_indices: Vec<WorkArray>,
}

impl BakedFilter {
    /// The real array with this name.
    pub fn real(&self, name: &str) -> Option<&[f64]> {
        self.reals
            .iter()
            .find(|a| a.name == name)
            .map(|a| a.values.as_slice())
    }
}

/// The filter of `problem`'s estimator (see `kernel/estimator.rs`), or `None`.
/// Errors when a baked value is not finite or beyond the kernel's THETA_MAX.
pub fn bake_filter(problem: &Problem) -> Result<Option<BakedFilter>, BakeError> {
    let Some(est) = &problem.estimator else {
        return Ok(None);
    };
    let (n, nd, nv, m, p) = (
        problem.nx(),
        problem.nd(),
        problem.nv(),
        problem.nu(),
        problem.ny(),
    );
    let aa = est.aa(&problem.a);
    let top = aa.rows(0, n).into_owned();
    let mut z0 = vec![0.0; n + nd];
    for (o, v) in z0.iter_mut().zip(est.x0.iter()) {
        *o = *v;
    }
    let arr = |name, doc, values: Vec<f64>| BakedArray { name, doc, values };
    let reals = vec![
        arr(
            "est_a",
            "[A, Bd]: the top n rows of the augmented A (n x (n + nd), row-major)",
            row_major(&top),
        ),
        arr("est_b", "B (n x m, row-major)", row_major(&problem.b)),
        arr("est_bv", "Bv (n x nv, row-major)", row_major(&problem.bv())),
        arr(
            "est_c",
            "[C, Cd] (p x (n + nd), row-major)",
            row_major(&est.ca(&problem.c)),
        ),
        arr("est_dv", "Dv (p x nv, row-major)", row_major(&problem.dv())),
        arr(
            "est_l",
            "the Kalman gain L ((n + nd) x p, row-major)",
            row_major(&est.l),
        ),
        arr(
            "est_z0",
            "[estimator.x0; 0]: the estimate before the first step (n + nd)",
            z0,
        ),
    ];
    for a in &reals {
        if a.values
            .iter()
            .any(|v| !v.is_finite() || v.abs() > f64k::THETA_MAX)
        {
            return Err(BakeError::NonFinite(a.name));
        }
    }
    let w = |name, len, doc| WorkArray { name, len, doc };
    Ok(Some(BakedFilter {
        edims: vec![n, nd, nv, m, p],
        reals,
        work_reals: vec![
            w("zhat", n + nd, "the estimate z(k) = [x^(k); d^(k)]"),
            w(
                "zpred",
                n + nd,
                "the filter's prediction and update being formed",
            ),
            w("innov", p, "the filter's innovation"),
            w(
                "v_last",
                nv,
                "v of the last step (the filter's next prediction)",
            ),
        ],
        work_indices: vec![w("started", 1, "1 once the filter has taken a step")],
    }))
}

impl Baked {
    /// Whether every solved step of a `scalar` controller reports
    /// [`status::ILL_CONDITIONED`] instead of solved, from what is baked alone: in f64
    /// when cond(H) (of the QP in use, the pre-stabilised one where it is) is above
    /// [`ILL_CONDITIONED_F64`]; a non-finite condition counts as above. f32 and
    /// pre-stabilised controllers decide per step instead, from their error bound (see
    /// [`ERROR_TOL_F32`] and [`PRESTAB_PLAIN_LIMIT`]).
    pub fn ill_conditioned(&self, scalar: crate::problem::Scalar) -> bool {
        match scalar {
            crate::problem::Scalar::F64 => {
                self.h_condition.is_nan() || self.h_condition > ILL_CONDITIONED_F64
            }
            crate::problem::Scalar::F32 => false,
        }
    }

    /// Bytes of the generated Rust `Controller` (its whole workspace: every field is an
    /// array inline in the struct) on a 64-bit target with the scalar `scalar`; its
    /// `WORKSPACE_BYTES`. The C workspace struct holds the same real arrays (its index
    /// arrays are `int` or `unsigned char`, so it is a little smaller).
    pub fn workspace_bytes(&self, scalar: crate::problem::Scalar) -> usize {
        let real = match scalar {
            crate::problem::Scalar::F64 => 8usize,
            crate::problem::Scalar::F32 => 4,
        };
        let idx = 8usize;
        let d = &self.dims;
        let sum = |list: &[WorkArray], size: usize| -> usize {
            list.iter()
                .fold(0usize, |a, w| a.saturating_add(w.len.saturating_mul(size)))
        };
        // u(k-1).
        let mut bytes = d.nu * real;
        let mut align = real;
        if !self.unconstrained() {
            bytes = bytes
                .saturating_add(sum(&self.work_reals, real))
                .saturating_add(sum(&self.work_indices, idx))
                .saturating_add(4); // iterations: u32
            align = idx;
        }
        // The measurement side (REFERENCE §5): v(k), the state part and the filter's work.
        if self.filter.is_some() || d.nd + d.nv > 0 {
            bytes = bytes.saturating_add((d.nv + d.n_state) * real);
        }
        if let Some(f) = &self.filter {
            bytes = bytes
                .saturating_add(sum(&f.work_reals, real))
                .saturating_add(sum(&f.work_indices, idx));
            if !f.work_indices.is_empty() {
                align = idx;
            }
        }
        bytes.div_ceil(align).saturating_mul(align)
    }

    /// The footprint of the baked tables: [`Footprint::Small`](crate::problem::Footprint)
    /// when they have the small layout (the kernel's `DIMS_LEN_SMALL` dims; a spec with
    /// `footprint: small` whose QP has no constraint row bakes the fast layout, which
    /// then holds nothing to drop).
    pub fn footprint(&self) -> crate::problem::Footprint {
        if self.index("dims").map(<[usize]>::len) == Some(f64k::DIMS_LEN_SMALL) {
            crate::problem::Footprint::Small
        } else {
            crate::problem::Footprint::Fast
        }
    }

    /// The expected flash and RAM of the emitted C controller on a 32-bit microcontroller
    /// at `-Os` (see [`TargetEstimate`]), computed from the baked table sizes alone.
    pub fn target_estimate(&self, scalar: crate::problem::Scalar) -> TargetEstimate {
        let real = match scalar {
            crate::problem::Scalar::F64 => 8usize,
            crate::problem::Scalar::F32 => 4,
        };
        let reals = |list: &[BakedArray]| list.iter().map(|a| a.values.len() * real).sum::<usize>();
        let mut tables = reals(&self.reals)
            + self
                .indices
                .iter()
                .map(|a| a.values.len() * 4)
                .sum::<usize>();
        let d = &self.dims;
        // The workspace struct: reals, int indices, the per-row flags as unsigned char,
        // u(k-1).
        let mut ram = d.nu * real;
        if !self.unconstrained() {
            ram += self.work_reals.iter().map(|w| w.len * real).sum::<usize>();
            ram += self
                .work_indices
                .iter()
                .map(|w| w.len * if w.name == "flags" { 1 } else { 4 })
                .sum::<usize>();
        }
        if self.filter.is_some() || d.nd + d.nv > 0 {
            ram += (d.nv + d.n_state) * real;
        }
        if let Some(f) = &self.filter {
            tables += reals(&f.reals);
            ram += f.work_reals.iter().map(|w| w.len * real).sum::<usize>();
            ram += f.work_indices.iter().map(|w| w.len * 4).sum::<usize>();
        }
        TargetEstimate {
            tables,
            flash: tables + TARGET_CODE_BYTES,
            ram: ram.div_ceil(4) * 4 + TARGET_STACK_BYTES,
        }
    }

    /// True when the QP has no inequality and no equality row: the controller is then
    /// the affine law [`Baked::gain`].
    pub fn unconstrained(&self) -> bool {
        self.dims.nrow == 0
    }

    /// The real array of `Data` with this name.
    pub fn real(&self, name: &str) -> Option<&[f64]> {
        self.reals
            .iter()
            .find(|a| a.name == name)
            .map(|a| a.values.as_slice())
    }

    /// The first move of the unconstrained minimiser as an affine law `u = K θ + k`:
    /// `(K` row-major m × nθ`, k)`. It is the controller's law (before clipping to the
    /// u bounds, which an unconstrained QP does not have) when [`Baked::unconstrained`].
    pub fn gain(&self) -> (Vec<f64>, Vec<f64>) {
        let (m, nt) = (self.dims.nu, self.dims.ntheta);
        let zm = self.z0_m_matrix();
        let zc = self.real("z0_c").unwrap_or(&[]);
        let mut k = Vec::with_capacity(m * nt);
        for i in 0..m.min(zm.nrows()) {
            k.extend(zm.row(i).iter().copied());
        }
        (k, zc.iter().take(m).copied().collect())
    }

    /// `codegen.iteration_bound: certified`: the warm solve's cap C (the certified cold
    /// count), baked as `dims[DIM_ERR_BOUND] >> 1` (bit 0 stays the error-bound flag; 0
    /// means no restart, the dims of every controller without the key).
    pub fn set_warm_cap(&mut self, cap: usize) {
        if let Some(a) = self.indices.iter_mut().find(|a| a.name == "dims")
            && let Some(v) = a.values.get_mut(f64k::DIM_ERR_BOUND)
        {
            *v = (*v & 1) | (cap.min(self.max_iter) << 1);
        }
    }

    /// The warm cap of [`Baked::set_warm_cap`] (0 without one).
    pub fn warm_cap(&self) -> usize {
        self.index("dims")
            .and_then(|d| d.get(f64k::DIM_ERR_BOUND))
            .map_or(0, |v| v >> 1)
    }

    /// The index array of `Data` with this name.
    pub fn index(&self, name: &str) -> Option<&[usize]> {
        self.indices
            .iter()
            .find(|a| a.name == name)
            .map(|a| a.values.as_slice())
    }

    /// z0_m unpacked onto θ: nz × nθ. The input rows of an f32 controller are stored as
    /// heads with their tails in `z0_lo` (`f32_head`): here head + tail, the map itself.
    pub fn z0_m_matrix(&self) -> DMatrix<f64> {
        let (nz, m) = (self.dims.nz, self.dims.nu);
        let vals = self.real("z0_m").unwrap_or(&[]);
        let lo = self.real("z0_lo").unwrap_or(&[]);
        let tail = |q: usize, i: usize| {
            if lo.len() > 1 && i < m {
                lo.get((q + 1) * m + i).copied().unwrap_or(0.0)
            } else {
                0.0
            }
        };
        self.unpack(nz, |q, i| {
            vals.get(q * nz + i).copied().unwrap_or(0.0) + tail(q, i)
        })
    }

    /// A map stored on the column pairs `cols` (`Data::cols`) as a `rows` × nθ matrix
    /// on θ: column q, which multiplies θ_a - θ_b, adds to column a and subtracts from
    /// column b. `val(q, i)` is entry i of stored column q.
    fn unpack(&self, rows: usize, val: impl Fn(usize, usize) -> f64) -> DMatrix<f64> {
        let nt = self.dims.ntheta;
        let mut out = DMatrix::zeros(rows, nt);
        let cols = self.index("cols").unwrap_or(&[]);
        for (q, pair) in cols.chunks(2).enumerate() {
            let (a, b) = match pair {
                [a, b] => (*a, *b),
                _ => continue,
            };
            for i in 0..rows {
                let v = val(q, i);
                if a < nt {
                    out[(i, a)] += v;
                }
                if b < nt {
                    out[(i, b)] -= v;
                }
            }
        }
        out
    }

    /// The least-distance rows D unpacked from the primary rows: nrow × nz.
    pub fn d_matrix(&self) -> DMatrix<f64> {
        let (nrow, nz) = (self.dims.nrow, self.dims.nz);
        let npr = self.index("prim_len").map_or(0, |v| v.len());
        let map = self.index("row_map").unwrap_or(&[]);
        let vals = self.real("d_prim").unwrap_or(&[]);
        DMatrix::from_fn(nrow, nz, |j, c| {
            let rm = map.get(j).copied().unwrap_or(0);
            let v = vals.get(c * npr + rm / 2).copied().unwrap_or(0.0);
            if rm % 2 == 1 { -v } else { v }
        })
    }

    /// The parametric part of d unpacked onto θ: nrow × nθ.
    pub fn d_m_matrix(&self) -> DMatrix<f64> {
        let nrow = self.dims.nrow;
        let npr = self.index("prim_len").map_or(0, |v| v.len());
        let map = self.index("row_map").unwrap_or(&[]);
        let vals = self.real("d_m").unwrap_or(&[]);
        self.unpack(nrow, |q, j| {
            let rm = map.get(j).copied().unwrap_or(0);
            let v = vals.get(q * npr + rm / 2).copied().unwrap_or(0.0);
            if rm % 2 == 1 { -v } else { v }
        })
    }
}

/// T = U⁻ᵀ for the "reversed" Cholesky factorisation H = U Uᵀ (U upper triangular):
/// lower triangular with Tᵀ H T = I. With J the reversal, J H J = L̃ L̃ᵀ gives
/// U = J L̃ J, so T = J L̃⁻ᵀ J.
fn reversed_inverse_factor(h: &DMatrix<f64>) -> Option<DMatrix<f64>> {
    let nz = h.nrows();
    let rev = DMatrix::from_fn(nz, nz, |i, j| h[(nz - 1 - i, nz - 1 - j)]);
    let l = rev.cholesky()?.l();
    let linv = l.solve_lower_triangular(&DMatrix::identity(nz, nz))?;
    let lt_inv = linv.transpose();
    Some(DMatrix::from_fn(nz, nz, |i, j| {
        if j <= i {
            lt_inv[(nz - 1 - i, nz - 1 - j)]
        } else {
            0.0
        }
    }))
}

/// The baked structure: primary rows, row map, nonzero extents and θ columns.
struct Structure {
    /// Row index (into D) of each primary row, in primary order.
    prims: Vec<usize>,
    row_map: Vec<usize>,
    col_cnt: Vec<usize>,
    prim_len: Vec<usize>,
    /// The θ̃ columns that are not zero in d_m (primary rows) or in z0_m.
    cols: Vec<usize>,
}

/// The bits of a value with both zeros alike.
fn key_bits(v: f64) -> u64 {
    if v == 0.0 { 0 } else { v.to_bits() }
}

fn structure(
    d_rows: &DMatrix<f64>,
    d_m: &DMatrix<f64>,
    z0_m: &DMatrix<f64>,
    extra: Option<&DMatrix<f64>>,
) -> Structure {
    use std::collections::HashMap;
    let (nrow, nz, nt) = (d_rows.nrows(), d_rows.ncols(), d_m.ncols());
    // Rows whose D and d_m rows (and `extra` rows: the small footprint's own θ map) are
    // exactly the same or exactly negated share a primary.
    let key = |j: usize, sign: f64| -> Vec<u64> {
        let own: &[f64] = &[];
        let ex = extra.map(|e| e.row(j).iter().copied().collect::<Vec<f64>>());
        d_rows
            .row(j)
            .iter()
            .chain(d_m.row(j).iter())
            .chain(ex.as_deref().unwrap_or(own).iter())
            .map(|v| key_bits(sign * v))
            .collect()
    };
    let mut seen: HashMap<Vec<u64>, usize> = HashMap::new();
    let mut first: Vec<usize> = Vec::new();
    let mut map: Vec<(usize, usize)> = Vec::with_capacity(nrow);
    for j in 0..nrow {
        if let Some(&p) = seen.get(&key(j, 1.0)) {
            map.push((p, 0));
        } else if let Some(&p) = seen.get(&key(j, -1.0)) {
            map.push((p, 1));
        } else {
            let p = first.len();
            first.push(j);
            seen.insert(key(j, 1.0), p);
            map.push((p, 0));
        }
    }
    let len_of = |r: usize| -> usize {
        (0..nz)
            .rev()
            .find(|&c| d_rows[(r, c)] != 0.0)
            .map_or(0, |c| c + 1)
    };
    // Primaries by decreasing extent (stable), so that column c's nonzeros are a prefix.
    let mut order: Vec<usize> = (0..first.len()).collect();
    order.sort_by_key(|&p| std::cmp::Reverse(len_of(first[p])));
    let mut pos = vec![0usize; first.len()];
    for (new, &old) in order.iter().enumerate() {
        pos[old] = new;
    }
    let prims: Vec<usize> = order.iter().map(|&p| first[p]).collect();
    let prim_len: Vec<usize> = prims.iter().map(|&r| len_of(r)).collect();
    let col_cnt = (0..nz)
        .map(|c| prim_len.iter().filter(|&&l| l > c).count())
        .collect();
    let row_map = map.iter().map(|&(p, s)| 2 * pos[p] + s).collect();
    let cols: Vec<usize> = (0..nt)
        .filter(|&q| {
            prims.iter().any(|&r| d_m[(r, q)] != 0.0) || z0_m.column(q).iter().any(|&v| v != 0.0)
        })
        .collect();
    Structure {
        cols: if cols.is_empty() { vec![0] } else { cols },
        prims,
        row_map,
        col_cnt,
        prim_len,
    }
}

fn row_major(m: &DMatrix<f64>) -> Vec<f64> {
    let mut v = Vec::with_capacity(m.nrows() * m.ncols());
    for i in 0..m.nrows() {
        v.extend(m.row(i).iter().copied());
    }
    v
}

/// Singular values at most this times the largest one make the equality block rank
/// deficient: a few hundred ε, far below any genuine equality (the terminal equality of
/// a weakly controllable plant, the hardest seen, has ratios near 1e-7), far above the
/// rounding of a structurally dependent row (~ε).
const EQ_RANK_TOL: f64 = 1e-13;

/// Replaces the equality rows `0..neq` of the least-distance form by an equivalent
/// orthonormal block, computed offline by an SVD: with `D_eq = U Σ Vᵀ` (rank r by
/// [`EQ_RANK_TOL`]), `D_eq v = d_eq` is `V_rᵀ v = Σ_r⁻¹ U_rᵀ d_eq` plus the consistency
/// conditions `0 = U_iᵀ d_eq` (i >= r). The first r rows become `V_iᵀ` (unit, mutually
/// orthogonal), the others exact zero rows whose rhs the kernel checks for consistency.
/// Without this the kernel's pivot test (squared distance <= `EPS_ZERO`) declared the
/// rows of a nearly dependent but genuine equality block (σ_min/σ_max ~ 1e-6)
/// dependent and the QP infeasible. Returns σ_max/σ_r (1 without equalities).
fn orthonormal_equalities(
    d_rows: &mut DMatrix<f64>,
    d_c: &mut DVector<f64>,
    d_m: &mut DMatrix<f64>,
    neq: usize,
) -> f64 {
    if neq == 0 {
        return 1.0;
    }
    let nz = d_rows.ncols();
    // Zero columns pad the block to at least neq columns, so that U is square.
    let wide = nz.max(neq);
    let mut block = DMatrix::zeros(neq, wide);
    block
        .view_mut((0, 0), (neq, nz))
        .copy_from(&d_rows.view((0, 0), (neq, nz)));
    // The SVD of the transpose (wide x neq, tall): its V is the square U of the block.
    let Some(t) = crate::analysis::svd(&block.transpose()) else {
        return f64::INFINITY;
    };
    let (u, sv) = (t.v, t.s);
    let smax = sv.iter().fold(0.0f64, |a, v| a.max(*v));
    let rank = sv.iter().filter(|&&x| x > EQ_RANK_TOL * smax).count();
    let dc_eq = d_c.rows(0, neq).into_owned();
    let dm_eq = d_m.rows(0, neq).into_owned();
    for row in 0..neq {
        // Row `row` of the new block from the `row`-th singular triplet (descending).
        let ui = u.column(row);
        let rhs_c = ui.dot(&dc_eq);
        let rhs_m = ui.transpose() * &dm_eq;
        if row < rank {
            let s = sv[row];
            for c in 0..nz {
                d_rows[(row, c)] = t.u[(c, row)];
            }
            d_c[row] = rhs_c / s;
            d_m.row_mut(row).copy_from(&(rhs_m / s));
        } else {
            d_rows.row_mut(row).fill(0.0);
            d_c[row] = rhs_c;
            d_m.row_mut(row).copy_from(&rhs_m);
        }
    }
    if rank == 0 {
        f64::INFINITY
    } else {
        smax / sv[rank - 1]
    }
}

/// `H⁻¹ B` by the Cholesky factor and two steps of iterative refinement whose residuals
/// `B - H X` are summed in double-double (error-free products by `mul_add` and
/// two-sums), so that the result is accurate to about ε relative, not ε·cond(H).
fn refined_solve(
    h: &DMatrix<f64>,
    chol: &nalgebra::linalg::Cholesky<f64, nalgebra::Dyn>,
    b: &DMatrix<f64>,
) -> DMatrix<f64> {
    let mut x = chol.solve(b);
    let (n, m) = b.shape();
    // -H split once into high and low halves (Veltkamp), so that each product's rounding
    // error comes from Dekker's exact two-product: the same value as `mul_add` gives,
    // without a call to `fma` per term on targets without the instruction.
    let (h_hi, h_lo) = split_matrix(&(-h));
    // Column j of the residual, summed over k in increasing order for every row i, with
    // k outermost so that H is read down its columns (nalgebra is column-major).
    let (mut hi, mut lo) = (vec![0.0f64; n], vec![0.0f64; n]);
    for _ in 0..2 {
        let mut r = DMatrix::zeros(n, m);
        for j in 0..m {
            hi.copy_from_slice(b.column(j).as_slice());
            lo.fill(0.0);
            for k in 0..n {
                let xk = x[(k, j)];
                let (xh, xl) = veltkamp(xk);
                let (ah, al) = (h_hi.column(k), h_lo.column(k));
                let terms = ah.as_slice().iter().zip(al.as_slice());
                for ((hi, lo), (&ah, &al)) in hi.iter_mut().zip(lo.iter_mut()).zip(terms) {
                    let p = (ah + al) * xk;
                    let p_err = ((ah * xh - p) + ah * xl + al * xh) + al * xl;
                    let s = *hi + p;
                    let bb = s - *hi;
                    let s_err = (*hi - (s - bb)) + (p - bb);
                    *hi = s;
                    *lo += s_err + p_err;
                }
            }
            for i in 0..n {
                r[(i, j)] = hi[i] + lo[i];
            }
        }
        x += chol.solve(&r);
    }
    x
}

/// Veltkamp's split of `a` into `hi + lo` with at most 26 significant bits each, so that
/// products of halves are exact (Dekker's two-product; exact unless a product under- or
/// overflows).
fn veltkamp(a: f64) -> (f64, f64) {
    let c = 134_217_729.0 * a; // 2^27 + 1
    let hi = c - (c - a);
    (hi, a - hi)
}

/// [`veltkamp`] of every entry.
fn split_matrix(a: &DMatrix<f64>) -> (DMatrix<f64>, DMatrix<f64>) {
    (a.map(|v| veltkamp(v).0), a.map(|v| veltkamp(v).1))
}

/// The kernel's `shift_map` (see `Data::shift_map`): per row, `2 t + keep`, where t is
/// the row of the same constraint (kind and component) one prediction stage earlier
/// (`nrow` for none: stage 0, or a target that would not lie below the row) and keep = 1
/// for the last stage of each kind and for every row without a stage (equalities,
/// terminal rows, slack bounds), which stay where they are.
fn shift_codes(qp: &ParametricQp) -> Vec<usize> {
    use crate::qp::RowKind;
    use std::collections::HashMap;
    let neq = qp.n_eq();
    let nrow = neq + qp.n_ineq();
    let keyed = |kind: &RowKind| -> Option<(u8, usize, usize)> {
        match *kind {
            RowKind::UMin { stage, i } => Some((0, i, stage)),
            RowKind::UMax { stage, i } => Some((1, i, stage)),
            RowKind::DuMin { stage, i } => Some((2, i, stage)),
            RowKind::DuMax { stage, i } => Some((3, i, stage)),
            RowKind::XMin { stage, i } => Some((4, i, stage)),
            RowKind::XMax { stage, i } => Some((5, i, stage)),
            RowKind::XPoly { stage, i } => Some((6, i, stage)),
            RowKind::YMin { stage, i } => Some((7, i, stage)),
            RowKind::YMax { stage, i } => Some((8, i, stage)),
            _ => None,
        }
    };
    let mut at: HashMap<(u8, usize, usize), usize> = HashMap::new();
    let mut last: HashMap<(u8, usize), usize> = HashMap::new();
    for (r, kind) in qp.rows.iter().enumerate() {
        if let Some((v, i, stage)) = keyed(kind) {
            at.insert((v, i, stage), neq + r);
            let e = last.entry((v, i)).or_insert(stage);
            *e = (*e).max(stage);
        }
    }
    let mut codes = vec![2 * nrow + 1; nrow];
    for (r, kind) in qp.rows.iter().enumerate() {
        let j = neq + r;
        let Some((v, i, stage)) = keyed(kind) else {
            continue;
        };
        let target = stage
            .checked_sub(1)
            .and_then(|s| at.get(&(v, i, s)).copied())
            .filter(|&t| t < j)
            .unwrap_or(nrow);
        let keep = usize::from(last.get(&(v, i)) == Some(&stage));
        codes[j] = 2 * target + keep;
    }
    codes
}

/// The number of trailing inequality rows that seed the kernel's cold start
/// (`Data::dims[DIM_NSEED]`): the slack bounds `s >= 0`, which `qp::build` appends after
/// every other row. 0 when the trailing rows are not all slack bounds (then nothing is
/// seeded, which is always correct, only slower).
fn seed_rows(qp: &ParametricQp) -> usize {
    use crate::qp::RowKind;
    let tail = qp
        .rows
        .iter()
        .rev()
        .take_while(|k| matches!(k, RowKind::SlackNonneg { .. }))
        .count();
    if tail == qp.nslack { tail } else { 0 }
}

/// The θ̃ coordinates of the baked maps: per θ̃ column, the pair `(a, b)` with
/// θ̃ = θ_a - θ_b (`b = nθ`: θ̃ = θ_a). The first `nxu` columns (x, u(k-1)) and the
/// window's stage 0 are plain; stage j >= 1 of the window (p entries per stage) is the
/// change r(j) - r(j-1). With M_j the map's columns on r(j),
/// `Σ_j M_j r(j) = S_0 r(0) + Σ_{j>=1} S_j (r(j) - r(j-1))` with the tail sums
/// `S_j = Σ_{i>=j} M_i` ([`window_tail_sums`]). Along a piecewise-constant reference
/// (set points, the common case) the changes are exactly 0 at all but the stages where
/// the reference steps, and the kernel skips those columns, so its affine maps cost
/// about the x, u(k-1) and r(0) columns instead of the whole window.
fn window_pairs(nxu: usize, p: usize, nt: usize) -> Vec<(usize, usize)> {
    (0..nt)
        .map(|q| {
            if p > 0 && q >= nxu + p && (nt - nxu).is_multiple_of(p) {
                (q, q - p)
            } else {
                (q, nt)
            }
        })
        .collect()
}

/// The map `m` (columns on θ) on θ̃ ([`window_pairs`]): column q becomes the sum of the
/// columns on θ_q and on the later stages of the same window entry, summed in
/// double-double from the last stage back, so that each tail sum is rounded once
/// instead of once per stage.
fn window_tail_sums(m: &DMatrix<f64>, pairs: &[(usize, usize)]) -> DMatrix<f64> {
    let nt = m.ncols();
    // next[q]: the column of the same window entry one stage later, if any.
    let mut next = vec![None; nt];
    for (q, &(a, b)) in pairs.iter().enumerate() {
        if b < nt && a == q {
            next[b] = Some(q);
        }
    }
    let mut out = m.clone();
    for i in 0..m.nrows() {
        // Stages from the last back: hi/lo carry the tail sum of each window entry.
        let mut hi = vec![0.0f64; nt];
        let mut lo = vec![0.0f64; nt];
        for q in (0..nt).rev() {
            let (th, tl) = match next[q] {
                Some(n) => (hi[n], lo[n]),
                None => (0.0, 0.0),
            };
            let x = m[(i, q)];
            let s = th + x;
            let bb = s - th;
            let err = (th - (s - bb)) + (x - bb);
            hi[q] = s;
            lo[q] = tl + err;
            out[(i, q)] = s + lo[q];
        }
    }
    out
}

/// The kernel's column pairs (`Data::cols`) of the θ̃ columns `cols`.
fn encode_pairs(cols: &[usize], pairs: &[(usize, usize)]) -> Vec<usize> {
    cols.iter()
        .flat_map(|&q| {
            let (a, b) = pairs.get(q).copied().unwrap_or((q, pairs.len()));
            [a, b]
        })
        .collect()
}

/// The kernel's `d_lo` (see `Data::d_lo`): per primary row p, the smallest `d_c_j` over
/// the rows j = +P_p and over the rows j = -P_p, and where there is none a stand-in, the
/// f32 kernel's THETA_MAX (1e15, finite in either scalar), that can only make the kernel
/// take its general path, never hide a row.
fn smallest_rhs(row_map: &[usize], d_c: &DVector<f64>, npr: usize) -> Vec<f64> {
    let mut lo = vec![f64::from(crate::kernel::f32k::THETA_MAX); 2 * npr];
    for (&rm, &c) in row_map.iter().zip(d_c.iter()) {
        if let Some(v) = lo.get_mut(rm) {
            *v = v.min(c);
        }
    }
    lo
}

/// Primary rows up to which the Gram matrix P Pᵀ is baked (npr² reals: 128 KB in f64
/// at the limit). Above it the kernel forms P v from P itself, which then costs about as
/// much as from the Gram matrix at a working set of a few dozen rows anyway.
pub const GRAM_MAX_PRIMARIES: usize = 128;

/// The relative accuracy an f32 controller guarantees when it reports solved (0): the
/// error bound of every solved step, max_i |u_i - u*_i| against the exact solution u* of
/// the QP at the same θ, is at most `ERROR_TOL_F32 · (1 + max_i |u_i|)`; a step whose
/// bound exceeds it reports [`status::ILL_CONDITIONED`] (1) instead. See the kernel's
/// `accuracy` for the bound and docs/FAULTS.md.
pub const ERROR_TOL_F32: f64 = 1e-3;

/// The largest f32 value (as f64) that is at most `v` (`v` itself when it is an f32 or
/// infinite): an upper bound rounded inward, so that a clipped f32 input never exceeds
/// the spec's bound.
pub fn f32_at_most(v: f64) -> f64 {
    if !v.is_finite() {
        return v;
    }
    let f = v as f32;
    let back = f64::from(f);
    if back <= v {
        back
    } else {
        f64::from(f.next_down())
    }
}

/// The coefficients `[e_z, e_t, t2, e_d, tol]` of the kernel's error estimate of a
/// solved step (see `accuracy` in kernel.rs), for the scalar's ε (`f32::EPSILON` or
/// `f64::EPSILON`, the spacing at 1, twice the unit roundoff). Rounding errors of a sum
/// of n terms are taken as they occur, about √n ε of the sum of the magnitudes (the
/// statistical model of Higham and Mary, 2019), not the worst case n ε:
///
/// * `e_z = ε √(ncol + 2)`: z0(θ) on an input, a sum of ncol + 1 products;
/// * `e_t = ε √(nz + 1) max_i Σ_j |T_ij|` over the input rows: `T v`, per max|v|;
/// * `t2 = max_i ‖T_i‖₂` over the input rows: how an error in v reaches u_i;
/// * `e_d = ε √(ncol + 2)`: d(θ) on a row;
/// * `tol` = [`ERROR_TOL_F32`] (f32) or 1e-8 (f64, where the estimate is not checked
///   online).
fn error_coefficients(
    m: usize,
    ncol: usize,
    t_mat: &DMatrix<f64>,
    scalar: crate::problem::Scalar,
) -> Vec<f64> {
    let (eps, tol) = match scalar {
        crate::problem::Scalar::F32 => (f64::from(f32::EPSILON), ERROR_TOL_F32),
        crate::problem::Scalar::F64 => (f64::EPSILON, 1e-8),
    };
    let nz = t_mat.nrows();
    let m = m.min(nz);
    let en = eps * (ncol as f64 + 2.0).sqrt();
    // e_z: f32 controllers sum z0's inputs compensated from the baked heads (12 bits)
    // and tails `z0_lo` (the kernel's `affine_z0_comp`): over n <= ncol + 1 terms the
    // error is at most ε/2 |z0| (the final rounding) + ((n + 1)² + 1) ε² S_z (the
    // errors' own sum and rounding) + (n + 3) 2⁻¹¹ ε S_z (the tails |lo| <= 2⁻¹² |v|:
    // their products' rounding, their sum's, the heads' S_z below the true one), and
    // |z0| <= S_z.
    let ez = match scalar {
        crate::problem::Scalar::F32 => {
            eps * (1.0 + (ncol as f64 + 4.0) * HEAD_TAIL)
                + ((ncol as f64 + 2.0).powi(2) + 1.0) * eps * eps
        }
        crate::problem::Scalar::F64 => en,
    };
    let t1 = (0..m)
        .map(|i| t_mat.row(i).iter().map(|v| v.abs()).sum::<f64>())
        .fold(0.0f64, f64::max);
    let t2 = (0..m).map(|i| t_mat.row(i).norm()).fold(0.0f64, f64::max);
    let out = vec![ez, eps * (nz as f64 + 1.0).sqrt() * t1, t2, en, tol];
    debug_assert_eq!(out.len(), f64k::ERR_LEN);
    out
}

/// 2⁻¹¹: a baked head's tail is at most 2⁻¹² of the entry ([`f32_head`]), twice that
/// for the rounding of the sums it enters.
const HEAD_TAIL: f64 = 1.0 / 2048.0;

/// The remainder of `v` after its rounding to f32, itself rounded to f32: `v` is then
/// `f32(v) + r` to about 2⁻⁴⁸ |v|.
fn f32_remainder(v: f64) -> f64 {
    f64::from((v - f64::from(v as f32)) as f32)
}

/// `Data::z0_lo`: for f32 controllers the remainders of z0's m input rows, of the
/// constant `c` (its first m entries: the rest after its rounding to f32) and then of
/// each column of `cm` (column-major, `stride` rows per column: the tail below its
/// 12-bit head, [`f32_head`]), with which the kernel sums z0's inputs compensated;
/// those input rows of `c` are then rounded to f32 and those of `cm` replaced by their
/// heads (what the controller stores), so that value + remainder is z0 in any engine.
/// For f64 a single 0, nothing rounded.
fn z0_remainders(
    c: &mut [f64],
    cm: &mut [f64],
    stride: usize,
    m: usize,
    f32_scalar: bool,
) -> Vec<f64> {
    if !f32_scalar || m == 0 || stride == 0 {
        return vec![0.0];
    }
    let split = |v: &mut f64| {
        let r = f32_remainder(*v);
        *v = f64::from(*v as f32);
        r
    };
    let mut out: Vec<f64> = c.iter_mut().take(m).map(split).collect();
    for col in cm.chunks_mut(stride) {
        out.extend(col.iter_mut().take(m).map(|v| {
            let (head, tail) = f32_head(*v);
            *v = head;
            tail
        }));
    }
    out
}

/// `v` as a head of at most 12 significant bits (half of f32's 24: its product with a
/// half-split f32 is exact, so the kernel's `affine_z0_comp` splits only θ̃ online)
/// and the rest rounded to f32: `v = head + tail` to about 2⁻³⁶ |v|, both f32 values.
/// The head by Veltkamp's split in f64 (2⁴¹ + 1: 53 − 41 = 12 bits), so that v − head
/// is exact.
fn f32_head(v: f64) -> (f64, f64) {
    const C: f64 = (1u64 << 41) as f64 + 1.0;
    let c = C * v;
    let head = c - (c - v);
    if !head.is_finite() || head as f32 as f64 != head {
        // Beyond f32's range (not a map the controller can use anyway): the plain split.
        let h = f64::from(v as f32);
        return (h, f32_remainder(v));
    }
    (head, f64::from((v - head) as f32))
}

/// Bakes the QP of `problem` (see the module documentation).
pub fn bake(qp: &ParametricQp, problem: &Problem) -> Result<Baked, BakeError> {
    let nz = qp.nz;
    let nt = qp.ntheta;
    let (neq, nc) = (qp.n_eq(), qp.n_ineq());
    let nrow = neq + nc;
    let shapes_ok = qp.h.shape() == (nz, nz)
        && qp.f0.len() == nz
        && qp.f.shape() == (nz, nt)
        && qp.g.ncols() == nz
        && qp.w.len() == nc
        && qp.e.shape() == (nc, nt)
        && qp.g_eq.ncols() == nz
        && qp.w_eq.len() == neq
        && qp.e_eq.shape() == (neq, nt)
        && qp.m <= nz
        && qp.n_state() + qp.m <= nt
        && [&qp.u_min, &qp.u_max, &qp.du_min, &qp.du_max]
            .iter()
            .all(|b| b.len() == qp.m);
    if !shapes_ok {
        return Err(BakeError::Dimension(format!(
            "nz {nz}, nθ {nt}, H {:?}, F {:?}, G {:?}, E {:?}, G_eq {:?}",
            qp.h.shape(),
            qp.f.shape(),
            qp.g.shape(),
            qp.e.shape(),
            qp.g_eq.shape()
        )));
    }
    let chol =
        qp.h.clone()
            .cholesky()
            .ok_or(BakeError::HessianNotPositiveDefinite)?;
    let eig = qp.h.clone().symmetric_eigenvalues();
    // A Cholesky factor can exist for a matrix whose computed smallest eigenvalue is
    // not positive (cond ~ 1/ε): that is infinitely ill-conditioned, not negative.
    let h_condition = if eig.min() > 0.0 {
        eig.max() / eig.min()
    } else {
        f64::INFINITY
    };
    let t_mat = reversed_inverse_factor(&qp.h).ok_or(BakeError::HessianNotPositiveDefinite)?;
    // z0 = -H⁻¹ [f0 F], refined with residuals in double-double: the baked maps then
    // carry a forward error near ε instead of ε·cond(H) (the online routine adds only
    // the rounding of z0_c + z0_m θ).
    let mut rhs = DMatrix::zeros(nz, nt + 1);
    rhs.set_column(0, &qp.f0);
    rhs.columns_mut(1, nt).copy_from(&qp.f);
    let z0_all = -refined_solve(&qp.h, &chol, &rhs);
    let z0_c: DVector<f64> = z0_all.column(0).into_owned();
    let z0_m: DMatrix<f64> = z0_all.columns(1, nt).into_owned();

    let mut g_all = DMatrix::zeros(nrow, nz);
    let mut w_all = DVector::zeros(nrow);
    let mut e_all = DMatrix::zeros(nrow, nt);
    for i in 0..neq {
        g_all.row_mut(i).copy_from(&qp.g_eq.row(i));
        w_all[i] = qp.w_eq[i];
        e_all.row_mut(i).copy_from(&qp.e_eq.row(i));
    }
    for i in 0..nc {
        g_all.row_mut(neq + i).copy_from(&qp.g.row(i));
        w_all[neq + i] = qp.w[i];
        e_all.row_mut(neq + i).copy_from(&qp.e.row(i));
    }
    let mut d_rows = &g_all * &t_mat;
    let mut d_c = &w_all - &g_all * &z0_c;
    let mut d_m = &e_all - &g_all * &z0_m;
    let small = problem.codegen.footprint == crate::problem::Footprint::Small && nrow > 0;
    // Small footprint: the rows' own rhs ŵ = w / |row| and θ map Ê = E / |row|, scaled
    // and orthonormalised as d_c and d_m are (d = ŵ + Ê θ - D y, y = T⁻¹ z0).
    let (mut w_hat, mut e_hat) = (w_all.clone(), e_all.clone());
    for i in 0..nrow {
        let nrm = d_rows.row(i).norm();
        if nrm > 0.0 {
            d_rows.row_mut(i).scale_mut(1.0 / nrm);
            d_c[i] /= nrm;
            d_m.row_mut(i).scale_mut(1.0 / nrm);
            if small {
                w_hat[i] /= nrm;
                e_hat.row_mut(i).scale_mut(1.0 / nrm);
            }
        }
    }
    if small {
        orthonormal_equalities(&mut d_rows.clone(), &mut w_hat, &mut e_hat, neq);
    }
    let eq_condition = orthonormal_equalities(&mut d_rows, &mut d_c, &mut d_m, neq);
    // The maps on θ̃ (the reference window as r(0) and its stage-to-stage changes).
    let pairs = window_pairs(qp.n_state() + qp.m, qp.p, nt);
    let d_m = window_tail_sums(&d_m, &pairs);
    let z0_m = window_tail_sums(&z0_m, &pairs);
    let e_hat = if small {
        window_tail_sums(&e_hat, &pairs)
    } else {
        e_hat
    };
    let st = structure(&d_rows, &d_m, &z0_m, small.then_some(&e_hat));
    let npr = st.prims.len();
    let max_iter = problem.codegen.max_iter;
    let dims = Dims {
        nx: qp.n,
        nd: qp.nd,
        nv: qp.nv,
        n_state: qp.n_state(),
        nu: qp.m,
        ny: qp.p,
        horizon: qp.horizon,
        nz,
        nc,
        neq,
        nrow,
        ntheta: nt,
        window: nt - qp.n_state() - qp.m,
    };
    let mut kdims = vec![0usize; f64k::DIMS_LEN];
    kdims[f64k::DIM_N] = qp.n_state();
    kdims[f64k::DIM_M] = qp.m;
    kdims[f64k::DIM_NZ] = nz;
    kdims[f64k::DIM_NEQ] = neq;
    kdims[f64k::DIM_NC] = nc;
    kdims[f64k::DIM_NTHETA] = nt;
    kdims[f64k::DIM_MAX_ITER] = max_iter;
    kdims[f64k::DIM_NPR] = npr;
    kdims[f64k::DIM_NCOL] = st.cols.len();
    let prim_nnz: usize = st.prim_len.iter().sum();
    let use_gram = npr <= GRAM_MAX_PRIMARIES;
    kdims[f64k::DIM_GRAM] = usize::from(use_gram);
    kdims[f64k::DIM_PRIM_NNZ] = prim_nnz;
    // The cold start's seed rows: the slack bounds, the last nslack inequality rows.
    kdims[f64k::DIM_NSEED] = seed_rows(qp);
    let f32_scalar = problem.codegen.scalar == crate::problem::Scalar::F32;
    // f32 and pre-stabilised controllers check every solved step against their error
    // estimate (see PRESTAB_PLAIN_LIMIT).
    kdims[f64k::DIM_ERR_BOUND] = usize::from(f32_scalar || qp.u_map.is_some());
    let err_c = error_coefficients(qp.m, st.cols.len(), &t_mat, problem.codegen.scalar);
    // Column-major packings of the primary rows and of the θ maps on their columns.
    let mut d_prim = Vec::with_capacity(nz * npr);
    for c in 0..nz {
        d_prim.extend(st.prims.iter().map(|&r| d_rows[(r, c)]));
    }
    // The Gram matrix of the primary rows (symmetric, so rows and columns alike).
    let gram = if use_gram {
        let mut g = vec![0.0; npr * npr];
        for a in 0..npr {
            for b in 0..=a {
                let s: f64 = (0..nz)
                    .map(|c| d_prim[c * npr + a] * d_prim[c * npr + b])
                    .sum();
                g[a * npr + b] = s;
                g[b * npr + a] = s;
            }
        }
        g
    } else {
        vec![0.0]
    };
    let mut d_m_cm = Vec::with_capacity(st.cols.len() * npr);
    for &q in &st.cols {
        d_m_cm.extend(st.prims.iter().map(|&r| d_m[(r, q)]));
    }
    let mut z0_m_cm = Vec::with_capacity(st.cols.len() * nz);
    for &q in &st.cols {
        z0_m_cm.extend(z0_m.column(q).iter().copied());
    }
    let mut z0_c_v: Vec<f64> = z0_c.iter().copied().collect();
    let z0_lo = z0_remainders(&mut z0_c_v, &mut z0_m_cm, nz, qp.m, f32_scalar);

    let arr = |name, doc, values: Vec<f64>| BakedArray { name, doc, values };
    let reals = vec![
        arr(
            "z0_c",
            "constant part of the unconstrained minimiser z0 = -H^-1 (f0 + F theta) (nz)",
            z0_c_v,
        ),
        arr(
            "z0_m",
            "parametric part of z0 on the columns cols (ncol x nz, column-major)",
            z0_m_cm,
        ),
        arr(
            "z0_lo",
            "f32: the remainders of z0's input rows, z0_c's rounding (m) then per column the tails below z0_m's 12-bit heads (ncol x m), for the compensated sum; f64: one 0",
            z0_lo,
        ),
        arr(
            "d_c",
            "constant part of the least-distance rhs d (neq + nc), unit-row scaled",
            d_c.iter().copied().collect(),
        ),
        arr(
            "d_lo",
            "per primary row: the smallest d_c over its + rows, then over its - rows (1e15 where none)",
            smallest_rhs(&st.row_map, &d_c, npr),
        ),
        arr(
            "d_m",
            "parametric part of d per primary row on the columns cols (ncol x npr, column-major)",
            d_m_cm,
        ),
        arr(
            "d_prim",
            "primary least-distance rows P of D = [G_eq; G] T, unit length (nz x npr, column-major)",
            d_prim,
        ),
        arr(
            "gram",
            "the Gram matrix P P^T of the primary rows (npr x npr) when dims[DIM_GRAM] = 1, else one 0",
            gram,
        ),
        arr(
            "t_mat",
            "T, lower triangular with T^T H T = I (nz x nz, row-major): z = z0 + T v",
            row_major(&t_mat),
        ),
        arr(
            "u_min",
            "input lower bounds (m), -inf where none",
            qp.u_min.iter().copied().collect(),
        ),
        arr(
            "u_max",
            "input upper bounds (m), +inf where none",
            qp.u_max.iter().copied().collect(),
        ),
        arr(
            "du_min",
            "input-move lower bounds (m), -inf where none",
            qp.du_min.iter().copied().collect(),
        ),
        arr(
            "du_max",
            "input-move upper bounds (m), +inf where none",
            qp.du_max.iter().copied().collect(),
        ),
        arr(
            "err_c",
            "coefficients of the error estimate of a solved step [e_z, e_t, t2, e_d, tol] (used when dims[DIM_ERR_BOUND] = 1)",
            err_c,
        ),
    ];
    let mut reals = reals;
    if f32_scalar {
        for a in reals.iter_mut() {
            match a.name {
                "u_max" | "du_max" => a.values.iter_mut().for_each(|v| *v = f32_at_most(*v)),
                "u_min" | "du_min" => a.values.iter_mut().for_each(|v| *v = -f32_at_most(-*v)),
                _ => {}
            }
        }
    }
    for a in &reals {
        let bound = matches!(a.name, "u_min" | "u_max" | "du_min" | "du_max");
        let bad = if bound {
            a.values.iter().any(|v| v.is_nan())
        } else {
            a.values.iter().any(|v| !v.is_finite())
        };
        if bad {
            return Err(BakeError::NonFinite(a.name));
        }
        // The kernel skips finiteness tests on its affine maps because no baked value
        // (and no accepted |θ_i|) exceeds THETA_MAX.
        if !bound && a.values.iter().any(|v| v.abs() > f64k::THETA_MAX) {
            return Err(BakeError::NonFinite(a.name));
        }
    }
    let ia = |name, doc, values: Vec<usize>| BakedIndexArray { name, doc, values };
    let indices = vec![
        ia(
            "dims",
            "[n, m, nz, neq, nc, ntheta, max_iter, npr, ncol, gram, prim_nnz, nseed]",
            kdims,
        ),
        ia(
            "row_map",
            "per row: 2 p + s, p its primary row, s = 1 when the row is -P_p",
            st.row_map.clone(),
        ),
        ia(
            "col_cnt",
            "per column of z: the primary rows 0..col_cnt that can be nonzero there",
            st.col_cnt.clone(),
        ),
        ia(
            "prim_len",
            "per primary row: its entries from this column on are zero",
            st.prim_len.clone(),
        ),
        ia(
            "cols",
            "per stored column q of z0_m and d_m: a, b with the column multiplying theta_a - theta_b (theta_ntheta = 0)",
            encode_pairs(&st.cols, &pairs),
        ),
        ia(
            "shift_map",
            "per row: 2 t + keep for the stage-shifted warm start (t the same constraint one stage earlier, nrow for none; keep = 1 at the last stage and for rows without a stage)",
            shift_codes(qp),
        ),
    ];
    let wa = |name, len, doc| WorkArray { name, len, doc };
    let work_indices = vec![
        wa("active", nz, "working-set rows by position"),
        wa(
            "flags",
            nrow,
            "per row: nonzero when in the working set (warm start)",
        ),
        wa(
            "nact",
            3,
            "size of the kept working-set factor, updates since it was built, indices checked",
        ),
        wa(
            "tcol",
            st.cols.len(),
            "scratch: the columns whose theta difference is not 0",
        ),
    ];
    let work_reals = vec![
        wa("z", nz, "solution of the last solve"),
        wa("z0", nz, "unconstrained minimiser z0(theta)"),
        wa("d", nrow, "least-distance rhs d(theta)"),
        wa("v", nz, "least-distance primal v"),
        wa("lam", nz, "working-set multipliers"),
        wa("lam_star", nz, "dual minimiser on the working set"),
        wa("dir", nz, "scratch direction"),
        wa("l", (nz + 1) * nz, "unit lower LDL^T factor, one spare row"),
        wa("dl", nz, "LDL^T diagonal"),
        wa("sp", npr, "per primary row: scratch products"),
        wa("th", nt + 1, "scratch: theta = (x, u(k-1), r), then a 0"),
        wa(
            "tval",
            st.cols.len(),
            "scratch: the theta differences of the columns in tcol",
        ),
    ];
    let mut baked = Baked {
        dims,
        indices,
        reals,
        work_indices,
        work_reals,
        max_iter,
        u_prev0: problem.simulation.u_prev.iter().copied().collect(),
        h_condition,
        eq_condition,
        basis_condition: qp.u_map.as_ref().map_or(1.0, |m| m.cond_plain),
        filter: bake_filter(problem)?,
    };
    if small {
        // y = T⁻¹ z0 = -Tᵀ (f0 + F θ) (H⁻¹ = T Tᵀ), on θ̃ like the other maps.
        let y_all = -(t_mat.transpose() * &rhs);
        let y_c: DVector<f64> = y_all.column(0).into_owned();
        let y_m = window_tail_sums(&y_all.columns(1, nt).into_owned(), &pairs);
        let parts = SmallParts {
            d_rows: &d_rows,
            w_hat: &w_hat,
            e_hat: &e_hat,
            z0_c: &z0_c,
            z0_m: &z0_m,
            y_c: &y_c,
            y_m: &y_m,
            t_mat: &t_mat,
            pairs: &pairs,
            st: &st,
        };
        to_small(&mut baked, &parts, problem.codegen.scalar)?;
    }
    if problem.codegen.iteration_bound == crate::problem::IterationBound::Certified {
        let cap = certified_warm_cap(&baked, problem)?;
        baked.set_warm_cap(cap);
    }
    Ok(baked)
}

/// The warm cap of `codegen.iteration_bound: certified`: the certified cold count
/// ([`crate::certify::certified_cold_count`]).
#[cfg(feature = "certify")]
fn certified_warm_cap(baked: &Baked, problem: &Problem) -> Result<usize, BakeError> {
    crate::certify::certified_cold_count(baked, problem)
}

/// Without the `certify` feature (`mpc!` and build scripts leave it out unless asked,
/// since the certifier is the largest part of the generator), the spec is rejected with
/// the feature to turn on.
#[cfg(not(feature = "certify"))]
fn certified_warm_cap(_baked: &Baked, _problem: &Problem) -> Result<usize, BakeError> {
    Err(BakeError::Certify(
        "iteration_bound: certified needs the certifier, and this build of mpc-codegen leaves it out (its `certify` feature is off)".into(),
        "turn the feature on: `features = [\"certify\"]` on the `mpc-macros` dependency for mpc!, or on `mpc-codegen` for a build script (the `mpc-gen` binary always has it); or remove codegen.iteration_bound".into(),
    ))
}

/// What [`to_small`] reads besides the fast tables.
struct SmallParts<'a> {
    d_rows: &'a DMatrix<f64>,
    w_hat: &'a DVector<f64>,
    e_hat: &'a DMatrix<f64>,
    z0_c: &'a DVector<f64>,
    z0_m: &'a DMatrix<f64>,
    y_c: &'a DVector<f64>,
    y_m: &'a DMatrix<f64>,
    t_mat: &'a DMatrix<f64>,
    pairs: &'a [(usize, usize)],
    st: &'a Structure,
}

/// Replaces the tables of a fast controller by those of a small-footprint one
/// (`codegen.footprint: small`; the layout is the kernel's `DIMS_LEN_SMALL`): what
/// a step cannot do without. Dropped: the Gram matrix P Pᵀ (npr² reals; the working-set
/// products are then row dot products), the zeros of P (packed by the rows' nonzero
/// extent: P's stored entries `prim_nnz` instead of nz·npr), the dense rhs map d_m
/// (ncol·npr: the rhs is recomputed each step as ŵ + Ê θ̃ - P y from the constraint rows'
/// own map Ê, nonzero on few columns, and y = T⁻¹ z0 = -Tᵀ(f0 + Fθ), nz·ncol), and T's
/// rows past the inputs (a step needs only z's first m entries). Same primary rows, row
/// map, shift map and warm start: the iterations are those of the fast controller up to
/// rounding.
fn to_small(
    baked: &mut Baked,
    sp: &SmallParts,
    scalar: crate::problem::Scalar,
) -> Result<(), BakeError> {
    let (m, nz, nt) = (baked.dims.nu, baked.dims.nz, baked.dims.ntheta);
    let st = sp.st;
    let npr = st.prims.len();
    let e_nonzero = |q: usize| st.prims.iter().any(|&r| sp.e_hat[(r, q)] != 0.0);
    let mut cols: Vec<usize> = (0..nt)
        .filter(|&q| {
            e_nonzero(q)
                || sp.y_m.column(q).iter().any(|&v| v != 0.0)
                || sp.z0_m.column(q).iter().take(m).any(|&v| v != 0.0)
        })
        .collect();
    if cols.is_empty() {
        cols.push(0);
    }
    let ncol = cols.len();
    let ncol_e = cols
        .iter()
        .rposition(|&q| e_nonzero(q))
        .map_or(0, |i| i + 1)
        // (At least one column, zero if need be: no array of a controller is empty.)
        .max(1);
    let mut z0_c: Vec<f64> = sp.z0_c.iter().take(m).copied().collect();
    z0_c.extend(sp.y_c.iter().copied());
    let mut z0_m = Vec::with_capacity(ncol * (m + nz));
    for &q in &cols {
        z0_m.extend(sp.z0_m.column(q).iter().take(m).copied());
        z0_m.extend(sp.y_m.column(q).iter().copied());
    }
    let mut d_m = Vec::with_capacity(ncol_e * npr);
    for &q in cols.iter().take(ncol_e) {
        d_m.extend(st.prims.iter().map(|&r| sp.e_hat[(r, q)]));
    }
    let mut d_prim = Vec::new();
    for c in 0..nz {
        let cnt = st.col_cnt.get(c).copied().unwrap_or(0);
        d_prim.extend(st.prims.iter().take(cnt).map(|&r| sp.d_rows[(r, c)]));
    }
    let mut t_rows = Vec::with_capacity(m * (m + 1) / 2);
    for i in 0..m {
        t_rows.extend((0..=i).map(|c| sp.t_mat[(i, c)]));
    }
    let mut err_c = error_coefficients(m, ncol, sp.t_mat, scalar);
    let eps = match scalar {
        crate::problem::Scalar::F32 => f64::from(f32::EPSILON),
        crate::problem::Scalar::F64 => f64::EPSILON,
    };
    err_c[3] = eps * ((ncol as f64 + 2.0).sqrt() + (nz as f64).sqrt());
    // √nz: the kernel bounds |s|_2 by min(Σ s_c, √nz max s_c) (see `accuracy_small`).
    err_c.push((nz as f64).sqrt());
    let d_lo = smallest_rhs(&st.row_map, sp.w_hat, npr);
    let z0_lo = z0_remainders(
        &mut z0_c,
        &mut z0_m,
        m + nz,
        m,
        scalar == crate::problem::Scalar::F32,
    );
    let docs = [
        (
            "z0_c",
            "small footprint: the input rows of z0's constant (m), then y_c of y = T^-1 z0 = -T^T (f0 + F theta) (nz)",
            z0_c,
        ),
        (
            "z0_m",
            "small footprint: per stored column (ncol, column-major), z0's input rows (m) then y_m (nz)",
            z0_m,
        ),
        (
            "z0_lo",
            "f32: the remainders of z0's input rows, z0_c's rounding (m) then per column the tails below z0_m's 12-bit heads (ncol x m), for the compensated sum; f64: one 0",
            z0_lo,
        ),
        (
            "d_c",
            "small footprint: the constraint rows' own rhs constant w^ (neq + nc), unit-row scaled",
            sp.w_hat.iter().copied().collect(),
        ),
        (
            "d_lo",
            "per primary row: the smallest w^ over its + rows, then over its - rows (1e15 where none)",
            d_lo,
        ),
        (
            "d_m",
            "small footprint: the rows' own theta map E^ per primary row on the columns cols[0..ncol_e] (ncol_e x npr, column-major)",
            d_m,
        ),
        (
            "d_prim",
            "small footprint: the primary rows P packed column by column, column c its first col_cnt[c] rows (prim_nnz)",
            d_prim,
        ),
        ("gram", "no Gram matrix (small footprint): one 0", vec![0.0]),
        (
            "t_mat",
            "small footprint: the input rows of T, row i its first i + 1 entries (m (m + 1) / 2)",
            t_rows,
        ),
        (
            "err_c",
            "coefficients of the error estimate of a solved step [e_z, e_t, t2, e_d, tol] (used when dims[DIM_ERR_BOUND] = 1)",
            err_c,
        ),
    ];
    for (name, doc, values) in docs {
        if values
            .iter()
            .any(|v| !v.is_finite() || v.abs() > f64k::THETA_MAX)
        {
            return Err(BakeError::NonFinite(name));
        }
        if let Some(a) = baked.reals.iter_mut().find(|a| a.name == name) {
            a.doc = doc;
            a.values = values;
        }
    }
    let encoded = encode_pairs(&cols, sp.pairs);
    for a in baked.indices.iter_mut() {
        match a.name {
            "dims" => {
                a.doc = "[n, m, nz, neq, nc, ntheta, max_iter, npr, ncol, gram, prim_nnz, nseed, err_bound, ncol_e] (small footprint)";
                a.values[f64k::DIM_NCOL] = ncol;
                a.values[f64k::DIM_GRAM] = 0;
                a.values.push(ncol_e);
                debug_assert_eq!(a.values.len(), f64k::DIMS_LEN_SMALL);
            }
            "cols" => a.values = encoded.clone(),
            _ => {}
        }
    }
    for w in baked
        .work_indices
        .iter_mut()
        .chain(baked.work_reals.iter_mut())
    {
        match w.name {
            "tcol" | "tval" => w.len = ncol,
            "z0" => {
                w.len = m + nz;
                w.doc = "z0's input rows, then y = T^-1 z0 (small footprint)";
            }
            _ => {}
        }
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::engine;
    use crate::kernel::{f32k, f64k};
    use crate::qp;
    use crate::qp::testutil::*;

    #[test]
    fn names_follow_the_kernel_declarations() {
        let mut pb = double_integrator(4);
        pb.constraints.u = Some(bounds(&[-1.0], &[1.0]));
        let b = bake(&qp::build(&pb).expect("qp"), &pb).expect("bake");
        let names = |v: Vec<&'static str>| v;
        assert_eq!(
            names(b.indices.iter().map(|a| a.name).collect()),
            f64k::DATA_INDEX_FIELDS.to_vec()
        );
        assert_eq!(
            names(b.reals.iter().map(|a| a.name).collect()),
            f64k::DATA_REAL_FIELDS.to_vec()
        );
        assert_eq!(
            names(b.work_indices.iter().map(|a| a.name).collect()),
            f64k::WORK_INDEX_FIELDS.to_vec()
        );
        assert_eq!(
            names(b.work_reals.iter().map(|a| a.name).collect()),
            f64k::WORK_REAL_FIELDS.to_vec()
        );
        assert_eq!(f32k::DATA_REAL_FIELDS, f64k::DATA_REAL_FIELDS);
        assert!(!b.unconstrained());
        assert_eq!(b.max_iter, 100);
    }

    #[test]
    fn shift_map_hands_each_row_to_the_stage_before() {
        // u and x boxes over N = 4: a row of stage s points to its kind's row at s - 1
        // (none at stage 0), and only the last stage of each kind is kept.
        let horizon = 4;
        let mut pb = double_integrator(horizon);
        pb.constraints.u = Some(bounds(&[-1.0], &[1.0]));
        pb.constraints.x = Some(bounds(&[-3.0, -1.0], &[3.0, 1.0]));
        let q = qp::build(&pb).expect("qp");
        let b = bake(&q, &pb).expect("bake");
        let codes = b.index("shift_map").expect("shift_map");
        let (neq, nrow) = (b.dims.neq, b.dims.nrow);
        assert_eq!(codes.len(), nrow);
        let mut shifted = 0;
        for (r, kind) in q.rows.iter().enumerate() {
            let j = neq + r;
            let (t, keep) = (codes[j] / 2, codes[j] % 2);
            let Some(stage) = kind.stage() else {
                assert_eq!((t, keep), (nrow, 1), "row {j} ({kind}) has no stage");
                continue;
            };
            let last = q
                .rows
                .iter()
                .filter(|k| std::mem::discriminant(*k) == std::mem::discriminant(kind))
                .filter_map(|k| k.stage())
                .max();
            assert_eq!(keep == 1, last == Some(stage), "row {j} ({kind})");
            if t == nrow {
                assert!(
                    !q.rows.iter().any(|k| {
                        std::mem::discriminant(k) == std::mem::discriminant(kind)
                            && k.stage().map(|s| s + 1) == Some(stage)
                            && k.to_string().split(' ').next() == kind.to_string().split(' ').next()
                    }),
                    "row {j} ({kind}) has a row one stage earlier but no target"
                );
            } else {
                shifted += 1;
                assert!(t < j);
                let to = q.rows[t - neq];
                assert_eq!(std::mem::discriminant(&to), std::mem::discriminant(kind));
                assert_eq!(to.stage().map(|s| s + 1), Some(stage), "{kind} -> {to}");
                // Same component: the texts differ only in the stage.
                assert_eq!(
                    to.to_string().replace(&format!("stage {}", stage - 1), ""),
                    kind.to_string().replace(&format!("stage {stage}"), ""),
                );
            }
        }
        assert!(shifted > 0);
    }

    #[test]
    fn status_values_match_the_engines() {
        assert_eq!(status::SOLVED, engine::status::SOLVED);
        assert_eq!(status::MAX_ITERATIONS, engine::status::MAX_ITERATIONS);
        assert_eq!(status::INFEASIBLE, engine::status::INFEASIBLE);
        assert_eq!(status::NON_FINITE, engine::status::NON_FINITE);
        assert_eq!(status::SOLVER_ERROR, engine::status::SOLVER_ERROR);
        assert_eq!(status::BAD_DIMENSION, engine::status::BAD_DIMENSION);
    }

    #[test]
    fn unconstrained_gain_is_the_qp_gain() {
        let mut rng = Rng::new(3);
        let pb = random_problem(&mut rng, 3, 2, 1, 5, true, true, true);
        let q = qp::build(&pb).expect("qp");
        let b = bake(&q, &pb).expect("bake");
        assert!(b.unconstrained());
        let (k, k0) = b.gain();
        let (gain, off) = q.unconstrained_gain().expect("gain");
        let kk = DMatrix::from_row_slice(b.dims.nu, b.dims.ntheta, &k);
        assert!((kk - gain).abs().max() <= 1e-10);
        assert!((DVector::from_column_slice(&k0) - off).abs().max() <= 1e-12);
    }

    #[test]
    fn window_changes_keep_the_maps() {
        // The maps stored on θ̃ (r(0), then r(j) - r(j-1)) unpack to the QP's maps on θ,
        // every change column pairs a window entry with the same entry one stage
        // earlier, and a window whose stages are equal makes every change exactly 0.
        let mut rng = Rng::new(21);
        let mut pb = random_problem(&mut rng, 3, 2, 2, 6, true, true, true);
        pb.constraints.u = Some(bounds(&[-1.0, -1.0], &[1.0, 1.0]));
        pb.constraints.y = Some(bounds(&[-4.0, -4.0], &[4.0, 4.0]));
        let q = qp::build(&pb).expect("qp");
        let b = bake(&q, &pb).expect("bake");
        let (nt, nxu, p) = (b.dims.ntheta, b.dims.n_state + b.dims.nu, b.dims.ny);
        let direct = -q.h.clone().cholesky().expect("H > 0").solve(&q.f);
        let scale = 1.0 + direct.abs().max();
        assert!((b.z0_m_matrix() - &direct).abs().max() <= 1e-12 * scale);
        // d_m on θ, row by row: (E - G z0_m) / |row of G T|.
        let t_mat = DMatrix::from_row_slice(b.dims.nz, b.dims.nz, b.real("t_mat").expect("t"));
        let d_m = b.d_m_matrix();
        for i in 0..q.n_ineq() {
            let nrm = (q.g.row(i) * &t_mat).norm();
            let row = (q.e.row(i) - q.g.row(i) * &direct) / nrm;
            let err = (d_m.row(q.n_eq() + i) - &row).abs().max();
            assert!(err <= 1e-11 * (1.0 + row.abs().max()), "row {i}: {err:e}");
        }
        let cols = b.index("cols").expect("cols");
        let mut changes = 0;
        for pair in cols.chunks(2) {
            let (a, c) = (pair[0], pair[1]);
            assert!(a < nt && c <= nt);
            if c < nt {
                changes += 1;
                assert!(a >= nxu + p && a - c == p, "pair ({a}, {c})");
            }
        }
        assert!(changes > 0, "a previewed window stores its changes");
        let mut window = rng.vector(p, 2.0);
        for _ in 0..pb.horizon {
            window = window.clone().insert_rows(window.len(), p, 0.0);
            let k = window.len() - p;
            for i in 0..p {
                window[k + i] = window[i];
            }
        }
        let theta = q.theta(
            &rng.vector(b.dims.nx, 1.0),
            &rng.vector(b.dims.nu, 1.0),
            &window,
        );
        for pair in cols.chunks(2).filter(|c| c[1] < nt) {
            assert_eq!(theta[pair[0]] - theta[pair[1]], 0.0);
        }
    }

    #[test]
    fn least_distance_form_is_exact() {
        // D v <= d with v = L'(z - z0) is the same set as G z <= w + E theta.
        let mut pb = double_integrator(5);
        pb.constraints.u = Some(bounds(&[-1.0], &[1.0]));
        pb.constraints.x = Some(bounds(&[-3.0, -1.0], &[3.0, 1.0]));
        let q = qp::build(&pb).expect("qp");
        let b = bake(&q, &pb).expect("bake");
        let (nz, nt, nrow) = (b.dims.nz, b.dims.ntheta, b.dims.nrow);
        let d_rows = b.d_matrix();
        let d_c = DVector::from_column_slice(b.real("d_c").expect("d_c"));
        let d_m = b.d_m_matrix();
        let lt_inv = DMatrix::from_row_slice(nz, nz, b.real("t_mat").expect("t"));
        let z0_c = DVector::from_column_slice(b.real("z0_c").expect("z0c"));
        let z0_m = b.z0_m_matrix();
        assert_eq!(d_rows.shape(), (nrow, nz));
        assert_eq!(d_m.shape(), (nrow, nt));
        // T is lower triangular, Tᵀ H T = I, and the box rows pair up.
        assert!((0..nz).all(|i| (i + 1..nz).all(|j| lt_inv[(i, j)] == 0.0)));
        assert!(
            (lt_inv.transpose() * &q.h * &lt_inv - DMatrix::identity(nz, nz))
                .abs()
                .max()
                <= 1e-9
        );
        assert!(b.dims.nrow > b.index("prim_len").map_or(0, |v| v.len()));
        let mut rng = Rng::new(8);
        for _ in 0..10 {
            let theta = rng.vector(nt, 2.0);
            let v = rng.vector(nz, 2.0);
            let z = &z0_c + &z0_m * &theta + &lt_inv * &v;
            let slack_qp = q.rhs(&theta) - &q.g * &z;
            let slack_ld = &d_c + &d_m * &theta - &d_rows * &v;
            for i in 0..nrow {
                let nrm = (q.g.row(i) * &lt_inv).norm();
                assert!(
                    (slack_qp[i] - nrm * slack_ld[i]).abs() <= 1e-9 * (1.0 + slack_qp[i].abs())
                );
            }
            // And the objective differs from ½‖v‖² by a θ-only constant: gradient check.
            let grad = &q.h * &z + q.linear_term(&theta);
            let lt = lt_inv.clone().try_inverse().expect("inv");
            let expect = lt.transpose() * &v; // T⁻ᵀ v
            assert!((grad - expect).abs().max() <= 1e-8);
        }
    }
}

#[cfg(test)]
mod footprint_tests {
    use super::*;
    use crate::engine::baked::BakedEngine;
    use crate::engine::reference::ReferenceEngine;
    use crate::problem::Footprint;
    use crate::qp;
    use crate::qp::testutil::*;

    /// A problem with input, move and state bounds, a previewed window and equality-free
    /// rows that pair up, baked fast and small.
    fn both() -> (ParametricQp, Problem, Baked, Baked) {
        let mut rng = Rng::new(5);
        let mut pb = random_problem(&mut rng, 3, 2, 2, 8, true, true, true);
        pb.constraints.u = Some(bounds(&[-1.0, -1.0], &[1.0, 1.0]));
        pb.constraints.du = Some(bounds(&[-0.5, -0.5], &[0.5, 0.5]));
        pb.constraints.y = Some(bounds(&[-4.0, -4.0], &[4.0, 4.0]));
        let q = qp::build(&pb).expect("qp");
        let fast = bake(&q, &pb).expect("bake fast");
        let mut ps = pb.clone();
        ps.codegen.footprint = Footprint::Small;
        let small = bake(&q, &ps).expect("bake small");
        (q, ps, fast, small)
    }

    fn len(b: &Baked, name: &str) -> usize {
        b.real(name).map_or(usize::MAX, <[f64]>::len)
    }

    #[test]
    fn small_drops_the_speed_tables_by_the_expected_amount() {
        let (_, _, fast, small) = both();
        assert_eq!(fast.footprint(), Footprint::Fast);
        assert_eq!(small.footprint(), Footprint::Small);
        let d = fast.dims;
        let (m, nz) = (d.nu, d.nz);
        let dims = small.index("dims").expect("dims");
        let (npr, ncol, nnz, ncol_e) = (
            dims[f64k::DIM_NPR],
            dims[f64k::DIM_NCOL],
            dims[f64k::DIM_PRIM_NNZ],
            dims[f64k::DIM_NCOL_E],
        );
        let fdims = fast.index("dims").expect("dims");
        // Same rows, same structure.
        assert_eq!(npr, fdims[f64k::DIM_NPR]);
        assert_eq!(small.index("row_map"), fast.index("row_map"));
        assert_eq!(small.index("shift_map"), fast.index("shift_map"));
        assert_eq!(
            nnz,
            fast.index("prim_len").expect("len").iter().sum::<usize>()
        );
        assert!(nnz < nz * npr, "P has zeros to drop");
        assert!(
            ncol_e < ncol,
            "the rows' own map has fewer columns than the rhs map"
        );
        // Every table at its small size.
        assert_eq!(len(&small, "gram"), 1);
        assert_eq!(len(&fast, "gram"), npr * npr);
        assert_eq!(len(&small, "d_prim"), nnz);
        assert_eq!(len(&fast, "d_prim"), nz * npr);
        assert_eq!(len(&small, "d_m"), ncol_e * npr);
        assert_eq!(len(&small, "t_mat"), m * (m + 1) / 2);
        assert_eq!(len(&fast, "t_mat"), nz * nz);
        assert_eq!(len(&small, "z0_m"), ncol * (m + nz));
        // The estimate's tables are the sum of the arrays, and small saves at least the
        // Gram matrix, P's zeros and T's rows past the inputs.
        let (ef, es) = (
            fast.target_estimate(crate::problem::Scalar::F32),
            small.target_estimate(crate::problem::Scalar::F32),
        );
        let saved = 4 * ((npr * npr - 1) + (nz * npr - nnz) + (nz * nz - m * (m + 1) / 2));
        assert_eq!(
            len(&small, "err_c"),
            len(&fast, "err_c") + 1,
            "small adds √nz"
        );
        let grown = 4
            * (len(&small, "z0_m")
                + len(&small, "d_m")
                + len(&small, "z0_c")
                + len(&small, "err_c"));
        let shrunk =
            4 * (len(&fast, "z0_m") + len(&fast, "d_m") + len(&fast, "z0_c") + len(&fast, "err_c"));
        // (Index arrays: the small dims hold ncol_e too; cols holds 2 ncol.)
        let idx = |b: &Baked| 4 * b.indices.iter().map(|a| a.values.len()).sum::<usize>();
        assert_eq!(
            idx(&small),
            idx(&fast) + 4 + 8 * ncol - 8 * fdims[f64k::DIM_NCOL]
        );
        assert_eq!(
            ef.tables + idx(&small) - idx(&fast) - es.tables,
            saved + shrunk - grown
        );
        assert!(es.flash < ef.flash);
    }

    #[test]
    fn small_recomputes_the_fast_rhs() {
        // d_j(θ) = ŵ_j ± (Ê θ̃ - P y)_p with y = T⁻¹ z0 reproduces the fast d_c + d_m θ̃,
        // and z0's input rows are the fast ones.
        let (q, _, fast, small) = both();
        let (m, nz, nt, nrow) = (fast.dims.nu, fast.dims.nz, fast.dims.ntheta, fast.dims.nrow);
        let mut rng = Rng::new(9);
        let t_full = DMatrix::from_row_slice(nz, nz, fast.real("t_mat").expect("t"));
        let d_fast = fast.d_matrix();
        let dm_fast = fast.d_m_matrix();
        let dc_fast = DVector::from_column_slice(fast.real("d_c").expect("d_c"));
        // Unpack the small tables onto θ.
        let sdims = small.index("dims").expect("dims");
        let (ncol, ncol_e) = (sdims[f64k::DIM_NCOL], sdims[f64k::DIM_NCOL_E]);
        let cols = small.index("cols").expect("cols");
        let zc = small.real("z0_c").expect("z0_c");
        let zm = small.real("z0_m").expect("z0_m");
        let em = small.real("d_m").expect("d_m");
        let w_hat = small.real("d_c").expect("d_c");
        let map = small.index("row_map").expect("map");
        let npr = sdims[f64k::DIM_NPR];
        for _ in 0..5 {
            let theta = rng.vector(nt, 2.0);
            let th = |a: usize| if a < nt { theta[a] } else { 0.0 };
            let mut zy: Vec<f64> = zc.to_vec();
            let mut e_sp = vec![0.0; npr];
            for qq in 0..ncol {
                let t = th(cols[2 * qq]) - th(cols[2 * qq + 1]);
                for (i, o) in zy.iter_mut().enumerate() {
                    *o += zm[qq * (m + nz) + i] * t;
                }
                if qq < ncol_e {
                    for (p, o) in e_sp.iter_mut().enumerate() {
                        *o += em[qq * npr + p] * t;
                    }
                }
            }
            let y = DVector::from_column_slice(&zy[m..]);
            let z0 = &t_full * &y;
            let z0_fast = DVector::from_column_slice(fast.real("z0_c").expect("z0_c"))
                + fast.z0_m_matrix() * &theta;
            for i in 0..m {
                assert!((zy[i] - z0_fast[i]).abs() <= 1e-9 * (1.0 + z0_fast[i].abs()));
                assert!((z0[i] - z0_fast[i]).abs() <= 1e-8 * (1.0 + z0_fast[i].abs()));
            }
            let d_f = &dc_fast + &dm_fast * &theta;
            let py = &d_fast * &y;
            for j in 0..nrow {
                let rm = map[j];
                let s = e_sp[rm / 2];
                let d_s = if rm % 2 == 1 {
                    w_hat[j] - s
                } else {
                    w_hat[j] + s
                } - py[j];
                assert!(
                    (d_s - d_f[j]).abs() <= 1e-8 * (1.0 + d_f[j].abs()),
                    "row {j}: small {d_s}, fast {}",
                    d_f[j]
                );
            }
        }
        let _ = q;
    }

    #[test]
    fn small_solves_as_the_reference_does() {
        let (q, ps, fast, small) = both();
        let mut ef = BakedEngine::new(&fast).theta_level();
        let mut es = BakedEngine::new(&small).theta_level();
        let mut reference = ReferenceEngine::new(q.clone()).expect("reference");
        let mut rng = Rng::new(17);
        let m = fast.dims.nu;
        let mut active = 0;
        for _ in 0..40 {
            let theta = q.theta(
                &rng.vector(fast.dims.nx, 3.0),
                &rng.vector(m, 1.0),
                &ps.reference_window(0),
            );
            let (a, b, r) = (ef.solve(&theta), es.solve(&theta), reference.solve(&theta));
            assert_eq!(a.status, b.status);
            if b.status != status::SOLVED {
                continue;
            }
            if b.iterations > 1 {
                active += 1;
            }
            for i in 0..m {
                let scale = 1.0 + r.z[i].abs();
                assert!(
                    (b.z[i] - r.z[i]).abs() <= 1e-6 * scale,
                    "u{i}: {} vs {}",
                    b.z[i],
                    r.z[i]
                );
                assert!((b.z[i] - a.z[i]).abs() <= 1e-9 * scale);
            }
            // solve leaves only the inputs of z in a small controller.
            assert!(b.z.iter().skip(m).all(|v| *v == 0.0));
        }
        assert!(
            active > 5,
            "the sample exercises the working set ({active})"
        );
    }
}
