//! Engines that run generated code: the emitted Rust or C, compiled with the
//! system's compiler into a small driver process that answers one step per line.
//!
//! The protocol is plain text, one request per line: the state x (with an estimator,
//! REFERENCE §5: the measured output y), the measured disturbance v (when there is one),
//! u(k-1) and the reference window as the hexadecimal bit patterns of f64 values; the
//! answer is `status iterations u... [xhat... dhat...]` with the numbers again as bit
//! patterns (the estimate with an estimator). Bits, not decimals, so
//! that nothing is lost between the processes. The closed loop itself stays in
//! [`crate::sim::simulate`], so every engine runs exactly the same loop.

use nalgebra::DVector;
use std::io::{BufRead, BufReader, Write};
use std::path::{Path, PathBuf};
use std::process::{Child, ChildStdin, ChildStdout, Command, Stdio};

use crate::sim::StepEngine;

/// Status reported when the driver process fails to answer.
pub const STATUS_DRIVER_FAILED: i32 = -5;

/// What a driver reads and answers besides x, u(k-1) and the window.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Layout {
    /// Number of inputs in the answer.
    pub nu: usize,
    /// Number of measured disturbances sent with each request.
    pub nv: usize,
    /// Length of the estimate in the answer (n + nd with an estimator, else 0).
    pub n_est: usize,
}

impl Layout {
    /// The layout of `problem`'s controller.
    pub fn of(problem: &crate::problem::Problem) -> Self {
        Layout {
            nu: problem.nu(),
            nv: problem.nv(),
            n_est: if problem.estimator.is_some() {
                problem.nx() + problem.nd()
            } else {
                0
            },
        }
    }
}

/// A running driver process.
pub struct ExternalEngine {
    child: Child,
    stdin: ChildStdin,
    stdout: BufReader<ChildStdout>,
    layout: Layout,
    /// v(k) for the next request.
    v: DVector<f64>,
    /// The estimate of the last answer.
    est: Option<DVector<f64>>,
    failed: Option<String>,
}

/// Errors of building or starting a driver.
#[derive(Debug, thiserror::Error)]
pub enum ExternalError {
    /// A tool (rustc, cc) is missing or could not be started.
    #[error("cannot run {tool}: {cause}")]
    Tool {
        /// The tool.
        tool: String,
        /// Why.
        cause: String,
    },
    /// The compiler rejected the generated code.
    #[error("{tool} failed to build the generated controller:\n{output}")]
    Build {
        /// The compiler.
        tool: String,
        /// Its diagnostics.
        output: String,
    },
    /// Writing the temporary files failed.
    #[error("cannot write the build folder: {0}")]
    Io(#[from] std::io::Error),
}

impl ExternalEngine {
    /// Start the driver executable `exe` for a controller of this layout.
    pub fn start(exe: &Path, layout: Layout) -> Result<Self, ExternalError> {
        let mut child = Command::new(exe)
            .stdin(Stdio::piped())
            .stdout(Stdio::piped())
            .stderr(Stdio::inherit())
            .spawn()
            .map_err(|e| ExternalError::Tool {
                tool: exe.display().to_string(),
                cause: e.to_string(),
            })?;
        let stdin = child.stdin.take().ok_or_else(|| ExternalError::Tool {
            tool: exe.display().to_string(),
            cause: "no stdin".into(),
        })?;
        let stdout = child.stdout.take().ok_or_else(|| ExternalError::Tool {
            tool: exe.display().to_string(),
            cause: "no stdout".into(),
        })?;
        Ok(ExternalEngine {
            child,
            stdin,
            stdout: BufReader::new(stdout),
            layout,
            v: DVector::zeros(layout.nv),
            est: None,
            failed: None,
        })
    }

    /// Why the driver stopped answering, if it did.
    pub fn failure(&self) -> Option<&str> {
        self.failed.as_deref()
    }

    fn ask(
        &mut self,
        x: &DVector<f64>,
        u_prev: &DVector<f64>,
        window: &DVector<f64>,
    ) -> Result<(DVector<f64>, i32, u32), String> {
        let mut line = String::new();
        for (i, v) in x
            .iter()
            .chain(self.v.iter())
            .chain(u_prev.iter())
            .chain(window.iter())
            .enumerate()
        {
            if i > 0 {
                line.push(' ');
            }
            line.push_str(&format!("{:016x}", v.to_bits()));
        }
        line.push('\n');
        self.stdin
            .write_all(line.as_bytes())
            .map_err(|e| e.to_string())?;
        self.stdin.flush().map_err(|e| e.to_string())?;
        let mut answer = String::new();
        self.stdout
            .read_line(&mut answer)
            .map_err(|e| e.to_string())?;
        let mut parts = answer.split_whitespace();
        let status: i32 = parts
            .next()
            .and_then(|s| s.parse().ok())
            .ok_or("no status in the driver's answer")?;
        let iterations: u32 = parts
            .next()
            .and_then(|s| s.parse().ok())
            .ok_or("no iteration count")?;
        let mut read = |len: usize| -> Result<DVector<f64>, String> {
            let mut out = DVector::zeros(len);
            for i in 0..len {
                let bits = parts
                    .next()
                    .and_then(|s| u64::from_str_radix(s, 16).ok())
                    .ok_or("too few numbers in the answer")?;
                out[i] = f64::from_bits(bits);
            }
            Ok(out)
        };
        let u = read(self.layout.nu)?;
        if self.layout.n_est > 0 {
            self.est = Some(read(self.layout.n_est)?);
        }
        Ok((u, status, iterations))
    }
}

impl StepEngine for ExternalEngine {
    fn step(
        &mut self,
        x: &DVector<f64>,
        u_prev: &DVector<f64>,
        window: &DVector<f64>,
    ) -> (DVector<f64>, i32, u32) {
        if self.failed.is_none() {
            match self.ask(x, u_prev, window) {
                Ok(r) => return r,
                Err(e) => self.failed = Some(e),
            }
        }
        (u_prev.clone(), STATUS_DRIVER_FAILED, 0)
    }

    fn set_measured(&mut self, v: &DVector<f64>) {
        if v.len() == self.layout.nv {
            self.v = v.clone();
        }
    }

    fn estimate(&self) -> Option<DVector<f64>> {
        self.est.clone()
    }
}

impl Drop for ExternalEngine {
    fn drop(&mut self) {
        let _ = self.child.kill();
        let _ = self.child.wait();
    }
}

/// A fresh temporary folder for a driver build (removed on drop).
pub struct BuildDir {
    /// The folder.
    pub path: PathBuf,
}

impl BuildDir {
    /// Create a new folder under the system's temporary folder.
    pub fn new(label: &str) -> std::io::Result<Self> {
        let base = std::env::temp_dir();
        for attempt in 0..1000u32 {
            let path = base.join(format!("mpc-gen-{label}-{}-{attempt}", std::process::id()));
            match std::fs::create_dir(&path) {
                Ok(()) => return Ok(BuildDir { path }),
                Err(e) if e.kind() == std::io::ErrorKind::AlreadyExists => continue,
                Err(e) => return Err(e),
            }
        }
        Err(std::io::Error::other("no free temporary folder name"))
    }
}

impl Drop for BuildDir {
    fn drop(&mut self) {
        let _ = std::fs::remove_dir_all(&self.path);
    }
}

/// Run a build command, turning failures into [`ExternalError`].
pub fn run_build(mut cmd: Command, tool: &str) -> Result<(), ExternalError> {
    let out = cmd.output().map_err(|e| ExternalError::Tool {
        tool: tool.to_owned(),
        cause: e.to_string(),
    })?;
    if !out.status.success() {
        let mut text = String::from_utf8_lossy(&out.stderr).into_owned();
        text.push_str(&String::from_utf8_lossy(&out.stdout));
        return Err(ExternalError::Build {
            tool: tool.to_owned(),
            output: text,
        });
    }
    Ok(())
}
