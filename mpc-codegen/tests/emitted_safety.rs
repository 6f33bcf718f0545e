//! Safe output (issue #7, part 5): spec text never reaches the emitted code except as
//! validated numbers and the validated name, and every emitted float literal parses
//! back to the bits of the baked value.

use std::collections::HashSet;

use mpc_codegen::bake::bake;
use mpc_codegen::emit::{self, Langs};
use mpc_codegen::pipeline;

const SPEC: &str = include_str!("../../examples/dc_motor.yaml");

fn files(spec: &str) -> Vec<emit::OutputFile> {
    let c = pipeline::compile_bytes(spec.as_bytes()).expect("compiles");
    emit::generate(
        &c,
        Langs {
            rust: true,
            c: true,
        },
    )
    .expect("generate")
}

#[test]
fn comment_terminators_and_newlines_in_the_spec_never_reach_the_output() {
    // The same spec with hostile YAML comments, a reordered layout and extra blank lines.
    let hostile = format!(
        "# */ #include <evil.h> /* \n# \\n */ panic!(\"x\"); // \r\n{}\n# trailing */\n",
        SPEC.replace('\n', "  # */ evil();\n")
    );
    let a = files(SPEC);
    let b = files(&hostile);
    assert_eq!(a.len(), b.len());
    for (x, y) in a.iter().zip(&b) {
        assert_eq!(
            x.contents, y.contents,
            "{}: spec text leaked into the output",
            x.name
        );
        assert!(!y.contents.contains("evil"));
        if x.name.ends_with(".c") || x.name.ends_with(".h") {
            // Every block comment opens and closes exactly once, in order.
            let mut open = false;
            let t = &x.contents;
            let mut i = 0;
            let bytes = t.as_bytes();
            while i + 1 < bytes.len() {
                let two = &bytes[i..i + 2];
                if !open && two == b"/*" {
                    open = true;
                    i += 2;
                    continue;
                }
                if open && two == b"*/" {
                    open = false;
                    i += 2;
                    continue;
                }
                assert!(open || two != b"*/", "{}: stray */ at byte {i}", x.name);
                i += 1;
            }
            assert!(!open, "{}: unterminated comment", x.name);
        }
    }
    // A name that would end a comment or a line is rejected before anything is emitted.
    for bad in ["a*/b", "a\nb", "a/*", "x__y", "Name", "_x"] {
        let spec = SPEC.replacen("name: dc_motor", &format!("name: {bad:?}"), 1);
        assert!(
            pipeline::compile_bytes(spec.as_bytes()).is_err(),
            "{bad:?} accepted"
        );
    }
}

/// Every float literal in the text (digits with a `.` or an exponent).
fn float_literals(text: &str) -> Vec<f64> {
    let b = text.as_bytes();
    let mut out = Vec::new();
    let mut i = 0;
    while i < b.len() {
        let starts = b[i].is_ascii_digit()
            && (i == 0
                || !(b[i - 1].is_ascii_alphanumeric() || b[i - 1] == b'_' || b[i - 1] == b'.'));
        if !starts {
            i += 1;
            continue;
        }
        let s = i;
        while i < b.len()
            && (b[i].is_ascii_digit()
                || b[i] == b'.'
                || b[i] == b'e'
                || b[i] == b'E'
                || ((b[i] == b'-' || b[i] == b'+') && (b[i - 1] == b'e' || b[i - 1] == b'E')))
        {
            i += 1;
        }
        let tok = &text[s..i];
        let neg = s > 0 && b[s - 1] == b'-';
        if (tok.contains('.') || tok.contains('e') || tok.contains('E'))
            && let Ok(v) = tok.parse::<f64>()
        {
            out.push(if neg { -v } else { v });
        }
    }
    out
}

#[test]
fn emitted_floats_round_trip_to_the_baked_bits() {
    for spec in [
        include_str!("../../examples/dc_motor.yaml"),
        include_str!("../../examples/inverted_pendulum.yaml"),
        include_str!("../../examples/speed_tracking.yaml"),
    ] {
        let c = pipeline::compile_bytes(spec.as_bytes()).expect("compiles");
        let baked = bake(&c.qp, &c.problem).expect("bake");
        let out = emit::generate(
            &c,
            Langs {
                rust: true,
                c: true,
            },
        )
        .expect("generate");
        for f in out.iter().filter(|f| !f.name.ends_with(".h")) {
            let lits: HashSet<u64> = float_literals(&f.contents)
                .iter()
                .map(|v| if *v == 0.0 { 0 } else { v.to_bits() })
                .collect();
            let mut checked = 0;
            for arr in &baked.reals {
                for v in arr.values.iter().filter(|v| v.is_finite() && **v != 0.0) {
                    checked += 1;
                    assert!(
                        lits.contains(&v.to_bits()),
                        "{}: baked {} value {v:e} ({:016x}) has no literal with its bits",
                        f.name,
                        arr.name,
                        v.to_bits()
                    );
                }
            }
            assert!(checked > 0);
        }
    }
}
