//! # mpc-macros
//!
//! `mpc!("path/to/spec.yaml")` expands to `pub mod <name> { ... }`, the same `no_std`,
//! allocation-free controller module that `mpc-gen SPEC --lang rust` writes. The path
//! is relative to the calling crate's manifest folder; the crate rebuilds when the
//! spec or a data file it reads (`trajectory.file`, relative to the spec's folder)
//! changes; a bad spec becomes a `compile_error!` with the message
//! `mpc-gen check` gives, pointing at the macro call. What `mpc-gen check` warns about
//! the spec (an ill-conditioned QP in f32, a workspace larger than a thread's stack,
//! ...) becomes one compiler warning each at the macro call, on stable Rust: the
//! expansion uses a `#[deprecated]` constant whose note is the warning, so rustc
//! prints `warning: use of deprecated constant ...: mpc-gen check: <spec>: <warning>`
//! (`#[allow(deprecated)]` on the call silences it, `-D warnings` makes it an error).
//!
//! This crate is a thin shell: everything is done by `mpc_codegen::build::module`.
//!
//! ```ignore
//! mpc_macros::mpc!("speed_tracking.yaml");
//! let mut c = speed_tracking::Controller::new();
//! ```

use proc_macro::TokenStream;
use quote::quote_spanned;

/// Expand a spec into its controller module (see the crate documentation).
#[proc_macro]
pub fn mpc(input: TokenStream) -> TokenStream {
    let lit = match syn::parse::<syn::LitStr>(input) {
        Ok(l) => l,
        Err(e) => return e.to_compile_error().into(),
    };
    let span = lit.span();
    let base = std::env::var_os("CARGO_MANIFEST_DIR")
        .map(std::path::PathBuf::from)
        .unwrap_or_default();
    let path = base.join(lit.value());
    let result = mpc_codegen::build::module(&path).and_then(|m| {
        let tokens = m
            .text
            .parse::<proc_macro2::TokenStream>()
            .map_err(|e| format!("internal error: the emitted module does not tokenize: {e}"))?;
        Ok((tokens, m.warnings, m.files))
    });
    match result {
        Ok((module, warnings, files)) => {
            let tracked = path.display().to_string();
            // The data files the spec reads (`trajectory.file`) are embedded too.
            let data = files.iter().map(|f| f.display().to_string());
            let notes = warnings
                .iter()
                .map(|w| format!("mpc-gen check: {}: {w}", lit.value()));
            quote_spanned! {span=>
                #module
                // Makes cargo rebuild the crate when the spec changes.
                const _: &[u8] = include_bytes!(#tracked);
                // ... and when a data file it reads changes.
                #( const _: &[u8] = include_bytes!(#data); )*
                // One compiler warning per `mpc-gen check` warning (stable Rust has no
                // proc-macro warnings; a deprecated item's note is one).
                #(
                    const _: () = {
                        #[deprecated(note = #notes)]
                        const MPC_GEN_CHECK_WARNING: () = ();
                        MPC_GEN_CHECK_WARNING
                    };
                )*
            }
            .into()
        }
        Err(message) => quote_spanned! {span=> compile_error!(#message); }.into(),
    }
}
