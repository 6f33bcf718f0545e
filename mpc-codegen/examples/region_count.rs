//! How many regions a spec's certificate has (issue 18, README "Worst-case
//! guarantees"): the regions of uniform points of the parameter box Θ told apart by
//! their keys (`certify::PathKey`), counted at growing sample sizes, with the distinct
//! keys (a lower bound on the regions), the keys seen once and twice, the Chao1
//! estimate and the Good–Turing coverage (`certify::RegionEstimate`).
//!
//! Run from the repository's root (`+nopreview` after a spec adds `preview: false` to
//! its trajectory, as the README's tables do):
//!
//! ```text
//! cargo run --release -p mpc-codegen --example region_count -- \
//!     [--samples 1000000] [--key routine|model|both] SPEC[+nopreview]...
//! ```

use std::path::Path;

use mpc_codegen::certify::{PathKey, estimate_regions, param_box};
use mpc_codegen::pipeline::compile_bytes_in;

fn main() {
    let mut samples = 1_000_000usize;
    let mut keys = vec![PathKey::Routine];
    let mut specs = Vec::new();
    let mut args = std::env::args().skip(1);
    while let Some(a) = args.next() {
        match a.as_str() {
            "--samples" => {
                samples = args
                    .next()
                    .and_then(|v| v.parse().ok())
                    .expect("--samples N")
            }
            "--key" => {
                keys = match args.next().as_deref() {
                    Some("routine") => vec![PathKey::Routine],
                    Some("model") => vec![PathKey::Model],
                    Some("both") => vec![PathKey::Routine, PathKey::Model],
                    _ => panic!("--key routine|model|both"),
                }
            }
            _ => specs.push(a),
        }
    }
    println!(
        "| spec | key | points | distinct | seen once | seen twice | Chao1 | coverage | seconds |"
    );
    println!("|---|---|---|---|---|---|---|---|---|");
    for spec in &specs {
        let (file, nopreview) = match spec.strip_suffix("+nopreview") {
            Some(f) => (f, true),
            None => (spec.as_str(), false),
        };
        let mut text = std::fs::read_to_string(file).expect("the spec");
        if nopreview {
            text = text.replace("trajectory:\n", "trajectory:\n  preview: false\n");
        }
        let base = Path::new(file).parent();
        let compiled = compile_bytes_in(text.as_bytes(), base).expect("compiles");
        let baked = mpc_codegen::bake::bake(&compiled.qp, &compiled.problem).expect("bakes");
        let bx = param_box(&compiled, &baked).expect("a box");
        for &key in &keys {
            // Ten times more points per row: the estimate's drift shows how far it is
            // from settling.
            let mut n = 1_000usize.min(samples);
            loop {
                let e = estimate_regions(&baked, &bx, key, n, 1e6);
                println!(
                    "| {spec} | {:?} | {} | {} | {} | {} | {:.0} | {:.4} | {:.1} |",
                    key,
                    e.samples,
                    e.distinct,
                    e.singletons,
                    e.doubletons,
                    e.chao1,
                    e.coverage,
                    e.seconds
                );
                if n >= samples {
                    break;
                }
                n = (n * 10).min(samples);
            }
        }
    }
}
