//! The QP routine on random θ (feasible and infeasible, NaN, ±Inf, huge values): the
//! baked kernel must never panic and must always return a finite input inside the
//! input bounds.
#![no_main]
use std::sync::OnceLock;

use libfuzzer_sys::fuzz_target;
use mpc_codegen::engine::baked::BakedEngine;
use mpc_codegen::pipeline::Compiled;
use mpc_codegen::sim::StepEngine;
use nalgebra::DVector;

const EXAMPLES: &[&str] = &[
    include_str!("../../examples/speed_tracking.yaml"),
    include_str!("../../examples/double_integrator.yaml"),
    include_str!("../../examples/dc_motor.yaml"),
    include_str!("../../examples/inverted_pendulum.yaml"),
];

fn engines() -> &'static Vec<(Compiled, BakedEngine)> {
    static E: OnceLock<Vec<(Compiled, BakedEngine)>> = OnceLock::new();
    E.get_or_init(|| {
        EXAMPLES
            .iter()
            .map(|s| {
                let c = mpc_codegen::pipeline::compile_bytes(s.as_bytes()).expect("example");
                let b = mpc_codegen::bake::bake(&c.qp, &c.problem).expect("bake");
                (c, BakedEngine::new(&b))
            })
            .collect()
    })
}

fuzz_target!(|data: &[u8]| {
    if data.len() < 2 {
        return;
    }
    let (c, e) = &engines()[data[0] as usize % EXAMPLES.len()];
    let mut e = e.clone();
    e.set_cold(data[1] & 1 == 1);
    let vals: Vec<f64> = data[2..]
        .chunks(8)
        .map(|ch| {
            let mut b = [0u8; 8];
            b[..ch.len()].copy_from_slice(ch);
            let v = f64::from_le_bytes(b);
            // Half the time keep values in a physical range, so that feasible and
            // infeasible problems are both reached, not only non-finite input.
            if data[1] & 2 == 2 && v.is_finite() { v % 50.0 } else { v }
        })
        .collect();
    let get = |i: usize| vals.get(i).copied().unwrap_or(0.0);
    let (n, m) = (c.qp.n, c.qp.m);
    let x = DVector::from_fn(n, |i, _| get(i));
    let up = DVector::from_fn(m, |i, _| get(n + i));
    let w = DVector::from_fn(c.qp.ntheta - n - m, |i, _| get(n + m + i));
    for _ in 0..2 {
        let (u, _, _) = e.step(&x, &up, &w);
        assert_eq!(u.len(), m);
        for i in 0..m {
            assert!(u[i].is_finite(), "non-finite input");
            assert!(u[i] >= c.qp.u_min[i] && u[i] <= c.qp.u_max[i], "input out of bounds");
        }
    }
});
