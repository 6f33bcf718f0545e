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
            write!(f, "{}", escape(&self.path))?;
        } else {
            write!(f, "spec")?;
        }
        if let Some(l) = self.loc {
            write!(f, " (line {}, column {})", l.line, l.column)?;
        }
        write!(f, ": {}", escape(&self.message))?;
        if !self.hint.is_empty() {
            write!(f, "\n  help: {}", escape(&self.hint))?;
        }
        Ok(())
    }
}

/// `text` safe to print on a terminal: control characters (C0, DEL, C1) and the
/// invisible bidirectional and zero-width format characters are written as `\u{..}`
/// escapes (`\n`, `\t`, `\r` as themselves), so that a key, value or file name taken
/// from the user's input can neither move the cursor, retitle or clear the terminal,
/// nor reorder the text around it. Everything else passes unchanged.
pub fn escape(text: &str) -> String {
    let bad = |c: char| {
        c.is_control()
            || matches!(c, '\u{200b}'..='\u{200f}' | '\u{202a}'..='\u{202e}' | '\u{2066}'..='\u{2069}' | '\u{feff}')
    };
    if !text.chars().any(bad) {
        return text.to_owned();
    }
    let mut out = String::with_capacity(text.len() + 8);
    for c in text.chars() {
        match c {
            '\n' => out.push_str("\\n"),
            '\t' => out.push_str("\\t"),
            '\r' => out.push_str("\\r"),
            c if bad(c) => out.push_str(&format!("\\u{{{:x}}}", c as u32)),
            c => out.push(c),
        }
    }
    out
}

/// At most `max` characters of `text` (user input echoed in a message), with `…`
/// when cut, escaped by [`escape`].
pub fn shorten(text: &str, max: usize) -> String {
    if text.chars().count() <= max {
        escape(text)
    } else {
        let cut: String = text.chars().take(max).collect();
        format!("{}…", escape(&cut))
    }
}

/// A number for messages, short: `12`, `0.5`, `-3.25`, and in e-notation beyond
/// 1e9 or below 1e-5 in magnitude (`1e300`, `5e-324`), always the shortest text
/// that reads back as the same f64; `inf`, `-inf`, `NaN` as such.
pub fn num(x: f64) -> String {
    let a = x.abs();
    if x.is_finite() && a != 0.0 && !(1e-5..1e9).contains(&a) {
        format!("{x:e}")
    } else {
        format!("{x}")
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
    /// `path (line l, column c): message`; a warning about the whole spec (empty path)
    /// names `spec` as an error does, never an empty key.
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        if !self.path.is_empty() {
            write!(f, "{}", escape(&self.path))?;
        } else {
            write!(f, "spec")?;
        }
        if let Some(l) = self.loc {
            write!(f, " (line {}, column {})", l.line, l.column)?;
        }
        write!(f, ": {}", escape(&self.message))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn echoed_text_cannot_drive_the_terminal() {
        let key = "\u{1b}]0;pwned\u{7}\u{1b}[2J\u{202e}x\u{9b}";
        let e = SpecError::new(
            format!("constraints.{key}"),
            None,
            format!("unknown key `{key}`"),
            format!("not `{key}`"),
        );
        let shown = e.to_string();
        for c in ['\u{1b}', '\u{7}', '\u{202e}', '\u{9b}'] {
            assert!(!shown.contains(c), "{shown:?}");
        }
        assert!(shown.contains("\\u{1b}]0;pwned\\u{7}"), "{shown}");
        // The one newline of the format itself stays.
        assert_eq!(shown.matches('\n').count(), 1, "{shown:?}");
        let w = Warning {
            path: key.into(),
            loc: None,
            message: key.into(),
        };
        assert!(!w.to_string().contains('\u{1b}'));
        assert_eq!(escape("plain ü text"), "plain ü text");
        assert_eq!(shorten("abcdef", 3), "abc…");
    }

    #[test]
    fn numbers_are_short() {
        assert_eq!(num(1e300), "1e300");
        assert_eq!(num(-1e300), "-1e300");
        assert_eq!(num(5e-324), "5e-324");
        assert_eq!(num(12.0), "12");
        assert_eq!(num(0.5), "0.5");
        assert_eq!(num(-0.0), "-0");
        assert_eq!(num(f64::INFINITY), "inf");
        assert_eq!(num(123456.789), "123456.789");
        assert_eq!(num(1e101), "1e101");
        for x in [1e300, 5e-324, 0.1, 1.5e-7, 2.5e20] {
            assert_eq!(num(x).parse::<f64>().expect("parses"), x);
        }
    }
}
