//! The whole offline pipeline in one call: spec file → [`Problem`] → [`ParametricQp`].
//!
//! `check`, `simulate` and the generators all enter here, so a spec that `check`
//! accepts is exactly a spec that compiles.

use std::path::Path;

use crate::problem::{Problem, Terminal};
use crate::qp::{self, ParametricQp, QpError};
use crate::spec::{self, Analysis, SpecError};

/// A spec compiled as far as the parametric QP.
#[derive(Debug, Clone)]
pub struct Compiled {
    /// The validated problem.
    pub problem: Problem,
    /// What the theory says about it.
    pub analysis: Analysis,
    /// The parametric QP every engine and emitter reads.
    pub qp: ParametricQp,
}

fn qp_error(problem: &Problem, e: QpError) -> SpecError {
    let path = match (&e, &problem.constraints.terminal) {
        (QpError::InvariantSetNotFinite { .. } | QpError::InvariantSetNoAdmissibleTarget, _) => {
            "constraints.terminal"
        }
        (QpError::SingularEquality, Terminal::Equality) => "constraints.terminal",
        _ => "",
    };
    let hint = match e {
        QpError::InvariantSetNotFinite { .. } => {
            "bound every state the LQR law can drift in (x, u or y constraints), or use terminal: equality"
        }
        QpError::InvariantSetNoAdmissibleTarget => {
            "make every setpoint's steady state lie strictly inside the constraints"
        }
        _ => "check the scaling of the model and weights",
    };
    SpecError::new(path, None, e.to_string(), hint)
}

/// Compile spec bytes into the parametric QP.
pub fn compile_bytes(bytes: &[u8]) -> Result<Compiled, SpecError> {
    let (problem, analysis) = spec::load_bytes(bytes)?;
    finish(problem, analysis)
}

/// Compile a spec file into the parametric QP.
pub fn compile_file(path: &Path) -> Result<Compiled, SpecError> {
    let (problem, analysis) = spec::load(path)?;
    finish(problem, analysis)
}

fn finish(problem: Problem, analysis: Analysis) -> Result<Compiled, SpecError> {
    let qp = qp::build(&problem).map_err(|e| qp_error(&problem, e))?;
    Ok(Compiled {
        problem,
        analysis,
        qp,
    })
}
