//! The closed loop of REFERENCE §3 `simulate` and its CSV output.

use std::io::Write;

use nalgebra::{DMatrix, DVector};

use crate::problem::{Problem, StepDisturbance};
use crate::trace::{Trace, TraceRow};

/// One controller step: anything that maps (x(k), u(k-1), r(k..k+N)) to an input.
pub trait StepEngine {
    /// Returns (u(k), status, iterations) for the state `x` (with an estimator, SPEC
    /// §5: the measured output y(k) instead), the last applied input `u_prev` and the
    /// stacked reference window (length p (N + 1)). The status follows REFERENCE §4: 0
    /// solved, > 0 usable not optimal, < 0 error.
    fn step(
        &mut self,
        x: &DVector<f64>,
        u_prev: &DVector<f64>,
        window: &DVector<f64>,
    ) -> (DVector<f64>, i32, u32);

    /// Gives the measured disturbance v(k) before the step (REFERENCE §5 `set_measured`);
    /// engines without measured disturbances ignore it.
    fn set_measured(&mut self, _v: &DVector<f64>) {}

    /// The estimate `[x̂(k); d̂(k)]` after the last step, for engines that run an
    /// estimator (REFERENCE §5 `estimate`).
    fn estimate(&self) -> Option<DVector<f64>> {
        None
    }
}

/// Status recorded when an engine returns an input of the wrong length; the previous
/// input is applied instead.
pub const STATUS_BAD_ENGINE_OUTPUT: i32 = -4;

/// Runs `steps` steps of the closed loop of REFERENCE §3 and §5: the plant starts at
/// x_p(0) = `simulation.x0`, u(-1) = `simulation.u_prev`. At each k: v(k) comes from
/// `simulation.measured` and is given to the engine (`set_measured`) when there are
/// measured disturbances; the engine sees x_p(k) — or, with an estimator, the measured
/// output y(k) = C x_p(k) + Dv v(k) + w_y(k) (D = 0 then) — with u(k-1) and
/// `reference_window(k)`; the row records x_p(k), u(k), y(k) = C x_p(k) + D u(k) +
/// Dv v(k) + w_y(k), r(k), v(k), the engine's estimate and t = k dt (dt = 1 without
/// one); the plant moves x_p(k+1) = A_p x_p(k) + B_p (u(k) + w_u(k)) + Bv v(k).
///
/// Terms that a spec does not have are not added at all (not added as zeros), so a
/// spec without REFERENCE §5 keys gives exactly the bits it always did.
pub fn simulate(problem: &Problem, steps: usize, engine: &mut dyn StepEngine) -> Trace {
    Trace {
        rows: ClosedLoop::new(problem, steps, engine).collect(),
    }
}

/// The closed loop of [`simulate`] one step at a time: an iterator over the rows, so
/// that a caller can stream them (the CSV of `mpc-gen simulate`) without holding the
/// whole loop in memory.
pub struct ClosedLoop<'a> {
    problem: &'a Problem,
    engine: &'a mut dyn StepEngine,
    terms: LoopTerms,
    x: DVector<f64>,
    u_prev: DVector<f64>,
    k: u64,
    steps: u64,
}

impl<'a> ClosedLoop<'a> {
    /// The loop of `steps` steps from `simulation.x0`, `simulation.u_prev`.
    pub fn new(problem: &'a Problem, steps: usize, engine: &'a mut dyn StepEngine) -> Self {
        ClosedLoop {
            problem,
            engine,
            terms: LoopTerms::new(problem),
            x: problem.simulation.x0.clone(),
            u_prev: problem.simulation.u_prev.clone(),
            k: 0,
            steps: steps as u64,
        }
    }
}

impl Iterator for ClosedLoop<'_> {
    type Item = TraceRow;

    fn next(&mut self) -> Option<TraceRow> {
        if self.k >= self.steps {
            return None;
        }
        let (problem, k) = (self.problem, self.k);
        let m = problem.nu();
        let dt = problem.dt.unwrap_or(1.0);
        let sim = &problem.simulation;
        let loop_terms = &self.terms;
        let window = problem.reference_window(k);
        let v = problem.measured_at(k);
        if loop_terms.nv > 0 {
            self.engine.set_measured(&v);
        }
        let w_y = StepDisturbance::at_step(&sim.output_disturbance, k, problem.ny());
        let (mut u, mut status, iterations) = if loop_terms.estimator {
            // D = 0 with an estimator: y(k) is known before u(k).
            let y = loop_terms.output(problem, &self.x, None, &v, &w_y);
            self.engine.step(&y, &self.u_prev, &window)
        } else {
            self.engine.step(&self.x, &self.u_prev, &window)
        };
        if u.len() != m {
            u = self.u_prev.clone();
            status = STATUS_BAD_ENGINE_OUTPUT;
        }
        let y = loop_terms.output(problem, &self.x, Some(&u), &v, &w_y);
        let estimate = if loop_terms.estimator {
            self.engine.estimate()
        } else {
            None
        };
        let row = TraceRow {
            k,
            t: k as f64 * dt,
            x: self.x.clone(),
            u: u.clone(),
            y,
            r: problem.reference_at(k),
            v: v.clone(),
            estimate,
            status,
            iterations,
        };
        let w_u = StepDisturbance::at_step(&sim.input_disturbance, k, m);
        self.x = loop_terms.plant(problem, &self.x, &u, &w_u, &v);
        self.u_prev = u;
        self.k += 1;
        Some(row)
    }

    fn size_hint(&self) -> (usize, Option<usize>) {
        // The lower bound is what `collect` reserves up front: kept small, so that a
        // huge step count grows the vector as rows arrive instead of failing at once.
        let left = usize::try_from(self.steps - self.k).unwrap_or(usize::MAX);
        (left.min(1 << 16), Some(left))
    }
}

/// Which REFERENCE §5 terms the loop of a problem has.
struct LoopTerms {
    estimator: bool,
    nv: usize,
    output_disturbance: bool,
    input_disturbance: bool,
    bv: DMatrix<f64>,
    dv: DMatrix<f64>,
}

impl LoopTerms {
    fn new(problem: &Problem) -> Self {
        LoopTerms {
            estimator: problem.estimator.is_some(),
            nv: problem.nv(),
            output_disturbance: problem.simulation.output_disturbance.is_some(),
            input_disturbance: problem.simulation.input_disturbance.is_some(),
            bv: problem.bv(),
            dv: problem.dv(),
        }
    }

    /// y = C x (+ D u when `u` is given) (+ Dv v) (+ w_y).
    fn output(
        &self,
        problem: &Problem,
        x: &DVector<f64>,
        u: Option<&DVector<f64>>,
        v: &DVector<f64>,
        w_y: &DVector<f64>,
    ) -> DVector<f64> {
        let mut y = match u {
            Some(u) => &problem.c * x + &problem.d * u,
            None => &problem.c * x,
        };
        if self.nv > 0 {
            y += &self.dv * v;
        }
        if self.output_disturbance {
            y += w_y;
        }
        y
    }

    /// x_p+ = A_p x + B_p (u (+ w_u)) (+ Bv v).
    fn plant(
        &self,
        problem: &Problem,
        x: &DVector<f64>,
        u: &DVector<f64>,
        w_u: &DVector<f64>,
        v: &DVector<f64>,
    ) -> DVector<f64> {
        let sim = &problem.simulation;
        let mut next = if self.input_disturbance {
            &sim.plant_a * x + &sim.plant_b * (u + w_u)
        } else {
            &sim.plant_a * x + &sim.plant_b * u
        };
        if self.nv > 0 {
            next += &self.bv * v;
        }
        next
    }
}

/// The CSV header of REFERENCE §3 and §5:
/// `k,t,x..,u..,y..,r..[,v..][,xhat..,dhat..],status,iterations`.
pub fn csv_header(problem: &Problem) -> Vec<String> {
    let (n, m, p) = (problem.nx(), problem.nu(), problem.ny());
    let mut header = vec!["k".to_string(), "t".to_string()];
    header.extend((0..n).map(|i| format!("x{i}")));
    header.extend((0..m).map(|i| format!("u{i}")));
    header.extend((0..p).map(|i| format!("y{i}")));
    header.extend((0..p).map(|i| format!("r{i}")));
    header.extend((0..problem.nv()).map(|i| format!("v{i}")));
    if problem.estimator.is_some() {
        header.extend((0..n).map(|i| format!("xhat{i}")));
        header.extend((0..problem.nd()).map(|i| format!("dhat{i}")));
    }
    header.push("status".into());
    header.push("iterations".into());
    header
}

/// Writes the trace as CSV with the header of [`csv_header`] (REFERENCE §3, §5): after the
/// r columns `v0..` with measured disturbances, then `xhat0..,dhat0..` with an
/// estimator (an engine that reported no estimate gives NaN there). Floats as
/// [`csv_float`] prints them.
pub fn write_csv(problem: &Problem, trace: &Trace, w: &mut impl Write) -> std::io::Result<()> {
    write_csv_header(problem, w)?;
    for row in &trace.rows {
        write_csv_row(problem, row, w)?;
    }
    Ok(())
}

/// The header line of [`write_csv`].
pub fn write_csv_header(problem: &Problem, w: &mut (impl Write + ?Sized)) -> std::io::Result<()> {
    writeln!(w, "{}", csv_header(problem).join(","))
}

/// One row of [`write_csv`], for writers that stream the loop.
pub fn write_csv_row(
    problem: &Problem,
    row: &TraceRow,
    w: &mut (impl Write + ?Sized),
) -> std::io::Result<()> {
    let n_est = if problem.estimator.is_some() {
        problem.nx() + problem.nd()
    } else {
        0
    };
    let mut line = String::new();
    line.push_str(&row.k.to_string());
    line.push(',');
    line.push_str(&csv_float(row.t));
    let est = match &row.estimate {
        Some(e) if e.len() == n_est => Some(e),
        _ => None,
    };
    let nan = std::iter::repeat_n(f64::NAN, if est.is_some() { 0 } else { n_est });
    for v in row
        .x
        .iter()
        .chain(row.u.iter())
        .chain(row.y.iter())
        .chain(row.r.iter())
        .chain(row.v.iter())
        .copied()
        .chain(est.into_iter().flat_map(|e| e.iter().copied()))
        .chain(nan)
    {
        line.push(',');
        line.push_str(&csv_float(v));
    }
    line.push(',');
    line.push_str(&row.status.to_string());
    line.push(',');
    line.push_str(&row.iterations.to_string());
    writeln!(w, "{line}")
}

/// Smallest decimal exponent printed in plain decimal notation by [`csv_float`].
pub const CSV_PLAIN_MIN_EXP: i32 = -30;
/// Largest decimal exponent printed in plain decimal notation by [`csv_float`].
pub const CSV_PLAIN_MAX_EXP: i32 = 15;

/// A CSV number: the shortest digits that parse back to the same bits (Rust's
/// shortest round-trip digits), in plain decimal notation for magnitudes from 1e-30
/// up to below 1e16 (`0.1`, `-0.0000001`, `12345.678`: what earlier versions printed,
/// so reviewed CSVs keep their text), in exponent notation outside that range (`5e-324`,
/// `1e300`, `-2.5e-31`, `1.2345e16`) where plain decimal would spell out hundreds of
/// zeros. A field is therefore at most 49 characters long. Zero prints as `0` or `-0`,
/// non-finite values as `NaN`, `inf`, `-inf`.
pub fn csv_float(v: f64) -> String {
    if v == 0.0 || !v.is_finite() {
        return v.to_string();
    }
    let e = format!("{v:e}");
    let exp: i32 = e
        .rsplit_once('e')
        .and_then(|(_, x)| x.parse().ok())
        .unwrap_or(0);
    if (CSV_PLAIN_MIN_EXP..=CSV_PLAIN_MAX_EXP).contains(&exp) {
        v.to_string()
    } else {
        e
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::engine::ReferenceEngine;
    use crate::qp::testutil::*;

    /// A fixed linear law, to test the loop itself.
    struct Gain(f64);
    impl StepEngine for Gain {
        fn step(
            &mut self,
            x: &DVector<f64>,
            _u_prev: &DVector<f64>,
            _window: &DVector<f64>,
        ) -> (DVector<f64>, i32, u32) {
            (DVector::from_element(1, self.0 * x[0]), 0, 3)
        }
    }

    #[test]
    fn loop_semantics() {
        let mut pb = double_integrator(3);
        pb.simulation.x0 = DVector::from_column_slice(&[1.0, 0.0]);
        pb.d = DMatrix::from_element(1, 1, 2.0);
        set_trajectory(&mut pb, &[&[0.0], &[1.0]], 2, true);
        let tr = simulate(&pb, 4, &mut Gain(-0.5));
        assert_eq!(tr.rows.len(), 4);
        let r0 = &tr.rows[0];
        assert_eq!(
            (r0.k, r0.t, r0.u[0], r0.y[0], r0.iterations),
            (0, 0.0, -0.5, 0.0, 3)
        );
        // x(1) = A x0 + B u0 = (1 - 0.25, -0.5).
        assert_eq!(tr.rows[1].x.as_slice(), &[0.75, -0.5]);
        assert_eq!(tr.rows[1].t, 0.1);
        assert_eq!(tr.rows[2].r[0], 1.0);
        assert_eq!(tr.rows[1].r[0], 0.0);
    }

    #[test]
    fn csv_numbers_are_short_and_exact() {
        for (v, want) in [
            (5e-324, "5e-324"),
            (-5e-324, "-5e-324"),
            (1e300, "1e300"),
            (1.7976931348623157e308, "1.7976931348623157e308"),
            (-2.5e-31, "-2.5e-31"),
            (1e16, "1e16"),
            (1.2345e16, "1.2345e16"),
            (9999999999999998.0, "9999999999999998"),
            (1e-30, "0.000000000000000000000000000001"),
            (-1e-7, "-0.0000001"),
            (0.1, "0.1"),
            (123.456, "123.456"),
            (0.0, "0"),
            (-0.0, "-0"),
            (f64::NAN, "NaN"),
            (f64::INFINITY, "inf"),
            (f64::NEG_INFINITY, "-inf"),
        ] {
            assert_eq!(csv_float(v), want);
        }
        // Every field round-trips and is at most 49 characters long.
        let mut x = 5e-324f64;
        while x.is_finite() {
            for v in [x, -x, x * 1.2345678901234567, x / 3.0] {
                let t = csv_float(v);
                assert!(t.len() <= 49, "{t}");
                assert_eq!(
                    t.parse::<f64>().expect("parses").to_bits(),
                    v.to_bits(),
                    "{t}"
                );
            }
            x *= 7.3;
        }
    }

    #[test]
    fn the_loop_streams_row_by_row() {
        // A step count far beyond memory: nothing is reserved up front, and the first
        // rows come at once.
        let pb = double_integrator(3);
        let mut eng = Gain(-0.5);
        let mut rows = ClosedLoop::new(&pb, usize::MAX, &mut eng);
        assert_eq!(rows.size_hint().0, 1 << 16);
        let first: Vec<TraceRow> = rows.by_ref().take(3).collect();
        assert_eq!(first.len(), 3);
        let mut eng2 = Gain(-0.5);
        assert_eq!(simulate(&pb, 3, &mut eng2).rows, first);
    }

    #[test]
    fn csv_header_and_round_trip() {
        let mut pb = double_integrator(4);
        pb.simulation.x0 = DVector::from_column_slice(&[0.1, -1e-7]);
        let mut eng = ReferenceEngine::from_problem(&pb).expect("engine");
        let tr = simulate(&pb, 5, &mut eng);
        let mut buf = Vec::new();
        write_csv(&pb, &tr, &mut buf).expect("write");
        let text = String::from_utf8(buf).expect("utf8");
        let mut lines = text.lines();
        assert_eq!(lines.next(), Some("k,t,x0,x1,u0,y0,r0,status,iterations"));
        let first: Vec<&str> = lines.next().expect("row").split(',').collect();
        assert_eq!(&first[..4], &["0", "0", "0.1", "-0.0000001"]);
        for (line, row) in text.lines().skip(1).zip(tr.rows.iter()) {
            let f: Vec<&str> = line.split(',').collect();
            assert_eq!(f.len(), 9);
            let vals: Vec<f64> = f[1..7].iter().map(|s| s.parse().expect("float")).collect();
            let want = [row.t, row.x[0], row.x[1], row.u[0], row.y[0], row.r[0]];
            for (a, b) in vals.iter().zip(want.iter()) {
                assert_eq!(a.to_bits(), b.to_bits());
            }
            assert_eq!(f[7], row.status.to_string());
        }
    }
}
