//! Renderings of a comparison: text for a terminal (a screen or two: the largest boxes only,
//! totals complete), Markdown for a CI job summary or review comment, JUnit XML (one test case
//! per condition and one per gate, plus the checker), JSON; and the JUnit XML of
//! `dosverify check --junit` (one test case per verified step or condition, the failure as a
//! failed test case). XML is written by hand: `xml_escape` escapes the five markup characters and
//! replaces the characters XML 1.0 forbids, so any message yields well-formed XML.

use super::{Comparison, ConditionRow, Gate, RegionBox, Row, StatusChange};
use std::fmt::Write;

/// A number for people: up to 6 significant digits, scientific notation when very small or
/// large.
pub fn num(x: f64) -> String {
    if x == 0.0 {
        return "0".into();
    }
    let a = x.abs();
    if (1e-3..1e6).contains(&a) {
        let s = format!("{:.*}", (5 - a.log10().floor() as i32).max(0) as usize, x);
        if s.contains('.') {
            s.trim_end_matches('0').trim_end_matches('.').to_string()
        } else {
            s
        }
    } else {
        format!("{x:.5e}")
    }
}

fn change(r: &Row) -> String {
    match (r.old, r.new) {
        (Some(a), Some(b)) if a.to_bits() == b.to_bits() => "=".into(),
        (Some(a), Some(b)) => {
            let d = b - a;
            let sign = if d < 0.0 { "-" } else { "+" };
            if a != 0.0 {
                format!("{sign}{} ({:+.3}%)", num(d.abs()), 100.0 * d / a.abs())
            } else {
                format!("{sign}{}", num(d.abs()))
            }
        }
        (None, Some(_)) => "added".into(),
        (Some(_), None) => "removed".into(),
        (None, None) => "".into(),
    }
}

fn opt(x: Option<f64>) -> String {
    x.map_or("-".into(), num)
}

fn fmt_box(b: &RegionBox) -> String {
    b.lo.iter()
        .zip(&b.hi)
        .map(|(l, h)| format!("[{l:.5}, {h:.5}]"))
        .collect::<Vec<_>>()
        .join(" × ")
}

fn pct(x: f64) -> String {
    format!("{:.4}%", 100.0 * x)
}

fn cond_cell(c: &Option<crate::schema::ConditionSummary>) -> String {
    match c {
        None => "-".into(),
        Some(s) => format!(
            "{} ({} leaves: {} proved, {} excluded, {} unknown, {} refuted)",
            s.status,
            ConditionRow::leaves(s),
            s.proved,
            s.excluded,
            s.unknown,
            s.refuted
        ),
    }
}

fn change_word(c: StatusChange) -> &'static str {
    match c {
        StatusChange::Same => "same",
        StatusChange::Better => "better",
        StatusChange::Worse => "WORSE",
        StatusChange::Added => "added",
        StatusChange::Removed => "MISSING in NEW",
    }
}

fn short(h: &str) -> &str {
    &h[..h.len().min(12)]
}

fn verdict_line(c: &Comparison) -> String {
    let tripped = c.gates.iter().filter(|g| !g.passed).count();
    let rejected = c.check.as_ref().is_some_and(|k| !k.accepted);
    if c.passed {
        format!(
            "PASS ({} gate{} passed{})",
            c.gates.len(),
            if c.gates.len() == 1 { "" } else { "s" },
            match &c.check {
                Some(k) if k.ran => ", NEW ACCEPTED by the checker",
                Some(_) => ", NEW checked before (--checked)",
                None => "",
            }
        )
    } else {
        let mut why = Vec::new();
        if rejected {
            why.push("NEW REJECTED by the checker".to_string());
        }
        if tripped > 0 {
            why.push(format!(
                "{tripped} gate{} tripped",
                if tripped == 1 { "" } else { "s" }
            ));
        }
        format!("FAIL ({})", why.join(", "))
    }
}

/// The terminal report.
pub fn text(c: &Comparison) -> String {
    let mut s = String::new();
    let side = |role: &str, i: &super::SideInfo| {
        format!(
            "{role}  {}  (schema {}, dosverify {}, system {}, model {}…)\n",
            i.file,
            i.schema_version,
            i.tool_version,
            i.system,
            short(&i.model_sha256)
        )
    };
    s.push_str(&side("OLD", &c.old));
    s.push_str(&side("NEW", &c.new));
    let id = &c.identity;
    if c.identical {
        s.push_str("no differences: the certificates are identical\n");
    } else if c.differences() == 0 {
        s.push_str("no differences in identity, numbers, conditions or regions\n");
    }
    let _ = writeln!(
        s,
        "model     {}{}",
        if id.same_model {
            "same (SHA-256 equal)".to_string()
        } else {
            "different SHA-256".to_string()
        },
        if id.model_changes.is_empty() {
            String::new()
        } else {
            format!("; changed: {}", id.model_changes.join(", "))
        }
    );
    if id.system_changes.is_empty() {
        s.push_str("system    same system file\n");
    } else {
        let _ = writeln!(
            s,
            "system    {} ({} field{} of the system file changed):",
            if id.same_system {
                "same system, other settings"
            } else {
                "DIFFERENT system"
            },
            id.system_changes.len(),
            if id.system_changes.len() == 1 {
                ""
            } else {
                "s"
            }
        );
        for f in id.system_changes.iter().take(12) {
            let _ = writeln!(
                s,
                "  {}: {} → {}",
                f.path,
                f.old.as_deref().unwrap_or("(absent)"),
                f.new.as_deref().unwrap_or("(absent)")
            );
        }
        if id.system_changes.len() > 12 {
            let _ = writeln!(s, "  … {} more (--json)", id.system_changes.len() - 12);
        }
    }
    for n in &c.notes {
        let _ = writeln!(s, "note      {n}");
    }
    let table = |s: &mut String, title: &str, rows: &[Row]| {
        let _ = writeln!(s, "{title:<28}{:>14}  {:>14}  change", "OLD", "NEW");
        for r in rows {
            let _ = writeln!(
                s,
                "  {:<26}{:>14}  {:>14}  {}",
                r.name,
                opt(r.old),
                opt(r.new),
                change(r)
            );
        }
    };
    table(&mut s, "theorem", &c.theorem);
    table(&mut s, "volumes (fraction of X)", &c.volumes);
    s.push_str("conditions\n");
    for r in &c.conditions {
        let _ = writeln!(
            s,
            "  {:<3} {:<9} {:>8} → {:<9} {:>8} leaves  (status {})",
            r.name,
            r.old.as_ref().map_or("-", |x| x.status.as_str()),
            r.old.as_ref().map_or(0, ConditionRow::leaves),
            r.new.as_ref().map_or("-", |x| x.status.as_str()),
            r.new.as_ref().map_or(0, ConditionRow::leaves),
            change_word(r.change)
        );
    }
    match (&c.regions, &c.regions_skipped) {
        (Some(r), _) => {
            let _ = writeln!(
                s,
                "regions   certified set as boxes (OLD: {}, NEW: {}; E_c2 outside the leaves not drawn)",
                c.old.certified_set, c.new.certified_set
            );
            let _ = writeln!(
                s,
                "  OLD {} of X, NEW {}, both {}; overlay of {} cells in {:.2} s",
                pct(r.old_volume_fraction),
                pct(r.new_volume_fraction),
                pct(r.common_volume_fraction),
                r.cells,
                r.seconds
            );
            for (what, l) in [
                ("lost (certified in OLD, not in NEW)", &r.lost),
                ("gained (certified in NEW, not in OLD)", &r.gained),
            ] {
                let _ = writeln!(
                    s,
                    "  {what}: {} of X in {} box{}{}",
                    pct(l.volume_fraction),
                    l.count,
                    if l.count == 1 { "" } else { "es" },
                    if l.largest.is_empty() {
                        ""
                    } else {
                        "; largest:"
                    }
                );
                for b in &l.largest {
                    let _ = writeln!(s, "    {}  {}", fmt_box(b), pct(b.volume_fraction));
                }
                if l.count > l.largest.len() {
                    let _ = writeln!(
                        s,
                        "    … {} more (--top N lists more)",
                        l.count - l.largest.len()
                    );
                }
            }
        }
        (None, Some(why)) => {
            let _ = writeln!(s, "regions   {why}");
        }
        (None, None) => {}
    }
    if let Some(k) = &c.check {
        let _ = writeln!(
            s,
            "checker   {}",
            match (k.ran, k.accepted) {
                (false, _) => "not run (--checked: NEW was verified before)".to_string(),
                (true, true) => format!("NEW ACCEPTED ({:.2} s)", k.seconds),
                (true, false) => format!(
                    "NEW REJECTED: {}",
                    k.failure.as_deref().unwrap_or("(no message)")
                ),
            }
        );
    }
    for g in &c.gates {
        let _ = writeln!(
            s,
            "gate      {:<5} {}: {}",
            if g.passed { "pass" } else { "FAIL" },
            g.gate,
            g.message
        );
    }
    let _ = writeln!(s, "verdict   {}", verdict_line(c));
    s
}

fn md_escape(s: &str) -> String {
    s.replace('|', "\\|").replace('\n', " ")
}

/// The Markdown report (a CI job summary or a review comment).
pub fn markdown(c: &Comparison) -> String {
    let mut s = String::new();
    let _ = writeln!(
        s,
        "## dosverify diff: {}\n",
        if c.passed { "✅ " } else { "❌ " }.to_string() + &verdict_line(c)
    );
    let _ = writeln!(s, "| | OLD | NEW |\n|---|---|---|");
    let _ = writeln!(
        s,
        "| file | `{}` | `{}` |",
        md_escape(&c.old.file),
        md_escape(&c.new.file)
    );
    let _ = writeln!(
        s,
        "| schema / dosverify | {} / {} | {} / {} |",
        c.old.schema_version, c.old.tool_version, c.new.schema_version, c.new.tool_version
    );
    let _ = writeln!(
        s,
        "| system | {} | {} |",
        md_escape(&c.old.system),
        md_escape(&c.new.system)
    );
    let _ = writeln!(
        s,
        "| model SHA-256 | `{}…` | `{}…` |",
        short(&c.old.model_sha256),
        short(&c.new.model_sha256)
    );
    let _ = writeln!(
        s,
        "| certified set drawn from | {} | {} |\n",
        c.old.certified_set, c.new.certified_set
    );
    if c.identical {
        s.push_str("No differences: the certificates are identical.\n\n");
    }
    for n in &c.notes {
        let _ = writeln!(s, "> **Note:** {}\n", md_escape(n));
    }
    let id = &c.identity;
    if !id.model_changes.is_empty() {
        let _ = writeln!(s, "Model changes: {}.\n", id.model_changes.join(", "));
    }
    if !id.system_changes.is_empty() {
        let _ = writeln!(s, "| system file field | OLD | NEW |\n|---|---|---|");
        for f in id.system_changes.iter().take(30) {
            let _ = writeln!(
                s,
                "| `{}` | `{}` | `{}` |",
                md_escape(&f.path),
                md_escape(f.old.as_deref().unwrap_or("(absent)")),
                md_escape(f.new.as_deref().unwrap_or("(absent)"))
            );
        }
        if id.system_changes.len() > 30 {
            let _ = writeln!(s, "| … {} more | | |", id.system_changes.len() - 30);
        }
        s.push('\n');
    }
    if !c.gates.is_empty() || c.check.is_some() {
        let _ = writeln!(s, "| gate | result | detail |\n|---|---|---|");
        if let Some(k) = &c.check {
            let _ = writeln!(
                s,
                "| checker | {} | {} |",
                match (k.ran, k.accepted) {
                    (false, _) => "skipped",
                    (true, true) => "✅ accepted",
                    (true, false) => "❌ REJECTED",
                },
                md_escape(k.failure.as_deref().unwrap_or(if k.ran {
                    "NEW re-verified"
                } else {
                    "--checked"
                }))
            );
        }
        for g in &c.gates {
            let _ = writeln!(
                s,
                "| `{}` | {} | {} |",
                g.gate,
                if g.passed { "✅ pass" } else { "❌ FAIL" },
                md_escape(&g.message)
            );
        }
        s.push('\n');
    }
    let _ = writeln!(s, "| number | OLD | NEW | change |\n|---|---|---|---|");
    for r in c.theorem.iter().chain(&c.volumes) {
        let _ = writeln!(
            s,
            "| `{}` | {} | {} | {}{} |",
            r.name,
            opt(r.old),
            opt(r.new),
            change(r),
            r.note
                .as_ref()
                .map_or(String::new(), |n| format!(" ({})", md_escape(n)))
        );
    }
    let _ = writeln!(s, "\n| condition | OLD | NEW | status |\n|---|---|---|---|");
    for r in &c.conditions {
        let _ = writeln!(
            s,
            "| {} | {} | {} | {} |",
            r.name,
            cond_cell(&r.old),
            cond_cell(&r.new),
            change_word(r.change)
        );
    }
    s.push('\n');
    match (&c.regions, &c.regions_skipped) {
        (Some(r), _) => {
            let _ = writeln!(
                s,
                "**Regions** (certified set as boxes; `E_c2` outside the leaves is not drawn): \
                 OLD {}, NEW {}, both {} of X.\n",
                pct(r.old_volume_fraction),
                pct(r.new_volume_fraction),
                pct(r.common_volume_fraction)
            );
            for (what, l) in [("Lost", &r.lost), ("Gained", &r.gained)] {
                let _ = writeln!(
                    s,
                    "- {what}: {} of X in {} boxes",
                    pct(l.volume_fraction),
                    l.count
                );
                for b in &l.largest {
                    let _ = writeln!(s, "  - `{}` ({})", fmt_box(b), pct(b.volume_fraction));
                }
                if l.count > l.largest.len() {
                    let _ = writeln!(s, "  - … {} more", l.count - l.largest.len());
                }
            }
        }
        (None, Some(why)) => {
            let _ = writeln!(s, "**Regions:** {}", md_escape(why));
        }
        (None, None) => {}
    }
    s
}

/// Escape text for XML content and attribute values: `& < > " '` as entities; characters XML
/// 1.0 does not allow (controls other than tab, newline, carriage return; U+FFFE, U+FFFF) as
/// U+FFFD.
pub fn xml_escape(s: &str) -> String {
    let mut out = String::with_capacity(s.len());
    for ch in s.chars() {
        match ch {
            '&' => out.push_str("&amp;"),
            '<' => out.push_str("&lt;"),
            '>' => out.push_str("&gt;"),
            '"' => out.push_str("&quot;"),
            '\'' => out.push_str("&apos;"),
            '\t' | '\n' | '\r' => out.push(ch),
            c if (c as u32) < 0x20 || c == '\u{FFFE}' || c == '\u{FFFF}' => out.push('\u{FFFD}'),
            c => out.push(c),
        }
    }
    out
}

/// One JUnit test case.
pub struct Case {
    pub classname: String,
    pub name: String,
    /// `Some(message)`: a failed test case.
    pub failure: Option<String>,
    pub skipped: Option<String>,
    pub output: String,
}

/// A JUnit XML document with one test suite.
pub fn junit(suite: &str, cases: &[Case], seconds: f64) -> String {
    let failures = cases.iter().filter(|c| c.failure.is_some()).count();
    let skipped = cases.iter().filter(|c| c.skipped.is_some()).count();
    let mut s = String::from("<?xml version=\"1.0\" encoding=\"UTF-8\"?>\n");
    let _ = writeln!(
        s,
        "<testsuites name=\"{0}\" tests=\"{1}\" failures=\"{2}\" errors=\"0\" skipped=\"{3}\" time=\"{4:.3}\">",
        xml_escape(suite),
        cases.len(),
        failures,
        skipped,
        seconds
    );
    let _ = writeln!(
        s,
        "  <testsuite name=\"{0}\" tests=\"{1}\" failures=\"{2}\" errors=\"0\" skipped=\"{3}\" time=\"{4:.3}\">",
        xml_escape(suite),
        cases.len(),
        failures,
        skipped,
        seconds
    );
    for c in cases {
        let _ = write!(
            s,
            "    <testcase classname=\"{}\" name=\"{}\" time=\"0\"",
            xml_escape(&c.classname),
            xml_escape(&c.name)
        );
        if c.failure.is_none() && c.skipped.is_none() && c.output.is_empty() {
            s.push_str("/>\n");
            continue;
        }
        s.push_str(">\n");
        if let Some(f) = &c.failure {
            let first = f.lines().next().unwrap_or("");
            let _ = writeln!(
                s,
                "      <failure message=\"{}\" type=\"failure\">{}</failure>",
                xml_escape(first),
                xml_escape(f)
            );
        }
        if let Some(k) = &c.skipped {
            let _ = writeln!(s, "      <skipped message=\"{}\"/>", xml_escape(k));
        }
        if !c.output.is_empty() {
            let _ = writeln!(
                s,
                "      <system-out>{}</system-out>",
                xml_escape(&c.output)
            );
        }
        s.push_str("    </testcase>\n");
    }
    s.push_str("  </testsuite>\n</testsuites>\n");
    s
}

/// The JUnit report of a comparison: the checker on NEW, one test case per condition (failed
/// when its status got worse and the `status` gate is on), one per gate.
pub fn junit_diff(c: &Comparison, gates: &[Gate]) -> String {
    let mut cases = Vec::new();
    if let Some(k) = &c.check {
        cases.push(Case {
            classname: "dosverify.diff.checker".into(),
            name: "NEW passes the checker".into(),
            failure: (k.ran && !k.accepted).then(|| {
                format!(
                    "NEW REJECTED by the checker: {}",
                    k.failure.as_deref().unwrap_or("(no message)")
                )
            }),
            skipped: (!k.ran).then(|| "--checked: NEW was verified before".to_string()),
            output: c.new.file.clone(),
        });
    }
    let status_gate = gates.contains(&Gate::Status);
    for r in &c.conditions {
        let worse = matches!(r.change, StatusChange::Worse | StatusChange::Removed);
        cases.push(Case {
            classname: "dosverify.diff.conditions".into(),
            name: r.name.clone(),
            failure: (worse && status_gate).then(|| {
                format!(
                    "{}: status {} → {}",
                    r.name,
                    r.old.as_ref().map_or("-", |x| x.status.as_str()),
                    r.new.as_ref().map_or("missing", |x| x.status.as_str())
                )
            }),
            skipped: None,
            output: format!(
                "OLD: {}\nNEW: {}\nchange: {}",
                cond_cell(&r.old),
                cond_cell(&r.new),
                change_word(r.change)
            ),
        });
    }
    for g in &c.gates {
        cases.push(Case {
            classname: "dosverify.diff.gates".into(),
            name: g.gate.clone(),
            failure: (!g.passed).then(|| format!("gate {} tripped: {}", g.gate, g.message)),
            skipped: None,
            output: g.message.clone(),
        });
    }
    let seconds =
        c.check.as_ref().map_or(0.0, |k| k.seconds) + c.regions.as_ref().map_or(0.0, |r| r.seconds);
    junit("dosverify diff", &cases, seconds)
}

/// The checker's fact about a step, classified into a test-case name (SCHEMA.md "Checker
/// order").
fn step_of(fact: &str) -> (&'static str, String) {
    let name = |s: &str| s.to_string();
    if fact.starts_with("certificate schema_version") {
        (
            "1-input",
            name("input: format, schema version, finite numbers, model hash"),
        )
    } else if fact.starts_with("system:") {
        ("2-theorem", name("theorem: system"))
    } else if fact.starts_with("P is") {
        ("2-theorem", name("theorem: P positive definite"))
    } else if fact.starts_with("network") {
        ("2-theorem", name("theorem: network"))
    } else if fact.starts_with("fixed point") {
        ("2-theorem", name("theorem: fixed point"))
    } else if fact.starts_with("trees parsed") {
        ("3-trees", name("trees and regions"))
    } else if fact.starts_with("C1 local") {
        ("4-local", name("C1 local argument"))
    } else if fact.starts_with("C1 input bound") {
        ("4-local", name("C1 input bound"))
    } else if let Some(rest) = fact.strip_prefix("condition ") {
        let c: String = rest.chars().take_while(|c| *c != ':').collect();
        ("5-leaves", format!("condition {c}"))
    } else if fact.contains("unproved regions") {
        ("5-leaves", name("unproved regions"))
    } else if fact.starts_with("summary") {
        ("6-summary", name("summary"))
    } else if fact.contains("unknown/refuted leaves") {
        ("6-summary", name("summary: unknown and refuted leaves"))
    } else {
        let head: String = fact.chars().take(60).collect();
        ("other", head)
    }
}

/// The step a failure message belongs to (best effort, from its leading words).
fn failure_step(msg: &str) -> String {
    if let Some(rest) = msg.strip_prefix("condition ") {
        let c: String = rest
            .chars()
            .take_while(|c| c.is_ascii_alphanumeric())
            .collect();
        return format!("condition {c}");
    }
    for (p, n) in [
        ("summary", "summary"),
        ("unproved", "unproved regions"),
        ("theorem", "theorem"),
        ("model.system", "theorem: system"),
        ("model_sha256", "input"),
        ("model", "input"),
        ("format", "input"),
        ("schema_version", "input"),
        ("non-finite", "input"),
    ] {
        if msg.starts_with(p) {
            return n.to_string();
        }
    }
    "check".to_string()
}

/// The JUnit report of `dosverify check`: one passed test case per verified step or condition
/// (its fact as output), the failure as a failed test case; an unreadable file is one failed
/// test case `read`.
pub fn junit_check(file: &str, report: Result<&dosverify_check::Report, &str>) -> String {
    let mut cases = Vec::new();
    let seconds = match report {
        Err(e) => {
            cases.push(Case {
                classname: "dosverify.check.input".into(),
                name: "read".into(),
                failure: Some(format!("unreadable certificate: {e}")),
                skipped: None,
                output: file.to_string(),
            });
            0.0
        }
        Ok(rep) => {
            for f in &rep.facts {
                let (step, name) = step_of(f);
                cases.push(Case {
                    classname: format!("dosverify.check.{step}"),
                    name,
                    failure: None,
                    skipped: None,
                    output: f.clone(),
                });
            }
            if let Some(f) = &rep.failure {
                cases.push(Case {
                    classname: "dosverify.check.failure".into(),
                    name: format!("REJECTED: {}", failure_step(f)),
                    failure: Some(f.clone()),
                    skipped: None,
                    output: file.to_string(),
                });
            }
            rep.stats.get("seconds").copied().unwrap_or(0.0)
        }
    };
    junit("dosverify check", &cases, seconds)
}

/// The comparison as JSON (the `Comparison` struct, pretty-printed).
pub fn json(c: &Comparison) -> String {
    serde_json::to_string_pretty(c).expect("a comparison serializes")
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn escaping_covers_markup_and_forbidden_characters() {
        assert_eq!(
            xml_escape("a<b & \"c\" 'd' >\u{1}\u{7f}ω"),
            "a&lt;b &amp; &quot;c&quot; &apos;d&apos; &gt;\u{FFFD}\u{7f}ω"
        );
    }

    #[test]
    fn numbers_for_people() {
        assert_eq!(num(0.7086234331431494), "0.708623");
        assert_eq!(num(37.0), "37");
        assert_eq!(num(0.0001), "1.00000e-4");
        assert_eq!(num(-2.5), "-2.5");
    }
}
