//! `mpc-gen`: the command line (docs/REFERENCE.md §3).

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
    /// Run the closed loop of the spec's `simulation` and write its CSV (docs/REFERENCE.md §3).
    Simulate {
        /// The spec file (YAML).
        spec: PathBuf,
        /// Number of steps (overrides simulation.steps; 1 to 1000000).
        #[arg(long, value_parser = parse_steps)]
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
        /// Overwrite an existing -o FILE that is not a CSV of mpc-gen simulate (never
        /// the spec itself).
        #[arg(long)]
        force: bool,
    },
    /// Run every engine (reference, rust, c) on the closed loop and on random states
    /// and compare them; exit 0 only when they agree.
    Verify {
        /// The spec file (YAML).
        spec: PathBuf,
        /// Number of random states (0 to 1000000).
        #[arg(long, default_value_t = mpc_codegen::verify::RANDOM_STATES, value_parser = parse_samples)]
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

/// `--steps`: a whole number within the limits of `simulation.steps`.
fn parse_steps(s: &str) -> Result<usize, String> {
    let max = mpc_codegen::spec::schema::MAX_SIM_STEPS;
    match s.trim().parse::<u64>() {
        Ok(k) if (1..=max as u64).contains(&k) => Ok(k as usize),
        _ => Err(format!(
            "write a whole number of steps from 1 to {max} (the limit of simulation.steps)"
        )),
    }
}

/// `--samples`: a whole number from 0 to [`mpc_codegen::verify::MAX_SAMPLES`].
fn parse_samples(s: &str) -> Result<usize, String> {
    let max = mpc_codegen::verify::MAX_SAMPLES;
    match s.trim().parse::<u64>() {
        Ok(k) if k <= max as u64 => Ok(k as usize),
        _ => Err(format!(
            "write a whole number of random states from 0 to {max}"
        )),
    }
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
            force,
        }) => simulate(&spec, steps, engine, out.as_deref(), plot.as_deref(), force),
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
    let inputs = [path.as_path()];
    let options = emit::WriteOptions {
        force: args.force,
        inputs: &inputs,
    };
    match emit::write_outputs_with(&out, &files, options) {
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

/// Whether an existing `-o` file of `simulate` may be replaced without `--force`: it
/// is empty, or its first line is the header of a CSV that `simulate` writes (`k,t,`).
fn is_simulate_csv(path: &std::path::Path) -> bool {
    use std::io::Read;
    let Ok(f) = std::fs::File::open(path) else {
        return false;
    };
    let mut head = Vec::new();
    if f.take(512).read_to_end(&mut head).is_err() {
        return false;
    }
    head.is_empty() || head.starts_with(b"k,t,")
}

fn simulate(
    path: &std::path::Path,
    steps: Option<usize>,
    engine: Engine,
    out: Option<&std::path::Path>,
    plot: Option<&std::path::Path>,
    force: bool,
) -> ExitCode {
    // Every output is checked before any work: the spec is never overwritten, a file
    // that is not a CSV of ours only with --force.
    let inputs = [path];
    let csv_target = match out {
        Some(o) => {
            let rules = emit::FileRules {
                force,
                inputs: &inputs,
                ours: is_simulate_csv,
                what: "a CSV written by mpc-gen simulate",
            };
            match emit::check_file_target(o, &rules) {
                Ok(t) => Some(t),
                Err(e) => {
                    eprintln!("error: -o: {e}");
                    return ExitCode::from(2);
                }
            }
        }
        None => None,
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
        if emit::same_file(p, path) {
            eprintln!(
                "error: --plot {}: this is the spec being read; it is never overwritten",
                p.display()
            );
            return ExitCode::from(2);
        }
        if out.is_some_and(|o| o == p || emit::same_file(o, p)) {
            eprintln!(
                "error: -o and --plot name the same file {}; give the plot its own name",
                p.display()
            );
            return ExitCode::from(2);
        }
    }
    let compiled = match mpc_codegen::pipeline::compile_file(path) {
        Ok(c) => c,
        Err(e) => return fail(&e, path),
    };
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
    // The loop is streamed: each row is written as it is computed, so memory does not
    // grow with the step count (only --plot keeps the rows, for the figure).
    let mut bad = 0usize;
    let mut run = |w: &mut dyn Write| -> Result<(), RunError> {
        let mut kept = Vec::new();
        let mut pipe_closed = false;
        let mut written = sim::write_csv_header(problem, w);
        for row in sim::ClosedLoop::new(problem, steps, &mut progress) {
            if row.status == mpc_codegen::engine::external::STATUS_DRIVER_FAILED {
                return Err(RunError::Driver);
            }
            if row.status != 0 {
                bad += 1;
            }
            if written.is_ok() && !pipe_closed {
                written = sim::write_csv_row(problem, &row, w);
            }
            match &written {
                Err(e) if e.kind() == std::io::ErrorKind::BrokenPipe && out.is_none() => {
                    // Standard output was closed (`| head`): the rest goes unread.
                    pipe_closed = true;
                    written = Ok(());
                    if plot.is_none() {
                        break;
                    }
                }
                Err(_) => break,
                Ok(()) => {}
            }
            if plot.is_some() {
                kept.push(row);
            }
        }
        written.map_err(RunError::Io)?;
        if !pipe_closed {
            match w.flush() {
                Err(e) if e.kind() == std::io::ErrorKind::BrokenPipe && out.is_none() => {}
                r => r.map_err(RunError::Io)?,
            }
        }
        if let Some(p) = plot {
            let trace = mpc_codegen::trace::Trace { rows: kept };
            p.parent()
                .filter(|d| !d.as_os_str().is_empty())
                .map_or(Ok(()), std::fs::create_dir_all)
                .map_err(|e| e.to_string())
                .and_then(|()| {
                    mpc_codegen::plot::plot(problem, &trace, p).map_err(|e| e.to_string())
                })
                .map_err(RunError::Plot)?;
        }
        Ok(())
    };
    let result = match (out, csv_target) {
        (Some(o), Some(target)) => {
            let mut inner = None;
            let written = emit::write_file_streamed(o, target, |w| {
                let r = run(w);
                let failed = r.is_err();
                inner = Some(r);
                if failed {
                    Err(std::io::Error::other("the run failed"))
                } else {
                    Ok(())
                }
            });
            match (inner, written) {
                (Some(Err(e)), _) => Err(e),
                (_, Err(e)) => Err(RunError::Write(o.to_path_buf(), e)),
                _ => Ok(()),
            }
        }
        _ => {
            let mut stdout = std::io::BufWriter::new(std::io::stdout().lock());
            run(&mut stdout)
        }
    };
    match result {
        Ok(()) => {}
        Err(RunError::Driver) => {
            eprintln!("error: the compiled controller stopped answering");
            return ExitCode::from(2);
        }
        Err(RunError::Io(e)) => {
            eprintln!("error: cannot write the CSV: {e}");
            return ExitCode::from(2);
        }
        Err(RunError::Write(o, e)) => {
            eprintln!("error: cannot write {}: {e}", o.display());
            return ExitCode::from(2);
        }
        Err(RunError::Plot(e)) => {
            eprintln!("error: {e}");
            return ExitCode::from(2);
        }
    }
    if bad > 0 {
        eprintln!("note: {bad} of {steps} steps did not solve to optimality (status != 0)");
    }
    ExitCode::SUCCESS
}

/// Why a `simulate` run failed.
enum RunError {
    /// The compiled controller stopped answering.
    Driver,
    /// Writing a row failed.
    Io(std::io::Error),
    /// Writing (or renaming) the -o file failed.
    Write(PathBuf, std::io::Error),
    /// The plot failed.
    Plot(String),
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
    let mut ok = true;
    println!(
        "verify {}: closed loop of {steps} steps and {} random states (seed {seed}); tolerance {tol:e} relative",
        problem.name, samples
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
        let viol = v::check_constraints(&compiled, &trace, v::constraint_tolerance(&compiled));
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
        let (d_pts, mism_pts) = v::compare_at_iter(
            &mut point_engine.engine,
            &mut fresh_reference,
            v::sample_iter(&compiled, samples, seed),
        );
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
