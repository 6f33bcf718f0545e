//! # mpc-macros
//!
//! `mpc!("path/to/spec.yaml")` expands to `pub mod <name> { ... }`, the same `no_std`,
//! allocation-free controller module that `mpc-gen SPEC --lang rust` writes. The path
//! is relative to the calling crate's manifest folder; the crate rebuilds when the
//! spec changes; a bad spec becomes a `compile_error!` with the message
//! `mpc-gen check` gives, pointing at the macro call.
//!
//! This crate is a thin shell: everything is done by `mpc_codegen::build::rust_module`.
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
    let result = mpc_codegen::build::rust_module(&path).and_then(|(_, text)| {
        text.parse::<proc_macro2::TokenStream>()
            .map_err(|e| format!("internal error: the emitted module does not tokenize: {e}"))
    });
    match result {
        Ok(module) => {
            let tracked = path.display().to_string();
            quote_spanned! {span=>
                #module
                // Makes cargo rebuild the crate when the spec changes.
                const _: &[u8] = include_bytes!(#tracked);
            }
            .into()
        }
        Err(message) => quote_spanned! {span=> compile_error!(#message); }.into(),
    }
}
