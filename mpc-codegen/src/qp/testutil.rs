//! Test helpers: building `Problem` values directly, with an independent DARE
//! iteration, LQR gain and SSTO map, and a tiny deterministic RNG.

use nalgebra::{DMatrix, DVector};

use crate::problem::{
    Bounds, Codegen, Constraints, Interpolate, Problem, Scalar, Simulation, Soft, Terminal,
    Trajectory,
};

/// SplitMix64: deterministic and dependency-free.
pub(crate) struct Rng(u64);

impl Rng {
    pub(crate) fn new(seed: u64) -> Self {
        Rng(seed.wrapping_mul(0x9E37_79B9_7F4A_7C15).wrapping_add(1))
    }
    pub(crate) fn next_u64(&mut self) -> u64 {
        self.0 = self.0.wrapping_add(0x9E37_79B9_7F4A_7C15);
        let mut z = self.0;
        z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
        z ^ (z >> 31)
    }
    /// Uniform in [-scale, scale].
    pub(crate) fn uniform(&mut self, scale: f64) -> f64 {
        let u = (self.next_u64() >> 11) as f64 / (1u64 << 53) as f64;
        scale * (2.0 * u - 1.0)
    }
    pub(crate) fn vector(&mut self, n: usize, scale: f64) -> DVector<f64> {
        DVector::from_fn(n, |_, _| self.uniform(scale))
    }
    pub(crate) fn matrix(&mut self, r: usize, c: usize, scale: f64) -> DMatrix<f64> {
        DMatrix::from_fn(r, c, |_, _| self.uniform(scale))
    }
}

/// DARE solution by fixed-point iteration of the Riccati map.
pub(crate) fn dare(
    a: &DMatrix<f64>,
    b: &DMatrix<f64>,
    q: &DMatrix<f64>,
    r: &DMatrix<f64>,
) -> DMatrix<f64> {
    let mut p = q.clone();
    for _ in 0..200_000 {
        let k = lqr_gain(a, b, r, &p);
        let next = q + a.transpose() * &p * a + a.transpose() * &p * b * &k;
        let next = (&next + next.transpose()) * 0.5;
        let diff = (&next - &p).abs().max();
        p = next;
        if diff <= 1e-14 * (1.0 + p.abs().max()) {
            break;
        }
    }
    p
}

/// `K = -(R + B'PB)^{-1} B'PA`, so u = K x.
pub(crate) fn lqr_gain(
    a: &DMatrix<f64>,
    b: &DMatrix<f64>,
    r: &DMatrix<f64>,
    p: &DMatrix<f64>,
) -> DMatrix<f64> {
    let s = r + b.transpose() * p * b;
    let rhs = b.transpose() * p * a;
    -s.lu().solve(&rhs).expect("R + B'PB invertible")
}

/// `[xs; us] = map r` from `[[I - A, -B], [C, D]]`, inverse or pseudo-inverse: the
/// last p columns of [`ssto_full`].
pub(crate) fn ssto(
    a: &DMatrix<f64>,
    b: &DMatrix<f64>,
    c: &DMatrix<f64>,
    d: &DMatrix<f64>,
) -> DMatrix<f64> {
    let (n, p) = (a.nrows(), c.nrows());
    ssto_full(a, b, c, d).columns(n, p).into_owned()
}

/// The full steady-state map `T^+` ((n + m) × (n + p)), `T = [[I - A, -B], [C, D]]`.
pub(crate) fn ssto_full(
    a: &DMatrix<f64>,
    b: &DMatrix<f64>,
    c: &DMatrix<f64>,
    d: &DMatrix<f64>,
) -> DMatrix<f64> {
    let (n, m, p) = (a.nrows(), b.ncols(), c.nrows());
    let mut t = DMatrix::zeros(n + p, n + m);
    t.view_mut((0, 0), (n, n))
        .copy_from(&(DMatrix::identity(n, n) - a));
    t.view_mut((0, n), (n, m)).copy_from(&(-b));
    t.view_mut((n, 0), (p, n)).copy_from(c);
    t.view_mut((n, n), (p, m)).copy_from(d);
    t.pseudo_inverse(1e-12).expect("pinv")
}

pub(crate) fn bounds(min: &[f64], max: &[f64]) -> Bounds {
    Bounds {
        min: DVector::from_column_slice(min),
        max: DVector::from_column_slice(max),
    }
}

/// An unconstrained problem with P = DARE solution, regulation, x0 = 0.
#[allow(clippy::too_many_arguments)]
pub(crate) fn make_problem(
    a: DMatrix<f64>,
    b: DMatrix<f64>,
    c: DMatrix<f64>,
    d: DMatrix<f64>,
    q: DMatrix<f64>,
    r: DMatrix<f64>,
    s: DMatrix<f64>,
    horizon: usize,
) -> Problem {
    let p = dare(&a, &b, &q, &r);
    let k = lqr_gain(&a, &b, &r, &p);
    let map = ssto(&a, &b, &c, &d);
    let full = ssto_full(&a, &b, &c, &d);
    let n = a.nrows();
    let m = b.ncols();
    Problem {
        name: "test".into(),
        dt: Some(0.1),
        continuous: false,
        simulation: Simulation {
            x0: DVector::zeros(n),
            u_prev: DVector::zeros(m),
            steps: 50,
            plant_a: a.clone(),
            plant_b: b.clone(),
            input_disturbance: None,
            output_disturbance: None,
            measured: None,
        },
        a,
        b,
        c,
        d,
        q,
        r,
        s,
        p,
        p_is_dare: true,
        k_lqr: k,
        ssto_map: map,
        ssto_full: full,
        estimator: None,
        measured: None,
        horizon,
        constraints: Constraints {
            u: None,
            du: None,
            x: None,
            x_poly: None,
            y: None,
            terminal: Terminal::None,
            soft: Soft::default(),
        },
        trajectory: None,
        codegen: Codegen {
            scalar: Scalar::F64,
            max_iter: 100,
            footprint: Default::default(),
            iteration_bound: Default::default(),
        },
        data_files: Vec::new(),
        labels: Default::default(),
        certify: Default::default(),
    }
}

/// Double integrator x+ = [[1, 1], [0, 1]] x + [0.5; 1] u, y = x_0, Q = I, R = 0.1.
pub(crate) fn double_integrator(horizon: usize) -> Problem {
    make_problem(
        DMatrix::from_row_slice(2, 2, &[1.0, 1.0, 0.0, 1.0]),
        DMatrix::from_row_slice(2, 1, &[0.5, 1.0]),
        DMatrix::from_row_slice(1, 2, &[1.0, 0.0]),
        DMatrix::zeros(1, 1),
        DMatrix::identity(2, 2),
        DMatrix::from_element(1, 1, 0.1),
        DMatrix::zeros(1, 1),
        horizon,
    )
}

pub(crate) fn set_trajectory(pb: &mut Problem, points: &[&[f64]], hold: u64, preview: bool) {
    pb.trajectory = Some(Trajectory {
        points: points
            .iter()
            .map(|p| DVector::from_column_slice(p))
            .collect(),
        starts: (0..points.len() as u64).map(|i| i * hold).collect(),
        interpolate: Interpolate::Step,
        preview,
    });
}

/// A random (generically stabilisable) problem with Q > 0 and optional S, trajectory.
#[allow(clippy::too_many_arguments)]
pub(crate) fn random_problem(
    rng: &mut Rng,
    n: usize,
    m: usize,
    p: usize,
    horizon: usize,
    with_s: bool,
    with_traj: bool,
    preview: bool,
) -> Problem {
    let a = rng.matrix(n, n, 0.8);
    let b = rng.matrix(n, m, 1.0);
    let c = rng.matrix(p, n, 1.0);
    let d = rng.matrix(p, m, 0.3);
    let lq = rng.matrix(n, n, 1.0);
    let q = &lq * lq.transpose() + DMatrix::identity(n, n) * 0.5;
    let lr = rng.matrix(m, m, 0.5);
    let r = &lr * lr.transpose() + DMatrix::identity(m, m) * 0.2;
    let s = if with_s {
        let ls = rng.matrix(m, m, 1.0);
        &ls * ls.transpose()
    } else {
        DMatrix::zeros(m, m)
    };
    let mut pb = make_problem(a, b, c, d, q, r, s, horizon);
    if with_traj {
        let pts: Vec<Vec<f64>> = (0..3)
            .map(|_| rng.vector(p, 2.0).iter().copied().collect())
            .collect();
        let refs: Vec<&[f64]> = pts.iter().map(|v| v.as_slice()).collect();
        set_trajectory(&mut pb, &refs, 2, preview);
        if let Some(t) = pb.trajectory.as_mut() {
            t.interpolate = Interpolate::Linear;
        }
    }
    pb
}

/// Adds random REFERENCE §5 disturbance matrices: an explicit model (Bd n × nd, Cd p × nd)
/// and measured disturbances (Bv n × nv, Dv p × nv). The filter fields are placeholders
/// (the QP does not read them).
pub(crate) fn add_disturbances(pb: &mut Problem, rng: &mut Rng, nd: usize, nv: usize) {
    use crate::problem::{DisturbanceModel, Estimator, Measured};
    let (n, p) = (pb.nx(), pb.ny());
    if nd > 0 {
        pb.estimator = Some(Estimator {
            model: DisturbanceModel::Explicit,
            bd: rng.matrix(n, nd, 1.0),
            cd: rng.matrix(p, nd, 1.0),
            qn: DMatrix::identity(n + nd, n + nd),
            rn: DMatrix::identity(p, p),
            x0: DVector::zeros(n),
            pp: DMatrix::identity(n + nd, n + nd),
            l: DMatrix::zeros(n + nd, p),
        });
    }
    if nv > 0 {
        pb.measured = Some(Measured {
            bv: rng.matrix(n, nv, 1.0),
            dv: rng.matrix(p, nv, 0.5),
        });
    }
}
