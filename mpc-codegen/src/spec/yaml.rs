//! A span-aware YAML tree.
//!
//! The spec is first read into [`Node`]s, each carrying the line and column of the
//! YAML node it came from (serde-saphyr's [`Spanned`]), so that every later error —
//! a wrong dimension, an indefinite weight, an unknown key — can point at the text
//! the user wrote. Resource limits (aliases, nodes, depth) are enforced by the
//! parser's budget before any node is built.

use serde_core::de::{self, Deserialize, Deserializer, MapAccess, SeqAccess, Visitor};
use serde_saphyr::budget::BudgetBreach;
use serde_saphyr::{DuplicateKeyPolicy, NonFiniteFloatPolicy, Spanned, Tagged};
use std::fmt;

use super::error::{Loc, SpecError, shorten};

/// Most YAML aliases (`*name`) a spec may use. A spec needs none; a few are a
/// convenience for sharing a matrix. A billion-laughs bomb needs thousands.
pub const MAX_ALIASES: usize = 256;
/// Most YAML nodes (values, lists and mappings) in one spec. Every node written out
/// takes at least two bytes of text (a digit and a separator), so a file within
/// [`super::MAX_FILE_BYTES`] never reaches this: every limit the schema promises (a
/// dense 100 × 100 A, 100 000 trajectory points of any width that fits the file) is
/// reachable, and only aliases, which expand without text, can exceed it.
pub const MAX_NODES: usize = super::MAX_FILE_BYTES / 2 + 1024;
/// Most nodes that aliases may replay in all (each `*name` copies its anchor's
/// nodes): sharing a matrix or two needs a few hundred; a bomb needs millions.
pub const MAX_ALIAS_NODES: usize = 100_000;
/// The YAML 1.2 core schema's tags (`!!str`, `!!float`, ...): the only ones a spec
/// may carry; any other tag (`!foo`) has no meaning here and is rejected.
const CORE_TAGS: &[&str] = &["null", "bool", "int", "float", "str", "seq", "map"];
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
    /// The node's explicit tag as written (`!foo`, `!!float`), when it has one.
    pub tag: Option<String>,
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
        while let Some(item) = seq.next_element::<Spanned<Tagged<Value>>>()? {
            items.push(node(item));
        }
        Ok(Value::Seq(items))
    }
    fn visit_map<A: MapAccess<'de>>(self, mut map: A) -> Result<Value, A::Error> {
        let mut entries = Vec::new();
        while let Some((k, v)) =
            map.next_entry::<Spanned<Tagged<Value>>, Spanned<Tagged<Value>>>()?
        {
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

fn node(s: Spanned<Tagged<Value>>) -> Node {
    let loc = s.referenced;
    let loc = (loc.line() > 0).then(|| Loc {
        line: loc.line(),
        column: loc.column(),
    });
    let Tagged(value, tag) = s.value;
    Node { value, loc, tag }
}

/// Whether `tag` is one of the YAML 1.2 core schema's (`!!float`, or spelled out as
/// `tag:yaml.org,2002:float`, `!<tag:yaml.org,2002:float>`).
fn core_tag(tag: &str) -> bool {
    let t = tag
        .strip_prefix("!<")
        .and_then(|t| t.strip_suffix('>'))
        .unwrap_or(tag);
    let name = t
        .strip_prefix("tag:yaml.org,2002:")
        .or_else(|| t.strip_prefix("!!"));
    name.is_some_and(|n| CORE_TAGS.contains(&n))
}

/// The first node (in source order) with a tag outside the core schema.
fn foreign_tag(n: &Node) -> Option<&Node> {
    if n.tag.as_deref().is_some_and(|t| !core_tag(t)) {
        return Some(n);
    }
    match &n.value {
        Value::Seq(items) => items.iter().find_map(foreign_tag),
        Value::Map(entries) => entries
            .iter()
            .find_map(|(k, v)| foreign_tag(k).or_else(|| foreign_tag(v))),
        _ => None,
    }
}

/// The message and hint of a breached parser budget.
fn budget_message(breach: &BudgetBreach) -> (String, String) {
    let aliases = "write the values out instead of referring to them with aliases (`*name`)";
    match breach {
        BudgetBreach::Documents { .. } => (
            "the file holds more than one YAML document (a line `---` or `...` after the first \
             document starts another); a spec is a single document"
                .into(),
            "remove the `---` line and what follows it, or put each spec in its own file".into(),
        ),
        BudgetBreach::Nodes { .. } | BudgetBreach::Events { .. } => (
            format!(
                "the spec has more than {MAX_NODES} YAML values, the node budget of the parser \
                 (a file within the size limit never reaches it, so aliases expand too far)"
            ),
            aliases.into(),
        ),
        BudgetBreach::Aliases { .. } | BudgetBreach::AliasAnchorRatio { .. } => (
            format!(
                "the spec uses more than {MAX_ALIASES} YAML aliases (`*name`), the alias budget"
            ),
            aliases.into(),
        ),
        BudgetBreach::Anchors { .. } => (
            format!(
                "the spec defines more than {MAX_ALIASES} YAML anchors (`&name`), the anchor budget"
            ),
            "remove the anchors (`&name`) and write the values out".into(),
        ),
        BudgetBreach::Depth { .. } => (
            format!(
                "the spec nests lists and mappings more than {MAX_DEPTH} levels deep, the depth budget"
            ),
            "a spec nests at most four levels (constraints.x.P[i][j]); remove the extra brackets"
                .into(),
        ),
        other => (
            format!("the spec exceeds a budget of the YAML parser ({other:?})"),
            "a spec is a small text file; check that this is the right file".into(),
        ),
    }
}

/// Parse YAML text into a located tree, within the budget above.
pub fn parse(text: &str) -> Result<Node, SpecError> {
    let options = serde_saphyr::options! {
        budget: serde_saphyr::budget! {
            max_aliases: MAX_ALIASES,
            max_anchors: MAX_ALIASES,
            max_nodes: MAX_NODES,
            // Every node is one event, a list or mapping two (its start and end).
            max_events: 2 * MAX_NODES,
            max_depth: MAX_DEPTH,
            max_documents: 1,
        },
        alias_limits: {
            let mut l = serde_saphyr::options::AliasLimits::default();
            l.max_total_replayed_events = MAX_ALIAS_NODES;
            l
        },
        duplicate_keys: DuplicateKeyPolicy::Error,
        non_finite_float_policy: NonFiniteFloatPolicy::PassThrough,
        // YAML 1.2 booleans only: `N` (the horizon) and `y` are keys, not `false`/`true`.
        strict_booleans: true,
        // YAML 1.2 has no digit separators: `1_0` is the string "1_0", not 10.
        allow_numeric_underscores: false,
    };
    let parsed = serde_saphyr::from_str_with_options::<Spanned<Tagged<Value>>>(text, options);
    match parsed {
        Ok(v) => {
            let root = node(v);
            if let Some(n) = foreign_tag(&root) {
                let tag = n.tag.as_deref().unwrap_or("");
                return Err(SpecError::new(
                    "",
                    n.loc,
                    format!(
                        "the YAML tag `{}` has no meaning in a spec (only the core tags !!str, !!int, !!float, !!bool, !!null, !!seq and !!map do)",
                        shorten(tag, 40)
                    ),
                    "remove the tag and write the plain value",
                ));
            }
            Ok(root)
        }
        Err(e) => {
            let loc = e.location().and_then(|l| {
                (l.line() > 0).then(|| Loc {
                    line: l.line(),
                    column: l.column(),
                })
            });
            let alias_budget = |what: String| {
                Err(SpecError::new(
                    "",
                    loc,
                    what,
                    "write the values out instead of referring to them with aliases (`*name`)",
                ))
            };
            // The error itself, under the wrappers that add a snippet or an alias's place.
            let mut inner = &e;
            while let serde_saphyr::Error::AliasError { error, .. }
            | serde_saphyr::Error::WithSnippet { error, .. } = inner
            {
                inner = error;
            }
            match inner {
                serde_saphyr::Error::Budget { breach, .. } => {
                    let (msg, hint) = budget_message(breach);
                    return Err(SpecError::new("", loc, msg, hint));
                }
                serde_saphyr::Error::AliasReplayLimitExceeded { .. } => {
                    return alias_budget(format!(
                        "the YAML aliases (`*name`) expand to more than {MAX_ALIAS_NODES} values, the alias budget"
                    ));
                }
                serde_saphyr::Error::AliasExpansionLimitExceeded { .. }
                | serde_saphyr::Error::AliasReplayStackDepthExceeded { .. } => {
                    return alias_budget(
                        "the YAML aliases (`*name`) nest or repeat too often, beyond the alias budget"
                            .into(),
                    );
                }
                _ => {}
            }
            let mut raw = e.without_snippet().to_string();
            // The location is reported separately; drop the parser's own copy of it
            // when the message ends with it.
            strip_trailing_location(&mut raw);
            let lower = raw.to_lowercase();
            if let Some(rest) = raw.strip_prefix("duplicate mapping key: ") {
                let key = rest.split(',').next().unwrap_or(rest).trim().to_owned();
                let shown = shorten(&key, 60);
                return Err(SpecError::new(
                    shown.clone(),
                    loc,
                    format!("the key `{shown}` appears twice in the same mapping"),
                    "each key may appear once: remove or merge the repeated one",
                ));
            }
            let hint = if lower.contains("alias") || lower.contains("anchor") {
                format!(
                    "the spec may use at most {MAX_ALIASES} aliases; write the values out instead of expanding aliases"
                )
            } else if lower.contains("duplicate") {
                "each key may appear once in a mapping: remove or rename the repeated one".into()
            } else {
                "fix the YAML syntax at that place (indentation, a missing ':' or bracket)".into()
            };
            Err(SpecError::new(
                "",
                loc,
                format!("the file is not valid YAML: {}", shorten(&raw, 300)),
                hint,
            ))
        }
    }
}

/// Removes a trailing ` at line L, column C` (the parser's copy of the location).
fn strip_trailing_location(raw: &mut String) {
    if let Some(i) = raw.rfind(" at line ") {
        let tail = &raw[i + " at line ".len()..];
        let ok = tail.split_once(", column ").is_some_and(|(l, c)| {
            !l.is_empty()
                && !c.is_empty()
                && l.bytes().all(|b| b.is_ascii_digit())
                && c.bytes().all(|b| b.is_ascii_digit())
        });
        if ok {
            raw.truncate(i);
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn fails(text: &str) -> SpecError {
        parse(text).expect_err("rejected")
    }

    #[test]
    fn yaml_1_2_numbers_and_tags() {
        // `1_0` is a string in YAML 1.2, not 10.
        let root = parse("N: 1_0\n").expect("parses");
        let Value::Map(m) = &root.value else {
            panic!("a mapping")
        };
        assert_eq!(m[0].1.value, Value::Str("1_0".into()));
        // Core tags are fine, others are rejected at their place.
        assert!(parse("R: !!float 1\nQ: !!str a\n").is_ok());
        let e = fails("name: t\nR: !foo 1.0\n");
        assert!(e.message.contains("`!foo`"), "{e}");
        assert_eq!(e.loc.map(|l| l.line), Some(2), "{e}");
        let e = fails("A: [[1.0, !bar 2.0]]\n");
        assert!(e.message.contains("`!bar`"), "{e}");
    }

    #[test]
    fn budget_messages_say_which_budget() {
        let e = fails("name: a\n---\nname: b\n");
        assert!(e.message.contains("more than one YAML document"), "{e}");
        assert!(!e.to_string().contains("Documents {"), "{e}");
        let mut bomb = String::from("a: &a [1, 1, 1, 1, 1, 1, 1, 1, 1, 1]\n");
        for (prev, name) in ["a", "b", "c", "d", "e", "f", "g"]
            .iter()
            .zip(["b", "c", "d", "e", "f", "g", "h"])
        {
            bomb.push_str(&format!(
                "{name}: &{name} [{}]\n",
                vec![format!("*{prev}"); 10].join(", ")
            ));
        }
        let e = fails(&bomb);
        assert!(e.message.contains("alias"), "{e}");
        assert!(e.message.ends_with("budget"), "cut mid-sentence: {e}");
        let deep = format!("a: {}1{}\n", "[".repeat(30), "]".repeat(30));
        assert!(fails(&deep).message.contains("depth budget"));
    }
}
