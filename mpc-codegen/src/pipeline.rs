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
        (
            QpError::InvariantSetNotFinite { .. }
            | QpError::InvariantSetTooCostly { .. }
            | QpError::InvariantSetNoAdmissibleTarget,
            _,
        ) => "constraints.terminal",
        (QpError::SingularEquality, Terminal::Equality) => "constraints.terminal",
        _ => "",
    };
    let hint = match e {
        QpError::InvariantSetNotFinite { .. } | QpError::InvariantSetTooCostly { .. } => {
            crate::qp::invariant_hint(problem)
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

/// cond(H) above which `check` warns that the routine loses digits, in f64 ...
pub const COND_WARN_F64: f64 = 1e8;
/// ... and in f32.
pub const COND_WARN_F32: f64 = 1e4;
/// Spread (largest / smallest non-zero magnitude) of the entries of A, B, C, D, Q, R
/// above which `check` warns that the model is badly scaled.
pub const SCALE_WARN: f64 = 1e8;

/// The conditioning warnings of a compiled problem (cond(H), pre-stabilisation,
/// scaling of the model and weights).
pub fn conditioning_warnings(problem: &Problem, qp: &ParametricQp) -> Vec<spec::Warning> {
    let mut out = Vec::new();
    let warn = |path: &str, message: String| spec::Warning {
        path: path.into(),
        loc: None,
        message,
    };
    if let Some(map) = &qp.u_map {
        out.push(warn(
            "N",
            format!(
                "the QP is pre-stabilised by the LQR gain (u_j = K x_j + v_j for j >= 1): \
                 cond(H) {:.3e} instead of {:.3e} with plain condensing",
                map.cond_prestab, map.cond_plain
            ),
        ));
        if map.cond_plain > crate::bake::PRESTAB_PLAIN_LIMIT {
            out.push(warn(
                "N",
                format!(
                    "even pre-stabilised, the plain conditioning {:.3e} exceeds {:.0e}: the                      constraint rows in the new basis lose about half of those digits, so                      the controller reports status 1 (ill-conditioned) instead of 0;                      shorten N or raise R",
                    map.cond_plain,
                    crate::bake::PRESTAB_PLAIN_LIMIT
                ),
            ));
        }
    }
    let cond = match &qp.u_map {
        Some(map) => map.cond_prestab,
        None => qp::prestab::condition(&qp.h),
    };
    let limit = match problem.codegen.scalar {
        crate::problem::Scalar::F64 => COND_WARN_F64,
        crate::problem::Scalar::F32 => COND_WARN_F32,
    };
    if cond > limit {
        out.push(warn(
            "",
            format!(
                "the QP Hessian is ill-conditioned (cond(H) = {cond:.3e} > {limit:.0e}): the \
                 generated routine loses about {:.0} of its {} significant digits; scale states \
                 and inputs to similar magnitudes, shorten N or raise R",
                cond.log10(),
                match problem.codegen.scalar {
                    crate::problem::Scalar::F64 => 16,
                    crate::problem::Scalar::F32 => 7,
                }
            ),
        ));
    }
    let mut lo = f64::INFINITY;
    let mut hi = 0.0f64;
    for m in [
        &problem.a, &problem.b, &problem.c, &problem.d, &problem.q, &problem.r,
    ] {
        for v in m.iter().map(|v| v.abs()).filter(|v| *v > 0.0) {
            lo = lo.min(v);
            hi = hi.max(v);
        }
    }
    if hi > 0.0 && hi / lo > SCALE_WARN {
        out.push(warn(
            "",
            format!(
                "the model and weights are badly scaled: their non-zero entries span {:.1e} \
                 (from {lo:.2e} to {hi:.2e}); express states and inputs in units of similar size",
                hi / lo
            ),
        ));
    }
    out
}

fn finish(problem: Problem, mut analysis: Analysis) -> Result<Compiled, SpecError> {
    let qp = qp::build(&problem).map_err(|e| qp_error(&problem, e))?;
    analysis
        .warnings
        .extend(conditioning_warnings(&problem, &qp));
    Ok(Compiled {
        problem,
        analysis,
        qp,
    })
}
