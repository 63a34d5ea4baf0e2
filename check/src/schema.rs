//! Plain-data file formats shared by the tool and the checker: system, model and certificate.
//! Guarantees: pure serde data with no behaviour; floats round-trip bit for bit (serde_json
//! `float_roundtrip`); unknown keys are rejected (`deny_unknown_fields`) so a typo never passes
//! silently, and files are read with `crate::json`, which rejects a key that occurs twice.

use serde::{Deserialize, Serialize};
use std::collections::BTreeMap;

/// Current certificate schema version (see `certs/SCHEMA.md`).
pub const CERT_SCHEMA_VERSION: u32 = 3;
/// The certificate schema versions this crate reads and verifies: 2 (partitions as `nodes`
/// arrays) and 3 (partitions as a leaf table and a tree string, SCHEMA.md "Partitions").
pub const READ_CERT_SCHEMAS: [u32; 2] = [2, CERT_SCHEMA_VERSION];
/// Current model file schema version.
pub const MODEL_SCHEMA_VERSION: u32 = 1;

/// A system description as users write it (`examples/*.json`).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SystemSpec {
    /// Optional in files (the tool fills in the file's stem).
    #[serde(default)]
    pub name: String,
    pub states: Vec<String>,
    /// Empty (or absent) for an autonomous system `x+ = f(x)`.
    #[serde(default)]
    pub inputs: Vec<String>,
    #[serde(default, skip_serializing_if = "BTreeMap::is_empty")]
    pub params: BTreeMap<String, f64>,
    /// One expression per state: the components of `f(x, u)`.
    pub dynamics: Vec<String>,
    /// `U` as one `[lo, hi]` per input (absent or empty exactly when there are no inputs).
    #[serde(default)]
    pub input_box: Vec<[f64; 2]>,
    /// `X` as one `[lo, hi]` per state.
    pub domain: Vec<[f64; 2]>,
    /// Optional; default: origin and zero input.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub equilibrium: Option<EquilibriumSpec>,
    /// The run-wide time budget in seconds (optional; `--time-budget` overrides, default 900).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub time_budget_s: Option<f64>,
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

/// The closed-loop policy `u = π(x)`: `network` maps the state (`n` inputs) to `m` outputs
/// `π̃(x)` (ReLU after every layer but the last); `centre` `"equilibrium"` gives
/// `u = clamp_U(u* + (π̃(x) − π̃(x*)))`, `"none"` gives `u = clamp_U(π̃(x))` (componentwise clamp to
/// the input box).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct PolicySpec {
    pub network: MlpSpec,
    pub centre: String,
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
    /// The closed-loop policy `π` (optional; SCHEMA.md "The policy").
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub policy: Option<PolicySpec>,
    /// Seed, settings, losses, held-out error, times: informational, never trusted.
    pub training: serde_json::Value,
}

/// `CERT.json`, written by `dosverify certify`, verified by the checker. `P` is how the
/// partitions are held: `Partition` (the node list as written, what the checker reads), or a
/// reader's own compact form (the tool's `PartitionIndex`, which reads the same JSON).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(
    deny_unknown_fields,
    bound(deserialize = "P: Deserialize<'de>", serialize = "P: Serialize")
)]
pub struct Certificate<P = Partition> {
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
    pub conditions: Conditions<P>,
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
    /// `unknown` or `refuted`.
    pub kind: LeafKind,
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
    /// The box `B̂` holding the equilibrium `x̂` of the local closed loop (a point box when
    /// `f(x*, u*) = x*` holds exactly).
    pub centre: Vec<[f64; 2]>,
    /// How `x̂ ∈ B̂` is established.
    pub fixed_point: FixedPoint,
    /// The largest layer of a C5 `reach` leaf (0 without an extension).
    pub extension_layers: u32,
}

/// The proof that the centre box holds the equilibrium (SCHEMA.md, "The equilibrium and the
/// centre box").
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(tag = "method", rename_all = "snake_case", deny_unknown_fields)]
pub enum FixedPoint {
    /// `f(x*, u*) = x*` exactly in interval arithmetic; the centre is the point box.
    Exact,
    /// The Krawczyk test on the centre box with the preconditioner `y` (a hint).
    Krawczyk { y: Vec<Vec<f64>> },
}

#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(
    deny_unknown_fields,
    bound(deserialize = "P: Deserialize<'de>", serialize = "P: Serialize")
)]
pub struct Conditions<P = Partition> {
    pub c1: C1Proof<P>,
    pub c2: P,
    /// C2's matrix argument (SCHEMA.md, "C2: the matrix argument"): the saturated linear
    /// feedback contracts `ν` on `E_cm`, so C2's boxes are needed only above `cm` (absent: only
    /// boxes, as in earlier certificates).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub c2_matrix: Option<C2Matrix<P>>,
    pub c3: P,
    pub c4: P,
    /// The backward-reachable extension (absent when not computed).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub c5: Option<P>,
}

/// C1's proof: a local box `x* + [−r, r]` where the interval closed-loop Jacobian `𝐌` satisfies
/// `MᵀPM ⪯ (1−κ)P` for all `M ∈ 𝐌` (shown via the margin `β`, see SCHEMA.md), plus a partition of
/// the bounding box of `E_c1` whose leaves are excluded (`ν > c1`), inside the local box, or proved
/// by interval bounds.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(
    deny_unknown_fields,
    bound(deserialize = "P: Deserialize<'de>", serialize = "P: Serialize")
)]
pub struct C1Proof<P = Partition> {
    pub local_radius: Vec<f64>,
    /// How the matrix argument on the local box is verified.
    pub local_method: LocalMethod,
    pub partition: P,
}

/// C2's matrix argument: on `E_cm` (`cm = level`, `c1 ≤ cm ≤ c2`) the saturated feedback
/// `clamp_U(u* + K(x − x*))` satisfies `ν(f(x, u)) ≤ (1 − kappa)·ν(x)`, shown on every piece of
/// `partition` (a partition of a box `L2 ⊇ bbox(E_cm)` whose leaves are all `local`) for every
/// vertex `Λ ∈ {0, 1}^m` of the saturation's convex form with the auxiliary gain `h` (m×n).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(
    deny_unknown_fields,
    bound(deserialize = "P: Deserialize<'de>", serialize = "P: Serialize")
)]
pub struct C2Matrix<P = Partition> {
    pub level: f64,
    pub kappa: f64,
    pub h: Vec<Vec<f64>>,
    pub partition: P,
}

/// The two forms of C1's matrix argument (SCHEMA.md, "C1").
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum LocalMethod {
    /// `(1−κ)P − A_cᵀPA_c − βI ≻ 0` with the margin `β` of the Jacobian's radius.
    Margin,
    /// `(1−κ)P − A_vᵀPA_v ≻ 0` at every vertex of the interval Jacobian.
    Vertices,
    /// `(1−κ−β)P − A_cᵀPA_c ≻ 0` with the margin `β` of the Jacobian's radius measured in the
    /// coordinates where `ν = |z|²` (independent of the states' units).
    Scaled,
}

/// A binary space partition of `region` by midpoint bisection, in preorder: a `Split(d)` node
/// halves the current box along dimension `d` at `0.5*(lo+hi)` (computed in f64, lower child
/// first), followed by its two subtrees; a `Leaf` ends a branch. Coverage is exact by
/// construction. Written in the compact form of schema 3 (a table of distinct leaves and a tree
/// string) and read in either form, by `crate::nodes` (not derived).
#[derive(Clone, Debug, PartialEq)]
pub struct Partition {
    pub region: Vec<[f64; 2]>,
    pub nodes: Vec<Node>,
}

/// Read and written by `crate::nodes` (not derived): a mistyped node or leaf field is an error
/// naming the field and what was found, not serde's "did not match any variant of untagged enum
/// Node". A leaf is shared (`Arc`): the leaves of a compact tree point at its table's rows, so a
/// tree of millions of leaves holds each distinct leaf once.
#[derive(Clone, Debug, PartialEq)]
pub enum Node {
    /// Bisect along this dimension.
    Split(usize),
    Leaf(std::sync::Arc<Leaf>),
}

impl Node {
    /// A leaf node.
    pub fn leaf(l: Leaf) -> Node {
        Node::Leaf(std::sync::Arc::new(l))
    }
}

/// The kind of a partition leaf (SCHEMA.md, "Leaf kinds" and "C5").
#[derive(Clone, Copy, Debug, PartialEq, Eq, PartialOrd, Ord, Hash, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum LeafKind {
    Excluded,
    Local,
    Proved,
    Unknown,
    Refuted,
    /// C5: the leaf lies in `D`.
    InD,
    /// C5: a witness maps the leaf into `D` or a lower layer.
    Reach,
    /// C5: not certified.
    None,
}

impl LeafKind {
    /// The name written to files.
    pub fn name(self) -> &'static str {
        match self {
            LeafKind::Excluded => "excluded",
            LeafKind::Local => "local",
            LeafKind::Proved => "proved",
            LeafKind::Unknown => "unknown",
            LeafKind::Refuted => "refuted",
            LeafKind::InD => "in_d",
            LeafKind::Reach => "reach",
            LeafKind::None => "none",
        }
    }
}

impl std::fmt::Display for LeafKind {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(self.name())
    }
}

/// The bound that proved a leaf (a hint; SCHEMA.md "Leaf kinds").
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Method {
    Ibp,
    MeanValue,
    Crown,
    /// C4: CROWN on the differences of the two copies of the network (SCHEMA.md "C4: the
    /// difference bound").
    Difference,
}

impl Method {
    pub fn name(self) -> &'static str {
        match self {
            Method::Ibp => "ibp",
            Method::MeanValue => "mean_value",
            Method::Crown => "crown",
            Method::Difference => "difference",
        }
    }
}

/// Read by `crate::nodes` (not derived): unknown keys, a JSON `null` for an optional field and
/// mistyped values are errors naming the field.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct Leaf {
    pub t: LeafKind,
    /// Witness input (C2 and C4 `proved` leaves): constant `u ∈ U` on the whole leaf.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub u: Option<Vec<f64>>,
    /// C4 only: the leaf lies in `D = {ω ≤ ω2} ∪ E_c2` (counted in `certified_volume_fraction`).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub d: Option<bool>,
    /// Bound-method hint for `proved` leaves.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub m: Option<Method>,
    /// C5 `reach` leaves: the layer `k ≥ 1`.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub k: Option<u32>,
    /// C5 `reach` leaves: the witness is held for `s ≥ 2` steps (absent: one step). Every
    /// intermediate image must lie in `X`; the `s`-step image is the one tested against the set.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub s: Option<u32>,
    /// C4 `proved` and C5 `reach` leaves: the witness is the model's policy `π` (a universal
    /// statement over the box) instead of the constant `u`.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub w: Option<WitnessKind>,
    /// For `unknown` / `refuted` leaves: why (free text, informational).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub why: Option<String>,
    /// For `refuted` leaves: a point where no input in `U` works (proved).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub x: Option<Vec<f64>>,
    /// C3 and C4 `excluded` leaves: the lower ReLU slopes (two hex digits per hidden neuron,
    /// `α = k/255`) of the CROWN bound that shows the lower end of `ω` over the leaf.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub al: Option<String>,
    /// As `al`, for the upper end of `ω`.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub au: Option<String>,
}

impl Leaf {
    /// A leaf of kind `t` with no witness, hint or annotation.
    pub fn bare(t: LeafKind) -> Leaf {
        Leaf {
            t,
            u: None,
            d: None,
            m: None,
            k: None,
            s: None,
            w: None,
            why: None,
            x: None,
            al: None,
            au: None,
        }
    }
}

/// What a leaf's witness is when it is not a constant input.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum WitnessKind {
    /// The model's policy `π`.
    Policy,
}

#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Summary {
    pub omega1: f64,
    pub omega2: f64,
    pub c1: f64,
    pub c2: f64,
    /// Sound lower bound on vol(D)/vol(X) (C4 leaves marked `d`, or E_c2 plus those outside it).
    pub omega_volume_fraction: f64,
    /// Sound lower bound on vol(D⁺)/vol(X) (D's bounds, or the C5 leaves in D⁺).
    pub certified_volume_fraction: f64,
    /// Monte Carlo estimate of vol(D⁺)/vol(X) (not a claim).
    pub estimated_volume_fraction: f64,
    /// vol(E_c2)/vol(X) (analytic, not a claim).
    pub ellipsoid_volume_fraction: f64,
    pub conditions: BTreeMap<String, ConditionSummary>,
    /// The extension's layers (informational).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub extension: Option<ExtensionSummary>,
}

/// Informational facts of the extension C5.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ExtensionSummary {
    /// The number of layers (the largest `k`).
    pub layers: u32,
    /// `reach` leaves per layer (`[0]` is layer 1).
    pub reach_per_layer: Vec<u64>,
    /// vol(reach leaves)/vol(X), downward rounded (not a separate claim).
    pub reach_volume_fraction: f64,
    /// Why the extension stopped (`"no frontier box joined"`, `"layer limit"`, `"time limit"`, …).
    pub stop: String,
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
