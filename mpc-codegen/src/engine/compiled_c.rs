//! `simulate --engine c`: the emitted C plus a small driver, compiled with the system's
//! C compiler (`$CC`, default `cc`) and run as an [`ExternalEngine`].
//!
//! The driver speaks the line protocol of [`super::external`]: per request it reads
//! MEAS + NV + NU + WINDOW hexadecimal f64 bit patterns (x — or y with an estimator —,
//! v, u(k-1), the reference window), gives v to `<name>_set_measured` when NV > 0,
//! converts them to `<name>_real`, writes u(k-1) into the workspace field
//! `<name>_workspace::u_prev` (the controller's own record of the last applied input,
//! which `<name>_step` reads and then overwrites with the input it returns), calls
//! `<name>_step` and answers `status iterations u... [xhat... dhat...]` (widened to
//! double, as bit patterns; the estimate with an estimator). The closed loop itself
//! stays in [`crate::sim`].

use std::process::Command;

use super::external::{BuildDir, ExternalEngine, ExternalError, Layout, run_build};
use crate::problem::Problem;

/// The default flags of [`start_c`]: strict ISO C99, optimised.
pub const DEFAULT_FLAGS: &[&str] = &["-std=c99", "-O2"];

pub use super::compiled::CompiledEngine;

/// The driver's C source for the controller `name` (its header is `<name>.h`).
pub fn c_driver(name: &str) -> String {
    let upper = name.to_uppercase();
    format!(
        r#"/* Closed-loop driver of mpc-gen's c engine: reads requests, answers steps. */
#include <stdio.h>
#include <string.h>

#include "{name}.h"

#if {upper}_HAS_ESTIMATOR
#define MEAS {upper}_NY
#else
#define MEAS {upper}_NX
#endif
#define COUNT (MEAS + {upper}_NV + {upper}_NU + {upper}_WINDOW)

static double from_bits(unsigned long long b)
{{
    double v;
    memcpy(&v, &b, sizeof v);
    return v;
}}

static unsigned long long to_bits(double v)
{{
    unsigned long long b;
    memcpy(&b, &v, sizeof b);
    return b;
}}

int main(void)
{{
    static {name}_workspace ws;
    static {name}_real x[MEAS], r[{upper}_WINDOW], u[{upper}_NU];
    static double req[COUNT];
#if {upper}_NV > 0
    static {name}_real v[{upper}_NV];
#endif
#if {upper}_HAS_ESTIMATOR
    static {name}_real xhat[{upper}_NX], dhat[{upper}_ND + 1];
#endif
    int i, st;
    if (sizeof(double) != sizeof(unsigned long long)) {{
        return 2;
    }}
    {name}_init(&ws);
    for (;;) {{
        for (i = 0; i < COUNT; ++i) {{
            unsigned long long b;
            if (scanf("%llx", &b) != 1) {{
                return 0;
            }}
            req[i] = from_bits(b);
        }}
        for (i = 0; i < MEAS; ++i) {{
            x[i] = ({name}_real)req[i];
        }}
#if {upper}_NV > 0
        for (i = 0; i < {upper}_NV; ++i) {{
            v[i] = ({name}_real)req[MEAS + i];
        }}
        {name}_set_measured(&ws, v);
#endif
        /* u(k-1) lives in the workspace: the request's value overrides it. */
        for (i = 0; i < {upper}_NU; ++i) {{
            ws.u_prev[i] = ({name}_real)req[MEAS + {upper}_NV + i];
        }}
        for (i = 0; i < {upper}_WINDOW; ++i) {{
            r[i] = ({name}_real)req[MEAS + {upper}_NV + {upper}_NU + i];
        }}
        st = {name}_step(&ws, x, r, u);
        printf("%d %d", st, ws.iterations);
        for (i = 0; i < {upper}_NU; ++i) {{
            printf(" %016llx", to_bits((double)u[i]));
        }}
#if {upper}_HAS_ESTIMATOR
        {name}_estimate(&ws, xhat, dhat);
        for (i = 0; i < {upper}_NX; ++i) {{
            printf(" %016llx", to_bits((double)xhat[i]));
        }}
        for (i = 0; i < {upper}_ND; ++i) {{
            printf(" %016llx", to_bits((double)dhat[i]));
        }}
#endif
        printf("\n");
        fflush(stdout);
    }}
}}
"#
    )
}

/// Build the emitted C (`header`, `source`) of `problem` with `$CC` (default `cc`)
/// `-std=c99 -O2` and start it. `$CC` is split on white space as make does
/// (`CC="gcc -O0"` runs `gcc` with `-O0` before the default flags); `CFLAGS` is not
/// read.
pub fn start_c(
    problem: &Problem,
    header: &str,
    source: &str,
) -> Result<CompiledEngine, ExternalError> {
    start_c_with(problem, header, source, &cc_from_env(), DEFAULT_FLAGS)
}

/// The C compiler command: `$CC` when it holds a word, else `cc`.
pub fn cc_from_env() -> String {
    match std::env::var("CC") {
        Ok(cc) if !cc.trim().is_empty() => cc,
        _ => "cc".into(),
    }
}

/// Splits a compiler command such as `$CC` on white space, as make does: the program
/// and the arguments that go before every other flag. `None` when it holds no word.
pub fn split_command(cc: &str) -> Option<(&str, Vec<&str>)> {
    let mut words = cc.split_whitespace();
    let program = words.next()?;
    Some((program, words.collect()))
}

/// [`start_c`] with an explicit compiler and flags (e.g. sanitizers). `cc` may hold
/// arguments after the program (see [`split_command`]).
pub fn start_c_with(
    problem: &Problem,
    header: &str,
    source: &str,
    cc: &str,
    flags: &[&str],
) -> Result<CompiledEngine, ExternalError> {
    let dir = BuildDir::new("c")?;
    let name = &problem.name;
    std::fs::write(dir.path.join(format!("{name}.h")), header)?;
    let src = dir.path.join(format!("{name}.c"));
    std::fs::write(&src, source)?;
    let main = dir.path.join("driver.c");
    std::fs::write(&main, c_driver(name))?;
    let exe = dir.path.join("driver");
    let (program, cc_args) = split_command(cc).unwrap_or(("cc", Vec::new()));
    let mut cmd = Command::new(program);
    cmd.args(cc_args)
        .args(flags)
        .arg("-I")
        .arg(&dir.path)
        .arg("-o")
        .arg(&exe)
        .arg(&main)
        .arg(&src)
        .current_dir(&dir.path);
    run_build(cmd, cc)?;
    let engine = ExternalEngine::start(&exe, Layout::of(problem))?;
    Ok(CompiledEngine { engine, _dir: dir })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_compiler_command_is_split_like_make_does() {
        assert_eq!(split_command("gcc -O0"), Some(("gcc", vec!["-O0"])));
        assert_eq!(
            split_command("  ccache  clang\t-m32 "),
            Some(("ccache", vec!["clang", "-m32"]))
        );
        assert_eq!(split_command("cc"), Some(("cc", vec![])));
        assert_eq!(split_command(" \t"), None);
    }
}
