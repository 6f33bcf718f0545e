//! REFERENCE §5 end to end: offset-free tracking under model mismatch and unmeasured step
//! disturbances, and the Kalman filter every engine runs.
//!
//! * Three seeded families of random specs, written as YAML text and compiled by
//!   `pipeline::compile_bytes`: (a) stable plants with `disturbance: output`, (b) stable
//!   plants with `disturbance: input`, (c) integrating plants (a 1 on the diagonal of a
//!   block-triangular A in a random basis) with `disturbance: input` — and the same
//!   integrating plants with `disturbance: output` must be rejected as not detectable.
//!   Every spec has m = p = nd <= n (exact targets), a mismatched plant (A, B perturbed entry
//!   by entry by up to ±20-30 %), unmeasured input and/or output step disturbances, often
//!   measured disturbances (Bv, Dv) with a piecewise-constant signal, input bounds wide
//!   enough to be inactive at steady state and a piecewise-constant setpoint whose holds
//!   are long enough to settle. A draw is kept only when the linearised closed loop
//!   (mismatched plant, Kalman filter, unconstrained MPC law from the QP) has spectral
//!   radius <= `MAX_LOOP_RADIUS`, which the test computes itself.
//! * Asserted for every engine (reference, baked in-process, compiled C and Rust for the
//!   first `COMPILED_PER_FAMILY` specs of each family): |y - r| <= 1e-6 at the end of
//!   every hold (its last step before a previewed window reaches the next setpoint), no
//!   error status, and the estimates equal the REFERENCE §5 filter replayed in the test from
//!   the trace's y, u, v to 1e-9; the compiled engines' estimates equal the baked
//!   engine's to 1e-9, the reference's to 1e-7 (its inputs are Clarabel's, polished).
//!   The filter's own closed loop
//!   Aa - L Ca Aa is stable (eigenvalues computed here). The same spec without the
//!   estimator (state feedback) must show an offset (> 1e-3), so the test depends on
//!   the feature.
//! * On examples/servo_load.yaml and examples/dc_motor_speed.yaml: the reference, baked,
//!   C and Rust engines' estimates agree to 1e-9 relative and follow the replayed filter;
//!   L is checked against an independent Riccati iteration.
//!
//! The compiled engines need `cc` / `rustc`; without them a skip line is printed, or,
//! with `CI=true`, the test fails.

use crate::common;

use std::fmt::Write as _;
use std::path::Path;

use common::{yaml_mat, yaml_vec};
use mpc_codegen::emit::{self, Langs};
use mpc_codegen::engine::baked::BakedEngine;
use mpc_codegen::engine::compiled::{CompiledEngine, have_tool, optional_tool, start_rust};
use mpc_codegen::engine::compiled_c::start_c;
use mpc_codegen::engine::reference::ReferenceEngine;
use mpc_codegen::pipeline::{self, Compiled};
use mpc_codegen::problem::Problem;
use mpc_codegen::sim::{StepEngine, simulate};
use mpc_codegen::trace::Trace;
use mpc_codegen::verify::Rng;
use nalgebra::{DMatrix, DVector};

/// Random specs per family run on the in-process engines.
const CASES_PER_FAMILY: usize = 16;
/// Of those, the first ones also run on the compiled C and Rust.
const COMPILED_PER_FAMILY: usize = 2;
/// Steps of each setpoint hold.
const HOLD: usize = 200;
/// Setpoints per spec.
const POINTS: usize = 3;
/// A step disturbance starts at most this many steps into its hold.
const DIST_LATEST: usize = 40;
/// The linearised closed loop must contract at least this fast: the last change of a
/// hold (a disturbance step at most `DIST_LATEST` steps in) is followed by at least
/// HOLD - DIST_LATEST - N - 1 >= 140 steps, and 0.85^140 ≈ 1e-10, far below `TOL_OFFSET`.
const MAX_LOOP_RADIUS: f64 = 0.85;
/// |y - r| at the end of every hold.
const TOL_OFFSET: f64 = 1e-6;
/// Estimates against the replayed filter and against each other (relative to
/// max(1, |z|∞)).
const TOL_EST: f64 = 1e-9;
/// An offset the state-feedback controller (no estimator) must show somewhere.
const MIN_PLAIN_OFFSET: f64 = 1e-3;
/// Draws per accepted spec before the generator gives up.
const MAX_DRAWS: usize = 400;

#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Family {
    /// (a) stable plant, `disturbance: output`.
    Output,
    /// (b) stable plant, `disturbance: input`.
    Input,
    /// (c) integrating plant, `disturbance: input`.
    Integrating,
}

impl Family {
    fn tag(self) -> &'static str {
        match self {
            Family::Output => "a",
            Family::Input => "b",
            Family::Integrating => "c",
        }
    }
}

fn normal(rng: &mut Rng) -> f64 {
    (0..6).map(|_| rng.unit()).sum::<f64>() - 3.0
}

fn mat(rng: &mut Rng, r: usize, c: usize, s: f64) -> DMatrix<f64> {
    DMatrix::from_fn(r, c, |_, _| s * normal(rng))
}

fn uvec(rng: &mut Rng, len: usize, lo: f64, hi: f64) -> Vec<f64> {
    (0..len).map(|_| rng.range(lo, hi)).collect()
}

fn diag_yaml(v: &[f64]) -> String {
    format!("{{diag: {}}}", yaml_vec(v))
}

fn spectral_radius(a: &DMatrix<f64>) -> f64 {
    a.complex_eigenvalues()
        .iter()
        .map(|l| l.norm())
        .fold(0.0, f64::max)
}

/// Every entry of `a` times (1 + δ), δ uniform in ±`rel`, except where `keep` says.
fn perturb(
    rng: &mut Rng,
    a: &DMatrix<f64>,
    rel: f64,
    keep: impl Fn(usize, usize) -> bool,
) -> DMatrix<f64> {
    let mut p = a.clone();
    for i in 0..a.nrows() {
        for j in 0..a.ncols() {
            let f = 1.0 + rng.range(-rel, rel);
            if !keep(i, j) {
                p[(i, j)] *= f;
            }
        }
    }
    p
}

/// σ_min / σ_max of a square matrix (singular values only).
fn inverse_condition(m: &DMatrix<f64>) -> f64 {
    let sv = m.clone().singular_values();
    let hi = sv.iter().fold(0.0f64, |a, v| a.max(*v));
    let lo = sv.iter().fold(f64::INFINITY, |a, v| a.min(*v));
    if hi > 0.0 { lo / hi } else { 0.0 }
}

/// `[[I - A, -B], [C, 0]]`.
fn target_matrix(a: &DMatrix<f64>, b: &DMatrix<f64>, c: &DMatrix<f64>) -> DMatrix<f64> {
    let (n, m, p) = (a.nrows(), b.ncols(), c.nrows());
    let mut t = DMatrix::zeros(n + p, n + m);
    t.view_mut((0, 0), (n, n))
        .copy_from(&(DMatrix::identity(n, n) - a));
    t.view_mut((0, n), (n, m)).copy_from(&(-b));
    t.view_mut((n, 0), (p, n)).copy_from(c);
    t
}

/// One generated spec and what the checks need to know about it.
struct Case {
    label: String,
    yaml: String,
    /// The same spec without the `estimator` key (state feedback).
    yaml_plain: String,
    /// The same spec with `disturbance: output` (family c: must be rejected).
    yaml_output_model: Option<String>,
    compiled: Compiled,
    loop_radius: f64,
}

/// The parts of a spec, written out by [`Parts::yaml`].
struct Parts {
    name: String,
    a: DMatrix<f64>,
    b: DMatrix<f64>,
    c: DMatrix<f64>,
    q: Vec<f64>,
    r: Vec<f64>,
    s: Option<Vec<f64>>,
    horizon: usize,
    preview: bool,
    umax: Vec<f64>,
    qn: Vec<f64>,
    rn: Vec<f64>,
    est_x0: Option<Vec<f64>>,
    bv: Option<DMatrix<f64>>,
    dv: Option<DMatrix<f64>>,
    points: Vec<Vec<f64>>,
    x0: Vec<f64>,
    ap: DMatrix<f64>,
    bp: DMatrix<f64>,
    w_u: Option<(usize, Vec<f64>)>,
    w_y: Option<(usize, Vec<f64>)>,
    v_points: Vec<Vec<f64>>,
}

impl Parts {
    /// The YAML text; `model` is the `estimator.disturbance` value, `None` for no
    /// estimator at all.
    fn yaml(&self, model: Option<&str>) -> String {
        let mut y = String::new();
        let _ = writeln!(y, "name: {}", self.name);
        let _ = writeln!(y, "A: {}", yaml_mat(&self.a));
        let _ = writeln!(y, "B: {}", yaml_mat(&self.b));
        let _ = writeln!(y, "C: {}", yaml_mat(&self.c));
        let _ = writeln!(y, "Q: {}", diag_yaml(&self.q));
        let _ = writeln!(y, "R: {}", diag_yaml(&self.r));
        if let Some(s) = &self.s {
            let _ = writeln!(y, "S: {}", diag_yaml(s));
        }
        let _ = writeln!(y, "N: {}", self.horizon);
        let umin: Vec<f64> = self.umax.iter().map(|v| -v).collect();
        let _ = writeln!(
            y,
            "constraints:\n  u: {{min: {}, max: {}}}",
            yaml_vec(&umin),
            yaml_vec(&self.umax)
        );
        if let Some(model) = model {
            let _ = writeln!(y, "estimator:\n  disturbance: {model}");
            let _ = writeln!(y, "  Qn: {}", diag_yaml(&self.qn));
            let _ = writeln!(y, "  Rn: {}", diag_yaml(&self.rn));
            if let Some(x0) = &self.est_x0 {
                let _ = writeln!(y, "  x0: {}", yaml_vec(x0));
            }
        }
        if let Some(bv) = &self.bv {
            let _ = writeln!(y, "measured_disturbance:\n  B: {}", yaml_mat(bv));
            if let Some(dv) = &self.dv {
                let _ = writeln!(y, "  D: {}", yaml_mat(dv));
            }
        }
        let pts: Vec<String> = self.points.iter().map(|p| yaml_vec(p)).collect();
        let _ = writeln!(
            y,
            "trajectory: {{points: [{}], hold: {HOLD}, preview: {}}}",
            pts.join(", "),
            self.preview
        );
        let _ = writeln!(y, "simulation:");
        let _ = writeln!(y, "  x0: {}", yaml_vec(&self.x0));
        let _ = writeln!(y, "  steps: {}", HOLD * POINTS);
        let _ = writeln!(
            y,
            "  plant: {{A: {}, B: {}}}",
            yaml_mat(&self.ap),
            yaml_mat(&self.bp)
        );
        if self.w_u.is_some() || self.w_y.is_some() {
            let _ = writeln!(y, "  disturbance:");
            if let Some((at, v)) = &self.w_u {
                let _ = writeln!(y, "    input: {{at: {at}, value: {}}}", yaml_vec(v));
            }
            if let Some((at, v)) = &self.w_y {
                let _ = writeln!(y, "    output: {{at: {at}, value: {}}}", yaml_vec(v));
            }
        }
        if self.bv.is_some() {
            let pts: Vec<String> = self.v_points.iter().map(|p| yaml_vec(p)).collect();
            let _ = writeln!(
                y,
                "  measured: {{points: [{}], hold: {HOLD}}}",
                pts.join(", ")
            );
        }
        y
    }
}

/// The spectral radius of the linearised closed loop of REFERENCE §5 for the compiled
/// problem: the mismatched plant, the Kalman filter and the unconstrained first move
/// of the QP, u(k) = G θ(k) + g, θ = (x̂, d̂, v, u(k-1), window). The state is
/// (x_p(k), z(k-1), u(k-1)); the terms in v, r, w only shift the equilibrium.
fn loop_radius(c: &Compiled) -> f64 {
    let pb = &c.problem;
    let est = pb.estimator.as_ref().expect("estimator");
    let (n, m) = (pb.nx(), pb.nu());
    let na = n + est.nd();
    let (aa, ba, ca) = augmented(pb);
    let Ok((g, _)) = c.qp.unconstrained_gain() else {
        return f64::INFINITY;
    };
    let gz = g.columns(0, na).into_owned();
    let gu = g.columns(c.qp.n_state(), m).into_owned();
    let l = &est.l;
    let ilc = DMatrix::identity(na, na) - l * &ca;
    // z(k) = L C x_p + (I - L Ca) Aa z(k-1) + (I - L Ca) Ba u(k-1)
    let zx = l * &pb.c;
    let zz = &ilc * &aa;
    let zu = &ilc * &ba;
    // u(k) = Gz z(k) + Gu u(k-1)
    let ux = &gz * &zx;
    let uz = &gz * &zz;
    let uu = &gz * &zu + &gu;
    let (ap, bp) = (&pb.simulation.plant_a, &pb.simulation.plant_b);
    let dim = n + na + m;
    let mut mm = DMatrix::zeros(dim, dim);
    mm.view_mut((0, 0), (n, n)).copy_from(&(ap + bp * &ux));
    mm.view_mut((0, n), (n, na)).copy_from(&(bp * &uz));
    mm.view_mut((0, n + na), (n, m)).copy_from(&(bp * &uu));
    mm.view_mut((n, 0), (na, n)).copy_from(&zx);
    mm.view_mut((n, n), (na, na)).copy_from(&zz);
    mm.view_mut((n, n + na), (na, m)).copy_from(&zu);
    mm.view_mut((n + na, 0), (m, n)).copy_from(&ux);
    mm.view_mut((n + na, n), (m, na)).copy_from(&uz);
    mm.view_mut((n + na, n + na), (m, m)).copy_from(&uu);
    spectral_radius(&mm)
}

/// Aa, Ba, Ca built here from the problem's matrices (REFERENCE §5), not by the library.
fn augmented(pb: &Problem) -> (DMatrix<f64>, DMatrix<f64>, DMatrix<f64>) {
    let est = pb.estimator.as_ref().expect("estimator");
    let (n, m, p, nd) = (pb.nx(), pb.nu(), pb.ny(), est.bd.ncols());
    let na = n + nd;
    let mut aa = DMatrix::identity(na, na);
    aa.view_mut((0, 0), (n, n)).copy_from(&pb.a);
    aa.view_mut((0, n), (n, nd)).copy_from(&est.bd);
    let mut ba = DMatrix::zeros(na, m);
    ba.view_mut((0, 0), (n, m)).copy_from(&pb.b);
    let mut ca = DMatrix::zeros(p, na);
    ca.view_mut((0, 0), (p, n)).copy_from(&pb.c);
    ca.view_mut((0, n), (p, nd)).copy_from(&est.cd);
    (aa, ba, ca)
}

/// Draws one spec of the family, or `None` when the draw does not meet the
/// conditions (the caller draws again).
fn draw(rng: &mut Rng, family: Family, name: &str) -> Option<Case> {
    let n = 1 + (rng.unit() * 4.0) as usize;
    let m = 1 + (rng.unit() * n.min(2) as f64) as usize;
    let p = m;
    let rel = rng.range(0.2, 0.3);
    // ---- Model and the mismatched plant ----
    let (a, ap) = match family {
        Family::Output | Family::Input => {
            let mut a = mat(rng, n, n, 1.0);
            let rho = spectral_radius(&a).max(1e-9);
            a *= rng.range(0.2, 0.8) / rho;
            let ap = perturb(rng, &a, rel, |_, _| false);
            if spectral_radius(&ap) >= 0.95 {
                return None;
            }
            (a, ap)
        }
        Family::Integrating => {
            // blk = [[1, c'], [0, As]] in the basis T: one integrator coupled to
            // stable modes.
            let mut blk = DMatrix::zeros(n, n);
            blk[(0, 0)] = 1.0;
            if n > 1 {
                let mut s = mat(rng, n - 1, n - 1, 1.0);
                let rho = spectral_radius(&s).max(1e-9);
                s *= rng.range(0.2, 0.7) / rho;
                blk.view_mut((1, 1), (n - 1, n - 1)).copy_from(&s);
                for j in 1..n {
                    blk[(0, j)] = 0.3 * normal(rng);
                }
            }
            let t = DMatrix::identity(n, n) + mat(rng, n, n, 0.2);
            let ti = t.clone().try_inverse()?;
            let blk_p = perturb(rng, &blk, rel, |i, j| i == 0 && j == 0);
            (&t * &blk * &ti, &t * &blk_p * &ti)
        }
    };
    let b = mat(rng, n, m, 1.0);
    let bp = perturb(rng, &b, rel, |_, _| false);
    let c = mat(rng, p, n, 1.0);
    // Exact, well-posed targets for the model and a steady state for the plant.
    if inverse_condition(&target_matrix(&a, &b, &c)) < 2e-2
        || inverse_condition(&target_matrix(&ap, &bp, &c)) < 2e-2
    {
        return None;
    }
    let with_v = family != Family::Integrating && rng.unit() < 0.4;
    let nv = 1 + (rng.unit() * 2.0) as usize;
    let (bv, dv) = if with_v {
        let bv = mat(rng, n, nv, 0.5);
        let dv = (rng.unit() < 0.5).then(|| mat(rng, p, nv, 0.3));
        (Some(bv), dv)
    } else {
        (None, None)
    };
    let nd = p;
    let points: Vec<Vec<f64>> = (0..POINTS).map(|_| uvec(rng, p, -1.0, 1.0)).collect();
    let v_points: Vec<Vec<f64>> = (0..POINTS).map(|_| uvec(rng, nv, -1.0, 1.0)).collect();
    let mut w_u = (rng.unit() < 0.7).then(|| {
        let at = HOLD + (rng.unit() * DIST_LATEST as f64) as usize;
        (at, uvec(rng, m, -0.4, 0.4))
    });
    let w_y = (rng.unit() < 0.7).then(|| {
        let at =
            (1 + (rng.unit() * 2.0) as usize) * HOLD + (rng.unit() * DIST_LATEST as f64) as usize;
        (at, uvec(rng, p, -0.4, 0.4))
    });
    if w_u.is_none() && w_y.is_none() {
        w_u = Some((2 * HOLD + 7, uvec(rng, m, -0.4, 0.4)));
    }
    // Input bounds: three times the plant's steady-state input at the end of every
    // hold, plus five (inactive at steady state, rarely active in a transient).
    let tp = target_matrix(&ap, &bp, &c).lu();
    let mut umax = vec![0.0f64; m];
    for (i, r) in points.iter().enumerate() {
        let end = (i + 1) * HOLD - 1;
        let active = |w: &Option<(usize, Vec<f64>)>, len: usize| match w {
            Some((at, v)) if *at <= end => DVector::from_column_slice(v),
            _ => DVector::zeros(len),
        };
        let (wu, wy) = (active(&w_u, m), active(&w_y, p));
        let v = DVector::from_column_slice(&v_points[i]);
        let mut rhs = DVector::zeros(n + p);
        let mut top = &bp * &wu;
        let mut bottom = DVector::from_column_slice(r) - &wy;
        if let Some(bv) = &bv {
            top += bv * &v;
        }
        if let Some(dv) = &dv {
            bottom -= dv * &v;
        }
        rhs.rows_mut(0, n).copy_from(&top);
        rhs.rows_mut(n, p).copy_from(&bottom);
        let sol = tp.solve(&rhs)?;
        // Well scaled: no setpoint needs a state far from the origin.
        if sol.rows(0, n).amax() > 10.0 {
            return None;
        }
        for j in 0..m {
            umax[j] = umax[j].max(sol[n + j].abs());
        }
    }
    let umax: Vec<f64> = umax.iter().map(|v| 3.0 * v + 5.0).collect();
    let mut qn = uvec(rng, n, 1e-4, 1e-2);
    qn.extend(uvec(rng, nd, 1e-2, 1.0));
    let parts = Parts {
        name: name.to_string(),
        a,
        b,
        c,
        q: uvec(rng, n, 0.5, 5.0),
        r: uvec(rng, m, 0.02, 0.3),
        s: (rng.unit() < 0.3).then(|| uvec(rng, m, 0.0, 0.3)),
        horizon: 8 + (rng.unit() * 8.0) as usize,
        preview: rng.unit() < 0.5,
        umax,
        qn,
        rn: uvec(rng, p, 1e-4, 1e-2),
        est_x0: (rng.unit() < 0.3).then(|| uvec(rng, n, -0.5, 0.5)),
        bv,
        dv,
        points,
        x0: uvec(rng, n, -0.5, 0.5),
        ap,
        bp,
        w_u,
        w_y,
        v_points,
    };
    let model = match family {
        Family::Output => "output",
        Family::Input | Family::Integrating => "input",
    };
    let yaml = parts.yaml(Some(model));
    let compiled = match pipeline::compile_bytes(yaml.as_bytes()) {
        Ok(c) => c,
        Err(e) => panic!("{name}: a valid §5 spec was rejected: {e}\n{yaml}"),
    };
    let radius = loop_radius(&compiled);
    if radius > MAX_LOOP_RADIUS {
        return None;
    }
    let features = format!(
        "n{n} m{m}{}{}{}{}{}",
        if parts.bv.is_some() { " v" } else { "" },
        if parts.dv.is_some() { " Dv" } else { "" },
        if parts.s.is_some() { " S" } else { "" },
        if parts.w_u.is_some() { " w_u" } else { "" },
        if parts.w_y.is_some() { " w_y" } else { "" },
    );
    Some(Case {
        label: format!("{name} [{features}]"),
        yaml_plain: parts.yaml(None),
        yaml_output_model: (family == Family::Integrating).then(|| parts.yaml(Some("output"))),
        yaml,
        compiled,
        loop_radius: radius,
    })
}

fn draw_cases(family: Family, count: usize, seed: u64) -> Vec<Case> {
    let mut rng = Rng::new(seed);
    let mut out = Vec::new();
    let mut draws = 0;
    while out.len() < count {
        draws += 1;
        assert!(
            draws <= MAX_DRAWS * count,
            "family {}: only {} specs in {draws} draws",
            family.tag(),
            out.len()
        );
        let name = format!("of_{}{}", family.tag(), out.len());
        if let Some(c) = draw(&mut rng, family, &name) {
            out.push(c);
        }
    }
    println!("family {}: {count} specs in {draws} draws", family.tag());
    out
}

/// The last step of hold `i` whose whole reference window lies in the hold (with
/// preview the controller moves towards the next setpoint N steps early).
fn hold_end(i: usize, horizon: usize) -> usize {
    if i + 1 == POINTS {
        POINTS * HOLD - 1
    } else {
        (i + 1) * HOLD - 1 - horizon
    }
}

/// The largest |y - r| at the end of every hold.
fn hold_end_offset(pb: &Problem, trace: &Trace) -> f64 {
    (0..POINTS)
        .map(|i| {
            let row = &trace.rows[hold_end(i, pb.horizon)];
            (&row.y - &row.r).amax()
        })
        .fold(0.0, f64::max)
}

/// The REFERENCE §5 filter replayed from the trace's y, u, v with Aa, Ba, Bva, Ca, Dv built
/// here from the problem's matrices and the problem's L: z(k) for every row.
fn replay_filter(pb: &Problem, trace: &Trace) -> Vec<DVector<f64>> {
    let est = pb.estimator.as_ref().expect("estimator");
    let (n, nv) = (pb.nx(), pb.nv());
    let na = n + est.bd.ncols();
    let (aa, ba, ca) = augmented(pb);
    let mut bva = DMatrix::zeros(na, nv);
    let mut dv = DMatrix::zeros(pb.ny(), nv);
    if let Some(md) = &pb.measured {
        bva.view_mut((0, 0), (n, nv)).copy_from(&md.bv);
        dv.copy_from(&md.dv);
    }
    let mut zpred = DVector::zeros(na);
    zpred.rows_mut(0, n).copy_from(&est.x0);
    let mut out = Vec::with_capacity(trace.rows.len());
    for row in &trace.rows {
        let innov = &row.y - &ca * &zpred - &dv * &row.v;
        let z = &zpred + &est.l * innov;
        zpred = &aa * &z + &ba * &row.u + &bva * &row.v;
        out.push(z);
    }
    out
}

/// max_k |a_k - b_k|∞ / max(1, |b_k|∞).
fn est_diff(a: &[DVector<f64>], b: &[DVector<f64>]) -> f64 {
    assert_eq!(a.len(), b.len());
    a.iter()
        .zip(b.iter())
        .map(|(x, y)| {
            if x.len() != y.len() {
                return f64::INFINITY;
            }
            let d = (x - y).amax() / y.amax().max(1.0);
            if d.is_nan() { f64::INFINITY } else { d }
        })
        .fold(0.0, f64::max)
}

fn estimates(trace: &Trace) -> Vec<DVector<f64>> {
    trace
        .rows
        .iter()
        .map(|r| r.estimate.clone().unwrap_or_else(|| DVector::zeros(0)))
        .collect()
}

/// Whether the compiled engine of `tool` can run; a missing tool is a failure when
/// `CI=true`.
fn tool_ok(tool: &str) -> bool {
    optional_tool(
        have_tool(tool),
        tool,
        "the compiled engines of this test do not run",
    )
}

fn cc_tool() -> String {
    std::env::var("CC").unwrap_or_else(|_| "cc".into())
}

fn rustc_tool() -> String {
    std::env::var("RUSTC").unwrap_or_else(|_| "rustc".into())
}

/// The compiled C and Rust engines of `c` (those whose tool is present).
fn compiled_engines(c: &Compiled) -> Vec<(&'static str, CompiledEngine)> {
    let files = emit::generate(
        c,
        Langs {
            rust: true,
            c: true,
        },
    )
    .expect("generate");
    let file = |ext: &str| -> String {
        files
            .iter()
            .find(|f| f.name == format!("{}.{ext}", c.problem.name))
            .map(|f| f.contents.clone())
            .expect("emitted file")
    };
    let mut out = Vec::new();
    if tool_ok(&cc_tool()) {
        let e = start_c(&c.problem, &file("h"), &file("c")).expect("build the C engine");
        out.push(("c", e));
    }
    if tool_ok(&rustc_tool()) {
        let e = start_rust(&c.problem, &file("rs")).expect("build the Rust engine");
        out.push(("rust", e));
    }
    out
}

/// The estimator's closed loop Aa - L Ca Aa, its eigenvalues computed here: inside the
/// unit circle, and the analysis reports the same spectral radius.
fn check_filter_stable(c: &Compiled, label: &str) -> f64 {
    let pb = &c.problem;
    let est = pb.estimator.as_ref().expect("estimator");
    let (aa, _, ca) = augmented(pb);
    let e = &aa - &est.l * &ca * &aa;
    let rho = spectral_radius(&e);
    assert!(
        rho < 1.0,
        "{label}: the filter's closed loop has radius {rho}"
    );
    let ea = c.analysis.estimator.as_ref().expect("analysis.estimator");
    assert_eq!(ea.nd, est.bd.ncols(), "{label}: nd");
    assert!(
        (ea.spectral_radius() - rho).abs() <= 1e-6,
        "{label}: analysis radius {} vs {rho}",
        ea.spectral_radius()
    );
    rho
}

/// Runs one engine's closed loop and checks it: no error status, offset-free at every
/// hold's end, estimates equal to the replayed filter. Returns (offset, filter error).
fn check_loop(case: &Case, engine: &mut dyn StepEngine, which: &str) -> (f64, f64, Trace) {
    let pb = &case.compiled.problem;
    let trace = simulate(pb, HOLD * POINTS, engine);
    let label = &case.label;
    if let Some(row) = trace.rows.iter().find(|r| r.status < 0) {
        panic!(
            "{label} {which}: status {} at step {}\n{}",
            row.status, row.k, case.yaml
        );
    }
    let off = hold_end_offset(pb, &trace);
    assert!(
        off <= TOL_OFFSET,
        "{label} {which}: |y - r| = {off:.3e} at the end of a hold (loop radius {:.3})\n{}",
        case.loop_radius,
        case.yaml
    );
    let replay = replay_filter(pb, &trace);
    let fe = est_diff(&estimates(&trace), &replay);
    assert!(
        fe <= TOL_EST,
        "{label} {which}: estimate vs the replayed REFERENCE §5 filter {fe:.3e}\n{}",
        case.yaml
    );
    (off, fe, trace)
}

fn run_family(family: Family, seed: u64) {
    let t0 = std::time::Instant::now();
    let cases = draw_cases(family, CASES_PER_FAMILY, seed);
    let (mut worst_off, mut worst_fe, mut worst_radius, mut worst_filter) =
        (0.0f64, 0.0f64, 0.0f64, 0.0f64);
    let mut min_plain = f64::INFINITY;
    let mut compiled_runs = 0;
    let (mut t_ref, mut t_comp) = (0.0, 0.0);
    for (i, case) in cases.iter().enumerate() {
        let c = &case.compiled;
        let pb = &c.problem;
        worst_radius = worst_radius.max(case.loop_radius);
        worst_filter = worst_filter.max(check_filter_stable(c, &case.label));
        let est = c.analysis.estimator.as_ref().expect("estimator analysis");
        assert!(est.offset_free, "{}: nd = p, so offset_free", case.label);

        // (c): the integrator's output-disturbance augmentation is not detectable.
        if let Some(y) = &case.yaml_output_model {
            match pipeline::compile_bytes(y.as_bytes()) {
                Ok(_) => panic!(
                    "{}: an integrating plant with disturbance: output was accepted\n{y}",
                    case.label
                ),
                Err(e) => assert!(
                    e.to_string().to_lowercase().contains("detectab"),
                    "{}: the error does not mention detectability: {e}",
                    case.label
                ),
            }
        }

        let t1 = std::time::Instant::now();
        let mut reference = ReferenceEngine::controller(c.qp.clone(), pb).expect("reference");
        let (off_r, fe_r, tr_ref) = check_loop(case, &mut reference, "reference");
        t_ref += t1.elapsed().as_secs_f64();
        let mut baked = BakedEngine::from_qp(&c.qp, pb).expect("baked");
        let (off_b, fe_b, tr_baked) = check_loop(case, &mut baked, "baked");
        worst_off = worst_off.max(off_r).max(off_b);
        worst_fe = worst_fe.max(fe_r).max(fe_b);
        let d = est_diff(&estimates(&tr_ref), &estimates(&tr_baked));
        assert!(
            d <= 1e-7,
            "{}: reference and baked estimates differ by {d:.3e}",
            case.label
        );

        let t1 = std::time::Instant::now();
        if i < COMPILED_PER_FAMILY {
            for (lang, mut e) in compiled_engines(c) {
                let (off, fe, tr) = check_loop(case, &mut e.engine, lang);
                assert!(
                    e.engine.failure().is_none(),
                    "{} {lang}: driver failed: {:?}",
                    case.label,
                    e.engine.failure()
                );
                worst_off = worst_off.max(off);
                worst_fe = worst_fe.max(fe);
                let d = est_diff(&estimates(&tr), &estimates(&tr_baked));
                assert!(
                    d <= TOL_EST,
                    "{} {lang}: estimates differ from the baked engine's by {d:.3e}",
                    case.label
                );
                compiled_runs += 1;
            }
        }

        t_comp += t1.elapsed().as_secs_f64();
        // Without the estimator the same loop keeps an offset: the test needs §5.
        let plain = pipeline::compile_bytes(case.yaml_plain.as_bytes())
            .unwrap_or_else(|e| panic!("{}: plain spec rejected: {e}", case.label));
        let mut pe = BakedEngine::from_qp(&plain.qp, &plain.problem).expect("baked plain");
        let tp = simulate(&plain.problem, HOLD * POINTS, &mut pe);
        let off_plain = hold_end_offset(&plain.problem, &tp);
        let off_plain = if off_plain.is_nan() {
            f64::INFINITY
        } else {
            off_plain
        };
        assert!(
            off_plain > MIN_PLAIN_OFFSET,
            "{}: without the estimator the offset is only {off_plain:.3e}",
            case.label
        );
        min_plain = min_plain.min(off_plain);
    }
    println!(
        "family {}: {} specs, {} compiled-engine loops; worst |y - r| at hold ends {worst_off:.2e}, \
         worst estimate vs replayed filter {worst_fe:.2e}, worst loop radius {worst_radius:.3}, \
         worst filter radius {worst_filter:.3}, smallest state-feedback offset {min_plain:.2e}; {:.1} s (reference {t_ref:.1} s, compiled {t_comp:.1} s)",
        family.tag(),
        cases.len(),
        compiled_runs,
        t0.elapsed().as_secs_f64()
    );
}

#[test]
fn offset_free_output_disturbance_model() {
    run_family(Family::Output, 0x0ff5_e7a1);
}

#[test]
fn offset_free_input_disturbance_model() {
    run_family(Family::Input, 0x0ff5_e7b2);
}

#[test]
fn offset_free_integrating_plants() {
    run_family(Family::Integrating, 0x0ff5_e7c3);
}

/// The filter DARE by plain iteration of the Riccati recursion from Qn, and its gain.
fn riccati_gain(pb: &Problem) -> DMatrix<f64> {
    let est = pb.estimator.as_ref().expect("estimator");
    let (aa, _, ca) = augmented(pb);
    let mut pp = est.qn.clone();
    for _ in 0..200_000 {
        let s = &ca * &pp * ca.transpose() + &est.rn;
        let si = s.try_inverse().expect("S invertible");
        let next = &aa * &pp * aa.transpose()
            - &aa * &pp * ca.transpose() * &si * &ca * &pp * aa.transpose()
            + &est.qn;
        let next = (&next + next.transpose()) * 0.5;
        let done = (&next - &pp).amax() <= 1e-15 * next.amax().max(1e-300);
        pp = next;
        if done {
            break;
        }
    }
    let s = &ca * &pp * ca.transpose() + &est.rn;
    &pp * ca.transpose() * s.try_inverse().expect("S invertible")
}

#[test]
fn estimates_agree_on_examples() {
    let dir = Path::new(env!("CARGO_MANIFEST_DIR")).join("../examples");
    for file in ["servo_load.yaml", "dc_motor_speed.yaml"] {
        let c = pipeline::compile_file(&dir.join(file)).expect("compile example");
        let pb = &c.problem;
        assert!(pb.estimator.is_some(), "{file}: has an estimator");
        let est = pb.estimator.as_ref().expect("estimator");
        check_filter_stable(&c, file);
        let l = riccati_gain(pb);
        let dl = (&l - &est.l).amax() / est.l.amax().max(1e-300);
        assert!(
            dl <= 1e-8,
            "{file}: L differs from the Riccati iteration's by {dl:.3e}"
        );
        let steps = pb.simulation.steps;
        let mut traces: Vec<(&str, Trace)> = Vec::new();
        let mut reference = ReferenceEngine::controller(c.qp.clone(), pb).expect("reference");
        traces.push(("reference", simulate(pb, steps, &mut reference)));
        let mut baked = BakedEngine::from_qp(&c.qp, pb).expect("baked");
        traces.push(("baked", simulate(pb, steps, &mut baked)));
        for (lang, mut e) in compiled_engines(&c) {
            let tr = simulate(pb, steps, &mut e.engine);
            assert!(
                e.engine.failure().is_none(),
                "{file} {lang}: driver failed: {:?}",
                e.engine.failure()
            );
            traces.push((lang, tr));
        }
        let n_est = pb.nx() + pb.nd();
        let base = estimates(&traces[1].1);
        for (which, tr) in &traces {
            assert_eq!(tr.rows.len(), steps);
            assert!(
                tr.rows
                    .iter()
                    .all(|r| r.status >= 0 && r.estimate.as_ref().is_some_and(|e| e.len() == n_est)),
                "{file} {which}: an error status or a missing estimate"
            );
            let e = estimates(tr);
            let d = est_diff(&e, &base);
            assert!(
                d <= TOL_EST,
                "{file} {which}: estimates differ from the baked engine's by {d:.3e}"
            );
            let replay = replay_filter(pb, tr);
            let fe = est_diff(&e, &replay);
            assert!(
                fe <= TOL_EST,
                "{file} {which}: estimates differ from the replayed REFERENCE §5 filter by {fe:.3e}"
            );
            let identical = e == base;
            println!(
                "{file} {which}: vs baked {d:.2e}{}, vs replayed filter {fe:.2e}",
                if identical { " (bit-identical)" } else { "" }
            );
        }
        // The estimate sees the unmeasured disturbance: the example's loop settles on
        // its setpoint.
        let last = &traces[1].1.rows[steps - 1];
        assert!(
            (&last.y - &last.r).amax() <= 1e-4,
            "{file}: |y - r| = {:.3e} at the last step",
            (&last.y - &last.r).amax()
        );
    }
}
