// The explicit QP routine of every mpc-gen controller: a dual active-set method on the
// least-distance form of the parametric QP, with a square-root-free LDLᵀ factorisation
// of the working set's Gram matrix that is updated on every add and remove.
//
// This file is written once and used twice: it is compiled into the generator (module
// `mpc_codegen::kernel`) and emitted verbatim into every generated Rust controller. It is
// therefore self-contained: no `use`, no std, no allocation, no `unsafe`, no recursion,
// no indexing that can panic, every loop bounded by a size or by the iteration cap, and
// no float function beyond `+ - * /`, comparisons and `is_finite`. The includer defines,
// before `include!`:
//
//   type Real            f64 or f32
//   const EPS_ZERO: Real pivot threshold: a new working-set row whose squared distance to
//                        the span of the working set (rows are unit length) is at most
//                        this is linearly dependent
//   const EPS_FEAS: Real primal feasibility tolerance, relative to 1 + |d_i| + max|v|
//
// The QP (see `mpc_codegen::qp`): min ½z'Hz + (f0 + Fθ)'z s.t. G z <= w + Eθ,
// G_eq z = w_eq + E_eq θ. Offline (bake): H = L Lᵀ, z0(θ) = -H⁻¹(f0 + Fθ) = z0_c + z0_m θ,
// and with v = Lᵀ(z - z0) the QP becomes the least-distance problem
//
//   min ½‖v‖²  s.t.  D_i v = d_i (i < neq),  D_i v <= d_i (neq <= i < neq + nc)
//
// with D = [G_eq; G] L⁻ᵀ, every row scaled to unit length (rows that are exactly zero
// stay zero), and d(θ) = d_c + d_m θ scaled alike. Online: two matrix-vector products,
// the dual active-set iterations on D, and z = z0 + L⁻ᵀ v.
//
// Dual iterations (as DAQP, Arnström, Bemporad & Axehill 2022). The working set A holds
// every equality row (free multipliers) and some inequality rows; λ >= 0 on the latter.
// M_A = D_A D_Aᵀ = L_A Δ_A L_Aᵀ (unit lower L_A, diagonal Δ_A > 0). Each iteration:
//   1. λ* = the solution of M_A λ* = -d_A (the dual minimiser on A).
//   2. If some inequality λ*_i < 0: step λ towards λ* until the first such multiplier
//      reaches 0 (ratio test, lowest position on ties), remove that row (LDLᵀ downdate:
//      a rank-one update of the trailing block, Gill-Golub-Murray-Saunders C1).
//   3. Else λ = λ*, v = -D_Aᵀλ. If no inequality row outside A is violated by more than
//      EPS_FEAS (1 + |d_i| + max|v|), v is optimal. Else the most violated row j (lowest
//      index on ties) is added: append a row to L_A; if its pivot is <= EPS_ZERO (D_j
//      depends on D_A) follow the null-space direction p (D_{A+j}ᵀ p = 0, p_j = 1) of the
//      dual, which decreases the dual objective linearly, until an inequality multiplier
//      of A reaches 0; remove that row and retry the add. If no multiplier blocks, the
//      dual is unbounded: the QP is infeasible.
// Equality rows are added first; one that depends on the earlier ones is consistent
// (then redundant, left out) or makes the QP infeasible.
// Numerical breakdown (only seen on (near-)infeasible, badly conditioned problems, where
// the multipliers grow without bound): a dependent add whose null-space direction is not
// a descent direction of the dual, or a full working set (k = nz) whose pivot claims
// independence, stops with STATUS_SOLVER_ERROR instead of cycling to the cap.
// Iteration cap: STATUS_MAX_ITERATIONS with z = z0 + L⁻ᵀ v, v = -D_Aᵀλ of the current
// dual iterate (it satisfies the working-set rows but not necessarily the others); the
// step clips its first move to the input and move bounds.
//
// Warm start: `Work::flags` keeps the final working set of the previous solve. Unless
// `cold`, a solve starts from those inequality rows (added in index order, a row that
// is linearly dependent is dropped) with λ = 0; rows with negative multipliers then
// leave through step 2. M_A does not depend on θ, so this is always valid.

/// Status: solved (the KKT conditions hold to the tolerances).
pub const STATUS_SOLVED: i32 = 0;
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
/// Length of [`Data::dims`].
pub const DIMS_LEN: usize = 7;

/// Names of the index fields of [`Data`], in declaration order (they come first).
pub const DATA_INDEX_FIELDS: [&str; 1] = ["dims"];
/// Names of the real fields of [`Data`], in declaration order (after the index fields).
pub const DATA_REAL_FIELDS: [&str; 10] = [
    "z0_c", "z0_m", "d_c", "d_m", "d_rows", "lt_inv", "u_min", "u_max", "du_min", "du_max",
];
/// Names of the index fields of [`Work`], in declaration order (they come first).
pub const WORK_INDEX_FIELDS: [&str; 2] = ["active", "flags"];
/// Names of the real fields of [`Work`], in declaration order (after the index fields).
pub const WORK_REAL_FIELDS: [&str; 9] = ["z", "z0", "d", "v", "lam", "lam_star", "dir", "l", "dl"];

/// The offline (baked) data of one controller. Matrices are row-major. With
/// `nrow = neq + nc`, rows `0..neq` are the equality rows and `neq..nrow` the
/// inequality rows.
pub struct Data<'a> {
    /// `[n, m, nz, neq, nc, nθ, max_iter]` (see the `DIM_*` constants).
    pub dims: &'a [usize],
    /// Constant part of the unconstrained minimiser z0(θ) = -H⁻¹(f0 + Fθ) (nz).
    pub z0_c: &'a [Real],
    /// Parametric part of z0(θ) (nz × nθ).
    pub z0_m: &'a [Real],
    /// Constant part of the least-distance rhs d(θ) (nrow), rows scaled like `d_rows`.
    pub d_c: &'a [Real],
    /// Parametric part of d(θ) (nrow × nθ).
    pub d_m: &'a [Real],
    /// The least-distance rows D = [G_eq; G] L⁻ᵀ, each of unit length or zero (nrow × nz).
    pub d_rows: &'a [Real],
    /// L⁻ᵀ with H = L Lᵀ (nz × nz, upper triangular): z = z0 + L⁻ᵀ v.
    pub lt_inv: &'a [Real],
    /// Input lower bounds (m), `-inf` where none.
    pub u_min: &'a [Real],
    /// Input upper bounds (m), `+inf` where none.
    pub u_max: &'a [Real],
    /// Input-move lower bounds (m), `-inf` where none.
    pub du_min: &'a [Real],
    /// Input-move upper bounds (m), `+inf` where none.
    pub du_max: &'a [Real],
}

/// All mutable state of one controller (lengths in terms of [`Data::dims`]).
pub struct Work<'a> {
    /// Rows of the working set by position (nz).
    pub active: &'a mut [usize],
    /// Per row (nrow): nonzero when the row is in the working set; kept between solves
    /// as the warm start. All zeros is a cold start.
    pub flags: &'a mut [usize],
    /// The solution z of the last solve (nz); zeros after an error.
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

/// Row `r` of a row-major matrix with `w` columns (empty when out of range).
#[inline(always)]
fn row(a: &[Real], r: usize, w: usize) -> &[Real] {
    match a.get(r * w..r * w + w) {
        Some(s) => s,
        None => &[],
    }
}

#[inline(always)]
fn dot(a: &[Real], b: &[Real]) -> Real {
    let mut s: Real = 0.0;
    for (x, y) in a.iter().zip(b.iter()) {
        s += x * y;
    }
    s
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

/// Checks every slice of `data` and `work` against `data.dims`.
fn validate(data: &Data, work: &Work) -> Option<Dm> {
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
    let nrow = neq.checked_add(nc)?;
    let nm = n.checked_add(m)?;
    let nz1 = nz.checked_add(1)?;
    let ok = nm <= ntheta
        && m <= nz
        && data.z0_c.len() == nz
        && len_is(data.z0_m.len(), nz, ntheta)
        && data.d_c.len() == nrow
        && len_is(data.d_m.len(), nrow, ntheta)
        && len_is(data.d_rows.len(), nrow, nz)
        && len_is(data.lt_inv.len(), nz, nz)
        && data.u_min.len() == m
        && data.u_max.len() == m
        && data.du_min.len() == m
        && data.du_max.len() == m
        && work.active.len() == nz
        && work.flags.len() == nrow
        && work.z.len() == nz
        && work.z0.len() == nz
        && work.d.len() == nrow
        && work.v.len() == nz
        && work.lam.len() == nz
        && work.lam_star.len() == nz
        && work.dir.len() == nz
        && len_is(work.l.len(), nz1, nz)
        && work.dl.len() == nz;
    if ok {
        Some(Dm {
            n,
            m,
            nz,
            neq,
            nrow,
            ntheta,
            max_iter,
        })
    } else {
        None
    }
}

/// `out = c + M θ` with θ = (x, u_prev, r), M row-major with nθ columns.
fn affine(
    c: &[Real],
    mat: &[Real],
    ntheta: usize,
    th: (&[Real], &[Real], &[Real]),
    out: &mut [Real],
) {
    for (i, o) in out.iter_mut().enumerate() {
        let mr = row(mat, i, ntheta);
        let mut s = at(c, i);
        for (a, b) in mr
            .iter()
            .zip(th.0.iter().chain(th.1.iter()).chain(th.2.iter()))
        {
            s += a * b;
        }
        *o = s;
    }
}

/// Computes row `k` of L for appending row `j` to a working set of size `k`:
/// `L_A Δ_A r = D_A D_jᵀ`, stored as row k of `work.l`; returns the pivot
/// `δ = D_j D_jᵀ - rᵀ Δ_A r`.
fn new_row(data: &Data, work: &mut Work, dm: Dm, k: usize, j: usize) -> Real {
    let nz = dm.nz;
    let dj = row(data.d_rows, j, nz);
    let base = k * nz;
    for p in 0..k {
        let ap = ati(work.active, p);
        put(work.l, base + p, dot(row(data.d_rows, ap, nz), dj));
    }
    for p in 0..k {
        let mut s = at(work.l, base + p);
        for q in 0..p {
            s -= at(work.l, p * nz + q) * at(work.l, base + q);
        }
        put(work.l, base + p, s);
    }
    let mut delta = dot(dj, dj);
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
    for p in (0..k).rev() {
        let mut s = -at(work.l, base + p);
        for q in p + 1..k {
            s -= at(work.l, q * nz + p) * at(work.dir, q);
        }
        put(work.dir, p, s);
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
    let nz = dm.nz;
    for p in 0..k {
        let mut s = -at(work.d, ati(work.active, p));
        for q in 0..p {
            s -= at(work.l, p * nz + q) * at(work.lam_star, q);
        }
        put(work.lam_star, p, s);
    }
    for p in 0..k {
        let y = at(work.lam_star, p) / at(work.dl, p);
        put(work.lam_star, p, y);
    }
    for p in (0..k).rev() {
        let mut s = at(work.lam_star, p);
        for q in p + 1..k {
            s -= at(work.l, q * nz + p) * at(work.lam_star, q);
        }
        put(work.lam_star, p, s);
    }
}

/// `v = -D_Aᵀ λ` over the first k positions.
fn primal_v(data: &Data, work: &mut Work, dm: Dm, k: usize) {
    fill(work.v, 0.0);
    for p in 0..k {
        let lp = at(work.lam, p);
        let dr = row(data.d_rows, ati(work.active, p), dm.nz);
        for (vi, di) in work.v.iter_mut().zip(dr.iter()) {
            *vi -= lp * di;
        }
    }
}

/// `z = z0 + L⁻ᵀ v`; false when z is not finite (z is then zeroed).
fn primal_z(data: &Data, work: &mut Work, dm: Dm) -> bool {
    for (i, zi) in work.z.iter_mut().enumerate() {
        *zi = at(work.z0, i) + dot(row(data.lt_inv, i, dm.nz), work.v);
    }
    if all_finite(work.z) {
        true
    } else {
        fill(work.z, 0.0);
        false
    }
}

/// The solver proper on validated dimensions; the result is in `work.z`.
fn solve_parts(
    data: &Data,
    work: &mut Work,
    dm: Dm,
    th: (&[Real], &[Real], &[Real]),
    max_iter: usize,
    cold: bool,
) -> (i32, u32) {
    if !all_finite(th.0) || !all_finite(th.1) || !all_finite(th.2) {
        fill(work.z, 0.0);
        return (STATUS_NON_FINITE, 0);
    }
    affine(data.z0_c, data.z0_m, dm.ntheta, th, work.z0);
    affine(data.d_c, data.d_m, dm.ntheta, th, work.d);
    if !all_finite(work.z0) || !all_finite(work.d) {
        fill(work.z, 0.0);
        return (STATUS_SOLVER_ERROR, 0);
    }
    fill(work.v, 0.0);
    if dm.nrow == 0 {
        if primal_z(data, work, dm) {
            return (STATUS_SOLVED, 0);
        }
        return (STATUS_SOLVER_ERROR, 0);
    }
    let nz = dm.nz;
    let neq = dm.neq;
    let nrow = dm.nrow;

    // The initial working set: every independent equality row, then the warm start.
    let mut k = 0usize;
    for i in 0..neq {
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
                fill(work.z, 0.0);
                return (STATUS_INFEASIBLE, 0);
            }
        }
    }
    for i in neq..nrow {
        if cold || ati(work.flags, i) == 0 {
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
    fill(work.lam, 0.0);

    let mut iter = 0usize;
    while iter < max_iter {
        iter += 1;
        ldl_solve(work, dm, k);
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
            k -= 1;
            continue;
        }
        // 3. Full step; look for the most violated inequality row.
        for p in 0..k {
            put(work.lam, p, at(work.lam_star, p));
        }
        primal_v(data, work, dm, k);
        let mut vmax: Real = 0.0;
        for vi in work.v.iter() {
            let a = absr(*vi);
            if a > vmax {
                vmax = a;
            }
        }
        let mut add = nrow;
        let mut worst: Real = 0.0;
        for j in neq..nrow {
            if ati(work.flags, j) != 0 {
                continue;
            }
            let dj = at(work.d, j);
            let viol = dot(row(data.d_rows, j, nz), work.v) - dj;
            if viol > EPS_FEAS * (1.0 + absr(dj) + vmax) && (add == nrow || viol > worst) {
                add = j;
                worst = viol;
            }
        }
        if add == nrow {
            if primal_z(data, work, dm) {
                return (STATUS_SOLVED, iter_u32(iter));
            }
            return (STATUS_SOLVER_ERROR, iter_u32(iter));
        }
        // Add `add`, stepping along null-space directions while it is dependent.
        let mut lam_j: Real = 0.0;
        let mut added = false;
        for _attempt in 0..=nz {
            let delta = new_row(data, work, dm, k, add);
            if k < nz && delta > EPS_ZERO {
                append(work, k, add, delta, lam_j);
                k += 1;
                added = true;
                break;
            }
            if delta > EPS_ZERO {
                // k == nz yet the pivot says independent: the factorisation has lost
                // all accuracy (M_A numerically singular, huge multipliers).
                fill(work.z, 0.0);
                return (STATUS_SOLVER_ERROR, iter_u32(iter));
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
                return (STATUS_SOLVER_ERROR, iter_u32(iter));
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
                return (STATUS_INFEASIBLE, iter_u32(iter));
            }
            for p in 0..k {
                put(work.lam, p, at(work.lam, p) + t * at(work.dir, p));
            }
            put(work.lam, blk, 0.0);
            clip_lam(work, neq, k);
            lam_j += t;
            remove(work, dm, k, blk);
            k -= 1;
        }
        if !added {
            fill(work.z, 0.0);
            return (STATUS_SOLVER_ERROR, iter_u32(iter));
        }
    }
    // The cap: the primal candidate of the current dual iterate.
    primal_v(data, work, dm, k);
    if primal_z(data, work, dm) {
        return (STATUS_MAX_ITERATIONS, iter_u32(iter));
    }
    (STATUS_SOLVER_ERROR, iter_u32(iter))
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

/// Solves the QP at `theta` (length nθ) with at most `max_iter` iterations; the solution
/// is left in `work.z` (zeros on an error). `cold` ignores the warm start kept in
/// `work.flags`. Returns (status, iterations); see the `STATUS_*` constants.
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
    solve_parts(data, work, dm, (x, up, r), max_iter, cold)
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
    let (st, it) = solve_parts(data, work, dm, (x, u_prev, r), dm.max_iter, cold);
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
