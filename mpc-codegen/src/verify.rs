//! `mpc-gen verify`: every engine on the spec's closed loop and on a seeded set of
//! random states, compared pairwise, plus the constraint checker.
//!
//! Tolerances: inputs agree when |u_a − u_b| <= tol · max(1, |u_b|) with tol =
//! [`TOL_F64`] for f64 controllers and [`TOL_F32`] for f32 ones; the constraint checker
//! allows [`constraint_tolerance`]. Two engines that both
//! report an error (status < 0) agree whatever their inputs; one that solves where the
//! other fails is a disagreement.

use nalgebra::DVector;

use crate::pipeline::Compiled;
use crate::problem::Scalar;
use crate::sim::StepEngine;
use crate::trace::Trace;

/// Agreement tolerance for f64 controllers. The reference engine polishes Clarabel's
/// answer to the exact active-set point, which agrees with the generated routine to
/// ~1e-11; where the polish fails (degenerate active sets) Clarabel's own 1e-10 gap
/// tolerance can leave ~1e-7 on the input, so 1e-6 is the contract's bound.
pub const TOL_F64: f64 = 1e-6;
/// Agreement tolerance for f32 controllers, from the controller's own error estimate: a
/// step it reports solved has max_i |u_i − u*_i| <= [`crate::bake::ERROR_TOL_F32`]
/// (1 + max_i |u*_i|) (u* the exact solution; docs/FAULTS.md), so per entry the
/// difference is within twice that relative to max(1, |u*_i|) for inputs of one
/// size, and 1e-2 leaves room for inputs of different sizes.
pub const TOL_F32: f64 = 1e-2;
/// Tolerance of the constraint checker for f64 controllers, relative to max(1, |bound|).
pub const CONSTRAINT_TOL: f64 = 1e-7;

/// The constraint checker's tolerance for this problem's scalar: [`CONSTRAINT_TOL`] in
/// f64. In f32, from the same error estimate: an input within
/// `e = ERROR_TOL_F32 (1 + U)` of the exact one (U the largest finite input bound, 1
/// without) moves the next state's entry i by at most `Σ_j |B_ij| e` and an output by
/// `Σ_j |(C B + D)_ij| e`; the tolerance is that largest row gain (at least 1) times e,
/// plus a few f32 roundings of the bound itself (the QP's own rows hold exactly for the
/// exact input).
pub fn constraint_tolerance(compiled: &Compiled) -> f64 {
    let p = &compiled.problem;
    if p.codegen.scalar == Scalar::F64 {
        return CONSTRAINT_TOL;
    }
    let u_scale = p
        .constraints
        .u
        .as_ref()
        .map(|b| {
            b.min
                .iter()
                .chain(b.max.iter())
                .filter(|v| v.is_finite())
                .fold(1.0f64, |m, v| m.max(v.abs()))
        })
        .unwrap_or(1.0);
    let e = crate::bake::ERROR_TOL_F32 * (1.0 + u_scale);
    let row_gain = |m: &nalgebra::DMatrix<f64>| {
        (0..m.nrows())
            .map(|i| m.row(i).iter().map(|v| v.abs()).sum::<f64>())
            .fold(1.0f64, f64::max)
    };
    let cb = &p.c * &p.b + &p.d;
    let gain = row_gain(&p.b).max(row_gain(&cb));
    gain * e + 4.0 * f64::from(f32::EPSILON)
}
/// Random states compared per spec.
pub const RANDOM_STATES: usize = 200;
/// Most random states `mpc-gen verify --samples` accepts (as many as the steps of the
/// longest closed loop; the states are generated one at a time, so memory does not
/// grow with the count).
pub const MAX_SAMPLES: usize = crate::spec::schema::MAX_SIM_STEPS;

/// A constraint violation found along a trace.
#[derive(Debug, Clone, PartialEq)]
pub struct Violation {
    /// Step.
    pub k: u64,
    /// What was violated, e.g. `u0 <= 2`.
    pub what: String,
    /// By how much.
    pub amount: f64,
}

/// Check a trace against the hard input, move, state and output bounds (states and
/// outputs from step 1 on, the stages the QP constrains; soft groups are skipped),
/// with tolerance `tol` relative to max(1, |bound|), on every step: a step with an
/// error status (whose fallback input is u(k-1) clipped) and the states it leads to are
/// checked like any other, so a loop that fails and drifts past its bounds shows every
/// violation. With an estimator (REFERENCE §5) the state and output bounds hold for the controller's
/// prediction from its estimate, not for the plant it cannot see (and y then carries
/// the output disturbance), so only the input and move bounds are checked.
pub fn check_constraints(compiled: &Compiled, trace: &Trace, tol: f64) -> Vec<Violation> {
    let c = &compiled.problem.constraints;
    let plant_seen = compiled.problem.estimator.is_none();
    let mut out = Vec::new();
    let mut u_prev = compiled.problem.simulation.u_prev.clone();
    let test =
        |k: u64, name: &str, i: usize, v: f64, lo: f64, hi: f64, out: &mut Vec<Violation>| {
            if v.is_nan() || v < lo - tol * lo.abs().max(1.0) {
                out.push(Violation {
                    k,
                    what: format!("{name}{i} >= {lo}"),
                    amount: lo - v,
                });
            }
            if v > hi + tol * hi.abs().max(1.0) {
                out.push(Violation {
                    k,
                    what: format!("{name}{i} <= {hi}"),
                    amount: v - hi,
                });
            }
        };
    for row in &trace.rows {
        if let Some(b) = &c.u {
            for i in 0..row.u.len() {
                test(row.k, "u", i, row.u[i], b.min[i], b.max[i], &mut out);
            }
        }
        if let Some(b) = &c.du {
            for i in 0..row.u.len().min(u_prev.len()) {
                test(
                    row.k,
                    "du",
                    i,
                    row.u[i] - u_prev[i],
                    b.min[i],
                    b.max[i],
                    &mut out,
                );
            }
        }
        if row.k >= 1
            && plant_seen
            && c.soft.x.is_none()
            && let Some(b) = &c.x
        {
            for i in 0..row.x.len() {
                test(row.k, "x", i, row.x[i], b.min[i], b.max[i], &mut out);
            }
        }
        if row.k >= 1
            && plant_seen
            && c.soft.x.is_none()
            && let Some(poly) = &c.x_poly
            && poly.p.ncols() == row.x.len()
        {
            let px = &poly.p * &row.x;
            for i in 0..px.len() {
                let q = poly.q[i];
                test(row.k, "P x row ", i, px[i], f64::NEG_INFINITY, q, &mut out);
            }
        }
        if row.k >= 1
            && plant_seen
            && c.soft.y.is_none()
            && let Some(b) = &c.y
        {
            for i in 0..row.y.len() {
                test(row.k, "y", i, row.y[i], b.min[i], b.max[i], &mut out);
            }
        }
        u_prev = row.u.clone();
    }
    out
}

/// The agreement tolerance for this problem's scalar type.
pub fn tolerance(compiled: &Compiled) -> f64 {
    match compiled.problem.codegen.scalar {
        Scalar::F64 => TOL_F64,
        Scalar::F32 => TOL_F32,
    }
}

/// A small deterministic generator (SplitMix64) for reproducible random states.
pub struct Rng(u64);

impl Rng {
    /// Seeded generator.
    pub fn new(seed: u64) -> Self {
        Rng(seed)
    }
    /// Uniform in [0, 1).
    pub fn unit(&mut self) -> f64 {
        self.0 = self.0.wrapping_add(0x9E37_79B9_7F4A_7C15);
        let mut z = self.0;
        z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
        z ^= z >> 31;
        (z >> 11) as f64 / (1u64 << 53) as f64
    }
    /// Uniform in [lo, hi).
    pub fn range(&mut self, lo: f64, hi: f64) -> f64 {
        lo + (hi - lo) * self.unit()
    }
}

/// One random test point: (x, u(k-1), window).
pub type Sample = (DVector<f64>, DVector<f64>, DVector<f64>);

/// `count` random states (seeded), in what the controller's step takes: x uniform in
/// the state box where finite, else within ±2·max(1, |x0|, |targets|) per entry — or,
/// with an estimator (REFERENCE §5), the measured output y uniform in the output box where
/// finite, else within ±2·max(1, |setpoints|) —; u(k-1) uniform in the input bounds
/// (±scale where unbounded); the reference window of a random step of the loop. With
/// an estimator the samples are a sequence: each engine's filter steps through them.
pub fn random_samples(compiled: &Compiled, count: usize, seed: u64) -> Vec<Sample> {
    sample_iter(compiled, count, seed).collect()
}

/// The samples of [`random_samples`], generated one at a time.
pub fn sample_iter(compiled: &Compiled, count: usize, seed: u64) -> SampleIter<'_> {
    let p = &compiled.problem;
    let n = p.nx();
    let with_y = p.estimator.is_some();
    let nmeas = if with_y { p.ny() } else { n };
    let mut scale = vec![1.0f64; nmeas];
    if with_y {
        for t in &compiled.analysis.targets {
            for (s, v) in scale.iter_mut().zip(t.r.iter()) {
                *s = s.max(v.abs());
            }
        }
        for s in scale.iter_mut() {
            *s *= 2.0;
        }
    } else {
        for t in &compiled.analysis.targets {
            for (s, v) in scale.iter_mut().zip(t.xs.iter()) {
                *s = s.max(v.abs());
            }
        }
        for (s, v) in scale.iter_mut().zip(p.simulation.x0.iter()) {
            *s = 2.0 * s.max(v.abs());
        }
    }
    SampleIter {
        compiled,
        rng: Rng::new(seed),
        scale,
        left: count,
    }
}

/// Iterator of [`sample_iter`].
pub struct SampleIter<'a> {
    compiled: &'a Compiled,
    rng: Rng,
    scale: Vec<f64>,
    left: usize,
}

impl Iterator for SampleIter<'_> {
    type Item = Sample;

    fn next(&mut self) -> Option<Sample> {
        if self.left == 0 {
            return None;
        }
        self.left -= 1;
        let p = &self.compiled.problem;
        let m = p.nu();
        let with_y = p.estimator.is_some();
        let boxed = if with_y {
            p.constraints.y.as_ref()
        } else {
            p.constraints.x.as_ref()
        };
        let steps = p.simulation.steps.max(1) as u64;
        let (rng, scale) = (&mut self.rng, &self.scale);
        let x = DVector::from_iterator(
            scale.len(),
            (0..scale.len()).map(|i| {
                let (lo, hi) = match boxed {
                    Some(b) if b.min[i].is_finite() && b.max[i].is_finite() => (b.min[i], b.max[i]),
                    _ => (-scale[i], scale[i]),
                };
                rng.range(lo, hi)
            }),
        );
        let u = DVector::from_iterator(
            m,
            (0..m).map(|i| {
                let (lo, hi) = match &p.constraints.u {
                    Some(b) if b.min[i].is_finite() && b.max[i].is_finite() => (b.min[i], b.max[i]),
                    _ => (-1.0, 1.0),
                };
                rng.range(lo, hi)
            }),
        );
        let k = (rng.unit() * steps as f64) as u64;
        Some((x, u, p.reference_window(k)))
    }

    fn size_hint(&self) -> (usize, Option<usize>) {
        (self.left.min(1 << 16), Some(self.left))
    }
}

/// `count` random parameters θ of the QP (seeded), for the bare QP solvers: the
/// samples of [`random_samples`] for a controller given x, and with REFERENCE §5 the whole
/// state part (x in its box as there, d̂ uniform in ±max(1, |setpoints|), v uniform
/// in ±max(1, |simulation.measured|)), then u(k-1) and the window as there.
pub fn random_thetas(compiled: &Compiled, count: usize, seed: u64) -> Vec<DVector<f64>> {
    let p = &compiled.problem;
    let qp = &compiled.qp;
    if p.estimator.is_none() && p.nv() == 0 {
        return random_samples(compiled, count, seed)
            .into_iter()
            .map(|(x, u, w)| qp.theta(&x, &u, &w))
            .collect();
    }
    // The state part drawn as for a controller given x, then d̂ and v.
    let (n, nd, nv) = (p.nx(), p.nd(), p.nv());
    let mut plain = compiled.clone();
    plain.problem.estimator = None;
    let mut rng = Rng::new(seed ^ 0x5eed_d15c);
    let r_scale = compiled
        .analysis
        .targets
        .iter()
        .flat_map(|t| t.r.iter().map(|v| v.abs()))
        .fold(1.0f64, f64::max);
    let v_scale = p.simulation.measured.as_ref().map_or(1.0, |t| {
        t.points
            .iter()
            .flat_map(|q| q.iter().map(|v| v.abs()))
            .fold(1.0f64, f64::max)
    });
    random_samples(&plain, count, seed)
        .into_iter()
        .map(|(x, u, w)| {
            let mut state = DVector::zeros(n + nd + nv);
            state.rows_mut(0, n).copy_from(&x.rows(0, n.min(x.len())));
            for i in 0..nd {
                state[n + i] = rng.range(-r_scale, r_scale);
            }
            for i in 0..nv {
                state[n + nd + i] = rng.range(-v_scale, v_scale);
            }
            qp.theta(&state, &u, &w)
        })
        .collect()
}

/// The largest disagreement between two engines on the given samples:
/// (largest relative input difference, status mismatches).
pub fn compare_at(
    a: &mut dyn StepEngine,
    b: &mut dyn StepEngine,
    samples: &[Sample],
) -> (f64, usize) {
    compare_at_iter(a, b, samples.iter().cloned())
}

/// [`compare_at`] on samples generated as it goes (e.g. [`sample_iter`]).
pub fn compare_at_iter(
    a: &mut dyn StepEngine,
    b: &mut dyn StepEngine,
    samples: impl IntoIterator<Item = Sample>,
) -> (f64, usize) {
    let mut worst = 0.0f64;
    let mut mismatches = 0;
    for (x, u, w) in samples {
        let (x, u, w) = (&x, &u, &w);
        let (ua, sa, _) = a.step(x, u, w);
        let (ub, sb, _) = b.step(x, u, w);
        if sa < 0 && sb < 0 {
            continue;
        }
        if (sa < 0) != (sb < 0) {
            mismatches += 1;
            continue;
        }
        for (p, q) in ua.iter().zip(ub.iter()) {
            let d = (p - q).abs() / q.abs().max(1.0);
            if d.is_nan() || d > worst {
                worst = d;
            }
        }
    }
    (worst, mismatches)
}

/// The largest relative input difference between two closed loops, and the step.
pub fn compare_traces(a: &Trace, b: &Trace) -> (f64, u64, usize) {
    let mut worst = 0.0f64;
    let mut at = 0;
    let mut mismatches = 0;
    for (ra, rb) in a.rows.iter().zip(&b.rows) {
        if (ra.status < 0) != (rb.status < 0) {
            mismatches += 1;
        }
        for (p, q) in
            ra.u.iter()
                .zip(rb.u.iter())
                .chain(ra.x.iter().zip(rb.x.iter()))
        {
            let d = (p - q).abs() / q.abs().max(1.0);
            if d.is_nan() || d > worst {
                worst = d;
                at = ra.k;
            }
        }
    }
    (worst, at, mismatches)
}
