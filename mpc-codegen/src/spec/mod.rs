//! The spec front end: YAML text → validated [`crate::problem::Problem`].
//!
//! Three stages, each with its own module:
//! 1. [`yaml`] parses text into a located tree under a resource budget;
//! 2. [`schema`] reads every key of REFERENCE §1 into a shape-checked [`schema::RawSpec`];
//! 3. [`validate`] runs the theory checks and builds the [`crate::problem::Problem`].

pub mod datafile;
pub mod error;
pub mod schema;
pub mod yaml;

pub use error::{Loc, SpecError, Warning};

/// Largest spec file accepted, in bytes. A 100-state dense model with a long
/// trajectory fits in well under a megabyte; anything larger is a mistake or a bomb.
pub const MAX_FILE_BYTES: usize = 4 << 20;

/// Read spec bytes (as loaded from a file) into a [`schema::RawSpec`]. A spec read
/// this way has no folder, so a data file (`trajectory.file`) is an error: see
/// [`read_bytes_in`].
pub fn read_bytes(bytes: &[u8]) -> Result<schema::RawSpec, SpecError> {
    read_bytes_in(bytes, None)
}

/// [`read_bytes`] for a spec in the folder `base`, against which its data files
/// (`trajectory.file`, `simulation.measured.file`) are found.
pub fn read_bytes_in(
    bytes: &[u8],
    base: Option<&std::path::Path>,
) -> Result<schema::RawSpec, SpecError> {
    if bytes.len() > MAX_FILE_BYTES {
        return Err(SpecError::new(
            "",
            None,
            format!(
                "the file is {} bytes, more than the limit of {MAX_FILE_BYTES} bytes",
                bytes.len()
            ),
            "a spec is a small text file; check that this is the right file",
        ));
    }
    let text = match std::str::from_utf8(bytes) {
        Ok(t) => t,
        Err(e) => {
            let at = e.valid_up_to();
            let line = bytes[..at].iter().filter(|&&b| b == b'\n').count() as u64 + 1;
            let col = bytes[..at]
                .iter()
                .rev()
                .take_while(|&&b| b != b'\n')
                .count() as u64
                + 1;
            return Err(SpecError::new(
                "",
                Some(Loc { line, column: col }),
                format!("the file is not UTF-8 text (invalid byte at offset {at})"),
                "save the spec as UTF-8 text",
            ));
        }
    };
    let text = text.strip_prefix('\u{feff}').unwrap_or(text);
    if text.trim().is_empty() {
        return Err(SpecError::new(
            "",
            None,
            "the spec is empty",
            "a spec needs at least name, A, B, C, Q, R and N (see the README)",
        ));
    }
    let root = yaml::parse(text)?;
    schema::read(&root, base)
}

pub mod validate;

pub use validate::{Analysis, EstimatorAnalysis, Target};

/// Read, check and analyse a spec file: the whole front end in one call.
pub fn load(path: &std::path::Path) -> Result<(crate::problem::Problem, Analysis), SpecError> {
    let meta = std::fs::metadata(path).map_err(|e| {
        SpecError::new(
            "",
            None,
            format!("cannot read {}: {e}", path.display()),
            "check the path of the spec file",
        )
    })?;
    if meta.len() > MAX_FILE_BYTES as u64 {
        return Err(SpecError::new(
            "",
            None,
            format!(
                "the file is {} bytes, more than the limit of {MAX_FILE_BYTES} bytes",
                meta.len()
            ),
            "a spec is a small text file; check that this is the right file",
        ));
    }
    let bytes = std::fs::read(path).map_err(|e| {
        SpecError::new(
            "",
            None,
            format!("cannot read {}: {e}", path.display()),
            "check the path of the spec file",
        )
    })?;
    load_bytes_in(&bytes, Some(folder_of(path)))
}

/// The folder of a spec file, against which its data files are found.
pub fn folder_of(path: &std::path::Path) -> &std::path::Path {
    path.parent().unwrap_or(std::path::Path::new(""))
}

/// [`load`] for spec text already in memory (used by `mpc!` and the tests).
pub fn load_bytes(bytes: &[u8]) -> Result<(crate::problem::Problem, Analysis), SpecError> {
    load_bytes_in(bytes, None)
}

/// [`load_bytes`] for a spec in the folder `base` (see [`read_bytes_in`]).
pub fn load_bytes_in(
    bytes: &[u8],
    base: Option<&std::path::Path>,
) -> Result<(crate::problem::Problem, Analysis), SpecError> {
    validate::validate(read_bytes_in(bytes, base)?)
}
