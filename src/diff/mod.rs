//! `dosverify diff OLD NEW`: what changed between two certificates, and regression gates on it.
//! Compares the identity (model hashes, the embedded system file field by field, the parts of
//! the model), the theorem's numbers, the volumes, the per-condition statuses and leaf counts,
//! and the certified regions as boxes, computed from the two partitions by a tree overlay
//! (`overlay.rs`), not from the summaries. Gates (`parse_gates`, `evaluate`) turn the comparison
//! into pass/fail; the CLI (`src/cli/diff.rs`) also runs the checker on NEW, since a gate never
//! approves a certificate the checker rejects. Renderings (text, Markdown, JUnit, JSON) are in
//! `render.rs`.
//!
//! The certified set of a certificate, as boxes: its C5 `in_d` and `reach` leaves when it has a
//! C5 partition, else its C4 leaves marked `d = true`. The parts of `E_c2` outside these leaves
//! (and of `{ω ≤ ω2}` that no leaf resolves) are not drawn, so the boxes' volume is at most the
//! summary's `certified_volume_fraction` bound, and two certificates whose sets come from
//! different trees (one with C5, one without) differ near the boundary of `D` by resolution.
//!
//! Reading: OLD may be of schema version 1 (the golden file of an older dosverify); it is
//! migrated in memory (no C5, so its certified set is `D`, its centre box the point `x_eq`,
//! version 1's `certified_volume_fraction` being its `vol(D)` bound) and the report says so.
//! NEW must be of the current version: the checker rejects anything else.

pub mod overlay;
pub mod render;

use crate::error::{parse_json, CliError, InputError};
use crate::partition::Cert as Certificate;
use crate::partition::PartitionIndex;
use crate::schema::{ConditionSummary, Leaf, LeafKind, CERT_SCHEMA_VERSION, READ_CERT_SCHEMAS};
use serde::{Deserialize, Serialize};
use std::collections::BTreeSet;
use std::path::Path;

/// A certificate as read for a comparison.
#[derive(Clone, Debug)]
pub struct Side {
    /// `"OLD"` or `"NEW"`.
    pub role: &'static str,
    pub file: String,
    pub cert: Certificate,
    /// The file's schema version (1: migrated in memory, see the module doc).
    pub file_schema_version: u32,
}

#[derive(Deserialize)]
struct Probe {
    format: Option<serde_json::Value>,
    schema_version: Option<serde_json::Value>,
    tool_version: Option<serde_json::Value>,
}

/// Read a certificate for `role` (`"OLD"` or `"NEW"`). Unreadable files, other formats and
/// unknown versions are input errors (exit 2) naming the file and the field; a NEW of schema
/// version 1 is a failure (exit 1: the checker rejects it), with what to do about it.
pub fn load(path: &Path, role: &'static str) -> Result<Side, CliError> {
    let file = path.display().to_string();
    let text = std::fs::read_to_string(path)
        .map_err(|e| InputError::new(&file, "", format!("{role}: cannot read: {e}")))?;
    let probe: Probe = parse_json(&text, &file)?;
    match probe.format.as_ref().and_then(|f| f.as_str()) {
        Some("dosverify-certificate") => {}
        Some("dosverify-model") => {
            return Err(InputError::new(
                &file,
                "format",
                format!(
                    "{role} is a model file, not a certificate: certify it first \
                     (dosverify certify {file} -o CERT.json)"
                ),
            )
            .into())
        }
        other => {
            return Err(InputError::new(
                &file,
                "format",
                format!(
                    "{role} is not a dosverify certificate (format {})",
                    other.map_or("absent".to_string(), |s| format!("\"{s}\""))
                ),
            )
            .into())
        }
    }
    let tool = probe
        .tool_version
        .as_ref()
        .and_then(|v| v.as_str())
        .unwrap_or("?")
        .to_string();
    let version = probe.schema_version.as_ref().and_then(|v| v.as_u64());
    match version {
        Some(v) if READ_CERT_SCHEMAS.iter().any(|&r| u64::from(r) == v) => {
            // Versions 2 and 3 hold the same content (3 writes the partitions compactly); the
            // partition reader takes either form.
            let cert: Certificate = parse_json(&text, &file)?;
            Ok(Side {
                role,
                file,
                cert,
                file_schema_version: v as u32,
            })
        }
        Some(1) if role == "OLD" => {
            let mut value: serde_json::Value = parse_json(&text, &file)?;
            migrate_v1(&mut value);
            let cert = Certificate::deserialize(&value).map_err(|e| {
                InputError::new(
                    &file,
                    "",
                    format!(
                        "OLD is schema version 1 (dosverify {tool}) and does not read as one \
                         after migration: {e}; re-certify its model with this dosverify"
                    ),
                )
            })?;
            Ok(Side {
                role,
                file,
                cert,
                file_schema_version: 1,
            })
        }
        Some(1) => Err(CliError::Failed(format!(
            "{file}: NEW is schema version 1 (written by dosverify {tool}); this dosverify and \
             its checker read versions {} only, so NEW is rejected: \
             re-certify its model with this dosverify (dosverify certify MODEL.json -o NEW.json)",
            dosverify_check::version::read_versions()
        ))),
        _ => Err(InputError::new(
            &file,
            "schema_version",
            format!(
                "{role} has schema version {} (dosverify {tool}); this dosverify writes version \
                 {CERT_SCHEMA_VERSION}, reads {} (and reads version 1 only as OLD)",
                probe
                    .schema_version
                    .as_ref()
                    .map_or("absent".to_string(), |v| v.to_string()),
                dosverify_check::version::read_versions()
            ),
        )
        .into()),
    }
}

/// Fill in what schema version 2 added, so that a version-1 certificate reads as one: the
/// point centre box with `fixed_point: exact`, no extension, C1's `margin` method, and `D`'s
/// volume bound (version 1 had `certified_volume_fraction` = vol(D)). Never checked: OLD only.
fn migrate_v1(v: &mut serde_json::Value) {
    use serde_json::{json, Value};
    // Version 2's content (its `nodes` partitions read as they are).
    v["schema_version"] = json!(2);
    if let Some(th) = v.get_mut("theorem").and_then(Value::as_object_mut) {
        if !th.contains_key("centre") {
            let centre: Vec<Value> = th
                .get("x_eq")
                .and_then(Value::as_array)
                .map(|x| x.iter().map(|c| json!([c, c])).collect())
                .unwrap_or_default();
            th.insert("centre".into(), Value::Array(centre));
        }
        th.entry("fixed_point")
            .or_insert_with(|| json!({"method": "exact"}));
        th.entry("extension_layers").or_insert_with(|| json!(0));
    }
    if let Some(c1) = v
        .get_mut("conditions")
        .and_then(|c| c.get_mut("c1"))
        .and_then(Value::as_object_mut)
    {
        c1.entry("local_method").or_insert_with(|| json!("margin"));
    }
    if let Some(s) = v.get_mut("summary").and_then(Value::as_object_mut) {
        if !s.contains_key("omega_volume_fraction") {
            let d = s
                .get("certified_volume_fraction")
                .cloned()
                .unwrap_or(json!(0.0));
            s.insert("omega_volume_fraction".into(), d);
        }
    }
}

// ---------------------------------------------------------------------------------------------
// The comparison

/// One side's identity, as reported.
#[derive(Clone, Debug, Serialize)]
pub struct SideInfo {
    pub file: String,
    /// The file's schema version (1: read by migration).
    pub schema_version: u32,
    pub tool_version: String,
    pub model_sha256: String,
    pub system: String,
    /// Where its certified set comes from (`"C5 in_d + reach leaves"` or `"C4 d leaves"`).
    pub certified_set: String,
}

/// A field of the embedded system file that differs, by JSON path (`certification.omega2`,
/// `dynamics[1]`); values as compact JSON, absent when the field is missing on that side.
#[derive(Clone, Debug, Serialize)]
pub struct FieldChange {
    pub path: String,
    pub old: Option<String>,
    pub new: Option<String>,
}

#[derive(Clone, Debug, Serialize)]
pub struct Identity {
    pub same_model: bool,
    /// States, inputs, parameters, dynamics, `U`, `X` and the equilibrium are equal (the name
    /// and the settings sections may differ).
    pub same_system: bool,
    /// Same state names and bitwise the same `X`: the regions can be overlaid.
    pub same_domain: bool,
    pub system_changes: Vec<FieldChange>,
    /// Parts of the model other than the system file that differ (`network`, `P`, …).
    pub model_changes: Vec<String>,
}

/// A number of both certificates (absent on a side that does not have it).
#[derive(Clone, Debug, Serialize)]
pub struct Row {
    pub name: String,
    pub old: Option<f64>,
    pub new: Option<f64>,
    /// Why the two numbers may not be comparable (e.g. "P differs").
    #[serde(skip_serializing_if = "Option::is_none")]
    pub note: Option<String>,
}

impl Row {
    pub fn changed(&self) -> bool {
        match (self.old, self.new) {
            (Some(a), Some(b)) => a.to_bits() != b.to_bits(),
            (None, None) => false,
            _ => true,
        }
    }
}

/// How a condition's status moved.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize)]
#[serde(rename_all = "snake_case")]
pub enum StatusChange {
    Same,
    Better,
    Worse,
    /// Present in NEW only.
    Added,
    /// Present in OLD only (counts as worse).
    Removed,
}

#[derive(Clone, Debug, Serialize)]
pub struct ConditionRow {
    /// `"C1"` … `"C5"`.
    pub name: String,
    pub old: Option<ConditionSummary>,
    pub new: Option<ConditionSummary>,
    pub change: StatusChange,
}

impl ConditionRow {
    pub fn leaves(s: &ConditionSummary) -> u64 {
        s.proved + s.excluded + s.unknown + s.refuted
    }
    pub fn changed(&self) -> bool {
        self.change != StatusChange::Same || self.old != self.new
    }
}

/// A box of the overlay, with its volume as a fraction of `vol(X)`.
#[derive(Clone, Debug, Serialize)]
pub struct RegionBox {
    pub lo: Vec<f64>,
    pub hi: Vec<f64>,
    pub volume_fraction: f64,
}

/// All boxes of one kind (lost or gained): complete totals, the largest boxes listed.
#[derive(Clone, Debug, Serialize)]
pub struct BoxList {
    /// Number of boxes after merging neighbours.
    pub count: usize,
    pub volume_fraction: f64,
    /// The largest boxes, largest first.
    pub largest: Vec<RegionBox>,
}

/// The certified regions compared box by box (fractions of `vol(X)`, plain f64: informational,
/// the summaries hold the claims).
#[derive(Clone, Debug, Serialize)]
pub struct Regions {
    pub old_volume_fraction: f64,
    pub new_volume_fraction: f64,
    pub common_volume_fraction: f64,
    /// Certified in OLD, not in NEW.
    pub lost: BoxList,
    /// Certified in NEW, not in OLD.
    pub gained: BoxList,
    /// Boxes of the overlay (cells of the common refinement visited).
    pub cells: usize,
    pub seconds: f64,
}

/// What the checker said about NEW.
#[derive(Clone, Debug, Serialize)]
pub struct CheckOutcome {
    /// False with `--checked` (NEW was verified before).
    pub ran: bool,
    pub accepted: bool,
    pub failure: Option<String>,
    pub seconds: f64,
}

/// The comparison of two certificates, then the checker's verdict and the gates.
#[derive(Clone, Debug, Serialize)]
pub struct Comparison {
    pub old: SideInfo,
    pub new: SideInfo,
    /// The certificates are equal field by field.
    pub identical: bool,
    pub identity: Identity,
    /// Warnings a reader must see (migration, different systems, incomparable levels).
    pub notes: Vec<String>,
    pub theorem: Vec<Row>,
    pub volumes: Vec<Row>,
    pub conditions: Vec<ConditionRow>,
    pub regions: Option<Regions>,
    /// Why there is no region overlay.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub regions_skipped: Option<String>,
    pub check: Option<CheckOutcome>,
    pub gates: Vec<GateResult>,
    /// True when the checker did not reject NEW and no gate tripped.
    pub passed: bool,
}

impl Comparison {
    /// The number of differences found (0 for identical certificates).
    pub fn differences(&self) -> usize {
        let mut k = usize::from(!self.identity.same_model)
            + self.identity.system_changes.len()
            + self.identity.model_changes.len()
            + self.theorem.iter().filter(|r| r.changed()).count()
            + self.volumes.iter().filter(|r| r.changed()).count()
            + self.conditions.iter().filter(|c| c.changed()).count();
        if let Some(r) = &self.regions {
            k += r.lost.count + r.gained.count;
        }
        k
    }
}

fn certified_set_name(c: &Certificate) -> &'static str {
    if c.conditions.c5.is_some() {
        "C5 in_d + reach leaves"
    } else {
        "C4 d leaves"
    }
}

fn side_info(s: &Side) -> SideInfo {
    SideInfo {
        file: s.file.clone(),
        schema_version: s.file_schema_version,
        tool_version: s.cert.tool_version.clone(),
        model_sha256: s.cert.model_sha256.clone(),
        system: s.cert.model.system.name.clone(),
        certified_set: certified_set_name(&s.cert).to_string(),
    }
}

fn compact(v: &serde_json::Value) -> String {
    let s = v.to_string();
    if s.chars().count() > 80 {
        let head: String = s.chars().take(77).collect();
        format!("{head}...")
    } else {
        s
    }
}

/// The JSON paths where `a` and `b` differ (an explicit stack: serde_json bounds the depth,
/// but no walk here recurses anyway).
pub fn json_changes(a: &serde_json::Value, b: &serde_json::Value) -> Vec<FieldChange> {
    use serde_json::Value;
    let mut out = Vec::new();
    let mut stack: Vec<(String, Option<&Value>, Option<&Value>)> =
        vec![(String::new(), Some(a), Some(b))];
    let join = |p: &str, k: &str| {
        if p.is_empty() {
            k.to_string()
        } else {
            format!("{p}.{k}")
        }
    };
    while let Some((path, x, y)) = stack.pop() {
        match (x, y) {
            (Some(Value::Object(ox)), Some(Value::Object(oy))) => {
                let keys: BTreeSet<&String> = ox.keys().chain(oy.keys()).collect();
                for k in keys.into_iter().rev() {
                    stack.push((join(&path, k), ox.get(k), oy.get(k)));
                }
            }
            (Some(Value::Array(ax)), Some(Value::Array(ay))) => {
                for i in (0..ax.len().max(ay.len())).rev() {
                    stack.push((format!("{path}[{i}]"), ax.get(i), ay.get(i)));
                }
            }
            (x, y) if x == y => {}
            (x, y) => out.push(FieldChange {
                path: if path.is_empty() {
                    "(top)".into()
                } else {
                    path
                },
                old: x.map(compact),
                new: y.map(compact),
            }),
        }
    }
    out
}

fn same_system(a: &crate::schema::SystemSpec, b: &crate::schema::SystemSpec) -> bool {
    a.states == b.states
        && a.inputs == b.inputs
        && a.params == b.params
        && a.dynamics == b.dynamics
        && a.input_box == b.input_box
        && a.domain == b.domain
        && a.equilibrium == b.equilibrium
}

fn identity(old: &Certificate, new: &Certificate) -> Identity {
    let (so, sn) = (&old.model.system, &new.model.system);
    let va = serde_json::to_value(so).expect("a system serializes");
    let vb = serde_json::to_value(sn).expect("a system serializes");
    let (mo, mn) = (&old.model, &new.model);
    let mut model_changes = Vec::new();
    if mo.network != mn.network {
        model_changes.push("network (weights or shape)".to_string());
    }
    if mo.baseline.p != mn.baseline.p {
        model_changes.push("P".to_string());
    }
    if mo.baseline.k != mn.baseline.k {
        model_changes.push("K".to_string());
    }
    if mo.alpha != mn.alpha {
        model_changes.push("alpha".to_string());
    }
    let (bo, bn) = (&mo.baseline, &mn.baseline);
    if (bo.c1, bo.kappa, bo.c2, bo.delta_nu, &bo.design)
        != (bn.c1, bn.kappa, bn.c2, bn.delta_nu, &bn.design)
    {
        model_changes.push("baseline levels".to_string());
    }
    if mo.training != mn.training {
        model_changes.push("training record".to_string());
    }
    Identity {
        same_model: old.model_sha256 == new.model_sha256,
        same_system: same_system(so, sn),
        same_domain: so.states == sn.states && so.domain == sn.domain,
        system_changes: json_changes(&va, &vb),
        model_changes,
    }
}

fn centre_width(c: &Certificate) -> f64 {
    c.theorem
        .centre
        .iter()
        .map(|[lo, hi]| hi - lo)
        .fold(0.0, f64::max)
}

fn theorem_rows(
    old: &Certificate,
    new: &Certificate,
    p_differs: bool,
    net_differs: bool,
) -> Vec<Row> {
    let p_note = p_differs.then(|| "P differs: levels of different functions ν".to_string());
    let w_note =
        net_differs.then(|| "network differs: levels of different functions ω".to_string());
    let row = |name: &str, f: &dyn Fn(&Certificate) -> f64, note: &Option<String>| Row {
        name: name.to_string(),
        old: Some(f(old)),
        new: Some(f(new)),
        note: note.clone(),
    };
    vec![
        row("c1", &|c| c.theorem.c1, &p_note),
        row("c2", &|c| c.theorem.c2, &p_note),
        row("kappa", &|c| c.theorem.kappa, &None),
        row("delta_nu", &|c| c.theorem.delta_nu, &p_note),
        row("omega1", &|c| c.theorem.omega1, &w_note),
        row("omega2", &|c| c.theorem.omega2, &w_note),
        row("delta_omega", &|c| c.theorem.delta_omega, &w_note),
        row(
            "extension_layers",
            &|c| c.theorem.extension_layers as f64,
            &None,
        ),
        row("centre_width", &centre_width, &None),
    ]
}

fn volume_rows(old: &Certificate, new: &Certificate) -> Vec<Row> {
    let row = |name: &str, f: &dyn Fn(&Certificate) -> Option<f64>| Row {
        name: name.to_string(),
        old: f(old),
        new: f(new),
        note: None,
    };
    vec![
        row("omega_volume_fraction", &|c| {
            Some(c.summary.omega_volume_fraction)
        }),
        row("certified_volume_fraction", &|c| {
            Some(c.summary.certified_volume_fraction)
        }),
        row("estimated_volume_fraction", &|c| {
            Some(c.summary.estimated_volume_fraction)
        }),
        row("ellipsoid_volume_fraction", &|c| {
            Some(c.summary.ellipsoid_volume_fraction)
        }),
        row("extension_volume_fraction", &|c| {
            c.summary
                .extension
                .as_ref()
                .map(|e| e.reach_volume_fraction)
        }),
    ]
}

/// proved > partial > refuted; anything else ranks below.
fn status_rank(s: &str) -> i32 {
    match s {
        "proved" => 2,
        "partial" => 1,
        "refuted" => 0,
        _ => -1,
    }
}

fn condition_rows(old: &Certificate, new: &Certificate) -> Vec<ConditionRow> {
    let keys: BTreeSet<&String> = old
        .summary
        .conditions
        .keys()
        .chain(new.summary.conditions.keys())
        .collect();
    keys.into_iter()
        .map(|k| {
            let (o, n) = (
                old.summary.conditions.get(k).cloned(),
                new.summary.conditions.get(k).cloned(),
            );
            let change = match (&o, &n) {
                (Some(a), Some(b)) => match status_rank(&b.status).cmp(&status_rank(&a.status)) {
                    std::cmp::Ordering::Less => StatusChange::Worse,
                    std::cmp::Ordering::Greater => StatusChange::Better,
                    std::cmp::Ordering::Equal => StatusChange::Same,
                },
                (None, Some(_)) => StatusChange::Added,
                _ => StatusChange::Removed,
            };
            ConditionRow {
                name: k.to_uppercase(),
                old: o,
                new: n,
                change,
            }
        })
        .collect()
}

/// The certified set's tree of a certificate with its leaf predicate (see the module doc).
/// Whether a leaf belongs to the certified set.
type LeafTest = fn(&Leaf) -> bool;

fn certified_tree(side: &Side) -> Result<(PartitionIndex, LeafTest), CliError> {
    let c = &side.cert;
    let n = c.model.system.states.len();
    let (p, field, pred): (_, _, LeafTest) = match &c.conditions.c5 {
        Some(p) => (p, "conditions.c5", |l| {
            matches!(l.t, LeafKind::InD | LeafKind::Reach)
        }),
        None => (&c.conditions.c4, "conditions.c4", |l| l.d == Some(true)),
    };
    if p.region != c.model.system.domain {
        return Err(InputError::new(
            &side.file,
            format!("{field}.region"),
            format!("{}: the partition does not cover X exactly", side.role),
        )
        .into());
    }
    Ok((PartitionIndex::new(p, n, &side.file, field)?, pred))
}

/// Merge boxes that share a full face (equal in every other dimension, touching in one): one
/// sort-and-sweep per dimension, repeated while it helps (at most a few rounds).
fn merge_boxes(mut boxes: Vec<Vec<[f64; 2]>>) -> Vec<Vec<[f64; 2]>> {
    let Some(n) = boxes.first().map(|b| b.len()) else {
        return boxes;
    };
    for _round in 0..3 {
        let before = boxes.len();
        for d in 0..n {
            let key = |b: &Vec<[f64; 2]>| {
                let mut k: Vec<u64> = Vec::with_capacity(2 * n);
                for (i, [lo, hi]) in b.iter().enumerate() {
                    if i != d {
                        k.push(lo.to_bits());
                        k.push(hi.to_bits());
                    }
                }
                k
            };
            boxes.sort_by_cached_key(|b| (key(b), total_order(b[d][0])));
            let mut out: Vec<Vec<[f64; 2]>> = Vec::with_capacity(boxes.len());
            for b in boxes {
                if let Some(last) = out.last_mut() {
                    if last[d][1] == b[d][0]
                        && last
                            .iter()
                            .zip(&b)
                            .enumerate()
                            .all(|(i, (x, y))| i == d || x == y)
                    {
                        last[d][1] = b[d][1];
                        continue;
                    }
                }
                out.push(b);
            }
            boxes = out;
        }
        if boxes.len() == before {
            break;
        }
    }
    boxes
}

/// An integer key ordered like `f64::total_cmp`.
fn total_order(x: f64) -> i64 {
    let b = x.to_bits() as i64;
    b ^ ((((b >> 63) as u64) >> 1) as i64)
}

fn box_list(boxes: Vec<Vec<[f64; 2]>>, vol_x: f64, top: usize) -> BoxList {
    let vol = |b: &[[f64; 2]]| b.iter().map(|[lo, hi]| hi - lo).product::<f64>() / vol_x;
    let mut boxes = merge_boxes(boxes);
    let volume_fraction = boxes.iter().map(|b| vol(b)).fold(0.0, |a, v| a + v);
    boxes.sort_by(|a, b| {
        vol(b)
            .total_cmp(&vol(a))
            .then_with(|| a.partial_cmp(b).unwrap_or(std::cmp::Ordering::Equal))
    });
    BoxList {
        count: boxes.len(),
        volume_fraction,
        largest: boxes
            .iter()
            .take(top)
            .map(|b| RegionBox {
                lo: b.iter().map(|i| i[0]).collect(),
                hi: b.iter().map(|i| i[1]).collect(),
                volume_fraction: vol(b),
            })
            .collect(),
    }
}

/// Overlay the certified sets of OLD and NEW (same `X`) and collect lost and gained boxes.
pub fn regions(old: &Side, new: &Side, top: usize) -> Result<Regions, CliError> {
    let t0 = std::time::Instant::now();
    let (io, po) = certified_tree(old)?;
    let (inew, pn) = certified_tree(new)?;
    let (to, tn) = (
        overlay::LabelledTree::new(&io, po),
        overlay::LabelledTree::new(&inew, pn),
    );
    let vol_x: f64 = io.region.iter().map(|[lo, hi]| hi - lo).product();
    let vol = |b: &[[f64; 2]]| b.iter().map(|[lo, hi]| hi - lo).product::<f64>() / vol_x;
    let (mut old_v, mut new_v, mut common) = (0.0, 0.0, 0.0);
    let (mut lost, mut gained) = (Vec::new(), Vec::new());
    let cells = overlay::overlay(&to, &tn, |b, a, n| {
        let v = vol(b);
        if a {
            old_v += v;
        }
        if n {
            new_v += v;
        }
        match (a, n) {
            (true, true) => common += v,
            (true, false) => lost.push(b.to_vec()),
            (false, true) => gained.push(b.to_vec()),
            (false, false) => {}
        }
    })
    .map_err(|e| CliError::Failed(format!("region overlay: {e}")))?;
    Ok(Regions {
        old_volume_fraction: old_v,
        new_volume_fraction: new_v,
        common_volume_fraction: common,
        lost: box_list(lost, vol_x, top),
        gained: box_list(gained, vol_x, top),
        cells,
        seconds: t0.elapsed().as_secs_f64(),
    })
}

/// Compare two certificates (without the checker and the gates: `passed` is true and `check`
/// and `gates` are empty until the caller fills them in). `top` bounds the listed boxes. A
/// malformed certified-set tree is an input error, except in a NEW that the checker rejected
/// (`new_rejected`): the rejection is the verdict, and the overlay is skipped with the reason.
pub fn compare(
    old: &Side,
    new: &Side,
    top: usize,
    new_rejected: bool,
) -> Result<Comparison, CliError> {
    let (co, cn) = (&old.cert, &new.cert);
    let identity = identity(co, cn);
    let mut notes = Vec::new();
    if old.file_schema_version == 1 {
        notes.push(format!(
            "OLD ({}) is schema version {} (dosverify {}): read by an in-memory migration — it \
             has no C5 extension, so its certified set is D and its certified_volume_fraction \
             is version 1's vol(D) bound; re-certify its model with this dosverify and commit \
             the result to compare like with like",
            old.file, old.file_schema_version, co.tool_version
        ));
    }
    if !identity.same_system {
        notes.push(if identity.same_domain {
            "different systems (the dynamics, U, parameters or equilibrium differ; X is the \
             same): the regions are overlaid, but they are certified for different systems"
                .to_string()
        } else {
            let dims = |c: &Certificate| {
                format!(
                    "{} ({} states, X = {})",
                    c.model.system.name,
                    c.model.system.states.len(),
                    c.model
                        .system
                        .domain
                        .iter()
                        .map(|[l, h]| format!("[{l}, {h}]"))
                        .collect::<Vec<_>>()
                        .join(" × ")
                )
            };
            format!(
                "different systems: OLD is {}, NEW is {}; the numbers are compared as numbers, \
                 the regions are not overlaid",
                dims(co),
                dims(cn)
            )
        });
    }
    let p_differs = co.theorem.p != cn.theorem.p;
    let net_differs = co.model.network != cn.model.network;
    if p_differs {
        notes.push(
            "P differs: c1, c2 and δν are levels of different quadratics ν (the gates compare \
             the numbers)"
                .to_string(),
        );
    }
    if net_differs {
        notes.push(
            "the network differs: ω1, ω2 and δω are levels of different functions ω (the gates \
             compare the numbers)"
                .to_string(),
        );
    }
    if co.conditions.c5.is_some() != cn.conditions.c5.is_some() {
        notes.push(format!(
            "the certified sets come from different trees (OLD: {}, NEW: {}): near the \
             boundary of D, boxes may show as lost or gained through resolution alone",
            certified_set_name(co),
            certified_set_name(cn)
        ));
    }
    let (regions, regions_skipped) = if identity.same_domain {
        match regions(old, new, top) {
            Ok(r) => (Some(r), None),
            Err(e) if new_rejected && certified_tree(old).is_ok() => (
                None,
                Some(format!(
                    "no region overlay: NEW is rejected and its tree unusable ({e})"
                )),
            ),
            Err(e) => return Err(e),
        }
    } else {
        (
            None,
            Some("different state spaces (state names or X differ): no region overlay".into()),
        )
    };
    Ok(Comparison {
        old: side_info(old),
        new: side_info(new),
        identical: co == cn,
        identity,
        notes,
        theorem: theorem_rows(co, cn, p_differs, net_differs),
        volumes: volume_rows(co, cn),
        conditions: condition_rows(co, cn),
        regions,
        regions_skipped,
        check: None,
        gates: Vec::new(),
        passed: true,
    })
}

// ---------------------------------------------------------------------------------------------
// Gates

/// A number a `level-drop` gate watches (README "Certificates in CI").
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Level {
    C1,
    C2,
    Kappa,
    DeltaNu,
    Omega1,
    Omega2,
    DeltaOmega,
    OmegaVolume,
    CertifiedVolume,
    ExtensionVolume,
    EllipsoidVolume,
}

impl Level {
    pub const ALL: [Level; 11] = [
        Level::C1,
        Level::C2,
        Level::Kappa,
        Level::DeltaNu,
        Level::Omega1,
        Level::Omega2,
        Level::DeltaOmega,
        Level::OmegaVolume,
        Level::CertifiedVolume,
        Level::ExtensionVolume,
        Level::EllipsoidVolume,
    ];

    pub fn name(self) -> &'static str {
        match self {
            Level::C1 => "c1",
            Level::C2 => "c2",
            Level::Kappa => "kappa",
            Level::DeltaNu => "delta-nu",
            Level::Omega1 => "omega1",
            Level::Omega2 => "omega2",
            Level::DeltaOmega => "delta-omega",
            Level::OmegaVolume => "omega-volume",
            Level::CertifiedVolume => "certified-volume",
            Level::ExtensionVolume => "extension-volume",
            Level::EllipsoidVolume => "ellipsoid-volume",
        }
    }

    /// Case-insensitive; `_` may stand for `-`.
    pub fn parse(s: &str) -> Option<Level> {
        let s = s.trim().to_ascii_lowercase().replace('_', "-");
        Level::ALL.into_iter().find(|l| l.name() == s)
    }

    pub fn value(self, c: &Certificate) -> f64 {
        let (t, s) = (&c.theorem, &c.summary);
        match self {
            Level::C1 => t.c1,
            Level::C2 => t.c2,
            Level::Kappa => t.kappa,
            Level::DeltaNu => t.delta_nu,
            Level::Omega1 => t.omega1,
            Level::Omega2 => t.omega2,
            Level::DeltaOmega => t.delta_omega,
            Level::OmegaVolume => s.omega_volume_fraction,
            Level::CertifiedVolume => s.certified_volume_fraction,
            Level::ExtensionVolume => s
                .extension
                .as_ref()
                .map_or(0.0, |e| e.reach_volume_fraction),
            Level::EllipsoidVolume => s.ellipsoid_volume_fraction,
        }
    }

    /// Why OLD's and NEW's values of this level may measure different things.
    fn caveat(self, old: &Certificate, new: &Certificate) -> Option<&'static str> {
        match self {
            Level::C1 | Level::C2 | Level::DeltaNu | Level::EllipsoidVolume
                if old.theorem.p != new.theorem.p =>
            {
                Some("P differs: levels of different ν")
            }
            Level::Omega1 | Level::Omega2 | Level::DeltaOmega
                if old.model.network != new.model.network =>
            {
                Some("the network differs: levels of different ω")
            }
            _ => None,
        }
    }
}

/// A regression gate (`--fail-on`).
#[derive(Clone, Debug, PartialEq)]
pub enum Gate {
    /// NEW's `certified_volume_fraction` more than this fraction *relative* below OLD's.
    VolumeDrop(f64),
    /// … more than this absolute fraction of `vol(X)` below OLD's.
    VolumeDropAbs(f64),
    /// The lost region of the overlay larger than this fraction of `vol(X)`.
    LostVolume(f64),
    /// Any condition's status worse (proved > partial > refuted; missing in NEW is worse).
    Status,
    /// Any of these levels lower in NEW.
    LevelDrop(Vec<Level>),
}

impl Gate {
    /// The gate as written on the command line (normalized).
    pub fn spec(&self) -> String {
        match self {
            Gate::VolumeDrop(f) => format!("volume-drop={f}"),
            Gate::VolumeDropAbs(f) => format!("volume-drop-abs={f}"),
            Gate::LostVolume(f) => format!("lost-volume={f}"),
            Gate::Status => "status".into(),
            Gate::LevelDrop(ls) => format!(
                "level-drop={}",
                ls.iter().map(|l| l.name()).collect::<Vec<_>>().join(":")
            ),
        }
    }
}

/// The syntax of `--fail-on`, for messages.
pub const GATE_SYNTAX: &str = "comma-separated gates: volume-drop=F (relative, F ≥ 0, e.g. 0.01 \
     for 1%), volume-drop-abs=F (fraction of vol(X)), lost-volume=F (fraction of vol(X)), \
     status, level-drop=NAME[:NAME...]";

/// Parse `--fail-on` values (each comma-separated; the option may be repeated). Errors name the
/// offending gate.
pub fn parse_gates(specs: &[String]) -> Result<Vec<Gate>, InputError> {
    let bad = |g: &str, msg: String| InputError::new("--fail-on", g, msg);
    let mut out = Vec::new();
    for spec in specs {
        for g in spec.split(',').map(str::trim).filter(|g| !g.is_empty()) {
            let (name, arg) = match g.split_once('=') {
                Some((n, a)) => (n.trim().to_ascii_lowercase(), Some(a.trim())),
                None => (g.to_ascii_lowercase(), None),
            };
            let fraction = |a: Option<&str>| -> Result<f64, InputError> {
                let a = a.ok_or_else(|| bad(g, format!("needs a value: {name}=F")))?;
                match a.parse::<f64>() {
                    Ok(f) if f.is_finite() && f >= 0.0 => Ok(f),
                    _ => Err(bad(
                        g,
                        format!("`{a}` is not a finite fraction ≥ 0 (e.g. 0.01 for 1%)"),
                    )),
                }
            };
            out.push(match name.as_str() {
                "volume-drop" => Gate::VolumeDrop(fraction(arg)?),
                "volume-drop-abs" => Gate::VolumeDropAbs(fraction(arg)?),
                "lost-volume" => Gate::LostVolume(fraction(arg)?),
                "status" if arg.is_none() => Gate::Status,
                "status" => return Err(bad(g, "`status` takes no value".into())),
                "level-drop" => {
                    let a = arg.filter(|a| !a.is_empty()).ok_or_else(|| {
                        bad(g, "needs level names: level-drop=NAME[:NAME...]".into())
                    })?;
                    let mut ls = Vec::new();
                    for n in a.split(':') {
                        let l = Level::parse(n).ok_or_else(|| {
                            bad(
                                g,
                                format!(
                                    "unknown level `{n}`; known: {}",
                                    Level::ALL.map(|l| l.name()).join(", ")
                                ),
                            )
                        })?;
                        if !ls.contains(&l) {
                            ls.push(l);
                        }
                    }
                    Gate::LevelDrop(ls)
                }
                _ => return Err(bad(g, format!("unknown gate; {GATE_SYNTAX}"))),
            });
        }
    }
    Ok(out)
}

/// The verdict of one gate.
#[derive(Clone, Debug, Serialize)]
pub struct GateResult {
    pub gate: String,
    pub passed: bool,
    pub message: String,
}

fn pct(x: f64) -> String {
    format!("{:.4}%", 100.0 * x)
}

/// Evaluate the gates on a comparison.
pub fn evaluate(gates: &[Gate], cmp: &Comparison, old: &Side, new: &Side) -> Vec<GateResult> {
    let (co, cn) = (&old.cert, &new.cert);
    gates
        .iter()
        .map(|g| {
            let (passed, message) = match g {
                Gate::VolumeDrop(f) => {
                    let (o, n) = (
                        co.summary.certified_volume_fraction,
                        cn.summary.certified_volume_fraction,
                    );
                    let drop = if o > 0.0 { (o - n) / o } else { 0.0 };
                    let passed = drop <= *f;
                    (
                        passed,
                        format!(
                            "certified_volume_fraction {o} → {n}: relative drop {} {} {} allowed",
                            pct(drop.max(0.0)),
                            if passed { "≤" } else { ">" },
                            pct(*f)
                        ),
                    )
                }
                Gate::VolumeDropAbs(f) => {
                    let (o, n) = (
                        co.summary.certified_volume_fraction,
                        cn.summary.certified_volume_fraction,
                    );
                    let drop = o - n;
                    let passed = drop <= *f;
                    (
                        passed,
                        format!(
                            "certified_volume_fraction {o} → {n}: drop {} of X {} {} allowed",
                            pct(drop.max(0.0)),
                            if passed { "≤" } else { ">" },
                            pct(*f)
                        ),
                    )
                }
                Gate::LostVolume(f) => match &cmp.regions {
                    Some(r) => {
                        let passed = r.lost.volume_fraction <= *f;
                        (
                            passed,
                            format!(
                                "lost region {} of X in {} boxes {} {} allowed",
                                pct(r.lost.volume_fraction),
                                r.lost.count,
                                if passed { "≤" } else { ">" },
                                pct(*f)
                            ),
                        )
                    }
                    None => (
                        false,
                        format!(
                            "cannot be evaluated: {}",
                            cmp.regions_skipped
                                .as_deref()
                                .unwrap_or("no region overlay")
                        ),
                    ),
                },
                Gate::Status => {
                    let worse: Vec<String> = cmp
                        .conditions
                        .iter()
                        .filter_map(|c| match (&c.old, &c.new, c.change) {
                            (Some(o), Some(n), StatusChange::Worse) => {
                                Some(format!("{} {} → {}", c.name, o.status, n.status))
                            }
                            (Some(o), None, _) => {
                                Some(format!("{} {} → missing in NEW", c.name, o.status))
                            }
                            _ => None,
                        })
                        .collect();
                    if worse.is_empty() {
                        (
                            true,
                            format!(
                                "no condition worse ({})",
                                cmp.conditions
                                    .iter()
                                    .map(|c| format!(
                                        "{} {}",
                                        c.name,
                                        c.new.as_ref().map_or("-", |s| s.status.as_str())
                                    ))
                                    .collect::<Vec<_>>()
                                    .join(", ")
                            ),
                        )
                    } else {
                        (false, format!("worse: {}", worse.join("; ")))
                    }
                }
                Gate::LevelDrop(ls) => {
                    let mut parts = Vec::new();
                    let mut passed = true;
                    for l in ls {
                        let (o, n) = (l.value(co), l.value(cn));
                        let dropped = n < o || n.is_nan();
                        passed &= !dropped;
                        let caveat = l
                            .caveat(co, cn)
                            .map_or(String::new(), |c| format!(" ({c})"));
                        parts.push(format!(
                            "{} {o} → {n}{}{caveat}",
                            l.name(),
                            if dropped { " dropped" } else { "" }
                        ));
                    }
                    (passed, parts.join("; "))
                }
            };
            GateResult {
                gate: g.spec(),
                passed,
                message,
            }
        })
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn gates_parse_and_name_errors() {
        let g = parse_gates(&["volume-drop=0.01, status,level-drop=omega2:C2:delta_nu".into()])
            .unwrap();
        assert_eq!(
            g,
            vec![
                Gate::VolumeDrop(0.01),
                Gate::Status,
                Gate::LevelDrop(vec![Level::Omega2, Level::C2, Level::DeltaNu])
            ]
        );
        assert_eq!(g[2].spec(), "level-drop=omega2:c2:delta-nu");
        for bad in [
            "volume-drop",
            "volume-drop=-1",
            "volume-drop=abc",
            "level-drop=",
            "level-drop=omega3",
            "status=1",
            "speed",
        ] {
            let e = parse_gates(&[bad.into()]).unwrap_err();
            assert_eq!(e.file, "--fail-on");
            assert_eq!(e.field, bad, "{e}");
        }
    }

    #[test]
    fn json_changes_name_paths() {
        let a = serde_json::json!({"x": [1, 2], "s": {"k": 1}, "gone": true});
        let b = serde_json::json!({"x": [1, 3, 4], "s": {"k": 1, "new": "v"}});
        let c: Vec<String> = json_changes(&a, &b)
            .into_iter()
            .map(|c| format!("{} {:?} {:?}", c.path, c.old, c.new))
            .collect();
        assert_eq!(
            c,
            vec![
                "gone Some(\"true\") None",
                "s.new None Some(\"\\\"v\\\"\")",
                "x[1] Some(\"2\") Some(\"3\")",
                "x[2] None Some(\"4\")"
            ]
        );
    }

    #[test]
    fn merging_joins_face_neighbours() {
        let b = vec![
            vec![[0.0, 0.5], [0.0, 0.5]],
            vec![[0.5, 1.0], [0.0, 0.5]],
            vec![[0.0, 1.0], [0.5, 1.0]],
            vec![[2.0, 3.0], [0.0, 1.0]],
        ];
        let m = merge_boxes(b);
        assert_eq!(m.len(), 2);
        assert!(m.contains(&vec![[0.0, 1.0], [0.0, 1.0]]));
    }
}
