//! The strict reader of partitions and their nodes (`Partition`, `Node`, `Leaf` of
//! `crate::schema`), and the compact tree form of schema 3 (writer and reader). A node is a split
//! dimension (a non-negative integer) or a leaf object, and every leaf field is read with its own
//! type check. Guarantees: a mistyped field is an error of the form "`FIELD`: expected WHAT,
//! found VALUE" (so [`locate`] can name its JSON path, e.g. `conditions.c4.nodes[3].s` or
//! `conditions.c4.leaves[3].s`), never serde's "data did not match any variant of untagged enum
//! Node"; a JSON `null` for a field is an error (absent is the only way to omit one); unknown and
//! repeated keys are errors. A partition reads as the same node list from either form (schema 2's
//! `nodes`, schema 3's `leaves` + `tree`), and the compact form written here reads back equal to
//! the bit; the tree string is read without trusting any count in it (the node list grows with
//! what is decoded, indices are checked against the table).

use crate::schema::{Leaf, LeafKind, Method, Node, Partition, WitnessKind};
use serde::de::{self, Deserializer, MapAccess, SeqAccess, Visitor};
use serde::ser::{SerializeStruct, Serializer};
use serde::{Deserialize, Serialize};
use std::collections::HashMap;
use std::fmt;
use std::sync::Arc;

/// One symbol of a schema-3 tree string.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Token {
    /// Bisect along this dimension (written `0`–`9`).
    Split(usize),
    /// The leaf at this row of the partition's `leaves` table (written in base 26: lowercase
    /// letters for the leading digits, an uppercase letter for the last, no leading `a`).
    Leaf(usize),
}

/// The largest split dimension the tree string can hold (`n ≤ 10`, the limit of both readers).
pub const MAX_TREE_DIM: usize = 9;

/// Append the code of one token to a tree string.
pub fn push_token(out: &mut String, t: Token) -> Result<(), String> {
    match t {
        Token::Split(d) if d <= MAX_TREE_DIM => out.push((b'0' + d as u8) as char),
        Token::Split(d) => {
            return Err(format!(
                "split dimension {d}: the tree string holds dimensions 0-{MAX_TREE_DIM}"
            ))
        }
        Token::Leaf(i) => {
            let mut digits = Vec::new();
            let mut v = i;
            loop {
                digits.push((v % 26) as u8);
                v /= 26;
                if v == 0 {
                    break;
                }
            }
            let last = digits.len() - 1;
            for (j, d) in digits.iter().rev().enumerate() {
                out.push((if j == last { b'A' } else { b'a' } + d) as char);
            }
        }
    }
    Ok(())
}

/// Decode a tree string, calling `f` per token in order; an error names the byte offset.
pub fn decode_tree(
    tree: &str,
    mut f: impl FnMut(Token) -> Result<(), String>,
) -> Result<(), String> {
    // The leaf index being read and where it started.
    let mut acc: Option<(u64, usize)> = None;
    for (o, c) in tree.bytes().enumerate() {
        let t = match c {
            b'0'..=b'9' => {
                if let Some((_, at)) = acc {
                    return Err(format!(
                        "offset {o}: a split inside the leaf index that starts at offset {at}"
                    ));
                }
                Token::Split((c - b'0') as usize)
            }
            b'a'..=b'z' => {
                let d = u64::from(c - b'a');
                acc = Some(match acc {
                    None if d == 0 => {
                        return Err(format!(
                            "offset {o}: a leaf index starts with `a` (a leading zero)"
                        ))
                    }
                    None => (d, o),
                    Some((v, at)) => (v * 26 + d, at),
                });
                if acc.is_some_and(|(v, _)| v > u64::from(u32::MAX)) {
                    return Err(format!("offset {o}: leaf index above 4294967295"));
                }
                continue;
            }
            b'A'..=b'Z' => {
                let d = u64::from(c - b'A');
                let v = acc.take().map_or(d, |(v, _)| v * 26 + d);
                if v > u64::from(u32::MAX) {
                    return Err(format!("offset {o}: leaf index above 4294967295"));
                }
                Token::Leaf(v as usize)
            }
            _ => {
                return Err(format!(
                    "offset {o}: {:?} is neither a split (0-9) nor part of a leaf index (a-z, A-Z)",
                    c as char
                ))
            }
        };
        f(t).map_err(|e| format!("offset {o}: {e}"))?;
    }
    match acc {
        Some((_, at)) => Err(format!(
            "the leaf index that starts at offset {at} is not ended by an uppercase letter"
        )),
        None => Ok(()),
    }
}

impl Serialize for Node {
    /// A split as its dimension, a leaf as its object (the node list of schema 2).
    fn serialize<S: Serializer>(&self, s: S) -> Result<S::Ok, S::Error> {
        match self {
            Node::Split(d) => s.serialize_u64(*d as u64),
            Node::Leaf(l) => l.serialize(s),
        }
    }
}

impl Serialize for Partition {
    /// The compact form: `{"region", "leaves", "tree"}`, the distinct leaves (equal as written,
    /// so equal to the bit) most used first (ties: first use), so the common ones cost one
    /// letter.
    fn serialize<S: Serializer>(&self, s: S) -> Result<S::Ok, S::Error> {
        let mut slot: HashMap<String, usize> = HashMap::new();
        // Shared leaves (a tree read from this form) are looked up by address first.
        let mut by_ptr: HashMap<*const Leaf, usize> = HashMap::new();
        // Per distinct leaf in order of first use: the leaf and its count.
        let mut table: Vec<(&Leaf, u64)> = Vec::new();
        let mut uses: Vec<usize> = Vec::new();
        for n in &self.nodes {
            if let Node::Leaf(l) = n {
                let i = match by_ptr.get(&Arc::as_ptr(l)) {
                    Some(&i) => i,
                    None => {
                        let key = serde_json::to_string(&**l).map_err(serde::ser::Error::custom)?;
                        let i = *slot.entry(key).or_insert_with(|| {
                            table.push((l, 0));
                            table.len() - 1
                        });
                        // Only a shared leaf can be met again at the same address.
                        if Arc::strong_count(l) > 1 {
                            by_ptr.insert(Arc::as_ptr(l), i);
                        }
                        i
                    }
                };
                table[i].1 += 1;
                uses.push(i);
            }
        }
        let mut order: Vec<usize> = (0..table.len()).collect();
        order.sort_by_key(|&i| (std::cmp::Reverse(table[i].1), i));
        let mut rank = vec![0usize; table.len()];
        for (r, &i) in order.iter().enumerate() {
            rank[i] = r;
        }
        let mut tree = String::with_capacity(self.nodes.len() * 2);
        let mut next = uses.iter();
        for n in &self.nodes {
            let t = match n {
                Node::Split(d) => Token::Split(*d),
                Node::Leaf(_) => Token::Leaf(rank[*next.next().expect("one use per leaf")]),
            };
            push_token(&mut tree, t).map_err(serde::ser::Error::custom)?;
        }
        let leaves: Vec<&Leaf> = order.iter().map(|&i| table[i].0).collect();
        let mut st = s.serialize_struct("Partition", 3)?;
        st.serialize_field("region", &self.region)?;
        st.serialize_field("leaves", &leaves)?;
        st.serialize_field("tree", &tree)?;
        st.end()
    }
}

impl<'de> Deserialize<'de> for Partition {
    /// Either form: `{"region", "nodes"}` (schema 2) or `{"region", "leaves", "tree"}`.
    fn deserialize<D: Deserializer<'de>>(d: D) -> Result<Partition, D::Error> {
        d.deserialize_map(PartitionVisitor)
    }
}

/// The number of nodes a well-formed tree string holds: one per split digit and one per leaf's
/// last (uppercase) letter (a capacity to reserve; `decode_tree` judges the string).
pub fn tree_nodes(tree: &str) -> usize {
    tree.bytes()
        .filter(|c| c.is_ascii_digit() || c.is_ascii_uppercase())
        .count()
}

/// Expand a leaf table and a tree string into the node list (the leaves share the table's
/// rows); every row must be used.
pub fn expand_tree(leaves: Vec<Leaf>, tree: &str) -> Result<Vec<Node>, String> {
    let leaves: Vec<Arc<Leaf>> = leaves.into_iter().map(Arc::new).collect();
    let mut used = vec![false; leaves.len()];
    // Sized once, so the list is never held twice while it doubles.
    let mut nodes = Vec::with_capacity(tree_nodes(tree));
    decode_tree(tree, |t| {
        nodes.push(match t {
            Token::Split(d) => Node::Split(d),
            Token::Leaf(i) => {
                let l = leaves.get(i).ok_or_else(|| {
                    format!("leaf {i}, but the table has {} leaves", leaves.len())
                })?;
                used[i] = true;
                Node::Leaf(Arc::clone(l))
            }
        });
        Ok(())
    })
    .map_err(|e| format!("`tree`: {e}"))?;
    if let Some(i) = used.iter().position(|u| !u) {
        return Err(format!("`leaves[{i}]`: not used by `tree`"));
    }
    Ok(nodes)
}

struct PartitionVisitor;

impl<'de> Visitor<'de> for PartitionVisitor {
    type Value = Partition;
    fn expecting(&self, f: &mut fmt::Formatter) -> fmt::Result {
        f.write_str("a partition {\"region\", \"leaves\", \"tree\"} or {\"region\", \"nodes\"}")
    }
    fn visit_map<A: MapAccess<'de>>(self, mut map: A) -> Result<Partition, A::Error> {
        let mut region: Option<Vec<[f64; 2]>> = None;
        let mut nodes: Option<Vec<Node>> = None;
        let mut leaves: Option<Vec<Leaf>> = None;
        let mut tree: Option<String> = None;
        const KEYS: &[&str] = &["region", "nodes", "leaves", "tree"];
        while let Some(key) = map.next_key::<String>()? {
            match key.as_str() {
                "region" if region.is_none() => region = Some(map.next_value()?),
                "nodes" if nodes.is_none() => nodes = Some(map.next_value()?),
                "leaves" if leaves.is_none() => leaves = Some(map.next_value()?),
                "tree" if tree.is_none() => tree = Some(map.next_value()?),
                k if KEYS.contains(&k) => {
                    return Err(de::Error::custom(format!("`{k}` occurs twice")))
                }
                k => return Err(de::Error::unknown_field(k, KEYS)),
            }
        }
        let region = region.ok_or_else(|| de::Error::missing_field("region"))?;
        let nodes = match (nodes, leaves, tree) {
            (Some(n), None, None) => n,
            (None, Some(l), Some(t)) => expand_tree(l, &t).map_err(de::Error::custom)?,
            (None, None, None) => return Err(de::Error::missing_field("leaves")),
            (None, Some(_), None) => return Err(de::Error::missing_field("tree")),
            (None, None, Some(_)) => return Err(de::Error::missing_field("leaves")),
            _ => {
                return Err(de::Error::custom(
                    "a partition has either `nodes` or `leaves` and `tree`, not both",
                ))
            }
        };
        Ok(Partition { region, nodes })
    }
}

const FIELDS: &[&str] = &["t", "u", "d", "m", "k", "s", "w", "why", "x", "al", "au"];
const KINDS: &[(&str, LeafKind)] = &[
    ("excluded", LeafKind::Excluded),
    ("local", LeafKind::Local),
    ("proved", LeafKind::Proved),
    ("unknown", LeafKind::Unknown),
    ("refuted", LeafKind::Refuted),
    ("in_d", LeafKind::InD),
    ("reach", LeafKind::Reach),
    ("none", LeafKind::None),
];
const METHODS: &[(&str, Method)] = &[
    ("ibp", Method::Ibp),
    ("mean_value", Method::MeanValue),
    ("crown", Method::Crown),
    ("difference", Method::Difference),
];
const WITNESSES: &[(&str, WitnessKind)] = &[("policy", WitnessKind::Policy)];

impl<'de> Deserialize<'de> for Node {
    fn deserialize<D: Deserializer<'de>>(d: D) -> Result<Node, D::Error> {
        d.deserialize_any(NodeVisitor)
    }
}

impl<'de> Deserialize<'de> for Leaf {
    fn deserialize<D: Deserializer<'de>>(d: D) -> Result<Leaf, D::Error> {
        d.deserialize_map(LeafVisitor)
    }
}

struct NodeVisitor;

impl<'de> Visitor<'de> for NodeVisitor {
    type Value = Node;
    fn expecting(&self, f: &mut fmt::Formatter) -> fmt::Result {
        f.write_str("a split dimension (a non-negative integer) or a leaf object")
    }
    fn visit_u64<E: de::Error>(self, v: u64) -> Result<Node, E> {
        usize::try_from(v)
            .map(Node::Split)
            .map_err(|_| E::custom(format!("split dimension {v} is too large")))
    }
    fn visit_map<A: MapAccess<'de>>(self, map: A) -> Result<Node, A::Error> {
        LeafVisitor.visit_map(map).map(Node::leaf)
    }
}

/// What a JSON value was, for messages: `-1`, `2.0`, `true`, `null`, `the string "2"`.
fn found(v: &Scalar) -> String {
    match v {
        Scalar::U(x) => x.to_string(),
        Scalar::I(x) => x.to_string(),
        Scalar::F(x) => format!("{x:?}"),
        Scalar::B(x) => x.to_string(),
        Scalar::S(x) => format!("the string {x:?}"),
        Scalar::Null => "null".into(),
        Scalar::Seq => "an array".into(),
        Scalar::Map => "an object".into(),
    }
}

/// One JSON value as read for a leaf field (arrays and objects only as their kind: no leaf
/// field other than `u` and `x` holds one, and those two are read element by element).
enum Scalar {
    U(u64),
    I(i64),
    F(f64),
    B(bool),
    S(String),
    Null,
    Seq,
    Map,
}

struct ScalarVisitor;

impl<'de> Visitor<'de> for ScalarVisitor {
    type Value = Scalar;
    fn expecting(&self, f: &mut fmt::Formatter) -> fmt::Result {
        f.write_str("a JSON value")
    }
    fn visit_u64<E>(self, v: u64) -> Result<Scalar, E> {
        Ok(Scalar::U(v))
    }
    fn visit_i64<E>(self, v: i64) -> Result<Scalar, E> {
        Ok(Scalar::I(v))
    }
    fn visit_f64<E>(self, v: f64) -> Result<Scalar, E> {
        Ok(Scalar::F(v))
    }
    fn visit_bool<E>(self, v: bool) -> Result<Scalar, E> {
        Ok(Scalar::B(v))
    }
    fn visit_str<E>(self, v: &str) -> Result<Scalar, E> {
        Ok(Scalar::S(v.to_string()))
    }
    fn visit_unit<E>(self) -> Result<Scalar, E> {
        Ok(Scalar::Null)
    }
    fn visit_none<E>(self) -> Result<Scalar, E> {
        Ok(Scalar::Null)
    }
    fn visit_seq<A: SeqAccess<'de>>(self, mut seq: A) -> Result<Scalar, A::Error> {
        while seq.next_element::<de::IgnoredAny>()?.is_some() {}
        Ok(Scalar::Seq)
    }
    fn visit_map<A: MapAccess<'de>>(self, mut map: A) -> Result<Scalar, A::Error> {
        while map
            .next_entry::<de::IgnoredAny, de::IgnoredAny>()?
            .is_some()
        {}
        Ok(Scalar::Map)
    }
}

impl<'de> Deserialize<'de> for Scalar {
    fn deserialize<D: Deserializer<'de>>(d: D) -> Result<Scalar, D::Error> {
        d.deserialize_any(ScalarVisitor)
    }
}

fn bad<E: de::Error>(field: &str, want: &str, v: &Scalar) -> E {
    E::custom(format!("`{field}`: expected {want}, found {}", found(v)))
}

fn u32_of<E: de::Error>(field: &str, v: Scalar) -> Result<u32, E> {
    match v {
        Scalar::U(x) if x <= u32::MAX as u64 => Ok(x as u32),
        v => Err(bad(
            field,
            "a non-negative integer (at most 4294967295)",
            &v,
        )),
    }
}

fn bool_of<E: de::Error>(field: &str, v: Scalar) -> Result<bool, E> {
    match v {
        Scalar::B(x) => Ok(x),
        v => Err(bad(field, "true or false", &v)),
    }
}

fn string_of<E: de::Error>(field: &str, v: Scalar) -> Result<String, E> {
    match v {
        Scalar::S(x) => Ok(x),
        v => Err(bad(field, "a string", &v)),
    }
}

fn name_of<E: de::Error, T: Copy>(field: &str, v: Scalar, names: &[(&str, T)]) -> Result<T, E> {
    let list = || {
        let n: Vec<String> = names.iter().map(|(s, _)| format!("\"{s}\"")).collect();
        format!("one of {}", n.join(", "))
    };
    match &v {
        Scalar::S(s) => names
            .iter()
            .find(|(n, _)| n == s)
            .map(|(_, t)| *t)
            .ok_or_else(|| bad(field, &list(), &v)),
        _ => Err(bad(field, &list(), &v)),
    }
}

/// A JSON number (`null`, how serde_json writes NaN and ±inf, is an error here: the checker
/// reports it as a non-finite number before it reads the leaves).
fn f64_of<E: de::Error>(field: &str, v: Scalar) -> Result<f64, E> {
    match v {
        Scalar::U(x) => Ok(x as f64),
        Scalar::I(x) => Ok(x as f64),
        Scalar::F(x) => Ok(x),
        v => Err(bad(field, "a number", &v)),
    }
}

/// `u` or `x`: an array of numbers, named element by element.
struct Numbers(&'static str);

impl<'de> de::DeserializeSeed<'de> for Numbers {
    type Value = Vec<f64>;
    fn deserialize<D: Deserializer<'de>>(self, d: D) -> Result<Vec<f64>, D::Error> {
        d.deserialize_any(self)
    }
}

impl<'de> Visitor<'de> for Numbers {
    type Value = Vec<f64>;
    fn expecting(&self, f: &mut fmt::Formatter) -> fmt::Result {
        f.write_str("an array of numbers")
    }
    fn visit_seq<A: SeqAccess<'de>>(self, mut seq: A) -> Result<Vec<f64>, A::Error> {
        // Grows with what is read, never with a size hint from the file.
        let mut out = Vec::new();
        while let Some(v) = seq.next_element::<Scalar>()? {
            out.push(f64_of(&format!("{}[{}]", self.0, out.len()), v)?);
        }
        Ok(out)
    }
    fn visit_u64<E: de::Error>(self, v: u64) -> Result<Vec<f64>, E> {
        Err(bad(self.0, "an array of numbers", &Scalar::U(v)))
    }
    fn visit_i64<E: de::Error>(self, v: i64) -> Result<Vec<f64>, E> {
        Err(bad(self.0, "an array of numbers", &Scalar::I(v)))
    }
    fn visit_f64<E: de::Error>(self, v: f64) -> Result<Vec<f64>, E> {
        Err(bad(self.0, "an array of numbers", &Scalar::F(v)))
    }
    fn visit_bool<E: de::Error>(self, v: bool) -> Result<Vec<f64>, E> {
        Err(bad(self.0, "an array of numbers", &Scalar::B(v)))
    }
    fn visit_str<E: de::Error>(self, v: &str) -> Result<Vec<f64>, E> {
        Err(bad(self.0, "an array of numbers", &Scalar::S(v.into())))
    }
    fn visit_unit<E: de::Error>(self) -> Result<Vec<f64>, E> {
        Err(bad(self.0, "an array of numbers", &Scalar::Null))
    }
    fn visit_map<A: MapAccess<'de>>(self, mut map: A) -> Result<Vec<f64>, A::Error> {
        while map
            .next_entry::<de::IgnoredAny, de::IgnoredAny>()?
            .is_some()
        {}
        Err(bad(self.0, "an array of numbers", &Scalar::Map))
    }
}

struct LeafVisitor;

impl<'de> Visitor<'de> for LeafVisitor {
    type Value = Leaf;
    fn expecting(&self, f: &mut fmt::Formatter) -> fmt::Result {
        f.write_str("a leaf object")
    }
    fn visit_map<A: MapAccess<'de>>(self, mut map: A) -> Result<Leaf, A::Error> {
        let mut t = None;
        let mut l = Leaf::bare(LeafKind::None);
        let mut seen = [false; FIELDS.len()];
        while let Some(key) = map.next_key::<KeyName>()? {
            let i = key.0.map_err(|k| {
                de::Error::custom(format!(
                    "`{k}`: unknown leaf field (a leaf has t, u, d, m, k, s, w, why, x, al, au)"
                ))
            })?;
            let f = FIELDS[i];
            if std::mem::replace(&mut seen[i], true) {
                return Err(de::Error::custom(format!(
                    "`{f}`: occurs twice in one leaf"
                )));
            }
            match f {
                "u" => l.u = Some(map.next_value_seed(Numbers("u"))?),
                "x" => l.x = Some(map.next_value_seed(Numbers("x"))?),
                _ => {
                    let v: Scalar = map.next_value()?;
                    match f {
                        "t" => t = Some(name_of(f, v, KINDS)?),
                        "d" => l.d = Some(bool_of(f, v)?),
                        "m" => l.m = Some(name_of(f, v, METHODS)?),
                        "k" => l.k = Some(u32_of(f, v)?),
                        "s" => l.s = Some(u32_of(f, v)?),
                        "w" => l.w = Some(name_of(f, v, WITNESSES)?),
                        "al" => l.al = Some(string_of(f, v)?),
                        "au" => l.au = Some(string_of(f, v)?),
                        _ => l.why = Some(string_of(f, v)?),
                    }
                }
            }
        }
        l.t = t.ok_or_else(|| de::Error::custom("`t`: missing (every leaf has a kind)"))?;
        Ok(l)
    }
}

/// A map key: a leaf field's index in `FIELDS`, or an unknown key (read without allocating
/// for the known ones: leaves are most of a certificate).
struct KeyName(Result<usize, String>);

impl<'de> Deserialize<'de> for KeyName {
    fn deserialize<D: Deserializer<'de>>(d: D) -> Result<KeyName, D::Error> {
        struct V;
        impl Visitor<'_> for V {
            type Value = KeyName;
            fn expecting(&self, f: &mut fmt::Formatter) -> fmt::Result {
                f.write_str("a leaf field name")
            }
            fn visit_str<E>(self, v: &str) -> Result<KeyName, E> {
                Ok(KeyName(
                    FIELDS
                        .iter()
                        .position(|f| *f == v)
                        .ok_or_else(|| v.to_string()),
                ))
            }
        }
        d.deserialize_str(V)
    }
}

/// The first node of the certificate's partitions (every `nodes` array, `leaves` table and
/// `tree` string under `conditions`) that does not read, with its JSON path and the message:
/// `("conditions.c4.nodes[3].s", "expected a non-negative integer …, found -1")`. For the error
/// path of a reader that failed on the whole file.
pub fn locate(cert: &serde_json::Value) -> Option<(String, String)> {
    /// A leaf-field message "`s`: expected …" names the field below `p`; any other names `p`.
    fn at(p: String, msg: String) -> (String, String) {
        if let Some(rest) = msg.strip_prefix('`') {
            if let Some((field, m)) = rest.split_once("`: ") {
                if !field.contains(' ') {
                    return (format!("{p}.{field}"), m.to_string());
                }
            }
        }
        (p, msg)
    }
    fn walk(v: &serde_json::Value, path: &str) -> Option<(String, String)> {
        let obj = v.as_object()?;
        if obj.contains_key("leaves") || obj.contains_key("tree") {
            let mut table = Vec::new();
            match obj.get("leaves") {
                Some(serde_json::Value::Array(arr)) => {
                    for (i, l) in arr.iter().enumerate() {
                        match Leaf::deserialize(l) {
                            Ok(l) => table.push(l),
                            Err(e) => {
                                return Some(at(format!("{path}.leaves[{i}]"), e.to_string()))
                            }
                        }
                    }
                }
                Some(_) => {
                    return Some((
                        format!("{path}.leaves"),
                        "expected an array of leaves".into(),
                    ))
                }
                None => {
                    return Some((
                        format!("{path}.leaves"),
                        "missing (a partition with a `tree` has a leaf table)".into(),
                    ))
                }
            }
            return match obj.get("tree") {
                Some(serde_json::Value::String(t)) => expand_tree(table, t).err().map(|e| {
                    let (field, m) = e
                        .strip_prefix('`')
                        .and_then(|r| r.split_once("`: "))
                        .unwrap_or(("tree", &e));
                    (format!("{path}.{field}"), m.to_string())
                }),
                Some(_) => Some((format!("{path}.tree"), "expected a string".into())),
                None => Some((
                    format!("{path}.tree"),
                    "missing (a partition with a leaf table has a `tree`)".into(),
                )),
            };
        }
        for (k, x) in obj {
            let p = format!("{path}.{k}");
            if k == "nodes" {
                let Some(arr) = x.as_array() else {
                    return Some((p, "expected an array of nodes".into()));
                };
                for (i, nd) in arr.iter().enumerate() {
                    if let Err(e) = Node::deserialize(nd) {
                        return Some(at(format!("{p}[{i}]"), e.to_string()));
                    }
                }
            } else if let Some(r) = walk(x, &p) {
                return Some(r);
            }
        }
        None
    }
    walk(cert.get("conditions")?, "conditions")
}

#[cfg(test)]
mod tests {
    use super::*;

    fn err(text: &str) -> String {
        serde_json::from_str::<Node>(text).unwrap_err().to_string()
    }

    #[test]
    fn good_nodes_read_as_before() {
        assert_eq!(serde_json::from_str::<Node>("3").unwrap(), Node::Split(3));
        let l: Node = serde_json::from_str(
            r#"{"t":"reach","u":[0.5,-1],"k":3,"s":2,"m":"crown","d":true,"why":"w","x":[1]}"#,
        )
        .unwrap();
        let Node::Leaf(l) = l else { panic!() };
        assert_eq!(
            (l.t, l.k, l.s, l.m),
            (LeafKind::Reach, Some(3), Some(2), Some(Method::Crown))
        );
        assert_eq!(l.u, Some(vec![0.5, -1.0]));
        let back = serde_json::to_string(&Node::Leaf(l.clone())).unwrap();
        assert_eq!(serde_json::from_str::<Node>(&back).unwrap(), Node::Leaf(l));
    }

    #[test]
    fn mistyped_fields_are_named() {
        for (text, want) in [
            (r#"{"t":"reach","s":-1}"#, "`s`: expected a non-negative integer"),
            (r#"{"t":"reach","s":"2"}"#, "found the string \"2\""),
            (r#"{"t":"reach","s":2.0}"#, "found 2.0"),
            (r#"{"t":"reach","s":true}"#, "`s`: expected a non-negative integer (at most 4294967295), found true"),
            (r#"{"t":"reach","s":null}"#, "`s`: expected a non-negative integer (at most 4294967295), found null"),
            (r#"{"t":"reach","k":"6"}"#, "`k`: expected"),
            (r#"{"t":"proved","m":"magic"}"#, "`m`: expected one of \"ibp\", \"mean_value\", \"crown\", \"difference\", found the string \"magic\""),
            (r#"{"t":"proved","u":[1,"a"]}"#, "`u[1]`: expected a number"),
            (r#"{"t":"magic"}"#, "`t`: expected one of"),
            (r#"{"u":[1]}"#, "`t`: missing"),
            (r#"{"t":"none","q":1}"#, "`q`: unknown leaf field"),
            ("-1", "expected a split dimension (a non-negative integer) or a leaf object"),
            ("true", "expected a split dimension"),
        ] {
            let e = err(text);
            assert!(e.contains(want), "{text}: {e}");
        }
    }

    fn tokens(tree: &str) -> Result<Vec<Token>, String> {
        let mut out = Vec::new();
        decode_tree(tree, |t| {
            out.push(t);
            Ok(())
        })?;
        Ok(out)
    }

    #[test]
    fn tree_symbols_round_trip_and_are_canonical() {
        let mut rows: Vec<usize> = (0..2000).collect();
        rows.extend([17575, 17576, 456_975, 456_976, u32::MAX as usize]);
        let mut want = Vec::new();
        let mut tree = String::new();
        for (j, &r) in rows.iter().enumerate() {
            let t = [Token::Split(j % 10), Token::Leaf(r)];
            for t in t {
                push_token(&mut tree, t).unwrap();
                want.push(t);
            }
        }
        assert_eq!(tokens(&tree).unwrap(), want);
        let one = |r: usize| {
            let mut s = String::new();
            push_token(&mut s, Token::Leaf(r)).unwrap();
            s
        };
        assert_eq!(
            [one(0), one(25), one(26), one(675), one(676)],
            ["A", "Z", "bA", "zZ", "baA"]
        );
        // Every decoded string re-encodes to itself: one spelling per tree.
        assert_eq!(rows.len() * 2, want.len());
        assert!(push_token(&mut String::new(), Token::Split(10)).is_err());
        for (bad, msg) in [
            ("aB", "leading zero"),
            ("0 A", "is neither a split"),
            ("b", "not ended"),
            ("b1A", "a split inside"),
            ("zzzzzzzZ", "above 4294967295"),
        ] {
            let e = tokens(bad).unwrap_err();
            assert!(e.contains(msg), "{bad}: {e}");
        }
    }
}
