//! The QP kernel of the generated controllers, compiled into the generator: the crate
//! `mpc-kernel` (its f64 and f32 instances [`f64k`], [`f32k`] and the source texts the
//! emitters write verbatim), with the footprint selection of its text.
//!
//! See the comment at the top of `mpc-kernel/src/kernel.rs` for the algorithm (a
//! DAQP-style dual active-set method on the least-distance form of the QP, with
//! square-root-free LDLᵀ updates) and [`crate::bake`] for the data it reads.

pub use mpc_kernel::{ESTIMATOR_SOURCE, KERNEL_SOURCE, f32k, f64k};

/// The kernel's text for a controller of the given footprint (`codegen.footprint`):
/// [`KERNEL_SOURCE`] with the small-footprint blocks (the lines from `// @small {` to
/// `// @small }`) left out for `fast`, so that a fast controller's kernel is the text it
/// always was, and only their marker lines left out for `small`.
pub fn kernel_source(footprint: crate::problem::Footprint) -> String {
    footprint_text(KERNEL_SOURCE, footprint, "// @small {", "// @small }")
}

/// `text` with the blocks between the lines `open` and `close` (trimmed; blocks do not
/// nest) dropped for [`Footprint::Fast`](crate::problem::Footprint::Fast), and only the
/// marker lines dropped for `Small`. Every other byte is kept as it is. The C emitter
/// applies it to `kernel.c.in` with `/* @small { */`.
pub fn footprint_text(
    text: &str,
    footprint: crate::problem::Footprint,
    open: &str,
    close: &str,
) -> String {
    let small = footprint == crate::problem::Footprint::Small;
    let mut out = String::with_capacity(text.len());
    let mut inside = false;
    for line in text.split_inclusive('\n') {
        let t = line.trim();
        if t == open {
            inside = true;
            continue;
        }
        if t == close {
            inside = false;
            continue;
        }
        if small || !inside {
            out.push_str(line);
        }
    }
    out
}
