//! The Rust emitter: a baked controller → one `no_std`, allocation-free, safe Rust
//! module (`<name>.rs`), also what `mpc!` expands to.
//!
//! The module holds the baked data as `static` arrays, a `Controller` type whose
//! fields are the whole workspace, the reference-window helper for the spec's
//! trajectory, and the QP kernel (`crate::kernel`'s source, verbatim) in a submodule.
//! The items are built with `quote` and laid out by `prettyplease` (feature `pretty`;
//! without it, as one token stream's text: `mpc!` tokenizes it anyway); the kernel is
//! appended as text so that its comments (the algorithm's description) survive.

use proc_macro2::{Literal, TokenStream};
use quote::{format_ident, quote};

use crate::bake::Baked;
use crate::emit::{MARKER, float_text, float_text_f32};
use crate::kernel;
use crate::problem::{Interpolate, Problem, Scalar};

/// Why a controller could not be emitted.
#[derive(Debug, thiserror::Error)]
pub enum EmitError {
    /// A baked value that must be finite is not.
    #[error(
        "the baked array `{0}` holds a non-finite value; the problem is too badly scaled to bake"
    )]
    NonFinite(String),
    /// The generated tokens did not form a Rust file (a bug of the emitter).
    #[error("internal error: the emitted Rust does not parse: {0}")]
    Parse(String),
}

/// A float literal of the controller's scalar type (infinite bounds as the type's
/// `INFINITY`).
fn real_lit(x: f64, scalar: Scalar) -> TokenStream {
    if x.is_infinite() {
        return if x > 0.0 {
            quote!(Real::INFINITY)
        } else {
            quote!(Real::NEG_INFINITY)
        };
    }
    let text = match scalar {
        Scalar::F64 => float_text(x),
        Scalar::F32 => float_text_f32(x),
    };
    let neg = text.starts_with('-');
    let body = text.trim_start_matches('-');
    // The text is the shortest round-trip form, always with a '.' or an exponent.
    let lit: TokenStream = body.parse().unwrap_or_else(|_| quote!(0.0));
    if neg { quote!(-#lit) } else { lit }
}

fn real_array(
    name: &str,
    values: &[f64],
    scalar: Scalar,
    allow_inf: bool,
) -> Result<TokenStream, EmitError> {
    if !allow_inf && values.iter().any(|v| !v.is_finite()) {
        return Err(EmitError::NonFinite(name.to_owned()));
    }
    if values.iter().any(|v| v.is_nan()) {
        return Err(EmitError::NonFinite(name.to_owned()));
    }
    let items: Vec<TokenStream> = values.iter().map(|&v| real_lit(v, scalar)).collect();
    Ok(quote!([#(#items),*]))
}

fn usize_lit(v: usize) -> Literal {
    Literal::usize_unsuffixed(v)
}

/// Emit the controller module of `problem` as Rust source text.
pub fn emit(problem: &Problem, baked: &Baked) -> Result<String, EmitError> {
    let scalar = problem.codegen.scalar;
    let d = &baked.dims;
    let (nx, nu, ny, horizon, window) = (d.nx, d.nu, d.ny, d.horizon, d.window);
    let real_ty = match scalar {
        Scalar::F64 => quote!(f64),
        Scalar::F32 => quote!(f32),
    };
    let (eps_zero, eps_feas, theta_max) = match scalar {
        Scalar::F64 => (
            kernel::f64k::EPS_ZERO,
            kernel::f64k::EPS_FEAS,
            kernel::f64k::THETA_MAX,
        ),
        Scalar::F32 => (
            f64::from(kernel::f32k::EPS_ZERO),
            f64::from(kernel::f32k::EPS_FEAS),
            f64::from(kernel::f32k::THETA_MAX),
        ),
    };

    // Baked data as statics.
    let mut statics = Vec::new();
    let mut data_fields = Vec::new();
    for a in &baked.indices {
        let id = format_ident!("{}", a.name.to_uppercase());
        let field = format_ident!("{}", a.name);
        let len = usize_lit(a.values.len());
        let vals = a.values.iter().map(|&v| usize_lit(v));
        let doc = format!(" {}", a.doc);
        statics.push(quote! {
            #[doc = #doc]
            static #id: [usize; #len] = [#(#vals),*];
        });
        data_fields.push(quote!(#field: &#id));
    }
    for a in &baked.reals {
        let id = format_ident!("{}", a.name.to_uppercase());
        let field = format_ident!("{}", a.name);
        let len = usize_lit(a.values.len());
        let bound = matches!(a.name, "u_min" | "u_max" | "du_min" | "du_max");
        let vals = real_array(a.name, &a.values, scalar, bound)?;
        let doc = format!(" {}", a.doc);
        statics.push(quote! {
            #[doc = #doc]
            static #id: [Real; #len] = #vals;
        });
        data_fields.push(quote!(#field: &#id));
    }

    // The workspace: one array per Work field.
    let mut ws_decl = Vec::new();
    let mut ws_init = Vec::new();
    let mut work_fields = Vec::new();
    let kernel_work = baked
        .work_indices
        .iter()
        .map(|w| (w, true))
        .chain(baked.work_reals.iter().map(|w| (w, false)));
    let mut ws_reset = Vec::new();
    for (w, is_index) in kernel_work {
        let (decl, init, field) = work_field(w, is_index, None);
        ws_decl.push(decl);
        ws_init.push(init);
        work_fields.push(field);
        let f = format_ident!("{}", w.name);
        let zero = if is_index { quote!(0) } else { quote!(0.0) };
        ws_reset.push(quote!(self.#f.fill(#zero);));
    }
    let u_prev0 = real_array("u_prev0", &baked.u_prev0, scalar, false)?;
    let model = model_statics(problem, scalar)?;

    // The reference window.
    let reference = match &problem.trajectory {
        None => quote! {
            /// Fills `r` with the reference window r(k), ..., r(k+N): the spec has no
            /// trajectory, so the reference is zero.
            pub fn reference(k: u64, r: &mut [Real; WINDOW]) {
                let _ = k;
                for v in r.iter_mut() {
                    *v = 0.0;
                }
            }
        },
        Some(t) => {
            let npts = usize_lit(t.points.len());
            let flat: Vec<f64> = t.points.iter().flat_map(|p| p.iter().copied()).collect();
            let pts_len = usize_lit(flat.len());
            let pts = real_array("trajectory points", &flat, scalar, false)?;
            let starts = t.starts.iter().map(|&s| Literal::u64_unsuffixed(s));
            let linear = t.interpolate == Interpolate::Linear;
            let blend = if linear {
                quote! {
                    let (Some(s0), Some(s1)) = (TRAJ_STARTS.get(i), TRAJ_STARTS.get(i + 1)) else {
                        return;
                    };
                    let f = (k as Real - *s0 as Real) / (*s1 as Real - *s0 as Real);
                    let next = TRAJ_POINTS.chunks_exact(NY).nth(i + 1);
                    if let (Some(p0), Some(p1)) = (here, next) {
                        for ((o, a), b) in out.iter_mut().zip(p0).zip(p1) {
                            *o = *a + (*b - *a) * f;
                        }
                    }
                }
            } else {
                quote! {
                    if let Some(p0) = here {
                        for (o, v) in out.iter_mut().zip(p0) {
                            *o = *v;
                        }
                    }
                }
            };
            quote! {
                /// The trajectory's setpoints, one row of NY values per point.
                static TRAJ_POINTS: [Real; #pts_len] = #pts;
                /// The step at which each point starts.
                static TRAJ_STARTS: [u64; #npts] = [#(#starts),*];

                /// r(k) of the spec's trajectory into `out` (NY values).
                fn reference_at(k: u64, out: &mut [Real]) {
                    let count = TRAJ_STARTS.partition_point(|&s| s <= k);
                    let i = count.saturating_sub(1);
                    let here = TRAJ_POINTS.chunks_exact(NY).nth(i);
                    if i + 1 >= TRAJ_STARTS.len() {
                        if let Some(p) = here {
                            for (o, v) in out.iter_mut().zip(p) {
                                *o = *v;
                            }
                        }
                        return;
                    }
                    #blend
                }

                /// Fills `r` with the reference window r(k), ..., r(k+N) of the spec's
                /// trajectory (the last point holds after its start).
                pub fn reference(k: u64, r: &mut [Real; WINDOW]) {
                    for (j, rj) in r.chunks_exact_mut(NY).enumerate() {
                        reference_at(k.saturating_add(j as u64), rj);
                    }
                }
            }
        }
    };

    if baked.unconstrained() {
        return emit_gain_law(problem, baked, reference);
    }
    let name = &problem.name;
    let nu_l = usize_lit(nu);
    let nz_l = usize_lit(d.nz);
    let nc_l = usize_lit(d.nc);
    let neq_l = usize_lit(d.neq);
    let max_iter_l = usize_lit(baked.max_iter);
    let ill = baked.ill_conditioned(scalar);
    let ill_l = if ill { quote!(true) } else { quote!(false) };
    let eps_zero_l = real_lit(eps_zero, scalar);
    let eps_feas_l = real_lit(eps_feas, scalar);
    let theta_max_l = real_lit(theta_max, scalar);
    let scalar_name = match scalar {
        Scalar::F64 => "f64",
        Scalar::F32 => "f32",
    };
    let doc_top = format!(
        " Model predictive controller `{name}`, generated by mpc-gen {} from its spec.\n\n \
         {nx} states, {nu} inputs, {ny} outputs, horizon N = {horizon}, scalar {scalar_name}; \
         the QP has {} variables, {} inequality rows and {} equality rows.\n\n \
         Use: `let mut c = Controller::new(); reference(k, &mut r); let (u, status) = c.step(&{meas}, &r);`.\n \
         `step` solves the MPC problem for {what} and the reference window \
         r(k), ..., r(k+N) (`WINDOW` = NY·(N+1) values, r(k+j) starting at index j·NY) and \
         returns the input u(k), which becomes u(k-1) of the next step.{extra}\n\n \
         Statuses: 0 solved; 1 solved but not to the guaranteed accuracy (f64: cond(H) above 1e8, see `ILL_CONDITIONED`; f32: the step's own error estimate exceeds 1e-3 (1 + max|u|)): usable, not guaranteed optimal; 2 the iteration cap `MAX_ITER` was reached (u is the first \
         move of the current candidate, clipped to the input and move bounds); -1 the \
         QP is infeasible, -2 x, r or u(k-1) is not finite, -3 a numerical breakdown \
         (u is then u(k-1), non-finite entries set to 0, clipped to the input bounds). \
         u is always finite and inside the input bounds.\n\n \
         The module is `no_std`, allocates nothing, has no `unsafe` and cannot panic.",
        env!("CARGO_PKG_VERSION"),
        d.nz,
        d.nc,
        d.neq,
        meas = if baked.filter.is_some() { "y" } else { "x" },
        what = if baked.filter.is_some() {
            "the measured output y(k) (a steady-state Kalman filter estimates the state and the disturbance first)"
        } else {
            "the state x(k)"
        },
        extra = if d.nv > 0 {
            " Give the measured disturbance v(k) with `set_measured` before each step."
        } else {
            ""
        },
    );

    let prelude = module_prelude(problem, &doc_top, &real_ty, [nx, nu, ny, horizon, window]);
    let fe = frontend_parts(problem, baked)?;
    let FrontendParts {
        consts: fe_consts,
        statics: fe_statics,
        fields: fe_fields,
        init: fe_init,
        methods: fe_methods,
        ..
    } = fe;
    let fe_reset = reset_from_init(&fe_init);
    let ws_bytes = baked.workspace_bytes(scalar);
    let placement = placement_doc(ws_bytes);
    let (meas_arg, prepare, xq, step_doc) = step_shape(fe.active, fe.takes_y);
    let items = quote! {
        #prelude
        /// QP decision variables.
        pub const NZ: usize = #nz_l;
        /// QP inequality rows.
        pub const NC: usize = #nc_l;
        /// QP equality rows.
        pub const NEQ: usize = #neq_l;
        /// Iteration cap of the QP routine (`codegen.max_iter`).
        pub const MAX_ITER: usize = #max_iter_l;
        /// Status: solved.
        pub const STATUS_SOLVED: i32 = 0;
        /// Status: solved by the routine, but its accuracy is not guaranteed: cond(H) is
        /// above 1e8 (f64), or the step's own error estimate exceeds 1e-3 (1 + max|u|)
        /// (f32) or 1e-8 (1 + max|u|) (f64 in the pre-stabilised basis).
        pub const STATUS_ILL_CONDITIONED: i32 = 1;
        /// Whether every solved step reports `STATUS_ILL_CONDITIONED` (f64 with cond(H)
        /// above 1e8).
        pub const ILL_CONDITIONED: bool = #ill_l;
        /// Status: the iteration cap was reached; the input is usable, not optimal.
        pub const STATUS_MAX_ITERATIONS: i32 = 2;
        /// Status: the QP is infeasible.
        pub const STATUS_INFEASIBLE: i32 = -1;
        /// Status: x, r or u(k-1) is not finite.
        pub const STATUS_NON_FINITE: i32 = -2;
        /// Status: numerical breakdown of the QP routine.
        pub const STATUS_SOLVER_ERROR: i32 = -3;
        #fe_consts

        #model

        #(#statics)*
        #fe_statics

        /// u(-1) at start-up (`simulation.u_prev`).
        const U_PREV0: [Real; #nu_l] = #u_prev0;

        /// The controller: its fields are the whole workspace (no allocation, no global
        /// state), so several controllers can run side by side.
        #[derive(Clone)]
        pub struct Controller {
            #(#ws_decl,)*
            #(#fe_fields,)*
            /// u(k-1), the input applied at the previous step.
            u_prev: [Real; #nu_l],
            /// QP iterations of the last step.
            iterations: u32,
        }

        impl Default for Controller {
            fn default() -> Self {
                Self::new()
            }
        }

        /// Bytes of one [`Controller`] (its whole workspace; `mpc-gen check` prints it too).
        pub const WORKSPACE_BYTES: usize = core::mem::size_of::<Controller>();

        impl Controller {
            /// A controller with u(-1) = `simulation.u_prev` and a cold QP start.
            pub const fn new() -> Self {
                Controller {
                    #(#ws_init,)*
                    #(#fe_init,)*
                    u_prev: U_PREV0,
                    iterations: 0,
                }
            }

            #[doc = #placement]
            pub const INIT: Controller = Controller::new();

            /// Puts the controller back to the state of [`Controller::new`] (u(-1) =
            /// `simulation.u_prev`, a cold QP start) in place, array by array, without
            /// building a new controller on the stack: for a controller in a `static`.
            pub fn reset(&mut self) {
                #(#ws_reset)*
                #(#fe_reset)*
                self.u_prev = U_PREV0;
                self.iterations = 0;
            }

            /// Overrides u(k-1), the input the next step's move constraints and move
            /// weight refer to.
            pub fn set_u_prev(&mut self, u: &[Real; NU]) {
                self.u_prev = *u;
            }

            /// u(k-1): the input applied at the previous step.
            pub fn u_prev(&self) -> [Real; NU] {
                self.u_prev
            }

            /// QP iterations spent on the last step.
            pub fn last_iterations(&self) -> u32 {
                self.iterations
            }

            #fe_methods

            #step_doc
            pub fn step(&mut self, #meas_arg, r: &[Real; WINDOW]) -> ([Real; NU], i32) {
                #prepare
                let data = kernel::Data { #(#data_fields,)* };
                let u_prev = self.u_prev;
                let mut work = kernel::Work { #(#work_fields,)* };
                let mut u = [0.0; NU];
                let (status, iterations) = kernel::step(&data, &mut work, #xq, &u_prev, r, &mut u, false);
                let status = if ILL_CONDITIONED && status == STATUS_SOLVED {
                    STATUS_ILL_CONDITIONED
                } else {
                    status
                };
                self.iterations = iterations;
                self.u_prev = u;
                (u, status)
            }
        }

        #reference
    };
    let mut out = unparse(name, items)?;
    out.push_str(&estimator_module(baked));
    out.push_str(
        "\n/// The QP routine: a dual active-set method on the least-distance form of the\n\
         /// parametric QP (see the comment at its top). Identical in every controller.\n\
         #[allow(dead_code)]\n\
         pub mod kernel {\n",
    );
    out.push_str(&format!(
        "    /// The scalar type.\n    pub type Real = super::Real;\n    \
         /// Pivot threshold for a linearly dependent working-set row.\n    \
         pub const EPS_ZERO: Real = {};\n    \
         /// Primal feasibility tolerance (relative).\n    \
         pub const EPS_FEAS: Real = {};\n    \
         /// The largest |theta_i| accepted (and the largest baked value).\n    \
         pub const THETA_MAX: Real = {};\n\n",
        tokens_text(&eps_zero_l),
        tokens_text(&eps_feas_l),
        tokens_text(&theta_max_l)
    ));
    for line in kernel::kernel_source(baked.footprint()).lines() {
        if line.is_empty() {
            out.push('\n');
        } else {
            out.push_str("    ");
            out.push_str(line);
            out.push('\n');
        }
    }
    out.push_str("}\n");
    Ok(out)
}

/// One workspace array of the `Controller`: its declaration, its initialiser in `new`
/// (zeros unless `start` is given) and its field of the kernel's `Work` struct.
fn work_field(
    w: &crate::bake::WorkArray,
    is_index: bool,
    start: Option<TokenStream>,
) -> (TokenStream, TokenStream, TokenStream) {
    let field = format_ident!("{}", w.name);
    let len = usize_lit(w.len);
    let doc = format!(" {}", w.doc);
    let (ty, zero) = if is_index {
        (quote!(usize), quote!([0; #len]))
    } else {
        (quote!(Real), quote!([0.0; #len]))
    };
    let init = start.unwrap_or(zero);
    (
        quote!(#[doc = #doc] #field: [#ty; #len]),
        quote!(#field: #init),
        quote!(#field: &mut self.#field),
    )
}

/// `self.field = value;` for each `field: value` initialiser of `Controller::new`.
fn reset_from_init(init: &[TokenStream]) -> Vec<TokenStream> {
    init.iter()
        .filter_map(|t| {
            let mut it = t.clone().into_iter();
            let field = it.next()?;
            let _colon = it.next()?;
            let value: TokenStream = it.collect();
            Some(quote!(self.#field = #value;))
        })
        .collect()
}

/// The doc of `Controller::INIT`: where to put a controller of `bytes` bytes.
fn placement_doc(bytes: usize) -> String {
    format!(
        " The controller of [`Controller::new`] as a constant, for a `static` (or an array \
         of controllers, `[Controller::INIT; 2]`). One controller is {bytes} bytes: a \
         `let c = Controller::new();` builds it on the stack, and a debug build may copy \
         it there more than once, which overflows a thread's stack when it is large \
         (Rust's spawned threads get 2 MiB, the main thread usually 8 MiB). Place a large \
         one in static storage instead, e.g. \
         `static CTL: Mutex<Controller> = Mutex::new(Controller::INIT);` with the standard \
         library's `sync::Mutex` (evaluated at compile time: no stack copy), or without it \
         `static mut CTL: Controller = Controller::INIT;` reached once through \
         `core::ptr::addr_of_mut!`, or a `StaticCell`-like holder; then \
         [`Controller::reset`] re-initialises it in place."
    )
}

/// The step's signature and preamble: `(argument, preamble, the state part the QP
/// reads, doc)`. Without a measurement side the step takes x(k) and passes it on.
fn step_shape(active: bool, takes_y: bool) -> (TokenStream, TokenStream, TokenStream, TokenStream) {
    if !active {
        return (
            quote!(x: &[Real; NX]),
            quote!(),
            quote!(x),
            quote! {
                /// One MPC step: the input u(k) for the state `x` and the reference window
                /// `r`, and the status (see the module documentation).
            },
        );
    }
    let prepare = quote! {
        self.state_part(meas);
        let xs = self.xs;
    };
    if takes_y {
        (
            quote!(meas: &[Real; NY]),
            prepare,
            quote!(&xs),
            quote! {
                /// One MPC step: the estimator's update for the measured output y(k)
                /// (`meas`, NY values) with the v(k) of `set_measured`, then the input
                /// u(k) for the estimate and the reference window `r`, and the status
                /// (see the module documentation).
            },
        )
    } else {
        (
            quote!(meas: &[Real; NX]),
            prepare,
            quote!(&xs),
            quote! {
                /// One MPC step: the input u(k) for the state x(k) (`meas`) with the v(k)
                /// of `set_measured` and the reference window `r`, and the status (see the
                /// module documentation).
            },
        )
    }
}

/// The head both module kinds share: the module doc and lints, `Real` and the
/// dimensions `[NX, NU, NY, N, WINDOW]`.
fn module_prelude(
    problem: &Problem,
    doc_top: &str,
    real_ty: &TokenStream,
    dims: [usize; 5],
) -> TokenStream {
    let [nx_l, nu_l, ny_l, n_l, win_l] = dims.map(usize_lit);
    // The spec's names and units (REFERENCE §1), one doc line per signal.
    let docs = [
        ("x", "Number of states."),
        ("u", "Number of inputs."),
        ("y", "Number of outputs."),
    ]
    .map(|(sym, head)| {
        let lines = super::signal_lines(problem, sym);
        let mut doc = vec![format!(" {head}")];
        if !lines.is_empty() {
            doc[0] = format!(" {}:", head.trim_end_matches('.'));
            doc.push(String::new());
            doc.extend(lines.iter().map(|l| format!(" * {l}")));
        }
        doc
    });
    let [x_doc, u_doc, y_doc] = docs;
    quote! {
        #![doc = #doc_top]
        #![forbid(unsafe_code)]
        #![allow(clippy::approx_constant, clippy::excessive_precision, clippy::unreadable_literal)]

        /// The scalar type of this controller.
        pub type Real = #real_ty;
        #(#[doc = #x_doc])*
        pub const NX: usize = #nx_l;
        #(#[doc = #u_doc])*
        pub const NU: usize = #nu_l;
        #(#[doc = #y_doc])*
        pub const NY: usize = #ny_l;
        /// Prediction horizon.
        pub const N: usize = #n_l;
        /// Length of the reference window r(k), ..., r(k+N).
        pub const WINDOW: usize = #win_l;
    }
}

fn tokens_text(t: &TokenStream) -> String {
    t.to_string().replace(' ', "")
}

/// The controller of a QP without any constraint row: the affine law
/// u = K θ + k of its unconstrained minimiser, with no QP routine at all.
fn emit_gain_law(
    problem: &Problem,
    baked: &Baked,
    reference: TokenStream,
) -> Result<String, EmitError> {
    let scalar = problem.codegen.scalar;
    let d = &baked.dims;
    let (nx, nu, ny, horizon, window, ntheta) = (d.nx, d.nu, d.ny, d.horizon, d.window, d.ntheta);
    let real_ty = match scalar {
        Scalar::F64 => quote!(f64),
        Scalar::F32 => quote!(f32),
    };
    let (k, k0) = baked.gain();
    let k_arr = real_array("gain", &k, scalar, false)?;
    let k0_arr = real_array("offset", &k0, scalar, false)?;
    let theta_max_l = real_lit(
        match scalar {
            Scalar::F64 => kernel::f64k::THETA_MAX,
            Scalar::F32 => f64::from(kernel::f32k::THETA_MAX),
        },
        scalar,
    );
    let u_prev0 = real_array("u_prev0", &baked.u_prev0, scalar, false)?;
    let model = model_statics(problem, scalar)?;
    let (nu_l, nt_l) = (usize_lit(nu), usize_lit(ntheta));
    let kl = usize_lit(k.len());
    let name = &problem.name;
    let scalar_name = match scalar {
        Scalar::F64 => "f64",
        Scalar::F32 => "f32",
    };
    let doc_top = format!(
        " Model predictive controller `{name}`, generated by mpc-gen {} from its spec.\n\n \
         {nx} states, {nu} inputs, {ny} outputs, horizon N = {horizon}, scalar {scalar_name}. \
         The spec has no constraints, so the MPC law is the affine gain law \
         u = K θ + k of the unconstrained QP, θ = (x(k), u(k-1), r(k), ..., r(k+N)); \
         no QP routine is needed.\n\n \
         Use: `let mut c = Controller::new(); reference(k, &mut r); let (u, status) = c.step(&x, &r);`.\n\n \
         Statuses: 0 solved; -2 x, r or u(k-1) is not finite; -3 a finite entry of them \
         beyond `THETA_MAX`, or a law value that overflows (u is then u(k-1) with \
         non-finite entries set to 0). u is always finite.\n\n \
         The module is `no_std`, allocates nothing, has no `unsafe` and cannot panic.",
        env!("CARGO_PKG_VERSION"),
    );
    let prelude = module_prelude(problem, &doc_top, &real_ty, [nx, nu, ny, horizon, window]);
    let fe = frontend_parts(problem, baked)?;
    let FrontendParts {
        consts: fe_consts,
        statics: fe_statics,
        fields: fe_fields,
        init: fe_init,
        methods: fe_methods,
        ..
    } = fe;
    let fe_reset = reset_from_init(&fe_init);
    let placement = placement_doc(baked.workspace_bytes(scalar));
    let (meas_arg, prepare, xq, _) = step_shape(fe.active, fe.takes_y);
    let gl_prep = if fe.active {
        quote! {
            #prepare
            let x: &[Real] = #xq;
        }
    } else {
        quote!()
    };
    let items = quote! {
        #prelude
        /// Length of θ = (x, u(k-1), window).
        pub const NTHETA: usize = #nt_l;
        /// Status: solved.
        pub const STATUS_SOLVED: i32 = 0;
        /// Status: x, r or u(k-1) is not finite.
        pub const STATUS_NON_FINITE: i32 = -2;
        /// Status: a finite entry of x, r or u(k-1) beyond `THETA_MAX`, or a law value
        /// that overflows (u is then u(k-1), as for `STATUS_NON_FINITE`).
        pub const STATUS_SOLVER_ERROR: i32 = -3;
        /// The largest |θ_i| accepted (as in the QP routine of constrained controllers).
        pub const THETA_MAX: Real = #theta_max_l;
        #fe_consts

        #model
        #fe_statics
        /// K of u = K θ + k, row-major NU × NTHETA.
        static GAIN: [Real; #kl] = #k_arr;
        /// k of u = K θ + k.
        static OFFSET: [Real; #nu_l] = #k0_arr;
        /// u(-1) at start-up (`simulation.u_prev`).
        const U_PREV0: [Real; #nu_l] = #u_prev0;

        /// The controller: u(k-1) (and the measurement side, if any) is its only state.
        #[derive(Clone)]
        pub struct Controller {
            #(#fe_fields,)*
            /// u(k-1), the input applied at the previous step.
            u_prev: [Real; #nu_l],
        }

        impl Default for Controller {
            fn default() -> Self {
                Self::new()
            }
        }

        /// Bytes of one [`Controller`] (its whole workspace; `mpc-gen check` prints it too).
        pub const WORKSPACE_BYTES: usize = core::mem::size_of::<Controller>();

        impl Controller {
            /// A controller with u(-1) = `simulation.u_prev`.
            pub const fn new() -> Self {
                Controller { #(#fe_init,)* u_prev: U_PREV0 }
            }

            #[doc = #placement]
            pub const INIT: Controller = Controller::new();

            /// Puts the controller back to the state of [`Controller::new`] in place.
            pub fn reset(&mut self) {
                #(#fe_reset)*
                self.u_prev = U_PREV0;
            }

            /// Overrides u(k-1).
            pub fn set_u_prev(&mut self, u: &[Real; NU]) {
                self.u_prev = *u;
            }

            /// u(k-1): the input applied at the previous step.
            pub fn u_prev(&self) -> [Real; NU] {
                self.u_prev
            }

            /// QP iterations of the last step (always 0: there is no QP to iterate on).
            pub fn last_iterations(&self) -> u32 {
                0
            }

            #fe_methods

            /// One MPC step: u(k) = K θ + k and the status.
            pub fn step(&mut self, #meas_arg, r: &[Real; WINDOW]) -> ([Real; NU], i32) {
                #gl_prep
                let mut u = [0.0; NU];
                // One pass on the common path: the range test fails for NaN and the
                // infinities too; only then is it told which of the two errors it is.
                let in_range = x
                    .iter()
                    .chain(self.u_prev.iter())
                    .chain(r.iter())
                    .all(|v| (-THETA_MAX..=THETA_MAX).contains(v));
                let status = if !in_range {
                    if x.iter().chain(self.u_prev.iter()).chain(r.iter()).all(|v| v.is_finite()) {
                        STATUS_SOLVER_ERROR
                    } else {
                        STATUS_NON_FINITE
                    }
                } else {
                    for ((ui, row), k0) in u.iter_mut().zip(GAIN.chunks_exact(NTHETA)).zip(OFFSET.iter()) {
                        let mut acc = *k0;
                        for (g, t) in row.iter().zip(x.iter().chain(self.u_prev.iter()).chain(r.iter())) {
                            acc += *g * *t;
                        }
                        *ui = acc;
                    }
                    if u.iter().all(|v| v.is_finite()) {
                        STATUS_SOLVED
                    } else {
                        STATUS_SOLVER_ERROR
                    }
                };
                if status != STATUS_SOLVED {
                    for (d, s) in u.iter_mut().zip(self.u_prev.iter()) {
                        *d = if s.is_finite() { *s } else { 0.0 };
                    }
                }
                self.u_prev = u;
                (u, status)
            }
        }

        #reference
    };
    let mut out = unparse(name, items)?;
    out.push_str(&estimator_module(baked));
    Ok(out)
}

/// What the REFERENCE §5 measurement side adds to a controller module: the constants ND,
/// NV, HAS_ESTIMATOR (every controller has them), and with an estimator or measured
/// disturbances the filter's statics, the workspace fields, `state_part` (which turns
/// y(k) — or x(k) and v(k) — into the QP's state part `xs`), `set_measured` and
/// `estimate`.
struct FrontendParts {
    /// ND, NV, HAS_ESTIMATOR (and NS with a measurement side).
    consts: TokenStream,
    /// The filter's statics.
    statics: TokenStream,
    /// Workspace field declarations.
    fields: Vec<TokenStream>,
    /// Their initialisers in `new`.
    init: Vec<TokenStream>,
    /// The methods.
    methods: TokenStream,
    /// Whether the controller has a measurement side at all (nd + nv > 0 or an
    /// estimator): `step` then fills `xs` first.
    active: bool,
    /// Whether `step` takes y(k) (an estimator) instead of x(k).
    takes_y: bool,
}

fn frontend_parts(problem: &Problem, baked: &Baked) -> Result<FrontendParts, EmitError> {
    let scalar = problem.codegen.scalar;
    let d = &baked.dims;
    let (nd_l, nv_l, ns_l) = (usize_lit(d.nd), usize_lit(d.nv), usize_lit(d.n_state));
    let filter = baked.filter.as_ref();
    let has_est = filter.is_some();
    let has_est_l = if has_est { quote!(true) } else { quote!(false) };
    let active = has_est || d.nd + d.nv > 0;
    let mut consts = quote! {
        /// Number of disturbance states the estimator tracks (0 without one).
        pub const ND: usize = #nd_l;
        /// Number of measured disturbances fed forward (0 without them).
        pub const NV: usize = #nv_l;
        /// Whether the controller estimates its state from the measured output (then
        /// `step` takes y(k) instead of x(k)).
        pub const HAS_ESTIMATOR: bool = #has_est_l;
    };
    if !active {
        return Ok(FrontendParts {
            consts,
            statics: quote!(),
            fields: Vec::new(),
            init: Vec::new(),
            methods: quote!(),
            active,
            takes_y: false,
        });
    }
    consts.extend(quote! {
        /// Length of the QP parameter's state part (x̂, d̂, v): NX + ND + NV.
        pub const NS: usize = #ns_l;
    });
    let mut fields = vec![
        quote!(#[doc = " The measured disturbance v(k) (`set_measured`)."] v_meas: [Real; NV]),
        quote!(#[doc = " The QP parameter's state part (x̂, d̂, v) of the current step."] xs: [Real; NS]),
    ];
    let mut init = vec![quote!(v_meas: [0.0; NV]), quote!(xs: [0.0; NS])];
    let mut statics = quote!();
    let mut methods = quote! {
        /// Gives the measured disturbance v(k) for the next step (zeros after `new`);
        /// the step keeps it for the estimator's next prediction.
        pub fn set_measured(&mut self, v: &[Real; NV]) {
            self.v_meas = *v;
        }
    };
    if let Some(f) = filter {
        let edims = f.edims.iter().map(|&v| usize_lit(v));
        let edims_len = usize_lit(f.edims.len());
        statics.extend(quote! {
            /// The estimator's dimensions [NX, ND, NV, NU, NY].
            static EDIMS: [usize; #edims_len] = [#(#edims),*];
        });
        let mut data_fields = vec![quote!(edims: &EDIMS)];
        for a in &f.reals {
            let id = format_ident!("{}", a.name.to_uppercase());
            let field = format_ident!("{}", a.name);
            let len = usize_lit(a.values.len());
            let vals = real_array(a.name, &a.values, scalar, false)?;
            let doc = format!(" {}", a.doc);
            // z0 seeds the workspace in the const `new`, so it is a const.
            if a.name == "est_z0" {
                statics.extend(quote!(#[doc = #doc] const #id: [Real; #len] = #vals;));
            } else {
                statics.extend(quote!(#[doc = #doc] static #id: [Real; #len] = #vals;));
            }
            data_fields.push(quote!(#field: &#id));
        }
        let mut work_fields = Vec::new();
        let filter_work = f
            .work_reals
            .iter()
            .map(|w| (w, false))
            .chain(f.work_indices.iter().map(|w| (w, true)));
        for (w, is_index) in filter_work {
            // The estimate starts at [x0; 0]; everything else at zero.
            let start = (w.name == "zhat").then(|| quote!(EST_Z0));
            let (decl, start, field) = work_field(w, is_index, start);
            fields.push(decl);
            init.push(start);
            work_fields.push(field);
        }
        methods.extend(quote! {
            /// The current estimate: x̂(k) and d̂(k) after a step, [estimator.x0; 0]
            /// before the first.
            pub fn estimate(&self) -> ([Real; NX], [Real; ND]) {
                let mut xhat = [0.0; NX];
                let mut dhat = [0.0; ND];
                for (o, s) in xhat.iter_mut().zip(self.zhat.iter()) {
                    *o = *s;
                }
                for (o, s) in dhat.iter_mut().zip(self.zhat.iter().skip(NX)) {
                    *o = *s;
                }
                (xhat, dhat)
            }

            /// The filter step for y(k) and the QP's state part [x̂; d̂; v] into `xs`
            /// (NaN when the filter refused a non-finite y, v or u(k-1): the QP then
            /// reports a non-finite input and the estimate stays as it was).
            fn state_part(&mut self, y: &[Real; NY]) {
                let data = estimator::EstData { #(#data_fields,)* };
                let u_prev = self.u_prev;
                let v = self.v_meas;
                let mut work = estimator::EstWork { #(#work_fields,)* };
                if estimator::est_update(&data, &mut work, y, &u_prev, &v) {
                    estimator::est_state_part(&work, &v, &mut self.xs);
                } else {
                    for o in self.xs.iter_mut() {
                        *o = Real::NAN;
                    }
                }
            }
        });
    } else {
        methods.extend(quote! {
            /// The QP's state part [x; v] into `xs`.
            fn state_part(&mut self, x: &[Real; NX]) {
                for (o, s) in self.xs.iter_mut().zip(x.iter().chain(self.v_meas.iter())) {
                    *o = *s;
                }
            }
        });
    }
    Ok(FrontendParts {
        consts,
        statics,
        fields,
        init,
        methods,
        active,
        takes_y: has_est,
    })
}

/// The estimator submodule of a controller with an estimator (the generator's
/// `kernel::estimator` source, verbatim), or nothing.
fn estimator_module(baked: &Baked) -> String {
    if baked.filter.is_none() {
        return String::new();
    }
    let mut out = String::from(
        "\n/// The state estimator: the steady-state Kalman filter of the augmented model\n\
         /// (see the comment at its top). Identical in every controller with an estimator.\n\
         #[allow(dead_code)]\n\
         pub mod estimator {\n    /// The scalar type.\n    pub type Real = super::Real;\n\n",
    );
    for line in kernel::ESTIMATOR_SOURCE.lines() {
        if line.is_empty() {
            out.push('\n');
        } else {
            out.push_str("    ");
            out.push_str(line);
            out.push('\n');
        }
    }
    out.push_str("}\n");
    out
}

/// The model statics of every controller (the discrete-time A, B, C, D, row-major).
fn model_statics(problem: &Problem, scalar: Scalar) -> Result<TokenStream, EmitError> {
    let row_major = |m: &nalgebra::DMatrix<f64>| -> Vec<f64> {
        (0..m.nrows())
            .flat_map(|i| (0..m.ncols()).map(move |j| m[(i, j)]))
            .collect()
    };
    let array =
        |what: &str, m: &nalgebra::DMatrix<f64>| -> Result<(TokenStream, Literal), EmitError> {
            Ok((
                real_array(what, &row_major(m), scalar, false)?,
                usize_lit(m.len()),
            ))
        };
    let (a, la) = array("A", &problem.a)?;
    let (b, lb) = array("B", &problem.b)?;
    let (c, lc) = array("C", &problem.c)?;
    let (d, ld) = array("D", &problem.d)?;
    Ok(quote! {
        /// The controller's discrete-time model x(k+1) = A x(k) + B u(k) (after the
        /// zero-order hold of a continuous spec): A, row-major NX × NX.
        pub static MODEL_A: [Real; #la] = #a;
        /// B of the model, row-major NX × NU.
        pub static MODEL_B: [Real; #lb] = #b;
        /// C of y = C x + D u, row-major NY × NX.
        pub static MODEL_C: [Real; #lc] = #c;
        /// D of y = C x + D u, row-major NY × NU.
        pub static MODEL_D: [Real; #ld] = #d;
    })
}

/// The marker line and the laid-out items of a controller module.
#[cfg(feature = "pretty")]
fn unparse(name: &str, items: TokenStream) -> Result<String, EmitError> {
    let file: syn::File = syn::parse2(items).map_err(|e| EmitError::Parse(e.to_string()))?;
    let mut out = marker_line(name);
    out.push_str(&prettyplease::unparse(&file));
    Ok(out)
}

/// Without the `pretty` feature (`mpc!`, build scripts): the marker line and the
/// items' tokens as rustc would print them (the same tokens, on few lines).
#[cfg(not(feature = "pretty"))]
fn unparse(name: &str, items: TokenStream) -> Result<String, EmitError> {
    let mut out = marker_line(name);
    out.push_str(&items.to_string());
    out.push('\n');
    Ok(out)
}

fn marker_line(name: &str) -> String {
    format!(
        "// {MARKER} {} from the spec `{name}`. Do not edit: change the spec and regenerate.\n",
        env!("CARGO_PKG_VERSION")
    )
}
