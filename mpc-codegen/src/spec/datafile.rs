//! Signals read from a CSV file (REFERENCE §1 `trajectory.file`): a recorded reference,
//! or a measured disturbance, as one row per point.
//!
//! The format, kept small on purpose: UTF-8 text, one row per line, fields separated
//! by commas (spaces around them ignored); blank lines and lines starting with `#`
//! are skipped. An optional first row of names is a header (told apart by holding a
//! field that is not a number and not empty). When the header's first name is `t` or `time`, the
//! first column is the time in seconds (a whole number of steps of `dt`); when it is
//! `step`, the first column is the start step, exactly like the spec's `times`. The
//! other columns are the signal's entries, one per output (or measured disturbance).
//! Without a time column every row is one point held for `hold` steps (default 1).
//!
//! Every error names the file, the line (1-based, as an editor counts it), the
//! column and, with a header, the column's name.

use std::io::Read;
use std::path::{Path, PathBuf};

use nalgebra::DVector;

use super::error::shorten;

/// Largest data file accepted, in bytes: 100 000 rows of a few outputs fit in a few
/// megabytes; the limit keeps a wrong path (a disk image, a log) from being read whole.
pub const MAX_DATA_FILE_BYTES: usize = 16 << 20;

/// A time stamp within this fraction of a step of a whole step is that step: recorded
/// time stamps are printed to a few digits (t = 0.033333 with dt = 1/30).
pub const STEP_ROUNDING: f64 = 1e-3;

/// A data file the spec read, for rebuild tracking and for messages.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct DataFile {
    /// The key that names it, e.g. `trajectory.file`.
    pub key: String,
    /// The path as written in the spec.
    pub written: String,
    /// The path that was read (the spec's folder joined with `written`).
    pub path: PathBuf,
    /// The file line (1-based) of each point, in order.
    pub lines: Vec<u64>,
}

impl DataFile {
    /// How point `i` is named in messages: `ref.csv line 7`.
    pub fn point(&self, i: usize) -> String {
        match self.lines.get(i) {
            Some(l) => format!("{} line {l}", shorten(&self.written, 80)),
            None => shorten(&self.written, 80),
        }
    }
}

/// Where point `i` of the signal at `signal` (`trajectory`) is in messages: the key
/// path (`trajectory.points[3]`, or `trajectory.file` when the points came from a
/// file) and a prefix for the message (empty, or `ref.csv line 7: `).
pub fn point_site(files: &[DataFile], signal: &str, i: usize) -> (String, String) {
    let key = format!("{signal}.file");
    match files.iter().find(|f| f.key == key) {
        Some(f) => (key, format!("{}: ", f.point(i))),
        None => (format!("{signal}.points[{i}]"), String::new()),
    }
}

/// What the time column counts.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum TimeUnit {
    /// `t` or `time`: seconds.
    Seconds,
    /// `step`: steps.
    Steps,
}

/// A parsed table.
#[derive(Debug, Clone, PartialEq)]
pub struct Table {
    /// One point per data row, each `width` numbers.
    pub points: Vec<DVector<f64>>,
    /// The start step of each point, when the file has a time column.
    pub starts: Option<Vec<u64>>,
    /// The time column's unit, when there is one.
    pub time: Option<TimeUnit>,
    /// The file line (1-based) of each point.
    pub lines: Vec<u64>,
}

/// An error in a data file: what is wrong (naming the file, line and column) and what
/// to change.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct DataError {
    /// What is wrong.
    pub message: String,
    /// What to change.
    pub hint: String,
}

fn fail<T>(message: String, hint: impl Into<String>) -> Result<T, DataError> {
    Err(DataError {
        message,
        hint: hint.into(),
    })
}

/// Reads a data file: only a regular file (or a link to one), at most
/// [`MAX_DATA_FILE_BYTES`], UTF-8. A device, pipe or folder is refused before it is
/// opened, so that nothing blocks.
pub fn read_text(path: &Path, written: &str) -> Result<String, DataError> {
    let shown = shorten(written, 80);
    let cannot = |e: std::io::Error| DataError {
        message: format!("cannot read {shown} ({}): {e}", path.display()),
        hint: "the path is relative to the spec's folder; check that the file exists there".into(),
    };
    let not_regular = || DataError {
        message: format!("{shown} ({}) is not a regular file", path.display()),
        hint: "give the path of a CSV file".into(),
    };
    let too_big = || DataError {
        message: format!("{shown} is larger than the limit of {MAX_DATA_FILE_BYTES} bytes"),
        hint: "a trajectory file holds at most 100 000 rows; check that this is the right file"
            .into(),
    };
    let limit = MAX_DATA_FILE_BYTES as u64;
    let meta = std::fs::metadata(path).map_err(cannot)?;
    if !meta.is_file() {
        return Err(not_regular());
    }
    if meta.len() > limit {
        return Err(too_big());
    }
    let file = std::fs::File::open(path).map_err(cannot)?;
    if !file.metadata().map_err(cannot)?.is_file() {
        return Err(not_regular());
    }
    let mut bytes = Vec::with_capacity(meta.len().min(limit) as usize);
    file.take(limit + 1)
        .read_to_end(&mut bytes)
        .map_err(cannot)?;
    if bytes.len() as u64 > limit {
        return Err(too_big());
    }
    match String::from_utf8(bytes) {
        Ok(s) => Ok(s.strip_prefix('\u{feff}').map(str::to_owned).unwrap_or(s)),
        Err(e) => {
            let at = e.utf8_error().valid_up_to();
            let line = e.as_bytes()[..at].iter().filter(|&&b| b == b'\n').count() + 1;
            fail(
                format!("{shown} line {line}: not UTF-8 text (invalid byte at offset {at})"),
                "save the file as UTF-8 text",
            )
        }
    }
}

/// The rules a table is read by.
pub struct Shape<'a> {
    /// The file as written in the spec, for messages.
    pub name: &'a str,
    /// Numbers per point (p or nv).
    pub width: usize,
    /// The dimension's name for messages: `p` or `nv`.
    pub dim: &'a str,
    /// What an entry is: `output` or `measured disturbance`.
    pub entry: &'a str,
    /// The spec's sample time, for a time column in seconds.
    pub dt: Option<f64>,
    /// Most rows.
    pub max_rows: usize,
    /// Largest start step.
    pub max_step: u64,
}

/// `1 column`, `2 columns`.
fn columns(n: usize) -> String {
    if n == 1 {
        "1 column".into()
    } else {
        format!("{n} columns")
    }
}

/// Parses the text of a data file by the rules of the module documentation.
pub fn parse(text: &str, shape: &Shape) -> Result<Table, DataError> {
    let name = shorten(shape.name, 80);
    let (width, dim, entry) = (shape.width, shape.dim, shape.entry);
    let plural = if width == 1 { "" } else { "s" };
    let mut header: Option<Vec<String>> = None;
    let mut time: Option<TimeUnit> = None;
    let mut points = Vec::new();
    let mut times: Vec<(f64, u64)> = Vec::new();
    let mut lines = Vec::new();
    let mut first = true;
    for (li, raw) in text.split('\n').enumerate() {
        let line_no = li as u64 + 1;
        let line = raw.strip_suffix('\r').unwrap_or(raw);
        let trimmed = line.trim();
        if trimmed.is_empty() || trimmed.starts_with('#') {
            continue;
        }
        let fields: Vec<&str> = line.split(',').map(str::trim).collect();
        if first {
            first = false;
            if fields
                .iter()
                .any(|f| !f.is_empty() && f.parse::<f64>().is_err())
            {
                let names: Vec<String> = fields.iter().map(|f| f.to_string()).collect();
                time = match names[0].to_ascii_lowercase().as_str() {
                    "t" | "time" => Some(TimeUnit::Seconds),
                    "step" => Some(TimeUnit::Steps),
                    _ => None,
                };
                let want = width + usize::from(time.is_some());
                if names.len() != want {
                    let what = match time {
                        Some(_) => format!(
                            "a `{}` column and {dim} = {width} {entry} column{plural}",
                            shorten(&names[0], 20)
                        ),
                        None => format!(
                            "{dim} = {width} {entry} column{plural} (no time column: the first name is not t, time or step)"
                        ),
                    };
                    return fail(
                        format!(
                            "{name} line {line_no}: the header has {}, but the file needs {want}: {what}",
                            columns(names.len())
                        ),
                        format!(
                            "give one column per {entry} ({width}), after a first column named t (seconds) or step if the rows are timed"
                        ),
                    );
                }
                if time == Some(TimeUnit::Seconds) && shape.dt.is_none() {
                    return fail(
                        format!(
                            "{name} line {line_no}: the time column `{}` is in seconds, but the spec has no dt",
                            shorten(&names[0], 20)
                        ),
                        "add dt: <seconds> to the spec, or name the column step and give start steps",
                    );
                }
                header = Some(names);
                continue;
            }
        }
        let want = width + usize::from(time.is_some());
        if fields.len() != want {
            let needs = match time {
                Some(_) => format!("a time column and {dim} = {width}"),
                None => format!("{dim} = {width}"),
            };
            return fail(
                format!(
                    "{name} line {line_no}: {}, but each row needs {} ({needs} {entry}{plural})",
                    columns(fields.len()),
                    want,
                ),
                format!("give every row {}, separated by commas", columns(want)),
            );
        }
        if points.len() >= shape.max_rows {
            return fail(
                format!("{name} has more than the limit of {} rows", shape.max_rows),
                "use fewer rows (linear interpolation between them)",
            );
        }
        let col_name = |j: usize| match &header {
            Some(h) => format!("column {} (`{}`)", j + 1, shorten(&h[j], 30)),
            None => format!("column {}", j + 1),
        };
        let mut values = Vec::with_capacity(want);
        for (j, f) in fields.iter().enumerate() {
            let v = match f.parse::<f64>() {
                Ok(v) if v.is_finite() => v,
                Ok(_) => {
                    return fail(
                        format!(
                            "{name} line {line_no}, {}: `{}` is not a finite number",
                            col_name(j),
                            shorten(f, 30)
                        ),
                        "write a finite number",
                    );
                }
                Err(_) => {
                    let shown = if f.is_empty() {
                        "the field is empty".to_owned()
                    } else {
                        format!(
                            "`{}` is not a number",
                            shorten(&f.escape_debug().to_string(), 30)
                        )
                    };
                    return fail(
                        format!("{name} line {line_no}, {}: {shown}", col_name(j)),
                        "write a number such as 1.0, -2.5e-3 or 0 (a header, if any, is the first row only)",
                    );
                }
            };
            values.push(v);
        }
        if let Some(unit) = time {
            let v = values[0];
            let where_ = format!("{name} line {line_no}, {}", col_name(0));
            let step = match unit {
                TimeUnit::Steps => {
                    if v < 0.0 || v.fract() != 0.0 || v > shape.max_step as f64 {
                        return fail(
                            format!(
                                "{where_}: {} is not a step (a whole number from 0 to {})",
                                fields[0], shape.max_step
                            ),
                            "write the step at which the row starts",
                        );
                    }
                    v as u64
                }
                TimeUnit::Seconds => {
                    let dt = shape.dt.unwrap_or(1.0);
                    let k = v / dt;
                    let whole = k.round();
                    if v < 0.0 || whole > shape.max_step as f64 {
                        return fail(
                            format!("{where_}: the time {} s is out of range", fields[0]),
                            format!("write a time from 0 to {} steps of dt", shape.max_step),
                        );
                    }
                    if (k - whole).abs() > STEP_ROUNDING {
                        return fail(
                            format!(
                                "{where_}: the time {} s is not a whole number of steps of dt = {} s ({} steps)",
                                fields[0], dt, k
                            ),
                            "write times that are multiples of dt (the controller changes its reference only at its steps)",
                        );
                    }
                    whole as u64
                }
            };
            if times.is_empty() && step != 0 {
                return fail(
                    format!(
                        "{where_}: the first row starts at {}, but it must start at 0",
                        fields[0]
                    ),
                    "make the first time 0",
                );
            }
            if let Some(&(prev, prev_step)) = times.last()
                && step <= prev_step
            {
                return fail(
                    format!(
                        "{where_}: {} does not come after the previous row's {} (steps {step} and {prev_step})",
                        fields[0], prev
                    ),
                    "make the times strictly increasing, at least one step apart",
                );
            }
            times.push((v, step));
            values.remove(0);
        }
        points.push(DVector::from_vec(values));
        lines.push(line_no);
    }
    if points.is_empty() {
        return fail(
            format!("{name} has no data rows"),
            format!(
                "give at least one row of {}",
                columns(width + usize::from(time.is_some()))
            ),
        );
    }
    Ok(Table {
        points,
        starts: time.map(|_| times.iter().map(|t| t.1).collect()),
        time,
        lines,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    fn shape(width: usize, dt: Option<f64>) -> Shape<'static> {
        Shape {
            name: "ref.csv",
            width,
            dim: "p",
            entry: "output",
            dt,
            max_rows: 100,
            max_step: 1 << 40,
        }
    }

    #[test]
    fn rows_without_a_header_are_points() {
        let t = parse("1.0, 2\n\n# comment\n3,4\r\n", &shape(2, None)).expect("parses");
        assert_eq!(t.points.len(), 2);
        assert_eq!(t.points[1].as_slice(), &[3.0, 4.0]);
        assert_eq!(t.lines, vec![1, 4]);
        assert_eq!(t.starts, None);
    }

    #[test]
    fn a_header_without_time_names_the_columns() {
        let e = parse("speed\n1\nfast\n", &shape(1, None)).expect_err("bad row");
        assert!(
            e.message.contains("ref.csv line 3, column 1 (`speed`)"),
            "{e:?}"
        );
        assert!(e.message.contains("`fast` is not a number"), "{e:?}");
    }

    #[test]
    fn a_time_column_in_seconds_becomes_start_steps() {
        let t = parse("t,y\n0,1\n0.3,2\n1.0000001,3\n", &shape(1, Some(0.1))).expect("parses");
        assert_eq!(t.starts, Some(vec![0, 3, 10]));
        assert_eq!(t.time, Some(TimeUnit::Seconds));
        let e = parse("t,y\n0,1\n0.25,2\n", &shape(1, Some(0.1))).expect_err("off grid");
        assert!(e.message.contains("line 3, column 1 (`t`)"), "{e:?}");
        assert!(e.message.contains("not a whole number of steps"), "{e:?}");
        let e = parse("time,y\n0,1\n", &shape(1, None)).expect_err("no dt");
        assert!(e.message.contains("no dt"), "{e:?}");
    }

    #[test]
    fn a_step_column_is_like_times() {
        let t = parse("step,y\n0,1\n5,2\n", &shape(1, None)).expect("parses");
        assert_eq!(t.starts, Some(vec![0, 5]));
        for (text, what) in [
            ("step,y\n1,1\n", "must start at 0"),
            ("step,y\n0,1\n0,2\n", "does not come after"),
            ("step,y\n0,1\n2.5,2\n", "is not a step"),
        ] {
            let e = parse(text, &shape(1, None)).expect_err(text);
            assert!(e.message.contains(what), "{text}: {e:?}");
        }
    }

    #[test]
    fn column_counts_are_checked_against_the_outputs() {
        let e = parse("1,2\n", &shape(1, None)).expect_err("two columns");
        assert!(
            e.message
                .contains("line 1: 2 columns, but each row needs 1"),
            "{e:?}"
        );
        let e = parse("t,a,b\n0,1,2\n", &shape(1, Some(0.1))).expect_err("header");
        assert!(
            e.message
                .contains("the header has 3 columns, but the file needs 2"),
            "{e:?}"
        );
        let e = parse("t,y\n0,1\n1\n", &shape(1, Some(1.0))).expect_err("short row");
        assert!(
            e.message.contains("line 3: 1 column, but each row needs 2"),
            "{e:?}"
        );
    }

    #[test]
    fn empty_non_finite_and_oversized_tables_are_refused() {
        assert!(parse("# nothing\n", &shape(1, None)).is_err());
        assert!(parse("t\n", &shape(0, Some(1.0))).is_err());
        let e = parse("inf\n", &shape(1, None)).expect_err("inf");
        assert!(e.message.contains("not a finite number"), "{e:?}");
        let e = parse("1,\n", &shape(2, None)).expect_err("empty");
        assert!(e.message.contains("column 2: the field is empty"), "{e:?}");
        let many = "1\n".repeat(101);
        let e = parse(&many, &shape(1, None)).expect_err("rows");
        assert!(
            e.message.contains("more than the limit of 100 rows"),
            "{e:?}"
        );
    }
}
