//! Shared by the hardening tests (`differential.rs`, `faults.rs`, `fuzz_props.rs`,
//! `c_threads.rs`): a seeded generator of the specs users actually write, and a KKT
//! residual that checks a QP solution without trusting any engine.
#![allow(dead_code)]

use std::fmt::Write as _;
use std::path::{Path, PathBuf};

use mpc_codegen::qp::ParametricQp;
use mpc_codegen::verify::Rng;
use nalgebra::{DMatrix, DVector};

/// The kind of plant the generator draws.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Plant {
    /// Spectral radius in [0.3, 0.95].
    Stable,
    /// One integrator or an undamped oscillation (|λ| = 1) next to stable modes.
    Marginal,
    /// Spectral radius in [1.05, 1.5].
    Unstable,
}

/// What the generator drew, for the counts.
#[derive(Debug, Clone)]
pub struct Drawn {
    /// The YAML text.
    pub yaml: String,
    /// Plant kind.
    pub plant: Plant,
    /// Short feature list, e.g. `u du x y term=eq soft=y track preview scaled`.
    pub features: String,
}

fn normal(rng: &mut Rng) -> f64 {
    // Irwin–Hall approximation: plenty for test data.
    (0..6).map(|_| rng.unit()).sum::<f64>() - 3.0
}

fn mat(rng: &mut Rng, r: usize, c: usize, s: f64) -> DMatrix<f64> {
    DMatrix::from_fn(r, c, |_, _| s * normal(rng))
}

fn spectral_radius(a: &DMatrix<f64>) -> f64 {
    a.complex_eigenvalues()
        .iter()
        .map(|l| l.norm())
        .fold(0.0, f64::max)
}

/// YAML text of a matrix, every number printed so that it parses back to its bits.
pub fn yaml_mat(m: &DMatrix<f64>) -> String {
    let mut s = String::from("[");
    for i in 0..m.nrows() {
        if i > 0 {
            s.push_str(", ");
        }
        s.push('[');
        for j in 0..m.ncols() {
            if j > 0 {
                s.push_str(", ");
            }
            s.push_str(&yaml_num(m[(i, j)]));
        }
        s.push(']');
    }
    s.push(']');
    s
}

/// YAML text of a number (`.inf` / `-.inf` for infinities).
pub fn yaml_num(v: f64) -> String {
    if v == f64::INFINITY {
        ".inf".into()
    } else if v == f64::NEG_INFINITY {
        "-.inf".into()
    } else {
        format!("{v:?}")
    }
}

/// YAML text of a vector.
pub fn yaml_vec(v: &[f64]) -> String {
    let parts: Vec<String> = v.iter().map(|x| yaml_num(*x)).collect();
    format!("[{}]", parts.join(", "))
}

/// Problem sizes to draw from.
#[derive(Debug, Clone, Copy)]
pub struct Sizes {
    /// Largest n.
    pub n: usize,
    /// Largest m.
    pub m: usize,
    /// Largest p.
    pub p: usize,
    /// Largest N.
    pub horizon: usize,
    /// Largest m·N (keeps the CI run fast).
    pub max_mn: usize,
    /// Largest number of soft-constraint slacks (soft groups are dropped beyond).
    pub max_slacks: usize,
}

/// The ranges: n 1–12, m 1–4, p 1–4, N 1–50.
pub const FULL: Sizes = Sizes {
    n: 12,
    m: 4,
    p: 4,
    horizon: 50,
    max_mn: 200,
    max_slacks: 1200,
};

/// The CI run: the same ranges, but m·N ≤ 60 and at most 240 slacks.
pub const CI: Sizes = Sizes {
    n: 12,
    m: 4,
    p: 4,
    horizon: 50,
    max_mn: 60,
    max_slacks: 240,
};

/// Draw `1..=max`, biased towards small values (the square of a uniform).
fn small(rng: &mut Rng, max: usize) -> usize {
    let u = rng.unit();
    1 + ((u * u) * max as f64) as usize % max
}

/// One random spec named `name` (seeded by `rng`).
pub fn random_spec(rng: &mut Rng, name: &str, sizes: Sizes) -> Drawn {
    let n = small(rng, sizes.n);
    let m = small(rng, sizes.m);
    let p = small(rng, sizes.p);
    let mut horizon = small(rng, sizes.horizon);
    while m * horizon > sizes.max_mn {
        horizon = horizon.div_ceil(2);
    }
    let plant = match (rng.unit() * 3.0) as u32 {
        0 => Plant::Stable,
        1 => Plant::Marginal,
        _ => Plant::Unstable,
    };
    let mut features = Vec::new();

    // ---- Model ----
    let mut a = mat(rng, n, n, 1.0);
    let rho = spectral_radius(&a).max(1e-6);
    let target = match plant {
        Plant::Stable => rng.range(0.3, 0.95),
        Plant::Unstable => rng.range(1.05, 1.5),
        Plant::Marginal => rng.range(0.3, 0.9),
    };
    a *= target / rho;
    if plant == Plant::Marginal {
        // A block with |λ| = 1 in a well-conditioned random basis.
        let mut blk = a.clone();
        for i in 0..n {
            for j in 0..n {
                if i == 0 || j == 0 {
                    blk[(i, j)] = 0.0;
                }
            }
        }
        if n >= 2 && rng.unit() < 0.5 {
            let th = rng.range(0.1, 1.0);
            for i in 0..2 {
                for j in 0..n {
                    blk[(i, j)] = 0.0;
                    blk[(j, i)] = 0.0;
                }
            }
            blk[(0, 0)] = th.cos();
            blk[(0, 1)] = -th.sin();
            blk[(1, 0)] = th.sin();
            blk[(1, 1)] = th.cos();
            features.push("osc");
        } else {
            blk[(0, 0)] = 1.0;
            // Couple the integrator to the rest (still |λ| = 1, upper triangular).
            for j in 1..n {
                blk[(0, j)] = 0.3 * normal(rng);
            }
            features.push("int");
        }
        let t = DMatrix::identity(n, n) + mat(rng, n, n, 0.2);
        match t.clone().try_inverse() {
            Some(ti) => a = &t * blk * ti,
            None => a = blk,
        }
    }
    let mut b = mat(rng, n, m, 1.0);
    let mut c = mat(rng, p, n, 1.0);
    let d = if rng.unit() < 0.2 {
        features.push("D");
        mat(rng, p, m, 0.3)
    } else {
        DMatrix::zeros(p, m)
    };
    let mut q = DMatrix::from_fn(n, n, |i, j| if i == j { rng.range(0.1, 10.0) } else { 0.0 });
    let r = DMatrix::from_fn(m, m, |i, j| if i == j { rng.range(0.01, 1.0) } else { 0.0 });
    let s_w = if rng.unit() < 0.3 {
        features.push("S");
        Some(DMatrix::from_fn(m, m, |i, j| {
            if i == j { rng.range(0.0, 1.0) } else { 0.0 }
        }))
    } else {
        None
    };

    // Badly scaled: the same problem in states scaled by 10^±2.5.
    let mut xs = vec![1.0f64; n];
    if rng.unit() < 0.15 {
        features.push("scaled");
        for v in xs.iter_mut() {
            *v = 10f64.powf(rng.range(-2.5, 2.5));
        }
        let sd = DMatrix::from_fn(n, n, |i, j| if i == j { xs[i] } else { 0.0 });
        let si = DMatrix::from_fn(n, n, |i, j| if i == j { 1.0 / xs[i] } else { 0.0 });
        a = &sd * &a * &si;
        b = &sd * &b;
        c = &c * &si;
        q = &si * &q * &si;
    }

    let mut y = String::new();
    let _ = writeln!(y, "name: {name}");
    let _ = writeln!(y, "A: {}", yaml_mat(&a));
    let _ = writeln!(y, "B: {}", yaml_mat(&b));
    let _ = writeln!(y, "C: {}", yaml_mat(&c));
    let _ = writeln!(y, "D: {}", yaml_mat(&d));
    let _ = writeln!(y, "Q: {}", yaml_mat(&q));
    let _ = writeln!(y, "R: {}", yaml_mat(&r));
    if let Some(s) = &s_w {
        let _ = writeln!(y, "S: {}", yaml_mat(s));
    }
    let _ = writeln!(y, "N: {horizon}");

    // ---- Constraints ----
    let umax: Vec<f64> = (0..m).map(|_| rng.range(0.5, 3.0)).collect();
    let mut cons = String::new();
    if rng.unit() < 0.85 {
        features.push("u");
        let umin: Vec<f64> = umax.iter().map(|v| -v * rng.range(0.5, 1.5)).collect();
        let _ = writeln!(
            cons,
            "  u: {{min: {}, max: {}}}",
            yaml_vec(&umin),
            yaml_vec(&umax)
        );
    }
    if rng.unit() < 0.3 {
        features.push("du");
        let dmax: Vec<f64> = umax.iter().map(|v| v * rng.range(0.3, 1.0)).collect();
        let dmin: Vec<f64> = dmax.iter().map(|v| -v).collect();
        let _ = writeln!(
            cons,
            "  du: {{min: {}, max: {}}}",
            yaml_vec(&dmin),
            yaml_vec(&dmax)
        );
    }
    let xbox: Vec<f64> = xs.iter().map(|s| s * rng.range(2.0, 8.0)).collect();
    let has_x = rng.unit() < 0.35;
    let has_poly = rng.unit() < 0.15;
    if has_x || has_poly {
        let mut parts = Vec::new();
        if has_x {
            features.push("x");
            let lo: Vec<f64> = xbox
                .iter()
                .map(|v| {
                    if rng.unit() < 0.2 {
                        f64::NEG_INFINITY
                    } else {
                        -v
                    }
                })
                .collect();
            parts.push(format!("min: {}, max: {}", yaml_vec(&lo), yaml_vec(&xbox)));
        }
        if has_poly {
            features.push("xpoly");
            let rows = 1 + (rng.unit() * 3.0) as usize;
            let pm = DMatrix::from_fn(rows, n, |_, j| normal(rng) / xs[j]);
            let qv: Vec<f64> = (0..rows).map(|_| rng.range(3.0, 10.0)).collect();
            parts.push(format!("P: {}, q: {}", yaml_mat(&pm), yaml_vec(&qv)));
        }
        let _ = writeln!(cons, "  x: {{{}}}", parts.join(", "));
    }
    if rng.unit() < 0.3 {
        features.push("y");
        let ym: Vec<f64> = (0..p).map(|_| rng.range(3.0, 10.0)).collect();
        let lo: Vec<f64> = ym.iter().map(|v| -v).collect();
        let _ = writeln!(
            cons,
            "  y: {{min: {}, max: {}}}",
            yaml_vec(&lo),
            yaml_vec(&ym)
        );
    }
    let tr = rng.unit();
    if tr < 0.15 && horizon >= n {
        features.push("term=eq");
        let _ = writeln!(cons, "  terminal: equality");
    } else if tr < 0.3 && !cons.is_empty() {
        features.push("term=inv");
        let _ = writeln!(cons, "  terminal: invariant");
    } else if tr < 0.4 {
        features.push("term=poly");
        let mut pm = DMatrix::zeros(2 * n, n);
        let mut qv = Vec::new();
        for i in 0..n {
            pm[(2 * i, i)] = 1.0;
            pm[(2 * i + 1, i)] = -1.0;
            qv.push(10.0 * xbox[i]);
            qv.push(10.0 * xbox[i]);
        }
        let _ = writeln!(
            cons,
            "  terminal: {{P: {}, q: {}}}",
            yaml_mat(&pm),
            yaml_vec(&qv)
        );
    }
    let soft_ok = 2 * (n + 3) * horizon <= sizes.max_slacks;
    if (has_x || has_poly) && soft_ok && rng.unit() < 0.5 {
        features.push("soft=x");
        let _ = writeln!(cons, "  soft: {{x: {:?}}}", 10f64.powf(rng.range(3.0, 5.0)));
    } else if cons.contains("  y:") && 2 * p * horizon <= sizes.max_slacks && rng.unit() < 0.5 {
        features.push("soft=y");
        let _ = writeln!(cons, "  soft: {{y: {:?}}}", 10f64.powf(rng.range(3.0, 5.0)));
    }
    if !cons.is_empty() {
        let _ = write!(y, "constraints:\n{cons}");
    }

    // ---- Tracking ----
    if rng.unit() < 0.6 {
        features.push("track");
        let npts = 2 + (rng.unit() * 3.0) as usize;
        let pts: Vec<String> = (0..npts)
            .map(|i| {
                let v: Vec<f64> = (0..p)
                    .map(|_| if i == 0 { 0.0 } else { rng.range(-1.0, 1.0) })
                    .collect();
                yaml_vec(&v)
            })
            .collect();
        let preview = rng.unit() < 0.6;
        if preview {
            features.push("preview");
        }
        let interp = if rng.unit() < 0.3 { "linear" } else { "step" };
        let _ = writeln!(
            y,
            "trajectory: {{points: [{}], hold: {}, interpolate: {interp}, preview: {preview}}}",
            pts.join(", "),
            3 + (rng.unit() * 8.0) as usize
        );
    }
    let x0: Vec<f64> = xs.iter().map(|s| s * rng.range(-1.0, 1.0)).collect();
    let _ = writeln!(y, "simulation: {{x0: {}, steps: 20}}", yaml_vec(&x0));
    let _ = writeln!(y, "codegen: {{max_iter: 2000}}");
    let _ = plant;
    Drawn {
        yaml: y,
        plant,
        features: features.join(" "),
    }
}

/// The KKT residual of `z` for the QP at θ, without multipliers from anyone: the
/// rows active at z (within `act_tol` relative) get least-squares multipliers
/// (negative ones are dropped and the fit repeated), and the residual is the largest of
/// the relative stationarity error, the primal violation and the complementarity
/// (multiplier times slack), all relative to `1 + |q|∞ + |Hz|∞` (stationarity) or
/// `1 + |b|∞` (rows).
pub fn kkt_residual(qp: &ParametricQp, theta: &DVector<f64>, z: &DVector<f64>) -> f64 {
    let q = qp.linear_term(theta);
    let b = qp.rhs(theta);
    let beq = qp.rhs_eq(theta);
    if z.len() != qp.nz || z.iter().any(|v| !v.is_finite()) {
        return f64::INFINITY;
    }
    let hz = &qp.h * z;
    let grad = &hz + &q;
    let scale_s = 1.0 + q.amax() + hz.amax();
    let scale_b = 1.0
        + b.iter()
            .chain(beq.iter())
            .fold(0.0f64, |a, v| a.max(v.abs()));
    let slack = &b - &qp.g * z; // >= 0 when feasible
    let mut primal = 0.0f64;
    for v in slack.iter() {
        primal = primal.max(-v);
    }
    let eqres = &qp.g_eq * z - &beq;
    for v in eqres.iter() {
        primal = primal.max(v.abs());
    }
    // Every choice of multipliers gives an upper bound on the residual: try the rows
    // active within three tolerances and keep the best certificate.
    let mut best = f64::INFINITY;
    for rel in [1e-12, 1e-10, 1e-8, 1e-6] {
        let r = kkt_with(qp, z, &grad, &slack, rel * scale_b, scale_s, scale_b);
        best = best.min(r);
    }
    best.max(primal / scale_b)
}

fn kkt_with(
    qp: &ParametricQp,
    _z: &DVector<f64>,
    grad: &DVector<f64>,
    slack: &DVector<f64>,
    act_tol: f64,
    scale_s: f64,
    scale_b: f64,
) -> f64 {
    let active: Vec<usize> = (0..qp.n_ineq()).filter(|&i| slack[i] <= act_tol).collect();
    let neq = qp.n_eq();
    let k = neq + active.len();
    if k == 0 {
        return grad.amax() / scale_s;
    }
    let mut at = DMatrix::zeros(qp.nz, k);
    for i in 0..neq {
        at.set_column(i, &qp.g_eq.row(i).transpose());
    }
    for (c, &i) in active.iter().enumerate() {
        at.set_column(neq + c, &qp.g.row(i).transpose());
    }
    // The best multipliers: min ‖grad + Aᵀμ‖ with μ >= 0 on the inequality rows and
    // free on the equality rows (non-negative least squares; a greedy removal of the
    // most negative multiplier can fail on degenerate active sets).
    let mu = nnls_free(&at, &(-grad), neq);
    let res = grad + &at * &mu;
    let stat = res.amax();
    let mut compl = 0.0f64;
    for (c, &i) in active.iter().enumerate() {
        compl = compl.max((mu[neq + c] * slack[i]).abs() / (scale_s * scale_b));
    }
    (stat / scale_s).max(compl)
}

/// The optimum of the QP at θ computed to near full accuracy, to arbitrate between two
/// answers that are both KKT points to within their f64 residuals (on badly scaled data,
/// |q| ~ 1e9 with |z| ~ 1, an f64 residual, or even q = f0 + Fθ formed in f64, cannot
/// tell a 1e-8 error from none). The rows active at `z` (slack within 1e-9 relative)
/// and the equality rows fix the candidate active set; its KKT system [H Aᵀ; A 0] is
/// solved by LU and refined three times with residuals, the θ terms of q and of the
/// right-hand sides included, summed in double-double (error-free products by
/// `mul_add`, two-sums). `None` unless the result is the optimum: inequality
/// multipliers ≥ 0 and every other row satisfied (both to 1e-9 relative).
#[allow(dead_code)]
pub fn refined_optimum(
    qp: &ParametricQp,
    theta: &DVector<f64>,
    z: &DVector<f64>,
) -> Option<DVector<f64>> {
    // hi + lo += a * b, with the rounding errors of the product and the sum kept.
    fn acc(hi: &mut f64, lo: &mut f64, a: f64, b: f64) {
        let p = a * b;
        let e = a.mul_add(b, -p);
        let s = *hi + p;
        let bb = s - *hi;
        *lo += (*hi - (s - bb)) + (p - bb) + e;
        *hi = s;
    }
    let q = qp.linear_term(theta);
    let b = qp.rhs(theta);
    let beq = qp.rhs_eq(theta);
    let scale_b = 1.0
        + b.iter()
            .chain(beq.iter())
            .fold(0.0f64, |a, v| a.max(v.abs()));
    let slack = &b - &qp.g * z;
    let active: Vec<usize> = (0..qp.n_ineq())
        .filter(|&i| slack[i].abs() <= 1e-9 * scale_b)
        .collect();
    let (nz, neq, nt) = (qp.nz, qp.n_eq(), qp.ntheta);
    let k = neq + active.len();
    let dim = nz + k;
    // K and, per row, the rhs as its constant and its θ row: [-f0 - Fθ; w + Eθ].
    let mut kk = DMatrix::zeros(dim, dim);
    let mut c0 = DVector::zeros(dim);
    let mut ct = DMatrix::zeros(dim, nt);
    kk.view_mut((0, 0), (nz, nz)).copy_from(&qp.h);
    for r in 0..nz {
        c0[r] = -qp.f0[r];
        for c in 0..nt {
            ct[(r, c)] = -qp.f[(r, c)];
        }
    }
    for r in 0..k {
        let (a, w, e) = if r < neq {
            (qp.g_eq.row(r), qp.w_eq[r], qp.e_eq.row(r))
        } else {
            let i = active[r - neq];
            (qp.g.row(i), qp.w[i], qp.e.row(i))
        };
        for c in 0..nz {
            kk[(nz + r, c)] = a[c];
            kk[(c, nz + r)] = a[c];
        }
        c0[nz + r] = w;
        for c in 0..nt {
            ct[(nz + r, c)] = e[c];
        }
    }
    let rhs = &c0 + &ct * theta;
    let lu = kk.clone().lu();
    let mut x = lu.solve(&rhs)?;
    for _ in 0..3 {
        let mut res = DVector::zeros(dim);
        for i in 0..dim {
            let (mut hi, mut lo) = (c0[i], 0.0f64);
            for c in 0..nt {
                acc(&mut hi, &mut lo, ct[(i, c)], theta[c]);
            }
            for j in 0..dim {
                acc(&mut hi, &mut lo, -kk[(i, j)], x[j]);
            }
            res[i] = hi + lo;
        }
        x += lu.solve(&res)?;
    }
    let zt = x.rows(0, nz).into_owned();
    // H z + Aᵀ μ = -q: the multipliers are x[nz..], those of inequality rows >= 0.
    let mu_ok = (neq..k).all(|r| x[nz + r] >= -1e-9 * (1.0 + q.amax()));
    let slack_t = &b - &qp.g * &zt;
    let feasible = slack_t.iter().all(|s| *s >= -1e-9 * scale_b);
    (mu_ok && feasible && zt.iter().all(|v| v.is_finite())).then_some(zt)
}

/// Least squares on the columns `cols` of `a` (truncated SVD, the generator's
/// one-sided Jacobi: nalgebra's SVD with vectors is wrong on some inputs), scattered
/// into a vector of length `a.ncols()`.
fn ls_on(a: &DMatrix<f64>, b: &DVector<f64>, cols: &[usize]) -> DVector<f64> {
    let mut out = DVector::zeros(a.ncols());
    if cols.is_empty() {
        return out;
    }
    let sub = DMatrix::from_fn(a.nrows(), cols.len(), |r, c| a[(r, cols[c])]);
    // Householder QR when the columns are clearly independent (the common case, and
    // fast); the SVD when they are not.
    if sub.nrows() >= sub.ncols() {
        let qr = sub.clone().qr();
        let r = qr.r();
        let d: Vec<f64> = (0..r.nrows()).map(|i| r[(i, i)].abs()).collect();
        let dmax = d.iter().fold(0.0f64, |x, v| x.max(*v));
        if dmax > 0.0 && d.iter().all(|v| *v > 1e-8 * dmax) {
            let qtb = qr.q().transpose() * b;
            if let Some(x) = r.solve_upper_triangular(&qtb) {
                for (c, &j) in cols.iter().enumerate() {
                    out[j] = x[c];
                }
                return out;
            }
        }
    }
    let rhs = DMatrix::from_column_slice(b.len(), 1, b.as_slice());
    if let Some(x) = mpc_codegen::analysis::lstsq(&sub, &rhs, 1e-13) {
        for (c, &j) in cols.iter().enumerate() {
            out[j] = x[(c, 0)];
        }
    }
    out
}

/// Lawson–Hanson non-negative least squares `min ‖a x - b‖`, with the first `nfree`
/// entries of x free and the others `>= 0`.
fn nnls_free(a: &DMatrix<f64>, b: &DVector<f64>, nfree: usize) -> DVector<f64> {
    let n = a.ncols();
    // The unconstrained least-squares solution, when it is non-negative, is the answer.
    let all: Vec<usize> = (0..n).collect();
    let x_all = ls_on(a, b, &all);
    if (nfree..n).all(|j| x_all[j] >= 0.0) {
        return x_all;
    }
    let mut passive: Vec<bool> = (0..n).map(|j| j < nfree).collect();
    let cols = |p: &[bool]| -> Vec<usize> { (0..n).filter(|&j| p[j]).collect() };
    let mut x = ls_on(a, b, &cols(&passive));
    let scale = 1.0 + b.amax() + a.amax() * x.amax();
    for _outer in 0..3 * n + 10 {
        let w = a.transpose() * (b - a * &x);
        let cand = (nfree..n)
            .filter(|&j| !passive[j] && w[j] > 1e-13 * scale * (1.0 + a.column(j).norm()))
            .max_by(|&i, &j| w[i].total_cmp(&w[j]));
        let Some(j) = cand else { break };
        passive[j] = true;
        for _inner in 0..n + 1 {
            let s = ls_on(a, b, &cols(&passive));
            let bad: Vec<usize> = (nfree..n).filter(|&i| passive[i] && s[i] <= 0.0).collect();
            if bad.is_empty() {
                x = s;
                break;
            }
            let mut alpha = 1.0f64;
            for &i in &bad {
                let d = x[i] - s[i];
                if d > 0.0 {
                    alpha = alpha.min(x[i] / d);
                }
            }
            x = &x + (&s - &x) * alpha;
            for i in nfree..n {
                if passive[i] && x[i] <= 1e-15 * scale {
                    passive[i] = false;
                    x[i] = 0.0;
                }
            }
        }
    }
    for i in nfree..n {
        x[i] = x[i].max(0.0);
    }
    x
}

/// The bundled example specs (`examples/*.yaml`), sorted by path.
pub fn examples() -> Vec<PathBuf> {
    let dir = Path::new(env!("CARGO_MANIFEST_DIR")).join("../examples");
    let mut v: Vec<PathBuf> = std::fs::read_dir(dir)
        .expect("examples/")
        .map(|e| e.expect("entry").path())
        .filter(|p| p.extension().and_then(|e| e.to_str()) == Some("yaml"))
        .collect();
    v.sort();
    v
}

/// The shape (rows, columns) of a matrix written by [`yaml_mat`] on the line `key: ...`
/// of `yaml`.
fn yaml_shape(yaml: &str, key: &str) -> Option<(usize, usize)> {
    let line = yaml
        .lines()
        .find_map(|l| l.strip_prefix(key)?.strip_prefix(": "))?;
    let inner = line.trim().strip_prefix("[[")?.strip_suffix("]]")?;
    let rows: Vec<&str> = inner.split("], [").collect();
    Some((rows.len(), rows[0].split(", ").count()))
}

/// REFERENCE §5 on top of a drawn spec: with probability `share`, the spec (seeded by
/// `rng`, a generator of its own so that the base specs stay those of
/// [`random_spec`]) gets an estimator — `disturbance: output`, `input`, an explicit
/// `{Bd, Cd}` or `none`, random Qn, Rn and sometimes estimator.x0 — and/or measured
/// disturbances (Bv, sometimes Dv) with a `simulation.measured` signal. The models are
/// chosen so that the augmented pair is generically detectable: no output model on a
/// plant with an integrator, the input model only with m <= p, nd <= p. Specs with
/// D ≠ 0 get only measured disturbances (an estimator needs D = 0). The features gain
/// `est=<model>`, `v` and `Dv`.
pub fn add_section5(rng: &mut Rng, mut drawn: Drawn, share: f64) -> Drawn {
    if rng.unit() >= share {
        return drawn;
    }
    let (Some((n, _)), Some((_, m)), Some((p, _))) = (
        yaml_shape(&drawn.yaml, "A"),
        yaml_shape(&drawn.yaml, "B"),
        yaml_shape(&drawn.yaml, "C"),
    ) else {
        return drawn;
    };
    let has_d = drawn.features.split(' ').any(|f| f == "D");
    let integrator = drawn.features.split(' ').any(|f| f == "int");
    let with_est = !has_d && rng.unit() < 0.75;
    let with_v = !with_est || rng.unit() < 0.5;
    let mut extra = String::new();
    let mut features = Vec::new();
    if with_est {
        let mut models = vec!["explicit", "none"];
        if !integrator {
            models.extend(["output", "output"]);
        }
        if m <= p {
            models.extend(["input", "input"]);
        }
        let model = models[((rng.unit() * models.len() as f64) as usize).min(models.len() - 1)];
        features.push(format!("est={model}"));
        let (text, nd) = match model {
            "output" => ("output".to_string(), p),
            "input" => ("input".to_string(), m),
            "none" => ("none".to_string(), 0),
            _ => {
                let nd = 1 + ((rng.unit() * p as f64) as usize).min(p - 1);
                let bd = mat(rng, n, nd, 0.5);
                let cd = mat(rng, p, nd, 1.0);
                (
                    format!("{{Bd: {}, Cd: {}}}", yaml_mat(&bd), yaml_mat(&cd)),
                    nd,
                )
            }
        };
        let qn: Vec<f64> = (0..n + nd)
            .map(|_| 10f64.powf(rng.range(-3.0, 0.0)))
            .collect();
        let rn: Vec<f64> = (0..p).map(|_| 10f64.powf(rng.range(-3.0, 0.0))).collect();
        let _ = writeln!(extra, "estimator:\n  disturbance: {text}");
        let _ = writeln!(extra, "  Qn: {{diag: {}}}", yaml_vec(&qn));
        let _ = writeln!(extra, "  Rn: {{diag: {}}}", yaml_vec(&rn));
        if rng.unit() < 0.3 {
            let x0: Vec<f64> = (0..n).map(|_| rng.range(-1.0, 1.0)).collect();
            let _ = writeln!(extra, "  x0: {}", yaml_vec(&x0));
        }
    }
    let mut signal = String::new();
    if with_v {
        features.push("v".into());
        let nv = 1 + ((rng.unit() * 2.0) as usize).min(1);
        let _ = writeln!(
            extra,
            "measured_disturbance:\n  B: {}",
            yaml_mat(&mat(rng, n, nv, 0.5))
        );
        if rng.unit() < 0.5 {
            features.push("Dv".into());
            let _ = writeln!(extra, "  D: {}", yaml_mat(&mat(rng, p, nv, 0.3)));
        }
        let pts: Vec<String> = (0..3)
            .map(|_| {
                let v: Vec<f64> = (0..nv).map(|_| rng.range(-1.0, 1.0)).collect();
                yaml_vec(&v)
            })
            .collect();
        signal = format!(
            ", measured: {{points: [{}], hold: {}}}",
            pts.join(", "),
            2 + (rng.unit() * 6.0) as usize
        );
    }
    let mut yaml = String::new();
    for line in drawn.yaml.lines() {
        if let Some(rest) = line.strip_prefix("simulation: {")
            && let Some(body) = rest.strip_suffix('}')
        {
            let _ = writeln!(yaml, "simulation: {{{body}{signal}}}");
        } else {
            let _ = writeln!(yaml, "{line}");
        }
    }
    yaml.push_str(&extra);
    drawn.yaml = yaml;
    for f in features {
        drawn.features.push(' ');
        drawn.features.push_str(&f);
    }
    drawn
}
