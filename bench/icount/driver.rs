//! Instruction counts of the estimator's share of a generated Rust step (see run.sh).
//! `est` is the generated module, `gx` the same text with the step's filter call cut out
//! (handed the state part [x̂; d̂] of the same loop). Argument: `est`, `gx` or `none`
//! (the loop recorded once, no timed passes: the baseline that callgrind subtracts).
#[allow(dead_code)]
mod est;
#[allow(dead_code)]
mod gx;
use std::hint::black_box;

const STEPS: usize = 300;
const PASSES: usize = 20;

fn main() {
    let which = std::env::args().nth(1).unwrap_or_default();
    // The nominal closed loop (plant = model), with an input load from step 100 on,
    // recorded once: y, the reference window and the controller's own state part.
    let mut c = est::Controller::new();
    let mut x = [0.0f64; est::NX];
    let (mut ys, mut rs, mut ss) = (Vec::new(), Vec::new(), Vec::new());
    for k in 0..STEPS {
        let mut r = [0.0; est::WINDOW];
        est::reference(k as _, &mut r);
        let mut y = [0.0; est::NY];
        for (i, yi) in y.iter_mut().enumerate() {
            for (j, xj) in x.iter().enumerate() {
                *yi += est::MODEL_C[i * est::NX + j] * xj;
            }
        }
        let (u, _) = c.step(&y, &r);
        let (xh, dh) = c.estimate();
        let mut s = [0.0; gx::NS];
        s[..est::NX].copy_from_slice(&xh);
        s[est::NX..est::NX + est::ND].copy_from_slice(&dh);
        ys.push(y);
        rs.push(r);
        ss.push(s);
        let load = if k >= 100 { 0.1 } else { 0.0 };
        let mut xn = [0.0; est::NX];
        for (i, o) in xn.iter_mut().enumerate() {
            for (j, xj) in x.iter().enumerate() {
                *o += est::MODEL_A[i * est::NX + j] * xj;
            }
            for (j, uj) in u.iter().enumerate() {
                *o += est::MODEL_B[i * est::NU + j] * (uj + load);
            }
        }
        x = xn;
    }
    let passes = if which == "none" { 0 } else { PASSES };
    for _ in 0..passes {
        if which == "est" {
            let mut c = est::Controller::new();
            for k in 0..STEPS {
                black_box(c.step(black_box(&ys[k]), black_box(&rs[k])));
            }
        } else {
            let mut c = gx::Controller::new();
            for k in 0..STEPS {
                black_box(c.step(black_box(&ss[k]), black_box(&rs[k])));
            }
        }
    }
    println!("{}", PASSES * STEPS);
}
