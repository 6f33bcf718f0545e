//! A closed-loop trace: what every engine produces and the CSV writer, the plotter
//! and the verifier read.

use nalgebra::DVector;

/// One step k of a closed loop (REFERENCE §3, one CSV row).
#[derive(Debug, Clone, PartialEq)]
pub struct TraceRow {
    /// Step index.
    pub k: u64,
    /// Time k·dt (dt = 1 when the spec gives none).
    pub t: f64,
    /// State x(k).
    pub x: DVector<f64>,
    /// Applied input u(k).
    pub u: DVector<f64>,
    /// Output y(k) = C x(k) + D u(k) (with REFERENCE §5: the measured output, plus Dv v(k)
    /// and the output disturbance w_y(k)).
    pub y: DVector<f64>,
    /// Reference r(k).
    pub r: DVector<f64>,
    /// Measured disturbance v(k) (REFERENCE §5; empty without measured disturbances).
    pub v: DVector<f64>,
    /// The controller's estimate `[x̂(k); d̂(k)]` after the step (REFERENCE §5; `None`
    /// without an estimator).
    pub estimate: Option<DVector<f64>>,
    /// Controller status: 0 solved, > 0 usable but not optimal, < 0 error.
    pub status: i32,
    /// QP iterations spent on this step.
    pub iterations: u32,
}

/// A whole closed loop.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct Trace {
    /// One row per step, k = 0..steps-1.
    pub rows: Vec<TraceRow>,
}
