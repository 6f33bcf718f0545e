//! Property tests in the normal suite (issue #7, part 4): the spec front end never
//! panics on arbitrary bytes or on mutated valid specs, and the baked kernel never
//! panics and always returns finite, bounded inputs on arbitrary θ (NaN, ±Inf, huge).
//! The long-running counterparts are the cargo-fuzz targets in `fuzz/`.

use mpc_codegen::bake::bake;
use mpc_codegen::engine::baked::BakedEngine;
use mpc_codegen::pipeline;
use mpc_codegen::sim::StepEngine;
use mpc_codegen::spec;
use nalgebra::DVector;
use proptest::prelude::*;

const EXAMPLES: &[&str] = &[
    include_str!("../../examples/speed_tracking.yaml"),
    include_str!("../../examples/double_integrator.yaml"),
    include_str!("../../examples/dc_motor.yaml"),
    include_str!("../../examples/inverted_pendulum.yaml"),
    include_str!("../../examples/mass_spring.yaml"),
];

/// Byte-level mutations of a valid spec: overwrite, insert, delete, splice digits.
fn mutate(base: &[u8], ops: &[(u8, usize, u8)]) -> Vec<u8> {
    let mut v = base.to_vec();
    for &(op, pos, byte) in ops {
        if v.is_empty() {
            v.push(byte);
            continue;
        }
        let i = pos % v.len();
        match op % 5 {
            0 => v[i] = byte,
            1 => v.insert(i, byte),
            2 => {
                v.remove(i);
            }
            3 => {
                let s: &[u8] = match byte % 6 {
                    0 => b"1e308",
                    1 => b".nan",
                    2 => b"-.inf",
                    3 => b"[[",
                    4 => b"&a *a",
                    _ => b"99999999",
                };
                for (k, b) in s.iter().enumerate() {
                    v.insert((i + k).min(v.len()), *b);
                }
            }
            _ => {
                let j = (i + byte as usize) % v.len();
                v.swap(i, j);
            }
        }
    }
    v
}

proptest! {
    #![proptest_config(ProptestConfig { cases: 256, ..ProptestConfig::default() })]

    #[test]
    fn load_bytes_never_panics_on_arbitrary_bytes(bytes in proptest::collection::vec(any::<u8>(), 0..512)) {
        let _ = spec::load_bytes(&bytes);
    }

    #[test]
    fn load_bytes_never_panics_on_mutated_specs(
        which in 0usize..EXAMPLES.len(),
        ops in proptest::collection::vec((any::<u8>(), any::<usize>(), any::<u8>()), 1..8),
    ) {
        let bytes = mutate(EXAMPLES[which].as_bytes(), &ops);
        // The whole pipeline up to the QP: a spec that loads also compiles or errors.
        let _ = pipeline::compile_bytes(&bytes);
    }
}

fn special(sel: u8, v: f64) -> f64 {
    match sel % 8 {
        0 => f64::NAN,
        1 => f64::INFINITY,
        2 => f64::NEG_INFINITY,
        3 => 1e300 * v.signum(),
        4 => f64::MAX,
        5 => f64::MIN_POSITIVE,
        _ => v,
    }
}

proptest! {
    #![proptest_config(ProptestConfig { cases: 128, ..ProptestConfig::default() })]

    #[test]
    fn kernel_returns_finite_bounded_inputs_on_any_theta(
        which in 0usize..EXAMPLES.len(),
        vals in proptest::collection::vec((any::<u8>(), -1e3f64..1e3), 64),
        specials in any::<bool>(),
    ) {
        let c = pipeline::compile_bytes(EXAMPLES[which].as_bytes()).expect("example compiles");
        let baked = bake(&c.qp, &c.problem).expect("bake");
        let mut e = BakedEngine::new(&baked);
        let (n, m) = (c.qp.n, c.qp.m);
        let nw = c.qp.ntheta - n - m;
        let pick = |i: usize| {
            let (s, v) = vals[i % vals.len()];
            if specials { special(s, v) } else { v }
        };
        let x = DVector::from_fn(n, |i, _| pick(i));
        let up = DVector::from_fn(m, |i, _| pick(n + i));
        let w = DVector::from_fn(nw, |i, _| pick(n + m + i));
        for _ in 0..2 {
            let (u, s, _) = e.step(&x, &up, &w);
            prop_assert_eq!(u.len(), m);
            for i in 0..m {
                prop_assert!(u[i].is_finite(), "status {}: u = {}", s, u);
                prop_assert!(u[i] >= c.qp.u_min[i] && u[i] <= c.qp.u_max[i]);
            }
            if x.iter().chain(up.iter()).chain(w.iter()).any(|v| !v.is_finite()) {
                prop_assert_eq!(s, -2);
            }
        }
        // And the solve entry point on θ of the wrong length or with garbage.
        let theta = DVector::from_fn(c.qp.ntheta, |i, _| pick(i));
        let sol = e.solve(&theta);
        prop_assert!(sol.z.iter().all(|v| v.is_finite()) || sol.status < 0);
        let short = DVector::from_element(c.qp.ntheta.saturating_sub(1), 0.0);
        prop_assert!(e.solve(&short).status < 0);
    }
}
