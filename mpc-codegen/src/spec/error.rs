//! Errors and warnings of the spec front end.
//!
//! Every error names the key path (`constraints.u.max[1]`), the line and column when
//! the YAML gives them, what is wrong and what would be right.

use std::fmt;

/// A 1-based position in the spec file.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Loc {
    /// Line, from 1.
    pub line: u64,
    /// Column, from 1.
    pub column: u64,
}

/// A spec that cannot be compiled, with where and why.
#[derive(Debug, Clone, PartialEq)]
pub struct SpecError {
    /// The key path, e.g. `constraints.u.max[1]`; empty for the whole file.
    pub path: String,
    /// Where in the file, when known.
    pub loc: Option<Loc>,
    /// What is wrong.
    pub message: String,
    /// What to change.
    pub hint: String,
}

impl SpecError {
    /// A new error at `path`.
    pub fn new(
        path: impl Into<String>,
        loc: Option<Loc>,
        message: impl Into<String>,
        hint: impl Into<String>,
    ) -> Self {
        SpecError {
            path: path.into(),
            loc,
            message: message.into(),
            hint: hint.into(),
        }
    }
}

impl fmt::Display for SpecError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        if !self.path.is_empty() {
            write!(f, "{}", self.path)?;
        } else {
            write!(f, "spec")?;
        }
        if let Some(l) = self.loc {
            write!(f, " (line {}, column {})", l.line, l.column)?;
        }
        write!(f, ": {}", self.message)?;
        if !self.hint.is_empty() {
            write!(f, "\n  help: {}", self.hint)?;
        }
        Ok(())
    }
}

impl std::error::Error for SpecError {}

/// Something legal but worth the user's attention.
#[derive(Debug, Clone, PartialEq)]
pub struct Warning {
    /// The key path the warning is about.
    pub path: String,
    /// Where, when known.
    pub loc: Option<Loc>,
    /// The warning text.
    pub message: String,
}

impl fmt::Display for Warning {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        if !self.path.is_empty() {
            write!(f, "{}", self.path)?;
        }
        if let Some(l) = self.loc {
            write!(f, " (line {}, column {})", l.line, l.column)?;
        }
        write!(f, ": {}", self.message)
    }
}
