//! The closed loop of SPEC §3 `simulate` and its CSV output.

use std::io::Write;

use nalgebra::DVector;

use crate::problem::Problem;
use crate::trace::{Trace, TraceRow};

/// One controller step: anything that maps (x(k), u(k-1), r(k..k+N)) to an input.
pub trait StepEngine {
    /// Returns (u(k), status, iterations) for the state `x`, the last applied input
    /// `u_prev` and the stacked reference window (length p (N + 1)). The status follows
    /// SPEC §4: 0 solved, > 0 usable not optimal, < 0 error.
    fn step(
        &mut self,
        x: &DVector<f64>,
        u_prev: &DVector<f64>,
        window: &DVector<f64>,
    ) -> (DVector<f64>, i32, u32);
}

/// Status recorded when an engine returns an input of the wrong length; the previous
/// input is applied instead.
pub const STATUS_BAD_ENGINE_OUTPUT: i32 = -4;

/// Runs `steps` steps of the closed loop: x(0) = `simulation.x0`, u(-1) =
/// `simulation.u_prev`; at each k the engine sees x(k), u(k-1) and
/// `reference_window(k)`, the row records x(k), u(k), y(k) = C x(k) + D u(k), r(k),
/// t = k dt (dt = 1 without one), and the plant moves x(k+1) = A_p x(k) + B_p u(k).
pub fn simulate(problem: &Problem, steps: usize, engine: &mut dyn StepEngine) -> Trace {
    let m = problem.nu();
    let dt = problem.dt.unwrap_or(1.0);
    let mut x = problem.simulation.x0.clone();
    let mut u_prev = problem.simulation.u_prev.clone();
    let mut rows = Vec::with_capacity(steps);
    for k in 0..steps as u64 {
        let window = problem.reference_window(k);
        let (mut u, mut status, iterations) = engine.step(&x, &u_prev, &window);
        if u.len() != m {
            u = u_prev.clone();
            status = STATUS_BAD_ENGINE_OUTPUT;
        }
        let y = &problem.c * &x + &problem.d * &u;
        rows.push(TraceRow {
            k,
            t: k as f64 * dt,
            x: x.clone(),
            u: u.clone(),
            y,
            r: problem.reference_at(k),
            status,
            iterations,
        });
        x = &problem.simulation.plant_a * &x + &problem.simulation.plant_b * &u;
        u_prev = u;
    }
    Trace { rows }
}

/// Writes the trace as CSV with the header
/// `k,t,x0..x{n-1},u0..u{m-1},y0..y{p-1},r0..r{p-1},status,iterations`.
///
/// Floats use Rust's `{}` Display for f64: the shortest digits that parse back to the
/// same bits, never in exponent form (1e-7 prints as `0.0000001`, negative zero as
/// `-0`, non-finite values as `NaN`, `inf`, `-inf`).
pub fn write_csv(problem: &Problem, trace: &Trace, w: &mut impl Write) -> std::io::Result<()> {
    let (n, m, p) = (problem.nx(), problem.nu(), problem.ny());
    let mut header = vec!["k".to_string(), "t".to_string()];
    header.extend((0..n).map(|i| format!("x{i}")));
    header.extend((0..m).map(|i| format!("u{i}")));
    header.extend((0..p).map(|i| format!("y{i}")));
    header.extend((0..p).map(|i| format!("r{i}")));
    header.push("status".into());
    header.push("iterations".into());
    writeln!(w, "{}", header.join(","))?;
    for row in &trace.rows {
        let mut line = String::new();
        line.push_str(&row.k.to_string());
        line.push(',');
        line.push_str(&row.t.to_string());
        for v in row
            .x
            .iter()
            .chain(row.u.iter())
            .chain(row.y.iter())
            .chain(row.r.iter())
        {
            line.push(',');
            line.push_str(&v.to_string());
        }
        line.push(',');
        line.push_str(&row.status.to_string());
        line.push(',');
        line.push_str(&row.iterations.to_string());
        writeln!(w, "{line}")?;
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::engine::ReferenceEngine;
    use crate::qp::testutil::*;
    use nalgebra::DMatrix;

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
