//! The schema of REFERENCE §1: a located YAML tree → a shape-checked [`RawSpec`].
//!
//! This stage knows every key, every shorthand and every default. It checks that
//! keys exist, that values have the right kind, that numbers are finite (bounds may
//! be infinite), that dimensions agree and that bounds and trajectories are sane.
//! It does not yet judge the control theory (definiteness, stabilisability): that
//! is [`super::validate`], which reads the located paths recorded here.

use nalgebra::{DMatrix, DVector};
use std::collections::BTreeMap;

use super::datafile::{self, DataFile};
use super::error::{Loc, SpecError, Warning, num, shorten};
use super::yaml::{Node, Value};
use crate::problem::{
    Bounds, Codegen, Constraints, DisturbanceModel, Footprint, Interpolate, Label, Labels,
    Polyhedron, Scalar, Soft, StepDisturbance, Terminal, Tracking, TrackingTerminal, Trajectory,
};

/// Most states n. Dense condensed matrices grow as (nN)²; beyond this a dense
/// explicit controller is the wrong tool.
pub const MAX_STATES: usize = 100;
/// Most inputs m.
pub const MAX_INPUTS: usize = 50;
/// Most outputs p.
pub const MAX_OUTPUTS: usize = 50;
/// Longest horizon N.
pub const MAX_HORIZON: usize = 1000;
/// Most decision variables m·N of the condensed QP: H alone then holds 4·10⁶ entries.
pub const MAX_QP_VARIABLES: usize = 2000;
/// Most constraint rows of the condensed QP, counted by [`estimated_rows`] before it
/// is built.
pub const MAX_QP_ROWS: usize = 40_000;
/// Most trajectory points.
pub const MAX_TRAJECTORY_POINTS: usize = 100_000;
/// Most simulation steps (a million steps of a small controller run in seconds).
pub const MAX_SIM_STEPS: usize = 1_000_000;
/// Largest step index in `trajectory.times` and largest `hold` (keeps k·hold in range).
/// The generated code keeps step indices in 64-bit integers (`uint64_t` in C, `u64`
/// in Rust) on every target, and 2^40 is exact in an f64 too (the linear ramps).
pub const MAX_STEP_INDEX: u64 = 1 << 40;
/// Largest magnitude of a finite bound (`min`, `max`, a polyhedron's `q`). The QP
/// routine requires every baked value to stay within its range (1e100 in f64, 1e15 in
/// f32), and the bounds enter its constants divided by the rows' scale; a bound
/// beyond 1e12 is no constraint a well-scaled model can meet anyway. `.inf` is the
/// way to say "no bound".
pub const MAX_FINITE_BOUND: f64 = 1e12;
/// Smallest and largest soft-constraint weight ρ. The slack's Hessian entry is
/// 1e-3·ρ and its bound row is scaled by √(1e-3·ρ) when baked, so ρ far outside this
/// range overflows the routine's range in f32 (and beyond 1e±197 in f64); inside it
/// the weight already spans 24 decades.
pub const SOFT_WEIGHT_RANGE: (f64, f64) = (1e-12, 1e12);
/// Most rows of a polyhedron given in the spec.
pub const MAX_POLY_ROWS: usize = 10_000;
/// Largest `codegen.max_iter`.
pub const MAX_QP_ITER: u64 = 100_000;
/// Most measured disturbances nv (REFERENCE §5): as many as inputs, which they resemble.
pub const MAX_MEASURED: usize = MAX_INPUTS;

/// Keywords of C (C99/C11/C23) and Rust (2015–2024, reserved included), and names that
/// would shadow crates or the C entry point; none may be a controller name.
pub const RESERVED_NAMES: &[&str] = &[
    // C
    "auto",
    "break",
    "case",
    "char",
    "const",
    "continue",
    "default",
    "do",
    "double",
    "else",
    "enum",
    "extern",
    "float",
    "for",
    "goto",
    "if",
    "inline",
    "int",
    "long",
    "register",
    "restrict",
    "return",
    "short",
    "signed",
    "sizeof",
    "static",
    "struct",
    "switch",
    "typedef",
    "union",
    "unsigned",
    "void",
    "volatile",
    "while",
    "alignas",
    "alignof",
    "bool",
    "constexpr",
    "false",
    "nullptr",
    "static_assert",
    "thread_local",
    "true",
    "typeof",
    "typeof_unqual",
    "asm",
    "fortran",
    "main",
    "errno",
    "assert",
    "offsetof",
    "null",
    // Rust
    "as",
    "async",
    "await",
    "crate",
    "dyn",
    "fn",
    "impl",
    "in",
    "let",
    "loop",
    "match",
    "mod",
    "move",
    "mut",
    "pub",
    "ref",
    "self",
    "super",
    "trait",
    "type",
    "unsafe",
    "use",
    "where",
    "abstract",
    "become",
    "box",
    "final",
    "macro",
    "override",
    "priv",
    "unsized",
    "virtual",
    "yield",
    "try",
    "gen",
    "union",
    "std",
    "core",
    "alloc",
    "proc_macro",
    "test",
];

/// Name endings reserved because the generated C would reuse an identifier: the C
/// API names are `<name>_<suffix>` and `<NAME>_<SUFFIX>`, so two controllers
/// `ctl` and `ctl_<x>` collide when a suffix of `ctl` is `<x>_<another suffix>`
/// (`ctl` + `STATUS_ILL_CONDITIONED` = `ctl_status` + `ILL_CONDITIONED`). A name
/// may not end in `_<x>` for any such `<x>`, which makes the generated identifiers of
/// any two valid names disjoint (`tests::generated_c_names_are_injective` derives the
/// set from the emitted files).
pub const RESERVED_NAME_ENDINGS: &[&str] = &["status", "all", "gather"];

/// The spec after the schema stage: every key read, shorthands expanded, defaults
/// applied, dimensions consistent; the model still as written (continuous or not).
#[derive(Debug, Clone)]
pub struct RawSpec {
    /// Controller name.
    pub name: String,
    /// Sample time.
    pub dt: Option<f64>,
    /// A, B in continuous time.
    pub continuous: bool,
    /// A as written (n × n).
    pub a: DMatrix<f64>,
    /// B as written (n × m).
    pub b: DMatrix<f64>,
    /// C (p × n).
    pub c: DMatrix<f64>,
    /// D (p × m).
    pub d: DMatrix<f64>,
    /// Q (n × n).
    pub q: DMatrix<f64>,
    /// R (m × m).
    pub r: DMatrix<f64>,
    /// S (m × m), zero by default.
    pub s: DMatrix<f64>,
    /// Explicit terminal weight, `None` for `dare`.
    pub p: Option<DMatrix<f64>>,
    /// Horizon N.
    pub horizon: usize,
    /// Constraint groups.
    pub constraints: Constraints,
    /// Trajectory.
    pub trajectory: Option<Trajectory>,
    /// x0.
    pub x0: DVector<f64>,
    /// u(-1).
    pub u_prev: DVector<f64>,
    /// Simulation steps.
    pub steps: usize,
    /// Plant A as written (None: the model).
    pub plant_a: Option<DMatrix<f64>>,
    /// Plant B as written (None: the model).
    pub plant_b: Option<DMatrix<f64>>,
    /// Codegen options.
    pub codegen: Codegen,
    /// The estimator of REFERENCE §5 as written; `None`: the controller is given x(k).
    pub estimator: Option<RawEstimator>,
    /// The measured disturbances of REFERENCE §5 as written (Bv continuous-time when the
    /// model is); `None`: nv = 0.
    pub measured: Option<RawMeasured>,
    /// `simulation.disturbance.input` (m values).
    pub input_disturbance: Option<StepDisturbance>,
    /// `simulation.disturbance.output` (p values).
    pub output_disturbance: Option<StepDisturbance>,
    /// `simulation.measured`: the signal v(k), points of length nv (`preview` unused).
    pub measured_signal: Option<Trajectory>,
    /// The parameter boxes of `certify` (REFERENCE §7).
    pub certify: crate::problem::CertifyBoxes,
    /// Where each key path was written, for later errors.
    pub locs: BTreeMap<String, Loc>,
    /// Warnings found while reading.
    pub warnings: Vec<Warning>,
    /// The data files the spec read (`trajectory.file`, `simulation.measured.file`).
    pub files: Vec<DataFile>,
    /// `names` and `units` of the states, inputs and outputs.
    pub labels: Labels,
}

/// The disturbance model of `estimator.disturbance` as written.
#[derive(Debug, Clone, PartialEq)]
pub enum RawDisturbance {
    /// `output`: Bd = 0, Cd = I (nd = p).
    Output,
    /// `input`: Bd = B (discretised), Cd = 0 (nd = m).
    Input,
    /// `none`: nd = 0.
    None,
    /// `{Bd, Cd}`: Bd (n × nd, continuous-time when the model is) and Cd (p × nd).
    Explicit {
        /// Bd as written.
        bd: DMatrix<f64>,
        /// Cd as written.
        cd: DMatrix<f64>,
    },
}

impl RawDisturbance {
    /// The model's kind.
    pub fn model(&self) -> DisturbanceModel {
        match self {
            RawDisturbance::Output => DisturbanceModel::Output,
            RawDisturbance::Input => DisturbanceModel::Input,
            RawDisturbance::None => DisturbanceModel::None,
            RawDisturbance::Explicit { .. } => DisturbanceModel::Explicit,
        }
    }
}

/// The `estimator` key of REFERENCE §5 after the schema stage (shapes checked).
#[derive(Debug, Clone, PartialEq)]
pub struct RawEstimator {
    /// The disturbance model.
    pub disturbance: RawDisturbance,
    /// Number of disturbance states nd.
    pub nd: usize,
    /// Qn ((n + nd) × (n + nd)), identity by default.
    pub qn: DMatrix<f64>,
    /// Rn (p × p), identity by default.
    pub rn: DMatrix<f64>,
    /// The prediction of x before y(0) is seen (n), zeros by default.
    pub x0: DVector<f64>,
}

/// The `measured_disturbance` key of REFERENCE §5 after the schema stage.
#[derive(Debug, Clone, PartialEq)]
pub struct RawMeasured {
    /// Bv as written (n × nv).
    pub bv: DMatrix<f64>,
    /// Dv (p × nv), zero by default.
    pub dv: DMatrix<f64>,
}

impl RawSpec {
    /// The location recorded for a key path (or its nearest recorded parent).
    pub fn loc(&self, path: &str) -> Option<Loc> {
        let mut p = path;
        loop {
            if let Some(l) = self.locs.get(p) {
                return Some(*l);
            }
            match p.rfind(['.', '[']) {
                Some(i) => p = &p[..i],
                None => return None,
            }
        }
    }
}

const TOP_KEYS: &[&str] = &[
    "version",
    "name",
    "dt",
    "continuous",
    "A",
    "B",
    "C",
    "D",
    "Q",
    "R",
    "S",
    "P",
    "N",
    "constraints",
    "trajectory",
    "simulation",
    "codegen",
    "estimator",
    "measured_disturbance",
    "tracking",
    "names",
    "units",
    "certify",
];

/// Edit distance (Levenshtein) between two short strings.
fn distance(a: &str, b: &str) -> usize {
    let b: Vec<char> = b.chars().collect();
    let mut prev: Vec<usize> = (0..=b.len()).collect();
    for (i, ca) in a.chars().enumerate() {
        let mut cur = vec![i + 1; b.len() + 1];
        for (j, cb) in b.iter().enumerate() {
            let cost = usize::from(ca != *cb);
            cur[j + 1] = (prev[j] + cost).min(prev[j + 1] + 1).min(cur[j] + 1);
        }
        prev = cur;
    }
    prev[b.len()]
}

/// The allowed key closest to `key`, when it is a plausible typo.
pub fn suggest<'a>(key: &str, allowed: &[&'a str]) -> Option<&'a str> {
    let mut best: Option<(usize, &str)> = None;
    for &k in allowed {
        let d = if k.eq_ignore_ascii_case(key) {
            0
        } else {
            distance(&key.to_lowercase(), &k.to_lowercase())
        };
        if best.is_none_or(|(bd, _)| d < bd) {
            best = Some((d, k));
        }
    }
    let limit = if key.chars().count() <= 3 { 1 } else { 2 };
    if let Some((_, k)) = best.filter(|&(d, _)| d <= limit) {
        return Some(k);
    }
    // Another form of the same word (`interpolation` for `interpolate`, `horizons`
    // for `horizon`): all of the allowed key but its last letter starts the given one,
    // or the other way round, over at least 5 letters.
    let stem = |s: &str| {
        let s = s.to_lowercase();
        let mut cs: Vec<char> = s.chars().collect();
        cs.pop();
        cs.into_iter().collect::<String>()
    };
    let lower = key.to_lowercase();
    allowed.iter().copied().find(|k| {
        let (sk, sg) = (stem(k), stem(&lower));
        (sk.chars().count() >= 5 && lower.starts_with(&sk))
            || (sg.chars().count() >= 5 && k.to_lowercase().starts_with(&sg))
    })
}

/// `1 number`, `2 numbers`, `0 entries`: a count with its noun in the right number.
fn count(n: usize, noun: &str) -> String {
    if n == 1 {
        format!("1 {noun}")
    } else if let Some(stem) = noun.strip_suffix('y') {
        format!("{n} {stem}ies")
    } else {
        format!("{n} {noun}s")
    }
}

fn join(path: &str, key: &str) -> String {
    if path.is_empty() {
        key.to_owned()
    } else {
        format!("{path}.{key}")
    }
}

fn index(path: &str, i: usize) -> String {
    format!("{path}[{i}]")
}

/// Reading state: the recorded locations and warnings.
struct Reader {
    locs: BTreeMap<String, Loc>,
    warnings: Vec<Warning>,
    /// The spec's folder, against which data files are found (`None`: the spec was
    /// not read from a file, and a `file` key is an error).
    base: Option<std::path::PathBuf>,
    /// The sample time, once read (a time column in seconds needs it).
    dt: Option<f64>,
    /// The data files read so far.
    files: Vec<DataFile>,
}

type R<T> = Result<T, SpecError>;

fn err<T>(path: &str, node: &Node, msg: impl Into<String>, hint: impl Into<String>) -> R<T> {
    Err(SpecError::new(path, node.loc, msg, hint))
}

impl Reader {
    fn note(&mut self, path: &str, node: &Node) {
        if let Some(l) = node.loc {
            self.locs.entry(path.to_owned()).or_insert(l);
        }
    }

    fn warn(&mut self, path: &str, loc: Option<Loc>, msg: impl Into<String>) {
        self.warnings.push(Warning {
            path: path.to_owned(),
            loc,
            message: msg.into(),
        });
    }

    /// A mapping whose keys are all in `allowed`; returns the entries by key.
    fn mapping<'n>(
        &mut self,
        node: &'n Node,
        path: &str,
        allowed: &[&str],
    ) -> R<BTreeMap<String, &'n Node>> {
        let Value::Map(entries) = &node.value else {
            let what = if path.is_empty() { "the spec" } else { path };
            return err(
                path,
                node,
                format!(
                    "{what} must be a mapping of keys, but it is {}",
                    node.kind()
                ),
                format!(
                    "write it as `key: value` lines; allowed keys: {}",
                    allowed.join(", ")
                ),
            );
        };
        let mut out = BTreeMap::new();
        for (k, v) in entries {
            let Some(key) = k.as_str() else {
                let shown = match &k.value {
                    Value::Int(i) => i.to_string(),
                    Value::Float(f) => f.to_string(),
                    Value::Bool(b) => b.to_string(),
                    _ => k.kind().to_owned(),
                };
                return err(
                    &join(path, &shown),
                    k,
                    format!("`{shown}` is not a known key (keys are names)"),
                    format!("allowed keys here: {}", allowed.join(", ")),
                );
            };
            if !allowed.contains(&key) {
                let kp = join(path, &shorten(key, 60));
                let hint = match suggest(key, allowed) {
                    Some(s) => {
                        format!("did you mean `{s}`? (allowed here: {})", allowed.join(", "))
                    }
                    None => format!("allowed keys here: {}", allowed.join(", ")),
                };
                return err(&kp, k, format!("unknown key `{}`", shorten(key, 60)), hint);
            }
            let kp = join(path, key);
            self.note(&kp, v);
            out.insert(key.to_owned(), v);
        }
        Ok(out)
    }

    fn number(&mut self, node: &Node, path: &str, allow_inf: bool) -> R<f64> {
        self.note(path, node);
        let v = match &node.value {
            Value::Int(i) => *i as f64,
            Value::Float(f) => *f,
            Value::Str(s) => {
                return err(
                    path,
                    node,
                    format!("expected a number, found {}", describe(node)),
                    string_number_hint(s, "write a number such as 1.0, -2.5e-3 or 0"),
                );
            }
            _ => {
                return err(
                    path,
                    node,
                    format!("expected a number, found {}", node.kind()),
                    "write a number such as 1.0, -2.5e-3 or 0",
                );
            }
        };
        if v.is_nan() {
            return err(path, node, "is NaN (not a number)", "write a finite number");
        }
        if v.is_infinite() && !allow_inf {
            return err(
                path,
                node,
                format!(
                    "is {}, but only bounds (min, max, q) may be infinite",
                    num(v)
                ),
                "write a finite number",
            );
        }
        Ok(v)
    }

    fn integer(&mut self, node: &Node, path: &str, min: u64, max: u64) -> R<u64> {
        self.note(path, node);
        let v = match &node.value {
            Value::Int(i) => *i,
            Value::Float(f) if f.fract() == 0.0 && f.is_finite() && f.abs() < 1e30 => *f as i128,
            Value::Str(s) => {
                return err(
                    path,
                    node,
                    format!("expected a whole number, found {}", describe(node)),
                    string_number_hint(s, &format!("write an integer between {min} and {max}")),
                );
            }
            _ => {
                return err(
                    path,
                    node,
                    format!("expected a whole number, found {}", describe(node)),
                    format!("write an integer between {min} and {max}"),
                );
            }
        };
        if v < min as i128 || v > max as i128 {
            return err(
                path,
                node,
                format!(
                    "is {}, outside the allowed range {min}..={max}",
                    shown_int(v)
                ),
                format!("write an integer between {min} and {max}"),
            );
        }
        Ok(v as u64)
    }

    fn boolean(&mut self, node: &Node, path: &str) -> R<bool> {
        self.note(path, node);
        match node.value {
            Value::Bool(b) => Ok(b),
            _ => err(
                path,
                node,
                format!("expected true or false, found {}", describe(node)),
                "write true or false",
            ),
        }
    }

    fn list<'n>(&mut self, node: &'n Node, path: &str, what: &str) -> R<&'n [Node]> {
        self.note(path, node);
        match &node.value {
            Value::Seq(items) => Ok(items),
            _ => err(
                path,
                node,
                format!("expected {what}, found {}", describe(node)),
                format!("write {what} in brackets, e.g. [1.0, 2.0]"),
            ),
        }
    }

    /// A vector of `len` numbers; a bare number means that value in every entry.
    fn vector(&mut self, node: &Node, path: &str, len: usize, allow_inf: bool) -> R<DVector<f64>> {
        if node.as_f64().is_some() {
            let v = self.number(node, path, allow_inf)?;
            return Ok(DVector::from_element(len, v));
        }
        let items = self.list(node, path, &format!("a list of {}", count(len, "number")))?;
        if items.len() != len {
            return err(
                path,
                node,
                format!("has {}, expected {len}", count(items.len(), "entry")),
                format!("give exactly {}, one per entry", count(len, "number")),
            );
        }
        let mut v = DVector::zeros(len);
        for (i, it) in items.iter().enumerate() {
            v[i] = self.number(it, &index(path, i), allow_inf)?;
        }
        Ok(v)
    }

    /// A matrix of the given shape, as a list of rows, `{diag: [..]}` or a bare number c·I.
    fn matrix(
        &mut self,
        node: &Node,
        path: &str,
        rows: usize,
        cols: usize,
        shape_why: &str,
    ) -> R<DMatrix<f64>> {
        self.note(path, node);
        match &node.value {
            Value::Int(_) | Value::Float(_) => {
                let c = self.number(node, path, false)?;
                if rows != cols {
                    return err(
                        path,
                        node,
                        format!(
                            "a bare number means c·I, but {path} must be {rows}×{cols} ({shape_why})"
                        ),
                        "write the matrix as a list of rows, e.g. [[1.0, 0.0]]",
                    );
                }
                Ok(DMatrix::identity(rows, cols) * c)
            }
            Value::Map(_) => {
                let m = self.mapping(node, path, &["diag"])?;
                let Some(d) = m.get("diag") else {
                    return err(
                        path,
                        node,
                        "a matrix given as a mapping needs the key `diag`",
                        "write {diag: [..]}, a list of rows, or a bare number",
                    );
                };
                if rows != cols {
                    return err(
                        path,
                        node,
                        format!(
                            "a diagonal matrix is square, but {path} must be {rows}×{cols} ({shape_why})"
                        ),
                        "write the matrix as a list of rows",
                    );
                }
                let dp = join(path, "diag");
                let v = self.vector(d, &dp, rows, false)?;
                Ok(DMatrix::from_diagonal(&v))
            }
            Value::Seq(items) => {
                if items.len() != rows {
                    return err(
                        path,
                        node,
                        format!(
                            "has {}, but it must be {rows}×{cols} ({shape_why})",
                            count(items.len(), "row")
                        ),
                        format!(
                            "give {} of {} each",
                            count(rows, "row"),
                            count(cols, "number")
                        ),
                    );
                }
                let mut m = DMatrix::zeros(rows, cols);
                for (i, row) in items.iter().enumerate() {
                    let rp = index(path, i);
                    let Value::Seq(vals) = &row.value else {
                        return err(
                            &rp,
                            row,
                            format!(
                                "a matrix is a list of rows, but this row is {}",
                                describe(row)
                            ),
                            "write each row in brackets: [[0.0], [1.0]] is a column, [[1.0, 0.0]] a row",
                        );
                    };
                    if vals.len() != cols {
                        return err(
                            &rp,
                            row,
                            format!(
                                "has {}, but {path} must be {rows}×{cols} ({shape_why})",
                                count(vals.len(), "entry")
                            ),
                            format!("give {} in every row", count(cols, "number")),
                        );
                    }
                    for (j, v) in vals.iter().enumerate() {
                        m[(i, j)] = self.number(v, &index(&rp, j), false)?;
                    }
                }
                Ok(m)
            }
            Value::Str(text) if text.trim().parse::<f64>().is_ok() => err(
                path,
                node,
                format!("expected a matrix, found the string {text:?}"),
                "remove the quotes so YAML reads a number (a bare number c means c·I)",
            ),
            _ => err(
                path,
                node,
                format!("expected a matrix, found {}", describe(node)),
                "write a list of rows [[..], [..]], {diag: [..]} or a bare number (c·I)",
            ),
        }
    }
}

/// The hint for a number written as a string: quoted, or with YAML 1.1 digit
/// separators (`1_000`), which YAML 1.2 reads as text.
fn string_number_hint(s: &str, otherwise: &str) -> String {
    let t = s.trim();
    if t.parse::<f64>().is_ok() {
        "remove the quotes so YAML reads it as a number".into()
    } else if t.contains('_') && t.replace('_', "").parse::<f64>().is_ok() {
        format!(
            "YAML 1.2 has no digit separators, so `{}` is text: write {}",
            shorten(t, 40),
            shorten(&t.replace('_', ""), 40)
        )
    } else {
        otherwise.into()
    }
}

/// An integer for messages: digits up to 18 of them, e-notation beyond.
fn shown_int(v: i128) -> String {
    if v.unsigned_abs() >= 1_000_000_000_000_000_000 {
        num(v as f64)
    } else {
        v.to_string()
    }
}

fn describe(node: &Node) -> String {
    match &node.value {
        Value::Str(s) => format!(
            "the string \"{}\"",
            shorten(&s.escape_debug().to_string(), 60)
        ),
        Value::Int(i) if i.unsigned_abs() >= 1_000_000_000_000_000 => {
            format!("the number {}", num(*i as f64))
        }
        Value::Int(i) => format!("the number {i}"),
        Value::Float(f) => format!("the number {}", num(*f)),
        Value::Bool(b) => format!("`{b}`"),
        _ => node.kind().to_owned(),
    }
}

/// (rows, cols) of a matrix node when it says so itself (a list of rows or a diag).
fn explicit_shape(node: Option<&&Node>) -> Option<(usize, usize)> {
    let node = node?;
    match &node.value {
        Value::Seq(rows) if !rows.is_empty() => match &rows[0].value {
            Value::Seq(first) => Some((rows.len(), first.len())),
            _ => None,
        },
        Value::Map(entries) => entries
            .iter()
            .find_map(|(k, v)| match (&k.value, &v.value) {
                (Value::Str(s), Value::Seq(d)) if s == "diag" => Some((d.len(), d.len())),
                _ => None,
            }),
        _ => None,
    }
}

fn list_len(node: Option<&&Node>) -> Option<usize> {
    match &node?.value {
        Value::Seq(v) => Some(v.len()),
        _ => None,
    }
}

fn sub<'n>(node: Option<&&'n Node>, key: &str) -> Option<&'n Node> {
    match &node?.value {
        Value::Map(entries) => entries
            .iter()
            .find(|(k, _)| k.as_str() == Some(key))
            .map(|(_, v)| v),
        _ => None,
    }
}

fn required<'n>(
    top: &BTreeMap<String, &'n Node>,
    key: &str,
    root: &Node,
    what: &str,
) -> R<&'n Node> {
    top.get(key).copied().ok_or_else(|| {
        SpecError::new(
            key,
            root.loc.map(|_| Loc { line: 1, column: 1 }),
            format!("the required key `{key}` is missing"),
            format!("add `{key}: ...` ({what})"),
        )
    })
}

/// Read a located YAML tree into a [`RawSpec`].
pub fn read(root: &Node, base: Option<&std::path::Path>) -> R<RawSpec> {
    if matches!(root.value, Value::Null) {
        return Err(SpecError::new(
            "",
            None,
            "the spec is empty",
            "a spec needs at least name, A, B, C, Q, R and N (see the README)",
        ));
    }
    let mut rd = Reader {
        locs: BTreeMap::new(),
        warnings: Vec::new(),
        base: base.map(std::path::Path::to_path_buf),
        dt: None,
        files: Vec::new(),
    };
    let top = rd.mapping(root, "", TOP_KEYS)?;

    if let Some(v) = top.get("version") {
        let ver = rd.integer(v, "version", 0, u64::MAX >> 1)?;
        if ver != 1 {
            return err(
                "version",
                v,
                format!("version {ver} is not supported"),
                "write version: 1 (or leave it out)",
            );
        }
    }

    // name
    let name_node = required(
        &top,
        "name",
        root,
        "the controller's name, e.g. name: speed_tracking",
    )?;
    let name = read_name(name_node)?;

    // dimensions
    let a_node = required(&top, "A", root, "the n×n state matrix")?;
    let b_node = required(&top, "B", root, "the n×m input matrix")?;
    let c_node = required(&top, "C", root, "the p×n output matrix")?;
    let q_node = required(&top, "Q", root, "the n×n state weight")?;
    let r_node = required(&top, "R", root, "the m×m input weight")?;
    let n_node = required(&top, "N", root, "the prediction horizon, an integer >= 1")?;
    let sim = top.get("simulation");
    let cons = top.get("constraints");
    let traj = top.get("trajectory");

    let a_shape = explicit_shape(Some(&a_node));
    let b_shape = explicit_shape(Some(&b_node));
    let c_shape = explicit_shape(Some(&c_node));
    let n = a_shape
        .map(|s| s.0)
        .or(b_shape.map(|s| s.0))
        .or(c_shape.map(|s| s.1))
        .or(explicit_shape(Some(&q_node)).map(|s| s.0))
        .or(explicit_shape(top.get("P")).map(|s| s.0))
        .or(list_len(sub(sim, "x0").as_ref()))
        .ok_or_else(|| {
            SpecError::new(
                "A",
                a_node.loc,
                "cannot tell the number of states n from the spec",
                "write A as a list of rows, e.g. A: [[1.0, 0.1], [0.0, 1.0]]",
            )
        })?;
    let u_group = sub(cons, "u");
    let m = b_shape
        .map(|s| s.1)
        .or(explicit_shape(top.get("D")).map(|s| s.1))
        .or(explicit_shape(Some(&r_node)).map(|s| s.0))
        .or(explicit_shape(top.get("S")).map(|s| s.0))
        .or(list_len(
            u_group.and_then(|u| sub(Some(&u), "min")).as_ref(),
        ))
        .or(list_len(
            u_group.and_then(|u| sub(Some(&u), "max")).as_ref(),
        ))
        .or(list_len(sub(sim, "u_prev").as_ref()))
        .unwrap_or(n);
    let pts_first = sub(traj, "points").and_then(|p| match &p.value {
        Value::Seq(v) => v.first().and_then(|f| match &f.value {
            Value::Seq(x) => Some(x.len()),
            Value::Int(_) | Value::Float(_) => Some(1),
            _ => None,
        }),
        _ => None,
    });
    let p = c_shape
        .map(|s| s.0)
        .or(explicit_shape(top.get("D")).map(|s| s.0))
        .or(pts_first)
        .unwrap_or(n);

    for (dim, max, what, key, node) in [
        (n, MAX_STATES, "states n", "A", a_node),
        (m, MAX_INPUTS, "inputs m", "B", b_node),
        (p, MAX_OUTPUTS, "outputs p", "C", c_node),
    ] {
        if dim == 0 {
            return err(
                key,
                node,
                format!("the number of {what} is 0"),
                format!("{key} needs at least one row and one column"),
            );
        }
        if dim > max {
            return err(
                key,
                node,
                format!("{dim} {what} is more than the limit of {max}"),
                format!(
                    "mpc-gen builds dense controllers for at most {max} {what}; reduce the model"
                ),
            );
        }
    }

    let a = rd.matrix(a_node, "A", n, n, &format!("A is n×n and n = {n}"))?;
    let b_why = format!("B is n×m: n = {n} rows, as A is {n}×{n}, and m = {m} columns");
    let b = rd.matrix(b_node, "B", n, m, &b_why)?;
    let c = rd.matrix(
        c_node,
        "C",
        p,
        n,
        &format!("C is p×n: p = {p} outputs and n = {n} columns, as A is {n}×{n}"),
    )?;
    let d = match top.get("D") {
        Some(dn) => rd.matrix(
            dn,
            "D",
            p,
            m,
            &format!("D is p×m: p = {p} rows as C has, m = {m} columns as B has"),
        )?,
        None => DMatrix::zeros(p, m),
    };
    let q = rd.matrix(q_node, "Q", n, n, &format!("Q is n×n and A is {n}×{n}"))?;
    let r = rd.matrix(
        r_node,
        "R",
        m,
        m,
        &format!("R is m×m and B has m = {m} columns"),
    )?;
    let s = match top.get("S") {
        Some(sn) => rd.matrix(
            sn,
            "S",
            m,
            m,
            &format!("S is m×m and B has m = {m} columns"),
        )?,
        None => DMatrix::zeros(m, m),
    };
    let p_term = match top.get("P") {
        None => None,
        Some(pn) if pn.as_str() == Some("dare") => None,
        Some(pn) if matches!(pn.value, Value::Str(_)) => {
            return err(
                "P",
                pn,
                format!("unknown terminal weight {}", describe(pn)),
                "write P: dare (the Riccati solution) or an n×n matrix",
            );
        }
        Some(pn) => Some(rd.matrix(pn, "P", n, n, &format!("P is n×n and A is {n}×{n}"))?),
    };
    let horizon = rd.integer(n_node, "N", 1, MAX_HORIZON as u64)? as usize;
    if m * horizon > MAX_QP_VARIABLES {
        return err(
            "N",
            n_node,
            format!(
                "the QP would have m·N = {m}·{horizon} = {} variables, more than the limit of {MAX_QP_VARIABLES}",
                m * horizon
            ),
            "shorten the horizon N or reduce the inputs",
        );
    }

    let continuous = match top.get("continuous") {
        Some(v) => rd.boolean(v, "continuous")?,
        None => false,
    };
    let dt = match top.get("dt") {
        Some(v) => {
            let dt = rd.number(v, "dt", false)?;
            if dt <= 0.0 {
                return err(
                    "dt",
                    v,
                    format!("dt is {}, but a sample time must be positive", num(dt)),
                    "write the sample time in seconds, e.g. dt: 0.1",
                );
            }
            Some(dt)
        }
        None => None,
    };
    rd.dt = dt;
    if continuous && dt.is_none() {
        let node = top.get("continuous").copied().unwrap_or(root);
        return err(
            "dt",
            node,
            "continuous: true needs a sample time dt to discretise A and B",
            "add dt: <seconds>, e.g. dt: 0.1",
        );
    }

    let mut constraints = match cons {
        Some(cn) => read_constraints(&mut rd, cn, n, m, p)?,
        None => Constraints {
            u: None,
            du: None,
            x: None,
            x_poly: None,
            y: None,
            terminal: Terminal::None,
            soft: Soft::default(),
        },
    };
    let rows = estimated_rows(&constraints, n, horizon);
    if rows.total > MAX_QP_ROWS {
        let node = cons.copied().unwrap_or(n_node);
        return err(
            "constraints",
            node,
            format!(
                "the QP would have about {} constraint rows (N = {horizon} stages × {} rows + {} terminal rows), more than the limit of {MAX_QP_ROWS}",
                rows.total, rows.per_stage, rows.terminal
            ),
            "shorten the horizon N, or bound fewer entries (.inf bounds give no rows)",
        );
    }
    let labels = read_labels(&mut rd, top.get("names"), top.get("units"), [n, m, p])?;
    let mut trajectory = match traj {
        Some(tn) if !matches!(tn.value, Value::Null) => {
            Some(read_signal(&mut rd, tn, &REFERENCE, p)?)
        }
        _ => None,
    };
    read_tracking(
        &mut rd,
        top.get("tracking").copied(),
        &mut constraints,
        trajectory.as_mut(),
        p,
    )?;
    let estimator = match top.get("estimator") {
        Some(en) => Some(read_estimator(&mut rd, en, n, m, p)?),
        None => None,
    };
    let measured = match top.get("measured_disturbance") {
        Some(vn) => Some(read_measured(&mut rd, vn, n, p, sub(sim, "measured"))?),
        None => None,
    };

    // simulation
    let mut x0 = DVector::zeros(n);
    let mut u_prev = DVector::zeros(m);
    let mut steps = 100usize;
    let mut plant_a = None;
    let mut plant_b = None;
    let mut input_disturbance = None;
    let mut output_disturbance = None;
    let mut measured_signal = None;
    if let Some(sn) = sim {
        let sm = rd.mapping(
            sn,
            "simulation",
            &["x0", "u_prev", "steps", "plant", "disturbance", "measured"],
        )?;
        if let Some(dn) = sm.get("disturbance") {
            let dm = rd.mapping(dn, "simulation.disturbance", &["input", "output"])?;
            if let Some(v) = dm.get("input") {
                input_disturbance = Some(read_step(
                    &mut rd,
                    v,
                    "simulation.disturbance.input",
                    m,
                    "m",
                    "inputs",
                )?);
            }
            if let Some(v) = dm.get("output") {
                output_disturbance = Some(read_step(
                    &mut rd,
                    v,
                    "simulation.disturbance.output",
                    p,
                    "p",
                    "outputs",
                )?);
            }
        }
        if let Some(v) = sm.get("measured")
            && !matches!(v.value, Value::Null)
        {
            let Some(md) = &measured else {
                return err(
                    "simulation.measured",
                    v,
                    "a measured disturbance signal without its matrix: the spec has no `measured_disturbance`",
                    "add measured_disturbance: {B: [[..]]} (Bv, n×nv: how v enters the state), or remove simulation.measured",
                );
            };
            measured_signal = Some(read_signal(&mut rd, v, &MEASURED, md.bv.ncols())?);
        }
        if let Some(v) = sm.get("x0") {
            x0 = rd.vector(v, "simulation.x0", n, false)?;
        }
        if let Some(v) = sm.get("u_prev") {
            u_prev = rd.vector(v, "simulation.u_prev", m, false)?;
        }
        if let Some(v) = sm.get("steps") {
            steps = rd.integer(v, "simulation.steps", 1, MAX_SIM_STEPS as u64)? as usize;
        }
        if let Some(pn) = sm.get("plant") {
            let pm = rd.mapping(pn, "simulation.plant", &["A", "B"])?;
            if let Some(v) = pm.get("A") {
                plant_a = Some(rd.matrix(
                    v,
                    "simulation.plant.A",
                    n,
                    n,
                    &format!("the plant's A is n×n like the model's, n = {n}"),
                )?);
            }
            if let Some(v) = pm.get("B") {
                plant_b = Some(rd.matrix(
                    v,
                    "simulation.plant.B",
                    n,
                    m,
                    &format!("the plant's B is n×m like the model's, {n}×{m}"),
                )?);
            }
        }
    }

    // codegen
    let mut codegen = Codegen {
        scalar: Scalar::F64,
        max_iter: 100,
        footprint: Footprint::Fast,
        iteration_bound: crate::problem::IterationBound::Cap,
    };
    if let Some(cg) = top.get("codegen") {
        let cm = rd.mapping(
            cg,
            "codegen",
            &["scalar", "max_iter", "footprint", "iteration_bound"],
        )?;
        if let Some(v) = cm.get("scalar") {
            rd.note("codegen.scalar", v);
            codegen.scalar = match v.as_str() {
                Some("f64") => Scalar::F64,
                Some("f32") => Scalar::F32,
                _ => {
                    return err(
                        "codegen.scalar",
                        v,
                        format!("{} is not a scalar type", describe(v)),
                        "write f64 or f32",
                    );
                }
            };
        }
        if let Some(v) = cm.get("max_iter") {
            codegen.max_iter = rd.integer(v, "codegen.max_iter", 1, MAX_QP_ITER)? as usize;
        }
        if let Some(v) = cm.get("iteration_bound") {
            rd.note("codegen.iteration_bound", v);
            codegen.iteration_bound = match v.as_str() {
                Some("cap") => crate::problem::IterationBound::Cap,
                Some("certified") => crate::problem::IterationBound::Certified,
                _ => {
                    return err(
                        "codegen.iteration_bound",
                        v,
                        format!("{} is not an iteration bound", describe(v)),
                        "write certified (the cold start is certified at generation, as by `mpc-gen certify`, and a warm step that reaches that count restarts cold) or cap (codegen.max_iter alone, the default)",
                    );
                }
            };
        }
        if let Some(v) = cm.get("footprint") {
            rd.note("codegen.footprint", v);
            codegen.footprint = match v.as_str() {
                Some("fast") => Footprint::Fast,
                Some("small") => Footprint::Small,
                _ => {
                    return err(
                        "codegen.footprint",
                        v,
                        format!("{} is not a footprint", describe(v)),
                        "write fast (every table that speeds up a step, the default) or small (the fewest tables: less flash, slower steps)",
                    );
                }
            };
        }
    }

    // certify (REFERENCE §7): boxes for `mpc-gen certify`, read by nothing else.
    let mut certify = crate::problem::CertifyBoxes::default();
    if let Some(cn) = top.get("certify")
        && !matches!(cn.value, Value::Null)
    {
        let nd = estimator.as_ref().map_or(0, |e| e.nd);
        let nv = measured.as_ref().map_or(0, |mv| mv.bv.ncols());
        let cm = rd.mapping(cn, "certify", &["x", "u", "r", "d", "v"])?;
        for (key, len, slot) in [
            ("x", n, &mut certify.x),
            ("u", m, &mut certify.u),
            ("r", p, &mut certify.r),
            ("d", nd, &mut certify.d),
            ("v", nv, &mut certify.v),
        ] {
            if let Some(v) = cm.get(key) {
                *slot = read_bounds(&mut rd, v, &format!("certify.{key}"), len, &[])?.0;
            }
        }
    }

    Ok(RawSpec {
        certify,
        name,
        dt,
        continuous,
        a,
        b,
        c,
        d,
        q,
        r,
        s,
        p: p_term,
        horizon,
        constraints,
        trajectory,
        x0,
        u_prev,
        steps,
        plant_a,
        plant_b,
        codegen,
        estimator,
        measured,
        input_disturbance,
        output_disturbance,
        measured_signal,
        locs: rd.locs,
        warnings: rd.warnings,
        files: rd.files,
        labels,
    })
}

fn read_name(node: &Node) -> R<String> {
    let Some(name) = node.as_str() else {
        return err(
            "name",
            node,
            format!("the name must be a string, found {}", describe(node)),
            "write e.g. name: speed_tracking",
        );
    };
    let ok_chars = name.len() <= 63
        && name.starts_with(|c: char| c.is_ascii_lowercase())
        && name
            .chars()
            .all(|c| c.is_ascii_lowercase() || c.is_ascii_digit() || c == '_');
    if !ok_chars {
        let shown: String = name
            .chars()
            .take(40)
            .collect::<String>()
            .escape_debug()
            .to_string();
        return err(
            "name",
            node,
            format!(
                "the name \"{shown}\" is not a valid identifier: it must match [a-z][a-z0-9_]{{0,62}}"
            ),
            "use lower-case letters, digits and underscores, starting with a letter, e.g. speed_tracking",
        );
    }
    // C reserves identifiers containing `__` in C++ (the header is usable from C++) and
    // a leading `__` / `_X` in C: the name starts with a letter, so only `__` inside
    // it can make `<name>_step` or `<NAME>_NX` reserved.
    if name.contains("__") {
        return err(
            "name",
            node,
            format!(
                "the name `{name}` contains `__`: identifiers with a double underscore are reserved in C++, which includes the emitted header"
            ),
            "use single underscores, e.g. speed_tracking",
        );
    }
    if let Some(end) = RESERVED_NAME_ENDINGS
        .iter()
        .find(|e| name.len() > e.len() + 1 && name.ends_with(&format!("_{e}")))
    {
        let stem = &name[..name.len() - end.len() - 1];
        return err(
            "name",
            node,
            format!(
                "the name `{name}` ends in `_{end}`: its generated C identifiers could then be those of a controller named `{stem}` (e.g. `{}_{}_…`), and the two would clash in one program",
                stem.to_uppercase(),
                end.to_uppercase()
            ),
            format!("pick a name that does not end in _{end}, e.g. {stem}_{end}_mpc"),
        );
    }
    if RESERVED_NAMES.contains(&name) {
        return err(
            "name",
            node,
            format!(
                "the name `{name}` is a reserved word of C or Rust and cannot name the controller"
            ),
            format!("pick another name, e.g. {name}_mpc"),
        );
    }
    Ok(name.to_owned())
}

fn read_bounds(
    rd: &mut Reader,
    node: &Node,
    path: &str,
    len: usize,
    extra: &[&str],
) -> R<(Option<Bounds>, BTreeMap<String, Node>)> {
    let mut allowed = vec!["min", "max"];
    allowed.extend_from_slice(extra);
    let mp = rd.mapping(node, path, &allowed)?;
    let rest: BTreeMap<String, Node> = mp
        .iter()
        .filter(|(k, _)| extra.contains(&k.as_str()))
        .map(|(k, v)| (k.clone(), (*v).clone()))
        .collect();
    if !mp.contains_key("min") && !mp.contains_key("max") {
        return Ok((None, rest));
    }
    let min = match mp.get("min") {
        Some(v) => rd.vector(v, &join(path, "min"), len, true)?,
        None => DVector::from_element(len, f64::NEG_INFINITY),
    };
    let max = match mp.get("max") {
        Some(v) => rd.vector(v, &join(path, "max"), len, true)?,
        None => DVector::from_element(len, f64::INFINITY),
    };
    for i in 0..len {
        let (lo, hi) = (min[i], max[i]);
        let mpath = index(&join(path, "min"), i);
        let xpath = index(&join(path, "max"), i);
        let loc_lo = rd.locs.get(&mpath).copied().or(node.loc);
        let loc_hi = rd.locs.get(&xpath).copied().or(node.loc);
        if lo == f64::INFINITY {
            return Err(SpecError::new(
                mpath,
                loc_lo,
                "a lower bound of +inf can never be met",
                "write -.inf for no lower bound",
            ));
        }
        if hi == f64::NEG_INFINITY {
            return Err(SpecError::new(
                xpath,
                loc_hi,
                "an upper bound of -inf can never be met",
                "write .inf for no upper bound",
            ));
        }
        for (v, p, l, upper) in [(lo, &mpath, loc_lo, false), (hi, &xpath, loc_hi, true)] {
            if v.is_finite() && v.abs() > MAX_FINITE_BOUND {
                return Err(too_large_bound(p, l, v, upper));
            }
        }
        if lo > hi {
            return Err(SpecError::new(
                xpath,
                loc_hi,
                format!(
                    "the upper bound {} is below the lower bound {} (min[{i}] = {})",
                    num(hi),
                    num(lo),
                    num(lo)
                ),
                "make min <= max for every entry (swap them if they are reversed)",
            ));
        }
    }
    Ok((Some(Bounds { min, max }), rest))
}

/// The error of a finite bound beyond [`MAX_FINITE_BOUND`].
fn too_large_bound(path: &str, loc: Option<Loc>, v: f64, upper: bool) -> SpecError {
    SpecError::new(
        path,
        loc,
        format!(
            "the bound {} is finite but larger in magnitude than {}, beyond what the generated QP routine can carry",
            num(v),
            num(MAX_FINITE_BOUND)
        ),
        match (upper, v > 0.0) {
            (true, true) => "write .inf for no upper bound, or a bound of at most 1e12",
            (false, false) => "write -.inf for no lower bound, or a bound of at least -1e12",
            _ => "write a bound between -1e12 and 1e12",
        },
    )
}

/// The constraint rows of the condensed QP, counted from the spec before the QP is
/// built (see [`estimated_rows`]).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct RowEstimate {
    /// Rows per prediction stage: one per finite bound of u and du, of x, its
    /// polyhedron and y (twice for a soft group: its slack's `s >= 0` row too).
    pub per_stage: usize,
    /// Terminal rows: n for `equality`, the finite `q` of a polyhedron, and for
    /// `invariant` one stage's worth of the x, u, y and du rows it is built from.
    pub terminal: usize,
    /// `N · per_stage + terminal`.
    pub total: usize,
}

/// Counts the QP's constraint rows (inequality and equality) from the groups that
/// are present: exactly the rows the QP builder writes, before it drops the rows that
/// constrain nothing, except for `terminal: invariant`, whose set is counted as one
/// stage of the constraints it is built from (the set itself has as many rows as its
/// determination needs, usually a few times that).
pub fn estimated_rows(c: &Constraints, n: usize, horizon: usize) -> RowEstimate {
    let finite = |b: &Option<Bounds>| {
        b.as_ref().map_or(0, |b| {
            b.min
                .iter()
                .chain(b.max.iter())
                .filter(|v| v.is_finite())
                .count()
        })
    };
    let poly = |p: &Polyhedron| p.q.iter().filter(|v| v.is_finite()).count();
    let soft = |w: Option<f64>| if w.is_some() { 2 } else { 1 };
    let x_rows = finite(&c.x) + c.x_poly.as_ref().map_or(0, poly);
    let per_stage =
        finite(&c.u) + finite(&c.du) + x_rows * soft(c.soft.x) + finite(&c.y) * soft(c.soft.y);
    let terminal = match &c.terminal {
        Terminal::None => 0,
        Terminal::Equality => n,
        Terminal::Polyhedron(p) => poly(p),
        Terminal::Invariant => x_rows + finite(&c.u) + finite(&c.y) + finite(&c.du),
        // The set's rows in (x - xs, θ_s) and the contracted steady-state rows.
        Terminal::Tracking(_) => 2 * (x_rows + finite(&c.u) + finite(&c.y)) + finite(&c.du),
    };
    RowEstimate {
        per_stage,
        terminal,
        total: horizon.saturating_mul(per_stage).saturating_add(terminal),
    }
}

fn read_polyhedron(
    rd: &mut Reader,
    pn: Option<&Node>,
    qn: Option<&Node>,
    path: &str,
    parent: &Node,
    n: usize,
) -> R<Polyhedron> {
    let (Some(pn), Some(qn)) = (pn, qn) else {
        return err(
            path,
            parent,
            "a polyhedron needs both P and q (P v <= q)",
            format!(
                "add P (rows of {}) and q (one bound per row)",
                count(n, "number")
            ),
        );
    };
    let pp = join(path, "P");
    let rows = match &pn.value {
        Value::Seq(v) => v.len(),
        _ => {
            return err(
                &pp,
                pn,
                format!("expected a list of rows, found {}", describe(pn)),
                format!(
                    "write P as rows of {}, e.g. [[1.0, 0.0]]",
                    count(n, "number")
                ),
            );
        }
    };
    if rows == 0 || rows > MAX_POLY_ROWS {
        return err(
            &pp,
            pn,
            format!("has {rows} rows; a polyhedron needs 1 to {MAX_POLY_ROWS}"),
            "give at least one half-space row",
        );
    }
    let p = rd.matrix(
        pn,
        &pp,
        rows,
        n,
        &format!("each row of P has one entry per state, n = {n}"),
    )?;
    let q = rd.vector(qn, &join(path, "q"), rows, true)?;
    for i in 0..rows {
        if q[i].is_finite() && q[i].abs() > MAX_FINITE_BOUND {
            let qp = index(&join(path, "q"), i);
            let loc = rd.locs.get(&qp).copied().or(qn.loc);
            return Err(too_large_bound(&qp, loc, q[i], true));
        }
        if q[i] == f64::NEG_INFINITY {
            let qp = index(&join(path, "q"), i);
            let loc = rd.locs.get(&qp).copied();
            return Err(SpecError::new(
                qp,
                loc,
                "a bound of -inf can never be met",
                "write a finite bound, or .inf to drop the row",
            ));
        }
    }
    Ok(Polyhedron { p, q })
}

fn read_constraints(rd: &mut Reader, node: &Node, n: usize, m: usize, p: usize) -> R<Constraints> {
    let mut out = Constraints {
        u: None,
        du: None,
        x: None,
        x_poly: None,
        y: None,
        terminal: Terminal::None,
        soft: Soft::default(),
    };
    if matches!(node.value, Value::Null) {
        return Ok(out);
    }
    let cm = rd.mapping(
        node,
        "constraints",
        &["u", "du", "x", "y", "terminal", "soft"],
    )?;
    if let Some(v) = cm.get("u") {
        out.u = read_bounds(rd, v, "constraints.u", m, &[])?.0;
    }
    if let Some(v) = cm.get("du") {
        out.du = read_bounds(rd, v, "constraints.du", m, &[])?.0;
        if let Some(du) = &out.du {
            for i in 0..m {
                if du.min[i] > 0.0 || du.max[i] < 0.0 {
                    let path = format!("constraints.du.min[{i}]");
                    let loc = rd.locs.get(&path).copied().or(v.loc);
                    return Err(SpecError::new(
                        path,
                        loc,
                        format!(
                            "the move bounds [{}, {}] exclude 0, so the input could never stay still",
                            num(du.min[i]),
                            num(du.max[i])
                        ),
                        "make du.min <= 0 <= du.max",
                    ));
                }
            }
        }
    }
    if let Some(v) = cm.get("x") {
        let (b, rest) = read_bounds(rd, v, "constraints.x", n, &["P", "q"])?;
        out.x = b;
        if rest.contains_key("P") || rest.contains_key("q") {
            out.x_poly = Some(read_polyhedron(
                rd,
                rest.get("P"),
                rest.get("q"),
                "constraints.x",
                v,
                n,
            )?);
        }
    }
    if let Some(v) = cm.get("y") {
        out.y = read_bounds(rd, v, "constraints.y", p, &[])?.0;
    }
    if let Some(v) = cm.get("terminal") {
        rd.note("constraints.terminal", v);
        out.terminal = match &v.value {
            Value::Str(s) if s == "none" => Terminal::None,
            Value::Null => Terminal::None,
            Value::Str(s) if s == "equality" => Terminal::Equality,
            Value::Str(s) if s == "invariant" => Terminal::Invariant,
            Value::Str(s) if s == "tracking" => Terminal::Tracking(Tracking::defaults(p)),
            Value::Map(_) => {
                let tm = rd.mapping(v, "constraints.terminal", &["P", "q"])?;
                Terminal::Polyhedron(read_polyhedron(
                    rd,
                    tm.get("P").copied(),
                    tm.get("q").copied(),
                    "constraints.terminal",
                    v,
                    n,
                )?)
            }
            _ => {
                let hint = match v
                    .as_str()
                    .and_then(|s| suggest(s, &["none", "equality", "invariant", "tracking"]))
                {
                    Some(s) => format!(
                        "did you mean `{s}`? write none, equality, invariant, tracking or {{P: [[..]], q: [..]}}"
                    ),
                    None => "write none, equality, invariant, tracking or {P: [[..]], q: [..]}"
                        .to_owned(),
                };
                return err(
                    "constraints.terminal",
                    v,
                    format!("{} is not a terminal constraint", describe(v)),
                    hint,
                );
            }
        };
    }
    if let Some(v) = cm.get("soft") {
        let sm = rd.mapping(v, "constraints.soft", &["x", "y"])?;
        for (key, slot) in [("x", &mut out.soft.x), ("y", &mut out.soft.y)] {
            if let Some(w) = sm.get(key) {
                let path = format!("constraints.soft.{key}");
                let weight = rd.number(w, &path, false)?;
                if weight <= 0.0 {
                    return err(
                        &path,
                        w,
                        format!(
                            "the penalty weight is {}, but it must be positive",
                            num(weight)
                        ),
                        "write a large positive weight, e.g. 1.0e4",
                    );
                }
                let (lo, hi) = SOFT_WEIGHT_RANGE;
                if !(lo..=hi).contains(&weight) {
                    return err(
                        &path,
                        w,
                        format!(
                            "the penalty weight {} is outside the range {}..={} the generated QP routine can carry",
                            num(weight),
                            num(lo),
                            num(hi)
                        ),
                        "write a weight between 1e-12 and 1e12; a weight well above the constraints' multipliers, e.g. 1.0e4, already keeps the constraints whenever they can be met",
                    );
                }
                *slot = Some(weight);
            }
        }
    }
    if out.soft.x.is_some() && out.x.is_none() && out.x_poly.is_none() {
        rd.warn(
            "constraints.soft.x",
            rd.locs.get("constraints.soft.x").copied(),
            "softens the x constraints, but there are none",
        );
    }
    if out.soft.y.is_some() && out.y.is_none() {
        rd.warn(
            "constraints.soft.y",
            rd.locs.get("constraints.soft.y").copied(),
            "softens the y constraints, but there are none",
        );
    }
    Ok(out)
}

/// REFERENCE §6: the `tracking` block (only with `constraints.terminal: tracking`, whose
/// defaults it overrides: T = 100 I, λ = 0.99, the invariant terminal set). Under
/// tracking the reference is not previewed: `trajectory.preview: true` is an error and
/// the default becomes false. T's definiteness is judged by the validation stage.
fn read_tracking(
    rd: &mut Reader,
    node: Option<&Node>,
    cons: &mut Constraints,
    traj: Option<&mut Trajectory>,
    p: usize,
) -> R<()> {
    let Terminal::Tracking(cfg) = &mut cons.terminal else {
        if let Some(tn) = node {
            return err(
                "tracking",
                tn,
                "a `tracking` block, but the terminal constraint is not `tracking`",
                "add `terminal: tracking` under constraints (MPC for tracking), or remove the tracking block",
            );
        }
        return Ok(());
    };
    if let Some(tn) = node
        && !matches!(tn.value, Value::Null)
    {
        let tm = rd.mapping(
            tn,
            "tracking",
            &["offset_weight", "contraction", "terminal"],
        )?;
        if let Some(v) = tm.get("offset_weight") {
            cfg.offset_weight = rd.matrix(
                v,
                "tracking.offset_weight",
                p,
                p,
                &format!("the offset weight T is p×p and C has p = {p} rows"),
            )?;
        }
        if let Some(v) = tm.get("contraction") {
            let path = "tracking.contraction";
            let lambda = rd.number(v, path, false)?;
            if !(lambda > 0.0 && lambda < 1.0) {
                return err(
                    path,
                    v,
                    format!(
                        "the contraction λ is {lambda}, but it must lie strictly between 0 and 1"
                    ),
                    "write a value just below 1, e.g. contraction: 0.99 (1 would not give a finitely determined terminal set)",
                );
            }
            cfg.contraction = lambda;
        }
        if let Some(v) = tm.get("terminal") {
            let path = "tracking.terminal";
            rd.note(path, v);
            cfg.terminal = match v.as_str() {
                Some("invariant") => TrackingTerminal::Invariant,
                Some("equality") => TrackingTerminal::Equality,
                other => {
                    let hint = match other.and_then(|s| suggest(s, &["invariant", "equality"])) {
                        Some(s) => format!("did you mean `{s}`? write invariant or equality"),
                        None => "write invariant (the default) or equality".to_owned(),
                    };
                    return err(
                        path,
                        v,
                        format!("{} is not a tracking terminal constraint", describe(v)),
                        hint,
                    );
                }
            };
        }
    }
    if let Some(t) = traj {
        if t.preview
            && let Some(loc) = rd.locs.get("trajectory.preview").copied()
        {
            return Err(SpecError::new(
                "trajectory.preview",
                Some(loc),
                "preview: true cannot be used with terminal: tracking (the artificial steady state tracks the current setpoint r(k))",
                "remove trajectory.preview or write preview: false",
            ));
        }
        t.preview = false;
    }
    Ok(())
}

/// What a signal read by the reference rules of REFERENCE §2 is called in messages: the
/// reference `trajectory` and the measured disturbance `simulation.measured` share
/// [`read_signal`].
struct SignalKind {
    /// Key path of the signal.
    path: &'static str,
    /// "a trajectory".
    a_signal: &'static str,
    /// "the trajectory".
    the_signal: &'static str,
    /// The dimension's name: "p" or "nv".
    dim: &'static str,
    /// One point: "setpoint".
    point: &'static str,
    /// Hint when there are no points.
    empty_hint: &'static str,
    /// Whether the `preview` key exists.
    preview: bool,
}

/// The reference trajectory of REFERENCE §2.
const REFERENCE: SignalKind = SignalKind {
    path: "trajectory",
    a_signal: "a trajectory",
    the_signal: "the trajectory",
    dim: "p",
    point: "setpoint",
    empty_hint: "give at least one setpoint, or remove trajectory for regulation to zero",
    preview: true,
};

/// The measured disturbance signal v(k) of REFERENCE §5.
const MEASURED: SignalKind = SignalKind {
    path: "simulation.measured",
    a_signal: "a measured disturbance signal",
    the_signal: "the measured disturbance signal",
    dim: "nv",
    point: "value",
    empty_hint: "give at least one value of v, or remove simulation.measured for v = 0",
    preview: false,
};

/// A signal by the reference rules of REFERENCE §2: `points` (each of `len` numbers),
/// `hold` or `times`, `interpolate`, and `preview` where `kind` has it.
fn read_signal(rd: &mut Reader, node: &Node, kind: &SignalKind, len: usize) -> R<Trajectory> {
    let path = kind.path;
    let (dim, point) = (kind.dim, kind.point);
    let keys: &[&str] = if kind.preview {
        &["points", "file", "hold", "times", "interpolate", "preview"]
    } else {
        &["points", "file", "hold", "times", "interpolate"]
    };
    let tm = rd.mapping(node, path, keys)?;
    let points_path = join(path, "points");
    let (points, file_starts) = match (tm.get("points"), tm.get("file")) {
        (Some(_), Some(f)) => {
            return err(
                &join(path, "file"),
                f,
                "give either points or file, not both",
                "remove one of them",
            );
        }
        (None, Some(f)) => {
            let table = read_signal_file(rd, f, kind, len)?;
            if let Some(tn) = tm.get("times").filter(|_| table.starts.is_some()) {
                return err(
                    &join(path, "times"),
                    tn,
                    "the file's time column already gives the start of each row",
                    "remove times (or the file's time column)",
                );
            }
            if let Some(tn) = tm.get("times") {
                return err(
                    &join(path, "times"),
                    tn,
                    "times cannot be given for the rows of a file",
                    "add a first column named t (seconds) or step to the file instead, with a header row",
                );
            }
            if let Some(h) = tm.get("hold").filter(|_| table.starts.is_some()) {
                return err(
                    &join(path, "hold"),
                    h,
                    "the file's time column already gives the start of each row",
                    "remove hold (or the file's time column)",
                );
            }
            (table.points, table.starts)
        }
        (Some(pn), None) => (read_points(rd, pn, kind, len)?, None),
        (None, None) => {
            return err(
                &points_path,
                node,
                format!("{} needs `points` (or `file`)", kind.a_signal),
                format!(
                    "add points: [[..], ..], each a list of {dim} = {}, or file: <name>.csv",
                    count(len, point)
                ),
            );
        }
    };
    let times_path = join(path, "times");
    let starts: Vec<u64> = match (tm.get("hold"), tm.get("times")) {
        _ if file_starts.is_some() => file_starts.unwrap_or_default(),
        (Some(h), Some(_)) => {
            return err(
                &times_path,
                h,
                "give either hold or times, not both",
                "remove one of them",
            );
        }
        (_, Some(tn)) => {
            let titems = rd.list(tn, &times_path, "a list of start steps")?;
            if titems.len() != points.len() {
                return err(
                    &times_path,
                    tn,
                    format!(
                        "has {} but there are {}",
                        count(titems.len(), "entry"),
                        count(points.len(), "point")
                    ),
                    "give one start step per point",
                );
            }
            let mut out = Vec::with_capacity(titems.len());
            for (i, t) in titems.iter().enumerate() {
                let tpath = index(&times_path, i);
                let v = rd.integer(t, &tpath, 0, MAX_STEP_INDEX)?;
                if i == 0 && v != 0 {
                    return err(
                        &tpath,
                        t,
                        format!("the first point starts at step {v}, but it must start at 0"),
                        "make times[0] = 0",
                    );
                }
                if let Some(&prev) = out.last()
                    && v <= prev
                {
                    return err(
                        &tpath,
                        t,
                        format!("step {v} does not come after the previous start {prev}"),
                        "make times strictly increasing",
                    );
                }
                out.push(v);
            }
            out
        }
        (h, None) => {
            let hold = match h {
                Some(h) => rd.integer(
                    h,
                    &join(path, "hold"),
                    1,
                    MAX_STEP_INDEX / MAX_TRAJECTORY_POINTS as u64,
                )?,
                None => 1,
            };
            (0..points.len() as u64).map(|i| i * hold).collect()
        }
    };
    let interp_path = join(path, "interpolate");
    let interpolate = match tm.get("interpolate") {
        None => Interpolate::Step,
        Some(v) => {
            rd.note(&interp_path, v);
            match v.as_str() {
                Some("step") => Interpolate::Step,
                Some("linear") => Interpolate::Linear,
                other => {
                    let hint = match other.and_then(|s| suggest(s, &["step", "linear"])) {
                        Some(s) => format!("did you mean `{s}`? write step or linear"),
                        None => "write step or linear".to_owned(),
                    };
                    return err(
                        &interp_path,
                        v,
                        format!("{} is not an interpolation", describe(v)),
                        hint,
                    );
                }
            }
        }
    };
    // A signal without the key is not previewed (v(k) is held over the horizon).
    let preview = match tm.get("preview") {
        Some(v) => rd.boolean(v, &join(path, "preview"))?,
        None => kind.preview,
    };
    Ok(Trajectory {
        points,
        starts,
        interpolate,
        preview,
    })
}

/// `names` and `units` (REFERENCE §1): per group `x`, `u`, `y` a list of one string per
/// signal (`dims` = [n, m, p]). A name is not empty; a unit may be (`""`: none). Both
/// are at most [`Label::MAX_CHARS`] characters of visible text: a line break, a control
/// character or an invisible format character (bidirectional overrides, zero-width
/// characters) is an error, so that a label prints as written in a terminal, a figure
/// or a comment of the emitted code.
fn read_labels(
    rd: &mut Reader,
    names: Option<&&Node>,
    units: Option<&&Node>,
    dims: [usize; 3],
) -> R<Labels> {
    const GROUPS: [(&str, &str); 3] = [("x", "n = "), ("u", "m = "), ("y", "p = ")];
    let mut labels = Labels::default();
    for (key, node) in [("names", names), ("units", units)] {
        let Some(node) = node else { continue };
        if matches!(node.value, Value::Null) {
            continue;
        }
        let groups = rd.mapping(node, key, &["x", "u", "y"])?;
        for (g, (sym, dim)) in GROUPS.iter().enumerate() {
            let Some(list) = groups.get(*sym) else {
                continue;
            };
            let path = join(key, sym);
            let what = if key == "names" {
                "a list of names"
            } else {
                "a list of units"
            };
            let items = rd.list(list, &path, what)?;
            if items.len() != dims[g] {
                return err(
                    &path,
                    list,
                    format!(
                        "has {}, but the model has {dim}{}",
                        count(items.len(), "entry"),
                        dims[g]
                    ),
                    format!("give one entry per {}", ["state", "input", "output"][g]),
                );
            }
            let target = match g {
                0 => &mut labels.x,
                1 => &mut labels.u,
                _ => &mut labels.y,
            };
            target.resize(dims[g], Label::default());
            for (i, it) in items.iter().enumerate() {
                let ipath = index(&path, i);
                rd.note(&ipath, it);
                let text = match &it.value {
                    Value::Str(s) => s.trim().to_owned(),
                    Value::Int(_) | Value::Float(_) | Value::Bool(_) if key == "units" => {
                        return err(
                            &ipath,
                            it,
                            format!("expected a unit as text, found {}", describe(it)),
                            "quote it, e.g. \"1\" (or write \"\" for no unit)",
                        );
                    }
                    _ => {
                        return err(
                            &ipath,
                            it,
                            format!("expected a name as text, found {}", describe(it)),
                            "write a short name such as speed, or quote it",
                        );
                    }
                };
                if key == "names" && text.is_empty() {
                    return err(
                        &ipath,
                        it,
                        "the name is empty",
                        "write a short name such as speed",
                    );
                }
                if let Some(c) = text.chars().find(|&c| invisible(c)) {
                    return err(
                        &ipath,
                        it,
                        format!(
                            "contains the control or invisible character U+{:04X} (a line break, a tab, a bidirectional or zero-width character)",
                            c as u32
                        ),
                        "write the name on one line, with visible characters only",
                    );
                }
                let chars = text.chars().count();
                if chars > Label::MAX_CHARS {
                    return err(
                        &ipath,
                        it,
                        format!(
                            "is {chars} characters long, more than the limit of {}",
                            Label::MAX_CHARS
                        ),
                        "use a shorter name (it labels axes, legends and comments)",
                    );
                }
                if key == "names" {
                    target[i].name = text;
                } else {
                    target[i].unit = text;
                }
            }
        }
    }
    Ok(labels)
}

/// A character a label may not hold: a control character (C0, DEL, C1) or an invisible
/// format character (zero-width, bidirectional embedding and isolate controls, BOM).
fn invisible(c: char) -> bool {
    c.is_control()
        || matches!(
            c,
            '\u{200b}'..='\u{200f}'
                | '\u{202a}'..='\u{202e}'
                | '\u{2060}'..='\u{2069}'
                | '\u{feff}'
                | '\u{2028}'
                | '\u{2029}'
                | '\u{00ad}'
        )
}

/// The `points` list of a signal (each of `len` numbers).
fn read_points(rd: &mut Reader, pn: &Node, kind: &SignalKind, len: usize) -> R<Vec<DVector<f64>>> {
    let (dim, point) = (kind.dim, kind.point);
    let points_path = join(kind.path, "points");
    let items = rd.list(pn, &points_path, &format!("a list of {point}s"))?;
    if items.is_empty() {
        return err(
            &points_path,
            pn,
            format!("{} has no points", kind.the_signal),
            kind.empty_hint,
        );
    }
    if items.len() > MAX_TRAJECTORY_POINTS {
        return err(
            &points_path,
            pn,
            format!(
                "{} points is more than the limit of {MAX_TRAJECTORY_POINTS}",
                items.len()
            ),
            "use fewer points (linear interpolation between them)",
        );
    }
    let mut points = Vec::with_capacity(items.len());
    for (i, it) in items.iter().enumerate() {
        let ipath = index(&points_path, i);
        if len == 1 && it.as_f64().is_some() {
            points.push(rd.vector(it, &ipath, 1, false)?);
        } else if let Value::Seq(_) = it.value {
            points.push(rd.vector(it, &ipath, len, false)?);
        } else {
            return err(
                &ipath,
                it,
                format!(
                    "a {point} is a list of {dim} = {}, found {}",
                    count(len, "number"),
                    describe(it)
                ),
                format!("write e.g. [{}]", vec!["0.0"; len].join(", ")),
            );
        }
    }
    Ok(points)
}

/// The `file` of a signal: a CSV file relative to the spec's folder (REFERENCE §1),
/// read by [`datafile::parse`]; recorded in the reader's files.
fn read_signal_file(
    rd: &mut Reader,
    f: &Node,
    kind: &SignalKind,
    len: usize,
) -> R<datafile::Table> {
    let key = join(kind.path, "file");
    rd.note(&key, f);
    let Some(written) = f.as_str().filter(|s| !s.trim().is_empty()) else {
        return err(
            &key,
            f,
            format!("expected the name of a CSV file, found {}", describe(f)),
            "write e.g. file: reference.csv (relative to the spec's folder)",
        );
    };
    let Some(base) = rd.base.clone() else {
        return err(
            &key,
            f,
            "a data file needs the spec's folder, but this spec was not read from a file",
            "compile the spec from its file (mpc-gen check spec.yaml), or write the points in the spec",
        );
    };
    let path = base.join(written);
    let located = |e: datafile::DataError| SpecError::new(&key, f.loc, e.message, e.hint);
    let text = datafile::read_text(&path, written).map_err(located)?;
    let entry = if kind.dim == "p" {
        "output"
    } else {
        "measured disturbance"
    };
    let table = datafile::parse(
        &text,
        &datafile::Shape {
            name: written,
            width: len,
            dim: kind.dim,
            entry,
            dt: rd.dt,
            max_rows: MAX_TRAJECTORY_POINTS,
            max_step: MAX_STEP_INDEX,
        },
    )
    .map_err(located)?;
    rd.files.push(DataFile {
        key,
        written: written.to_owned(),
        path,
        lines: table.lines.clone(),
    });
    Ok(table)
}

/// A step disturbance `{at, value}` of `simulation.disturbance` (`len` values).
fn read_step(
    rd: &mut Reader,
    node: &Node,
    path: &str,
    len: usize,
    dim: &str,
    what: &str,
) -> R<StepDisturbance> {
    let mp = rd.mapping(node, path, &["at", "value"])?;
    let (Some(at), Some(value)) = (mp.get("at"), mp.get("value")) else {
        let missing = if mp.contains_key("at") { "value" } else { "at" };
        return err(
            &join(path, missing),
            node,
            format!("a step disturbance needs both `at` and `value`; `{missing}` is missing"),
            format!(
                "write {{at: <first step, an integer >= 0>, value: [..]}} with {dim} = {len} values (one per {what})"
            ),
        );
    };
    let at = rd.integer(at, &join(path, "at"), 0, MAX_STEP_INDEX)?;
    let value = rd.vector(value, &join(path, "value"), len, false)?;
    Ok(StepDisturbance { at, value })
}

/// The `estimator` key of REFERENCE §5.
fn read_estimator(rd: &mut Reader, node: &Node, n: usize, m: usize, p: usize) -> R<RawEstimator> {
    if matches!(node.value, Value::Null) {
        return err(
            "estimator",
            node,
            "estimator is empty",
            "write `estimator: {}` for the defaults (an output disturbance model, Qn = I, Rn = I), or remove the key",
        );
    }
    let em = rd.mapping(node, "estimator", &["disturbance", "Qn", "Rn", "x0"])?;
    let disturbance = match em.get("disturbance") {
        None => RawDisturbance::Output,
        Some(v) => read_disturbance(rd, v, n, p)?,
    };
    let nd = match &disturbance {
        RawDisturbance::Output => p,
        RawDisturbance::Input => m,
        RawDisturbance::None => 0,
        RawDisturbance::Explicit { bd, .. } => bd.ncols(),
    };
    let na = n + nd;
    let qn = match em.get("Qn") {
        Some(v) => rd.matrix(
            v,
            "estimator.Qn",
            na,
            na,
            &format!("Qn is the covariance of [x; d]: n + nd = {n} + {nd} = {na}"),
        )?,
        None => DMatrix::identity(na, na),
    };
    let rn = match em.get("Rn") {
        Some(v) => rd.matrix(
            v,
            "estimator.Rn",
            p,
            p,
            &format!("Rn is p×p: p = {p} outputs, as C has"),
        )?,
        None => DMatrix::identity(p, p),
    };
    let x0 = match em.get("x0") {
        Some(v) => rd.vector(v, "estimator.x0", n, false)?,
        None => DVector::zeros(n),
    };
    Ok(RawEstimator {
        disturbance,
        nd,
        qn,
        rn,
        x0,
    })
}

/// `estimator.disturbance`: output | input | none | {Bd, Cd}.
fn read_disturbance(rd: &mut Reader, node: &Node, n: usize, p: usize) -> R<RawDisturbance> {
    const PATH: &str = "estimator.disturbance";
    const NAMES: &[&str] = &["output", "input", "none"];
    rd.note(PATH, node);
    match &node.value {
        Value::Str(s) if s == "output" => Ok(RawDisturbance::Output),
        Value::Str(s) if s == "input" => Ok(RawDisturbance::Input),
        Value::Str(s) if s == "none" => Ok(RawDisturbance::None),
        Value::Map(_) => {
            let dm = rd.mapping(node, PATH, &["Bd", "Cd"])?;
            let (Some(bn), Some(cn)) = (dm.get("Bd"), dm.get("Cd")) else {
                let missing = if dm.contains_key("Bd") { "Cd" } else { "Bd" };
                return err(
                    &join(PATH, missing),
                    node,
                    format!(
                        "an explicit disturbance model needs both Bd and Cd; `{missing}` is missing"
                    ),
                    format!(
                        "write {{Bd: [[..]], Cd: [[..]]}}: Bd is n×nd ({n} rows), Cd is p×nd ({p} rows)"
                    ),
                );
            };
            let bare = |v: &Node| matches!(v.value, Value::Int(_) | Value::Float(_));
            let nd = explicit_shape(Some(bn))
                .map(|s| s.1)
                .or(explicit_shape(Some(cn)).map(|s| s.1))
                .or(bare(bn).then_some(n))
                .or(bare(cn).then_some(p))
                .ok_or_else(|| {
                    SpecError::new(
                        join(PATH, "Bd"),
                        bn.loc,
                        "cannot tell the number of disturbance states nd from Bd and Cd",
                        "write Bd as a list of rows, e.g. Bd: [[1.0], [0.0]] for one disturbance on the first state",
                    )
                })?;
            if nd == 0 {
                return err(
                    &join(PATH, "Bd"),
                    bn,
                    "Bd and Cd have no columns: the model has no disturbance states",
                    "write `disturbance: none` for a plain state estimator",
                );
            }
            if nd > p {
                return err(
                    &join(PATH, "Bd"),
                    bn,
                    format!(
                        "the model has nd = {nd} disturbance states but only p = {p} output(s): the augmented pair (Ca, Aa) is then never detectable, since rank [[A - I, Bd], [C, Cd]] = n + nd needs nd <= p"
                    ),
                    format!("use at most {p} disturbance column(s) in Bd and Cd"),
                );
            }
            let bd = rd.matrix(
                bn,
                &join(PATH, "Bd"),
                n,
                nd,
                &format!("Bd is n×nd: n = {n} rows as A has, nd = {nd} columns"),
            )?;
            let cd = rd.matrix(
                cn,
                &join(PATH, "Cd"),
                p,
                nd,
                &format!("Cd is p×nd: p = {p} rows as C has, nd = {nd} columns as Bd has"),
            )?;
            Ok(RawDisturbance::Explicit { bd, cd })
        }
        _ => {
            let named = match node.as_str().and_then(|s| suggest(s, NAMES)) {
                Some(s) => format!("did you mean `{s}`? "),
                None => String::new(),
            };
            err(
                PATH,
                node,
                format!("{} is not a disturbance model", describe(node)),
                format!("{named}write output, input, none or {{Bd: [[..]], Cd: [[..]]}}"),
            )
        }
    }
}

/// The `measured_disturbance` key of REFERENCE §5; `signal` is `simulation.measured`, whose
/// points may tell nv.
fn read_measured(
    rd: &mut Reader,
    node: &Node,
    n: usize,
    p: usize,
    signal: Option<&Node>,
) -> R<RawMeasured> {
    const PATH: &str = "measured_disturbance";
    let mm = rd.mapping(node, PATH, &["B", "D"])?;
    let Some(bn) = mm.get("B") else {
        return err(
            "measured_disturbance.B",
            node,
            "measured disturbances need `B` (Bv, n×nv: how v enters the state)",
            format!("add B: [[..]] with n = {n} rows, one column per measured disturbance"),
        );
    };
    let dn = mm.get("D");
    let bare = |v: &Node| matches!(v.value, Value::Int(_) | Value::Float(_));
    let signal_first = signal
        .and_then(|s| sub(Some(&s), "points"))
        .and_then(|pts| match &pts.value {
            Value::Seq(v) => v.first().and_then(|f| match &f.value {
                Value::Seq(x) => Some(x.len()),
                Value::Int(_) | Value::Float(_) => Some(1),
                _ => None,
            }),
            _ => None,
        });
    let nv = explicit_shape(Some(bn))
        .map(|s| s.1)
        .or(explicit_shape(dn).map(|s| s.1))
        .or(bare(bn).then_some(n))
        .or(dn.filter(|d| bare(d)).map(|_| p))
        .or(signal_first)
        .ok_or_else(|| {
            SpecError::new(
                "measured_disturbance.B",
                bn.loc,
                "cannot tell the number of measured disturbances nv from the spec",
                "write B as a list of rows, e.g. B: [[0.0], [1.0]] for one disturbance on the second state",
            )
        })?;
    if nv == 0 {
        return err(
            "measured_disturbance.B",
            bn,
            "B has no columns: there are no measured disturbances",
            "give B one column per measured disturbance, or remove measured_disturbance",
        );
    }
    if nv > MAX_MEASURED {
        return err(
            "measured_disturbance.B",
            bn,
            format!("{nv} measured disturbances is more than the limit of {MAX_MEASURED}"),
            "feed forward fewer signals (combine them into fewer columns of B)",
        );
    }
    let bv = rd.matrix(
        bn,
        "measured_disturbance.B",
        n,
        nv,
        &format!("measured_disturbance.B is n×nv: n = {n} rows as A has, nv = {nv} columns"),
    )?;
    let dv = match dn {
        Some(d) => rd.matrix(
            d,
            "measured_disturbance.D",
            p,
            nv,
            &format!(
                "measured_disturbance.D is p×nv: p = {p} rows as C has, nv = {nv} columns as B has"
            ),
        )?,
        None => DMatrix::zeros(p, nv),
    };
    Ok(RawMeasured { bv, dv })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn suggestions() {
        assert_eq!(suggest("consraints", TOP_KEYS), Some("constraints"));
        assert_eq!(suggest("trajectroy", TOP_KEYS), Some("trajectory"));
        assert_eq!(suggest("q", TOP_KEYS), Some("Q"));
        assert_eq!(suggest("banana", TOP_KEYS), None);
        let signal = ["points", "hold", "times", "interpolate", "preview"];
        assert_eq!(suggest("interpolation", &signal), Some("interpolate"));
        assert_eq!(suggest("Interpolating", &signal), Some("interpolate"));
        assert_eq!(suggest("interp", &signal), Some("interpolate"));
        assert_eq!(suggest("interval", &signal), None);
        assert_eq!(suggest("previews", &signal), Some("preview"));
    }
}
