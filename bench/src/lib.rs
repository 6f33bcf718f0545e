//! Benchmarks of the generated controllers. `build.rs` generates every example in
//! `examples/` with the mpc-codegen library (Rust module and C pair), compiles the C
//! with `-O2` through the `cc` crate and binds it here; `benches/step.rs` times them
//! along each example's closed loop next to the reference engine (Clarabel).
//!
//! Run: `cargo bench -p mpc-bench` (see BENCHMARKS.md).
#![allow(missing_docs, clippy::all, unsafe_code)]

include!(concat!(env!("OUT_DIR"), "/controllers.rs"));
include!(concat!(env!("OUT_DIR"), "/sizes.rs"));

/// One generated C controller, type-erased for the benchmark loop.
pub struct CController {
    ws: Vec<u64>,
    size: usize,
    init: unsafe extern "C" fn(*mut u8),
    step: unsafe extern "C" fn(*mut u8, *const f64, *const f64, *mut f64) -> i32,
}

impl CController {
    /// sizeof(<name>_workspace).
    pub fn ws_bytes(&self) -> usize {
        self.size
    }
    pub fn reset(&mut self) {
        // SAFETY: ws is at least sizeof(workspace) bytes and 8-byte aligned.
        unsafe { (self.init)(self.ws.as_mut_ptr().cast()) }
    }
    /// One step; `u` must hold NU values, `x` NX and `r` the window.
    pub fn step(&mut self, x: &[f64], r: &[f64], u: &mut [f64]) -> i32 {
        // SAFETY: the caller passes slices of the controller's dimensions.
        unsafe {
            (self.step)(
                self.ws.as_mut_ptr().cast(),
                x.as_ptr(),
                r.as_ptr(),
                u.as_mut_ptr(),
            )
        }
    }
}

/// A dense pass over the QP's θ-map and constraint matrix (`F θ`, `E θ + G z`).
pub type DensePass = unsafe extern "C" fn(*const f64, *const f64, *mut f64) -> f64;
