//! `mpc-gen`: the command line (docs/REFERENCE.md §3).

use clap::{Args, Parser, Subcommand};
use std::io::{IsTerminal, Write};
use std::path::PathBuf;
use std::process::ExitCode;

use mpc_codegen::emit::{self, Langs};
use mpc_codegen::engine::reference::ReferenceEngine;
use mpc_codegen::sim::{self, StepEngine};
use mpc_codegen::spec;

/// Every form of the command line, one a line (the usage line of `--help` and of the
/// "no spec given" error).
const USAGE: &str = "\
mpc-gen SPEC -o DIR [--lang rust,c] [--force]
       mpc-gen check SPEC [--json]
       mpc-gen simulate SPEC [--steps K] [--engine reference|rust|c] [-o FILE.csv] [--plot FILE.svg|FILE.png] [--force]
       mpc-gen verify SPEC [--samples S] [--seed X] [--engines rust,c] [--json]
       mpc-gen certify SPEC [--json] [--regions FILE.json] [--max-regions R] [--max-seconds T] [--estimate-samples E]";

/// The exit codes (docs/REFERENCE.md §3), shown at the end of `--help`.
const EXIT_CODES: &str = "\
Exit codes:
  0  done: generated, the spec checks, the loop ran, the engines agree
  1  the spec is rejected (a located message); check: the spec's own closed loop fails;
     verify: the engines disagree, or the loop violates a constraint or fails
  2  a usage, file or tool problem (a flag, -o, a missing rustc or cc)
  3  simulate: some step ended with an error status (< 0); the CSV is still written
  (certify: 1 also when a limit stopped it; it then reports the regions so far and a
  lower bound)

A step fails when no input satisfies every hard constraint (status -1): soften the
state or output bounds (constraints.soft), start from a feasible simulation.x0, or use
`terminal: tracking`; `mpc-gen check SPEC` names the constraints that cannot hold.";

/// Exit code of `simulate` when some step of the loop ended with an error status.
const EXIT_STEP_FAILED: u8 = 3;

/// Compile a linear MPC problem written in YAML into a specialised controller.
#[derive(Parser, Debug)]
#[command(
    name = "mpc-gen",
    version,
    about,
    override_usage = USAGE,
    after_help = EXIT_CODES,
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
    /// Output folder for NAME.rs, NAME.h and NAME.c (NAME: the spec's name).
    #[arg(short = 'o', long = "out")]
    out: Option<PathBuf>,
    /// Languages to emit, comma-separated: rust, c (any case).
    #[arg(long, value_delimiter = ',', default_value = "rust,c", value_parser = parse_lang)]
    lang: Vec<Lang>,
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
        /// Print one JSON object on stdout instead of the report (an `error` object
        /// when the spec is rejected).
        #[arg(long)]
        json: bool,
    },
    /// Run the closed loop of the spec's `simulation` and write its CSV (docs/REFERENCE.md §3);
    /// exit 3 when a step ends with an error status (the CSV is still written).
    Simulate {
        /// The spec file (YAML).
        spec: PathBuf,
        /// Number of steps (overrides simulation.steps; 1 to 1000000).
        #[arg(long, value_parser = parse_steps)]
        steps: Option<usize>,
        /// The engine that computes the inputs.
        #[arg(long, value_enum, ignore_case = true, default_value = "reference")]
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
        /// Engines to compare with the reference, comma-separated: rust, c (any case).
        #[arg(long, value_delimiter = ',', default_value = "rust,c", value_parser = parse_lang)]
        engines: Vec<Lang>,
        /// Print one JSON object on stdout instead of the report.
        #[arg(long)]
        json: bool,
    },
    /// Certify the largest number of QP iterations the generated routine needs, cold
    /// started, over the parameter box of the spec (docs/REFERENCE.md, "certify").
    Certify {
        /// The spec file (YAML).
        spec: PathBuf,
        /// Print one JSON object on stdout instead of the report.
        #[arg(long)]
        json: bool,
        /// Also write every region (iterations, updates, centre, steps) to this JSON file.
        #[arg(long)]
        regions: Option<PathBuf>,
        /// Stop after this many regions (the answer is then a lower bound; exit 1).
        #[arg(long, default_value_t = mpc_codegen::certify::DEFAULT_MAX_REGIONS)]
        max_regions: usize,
        /// Stop after this many seconds (the answer is then a lower bound; exit 1).
        #[arg(long, default_value_t = mpc_codegen::certify::DEFAULT_MAX_SECONDS)]
        max_seconds: f64,
        /// When a limit stops it: estimate the number of regions from up to this many
        /// uniform points of the box (in another 5 % of --max-seconds, at most 5 s; 0: none).
        #[arg(long, default_value_t = mpc_codegen::certify::DEFAULT_ESTIMATE_SAMPLES)]
        estimate_samples: usize,
    },
}

/// A language to emit, or a compiled engine of `verify`.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
enum Lang {
    Rust,
    C,
}

impl Lang {
    fn name(self) -> &'static str {
        match self {
            Lang::Rust => "rust",
            Lang::C => "c",
        }
    }
}

/// `--lang` and `--engines`: rust (or rs) and c, in any case, spaces around ignored.
fn parse_lang(s: &str) -> Result<Lang, String> {
    match s.trim().to_ascii_lowercase().as_str() {
        "rust" | "rs" => Ok(Lang::Rust),
        "c" => Ok(Lang::C),
        _ => Err("write rust, c or rust,c".into()),
    }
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
            json,
        }) => verify(&spec, samples, seed, &engines, json),
        Some(Command::Certify {
            spec,
            json,
            regions,
            max_regions,
            max_seconds,
            estimate_samples,
        }) => certify(
            &spec,
            json,
            regions.as_deref(),
            (max_regions, max_seconds, estimate_samples),
        ),
        None => generate(cli.generate),
    }
}

fn certify(
    path: &std::path::Path,
    as_json: bool,
    regions: Option<&std::path::Path>,
    (max_regions, max_seconds, estimate_samples): (usize, f64, usize),
) -> ExitCode {
    use mpc_codegen::certify as c;
    let compiled = match mpc_codegen::pipeline::compile_file(path) {
        Ok(c) => c,
        Err(e) => return fail_json(&e, path, as_json),
    };
    let opts = c::Options {
        max_regions,
        max_seconds,
        estimate_samples,
        keep_regions: regions.is_some(),
        ..c::Options::default()
    };
    let cert = match c::certify(&compiled, &opts) {
        Ok(v) => v,
        Err(e) => return fail_json(&e, path, as_json),
    };
    if let Some(file) = regions {
        let list: Vec<serde_json::Value> = cert
            .region_list
            .iter()
            .map(|r| {
                serde_json::json!({
                    "iterations": r.iterations,
                    "factor_updates": r.updates,
                    "end": r.end,
                    "theta": r.theta,
                    "radius": r.radius,
                    "steps": r.steps,
                })
            })
            .collect();
        let text = serde_json::json!({ "regions": list }).to_string();
        if let Err(e) = std::fs::write(file, text + "\n") {
            eprintln!("error: cannot write {}: {e}", file.display());
            return ExitCode::from(2);
        }
    }
    let mut stdout = std::io::stdout().lock();
    let written = if as_json {
        writeln!(stdout, "{}", c::json(&compiled, &cert))
    } else {
        write!(stdout, "{}", c::text(&compiled, &cert))
    };
    let _ = written.and_then(|_| stdout.flush());
    if cert.complete {
        ExitCode::SUCCESS
    } else {
        eprintln!(
            "error: {}: certify stopped at its limit after {} regions ({:.1} s): the region count explodes; {} iterations is a lower bound (attained at the point reported), not a certificate; raise --max-regions / --max-seconds, shrink the certify box or the horizon",
            path.display(),
            cert.regions,
            cert.seconds,
            cert.max_iterations
        );
        ExitCode::from(1)
    }
}

fn fail(e: &spec::SpecError, path: &std::path::Path) -> ExitCode {
    eprintln!("error: {}: {e}", path.display());
    ExitCode::from(1)
}

/// [`fail`], and with `--json` the error as one JSON object on stdout.
fn fail_json(e: &spec::SpecError, path: &std::path::Path, as_json: bool) -> ExitCode {
    if as_json {
        let v = mpc_codegen::report::error_json(e, &path.display().to_string());
        let mut stdout = std::io::stdout().lock();
        let _ = writeln!(stdout, "{v}").and_then(|_| stdout.flush());
    }
    fail(e, path)
}

fn check(path: &std::path::Path, as_json: bool) -> ExitCode {
    match mpc_codegen::pipeline::compile_file(path) {
        Ok(c) => {
            let (problem, analysis, qp) = (&c.problem, &c.analysis, &c.qp);
            let mut stdout = std::io::stdout().lock();
            let (written, ok) = if as_json {
                let v = mpc_codegen::report::json(problem, analysis, qp);
                // The report's warnings: the analysis's and check's own (workspace size,
                // iteration cap).
                for w in v["warnings"].as_array().into_iter().flatten() {
                    if let Some(w) = w.as_str() {
                        eprintln!("warning: {w}");
                    }
                }
                let ok = v["ok"] != false;
                if !ok {
                    let f = &v["closed_loop"]["first_failure"];
                    eprintln!(
                        "error: {}: the closed loop of `simulation` fails: {} of {} steps end with an error status, the first at step {} (status {}); see closed_loop in the JSON",
                        path.display(),
                        v["closed_loop"]["failed_steps"],
                        v["closed_loop"]["steps"],
                        f["step"],
                        f["status"]
                    );
                    if let Some(h) = f["help"].as_str() {
                        eprintln!("  help: {h}");
                    }
                }
                (writeln!(stdout, "{v}"), ok)
            } else {
                let (text, ok) = mpc_codegen::report::text_verdict(
                    problem,
                    analysis,
                    qp,
                    &path.display().to_string(),
                );
                if !ok {
                    eprintln!(
                        "error: {}: the controller fails on the spec's own closed loop; the report's error section names the first failing step and the constraints that cannot hold",
                        path.display()
                    );
                }
                (write!(stdout, "{text}"), ok)
            };
            let code = if ok {
                ExitCode::SUCCESS
            } else {
                ExitCode::from(1)
            };
            match written.and_then(|_| stdout.flush()) {
                Ok(()) => code,
                Err(e) if e.kind() == std::io::ErrorKind::BrokenPipe => code,
                Err(e) => {
                    eprintln!("error: cannot write the report: {e}");
                    ExitCode::from(2)
                }
            }
        }
        Err(e) => fail_json(&e, path, as_json),
    }
}

fn generate(args: GenerateArgs) -> ExitCode {
    let Some(path) = args.spec else {
        eprintln!("error: no spec given\n\nUsage: {USAGE}\n\nFor more information, try '--help'.");
        return ExitCode::from(2);
    };
    let langs = Langs {
        rust: args.lang.contains(&Lang::Rust),
        c: args.lang.contains(&Lang::C),
    };
    // Every flag before any work.
    let Some(out) = args.out else {
        eprintln!("error: no output folder given: add -o DIR");
        return ExitCode::from(2);
    };
    let compiled = match mpc_codegen::pipeline::compile_file(&path) {
        Ok(c) => c,
        Err(e) => return fail(&e, &path),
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
    // Steps with an error status: how many, and the first (k, status).
    let mut failed = 0usize;
    let mut first_failed: Option<(u64, i32)> = None;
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
            if row.status < 0 {
                failed += 1;
                first_failed.get_or_insert((row.k, row.status));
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
    if let Some((k, status)) = first_failed {
        eprintln!(
            "error: {}: {failed} of {steps} steps end with an error status, the first at step {k} (status {status}: {}); the CSV holds every step",
            path.display(),
            mpc_codegen::report::status_meaning(status)
        );
        eprintln!(
            "  help: `mpc-gen check {}` names the constraints that cannot hold; soften the state or output bounds (constraints.soft), start from a feasible simulation.x0, or use `terminal: tracking`",
            path.display()
        );
        return ExitCode::from(EXIT_STEP_FAILED);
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

/// One engine's line of `verify`.
struct EngineVerdict {
    name: &'static str,
    /// Why it could not be compared (emission or build failure).
    error: Option<String>,
    d_loop: f64,
    at: u64,
    mism_loop: usize,
    d_pts: f64,
    mism_pts: usize,
    violations: usize,
    failed_steps: usize,
    agree: bool,
}

fn violations_json(viol: &[mpc_codegen::verify::Violation]) -> serde_json::Value {
    serde_json::Value::Array(
        viol.iter()
            .take(20)
            .map(|v| serde_json::json!({"step": v.k, "what": v.what, "amount": v.amount}))
            .collect(),
    )
}

fn verify(
    path: &std::path::Path,
    samples: usize,
    seed: u64,
    engines: &[Lang],
    as_json: bool,
) -> ExitCode {
    use mpc_codegen::engine::external::ExternalError;
    use mpc_codegen::verify as v;
    use serde_json::json;
    let compiled = match mpc_codegen::pipeline::compile_file(path) {
        Ok(c) => c,
        Err(e) => return fail_json(&e, path, as_json),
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
    // Each engine once, in the order given.
    let mut order: Vec<Lang> = Vec::new();
    for l in engines {
        if !order.contains(l) {
            order.push(*l);
        }
    }
    let say = |line: String| {
        if !as_json {
            println!("{line}");
        }
    };
    let ref_trace = sim::simulate(problem, steps, &mut reference);
    say(format!(
        "verify {}: closed loop of {steps} steps and {} random states (seed {seed}); tolerance {tol:e} relative",
        problem.name, samples
    ));
    let violations = v::check_constraints(&compiled, &ref_trace, v::CONSTRAINT_TOL);
    let ref_failed = ref_trace.rows.iter().filter(|r| r.status < 0).count();
    say(format!(
        "  reference  constraint violations along the loop: {}{}; steps with an error status: {ref_failed}",
        violations.len(),
        violations.first().map_or(String::new(), |f| format!(
            " (the first at step {}: {} by {:.3e})",
            f.k, f.what, f.amount
        ))
    ));
    let loop_ok = violations.is_empty() && ref_failed == 0;
    let mut results: Vec<EngineVerdict> = Vec::new();
    for lang in order {
        let name = lang.name();
        let langs = Langs {
            rust: lang == Lang::Rust,
            c: lang == Lang::C,
        };
        let mut verdict = EngineVerdict {
            name,
            error: None,
            d_loop: 0.0,
            at: 0,
            mism_loop: 0,
            d_pts: 0.0,
            mism_pts: 0,
            violations: 0,
            failed_steps: 0,
            agree: false,
        };
        let files = match emit::generate(&compiled, langs) {
            Ok(f) => f,
            Err(e) => {
                say(format!("  {name:9}  FAILED: cannot emit: {e}"));
                verdict.error = Some(format!("cannot emit: {e}"));
                results.push(verdict);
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
        // A compiler that cannot be run is the machine's problem, not a disagreement.
        let tool_missing = |e: &ExternalError| -> ExitCode {
            eprintln!("error: --engines {name}: {e}");
            eprintln!(
                "  help: {}, or leave the engine out (--engines {})",
                if lang == Lang::Rust {
                    "install Rust (rustup.rs) or point RUSTC at rustc"
                } else {
                    "install a C compiler or point CC at one"
                },
                if lang == Lang::Rust { "c" } else { "rust" }
            );
            if as_json {
                println!(
                    "{}",
                    json!({"ok": false, "error": {"message": e.to_string(), "engine": name}})
                );
            }
            ExitCode::from(2)
        };
        let mut loop_engine = match start(&files) {
            Ok(e) => e,
            Err(e @ ExternalError::Tool { .. }) => return tool_missing(&e),
            Err(e) => {
                say(format!("  {name:9}  FAILED: {e}"));
                verdict.error = Some(e.to_string());
                results.push(verdict);
                continue;
            }
        };
        let trace = sim::simulate(problem, steps, &mut loop_engine.engine);
        let (d_loop, at, mism_loop) = v::compare_traces(&trace, &ref_trace);
        let viol = v::check_constraints(&compiled, &trace, v::constraint_tolerance(&compiled));
        let mut point_engine = match start(&files) {
            Ok(e) => e,
            Err(e @ ExternalError::Tool { .. }) => return tool_missing(&e),
            Err(e) => {
                say(format!("  {name:9}  FAILED: {e}"));
                verdict.error = Some(e.to_string());
                results.push(verdict);
                continue;
            }
        };
        let mut fresh_reference = match new_reference() {
            Ok(r) => r,
            Err(e) => {
                verdict.error = Some(e.to_string());
                results.push(verdict);
                continue;
            }
        };
        let (d_pts, mism_pts) = v::compare_at_iter(
            &mut point_engine.engine,
            &mut fresh_reference,
            v::sample_iter(&compiled, samples, seed),
        );
        // Agreement with the reference; the engine's own loop must also keep the
        // constraints (a separate verdict: both may fail the same way).
        let agree = d_loop <= tol && d_pts <= tol && mism_loop == 0 && mism_pts == 0;
        say(format!(
            "  {name:9}  closed loop: max diff {d_loop:.2e} (step {at}), status mismatches {mism_loop}; \
             random states: max diff {d_pts:.2e}, status mismatches {mism_pts}; violations {}  {}",
            viol.len(),
            match (agree, viol.is_empty()) {
                (true, true) => "ok",
                (true, false) => "agrees, VIOLATES",
                (false, _) => "DISAGREE",
            }
        ));
        verdict = EngineVerdict {
            d_loop,
            at,
            mism_loop,
            d_pts,
            mism_pts,
            violations: viol.len(),
            failed_steps: trace.rows.iter().filter(|r| r.status < 0).count(),
            agree,
            ..verdict
        };
        results.push(verdict);
    }
    let engines_ok = results.iter().all(|r| r.agree && r.error.is_none());
    let engines_keep = results.iter().all(|r| r.violations == 0);
    let ok = loop_ok && engines_ok && engines_keep;
    if as_json {
        let v = json!({
            "ok": ok,
            "spec": problem.name,
            "steps": steps,
            "samples": samples,
            "seed": seed,
            "tolerance": tol,
            "reference": {
                "violations": violations.len(),
                "first_violations": violations_json(&violations),
                "failed_steps": ref_failed,
            },
            "engines": results.iter().map(|r| json!({
                "engine": r.name,
                "agree": r.agree,
                "error": r.error,
                "closed_loop": {
                    "max_diff": r.d_loop,
                    "at_step": r.at,
                    "status_mismatches": r.mism_loop,
                    "violations": r.violations,
                    "failed_steps": r.failed_steps,
                },
                "random_states": {
                    "max_diff": r.d_pts,
                    "status_mismatches": r.mism_pts,
                },
            })).collect::<Vec<_>>(),
        });
        let mut stdout = std::io::stdout().lock();
        let _ = writeln!(stdout, "{v}").and_then(|_| stdout.flush());
    }
    if ok {
        say("verify: all engines agree".into());
        return ExitCode::SUCCESS;
    }
    let mut why = Vec::new();
    if !engines_ok {
        why.push("the engines disagree".to_owned());
    }
    if !violations.is_empty() {
        why.push(format!(
            "the closed loop violates its constraints {} times",
            violations.len()
        ));
    }
    for r in results.iter().filter(|r| r.violations > 0) {
        why.push(format!(
            "the {} controller's loop violates its constraints {} times",
            r.name, r.violations
        ));
    }
    if ref_failed > 0 {
        why.push(format!(
            "{ref_failed} of {steps} steps end with an error status (`mpc-gen check` names the constraints that cannot hold)"
        ));
    }
    say(format!("verify: {}", why.join("; ")));
    ExitCode::from(1)
}
