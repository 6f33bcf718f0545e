//! Golden snapshots of the emitted code (insta) for every example, and determinism:
//! the same spec gives byte-identical text on every run. Snapshots are produced by
//! the emitter and reviewed; update them with `INSTA_UPDATE=always cargo test` after
//! a reviewed change.

use mpc_codegen::emit::{self, Langs};
use std::path::Path;

use crate::common;
use common::examples;

/// The snapshots keep the names they had when this file was its own test binary
/// (`snapshots/emitted__<name>.snap`): the module path is now `it::emitted`, which insta
/// would otherwise put in front of every name.
fn snapshot_names() -> insta::Settings {
    let mut settings = insta::Settings::clone_current();
    settings.set_prepend_module_to_snapshot(false);
    settings
}

fn emit_rust(spec: &Path) -> (String, String) {
    let compiled = mpc_codegen::pipeline::compile_file(spec).expect("example compiles");
    let files = emit::generate(
        &compiled,
        Langs {
            rust: true,
            c: false,
        },
    )
    .expect("emits");
    (compiled.problem.name.clone(), files[0].contents.clone())
}

#[test]
fn emitted_rust_matches_the_reviewed_snapshots() {
    let _names = snapshot_names().bind_to_scope();
    for spec in examples() {
        let (name, text) = emit_rust(&spec);
        insta::assert_snapshot!(format!("emitted__{name}.rs"), text);
    }
}

fn emit_c(spec: &Path) -> (String, String, String) {
    let compiled = mpc_codegen::pipeline::compile_file(spec).expect("example compiles");
    let files = emit::generate(
        &compiled,
        Langs {
            rust: false,
            c: true,
        },
    )
    .expect("emits");
    (
        compiled.problem.name.clone(),
        files[0].contents.clone(),
        files[1].contents.clone(),
    )
}

#[test]
fn emitted_c_matches_the_reviewed_snapshots() {
    let _names = snapshot_names().bind_to_scope();
    for spec in examples() {
        let (name, h, c) = emit_c(&spec);
        insta::assert_snapshot!(format!("emitted__{name}.h"), h);
        insta::assert_snapshot!(format!("emitted__{name}.c"), c);
    }
}

#[test]
fn emitting_c_twice_gives_identical_bytes() {
    for spec in examples() {
        assert_eq!(emit_c(&spec), emit_c(&spec), "{}", spec.display());
    }
}

#[test]
fn emitting_twice_gives_identical_bytes() {
    for spec in examples() {
        let (_, a) = emit_rust(&spec);
        let (_, b) = emit_rust(&spec);
        assert_eq!(a, b, "{}", spec.display());
    }
}

#[test]
fn emitted_rust_is_panic_free_and_safe_by_construction() {
    for spec in examples() {
        let (_, text) = emit_rust(&spec);
        for banned in [
            "unsafe ",
            "unwrap()",
            "expect(",
            "panic!",
            "unreachable!",
            "todo!",
            "Vec<",
            "Box<",
            "alloc::",
            "std::",
            "copy_from_slice",
            "split_at(",
            "[..",
            "..]",
        ] {
            assert!(
                !text.contains(banned),
                "{}: emitted code contains {banned:?}",
                spec.display()
            );
        }
        assert!(text.contains("#![forbid(unsafe_code)]"));
    }
}
