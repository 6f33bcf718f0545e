//! The README figure of "Tracking any setpoint": for each `examples/tracking_*.yaml`
//! named below, its closed loop with `terminal: invariant` (left) next to the same spec
//! with `terminal: tracking` (right), both on the reference engine: outputs against the
//! setpoint with the admissible steady outputs dotted, inputs against their bounds, and
//! the infeasible steps shaded and marked.
//!
//! The invariant twin is the spec's text with `terminal: tracking` replaced by
//! `terminal: invariant`, its `tracking` block removed and `preview: false` (the
//! reference r(k) only, as tracking uses it).
//!
//! Run from the repository's root:
//!
//! ```text
//! cargo run --release -p mpc-codegen --example tracking_figure -- docs/tracking.png
//! ```

use std::path::{Path, PathBuf};

use mpc_codegen::engine::reference::ReferenceEngine;
use mpc_codegen::pipeline::{Compiled, compile_bytes};
use mpc_codegen::plot::{GridCell, plot_grid};
use mpc_codegen::sim::simulate;
use mpc_codegen::trace::Trace;

const SPECS: [&str; 2] = ["tracking_jump.yaml", "tracking_unreachable.yaml"];

/// The spec with `terminal: invariant` in place of `terminal: tracking`, without its
/// top-level `tracking` block, and with `preview: false` in its trajectory.
fn invariant_twin(text: &str) -> String {
    let mut out = String::new();
    let mut in_block = false;
    for line in text.lines() {
        let top = !line.starts_with([' ', '#']) && !line.is_empty();
        if top {
            in_block = line.starts_with("tracking:");
        }
        if in_block {
            continue;
        }
        out.push_str(&line.replace("terminal: tracking", "terminal: invariant"));
        out.push('\n');
        if line.starts_with("trajectory:") && !text.contains("preview:") {
            out.push_str("  preview: false\n");
        }
    }
    out
}

fn run(text: &str, what: &str) -> (Compiled, Trace) {
    let compiled = compile_bytes(text.as_bytes()).unwrap_or_else(|e| panic!("{what}: {e}"));
    let mut engine = ReferenceEngine::controller(compiled.qp.clone(), &compiled.problem)
        .unwrap_or_else(|e| panic!("{what}: {e}"));
    let trace = simulate(
        &compiled.problem,
        compiled.problem.simulation.steps,
        &mut engine,
    );
    (compiled, trace)
}

fn main() {
    let out = PathBuf::from(
        std::env::args()
            .nth(1)
            .unwrap_or_else(|| String::from("docs/tracking.png")),
    );
    let examples = Path::new(env!("CARGO_MANIFEST_DIR")).join("../examples");
    let mut loops = Vec::new();
    for spec in SPECS {
        let text = std::fs::read_to_string(examples.join(spec)).expect("the example");
        let tracking = run(&text, spec);
        let invariant = run(&invariant_twin(&text), spec);
        let range = tracking
            .0
            .qp
            .tracking
            .as_ref()
            .map(|t| t.output_range.clone())
            .unwrap_or_default();
        loops.push((spec, invariant, tracking, range));
    }
    let label = |spec: &str, terminal: &str, trace: &Trace| {
        let bad = trace.rows.iter().filter(|r| r.status < 0).count();
        let name = spec.trim_end_matches(".yaml");
        match bad {
            0 => format!("{name}, terminal: {terminal} (every step solved)"),
            n => format!("{name}, terminal: {terminal} ({n} steps infeasible)"),
        }
    };
    let mut cells = Vec::new();
    for (spec, (ci, ti), (ct, tt), range) in &loops {
        cells.push(GridCell {
            problem: &ci.problem,
            trace: ti,
            title: label(spec, "invariant", ti),
            steady_outputs: range.clone(),
        });
        cells.push(GridCell {
            problem: &ct.problem,
            trace: tt,
            title: label(spec, "tracking", tt),
            steady_outputs: range.clone(),
        });
    }
    plot_grid(&cells, 2, &out).unwrap_or_else(|e| panic!("{e}"));
    println!("wrote {}", out.display());
}
