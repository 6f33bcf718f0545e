//! `mpc-gen certify` (REFERENCE §7): the largest number of iterations (and of factor
//! updates) the generated QP routine needs, cold-started, over a box Θ of parameters.
//!
//! The routine ([`crate::kernel`]) is a dual active-set method on the least-distance
//! problem `min ½‖v‖², D v <= d(θ)` with `d(θ) = d_c + d_m θ`. Everything it decides is
//! decided by the signs of functions that are affine in θ as long as the sequence of
//! working sets is fixed (Arnström and Axehill, "A unifying complexity certification
//! framework for active-set methods for convex quadratic programming", IEEE TAC 67(6),
//! 2022, its dual instance):
//!
//! * the dual minimiser on a working set A, `λ*(θ) = -M_A⁻¹ d_A(θ)`, and the primal
//!   `v = -D_Aᵀ λ*`, hence every row's violation `D_j v - d_j(θ)`;
//! * after a row j was added the iterate λ lies on the segment from the last full step
//!   towards `λ*` of the new set, `λ* - λ = c(θ) w` with w constant (the rows of A other
//!   than j stay tight along it) and c(θ) > 0 affine, so the ratio test's comparisons
//!   `λ_p / (λ_p - λ*_p) < λ_q / (λ_q - λ*_q)` reduce to `λ_p / |w_p| < λ_q / |w_q|`:
//!   linear again, and the partial step leaves λ affine;
//! * a dependent add moves λ along a constant null-space direction, its ratio test
//!   compares affine functions too;
//! * the pivot tests (`δ > EPS_ZERO`) depend on the working set only.
//!
//! So Θ splits into polyhedra ("regions") on each of which the routine takes the same
//! steps. [`certify`] explores them depth first: a node is a region (a list of
//! half-spaces in the normalised parameters φ ∈ [-1, 1]^nf) with the routine's state
//! at some point of its run; at each decision (which rows leave in the warm-start
//! pruning, which multiplier blocks, which row is the most violated, which row blocks
//! a dependent add) the node splits into one child per outcome, and a child is kept
//! when an LP (the interior-point method of `qp::ipm`) finds a ball of radius at least [`MIN_RADIUS`] in it (its
//! Chebyshev centre is then the region's witness point). The decisions are the
//! routine's: the most violated row, the lowest index on ties (a tie between two rows
//! whose violations are the same affine function goes to the lower index; a tie on a
//! set of measure zero is not a region), the lowest position on ties of the ratio
//! tests, the same pivot threshold, the same cap. The feasibility tolerance is taken
//! as zero (a row counts as violated when its violation is positive): the routine's
//! tolerance, 1e-10 relative in f64, moves the boundaries of the regions by that much,
//! and f64 rounding decides the routine's path within about that distance of any
//! boundary anyway; the certificate is exact for every point farther than that from a
//! boundary, which the tests check by replaying points through the routine.

use std::time::Instant;

use nalgebra::{DMatrix, DVector};

use crate::bake::Baked;
use crate::engine::baked::BakedEngine;
use crate::kernel::f64k;
use crate::pipeline::Compiled;
use crate::spec::SpecError;
use crate::verify::Rng;

/// A region is kept when it holds a ball of this radius in the normalised parameters
/// (each free parameter scaled to [-1, 1]): below it the LP's own accuracy (1e-9) and
/// the routine's rounding decide, and the witness would not replay.
pub const MIN_RADIUS: f64 = 1e-7;

/// Default limit on the number of regions explored (`--max-regions`).
pub const DEFAULT_MAX_REGIONS: usize = 200_000;

/// Default limit on the time spent, in seconds (`--max-seconds`).
pub const DEFAULT_MAX_SECONDS: f64 = 600.0;

/// Default number of points of Θ replayed through the routine when a limit stops the
/// exploration ([`Options::samples`]).
pub const DEFAULT_SAMPLES: usize = 20_000;

/// Default number of uniform points of Θ whose regions [`estimate_regions`] tells apart
/// when a limit stops the exploration ([`Options::estimate_samples`]).
pub const DEFAULT_ESTIMATE_SAMPLES: usize = 200_000;

/// The share of `max_seconds` kept for those replays (at most [`SAMPLE_MAX_SECONDS`]):
/// the exploration stops that much earlier.
const SAMPLE_SHARE: f64 = 0.05;

/// See [`SAMPLE_SHARE`].
const SAMPLE_MAX_SECONDS: f64 = 5.0;

/// A coefficient vector below this (relative to the size of the functions compared) is
/// zero: the comparison is decided by its constant alone.
const DEGENERATE: f64 = 1e-10;

/// An entry of a ratio test's direction (w or the null-space direction, both built
/// from unit rows, entries of order 1) above -1e-10 is zero: its exact value is 0 up to
/// rounding (an infeasible QP's dependent rows), and which sign the routine's rounding
/// gives it is not a property of the parameters. Only the factor updates of a path
/// that ends infeasible can depend on it.
const NEG_DIRECTION: f64 = 1e-10;

/// The pivot rule the certifier follows. [`PivotRule::MostViolated`] is the routine's;
/// [`PivotRule::FirstViolated`] exists for the test that plants a different rule and
/// shows that the certificate then disagrees with the routine.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum PivotRule {
    /// The most violated row, lowest index on ties (the generated routine).
    MostViolated,
    /// The first violated row (not the routine: for a test only).
    FirstViolated,
}

/// How the exploration solves its LPs (the regions found are the same).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum LpMethod {
    /// The dual simplex from the parent region's optimal basis (the default).
    DualSimplex,
    /// The primal active-set method from the parent's centre, every LP from scratch
    /// (the method before the dual simplex; for comparisons and tests).
    Primal,
}

/// Options of [`certify`].
#[derive(Debug, Clone)]
pub struct Options {
    /// How the LPs are solved.
    pub lp: LpMethod,
    /// Stop after this many regions (the answer is then a lower bound).
    pub max_regions: usize,
    /// Stop after this many seconds (the answer is then a lower bound).
    pub max_seconds: f64,
    /// The pivot rule followed.
    pub rule: PivotRule,
    /// Keep every region (for the regions file).
    pub keep_regions: bool,
    /// Follow this one parameter point (θ) through the model instead of exploring Θ:
    /// the certificate then has the one region the point lies in (for tests and
    /// diagnosis: the model's path at a point, to compare with the routine's).
    pub point: Option<Vec<f64>>,
    /// When a limit stops the exploration: replay up to this many points of Θ through
    /// the routine (a third uniform, a third corners of Θ, a third moves from the
    /// worst point so far) in the time kept for it (the last 5 % of `max_seconds`, at
    /// most 5 s), and raise the lower bound to the largest count found (attained at its
    /// point, by construction). 0: none, and no time kept.
    pub samples: usize,
    /// When a limit stops the exploration: estimate the number of regions from up to
    /// this many uniform points of Θ ([`estimate_regions`], [`PathKey::Routine`]) in
    /// the time kept for it (another 5 % of `max_seconds`, at most 5 s, before the
    /// replays). 0: none, and no time kept.
    pub estimate_samples: usize,
}

impl Default for Options {
    fn default() -> Self {
        Options {
            lp: LpMethod::DualSimplex,
            max_regions: DEFAULT_MAX_REGIONS,
            max_seconds: DEFAULT_MAX_SECONDS,
            rule: PivotRule::MostViolated,
            keep_regions: false,
            point: None,
            samples: DEFAULT_SAMPLES,
            estimate_samples: DEFAULT_ESTIMATE_SAMPLES,
        }
    }
}

/// The parameter box Θ, per entry of θ = (x, d̂, v, u(k-1), r(k..k+N)).
#[derive(Debug, Clone, PartialEq)]
pub struct ParamBox {
    /// Lower ends (nθ).
    pub lo: Vec<f64>,
    /// Upper ends (nθ).
    pub hi: Vec<f64>,
    /// Whether the entry enters the routine at all (its column of d_m is not zero):
    /// an entry that does not is fixed at its box's centre (or, for a window entry
    /// without preview, at r(k)).
    pub relevant: Vec<bool>,
}

/// One explored region (a leaf of the exploration).
#[derive(Debug, Clone, PartialEq)]
pub struct Region {
    /// Iterations the routine takes in it.
    pub iterations: usize,
    /// Factor up- and downdates.
    pub updates: usize,
    /// Its Chebyshev centre, as θ.
    pub theta: Vec<f64>,
    /// The radius of its largest ball, in the normalised parameters.
    pub radius: f64,
    /// The working-set changes in order: `+j` row j added, `-j` row j removed.
    pub steps: Vec<i64>,
    /// How the routine ends: "solved", "cap", "infeasible", "error".
    pub end: &'static str,
}

/// The certificate.
#[derive(Debug, Clone, PartialEq)]
pub struct Certificate {
    /// The largest iteration count found (the maximum over Θ when `complete`).
    pub max_iterations: usize,
    /// A parameter point (θ) of a region attaining it.
    pub worst_theta: Vec<f64>,
    /// The largest number of factor updates found.
    pub max_updates: usize,
    /// A point attaining it.
    pub worst_updates_theta: Vec<f64>,
    /// Number of regions explored.
    pub regions: usize,
    /// When a limit stopped the exploration: the regions it had found but not yet
    /// followed to their end (disjoint, each holding a ball of [`MIN_RADIUS`], so
    /// each has at least one region of its own): the partition has at least
    /// `regions + open` regions. 0 when complete.
    pub open: usize,
    /// Children smaller than [`MIN_RADIUS`] (slivers along boundaries) left out.
    pub slivers: usize,
    /// LPs solved.
    pub lps: usize,
    /// Of them, the ones the fast active-set LP got wrong (then solved by the interior-point method).
    pub lp_fallbacks: usize,
    /// Seconds taken.
    pub seconds: f64,
    /// True when every region was explored (else a limit stopped it).
    pub complete: bool,
    /// The box Θ.
    pub param_box: ParamBox,
    /// The iteration cap of the routine.
    pub max_iter: usize,
    /// Every region, when [`Options::keep_regions`].
    pub region_list: Vec<Region>,
    /// Points where the affine model disagreed with itself (should be 0; reported).
    pub model_warnings: usize,
    /// Under `codegen.iteration_bound: certified`: iterations per step at most
    /// (warm cap + cold count = 2 × `max_iterations`; [`per_step_bound`]).
    pub per_step_iterations: usize,
    /// The Cortex-M4F instruction estimate of that worst step ([`per_step_bound`]).
    pub per_step_m4f_instructions: f64,
    /// Free parameters explored (entries of θ that enter the routine and whose box is
    /// not a point).
    pub dimension: usize,
    /// The rank of the routine's data map on them (d_m restricted to the free entries,
    /// scaled): the number of directions of Θ the routine can tell apart.
    pub rank: usize,
    /// Points replayed after a limit stopped the exploration ([`Options::samples`]).
    pub sampled: usize,
    /// The largest iteration count among them.
    pub sampled_max: usize,
    /// Whether `max_iterations` (a lower bound then) comes from those replays rather
    /// than from the exploration.
    pub bound_from_samples: bool,
    /// When a limit stopped the exploration: the number of regions estimated from
    /// uniform points ([`Options::estimate_samples`]).
    pub estimate: Option<RegionEstimate>,
}

/// Builds Θ from the spec (REFERENCE §7): x from `certify.x`, else the state bounds;
/// u(k-1) from `certify.u`, else the input bounds; every reference of the window from
/// `certify.r`, else the trajectory's range (zero without one); d̂ and v from
/// `certify.d` and `certify.v`. An entry that enters the routine and has no finite
/// range is an error naming the key.
pub fn param_box(compiled: &Compiled, baked: &Baked) -> Result<ParamBox, SpecError> {
    param_box_of(&compiled.problem, baked)
        .map_err(|(path, what, hint)| SpecError::new(path, compiled.analysis.loc(path), what, hint))
}

/// [`param_box`] on the validated problem; an error is (key, what, hint).
fn param_box_of(
    pb: &crate::problem::Problem,
    baked: &Baked,
) -> Result<ParamBox, (&'static str, String, String)> {
    let (n, nd, nv, m, p) = (pb.nx(), pb.nd(), pb.nv(), pb.nu(), pb.ny());
    let nt = baked.dims.ntheta;
    let dm = baked.d_m_matrix();
    let relevant: Vec<bool> = (0..nt)
        .map(|i| dm.column(i).iter().any(|v| *v != 0.0))
        .collect();
    let mut lo = vec![0.0; nt];
    let mut hi = vec![0.0; nt];
    let cb = &pb.certify;
    let side = |b: &Option<crate::problem::Bounds>, i: usize| -> (f64, f64) {
        b.as_ref().map_or((f64::NEG_INFINITY, f64::INFINITY), |b| {
            (
                b.min.get(i).copied().unwrap_or(f64::NEG_INFINITY),
                b.max.get(i).copied().unwrap_or(f64::INFINITY),
            )
        })
    };
    let pick = |a: (f64, f64), b: (f64, f64)| -> (f64, f64) {
        (
            if a.0.is_finite() { a.0 } else { b.0 },
            if a.1.is_finite() { a.1 } else { b.1 },
        )
    };
    let traj_range = |i: usize| -> (f64, f64) {
        match &pb.trajectory {
            Some(t) if !t.points.is_empty() => {
                let vals = t.points.iter().map(|pt| pt[i]);
                (
                    vals.clone().fold(f64::INFINITY, f64::min),
                    vals.fold(f64::NEG_INFINITY, f64::max),
                )
            }
            _ => (0.0, 0.0),
        }
    };
    for i in 0..nt {
        let (l, h, path, what, hint) = if i < n {
            let (l, h) = pick(side(&cb.x, i), side(&pb.constraints.x, i));
            (
                l,
                h,
                "certify.x",
                format!(
                    "state x[{i}] has no finite bound in constraints.x and no certify.x box, so the parameter box of `certify` is unbounded"
                ),
                format!(
                    "add `certify: {{x: {{min: [..], max: [..]}}}}` with a finite range for each of the {n} states (the states the controller will meet)"
                ),
            )
        } else if i < n + nd {
            let (l, h) = side(&cb.d, i - n);
            (
                l,
                h,
                "certify.d",
                format!(
                    "the estimated disturbance d[{}] needs a range for `certify`",
                    i - n
                ),
                format!("add `certify: {{d: {{min: [..], max: [..]}}}}` with {nd} entries"),
            )
        } else if i < n + nd + nv {
            let (l, h) = side(&cb.v, i - n - nd);
            (
                l,
                h,
                "certify.v",
                format!(
                    "the measured disturbance v[{}] needs a range for `certify`",
                    i - n - nd
                ),
                format!("add `certify: {{v: {{min: [..], max: [..]}}}}` with {nv} entries"),
            )
        } else if i < n + nd + nv + m {
            let j = i - n - nd - nv;
            let (l, h) = pick(side(&cb.u, j), side(&pb.constraints.u, j));
            (
                l,
                h,
                "certify.u",
                format!("u(k-1)[{j}] has no finite bound in constraints.u and no certify.u box"),
                format!(
                    "add `certify: {{u: {{min: [..], max: [..]}}}}` with {m} entries, or bounds in constraints.u"
                ),
            )
        } else {
            let j = (i - n - nd - nv - m) % p.max(1);
            let (l, h) = match &cb.r {
                Some(_) => pick(side(&cb.r, j), traj_range(j)),
                None => traj_range(j),
            };
            (
                l,
                h,
                "certify.r",
                format!("the reference r[{j}] has no finite range"),
                format!("add `certify: {{r: {{min: [..], max: [..]}}}}` with {p} entries"),
            )
        };
        if relevant[i] && !(l.is_finite() && h.is_finite()) {
            return Err((path, what, hint));
        }
        let (l, h) = if l.is_finite() && h.is_finite() {
            (l, h)
        } else {
            (0.0, 0.0)
        };
        lo[i] = l;
        hi[i] = h;
    }
    Ok(ParamBox { lo, hi, relevant })
}

/// An affine function of φ: `coef·φ + c`, stored as nf coefficients then c.
type Aff = DVector<f64>;

/// A condition on the region.
enum Cond {
    True,
    False,
    /// `a·φ <= b`, `a` of unit length.
    Half(DVector<f64>, f64),
}

/// `f <= 0` (or `f < 0` when `strict`: differs only when f is constant).
fn le0(f: &Aff, strict: bool, scale: f64) -> Cond {
    le0_signed(f.as_slice(), 1.0, strict, scale)
}

/// [`le0`] of `sign · f` (sign ±1), without forming `sign · f`: the exploration makes
/// millions of these conditions and most are decided on the box, so the normal is
/// only allocated for a half-space kept.
fn le0_signed(f: &[f64], sign: f64, strict: bool, scale: f64) -> Cond {
    let nf = f.len() - 1;
    let c = sign * f[nf];
    let (mut n2, mut l1) = (0.0, 0.0);
    for v in &f[..nf] {
        n2 += v * v;
        l1 += v.abs();
    }
    let nrm = n2.sqrt();
    let tiny = DEGENERATE * scale.max(1.0);
    if nrm <= tiny {
        let holds = if strict { c < -tiny } else { c <= tiny };
        return if holds { Cond::True } else { Cond::False };
    }
    // Over the box φ ∈ [-1, 1]^nf.
    if c + l1 <= 0.0 {
        return Cond::True;
    }
    if c - l1 > 0.0 {
        return Cond::False;
    }
    Cond::Half(
        DVector::from_iterator(nf, f[..nf].iter().map(|v| sign * v / nrm)),
        -c / nrm,
    )
}

/// `f > 0` (strict) or `f >= 0`.
fn gt0(f: &Aff, strict: bool, scale: f64) -> Cond {
    le0_signed(f.as_slice(), -1.0, strict, scale)
}

/// The largest value of the affine `f` over the box `[lo, hi]`.
fn fmax_in(f: &Aff, lo: &[f64], hi: &[f64]) -> f64 {
    let nf = f.len() - 1;
    f[nf]
        + (0..nf)
            .map(|k| (f[k] * lo[k]).max(f[k] * hi[k]))
            .sum::<f64>()
}

/// The smallest value of the affine `f` over the box `[lo, hi]`.
fn fmin_in(f: &Aff, lo: &[f64], hi: &[f64]) -> f64 {
    let nf = f.len() - 1;
    f[nf]
        + (0..nf)
            .map(|k| (f[k] * lo[k]).min(f[k] * hi[k]))
            .sum::<f64>()
}

/// `a·φ` over the box `[lo, hi]`: (min, max).
fn dot_range(a: &[f64], lo: &[f64], hi: &[f64]) -> (f64, f64) {
    let (mut mn, mut mx) = (0.0, 0.0);
    for ((ak, l), h) in a.iter().zip(lo).zip(hi) {
        let (p, q) = (ak * l, ak * h);
        mn += p.min(q);
        mx += p.max(q);
    }
    (mn, mx)
}

/// A half-space whose largest value over a box containing the region is this far inside
/// is dropped as redundant (exactly redundant up to rounding: the box is padded).
const BOX_PAD: f64 = 1e-9;

fn size(f: &Aff) -> f64 {
    f.amax()
}

/// A region's half-spaces are compacted (its box tightened, the rows that hold on all
/// of it dropped) once it has gained this many times nf + 1 rows since the last time
/// (measured with the primal Chebyshev LPs: 4 explores about 1.2 to 1.6 times the
/// regions of 1 in the same time on the DC servo and AFTI-16; with the dual simplex,
/// whose Chebyshev LPs are cheaper, in 15 s, 4 / 8: DC servo 1336 / 2184 regions,
/// AFTI-16 523 / 1880, the quadcopter without preview 1507 / 1239).
const COMPACT_EVERY: usize = 8;

/// A child whose region holds the parent's ball shrunk to this fraction (or more)
/// keeps that ball instead of solving its Chebyshev LP.
const KEEP_PART: f64 = 0.25;

/// Half-spaces `a·φ <= b` (a of unit length).
type Halves = Vec<(DVector<f64>, f64)>;

/// Where a node is in the routine's run.
#[derive(Clone)]
enum Stage {
    /// The warm-start pruning pass (λ = 0): positions `pending` (descending) still to
    /// be decided against `lam_star`, `drop` those decided to leave.
    Prune {
        lam_star: DMatrix<f64>,
        pending: Vec<usize>,
        drop: Vec<usize>,
    },
    /// The start of an iteration.
    Iter,
    /// Step 3 after a full step: the scan for the most violated row.
    Scan,
    /// Adding row `row` with multiplier `lam_j` (after dependent attempts).
    Add { row: usize, lam_j: Aff },
    /// Solved: no row violated.
    Solved,
}

/// The half-spaces of a region: the parent's (shared) and the ones its last split added,
/// each a row `a_1..a_nf, b` (a of unit length) of `rows`.
struct Chunk {
    parent: Option<std::rc::Rc<Chunk>>,
    rows: Vec<f64>,
}

impl Chunk {
    /// Every row of the chain, flat, the oldest first: a child's rows are its parent's,
    /// numbered as in the parent, then its own (so the parent's basis holds as it is,
    /// and the children of one split share one buffer of the parent's rows).
    fn gather(&self, out: &mut Vec<f64>) {
        let mut chain = Vec::new();
        let mut c = Some(self);
        while let Some(ch) = c {
            chain.push(ch);
            c = ch.parent.as_deref();
        }
        for ch in chain.iter().rev() {
            out.extend_from_slice(&ch.rows);
        }
    }
}

/// A start for [`dual_simplex`]: an optimal basis of the region's Chebyshev LP (rows
/// numbered as [`Chunk::gather`] gives them) and, when known, the inverse of its
/// matrix (a child starts from its parent's basis: the inverse holds as it is) with the
/// number of rank-one updates since it was last inverted afresh.
struct Warm {
    rows: Vec<BRow>,
    inv: Option<DMatrix<f64>>,
    since: usize,
}

#[derive(Clone)]
struct Node {
    halves: Option<std::rc::Rc<Chunk>>,
    /// Rows in `halves`, and how many of them were there at the last compaction.
    nh: usize,
    nh_compact: usize,
    /// A box containing the region (lower and upper ends per normalised parameter):
    /// the root's [-1, 1]^nf, tightened by LPs at compactions. Half-spaces that hold
    /// on all of it are never stored, outcomes that fail on all of it are empty.
    lo: std::rc::Rc<Vec<f64>>,
    hi: std::rc::Rc<Vec<f64>>,
    center: DVector<f64>,
    radius: f64,
    /// An optimal basis of the region's Chebyshev LP ([`cheb_dual`]), when known.
    basis: Option<std::rc::Rc<Warm>>,
    act: Vec<usize>,
    /// Multipliers by position: k rows of nf + 1.
    lam: DMatrix<f64>,
    /// The row added last whose multiplier has not reached its full step.
    partial: Option<usize>,
    iter: usize,
    updates: usize,
    stage: Stage,
    steps: Vec<i64>,
}

struct Model {
    nf: usize,
    /// d(φ), nrow × (nf + 1).
    d: DMatrix<f64>,
    /// D Dᵀ.
    gram: DMatrix<f64>,
    /// D (nrow × nz).
    dmat: DMatrix<f64>,
    neq: usize,
    nrow: usize,
    nz: usize,
    seed_from: usize,
    max_iter: usize,
    rule: PivotRule,
}

/// Counters and timers of an exploration, printed on stderr when the environment
/// variable `MPC_CERTIFY_PROFILE` is set (for diagnosis; nothing else reads them).
#[derive(Default)]
struct Profile {
    on: bool,
    lp_s: f64,
    lp_iters: usize,
    compact_s: f64,
    ipm_s: f64,
    /// Primal attempts that failed, by [`LpExit`].
    fail: [usize; 4],
    /// Use the primal method only ([`LpMethod::Primal`]).
    primal_only: bool,
    dual_s: f64,
    /// [`COMPACT_EVERY`], or `MPC_CERTIFY_COMPACT` (for measurements).
    compact_every: usize,
    /// Children that kept part of the parent's ball (no LP).
    kept_part: usize,
    /// Chebyshev LPs (the rest of `lps` are the box LPs of compactions).
    cheb: usize,
    dual_pivots: usize,
    /// Dual simplex runs that failed (then the primal method ran), by [`DualFail`].
    dual_fail: [usize; 7],
    shown: usize,
    /// Compactions, and the rows they saw and kept.
    compactions: usize,
    compact_rows_in: usize,
    compact_rows_kept: usize,
}

struct Explorer<'a> {
    prof: Profile,
    model: &'a Model,
    /// Past it, `split` returns nothing and sets `stopped`.
    deadline: Instant,
    /// Follow one point instead of exploring (`split` keeps the outcome that holds there).
    point: Option<DVector<f64>>,
    stopped: bool,
    lps: usize,
    /// LPs the active-set method got wrong and the interior-point method solved.
    fallbacks: usize,
    slivers: usize,
    warnings: usize,
}

impl Model {
    fn m_of(&self, act: &[usize]) -> DMatrix<f64> {
        DMatrix::from_fn(act.len(), act.len(), |a, b| self.gram[(act[a], act[b])])
    }

    fn g_of(&self, act: &[usize], j: usize) -> DVector<f64> {
        DVector::from_fn(act.len(), |a, _| self.gram[(act[a], j)])
    }

    /// M_A⁻¹ X (None when M_A is not positive definite).
    fn solve(&self, act: &[usize], x: &DMatrix<f64>) -> Option<DMatrix<f64>> {
        if act.is_empty() {
            return Some(x.clone());
        }
        let ch = nalgebra::Cholesky::new(self.m_of(act))?;
        Some(ch.solve(x))
    }

    /// λ*(φ) = -M_A⁻¹ d_A(φ).
    fn lam_star(&self, act: &[usize]) -> Option<DMatrix<f64>> {
        let nf1 = self.nf + 1;
        let rhs = DMatrix::from_fn(act.len(), nf1, |a, c| -self.d[(act[a], c)]);
        self.solve(act, &rhs)
    }

    /// The pivot `D_j D_jᵀ - gᵀ M_A⁻¹ g` of adding j to A.
    fn pivot(&self, act: &[usize], j: usize) -> f64 {
        let g = self.g_of(act, j);
        let gm = DMatrix::from_column_slice(g.len(), 1, g.as_slice());
        match self.solve(act, &gm) {
            Some(s) => self.gram[(j, j)] - g.dot(&s.column(0)),
            None => 0.0,
        }
    }

    /// max_i |v_i| at φ, v = -D_Aᵀ λ(φ) (0 on an empty working set, as the routine).
    fn vmax_at(&self, node: &Node, phi: &DVector<f64>) -> f64 {
        let mut v = DVector::<f64>::zeros(self.nz);
        for (p, r) in node.act.iter().enumerate() {
            let l = eval(&row_of(&node.lam, p), phi);
            v -= self.dmat.row(*r).transpose() * l;
        }
        v.amax()
    }

    fn is_ineq(&self, row: usize) -> bool {
        row >= self.neq
    }
}

fn row_of(m: &DMatrix<f64>, i: usize) -> Aff {
    m.row(i).transpose()
}

fn remove_row(m: &DMatrix<f64>, i: usize) -> DMatrix<f64> {
    m.clone().remove_row(i)
}

fn eval(f: &Aff, phi: &DVector<f64>) -> f64 {
    let nf = phi.len();
    f.rows(0, nf).dot(phi) + f[nf]
}

impl<'a> Explorer<'a> {
    /// An explorer of `model` that stops splitting at `deadline`.
    fn new(model: &'a Model, deadline: Instant) -> Explorer<'a> {
        Explorer {
            model,
            deadline,
            point: None,
            prof: Profile {
                compact_every: COMPACT_EVERY,
                ..Profile::default()
            },
            stopped: false,
            lps: 0,
            fallbacks: 0,
            slivers: 0,
            warnings: 0,
        }
    }
}

impl Explorer<'_> {
    /// Chebyshev centre and radius of the region `halves` ∩ [-1, 1]^nf, and an optimal
    /// basis of its LP: by the dual simplex [`cheb_dual`] from `basis` (the parent's
    /// optimal basis, its rows renumbered for `halves`), else by the primal method
    /// [`cheb_active_set_x`] from the feasible start `(x0, r0)` (r0 may be negative),
    /// else by the interior-point method. None when all fail.
    fn chebyshev(
        &mut self,
        halves: &[f64],
        x0: &DVector<f64>,
        basis: Option<&Warm>,
    ) -> Option<(DVector<f64>, f64, Option<Warm>)> {
        self.lps += 1;
        self.prof.cheb += 1;
        let nf = self.model.nf;
        if !self.prof.primal_only {
            let t = Instant::now();
            let got = match basis {
                Some(w) => cheb_dual(halves, nf, w.rows.clone(), w.inv.as_ref(), w.since),
                None => cheb_dual(halves, nf, root_basis(nf), None, 0),
            };
            self.prof.dual_s += t.elapsed().as_secs_f64();
            match got {
                Ok(o) => {
                    self.prof.dual_pivots += o.pivots;
                    if o.r < 0.0 || o.excess <= DUAL_TOL * 10.0 {
                        // (An upper bound below zero: empty; else an optimum, its
                        // ball shrunk by the excess lies in the region.)
                        let warm = Warm {
                            rows: o.basis,
                            inv: Some(o.inv),
                            since: o.since,
                        };
                        return Some((o.x, o.r - o.excess, Some(warm)));
                    }
                    self.prof.dual_fail[DualFail::Excess as usize] += 1;
                }
                Err(e) => self.prof.dual_fail[e as usize] += 1,
            }
        }
        let t = Instant::now();
        let (c, r, exit, its) = cheb_active_set_x(halves, x0);
        self.prof.lp_s += t.elapsed().as_secs_f64();
        self.prof.lp_iters += its;
        let (excess, _) = self.excess(halves, &c, r);
        if let Some((c, r)) = accept(c, r, excess, exit == LpExit::Optimal) {
            return Some((c, r, None));
        }
        self.prof.fail[exit as usize] += 1;
        if self.prof.on && self.prof.shown < 12 {
            self.prof.shown += 1;
            eprintln!(
                "[certify profile] LP failed: {exit:?} after {its} iterations, r {r:e}, excess {excess:e}, {} half-spaces",
                halves.len() / (nf + 1)
            );
        }
        self.fallbacks += 1;
        let t = Instant::now();
        let out = self.chebyshev_ipm(halves);
        self.prof.ipm_s += t.elapsed().as_secs_f64();
        out.map(|(c, r)| (c, r, None))
    }

    /// The ball's (centre `c`, radius `r`) largest excess over the half-spaces and the
    /// box (rounding at degenerate vertices can leave one slightly outside; the ball
    /// shrunk by it lies inside), and the index of the worst half-space.
    fn excess(&self, halves: &[f64], c: &DVector<f64>, r: f64) -> (f64, usize) {
        let st = self.model.nf + 1;
        let mut worst = (0.0, usize::MAX);
        for (i, row) in halves.chunks(st).enumerate() {
            let e = row[..st - 1]
                .iter()
                .zip(c.iter())
                .map(|(a, x)| a * x)
                .sum::<f64>()
                + r
                - row[st - 1];
            if e > worst.0 {
                worst = (e, i);
            }
        }
        for v in c.iter() {
            let e = v.abs() + r - 1.0;
            if e > worst.0 {
                worst = (e, usize::MAX);
            }
        }
        worst
    }

    /// Tightens the child's box by LPs (the largest and smallest value of each
    /// parameter over the region, padded by [`BOX_PAD`]; a coordinate whose LP fails
    /// keeps the old end), then stores its half-spaces `all` as one chunk without the
    /// ones that hold on all of the new box (redundant: the region is unchanged).
    fn compact(&mut self, child: &mut Node, all: &[f64]) {
        let t = Instant::now();
        let nf = self.model.nf;
        let st = nf + 1;
        let mut lo = (*child.lo).clone();
        let mut hi = (*child.hi).clone();
        let x0 = child.center.clone().insert_row(nf, 0.0);
        for k in 0..nf {
            for s in [1.0, -1.0] {
                self.lps += 1;
                // (Only an optimum bounds the region. The dual simplex from a basis of
                // the box, cold, took more time than this for looser boxes.)
                let mut c = DVector::zeros(st);
                c[k] = s;
                let (x, _, optimal) = lp_active_set(all, &x0, &c, 0.0);
                let bound = optimal.then(|| s * x[k]);
                if let Some(v) = bound {
                    let pad = BOX_PAD * (1.0 + v.abs());
                    if s > 0.0 {
                        hi[k] = hi[k].min(v + pad);
                    } else {
                        lo[k] = lo[k].max(-v - pad);
                    }
                }
            }
        }
        let mut rows = Vec::with_capacity(all.len());
        // Old row number → new (None: dropped), for the basis.
        let mut renum = Vec::with_capacity(all.len() / st);
        for row in all.chunks(st) {
            let (_, mx) = dot_range(&row[..nf], &lo, &hi);
            if mx > row[nf] {
                renum.push(Some(rows.len() / st));
                rows.extend_from_slice(row);
            } else {
                renum.push(None);
            }
        }
        // (The basis's rows keep their order: its inverse holds.)
        child.basis = child.basis.as_ref().and_then(|b| {
            b.rows
                .iter()
                .map(|r| match r {
                    BRow::H(i) => renum.get(*i).copied().flatten().map(BRow::H),
                    BRow::B(j) => Some(BRow::B(*j)),
                })
                .collect::<Option<Vec<_>>>()
                .map(|rows| {
                    std::rc::Rc::new(Warm {
                        rows,
                        inv: b.inv.clone(),
                        since: b.since,
                    })
                })
        });
        child.nh = rows.len() / st;
        child.nh_compact = child.nh;
        self.prof.compactions += 1;
        self.prof.compact_rows_in += all.len() / st;
        self.prof.compact_rows_kept += child.nh;
        child.halves = Some(std::rc::Rc::new(Chunk { parent: None, rows }));
        child.lo = std::rc::Rc::new(lo);
        child.hi = std::rc::Rc::new(hi);
        let dt = t.elapsed().as_secs_f64();
        self.prof.compact_s += dt;
        self.prof.lp_s += dt;
    }

    fn chebyshev_ipm(&mut self, halves: &[f64]) -> Option<(DVector<f64>, f64)> {
        let nf = self.model.nf;
        let nv = nf + 1;
        let nh = halves.len() / nv;
        let rows = nh + 2 * nf + 1;
        let mut a = DMatrix::<f64>::zeros(rows, nv);
        let mut b = DVector::<f64>::zeros(rows);
        for i in 0..nh {
            for k in 0..nf {
                a[(i, k)] = halves[i * nv + k];
            }
            a[(i, nf)] = 1.0;
            b[i] = halves[i * nv + nf];
        }
        let base = nh;
        for k in 0..nf {
            a[(base + 2 * k, k)] = 1.0;
            a[(base + 2 * k, nf)] = 1.0;
            b[base + 2 * k] = 1.0;
            a[(base + 2 * k + 1, k)] = -1.0;
            a[(base + 2 * k + 1, nf)] = 1.0;
            b[base + 2 * k + 1] = 1.0;
        }
        a[(rows - 1, nf)] = -1.0;
        b[rows - 1] = 1.0;
        let mut q = DVector::zeros(nv);
        q[nf] = -1.0;
        let x = crate::qp::ipm::solve(
            None,
            &q,
            &a,
            &b,
            &DMatrix::zeros(0, nv),
            &DVector::zeros(0),
            1e-9,
            200,
        )
        .ok()?
        .x;
        Some((DVector::from_fn(nf, |k, _| x[k]), x[nf]))
    }

    /// The children of `node` for the given outcomes (each a list of conditions):
    /// the ones whose region holds a ball of [`MIN_RADIUS`], with their tag.
    fn split<T>(&mut self, node: &Node, outcomes: Vec<(Vec<Cond>, T)>) -> Vec<(Node, T)> {
        let mut out = Vec::new();
        if self.stopped || Instant::now() > self.deadline {
            self.stopped = true;
            return out;
        }
        if let Some(pt) = &self.point {
            for (conds, tag) in outcomes {
                let holds = conds.iter().all(|c| match c {
                    Cond::True => true,
                    Cond::False => false,
                    Cond::Half(a, b) => a.dot(pt) <= *b,
                });
                if holds {
                    let mut child = node.clone();
                    child.center = pt.clone();
                    out.push((child, tag));
                    return out;
                }
            }
            return out;
        }
        let (lo, hi) = (node.lo.clone(), node.hi.clone());
        let live: Vec<(Halves, T)> = outcomes
            .into_iter()
            .filter_map(|(conds, tag)| {
                let mut hs = Vec::new();
                for c in conds {
                    match c {
                        Cond::True => {}
                        Cond::False => return None,
                        Cond::Half(a, b) => {
                            // Decided on the box that contains the region?
                            let (mn, mx) = dot_range(a.as_slice(), &lo, &hi);
                            if mx <= b {
                                continue;
                            }
                            if mn > b {
                                return None;
                            }
                            hs.push((a, b))
                        }
                    }
                }
                Some((hs, tag))
            })
            .collect();
        let single = live.len() == 1;
        let mut parent_rows: Option<(Vec<f64>, usize)> = None;
        for (hs, tag) in live {
            let mut child = node.clone();
            if single {
                // The only outcome possible: the region as it is (the others are
                // empty on the whole box), its conditions hold on all of it.
                out.push((child, tag));
                continue;
            }
            // The parent's inscribed ball inside every new half-space: the child keeps it.
            let ball_in = hs
                .iter()
                .all(|(a, b)| a.dot(&node.center) + node.radius <= *b);
            // A feasible start: the parent's centre with the radius it has left.
            let r0 = hs
                .iter()
                .map(|(a, b)| b - a.dot(&node.center))
                .fold(node.radius, f64::min);
            // Most of the parent's ball in the child: the child keeps that ball
            // (the largest or not, it shows the region is not a sliver) and the
            // parent's basis as the start of its next LP.
            let keep_part = !ball_in && r0 >= KEEP_PART * node.radius && r0 >= 1e3 * MIN_RADIUS;
            let mut flat = Vec::with_capacity(hs.len() * (self.model.nf + 1));
            for (a, b) in &hs {
                flat.extend(a.iter());
                flat.push(*b);
            }
            child.nh = node.nh + hs.len();
            // (The parent's basis holds as it is: its rows keep their numbers.)
            if keep_part {
                child.radius = r0;
                self.prof.kept_part += 1;
            } else if !ball_in {
                // The parent's rows once per split, each child's own after them.
                let (all, np) = parent_rows.get_or_insert_with(|| {
                    let mut v = Vec::new();
                    if let Some(h) = &node.halves {
                        h.gather(&mut v);
                    }
                    let np = v.len();
                    (v, np)
                });
                all.truncate(*np);
                all.extend_from_slice(&flat);
                let mut x0 = node.center.clone().insert_row(node.center.len(), 0.0);
                x0[node.center.len()] = r0;
                match self.chebyshev(all, &x0, node.basis.as_deref()) {
                    Some((c, r, bs)) if r >= MIN_RADIUS => {
                        child.center = c;
                        child.radius = r;
                        child.basis = bs.map(std::rc::Rc::new);
                        child.halves = Some(std::rc::Rc::new(Chunk {
                            parent: node.halves.clone(),
                            rows: flat,
                        }));
                        if child.nh - child.nh_compact
                            > self.prof.compact_every * (self.model.nf + 1)
                        {
                            self.compact(&mut child, all);
                        }
                        out.push((child, tag));
                        continue;
                    }
                    Some((_, r, _)) if r > 0.0 => {
                        self.slivers += 1;
                        continue;
                    }
                    _ => continue,
                }
            }
            child.halves = Some(std::rc::Rc::new(Chunk {
                parent: node.halves.clone(),
                rows: flat,
            }));
            out.push((child, tag));
        }
        out
    }
}

enum Step {
    Children(Vec<Node>),
    Leaf(Box<Node>, &'static str),
}

/// Runs the routine on `node` until its next decision (children) or its end (leaf).
fn advance(ex: &mut Explorer, mut node: Node) -> Step {
    let md = ex.model;
    let nf1 = md.nf + 1;
    loop {
        match node.stage.clone() {
            Stage::Prune {
                lam_star,
                mut pending,
                mut drop,
            } => {
                let Some(p) = pending.pop() else {
                    // Every position decided: the rows leave (highest position first).
                    if drop.is_empty() {
                        node.stage = Stage::Iter;
                        continue;
                    }
                    drop.sort_unstable_by(|a, b| b.cmp(a));
                    for p in drop {
                        node.steps.push(-(node.act[p] as i64));
                        node.act.remove(p);
                        node.lam = remove_row(&node.lam, p);
                        node.updates += 1;
                    }
                    let Some(ls) = md.lam_star(&node.act) else {
                        return Step::Leaf(Box::new(node), "error");
                    };
                    let pend = prune_positions(md, &node.act);
                    node.stage = Stage::Prune {
                        lam_star: ls,
                        pending: pend,
                        drop: Vec::new(),
                    };
                    continue;
                };
                let f = row_of(&lam_star, p);
                let sc = size(&f);
                let neg = le0(&f, true, sc);
                let nonneg = gt0(&f, false, sc);
                let mut kids = Vec::new();
                for (conds, leave) in [(vec![neg], true), (vec![nonneg], false)] {
                    kids.push((conds, leave));
                }
                let split = ex.split(&node, kids);
                let children = split
                    .into_iter()
                    .map(|(mut c, leave)| {
                        let mut d2 = drop.clone();
                        if leave {
                            d2.push(p);
                        }
                        c.stage = Stage::Prune {
                            lam_star: lam_star.clone(),
                            pending: pending.clone(),
                            drop: d2,
                        };
                        c
                    })
                    .collect();
                return Step::Children(children);
            }
            Stage::Iter => {
                if node.iter >= md.max_iter {
                    return Step::Leaf(Box::new(node), "cap");
                }
                node.iter += 1;
                let Some(ls) = md.lam_star(&node.act) else {
                    return Step::Leaf(Box::new(node), "error");
                };
                let k = node.act.len();
                // 2. The ratio test, when a row was added and not yet fully stepped to.
                if let Some(j) = node.partial {
                    let pj = node.act.iter().position(|r| *r == j).unwrap_or(k);
                    let others: Vec<usize> = node.act.iter().copied().filter(|r| *r != j).collect();
                    let g = md.g_of(&others, j);
                    let gm = DMatrix::from_column_slice(g.len(), 1, g.as_slice());
                    let Some(nn) = md.solve(&others, &gm) else {
                        return Step::Leaf(Box::new(node), "error");
                    };
                    let mut w = DVector::zeros(k);
                    let mut o = 0;
                    for p in 0..k {
                        if p == pj {
                            w[p] = 1.0;
                        } else {
                            w[p] = -nn[(o, 0)];
                            o += 1;
                        }
                    }
                    let c = row_of(&ls, pj) - row_of(&node.lam, pj);
                    // λ* = λ + c w (a check of the model at the region's centre).
                    for p in 0..k {
                        let lhs = eval(&row_of(&ls, p), &node.center);
                        let rhs = eval(&row_of(&node.lam, p), &node.center)
                            + w[p] * eval(&c, &node.center);
                        if (lhs - rhs).abs() > 1e-6 * (1.0 + lhs.abs()) {
                            ex.warnings += 1;
                            break;
                        }
                    }
                    let cand: Vec<usize> = (0..k)
                        .filter(|p| {
                            md.is_ineq(node.act[*p])
                                && w[*p] < -NEG_DIRECTION
                                && fmin_in(&row_of(&ls, *p), &node.lo, &node.hi) < 0.0
                        })
                        .collect();
                    if !cand.is_empty() {
                        let ratio = |p: usize| row_of(&node.lam, p) / -w[p];
                        let mut outcomes: Vec<(Vec<Cond>, Option<usize>)> = Vec::new();
                        // None blocks.
                        outcomes.push((
                            cand.iter()
                                .map(|q| {
                                    let f = row_of(&ls, *q);
                                    gt0(&f, false, size(&f))
                                })
                                .collect(),
                            None,
                        ));
                        for &p in &cand {
                            let fp = row_of(&ls, p);
                            let mut conds = vec![le0(&fp, true, size(&fp))];
                            let rp = ratio(p);
                            for &q in &cand {
                                if q == p {
                                    continue;
                                }
                                let rq = ratio(q);
                                let diff = &rq - &rp;
                                let sc = size(&rq).max(size(&rp));
                                conds.push(gt0(&diff, q < p, sc));
                            }
                            outcomes.push((conds, Some(p)));
                        }
                        let split = ex.split(&node, outcomes);
                        let children = split
                            .into_iter()
                            .map(|(mut ch, blk)| {
                                match blk {
                                    Some(p) => {
                                        let t = ratio(p);
                                        let mut lam = ch.lam.clone();
                                        for q in 0..k {
                                            let nr = row_of(&lam, q) + &t * w[q];
                                            lam.set_row(q, &nr.transpose());
                                        }
                                        lam.set_row(p, &DVector::zeros(nf1).transpose());
                                        ch.steps.push(-(ch.act[p] as i64));
                                        ch.act.remove(p);
                                        ch.lam = remove_row(&lam, p);
                                        ch.updates += 1;
                                        ch.stage = Stage::Iter;
                                    }
                                    None => {
                                        full_step(&mut ch, &ls);
                                        ch.stage = Stage::Scan;
                                    }
                                }
                                ch
                            })
                            .collect();
                        return Step::Children(children);
                    }
                }
                full_step(&mut node, &ls);
                node.stage = Stage::Scan;
                continue;
            }
            Stage::Solved => return Step::Leaf(Box::new(node), "solved"),
            Stage::Scan => {
                // 3. After a full step: the most violated row (or the optimum).
                // The violations less the routine's tolerance EPS_FEAS (1 + |d_j| + max|v|),
                // its value at the region's centre (it varies by EPS_FEAS times the
                // variation of |d_j| + max|v| across the region: a shift of the
                // boundary far below the rounding of the violations themselves).
                let raw = violations(md, &node);
                let vmax = md.vmax_at(&node, &node.center);
                let (lo, hi) = (&node.lo[..], &node.hi[..]);
                let mut cand: Vec<usize> = Vec::new();
                let mut viol: Vec<Aff> = Vec::new();
                let mut rawc: Vec<Aff> = Vec::new();
                for j in md.neq..md.nrow {
                    if node.act.contains(&j) {
                        continue;
                    }
                    let fr = row_of(&raw, j);
                    let mut fv = fr.clone();
                    let dj = eval(&row_of(&md.d, j), &node.center).abs();
                    fv[md.nf] -= f64k::EPS_FEAS * (1.0 + dj + vmax);
                    if fmax_in(&fv, lo, hi) > 0.0 {
                        cand.push(j);
                        viol.push(fv);
                        rawc.push(fr);
                    }
                }
                let mut outcomes: Vec<(Vec<Cond>, Option<usize>)> = Vec::new();
                outcomes.push((viol.iter().map(|f| le0(f, false, size(f))).collect(), None));
                // (Which row is the most violated compares the violations themselves.)
                // A row whose violation stays below another's everywhere on the box
                // that contains the region is never the most violated, and comparing
                // with it is implied by comparing with that other row: both drop out
                // (by a margin far above the degenerate-comparison tolerance).
                let top = rawc
                    .iter()
                    .map(|f| fmin_in(f, lo, hi))
                    .fold(f64::NEG_INFINITY, f64::max);
                let big = rawc.iter().map(size).fold(1.0, f64::max);
                let margin = 4.0 * DEGENERATE * big;
                let contenders: Vec<usize> = match md.rule {
                    PivotRule::MostViolated => (0..cand.len())
                        .filter(|c| fmax_in(&rawc[*c], lo, hi) >= top - margin)
                        .collect(),
                    PivotRule::FirstViolated => (0..cand.len()).collect(),
                };
                for &cj in &contenders {
                    let j = cand[cj];
                    let fj = &rawc[cj];
                    let mut conds = vec![gt0(&viol[cj], true, size(fj))];
                    let mut dead = false;
                    for &ci in &contenders {
                        let i = cand[ci];
                        if i == j {
                            continue;
                        }
                        let fi = &rawc[ci];
                        match md.rule {
                            PivotRule::MostViolated => {
                                let diff = fj - fi;
                                let sc = size(fj).max(size(fi));
                                let tiny = 2.0 * DEGENERATE * sc.max(1.0);
                                // Decided on the region's box, away from ties.
                                if fmin_in(&diff, lo, hi) > tiny {
                                    continue;
                                }
                                if fmax_in(&diff, lo, hi) < -tiny {
                                    dead = true;
                                    break;
                                }
                                conds.push(gt0(&diff, i < j, sc));
                            }
                            PivotRule::FirstViolated => {
                                if i < j {
                                    conds.push(le0(&viol[ci], false, size(fi)));
                                }
                            }
                        }
                    }
                    if !dead {
                        outcomes.push((conds, Some(j)));
                    }
                }
                let split = ex.split(&node, outcomes);
                let mut kids = Vec::new();
                for (mut ch, add) in split {
                    ch.stage = match add {
                        None => Stage::Solved,
                        Some(j) => Stage::Add {
                            row: j,
                            lam_j: DVector::zeros(nf1),
                        },
                    };
                    kids.push(ch);
                }
                return Step::Children(kids);
            }
            Stage::Add { row, lam_j } => {
                let k = node.act.len();
                let delta = md.pivot(&node.act, row);
                if k < md.nz && delta > f64k::EPS_ZERO {
                    node.act.push(row);
                    node.lam = node.lam.clone().insert_row(k, 0.0);
                    node.lam.set_row(k, &lam_j.transpose());
                    node.partial = Some(row);
                    node.updates += 1;
                    node.steps.push(row as i64);
                    node.stage = Stage::Iter;
                    continue;
                }
                if delta > f64k::EPS_ZERO {
                    return Step::Leaf(Box::new(node), "error");
                }
                // Dependent: the null-space direction (constant) and its ratio test.
                let g = md.g_of(&node.act, row);
                let gm = DMatrix::from_column_slice(g.len(), 1, g.as_slice());
                let Some(s) = md.solve(&node.act, &gm) else {
                    return Step::Leaf(Box::new(node), "error");
                };
                let dir: Vec<f64> = (0..k).map(|p| -s[(p, 0)]).collect();
                let cand: Vec<usize> = (0..k)
                    .filter(|p| md.is_ineq(node.act[*p]) && dir[*p] < -NEG_DIRECTION)
                    .collect();
                if cand.is_empty() {
                    return Step::Leaf(Box::new(node), "infeasible");
                }
                let ratio = |p: usize| row_of(&node.lam, p) / -dir[p];
                let mut outcomes: Vec<(Vec<Cond>, usize)> = Vec::new();
                for &p in &cand {
                    let rp = ratio(p);
                    let mut conds = Vec::new();
                    for &q in &cand {
                        if q != p {
                            let rq = ratio(q);
                            conds.push(gt0(&(&rq - &rp), q < p, size(&rq).max(size(&rp))));
                        }
                    }
                    outcomes.push((conds, p));
                }
                let split = ex.split(&node, outcomes);
                let children = split
                    .into_iter()
                    .map(|(mut ch, p)| {
                        let t = ratio(p);
                        let mut lam = ch.lam.clone();
                        for (q, dq) in dir.iter().enumerate() {
                            let nr = row_of(&lam, q) + &t * *dq;
                            lam.set_row(q, &nr.transpose());
                        }
                        ch.steps.push(-(ch.act[p] as i64));
                        ch.act.remove(p);
                        ch.lam = remove_row(&lam, p);
                        ch.updates += 1;
                        ch.stage = Stage::Add {
                            row,
                            lam_j: &lam_j + &t,
                        };
                        ch
                    })
                    .collect();
                return Step::Children(children);
            }
        }
    }
}

/// λ = λ* (the full step of step 3).
fn full_step(node: &mut Node, ls: &DMatrix<f64>) {
    node.lam = ls.clone();
    node.partial = None;
}

/// The violation `D_j v - d_j` of every row at v = -D_Aᵀ λ (affine; rows of the
/// working set too, unused).
fn violations(md: &Model, node: &Node) -> DMatrix<f64> {
    let k = node.act.len();
    let ga = DMatrix::from_fn(md.nrow, k, |j, p| md.gram[(j, node.act[p])]);
    -(&md.d + ga * &node.lam)
}

/// The inequality positions of the pruning pass, in the order they are popped (the
/// kernel scans from the last position down).
fn prune_positions(md: &Model, act: &[usize]) -> Vec<usize> {
    (0..act.len()).filter(|p| md.is_ineq(act[*p])).collect()
}

/// The cold start's working set (REFERENCE §7: `<name>_init`, then one step): every
/// independent equality row, then the seed rows (soft constraints' slack bounds).
fn initial_set(md: &Model) -> Vec<usize> {
    let mut act = Vec::new();
    for i in 0..md.nrow {
        if i >= md.neq && i < md.seed_from {
            continue;
        }
        if act.len() < md.nz && md.pivot(&act, i) > f64k::EPS_ZERO {
            act.push(i);
        }
    }
    act
}

/// Θ in the normalised parameters φ ∈ [-1, 1]^nf: the free entries of θ (those that
/// enter the routine and whose box is not a point), the box's centre and half-widths.
#[derive(Clone)]
struct Frame {
    free: Vec<usize>,
    center: Vec<f64>,
    half: Vec<f64>,
}

impl Frame {
    fn new(bx: &ParamBox) -> Frame {
        let nt = bx.lo.len();
        Frame {
            free: (0..nt)
                .filter(|i| bx.relevant[*i] && bx.hi[*i] > bx.lo[*i])
                .collect(),
            center: (0..nt).map(|i| 0.5 * (bx.lo[i] + bx.hi[i])).collect(),
            half: (0..nt).map(|i| 0.5 * (bx.hi[i] - bx.lo[i])).collect(),
        }
    }

    /// θ at φ (the entries that are not free at the box's centre).
    fn theta(&self, phi: &[f64]) -> Vec<f64> {
        let mut th = self.center.clone();
        for (k, &i) in self.free.iter().enumerate() {
            th[i] = self.center[i] + self.half[i] * phi[k];
        }
        th
    }
}

/// The routine's least-distance data as affine functions of φ.
fn model_of(baked: &Baked, frame: &Frame, rule: PivotRule) -> Model {
    let Frame { free, center, half } = frame;
    let nt = baked.dims.ntheta;
    let nf = free.len();
    let dmat = baked.d_matrix();
    let dm = baked.d_m_matrix();
    let dc = baked.real("d_c").unwrap_or(&[]);
    let nrow = baked.dims.nrow;
    let mut d = DMatrix::zeros(nrow, nf + 1);
    for j in 0..nrow {
        for (k, &i) in free.iter().enumerate() {
            d[(j, k)] = dm[(j, i)] * half[i];
        }
        let mut c = dc.get(j).copied().unwrap_or(0.0);
        for i in 0..nt {
            c += dm[(j, i)] * center[i];
        }
        d[(j, nf)] = c;
    }
    let dims = baked.index("dims").unwrap_or(&[]);
    let nseed = dims.get(f64k::DIM_NSEED).copied().unwrap_or(0);
    Model {
        nf,
        d,
        gram: &dmat * dmat.transpose(),
        dmat: dmat.clone(),
        neq: baked.dims.neq,
        nrow,
        nz: baked.dims.nz,
        seed_from: nrow.saturating_sub(nseed),
        max_iter: baked.max_iter,
        rule,
    }
}

/// How [`estimate_regions`] tells the regions of two points apart.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum PathKey {
    /// The generated routine replayed cold ([`replay`]): its status, iteration count,
    /// factor updates and the working set it ends on, in order (of an infeasible end
    /// its status and iterations alone). Points of one region take the same steps, so
    /// they get the same key: distinct keys are distinct regions, and the number of
    /// keys is at most the number of regions (two regions can end alike). Cheap: one
    /// replay.
    Routine,
    /// The certifier's model followed through the point (as [`Options::point`], no
    /// LP): every working-set change in order and the end (with the row whose add
    /// found an infeasible end), which name the explorer's region (one key per region).
    /// Tens of times the cost of a replay.
    Model,
}

impl PathKey {
    /// The name of `--json`'s `estimated_regions.key`.
    pub fn name(self) -> &'static str {
        match self {
            PathKey::Routine => "routine end (status, iterations, updates, final working set)",
            PathKey::Model => "model path (every working-set change)",
        }
    }
}

/// The number of regions estimated from the keys ([`PathKey`]) of uniform points of Θ,
/// by the species-richness estimators of ecology: the regions are the species, a
/// region is drawn with probability its share of Θ's volume.
#[derive(Debug, Clone, PartialEq)]
pub struct RegionEstimate {
    /// What tells regions apart.
    pub key: PathKey,
    /// Points drawn (uniform in Θ).
    pub samples: usize,
    /// Distinct keys among them: a lower bound on the regions (each is one, at least).
    pub distinct: usize,
    /// Keys seen once (f1) and twice (f2).
    pub singletons: usize,
    /// See [`RegionEstimate::singletons`].
    pub doubletons: usize,
    /// The bias-corrected Chao1 estimate `S + (n-1)/n · f1 (f1-1) / (2 (f2+1))`: a
    /// lower-bound estimator of the number of keys (exact in expectation when the
    /// rare regions have equal volumes; below the truth when their volumes differ,
    /// and far below it when the sample has seen little of the partition).
    pub chao1: f64,
    /// The Good–Turing coverage `1 - f1/n`: the estimated share of Θ's volume in the
    /// regions seen. 1 - coverage estimates the volume of the regions not seen.
    pub coverage: f64,
    /// Seconds taken.
    pub seconds: f64,
}

/// (distinct, f1, f2, Chao1, coverage) of a sample of `n` draws whose distinct
/// values were drawn `counts` times each ([`RegionEstimate`]).
fn species(counts: impl Iterator<Item = usize>, n: usize) -> (usize, usize, usize, f64, f64) {
    let (mut s, mut f1, mut f2) = (0usize, 0usize, 0usize);
    for c in counts {
        s += 1;
        match c {
            1 => f1 += 1,
            2 => f2 += 1,
            _ => {}
        }
    }
    if n == 0 {
        return (0, 0, 0, 0.0, 0.0);
    }
    let nf = n as f64;
    let (a, b) = (f1 as f64, f2 as f64);
    let chao1 = s as f64 + (nf - 1.0) / nf * a * (a - 1.0) / (2.0 * (b + 1.0));
    (s, f1, f2, chao1, 1.0 - a / nf)
}

/// Follows the model from `root` through the point φ (no LP): the key of its region,
/// the end's code, then the steps, then for an infeasible end the row whose add found
/// it (two regions can share their steps and differ by that row alone). None on a tie
/// of measure zero, where no outcome holds.
fn follow(ex: &mut Explorer, root: &Node, phi: DVector<f64>) -> Option<Vec<i64>> {
    ex.point = Some(phi);
    let mut node = root.clone();
    loop {
        match advance(ex, node) {
            Step::Leaf(n, end) => {
                let code = ["solved", "cap", "infeasible", "error"]
                    .iter()
                    .position(|e| *e == end)
                    .unwrap_or(4) as i64;
                let mut key = vec![code];
                key.extend_from_slice(&n.steps);
                if let Stage::Add { row, .. } = n.stage {
                    key.push(row as i64);
                }
                return Some(key);
            }
            Step::Children(mut c) => node = c.pop()?,
        }
    }
}

/// [`PathKey::Routine`] at θ: the engine reset (a cold start, as [`replay`]) and one
/// solve; (status, iterations, factor updates, the final working set in order), of an
/// infeasible end (status, iterations) alone: its last removals, hence its updates and
/// working set, can turn on the rounding of an exactly-zero entry (REFERENCE §7), so
/// they could tell apart points of one region.
fn routine_key(engine: &mut BakedEngine, theta: &[f64]) -> Vec<i64> {
    engine.reset();
    let sol = engine.solve(&DVector::from_column_slice(theta));
    let mut k = vec![i64::from(sol.status), i64::from(sol.iterations)];
    if sol.status != crate::bake::status::INFEASIBLE {
        k.push(engine.factor_updates() as i64);
        k.extend(engine.working_set().iter().map(|r| *r as i64));
    }
    k
}

/// Estimates the number of regions of Θ ([`RegionEstimate`]) from up to `samples`
/// uniform points (fewer when `max_seconds` runs out), their regions told apart by
/// `key`. Deterministic for a given number of points drawn.
pub fn estimate_regions(
    baked: &Baked,
    bx: &ParamBox,
    key: PathKey,
    samples: usize,
    max_seconds: f64,
) -> RegionEstimate {
    let frame = Frame::new(bx);
    let model = model_of(baked, &frame, PivotRule::MostViolated);
    estimate_in(baked, &frame, &model, key, samples, max_seconds)
}

/// [`estimate_regions`] on the model of [`certify_box`].
fn estimate_in(
    baked: &Baked,
    frame: &Frame,
    model: &Model,
    key: PathKey,
    samples: usize,
    max_seconds: f64,
) -> RegionEstimate {
    let t0 = Instant::now();
    let end = t0 + std::time::Duration::from_secs_f64(max_seconds.clamp(0.0, 1e7));
    let nf = frame.free.len();
    let mut rng = Rng::new(0xc4a0_1e57_0000_0001);
    // Keys by their 64-bit hash (SipHash with fixed keys: deterministic; two of 1e7
    // distinct keys collide with probability about 3e-6), to count millions of them.
    let mut seen: std::collections::HashMap<u64, usize> = std::collections::HashMap::new();
    let root = root_node(model);
    let mut ex = Explorer::new(model, end + std::time::Duration::from_secs(3600));
    let mut engine = BakedEngine::new(baked).theta_level();
    let mut n = 0;
    while n < samples && Instant::now() <= end {
        let phi: Vec<f64> = (0..nf).map(|_| 2.0 * rng.unit() - 1.0).collect();
        let k = match key {
            PathKey::Routine => Some(routine_key(&mut engine, &frame.theta(&phi))),
            PathKey::Model => follow(&mut ex, &root, DVector::from_vec(phi)),
        };
        n += 1;
        if let Some(k) = k {
            use std::hash::{Hash, Hasher};
            let mut h = std::hash::DefaultHasher::new();
            k.hash(&mut h);
            *seen.entry(h.finish()).or_insert(0) += 1;
        }
    }
    let (distinct, singletons, doubletons, chao1, coverage) = species(seen.values().copied(), n);
    RegionEstimate {
        key,
        samples: n,
        distinct,
        singletons,
        doubletons,
        chao1,
        coverage,
        seconds: t0.elapsed().as_secs_f64(),
    }
}

/// The exploration's root: all of Θ, the routine at its cold start ([`initial_set`],
/// then the pruning pass when that set holds inequality rows).
fn root_node(md: &Model) -> Node {
    let nf = md.nf;
    let act = initial_set(md);
    let k = act.len();
    let stage = if act.iter().any(|r| *r >= md.neq) {
        match md.lam_star(&act) {
            Some(ls) => Stage::Prune {
                lam_star: ls,
                pending: prune_positions(md, &act),
                drop: Vec::new(),
            },
            None => Stage::Iter,
        }
    } else {
        Stage::Iter
    };
    Node {
        halves: None,
        nh: 0,
        nh_compact: 0,
        lo: std::rc::Rc::new(vec![-1.0; nf]),
        hi: std::rc::Rc::new(vec![1.0; nf]),
        center: DVector::zeros(nf),
        radius: 1.0,
        basis: Some(std::rc::Rc::new(Warm {
            rows: root_basis(nf),
            inv: None,
            since: 0,
        })),
        act,
        lam: DMatrix::zeros(k, nf + 1),
        partial: None,
        iter: 0,
        updates: 0,
        stage,
        steps: Vec::new(),
    }
}

/// Certifies the baked routine of `compiled` over `bx`.
pub fn certify_box(baked: &Baked, bx: &ParamBox, opts: &Options) -> Certificate {
    let t0 = Instant::now();
    let frame = Frame::new(bx);
    let Frame { free, center, half } = frame.clone();
    let nf = free.len();
    let nrow = baked.dims.nrow;
    let model = model_of(baked, &frame, opts.rule);
    let max_s = opts.max_seconds.clamp(0.0, 1e7);
    let kept = |on: bool| {
        if on && opts.point.is_none() {
            (SAMPLE_SHARE * max_s).min(SAMPLE_MAX_SECONDS)
        } else {
            0.0
        }
    };
    let sample_s = kept(opts.samples > 0);
    let estimate_s = kept(opts.estimate_samples > 0);
    let deadline = t0 + std::time::Duration::from_secs_f64(max_s - sample_s - estimate_s);
    let end = t0 + std::time::Duration::from_secs_f64(max_s);
    let mut ex = Explorer::new(&model, deadline);
    ex.point = opts.point.as_ref().map(|th| {
        DVector::from_fn(nf, |k, _| {
            let i = free[k];
            (th[i] - center[i]) / half[i]
        })
    });
    ex.prof = Profile {
        on: std::env::var_os("MPC_CERTIFY_PROFILE").is_some(),
        primal_only: opts.lp == LpMethod::Primal,
        compact_every: std::env::var("MPC_CERTIFY_COMPACT")
            .ok()
            .and_then(|v| v.parse().ok())
            .unwrap_or(COMPACT_EVERY),
        ..Profile::default()
    };
    let to_theta = |phi: &DVector<f64>| frame.theta(phi.as_slice());
    let mut cert = Certificate {
        max_iterations: 0,
        worst_theta: center.clone(),
        max_updates: 0,
        worst_updates_theta: center.clone(),
        regions: 0,
        open: 0,
        slivers: 0,
        lps: 0,
        lp_fallbacks: 0,
        seconds: 0.0,
        complete: true,
        param_box: bx.clone(),
        max_iter: baked.max_iter,
        region_list: Vec::new(),
        model_warnings: 0,
        per_step_iterations: 0,
        per_step_m4f_instructions: 0.0,
        dimension: nf,
        rank: crate::analysis::numerical_rank(&model.d.columns(0, nf).into_owned()),
        sampled: 0,
        sampled_max: 0,
        bound_from_samples: false,
        estimate: None,
    };
    if nrow == 0 {
        cert.seconds = t0.elapsed().as_secs_f64();
        return cert;
    }
    let root = root_node(&model);
    let mut best_radius = 0.0;
    let mut best_upd_radius = 0.0;
    let mut stack = vec![root];
    // Any node is a lower bound: the routine takes at least its iterations so far at
    // every point of its region (used when a limit stops the exploration early).
    let mut lower = (0usize, 0.0f64, center.clone());
    while let Some(node) = stack.pop() {
        if cert.regions >= opts.max_regions || ex.stopped {
            cert.complete = false;
            cert.open = stack.len() + 1;
            break;
        }
        if node.iter > lower.0 || (node.iter == lower.0 && node.radius > lower.1) {
            lower = (node.iter, node.radius, to_theta(&node.center));
        }
        let (leaf, end) = match advance(&mut ex, node) {
            Step::Children(c) => {
                if ex.stopped {
                    // (The node split was cut short: it is still open.)
                    cert.complete = false;
                    cert.open = stack.len() + 1;
                    break;
                }
                stack.extend(c);
                continue;
            }
            Step::Leaf(n, e) => (*n, e),
        };
        cert.regions += 1;
        let th = to_theta(&leaf.center);
        if leaf.iter > cert.max_iterations
            || (leaf.iter == cert.max_iterations && leaf.radius > best_radius)
        {
            cert.max_iterations = leaf.iter;
            cert.worst_theta = th.clone();
            best_radius = leaf.radius;
        }
        if leaf.updates > cert.max_updates
            || (leaf.updates == cert.max_updates && leaf.radius > best_upd_radius)
        {
            cert.max_updates = leaf.updates;
            cert.worst_updates_theta = th.clone();
            best_upd_radius = leaf.radius;
        }
        if opts.keep_regions {
            cert.region_list.push(Region {
                iterations: leaf.iter,
                updates: leaf.updates,
                theta: th,
                radius: leaf.radius,
                steps: leaf.steps.clone(),
                end,
            });
        }
    }
    if !cert.complete && lower.0 > cert.max_iterations {
        cert.max_iterations = lower.0;
        cert.worst_theta = lower.2;
    }
    if !cert.complete && estimate_s > 0.0 {
        cert.estimate = Some(estimate_in(
            baked,
            &frame,
            &model,
            PathKey::Routine,
            opts.estimate_samples,
            estimate_s,
        ));
    }
    if !cert.complete && sample_s > 0.0 {
        let to_phi = |th: &[f64]| -> Vec<f64> {
            free.iter()
                .map(|&i| ((th[i] - center[i]) / half[i]).clamp(-1.0, 1.0))
                .collect()
        };
        let mut rng = Rng::new(0x5eed_ce27_1f1e_d00d);
        let mut best_phi = to_phi(&cert.worst_theta);
        let mut best_upd = 0;
        for s in 0..opts.samples {
            if Instant::now() > end {
                break;
            }
            let phi: Vec<f64> = match s % 3 {
                0 => (0..nf).map(|_| 2.0 * rng.unit() - 1.0).collect(),
                1 => (0..nf)
                    .map(|_| if rng.unit() < 0.5 { -1.0 } else { 1.0 })
                    .collect(),
                _ => best_phi
                    .iter()
                    .map(|v| {
                        let u = rng.unit();
                        if u < 0.1 {
                            if rng.unit() < 0.5 { -1.0 } else { 1.0 }
                        } else if u < 0.25 {
                            2.0 * rng.unit() - 1.0
                        } else if u < 0.5 {
                            (v + 0.1 * (2.0 * rng.unit() - 1.0)).clamp(-1.0, 1.0)
                        } else {
                            *v
                        }
                    })
                    .collect(),
            };
            let th = to_theta(&DVector::from_vec(phi.clone()));
            let (_, it, upd) = replay(baked, &th);
            let it = it as usize;
            cert.sampled += 1;
            if it > cert.sampled_max || (it == cert.sampled_max && s % 3 == 2) {
                best_phi = phi;
            }
            if it > cert.sampled_max {
                cert.sampled_max = it;
                if it > cert.max_iterations {
                    cert.max_iterations = it;
                    cert.worst_theta = th.clone();
                    cert.bound_from_samples = true;
                }
            }
            if upd > best_upd {
                best_upd = upd;
                if upd > cert.max_updates {
                    cert.max_updates = upd;
                    cert.worst_updates_theta = th;
                }
            }
        }
    }
    if ex.prof.on {
        let p = &ex.prof;
        eprintln!(
            "[certify profile] {:.2} s: {} regions, {} LPs ({} Chebyshev, {} children kept part of the parent's ball); dual simplex {:.2} s ({} pivots, failed {:?} (basis, singular, residual, negative multiplier, no leave, budget, excess)); box LPs of compactions {:.2} s ({} compactions kept {} of {} rows); primal {:.2} s ({} iterations), failed {:?} (optimal, budget, singular, no block); {} by interior point in {:.2} s",
            t0.elapsed().as_secs_f64(),
            cert.regions,
            ex.lps,
            p.cheb,
            p.kept_part,
            p.dual_s,
            p.dual_pivots,
            p.dual_fail,
            p.compact_s,
            p.compactions,
            p.compact_rows_kept,
            p.compact_rows_in,
            p.lp_s - p.compact_s,
            p.lp_iters,
            p.fail,
            ex.fallbacks,
            p.ipm_s
        );
    }
    cert.lps = ex.lps;
    cert.lp_fallbacks = ex.fallbacks;
    cert.slivers = ex.slivers;
    cert.model_warnings = ex.warnings;
    cert.seconds = t0.elapsed().as_secs_f64();
    cert
}

/// Seconds the certification of `codegen.iteration_bound: certified` may take at
/// generation before it gives up (the spec is then rejected).
pub const BAKE_MAX_SECONDS: f64 = 120.0;

/// `codegen.iteration_bound: certified` (REFERENCE §7): the certified cold iteration
/// count of `baked`, the warm cap the generated step is baked with. An error when Θ is
/// unbounded or the exploration does not complete within [`BAKE_MAX_SECONDS`].
pub fn certified_cold_count(
    baked: &Baked,
    problem: &crate::problem::Problem,
) -> Result<usize, crate::bake::BakeError> {
    use crate::bake::BakeError;
    let bx = param_box_of(problem, baked).map_err(|(path, what, _)| {
        BakeError::Certify(
            format!("iteration_bound: certified needs the parameter box of `certify`, and {what} ({path})"),
            format!("give {path} a finite box (REFERENCE §7), or remove codegen.iteration_bound"),
        )
    })?;
    let opts = Options {
        max_seconds: BAKE_MAX_SECONDS,
        samples: 0,
        estimate_samples: 0,
        ..Options::default()
    };
    let cert = certify_box(baked, &bx, &opts);
    if !cert.complete {
        return Err(BakeError::Certify(
            format!(
                "iteration_bound: certified needs a complete certificate, and the exploration stopped after {} regions ({:.0} s; at least {} iterations)",
                cert.regions, cert.seconds, cert.max_iterations
            ),
            "shrink the certify box (REFERENCE §7) or the horizon, or remove codegen.iteration_bound (run `mpc-gen certify` to see how far it gets)".into(),
        ));
    }
    Ok(cert.max_iterations.max(1))
}

/// Instructions of one QP iteration of the f32 C controller on the Cortex-M4F
/// (arm-none-eabi-gcc -Os, qemu's instruction count; BENCHMARKS.md "On the target"),
/// modelled as `a + b·nc·nz` (nc constraint rows, nz variables): the upper envelope of
/// the measured (max − median) / (iterations − 1) of the DC servo (nc·nz = 20·10,
/// 3475), AFTI-16 (20·20, 5326) and the quadcopter (70·40, 6467), the line through the
/// last two. An estimate from three specs, not a measurement of this one.
pub const M4F_ITER_BASE: f64 = 5150.0;
/// See [`M4F_ITER_BASE`]: instructions per (row × variable) of one iteration.
pub const M4F_ITER_PER_ROW_VAR: f64 = 0.48;
/// Instructions of a one-iteration step on the Cortex-M4F (the θ maps, the set-up, the
/// input clip), `c + d·nc·nz`: above the measured medians 2040, 2560, 9000 of the same
/// three specs.
pub const M4F_STEP_BASE: f64 = 1600.0;
/// See [`M4F_STEP_BASE`].
pub const M4F_STEP_PER_ROW_VAR: f64 = 2.7;

/// The worst case per step under `codegen.iteration_bound: certified`: the warm solve
/// capped at the certified count C, then the cold restart, 2 C iterations; and its
/// instruction estimate on the Cortex-M4F: two step set-ups ([`M4F_STEP_BASE`]), 2 C
/// iterations ([`M4F_ITER_BASE`]) and the warm start's refactored working set (at most
/// min(nz, nc) rows, each counted as one iteration: BENCHMARKS.md measures 17.7k
/// instructions for the DC servo's 10 rows against 1.9k for an empty set).
pub fn per_step_bound(baked: &Baked, certified: usize) -> (usize, f64) {
    let iters = 2 * certified;
    let nc = (baked.dims.nrow - baked.dims.neq) as f64;
    let nz = baked.dims.nz as f64;
    let per_iter = M4F_ITER_BASE + M4F_ITER_PER_ROW_VAR * nc * nz;
    let base = M4F_STEP_BASE + M4F_STEP_PER_ROW_VAR * nc * nz;
    let refactor = nz.min(baked.dims.nrow as f64);
    let instr = 2.0 * base + (iters as f64 + refactor) * per_iter;
    (iters, instr)
}

/// [`param_box`] then [`certify_box`].
pub fn certify(compiled: &Compiled, opts: &Options) -> Result<Certificate, SpecError> {
    let baked = crate::bake::bake(&compiled.qp, &compiled.problem).map_err(|e| {
        SpecError::new(
            "",
            None,
            e.to_string(),
            "check the scaling of the model and weights",
        )
    })?;
    let bx = param_box(compiled, &baked)?;
    let mut cert = certify_box(&baked, &bx, opts);
    let (it, ins) = if cert.complete {
        per_step_bound(&baked, cert.max_iterations)
    } else {
        (0, 0.0)
    };
    cert.per_step_iterations = it;
    cert.per_step_m4f_instructions = ins;
    present_window(compiled, &mut cert.worst_theta);
    present_window(compiled, &mut cert.worst_updates_theta);
    Ok(cert)
}

/// Without preview the routine reads r(k) only: the window's later entries (fixed at
/// their box's centre) are shown as r(k), the window the controller would be given.
pub fn present_window(compiled: &Compiled, theta: &mut [f64]) {
    let pb = &compiled.problem;
    if pb.preview() {
        return;
    }
    let base = pb.nx() + pb.nd() + pb.nv() + pb.nu();
    let p = pb.ny();
    for i in base + p..theta.len() {
        theta[i] = theta[base + (i - base) % p];
    }
}

/// The cold-started routine at θ, as generated: a fresh controller (zeroed work, as
/// after `<name>_init`) and one solve. Returns (status, iterations, factor updates).
pub fn replay(baked: &Baked, theta: &[f64]) -> (i32, u32, usize) {
    let mut e = BakedEngine::new(baked).theta_level();
    let s = e.solve(&DVector::from_column_slice(theta));
    (s.status, s.iterations, e.factor_updates())
}

/// The certificate as the JSON object of `certify --json`.
pub fn json(compiled: &Compiled, cert: &Certificate) -> serde_json::Value {
    use serde_json::json;
    let pb = &compiled.problem;
    let (n, nd, nv, m) = (pb.nx(), pb.nd(), pb.nv(), pb.nu());
    let split = |th: &[f64]| {
        let mut o = serde_json::Map::new();
        o.insert("x".into(), json!(th[..n]));
        if nd > 0 {
            o.insert("d".into(), json!(th[n..n + nd]));
        }
        if nv > 0 {
            o.insert("v".into(), json!(th[n + nd..n + nd + nv]));
        }
        let b = n + nd + nv;
        o.insert("u_prev".into(), json!(th[b..b + m]));
        o.insert("r".into(), json!(th[b + m..]));
        serde_json::Value::Object(o)
    };
    let bx = &cert.param_box;
    json!({
        "name": pb.name,
        "complete": cert.complete,
        "max_iterations": cert.max_iterations,
        "max_factor_updates": cert.max_updates,
        "lower_bound": cert.max_iterations,
        "worst_point": split(&cert.worst_theta),
        "worst_point_factor_updates": split(&cert.worst_updates_theta),
        "regions": cert.regions,
        "regions_open": cert.open,
        "regions_lower_bound": cert.regions + cert.open,
        "parameter_dimension": cert.dimension,
        "parameter_rank": cert.rank,
        "sampled_points": cert.sampled,
        "sampled_max_iterations": cert.sampled_max,
        "lower_bound_from": if cert.complete { "complete" } else if cert.bound_from_samples { "samples" } else { "exploration" },
        "estimated_regions": cert.estimate.as_ref().map(estimate_json),
        "seconds": cert.seconds,
        "lps": cert.lps,
        "lp_fallbacks": cert.lp_fallbacks,
        "slivers": cert.slivers,
        "model_warnings": cert.model_warnings,
        "iteration_cap": cert.max_iter,
        "iteration_bound_certified": pb.codegen.iteration_bound == crate::problem::IterationBound::Certified,
        "per_step_iterations": cert.per_step_iterations,
        "per_step_m4f_instructions_estimate": cert.per_step_m4f_instructions.round(),
        "box": {
            "min": split(&bx.lo),
            "max": split(&bx.hi),
            "relevant": bx.relevant,
        },
    })
}

/// `--json`'s `estimated_regions`.
fn estimate_json(e: &RegionEstimate) -> serde_json::Value {
    serde_json::json!({
        "method": "Chao1 (bias-corrected) and Good-Turing coverage on uniform points of the box",
        "key": e.key.name(),
        "samples": e.samples,
        "distinct": e.distinct,
        "singletons": e.singletons,
        "doubletons": e.doubletons,
        "chao1": e.chao1.round(),
        "coverage": e.coverage,
        "seconds": e.seconds,
    })
}

/// The certificate as the text report of `certify`.
pub fn text(compiled: &Compiled, cert: &Certificate) -> String {
    use std::fmt::Write;
    let pb = &compiled.problem;
    let mut o = String::new();
    let what = if cert.complete {
        "certified maximum"
    } else {
        "LOWER BOUND only (a limit stopped the exploration)"
    };
    let _ = writeln!(
        o,
        "certify {}: the cold-started QP routine over the box Θ",
        pb.name
    );
    let _ = writeln!(
        o,
        "  iterations:     {} ({what}; cap {})",
        cert.max_iterations, cert.max_iter
    );
    let _ = writeln!(o, "  factor updates: {}", cert.max_updates);
    let _ = writeln!(
        o,
        "  regions:        {}{} ({} LPs, {} of them by interior point, {} slivers below radius {:e} left out)",
        cert.regions,
        if cert.complete {
            String::new()
        } else {
            format!(
                " so far, at least {} in all ({} found and not yet followed when the limit stopped it)",
                cert.regions + cert.open,
                cert.open
            )
        },
        cert.lps,
        cert.lp_fallbacks,
        cert.slivers,
        MIN_RADIUS
    );
    let _ = writeln!(
        o,
        "  parameters:     {} free, the routine's data of rank {} in them",
        cert.dimension, cert.rank
    );
    if cert.sampled > 0 {
        let _ = writeln!(
            o,
            "  replayed:       {} points of Θ after the limit, at most {} iterations{}",
            cert.sampled,
            cert.sampled_max,
            if cert.bound_from_samples {
                " (the lower bound above is one of them)"
            } else {
                ""
            }
        );
    }
    if let Some(e) = &cert.estimate {
        let _ = writeln!(
            o,
            "  estimate:       at least {} regions: the distinct ends of {} uniform points of Θ ({} seen once, {} twice); Chao1 {:.0} (an estimate from below: regions too small to be hit are missed); the regions seen cover {:.2} % of Θ (Good-Turing)",
            e.distinct,
            e.samples,
            e.singletons,
            e.doubletons,
            e.chao1,
            100.0 * e.coverage
        );
    }
    let _ = writeln!(o, "  time:           {:.2} s", cert.seconds);
    if !cert.complete {
        let _ = writeln!(
            o,
            "  per step:       no bound (codegen.iteration_bound: certified needs a complete certificate)"
        );
    } else {
        let _ = writeln!(
            o,
            "  per step:       {} iterations at most under codegen.iteration_bound: certified ({}; warm cap {} + cold {}), about {:.0} instructions on the Cortex-M4F (estimate, REFERENCE §7)",
            cert.per_step_iterations,
            if pb.codegen.iteration_bound == crate::problem::IterationBound::Certified {
                "this spec sets it"
            } else {
                "not set in this spec: its warm steps are capped by max_iter alone"
            },
            cert.max_iterations,
            cert.max_iterations,
            cert.per_step_m4f_instructions
        );
    }
    let (n, m) = (pb.nx() + pb.nd() + pb.nv(), pb.nu());
    let th = &cert.worst_theta;
    let fmt = |v: &[f64]| {
        v.iter()
            .map(|x| format!("{x:.6}"))
            .collect::<Vec<_>>()
            .join(", ")
    };
    let _ = writeln!(o, "  worst point:    x = [{}]", fmt(&th[..n]));
    let _ = writeln!(o, "                  u_prev = [{}]", fmt(&th[n..n + m]));
    let _ = writeln!(o, "                  r = [{}]", fmt(&th[n + m..]));
    if cert.model_warnings > 0 {
        let _ = writeln!(
            o,
            "  warning: the affine model disagreed with itself at {} region centres",
            cert.model_warnings
        );
    }
    o
}

/// The Chebyshev LP `max r  s.t.  a_i·φ + r <= b_i (unit a_i),  |φ_k| + r <= 1,  r >= r_lo`
/// by a primal active-set method from the feasible point `x0 = (φ0, r0)`: the
/// gradient projected on the working set's null space until a constraint blocks, a
/// constraint with a negative multiplier dropped (the first one in the working set),
/// the lowest index on ratio ties. Dense, for the few parameters of a certification
/// (nf + 1 unknowns). `hs` holds the half-spaces as rows `a_1..a_nf, b`. None when it
/// does not converge in its budget.
fn cheb_active_set_x(hs: &[f64], x0: &DVector<f64>) -> (DVector<f64>, f64, LpExit, usize) {
    let n = x0.len();
    let mut c = DVector::zeros(n);
    c[n - 1] = 1.0;
    lp_active_set_x(hs, x0, &c, x0[n - 1].min(0.0) - 1.0)
}

/// See [`accept`].
const ACCEPT_EXCESS_FACTOR: f64 = 100.0;

/// A row of the Chebyshev LP in a basis of [`cheb_dual`]: half-space `H(i)` of the
/// region's list, or box row `B(2k)` (`φ_k + r <= 1`) / `B(2k + 1)` (`-φ_k + r <= 1`).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum BRow {
    H(usize),
    B(usize),
}

/// The Chebyshev LP of the whole box: φ = 0, r = 1, with the box rows of φ_0 both
/// ways and of every other φ_k upwards (dual feasible: c = e_r is half of each of the
/// first two rows).
fn root_basis(nf: usize) -> Vec<BRow> {
    let mut b = vec![BRow::B(0), BRow::B(1)];
    b.extend((1..nf).map(|k| BRow::B(2 * k)));
    b
}

/// Feasibility tolerance of [`cheb_dual`] (half-spaces of unit normal, values of
/// order 1).
const DUAL_TOL: f64 = 1e-11;

/// The Chebyshev LP `max r  s.t.  a_i·φ + r <= b_i,  ±φ_k + r <= 1` (the rows of
/// [`lp_active_set`] without the bound on r) by the dual simplex method from the
/// dual-feasible `basis` (nf + 1 rows; the parent region's optimal basis: a child
/// only adds half-spaces, so it stays dual feasible, and the few added rows that
/// cut the parent's ball take a few pivots). Each iterate's r is an upper bound on
/// the optimum, so the method stops as soon as it is negative (the region is empty).
/// Returns the vertex, its basis and the basis's inverse, the pivots and the vertex's
/// excess over the rows (0 when stopped at a negative bound). `inv` is the inverse of
/// `basis`'s matrix when known (`since`: its rank-one updates since it was inverted
/// afresh), else it is inverted here.
fn cheb_dual(
    hs: &[f64],
    nf: usize,
    basis: Vec<BRow>,
    inv: Option<&DMatrix<f64>>,
    since: usize,
) -> Result<DualOut, DualFail> {
    dual_simplex(hs, nf, basis, inv, since)
}

/// What [`cheb_dual`] returns.
struct DualOut {
    x: DVector<f64>,
    r: f64,
    basis: Vec<BRow>,
    inv: DMatrix<f64>,
    since: usize,
    pivots: usize,
    excess: f64,
}

/// Pivots of [`dual_simplex`] between two inversions of its basis (rank-one updates
/// between, every residual checked).
const REFRESH: usize = 16;

/// [`cheb_dual`]'s method. Every iterate's r is an upper bound on the optimum (its
/// dual certificate is checked: `A_Bᵀ y = e_r`, `y >= 0` to rounding). The row
/// entering is the most violated one (the first violated after many pivots, against
/// cycling), the one leaving by Harris's ratio test.
fn dual_simplex(
    hs: &[f64],
    nf: usize,
    mut basis: Vec<BRow>,
    inv: Option<&DMatrix<f64>>,
    since0: usize,
) -> Result<DualOut, DualFail> {
    let n = nf + 1;
    if nf == 0 || basis.len() != n {
        return Err(DualFail::Basis);
    }
    let st = n;
    let h = hs.len() / st;
    let mut cvec = DVector::zeros(n);
    cvec[nf] = 1.0;
    let nbox = 2 * nf;
    let row = |r: BRow| -> (DVector<f64>, f64) {
        let mut v = DVector::zeros(n);
        match r {
            BRow::H(i) => {
                v.rows_mut(0, nf).copy_from_slice(&hs[i * st..i * st + nf]);
                v[nf] = 1.0;
                (v, hs[i * st + nf])
            }
            BRow::B(j) => {
                v[j / 2] = if j % 2 == 0 { 1.0 } else { -1.0 };
                v[nf] = 1.0;
                (v, 1.0)
            }
        }
    };
    let order = |r: BRow| match r {
        BRow::H(i) => i,
        BRow::B(j) => h + j,
    };
    let mut in_b = vec![false; h + nbox];
    for r in &basis {
        let i = order(*r);
        if i >= in_b.len() || in_b[i] {
            return Err(DualFail::Basis);
        }
        in_b[i] = true;
    }
    let budget = 20 * n + 4 * h + 100;
    let mut bm = DMatrix::zeros(n, n);
    let mut bb = DVector::zeros(n);
    for (q, r) in basis.iter().enumerate() {
        let (v, b) = row(*r);
        bm.set_row(q, &v.transpose());
        bb[q] = b;
    }
    // Pivots since `binv` was last inverted afresh (between, rank-one updates; a
    // warm inverse counts as updated: a residual then inverts afresh, no failure).
    let (mut binv, mut since) = match inv {
        Some(m) if m.nrows() == n && m.ncols() == n => (m.clone(), since0.max(1)),
        _ => (bm.clone().try_inverse().ok_or(DualFail::Singular)?, 0),
    };
    let mut viol = vec![0.0; h];
    for it in 0..budget {
        let (x, y) = loop {
            let x = &binv * &bb;
            // The multipliers y = A_B⁻ᵀ c.
            let y: DVector<f64> = binv.tr_mul(&cvec);
            // The dual certificate and the vertex must hold to rounding, else the
            // bound is not trusted (after an update: inverted afresh first).
            let res = (bm.tr_mul(&y) - &cvec).amax().max((&bm * &x - &bb).amax());
            if res <= 1e-9 {
                break (x, y);
            }
            if since == 0 {
                return Err(DualFail::Residual);
            }
            binv = bm.clone().try_inverse().ok_or(DualFail::Singular)?;
            since = 0;
        };
        if y.iter().any(|v| *v < -1e-9) {
            return Err(DualFail::NegativeMultiplier);
        }
        let r = x[nf];
        if r < -1e-8 {
            return Ok(DualOut {
                x: x.rows(0, nf).into_owned(),
                r,
                basis,
                inv: binv,
                since,
                pivots: it,
                excess: 0.0,
            });
        }
        // The entering row: the most violated (or the first, against cycling).
        let bland = it > 10 * n;
        let xf = x.rows(0, nf);
        for (i, rw) in hs.chunks_exact(st).enumerate() {
            let mut acc = 0.0;
            for k in 0..nf {
                acc += rw[k] * xf[k];
            }
            viol[i] = acc - rw[nf] + r;
        }
        let mut enter: Option<(BRow, f64)> = None;
        let mut consider = |cand: BRow, v: f64, idx: usize| {
            if v > DUAL_TOL && !in_b[idx] {
                let better = match enter {
                    None => true,
                    Some((_, w)) => !bland && v > w,
                };
                if better {
                    enter = Some((cand, v));
                }
            }
        };
        for (i, v) in viol.iter().enumerate() {
            consider(BRow::H(i), *v, i);
        }
        for k in 0..nf {
            consider(BRow::B(2 * k), xf[k] + r - 1.0, h + 2 * k);
            consider(BRow::B(2 * k + 1), -xf[k] + r - 1.0, h + 2 * k + 1);
        }
        let Some((e, _)) = enter else {
            // Optimal: the vertex's largest excess over the rows (at most DUAL_TOL).
            let mut excess = viol.iter().fold(0.0, |m, v| f64::max(m, *v));
            for k in 0..nf {
                excess = excess.max(xf[k].abs() + r - 1.0);
            }
            return Ok(DualOut {
                x: xf.into_owned(),
                r,
                basis,
                inv: binv,
                since,
                pivots: it,
                excess,
            });
        };
        // Harris's two passes: the largest step any row allows with its multiplier
        // relaxed by DUAL_TOL, then of the rows within it the largest pivot (a tiny
        // pivot would leave a nearly singular basis).
        let (ae, be) = row(e);
        let d = binv.tr_mul(&ae);
        let piv = 1e-9 * d.amax().max(1.0);
        let mut tmax = f64::INFINITY;
        for q in 0..n {
            if d[q] > piv {
                tmax = tmax.min((y[q].max(0.0) + DUAL_TOL) / d[q]);
            }
        }
        let mut leave: Option<(usize, f64)> = None;
        for q in 0..n {
            if d[q] > piv && y[q].max(0.0) / d[q] <= tmax && leave.is_none_or(|(_, dq)| d[q] > dq) {
                leave = Some((q, d[q]));
            }
        }
        let (q, _) = leave.ok_or(DualFail::NoLeave)?;
        in_b[order(basis[q])] = false;
        in_b[order(e)] = true;
        basis[q] = e;
        // Row q of A_B becomes a_e: A⁻¹ loses (A⁻¹ e_q)(d - e_q)ᵀ / d_q (a_qᵀ A⁻¹ =
        // e_qᵀ, a_eᵀ A⁻¹ = dᵀ), inverted afresh every REFRESH pivots.
        bm.set_row(q, &ae.transpose());
        bb[q] = be;
        since += 1;
        if since >= REFRESH {
            binv = bm.clone().try_inverse().ok_or(DualFail::Singular)?;
            since = 0;
        } else {
            let col = binv.column(q).into_owned();
            let mut dm = d.clone();
            dm[q] -= 1.0;
            let dq = d[q];
            binv -= col * (dm.transpose() / dq);
        }
    }
    Err(DualFail::Budget)
}

/// Why [`cheb_dual`] gave up.
#[derive(Debug, Clone, Copy)]
enum DualFail {
    /// The start is not a basis.
    Basis,
    Singular,
    /// The vertex or the dual certificate does not hold to rounding.
    Residual,
    NegativeMultiplier,
    /// No row can leave (the LP would be infeasible: rounding).
    NoLeave,
    Budget,
    /// It ended with a vertex outside the region by more than its tolerance.
    Excess,
}

/// A ball `(c, r)` with `excess` over the region from a Chebyshev LP: kept when the
/// ball shrunk by the excess has [`MIN_RADIUS`] (the largest or not: the method may
/// have stopped at its budget, a ball in the region shows the region is not a
/// sliver), or when the LP's optimum is below the threshold, with or without the
/// excess (a sliver or empty): an optimum whose vertex rounding moved by `excess`
/// has a value within about that of the true one, so an optimum below `MIN_RADIUS`
/// by [`ACCEPT_EXCESS_FACTOR`] times the excess is one (measured: the optima of empty
/// regions, r of -1e-3 to -0.2, came with an excess of 1e-10 to 7e-8, and a fixed
/// tolerance of 1e-10 sent 12 % of the LPs to Clarabel for nothing). None: the LP's
/// answer decides nothing.
fn accept(c: DVector<f64>, r: f64, excess: f64, optimal: bool) -> Option<(DVector<f64>, f64)> {
    let inner = r - excess;
    if inner >= MIN_RADIUS || (optimal && r + ACCEPT_EXCESS_FACTOR * excess < MIN_RADIUS) {
        Some((c, inner))
    } else {
        None
    }
}

/// `max c·(φ, r)` over the constraints of [`cheb_active_set_x`] (with `r >= r_lo`), from
/// the feasible point `x0`, by the same primal active-set method. With `c = (±e_k, 0)`
/// and `r_lo = 0` its optimum is the region's extent along φ_k (r = 0 is feasible for
/// every point of the region).
fn lp_active_set(
    hs: &[f64],
    x0: &DVector<f64>,
    c: &DVector<f64>,
    r_lo: f64,
) -> (DVector<f64>, f64, bool) {
    let (x, r, exit, _) = lp_active_set_x(hs, x0, c, r_lo);
    (x, r, exit == LpExit::Optimal)
}

/// How [`lp_active_set_x`] ended.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum LpExit {
    Optimal,
    /// Its iteration budget ran out.
    Budget,
    /// The working set's R had a zero pivot.
    Singular,
    /// No constraint blocked the step (cannot happen on a bounded LP but by rounding).
    NoBlock,
}

/// The QR factors of a set of columns (up to n of length n), kept by modified
/// Gram–Schmidt with one re-orthogonalisation as columns are appended: orthonormal
/// `q` and upper triangular `r` (columns 0..k) with `[a_1 .. a_k] = Q R`.
struct Mgs {
    q: Vec<DVector<f64>>,
    r: DMatrix<f64>,
}

impl Mgs {
    fn new(n: usize) -> Self {
        Mgs {
            q: Vec::with_capacity(n),
            r: DMatrix::zeros(n, n),
        }
    }

    /// Appends the column `a`; false when it lies in the span of the others (a zero
    /// diagonal of R: the working set is singular) or is not finite.
    fn push(&mut self, a: &DVector<f64>) -> bool {
        let k = self.q.len();
        if k >= self.r.nrows() {
            return false;
        }
        let mut v = a.clone();
        for i in 0..k {
            self.r[(i, k)] = 0.0;
        }
        for _ in 0..2 {
            for (i, qi) in self.q.iter().enumerate() {
                let d = qi.dot(&v);
                self.r[(i, k)] += d;
                v.axpy(-d, qi, 1.0);
            }
        }
        let rho = v.norm();
        self.r[(k, k)] = rho;
        if !(rho > 0.0 && rho.is_finite()) {
            return false;
        }
        self.q.push(v / rho);
        true
    }

    /// The projection of `c` on the null space of the columns' transposes, and the
    /// multipliers μ with `R μ = Qᵀ c` (None when R has a zero diagonal).
    fn project(&self, c: &DVector<f64>) -> Option<(DVector<f64>, DVector<f64>)> {
        let k = self.q.len();
        let qc = DVector::from_fn(k, |i, _| self.q[i].dot(c));
        let mut p = c.clone();
        for (i, qi) in self.q.iter().enumerate() {
            p.axpy(-qc[i], qi, 1.0);
        }
        let mut mu = qc;
        for i in (0..k).rev() {
            let mut s = mu[i];
            for j in i + 1..k {
                s -= self.r[(i, j)] * mu[j];
            }
            let d = self.r[(i, i)];
            if d == 0.0 {
                return None;
            }
            mu[i] = s / d;
        }
        Some((p, mu))
    }
}

/// [`lp_active_set`] with the way it ended and the iterations it took.
fn lp_active_set_x(
    hs: &[f64],
    x0: &DVector<f64>,
    c: &DVector<f64>,
    r_lo: f64,
) -> (DVector<f64>, f64, LpExit, usize) {
    let n = x0.len();
    let nf = n - 1;
    let st = nf + 1;
    let h = hs.len() / st;
    let m = h + 2 * nf + 1;
    // Row i of the constraint matrix, dotted with v, and its right-hand side.
    let dot = |i: usize, v: &DVector<f64>| -> f64 {
        if i < h {
            let a = &hs[i * st..i * st + nf];
            a.iter().zip(v.iter()).map(|(x, y)| x * y).sum::<f64>() + v[nf]
        } else if i < h + 2 * nf {
            let k = (i - h) / 2;
            let s = if (i - h).is_multiple_of(2) { 1.0 } else { -1.0 };
            s * v[k] + v[nf]
        } else {
            -v[nf]
        }
    };
    let rhs = |i: usize| -> f64 {
        if i < h {
            hs[i * st + nf]
        } else if i < h + 2 * nf {
            1.0
        } else {
            -r_lo
        }
    };
    let col = |i: usize| -> DVector<f64> {
        let mut v = DVector::zeros(n);
        if i < h {
            v.rows_mut(0, nf).copy_from_slice(&hs[i * st..i * st + nf]);
            v[nf] = 1.0;
        } else if i < h + 2 * nf {
            let k = (i - h) / 2;
            v[k] = if (i - h).is_multiple_of(2) { 1.0 } else { -1.0 };
            v[nf] = 1.0;
        } else {
            v[nf] = -1.0;
        }
        v
    };
    // The half-spaces as one matrix (h × (nf + 1), the last column b) and their slacks
    // b - a·φ - r at x, kept up to date by each step.
    let full = DMatrix::from_row_slice(h, st, hs);
    let amat = full.columns(0, nf);
    let mut slack: DVector<f64> =
        full.column(nf) - amat * x0.rows(0, nf) - DVector::from_element(h, x0[nf]);
    let mut x = x0.clone();
    let mut work: Vec<usize> = Vec::new();
    let mut in_work = vec![false; m];
    // Every iterate is feasible: when the method stops early (budget, a singular
    // working set, no blocking row) it returns its iterate, not optimal.
    let stop = |x: &DVector<f64>, e: LpExit, it: usize| (x.rows(0, nf).into_owned(), x[nf], e, it);
    let budget = 50 * n + 100;
    // The working rows' QR factors, updated as rows join (measured: the Householder
    // QR afresh every iteration took about a sixth of an exploration's time).
    let mut fac = Mgs::new(n);
    for it in 0..budget {
        // Projection of c on the null space of the working rows, and the multipliers.
        let k = work.len();
        // R μ = Qᵀ c.
        let Some((p, mu)) = fac.project(c) else {
            return stop(&x, LpExit::Singular, it);
        };
        if p.norm() > 1e-11 {
            // Step along p until a constraint outside the working set blocks.
            let ap: DVector<f64> = amat * p.rows(0, nf) + DVector::from_element(h, p[nf]);
            let mut t = f64::INFINITY;
            let mut hit = m;
            for i in 0..h {
                if !in_work[i] && ap[i] > 1e-12 {
                    let ti = (slack[i] / ap[i]).max(0.0);
                    if ti < t {
                        t = ti;
                        hit = i;
                    }
                }
            }
            for (i, w) in in_work.iter().enumerate().skip(h) {
                if *w {
                    continue;
                }
                let api = dot(i, &p);
                if api > 1e-12 {
                    let ti = ((rhs(i) - dot(i, &x)) / api).max(0.0);
                    if ti < t {
                        t = ti;
                        hit = i;
                    }
                }
            }
            if hit == m {
                return stop(&x, LpExit::NoBlock, it);
            }
            x += &p * t;
            slack -= ap * t;
            work.push(hit);
            in_work[hit] = true;
            if !fac.push(&col(hit)) {
                return stop(&x, LpExit::Singular, it + 1);
            }
            continue;
        }
        // c is in the span of the working rows: optimal unless a multiplier is negative.
        // Bland's rule against cycling at degenerate vertices: the negative multiplier
        // of the lowest constraint index leaves.
        match (0..k).filter(|q| mu[*q] < -1e-12).min_by_key(|q| work[*q]) {
            None => return (x.rows(0, nf).into_owned(), x[nf], LpExit::Optimal, it),
            Some(q) => {
                in_work[work[q]] = false;
                work.remove(q);
                fac = Mgs::new(n);
                if !work.iter().all(|i| fac.push(&col(*i))) {
                    return stop(&x, LpExit::Singular, it + 1);
                }
            }
        }
    }
    stop(&x, LpExit::Budget, budget)
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::rc::Rc;

    /// The double integrator of `tests/certify.rs` (239 regions, 9 iterations).
    const DI: &str = include_str!("../tests/certify_di.yaml");

    fn di() -> (Compiled, Baked, ParamBox) {
        let c = crate::pipeline::compile_bytes(DI.as_bytes()).expect("compiles");
        let b = crate::bake::bake(&c.qp, &c.problem).expect("bakes");
        let bx = param_box(&c, &b).expect("a box");
        (c, b, bx)
    }

    /// The factors updated column by column are a QR factorisation, the projection is
    /// orthogonal to the columns and the multipliers reproduce c's component in their span.
    #[test]
    fn gram_schmidt_factors_project_and_solve() {
        let mut rng = Rng::new(3);
        for n in 2..9 {
            let mut f = Mgs::new(n);
            let cols: Vec<DVector<f64>> = (0..n - 1)
                .map(|_| DVector::from_fn(n, |_, _| 2.0 * rng.unit() - 1.0))
                .collect();
            for a in &cols {
                assert!(f.push(a));
            }
            let k = cols.len();
            let am = DMatrix::from_columns(&cols);
            let qm = DMatrix::from_columns(&f.q);
            let rm = f.r.view((0, 0), (k, k)).into_owned();
            assert!((&qm * &rm - &am).amax() < 1e-12, "{n}");
            assert!((qm.transpose() * &qm - DMatrix::identity(k, k)).amax() < 1e-12);
            let c = DVector::from_fn(n, |_, _| 2.0 * rng.unit() - 1.0);
            let (p, mu) = f.project(&c).expect("independent");
            assert!((am.transpose() * &p).amax() < 1e-12, "{n}");
            assert!((&am * &mu + &p - &c).amax() < 1e-12, "{n}");
            // n columns at most.
            assert!(f.push(&DVector::from_fn(n, |_, _| 2.0 * rng.unit() - 1.0)));
            assert!(!f.push(&c), "{n}: an n + 1st column");
        }
    }

    #[test]
    fn chunks_gather_the_parents_rows_first() {
        let root = Rc::new(Chunk {
            parent: None,
            rows: vec![1.0, 2.0],
        });
        let mid = Rc::new(Chunk {
            parent: Some(root),
            rows: vec![3.0, 4.0],
        });
        let leaf = Chunk {
            parent: Some(mid),
            rows: vec![5.0, 6.0],
        };
        let mut v = Vec::new();
        leaf.gather(&mut v);
        assert_eq!(v, [1.0, 2.0, 3.0, 4.0, 5.0, 6.0]);
    }

    /// Random unit half-spaces `a·φ <= b` around the origin, flat.
    fn halves(rng: &mut Rng, nf: usize, count: usize) -> Vec<f64> {
        let mut out = Vec::new();
        for _ in 0..count {
            let a: Vec<f64> = (0..nf).map(|_| 2.0 * rng.unit() - 1.0).collect();
            let n = a.iter().map(|v| v * v).sum::<f64>().sqrt();
            out.extend(a.iter().map(|v| v / n));
            out.push(0.05 + 0.6 * rng.unit());
        }
        out
    }

    /// A child's LP from its parent's basis and inverse (the warm start of
    /// [`dual_simplex`]) finds the optimum of a cold start and of the primal method,
    /// and a wrong inverse handed to it is caught by the residual check and inverted
    /// afresh, not trusted.
    #[test]
    fn the_dual_simplex_from_the_parents_inverse_finds_the_cold_optimum() {
        let mut rng = Rng::new(7);
        for trial in 0..40 {
            let nf = 2 + trial % 5;
            let parent = halves(&mut rng, nf, 3 + trial % 7);
            let p = dual_simplex(&parent, nf, root_basis(nf), None, 0).expect("parent");
            assert!(p.r > 0.0 && p.excess <= 10.0 * DUAL_TOL, "{trial}");
            let mut child = parent.clone();
            child.extend(halves(&mut rng, nf, 1 + trial % 3));
            let warm =
                dual_simplex(&child, nf, p.basis.clone(), Some(&p.inv), p.since).expect("warm");
            let cold = dual_simplex(&child, nf, root_basis(nf), None, 0).expect("cold");
            let bad = &p.inv * 1.5;
            let wrong =
                dual_simplex(&child, nf, p.basis.clone(), Some(&bad), 0).expect("re-inverted");
            let mut x0 = DVector::zeros(nf + 1);
            x0[nf] = child.chunks(nf + 1).map(|r| r[nf]).fold(1.0, f64::min);
            let (_, rp, exit, _) = cheb_active_set_x(&child, &x0);
            assert_eq!(exit, LpExit::Optimal, "{trial}");
            for (what, o) in [("warm", &warm), ("cold", &cold), ("wrong inverse", &wrong)] {
                // (Every half-space holds the origin with room: the child is not empty.)
                assert!((o.r - rp).abs() < 1e-8, "{trial} {what}: {} vs {rp}", o.r);
                let n = nf + 1;
                let bm = DMatrix::from_fn(n, n, |q, k| match o.basis[q] {
                    _ if k == nf => 1.0,
                    BRow::H(i) => child[i * n + k],
                    BRow::B(j) if j / 2 == k => {
                        if j % 2 == 0 {
                            1.0
                        } else {
                            -1.0
                        }
                    }
                    BRow::B(_) => 0.0,
                });
                assert!(
                    (&bm * &o.inv - DMatrix::identity(n, n)).amax() < 1e-8,
                    "{trial} {what}: the inverse returned is the basis's"
                );
            }
        }
    }

    /// When a limit stops the exploration, replayed points of Θ raise the lower bound
    /// to a count attained where reported, never above the complete certificate.
    #[test]
    fn a_stopped_exploration_raises_its_lower_bound_by_replays() {
        let (_, b, bx) = di();
        let full = certify_box(&b, &bx, &Options::default());
        assert!(full.complete);
        assert_eq!(full.sampled, 0, "a complete certificate replays nothing");
        let stopped = Options {
            max_regions: 2,
            ..Options::default()
        };
        let none = certify_box(
            &b,
            &bx,
            &Options {
                samples: 0,
                ..stopped.clone()
            },
        );
        let part = certify_box(&b, &bx, &stopped);
        assert!(!part.complete && !none.complete);
        assert_eq!(none.sampled, 0);
        assert!(part.sampled > 0 && part.sampled <= DEFAULT_SAMPLES);
        assert!(part.sampled_max <= full.max_iterations, "{part:?}");
        assert!(part.max_iterations <= full.max_iterations);
        assert!(part.bound_from_samples, "{part:?}");
        assert!(part.max_iterations > none.max_iterations);
        assert_eq!(part.max_iterations, part.sampled_max);
        assert_eq!(
            replay(&b, &part.worst_theta).1 as usize,
            part.max_iterations,
            "attained where reported"
        );
    }

    #[test]
    fn the_dimension_and_rank_of_the_free_parameters_are_reported() {
        let (_, b, bx) = di();
        let cert = certify_box(
            &b,
            &bx,
            &Options {
                max_regions: 1,
                samples: 0,
                ..Options::default()
            },
        );
        let free: Vec<usize> = (0..bx.lo.len())
            .filter(|i| bx.relevant[*i] && bx.hi[*i] > bx.lo[*i])
            .collect();
        assert_eq!(cert.dimension, free.len());
        let dm = b.d_m_matrix();
        let sub = DMatrix::from_fn(dm.nrows(), free.len(), |j, k| dm[(j, free[k])]);
        assert_eq!(cert.rank, crate::analysis::numerical_rank(&sub));
        assert!(cert.rank >= 1 && cert.rank <= cert.dimension);
    }

    /// Chao1 and the coverage of a small sample, by their formulas.
    #[test]
    fn species_counts_singletons_and_doubletons() {
        // 12 draws: three values once, two twice, one five times.
        let (s, f1, f2, chao1, cov) = species([1, 1, 1, 2, 2, 5].into_iter(), 12);
        assert_eq!((s, f1, f2), (6, 3, 2));
        assert!((chao1 - (6.0 + 11.0 / 12.0 * 3.0 * 2.0 / 6.0)).abs() < 1e-12);
        assert!((cov - 0.75).abs() < 1e-12);
        // Every value seen at least twice: nothing unseen is estimated.
        let (s, _, _, chao1, cov) = species([2, 3].into_iter(), 5);
        assert_eq!((s, chao1, cov), (2, 2.0, 1.0));
    }

    /// On the double integrator, whose partition the exploration counts exactly: the
    /// model's keys name the explorer's regions one to one, the sampled keys are among
    /// them, the routine's keys (a coarser view) are no more, and the estimates from
    /// uniform points come near the exact count from below.
    #[test]
    fn the_region_estimate_comes_near_the_exact_count() {
        let (_, b, bx) = di();
        let full = certify_box(
            &b,
            &bx,
            &Options {
                keep_regions: true,
                ..Options::default()
            },
        );
        assert!(full.complete && full.estimate.is_none());
        let frame = Frame::new(&bx);
        let model = model_of(&b, &frame, PivotRule::MostViolated);
        let root = root_node(&model);
        let mut ex = Explorer::new(&model, Instant::now() + std::time::Duration::from_secs(600));
        let to_phi = |th: &[f64]| -> Vec<f64> {
            frame
                .free
                .iter()
                .map(|&i| (th[i] - frame.center[i]) / frame.half[i])
                .collect()
        };
        // Each region's centre followed: its own steps, and a key no other region has.
        let mut leaf_keys = std::collections::HashSet::new();
        let mut engine = BakedEngine::new(&b).theta_level();
        let mut routine_keys = std::collections::HashSet::new();
        for r in &full.region_list {
            let key = follow(&mut ex, &root, DVector::from_vec(to_phi(&r.theta))).expect("a leaf");
            assert_eq!(key[1..1 + r.steps.len()], r.steps[..], "{r:?}");
            leaf_keys.insert(key);
            routine_keys.insert(routine_key(&mut engine, &r.theta));
        }
        assert_eq!(leaf_keys.len(), full.regions, "one key per region");
        assert!(routine_keys.len() <= full.regions);
        let mut rng = Rng::new(11);
        for _ in 0..300 {
            let phi: Vec<f64> = (0..frame.free.len())
                .map(|_| 2.0 * rng.unit() - 1.0)
                .collect();
            let key = follow(&mut ex, &root, DVector::from_vec(phi.clone())).expect("a leaf");
            assert!(leaf_keys.contains(&key), "{key:?}");
            let th = frame.theta(&phi);
            let rk = routine_key(&mut engine, &th);
            let (status, iters, upd) = replay(&b, &th);
            assert_eq!(rk[..2], [i64::from(status), i64::from(iters)]);
            if status != crate::bake::status::INFEASIBLE {
                assert_eq!(rk[2], upd as i64);
            }
        }
        // Chao1 from below: it gains on the regions seen as the sample grows, and stays
        // under the exact count (tiny regions, radii from 1e-5 to 0.1, are rarely hit:
        // at 1e5 points it is still more than a quarter low with the routine's key).
        let exact = full.regions as f64;
        for (key, n) in [(PathKey::Model, 10_000), (PathKey::Routine, 100_000)] {
            // (No time limit: the counts are of exactly these points.)
            let few = estimate_regions(&b, &bx, key, 300, 1e6);
            let e = estimate_regions(&b, &bx, key, n, 1e6);
            assert_eq!((few.samples, e.samples), (300, n));
            for e in [&few, &e] {
                assert!(e.distinct <= full.regions, "{e:?}");
                assert!(
                    e.chao1 >= e.distinct as f64 && e.chao1 <= exact,
                    "{key:?} {e:?}"
                );
            }
            assert!(few.distinct < full.regions / 2 && few.chao1 > few.distinct as f64 + 5.0);
            assert!(
                e.chao1 > few.chao1 && e.chao1 >= 0.6 * exact,
                "{key:?} {e:?}"
            );
            assert!(e.coverage > 0.99 && e.coverage > few.coverage, "{e:?}");
        }
    }

    /// A stopped exploration reports its estimate, a complete one none.
    #[test]
    fn a_stopped_exploration_estimates_its_regions() {
        let (_, b, bx) = di();
        let part = certify_box(
            &b,
            &bx,
            &Options {
                max_regions: 2,
                estimate_samples: 5_000,
                ..Options::default()
            },
        );
        let e = part.estimate.expect("an estimate");
        assert_eq!((e.key, e.samples), (PathKey::Routine, 5_000));
        assert!(
            e.distinct > part.regions && e.chao1 >= e.distinct as f64,
            "{e:?}"
        );
    }
}
