//! Step 1, the input: reading a certificate file, its format and `schema_version` (2 only; a
//! version-1 certificate is refused with a message saying so), the embedded model's format and
//! version, the embedding, every number finite (a JSON `null` where a number belongs is a
//! rejection naming its path), and `model_sha256`. Guarantees: later steps only see a version-2
//! certificate of finite numbers whose embedded model is the one its hash names. The file is read
//! without a DOM of it (the text straight into the structs); a `serde_json::Value` is built only
//! when the file fails to read, to name the failing field.

use super::Report;
use crate::schema::{
    Certificate, ModelFile, Node, Partition, MODEL_SCHEMA_VERSION, READ_CERT_SCHEMAS,
};
use serde::Deserialize;
use sha2::{Digest, Sha256};
use std::path::Path;

/// The refusal of a certificate of another schema version.
pub(crate) fn version_refusal(v: u64) -> String {
    if v == 1 {
        format!(
            "schema_version 1 is not supported by this checker (it reads {}): re-certify the \
             model with the current dosverify",
            crate::version::read_versions()
        )
    } else {
        format!(
            "schema_version {v} is not supported by this checker (it reads {})",
            crate::version::read_versions()
        )
    }
}

/// The message of a strict-JSON error (`crate::json`: a key twice in one object names the path
/// and the key, so a certificate means one thing).
fn json_error(e: crate::json::JsonError) -> String {
    match e {
        crate::json::JsonError::Serde(e) => format!("not JSON: {e}"),
        dup => dup.to_string(),
    }
}

/// The fields read before the certificate, so that another schema version is refused as
/// such rather than as a shape error (every other key is skipped, not stored).
#[derive(Deserialize)]
struct Probe {
    format: Option<serde_json::Value>,
    schema_version: Option<serde_json::Value>,
    tool_version: Option<serde_json::Value>,
}

/// A dynamics expression nested deeper than `expr::MAX_NESTING` or longer than
/// `expr::MAX_EXPR_LEN` makes the file unreadable, like JSON beyond serde_json's recursion limit
/// (other parse errors are rejections at step 2).
fn nesting_limit(cert: &Certificate) -> Option<String> {
    let sys = &cert.model.system;
    let vars: Vec<String> = sys.states.iter().chain(&sys.inputs).cloned().collect();
    sys.dynamics.iter().enumerate().find_map(|(i, src)| {
        match crate::expr::parse(src, &vars, &sys.params) {
            Err(e) if e.is_reader_limit() => Some(format!(
                "field `model.system.dynamics[{i}]`: {e}\n{}",
                e.caret(src)
            )),
            _ => None,
        }
    })
}

/// Read and check a certificate file. `Err` means unreadable or not a certificate (exit 2): not
/// JSON, a key twice in one object, the wrong shape, a schema version this checker does not know
/// (`crate::version::unknown_schema`), or dynamics nested beyond the parser's limit; a
/// certificate of schema version 1, or with a JSON `null` where a number belongs (how serde_json
/// writes NaN and ±inf), is a rejection. A certificate written by a newer tool than this checker
/// carries a warning in `Report::warnings`.
pub fn check_file(path: &Path) -> Result<Report, String> {
    let text = std::fs::read_to_string(path).map_err(|e| format!("{}: {e}", path.display()))?;
    // Streaming throughout: the duplicate-key scan, the probe and the certificate read the text
    // directly into their structs; no `serde_json::Value` of the whole file is built unless the
    // file fails to read (then the DOM names the failing field).
    crate::json::check_unique_keys(&text)
        .map_err(|e| format!("{}: {}", path.display(), json_error(e)))?;
    let mut warnings: Vec<String> = Vec::new();
    if let Ok(p) = serde_json::from_str::<Probe>(&text) {
        let is_cert = p.format.as_ref().and_then(|f| f.as_str()) == Some("dosverify-certificate");
        let tool = p.tool_version.as_ref().and_then(|t| t.as_str());
        // Version pinning (`crate::version`): a newer tool is a warning, an unknown schema
        // unreadable.
        if is_cert {
            warnings.extend(tool.and_then(crate::version::newer_tool_warning));
        }
        if let Some(v) = p.schema_version.as_ref().and_then(|v| v.as_u64()) {
            if is_cert {
                if let Some(e) = crate::version::unknown_schema(v, tool) {
                    return Err(format!("{}: {e}", path.display()));
                }
                if !READ_CERT_SCHEMAS.iter().any(|&r| u64::from(r) == v) {
                    let mut rep = Report::rejected(version_refusal(v));
                    rep.warnings.extend(warnings);
                    return Ok(rep);
                }
            }
        }
    }
    let warned = |mut rep: Report| {
        rep.warnings.extend(warnings.iter().cloned());
        rep
    };
    match serde_json::from_str::<Certificate>(&text) {
        Ok(cert) => {
            drop(text);
            if let Some(e) = nesting_limit(&cert) {
                return Err(format!("{}: {e}", path.display()));
            }
            Ok(warned(super::check(&cert)))
        }
        Err(e) => {
            let value: serde_json::Value = serde_json::from_str(&text)
                .map_err(|e| format!("{}: not JSON: {e}", path.display()))?;
            if !value.is_object() {
                let what = match &value {
                    serde_json::Value::Null => "null",
                    serde_json::Value::Bool(_) => "a boolean",
                    serde_json::Value::Number(_) => "a number",
                    serde_json::Value::String(_) => "a string",
                    serde_json::Value::Array(_) => "an array",
                    serde_json::Value::Object(_) => "an object",
                };
                return Err(format!(
                    "{}: not a certificate: the file holds {what}, not an object",
                    path.display()
                ));
            }
            let mut at = None;
            find_null(&value, String::new(), &mut at);
            if let Some(p) = at {
                return Ok(warned(Report::rejected(format!(
                    "non-finite number at {p} (JSON null: NaN and ±inf are written as null)"
                ))));
            }
            // A node or leaf field that does not read: name its path.
            if let Some((at, msg)) = crate::nodes::locate(&value) {
                return Err(format!("{}: field `{at}`: {msg}", path.display()));
            }
            Err(format!("{}: not a certificate: {e}", path.display()))
        }
    }
}

fn find_null(v: &serde_json::Value, path: String, at: &mut Option<String>) {
    if at.is_some() {
        return;
    }
    match v {
        serde_json::Value::Null => {
            *at = Some(if path.is_empty() {
                "(top)".into()
            } else {
                path
            })
        }
        serde_json::Value::Array(a) => {
            for (i, x) in a.iter().enumerate() {
                find_null(x, format!("{path}[{i}]"), at);
            }
        }
        serde_json::Value::Object(o) => {
            for (k, x) in o {
                // Informational free-form sections may hold nulls legitimately; a leaf's
                // fields other than `u` and `x` hold no floats, so a null there is a type error
                // (unreadable, named by `nodes::locate`), not a non-finite number.
                let info = matches!(k.as_str(), "training" | "settings" | "certification")
                    || (k == "baseline" && path.ends_with("system"))
                    || (path.ends_with(']')
                        && (path.contains(".nodes[") || path.contains(".leaves["))
                        && k != "u"
                        && k != "x");
                if !info {
                    let p = if path.is_empty() {
                        k.clone()
                    } else {
                        format!("{path}.{k}")
                    };
                    find_null(x, p, at);
                }
            }
        }
        _ => {}
    }
}

/// Lower-case hex SHA-256 of the compact serde_json serialization of the model.
pub fn model_sha256(model: &ModelFile) -> String {
    let bytes = serde_json::to_vec(model).unwrap_or_default();
    let d = Sha256::digest(&bytes);
    d.iter().map(|b| format!("{b:02x}")).collect()
}

/// Step 1 on a certificate in memory.
pub(super) fn check(cert: &Certificate, facts: &mut Vec<String>) -> Result<(), String> {
    if cert.format != "dosverify-certificate" {
        return Err(format!(
            "format: \"{}\" is not \"dosverify-certificate\"",
            cert.format
        ));
    }
    if !READ_CERT_SCHEMAS.contains(&cert.schema_version) {
        return Err(version_refusal(cert.schema_version as u64));
    }
    let model = &cert.model;
    if model.format != "dosverify-model" || model.schema_version != MODEL_SCHEMA_VERSION {
        return Err(format!(
            "model: format \"{}\" version {} is not \"dosverify-model\" version {MODEL_SCHEMA_VERSION}",
            model.format, model.schema_version
        ));
    }
    if model.embedding != "hyper-interval" {
        return Err(format!(
            "model.embedding \"{}\" is not \"hyper-interval\"",
            model.embedding
        ));
    }
    if let Some(e) = finiteness(cert) {
        return Err(e);
    }
    let h = model_sha256(model);
    if h != cert.model_sha256 {
        return Err(format!(
            "model_sha256 {} does not match the embedded model (SHA-256 {h})",
            cert.model_sha256
        ));
    }
    facts.push(format!(
        "certificate schema_version {}, every number finite, model SHA-256 {h} matches",
        cert.schema_version
    ));
    Ok(())
}

/// The first non-finite number, by path.
struct Fin<'a> {
    first: &'a mut Option<String>,
}

impl Fin<'_> {
    fn f(&mut self, path: impl FnOnce() -> String, v: f64) {
        if self.first.is_none() && !v.is_finite() {
            *self.first = Some(format!("non-finite number at {}: {v}", path()));
        }
    }
    fn v(&mut self, path: &str, v: &[f64]) {
        for (i, x) in v.iter().enumerate() {
            self.f(|| format!("{path}[{i}]"), *x);
        }
    }
    fn m(&mut self, path: &str, v: &[Vec<f64>]) {
        for (i, r) in v.iter().enumerate() {
            self.v(&format!("{path}[{i}]"), r);
        }
    }
    fn b(&mut self, path: &str, v: &[[f64; 2]]) {
        for (i, r) in v.iter().enumerate() {
            self.v(&format!("{path}[{i}]"), r);
        }
    }
    fn part(&mut self, path: &str, p: &Partition) {
        self.b(&format!("{path}.region"), &p.region);
        for (i, nd) in p.nodes.iter().enumerate() {
            if let Node::Leaf(l) = nd {
                if let Some(u) = &l.u {
                    self.v(&format!("{path}.nodes[{i}].u"), u);
                }
                if let Some(x) = &l.x {
                    self.v(&format!("{path}.nodes[{i}].x"), x);
                }
            }
        }
    }
}

fn finiteness(c: &Certificate) -> Option<String> {
    let mut first = None;
    let mut f = Fin { first: &mut first };
    let m = &c.model;
    for (k, v) in &m.system.params {
        f.f(|| format!("model.system.params.{k}"), *v);
    }
    f.b("model.system.input_box", &m.system.input_box);
    f.b("model.system.domain", &m.system.domain);
    if let Some(eq) = &m.system.equilibrium {
        f.v("model.system.equilibrium.x", &eq.x);
        f.v("model.system.equilibrium.u", &eq.u);
    }
    f.f(|| "model.alpha.scale".into(), m.alpha.scale);
    let bl = &m.baseline;
    f.m("model.baseline.p", &bl.p);
    f.m("model.baseline.k", &bl.k);
    for (name, v) in [
        ("c1", bl.c1),
        ("kappa", bl.kappa),
        ("c2", bl.c2),
        ("delta_nu", bl.delta_nu),
        ("c2_grid", bl.c2_grid.unwrap_or(0.0)),
    ] {
        f.f(|| format!("model.baseline.{name}"), v);
    }
    for (l, ls) in m.network.layers.iter().enumerate() {
        f.m(&format!("model.network.layers[{l}].weights"), &ls.weights);
        f.v(&format!("model.network.layers[{l}].biases"), &ls.biases);
    }
    let t = &c.theorem;
    f.v("theorem.x_eq", &t.x_eq);
    f.v("theorem.u_eq", &t.u_eq);
    f.m("theorem.p", &t.p);
    f.m("theorem.k", &t.k);
    for (name, v) in [
        ("c1", t.c1),
        ("kappa", t.kappa),
        ("c2", t.c2),
        ("delta_nu", t.delta_nu),
        ("omega1", t.omega1),
        ("omega2", t.omega2),
        ("delta_omega", t.delta_omega),
    ] {
        f.f(|| format!("theorem.{name}"), v);
    }
    f.b("theorem.centre", &t.centre);
    if let crate::schema::FixedPoint::Krawczyk { y } = &t.fixed_point {
        f.m("theorem.fixed_point.y", y);
    }
    let cd = &c.conditions;
    f.v("conditions.c1.local_radius", &cd.c1.local_radius);
    f.part("conditions.c1.partition", &cd.c1.partition);
    f.part("conditions.c2", &cd.c2);
    f.part("conditions.c3", &cd.c3);
    f.part("conditions.c4", &cd.c4);
    if let Some(c5) = &cd.c5 {
        f.part("conditions.c5", c5);
    }
    let s = &c.summary;
    for (name, v) in [
        ("omega1", s.omega1),
        ("omega2", s.omega2),
        ("c1", s.c1),
        ("c2", s.c2),
        ("omega_volume_fraction", s.omega_volume_fraction),
        ("certified_volume_fraction", s.certified_volume_fraction),
        ("estimated_volume_fraction", s.estimated_volume_fraction),
        ("ellipsoid_volume_fraction", s.ellipsoid_volume_fraction),
    ] {
        f.f(|| format!("summary.{name}"), v);
    }
    if let Some(e) = &s.extension {
        f.f(
            || "summary.extension.reach_volume_fraction".into(),
            e.reach_volume_fraction,
        );
    }
    for (k, cs) in &s.conditions {
        f.f(
            || format!("summary.conditions.{k}.target_level"),
            cs.target_level,
        );
        f.f(
            || format!("summary.conditions.{k}.certified_level"),
            cs.certified_level,
        );
    }
    for (i, r) in c.unproved.iter().enumerate() {
        f.v(&format!("unproved[{i}].lo"), &r.lo);
        f.v(&format!("unproved[{i}].hi"), &r.hi);
        f.f(|| format!("unproved[{i}].forced_level"), r.forced_level);
    }
    first
}
