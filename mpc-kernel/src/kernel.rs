// The explicit QP routine of every mpc-gen controller: a dual active-set method on the
// least-distance form of the parametric QP, with a square-root-free LDLᵀ factorisation
// of the working set's Gram matrix that is updated on every add and remove.
//
// This file is written once and used twice: it is compiled into the generator (module
// `mpc_codegen::kernel`) and emitted verbatim into every generated Rust controller. It is
// therefore self-contained: no `use`, no std, no allocation, no `unsafe`, no recursion,
// no indexing that can panic, every loop bounded by a size or by the iteration cap, and
// no float function beyond `+ - * /`, comparisons, `is_finite` and `is_sign_negative`
// (a sign-bit read). The includer defines,
// before `include!`:
//
//   type Real            f64 or f32
//   const EPS_ZERO: Real pivot threshold: a new working-set row whose squared distance to
//                        the span of the working set (rows are unit length) is at most
//                        this is linearly dependent
//   const EPS_FEAS: Real primal feasibility tolerance, relative to 1 + |d_i| + max|v|
//   const THETA_MAX: Real the largest |θ_i| accepted: the baker guarantees every baked
//                        value is at most THETA_MAX too, and nθ·THETA_MAX² overflows
//                        nothing, so the affine maps need no finiteness test
//
// The QP (see `mpc_codegen::qp`): min ½z'Hz + (f0 + Fθ)'z s.t. G z <= w + Eθ,
// G_eq z = w_eq + E_eq θ. Offline (bake): a lower triangular T with Tᵀ H T = I (the
// inverse transpose of the "reversed" Cholesky factor H = U Uᵀ, U upper triangular),
// z0(θ) = -H⁻¹(f0 + Fθ) = z0_c + z0_m θ, and with v = T⁻¹(z - z0) the QP becomes the
// least-distance problem
//
//   min ½‖v‖²  s.t.  D_i v = d_i (i < neq),  D_i v <= d_i (neq <= i < neq + nc)
//
// with D = [G_eq; G] T, every row scaled to unit length (rows that are exactly zero
// stay zero), and d(θ) = d_c + d_m θ scaled alike. Because T is lower triangular, a
// row of G that only involves the first inputs (a bound or a state row of an early
// stage) gives a row of D that is zero past those columns: `prim_len` records where
// each row ends, and the products skip the zeros. Rows that are the same up to sign
// (the two sides of every box bound) share one baked "primary" row of D and of d_m
// (`row_map`), so each is stored and multiplied once. The two θ maps are stored on
// θ̃, in which the reference window is r(0) and its stage-to-stage changes
// r(j) - r(j-1) (`cols`: each column multiplies a difference θ_a - θ_b); columns that
// are zero in both maps are left out, and online the columns whose θ̃ is exactly 0 are
// skipped, which along a piecewise-constant reference is every change but the steps.
// When the baker stored the Gram
// matrix P Pᵀ of the primary rows (`gram`, for up to a few hundred primaries), the
// working-set products D_a·D_b are looked up, and P v = -Σ λ_p (±P P_pᵀ) is summed over
// the k working-set columns of it whenever k·npr is below the nonzeros of P
// (`prim_nnz`). Online: the two affine maps
// (column by column, so that each sum keeps its order and the loops vectorise), the
// dual active-set iterations on D, and z = z0 + T v (`step` needs only the first m
// entries of z, and T lower triangular makes that an m × m product). A warm start from
// an empty working set (the common step: no constraint active) is settled from the
// rhs map alone: when no d_j is negative (`d_lo`: the smallest d_c per primary and
// sign) z0 is the optimum, and d is not even formed.
//
// Dual iterations (as DAQP, Arnström, Bemporad & Axehill 2022). The working set A holds
// every equality row (free multipliers) and some inequality rows; λ >= 0 on the latter.
// M_A = D_A D_Aᵀ = L_A Δ_A L_Aᵀ (unit lower L_A, diagonal Δ_A > 0). Each iteration:
//   1. λ* = the solution of M_A λ* = -d_A (the dual minimiser on A).
//   2. If some inequality λ*_i < 0: step λ towards λ* until the first such multiplier
//      reaches 0 (ratio test, lowest position on ties), remove that row (LDLᵀ downdate:
//      a rank-one update of the trailing block, Gill-Golub-Murray-Saunders C1).
//   3. Else λ = λ*, v = -D_Aᵀλ. If no inequality row outside A is violated by more than
//      EPS_FEAS (1 + |d_i| + max|v|), v is optimal (then refined in the primal on the
//      kept factor, `refine`: up to four passes that correct v in place, while each
//      halves the residual). The scan passes over a row with d_j > 0 and
//      d_j² > FAR_ROW |v|² (a unit row is violated by at most |v| - d_j < 0 there)
//      without forming its product P_p v, unless the Gram matrix gives all of them at
//      once. Else the
//      most violated row j (lowest index on ties) is added: append a row to L_A; if
//      its pivot is <= EPS_ZERO (D_j depends on D_A) follow the null-space direction
//      p (D_{A+j}ᵀ p = 0, p_j = 1) of the
//      dual, which decreases the dual objective linearly, until an inequality multiplier
//      of A reaches 0; remove that row and retry the add. If no multiplier blocks, the
//      dual is unbounded: the QP is infeasible.
// Equality rows are added first; one that depends on the earlier ones is consistent
// (then redundant, left out) or makes the QP infeasible.
// Numerical breakdown (only seen on (near-)infeasible, badly conditioned problems, where
// the multipliers grow without bound): a dependent add whose null-space direction is not
// a descent direction of the dual, a full working set (k = nz) whose pivot claims
// independence, or multipliers with ε·max|λ| > 0.01 (1 + max|v|) (their rounding then
// exceeds the violations being tested: a row could enter and leave at a zero step
// forever) stops with STATUS_SOLVER_ERROR instead of cycling to the cap.
// Iteration cap: STATUS_MAX_ITERATIONS with z = z0 + T v, v = -D_Aᵀλ of the current
// dual iterate (it satisfies the working-set rows but not necessarily the others); the
// step clips its first move to the input and move bounds.
//
// Warm start: unless `cold`, a solve starts from the final working set of the previous
// solve shifted by one prediction stage (`shift_flags`: the row of stage s hands over
// to the same constraint at stage s - 1, the last stage of each kind stays), with
// λ = 0; rows with negative multipliers then leave through step 2. M_A does not depend
// on θ, so when the shift leaves the set as it was (a constraint active over the whole
// horizon, or none active) the kept factor is reused as it is (`nact` holds its size);
// when the shift moved the set, the kept factor is updated (`shift_factor`: the rows
// the shift dropped leave by downdates, the rows it added enter by appends, O(k²) each
// instead of O(k³) for a new factor). Only without a usable kept factor (an equality
// row is dependent, the flags were reset, or REFRESH_UPDATES up/downdates have
// accumulated since the factor was last built) is the working set refactored from
// scratch from `flags` (rows added in index order, a row that is linearly dependent is
// dropped).
//
// Cold start: the equality rows and the seed rows, the last `dims[DIM_NSEED]` inequality
// rows, which the baker sets to the slack bounds s >= 0 of soft constraints (0 without
// soft constraints: the cold start is then the empty set). The exact penalty's linear
// term puts every slack of the unconstrained minimiser at -1/SLACK_QUAD_REL (far below
// 0), so from an empty set every slack bound would enter one iteration at a time before
// any real constraint is looked at: with 80 slacks that alone is 80 iterations. The seed
// rows are independent (bounds of distinct variables) and enter in one factorisation;
// a slack that is positive at the optimum leaves through step 2. A warm start whose
// kept set is empty (a fresh or reset controller) starts from the seed rows too.

/// Status: solved (the KKT conditions hold to the tolerances).
pub const STATUS_SOLVED: i32 = 0;
/// Status: solved, but the a-posteriori error bound (see [`Data::err_c`]) exceeds the
/// documented tolerance: the input is usable, its accuracy is not guaranteed.
pub const STATUS_INACCURATE: i32 = 1;
/// Status: the iteration cap was reached; the input is usable but not optimal.
pub const STATUS_MAX_ITERATIONS: i32 = 2;
/// Status: the QP is infeasible (the dual is unbounded).
pub const STATUS_INFEASIBLE: i32 = -1;
/// Status: an input (x, u(k-1) or the reference window) is not finite.
pub const STATUS_NON_FINITE: i32 = -2;
/// Status: a numerical failure (overflow in the affine maps or a non-finite solution).
pub const STATUS_SOLVER_ERROR: i32 = -3;
/// Status: a slice does not have the length the baked dimensions require.
pub const STATUS_BAD_DIMENSION: i32 = -4;

/// Position of n (number of states) in [`Data::dims`].
pub const DIM_N: usize = 0;
/// Position of m (number of inputs) in [`Data::dims`].
pub const DIM_M: usize = 1;
/// Position of nz (number of decision variables, u first) in [`Data::dims`].
pub const DIM_NZ: usize = 2;
/// Position of neq (number of equality rows) in [`Data::dims`].
pub const DIM_NEQ: usize = 3;
/// Position of nc (number of inequality rows) in [`Data::dims`].
pub const DIM_NC: usize = 4;
/// Position of nθ (parameter length n + m + window) in [`Data::dims`].
pub const DIM_NTHETA: usize = 5;
/// Position of the iteration cap used by [`step`] in [`Data::dims`].
pub const DIM_MAX_ITER: usize = 6;
/// Position of npr (number of distinct rows up to sign, "primary rows") in [`Data::dims`].
pub const DIM_NPR: usize = 7;
/// Position of ncol, the number of stored columns of the θ maps ([`Data::cols`]), in
/// [`Data::dims`].
pub const DIM_NCOL: usize = 8;
/// Position of the Gram flag in [`Data::dims`]: 1 when [`Data::gram`] holds P Pᵀ.
pub const DIM_GRAM: usize = 9;
/// Position of the number of stored entries of P (Σ `prim_len`) in [`Data::dims`].
pub const DIM_PRIM_NNZ: usize = 10;
/// Position of nseed in [`Data::dims`]: the last nseed inequality rows (the slack
/// bounds s >= 0 of soft constraints) seed every working set built without a warm
/// start (see [`step`]'s cold start in the comment at the top).
pub const DIM_NSEED: usize = 11;
/// Position of the error-bound flag in [`Data::dims`]: 1 when a solved step is checked
/// against the a-posteriori error bound of [`Data::err_c`] (f32 controllers), 0 when not.
pub const DIM_ERR_BOUND: usize = 12;
/// Length of [`Data::dims`].
pub const DIMS_LEN: usize = 13;
/// Length of [`Data::err_c`].
pub const ERR_LEN: usize = 5;
// @small {
/// Position of ncol_e in the dims of a small-footprint controller
/// (`codegen.footprint: small`): the stored columns `0..ncol_e` of [`Data::cols`] are
/// the ones on which the constraint rows' own θ map ([`Data::d_m`]) can be nonzero.
pub const DIM_NCOL_E: usize = 13;
/// Length of [`Data::dims`] of a small-footprint controller. Such a controller keeps only
/// what a step needs, and its tables mean (nrow, npr, ncol as in a fast one):
///
/// * `z0_c` (m + nz): the input rows of z0's constant, then y_c, with
///   y(θ) = T⁻¹ z0(θ) = -Tᵀ(f0 + Fθ) = y_c + y_m θ̃;
/// * `z0_m` (ncol × (m + nz), column-major): per stored column, z0's input rows then y_m;
/// * `d_c` (nrow): the constraint rhs's own constant ŵ ([w_eq; w], unit-row scaled),
///   `d_lo` from it, and `d_m` (ncol_e × npr): the rows' own θ map Ê ([E_eq; E] alike),
///   so that d_j(θ) = ŵ_j ± (Ê θ̃ - P y)_p: the rhs is recomputed each step from the
///   constraint rows instead of baked as a dense map;
/// * `d_prim` (prim_nnz): P packed column by column, column c holding its first
///   `col_cnt[c]` primary rows (the others are zero there);
/// * `gram`: a single 0 (no Gram matrix);
/// * `t_mat` (m (m + 1) / 2): the input rows of T, row i's first i + 1 entries;
/// * `Work::z0` (m + nz): z0's input rows, then y.
///
/// [`solve`] then leaves only the inputs (the first m entries) of z.
pub const DIMS_LEN_SMALL: usize = 14;
/// Length of [`Data::err_c`] of a small-footprint controller: [`ERR_LEN`] and √nz.
pub const ERR_LEN_SMALL: usize = 6;

/// True for the data of a small-footprint controller (its dims are longer).
#[inline(always)]
fn is_small(data: &Data) -> bool {
    data.dims.len() == DIMS_LEN_SMALL
}
// @small }

/// Updates of a kept factor after which the warm start refactors from scratch, so that
/// rounding in the up- and downdates cannot accumulate over a long closed loop.
pub const REFRESH_UPDATES: usize = 64;

/// Names of the index fields of [`Data`], in declaration order (they come first).
pub const DATA_INDEX_FIELDS: [&str; 6] =
    ["dims", "row_map", "col_cnt", "prim_len", "cols", "shift_map"];
/// Names of the real fields of [`Data`], in declaration order (after the index fields).
pub const DATA_REAL_FIELDS: [&str; 14] = [
    "z0_c", "z0_m", "z0_lo", "d_c", "d_lo", "d_m", "d_prim", "gram", "t_mat", "u_min",
    "u_max", "du_min", "du_max", "err_c",
];
/// Names of the index fields of [`Work`], in declaration order (they come first).
pub const WORK_INDEX_FIELDS: [&str; 4] = ["active", "flags", "nact", "tcol"];
/// Names of the real fields of [`Work`], in declaration order (after the index fields).
pub const WORK_REAL_FIELDS: [&str; 12] = [
    "z", "z0", "d", "v", "lam", "lam_star", "dir", "l", "dl", "sp", "th", "tval",
];

/// The offline (baked) data of one controller. With `nrow = neq + nc`, rows `0..neq`
/// are the equality rows and `neq..nrow` the inequality rows. Row j of D is
/// `±P_p` for the primary row `p = row_map[j] / 2` (minus when `row_map[j]` is odd),
/// and d_j(θ) = d_c_j ± (d_m θ)_p alike: the two sides of a bound share one row.
pub struct Data<'a> {
    /// `[n, m, nz, neq, nc, nθ, max_iter, npr, ncol, gram, prim_nnz, nseed]` (see the
    /// `DIM_*` constants).
    pub dims: &'a [usize],
    /// Per row (nrow): `2 p + s`, p its primary row, s = 1 when the row is `-P_p`.
    pub row_map: &'a [usize],
    /// Per column c of z (nz): the primary rows `0..col_cnt[c]` are the ones that can
    /// be nonzero in column c (primaries are sorted by decreasing `prim_len`).
    pub col_cnt: &'a [usize],
    /// Per primary row (npr): its entries at columns `>= prim_len[p]` are zero.
    pub prim_len: &'a [usize],
    /// The stored columns of both θ maps (2 ncol): column q multiplies θ̃_q = θ_a - θ_b
    /// with `a = cols[2q]`, `b = cols[2q + 1]` (θ_nθ = 0: b = nθ for a plain θ entry).
    /// The baker uses differences for the reference window, whose stages are often
    /// equal (see `mpc_codegen::bake`), and leaves out the columns that are zero in
    /// both maps; online only the columns with θ̃_q != 0 are multiplied.
    pub cols: &'a [usize],
    /// Per row (nrow): `2 t + keep` for the stage-shifted warm start. A row of the
    /// working set passes its place to row t, the same constraint one prediction stage
    /// earlier (t = nrow: none, as at stage 0; t < the row itself otherwise), and stays
    /// in the set too when keep = 1 (the last stage of its kind, and the rows without a
    /// stage: equalities, terminal rows, slack bounds).
    pub shift_map: &'a [usize],
    /// Constant part of the unconstrained minimiser z0(θ) = -H⁻¹(f0 + Fθ) (nz).
    pub z0_c: &'a [Real],
    /// Parametric part of z0 on the columns `cols`, column-major (ncol × nz).
    pub z0_m: &'a [Real],
    /// The remainders of z0's input rows, (ncol + 1) × m: at `0..m` those of `z0_c`'s
    /// first m entries (the baked value minus its rounding to `Real`, rounded), at
    /// `(q + 1) m..` those of column q of `z0_m`, whose input rows then hold heads of at
    /// most ⌈p/2⌉ significant bits (the baked value minus its head, rounded): with them
    /// the inputs of z0(θ) are summed compensated (`affine_z0_comp`). A single 0 when the
    /// baker left them out (f64 controllers: z0's inputs are then the plain sum, and
    /// `z0_m` holds the rounded values).
    pub z0_lo: &'a [Real],
    /// Constant part of the least-distance rhs d(θ) (nrow), rows scaled like D.
    pub d_c: &'a [Real],
    /// Per primary row p (2 npr): at `2p` the smallest `d_c_j` over the rows j = +P_p,
    /// at `2p + 1` over the rows j = -P_p; 1e15 where there is no such row. Rounded
    /// addition is monotone, so `min_j fl(d_c_j ± s) = fl(d_lo ± s)`: the smallest d_j of
    /// the rows of p without forming them.
    pub d_lo: &'a [Real],
    /// Parametric part of d per primary row on the columns `cols`, column-major
    /// (ncol × npr).
    pub d_m: &'a [Real],
    /// The primary rows P of D = [G_eq; G] T (each of unit length or zero), column-major
    /// (nz × npr).
    pub d_prim: &'a [Real],
    /// P Pᵀ (npr × npr, symmetric) when `dims[DIM_GRAM]` is 1, else a single 0.
    pub gram: &'a [Real],
    /// T, lower triangular with Tᵀ H T = I (nz × nz, row-major): z = z0 + T v.
    pub t_mat: &'a [Real],
    /// Input lower bounds (m), `-inf` where none.
    pub u_min: &'a [Real],
    /// Input upper bounds (m), `+inf` where none.
    pub u_max: &'a [Real],
    /// Input-move lower bounds (m), `-inf` where none.
    pub du_min: &'a [Real],
    /// Input-move upper bounds (m), `+inf` where none.
    pub du_max: &'a [Real],
    /// The coefficients of the error estimate of a solved step ([`ERR_LEN`]), used when
    /// `dims[DIM_ERR_BOUND]` is 1 (see `accuracy`): `[e_z, e_t, t2, e_d, tol]`.
    pub err_c: &'a [Real],
}

/// All mutable state of one controller (lengths in terms of [`Data::dims`]).
pub struct Work<'a> {
    /// Rows of the working set by position (nz).
    pub active: &'a mut [usize],
    /// Per row (nrow): nonzero when the row is in the working set; kept between solves
    /// as the warm start. All zeros is a cold start.
    pub flags: &'a mut [usize],
    /// `[k, updates, checked]`: the size of the working set whose factor `l`, `dl`,
    /// `active` hold, the up/downdates since it was last built from scratch, and 1 once
    /// the baked indices of `Data` were checked (3).
    pub nact: &'a mut [usize],
    /// Scratch (ncol): the columns q with θ̃_q != 0.
    pub tcol: &'a mut [usize],
    /// The solution z of the last solve (nz; `step` computes the first m entries only
    /// and leaves the others 0); zeros after an error.
    pub z: &'a mut [Real],
    /// The unconstrained minimiser z0(θ) (nz).
    pub z0: &'a mut [Real],
    /// The least-distance rhs d(θ) (nrow).
    pub d: &'a mut [Real],
    /// The least-distance primal v = -D_Aᵀλ (nz).
    pub v: &'a mut [Real],
    /// Multipliers of the working set by position (nz).
    pub lam: &'a mut [Real],
    /// The dual minimiser on the working set by position (nz).
    pub lam_star: &'a mut [Real],
    /// Scratch: null-space direction and downdate vector (nz).
    pub dir: &'a mut [Real],
    /// Unit lower factor L_A, row-major with row stride nz, one spare row ((nz + 1) × nz).
    pub l: &'a mut [Real],
    /// Diagonal Δ_A (nz).
    pub dl: &'a mut [Real],
    /// Scratch per primary row (npr): (d_m θ)_p, then P_p v.
    pub sp: &'a mut [Real],
    /// Scratch (nθ + 1): θ = (x, u_prev, r) in one array, then θ_nθ = 0.
    pub th: &'a mut [Real],
    /// Scratch (ncol): the values θ̃_q of the columns in `tcol`.
    pub tval: &'a mut [Real],
}

/// The validated dimensions.
#[derive(Clone, Copy)]
struct Dm {
    n: usize,
    m: usize,
    nz: usize,
    neq: usize,
    nrow: usize,
    ntheta: usize,
    max_iter: usize,
    npr: usize,
    gram: bool,
    prim_nnz: usize,
    /// The first seed row (`nrow - nseed`; nrow when there is none).
    seed_from: usize,
    /// Solved steps are checked against the error bound (`dims[DIM_ERR_BOUND]` & 1).
    err_bound: bool,
    /// z0's inputs are summed compensated from [`Data::z0_lo`] (its length is not 1).
    z0_lo: bool,
    /// `codegen.iteration_bound: certified`: the certified cold iteration count C
    /// (`dims[DIM_ERR_BOUND] >> 1`, 0 without the key). A warm [`step`] is capped at C
    /// and, when it reaches C unsolved, restarts cold (at most C + C iterations).
    warm_cap: usize,
}

#[inline(always)]
fn at(a: &[Real], i: usize) -> Real {
    match a.get(i) {
        Some(v) => *v,
        None => 0.0,
    }
}

#[inline(always)]
fn put(a: &mut [Real], i: usize, v: Real) {
    if let Some(p) = a.get_mut(i) {
        *p = v;
    }
}

#[inline(always)]
fn ati(a: &[usize], i: usize) -> usize {
    match a.get(i) {
        Some(v) => *v,
        None => 0,
    }
}

#[inline(always)]
fn puti(a: &mut [usize], i: usize, v: usize) {
    if let Some(p) = a.get_mut(i) {
        *p = v;
    }
}

#[inline(always)]
fn absr(x: Real) -> Real {
    if x < 0.0 { -x } else { x }
}

/// `min(v, hi)` then `max(., lo)`: lo when lo > hi (the reference engine's clamp).
#[inline(always)]
fn clampr(v: Real, lo: Real, hi: Real) -> Real {
    let a = if v > hi { hi } else { v };
    if a < lo { lo } else { a }
}

/// `a[from..from + len]` (empty when out of range).
#[inline(always)]
fn seg(a: &[Real], from: usize, len: usize) -> &[Real] {
    match a.get(from..from + len) {
        Some(s) => s,
        None => &[],
    }
}

fn all_finite(a: &[Real]) -> bool {
    a.iter().all(|v| v.is_finite())
}

fn fill(a: &mut [Real], v: Real) {
    for p in a.iter_mut() {
        *p = v;
    }
}

fn len_is(a: usize, rows: usize, cols: usize) -> bool {
    match rows.checked_mul(cols) {
        Some(p) => a == p,
        None => false,
    }
}

/// Checks every slice of `data` and `work` against `data.dims` (every call, O(1)), and
/// every baked index (once: `work.nact[2]` records that the indices were checked, and
/// zeroed work, as after a reset, checks them again). An index out of range could
/// not make the routine panic (every access is checked) but would make its answer
/// meaningless, so it is reported as a bad dimension; checking the indices on every
/// call cost a fifth of a step on mid-sized problems.
fn validate(data: &Data, work: &mut Work) -> Option<Dm> {
    // @small {
    if is_small(data) {
        return validate_small(data, work);
    }
    // @small }
    if data.dims.len() != DIMS_LEN {
        return None;
    }
    let n = ati(data.dims, DIM_N);
    let m = ati(data.dims, DIM_M);
    let nz = ati(data.dims, DIM_NZ);
    let neq = ati(data.dims, DIM_NEQ);
    let nc = ati(data.dims, DIM_NC);
    let ntheta = ati(data.dims, DIM_NTHETA);
    let max_iter = ati(data.dims, DIM_MAX_ITER);
    let npr = ati(data.dims, DIM_NPR);
    let ncol = ati(data.dims, DIM_NCOL);
    let gram = ati(data.dims, DIM_GRAM);
    let prim_nnz = ati(data.dims, DIM_PRIM_NNZ);
    let nseed = ati(data.dims, DIM_NSEED);
    let err_bound = ati(data.dims, DIM_ERR_BOUND);
    let nrow = neq.checked_add(nc)?;
    let nm = n.checked_add(m)?;
    let nz1 = nz.checked_add(1)?;
    let ok = nm <= ntheta
        && m <= nz
        && nseed <= nc
        && data.row_map.len() == nrow
        && data.col_cnt.len() == nz
        && data.prim_len.len() == npr
        && len_is(data.cols.len(), ncol, 2)
        && data.shift_map.len() == nrow
        && data.z0_c.len() == nz
        && len_is(data.z0_m.len(), ncol, nz)
        && (data.z0_lo.len() == 1 || len_is(data.z0_lo.len(), ncol.checked_add(1)?, m))
        && data.d_c.len() == nrow
        && len_is(data.d_lo.len(), npr, 2)
        && len_is(data.d_m.len(), ncol, npr)
        && len_is(data.d_prim.len(), nz, npr)
        && gram <= 1
        && (if gram == 1 {
            len_is(data.gram.len(), npr, npr)
        } else {
            data.gram.len() == 1
        })
        && len_is(data.t_mat.len(), nz, nz)
        && data.u_min.len() == m
        && data.u_max.len() == m
        && data.du_min.len() == m
        && data.du_max.len() == m
        && data.err_c.len() == ERR_LEN
        && err_bound >> 1 <= max_iter
        && work.active.len() == nz
        && work.flags.len() == nrow
        && work.nact.len() == 3
        && work.tcol.len() == ncol
        && Some(work.th.len()) == ntheta.checked_add(1)
        && work.tval.len() == ncol
        && work.z.len() == nz
        && work.z0.len() == nz
        && work.d.len() == nrow
        && work.v.len() == nz
        && work.lam.len() == nz
        && work.lam_star.len() == nz
        && work.dir.len() == nz
        && len_is(work.l.len(), nz1, nz)
        && work.dl.len() == nz
        && work.sp.len() == npr;
    if !ok {
        return None;
    }
    if ati(work.nact, 2) == 0 {
        let indices_ok = data.row_map.iter().all(|r| r / 2 < npr)
            && data.col_cnt.iter().all(|c| *c <= npr)
            && data.prim_len.iter().all(|c| *c <= nz)
            && col_pairs_ok(data.cols, ntheta)
            && data
                .shift_map
                .iter()
                .enumerate()
                .all(|(j, c)| c / 2 == nrow || c / 2 < j);
        if !indices_ok {
            return None;
        }
        puti(work.nact, 2, 1);
    }
    Some(Dm {
        n,
        m,
        nz,
        neq,
        nrow,
        ntheta,
        max_iter,
        npr,
        gram: gram == 1,
        prim_nnz,
        seed_from: nrow.saturating_sub(nseed),
        err_bound: (err_bound & 1) == 1,
        z0_lo: data.z0_lo.len() != 1,
        warm_cap: err_bound >> 1,
    })
}

// @small {
/// [`validate`] for a small-footprint controller ([`DIMS_LEN_SMALL`]): the same checks
/// on its table sizes, and the packed rows' count.
fn validate_small(data: &Data, work: &mut Work) -> Option<Dm> {
    let n = ati(data.dims, DIM_N);
    let m = ati(data.dims, DIM_M);
    let nz = ati(data.dims, DIM_NZ);
    let neq = ati(data.dims, DIM_NEQ);
    let nc = ati(data.dims, DIM_NC);
    let ntheta = ati(data.dims, DIM_NTHETA);
    let max_iter = ati(data.dims, DIM_MAX_ITER);
    let npr = ati(data.dims, DIM_NPR);
    let ncol = ati(data.dims, DIM_NCOL);
    let gram = ati(data.dims, DIM_GRAM);
    let prim_nnz = ati(data.dims, DIM_PRIM_NNZ);
    let nseed = ati(data.dims, DIM_NSEED);
    let err_bound = ati(data.dims, DIM_ERR_BOUND);
    let ncol_e = ati(data.dims, DIM_NCOL_E);
    let nrow = neq.checked_add(nc)?;
    let nm = n.checked_add(m)?;
    let nz1 = nz.checked_add(1)?;
    let mz = m.checked_add(nz)?;
    let tri = m.checked_mul(m.checked_add(1)?)? / 2;
    let ok = nm <= ntheta
        && m <= nz
        && nseed <= nc
        && ncol_e <= ncol
        && data.row_map.len() == nrow
        && data.col_cnt.len() == nz
        && data.prim_len.len() == npr
        && len_is(data.cols.len(), ncol, 2)
        && data.shift_map.len() == nrow
        && data.z0_c.len() == mz
        && len_is(data.z0_m.len(), ncol, mz)
        && (data.z0_lo.len() == 1 || len_is(data.z0_lo.len(), ncol.checked_add(1)?, m))
        && data.d_c.len() == nrow
        && len_is(data.d_lo.len(), npr, 2)
        && len_is(data.d_m.len(), ncol_e, npr)
        && data.d_prim.len() == prim_nnz
        && gram == 0
        && data.gram.len() == 1
        && data.t_mat.len() == tri
        && data.u_min.len() == m
        && data.u_max.len() == m
        && data.du_min.len() == m
        && data.du_max.len() == m
        && data.err_c.len() == ERR_LEN_SMALL
        && err_bound >> 1 <= max_iter
        && work.active.len() == nz
        && work.flags.len() == nrow
        && work.nact.len() == 3
        && work.tcol.len() == ncol
        && Some(work.th.len()) == ntheta.checked_add(1)
        && work.tval.len() == ncol
        && work.z.len() == nz
        && work.z0.len() == mz
        && work.d.len() == nrow
        && work.v.len() == nz
        && work.lam.len() == nz
        && work.lam_star.len() == nz
        && work.dir.len() == nz
        && len_is(work.l.len(), nz1, nz)
        && work.dl.len() == nz
        && work.sp.len() == npr;
    if !ok {
        return None;
    }
    if ati(work.nact, 2) == 0 {
        let mut packed = 0usize;
        for c in data.col_cnt.iter() {
            packed = packed.saturating_add(*c);
        }
        let indices_ok = data.row_map.iter().all(|r| r / 2 < npr)
            && data.col_cnt.iter().all(|c| *c <= npr)
            && data.prim_len.iter().all(|c| *c <= nz)
            && packed == prim_nnz
            && col_pairs_ok(data.cols, ntheta)
            && data
                .shift_map
                .iter()
                .enumerate()
                .all(|(j, c)| c / 2 == nrow || c / 2 < j);
        if !indices_ok {
            return None;
        }
        puti(work.nact, 2, 1);
    }
    Some(Dm {
        n,
        m,
        nz,
        neq,
        nrow,
        ntheta,
        max_iter,
        npr,
        gram: false,
        prim_nnz,
        seed_from: nrow.saturating_sub(nseed),
        err_bound: (err_bound & 1) == 1,
        z0_lo: data.z0_lo.len() != 1,
        warm_cap: err_bound >> 1,
    })
}

// @small }
/// True when every column pair names a θ entry (a < nθ) and θ_b (b <= nθ).
fn col_pairs_ok(cols: &[usize], ntheta: usize) -> bool {
    cols.chunks(2).all(|c| match c {
        [a, b] => *a < ntheta && *b <= ntheta,
        _ => false,
    })
}

/// [`copy_theta`]'s quick test: Σ θ_i² below this (a quarter of THETA_MAX²) proves every
/// |θ_i| below THETA_MAX (each rounded θ_i² is at most the rounded sum, and a quarter
/// leaves room for the rounding), with one product and one sum per entry instead of a
/// comparison; a NaN, an infinity or a large sum fails it.
const THETA_SQ_QUICK: Real = THETA_MAX * THETA_MAX * 0.25;

/// θ = (x, u_prev, r) into `th`, then `th[nθ] = 0`; true when every |θ_i| is at most
/// THETA_MAX (false for a NaN too). Tested by the sum of squares first (see
/// [`THETA_SQ_QUICK`]), entry by entry only when that fails: the same answer.
fn copy_theta(work: &mut Work, th: (&[Real], &[Real], &[Real])) -> bool {
    let (x, up, r) = th;
    let mut ss: Real = 0.0;
    let mut from = 0usize;
    for part in [x, up, r] {
        for (o, t) in work.th.iter_mut().skip(from).zip(part.iter()) {
            *o = *t;
            ss += *t * *t;
        }
        from += part.len();
    }
    put(work.th, from, 0.0);
    if ss < THETA_SQ_QUICK {
        return true;
    }
    [x, up, r]
        .iter()
        .all(|part| part.iter().all(|t| absr(*t) <= THETA_MAX))
}

/// The columns with θ̃_q = θ_a - θ_b != 0 (θ in `th`) into `tcol`, `tval`: along a
/// closed loop with a piecewise-constant reference most window differences are exactly
/// 0, and a column that multiplies 0 adds nothing to either map. Returns their number.
fn gather_cols(data: &Data, work: &mut Work) -> usize {
    let mut cnt = 0usize;
    for (q, pair) in data.cols.chunks_exact(2).enumerate() {
        let (a, b) = match pair {
            [a, b] => (*a, *b),
            _ => (0, 0),
        };
        let t = at(work.th, a) - at(work.th, b);
        if t != 0.0 {
            puti(work.tcol, cnt, q);
            put(work.tval, cnt, t);
            cnt += 1;
        }
    }
    cnt
}

/// The first `nout` entries of `z0 = z0_c + z0_m θ̃` over the `cnt` gathered columns
/// (the constant first, then the columns in order).
fn affine_z0(data: &Data, work: &mut Work, dm: Dm, cnt: usize, nout: usize) {
    // @small {
    if is_small(data) {
        affine_z0_small(data, work, dm, cnt);
        return;
    }
    // @small }
    let nz = dm.nz;
    for (o, c) in work.z0.iter_mut().zip(data.z0_c.iter()).take(nout) {
        *o = *c;
    }
    let from = if dm.z0_lo { nout.min(dm.m) } else { 0 };
    for g in 0..cnt {
        let t = at(work.tval, g);
        let mc = seg(data.z0_m, ati(work.tcol, g) * nz, nout);
        for (o, a) in work.z0.iter_mut().zip(mc.iter()).take(nout).skip(from) {
            *o += a * t;
        }
    }
    affine_z0_comp(data, work, dm, (cnt, from, nz));
}

/// Veltkamp's splitting constant 2^⌈p/2⌉ + 1 (p = 24 significant bits in f32, 53 in f64):
/// `c = SPLIT x, hi = c - (c - x), lo = x - hi` splits x into two halves of at most
/// ⌈p/2⌉ bits each, so that the product of two halves is exact.
const SPLIT: Real = ((1u64 << Real::MANTISSA_DIGITS.div_ceil(2)) + 1) as Real;

/// z0's first `n` inputs (already holding z0_c), compensated when the baker stored the
/// remainders [`Data::z0_lo`]: the baked input rows of `z0_m` are heads a of at most
/// ⌈p/2⌉ significant bits (the baker's split), so with θ̃_q = t split online into halves
/// by [`SPLIT`] each product a t is its rounded value p plus an exact error
/// `(a t_hi - p) + a t_lo` (Dekker's product with the head's own split baked), each sum
/// its rounded value plus an exact error (Knuth's two-sum); the errors, the tails' products
/// `lo t` (`z0_lo`: the rest of each entry, rounded) and `z0_lo`'s constant add up in
/// `work.z` (free until `z` is formed) and join z0 at the end. The inputs of z0 are then
/// accurate to about ε |z0| plus (n 2^-⌈p/2⌉ + (cnt ε)) ε S_z instead of cnt ε S_z
/// (`S_z` the size of the terms before they cancel: a stiff plant's gains on large
/// states), at about six times the flops of the m·cnt products. No fused
/// multiply-add: the C kernel is compiled `-ffp-contract=off`.
/// `stride` is the rows of z0_m per column.
fn affine_z0_comp(data: &Data, work: &mut Work, dm: Dm, (cnt, n, stride): (usize, usize, usize)) {
    if n == 0 {
        return;
    }
    let m = dm.m;
    for (e, l) in work.z.iter_mut().zip(data.z0_lo.iter()).take(n) {
        *e = *l;
    }
    for g in 0..cnt {
        let t = at(work.tval, g);
        let q = ati(work.tcol, g);
        let ct = SPLIT * t;
        let th = ct - (ct - t);
        let tl = t - th;
        let mc = seg(data.z0_m, q * stride, n);
        let lc = seg(data.z0_lo, (q + 1) * m, n);
        for ((s, e), (a, lo)) in work
            .z0
            .iter_mut()
            .zip(work.z.iter_mut())
            .zip(mc.iter().zip(lc.iter()))
        {
            let p = *a * t;
            let pe = (*a * th - p) + *a * tl;
            let x = *s + p;
            let bb = x - *s;
            let se = (*s - (x - bb)) + (p - bb);
            *s = x;
            *e += (se + pe) + *lo * t;
        }
    }
    for (s, e) in work.z0.iter_mut().zip(work.z.iter()).take(n) {
        *s += *e;
    }
}

// @small {
/// [`affine_z0`] of a small-footprint controller: z0's input rows and y = T⁻¹ z0, all
/// m + nz of them (y enters the rhs), in the same order of operations.
fn affine_z0_small(data: &Data, work: &mut Work, dm: Dm, cnt: usize) {
    let mz = dm.m + dm.nz;
    for (o, c) in work.z0.iter_mut().zip(data.z0_c.iter()) {
        *o = *c;
    }
    let from = if dm.z0_lo { dm.m } else { 0 };
    for g in 0..cnt {
        let t = at(work.tval, g);
        let mc = seg(data.z0_m, ati(work.tcol, g) * mz, mz);
        for (o, a) in work.z0.iter_mut().zip(mc.iter()).skip(from) {
            *o += a * t;
        }
    }
    affine_z0_comp(data, work, dm, (cnt, from, mz));
}

/// [`affine_d`] of a small-footprint controller: `sp = Ê θ̃ - P y` per primary row, the
/// rows' own θ map over the gathered columns below ncol_e (`tcol` is increasing), then
/// P y column by column over the packed rows.
fn affine_d_small(data: &Data, work: &mut Work, dm: Dm, cnt: usize) {
    let npr = dm.npr;
    let ncol_e = ati(data.dims, DIM_NCOL_E);
    fill(work.sp, 0.0);
    for g in 0..cnt {
        let q = ati(work.tcol, g);
        if q >= ncol_e {
            break;
        }
        let t = at(work.tval, g);
        let col = seg(data.d_m, q * npr, npr);
        for (o, a) in work.sp.iter_mut().zip(col.iter()) {
            *o += a * t;
        }
    }
    let mut off = 0usize;
    for c in 0..dm.nz {
        let yc = at(work.z0, dm.m + c);
        let cc = ati(data.col_cnt, c);
        let col = seg(data.d_prim, off, cc);
        for (o, a) in work.sp.iter_mut().zip(col.iter()) {
            *o -= a * yc;
        }
        off += cc;
    }
}

// @small }
/// `sp = d_m θ̃` per primary row over the `cnt` gathered columns, eight per pass over
/// `sp` (four, two, then one, for the rest: fewer loads and stores of `sp` per product);
/// each entry still sums its columns in order.
fn affine_d(data: &Data, work: &mut Work, dm: Dm, cnt: usize) {
    // @small {
    if is_small(data) {
        affine_d_small(data, work, dm, cnt);
        return;
    }
    // @small }
    let npr = dm.npr;
    fill(work.sp, 0.0);
    let col = |c: usize| seg(data.d_m, c * npr, npr);
    let mut g = 0usize;
    while g + 8 <= cnt {
        let t: [Real; 8] = [
            at(work.tval, g),
            at(work.tval, g + 1),
            at(work.tval, g + 2),
            at(work.tval, g + 3),
            at(work.tval, g + 4),
            at(work.tval, g + 5),
            at(work.tval, g + 6),
            at(work.tval, g + 7),
        ];
        let m = [
            col(ati(work.tcol, g)),
            col(ati(work.tcol, g + 1)),
            col(ati(work.tcol, g + 2)),
            col(ati(work.tcol, g + 3)),
            col(ati(work.tcol, g + 4)),
            col(ati(work.tcol, g + 5)),
            col(ati(work.tcol, g + 6)),
            col(ati(work.tcol, g + 7)),
        ];
        let [t0, t1, t2, t3, t4, t5, t6, t7] = t;
        let [m0, m1, m2, m3, m4, m5, m6, m7] = m;
        for ((((((((o, a), b), c), e), f), h), i), l) in work
            .sp
            .iter_mut()
            .zip(m0.iter())
            .zip(m1.iter())
            .zip(m2.iter())
            .zip(m3.iter())
            .zip(m4.iter())
            .zip(m5.iter())
            .zip(m6.iter())
            .zip(m7.iter())
        {
            *o = (((((((*o + a * t0) + b * t1) + c * t2) + e * t3) + f * t4) + h * t5) + i * t6)
                + l * t7;
        }
        g += 8;
    }
    if g + 4 <= cnt {
        let (t0, t1, t2, t3) = (
            at(work.tval, g),
            at(work.tval, g + 1),
            at(work.tval, g + 2),
            at(work.tval, g + 3),
        );
        let m0 = col(ati(work.tcol, g));
        let m1 = col(ati(work.tcol, g + 1));
        let m2 = col(ati(work.tcol, g + 2));
        let m3 = col(ati(work.tcol, g + 3));
        for ((((o, a), b), c), e) in work
            .sp
            .iter_mut()
            .zip(m0.iter())
            .zip(m1.iter())
            .zip(m2.iter())
            .zip(m3.iter())
        {
            *o = (((*o + a * t0) + b * t1) + c * t2) + e * t3;
        }
        g += 4;
    }
    if g + 2 <= cnt {
        let (t0, t1) = (at(work.tval, g), at(work.tval, g + 1));
        let m0 = col(ati(work.tcol, g));
        let m1 = col(ati(work.tcol, g + 1));
        for ((o, a), b) in work.sp.iter_mut().zip(m0.iter()).zip(m1.iter()) {
            *o = (*o + a * t0) + b * t1;
        }
        g += 2;
    }
    if g < cnt {
        let t0 = at(work.tval, g);
        let m0 = col(ati(work.tcol, g));
        for (o, a) in work.sp.iter_mut().zip(m0.iter()) {
            *o += a * t0;
        }
    }
}

/// `d_j = d_c_j ± sp_p` for every row j (p = its primary).
fn expand_d(data: &Data, work: &mut Work) {
    for ((o, c), rm) in work.d.iter_mut().zip(data.d_c.iter()).zip(data.row_map.iter()) {
        let t = at(work.sp, rm / 2);
        *o = if rm % 2 == 1 { *c - t } else { *c + t };
    }
}

/// The warm start from an empty working set (no equality rows, `nact[0] = 0`): with
/// v = 0 row j's violation is -d_j, so when no d_j is negative (the smallest per
/// primary row from `d_lo`, in one pass over `sp` without forming d) v = 0 is optimal
/// and the caller finishes as `iterate` does on this set (one iteration, z = z0 by
/// `z_of_z0`). When some d_j < 0, d is formed and the rows are tested as `iterate`
/// tests them. Returns false when a row is violated, with d formed, and the general
/// path takes over. `flags` is not read: the routine leaves no row flagged with
/// `nact[0] = 0`, and when no row is violated z0 is the optimum whatever a warm start
/// would say.
fn empty_set_optimal(data: &Data, work: &mut Work) -> Option<Real> {
    // (An OR of sign bits, not a running minimum or comparisons: no chain of dependent
    // selects, no flag transfer per entry. The sign bit is set for every value below 0,
    // and for -0 too, which only sends the step to the exact test below, whose answer
    // is then that of the quick one: no row is negative.)
    let mut negative = false;
    for (s, lo) in work.sp.iter().zip(data.d_lo.chunks_exact(2)) {
        if let [plus, minus] = lo {
            negative |= (*plus + *s).is_sign_negative() | (*minus - *s).is_sign_negative();
        }
    }
    let mut rho: Real = 0.0;
    if negative {
        expand_d(data, work);
        // (The test of `iterate` with v = 0; `worst` does not matter here.)
        if work.d.iter().any(|dj| -*dj > EPS_FEAS * (1.0 + absr(*dj))) {
            return None;
        }
        for dj in work.d.iter() {
            if -*dj > rho {
                rho = -*dj;
            }
        }
    }
    // A factor refresh of an empty set is no work; `build_working_set` would reset the
    // count, as here.
    if ati(work.nact, 1) >= REFRESH_UPDATES {
        puti(work.nact, 1, 0);
    }
    Some(rho)
}

/// `D_a · D_b` for rows a and b: the primary rows' dot product over their common
/// nonzero columns, with the rows' signs.
fn row_dot(data: &Data, dm: Dm, a: usize, b: usize) -> Real {
    // @small {
    if is_small(data) {
        return row_dot_small(data, a, b);
    }
    // @small }
    let npr = dm.npr;
    let ra = ati(data.row_map, a);
    let rb = ati(data.row_map, b);
    let (pa, pb) = (ra / 2, rb / 2);
    if dm.gram {
        let g = at(data.gram, pa * npr + pb);
        return if (ra + rb) % 2 == 1 { -g } else { g };
    }
    let la = ati(data.prim_len, pa);
    let lb = ati(data.prim_len, pb);
    let len = if la < lb { la } else { lb };
    let mut s: Real = 0.0;
    for c in 0..len {
        s += at(data.d_prim, c * npr + pa) * at(data.d_prim, c * npr + pb);
    }
    if (ra + rb) % 2 == 1 { -s } else { s }
}

// @small {
/// [`row_dot`] on the packed rows of a small-footprint controller (column c starts
/// after the `col_cnt` entries of the columns before it).
fn row_dot_small(data: &Data, a: usize, b: usize) -> Real {
    let ra = ati(data.row_map, a);
    let rb = ati(data.row_map, b);
    let (pa, pb) = (ra / 2, rb / 2);
    let la = ati(data.prim_len, pa);
    let lb = ati(data.prim_len, pb);
    let len = if la < lb { la } else { lb };
    let mut s: Real = 0.0;
    let mut off = 0usize;
    for c in 0..len {
        s += at(data.d_prim, off + pa) * at(data.d_prim, off + pb);
        off += ati(data.col_cnt, c);
    }
    if (ra + rb) % 2 == 1 { -s } else { s }
}

// @small }
/// Computes row `k` of L for appending row `j` to a working set of size `k`:
/// `L_A Δ_A r = D_A D_jᵀ`, stored as row k of `work.l`; returns the pivot
/// `δ = D_j D_jᵀ - rᵀ Δ_A r`.
fn new_row(data: &Data, work: &mut Work, dm: Dm, k: usize, j: usize) -> Real {
    let nz = dm.nz;
    let base = k * nz;
    for p in 0..k {
        let ap = ati(work.active, p);
        put(work.l, base + p, row_dot(data, dm, ap, j));
    }
    // Forward substitution column by column (axpy form, as in `ldl_solve_in_place`).
    for q in 0..k {
        let rq = at(work.l, base + q);
        for p in q + 1..k {
            let v = at(work.l, base + p) - at(work.l, p * nz + q) * rq;
            put(work.l, base + p, v);
        }
    }
    let mut delta = row_dot(data, dm, j, j);
    for p in 0..k {
        let u = at(work.l, base + p);
        let r = u / at(work.dl, p);
        put(work.l, base + p, r);
        delta -= u * r;
    }
    delta
}

/// The null-space direction of an add that was found dependent: `dir = -L_A⁻ᵀ r` with
/// r row k of L, so that `D_Aᵀ dir + D_jᵀ = 0`.
fn null_dir(work: &mut Work, dm: Dm, k: usize) {
    let nz = dm.nz;
    let base = k * nz;
    for p in 0..k {
        put(work.dir, p, -at(work.l, base + p));
    }
    // Backward substitution column by column over the contiguous rows of L.
    for q in (0..k).rev() {
        let dq = at(work.dir, q);
        let row = seg(work.l, q * nz, q);
        for (dp, lqp) in work.dir.iter_mut().zip(row.iter()) {
            *dp -= lqp * dq;
        }
    }
}

/// Appends row `j` (pivot `delta` already in row k of L) with multiplier `lam`.
fn append(work: &mut Work, k: usize, j: usize, delta: Real, lam: Real) {
    put(work.dl, k, delta);
    puti(work.active, k, j);
    put(work.lam, k, lam);
    puti(work.flags, j, 1);
}

/// Removes position `pos` from a working set of size `k` (k > pos): the trailing block
/// of the factor gets the rank-one update `+ δ_pos l l'` (l the column pos below the
/// diagonal), then row and column pos are deleted.
fn remove(work: &mut Work, dm: Dm, k: usize, pos: usize) {
    let nz = dm.nz;
    for r in pos + 1..k {
        put(work.dir, r, at(work.l, r * nz + pos));
    }
    let mut alpha = at(work.dl, pos);
    for j in pos + 1..k {
        let pj = at(work.dir, j);
        let dj = at(work.dl, j);
        let dnew = dj + alpha * pj * pj;
        let beta = pj * alpha / dnew;
        alpha = dj * alpha / dnew;
        put(work.dl, j, dnew);
        for r in j + 1..k {
            let w = at(work.dir, r) - pj * at(work.l, r * nz + j);
            put(work.dir, r, w);
            let lv = at(work.l, r * nz + j) + beta * w;
            put(work.l, r * nz + j, lv);
        }
    }
    let row_id = ati(work.active, pos);
    puti(work.flags, row_id, 0);
    for src in pos + 1..k {
        let dst = src - 1;
        for c in 0..dst {
            let from = if c < pos { c } else { c + 1 };
            let val = at(work.l, src * nz + from);
            put(work.l, dst * nz + c, val);
        }
        put(work.dl, dst, at(work.dl, src));
        puti(work.active, dst, ati(work.active, src));
        put(work.lam, dst, at(work.lam, src));
    }
}

/// `lam_star` = the solution of `L Δ Lᵀ λ = -d_A` on the first k positions.
fn ldl_solve(work: &mut Work, dm: Dm, k: usize) {
    for p in 0..k {
        put(work.lam_star, p, -at(work.d, ati(work.active, p)));
    }
    ldl_solve_in_place(work, dm, k);
}

/// Overwrites the first k entries of `lam_star` (the right-hand side) with the
/// solution of `L Δ Lᵀ x = lam_star`. Both substitutions go column by column of the
/// solved entries (axpy form), so that the updates of different entries are independent
/// instead of one chain of dependent additions per entry; the forward one subtracts
/// each entry's terms in the same order as a row-by-row substitution, the backward one
/// runs over the contiguous row q of L.
fn ldl_solve_in_place(work: &mut Work, dm: Dm, k: usize) {
    let nz = dm.nz;
    for q in 0..k {
        let yq = at(work.lam_star, q);
        for p in q + 1..k {
            put(
                work.lam_star,
                p,
                at(work.lam_star, p) - at(work.l, p * nz + q) * yq,
            );
        }
    }
    for p in 0..k {
        let y = at(work.lam_star, p) / at(work.dl, p);
        put(work.lam_star, p, y);
    }
    for q in (0..k).rev() {
        let xq = at(work.lam_star, q);
        let row = seg(work.l, q * nz, q);
        for (xp, lqp) in work.lam_star.iter_mut().zip(row.iter()) {
            *xp -= lqp * xq;
        }
    }
}

/// Iterative refinement at the optimal working set, in the primal: the residual
/// `res = D_A v - d_A` of the working-set rows is formed from v itself (not from `sp`,
/// which the Gram path sums from λ), `M_A δ = res` is solved with the kept factor, and
/// then λ += δ and v -= D_Aᵀ δ. Updating v by the small correction, instead of forming
/// -D_Aᵀλ again, matters when M_A is ill-conditioned: λ is then large and v = -D_Aᵀλ
/// cancels, so a v formed from λ carries an error of ε·|λ| that no refinement of λ
/// removes. At most `REFINE_PASSES` passes, each skipped when every |res_p| is at most
/// `EPS_FEAS / 100 · (1 + |d_p|)` (f64: 1e-12; residuals of well-conditioned problems
/// are ~1e-14), and stopped once a pass has not halved the largest residual: it is
/// then at the rounding floor of the products (in f32 it usually is after one pass),
/// and further passes would only move v by their own rounding. Returns the largest
/// residual of the v it leaves (or of the v before the last pass, when all ran).
///
/// `sp_is_pv`: `sp` holds P v by the direct product ([`prim_times_v`]), the same sums
/// in the same order as [`prim_row_v`], so the first pass reads them.
fn refine(data: &Data, work: &mut Work, dm: Dm, k: usize, sp_is_pv: bool) -> Real {
    let mut rmax: Real = 0.0;
    let mut prev: Real = 0.0;
    for pass in 0..REFINE_PASSES {
        let mut needed = false;
        rmax = 0.0;
        for p in 0..k {
            let j = ati(work.active, p);
            let rm = ati(data.row_map, j);
            let s = if pass == 0 && sp_is_pv {
                at(work.sp, rm / 2)
            } else {
                prim_row_v(data, work, dm, rm / 2)
            };
            let dv = if rm % 2 == 1 { -s } else { s };
            let dj = at(work.d, j);
            let res = dv - dj;
            put(work.lam_star, p, res);
            let a = absr(res);
            if a > rmax {
                rmax = a;
            }
            if a > EPS_FEAS * 0.01 * (1.0 + absr(dj)) {
                needed = true;
            }
        }
        if !needed || (pass > 0 && rmax + rmax > prev) {
            return rmax;
        }
        prev = rmax;
        ldl_solve_in_place(work, dm, k);
        for p in 0..k {
            put(work.lam, p, at(work.lam, p) + at(work.lam_star, p));
        }
        sub_rows(data, work, dm, k, true);
    }
    rmax
}

/// `P_pr · v`: the primary row's product with v over its nonzero columns, in column
/// order (the sum `prim_times_v`'s direct product forms for that row).
fn prim_row_v(data: &Data, work: &Work, dm: Dm, pr: usize) -> Real {
    let len = ati(data.prim_len, pr);
    let mut s: Real = 0.0;
    // @small {
    if is_small(data) {
        let mut off = 0usize;
        for (c, vc) in work.v.iter().enumerate().take(len) {
            s += at(data.d_prim, off + pr) * *vc;
            off += ati(data.col_cnt, c);
        }
        return s;
    }
    // @small }
    let npr = dm.npr;
    for (c, vc) in work.v.iter().enumerate().take(len) {
        s += at(data.d_prim, c * npr + pr) * *vc;
    }
    s
}

// @small {
/// [`sub_rows`] on the packed rows of a small-footprint controller.
fn sub_rows_small(data: &Data, work: &mut Work, k: usize, delta: bool) {
    for p in 0..k {
        let lp = if delta {
            at(work.lam_star, p)
        } else {
            at(work.lam, p)
        };
        let rm = ati(data.row_map, ati(work.active, p));
        let pr = rm / 2;
        let coef = if rm % 2 == 1 { lp } else { -lp };
        let len = ati(data.prim_len, pr);
        let mut off = 0usize;
        for (c, vi) in work.v.iter_mut().enumerate().take(len) {
            *vi += coef * at(data.d_prim, off + pr);
            off += ati(data.col_cnt, c);
        }
    }
}

/// [`primal_z`] of a small-footprint controller: T's input rows packed, and at most the
/// m inputs (the rows it keeps).
fn primal_z_small(data: &Data, work: &mut Work, dm: Dm, nout: usize) -> bool {
    let nout = if nout < dm.m { nout } else { dm.m };
    for (i, zi) in work.z.iter_mut().enumerate() {
        if i < nout {
            let tr = seg(data.t_mat, i * (i + 1) / 2, i + 1);
            let mut s: Real = 0.0;
            for (a, b) in tr.iter().zip(work.v.iter()) {
                s += a * b;
            }
            *zi = at(work.z0, i) + s;
        } else {
            *zi = 0.0;
        }
    }
    if all_finite(work.z) {
        true
    } else {
        fill(work.z, 0.0);
        false
    }
}

// @small }
/// Passes of [`refine`] at most (each only when the residual asks for it).
const REFINE_PASSES: usize = 4;

/// The violation scan skips row j (`d_j > 0`, `d_j² > FAR_ROW |v|²`) without forming
/// its product: a row of unit length is violated by at most |v| - d_j < 0 there, by a
/// margin (3 % of |v|) far above the rounding of |v|² and of the product.
const FAR_ROW: Real = 1.0625;

/// See [`lazy_rows`]: below this average row length the test costs more than the
/// products it saves.
const LAZY_LEN: usize = 16;

/// `v = -D_Aᵀ λ` over the first k positions (each row over its nonzero columns).
fn primal_v(data: &Data, work: &mut Work, dm: Dm, k: usize) {
    fill(work.v, 0.0);
    sub_rows(data, work, dm, k, false);
}

/// `v -= Σ_p c_p D_{A_p}` over the first k positions (each row over its nonzero
/// columns), with c = λ (`primal_v`) or, for `delta`, the refinement's δ in `lam_star`.
fn sub_rows(data: &Data, work: &mut Work, dm: Dm, k: usize, delta: bool) {
    // @small {
    if is_small(data) {
        sub_rows_small(data, work, k, delta);
        return;
    }
    // @small }
    let npr = dm.npr;
    for p in 0..k {
        let lp = if delta {
            at(work.lam_star, p)
        } else {
            at(work.lam, p)
        };
        let rm = ati(data.row_map, ati(work.active, p));
        let pr = rm / 2;
        // v -= λ (±P): the sign folded into the coefficient (negation is exact).
        let coef = if rm % 2 == 1 { lp } else { -lp };
        let len = ati(data.prim_len, pr);
        for (c, vi) in work.v.iter_mut().enumerate().take(len) {
            *vi += coef * at(data.d_prim, c * npr + pr);
        }
    }
}

/// `sp = P v` for every primary row from the Gram matrix, with v = -D_Aᵀλ of the k
/// working-set rows (`sp = Σ_p c_p (P P_pᵀ)`, c_p = -λ_p with the row's sign, the
/// coefficients of `primal_v`), when it is stored and k·npr is below the nonzeros of P;
/// false (and `sp` untouched) otherwise, when the scan forms the products by
/// [`prim_times_v`] or, row by row where they are needed, by [`prim_row_v`].
fn prim_gram_v(data: &Data, work: &mut Work, dm: Dm, k: usize) -> bool {
    let npr = dm.npr;
    if !(dm.gram && k * npr < dm.prim_nnz) {
        return false;
    }
    fill(work.sp, 0.0);
    for p in 0..k {
        let lp = at(work.lam, p);
        let rm = ati(data.row_map, ati(work.active, p));
        let coef = if rm % 2 == 1 { lp } else { -lp };
        let col = seg(data.gram, (rm / 2) * npr, npr);
        for (s, g) in work.sp.iter_mut().zip(col.iter()) {
            *s += coef * g;
        }
    }
    true
}

/// `sp = P v` for every primary row by the direct product, column by column over the
/// rows that can be nonzero there (per row the same sum as [`prim_row_v`]).
fn prim_times_v(data: &Data, work: &mut Work, dm: Dm) {
    // @small {
    if is_small(data) {
        prim_times_v_small(data, work);
        return;
    }
    // @small }
    let npr = dm.npr;
    fill(work.sp, 0.0);
    for (c, vc) in work.v.iter().enumerate() {
        let cnt = ati(data.col_cnt, c);
        let col = seg(data.d_prim, c * npr, cnt);
        for (s, a) in work.sp.iter_mut().zip(col.iter()) {
            *s += a * *vc;
        }
    }
}

// @small {
/// [`prim_times_v`] on the packed rows of a small-footprint controller.
fn prim_times_v_small(data: &Data, work: &mut Work) {
    fill(work.sp, 0.0);
    let mut off = 0usize;
    for (c, vc) in work.v.iter().enumerate() {
        let cnt = ati(data.col_cnt, c);
        let col = seg(data.d_prim, off, cnt);
        for (s, a) in work.sp.iter_mut().zip(col.iter()) {
            *s += a * *vc;
        }
        off += cnt;
    }
}

// @small }

/// Rows of P long enough on average (`prim_nnz >= LAZY_LEN · npr`) that the scan
/// forms the products of the rows it needs one by one rather than P v whole.
#[inline(always)]
fn lazy_rows(dm: Dm) -> bool {
    dm.prim_nnz >= LAZY_LEN * dm.npr
}

/// ρ: the largest violation of a row outside the working set, from P v of the last scan
/// (which, `lazy`, formed it for every row but those it passed over as too far to be
/// violated: their violation is negative, and they are passed over here too).
fn outside_violation(data: &Data, work: &Work, dm: Dm, lazy: bool, vn2: Real) -> Real {
    let mut rho: Real = 0.0;
    for j in dm.neq..dm.nrow {
        if ati(work.flags, j) != 0 {
            continue;
        }
        let dj = at(work.d, j);
        if lazy && dj > 0.0 && dj * dj > FAR_ROW * vn2 {
            continue;
        }
        let rm = ati(data.row_map, j);
        let sv = at(work.sp, rm / 2);
        let viol = if rm % 2 == 1 { -sv } else { sv } - dj;
        if viol > rho {
            rho = viol;
        }
    }
    rho
}

/// The first `nout` entries of `z = z0 + T v` (T lower triangular), the rest of z zero; false when z is not
/// finite (z is then zeroed).
fn primal_z(data: &Data, work: &mut Work, dm: Dm, nout: usize) -> bool {
    // @small {
    if is_small(data) {
        return primal_z_small(data, work, dm, nout);
    }
    // @small }
    let nz = dm.nz;
    for (i, zi) in work.z.iter_mut().enumerate() {
        if i < nout {
            let tr = seg(data.t_mat, i * nz, i + 1);
            let mut s: Real = 0.0;
            for (a, b) in tr.iter().zip(work.v.iter()) {
                s += a * b;
            }
            *zi = at(work.z0, i) + s;
        } else {
            *zi = 0.0;
        }
    }
    if all_finite(work.z) {
        true
    } else {
        fill(work.z, 0.0);
        false
    }
}

/// [`primal_z`] at v = 0, where T v vanishes: z = z0 on the first `nout` entries, the
/// rest of z zero; false when z is not finite (z is then zeroed). Without the zero
/// fill of v and the products by it, which are a tenth of an empty-set step.
fn z_of_z0(work: &mut Work, nout: usize) -> bool {
    let mut finite = true;
    for (zi, z0i) in work.z.iter_mut().zip(work.z0.iter()).take(nout) {
        *zi = *z0i;
        finite &= zi.is_finite();
    }
    for zi in work.z.iter_mut().skip(nout) {
        *zi = 0.0;
    }
    if !finite {
        fill(work.z, 0.0);
    }
    finite
}

/// The stage-shifted warm start: between two steps of a closed loop the prediction
/// moves one stage on, so the constraint that was active at stage s is, if the
/// prediction held, active at stage s - 1 now. Every inequality row of the kept working
/// set (`active[0..nact[0])`, which `flags` marks) passes its place to its `shift_map`
/// target and leaves unless it is kept (the last stage of its kind stays, so that a
/// constraint active over the whole horizon gives the same set). O(k): over the working
/// set only, in three passes (mark targets, drop rows that are neither kept nor a
/// target, back to 0/1 flags). Returns true when the set changed.
fn shift_flags(data: &Data, work: &mut Work, dm: Dm) -> bool {
    let k = ati(work.nact, 0);
    if k > dm.nz {
        return true;
    }
    let mut changed = false;
    for p in 0..k {
        let j = ati(work.active, p);
        if j < dm.neq || j >= dm.nrow {
            continue;
        }
        let t = ati(data.shift_map, j) / 2;
        if t < dm.nrow {
            let f = ati(work.flags, t);
            if f == 0 {
                changed = true;
            }
            puti(work.flags, t, f | 2);
        }
    }
    for p in 0..k {
        let j = ati(work.active, p);
        if j < dm.neq || j >= dm.nrow {
            continue;
        }
        if ati(data.shift_map, j) & 1 == 0 && ati(work.flags, j) & 2 == 0 {
            changed = true;
            puti(work.flags, j, 0);
        }
    }
    for p in 0..k {
        let j = ati(work.active, p);
        if j < dm.neq || j >= dm.nrow {
            continue;
        }
        if ati(work.flags, j) != 0 {
            puti(work.flags, j, 1);
        }
        let t = ati(data.shift_map, j) / 2;
        if t < dm.nrow {
            puti(work.flags, t, 1);
        }
    }
    changed
}

/// True when the kept factor (`nact[0]` rows in `active`, `l`, `dl`) is a working set
/// the warm start can reuse as it is: every equality row in it, and `flags` marking
/// exactly its rows.
fn kept_factor_usable(work: &Work, dm: Dm) -> bool {
    let k = ati(work.nact, 0);
    if k > dm.nz || ati(work.nact, 1) >= REFRESH_UPDATES {
        return false;
    }
    let mut eq = 0usize;
    for p in 0..k {
        let a = ati(work.active, p);
        if a >= dm.nrow || ati(work.flags, a) == 0 {
            return false;
        }
        if a < dm.neq {
            eq += 1;
        }
    }
    let set = work.flags.iter().filter(|f| **f != 0).count();
    eq == dm.neq && set == k
}

/// The kept factor (`nact[0]` rows, which `flags` marked before [`shift_flags`]) updated
/// to the shifted set that `flags` marks now, instead of factored again: the rows the
/// shift dropped leave (downdates, highest position first), then the rows it added
/// enter in index order (a row that is linearly dependent is dropped, as in
/// [`build_working_set`]). Each change is O(k²), against O(k³) for a new factor; the
/// changes count towards `REFRESH_UPDATES`. Returns the new size.
fn shift_factor(data: &Data, work: &mut Work, dm: Dm) -> usize {
    let mut k = ati(work.nact, 0);
    let mut p = k;
    while p > 0 {
        p -= 1;
        if ati(work.flags, ati(work.active, p)) == 0 {
            remove(work, dm, k, p);
            aged(work);
            k -= 1;
        }
    }
    for p in 0..k {
        puti(work.flags, ati(work.active, p), 2);
    }
    for i in dm.neq..dm.nrow {
        if ati(work.flags, i) != 1 {
            continue;
        }
        let delta = new_row(data, work, dm, k, i);
        if k < dm.nz && delta > EPS_ZERO {
            append(work, k, i, delta, 0.0);
            aged(work);
            k += 1;
        } else {
            puti(work.flags, i, 0);
        }
    }
    for p in 0..k {
        puti(work.flags, ati(work.active, p), 1);
    }
    puti(work.nact, 0, k);
    k
}

/// Builds the initial working set from scratch: every independent equality row, then
/// (unless `cold`) the warm-start rows of `flags` in index order, or (when `cold`) the
/// seed rows from `dm.seed_from` on. `None` when the equality rows are inconsistent
/// (infeasible).
fn build_working_set(data: &Data, work: &mut Work, dm: Dm, cold: bool) -> Option<usize> {
    let nz = dm.nz;
    let mut k = 0usize;
    for i in 0..dm.neq {
        puti(work.flags, i, 1);
        let delta = new_row(data, work, dm, k, i);
        if k < nz && delta > EPS_ZERO {
            append(work, k, i, delta, 0.0);
            k += 1;
        } else {
            // Dependent on the earlier equality rows: D_i = -Σ dir_p D_{A_p}, so the
            // rows are consistent iff d_i + Σ dir_p d_{A_p} = 0.
            null_dir(work, dm, k);
            let di = at(work.d, i);
            let mut res = di;
            for p in 0..k {
                res += at(work.dir, p) * at(work.d, ati(work.active, p));
            }
            if absr(res) > EPS_FEAS * (1.0 + absr(di)) {
                puti(work.nact, 0, k);
                return None;
            }
        }
    }
    for i in dm.neq..dm.nrow {
        let wanted = if cold {
            i >= dm.seed_from
        } else {
            ati(work.flags, i) != 0
        };
        if !wanted {
            puti(work.flags, i, 0);
            continue;
        }
        let delta = new_row(data, work, dm, k, i);
        if k < nz && delta > EPS_ZERO {
            append(work, k, i, delta, 0.0);
            k += 1;
        } else {
            puti(work.flags, i, 0);
        }
    }
    puti(work.nact, 0, k);
    puti(work.nact, 1, 0);
    Some(k)
}

/// The solver proper on validated dimensions; the first `nout` entries of z are in `work.z`.
fn solve_parts(
    data: &Data,
    work: &mut Work,
    dm: Dm,
    th: (&[Real], &[Real], &[Real]),
    max_iter: usize,
    cold: bool,
    nout: usize,
) -> (i32, u32) {
    // θ is copied and tested in one pass: a NaN or an infinity is NON_FINITE; a finite
    // entry beyond THETA_MAX is outside the range in which the affine maps cannot
    // overflow. Which of the two only when the test fails.
    if !copy_theta(work, th) {
        let non_finite = [th.0, th.1, th.2]
            .iter()
            .any(|part| part.iter().any(|t| !t.is_finite()));
        fill(work.z, 0.0);
        let st = if non_finite { STATUS_NON_FINITE } else { STATUS_SOLVER_ERROR };
        return (st, 0);
    }
    let cnt = gather_cols(data, work);
    affine_z0(data, work, dm, cnt, nout);
    affine_d(data, work, dm, cnt);
    // With seed rows (soft constraints), an empty kept set (a fresh or reset controller)
    // starts as a cold start does, from the seed rows.
    let cold = cold || (dm.seed_from < dm.nrow && ati(work.nact, 0) == 0);
    if !cold && dm.neq == 0 && dm.nrow > 0 && ati(work.nact, 0) == 0 {
        if let Some(rho) = empty_set_optimal(data, work) {
            // v = 0 is optimal: the end of `iterate`'s first iteration on this set.
            if z_of_z0(work, nout) {
                return (accuracy(data, work, dm, (0, cnt, nout), rho, 0.0), 1);
            }
            return (STATUS_SOLVER_ERROR, 1);
        }
    } else {
        expand_d(data, work);
    }
    fill(work.v, 0.0);
    if dm.nrow == 0 {
        if primal_z(data, work, dm, nout) {
            return (accuracy(data, work, dm, (0, cnt, nout), 0.0, 0.0), 0);
        }
        return (STATUS_SOLVER_ERROR, 0);
    }
    // The initial working set: the last solve's, shifted by one stage; its kept factor
    // (M_A does not depend on θ) as it is when the shift left the set as it was, else
    // updated for the rows the shift dropped and added; factored from scratch when
    // there is no usable kept factor.
    let usable = !cold && kept_factor_usable(work, dm);
    let moved = !cold && shift_flags(data, work, dm);
    let k = if usable && !moved {
        ati(work.nact, 0)
    } else if usable {
        shift_factor(data, work, dm)
    } else {
        match build_working_set(data, work, dm, cold) {
            Some(k) => k,
            None => {
                fill(work.z, 0.0);
                return (STATUS_INFEASIBLE, 0);
            }
        }
    };
    fill(work.lam, 0.0);
    let (st, it, k) = iterate(data, work, dm, k, max_iter, nout, cnt);
    puti(work.nact, 0, k);
    (st, it)
}

/// The status of a solved step: [`STATUS_SOLVED`], or [`STATUS_INACCURATE`] when the
/// controller checks its error estimate (`dims[DIM_ERR_BOUND]`, the f32 controllers) and
/// the estimate exceeds `tol (1 + max|u|)`. With `k` the working-set size, `cnt` the
/// gathered θ̃ columns and the baked `err_c = [e_z, e_t, t2, e_d, tol]`, the estimate of
/// max_i |u_i - u*_i| (u* the exact solution of the QP at the same θ) is
///
///   E = e_z S_z + e_t max|v| + t2 δv,   δv = √κ (ρ + res + e_d S_A),
///
/// S_z = max_i (|z0_c,i| + Σ_q |z0_m,qi θ̃_q|) over the inputs i < nout: the size of
/// z0(θ)'s terms before they cancel; κ = k / min Δ_A, an estimate of cond(M_A) from the
/// factor's pivots (rows of unit length: Δ <= 1), compared squared so that no square
/// root is taken; max|v| the one the last scan measured; ρ the largest violation D_j v - d_j
/// of a row outside the working set (within the feasibility tolerance: the solution is
/// that of the QP with those rows moved by ρ); S_A the largest |d_c,j| + Σ_q |d_m,qp
/// θ̃_q| of a working-set row. The terms: the rounding of z0(θ) (e_z) and of `T v`
/// (e_t), and an error δv of v through T's input rows (t2 = their largest 2-norm):
/// from ρ, from the working-set residual `refine` leaves (at most EPS_FEAS/100 (1 +
/// |d_j|)) and from the rounding of d on the working set, amplified by 1/σ_min(D_A) ≈
/// √κ (`res`: ρ, which the scan measured, plus the residual `refine` returned). With
/// an empty working set v = 0 and
/// δv = res, the largest violation at v = 0. See
/// `mpc_codegen::bake::error_coefficients` and docs/FAULTS.md.
fn accuracy(data: &Data, work: &Work, dm: Dm, sizes: (usize, usize, usize), res: Real, vmax: Real) -> i32 {
    if !dm.err_bound {
        return STATUS_SOLVED;
    }
    // @small {
    if is_small(data) {
        return accuracy_small(data, work, dm, sizes, res, vmax);
    }
    // @small }
    let (k, cnt, nout) = sizes;
    let c = data.err_c;
    let npr = dm.npr;
    let budget = error_budget(data, work, dm.nz, (cnt, nout), vmax);
    if k == 0 {
        // An empty working set: v = 0 is the exact solution of the QP with the rows moved
        // by their largest violation `res` (0 when none is violated), and δv <= res.
        // (A NaN estimate is not within the tolerance.)
        return if at(c, 2) * res <= budget {
            STATUS_SOLVED
        } else {
            STATUS_INACCURATE
        };
    }
    let mut dmin = at(work.dl, 0);
    let mut s_a: Real = 0.0;
    for p in 0..k {
        let d = at(work.dl, p);
        if d < dmin {
            dmin = d;
        }
        let j = ati(work.active, p);
        let pr = ati(data.row_map, j) / 2;
        let mut s = absr(at(data.d_c, j));
        for (q, t) in work.tcol.iter().zip(work.tval.iter()).take(cnt) {
            s += absr(at(data.d_m, q * npr + pr) * *t);
        }
        if s > s_a {
            s_a = s;
        }
    }
    verdict(c, k, dmin, res, s_a, budget)
}

/// The budget of the error estimate: tol (1 + max|u|) less the z0 and T v terms, with
/// S_z the largest |z0_c,i| + Σ_q |z0_m,qi θ̃_q| over the `nout` inputs (`stride` the
/// rows of z0_m per column).
#[inline(always)]
fn error_budget(data: &Data, work: &Work, stride: usize, (cnt, nout): (usize, usize), vmax: Real) -> Real {
    let c = data.err_c;
    let mut sz: Real = 0.0;
    let mut um: Real = 0.0;
    for i in 0..nout {
        let mut s = absr(at(data.z0_c, i));
        for (q, t) in work.tcol.iter().zip(work.tval.iter()).take(cnt) {
            s += absr(at(data.z0_m, q * stride + i) * *t);
        }
        if s > sz {
            sz = s;
        }
        let a = absr(at(work.z, i));
        if a > um {
            um = a;
        }
    }
    at(c, 4) * (1.0 + um) - at(c, 0) * sz - at(c, 1) * vmax
}

/// The test of the estimate: t2 √κ X <= budget with κ = k / min Δ and
/// X = `viol` + e_d S_A, squared (no square root): both sides are >= 0 when it holds. A
/// pivot that is not positive, or a NaN anywhere, fails the test.
#[inline(always)]
fn verdict(c: &[Real], k: usize, dmin: Real, viol: Real, s_a: Real, budget: Real) -> i32 {
    let kappa = k as Real / dmin;
    let x = at(c, 2) * (viol + at(c, 3) * s_a);
    if kappa >= 1.0 && budget >= 0.0 && kappa * (x * x) <= budget * budget {
        STATUS_SOLVED
    } else {
        STATUS_INACCURATE
    }
}

// @small {
/// [`accuracy`] of a small-footprint controller: the same estimate, with S_z from the
/// input rows of z0 (stride m + nz), and S_A of a working-set row its own terms
/// |ŵ_j| + Σ_q |Ê_qp θ̃_q| plus S_y = min(Σ_c s_c, √nz max_c s_c), s_c = |y_c,c| +
/// Σ_q |y_m,qc θ̃_q|, which bounds both the rounding of y and of P y (|P_p|_2 = 1, so
/// Σ_c |P_pc| s_c <= |s|_2); the baked e_d is ε (√(ncol + 2) + √nz), err_c[5] is √nz.
fn accuracy_small(data: &Data, work: &Work, dm: Dm, sizes: (usize, usize, usize), res: Real, vmax: Real) -> i32 {
    let (k, cnt, nout) = sizes;
    let c = data.err_c;
    let (m, npr) = (dm.m, dm.npr);
    let mz = m + dm.nz;
    let ncol_e = ati(data.dims, DIM_NCOL_E);
    let budget = error_budget(data, work, mz, (cnt, nout), vmax);
    if k == 0 {
        return if at(c, 2) * res <= budget {
            STATUS_SOLVED
        } else {
            STATUS_INACCURATE
        };
    }
    let mut s_y: Real = 0.0;
    let mut s_max: Real = 0.0;
    for i in m..mz {
        let mut s = absr(at(data.z0_c, i));
        for (q, t) in work.tcol.iter().zip(work.tval.iter()).take(cnt) {
            s += absr(at(data.z0_m, q * mz + i) * *t);
        }
        s_y += s;
        if s > s_max {
            s_max = s;
        }
    }
    // |P_j|_2 = 1: sum_c |P_jc| s_c <= |s|_2 <= min(sum_c s_c, sqrt(nz) max_c s_c).
    let s_rms = at(c, 5) * s_max;
    if s_rms < s_y {
        s_y = s_rms;
    }
    let mut dmin = at(work.dl, 0);
    let mut s_a: Real = 0.0;
    for p in 0..k {
        let d = at(work.dl, p);
        if d < dmin {
            dmin = d;
        }
        let j = ati(work.active, p);
        let pr = ati(data.row_map, j) / 2;
        let mut s = absr(at(data.d_c, j)) + s_y;
        for (q, t) in work.tcol.iter().zip(work.tval.iter()).take(cnt) {
            if *q < ncol_e {
                s += absr(at(data.d_m, q * npr + pr) * *t);
            }
        }
        if s > s_a {
            s_a = s;
        }
    }
    verdict(c, k, dmin, res, s_a, budget)
}

// @small }
/// Counts one up- or downdate of the kept factor.
fn aged(work: &mut Work) {
    let a = ati(work.nact, 1);
    puti(work.nact, 1, a.saturating_add(1));
}

/// The dual iterations from a working set of size `k` with λ = 0; returns (status,
/// iterations, final working-set size).
fn iterate(
    data: &Data,
    work: &mut Work,
    dm: Dm,
    k0: usize,
    max_iter: usize,
    nout: usize,
    cnt: usize,
) -> (i32, u32, usize) {
    let nz = dm.nz;
    let neq = dm.neq;
    let nrow = dm.nrow;
    let mut k = k0;
    let mut iter = 0usize;
    // Warm-start pruning (λ = 0, so every ratio of step 2 would be 0): the rows whose
    // λ* is negative leave together, repeated until none is; at most k passes, not
    // counted as iterations. The last λ* is reused by the first iteration.
    let mut have_lam_star = false;
    for _pass in 0..=nz {
        ldl_solve(work, dm, k);
        have_lam_star = true;
        let mut dropped = false;
        let mut p = k;
        while p > 0 {
            p -= 1;
            if ati(work.active, p) >= neq && at(work.lam_star, p) < 0.0 {
                remove(work, dm, k, p);
                aged(work);
                k -= 1;
                dropped = true;
            }
        }
        if !dropped {
            break;
        }
        have_lam_star = false;
    }
    while iter < max_iter {
        iter += 1;
        if have_lam_star {
            have_lam_star = false;
        } else {
            ldl_solve(work, dm, k);
        }
        // 2. A negative inequality multiplier: partial step and removal.
        let mut block = k;
        let mut alpha: Real = 0.0;
        for p in 0..k {
            if ati(work.active, p) < neq {
                continue;
            }
            let ls = at(work.lam_star, p);
            if ls < 0.0 {
                let lp = at(work.lam, p);
                let ratio = lp / (lp - ls);
                if block == k || ratio < alpha {
                    block = p;
                    alpha = ratio;
                }
            }
        }
        if block < k {
            for p in 0..k {
                let lp = at(work.lam, p);
                put(work.lam, p, lp + alpha * (at(work.lam_star, p) - lp));
            }
            clip_lam(work, neq, k);
            remove(work, dm, k, block);
            aged(work);
            k -= 1;
            continue;
        }
        // 3. Full step; look for the most violated inequality row.
        for p in 0..k {
            put(work.lam, p, at(work.lam_star, p));
        }
        let mut vmax: Real = 0.0;
        let mut add = nrow;
        let mut worst: Real = 0.0;
        let mut vn2: Real = 0.0;
        let mut lazy = false;
        let mut sp_is_pv = false;
        let mut rho0: Real = 0.0;
        if k == 0 {
            // The empty working set: v = 0, so row j's violation is -d_j, the value the
            // general scan below computes from P v = 0, without the products.
            fill(work.v, 0.0);
            for j in neq..nrow {
                if ati(work.flags, j) != 0 {
                    continue;
                }
                let dj = at(work.d, j);
                let viol = -dj;
                if viol > rho0 {
                    rho0 = viol;
                }
                if viol > worst && viol > EPS_FEAS * (1.0 + absr(dj) + vmax) {
                    add = j;
                    worst = viol;
                }
            }
        } else {
            primal_v(data, work, dm, k);
            for vi in work.v.iter() {
                let a = absr(*vi);
                if a > vmax {
                    vmax = a;
                }
                vn2 += *vi * *vi;
            }
            // Multipliers so large that their rounding (ε·max|λ|) swamps the violation test
            // at the scale of v: the dual is diverging (an infeasible or numerically
            // singular QP), and a row added now can leave again at a zero step forever.
            let mut lmax: Real = 0.0;
            for p in 0..k {
                let a = absr(at(work.lam, p));
                if a > lmax {
                    lmax = a;
                }
            }
            if lmax * Real::EPSILON > 0.01 * (1.0 + vmax) {
                fill(work.z, 0.0);
                return (STATUS_SOLVER_ERROR, iter_u32(iter), k);
            }
            // P v for every row at once from the Gram matrix (when stored and k·npr is
            // below P's nonzeros) or by the direct product; with long rows and no Gram
            // product (`lazy_rows`), each row's product only where the row can be
            // violated.
            let gram_pv = prim_gram_v(data, work, dm, k);
            lazy = !gram_pv && lazy_rows(dm);
            if !gram_pv && !lazy {
                prim_times_v(data, work, dm);
                sp_is_pv = true;
            }
            // Two loops, the same test: the one with every product formed (the Gram
            // problems' and short rows' scan) pays nothing for the lazy one's far-row test.
            if lazy {
                let mut last = dm.npr;
                for j in neq..nrow {
                    if ati(work.flags, j) != 0 {
                        continue;
                    }
                    let dj = at(work.d, j);
                    // A row of unit length is violated by at most |v| - d_j: none when d_j
                    // exceeds |v| by a margin far above the rounding of either side.
                    if dj > 0.0 && dj * dj > FAR_ROW * vn2 {
                        continue;
                    }
                    let rm = ati(data.row_map, j);
                    let pr = rm / 2;
                    if pr != last {
                        put(work.sp, pr, prim_row_v(data, work, dm, pr));
                        last = pr;
                    }
                    let s = at(work.sp, pr);
                    let viol = if rm % 2 == 1 { -s - dj } else { s - dj };
                    if viol > worst && viol > EPS_FEAS * (1.0 + absr(dj) + vmax) {
                        add = j;
                        worst = viol;
                    }
                }
            } else {
                for j in neq..nrow {
                    if ati(work.flags, j) != 0 {
                        continue;
                    }
                    let dj = at(work.d, j);
                    let rm = ati(data.row_map, j);
                    let s = at(work.sp, rm / 2);
                    let viol = if rm % 2 == 1 { -s - dj } else { s - dj };
                    // `worst` starts at 0 and every tolerance is positive, so this is
                    // "violated beyond the tolerance and the worst so far", with the cheap
                    // test first.
                    if viol > worst && viol > EPS_FEAS * (1.0 + absr(dj) + vmax) {
                        add = j;
                        worst = viol;
                    }
                }
            }
        }
        if add == nrow {
            // k = 0: the largest violation at v = 0; k > 0: the largest violation of a
            // row outside the working set plus the working-set residual `refine` leaves.
            let res = if k == 0 {
                rho0
            } else {
                outside_violation(data, work, dm, lazy, vn2) + refine(data, work, dm, k, sp_is_pv)
            };
            if primal_z(data, work, dm, nout) {
                let st = accuracy(data, work, dm, (k, cnt, nout), res, vmax);
                return (st, iter_u32(iter), k);
            }
            return (STATUS_SOLVER_ERROR, iter_u32(iter), k);
        }
        // Add `add`, stepping along null-space directions while it is dependent.
        let mut lam_j: Real = 0.0;
        let mut added = false;
        for _attempt in 0..=nz {
            let delta = new_row(data, work, dm, k, add);
            if k < nz && delta > EPS_ZERO {
                append(work, k, add, delta, lam_j);
                aged(work);
                k += 1;
                added = true;
                break;
            }
            if delta > EPS_ZERO {
                // k == nz yet the pivot says independent: the factorisation has lost
                // all accuracy (M_A numerically singular, huge multipliers).
                fill(work.z, 0.0);
                return (STATUS_SOLVER_ERROR, iter_u32(iter), k);
            }
            null_dir(work, dm, k);
            // Along dir the dual objective changes at the rate d_j + Σ dir_p d_{A_p},
            // which is -(D_j v - d_j) < 0 in exact arithmetic; if rounding says
            // otherwise the direction is not a descent direction: numerical failure.
            let mut rate = at(work.d, add);
            for p in 0..k {
                rate += at(work.dir, p) * at(work.d, ati(work.active, p));
            }
            let descent = rate < 0.0;
            if !descent {
                fill(work.z, 0.0);
                return (STATUS_SOLVER_ERROR, iter_u32(iter), k);
            }
            let mut blk = k;
            let mut t: Real = 0.0;
            for p in 0..k {
                if ati(work.active, p) < neq {
                    continue;
                }
                let dp = at(work.dir, p);
                if dp < 0.0 {
                    let ratio = at(work.lam, p) / -dp;
                    if blk == k || ratio < t {
                        blk = p;
                        t = ratio;
                    }
                }
            }
            if blk == k {
                fill(work.z, 0.0);
                return (STATUS_INFEASIBLE, iter_u32(iter), k);
            }
            for p in 0..k {
                put(work.lam, p, at(work.lam, p) + t * at(work.dir, p));
            }
            put(work.lam, blk, 0.0);
            clip_lam(work, neq, k);
            lam_j += t;
            remove(work, dm, k, blk);
            aged(work);
            k -= 1;
        }
        if !added {
            fill(work.z, 0.0);
            return (STATUS_SOLVER_ERROR, iter_u32(iter), k);
        }
    }
    // The cap: the primal candidate of the current dual iterate.
    primal_v(data, work, dm, k);
    if primal_z(data, work, dm, nout) {
        return (STATUS_MAX_ITERATIONS, iter_u32(iter), k);
    }
    (STATUS_SOLVER_ERROR, iter_u32(iter), k)
}

/// Rounding may leave an inequality multiplier a hair below 0 after a step: set it to 0
/// so that λ >= 0 holds exactly on the inequality rows.
fn clip_lam(work: &mut Work, neq: usize, k: usize) {
    for p in 0..k {
        if ati(work.active, p) >= neq && at(work.lam, p) < 0.0 {
            put(work.lam, p, 0.0);
        }
    }
}

fn iter_u32(i: usize) -> u32 {
    u32::try_from(i).unwrap_or(u32::MAX)
}

/// Solves the QP at `theta` (length nθ) with at most `max_iter` iterations; the whole
/// solution is left in `work.z` (zeros on an error). `cold` ignores the warm start kept
/// in `work`. Returns (status, iterations); see the `STATUS_*` constants.
pub fn solve(
    data: &Data,
    work: &mut Work,
    theta: &[Real],
    max_iter: usize,
    cold: bool,
) -> (i32, u32) {
    let dm = match validate(data, work) {
        Some(d) => d,
        None => return (STATUS_BAD_DIMENSION, 0),
    };
    if theta.len() != dm.ntheta {
        fill(work.z, 0.0);
        return (STATUS_BAD_DIMENSION, 0);
    }
    let (x, rest) = match theta.split_at_checked(dm.n) {
        Some(s) => s,
        None => return (STATUS_BAD_DIMENSION, 0),
    };
    let (up, r) = match rest.split_at_checked(dm.m) {
        Some(s) => s,
        None => return (STATUS_BAD_DIMENSION, 0),
    };
    // @small {
    if is_small(data) {
        return solve_parts(data, work, dm, (x, up, r), max_iter, cold, dm.m);
    }
    // @small }
    solve_parts(data, work, dm, (x, up, r), max_iter, cold, dm.nz)
}

/// u(k-1) entry i with a non-finite value replaced by 0.
#[inline(always)]
fn sane(u_prev: &[Real], i: usize) -> Real {
    let v = at(u_prev, i);
    if v.is_finite() { v } else { 0.0 }
}

/// The fallback input: u(k-1) (non-finite entries set to 0) clipped to the u bounds
/// (bounds that are not there are not applied).
fn fallback(data: &Data, u_prev: &[Real], u: &mut [Real]) {
    for (i, ui) in u.iter_mut().enumerate() {
        let mut v = sane(u_prev, i);
        // (No let chains: the emitted kernel must build under edition 2021 too.)
        let hi = data.u_max.get(i).copied().unwrap_or(Real::INFINITY);
        let lo = data.u_min.get(i).copied().unwrap_or(Real::NEG_INFINITY);
        if v > hi {
            v = hi;
        }
        if v < lo {
            v = lo;
        }
        *ui = v;
    }
}

/// One controller step: the input u(k) (length m) for the state `x` (n), the last
/// applied input `u_prev` (m) and the reference window `r` (nθ - n - m), with the
/// baked iteration cap. Returns (status, iterations).
///
/// * status >= 0 (solved, or the cap: the primal candidate of the current dual
///   iterate): u = the first move of `work.z` clipped to
///   `[u_min, u_max] ∩ [u_prev + du_min, u_prev + du_max]` (to the u bounds alone when
///   that intersection is empty).
/// * status < 0: u = u_prev with non-finite entries set to 0, clipped to the u bounds.
///
/// u is always finite and inside the input bounds.
pub fn step(
    data: &Data,
    work: &mut Work,
    x: &[Real],
    u_prev: &[Real],
    r: &[Real],
    u: &mut [Real],
    cold: bool,
) -> (i32, u32) {
    let dm = match validate(data, work) {
        Some(d) => d,
        None => {
            fallback(data, u_prev, u);
            return (STATUS_BAD_DIMENSION, 0);
        }
    };
    if x.len() != dm.n
        || u_prev.len() != dm.m
        || u.len() != dm.m
        || r.len() + dm.n + dm.m != dm.ntheta
    {
        fallback(data, u_prev, u);
        return (STATUS_BAD_DIMENSION, 0);
    }
    let warm_cap = if cold { 0 } else { dm.warm_cap };
    let cap = if warm_cap > 0 { warm_cap } else { dm.max_iter };
    let (mut st, mut it) = solve_parts(data, work, dm, (x, u_prev, r), cap, cold, dm.m);
    if warm_cap > 0 && st == STATUS_MAX_ITERATIONS {
        // codegen.iteration_bound: certified: the warm solve reached the certified cold
        // count unsolved; the cold start is certified to need at most that many.
        let (s2, i2) = solve_parts(data, work, dm, (x, u_prev, r), dm.max_iter, true, dm.m);
        st = s2;
        it = it.saturating_add(i2);
    }
    if st < 0 {
        fallback(data, u_prev, u);
        return (st, it);
    }
    for (i, ui) in u.iter_mut().enumerate() {
        let up = sane(u_prev, i);
        let umin = at(data.u_min, i);
        let umax = at(data.u_max, i);
        let a = up + at(data.du_min, i);
        let b = up + at(data.du_max, i);
        let lo = if umin > a { umin } else { a };
        let hi = if umax < b { umax } else { b };
        let zi = at(work.z, i);
        *ui = if lo <= hi {
            clampr(zi, lo, hi)
        } else {
            clampr(zi, umin, umax)
        };
    }
    (st, it)
}
