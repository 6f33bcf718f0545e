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

/// DAQP (feature `daqp`): its C library and the bench's wrapper `daqp_shim.c`, which
/// build.rs compiles from `DAQP_SRC` (see `bench/fetch_daqp.sh`).
#[cfg(feature = "daqp")]
pub mod daqp {
    use core::ffi::c_int;

    /// The wrapper's opaque handle (DAQP's problem, workspace and result).
    #[repr(C)]
    pub struct Handle {
        _private: [u8; 0],
    }

    unsafe extern "C" {
        fn mpcb_daqp_inf() -> f64;
        fn mpcb_daqp_sense_eq() -> c_int;
        fn mpcb_daqp_new(
            n: c_int,
            m: c_int,
            ms: c_int,
            h: *const f64,
            a: *const f64,
            sense: *const c_int,
            f: *mut f64,
            bupper: *mut f64,
            blower: *mut f64,
            flag: *mut c_int,
        ) -> *mut Handle;
        fn mpcb_daqp_solve(
            d: *mut Handle,
            f: *mut f64,
            bupper: *mut f64,
            blower: *mut f64,
            x: *mut f64,
            iter: *mut c_int,
        ) -> c_int;
        fn mpcb_daqp_reset(d: *mut Handle);
        fn mpcb_daqp_free(d: *mut Handle);
    }

    /// `DAQP_INF`, DAQP's infinite bound.
    pub fn inf() -> f64 {
        // SAFETY: returns a constant.
        unsafe { mpcb_daqp_inf() }
    }

    /// DAQP's sense of an equality row (`DAQP_ACTIVE | DAQP_IMMUTABLE`).
    pub fn sense_eq() -> i32 {
        // SAFETY: returns a constant.
        unsafe { mpcb_daqp_sense_eq() }
    }

    /// `DAQP_EXIT_OPTIMAL`.
    pub const EXIT_OPTIMAL: i32 = 1;

    /// One DAQP instance: `min ½ x'Hx + f'x` s.t. `blower <= x_i <= bupper` on the first
    /// `ms` rows (simple bounds on x_0..x_{ms-1}) and `blower <= A x <= bupper` on the
    /// others. The caller writes `f`, `bupper` and `blower` before each solve; `x` holds
    /// the last solution.
    pub struct Daqp {
        h: *mut Handle,
        n: usize,
        m: usize,
        pub f: Vec<f64>,
        pub bupper: Vec<f64>,
        pub blower: Vec<f64>,
        pub x: Vec<f64>,
        /// Iterations of the last solve.
        pub iterations: i32,
    }

    impl Daqp {
        /// Sets DAQP up (default settings) for H (n x n) and A ((m - ms) x n), both
        /// row-major, `m = sense.len()`, with the f and bounds given; `Err(flag)` when
        /// setup_daqp fails.
        #[allow(clippy::too_many_arguments)]
        pub fn new(
            n: usize,
            ms: usize,
            h: &[f64],
            a: &[f64],
            sense: &[i32],
            mut f: Vec<f64>,
            mut bupper: Vec<f64>,
            mut blower: Vec<f64>,
        ) -> Result<Self, i32> {
            let m = sense.len();
            assert!(ms <= m && h.len() == n * n && a.len() == (m - ms) * n && f.len() == n);
            assert!(bupper.len() == m && blower.len() == m);
            let mut flag = 0;
            // SAFETY: the arrays have the sizes DAQP reads (checked above); the wrapper
            // copies H, A and sense and reads f and the bounds only during the call.
            let h = unsafe {
                mpcb_daqp_new(
                    n as c_int,
                    m as c_int,
                    ms as c_int,
                    h.as_ptr(),
                    a.as_ptr(),
                    sense.as_ptr(),
                    f.as_mut_ptr(),
                    bupper.as_mut_ptr(),
                    blower.as_mut_ptr(),
                    &mut flag,
                )
            };
            if h.is_null() {
                return Err(flag);
            }
            Ok(Daqp {
                h,
                n,
                m,
                f,
                bupper,
                blower,
                x: vec![0.0; n],
                iterations: 0,
            })
        }

        /// DAQP's update of the linear term and the bounds (the factor of H and
        /// M = A R⁻¹ kept) and its solve, from the working set of the previous solve.
        /// Returns DAQP's exit flag.
        #[inline]
        pub fn solve(&mut self) -> i32 {
            assert!(self.f.len() == self.n && self.x.len() == self.n);
            assert!(self.bupper.len() == self.m && self.blower.len() == self.m);
            let mut it = 0;
            // SAFETY: the handle is live; the arrays have the sizes of the setup (checked
            // above) and the wrapper uses them only during the call.
            let flag = unsafe {
                mpcb_daqp_solve(
                    self.h,
                    self.f.as_mut_ptr(),
                    self.bupper.as_mut_ptr(),
                    self.blower.as_mut_ptr(),
                    self.x.as_mut_ptr(),
                    &mut it,
                )
            };
            self.iterations = it;
            flag
        }

        /// Drops the warm start (the inequality rows of the working set).
        pub fn reset(&mut self) {
            // SAFETY: the handle is live.
            unsafe { mpcb_daqp_reset(self.h) }
        }
    }

    impl Drop for Daqp {
        fn drop(&mut self) {
            // SAFETY: the handle came from mpcb_daqp_new and is freed once.
            unsafe { mpcb_daqp_free(self.h) }
        }
    }
}
