//! Golden closed loops: for every example, the reference engine's CSV is compared
//! with `tests/golden/<name>.csv`, produced by this code and reviewed (plots looked
//! at). Run with `UPDATE_GOLDEN=1` to rewrite them after a reviewed change.
//!
//! Tolerance: every number within 1e-7 relative (|a - b| <= 1e-7 max(1, |b|)). The
//! reference engine polishes Clarabel's answer to the exact active-set solution, so
//! runs agree far more closely (~1e-12); 1e-7 leaves room for another machine's
//! floating-point rounding while catching any change in the problem solved.
//!
//! Along each loop no hard constraint may be violated by more than 1e-7 (u and du at
//! every step, x and y at steps >= 1 when the plant is the model).

use std::path::Path;

const GOLDEN_RTOL: f64 = 1e-7;
const CONSTRAINT_TOL: f64 = 1e-7;

use crate::common;
use common::examples;

fn parse(text: &str) -> (Vec<String>, Vec<Vec<f64>>) {
    let mut lines = text.lines();
    let header: Vec<String> = lines
        .next()
        .unwrap_or("")
        .split(',')
        .map(str::to_owned)
        .collect();
    let rows = lines
        .map(|l| {
            l.split(',')
                .map(|f| f.parse::<f64>().expect("a number"))
                .collect()
        })
        .collect();
    (header, rows)
}

#[test]
fn reference_closed_loops_match_golden_csv_and_respect_constraints() {
    let golden_dir = Path::new(env!("CARGO_MANIFEST_DIR")).join("../tests/golden");
    let update = std::env::var_os("UPDATE_GOLDEN").is_some();
    let mut failures = Vec::new();
    for spec in examples() {
        let compiled = mpc_codegen::pipeline::compile_file(&spec).expect("example compiles");
        let problem = &compiled.problem;
        let mut engine = mpc_codegen::engine::reference::ReferenceEngine::controller(
            compiled.qp.clone(),
            &compiled.problem,
        )
        .expect("engine");
        let trace = mpc_codegen::sim::simulate(problem, problem.simulation.steps, &mut engine);
        let mut csv = Vec::new();
        mpc_codegen::sim::write_csv(problem, &trace, &mut csv).expect("csv");
        let csv = String::from_utf8(csv).expect("utf-8");
        let path = golden_dir.join(format!("{}.csv", problem.name));
        if update {
            std::fs::write(&path, &csv).expect("write golden");
        }
        let Ok(want) = std::fs::read_to_string(&path) else {
            failures.push(format!(
                "{}: no golden file (run with UPDATE_GOLDEN=1)",
                path.display()
            ));
            continue;
        };
        let (h1, got) = parse(&csv);
        let (h2, exp) = parse(&want);
        if h1 != h2 || got.len() != exp.len() {
            failures.push(format!("{}: header or row count differs", problem.name));
            continue;
        }
        'rows: for (k, (a, b)) in got.iter().zip(&exp).enumerate() {
            for (j, (x, y)) in a.iter().zip(b).enumerate() {
                if (x - y).abs() > GOLDEN_RTOL * y.abs().max(1.0) {
                    failures.push(format!(
                        "{}: row {k} column {}: {x} vs golden {y}",
                        problem.name, h1[j]
                    ));
                    break 'rows;
                }
            }
        }
        // Constraints along the loop.
        let c = &problem.constraints;
        let model_is_plant =
            problem.simulation.plant_a == problem.a && problem.simulation.plant_b == problem.b;
        let mut u_prev = problem.simulation.u_prev.clone();
        for row in &trace.rows {
            assert_eq!(
                row.status, 0,
                "{}: step {} status {}",
                problem.name, row.k, row.status
            );
            let over = |v: f64, lo: f64, hi: f64| {
                v < lo - CONSTRAINT_TOL * lo.abs().max(1.0)
                    || v > hi + CONSTRAINT_TOL * hi.abs().max(1.0)
            };
            if let Some(b) = &c.u {
                for i in 0..row.u.len() {
                    assert!(
                        !over(row.u[i], b.min[i], b.max[i]),
                        "{}: u bound at step {}",
                        problem.name,
                        row.k
                    );
                }
            }
            if let Some(b) = &c.du {
                for i in 0..row.u.len() {
                    assert!(
                        !over(row.u[i] - u_prev[i], b.min[i], b.max[i]),
                        "{}: du bound at step {}",
                        problem.name,
                        row.k
                    );
                }
            }
            if model_is_plant && row.k >= 1 {
                if let Some(b) = &c.x {
                    for i in 0..row.x.len() {
                        assert!(
                            !over(row.x[i], b.min[i], b.max[i]),
                            "{}: x bound at step {}",
                            problem.name,
                            row.k
                        );
                    }
                }
                if let Some(b) = &c.y {
                    for i in 0..row.y.len() {
                        assert!(
                            !over(row.y[i], b.min[i], b.max[i]),
                            "{}: y bound at step {}",
                            problem.name,
                            row.k
                        );
                    }
                }
            }
            u_prev = row.u.clone();
        }
    }
    assert!(failures.is_empty(), "{}", failures.join("\n"));
}
