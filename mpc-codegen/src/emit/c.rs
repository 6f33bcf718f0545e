//! The C emitter: a baked controller → `<name>.h` and `<name>.c` (REFERENCE §4), C99 that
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
//! program (the API, the functions and the model arrays `<name>_model_a` ..., which the
//! header's macros `<NAME>_MODEL_A` ... name, carries the controller's prefix); all
//! mutable state lives in `<name>_workspace`. With `scalar: f32` the code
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
/// The state estimator in C (REFERENCE §5), with the same placeholder prefixes.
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

/// One array of the model (API: declared `extern const` in the header, defined in the
/// `.c`), `<name>_<symbol>[<size>]`, with the macro `<NAME>_<field>` naming it: the linker
/// sees only the lowercase prefix of the API's functions, the user writes the documented
/// upper-case name.
#[derive(Serialize)]
struct CModel {
    field: &'static str,
    /// The exported symbol's suffix ([`model_symbol`]).
    symbol: String,
    /// The length as an expression of the header's dimension macros.
    size: String,
    doc: String,
    body: String,
}

/// The exported name of a model array after `<name>_`: `model_` and the field's last
/// word in lower case (`MODEL_A` → `model_a`, `EST_L` → `model_l`). None of the `.c`'s
/// other identifiers is `<name>_` followed by one of these words, nor ends in one of
/// them after `_` (the estimator's own copy of L is `<name>_est_l`, and `model_est_l`
/// would end like it: the test `generated_c_names_are_injective`).
fn model_symbol(field: &str) -> String {
    let word = field.rsplit_once('_').map_or(field, |(_, w)| w);
    format!("model_{}", word.to_ascii_lowercase())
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

/// The REFERENCE §5 measurement side's arrays and workspace fields (the filter's data,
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

/// The controller's model as API arrays (REFERENCE §4), row-major like the Rust module's
/// `MODEL_A`..`MODEL_D`: the discrete-time A, B, C, D; with measured disturbances Bv
/// and Dv; with an estimator its disturbance model Bd, Cd and its gain L. An array
/// that would be empty (C has none) is left out.
fn model_arrays(problem: &Problem) -> Result<Vec<CModel>, EmitError> {
    let upper = problem.name.to_uppercase();
    let dim = |d: &str| format!("{upper}_{d}");
    let row_major = |m: &nalgebra::DMatrix<f64>| -> Vec<f64> {
        (0..m.nrows())
            .flat_map(|i| (0..m.ncols()).map(move |j| m[(i, j)]))
            .collect()
    };
    let mut out = Vec::new();
    let mut push = |field: &'static str,
                    m: &nalgebra::DMatrix<f64>,
                    rows: String,
                    cols: String,
                    doc: String|
     -> Result<(), EmitError> {
        if m.is_empty() {
            return Ok(());
        }
        let a = real_array(&problem.name, field, &doc, &row_major(m), problem, false)?;
        out.push(CModel {
            field,
            symbol: model_symbol(field),
            size: format!("{rows} * {cols}"),
            doc: format!("{doc} ({rows} x {cols}, row-major)"),
            body: a.body,
        });
        Ok(())
    };
    let (nx, nu, ny) = (dim("NX"), dim("NU"), dim("NY"));
    push(
        "MODEL_A",
        &problem.a,
        nx.clone(),
        nx.clone(),
        "A of the discrete-time model x(k+1) = A x(k) + B u(k) (after the zero-order hold of a continuous spec)".into(),
    )?;
    push(
        "MODEL_B",
        &problem.b,
        nx.clone(),
        nu.clone(),
        "B of x(k+1) = A x(k) + B u(k)".into(),
    )?;
    push(
        "MODEL_C",
        &problem.c,
        ny.clone(),
        nx.clone(),
        "C of y(k) = C x(k) + D u(k)".into(),
    )?;
    push(
        "MODEL_D",
        &problem.d,
        ny.clone(),
        nu.clone(),
        "D of y(k) = C x(k) + D u(k)".into(),
    )?;
    if let Some(m) = &problem.measured {
        let nv = dim("NV");
        push(
            "MODEL_BV",
            &m.bv,
            nx.clone(),
            nv.clone(),
            "Bv of the measured disturbance v(k): x(k+1) = A x(k) + B u(k) + Bv v(k)".into(),
        )?;
        push(
            "MODEL_DV",
            &m.dv,
            ny.clone(),
            nv,
            "Dv of the measured disturbance v(k): y(k) = C x(k) + D u(k) + Dv v(k)".into(),
        )?;
    }
    if let Some(e) = &problem.estimator {
        let nd = dim("ND");
        push(
            "EST_BD",
            &e.bd,
            nx.clone(),
            nd.clone(),
            "the estimator's disturbance model: Bd of x(k+1) = A x(k) + B u(k) + Bd d(k), d(k+1) = d(k)".into(),
        )?;
        push(
            "EST_CD",
            &e.cd,
            ny.clone(),
            nd.clone(),
            "the estimator's disturbance model: Cd of y(k) = C x(k) + D u(k) + Cd d(k)".into(),
        )?;
        push(
            "EST_L",
            &e.l,
            format!("({nx} + {nd})"),
            ny,
            "the estimator's steady-state Kalman gain L of the augmented state z = [x; d]: z(k) = z-(k) + L (y(k) - [C, Cd] z-(k) - Dv v(k))".into(),
        )?;
    }
    Ok(out)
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
        // Step indices are 64-bit on every target (`unsigned long` is 32 bits on most
        // microcontrollers and would wrap a start beyond 2^32 to a small step).
        let starts: Vec<String> = t.starts.iter().map(|s| format!("UINT64_C({s})")).collect();
        arrays.push(CArray {
            ctype: "uint64_t".into(),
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
    let kernel_text = prefixed(&kernel::footprint_text(
        KERNEL_C_SOURCE,
        baked.footprint(),
        "/* @small { */",
        "/* @small } */",
    ));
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
    // The spec's names and units (REFERENCE §1), made safe for a C comment.
    ctx.insert("x_names", &super::signal_lines(problem, "x"));
    ctx.insert("u_names", &super::signal_lines(problem, "u"));
    ctx.insert("y_names", &super::signal_lines(problem, "y"));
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
    ctx.insert(
        "split",
        match scalar {
            Scalar::F64 => "134217729.0",
            Scalar::F32 => "4097.0f",
        },
    );
    ctx.insert("gram", &dim(kernel::f64k::DIM_GRAM));
    ctx.insert("prim_nnz", &dim(kernel::f64k::DIM_PRIM_NNZ));
    ctx.insert("nseed", &dim(kernel::f64k::DIM_NSEED));
    ctx.insert("err_bound", &(dim(kernel::f64k::DIM_ERR_BOUND) & 1));
    ctx.insert("warm_cap", &(dim(kernel::f64k::DIM_ERR_BOUND) >> 1));
    ctx.insert(
        "small",
        &(baked.footprint() == crate::problem::Footprint::Small),
    );
    ctx.insert("ncol_e", &dim(kernel::f64k::DIM_NCOL_E));
    ctx.insert("arrays", &arrays);
    ctx.insert("model", &model_arrays(problem)?);
    ctx.insert("work", &work);
    ctx.insert("kernel", &kernel_text);
    ctx.insert("estimator", &estimator_text);
    ctx.insert("nd", &d.nd);
    ctx.insert("nv", &d.nv);
    ctx.insert("ns", &d.n_state);
    ctx.insert("has_est", &baked.filter.is_some());
    ctx.insert("frontend", &frontend);
    ctx.insert("fingerprint", FINGERPRINT_PLACEHOLDER);

    let header = render("controller.h", HEADER_TEMPLATE, &ctx)?;
    let source = render("controller.c", SOURCE_TEMPLATE, &ctx)?;
    // The fingerprint of the pair: a hash of both texts (with the placeholder in
    // place), written into both, so that a header and a source of different runs
    // disagree on it (the source's `#error` check).
    let print = fingerprint(&header, &source);
    Ok((
        header.replace(FINGERPRINT_PLACEHOLDER, &print),
        source.replace(FINGERPRINT_PLACEHOLDER, &print),
    ))
}

/// What the templates hold where the fingerprint goes, before it is known.
const FINGERPRINT_PLACEHOLDER: &str = "MPC_GEN_FINGERPRINT_PLACEHOLDER";

/// The pair's fingerprint as a C constant: 32-bit FNV-1a of the header, a NUL and
/// the source, `0x%08xUL` (an `unsigned long` fits 32 bits on every C target).
fn fingerprint(header: &str, source: &str) -> String {
    let mut h: u32 = 0x811c_9dc5;
    for b in header.bytes().chain([0u8]).chain(source.bytes()) {
        h ^= u32::from(b);
        h = h.wrapping_mul(0x0100_0193);
    }
    format!("0x{h:08x}UL")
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

    /// The `.h` and `.c` of a spec, through the whole pipeline.
    fn emit_spec(text: &str) -> (String, String) {
        let c = crate::pipeline::compile_bytes(text.as_bytes()).expect("the spec compiles");
        let baked = crate::bake::bake(&c.qp, &c.problem).expect("bakes");
        emit(&c.problem, &baked).expect("emits")
    }

    const PLANT: &str = "name: tt
A: [[1.0, 0.1], [0.0, 1.0]]
B: [[0.0], [0.1]]
C: [[1.0, 0.0]]
Q: {diag: [1.0, 1.0]}
R: 1.0
N: 10
constraints:
  u: {min: -1, max: 1}
";

    /// A fresh folder for one test's C files.
    fn scratch(label: &str) -> std::path::PathBuf {
        let dir = std::env::temp_dir().join(format!("mpc-gen-c-{label}-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&dir);
        std::fs::create_dir_all(&dir).expect("temp dir");
        dir
    }

    /// Issue 14, item 8: the trajectory's start steps and the step index are 64-bit
    /// on every target. A start at 2^33 compiles cleanly for a 32-bit Cortex-M
    /// (where `unsigned long` is 32 bits and turned it into 0), and on the host the
    /// reference at k = 0 is the first point, at 2^33 the second.
    #[test]
    fn step_indices_are_64_bit_on_every_target() {
        use crate::engine::compiled::{has_c_library, have_tool, optional_tool};
        let spec =
            format!("{PLANT}trajectory: {{points: [[1.0], [2.0]], times: [0, 8589934592]}}\n");
        let (h, c) = emit_spec(&spec);
        for text in [&h, &c] {
            assert!(
                !text.contains("unsigned long k") && !text.contains("unsigned long tt_traj"),
                "a long-typed step index"
            );
        }
        assert!(h.contains("#include <stdint.h>") && h.contains("void tt_reference(uint64_t k"));
        assert!(
            c.contains("static const uint64_t tt_traj_starts[2]")
                && c.contains("UINT64_C(8589934592)")
        );
        let dir = scratch("u64");
        std::fs::write(dir.join("tt.h"), &h).expect("write");
        std::fs::write(dir.join("tt.c"), &c).expect("write");
        let m4f = [
            "-mcpu=cortex-m4",
            "-mthumb",
            "-mfloat-abi=hard",
            "-mfpu=fpv4-sp-d16",
        ];
        if optional_tool(
            have_tool("arm-none-eabi-gcc") && has_c_library("arm-none-eabi-gcc", &m4f),
            "arm-none-eabi-gcc with newlib",
            "the 32-bit build of the start steps; Debian: gcc-arm-none-eabi libnewlib-arm-none-eabi",
        ) {
            let out = std::process::Command::new("arm-none-eabi-gcc")
                .args(m4f)
                .args([
                    "-std=c99",
                    "-Wall",
                    "-Wextra",
                    "-pedantic",
                    "-Werror",
                    "-Wconversion",
                    "-c",
                ])
                .arg(dir.join("tt.c"))
                .arg("-o")
                .arg(dir.join("tt_m4.o"))
                .output()
                .expect("runs");
            assert!(
                out.status.success(),
                "{}",
                String::from_utf8_lossy(&out.stderr)
            );
        }
        if optional_tool(have_tool("cc"), "cc", "the host run of the reference") {
            let driver = "#include <stdio.h>\n#include \"tt.h\"\nint main(void)\n{\n    tt_real r[TT_WINDOW];\n    tt_reference(0, r);\n    printf(\"%g \", r[0]);\n    tt_reference(UINT64_C(8589934591), r);\n    printf(\"%g \", r[0]);\n    tt_reference(UINT64_C(8589934592), r);\n    printf(\"%g\\n\", r[0]);\n    return 0;\n}\n";
            std::fs::write(dir.join("main.c"), driver).expect("write");
            let exe = dir.join("main");
            let out = std::process::Command::new("cc")
                .args(["-std=c99", "-O1", "-I"])
                .arg(&dir)
                .arg(dir.join("main.c"))
                .arg(dir.join("tt.c"))
                .arg("-o")
                .arg(&exe)
                .output()
                .expect("runs");
            assert!(
                out.status.success(),
                "{}",
                String::from_utf8_lossy(&out.stderr)
            );
            let run = std::process::Command::new(&exe).output().expect("runs");
            assert_eq!(String::from_utf8_lossy(&run.stdout), "1 1 2\n");
        }
        let _ = std::fs::remove_dir_all(&dir);
    }

    /// Issue 14, item 3 (the C part): a `.c` compiled with the `.h` of another spec
    /// (here: one weight changed, so the sizes and the layout are the same) does not
    /// compile; the pair of one run does.
    #[test]
    fn a_mismatched_header_does_not_compile() {
        use crate::engine::compiled::{have_tool, optional_tool};
        let (h1, c1) = emit_spec(PLANT);
        let (h2, c2) = emit_spec(&PLANT.replace("R: 1.0", "R: 2.0"));
        assert_eq!(emit_spec(PLANT), (h1.clone(), c1.clone()), "deterministic");
        let print = |h: &str| {
            h.lines()
                .find(|l| l.starts_with("#define TT_FINGERPRINT "))
                .map(str::to_owned)
                .expect("the header defines the fingerprint")
        };
        assert_ne!(print(&h1), print(&h2));
        assert!(!h1.contains(FINGERPRINT_PLACEHOLDER) && !c1.contains(FINGERPRINT_PLACEHOLDER));
        if !optional_tool(have_tool("cc"), "cc", "the mismatched-pair build") {
            return;
        }
        let dir = scratch("pair");
        let build = |h: &str, c: &str| {
            std::fs::write(dir.join("tt.h"), h).expect("write");
            std::fs::write(dir.join("tt.c"), c).expect("write");
            std::process::Command::new("cc")
                .args(["-std=c99", "-c"])
                .arg(dir.join("tt.c"))
                .arg("-o")
                .arg(dir.join("tt.o"))
                .output()
                .expect("runs")
        };
        assert!(build(&h1, &c1).status.success());
        assert!(build(&h2, &c2).status.success());
        for (h, c) in [(&h2, &c1), (&h1, &c2)] {
            let out = build(h, c);
            assert!(!out.status.success(), "a mismatched pair compiled");
            let err = String::from_utf8_lossy(&out.stderr);
            assert!(
                err.contains("tt.h was not generated together with this tt.c"),
                "{err}"
            );
        }
        let _ = std::fs::remove_dir_all(&dir);
    }

    /// Issue 14, item 9: the identifiers of two controllers never coincide. Every C
    /// identifier the emitter writes is `<name>_<suffix>` or `<NAME>_<SUFFIX>`; names
    /// `a` and `a_<x>` collide exactly when some suffix is `<x>_<another suffix>`.
    /// Over every suffix the examples produce (f64 and f32), each such `<x>` must be a
    /// name ending the front end refuses, so that no two accepted names collide.
    #[test]
    fn generated_c_names_are_injective() {
        use crate::spec::schema::RESERVED_NAME_ENDINGS;
        let dir = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../examples");
        let mut lower = std::collections::BTreeSet::new();
        let mut upper = std::collections::BTreeSet::new();
        let mut paths: Vec<_> = std::fs::read_dir(&dir)
            .expect("examples")
            .map(|e| e.expect("entry").path())
            .filter(|p| p.extension().is_some_and(|e| e == "yaml"))
            .collect();
        paths.sort();
        for path in &paths {
            let text = std::fs::read_to_string(path).expect("readable");
            for scalar in ["f64", "f32"] {
                let Ok(c) = crate::pipeline::compile_bytes_in(text.as_bytes(), Some(&dir)) else {
                    panic!("{} compiles", path.display());
                };
                let mut problem = c.problem.clone();
                problem.codegen.scalar = if scalar == "f32" {
                    Scalar::F32
                } else {
                    Scalar::F64
                };
                let baked = crate::bake::bake(&c.qp, &problem).expect("bakes");
                let Ok((h, src)) = emit(&problem, &baked) else {
                    continue;
                };
                let name = problem.name.clone();
                let up = name.to_uppercase();
                for text in [h, src] {
                    for tok in text.split(|ch: char| !(ch.is_ascii_alphanumeric() || ch == '_')) {
                        if let Some(s) = tok.strip_prefix(&format!("{name}_")) {
                            lower.insert(s.to_owned());
                        }
                        if let Some(s) = tok.strip_prefix(&format!("{up}_")) {
                            upper.insert(s.to_lowercase());
                        }
                    }
                }
            }
        }
        assert!(lower.contains("step") && upper.contains("status_ill_conditioned"));
        let mut clashing = std::collections::BTreeSet::new();
        for set in [&lower, &upper] {
            for a in set.iter() {
                for b in set.iter() {
                    if a.len() > b.len() + 1 && a.ends_with(&format!("_{b}")) {
                        clashing.insert(a[..a.len() - b.len() - 1].to_owned());
                    }
                }
            }
        }
        let base = PLANT.replace("name: tt", "name: NAME");
        for x in &clashing {
            let name = format!("ctl_{x}");
            let e = crate::spec::load_bytes(base.replace("NAME", &name).as_bytes())
                .expect_err("a name whose identifiers could clash");
            assert_eq!(e.path, "name", "{name}: {e}");
            assert!(RESERVED_NAME_ENDINGS.iter().any(|r| x.ends_with(r)), "{x}");
        }
        // `ctl` and `ctl_status` were the pair; names that end in other words
        // stay valid.
        assert!(clashing.contains("status"));
        for ok in ["ctl", "ctl_state", "status_ctl", "speed_tracking"] {
            crate::spec::load_bytes(base.replace("NAME", ok).as_bytes())
                .unwrap_or_else(|e| panic!("{ok}: {e}"));
        }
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
