//! Plain-data file formats shared by the tool and the checker: system, model and certificate.
//! Guarantees: pure serde data with no behaviour; floats round-trip bit for bit (serde_json
//! `float_roundtrip`); unknown keys are rejected (`deny_unknown_fields`) so a typo never passes
//! silently, and files are read with `crate::json`, which rejects a key that occurs twice.

use serde::{Deserialize, Serialize};
use std::collections::BTreeMap;

/// Current certificate schema version (see `certs/SCHEMA.md`).
pub const CERT_SCHEMA_VERSION: u32 = 1;
/// Current model file schema version.
pub const MODEL_SCHEMA_VERSION: u32 = 1;

/// A system description as users write it (`examples/*.json`).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SystemSpec {
    pub name: String,
    pub states: Vec<String>,
    pub inputs: Vec<String>,
    #[serde(default, skip_serializing_if = "BTreeMap::is_empty")]
    pub params: BTreeMap<String, f64>,
    /// One expression per state: the components of `f(x, u)`.
    pub dynamics: Vec<String>,
    /// `U` as one `[lo, hi]` per input.
    pub input_box: Vec<[f64; 2]>,
    /// `X` as one `[lo, hi]` per state.
    pub domain: Vec<[f64; 2]>,
    /// Optional; default: origin and zero input.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub equilibrium: Option<EquilibriumSpec>,
    /// Optional settings sections (validated by the stage that reads them).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub training: Option<serde_json::Value>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub baseline: Option<serde_json::Value>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub certification: Option<serde_json::Value>,
}

#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct EquilibriumSpec {
    pub x: Vec<f64>,
    pub u: Vec<f64>,
}

/// A dense ReLU multilayer perceptron. Every layer but the last is followed by ReLU; the last
/// layer is affine (no output activation). `weights[l][i][j]` maps input `j` to output `i`.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct MlpSpec {
    pub layers: Vec<LayerSpec>,
}

#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct LayerSpec {
    pub weights: Vec<Vec<f64>>,
    pub biases: Vec<f64>,
}

/// The running cost `α`: `"nu"` means `α(x) = scale·(x−x*)ᵀP(x−x*)`, `"euclidean"` means
/// `α(x) = scale·|x−x*|²`.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct AlphaSpec {
    pub kind: String,
    pub scale: f64,
}

/// The quadratic baseline `ν(x) = (x−x*)ᵀP(x−x*)`, gain `K` and its certified levels.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct BaselineSpec {
    /// `"sdp"` or `"lqr"`.
    pub design: String,
    /// n×n, symmetric positive definite (re-verified wherever used).
    pub p: Vec<Vec<f64>>,
    /// m×n: `u = u* + K(x−x*)`.
    pub k: Vec<Vec<f64>>,
    pub c1: f64,
    pub kappa: f64,
    pub c2: f64,
    pub delta_nu: f64,
    /// The paper's non-formal grid level, for comparison only.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub c2_grid: Option<f64>,
}

/// `MODEL.json`, written by `dosverify train`, read by `dosverify certify`.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ModelFile {
    /// Always `"dosverify-model"`.
    pub format: String,
    pub schema_version: u32,
    pub tool_version: String,
    pub system: SystemSpec,
    pub alpha: AlphaSpec,
    pub baseline: BaselineSpec,
    /// Always `"hyper-interval"`: `T(box) = (lower, upper)`, so `ω(x) = ω̃(x, x)`.
    pub embedding: String,
    /// Input dimension `2n`, output dimension 1.
    pub network: MlpSpec,
    /// Seed, settings, losses, held-out error, times: informational, never trusted.
    pub training: serde_json::Value,
}

/// `CERT.json`, written by `dosverify certify`, verified by the checker.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Certificate {
    /// Always `"dosverify-certificate"`.
    pub format: String,
    pub schema_version: u32,
    pub tool_version: String,
    /// Lower-case hex SHA-256 of `serde_json::to_vec(&model)` (compact serialization).
    pub model_sha256: String,
    pub model: ModelFile,
    /// Every setting the certifier used (informational).
    pub settings: serde_json::Value,
    pub theorem: Theorem,
    pub conditions: Conditions,
    pub summary: Summary,
    /// What the certifier could not prove (informational, but each region must lie outside the
    /// certified set at the final levels, which the checker verifies).
    #[serde(default)]
    pub unproved: Vec<UnprovedRegion>,
}

/// A box the certifier failed on, the reason, and the level it forced.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct UnprovedRegion {
    /// `"C1"` … `"C4"`.
    pub condition: String,
    pub lo: Vec<f64>,
    pub hi: Vec<f64>,
    /// `"unknown"` or `"refuted"`.
    pub kind: String,
    pub why: String,
    /// For C3/C4: the lower bound of ω on the box; the level was shrunk strictly below it.
    pub forced_level: f64,
}

/// The numbers of the theorem in `DESIGN.md` (conditions C1–C4).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Theorem {
    pub x_eq: Vec<f64>,
    pub u_eq: Vec<f64>,
    pub p: Vec<Vec<f64>>,
    pub k: Vec<Vec<f64>>,
    pub c1: f64,
    pub kappa: f64,
    pub c2: f64,
    pub delta_nu: f64,
    pub omega1: f64,
    pub omega2: f64,
    pub delta_omega: f64,
}

#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Conditions {
    pub c1: C1Proof,
    pub c2: Partition,
    pub c3: Partition,
    pub c4: Partition,
}

/// C1's proof: a local box `x* + [−r, r]` where the interval closed-loop Jacobian `𝐌` satisfies
/// `MᵀPM ⪯ (1−κ)P` for all `M ∈ 𝐌` (shown via the margin `β`, see SCHEMA.md), plus a partition of
/// the bounding box of `E_c1` whose leaves are excluded (`ν > c1`), inside the local box, or proved
/// by interval bounds.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct C1Proof {
    pub local_radius: Vec<f64>,
    pub partition: Partition,
}

/// A binary space partition of `region` by midpoint bisection, in preorder: a `Split(d)` node
/// halves the current box along dimension `d` at `0.5*(lo+hi)` (computed in f64, lower child
/// first), followed by its two subtrees; a `Leaf` ends a branch. Coverage is exact by
/// construction.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Partition {
    pub region: Vec<[f64; 2]>,
    pub nodes: Vec<Node>,
}

#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(untagged)]
pub enum Node {
    /// Bisect along this dimension.
    Split(usize),
    Leaf(Leaf),
}

#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Leaf {
    /// `"excluded"`, `"local"`, `"proved"`, `"unknown"`, `"refuted"` (see SCHEMA.md).
    pub t: String,
    /// Witness input (C2 and C4 `proved` leaves): constant `u ∈ U` on the whole leaf.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub u: Option<Vec<f64>>,
    /// C4 only: the leaf lies in `D = {ω ≤ ω2} ∪ E_c2` (counted in `certified_volume_fraction`).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub d: Option<bool>,
    /// Bound-method hint for `proved` leaves: `"ibp"`, `"mean_value"` or `"crown"`.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub m: Option<String>,
    /// For `unknown` / `refuted` leaves: why (free text, informational).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub why: Option<String>,
    /// For `refuted` leaves: a point where no input in `U` works (proved).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub x: Option<Vec<f64>>,
}

#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Summary {
    pub omega1: f64,
    pub omega2: f64,
    pub c1: f64,
    pub c2: f64,
    /// Sound lower bound on vol(D)/vol(X) from C4 leaves marked `d` (each inside D).
    pub certified_volume_fraction: f64,
    /// Monte Carlo estimate of vol(D)/vol(X) (not a claim).
    pub estimated_volume_fraction: f64,
    /// vol(E_c2)/vol(X) (analytic, not a claim).
    pub ellipsoid_volume_fraction: f64,
    pub conditions: BTreeMap<String, ConditionSummary>,
}

#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ConditionSummary {
    /// `"proved"`, `"partial"` or `"refuted"`.
    pub status: String,
    pub proved: u64,
    pub excluded: u64,
    pub unknown: u64,
    pub refuted: u64,
    /// The level this condition was asked to reach, and what was proved (informational).
    pub target_level: f64,
    pub certified_level: f64,
}
