//! Certifier: proves conditions C1–C4 of `DESIGN.md` for a trained model and writes the
//! certificate of `certs/SCHEMA.md`. Guarantees: levels are chosen by sampling (hints) and then
//! proved by branch-and-bound; whatever is not proved shrinks the level it would have violated
//! (so the certificate stays true) and is listed as unproved; the certificate is a pure function
//! of the model and the settings (no timings inside, byte-identical for any thread count).

pub mod conditions;
pub mod lp;
pub mod net;

use crate::baseline::{self, BaselineSettings};
use crate::bnb::{self, BnbNode, Budget, Outcome, Verdict};
use crate::error::{CliError, InputError};
use crate::interval::{round, volume_down, Interval};
use crate::schema::{
    Certificate, ConditionSummary, Conditions, ModelFile, Node, Partition, Summary, Theorem,
    CERT_SCHEMA_VERSION,
};
use crate::system::System;
use conditions::{nu_point, C3, C4};
use net::StateNet;
use rand::{Rng, SeedableRng};
use serde::{Deserialize, Serialize};
use sha2::{Digest, Sha256};
use std::collections::BTreeMap;
use std::path::PathBuf;
use std::time::Instant;

/// Settings of `dosverify certify` (the `"certification"` section of the system file; flags
/// override).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct CertifySettings {
    /// Required decrease of `ω` per step on the band (C4).
    pub delta_omega: f64,
    /// Fixed `ω1` (otherwise chosen by sampling, then proved).
    pub omega1: Option<f64>,
    /// Fixed target `ω2` (otherwise chosen by sampling, then proved or shrunk).
    pub omega2: Option<f64>,
    /// Fraction of the sampled level that is targeted (the rest is room for the proof).
    pub level_backoff: f64,
    /// Depth limits of the bisection trees (deterministic budgets).
    pub max_depth_c3: usize,
    pub max_depth_c4: usize,
    /// Grid points per input for witness candidates.
    pub u_grid: usize,
    /// Candidates bounded per box.
    pub tries: usize,
    /// Depth from which failing box centres are tested for proved counterexamples.
    pub refute_depth: usize,
    /// Depth from which an LP (HiGHS) proposes witnesses for boxes the grid candidates miss.
    pub lp_depth: usize,
    /// Depth to which C4 bisects boxes straddling `ω2`, for a tight certified volume (0: off;
    /// `None`: `3(n + 4)`, i.e. 18 in 2-D, 21 in 3-D, capped at `max_depth_c4`). The
    /// certificate records the resolved value.
    pub volume_depth: Option<usize>,
    /// Points for level sampling and the Monte Carlo volume estimate.
    pub samples: usize,
    pub seed: u64,
    /// Wall-clock limit per condition in seconds (breaks run-to-run identity when hit).
    pub time_limit_s: Option<f64>,
    /// Searches per level (each failing pass shrinks the level and searches again).
    pub passes: usize,
}

impl Default for CertifySettings {
    fn default() -> Self {
        CertifySettings {
            delta_omega: 1e-4,
            omega1: None,
            omega2: None,
            level_backoff: 0.98,
            max_depth_c3: 26,
            max_depth_c4: 26,
            u_grid: 11,
            tries: 3,
            refute_depth: 14,
            lp_depth: 16,
            volume_depth: None,
            samples: 40_000,
            seed: 0,
            time_limit_s: None,
            passes: 3,
        }
    }
}

impl CertifySettings {
    /// Reject settings that cannot work, naming the field.
    pub fn validate(&self, file: &str) -> Result<(), InputError> {
        let field = |f: &str, m: &str| Err(InputError::new(file, format!("certification.{f}"), m));
        if !(self.delta_omega.is_finite() && self.delta_omega > 0.0) {
            return field("delta_omega", "must be a positive finite number");
        }
        for (name, v) in [("omega1", self.omega1), ("omega2", self.omega2)] {
            if let Some(v) = v {
                if !v.is_finite() {
                    return field(name, "must be finite");
                }
            }
        }
        if !(self.level_backoff > 0.0 && self.level_backoff <= 1.0) {
            return field("level_backoff", "must be in (0, 1]");
        }
        if self.max_depth_c3 == 0 || self.max_depth_c3 > 60 {
            return field("max_depth_c3", "must be in 1..=60");
        }
        if self.max_depth_c4 == 0 || self.max_depth_c4 > 60 {
            return field("max_depth_c4", "must be in 1..=60");
        }
        if self.volume_depth.is_some_and(|d| d > self.max_depth_c4) {
            return field("volume_depth", "must not exceed max_depth_c4");
        }
        if self.u_grid < 2 {
            return field("u_grid", "must be at least 2");
        }
        if self.tries == 0 {
            return field("tries", "must be at least 1");
        }
        if self.passes == 0 || self.passes > 10 {
            return field("passes", "must be in 1..=10");
        }
        if self.samples < 100 {
            return field("samples", "must be at least 100");
        }
        if let Some(t) = self.time_limit_s {
            if !(t.is_finite() && t > 0.0) {
                return field("time_limit_s", "must be a positive number of seconds");
            }
        }
        Ok(())
    }
}

/// A region the certifier could not prove (the schema's record).
pub use crate::schema::UnprovedRegion as Unproved;

/// At most this many unproved boxes per condition are listed (the most level-limiting first);
/// the count of the rest is reported.
pub const MAX_LISTED: usize = 100;

/// Everything `certify` produces: the certificate plus run facts that stay out of it.
pub struct CertifyOutcome {
    pub cert: Certificate,
    pub unproved: Vec<Unproved>,
    /// Seconds per stage.
    pub timings: Vec<(String, f64)>,
    /// Leaves per second per condition.
    pub rates: Vec<(String, f64)>,
}

fn domain_of(sys: &System) -> Vec<Interval> {
    sys.domain.clone()
}

/// Sample `count` points uniformly in `X` (deterministic for the seed).
fn sample_points(sys: &System, count: usize, seed: u64) -> Vec<Vec<f64>> {
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(seed);
    (0..count)
        .map(|_| {
            sys.domain
                .iter()
                .map(|d| rng.gen_range(d.lo..=d.hi))
                .collect()
        })
        .collect()
}

/// Lower end strictly below `m` with the certifier's slack (so the checker sees `ω_lo > level`).
fn strictly_below(m: f64) -> f64 {
    let s = m - 2.0 * (conditions::SLACK_ABS + conditions::SLACK_REL * m.abs());
    round::down(s)
}

fn budget(depth: usize, settings: &CertifySettings) -> Budget {
    Budget {
        max_depth: depth,
        time_limit: settings
            .time_limit_s
            .map(std::time::Duration::from_secs_f64),
        stop_on_failure: false,
    }
}

fn progress(quiet: bool, msg: &str) -> Option<indicatif::ProgressBar> {
    if quiet {
        return None;
    }
    let pb = indicatif::ProgressBar::new_spinner();
    pb.set_style(
        indicatif::ProgressStyle::with_template(
            "{spinner} {msg} {pos} leaves ({per_sec}) {elapsed}",
        )
        .expect("template"),
    );
    pb.set_message(msg.to_string());
    Some(pb)
}

fn failures<W>(out: &Outcome<W>) -> Vec<(Vec<Interval>, &Verdict<W>)> {
    out.partition_nodes
        .iter()
        .filter_map(|n| match n {
            BnbNode::Leaf { lo, hi, verdict } if verdict.is_failure() => Some((
                lo.iter()
                    .zip(hi)
                    .map(|(a, b)| Interval::new(*a, *b))
                    .collect(),
                verdict,
            )),
            _ => None,
        })
        .collect()
}

/// Record the failing leaves of a pass; returns the least ω lower bound among them (`inf` if
/// none).
fn record_failures<W>(
    net: &StateNet,
    out: &Outcome<W>,
    condition: &str,
    list: &mut Vec<Unproved>,
) -> f64 {
    let mut least = f64::INFINITY;
    for (b, v) in failures(out) {
        let lo = net.bounds(&b).lo;
        least = least.min(lo);
        list.push(Unproved {
            condition: condition.into(),
            lo: b.iter().map(|i| i.lo).collect(),
            hi: b.iter().map(|i| i.hi).collect(),
            kind: v.kind().into(),
            why: why_of(v),
            forced_level: lo,
        });
    }
    least
}

/// Keep, per condition, the `MAX_LISTED / 2` most level-limiting boxes (lowest forced level, of
/// any kind: these are the ones that set the certified level), then fill up to `MAX_LISTED` with
/// the most level-limiting refuted boxes, then with the rest; listed by forced level, in a
/// deterministic order.
fn trim_unproved(mut list: Vec<Unproved>) -> Vec<Unproved> {
    let key = |a: &Unproved, b: &Unproved| {
        a.condition
            .cmp(&b.condition)
            .then(a.forced_level.total_cmp(&b.forced_level))
            .then((b.kind == "refuted").cmp(&(a.kind == "refuted")))
            .then(
                a.lo.iter()
                    .zip(&b.lo)
                    .map(|(x, y)| x.total_cmp(y))
                    .find(|o| o.is_ne())
                    .unwrap_or(std::cmp::Ordering::Equal),
            )
    };
    list.sort_by(key);
    let mut out = Vec::new();
    let mut by_cond: BTreeMap<String, Vec<Unproved>> = BTreeMap::new();
    for u in list {
        by_cond.entry(u.condition.clone()).or_default().push(u);
    }
    for (_, all) in by_cond {
        let (head, rest) = all.split_at(all.len().min(MAX_LISTED / 2));
        let mut keep: Vec<Unproved> = head.to_vec();
        let room = MAX_LISTED - keep.len();
        let (refuted, other): (Vec<&Unproved>, Vec<&Unproved>) =
            rest.iter().partition(|u| u.kind == "refuted");
        keep.extend(refuted.into_iter().chain(other).take(room).cloned());
        keep.sort_by(key);
        out.extend(keep);
    }
    out
}

fn why_of<W>(v: &Verdict<W>) -> String {
    match v {
        Verdict::Unknown(w) => w.clone(),
        Verdict::Refuted { why, .. } => why.clone(),
        _ => String::new(),
    }
}

/// Counts per leaf kind in a partition.
pub fn leaf_counts(p: &Partition) -> BTreeMap<String, u64> {
    let mut m = BTreeMap::new();
    for n in &p.nodes {
        if let Node::Leaf(l) = n {
            *m.entry(l.t.clone()).or_insert(0) += 1;
        }
    }
    m
}

fn condition_summary(p: &Partition, target: f64, certified: f64) -> ConditionSummary {
    let c = leaf_counts(p);
    let get = |k: &str| c.get(k).copied().unwrap_or(0);
    let status = if get("refuted") > 0 {
        "refuted"
    } else if get("unknown") > 0 {
        "partial"
    } else {
        "proved"
    };
    ConditionSummary {
        status: status.into(),
        proved: get("proved") + get("local"),
        excluded: get("excluded"),
        unknown: get("unknown"),
        refuted: get("refuted"),
        target_level: target,
        certified_level: certified,
    }
}

/// SHA-256 (hex) of the compact JSON serialization of the model, as SCHEMA.md defines it.
pub fn model_hash(model: &ModelFile) -> String {
    let bytes = serde_json::to_vec(model).expect("model serializes");
    let d = Sha256::digest(&bytes);
    d.iter().map(|b| format!("{b:02x}")).collect()
}

/// Sound lower bound on `vol{e : eᵀPe ≤ c} = V_n c^{n/2} / sqrt(det P)` (interval Cholesky:
/// `det P = Π L_ii²`; `V_n` by `V_n = V_{n−2}·2π/n` with the f64 `π`, which is below `π`).
pub fn ellipsoid_volume_lower(p: &[Vec<f64>], c: f64) -> f64 {
    let n = p.len();
    let Some(l) = crate::baseline::linalg::interval_cholesky(&crate::baseline::linalg::to_imat(p))
    else {
        return 0.0;
    };
    let mut v = Interval::point(if n.is_multiple_of(2) { 1.0 } else { 2.0 });
    let mut k = if n.is_multiple_of(2) { 2 } else { 3 };
    while k <= n {
        v = v * Interval::point(2.0 * std::f64::consts::PI) / Interval::point(k as f64);
        k += 2;
    }
    let sqrt_det = (0..n).fold(Interval::ONE, |d, i| d * l[i][i]);
    let cn = (0..n).fold(Interval::ONE, |a, _| a * Interval::point(c).sqrt());
    let r = v * cn / sqrt_det;
    if r.lo.is_finite() {
        r.lo.max(0.0)
    } else {
        0.0
    }
}

/// Volume of the unit ball in `n` dimensions.
fn unit_ball(n: usize) -> f64 {
    match n {
        0 => 1.0,
        1 => 2.0,
        _ => unit_ball(n - 2) * 2.0 * std::f64::consts::PI / n as f64,
    }
}

/// Prove C1–C4 for `model` and build the certificate.
pub fn certify(
    model: &ModelFile,
    settings: &CertifySettings,
    baseline_settings: &BaselineSettings,
    quiet: bool,
) -> Result<CertifyOutcome, CliError> {
    let t_all = Instant::now();
    let mut timings = Vec::new();
    let mut rates = Vec::new();
    let sys = System::from_spec(model.system.clone(), "model.system")?;
    let n = sys.n;
    let mut settings = settings.clone();
    settings.volume_depth = Some(
        settings
            .volume_depth
            .unwrap_or((3 * (n + 4)).min(settings.max_depth_c4)),
    );
    let settings = &settings;
    let net =
        StateNet::new(&model.network, n).map_err(|e| InputError::new("model", "network", e))?;
    let p = model.baseline.p.clone();
    let k = model.baseline.k.clone();

    // C1 and C2: re-proved from the model's P and K.
    let t = Instant::now();
    let base = baseline::prove_for(&sys, &p, &k, baseline_settings)?;
    timings.push(("c1+c2".to_string(), t.elapsed().as_secs_f64()));
    let c1 = base.spec.c1;
    let c2 = base.spec.c2;
    let kappa = base.spec.kappa;
    let delta_nu = base.spec.delta_nu;
    if !(c1 > 0.0 && c2 >= c1) {
        return Err(CliError::Failed(format!(
            "the baseline proved no ellipsoid (c1 = {c1}, c2 = {c2}): nothing to build on"
        )));
    }

    // Level hints from sampling.
    let pts = sample_points(&sys, settings.samples, settings.seed);
    let omegas: Vec<f64> = pts.iter().map(|x| net.eval(x)).collect();
    let x_eq = sys.x_eq.clone();
    let omega1_sampled = pts
        .iter()
        .zip(&omegas)
        .filter(|(x, _)| nu_point(&p, &x_eq, x) > c2)
        .map(|(_, w)| *w)
        .fold(f64::INFINITY, f64::min);
    let omega1_target = settings
        .omega1
        .unwrap_or(omega1_sampled * settings.level_backoff);
    let omega1_target = if omega1_target.is_finite() {
        omega1_target
    } else {
        omegas.iter().fold(f64::NEG_INFINITY, |a, &b| a.max(b))
    };

    // C3: search at the target level; every failing box forces the level strictly below its
    // ω lower bound, and the search is repeated at the shrunk level so that the certificate's
    // partition is clean (the failures of earlier passes are reported as unproved).
    let t = Instant::now();
    let region = domain_of(&sys);
    let mut unproved = Vec::new();
    let mut omega1 = omega1_target;
    let mut out3 = None;
    let mut leaves3 = 0u64;
    let c3_at = |omega1: f64| C3 {
        net: &net,
        p: &p,
        x_eq: &x_eq,
        c2,
        omega1,
    };
    for pass in 0..settings.passes {
        let c3 = c3_at(omega1);
        let pb = progress(quiet, &format!("C3 pass {} (ω ≤ ω1 ⇒ ν ≤ c2)", pass + 1));
        let out = bnb::solve(
            &c3,
            &region,
            &budget(settings.max_depth_c3, settings),
            pb.as_ref(),
        );
        if let Some(pb) = pb {
            pb.finish_and_clear();
        }
        leaves3 += out.stats.leaves();
        let fails = record_failures(&net, &out, "C3", &mut unproved);
        let clean = fails.is_infinite();
        if !clean {
            omega1 = omega1.min(strictly_below(fails));
        }
        out3 = Some(out);
        if clean {
            break;
        }
    }
    let out3 = out3.expect("at least one pass");
    let mut part3 = bnb::to_partition_with(&region, &out3, |_: &()| Vec::new(), |_, _, _| {});
    let dt = t.elapsed().as_secs_f64();
    timings.push(("c3".to_string(), dt));
    rates.push(("c3".to_string(), leaves3 as f64 / dt.max(1e-9)));

    // ω2 hint: the smallest sampled ω in the band where no grid input decreases ω by 2δω.
    let grid = baseline::levels::input_grid(&sys.input_box, settings.u_grid);
    let mut omega2_sampled = f64::INFINITY;
    let mut y = vec![0.0; n];
    for (x, &w) in pts.iter().zip(&omegas) {
        if w <= omega1 || w >= omega2_sampled {
            continue;
        }
        let ok = grid.iter().any(|u| {
            sys.step(x, u, &mut y);
            sys.in_domain(&y) && net.eval(&y) - w <= -2.0 * settings.delta_omega
        });
        if !ok {
            omega2_sampled = w;
        }
    }
    let omega_max = omegas.iter().fold(f64::NEG_INFINITY, |a, &b| a.max(b));
    let omega2_target = settings.omega2.unwrap_or_else(|| {
        if omega2_sampled.is_finite() {
            omega1 + (omega2_sampled - omega1) * settings.level_backoff
        } else {
            omega_max
        }
    });
    let omega2_target = omega2_target.max(omega1);

    // C4, with the same shrink-and-repeat scheme as C3.
    let c4_at = |omega1: f64, omega2: f64| C4 {
        net: &net,
        sys: &sys,
        omega1,
        omega2,
        delta_omega: settings.delta_omega,
        candidates: grid.clone(),
        tries: settings.tries,
        refute_depth: settings.refute_depth,
        lp_depth: settings.lp_depth,
        volume_depth: settings.volume_depth.unwrap_or(0),
    };
    let t = Instant::now();
    let mut omega2 = omega2_target;
    let mut out4 = None;
    let mut leaves4 = 0u64;
    let mut last_clean = false;
    let mut lowered_omega1 = false;
    // A collapse of the band (ω1 lowered) earns the passes of a fresh level search.
    let mut pass_limit = settings.passes;
    let mut pass = 0;
    while pass < pass_limit {
        if lowered_omega1 && pass_limit == settings.passes {
            pass_limit += settings.passes;
        }
        lowered_omega1 = false;
        let c4 = c4_at(omega1, omega2);
        let pb = progress(
            quiet,
            &format!("C4 pass {} (ω decreases on ω1 ≤ ω ≤ ω2)", pass + 1),
        );
        let out = bnb::solve(
            &c4,
            &region,
            &budget(settings.max_depth_c4, settings),
            pb.as_ref(),
        );
        if let Some(pb) = pb {
            pb.finish_and_clear();
        }
        leaves4 += out.stats.leaves();
        let fails = record_failures(&net, &out, "C4", &mut unproved);
        let clean = fails.is_infinite();
        last_clean = clean;
        if !clean {
            omega2 = omega2.min(strictly_below(fails));
            if omega2 < omega1 {
                lowered_omega1 = true;
                // The band collapses: lower ω1 with it. C3 stays valid for a smaller ω1 (its
                // leaves are excluded above the old ω1 or inside E_c2), and the next pass
                // proves C4 on the level set {ω = ω2} at the new, lower level.
                omega1 = omega2;
            }
        }
        out4 = Some(out);
        pass += 1;
        if clean {
            break;
        }
    }
    let mut out4 = out4.expect("at least one pass");
    if !last_clean && lowered_omega1 {
        // No band could be proved (the last pass lowered ω1 after it ran, so its "below ω1"
        // leaves are void). Fall back to the empty band below the least value of ω on X: C3 and
        // C4 hold vacuously, D = E_c2 (C1 and C2 are proved), and the certificate stays valid.
        // The failures stay listed as unproved and the summary shows the levels' collapse.
        let floor = strictly_below(net.bounds(&region).lo);
        omega1 = floor;
        omega2 = floor;
        let c3 = c3_at(omega1);
        let out = bnb::solve(&c3, &region, &budget(settings.max_depth_c3, settings), None);
        part3 = bnb::to_partition_with(&region, &out, |_: &()| Vec::new(), |_, _, _| {});
        let c4 = c4_at(omega1, omega2);
        out4 = bnb::solve(&c4, &region, &budget(settings.max_depth_c4, settings), None);
        if !quiet {
            eprintln!(
                "warning: C4 could not be proved on any band ({} unproved boxes); the certificate \
                 falls back to D = E_c2 (ω1 = ω2 = {floor:.6}, below ω on all of X)",
                unproved.iter().filter(|u| u.condition == "C4").count()
            );
        }
    }
    // Mark leaves inside {ω ≤ ω2} for the volume bound.
    let mut vol_d = 0.0;
    let mut vol_d_out = 0.0;
    let part4 = bnb::to_partition_with(
        &region,
        &out4,
        |u: &Vec<f64>| u.clone(),
        |b, _, leaf| {
            // In D = {ω ≤ ω2} ∪ E_c2: inside the ellipsoid by ν, or below ω2 by ω.
            let inside_ellipsoid = conditions::nu_box(&p, &x_eq, b).hi
                <= c2 - conditions::SLACK_ABS - conditions::SLACK_REL * c2;
            let w = net.bounds(b);
            if inside_ellipsoid
                || w.hi <= omega2 - conditions::SLACK_ABS - conditions::SLACK_REL * omega2.abs()
            {
                leaf.d = Some(true);
                vol_d = round::add_down(vol_d, volume_down(b));
                let outside = conditions::nu_box(&p, &x_eq, b).lo
                    > c2 + conditions::SLACK_ABS + conditions::SLACK_REL * c2;
                if outside {
                    vol_d_out = round::add_down(vol_d_out, volume_down(b));
                }
            }
        },
    );
    let dt = t.elapsed().as_secs_f64();
    timings.push(("c4".to_string(), dt));
    rates.push(("c4".to_string(), leaves4 as f64 / dt.max(1e-9)));
    let unproved = trim_unproved(unproved);
    // Two sound lower bounds on vol(D): the d-leaves, or E_c2 itself plus the d-leaves wholly
    // outside it (disjoint from E_c2). The larger is claimed (and re-checked).
    let vol_x_up = crate::interval::volume_up(&region);
    let e_vol = ellipsoid_volume_lower(&p, c2);
    let frac_leaves = round::div_down(vol_d, vol_x_up);
    let frac_ellipsoid = round::div_down(round::add_down(e_vol, vol_d_out), vol_x_up);
    let certified_fraction = round::down(frac_leaves.max(frac_ellipsoid) * (1.0 - 1e-9));

    // Estimates (not claims).
    let in_d = pts
        .iter()
        .zip(&omegas)
        .filter(|(x, w)| **w <= omega2 || nu_point(&p, &x_eq, x) <= c2)
        .count();
    let estimated = in_d as f64 / pts.len() as f64;
    let det = nalgebra::DMatrix::from_fn(n, n, |i, j| p[i][j]).determinant();
    let ellipsoid = unit_ball(n) * c2.powf(n as f64 / 2.0) / det.sqrt() / sys.domain_volume();

    let c1_summary = condition_summary(&base.c1_proof.partition, base.spec.c1, c1);
    let c2_summary = condition_summary(&base.c2_proof, base.spec.c2, c2);
    let mut conds = BTreeMap::new();
    conds.insert("c1".to_string(), c1_summary);
    conds.insert("c2".to_string(), c2_summary);
    conds.insert(
        "c3".to_string(),
        condition_summary(&part3, omega1_target, omega1),
    );
    conds.insert(
        "c4".to_string(),
        condition_summary(&part4, omega2_target, omega2),
    );

    let cert = Certificate {
        format: "dosverify-certificate".into(),
        schema_version: CERT_SCHEMA_VERSION,
        tool_version: crate::TOOL_VERSION.into(),
        model_sha256: model_hash(model),
        model: model.clone(),
        settings: serde_json::json!({
            "certification": settings,
            "baseline": baseline_settings,
        }),
        theorem: Theorem {
            x_eq: sys.x_eq.clone(),
            u_eq: sys.u_eq.clone(),
            p: p.clone(),
            k: k.clone(),
            c1,
            kappa,
            c2,
            delta_nu,
            omega1,
            omega2,
            delta_omega: settings.delta_omega,
        },
        conditions: Conditions {
            c1: base.c1_proof.clone(),
            c2: base.c2_proof.clone(),
            c3: part3,
            c4: part4,
        },
        unproved: unproved.clone(),
        summary: Summary {
            omega1,
            omega2,
            c1,
            c2,
            certified_volume_fraction: certified_fraction,
            estimated_volume_fraction: estimated,
            ellipsoid_volume_fraction: ellipsoid,
            conditions: conds,
        },
    };
    timings.push(("total".to_string(), t_all.elapsed().as_secs_f64()));
    Ok(CertifyOutcome {
        cert,
        unproved,
        timings,
        rates,
    })
}

#[derive(clap::Args, Debug)]
pub struct CertifyArgs {
    /// Model file written by `dosverify train`.
    pub file: PathBuf,
    /// Where to write the certificate.
    #[arg(short = 'o', long, default_value = "cert.json")]
    pub output: PathBuf,
    /// Required decrease of ω per step (overrides the model's certification settings).
    #[arg(long)]
    pub delta_omega: Option<f64>,
    /// Depth limit of the C4 bisection tree.
    #[arg(long)]
    pub max_depth: Option<usize>,
    /// Depth to which C4 bisects boxes straddling ω2 (tightens the certified volume; 0: off).
    #[arg(long)]
    pub volume_depth: Option<usize>,
    /// Seed for level sampling and the Monte Carlo estimate.
    #[arg(long)]
    pub seed: Option<u64>,
    /// No progress output.
    #[arg(long)]
    pub quiet: bool,
    /// Also write run facts (timings, unproved boxes) to this JSON file.
    #[arg(long)]
    pub facts: Option<PathBuf>,
}

/// Settings from the model's embedded system file (`certification` and `baseline` sections).
pub fn settings_from_model(
    model: &ModelFile,
    file: &str,
) -> Result<(CertifySettings, BaselineSettings), InputError> {
    let cs: CertifySettings =
        crate::error::parse_section(model.system.certification.as_ref(), file, "certification")?;
    let bs = BaselineSettings::from_spec(&model.system, file)?;
    Ok((cs, bs))
}

/// Print the outcome for a person.
pub fn print_outcome(out: &CertifyOutcome, path: &std::path::Path) {
    let s = &out.cert.summary;
    let th = &out.cert.theorem;
    println!("certificate  {}", path.display());
    println!(
        "levels       c1 = {:.6}  c2 = {:.6}  ω1 = {:.6}  ω2 = {:.6}  (κ = {}, δν = {:.1e}, δω = {:.1e})",
        th.c1, th.c2, th.omega1, th.omega2, th.kappa, th.delta_nu, th.delta_omega
    );
    for (name, c) in &s.conditions {
        println!(
            "{:<4} {:<8} proved {:>7}  excluded {:>7}  unknown {:>5}  refuted {:>5}  level {:.6} (target {:.6})",
            name.to_uppercase(),
            c.status,
            c.proved,
            c.excluded,
            c.unknown,
            c.refuted,
            c.certified_level,
            c.target_level
        );
    }
    println!(
        "volume       certified D ≥ {:.2}% of X (sound lower bound), estimated {:.2}%, ellipsoid E_c2 {:.2}%",
        100.0 * s.certified_volume_fraction,
        100.0 * s.estimated_volume_fraction,
        100.0 * s.ellipsoid_volume_fraction
    );
    let t: Vec<String> = out
        .timings
        .iter()
        .map(|(k, v)| format!("{k} {v:.2}s"))
        .collect();
    println!("time         {}", t.join(", "));
    let r: Vec<String> = out
        .rates
        .iter()
        .map(|(k, v)| format!("{k} {v:.0} leaves/s"))
        .collect();
    println!("rate         {}", r.join(", "));
    if out.unproved.is_empty() {
        println!("unproved     none");
    } else {
        println!(
            "unproved     {} boxes (the levels were shrunk below them):",
            out.unproved.len()
        );
        for u in out.unproved.iter().take(20) {
            let b: Vec<String> =
                u.lo.iter()
                    .zip(&u.hi)
                    .map(|(a, b)| format!("[{a:.4}, {b:.4}]"))
                    .collect();
            println!(
                "  {} {} {}  ω ≥ {:.6}: {}",
                u.condition,
                u.kind,
                b.join("×"),
                u.forced_level,
                u.why
            );
        }
        if out.unproved.len() > 20 {
            println!("  ... {} more (see --facts)", out.unproved.len() - 20);
        }
    }
}

pub fn run(args: &CertifyArgs) -> Result<(), CliError> {
    let file = args.file.display().to_string();
    let model: ModelFile = crate::error::read_json(&args.file)?;
    if model.format != "dosverify-model" {
        return Err(InputError::new(&file, "format", "not a dosverify model file").into());
    }
    let (mut cs, bs) = settings_from_model(&model, &file)?;
    if let Some(d) = args.delta_omega {
        cs.delta_omega = d;
    }
    if let Some(d) = args.max_depth {
        cs.max_depth_c4 = d;
    }
    if let Some(d) = args.volume_depth {
        cs.volume_depth = Some(d);
    }
    if let Some(s) = args.seed {
        cs.seed = s;
    }
    cs.validate(&file)?;
    let out = certify(&model, &cs, &bs, args.quiet)?;
    write_certificate(&out.cert, &args.output)?;
    print_outcome(&out, &args.output);
    if let Some(f) = &args.facts {
        let v = serde_json::json!({"timings": out.timings, "rates": out.rates, "unproved": out.unproved});
        std::fs::write(f, serde_json::to_string_pretty(&v).expect("json"))
            .map_err(|e| CliError::Failed(format!("cannot write {}: {e}", f.display())))?;
    }
    Ok(())
}

/// Write a certificate as compact JSON with one partition node per line (diff-friendly).
pub fn write_certificate(cert: &Certificate, path: &std::path::Path) -> Result<(), CliError> {
    let text = serde_json::to_string(cert).expect("certificate serializes");
    std::fs::write(path, text)
        .map_err(|e| CliError::Failed(format!("cannot write {}: {e}", path.display())))
}
