//! Version pinning: this checker's own version, the certificate schema versions it knows, and the
//! order of semantic versions (hand-written, so the checker keeps its three dependencies). A
//! certificate written by a newer tool than the checker draws a warning (it may use what this
//! checker does not know of, yet still reads as schema 2); a schema version the checker does not
//! know is refused as unreadable (exit 2), naming both versions.

use crate::schema::{CERT_SCHEMA_VERSION, READ_CERT_SCHEMAS};
use std::cmp::Ordering;

/// The checker's version (the workspace's: the tool and its checker are released together).
pub const CHECKER_VERSION: &str = env!("CARGO_PKG_VERSION");

/// Certificate schema versions this checker knows: it verifies `READ_CERT_SCHEMAS` (2 and 3), and
/// refuses version 1 (written before C5) as a rejection with the command to re-certify.
pub const KNOWN_CERT_SCHEMAS: [u32; 3] = [1, READ_CERT_SCHEMAS[0], READ_CERT_SCHEMAS[1]];

/// "2 and 3": the versions this checker verifies, for messages.
pub fn read_versions() -> String {
    let v: Vec<String> = READ_CERT_SCHEMAS.iter().map(|v| v.to_string()).collect();
    v.join(" and ")
}

/// One pre-release identifier (semver 2.0.0 §9): numeric ones order numerically and below
/// alphanumeric ones.
#[derive(Clone, Debug, PartialEq, Eq, PartialOrd, Ord)]
enum Ident {
    Num(u64),
    Alnum(String),
}

/// A semantic version `MAJOR.MINOR.PATCH[-PRE][+BUILD]`; build metadata does not take part in
/// the order (§10), so it is dropped.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct SemVer {
    core: [u64; 3],
    pre: Vec<Ident>,
}

impl SemVer {
    /// Parse a version; `None` when it is not of the form `N.N.N[-pre][+build]`.
    pub fn parse(s: &str) -> Option<SemVer> {
        let s = s.trim();
        let s = s.split_once('+').map_or(s, |(v, _)| v);
        let (core, pre) = match s.split_once('-') {
            Some((c, p)) => (c, Some(p)),
            None => (s, None),
        };
        let mut parts = core.split('.');
        let mut nums = [0u64; 3];
        for n in &mut nums {
            *n = number(parts.next()?)?;
        }
        if parts.next().is_some() {
            return None;
        }
        let pre = match pre {
            None => vec![],
            Some(p) => p
                .split('.')
                .map(|id| {
                    if id.is_empty() || !id.chars().all(|c| c.is_ascii_alphanumeric() || c == '-') {
                        None
                    } else if id.chars().all(|c| c.is_ascii_digit()) {
                        number(id).map(Ident::Num)
                    } else {
                        Some(Ident::Alnum(id.to_string()))
                    }
                })
                .collect::<Option<Vec<_>>>()?,
        };
        Some(SemVer { core: nums, pre })
    }
}

/// A numeric field: digits only, no leading zero (except `0` itself), fits in u64.
fn number(s: &str) -> Option<u64> {
    if s.is_empty() || !s.chars().all(|c| c.is_ascii_digit()) || (s.len() > 1 && s.starts_with('0'))
    {
        return None;
    }
    s.parse().ok()
}

impl Ord for SemVer {
    /// Precedence (semver 2.0.0 §11): the core numerically, then a version with a pre-release
    /// below the same version without one, then the pre-release identifiers left to right (a
    /// shorter list below a longer one that it starts).
    fn cmp(&self, other: &Self) -> Ordering {
        self.core
            .cmp(&other.core)
            .then_with(|| match (self.pre.is_empty(), other.pre.is_empty()) {
                (true, true) => Ordering::Equal,
                (true, false) => Ordering::Greater,
                (false, true) => Ordering::Less,
                (false, false) => self.pre.cmp(&other.pre),
            })
    }
}

impl PartialOrd for SemVer {
    fn partial_cmp(&self, other: &Self) -> Option<Ordering> {
        Some(self.cmp(other))
    }
}

/// The warning for a certificate whose `tool_version` is newer than this checker (or not a
/// version at all); `None` when the checker is at least as new.
pub fn newer_tool_warning(tool_version: &str) -> Option<String> {
    let mine = SemVer::parse(CHECKER_VERSION)?;
    match SemVer::parse(tool_version) {
        None => Some(format!(
            "the certificate's tool_version \"{tool_version}\" is not a semantic version; this \
             checker is dosverify-check {CHECKER_VERSION}"
        )),
        Some(theirs) if theirs > mine => Some(format!(
            "the certificate was written by dosverify {tool_version}, newer than this checker \
             (dosverify-check {CHECKER_VERSION}); it reads as schema_version \
             {CERT_SCHEMA_VERSION}, but use dosverify-check {tool_version} or later to check \
             what the newer tool claims"
        )),
        Some(_) => None,
    }
}

/// The refusal (exit 2) of a certificate schema version this checker does not know, naming both
/// versions and the tool that wrote it; `None` for a known version.
pub fn unknown_schema(version: u64, tool_version: Option<&str>) -> Option<String> {
    if KNOWN_CERT_SCHEMAS.iter().any(|&k| u64::from(k) == version) {
        return None;
    }
    let by = tool_version.map_or(String::new(), |t| format!(", written by dosverify {t}"));
    let hint = if version > u64::from(CERT_SCHEMA_VERSION) {
        "; check it with the dosverify-check of the dosverify that wrote it"
    } else {
        ""
    };
    Some(format!(
        "certificate schema_version {version} is unknown to this checker{by}: dosverify-check \
         {CHECKER_VERSION} reads schema_version {}{hint}",
        read_versions()
    ))
}

/// What `--version` says about the checker: its version and the schema it reads.
pub fn describe() -> String {
    format!(
        "dosverify-check {CHECKER_VERSION} (reads certificate schema_version {}; refuses 1 with \
         the command to re-certify)",
        read_versions()
    )
}

#[cfg(test)]
mod tests {
    use super::*;

    fn v(s: &str) -> SemVer {
        SemVer::parse(s).unwrap_or_else(|| panic!("{s} parses"))
    }

    #[test]
    fn precedence_follows_semver() {
        // The chain of semver 2.0.0 §11's example, then the numeric core.
        let chain = [
            "1.0.0-alpha",
            "1.0.0-alpha.1",
            "1.0.0-alpha.beta",
            "1.0.0-beta",
            "1.0.0-beta.2",
            "1.0.0-beta.11",
            "1.0.0-rc.1",
            "1.0.0",
            "1.0.1",
            "1.1.0",
            "1.10.0",
            "2.0.0",
        ];
        for w in chain.windows(2) {
            assert!(v(w[0]) < v(w[1]), "{} < {}", w[0], w[1]);
        }
        assert_eq!(v("1.2.3+build.5").cmp(&v("1.2.3")), Ordering::Equal);
        assert!(v("0.10.0") > v("0.9.99"));
    }

    #[test]
    fn malformed_versions_do_not_parse() {
        for s in [
            "",
            "1",
            "1.2",
            "1.2.3.4",
            "01.2.3",
            "1.x.3",
            "1.2.3-",
            "1.2.3-a..b",
            "-1.2.3",
        ] {
            assert!(SemVer::parse(s).is_none(), "{s:?}");
        }
    }

    #[test]
    fn newer_tools_warn_and_older_do_not() {
        assert!(newer_tool_warning(CHECKER_VERSION).is_none());
        assert!(newer_tool_warning("0.0.1").is_none());
        let w = newer_tool_warning("999.0.0").expect("a warning");
        assert!(w.contains("999.0.0") && w.contains(CHECKER_VERSION), "{w}");
        assert!(newer_tool_warning("nightly").is_some());
    }

    #[test]
    fn unknown_schemas_name_both_versions() {
        assert!(unknown_schema(1, None).is_none());
        assert!(unknown_schema(u64::from(CERT_SCHEMA_VERSION), None).is_none());
        assert!(unknown_schema(2, None).is_none());
        let m = unknown_schema(4, Some("0.9.0")).expect("refused");
        assert!(m.contains("schema_version 4") && m.contains("reads schema_version 2 and 3"));
        assert!(m.contains("0.9.0") && m.contains(CHECKER_VERSION), "{m}");
        assert!(unknown_schema(0, None).is_some());
    }
}
