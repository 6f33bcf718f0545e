//! `mpc-gen`: the command line of SPEC §3.

use clap::{Args, Parser, Subcommand};
use std::io::Write;
use std::path::PathBuf;
use std::process::ExitCode;

use mpc_codegen::spec;

/// Compile a linear MPC problem written in YAML into a specialised controller.
#[derive(Parser, Debug)]
#[command(
    name = "mpc-gen",
    version,
    about,
    args_conflicts_with_subcommands = true
)]
struct Cli {
    #[command(subcommand)]
    command: Option<Command>,
    #[command(flatten)]
    generate: GenerateArgs,
}

#[derive(Args, Debug)]
struct GenerateArgs {
    /// The spec file (YAML).
    spec: Option<PathBuf>,
    /// Output folder for <name>.rs, <name>.h and <name>.c.
    #[arg(short = 'o', long = "out")]
    out: Option<PathBuf>,
    /// Languages to emit, comma-separated: rust, c.
    #[arg(long, value_delimiter = ',', default_value = "rust,c")]
    lang: Vec<String>,
}

#[derive(Subcommand, Debug)]
enum Command {
    /// Validate a spec and report what the theory says about it.
    Check {
        /// The spec file (YAML).
        spec: PathBuf,
        /// Print one JSON object on stdout instead of the report.
        #[arg(long)]
        json: bool,
    },
}

fn main() -> ExitCode {
    let cli = Cli::parse();
    match cli.command {
        Some(Command::Check { spec, json }) => check(&spec, json),
        None => generate(cli.generate),
    }
}

fn fail(e: &spec::SpecError, path: &std::path::Path) -> ExitCode {
    eprintln!("error: {}: {e}", path.display());
    ExitCode::from(1)
}

fn check(path: &std::path::Path, as_json: bool) -> ExitCode {
    match spec::load(path) {
        Ok((problem, analysis)) => {
            let mut stdout = std::io::stdout().lock();
            let written = if as_json {
                let v = mpc_codegen::report::json(&problem, &analysis);
                writeln!(stdout, "{v}")
            } else {
                write!(
                    stdout,
                    "{}",
                    mpc_codegen::report::text(&problem, &analysis, &path.display().to_string())
                )
            };
            if as_json {
                for w in &analysis.warnings {
                    eprintln!("warning: {w}");
                }
            }
            match written.and_then(|_| stdout.flush()) {
                Ok(()) => ExitCode::SUCCESS,
                Err(e) if e.kind() == std::io::ErrorKind::BrokenPipe => ExitCode::SUCCESS,
                Err(e) => {
                    eprintln!("error: cannot write the report: {e}");
                    ExitCode::from(2)
                }
            }
        }
        Err(e) => fail(&e, path),
    }
}

fn generate(args: GenerateArgs) -> ExitCode {
    let Some(path) = args.spec else {
        eprintln!(
            "error: no spec given\n  usage: mpc-gen SPEC -o DIR [--lang rust,c] | mpc-gen check SPEC [--json]"
        );
        return ExitCode::from(2);
    };
    for l in &args.lang {
        if l != "rust" && l != "c" {
            eprintln!("error: --lang {l}: unknown language; write rust, c or rust,c");
            return ExitCode::from(2);
        }
    }
    if let Err(e) = spec::load(&path) {
        return fail(&e, &path);
    }
    let Some(_out) = args.out else {
        eprintln!("error: no output folder given: add -o DIR");
        return ExitCode::from(2);
    };
    eprintln!(
        "error: {}: the spec is valid, but code generation is not part of this build yet \
         (see the README's status section)",
        path.display()
    );
    ExitCode::from(2)
}
