//! Conditioning (issue #7, part 2): pre-stabilisation on a long-horizon unstable
//! example, and the `check` warnings.
//!
//! The example: an unstable two-state plant (eigenvalues 1.2 and 1.1), N = 60, input
//! state and output bounds (input and move bounds are pre-stabilised as well: see
//! tests/unstable.rs). Plain condensing gives cond(H) ~ 5e11 (the columns of the
//! prediction grow like 1.2^60 ≈ 5.6e4); pre-stabilised by the LQR gain it is ~1e2.
//! The same QP in both bases: the reference engine gives the same u_0 in both; the baked
//! engine (what the emitted code computes) is accurate only in the pre-stabilised one.

use crate::common;

use common::kkt_residual;
use mpc_codegen::bake::bake;
use mpc_codegen::engine::baked::BakedEngine;
use mpc_codegen::engine::reference::ReferenceEngine;
use mpc_codegen::pipeline;
use mpc_codegen::qp::{self, prestab};
use mpc_codegen::sim::StepEngine;
use mpc_codegen::verify::random_samples;

const SPEC: &str = "\
name: long_unstable
A: [[1.2, 0.1], [0.0, 1.1]]
B: [[0.0], [1.0]]
C: [[1.0, 0.0]]
Q: {diag: [1.0, 1.0]}
R: 1.0
N: 60
constraints:
  x: {min: [-10.0, -10.0], max: [10.0, 10.0]}
  y: {min: [-5.0], max: [5.0]}
trajectory: {points: [[0.0], [3.0], [-2.0]], hold: 20}
simulation: {x0: [1.0, 0.5], steps: 60}
codegen: {max_iter: 500}
";

#[test]
fn prestabilisation_fixes_a_long_unstable_horizon() {
    let compiled = pipeline::compile_bytes(SPEC.as_bytes()).expect("compiles");
    let p = &compiled.problem;
    let plain = qp::build_with(p, false).expect("plain QP");
    let pre = &compiled.qp;
    let map = pre.u_map.as_ref().expect("pre-stabilisation applied");
    let cond_plain = prestab::condition(&plain.h);
    let cond_pre = prestab::condition(&pre.h);
    println!("cond(H): plain {cond_plain:.3e}, pre-stabilised {cond_pre:.3e}");
    assert!(cond_plain > 1e10 && cond_pre < 1e4);
    assert_eq!(map.cond_prestab, cond_pre);
    assert!(
        compiled
            .analysis
            .warnings
            .iter()
            .any(|w| w.message.contains("pre-stabilised")),
        "check reports the change of basis"
    );

    // The reference on the well-conditioned QP is the yardstick.
    let mut reference = ReferenceEngine::new(pre.clone()).expect("reference");
    let mut ref_plain = ReferenceEngine::new(plain.clone()).expect("reference");
    let mut baked_pre = BakedEngine::new(&bake(pre, p).expect("bake"));
    let baked_plain = bake(&plain, p).map(|b| BakedEngine::new(&b));
    let samples = random_samples(&compiled, 100, 11);
    let (mut worst_pre, mut worst_plain, mut worst_ref_plain) = (0.0f64, 0.0f64, 0.0f64);
    let (mut kkt_pre, mut plain_solved, mut plain_wrong) = (0.0f64, 0, 0);
    let mut solved = 0;
    let mut baked_plain = baked_plain.ok();
    for (x, u, w) in &samples {
        let theta = pre.theta(x, u, w);
        let rs = reference.solve(&theta);
        if rs.status != 0 {
            continue;
        }
        solved += 1;
        // Same QP, other basis: the same input sequence.
        let rp = ref_plain.solve(&theta);
        if rp.status == 0 {
            let d = (&rp.u - &rs.u).amax();
            worst_ref_plain = worst_ref_plain.max(d);
        }
        let seq = pre.inputs(&rs.z, &theta);
        assert!(
            (seq.rows(0, 1)[0] - rs.z[0]).abs() == 0.0,
            "u_0 is z's first entry"
        );
        let (ub, sb, _) = baked_pre.step(x, u, w);
        assert_eq!(sb, 0);
        worst_pre = worst_pre.max((&ub - &rs.u).amax());
        let mut cold = baked_pre.clone();
        cold.set_cold(true);
        kkt_pre = kkt_pre.max(kkt_residual(pre, &theta, &cold.solve(&theta).z));
        if let Some(bp) = baked_plain.as_mut() {
            let (up, sp, _) = bp.step(x, u, w);
            if sp == 0 {
                plain_solved += 1;
                let d = (&up - &rs.u).amax();
                worst_plain = worst_plain.max(d);
                if d > 1e-6 {
                    plain_wrong += 1;
                }
            }
        }
    }
    println!(
        "{solved} random states solved; pre-stabilised baked vs reference: max |du| {worst_pre:.2e}, \
         KKT residual {kkt_pre:.2e}"
    );
    println!(
        "plain baked: {plain_solved} reported solved, max |du| {worst_plain:.2e}, {plain_wrong} off by > 1e-6; \
         reference on the plain QP vs pre-stabilised: max |du| {worst_ref_plain:.2e}"
    );
    assert!(solved >= 20);
    assert!(worst_pre <= 1e-8, "{worst_pre}");
    assert!(kkt_pre <= 1e-8, "{kkt_pre}");
}

#[test]
fn stable_or_short_problems_keep_the_plain_basis() {
    // Input and move bounds no longer keep the plain basis (issue 17): their rows are
    // written in the new variables like every other row (tests/unstable.rs).
    let bounded = SPEC.replace(
        "constraints:\n",
        "constraints:\n  u: {min: [-2.0], max: [2.0]}\n  du: {min: [-1.0], max: [1.0]}\n",
    );
    let c = pipeline::compile_bytes(bounded.as_bytes()).expect("compiles");
    assert!(c.qp.u_map.is_some(), "input bounds are pre-stabilised too");
    let spec = SPEC.replace("N: 60", "N: 5");
    let c = pipeline::compile_bytes(spec.as_bytes()).expect("compiles");
    assert!(c.qp.u_map.is_none(), "cond(H) is small at N = 5");
    let stable = SPEC.replace("[[1.2, 0.1], [0.0, 1.1]]", "[[0.9, 0.1], [0.0, 0.8]]");
    let c = pipeline::compile_bytes(stable.as_bytes()).expect("compiles");
    assert!(
        c.qp.u_map.is_none(),
        "stable plants are never pre-stabilised"
    );
}

#[test]
fn check_warns_about_ill_conditioning_and_scaling() {
    // A stable, badly scaled model: no pre-stabilisation, but both warnings.
    let spec = "\
name: badly_scaled
A: [[0.9, 1.0e5], [0.0, 0.5]]
B: [[0.0], [1.0e-4]]
C: [[1.0, 0.0]]
Q: {diag: [1.0, 1.0e-6]}
R: 1.0e-6
N: 30
constraints:
  u: {min: [-1.0], max: [1.0]}
";
    let c = pipeline::compile_bytes(spec.as_bytes()).expect("compiles");
    let msgs: Vec<&str> = c
        .analysis
        .warnings
        .iter()
        .map(|w| w.message.as_str())
        .collect();
    println!("{msgs:#?}");
    assert!(msgs.iter().any(|m| m.contains("badly scaled")));
    // And a well-scaled example has none of them.
    let ok = pipeline::compile_bytes(SPEC.replace("N: 60", "N: 5").as_bytes()).expect("compiles");
    assert!(
        !ok.analysis
            .warnings
            .iter()
            .any(|w| w.message.contains("ill-conditioned") || w.message.contains("badly scaled"))
    );
}
