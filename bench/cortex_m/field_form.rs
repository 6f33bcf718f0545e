//! DAQP's field form of a parametric QP, with the affine maps of θ onto DAQP's data.
//!
//! The same form as `daqp_qp::DaqpQp` in `bench/benches/step.rs` (DAQP on the host):
//! the rows of G that are ± a unit vector on z become DAQP's simple bounds (the first
//! +e_k row the upper bound of z_k, the first -e_k row its lower bound; the variables
//! with a bound ordered first, as DAQP bounds x_0..x_{ms-1}); every other row i is
//! paired with a row j with G_j = -G_i exactly into one two-sided row (bupper =
//! w_i + E_i θ, blower = -(w_j + E_j θ)); the rows left single get blower = -∞; the
//! equality rows (w_eq + E_eq θ on both sides) are DAQP equalities (sense
//! DAQP_ACTIVE | DAQP_IMMUTABLE). Here the maps are kept as dense f64 rows (the
//! Cortex-M program stores their nonzero entries as floats).

use std::collections::HashMap;

use mpc_codegen::qp::ParametricQp;
use nalgebra::DMatrix;

/// `DAQP_ACTIVE | DAQP_IMMUTABLE` (DAQP 0.11.0's constants.h: 1 and 4).
pub const SENSE_EQ: i32 = 1 | 4;

/// One affine map `c + e θ` (`e` dense over θ); `None`: the side is absent (±DAQP_INF).
pub type Affine = Option<(f64, Vec<f64>)>;

/// The field form.
pub struct FieldForm {
    /// Number of variables n.
    pub n: usize,
    /// Simple bounds ms (DAQP rows 0..ms bound x_0..x_{ms-1}).
    pub ms: usize,
    /// DAQP variable i is z[perm[i]].
    pub perm: Vec<usize>,
    /// H permuted (n × n, row-major).
    pub h: Vec<f64>,
    /// The general rows A ((m - ms) × n, row-major, permuted columns).
    pub a: Vec<f64>,
    /// Senses (m).
    pub sense: Vec<i32>,
    /// f = f0 + F θ per DAQP variable.
    pub f: Vec<(f64, Vec<f64>)>,
    /// The upper and lower side of every DAQP row.
    pub upper: Vec<Affine>,
    pub lower: Vec<Affine>,
    /// Row counts: two-sided simple bounds, two-sided general rows, single rows,
    /// equality rows, unit-vector rows kept as general rows.
    pub simple_two_sided: usize,
    pub two_sided: usize,
    pub single: usize,
    pub equality: usize,
    pub extra_unit: usize,
}

impl FieldForm {
    /// Number of DAQP rows m.
    pub fn m(&self) -> usize {
        self.sense.len()
    }
}

/// The row as a key that compares exactly (-0 as +0).
fn key(g: &DMatrix<f64>, i: usize, sign: f64) -> Vec<u64> {
    g.row(i)
        .iter()
        .map(|x| (sign * x + 0.0).to_bits())
        .collect()
}

/// The variable k and sign when row i of g is ± e_k'.
fn unit(g: &DMatrix<f64>, i: usize) -> Option<(usize, bool)> {
    let mut hit = None;
    for (k, &x) in g.row(i).iter().enumerate() {
        if x != 0.0 {
            if hit.is_some() || x.abs() != 1.0 {
                return None;
            }
            hit = Some((k, x > 0.0));
        }
    }
    hit
}

fn row(m: &DMatrix<f64>, i: usize) -> Vec<f64> {
    m.row(i).iter().copied().collect()
}

/// The field form of `qp`.
pub fn field_form(qp: &ParametricQp) -> FieldForm {
    let (nz, nc, neq) = (qp.nz, qp.n_ineq(), qp.n_eq());
    let ineq = |i: usize, sign: f64| -> Affine {
        Some((
            sign * qp.w[i],
            row(&qp.e, i).into_iter().map(|v| sign * v).collect(),
        ))
    };
    let mut up_of = vec![None; nz];
    let mut lo_of = vec![None; nz];
    let mut general = Vec::new();
    let mut extra_unit = 0;
    for i in 0..nc {
        match unit(&qp.g, i) {
            Some((k, true)) if up_of[k].is_none() => up_of[k] = Some(i),
            Some((k, false)) if lo_of[k].is_none() => lo_of[k] = Some(i),
            Some(_) => {
                extra_unit += 1;
                general.push(i);
            }
            None => general.push(i),
        }
    }
    let bounded: Vec<usize> = (0..nz)
        .filter(|&k| up_of[k].is_some() || lo_of[k].is_some())
        .collect();
    let perm: Vec<usize> = bounded
        .iter()
        .copied()
        .chain((0..nz).filter(|&k| up_of[k].is_none() && lo_of[k].is_none()))
        .collect();
    let ms = bounded.len();
    let (mut upper, mut lower) = (Vec::new(), Vec::new());
    let mut simple_two_sided = 0;
    for &k in &bounded {
        upper.push(up_of[k].and_then(|i| ineq(i, 1.0)));
        lower.push(lo_of[k].and_then(|i| ineq(i, -1.0)));
        if up_of[k].is_some() && lo_of[k].is_some() {
            simple_two_sided += 1;
        }
    }
    let permuted = |r: Vec<f64>| -> Vec<f64> { perm.iter().map(|&k| r[k]).collect() };
    let mut a_rows = Vec::new();
    let mut sense = vec![0i32; ms];
    for r in 0..neq {
        a_rows.push(permuted(row(&qp.g_eq, r)));
        let eq = Some((qp.w_eq[r], row(&qp.e_eq, r)));
        upper.push(eq.clone());
        lower.push(eq);
        sense.push(SENSE_EQ);
    }
    let mut open: HashMap<Vec<u64>, Vec<usize>> = HashMap::new();
    for &i in &general {
        open.entry(key(&qp.g, i, 1.0)).or_default().push(i);
    }
    let mut used = vec![false; nc];
    let (mut two_sided, mut single) = (0, 0);
    for &i in &general {
        if used[i] {
            continue;
        }
        used[i] = true;
        let partner = open
            .get_mut(&key(&qp.g, i, -1.0))
            .and_then(|v| v.iter().position(|&j| !used[j]).map(|p| v.remove(p)));
        a_rows.push(permuted(row(&qp.g, i)));
        upper.push(ineq(i, 1.0));
        sense.push(0);
        match partner {
            Some(j) => {
                used[j] = true;
                lower.push(ineq(j, -1.0));
                two_sided += 1;
            }
            None => {
                lower.push(None);
                single += 1;
            }
        }
    }
    let h = perm
        .iter()
        .flat_map(|&i| perm.iter().map(move |&j| qp.h[(i, j)]))
        .collect();
    let f = perm.iter().map(|&k| (qp.f0[k], row(&qp.f, k))).collect();
    FieldForm {
        n: nz,
        ms,
        perm,
        h,
        a: a_rows.into_iter().flatten().collect(),
        sense,
        f,
        upper,
        lower,
        simple_two_sided,
        two_sided,
        single,
        equality: neq,
        extra_unit,
    }
}
