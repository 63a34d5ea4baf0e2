//! The strict reader of partition nodes (`Node`, `Leaf` of `crate::schema`): a node is a split
//! dimension (a non-negative integer) or a leaf object, and every leaf field is read with its own
//! type check. Guarantees: a mistyped field is an error of the form "`FIELD`: expected WHAT,
//! found VALUE" (so [`locate`] can name its JSON path, e.g. `conditions.c4.nodes[3].s`), never
//! serde's "data did not match any variant of untagged enum Node"; a JSON `null` for a field is
//! an error (absent is the only way to omit one); unknown and repeated keys are errors. Accepted
//! files read exactly as with the derived reader they replace.

use crate::schema::{Leaf, LeafKind, Method, Node, WitnessKind};
use serde::de::{self, Deserializer, MapAccess, SeqAccess, Visitor};
use serde::Deserialize;
use std::fmt;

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
        LeafVisitor.visit_map(map).map(Node::Leaf)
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

/// The first node of the certificate's partitions (every `nodes` array under `conditions`)
/// that does not read, with its JSON path and the message: `("conditions.c4.nodes[3].s",
/// "expected a non-negative integer …, found -1")`. For the error path of a reader that failed
/// on the whole file.
pub fn locate(cert: &serde_json::Value) -> Option<(String, String)> {
    fn walk(v: &serde_json::Value, path: &str) -> Option<(String, String)> {
        let obj = v.as_object()?;
        for (k, x) in obj {
            let p = format!("{path}.{k}");
            if k == "nodes" {
                let Some(arr) = x.as_array() else {
                    return Some((p, "expected an array of nodes".into()));
                };
                for (i, nd) in arr.iter().enumerate() {
                    if let Err(e) = Node::deserialize(nd) {
                        let msg = e.to_string();
                        // "`s`: expected …" names a leaf field; anything else is the node's.
                        if let Some(rest) = msg.strip_prefix('`') {
                            if let Some((field, m)) = rest.split_once("`: ") {
                                return Some((format!("{p}[{i}].{field}"), m.to_string()));
                            }
                        }
                        return Some((format!("{p}[{i}]"), msg));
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
            (r#"{"t":"proved","m":"magic"}"#, "`m`: expected one of \"ibp\", \"mean_value\", \"crown\", found the string \"magic\""),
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
}
