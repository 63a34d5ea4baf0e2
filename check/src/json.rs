//! Strict JSON reading for every file the tool and the checker read: a key that occurs twice in
//! one object is an error naming its JSON path and the key (plain serde_json keeps the last one,
//! so `{"omega2": 2.5, …, "omega2": 0.70}` would silently mean 0.70; a certificate must mean one
//! thing). Guarantee: [`from_str_strict`] returns what `serde_json::from_str` returns, except
//! that it fails on duplicate keys anywhere in the document. The scan is bounded by serde_json's
//! recursion limit (128 levels), so no input can overflow the stack.

use serde::de::{self, DeserializeOwned, DeserializeSeed, MapAccess, SeqAccess, Visitor};
use std::collections::HashSet;
use std::fmt::{self, Write};

/// Why a JSON text was not read.
#[derive(Debug)]
pub enum JsonError {
    /// The same key twice in one object.
    DuplicateKey {
        /// JSON path of the duplicated member, e.g. `theorem.omega2` or
        /// `model.system.dynamics` (array elements as `[i]`).
        path: String,
        /// The key itself.
        key: String,
        /// 1-based position just after the second occurrence of the key.
        line: usize,
        column: usize,
    },
    /// Not JSON, or JSON that does not fit the target type (serde_json's message, which names
    /// an unknown or missing field, with line and column).
    Serde(serde_json::Error),
}

impl JsonError {
    /// JSON path of the offending member (empty when serde_json does not say).
    pub fn path(&self) -> &str {
        match self {
            JsonError::DuplicateKey { path, .. } => path,
            JsonError::Serde(_) => "",
        }
    }
    /// The duplicated key, if that is the error.
    pub fn key(&self) -> Option<&str> {
        match self {
            JsonError::DuplicateKey { key, .. } => Some(key),
            JsonError::Serde(_) => None,
        }
    }
}

impl fmt::Display for JsonError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            JsonError::DuplicateKey {
                path,
                key,
                line,
                column,
            } => write!(
                f,
                "duplicate key `{key}` at `{path}` (line {line}, column {column}): a key may \
                 occur only once per object"
            ),
            JsonError::Serde(e) => write!(f, "{e}"),
        }
    }
}

impl std::error::Error for JsonError {}

/// Parse `text` as `T`, rejecting duplicate keys anywhere (then deserializing as usual, so
/// unknown and missing fields are errors exactly as with `serde_json::from_str`).
pub fn from_str_strict<T: DeserializeOwned>(text: &str) -> Result<T, JsonError> {
    check_unique_keys(text)?;
    serde_json::from_str(text).map_err(JsonError::Serde)
}

/// Scan `text` once and fail on the first key that occurs twice in one object.
pub fn check_unique_keys(text: &str) -> Result<(), JsonError> {
    let mut found = None;
    let mut path = String::new();
    let mut de = serde_json::Deserializer::from_str(text);
    let res = Scan {
        path: &mut path,
        found: &mut found,
    }
    .deserialize(&mut de)
    .and_then(|()| de.end());
    match (res, found) {
        (Ok(()), _) => Ok(()),
        (Err(e), Some((path, key))) => Err(JsonError::DuplicateKey {
            path,
            key,
            line: e.line(),
            column: e.column(),
        }),
        (Err(e), None) => Err(JsonError::Serde(e)),
    }
}

/// The scanning visitor: accepts any JSON value, tracks the path of the value being read and
/// records the first duplicate key (path, key) before failing.
struct Scan<'a> {
    path: &'a mut String,
    found: &'a mut Option<(String, String)>,
}

impl<'de> DeserializeSeed<'de> for Scan<'_> {
    type Value = ();
    fn deserialize<D: de::Deserializer<'de>>(self, d: D) -> Result<(), D::Error> {
        d.deserialize_any(self)
    }
}

impl<'de> Visitor<'de> for Scan<'_> {
    type Value = ();

    fn expecting(&self, f: &mut fmt::Formatter) -> fmt::Result {
        f.write_str("any JSON value")
    }
    fn visit_bool<E>(self, _: bool) -> Result<(), E> {
        Ok(())
    }
    fn visit_i64<E>(self, _: i64) -> Result<(), E> {
        Ok(())
    }
    fn visit_u64<E>(self, _: u64) -> Result<(), E> {
        Ok(())
    }
    fn visit_f64<E>(self, _: f64) -> Result<(), E> {
        Ok(())
    }
    fn visit_str<E>(self, _: &str) -> Result<(), E> {
        Ok(())
    }
    fn visit_unit<E>(self) -> Result<(), E> {
        Ok(())
    }
    fn visit_none<E>(self) -> Result<(), E> {
        Ok(())
    }

    fn visit_seq<A: SeqAccess<'de>>(self, mut seq: A) -> Result<(), A::Error> {
        let base = self.path.len();
        let mut i = 0usize;
        loop {
            self.path.truncate(base);
            let _ = write!(self.path, "[{i}]");
            let seed = Scan {
                path: &mut *self.path,
                found: &mut *self.found,
            };
            if seq.next_element_seed(seed)?.is_none() {
                break;
            }
            i += 1;
        }
        self.path.truncate(base);
        Ok(())
    }

    fn visit_map<A: MapAccess<'de>>(self, mut map: A) -> Result<(), A::Error> {
        let base = self.path.len();
        let mut seen = HashSet::new();
        while let Some(key) = map.next_key::<String>()? {
            self.path.truncate(base);
            if base > 0 {
                self.path.push('.');
            }
            self.path.push_str(&key);
            if seen.contains(&key) {
                *self.found = Some((self.path.clone(), key.clone()));
                return Err(de::Error::custom(format_args!("duplicate key `{key}`")));
            }
            map.next_value_seed(Scan {
                path: &mut *self.path,
                found: &mut *self.found,
            })?;
            seen.insert(key);
        }
        self.path.truncate(base);
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use serde_json::Value;

    fn dup(text: &str) -> (String, String) {
        match from_str_strict::<Value>(text) {
            Err(JsonError::DuplicateKey { path, key, .. }) => (path, key),
            other => panic!("{text}: expected a duplicate key, got {other:?}"),
        }
    }

    #[test]
    fn duplicates_are_named_by_path_and_key() {
        assert_eq!(
            dup(r#"{"theorem": {"omega2": 2.5, "c1": 1, "omega2": 0.7}}"#),
            ("theorem.omega2".into(), "omega2".into())
        );
        assert_eq!(
            dup(r#"{"summary": {"conditions": {"c1": {}, "c1": {}}}}"#),
            ("summary.conditions.c1".into(), "c1".into())
        );
        assert_eq!(
            dup(r#"{"a": [1, {"b": [{"x": 1}, {"x": 2, "x": 3}]}]}"#),
            ("a[1].b[1].x".into(), "x".into())
        );
        assert_eq!(dup(r#"{"k": 1, "k": 1}"#), ("k".into(), "k".into()));
        // Escapes are decoded before comparing: "\u0061" is "a".
        assert_eq!(dup(r#"{"a": 1, "\u0061": 2}"#), ("a".into(), "a".into()));
        let e = from_str_strict::<Value>("{\n  \"k\": 1,\n  \"k\": 2\n}").unwrap_err();
        let msg = e.to_string();
        assert!(msg.contains("`k`") && msg.contains("line 3"), "{msg}");
        assert_eq!((e.path(), e.key()), ("k", Some("k")));
    }

    #[test]
    fn everything_else_reads_as_with_serde_json() {
        for text in [
            r#"{"a": 1, "b": {"a": 2}, "c": [{"a": 3}, {"a": 4}]}"#,
            "[]",
            "{}",
            "null",
            r#"[1.5, -2, "s", true, null, {"x": [[]]}]"#,
        ] {
            let got: Value = from_str_strict(text).unwrap();
            assert_eq!(got, serde_json::from_str::<Value>(text).unwrap());
        }
        for bad in ["{", "[1,]", "{\"a\": 1} x", "", "1e400"] {
            assert!(matches!(
                from_str_strict::<Value>(bad),
                Err(JsonError::Serde(_))
            ));
        }
        // Deep nesting stops at serde_json's recursion limit, with an error, not a crash.
        let deep = "[".repeat(100_000) + &"]".repeat(100_000);
        let e = from_str_strict::<Value>(&deep).unwrap_err();
        assert!(e.to_string().contains("recursion limit"), "{e}");
    }
}
