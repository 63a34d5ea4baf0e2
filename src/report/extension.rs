//! The backward-reachable extension C5 in the report: layer bands (one shade per band in the
//! DOS figure, one row per band in the tables), per-layer leaf counts and volumes, the frontier
//! that stayed unproved (`none` leaves touching a `reach` or `in_d` leaf) and the C5 section.
//! Guarantees: counts and volumes are recomputed here from the certificate's C5 tree (f64 sums,
//! informational); the proved volume of `D⁺` is quoted from the certificate's summary, whose
//! bound the checker verifies.

use super::render::{boxs, num, pct, vol, Block};
use crate::controller::Controller;
use crate::partition::Cert as Certificate;
use crate::partition::PartitionIndex;
use crate::schema::LeafKind;
use rayon::prelude::*;
use std::collections::BTreeMap;

/// At most this many bands of consecutive layers.
const MAX_BANDS: u32 = 8;

/// Consecutive C5 layers grouped into at most eight bands of `width = ⌈layers/8⌉` layers.
#[derive(Clone, Copy, Debug)]
pub(super) struct Bands {
    pub layers: u32,
    pub width: u32,
}

impl Bands {
    pub fn new(layers: u32) -> Bands {
        Bands {
            layers,
            width: layers.div_ceil(MAX_BANDS).max(1),
        }
    }

    /// The number of bands (0 without reach leaves).
    pub fn count(&self) -> usize {
        self.layers.div_ceil(self.width) as usize
    }

    /// The band of a layer `k ≥ 1`.
    pub fn band_of(&self, layer: u32) -> usize {
        let b = (layer.max(1) - 1) / self.width;
        (b as usize).min(self.count().saturating_sub(1))
    }

    /// The first and last layer of band `b`.
    pub fn range(&self, b: usize) -> (u32, u32) {
        let a = b as u32 * self.width + 1;
        // Saturating: the last band of u32::MAX layers ends at u32::MAX.
        (a, a.saturating_add(self.width - 1).min(self.layers))
    }

    /// "C5 layer 3" or "C5 layers 1–5".
    pub fn label(&self, b: usize) -> String {
        match self.range(b) {
            (a, c) if a == c => format!("C5 layer {a}"),
            (a, c) => format!("C5 layers {a}–{c}"),
        }
    }

    /// A sequential purple palette: dark for the layers next to D, light for the last.
    pub fn color(&self, b: usize) -> (u8, u8, u8) {
        const DARK: [f64; 3] = [106.0, 81.0, 163.0];
        const LIGHT: [f64; 3] = [222.0, 219.0, 238.0];
        let t = if self.count() <= 1 {
            0.4
        } else {
            b as f64 / (self.count() - 1) as f64
        };
        let c = |i: usize| (DARK[i] + t * (LIGHT[i] - DARK[i])).round() as u8;
        (c(0), c(1), c(2))
    }
}

/// What the C5 tree holds.
pub(super) struct ExtensionFacts {
    /// `(leaves, fraction of vol(X))` per layer that has a leaf.
    pub per_layer: BTreeMap<u32, (usize, f64)>,
    pub in_d: (usize, f64),
    pub none: (usize, f64),
    /// `none` leaves whose closed box meets a `reach` or `in_d` leaf, largest first.
    pub frontier: Vec<Vec<[f64; 2]>>,
}

impl ExtensionFacts {
    pub fn reach(&self) -> (usize, f64) {
        self.per_layer
            .values()
            .fold((0, 0.0), |(n, v), (a, b)| (n + a, v + b))
    }
}

/// Count the C5 leaves by kind and layer and find the frontier.
pub(super) fn analyse(idx: &PartitionIndex, layers: u32, xvol: f64) -> ExtensionFacts {
    let mut f = ExtensionFacts {
        // Sized by the leaves, not by `layers` (a number from the file, up to u32::MAX).
        per_layer: BTreeMap::new(),
        in_d: (0, 0.0),
        none: (0, 0.0),
        frontier: Vec::new(),
    };
    // The frontier test walks the tree once per `none` leaf: in parallel, with an early exit
    // (collecting every neighbour took ~100 s on a 6-D certificate of 666 k leaves). Only the
    // `none` leaves' boxes are collected (flat, `n` intervals each); the indexed collect keeps
    // their order, so the report does not depend on the threads.
    let n = idx.region.len();
    let mut none_boxes: Vec<[f64; 2]> = Vec::new();
    idx.for_each_leaf(|_, l, b| {
        let v = vol(b) / xvol;
        let slot = match l.t {
            LeafKind::Reach => {
                let k = l.k.unwrap_or(1).clamp(1, layers.max(1));
                f.per_layer.entry(k).or_insert((0, 0.0))
            }
            LeafKind::InD => &mut f.in_d,
            _ => &mut f.none,
        };
        slot.0 += 1;
        slot.1 += v;
        if l.t == LeafKind::None {
            none_boxes.extend_from_slice(b);
        }
    });
    let on_frontier: Vec<bool> = none_boxes
        .par_chunks(n.max(1))
        .map(|b| idx.any_intersecting(b, |m| matches!(m.t, LeafKind::Reach | LeafKind::InD)))
        .collect();
    for (b, frontier) in none_boxes.chunks(n.max(1)).zip(on_frontier) {
        if frontier {
            f.frontier.push(b.to_vec());
        }
    }
    f.frontier.sort_by(|a, c| vol(c).total_cmp(&vol(a)));
    f
}

/// The report's C5 section.
pub(super) fn section(
    b: &mut Vec<Block>,
    cert: &Certificate,
    ctrl: &Controller,
    facts: &ExtensionFacts,
    bands: &Bands,
) {
    let sm = &cert.summary;
    let layers = ctrl.extension_layers;
    b.push(Block::H(2, "The extension (C5)".into()));
    let how = if ctrl.m == 0 {
        "the boxes that the dynamics map, as a whole, into X and into D or into boxes of lower layers"
    } else {
        "the boxes from which one witness input (constant on the box) maps the whole box into X and into D or into boxes of lower layers"
    };
    if ctrl.extension_steps > layers {
        let steps = ctrl.extension_steps;
        b.push(Block::P(format!(
            "C5 adds to D {how}, or does so when held for the box's s steps (every state of the hold in X; the states in between need not lie in D⁺, so the controller holds the input), proved by interval arithmetic (the learned ω only ranks the candidate inputs). A state in a box of layer k is in D after at most the longest holds of layers 1..k, summed, so every state of D⁺ = D ∪ (reach boxes) is in D within **{steps}** steps ({layers} layers); D's controller takes over from there."
        )));
    } else {
        b.push(Block::P(format!(
            "C5 adds to D {how}, proved by interval arithmetic (the learned ω only ranks the candidate inputs). A state in a box of layer k is in D after at most k steps, so every state of D⁺ = D ∪ (reach boxes) is in D within extension_layers = **{layers}** steps; D's controller takes over from there."
        )));
    }
    let (reach_n, reach_v) = facts.reach();
    if layers == 0 {
        b.push(Block::P(
            "The certificate has a C5 tree but no reach leaf: D⁺ = D.".into(),
        ));
    } else {
        let mut rows = Vec::new();
        let mut cum = 0.0;
        for band in 0..bands.count() {
            let (a, c) = bands.range(band);
            let (n, v) = facts
                .per_layer
                .range(a..=c)
                .map(|(_, x)| x)
                .fold((0, 0.0), |(n, v), (x, y)| (n + x, v + y));
            cum += v;
            let layers = if a == c {
                a.to_string()
            } else {
                format!("{a}–{c}")
            };
            rows.push(vec![layers, n.to_string(), pct(v), pct(cum)]);
        }
        rows.push(vec![
            "all".into(),
            reach_n.to_string(),
            pct(reach_v),
            pct(reach_v),
        ]);
        b.push(Block::P(format!(
            "Reach leaves by layer{} (volumes in f64 from the tree, fractions of vol(X)):",
            if bands.width > 1 {
                format!(
                    " (bands of {} layers, as shaded in the DOS figure)",
                    bands.width
                )
            } else {
                String::new()
            }
        )));
        b.push(Block::Table(
            ["layers", "reach leaves", "volume", "cumulative"]
                .map(String::from)
                .to_vec(),
            rows,
        ));
    }
    let mut vol_rows = vec![
        vec![
            "certified D⁺ = D ∪ reach leaves".into(),
            pct(sm.certified_volume_fraction),
            "**proved** lower bound (certificate)".into(),
        ],
        vec![
            "certified D".into(),
            pct(sm.omega_volume_fraction),
            "**proved** lower bound (certificate)".into(),
        ],
        vec![
            "ellipsoid E_c2".into(),
            pct(sm.ellipsoid_volume_fraction),
            "analytic".into(),
        ],
        vec![
            format!("C5 reach leaves ({reach_n})"),
            pct(reach_v),
            "sum over the tree (may overlap D)".into(),
        ],
        vec![
            format!("C5 in_d leaves ({})", facts.in_d.0),
            pct(facts.in_d.1),
            "sum over the tree (inside D)".into(),
        ],
        vec![
            format!("C5 none leaves ({})", facts.none.0),
            pct(facts.none.1),
            "not part of the claim".into(),
        ],
    ];
    if let Some(e) = &sm.extension {
        vol_rows.push(vec![
            "reach leaves, as the certificate's summary states".into(),
            pct(e.reach_volume_fraction),
            "informational".into(),
        ]);
    }
    b.push(Block::Table(
        vec!["set".into(), "fraction of X".into(), "kind".into()],
        vol_rows,
    ));
    let fv: f64 = facts.frontier.iter().map(|b| vol(b)).sum::<f64>() / ctrl.system.domain_volume();
    let stop = sm
        .extension
        .as_ref()
        .map(|e| format!("`{}`", e.stop))
        .unwrap_or_else(|| "not stated (the certificate has no `summary.extension`)".into());
    b.push(Block::P(format!(
        "**Frontier left unproved:** {} `none` leaves ({} of X) touch a reach or in_d leaf; the extension could not add them. Why it stopped: {stop}.",
        facts.frontier.len(),
        pct(fv)
    )));
    if !facts.frontier.is_empty() {
        let shown = facts.frontier.len().min(10);
        b.push(Block::P(format!(
            "The {shown} largest frontier boxes (ν and ω at the centre in f64):"
        )));
        let xvol = ctrl.system.domain_volume();
        b.push(Block::Table(
            ["box", "volume (of X)", "ν(centre)", "ω(centre)"]
                .map(String::from)
                .to_vec(),
            facts.frontier[..shown]
                .iter()
                .map(|bx| {
                    let c: Vec<f64> = bx.iter().map(|[a, d]| 0.5 * (a + d)).collect();
                    vec![
                        boxs(bx),
                        pct(vol(bx) / xvol),
                        num(ctrl.nu(&c)),
                        num(ctrl.omega(&c)),
                    ]
                })
                .collect(),
        ));
    }
}
