//! The speed-tracking controller of `examples/speed_tracking.yaml`, embedded with
//! `mpc!` and run in closed loop against its own model. Prints one line per second
//! of simulated time and the CSV of the whole run with `--csv`.

mpc_macros::mpc!("../speed_tracking.yaml");

use speed_tracking::{Controller, NU, NX, NY, Real, WINDOW};

/// One closed-loop row: (k, x, u, status).
pub type Row = (u64, [Real; NX], [Real; NU], i32);

/// Run `steps` steps from x = 0, u(-1) = 0 with the model as the plant.
pub fn closed_loop(steps: u64) -> Vec<Row> {
    let mut c = Controller::new();
    let mut x = [0.0; NX];
    let mut r = [0.0; WINDOW];
    let mut rows = Vec::new();
    for k in 0..steps {
        speed_tracking::reference(k, &mut r);
        let (u, status) = c.step(&x, &r);
        rows.push((k, x, u, status));
        let mut next = [0.0; NX];
        for (i, xi) in next.iter_mut().enumerate() {
            let a = &speed_tracking::MODEL_A[i * NX..(i + 1) * NX];
            let b = &speed_tracking::MODEL_B[i * NU..(i + 1) * NU];
            *xi = a.iter().zip(&x).map(|(p, q)| p * q).sum::<Real>()
                + b.iter().zip(&u).map(|(p, q)| p * q).sum::<Real>();
        }
        x = next;
    }
    rows
}

fn main() {
    let csv = std::env::args().any(|a| a == "--csv");
    let rows = closed_loop(600);
    let mut r = [0.0; WINDOW];
    for (k, x, u, status) in &rows {
        speed_tracking::reference(*k, &mut r);
        let y: Real = (0..NX).map(|j| speed_tracking::MODEL_C[j] * x[j]).sum();
        if csv {
            println!("{k},{},{},{},{},{status}", x[0], x[1], u[0], r[0]);
        } else if k % 10 == 0 {
            println!(
                "t = {:5.1} s  speed {y:7.3} m/s  setpoint {:5.1}  force {:7.3} kN  status {status}",
                *k as f64 * 0.1,
                r[0],
                u[0]
            );
        }
    }
    let _ = NY;
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The macro-built controller reproduces the reference engine's golden closed loop.
    #[test]
    fn matches_the_golden_reference_loop() {
        let golden = std::fs::read_to_string(concat!(
            env!("CARGO_MANIFEST_DIR"),
            "/../../tests/golden/speed_tracking.csv"
        ))
        .expect("golden CSV");
        let rows = closed_loop(600);
        let mut worst: f64 = 0.0;
        for (line, (_, x, u, status)) in golden.lines().skip(1).zip(&rows) {
            let v: Vec<f64> = line
                .split(',')
                .map(|f| f.parse().expect("number"))
                .collect();
            assert_eq!(*status, 0);
            for (got, want) in [x[0], x[1], u[0]].iter().zip([v[2], v[3], v[4]]) {
                worst = worst.max((got - want).abs() / want.abs().max(1.0));
            }
        }
        assert!(worst < 1e-6, "largest relative difference {worst:e}");
    }

    #[test]
    fn tracks_the_last_setpoint_within_the_bounds() {
        let rows = closed_loop(600);
        for (_, _, u, _) in &rows {
            assert!((-3.0..=2.0).contains(&u[0]));
        }
        let (_, x, _, _) = rows.last().expect("rows");
        assert!(
            x[0].abs() < 1e-3,
            "the profile ends at 0 m/s, speed {}",
            x[0]
        );
    }
}
