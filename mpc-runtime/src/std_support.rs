//! The closed-loop runner, the constraint checker and the verifier (feature `std`).

use std::path::Path;
use std::string::{String, ToString};
use std::vec::Vec;

use mpc_codegen::engine::reference::ReferenceEngine;
use mpc_codegen::pipeline::{self, Compiled};
use mpc_codegen::sim::{self, StepEngine};
use mpc_codegen::trace::Trace;
use nalgebra::DVector;

use crate::{Controller, Scalar};

/// Adapts a generated controller to the generator's [`StepEngine`], converting at the
/// boundary, so that it runs in exactly the closed loop the reference engine runs in.
pub struct Adapter<C: Controller> {
    /// The controller.
    pub controller: C,
}

impl<C: Controller> StepEngine for Adapter<C> {
    fn step(
        &mut self,
        x: &DVector<f64>,
        u_prev: &DVector<f64>,
        window: &DVector<f64>,
    ) -> (DVector<f64>, i32, u32) {
        let xs: Vec<C::Real> = x.iter().map(|&v| C::Real::from_f64(v)).collect();
        let up: Vec<C::Real> = u_prev.iter().map(|&v| C::Real::from_f64(v)).collect();
        let r: Vec<C::Real> = window.iter().map(|&v| C::Real::from_f64(v)).collect();
        let mut u = std::vec![C::Real::default(); C::NU];
        self.controller.set_u_prev(&up);
        let status = self.controller.step(&xs, &r, &mut u);
        let u = DVector::from_iterator(C::NU, u.iter().map(|v| v.to_f64()));
        (u, status, self.controller.last_iterations())
    }

    fn set_measured(&mut self, v: &DVector<f64>) {
        let v: Vec<C::Real> = v.iter().map(|&a| C::Real::from_f64(a)).collect();
        self.controller.set_measured(&v);
    }

    fn estimate(&self) -> Option<DVector<f64>> {
        let mut out = std::vec![C::Real::default(); C::NX + C::ND];
        self.controller
            .estimate(&mut out)
            .then(|| DVector::from_iterator(out.len(), out.iter().map(|v| v.to_f64())))
    }
}

/// Run the spec's closed loop (`simulation`) with a generated controller.
pub fn run_closed_loop<C: Controller>(compiled: &Compiled, controller: C, steps: usize) -> Trace {
    let mut a = Adapter { controller };
    sim::simulate(&compiled.problem, steps, &mut a)
}

pub use mpc_codegen::verify::{Violation, check_constraints};

/// What [`verify`] found.
#[derive(Debug, Clone, PartialEq)]
pub struct Report {
    /// Steps compared.
    pub steps: usize,
    /// Largest |u - u_ref| / max(1, |u_ref|) over the closed loop.
    pub max_input_diff: f64,
    /// The step where it occurred.
    pub worst_step: u64,
    /// Steps where one engine solved and the other did not.
    pub status_mismatches: usize,
    /// Constraint violations of the controller's closed loop.
    pub violations: Vec<Violation>,
}

/// Run a generated controller beside the reference engine on the spec's closed loop
/// and report the largest input difference.
pub fn verify<C: Controller>(spec: &Path, controller: C) -> Result<Report, String> {
    let compiled = pipeline::compile_file(spec).map_err(|e| e.to_string())?;
    let steps = compiled.problem.simulation.steps;
    let mut reference = ReferenceEngine::controller(compiled.qp.clone(), &compiled.problem)
        .map_err(|e| e.to_string())?;
    let want = sim::simulate(&compiled.problem, steps, &mut reference);
    let got = run_closed_loop(&compiled, controller, steps);
    let mut report = Report {
        steps,
        max_input_diff: 0.0,
        worst_step: 0,
        status_mismatches: 0,
        violations: check_constraints(&compiled, &got, 1e-7),
    };
    for (a, b) in got.rows.iter().zip(&want.rows) {
        if (a.status == 0) != (b.status == 0) {
            report.status_mismatches += 1;
        }
        for (x, y) in a.u.iter().zip(b.u.iter()) {
            let d = (x - y).abs() / y.abs().max(1.0);
            if d.is_nan() || d > report.max_input_diff {
                report.max_input_diff = d;
                report.worst_step = a.k;
            }
        }
    }
    Ok(report)
}
