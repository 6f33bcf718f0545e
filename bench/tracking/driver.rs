//! Instructions per step of one generated Rust controller along a recorded closed loop
//! (see tracking.sh). `ctl` is the generated module, `states` the loop's states x(k)
//! (from `mpc-gen simulate`). Argument: `run` (PASSES passes over the loop, warm start
//! carried from step to step, a fresh controller per pass) or `none` (the loop set up,
//! one untimed pass to report the statuses: the baseline callgrind subtracts).
#[allow(dead_code)]
mod ctl;
mod states;
use std::hint::black_box;

const PASSES: usize = 20;

fn main() {
    let which = std::env::args().nth(1).unwrap_or_default();
    let xs = states::XS;
    let rs: Vec<[f64; ctl::WINDOW]> = (0..xs.len())
        .map(|k| {
            let mut r = [0.0; ctl::WINDOW];
            ctl::reference(k as _, &mut r);
            r
        })
        .collect();
    if which == "none" {
        let mut c = ctl::Controller::new();
        let bad = (0..xs.len())
            .filter(|&k| c.step(&xs[k], &rs[k]).1 != 0)
            .count();
        eprintln!("{bad} of {} steps with status != 0", xs.len());
        println!("{}", PASSES * xs.len());
        return;
    }
    for _ in 0..PASSES {
        let mut c = ctl::Controller::new();
        for k in 0..xs.len() {
            black_box(c.step(black_box(&xs[k]), black_box(&rs[k])));
        }
    }
    println!("{}", PASSES * xs.len());
}
