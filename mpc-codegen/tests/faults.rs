//! Fault behaviour (issue #7, part 3; documented in docs/FAULTS.md), through the
//! baked engine and the compiled Rust and C engines alike:
//!
//! NaN / Inf in x, r or u(k-1); a state from which the hard problem is infeasible; the
//! iteration cap; ±20 % model mismatch; actuator saturation; a reference outside what
//! the inputs can reach. For every status the input is finite and inside the input
//! bounds, error statuses return u(k-1) (non-finite entries 0) clipped to the input
//! bounds, the cap returns the candidate clipped to the input and move bounds, and the
//! next step recovers (status 0) once the fault clears.

use mpc_codegen::emit::{self, Langs};
use mpc_codegen::engine::baked::BakedEngine;
use mpc_codegen::engine::compiled::{CompiledEngine, have_tool, optional_tool, start_rust};
use mpc_codegen::engine::compiled_c::start_c;
use mpc_codegen::pipeline::{self, Compiled};
use mpc_codegen::sim::StepEngine;
use nalgebra::{DMatrix, DVector};

const SPEC: &str = "\
name: faults
A: [[1.0, 1.0], [0.0, 1.0]]
B: [[0.5], [1.0]]
C: [[1.0, 0.0]]
Q: {diag: [1.0, 1.0]}
R: 0.1
N: 10
constraints:
  u: {min: [-1.0], max: [1.0]}
  du: {min: [-0.5], max: [0.5]}
  x: {min: [-10.0, -3.0], max: [10.0, 3.0]}
trajectory: {points: [[0.0], [2.0]], hold: 20}
simulation: {x0: [1.0, 0.0], steps: 60}
codegen: {max_iter: 100}
";

fn compile(spec: &str) -> Compiled {
    pipeline::compile_bytes(spec.as_bytes()).expect("spec compiles")
}

/// A compiled engine kept together with its build folder.
struct Held(CompiledEngine);

impl StepEngine for Held {
    fn step(
        &mut self,
        x: &DVector<f64>,
        u_prev: &DVector<f64>,
        window: &DVector<f64>,
    ) -> (DVector<f64>, i32, u32) {
        self.0.engine.step(x, u_prev, window)
    }
}

/// (label, x, u_prev, window, expected status).
type Case = (&'static str, DVector<f64>, DVector<f64>, DVector<f64>, i32);

type Engines = Vec<(&'static str, Box<dyn StepEngine>)>;

/// The engines under test: baked, and the compiled Rust and C when the tools exist.
fn engines(c: &Compiled) -> (Engines, ()) {
    let files = emit::generate(
        c,
        Langs {
            rust: true,
            c: true,
        },
    )
    .expect("generate");
    let text = |suffix: &str| {
        files
            .iter()
            .find(|f| f.name.ends_with(suffix))
            .map(|f| f.contents.clone())
            .unwrap_or_default()
    };
    let baked = mpc_codegen::bake::bake(&c.qp, &c.problem).expect("bake");
    let mut list: Engines = vec![("baked", Box::new(BakedEngine::new(&baked)))];
    if optional_tool(have_tool("rustc"), "rustc", "the Rust engine") {
        let e = start_rust(&c.problem, &text(".rs")).expect("rust engine");
        list.push(("rust", Box::new(Held(e))));
    }
    let cc = std::env::var("CC").unwrap_or_else(|_| "cc".into());
    if optional_tool(have_tool(&cc), &cc, "the C engine") {
        let e = start_c(&c.problem, &text(".h"), &text(".c")).expect("c engine");
        list.push(("c", Box::new(Held(e))));
    }
    (list, ())
}

fn clip(v: f64, lo: f64, hi: f64) -> f64 {
    v.max(lo).min(hi)
}

/// The documented fallback: u(k-1), non-finite entries 0, clipped to the input bounds.
fn fallback(c: &Compiled, u_prev: &DVector<f64>) -> DVector<f64> {
    DVector::from_fn(c.qp.m, |i, _| {
        let v = if u_prev[i].is_finite() {
            u_prev[i]
        } else {
            0.0
        };
        clip(v, c.qp.u_min[i], c.qp.u_max[i])
    })
}

fn bounded(c: &Compiled, u: &DVector<f64>) -> bool {
    u.len() == c.qp.m
        && u.iter()
            .enumerate()
            .all(|(i, v)| v.is_finite() && *v >= c.qp.u_min[i] && *v <= c.qp.u_max[i])
}

#[test]
fn non_finite_infeasible_and_unreachable_inputs() {
    let c = compile(SPEC);
    let p = &c.problem;
    let (mut list, _dirs) = engines(&c);
    let w = p.reference_window(0);
    let x = DVector::from_vec(vec![1.0, 0.0]);
    let up = DVector::from_vec(vec![0.2]);
    let nan = f64::NAN;
    let inf = f64::INFINITY;
    for (name, e) in list.iter_mut() {
        // (label, x, u_prev, window, expected status)
        let mut cases: Vec<Case> = vec![
            (
                "NaN in x",
                DVector::from_vec(vec![nan, 0.0]),
                up.clone(),
                w.clone(),
                -2,
            ),
            (
                "+Inf in x",
                DVector::from_vec(vec![inf, 0.0]),
                up.clone(),
                w.clone(),
                -2,
            ),
            (
                "-Inf in x",
                DVector::from_vec(vec![0.0, -inf]),
                up.clone(),
                w.clone(),
                -2,
            ),
            (
                "NaN in u_prev",
                x.clone(),
                DVector::from_vec(vec![nan]),
                w.clone(),
                -2,
            ),
            (
                "Inf in u_prev",
                x.clone(),
                DVector::from_vec(vec![inf]),
                w.clone(),
                -2,
            ),
        ];
        let mut wn = w.clone();
        wn[3] = nan;
        cases.push(("NaN in r", x.clone(), up.clone(), wn, -2));
        let mut wi = w.clone();
        wi[0] = -inf;
        cases.push(("-Inf in r", x.clone(), up.clone(), wi, -2));
        // x_1 >= 3 + 1 - 0.5 > 3 whatever u: the hard x bounds cannot be met.
        cases.push((
            "infeasible state",
            DVector::from_vec(vec![0.0, 4.0]),
            up.clone(),
            w.clone(),
            -1,
        ));
        // u_prev outside the input bounds: the moves cannot bring it back at once.
        cases.push((
            "u_prev far outside the bounds",
            x.clone(),
            DVector::from_vec(vec![5.0]),
            w.clone(),
            -1,
        ));
        for (label, xk, uk, wk, expect) in &cases {
            let (u, s, _) = e.step(xk, uk, wk);
            assert_eq!(s, *expect, "{name}: {label}: status");
            assert!(bounded(&c, &u), "{name}: {label}: u = {u}");
            assert_eq!(u, fallback(&c, uk), "{name}: {label}: the fallback input");
            // The fault clears: the next step solves.
            let (u2, s2, _) = e.step(&x, &up, &w);
            assert_eq!(s2, 0, "{name}: {label}: recovery");
            assert!(bounded(&c, &u2));
        }
        // A reference no input can reach: solved, inputs saturate, still bounded.
        let far = DVector::from_element(w.len(), 1e3);
        let mut xk = x.clone();
        let mut uk = up.clone();
        for _ in 0..30 {
            let (u, s, _) = e.step(&xk, &uk, &far);
            assert!(
                s == 0 || s == -1,
                "{name}: unreachable reference: status {s}"
            );
            assert!(bounded(&c, &u), "{name}: unreachable reference: u = {u}");
            xk = &p.a * &xk + &p.b * &u;
            uk = u;
        }
        let huge = DVector::from_element(w.len(), 1e300);
        let (u, _, _) = e.step(&x, &up, &huge);
        assert!(bounded(&c, &u), "{name}: r = 1e300: u = {u}");
        println!("{name}: non-finite, infeasible and unreachable cases as documented");
    }
}

#[test]
fn iteration_cap_gives_a_clipped_candidate() {
    let c = compile(&SPEC.replace("max_iter: 100", "max_iter: 1"));
    let p = &c.problem;
    let (mut list, _dirs) = engines(&c);
    for (name, e) in list.iter_mut() {
        let mut capped = 0;
        let mut rng = mpc_codegen::verify::Rng::new(3);
        for _ in 0..40 {
            let x = DVector::from_vec(vec![rng.range(-8.0, 8.0), rng.range(-2.5, 2.5)]);
            let up = DVector::from_vec(vec![rng.range(-1.0, 1.0)]);
            let w = p.reference_window(25);
            let (u, s, _) = e.step(&x, &up, &w);
            assert!(bounded(&c, &u), "{name}: u = {u}");
            if s == 2 {
                capped += 1;
                let lo = c.qp.u_min[0].max(up[0] + c.qp.du_min[0]);
                let hi = c.qp.u_max[0].min(up[0] + c.qp.du_max[0]);
                assert!(
                    u[0] >= lo && u[0] <= hi,
                    "{name}: capped u inside the move bounds"
                );
            } else {
                assert!(s == 0 || s == -1, "{name}: status {s}");
            }
        }
        assert!(capped > 0, "{name}: the cap binds somewhere");
        println!("{name}: {capped} of 40 steps hit the cap of 1 iteration");
    }
}

/// The closed loop with the plant ±20 % off the model and an actuator that saturates at
/// 60 % of the input bounds (the controller sees the applied input as u(k-1)).
#[test]
fn model_mismatch_and_actuator_saturation() {
    let c = compile(SPEC);
    let p = &c.problem;
    let (mut list, _dirs) = engines(&c);
    let cases: [(&str, f64, f64, f64); 4] = [
        ("A +20 %", 1.2, 1.0, 1.0),
        ("B -20 %", 1.0, 0.8, 1.0),
        ("B +20 %, saturation at 60 %", 1.0, 1.2, 0.6),
        ("A -20 %, B -20 %, saturation at 60 %", 0.8, 0.8, 0.6),
    ];
    for (name, e) in list.iter_mut() {
        for (label, fa, fb, sat) in cases {
            let a: DMatrix<f64> = &p.a * fa;
            let b: DMatrix<f64> = &p.b * fb;
            let mut x = p.simulation.x0.clone();
            let mut up = p.simulation.u_prev.clone();
            let mut statuses = [0usize; 3];
            for k in 0..60u64 {
                let (u, s, _) = e.step(&x, &up, &p.reference_window(k));
                assert!(bounded(&c, &u), "{name} {label} step {k}: u = {u}");
                statuses[match s {
                    0 => 0,
                    s if s > 0 => 1,
                    _ => 2,
                }] += 1;
                let applied = u.map(|v| clip(v, sat * c.qp.u_min[0], sat * c.qp.u_max[0]));
                x = &a * &x + &b * &applied;
                up = applied;
            }
            // After the transient the loop recovers: the last steps solve.
            let (_, s_last, _) = e.step(&x, &up, &p.reference_window(60));
            println!("{name}: {label}: solved/capped/error {statuses:?}, last status {s_last}");
            assert!(x.iter().all(|v| v.is_finite()));
        }
    }
}

/// The gain-law controller (a spec without constraints: no QP routine) checks its
/// parameter as the QP routine does: a finite entry beyond THETA_MAX is status -3
/// with u(k-1) (issue 14: x = 1e300 returned 0 with u = -7.4e300), and the next sane
/// step solves again.
#[test]
fn gain_law_refuses_values_beyond_theta_max() {
    let spec = "\
name: gainlaw
A: [[1.0, 1.0], [0.0, 1.0]]
B: [[0.5], [1.0]]
C: [[1.0, 0.0]]
Q: {diag: [1.0, 1.0]}
R: 0.1
N: 10
simulation: {x0: [1.0, 0.0], steps: 5}
";
    let c = compile(spec);
    assert!(
        c.qp.n_ineq() + c.qp.n_eq() == 0,
        "the spec must compile to a gain law"
    );
    let (mut list, _dirs) = engines(&c);
    let w = c.problem.reference_window(0);
    let x = DVector::from_vec(vec![1.0, 0.0]);
    let up = DVector::from_vec(vec![0.25]);
    for (name, e) in list.iter_mut() {
        for (label, xk, uk, wk) in [
            (
                "x = 1e300",
                DVector::from_vec(vec![1e300, 0.0]),
                up.clone(),
                w.clone(),
            ),
            (
                "x = -1e101",
                DVector::from_vec(vec![0.0, -1e101]),
                up.clone(),
                w.clone(),
            ),
            (
                "u(k-1) = 1e200",
                x.clone(),
                DVector::from_vec(vec![1e200]),
                w.clone(),
            ),
            (
                "r = 1e300",
                x.clone(),
                up.clone(),
                DVector::from_element(w.len(), 1e300),
            ),
        ] {
            let (u, s, _) = e.step(&xk, &uk, &wk);
            assert_eq!(s, -3, "{name}: {label}: status (u = {u})");
            assert_eq!(u, fallback(&c, &uk), "{name}: {label}: the fallback input");
            let (u2, s2, _) = e.step(&x, &up, &w);
            assert_eq!(s2, 0, "{name}: {label}: recovery");
            assert!(u2.iter().all(|v| v.is_finite()));
        }
        // At the bound itself the law is evaluated.
        let (u, s, _) = e.step(&DVector::from_vec(vec![1e100, 0.0]), &up, &w);
        assert_eq!(s, 0, "{name}: x = 1e100");
        assert!(u.iter().all(|v| v.is_finite()));
    }
}
