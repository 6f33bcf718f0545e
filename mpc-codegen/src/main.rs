//! `mpc-gen`: the command line of SPEC §3.

use clap::{Args, Parser, Subcommand};
use std::io::{IsTerminal, Write};
use std::path::PathBuf;
use std::process::ExitCode;

use mpc_codegen::emit::{self, Langs};
use mpc_codegen::engine::reference::ReferenceEngine;
use mpc_codegen::sim::{self, StepEngine};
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
    /// Overwrite files in DIR that were not written by mpc-gen.
    #[arg(long)]
    force: bool,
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
    /// Run the closed loop of the spec's `simulation` and write the CSV of SPEC §3.
    Simulate {
        /// The spec file (YAML).
        spec: PathBuf,
        /// Number of steps (overrides simulation.steps).
        #[arg(long)]
        steps: Option<usize>,
        /// The engine that computes the inputs.
        #[arg(long, value_enum, default_value = "reference")]
        engine: Engine,
        /// Write the CSV here (default: standard output).
        #[arg(short = 'o', long = "out")]
        out: Option<PathBuf>,
        /// Also draw the closed loop (FILE.svg or FILE.png).
        #[arg(long)]
        plot: Option<PathBuf>,
    },
    /// Run every engine (reference, rust, c) on the closed loop and on random states
    /// and compare them; exit 0 only when they agree.
    Verify {
        /// The spec file (YAML).
        spec: PathBuf,
        /// Number of random states.
        #[arg(long, default_value_t = mpc_codegen::verify::RANDOM_STATES)]
        samples: usize,
        /// Seed of the random states.
        #[arg(long, default_value_t = 1)]
        seed: u64,
        /// Engines to compare with the reference (default: rust,c).
        #[arg(long, value_delimiter = ',', default_value = "rust,c")]
        engines: Vec<String>,
    },
}

#[derive(clap::ValueEnum, Clone, Copy, Debug, PartialEq, Eq)]
enum Engine {
    /// Clarabel on the parametric QP, in-process.
    Reference,
    /// The emitted Rust, compiled with the system's rustc.
    Rust,
    /// The emitted C, compiled with the system's C compiler.
    C,
}

fn main() -> ExitCode {
    let cli = Cli::parse();
    match cli.command {
        Some(Command::Check { spec, json }) => check(&spec, json),
        Some(Command::Simulate {
            spec,
            steps,
            engine,
            out,
            plot,
        }) => simulate(&spec, steps, engine, out.as_deref(), plot.as_deref()),
        Some(Command::Verify {
            spec,
            samples,
            seed,
            engines,
        }) => verify(&spec, samples, seed, &engines),
        None => generate(cli.generate),
    }
}

fn fail(e: &spec::SpecError, path: &std::path::Path) -> ExitCode {
    eprintln!("error: {}: {e}", path.display());
    ExitCode::from(1)
}

fn check(path: &std::path::Path, as_json: bool) -> ExitCode {
    match mpc_codegen::pipeline::compile_file(path) {
        Ok(c) => {
            let (problem, analysis, qp) = (&c.problem, &c.analysis, &c.qp);
            let mut stdout = std::io::stdout().lock();
            let written = if as_json {
                let v = mpc_codegen::report::json(problem, analysis, qp);
                // The report's warnings: the analysis's and check's own (workspace size,
                // iteration cap).
                for w in v["warnings"].as_array().into_iter().flatten() {
                    if let Some(w) = w.as_str() {
                        eprintln!("warning: {w}");
                    }
                }
                writeln!(stdout, "{v}")
            } else {
                write!(
                    stdout,
                    "{}",
                    mpc_codegen::report::text(problem, analysis, qp, &path.display().to_string())
                )
            };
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
            "error: no spec given\n  usage: mpc-gen SPEC -o DIR [--lang rust,c] | mpc-gen check SPEC [--json] | mpc-gen simulate SPEC"
        );
        return ExitCode::from(2);
    };
    let mut langs = Langs {
        rust: false,
        c: false,
    };
    for l in &args.lang {
        match l.trim() {
            "rust" | "rs" => langs.rust = true,
            "c" => langs.c = true,
            other => {
                eprintln!("error: --lang {other}: unknown language; write rust, c or rust,c");
                return ExitCode::from(2);
            }
        }
    }
    let compiled = match mpc_codegen::pipeline::compile_file(&path) {
        Ok(c) => c,
        Err(e) => return fail(&e, &path),
    };
    let Some(out) = args.out else {
        eprintln!("error: no output folder given: add -o DIR");
        return ExitCode::from(2);
    };
    let files = match emit::generate(&compiled, langs) {
        Ok(f) => f,
        Err(e) => {
            eprintln!("error: {}: {e}", path.display());
            return ExitCode::from(1);
        }
    };
    match emit::write_outputs(&out, &files, args.force) {
        Ok(()) => {
            for f in &files {
                eprintln!("wrote {}", out.join(&f.name).display());
            }
            ExitCode::SUCCESS
        }
        Err(e) => {
            eprintln!("error: {e}");
            ExitCode::from(1)
        }
    }
}

/// Counts steps and draws a progress line on stderr when it is a terminal.
struct Progress<'a> {
    inner: &'a mut dyn StepEngine,
    done: usize,
    total: usize,
    show: bool,
}

impl StepEngine for Progress<'_> {
    fn step(
        &mut self,
        x: &nalgebra::DVector<f64>,
        u_prev: &nalgebra::DVector<f64>,
        window: &nalgebra::DVector<f64>,
    ) -> (nalgebra::DVector<f64>, i32, u32) {
        let out = self.inner.step(x, u_prev, window);
        self.done += 1;
        if self.show && (self.done.is_multiple_of(50) || self.done == self.total) {
            let width = 40;
            let filled = width * self.done / self.total.max(1);
            eprint!(
                "\r[{}{}] {}/{} steps",
                "#".repeat(filled),
                "-".repeat(width - filled),
                self.done,
                self.total
            );
            if self.done == self.total {
                eprintln!();
            }
        }
        out
    }

    fn set_measured(&mut self, v: &nalgebra::DVector<f64>) {
        self.inner.set_measured(v);
    }

    fn estimate(&self) -> Option<nalgebra::DVector<f64>> {
        self.inner.estimate()
    }
}

/// Write `bytes` to `path` through a temporary file in the same folder, renamed into
/// place only once everything is written: a failed run leaves `path` as it was.
fn write_atomic(path: &std::path::Path, bytes: &[u8]) -> std::io::Result<()> {
    let dir = match path.parent() {
        Some(d) if !d.as_os_str().is_empty() => d.to_path_buf(),
        _ => PathBuf::from("."),
    };
    let name = path
        .file_name()
        .map(|n| n.to_string_lossy().into_owned())
        .unwrap_or_default();
    std::fs::create_dir_all(&dir)?;
    let tmp = dir.join(format!(".{name}.mpc-gen-{}.tmp", std::process::id()));
    let result = std::fs::write(&tmp, bytes).and_then(|_| std::fs::rename(&tmp, path));
    if result.is_err() {
        let _ = std::fs::remove_file(&tmp);
    }
    result
}

fn simulate(
    path: &std::path::Path,
    steps: Option<usize>,
    engine: Engine,
    out: Option<&std::path::Path>,
    plot: Option<&std::path::Path>,
) -> ExitCode {
    let compiled = match mpc_codegen::pipeline::compile_file(path) {
        Ok(c) => c,
        Err(e) => return fail(&e, path),
    };
    if let Some(p) = plot {
        let ext = p
            .extension()
            .and_then(|e| e.to_str())
            .map(str::to_ascii_lowercase);
        if !matches!(ext.as_deref(), Some("svg") | Some("png")) {
            eprintln!(
                "error: --plot {}: the plot must be a .svg or .png file",
                p.display()
            );
            return ExitCode::from(2);
        }
    }
    let problem = &compiled.problem;
    let steps = steps.unwrap_or(problem.simulation.steps);
    let mut reference;
    let mut compiled_engine;
    let inner: &mut dyn StepEngine = match engine {
        Engine::Reference => {
            reference = match ReferenceEngine::controller(compiled.qp.clone(), &compiled.problem) {
                Ok(r) => r,
                Err(e) => {
                    eprintln!("error: {}: {e}", path.display());
                    return ExitCode::from(1);
                }
            };
            &mut reference
        }
        Engine::Rust | Engine::C => {
            let langs = Langs {
                rust: engine == Engine::Rust,
                c: engine == Engine::C,
            };
            let files = match emit::generate(&compiled, langs) {
                Ok(f) => f,
                Err(e) => {
                    eprintln!("error: {}: {e}", path.display());
                    return ExitCode::from(1);
                }
            };
            let started = match engine {
                Engine::Rust => {
                    mpc_codegen::engine::compiled::start_rust(problem, &files[0].contents)
                }
                _ => mpc_codegen::engine::compiled_c::start_c(
                    problem,
                    &files[0].contents,
                    &files[1].contents,
                ),
            };
            compiled_engine = match started {
                Ok(e) => e,
                Err(e) => {
                    eprintln!("error: {e}");
                    return ExitCode::from(2);
                }
            };
            &mut compiled_engine.engine
        }
    };
    let mut progress = Progress {
        inner,
        done: 0,
        total: steps,
        show: steps >= 200 && std::io::stderr().is_terminal(),
    };
    let trace = sim::simulate(problem, steps, &mut progress);
    if trace
        .rows
        .iter()
        .any(|r| r.status == mpc_codegen::engine::external::STATUS_DRIVER_FAILED)
    {
        eprintln!("error: the compiled controller stopped answering");
        return ExitCode::from(2);
    }
    let mut csv = Vec::new();
    if let Err(e) = sim::write_csv(problem, &trace, &mut csv) {
        eprintln!("error: cannot format the CSV: {e}");
        return ExitCode::from(2);
    }
    if let Some(p) = plot
        && let Err(e) = p
            .parent()
            .filter(|d| !d.as_os_str().is_empty())
            .map_or(Ok(()), std::fs::create_dir_all)
            .map_err(|e| e.to_string())
            .and_then(|()| mpc_codegen::plot::plot(problem, &trace, p).map_err(|e| e.to_string()))
    {
        eprintln!("error: {e}");
        return ExitCode::from(2);
    }
    match out {
        Some(o) => {
            if let Err(e) = write_atomic(o, &csv) {
                eprintln!("error: cannot write {}: {e}", o.display());
                return ExitCode::from(2);
            }
        }
        None => {
            let mut stdout = std::io::stdout().lock();
            if let Err(e) = stdout.write_all(&csv).and_then(|_| stdout.flush())
                && e.kind() != std::io::ErrorKind::BrokenPipe
            {
                eprintln!("error: cannot write the CSV: {e}");
                return ExitCode::from(2);
            }
        }
    }
    let bad = trace.rows.iter().filter(|r| r.status != 0).count();
    if bad > 0 {
        eprintln!("note: {bad} of {steps} steps did not solve to optimality (status != 0)");
    }
    ExitCode::SUCCESS
}

fn verify(path: &std::path::Path, samples: usize, seed: u64, engines: &[String]) -> ExitCode {
    use mpc_codegen::verify as v;
    let compiled = match mpc_codegen::pipeline::compile_file(path) {
        Ok(c) => c,
        Err(e) => return fail(&e, path),
    };
    let problem = &compiled.problem;
    let steps = problem.simulation.steps;
    let tol = v::tolerance(&compiled);
    let new_reference = || ReferenceEngine::controller(compiled.qp.clone(), &compiled.problem);
    let mut reference = match new_reference() {
        Ok(r) => r,
        Err(e) => {
            eprintln!("error: {}: {e}", path.display());
            return ExitCode::from(1);
        }
    };
    let ref_trace = sim::simulate(problem, steps, &mut reference);
    let points = v::random_samples(&compiled, samples, seed);
    let mut ok = true;
    println!(
        "verify {}: closed loop of {steps} steps and {} random states (seed {seed}); tolerance {tol:e} relative",
        problem.name,
        points.len()
    );
    let violations = v::check_constraints(&compiled, &ref_trace, v::CONSTRAINT_TOL);
    println!(
        "  reference  constraint violations along the loop: {}",
        violations.len()
    );
    ok &= violations.is_empty();
    for name in engines {
        let name = name.trim();
        let langs = Langs {
            rust: name == "rust",
            c: name == "c",
        };
        if !langs.rust && !langs.c {
            eprintln!("error: --engines {name}: unknown engine; write rust, c or rust,c");
            return ExitCode::from(2);
        }
        let files = match emit::generate(&compiled, langs) {
            Ok(f) => f,
            Err(e) => {
                println!("  {name:9}  FAILED: cannot emit: {e}");
                ok = false;
                continue;
            }
        };
        let start = |files: &[emit::OutputFile]| {
            if langs.rust {
                mpc_codegen::engine::compiled::start_rust(problem, &files[0].contents)
            } else {
                mpc_codegen::engine::compiled_c::start_c(
                    problem,
                    &files[0].contents,
                    &files[1].contents,
                )
            }
        };
        let mut loop_engine = match start(&files) {
            Ok(e) => e,
            Err(e) => {
                println!("  {name:9}  FAILED: {e}");
                ok = false;
                continue;
            }
        };
        let trace = sim::simulate(problem, steps, &mut loop_engine.engine);
        let (d_loop, at, mism_loop) = v::compare_traces(&trace, &ref_trace);
        let viol = v::check_constraints(&compiled, &trace, v::CONSTRAINT_TOL);
        let mut point_engine = match start(&files) {
            Ok(e) => e,
            Err(e) => {
                println!("  {name:9}  FAILED: {e}");
                ok = false;
                continue;
            }
        };
        let mut fresh_reference = match new_reference() {
            Ok(r) => r,
            Err(_) => {
                ok = false;
                continue;
            }
        };
        let (d_pts, mism_pts) =
            v::compare_at(&mut point_engine.engine, &mut fresh_reference, &points);
        let agree =
            d_loop <= tol && d_pts <= tol && mism_loop == 0 && mism_pts == 0 && viol.is_empty();
        println!(
            "  {name:9}  closed loop: max diff {d_loop:.2e} (step {at}), status mismatches {mism_loop}; \
             random states: max diff {d_pts:.2e}, status mismatches {mism_pts}; violations {}  {}",
            viol.len(),
            if agree { "ok" } else { "DISAGREE" }
        );
        ok &= agree;
    }
    if ok {
        println!("verify: all engines agree");
        ExitCode::SUCCESS
    } else {
        println!("verify: the engines disagree");
        ExitCode::from(1)
    }
}
