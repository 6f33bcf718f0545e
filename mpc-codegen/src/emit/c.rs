//! The C emitter: a baked controller → `<name>.h` and `<name>.c` (SPEC §4), C99 that
//! needs nothing beyond the C standard library and allocates nothing.
//!
//! The text comes from tera templates embedded in the binary (`templates/`, autoescape
//! off): `controller.h.tera` (macros, the scalar type, the workspace struct and the
//! prototypes, all documented), `controller.c.tera` (the baked data as `static const`
//! arrays, the API functions and the reference window) and `kernel.c.in`, the C
//! translation of [`crate::kernel`] (same operations in the same order), written with
//! the placeholder prefixes `mpck_` / `MPCK_` that become `<name>_` / `<NAME>_`.
//!
//! Everything that is not API is `static`, so several controllers link into one
//! program; all mutable state lives in `<name>_workspace`. With `scalar: f32` the code
//! is float throughout, with `f`-suffixed literals (clean under `-Wdouble-promotion
//! -Wconversion`). A problem without constraint rows compiles to its affine gain law.
//! The output depends only on the problem and the baked data (same input, same bytes).

use serde::Serialize;

use crate::bake::Baked;
use crate::emit::{MARKER, float_text, float_text_f32};
use crate::kernel;
use crate::problem::{Interpolate, Problem, Scalar};

/// The header template.
const HEADER_TEMPLATE: &str = include_str!("../../templates/controller.h.tera");
/// The source template.
const SOURCE_TEMPLATE: &str = include_str!("../../templates/controller.c.tera");
/// The QP routine in C, with the placeholder prefixes `mpck_` and `MPCK_`.
pub const KERNEL_C_SOURCE: &str = include_str!("../../templates/kernel.c.in");
/// The state estimator in C (SPEC §5), with the same placeholder prefixes.
pub const ESTIMATOR_C_SOURCE: &str = include_str!("../../templates/estimator.c.in");

/// Values per line in the emitted arrays.
const PER_LINE: usize = 4;

/// Why a C controller could not be emitted.
#[derive(Debug, thiserror::Error)]
pub enum EmitError {
    /// A baked value that must be finite is not (or does not fit the scalar type).
    #[error(
        "the baked array `{0}` holds a value that is not finite in the controller's scalar type; the problem is too badly scaled to bake"
    )]
    NonFinite(String),
    /// The baked data does not have the layout the C kernel expects (a bug).
    #[error("internal error: {0}")]
    Layout(String),
    /// A template failed to render (a bug of the emitter).
    #[error("internal error: the C template `{name}` does not render: {cause}")]
    Template {
        /// The template.
        name: &'static str,
        /// The tera error.
        cause: String,
    },
}

/// One `static const` array of the `.c` file.
#[derive(Serialize)]
struct CArray {
    ctype: String,
    field: String,
    len: usize,
    doc: String,
    body: String,
}

/// One array of the workspace.
#[derive(Serialize)]
struct CWork {
    ctype: String,
    field: &'static str,
    len: usize,
    doc: &'static str,
    zero: String,
}

/// A C literal of the controller's scalar type; infinities as `<NAME>_INF`.
fn c_real(x: f64, scalar: Scalar, upper: &str, what: &str) -> Result<String, EmitError> {
    if x.is_nan() {
        return Err(EmitError::NonFinite(what.to_owned()));
    }
    if x.is_infinite() {
        return Ok(if x > 0.0 {
            format!("{upper}_INF")
        } else {
            format!("-{upper}_INF")
        });
    }
    Ok(match scalar {
        Scalar::F64 => float_text(x),
        Scalar::F32 => {
            if !(x as f32).is_finite() {
                return Err(EmitError::NonFinite(what.to_owned()));
            }
            format!("{}f", float_text_f32(x))
        }
    })
}

/// The initialiser body of an array: `PER_LINE` items per line, indented.
fn body(items: &[String]) -> String {
    items
        .chunks(PER_LINE)
        .map(|c| format!("    {}", c.join(", ")))
        .collect::<Vec<_>>()
        .join(",\n")
}

fn real_array(
    name: &str,
    field: &str,
    doc: &str,
    values: &[f64],
    problem: &Problem,
    allow_inf: bool,
) -> Result<CArray, EmitError> {
    let scalar = problem.codegen.scalar;
    let upper = problem.name.to_uppercase();
    if values.is_empty() {
        return Err(EmitError::Layout(format!("the array `{field}` is empty")));
    }
    let items = values
        .iter()
        .map(|&v| {
            if !allow_inf && v.is_infinite() {
                Err(EmitError::NonFinite(field.to_owned()))
            } else {
                c_real(v, scalar, &upper, field)
            }
        })
        .collect::<Result<Vec<_>, _>>()?;
    Ok(CArray {
        ctype: format!("{name}_real"),
        field: field.to_owned(),
        len: values.len(),
        doc: doc.to_owned(),
        body: body(&items),
    })
}

fn render(name: &'static str, template: &str, ctx: &tera::Context) -> Result<String, EmitError> {
    let err = |e: tera::Error| EmitError::Template {
        name,
        cause: format!("{e:?}"),
    };
    let mut t = tera::Tera::new();
    t.autoescape_on(Vec::<&'static str>::new());
    t.add_raw_template(name, template).map_err(err)?;
    t.render(name, ctx).map_err(err)
}

/// The SPEC §5 measurement side's arrays and workspace fields (the filter's data,
/// its state, v and the QP's state part `xs`); returns whether the controller has a
/// measurement side at all. C has no empty arrays: a field of length 0 (no measured
/// disturbance) is declared with one unused element.
fn frontend_arrays(
    problem: &Problem,
    baked: &Baked,
    arrays: &mut Vec<CArray>,
    work: &mut Vec<CWork>,
) -> Result<bool, EmitError> {
    let name = problem.name.as_str();
    let d = &baked.dims;
    let active = baked.filter.is_some() || d.nd + d.nv > 0;
    if !active {
        return Ok(false);
    }
    let real = format!("{name}_real");
    let zero = format!("({name}_real)0");
    if let Some(f) = &baked.filter {
        for a in &f.reals {
            let values = if a.values.is_empty() {
                vec![0.0]
            } else {
                a.values.clone()
            };
            arrays.push(real_array(name, a.name, a.doc, &values, problem, false)?);
        }
        for w in &f.work_reals {
            work.push(CWork {
                ctype: real.clone(),
                field: w.name,
                len: w.len.max(1),
                doc: w.doc,
                zero: zero.clone(),
            });
        }
        for w in &f.work_indices {
            work.push(CWork {
                ctype: "int".into(),
                field: w.name,
                len: w.len.max(1),
                doc: w.doc,
                zero: "0".into(),
            });
        }
    }
    work.push(CWork {
        ctype: real.clone(),
        field: "v_meas",
        len: d.nv.max(1),
        doc: "the measured disturbance v(k), set by _set_measured",
        zero: zero.clone(),
    });
    work.push(CWork {
        ctype: real,
        field: "xs",
        len: d.n_state,
        doc: "the QP parameter's state part (x^, d^, v) of the current step",
        zero,
    });
    Ok(true)
}

/// Emit the controller of `problem` as C: `(<name>.h, <name>.c)`.
pub fn emit(problem: &Problem, baked: &Baked) -> Result<(String, String), EmitError> {
    let scalar = problem.codegen.scalar;
    let name = problem.name.as_str();
    let upper = name.to_uppercase();
    let d = &baked.dims;
    let constrained = !baked.unconstrained();
    let real = match scalar {
        Scalar::F64 => "double",
        Scalar::F32 => "float",
    };

    // The layout the C kernel is written for.
    let names = |v: Vec<&'static str>| v;
    if names(baked.indices.iter().map(|a| a.name).collect()) != kernel::f64k::DATA_INDEX_FIELDS
        || names(baked.reals.iter().map(|a| a.name).collect()) != kernel::f64k::DATA_REAL_FIELDS
        || names(baked.work_indices.iter().map(|a| a.name).collect())
            != kernel::f64k::WORK_INDEX_FIELDS
        || names(baked.work_reals.iter().map(|a| a.name).collect())
            != kernel::f64k::WORK_REAL_FIELDS
    {
        return Err(EmitError::Layout(
            "the baked arrays do not follow the kernel's Data and Work fields".into(),
        ));
    }
    if d.nu == 0 || d.window == 0 || baked.u_prev0.len() != d.nu {
        return Err(EmitError::Layout(format!(
            "unsupported dimensions: {} inputs, window {}, u_prev {}",
            d.nu,
            d.window,
            baked.u_prev0.len()
        )));
    }

    // Baked data.
    let mut arrays = Vec::new();
    let bound = |n: &str| matches!(n, "u_min" | "u_max" | "du_min" | "du_max");
    if constrained {
        for a in baked.indices.iter().filter(|a| a.name != "dims") {
            if a.values.is_empty() || a.values.iter().any(|&v| i32::try_from(v).is_err()) {
                return Err(EmitError::Layout(format!(
                    "the index array `{}` is empty or does not fit an int",
                    a.name
                )));
            }
            let items: Vec<String> = a.values.iter().map(|v| v.to_string()).collect();
            arrays.push(CArray {
                ctype: "int".into(),
                field: a.name.to_owned(),
                len: a.values.len(),
                doc: a.doc.to_owned(),
                body: body(&items),
            });
        }
        for a in &baked.reals {
            arrays.push(real_array(
                name,
                a.name,
                a.doc,
                &a.values,
                problem,
                bound(a.name),
            )?);
        }
    } else {
        let (k, k0) = baked.gain();
        if k.len() != d.nu * d.ntheta || k0.len() != d.nu {
            return Err(EmitError::Layout("the gain law has the wrong size".into()));
        }
        arrays.push(real_array(
            name,
            "gain_c",
            "the law's constant part: the first move of z0_c (nu)",
            &k0,
            problem,
            false,
        )?);
        arrays.push(real_array(
            name,
            "gain_m",
            "the law's gain on theta = (x, u(k-1), r): the first nu rows of z0_m (nu x ntheta, row-major)",
            &k,
            problem,
            false,
        )?);
        for a in baked.reals.iter().filter(|a| bound(a.name)) {
            arrays.push(real_array(name, a.name, a.doc, &a.values, problem, true)?);
        }
    }
    arrays.push(real_array(
        name,
        "u_prev0",
        "u(-1) at start-up (simulation.u_prev)",
        &baked.u_prev0,
        problem,
        false,
    )?);
    let (mut has_trajectory, mut linear, mut npoints) = (false, false, 0usize);
    if let Some(t) = &problem.trajectory {
        has_trajectory = true;
        linear = t.interpolate == Interpolate::Linear;
        npoints = t.points.len();
        if npoints == 0 || t.starts.len() != npoints || t.points.iter().any(|p| p.len() != d.ny) {
            return Err(EmitError::Layout(
                "the trajectory has the wrong shape".into(),
            ));
        }
        let flat: Vec<f64> = t.points.iter().flat_map(|p| p.iter().copied()).collect();
        arrays.push(real_array(
            name,
            "traj_points",
            "the trajectory's setpoints, one row of NY values per point",
            &flat,
            problem,
            false,
        )?);
        let starts: Vec<String> = t.starts.iter().map(|s| format!("{s}UL")).collect();
        arrays.push(CArray {
            ctype: "unsigned long".into(),
            field: "traj_starts".into(),
            len: starts.len(),
            doc: "the step at which each point starts".into(),
            body: body(&starts),
        });
    }

    // The workspace.
    let mut work = Vec::new();
    if constrained {
        for w in &baked.work_indices {
            let ctype = match w.name {
                "active" | "nact" | "tcol" => "int",
                _ => "unsigned char",
            }
            .to_owned();
            work.push(CWork {
                ctype,
                field: w.name,
                len: w.len,
                doc: w.doc,
                zero: "0".into(),
            });
        }
        for w in &baked.work_reals {
            work.push(CWork {
                ctype: format!("{name}_real"),
                field: w.name,
                len: w.len,
                doc: w.doc,
                zero: format!("({name}_real)0"),
            });
        }
        if work.iter().any(|w| w.len == 0) {
            return Err(EmitError::Layout("a workspace array is empty".into()));
        }
    }
    let frontend = frontend_arrays(problem, baked, &mut arrays, &mut work)?;

    let (eps_zero, eps_feas, theta_max, mach_eps) = match scalar {
        Scalar::F64 => (
            float_text(kernel::f64k::EPS_ZERO),
            float_text(kernel::f64k::EPS_FEAS),
            float_text(kernel::f64k::THETA_MAX),
            float_text(f64::EPSILON),
        ),
        Scalar::F32 => (
            format!("{}f", float_text_f32(f64::from(kernel::f32k::EPS_ZERO))),
            format!("{}f", float_text_f32(f64::from(kernel::f32k::EPS_FEAS))),
            format!("{}f", float_text_f32(f64::from(kernel::f32k::THETA_MAX))),
            format!("{}f", float_text_f32(f64::from(f32::EPSILON))),
        ),
    };
    let prefixed = |text: &str| {
        text.replace("mpck_", &format!("{name}_"))
            .replace("MPCK_", &format!("{upper}_"))
    };
    let kernel_text = prefixed(KERNEL_C_SOURCE);
    let estimator_text = if baked.filter.is_some() {
        prefixed(ESTIMATOR_C_SOURCE)
    } else {
        String::new()
    };

    let mut ctx = tera::Context::new();
    ctx.insert("marker", MARKER);
    ctx.insert("version", env!("CARGO_PKG_VERSION"));
    ctx.insert("name", name);
    ctx.insert("NAME", &upper);
    ctx.insert("real", real);
    ctx.insert("nx", &d.nx);
    ctx.insert("nu", &d.nu);
    ctx.insert("ny", &d.ny);
    ctx.insert("horizon", &d.horizon);
    ctx.insert("window", &d.window);
    ctx.insert("nz", &d.nz);
    ctx.insert("nc", &d.nc);
    ctx.insert("neq", &d.neq);
    ctx.insert("nrow", &d.nrow);
    ctx.insert("max_iter", &baked.max_iter);
    let dim = |i: usize| {
        baked
            .indices
            .first()
            .and_then(|a| a.values.get(i))
            .copied()
            .unwrap_or(0)
    };
    ctx.insert("npr", &dim(kernel::f64k::DIM_NPR));
    ctx.insert("ncol", &dim(kernel::f64k::DIM_NCOL));
    ctx.insert("refresh", &kernel::f64k::REFRESH_UPDATES);
    ctx.insert("constrained", &constrained);
    let ill = baked.ill_conditioned(problem.codegen.scalar);
    ctx.insert("ill", &ill);
    ctx.insert("preview", &problem.preview());
    ctx.insert("has_trajectory", &has_trajectory);
    ctx.insert("linear", &linear);
    ctx.insert("npoints", &npoints);
    ctx.insert("eps_zero", &eps_zero);
    ctx.insert("eps_feas", &eps_feas);
    ctx.insert("theta_max", &theta_max);
    ctx.insert("mach_eps", &mach_eps);
    ctx.insert("gram", &dim(kernel::f64k::DIM_GRAM));
    ctx.insert("prim_nnz", &dim(kernel::f64k::DIM_PRIM_NNZ));
    ctx.insert("nseed", &dim(kernel::f64k::DIM_NSEED));
    ctx.insert("arrays", &arrays);
    ctx.insert("work", &work);
    ctx.insert("kernel", &kernel_text);
    ctx.insert("estimator", &estimator_text);
    ctx.insert("nd", &d.nd);
    ctx.insert("nv", &d.nv);
    ctx.insert("ns", &d.n_state);
    ctx.insert("has_est", &baked.filter.is_some());
    ctx.insert("frontend", &frontend);

    let header = render("controller.h", HEADER_TEMPLATE, &ctx)?;
    let source = render("controller.c", SOURCE_TEMPLATE, &ctx)?;
    Ok((header, source))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn literals() {
        assert_eq!(c_real(0.1, Scalar::F64, "A", "t").unwrap(), "0.1");
        assert_eq!(c_real(1.0, Scalar::F32, "A", "t").unwrap(), "1.0f");
        assert_eq!(
            c_real(f64::INFINITY, Scalar::F64, "A", "t").unwrap(),
            "A_INF"
        );
        assert_eq!(
            c_real(f64::NEG_INFINITY, Scalar::F32, "A", "t").unwrap(),
            "-A_INF"
        );
        assert!(c_real(1e300, Scalar::F32, "A", "t").is_err());
        assert!(c_real(f64::NAN, Scalar::F64, "A", "t").is_err());
    }

    #[test]
    fn kernel_uses_only_placeholder_prefixes() {
        // Every identifier the C kernel defines is static and carries the placeholder.
        for line in KERNEL_C_SOURCE.lines() {
            if line.starts_with("static ") {
                assert!(line.contains(" mpck_"), "{line}");
            }
        }
        assert!(!KERNEL_C_SOURCE.contains("malloc"));
    }
}
