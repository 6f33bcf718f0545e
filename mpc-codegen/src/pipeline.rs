//! The whole offline pipeline in one call: spec file → [`Problem`] → [`ParametricQp`].
//!
//! `check`, `simulate` and the generators all enter here, so a spec that `check`
//! accepts is exactly a spec that compiles: the QP is also baked here, and every value
//! the emitters would write is checked against the QP routine's range and the scalar
//! type (an error names the spec key responsible).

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

/// The eigenvalues of A with |λ| > 1, for messages: `1.3`, `1.2 ± 0.3i (|λ| 1.237)`.
pub fn unstable_modes(a: &nalgebra::DMatrix<f64>) -> String {
    let mut out: Vec<String> = Vec::new();
    let mut eig: Vec<nalgebra::Complex<f64>> = a.complex_eigenvalues().iter().copied().collect();
    eig.sort_by(|x, y| y.norm().total_cmp(&x.norm()).then(y.im.total_cmp(&x.im)));
    for l in eig.iter().filter(|l| l.norm() > 1.0) {
        if l.im < 0.0 {
            continue;
        }
        out.push(if l.im > 0.0 {
            format!("{:.4} ± {:.4}i (|λ| {:.4})", l.re, l.im, l.norm())
        } else {
            format!("{:.4}", l.re)
        });
    }
    format!("λ = {}", out.join(", "))
}

/// max |λ|^N over the eigenvalues of A: how much the plain condensed prediction grows.
fn open_loop_growth(problem: &Problem) -> f64 {
    let rho = problem
        .a
        .complex_eigenvalues()
        .iter()
        .map(|l| l.norm())
        .fold(0.0f64, f64::max);
    rho.powf(problem.horizon as f64)
}

/// The error of an unstable plant whose horizon the QP routine cannot carry (the
/// prediction grows like |λ|^N): at `N`, with the unstable modes and what to change.
/// None when A is stable or the horizon short (|λ|^N <= 1e4: the model's scale, not the
/// horizon, is then to blame).
fn unstable_horizon_error(problem: &Problem, analysis: &Analysis, what: &str) -> Option<SpecError> {
    let growth = open_loop_growth(problem);
    if !qp::prestab::is_unstable(&problem.a) || growth <= 1e4 {
        return None;
    }
    let n = problem.horizon;
    Some(SpecError::new(
        "N",
        analysis.loc("N"),
        format!(
            "{what}: the plant is unstable ({}), its open-loop prediction grows like \
             |λ|^N = {growth:.1e} over the horizon N = {n}, beyond what the QP can carry \
             even pre-stabilised by the LQR gain",
            unstable_modes(&problem.a)
        ),
        format!(
            "shorten the horizon N (|λ|^N below about 1e{}), or sample faster (a smaller dt \
             brings |λ| towards 1), or use f64 (`codegen: {{scalar: f64}}`) if the controller \
             is f32",
            if problem.codegen.scalar == crate::problem::Scalar::F32 {
                7
            } else {
                14
            }
        ),
    ))
}

fn qp_error(problem: &Problem, analysis: &Analysis, e: QpError) -> SpecError {
    if matches!(e, QpError::HessianNotPositiveDefinite)
        && let Some(err) = unstable_horizon_error(problem, analysis, &e.to_string())
    {
        return err;
    }
    let path = match (&e, &problem.constraints.terminal) {
        (
            QpError::InvariantSetNotFinite { .. }
            | QpError::InvariantSetTooCostly { .. }
            | QpError::InvariantSetNoAdmissibleTarget,
            _,
        ) => "constraints.terminal",
        (QpError::SingularEquality, Terminal::Equality) => "constraints.terminal",
        // H = 2 (Γ'QΓ + R̃ + move terms) >= 2 R̃: it loses definiteness in floating
        // point only when R is negligible next to the rest.
        (QpError::HessianNotPositiveDefinite, _) => "R",
        (QpError::Estimator(_), _) => "estimator",
        _ => "",
    };
    if matches!(e, QpError::HessianNotPositiveDefinite) {
        return SpecError::new(
            path,
            analysis.loc(path),
            format!("{e}: R is too small next to the weights on the predicted states (Q, P)"),
            "raise R (or lower Q and P) so that the weights span fewer orders of magnitude",
        );
    }
    let hint = match e {
        QpError::InvariantSetNotFinite { .. } | QpError::InvariantSetTooCostly { .. } => {
            crate::qp::invariant_hint(problem)
        }
        QpError::InvariantSetNoAdmissibleTarget => {
            "make every setpoint's steady state lie strictly inside the constraints"
        }
        _ => "check the scaling of the model and weights",
    };
    SpecError::new(path, analysis.loc(path), e.to_string(), hint)
}

/// Compile spec bytes into the parametric QP.
pub fn compile_bytes(bytes: &[u8]) -> Result<Compiled, SpecError> {
    compile_bytes_in(bytes, None)
}

/// [`compile_bytes`] for a spec in the folder `base`, against which its data files
/// are found (`None`: a data file is an error).
pub fn compile_bytes_in(bytes: &[u8], base: Option<&Path>) -> Result<Compiled, SpecError> {
    let (problem, analysis) = spec::load_bytes_in(bytes, base)?;
    finish(problem, analysis)
}

/// Compile a spec file into the parametric QP (read with [`read_spec_file`]); its
/// data files are found in its folder.
pub fn compile_file(path: &Path) -> Result<Compiled, SpecError> {
    compile_bytes_in(&read_spec_file(path)?, Some(spec::folder_of(path)))
}

/// Reads a spec file, at most [`spec::MAX_FILE_BYTES`] of it: only a regular file (or
/// a link to one) is read. A device (`/dev/zero`), a FIFO, a socket or a folder is
/// refused before it is opened, so nothing blocks waiting for a writer; the file is
/// then checked again on the open handle and read through a reader that stops one
/// byte past the limit, so a file that grows (or a special file swapped in) cannot
/// make the read unbounded.
pub fn read_spec_file(path: &Path) -> Result<Vec<u8>, SpecError> {
    use std::io::Read;
    let cannot = |e: std::io::Error| {
        SpecError::new(
            "",
            None,
            format!("cannot read {}: {e}", path.display()),
            "check the path of the spec file",
        )
    };
    let not_regular = |meta: &std::fs::Metadata| {
        SpecError::new(
            "",
            None,
            format!(
                "{} is {}, not a regular file",
                path.display(),
                file_kind(meta)
            ),
            "give the path of a spec file (mpc-gen does not read specs from devices, pipes or folders)",
        )
    };
    let too_big = |len: Option<u64>| {
        SpecError::new(
            "",
            None,
            match len {
                Some(len) => format!(
                    "the file is {len} bytes, more than the limit of {} bytes",
                    spec::MAX_FILE_BYTES
                ),
                None => format!(
                    "the file holds more than the limit of {} bytes",
                    spec::MAX_FILE_BYTES
                ),
            },
            "a spec is a small text file; check that this is the right file",
        )
    };
    let limit = spec::MAX_FILE_BYTES as u64;
    let meta = std::fs::metadata(path).map_err(cannot)?;
    if !meta.is_file() {
        return Err(not_regular(&meta));
    }
    if meta.len() > limit {
        return Err(too_big(Some(meta.len())));
    }
    let file = std::fs::File::open(path).map_err(cannot)?;
    let meta = file.metadata().map_err(cannot)?;
    if !meta.is_file() {
        return Err(not_regular(&meta));
    }
    let mut bytes = Vec::with_capacity(meta.len().min(limit) as usize);
    file.take(limit + 1)
        .read_to_end(&mut bytes)
        .map_err(cannot)?;
    if bytes.len() as u64 > limit {
        return Err(too_big(None));
    }
    Ok(bytes)
}

/// What kind of file `meta` describes, for messages.
fn file_kind(meta: &std::fs::Metadata) -> &'static str {
    let t = meta.file_type();
    if t.is_dir() {
        return "a folder";
    }
    #[cfg(unix)]
    {
        use std::os::unix::fs::FileTypeExt;
        if t.is_char_device() {
            return "a character device";
        }
        if t.is_block_device() {
            return "a block device";
        }
        if t.is_fifo() {
            return "a FIFO (named pipe)";
        }
        if t.is_socket() {
            return "a socket";
        }
    }
    "a special file"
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
        let input_rows = qp
            .rows
            .iter()
            .any(|r| matches!(r, qp::RowKind::UMin { stage, .. } | qp::RowKind::UMax { stage, .. } | qp::RowKind::DuMin { stage, .. } | qp::RowKind::DuMax { stage, .. } if *stage >= 1));
        if input_rows && map.cond_plain > crate::bake::PRESTAB_PLAIN_LIMIT {
            out.push(warn(
                "N",
                format!(
                    "the plain conditioning {:.3e} exceeds {:.0e}: a state from which the \
                     bounded inputs cannot hold the unstable modes ({}) saturates the inputs \
                     of many stages, and such a working set is that ill-conditioned in any \
                     basis; every step checks its own error estimate and such steps report \
                     status 1 (ill-conditioned) instead of 0; a shorter N or a smaller dt \
                     makes them rarer",
                    map.cond_plain,
                    crate::bake::PRESTAB_PLAIN_LIMIT,
                    unstable_modes(&problem.a)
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
            "N",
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
            "A",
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
    let qp = qp::build(&problem).map_err(|e| qp_error(&problem, &analysis, e))?;
    check_bakeable(&problem, &analysis, &qp)?;
    analysis
        .warnings
        .extend(conditioning_warnings(&problem, &qp));
    Ok(Compiled {
        problem,
        analysis,
        qp,
    })
}

/// The spec key most responsible for a baked array that does not fit the QP
/// routine's range, with what the array holds.
fn baked_array_key(problem: &Problem, array: &str) -> (&'static str, &'static str) {
    let c = &problem.constraints;
    match array {
        "d_c" | "d_lo" | "d_m" | "d_prim" | "gram" => {
            let key = match (c.soft.x, c.soft.y) {
                (Some(_), _) | (_, Some(_)) => "constraints.soft",
                _ => "constraints",
            };
            (key, "the constraint rows' constants")
        }
        "z0_c" | "z0_m" | "t_mat" | "gain_c" | "gain_m" => {
            ("R", "the unconstrained minimiser and the Hessian's factor")
        }
        "u_min" | "u_max" => ("constraints.u", "the input bounds"),
        "du_min" | "du_max" => ("constraints.du", "the move bounds"),
        "u_prev0" => ("simulation.u_prev", "u(-1) at start-up"),
        "traj_points" => ("trajectory.points", "the trajectory's setpoints"),
        a if a.starts_with("est_") => ("estimator", "the Kalman filter's data"),
        _ => ("", "a baked value"),
    }
}

/// Bakes the QP as generation does and checks that every value the emitters write
/// fits the controller's scalar type and the QP routine's range (`THETA_MAX`, 1e100 in
/// f64, 1e15 in f32, for everything but the input and move bounds), so that `check`
/// and generation give the same verdict on every spec, at the key responsible.
fn check_bakeable(
    problem: &Problem,
    analysis: &Analysis,
    qp: &ParametricQp,
) -> Result<(), SpecError> {
    use crate::bake::BakeError;
    use crate::problem::Scalar;
    let fail = |array: &str, why: String| {
        let (key, what) = baked_array_key(problem, array);
        // In the plain basis of an unstable plant the arrays grow like |λ|^N.
        if qp.u_map.is_none()
            && let Some(err) = unstable_horizon_error(
                problem,
                analysis,
                &format!("{what} (the baked array `{array}`) {why}"),
            )
        {
            return err;
        }
        SpecError::new(
            key,
            analysis.loc(key),
            format!("{what} (the baked array `{array}`) {why}"),
            "the model, weights or bounds span too many orders of magnitude: scale states and inputs to similar sizes, and keep weights and soft-constraint penalties within a few decades of each other",
        )
    };
    let baked = match crate::bake::bake(qp, problem) {
        Ok(b) => b,
        Err(BakeError::NonFinite(array)) => {
            return Err(fail(
                array,
                "exceed the range the generated QP routine can carry (|value| <= 1e100)".into(),
            ));
        }
        Err(BakeError::Certify(what, hint)) => {
            let key = "codegen.iteration_bound";
            return Err(SpecError::new(key, analysis.loc(key), what, hint));
        }
        Err(BakeError::HessianNotPositiveDefinite) => {
            return Err(qp_error(
                problem,
                analysis,
                QpError::HessianNotPositiveDefinite,
            ));
        }
        Err(e) => {
            return Err(SpecError::new(
                "",
                None,
                e.to_string(),
                "this is a bug of mpc-gen; please report it with the spec",
            ));
        }
    };
    let f32_scalar = problem.codegen.scalar == Scalar::F32;
    let limit = if f32_scalar {
        f64::from(crate::kernel::f32k::THETA_MAX)
    } else {
        crate::kernel::f64k::THETA_MAX
    };
    let fits = |v: f64, bound: bool| {
        if bound && v.is_infinite() {
            return true;
        }
        let finite = v.is_finite() && (!f32_scalar || (v as f32).is_finite());
        finite && (bound || v.abs() <= limit)
    };
    let mut arrays: Vec<(&str, bool, Vec<f64>)> = Vec::new();
    let bound = |n: &str| matches!(n, "u_min" | "u_max" | "du_min" | "du_max");
    for a in &baked.reals {
        arrays.push((a.name, bound(a.name), a.values.clone()));
    }
    if let Some(f) = &baked.filter {
        for a in &f.reals {
            arrays.push((a.name, false, a.values.clone()));
        }
    }
    if baked.unconstrained() {
        let (k, k0) = baked.gain();
        arrays.push(("gain_m", false, k));
        arrays.push(("gain_c", false, k0));
    }
    arrays.push(("u_prev0", true, baked.u_prev0.clone()));
    if let Some(t) = &problem.trajectory {
        arrays.push((
            "traj_points",
            true,
            t.points.iter().flat_map(|p| p.iter().copied()).collect(),
        ));
    }
    for (name, bound, values) in &arrays {
        if let Some(v) = values.iter().find(|&&v| !fits(v, *bound)) {
            let range = if f32_scalar && *bound {
                "does not fit a float".to_owned()
            } else {
                format!(
                    "hold {}, beyond the range the generated QP routine can carry in {} (|value| <= {})",
                    crate::spec::error::num(*v),
                    if f32_scalar { "f32" } else { "f64" },
                    crate::spec::error::num(limit)
                )
            };
            return Err(fail(name, range));
        }
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    fn loaded(a: &str, horizon: usize) -> (Problem, Analysis) {
        let text = format!(
            "name: t\nA: {a}\nB: [[0.0], [1.0]]\nC: [[1.0, 0.0]]\nQ: 1.0\nR: 1.0\nN: {horizon}\n\
             constraints:\n  y: {{min: [-10.0], max: [10.0]}}\n  u: {{min: [-1.0], max: [1.0]}}\n"
        );
        spec::load_bytes(text.as_bytes()).expect("loads")
    }

    /// An H that is not positive definite on an unstable plant with a long horizon is
    /// the horizon's fault: the error names N (with its line), the unstable modes
    /// (a complex pair here) and what to change, never the model's scaling or R.
    #[test]
    fn an_unstable_horizon_error_names_n_and_the_modes() {
        let (p, an) = loaded("[[1.2, 0.6], [-0.6, 1.2]]", 150);
        let e = qp_error(&p, &an, QpError::HessianNotPositiveDefinite);
        let shown = e.to_string();
        assert_eq!(e.path, "N", "{shown}");
        assert!(e.loc.is_some(), "{shown}");
        assert!(
            shown.contains("λ = 1.2000 ± 0.6000i (|λ| 1.3416)"),
            "{shown}"
        );
        assert!(shown.contains("N = 150"), "{shown}");
        assert!(
            shown.contains("shorten the horizon N") && shown.contains("smaller dt"),
            "{shown}"
        );
        assert!(
            !shown.contains("scaling") && !shown.contains("raise R"),
            "{shown}"
        );
        // A stable plant (or a short horizon) keeps the R error.
        for (a, horizon) in [
            ("[[0.9, 0.1], [0.0, 0.8]]", 150),
            ("[[1.2, 0.6], [-0.6, 1.2]]", 5),
        ] {
            let (p, an) = loaded(a, horizon);
            let e = qp_error(&p, &an, QpError::HessianNotPositiveDefinite);
            assert_eq!(e.path, "R", "{e}");
        }
    }
}
