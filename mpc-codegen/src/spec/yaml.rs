//! A span-aware YAML tree.
//!
//! The spec is first read into [`Node`]s, each carrying the line and column of the
//! YAML node it came from (serde-saphyr's [`Spanned`]), so that every later error —
//! a wrong dimension, an indefinite weight, an unknown key — can point at the text
//! the user wrote. Resource limits (aliases, nodes, depth) are enforced by the
//! parser's budget before any node is built.

use serde::de::{self, Deserialize, Deserializer, MapAccess, SeqAccess, Visitor};
use serde_saphyr::{DuplicateKeyPolicy, NonFiniteFloatPolicy, Spanned};
use std::fmt;

use super::error::{Loc, SpecError};

/// Most YAML aliases (`*name`) a spec may use. A spec needs none; a few are a
/// convenience for sharing a matrix. A billion-laughs bomb needs thousands.
pub const MAX_ALIASES: usize = 256;
/// Most YAML nodes in one spec. The largest legitimate spec (100 states, a dense
/// 100 × 100 A plus weights and a long trajectory) stays well below this.
pub const MAX_NODES: usize = 200_000;
/// Deepest nesting of YAML collections. A spec nests at most four deep
/// (`constraints.x.P[i][j]`); the margin covers flow-style spelling.
pub const MAX_DEPTH: usize = 24;

/// The value of one YAML node.
#[derive(Debug, Clone, PartialEq)]
pub enum Value {
    /// `~`, `null` or an empty value.
    Null,
    /// `true` / `false`.
    Bool(bool),
    /// An integer that fits in an i64 (or u64, stored as i128 to keep both).
    Int(i128),
    /// A floating-point number, possibly `.inf` or `.nan`.
    Float(f64),
    /// A string scalar.
    Str(String),
    /// A sequence.
    Seq(Vec<Node>),
    /// A mapping, in source order.
    Map(Vec<(Node, Node)>),
}

/// A YAML node with its location.
#[derive(Debug, Clone, PartialEq)]
pub struct Node {
    /// The node's value.
    pub value: Value,
    /// Where the node starts in the source (1-based), when known.
    pub loc: Option<Loc>,
}

impl Node {
    /// A short description of the node's kind, for messages ("a list", "a number", ...).
    pub fn kind(&self) -> &'static str {
        match self.value {
            Value::Null => "empty (null)",
            Value::Bool(_) => "a boolean",
            Value::Int(_) | Value::Float(_) => "a number",
            Value::Str(_) => "a string",
            Value::Seq(_) => "a list",
            Value::Map(_) => "a mapping",
        }
    }

    /// The node as a number, when it is one.
    pub fn as_f64(&self) -> Option<f64> {
        match self.value {
            Value::Int(i) => Some(i as f64),
            Value::Float(f) => Some(f),
            _ => None,
        }
    }

    /// The node as a string, when it is one.
    pub fn as_str(&self) -> Option<&str> {
        match &self.value {
            Value::Str(s) => Some(s),
            _ => None,
        }
    }
}

struct ValueVisitor;

impl<'de> Visitor<'de> for ValueVisitor {
    type Value = Value;

    fn expecting(&self, f: &mut fmt::Formatter) -> fmt::Result {
        f.write_str("any YAML value")
    }
    fn visit_unit<E: de::Error>(self) -> Result<Value, E> {
        Ok(Value::Null)
    }
    fn visit_none<E: de::Error>(self) -> Result<Value, E> {
        Ok(Value::Null)
    }
    fn visit_some<D: Deserializer<'de>>(self, d: D) -> Result<Value, D::Error> {
        Value::deserialize(d)
    }
    fn visit_bool<E: de::Error>(self, v: bool) -> Result<Value, E> {
        Ok(Value::Bool(v))
    }
    fn visit_i64<E: de::Error>(self, v: i64) -> Result<Value, E> {
        Ok(Value::Int(v as i128))
    }
    fn visit_u64<E: de::Error>(self, v: u64) -> Result<Value, E> {
        Ok(Value::Int(v as i128))
    }
    fn visit_i128<E: de::Error>(self, v: i128) -> Result<Value, E> {
        Ok(Value::Int(v))
    }
    fn visit_u128<E: de::Error>(self, v: u128) -> Result<Value, E> {
        Ok(i128::try_from(v).map_or(Value::Float(v as f64), Value::Int))
    }
    fn visit_f64<E: de::Error>(self, v: f64) -> Result<Value, E> {
        Ok(Value::Float(v))
    }
    fn visit_str<E: de::Error>(self, v: &str) -> Result<Value, E> {
        Ok(Value::Str(v.to_owned()))
    }
    fn visit_string<E: de::Error>(self, v: String) -> Result<Value, E> {
        Ok(Value::Str(v))
    }
    fn visit_bytes<E: de::Error>(self, v: &[u8]) -> Result<Value, E> {
        Ok(Value::Str(String::from_utf8_lossy(v).into_owned()))
    }
    fn visit_seq<A: SeqAccess<'de>>(self, mut seq: A) -> Result<Value, A::Error> {
        let mut items = Vec::new();
        while let Some(item) = seq.next_element::<Spanned<Value>>()? {
            items.push(node(item));
        }
        Ok(Value::Seq(items))
    }
    fn visit_map<A: MapAccess<'de>>(self, mut map: A) -> Result<Value, A::Error> {
        let mut entries = Vec::new();
        while let Some((k, v)) = map.next_entry::<Spanned<Value>, Spanned<Value>>()? {
            entries.push((node(k), node(v)));
        }
        Ok(Value::Map(entries))
    }
}

impl<'de> Deserialize<'de> for Value {
    fn deserialize<D: Deserializer<'de>>(d: D) -> Result<Value, D::Error> {
        d.deserialize_any(ValueVisitor)
    }
}

fn node(s: Spanned<Value>) -> Node {
    let loc = s.referenced;
    let loc = (loc.line() > 0).then(|| Loc {
        line: loc.line(),
        column: loc.column(),
    });
    Node {
        value: s.value,
        loc,
    }
}

/// Parse YAML text into a located tree, within the budget above.
pub fn parse(text: &str) -> Result<Node, SpecError> {
    let options = serde_saphyr::options! {
        budget: serde_saphyr::budget! {
            max_aliases: MAX_ALIASES,
            max_anchors: MAX_ALIASES,
            max_nodes: MAX_NODES,
            max_depth: MAX_DEPTH,
            max_documents: 1,
        },
        duplicate_keys: DuplicateKeyPolicy::Error,
        non_finite_float_policy: NonFiniteFloatPolicy::PassThrough,
        // YAML 1.2 booleans only: `N` (the horizon) and `y` are keys, not `false`/`true`.
        strict_booleans: true,
    };
    match serde_saphyr::from_str_with_options::<Spanned<Value>>(text, options) {
        Ok(v) => Ok(node(v)),
        Err(e) => {
            let loc = e.location().and_then(|l| {
                (l.line() > 0).then(|| Loc {
                    line: l.line(),
                    column: l.column(),
                })
            });
            let mut raw = e.without_snippet().to_string();
            // The location is reported separately; drop the parser's own copy of it.
            if let Some(i) = raw.rfind(" at line ") {
                raw.truncate(i);
            }
            let lower = raw.to_lowercase();
            if let Some(rest) = raw.strip_prefix("duplicate mapping key: ") {
                let key = rest.split(',').next().unwrap_or(rest).trim().to_owned();
                return Err(SpecError::new(
                    key.clone(),
                    loc,
                    format!("the key `{key}` appears twice in the same mapping"),
                    "each key may appear once: remove or merge the repeated one",
                ));
            }
            let hint = if lower.contains("budget") || lower.contains("alias") {
                format!(
                    "the spec may use at most {MAX_ALIASES} aliases, {MAX_NODES} nodes and \
                     {MAX_DEPTH} levels of nesting; write the values out instead of expanding aliases"
                )
            } else if lower.contains("duplicate") {
                "each key may appear once in a mapping: remove or rename the repeated one".into()
            } else {
                "fix the YAML syntax at that place (indentation, a missing ':' or bracket)".into()
            };
            Err(SpecError::new(
                "",
                loc,
                format!("the file is not valid YAML: {raw}"),
                hint,
            ))
        }
    }
}
