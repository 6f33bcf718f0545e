//! The maximal admissible (positively invariant) set of the LQR closed loop
//! (Gilbert & Tan 1991), in deviation coordinates `e = x - xs`.
//!
//! Beyond the horizon the input is `u = us + K e` and `e+ = (A + B K) e = A_K e`. Every
//! constraint of the problem becomes a *base row* `m_i' e <= b_i - sx_i' xs - su_i' us`:
//!
//! * u bounds: `±K_i e <= ±bound ∓ us_i`;
//! * du bounds on the LQR tail moves `u+ - u = K (A_K - I) e` (no shift);
//! * x box `±e_i <= ±bound ∓ xs_i`, x polyhedron `P e <= q - P xs`;
//! * y bounds on `(C + D K) e <= ±bound ∓ (C xs + D us)` and, when D ≠ 0, also on
//!   `C e` (the terminal-stage output `C x_N`).
//!
//! The set is `{ e : m_i' A_K^t e <= b_i - shift_i  for all i and t >= 0 }`, finitely
//! determined when A_K is stable and the rhs is strictly positive. The construction
//! works on the *shape* `m_i' A_K^t` and decides redundancy (by LPs, `qp::ipm`) for
//! a finite list of **candidate targets**: r = 0 and every trajectory point, each kept
//! only when its rhs is strictly positive (the target lies strictly inside all
//! constraints). A row is kept when it is non-redundant for at least one candidate;
//! the index t* is the first t for which every row of step t+1 is redundant for every
//! candidate. The final rows keep their shift, so in the QP they move with the target
//! `(xs_N, us_N)` of θ.
//!
//! **Targets that move online (REFERENCE §5).** With a disturbance model or measured
//! disturbances the target moves with d̂(k) and v(k), so no finite list of candidates
//! covers it. The set is then the maximal admissible set of the *extended* system
//! `(e, w)`, `e+ = A_K e`, `w+ = w`, with `w = (d, v, r)` the held target parameter:
//! every base row reads `m_i' e + s_i' w <= b_i` (the shift `sx_i' xs + su_i' us +
//! so_i' yo` written in w, yo = Dv v + Cd d̂ the output offset), and w is kept in the
//! steady-state admissible set tightened by [`TARGET_CONTRACTION`] about an interior
//! point w_c (the Chebyshev-like centre maximising the smallest relative slack):
//! `s_i' w <= b_i - (1 - λ)(b_i - s_i' w_c)`. Redundancy and t* are decided by LPs in
//! the joint space (e, w), so for *every* held target in that tightened set the slice
//! `{e : (e, w) ∈ O}` is exactly its maximal admissible set (Gilbert & Tan's finite
//! determination needs the strict tightening). Targets in the outer band
//! (1 − λ of the admissible range) keep the rows, which stay admissible but are not
//! guaranteed invariant there.
//!
//! **Limitation.** For a target that is not a candidate (e.g. an interpolated ramp
//! value, or any θ-dependent target outside the trajectory points) redundancy and t*
//! were decided for other right-hand sides: the set used is then the finite
//! intersection `O_{t*}` for that target, which contains the true maximal admissible
//! set but may not be exactly invariant for it.

use nalgebra::{DMatrix, DVector};

use super::QpError;
use super::lp::{lp_argmax, lp_max};
use crate::problem::Problem;

/// Cap on the determination index t*; beyond it [`QpError::InvariantSetNotFinite`].
pub const MAX_INVARIANT_INDEX: usize = 100;

/// Work budget of the construction, in units of `rows · dim²` of the redundancy LPs:
/// every LP adds `(rows + 1) · dim²` times the number of candidate targets it is solved
/// for. Measured on the 2-core reference machine (`mpc-gen check`, CPU time), 5 to 6
/// million units take a second: n = 12 with every state and input bounded used 7.5e6
/// (1.5 s), n = 16 6.9e7 (14 s), n = 20 9.2e7 (15 s), while n = 24 needs several times
/// the budget (the issue's 407 s). So the set's construction is bounded to about 20 s
/// of computation; beyond it [`QpError::InvariantSetTooCostly`].
pub const INVARIANT_WORK_BUDGET: u64 = 100_000_000;

/// A row is redundant when its maximum over the other rows is at most
/// `b_i + REDUNDANCY_TOL · (1 + |b_i|)`.
pub const REDUNDANCY_TOL: f64 = 1e-9;

/// A candidate target is admissible when every base rhs exceeds
/// `ADMISSIBLE_MARGIN · (1 + |b_i|)`.
pub const ADMISSIBLE_MARGIN: f64 = 1e-9;

/// λ of the extended construction (targets that move online, REFERENCE §5): the held target
/// is kept in the admissible steady states contracted by λ about an interior point.
/// 0.99 keeps 99 % of every constraint's range for the target while making the set
/// finitely determined (λ = 1 would not be).
pub const TARGET_CONTRACTION: f64 = 0.99;

/// The invariant terminal set `{ e : rows e <= rhs - shift_x xs - shift_u us }`.
#[derive(Debug, Clone, PartialEq)]
pub struct InvariantSet {
    /// Row normals on `e = x_N - xs_N` (nr × n).
    pub rows: DMatrix<f64>,
    /// Right-hand side for the zero target (nr).
    pub rhs: DVector<f64>,
    /// Target shift on xs (nr × n).
    pub shift_x: DMatrix<f64>,
    /// Target shift on us (nr × m).
    pub shift_u: DMatrix<f64>,
    /// Shift on the output offset yo = Dv v + Cd d̂ (nr × p; zero without REFERENCE §5).
    pub shift_o: DMatrix<f64>,
    /// Determination index t*: the set is the constraints on `A_K^t e`, t = 0..t*.
    pub index: usize,
    /// For each row, the base constraint it comes from and its power t.
    pub origin: Vec<(usize, usize)>,
    /// Number of base rows (constraints at t = 0, after de-duplication).
    pub base_rows: usize,
    /// Number of candidate targets redundancy was decided for (0 for the extended
    /// construction, which decides it for every target in the contracted set).
    pub candidates: usize,
    /// True when the set was built on the extended system (e, w) (REFERENCE §5 targets).
    pub extended: bool,
}

impl InvariantSet {
    /// Number of rows.
    pub fn len(&self) -> usize {
        self.rows.nrows()
    }

    /// True when the set is the whole space (no constraints).
    pub fn is_empty(&self) -> bool {
        self.rows.nrows() == 0
    }

    /// The right-hand side for the target (xs, us).
    pub fn rhs_for(&self, xs: &DVector<f64>, us: &DVector<f64>) -> DVector<f64> {
        &self.rhs - &self.shift_x * xs - &self.shift_u * us
    }

    /// True when `e` satisfies every row for the target (xs, us) up to `tol`.
    pub fn contains(
        &self,
        e: &DVector<f64>,
        xs: &DVector<f64>,
        us: &DVector<f64>,
        tol: f64,
    ) -> bool {
        let r = &self.rows * e - self.rhs_for(xs, us);
        r.iter().all(|v| *v <= tol)
    }
}

/// One constraint of the closed loop at t = 0.
#[derive(Clone, PartialEq)]
pub(crate) struct BaseRow {
    pub(crate) normal: DVector<f64>,
    pub(crate) sx: DVector<f64>,
    pub(crate) su: DVector<f64>,
    pub(crate) so: DVector<f64>,
    pub(crate) b: f64,
}

pub(crate) fn base_rows(problem: &Problem) -> Vec<BaseRow> {
    let n = problem.nx();
    let m = problem.nu();
    let p = problem.ny();
    let k = &problem.k_lqr;
    let ak = &problem.a + &problem.b * k;
    let cons = &problem.constraints;
    let mut out: Vec<BaseRow> = Vec::new();
    let zm = DVector::zeros(m);
    let zp = DVector::zeros(p);
    let mut push =
        |normal: DVector<f64>, sx: DVector<f64>, su: DVector<f64>, so: DVector<f64>, b: f64| {
            if !b.is_finite() {
                return;
            }
            let row = BaseRow {
                normal,
                sx,
                su,
                so,
                b,
            };
            if !out.contains(&row) {
                out.push(row);
            }
        };
    // Upper and lower bound rows of `mat e` with shift (sxm xs + sum us + som yo).
    let mut bounds_rows = |mat: &DMatrix<f64>,
                           sxm: &DMatrix<f64>,
                           sum: &DMatrix<f64>,
                           som: &DMatrix<f64>,
                           min: &DVector<f64>,
                           max: &DVector<f64>| {
        for i in 0..mat.nrows().min(min.len()).min(max.len()) {
            let nrm = mat.row(i).transpose();
            let sx = sxm.row(i).transpose();
            let su = sum.row(i).transpose();
            let so = som.row(i).transpose();
            push(nrm.clone(), sx.clone(), su.clone(), so.clone(), max[i]);
            push(-nrm, -sx, -su, -so, -min[i]);
        }
    };
    let zero_nm = DMatrix::zeros(m, n);
    let zero_mm = DMatrix::zeros(m, m);
    let zero_mp = DMatrix::zeros(m, p);
    if let Some(ub) = &cons.u {
        bounds_rows(
            k,
            &zero_nm,
            &DMatrix::identity(m, m),
            &zero_mp,
            &ub.min,
            &ub.max,
        );
    }
    if let Some(db) = &cons.du {
        let kd = k * (&ak - DMatrix::identity(n, n));
        bounds_rows(&kd, &zero_nm, &zero_mm, &zero_mp, &db.min, &db.max);
    }
    if let Some(xb) = &cons.x {
        let id = DMatrix::identity(n, n);
        bounds_rows(
            &id,
            &id,
            &DMatrix::zeros(n, m),
            &DMatrix::zeros(n, p),
            &xb.min,
            &xb.max,
        );
    }
    if let Some(yb) = &cons.y {
        let ck = &problem.c + &problem.d * k;
        let eye = DMatrix::identity(p, p);
        bounds_rows(&ck, &problem.c, &problem.d, &eye, &yb.min, &yb.max);
        bounds_rows(
            &problem.c,
            &problem.c,
            &DMatrix::zeros(p, m),
            &eye,
            &yb.min,
            &yb.max,
        );
    }
    if let Some(poly) = &cons.x_poly {
        for i in 0..poly.p.nrows().min(poly.q.len()) {
            let nrm = poly.p.row(i).transpose();
            push(nrm.clone(), nrm, zm.clone(), zp.clone(), poly.q[i]);
        }
    }
    out
}

/// The maps of the held target parameter `w = (d, v, r)` (nd + nv + p) of REFERENCE §5 to
/// the target and the output offset: `xs = mx w`, `us = mu w`, `yo = mo w`.
pub(crate) fn target_maps(problem: &Problem) -> (DMatrix<f64>, DMatrix<f64>, DMatrix<f64>) {
    let (n, m, p) = (problem.nx(), problem.nu(), problem.ny());
    let (nd, nv) = (problem.nd(), problem.nv());
    let nw = nd + nv + p;
    // T [xs; us] = [Bd d + Bv v; r - Cd d - Dv v].
    let mut rhs = DMatrix::zeros(n + p, nw);
    rhs.view_mut((0, 0), (n, nd)).copy_from(&problem.bd());
    rhs.view_mut((0, nd), (n, nv)).copy_from(&problem.bv());
    rhs.view_mut((n, 0), (p, nd)).copy_from(&(-problem.cd()));
    rhs.view_mut((n, nd), (p, nv)).copy_from(&(-problem.dv()));
    rhs.view_mut((n, nd + nv), (p, p)).fill_with_identity();
    let t = &problem.ssto_full * rhs;
    let mut mo = DMatrix::zeros(p, nw);
    mo.view_mut((0, 0), (p, nd)).copy_from(&problem.cd());
    mo.view_mut((0, nd), (p, nv)).copy_from(&problem.dv());
    (t.rows(0, n).into_owned(), t.rows(n, m).into_owned(), mo)
}

/// Builds the invariant terminal set of the problem (see the module documentation).
///
/// Without any finite x, u, du, y constraint the set is the whole space (no rows,
/// index 0). Errors: [`QpError::InvariantSetNoAdmissibleTarget`] when no candidate
/// target is strictly admissible, [`QpError::InvariantSetNotFinite`] when the
/// construction does not terminate within [`MAX_INVARIANT_INDEX`] steps.
pub fn invariant_set(problem: &Problem) -> Result<InvariantSet, QpError> {
    let n = problem.nx();
    let m = problem.nu();
    let base = base_rows(problem);
    if base.is_empty() {
        return Ok(InvariantSet {
            rows: DMatrix::zeros(0, n),
            rhs: DVector::zeros(0),
            shift_x: DMatrix::zeros(0, n),
            shift_u: DMatrix::zeros(0, m),
            shift_o: DMatrix::zeros(0, problem.ny()),
            index: 0,
            origin: Vec::new(),
            base_rows: 0,
            candidates: 0,
            extended: false,
        });
    }
    if problem.nd() + problem.nv() > 0 {
        return extended_set(problem, &base);
    }

    // Candidate targets: r = 0 and the trajectory points, strictly admissible only.
    let mut refs = vec![DVector::zeros(problem.ny())];
    if let Some(t) = &problem.trajectory {
        refs.extend(t.points.iter().cloned());
    }
    let mut cand_rhs: Vec<DVector<f64>> = Vec::new();
    for r in &refs {
        let t = &problem.ssto_map * r;
        let xs = t.rows(0, n).into_owned();
        let us = t.rows(n, m).into_owned();
        let rhs = DVector::from_iterator(
            base.len(),
            base.iter().map(|br| br.b - br.sx.dot(&xs) - br.su.dot(&us)),
        );
        let ok = rhs
            .iter()
            .zip(base.iter())
            .all(|(v, br)| *v > ADMISSIBLE_MARGIN * (1.0 + br.b.abs()));
        if ok && !cand_rhs.contains(&rhs) {
            cand_rhs.push(rhs);
        }
    }
    if cand_rhs.is_empty() {
        return Err(QpError::InvariantSetNoAdmissibleTarget);
    }

    let per_lp = cand_rhs.len() as u64;
    let kept_index = determine(problem, &base, n, per_lp, |row, bi, kept: &[&KeptRow]| {
        let others: Vec<(&DVector<f64>, usize)> = kept.iter().map(|(r, b, _)| (r, *b)).collect();
        redundant_for_all(row, bi, &others, &cand_rhs)
    })?;
    let (kept, index) = kept_index;

    Ok(assemble(
        problem,
        &base,
        &kept,
        index,
        cand_rhs.len(),
        false,
    ))
}

/// A kept row of the set: its normal, the base row it comes from and the power t.
type KeptRow = (DVector<f64>, usize, usize);

/// Gilbert & Tan's determination on the rows `m_i' A_K^t` of the base rows: a row is
/// kept unless `redundant(row, base index, the kept rows)` says the kept ones imply
/// it; t* is the first t whose step t + 1 adds nothing. A final pass drops the rows
/// that later ones made redundant. Returns the kept rows and t*.
///
/// `dim` is the LP's dimension and `per_lp` the number of LPs one redundancy test
/// solves (the candidate targets): with them every test is charged against
/// [`INVARIANT_WORK_BUDGET`], and the construction stops with
/// [`QpError::InvariantSetTooCostly`] as soon as the budget is spent. On a terminal,
/// stderr shows the progress (step t, rows, share of the budget).
fn determine(
    problem: &Problem,
    base: &[BaseRow],
    dim: usize,
    per_lp: u64,
    redundant: impl Fn(&DVector<f64>, usize, &[&KeptRow]) -> bool,
) -> Result<(Vec<KeptRow>, usize), QpError> {
    let ak = &problem.a + &problem.b * &problem.k_lqr;
    let mut kept: Vec<KeptRow> = Vec::new();
    let mut cur: Vec<DVector<f64>> = base.iter().map(|br| br.normal.clone()).collect();
    let mut index = None;
    let mut budget = Budget::new(dim, per_lp);
    for t in 0..=MAX_INVARIANT_INDEX + 1 {
        let mut any_new = false;
        for (i, row) in cur.iter().enumerate() {
            budget.charge(kept.len(), t)?;
            let others: Vec<&KeptRow> = kept.iter().collect();
            if !redundant(row, i, &others) {
                kept.push((row.clone(), i, t));
                any_new = true;
            }
        }
        if t > 0 && !any_new {
            index = Some(t - 1);
            break;
        }
        cur = cur.iter().map(|r| ak.tr_mul(r)).collect();
    }
    let Some(index) = index else {
        budget.done();
        return Err(QpError::InvariantSetNotFinite {
            limit: MAX_INVARIANT_INDEX,
        });
    };
    // Final pass: drop rows made redundant by later ones.
    let mut i = 0;
    while i < kept.len() {
        budget.charge(kept.len(), index + 1)?;
        let others: Vec<&KeptRow> = kept
            .iter()
            .enumerate()
            .filter(|(j, _)| *j != i)
            .map(|(_, k)| k)
            .collect();
        if redundant(&kept[i].0, kept[i].1, &others) {
            kept.remove(i);
        } else {
            i += 1;
        }
    }
    budget.done();
    Ok((kept, index))
}

/// The work account of [`determine`] (see [`INVARIANT_WORK_BUDGET`]).
struct Budget {
    dim2: u64,
    per_lp: u64,
    spent: u64,
    /// Progress on stderr (only when it is a terminal).
    show: bool,
    shown: u64,
}

impl Budget {
    fn new(dim: usize, per_lp: u64) -> Self {
        use std::io::IsTerminal;
        let d = dim as u64;
        Budget {
            dim2: d.saturating_mul(d),
            per_lp: per_lp.max(1),
            spent: 0,
            show: std::io::stderr().is_terminal(),
            shown: 0,
        }
    }

    /// Charges one redundancy test against `kept` rows at step `t`; the error once the
    /// budget is spent.
    fn charge(&mut self, kept: usize, t: usize) -> Result<(), QpError> {
        let rows = kept as u64 + 1;
        self.spent = self
            .spent
            .saturating_add(rows.saturating_mul(self.dim2).saturating_mul(self.per_lp));
        if self.show {
            let pct = self.spent.saturating_mul(100) / INVARIANT_WORK_BUDGET;
            if pct > self.shown {
                self.shown = pct;
                eprint!(
                    "\rinvariant terminal set: step {t}, {kept} rows, {}% of the work budget ",
                    pct.min(100)
                );
            }
        }
        if self.spent > INVARIANT_WORK_BUDGET {
            self.done();
            return Err(QpError::InvariantSetTooCostly {
                step: t,
                rows: kept,
                dim: self.dim2.isqrt() as usize,
            });
        }
        Ok(())
    }

    /// Clears the progress line.
    fn done(&mut self) {
        if self.show && self.shown > 0 {
            eprint!("\r{:78}\r", "");
            self.shown = 0;
        }
    }
}

/// The set from the kept rows `(normal, base index, power)`.
fn assemble(
    problem: &Problem,
    base: &[BaseRow],
    kept: &[(DVector<f64>, usize, usize)],
    index: usize,
    candidates: usize,
    extended: bool,
) -> InvariantSet {
    let (n, m, p) = (problem.nx(), problem.nu(), problem.ny());
    let nr = kept.len();
    let mut rows = DMatrix::zeros(nr, n);
    let mut rhs = DVector::zeros(nr);
    let mut shift_x = DMatrix::zeros(nr, n);
    let mut shift_u = DMatrix::zeros(nr, m);
    let mut shift_o = DMatrix::zeros(nr, p);
    let mut origin = Vec::with_capacity(nr);
    for (r, (normal, bi, t)) in kept.iter().enumerate() {
        rows.row_mut(r).copy_from(&normal.transpose());
        rhs[r] = base[*bi].b;
        shift_x.row_mut(r).copy_from(&base[*bi].sx.transpose());
        shift_u.row_mut(r).copy_from(&base[*bi].su.transpose());
        shift_o.row_mut(r).copy_from(&base[*bi].so.transpose());
        origin.push((*bi, *t));
    }
    InvariantSet {
        rows,
        rhs,
        shift_x,
        shift_u,
        shift_o,
        index,
        origin,
        base_rows: base.len(),
        candidates,
        extended,
    }
}

/// The extended construction (see the module documentation): rows and the held target
/// parameter w decided jointly, w in the admissible steady states contracted by
/// [`TARGET_CONTRACTION`].
fn extended_set(problem: &Problem, base: &[BaseRow]) -> Result<InvariantSet, QpError> {
    let shifts = target_shifts(base, &target_maps(problem));
    let wc = centre_lp(base, &shifts)?;
    extended_set_with(problem, base, &shifts, &wc, TARGET_CONTRACTION)
}

/// The shift of each base row written in the held parameter w, for the maps
/// `xs = mx w`, `us = mu w`, `yo = mo w`: `s_i = mx' sx_i + mu' su_i + mo' so_i`.
pub(crate) fn target_shifts(
    base: &[BaseRow],
    maps: &(DMatrix<f64>, DMatrix<f64>, DMatrix<f64>),
) -> Vec<DVector<f64>> {
    let (mx, mu, mo) = maps;
    base.iter()
        .map(|br| mx.tr_mul(&br.sx) + mu.tr_mul(&br.su) + mo.tr_mul(&br.so))
        .collect()
}

/// An interior target: maximise the smallest relative slack t (capped at 1) of the
/// base rows over w; [`QpError::InvariantSetNoAdmissibleTarget`] when it is not
/// positive.
fn centre_lp(base: &[BaseRow], shifts: &[DVector<f64>]) -> Result<DVector<f64>, QpError> {
    let nw = shifts.first().map_or(0, |s| s.len());
    let nb = base.len();
    let mut a = DMatrix::zeros(nb + 1, nw + 1);
    let mut b = DVector::zeros(nb + 1);
    for (i, br) in base.iter().enumerate() {
        a.view_mut((i, 0), (1, nw))
            .copy_from(&shifts[i].transpose());
        a[(i, nw)] = 1.0 + br.b.abs();
        b[i] = br.b;
    }
    a[(nb, nw)] = 1.0;
    b[nb] = 1.0;
    let mut c = DVector::zeros(nw + 1);
    c[nw] = 1.0;
    let (slack, arg) = lp_argmax(&c, &a, &b).map_err(QpError::Lp)?;
    if slack <= ADMISSIBLE_MARGIN {
        return Err(QpError::InvariantSetNoAdmissibleTarget);
    }
    Ok(arg.rows(0, nw).into_owned())
}

/// The maximal admissible set of the extended system `(e, w)`, `e+ = A_K e`, `w+ = w`,
/// for the base rows with shifts `shifts` (on w) and w kept in the admissible steady
/// states contracted by `lambda` about the interior point `wc`:
/// `s_i' w <= b_i - (1 - λ)(b_i - s_i' w_c)`. The set's rows read
/// `rows e + (shift_x mx + shift_u mu + shift_o mo) w <= rhs`.
pub(crate) fn extended_set_with(
    problem: &Problem,
    base: &[BaseRow],
    shifts: &[DVector<f64>],
    wc: &DVector<f64>,
    lambda: f64,
) -> Result<InvariantSet, QpError> {
    let n = problem.nx();
    let nw = wc.len();
    let w_rows: Vec<(DVector<f64>, f64)> = base
        .iter()
        .zip(shifts.iter())
        .filter(|(_, s)| s.iter().any(|v| *v != 0.0))
        .map(|(br, s)| {
            let bt = br.b - (1.0 - lambda) * (br.b - s.dot(wc));
            (s.clone(), bt)
        })
        .collect();
    let joint = |normal: &DVector<f64>, i: usize| {
        let mut r = DVector::zeros(n + nw);
        r.rows_mut(0, n).copy_from(normal);
        r.rows_mut(n, nw).copy_from(&shifts[i]);
        r
    };
    let (kept, index) = determine(problem, base, n + nw, 1, |row, bi, kept: &[&KeptRow]| {
        let others: Vec<(DVector<f64>, f64)> = kept
            .iter()
            .map(|(r, b, _)| (joint(r, *b), base[*b].b))
            .collect();
        redundant_joint(&joint(row, bi), base[bi].b, &others, &w_rows)
    })?;
    Ok(assemble(problem, base, &kept, index, 0, true))
}

/// True when `row' (e, w) <= b` is implied by `others` and the target rows. An LP
/// failure (unbounded or inaccurate) counts as non-redundant (the row is kept).
fn redundant_joint(
    row: &DVector<f64>,
    b: f64,
    others: &[(DVector<f64>, f64)],
    w_rows: &[(DVector<f64>, f64)],
) -> bool {
    if row.iter().all(|v| *v == 0.0) {
        return b >= 0.0;
    }
    let dim = row.len();
    let nw = w_rows.first().map_or(0, |(s, _)| s.len());
    let nr = others.len() + w_rows.len() + 1;
    let mut a = DMatrix::zeros(nr, dim);
    let mut rhs = DVector::zeros(nr);
    for (k, (r, ob)) in others.iter().enumerate() {
        a.row_mut(k).copy_from(&r.transpose());
        rhs[k] = *ob;
    }
    for (k, (s, bt)) in w_rows.iter().enumerate() {
        let kk = others.len() + k;
        a.view_mut((kk, dim - nw), (1, nw))
            .copy_from(&s.transpose());
        rhs[kk] = *bt;
    }
    a.row_mut(nr - 1).copy_from(&row.transpose());
    rhs[nr - 1] = b + 1.0;
    match lp_max(row, &a, &rhs) {
        Ok(v) => v <= b + REDUNDANCY_TOL * (1.0 + b.abs()),
        Err(_) => false,
    }
}

/// True when `row' e <= rhs_c[base]` is implied by `others` for every candidate rhs.
/// An LP failure counts as non-redundant (the row is kept: always safe).
fn redundant_for_all(
    row: &DVector<f64>,
    base: usize,
    others: &[(&DVector<f64>, usize)],
    cand_rhs: &[DVector<f64>],
) -> bool {
    if row.iter().all(|v| *v == 0.0) {
        // 0 <= rhs > 0 for every admissible candidate.
        return true;
    }
    let n = row.len();
    let nr = others.len() + 1;
    let mut a = DMatrix::zeros(nr, n);
    for (k, (r, _)) in others.iter().enumerate() {
        a.row_mut(k).copy_from(&r.transpose());
    }
    a.row_mut(nr - 1).copy_from(&row.transpose());
    cand_rhs.iter().all(|rc| {
        let bi = rc[base];
        let mut b = DVector::zeros(nr);
        for (k, (_, ob)) in others.iter().enumerate() {
            b[k] = rc[*ob];
        }
        b[nr - 1] = bi + 1.0;
        match lp_max(row, &a, &b) {
            Ok(v) => v <= bi + REDUNDANCY_TOL * (1.0 + bi.abs()),
            Err(_) => false,
        }
    })
}

#[cfg(test)]
mod tests {
    use super::super::testutil::*;
    use super::*;

    #[test]
    fn no_constraints_is_whole_space() {
        let pb = double_integrator(5);
        let set = invariant_set(&pb).expect("set");
        assert!(set.is_empty());
        assert_eq!(set.index, 0);
    }

    #[test]
    fn invariant_set_is_invariant_and_admissible() {
        let mut pb = double_integrator(5);
        pb.constraints.u = Some(bounds(&[-1.0], &[1.0]));
        pb.constraints.x = Some(bounds(&[-5.0, -2.0], &[5.0, 2.0]));
        let set = invariant_set(&pb).expect("set");
        assert!(!set.is_empty());
        assert!(set.index >= 1, "index {}", set.index);
        let ak = &pb.a + &pb.b * &pb.k_lqr;
        let xs = DVector::zeros(2);
        let us = DVector::zeros(1);
        let mut rng = Rng::new(11);
        let mut inside = 0;
        for _ in 0..400 {
            let e = rng.vector(2, 3.0);
            if !set.contains(&e, &xs, &us, 0.0) {
                continue;
            }
            inside += 1;
            let u = &pb.k_lqr * &e;
            assert!(u[0].abs() <= 1.0 + 1e-9);
            assert!(e[0].abs() <= 5.0 + 1e-9 && e[1].abs() <= 2.0 + 1e-9);
            let next = &ak * &e;
            assert!(set.contains(&next, &xs, &us, 1e-8));
        }
        assert!(inside > 10, "only {inside} samples inside");
    }

    #[test]
    fn shifts_with_the_target_and_checks_candidates() {
        let mut pb = double_integrator(5);
        pb.constraints.u = Some(bounds(&[-1.0], &[1.0]));
        pb.constraints.y = Some(bounds(&[-3.0], &[3.0]));
        // Target y = 2.5 is admissible, y = 4 is not (it is no candidate).
        set_trajectory(&mut pb, &[&[2.5], &[4.0]], 5, true);
        let set = invariant_set(&pb).expect("set");
        assert_eq!(set.candidates, 2);
        let t = &pb.ssto_map * DVector::from_element(1, 2.5);
        let (xs, us) = (t.rows(0, 2).into_owned(), t.rows(2, 1).into_owned());
        // e = 0 is inside for the target; the y rows tighten on the side of the bound.
        assert!(set.contains(&DVector::zeros(2), &xs, &us, 0.0));
        assert!(!set.contains(&DVector::from_column_slice(&[0.6, 0.0]), &xs, &us, 0.0));
        // Every target outside the constraints: no admissible candidate.
        pb.constraints.y = Some(bounds(&[1.0], &[3.0]));
        set_trajectory(&mut pb, &[&[4.0]], 1, true);
        assert_eq!(
            invariant_set(&pb),
            Err(QpError::InvariantSetNoAdmissibleTarget)
        );
    }

    /// The extended set (REFERENCE §5 targets): for random held (d, v, r) in the contracted
    /// target set, every sampled e inside the slice is admissible (u, x, y with the
    /// output offset) and A_K e stays inside: the slice is invariant for that target.
    #[test]
    fn extended_set_is_invariant_for_every_held_target() {
        let mut pb = double_integrator(5);
        pb.constraints.u = Some(bounds(&[-1.0], &[1.0]));
        pb.constraints.x = Some(bounds(&[-5.0, -2.0], &[5.0, 2.0]));
        pb.constraints.y = Some(bounds(&[-3.0], &[3.0]));
        let mut rng = Rng::new(5);
        add_disturbances(&mut pb, &mut rng, 1, 1);
        // An input disturbance model: Bd = B, Cd = 0 (nd = 1 = p, detectable).
        if let Some(e) = pb.estimator.as_mut() {
            e.bd = pb.b.clone();
            e.cd = DMatrix::zeros(1, 1);
        }
        let set = invariant_set(&pb).expect("set");
        assert!(set.extended && !set.is_empty());
        let (mx, mu, mo) = target_maps(&pb);
        let ak = &pb.a + &pb.b * &pb.k_lqr;
        let (mut tested, mut inside) = (0, 0);
        for _ in 0..200 {
            let w = rng.vector(3, 2.0);
            let (xs, us, yo) = (&mx * &w, &mu * &w, &mo * &w);
            let rhs = &set.rhs - &set.shift_x * &xs - &set.shift_u * &us - &set.shift_o * &yo;
            // Only targets strictly inside (0.9 of every range) are claimed.
            let ok_target = us[0].abs() <= 0.9
                && xs[0].abs() <= 4.5
                && xs[1].abs() <= 1.8
                && (pb.c.row(0).dot(&xs.transpose()) + yo[0]).abs() <= 2.7;
            if !ok_target {
                continue;
            }
            tested += 1;
            for _ in 0..40 {
                let e = rng.vector(2, 2.0);
                if (&set.rows * &e - &rhs).max() > 0.0 {
                    continue;
                }
                inside += 1;
                let x = &xs + &e;
                let u = &us + &pb.k_lqr * &e;
                assert!(u[0].abs() <= 1.0 + 1e-9, "u {u}");
                assert!(x[0].abs() <= 5.0 + 1e-9 && x[1].abs() <= 2.0 + 1e-9);
                let y = (&pb.c * &x)[0] + yo[0];
                assert!(y.abs() <= 3.0 + 1e-9, "y {y}");
                let next = &ak * &e;
                assert!((&set.rows * &next - &rhs).max() <= 1e-8, "not invariant");
            }
        }
        assert!(
            tested > 10 && inside > 50,
            "{tested} targets, {inside} points"
        );
    }

    #[test]
    fn not_finitely_determined_is_an_error() {
        // A rotation closed loop (not stable): every rotated row cuts the set.
        let mut pb = double_integrator(3);
        let (c, s) = (1.0f64.cos(), 1.0f64.sin());
        pb.a = DMatrix::from_row_slice(2, 2, &[c, -s, s, c]);
        pb.k_lqr = DMatrix::zeros(1, 2);
        pb.constraints.x = Some(bounds(&[-1.0, -1.0], &[1.0, 1.0]));
        assert_eq!(
            invariant_set(&pb),
            Err(QpError::InvariantSetNotFinite {
                limit: MAX_INVARIANT_INDEX
            })
        );
    }
}
