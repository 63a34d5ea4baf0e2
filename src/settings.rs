//! The optional settings sections of a system file — `"baseline"` (the design of `K`, `P` and
//! the proofs of C1/C2) and `"certification"` (C3, C4 and the extension) — with their defaults
//! and validation, in one place below both the baseline and the certifier. Guarantee: a settings
//! value that passed `validate` is usable; every error names the file and `section.key`.

use crate::bnb::Budget;
use crate::error::InputError;
use crate::schema::{ModelFile, SystemSpec};
use serde::{Deserialize, Serialize};

/// How `K` and `P` are designed.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize, clap::ValueEnum)]
#[serde(rename_all = "lowercase")]
pub enum Design {
    /// Every candidate (LMI syntheses and LQR weightings), the one that certifies most is kept.
    Auto,
    /// LMI synthesis by SDP (Clarabel) on the linearization, maximizing log det of the ellipsoid.
    Sdp,
    /// Discrete LQR (Riccati iteration), `P` scaled so that `E_1` is the input-feasible level.
    Lqr,
}

impl Design {
    pub fn name(&self) -> &'static str {
        match self {
            Design::Auto => "auto",
            Design::Sdp => "sdp",
            Design::Lqr => "lqr",
        }
    }
}

/// Settings of the baseline, read from the system file's optional `"baseline"` section.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct BaselineSettings {
    pub design: Design,
    /// Certified decay margin of C1: `ν(f) ≤ (1−κ)ν` on `E_c1` (default: `min(0.005,
    /// kappa_design/6)`, see `resolved`).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub kappa: Option<f64>,
    /// Decay margin asked of the linearization in the SDP (must exceed `kappa`; the gap pays
    /// for the nonlinearity in the local argument). Default: 0.03, or less where the system
    /// cannot give it (`baseline::design::decay_bound`).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub kappa_design: Option<f64>,
    /// Certified decrease of C2: `ν(f(x,u)) ≤ ν(x) − δν`; absolute if given, else
    /// `delta_nu_rel · c1` (the linear feedback decreases ν by about `κ·c1` at the inner edge
    /// of the annulus, so δν must stay well below that).
    pub delta_nu: Option<f64>,
    pub delta_nu_rel: f64,
    /// Bisection depth limit of C1 and C2 (default `10·n` and `12·n`).
    pub max_depth_c1: Option<usize>,
    pub max_depth_c2: Option<usize>,
    /// Relative back-off of each level search below its sampled hint (the non-formal grid
    /// levels), and the first step of the descending search when that fails.
    pub level_backoff: f64,
    /// Back-off of the `c1` search below its sampled hint: near the largest provable `c1` the
    /// C1 partition needs many tiny boxes (the decay margin vanishes there), and the annulus
    /// it gives up is covered by C2 anyway.
    pub c1_backoff: f64,
    /// LQR weights `Q = q·I`, `R = r·I`.
    pub lqr_q: f64,
    pub lqr_r: f64,
    /// Non-formal grid `c2`: points per state dimension (default: about 250 000 points in all)
    /// and per input dimension.
    pub grid_points: Option<usize>,
    pub grid_inputs: usize,
    /// Candidate witness inputs per input dimension (tensor grid of `U`) and the denser grid
    /// used only to give up early.
    pub witness_grid: usize,
    pub dense_grid: usize,
    /// Wall-clock limit per branch-and-bound run, seconds (breaks run-to-run identity).
    pub time_limit_s: Option<f64>,
    /// How many of the best candidates (by the cheap sampled measure) get the full C1/C2 proof.
    pub full_candidates: usize,
    /// Memory budget of each branch-and-bound run in MiB (default: a quarter of the machine's
    /// memory). When a tree would outgrow it, the rest of its boxes become unknown and the level
    /// shrinks below them.
    pub memory_budget_mb: Option<u64>,
    /// Search `c1` beyond the local box by branch-and-bound (default: `c1` is the largest level
    /// whose ellipsoid lies in the local box, so C1 is the matrix argument alone).
    pub c1_search: bool,
    /// Prove C2 first by the matrix argument (the saturated feedback contracts `ν` on `E_cm`,
    /// no boxes); the boxes then only cover `cm ≤ ν ≤ c2`.
    pub c2_matrix: bool,
    /// The most pieces of the matrix argument's partition of `bbox(E_cm)`.
    pub matrix_pieces: u64,
    /// Prove C2 by boxes above the matrix argument's level (witness inputs per box, which reach
    /// beyond the saturated feedback's ellipsoid). Default: up to 3 states; in 4–6 states the
    /// annulus needs millions of boxes (9.9 million on the 4-D chain in 460 s, cut by the memory
    /// budget, for nothing) and the matrix argument alone is used.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub c2_boxes: Option<bool>,
    /// The time this stage may still take (from the run-wide budget; not a file setting).
    #[serde(skip)]
    pub clock: crate::clock::Clock,
}

impl Default for BaselineSettings {
    fn default() -> Self {
        BaselineSettings {
            design: Design::Auto,
            kappa: None,
            kappa_design: None,
            delta_nu: None,
            delta_nu_rel: 1e-3,
            max_depth_c1: None,
            max_depth_c2: None,
            level_backoff: 0.02,
            c1_backoff: 0.3,
            lqr_q: 1.0,
            lqr_r: 1.0,
            grid_points: None,
            grid_inputs: 101,
            witness_grid: 11,
            dense_grid: 201,
            time_limit_s: None,
            full_candidates: 2,
            memory_budget_mb: None,
            c1_search: false,
            c2_matrix: true,
            matrix_pieces: 4096,
            c2_boxes: None,
            clock: crate::clock::Clock::unlimited(),
        }
    }
}

impl BaselineSettings {
    /// Parse the `"baseline"` section of a system (defaults when absent).
    pub fn from_system(sys: &crate::system::System) -> Result<Self, InputError> {
        Self::from_spec(&sys.spec, &sys.file)
    }

    /// Parse the `"baseline"` section of a system description; `file` is used in messages.
    pub fn from_spec(spec: &SystemSpec, file: &str) -> Result<Self, InputError> {
        let s: BaselineSettings =
            crate::error::parse_section(spec.baseline.as_ref(), file, "baseline")?;
        s.validate(file)?;
        Ok(s)
    }

    /// Check ranges; errors name the field.
    pub fn validate(&self, file: &str) -> Result<(), InputError> {
        let err = |f: &str, m: String| Err(InputError::new(file, format!("baseline.{f}"), m));
        if let Some(k) = self.kappa {
            if !(k > 0.0 && k < 1.0) {
                return err("kappa", format!("{k} must lie in (0, 1)"));
            }
        }
        if let Some(kd) = self.kappa_design {
            let k = self.kappa.unwrap_or(0.0);
            if !(kd > k && kd < 1.0) {
                return err(
                    "kappa_design",
                    format!("{kd} must lie in (kappa, 1) = ({k}, 1)"),
                );
            }
        }
        if let Some(d) = self.delta_nu {
            if !(d > 0.0 && d.is_finite()) {
                return err("delta_nu", format!("{d} must be positive"));
            }
        }
        if !(self.delta_nu_rel > 0.0 && self.delta_nu_rel < 1.0) {
            return err(
                "delta_nu_rel",
                format!("{} must lie in (0, 1)", self.delta_nu_rel),
            );
        }
        for (f, v) in [
            ("max_depth_c1", self.max_depth_c1),
            ("max_depth_c2", self.max_depth_c2),
        ] {
            if let Some(d) = v {
                if d == 0 || d > 200 {
                    return err(f, format!("{d} must lie in 1..=200"));
                }
            }
        }
        if !(self.level_backoff > 0.0 && self.level_backoff < 0.5) {
            return err(
                "level_backoff",
                format!("{} must lie in (0, 0.5)", self.level_backoff),
            );
        }
        if !(self.c1_backoff > 0.0 && self.c1_backoff < 1.0) {
            return err(
                "c1_backoff",
                format!("{} must lie in (0, 1)", self.c1_backoff),
            );
        }
        for (f, v) in [("lqr_q", self.lqr_q), ("lqr_r", self.lqr_r)] {
            if !(v > 0.0 && v.is_finite()) {
                return err(f, format!("{v} must be positive"));
            }
        }
        if let Some(g) = self.grid_points {
            if !(2..=100_000).contains(&g) {
                return err("grid_points", format!("{g} must lie in 2..=100000"));
            }
        }
        for (f, v) in [
            ("grid_inputs", self.grid_inputs),
            ("witness_grid", self.witness_grid),
            ("dense_grid", self.dense_grid),
        ] {
            if !(2..=100_000).contains(&v) {
                return err(f, format!("{v} must lie in 2..=100000"));
            }
        }
        if let Some(t) = self.time_limit_s {
            if !(t > 0.0 && t.is_finite()) {
                return err("time_limit_s", format!("{t} must be positive"));
            }
        }
        if self.memory_budget_mb.is_some_and(|m| m < 16) {
            return err("memory_budget_mb", "must be at least 16 (MiB)".to_string());
        }
        if !(1..=1_000_000).contains(&self.matrix_pieces) {
            return err(
                "matrix_pieces",
                format!("{} must lie in 1..=1000000", self.matrix_pieces),
            );
        }
        if !(1..=32).contains(&self.full_candidates) {
            return err(
                "full_candidates",
                format!("{} must lie in 1..=32", self.full_candidates),
            );
        }
        Ok(())
    }

    /// The decay margins resolved for `sys` (the values a certificate records): `kappa_design`
    /// defaults to `min(0.03, decay_bound(sys))`, so a system that contracts slowly (a small
    /// time step, a weakly stable autonomous system) is never asked for more decay than it can
    /// give; `kappa` defaults to `min(0.005, kappa_design/6)` (the ratio of the old defaults:
    /// the gap pays for the nonlinearity in the local argument).
    pub fn resolved(&self, sys: &crate::system::System) -> BaselineSettings {
        let mut s = self.clone();
        let kd = self.kappa_design.unwrap_or_else(|| {
            let bound = crate::baseline::design::decay_bound(sys);
            let k = self.kappa.unwrap_or(0.0);
            let kd = if bound > 0.0 {
                0.03f64.min(bound)
            } else {
                0.03
            };
            // An explicit kappa keeps its meaning: the design asks a little more.
            if kd > k {
                kd
            } else {
                (k * 6.0).min(0.5 * (1.0 + k))
            }
        });
        s.kappa_design = Some(kd);
        s.kappa = Some(self.kappa.unwrap_or(0.005f64.min(kd / 6.0)));
        s
    }

    /// `κ` (after `resolved`; the default 0.005 before).
    pub fn kappa(&self) -> f64 {
        self.kappa.unwrap_or(0.005)
    }

    /// `κ_design` (after `resolved`; the default 0.03 before).
    pub fn kappa_design(&self) -> f64 {
        self.kappa_design.unwrap_or(0.03)
    }

    /// The budget of one C1/C2 level attempt in `n` dimensions (pass/fail only: stops at the
    /// first failure).
    pub fn budget(&self, depth: usize, n: usize) -> Budget {
        Budget {
            max_depth: depth,
            time_limit: self.clock.limit(self.time_limit_s),
            stop_on_failure: true,
            max_leaves: Some(leaf_budget(self.memory_budget_mb, n)),
        }
    }
}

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
    /// `None`: 0 with the extension, whose `in_d` leaves measure `D`, else `3(n + 4)`, i.e. 18
    /// in 2-D, 21 in 3-D, capped at `max_depth_c4`). The certificate records the resolved value.
    pub volume_depth: Option<usize>,
    /// Points for level sampling and the Monte Carlo volume estimate.
    pub samples: usize,
    pub seed: u64,
    /// Wall-clock limit per condition in seconds (breaks run-to-run identity when hit).
    pub time_limit_s: Option<f64>,
    /// Searches per level (each failing pass shrinks the level and searches again).
    pub passes: usize,
    /// MILP counterexamples in C3's level search (`certify/milp.rs`): a point with `ν > c2`
    /// and `ω ≤ ω1`, re-verified in interval arithmetic, shrinks `ω1` below it at once instead
    /// of a pass bisecting to the depth limit (default true; written only when false).
    #[serde(skip_serializing_if = "is_true", deserialize_with = "milp_setting")]
    pub milp: bool,
    /// Condition C5: grow the certified set by backward reachability (`false`: D alone).
    pub extension: bool,
    /// Bisections per dimension of the extension's base grid, i.e. `2^base` cells per dimension
    /// (default by dimension: 6 in 2-D, 4 in 3-D, 3 above).
    pub extension_base: Option<usize>,
    /// Further bisections per dimension inside a base cell at the frontier (default by
    /// dimension: 4 in 2-D, 3 in 3-D and 4-D, 2 above; the cost grows like `2^(refine·n)` per
    /// cell).
    pub extension_refine: Option<usize>,
    /// Refinement in stages: the extension first converges with these refinements (ascending,
    /// each below `extension_refine`; larger ones are skipped), then re-classifies the undecided
    /// boxes deeper and goes on at `extension_refine`. E.g. `[3]` with refine 4 in 3-D gives the
    /// coverage of refine 4 in a third less time. Default: none.
    #[serde(skip_serializing_if = "Vec::is_empty")]
    pub extension_stages: Vec<usize>,
    /// The window of the extension: C5's grid covers only a box `Z ⊆ X` of cells of the
    /// level-`extension_base` grid of X (the rest of X is `none`, and an image leaving `Z`
    /// fails). A number `f ≥ 1`: the bounding box of `D`'s sampled hull, scaled by `f` about
    /// `x*`; a box `[[lo, hi], …]` inside X. Either way `Z` is snapped outward to the grid and,
    /// unless `extension_base` is given, the base is raised while `Z` has at most as many cells
    /// as the default grid of X one level finer. Default: the factor 2 when that raises the base
    /// (a `D` small against X), else all of X.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub extension_window: Option<ExtensionWindow>,
    /// Layer limit (each layer is one step of the controller towards D).
    pub extension_layers: usize,
    /// Witness candidates fully bounded per box.
    pub extension_tries: usize,
    /// The longest hold of a C5 witness in steps (1..=64). A box joins when some candidate
    /// held for `s ≤ extension_hold` steps maps it into the set, every image in X: where one
    /// step moves a box less than its own width (small time steps), longer holds reach further.
    /// The certified controller then holds that input for `s` steps. Default by dimension
    /// (`default_extension_hold`): 8 up to 3 states, 1 above.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub extension_hold: Option<usize>,
    /// Wall-clock limit of the extension in seconds (breaks run-to-run identity when hit).
    pub extension_time_limit_s: Option<f64>,
    /// The closed-loop policy of the model (SCHEMA.md "The policy"): `auto` uses it where the
    /// model has one (and `dosverify run` trains one from 4 states on), next to the constant
    /// witnesses; `only` uses it alone; `off` ignores it.
    pub policy: PolicyMode,
    /// The longest hold of the policy as a C5 witness (1..=64 steps; the policy is applied at
    /// every step, only the state after the hold is tested).
    pub policy_hold: usize,
    /// Memory budget of each search (C3, C4 trees; the extension's boxes) in MiB (default: a
    /// quarter of the machine's memory). A search that would outgrow it stops growing: the rest
    /// is unknown, the levels shrink below it and the extension stops with what it proved.
    pub memory_budget_mb: Option<u64>,
    /// The time certification may still take (from the run-wide budget; not a file setting).
    #[serde(skip)]
    pub clock: crate::clock::Clock,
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
            milp: true,
            extension: true,
            extension_base: None,
            extension_refine: None,
            extension_stages: Vec::new(),
            extension_window: None,
            extension_layers: 2000,
            extension_tries: 4,
            extension_hold: None,
            extension_time_limit_s: None,
            policy: PolicyMode::Auto,
            policy_hold: 32,
            memory_budget_mb: None,
            clock: crate::clock::Clock::unlimited(),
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
        if self.extension_base.is_some_and(|b| b == 0 || b > 12) {
            return field("extension_base", "must be in 1..=12");
        }
        if self.extension_refine.is_some_and(|r| r > 16) {
            return field("extension_refine", "must be in 0..=16");
        }
        if self.extension_stages.windows(2).any(|w| w[0] >= w[1])
            || self.extension_stages.iter().any(|&r| r > 16)
            || self
                .extension_refine
                .is_some_and(|r| self.extension_stages.iter().any(|&s| s >= r))
        {
            return field(
                "extension_stages",
                "must ascend strictly, each below extension_refine (and at most 16)",
            );
        }
        match &self.extension_window {
            Some(ExtensionWindow::Factor(f)) if !(f.is_finite() && *f >= 1.0) => {
                return field("extension_window", "a factor must be a finite number ≥ 1");
            }
            Some(ExtensionWindow::Box(b))
                if b.is_empty()
                    || b.iter()
                        .any(|r| !(r[0].is_finite() && r[1].is_finite() && r[0] < r[1])) =>
            {
                return field(
                    "extension_window",
                    "a box must be one finite [lo, hi] with lo < hi per state",
                );
            }
            _ => {}
        }
        if self.extension_layers == 0 || self.extension_layers > 1_000_000 {
            return field("extension_layers", "must be in 1..=1000000");
        }
        if self.memory_budget_mb.is_some_and(|m| m < 16) {
            return field("memory_budget_mb", "must be at least 16 (MiB)");
        }
        if self.extension_tries == 0 {
            return field("extension_tries", "must be at least 1");
        }
        if self.extension_hold.is_some_and(|h| !(1..=64).contains(&h)) {
            return field("extension_hold", "must be in 1..=64 (steps)");
        }
        if !(1..=64).contains(&self.policy_hold) {
            return field("policy_hold", "must be in 1..=64 (steps)");
        }
        if let Some(t) = self.extension_time_limit_s {
            if !(t.is_finite() && t > 0.0) {
                return field(
                    "extension_time_limit_s",
                    "must be a positive number of seconds",
                );
            }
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

/// How certification uses the model's policy (`certification.policy`).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize, Default)]
#[serde(rename_all = "lowercase")]
pub enum PolicyMode {
    /// The policy next to the constant witnesses, where the model has one.
    #[default]
    Auto,
    /// Constant witnesses only (the policy of the model is ignored).
    Off,
    /// The policy alone (a model without one is an input error).
    Only,
}

/// The window of the extension C5 (`certification.extension_window`).
#[derive(Clone, Debug, PartialEq, Serialize)]
#[serde(untagged)]
pub enum ExtensionWindow {
    /// Scale the bounding box of `D`'s sampled hull about `x*` by this factor.
    Factor(f64),
    /// An explicit box, one `[lo, hi]` per state, inside X.
    Box(Vec<[f64; 2]>),
}

impl<'de> Deserialize<'de> for ExtensionWindow {
    /// Either form; otherwise an error that names the setting (serde's untagged error does not).
    fn deserialize<D: serde::Deserializer<'de>>(d: D) -> Result<Self, D::Error> {
        #[derive(Deserialize)]
        #[serde(untagged)]
        enum Raw {
            Factor(f64),
            Box(Vec<[f64; 2]>),
        }
        match Raw::deserialize(d) {
            Ok(Raw::Factor(f)) => Ok(ExtensionWindow::Factor(f)),
            Ok(Raw::Box(b)) => Ok(ExtensionWindow::Box(b)),
            Err(_) => Err(serde::de::Error::custom(
                "extension_window must be a factor (a number ≥ 1) or a box [[lo, hi], …]",
            )),
        }
    }
}

impl CertifySettings {
    /// The checks that need the system: a window box has one interval per state and lies in X.
    pub fn validate_for(&self, file: &str, domain: &[[f64; 2]]) -> Result<(), InputError> {
        self.validate(file)?;
        if let Some(ExtensionWindow::Box(b)) = &self.extension_window {
            let inside = b.len() == domain.len()
                && b.iter()
                    .zip(domain)
                    .all(|(w, x)| x[0] <= w[0] && w[1] <= x[1]);
            if !inside {
                return Err(InputError::new(
                    file,
                    "certification.extension_window",
                    format!(
                        "the box must have {} intervals, each inside the domain X",
                        domain.len()
                    ),
                ));
            }
        }
        Ok(())
    }
}

/// The default memory budget in MiB: a quarter of the machine's memory (`MemTotal` of
/// `/proc/meminfo`, 4 GiB where that cannot be read), and at most half of the process's
/// address-space limit (`RLIMIT_AS`, what `ulimit -v` sets) when there is one: the address space
/// holds more than the budgeted trees (the libraries, thread stacks, the allocator's reserved
/// arenas, the certificate's text and, in `run`, the checker after certification), and a budget
/// derived from the machine alone would end a capped run in an out-of-memory abort instead of a
/// partial certificate.
pub fn default_memory_mb() -> u64 {
    let machine = std::fs::read_to_string("/proc/meminfo")
        .ok()
        .and_then(|t| {
            t.lines()
                .find(|l| l.starts_with("MemTotal:"))
                .and_then(|l| l.split_whitespace().nth(1)?.parse::<u64>().ok())
        })
        .map(|kib| kib / 1024 / 4)
        .unwrap_or(4096);
    let capped = address_space_limit().map_or(machine, |b| machine.min((b >> 20) / 2));
    capped.max(64)
}

/// The soft address-space limit of this process in bytes (`RLIMIT_AS`, from
/// `/proc/self/limits`), `None` when unlimited or unknown.
pub fn address_space_limit() -> Option<u64> {
    let t = std::fs::read_to_string("/proc/self/limits").ok()?;
    parse_address_space_limit(&t)
}

fn parse_address_space_limit(limits: &str) -> Option<u64> {
    let line = limits
        .lines()
        .find(|l| l.starts_with("Max address space"))?;
    line["Max address space".len()..]
        .split_whitespace()
        .next()?
        .parse::<u64>()
        .ok()
}

/// Bytes one leaf of an `n`-dimensional branch-and-bound tree costs at peak: the engine's node
/// and its two corner vectors, its share of the split nodes, the child vectors being merged, and
/// the certificate partition built from it (measured ~250 B in 2-D, rounded up).
pub fn bytes_per_leaf(n: usize) -> u64 {
    4 * (96 + 16 * n as u64)
}

/// How many leaves fit in the memory budget `mb` (MiB; `None`: the default budget).
pub fn leaf_budget(mb: Option<u64>, n: usize) -> u64 {
    let mb = mb.unwrap_or_else(default_memory_mb);
    (mb << 20) / bytes_per_leaf(n)
}

/// Both sections of a model's embedded system file (errors name `file`).
pub fn from_model(
    model: &ModelFile,
    file: &str,
) -> Result<(CertifySettings, BaselineSettings), InputError> {
    let cs: CertifySettings =
        crate::error::parse_section(model.system.certification.as_ref(), file, "certification")?;
    cs.validate_for(file, &model.system.domain)?;
    let bs = BaselineSettings::from_spec(&model.system, file)?;
    Ok((cs, bs))
}

/// C5's longest hold when the file sets none. Up to 3 states a hold of 8 costs C5 about 1.3–2×
/// its time and certifies more on every bundled system (3-D golden: 45.0 → 55.4 % of X, 78 →
/// 96 % of the reference; 2-D paper 26.9 → 27.8 %; VdP 27.1 → 35.4 %; README "Held witnesses
/// by default"); from 4 states a longer hold multiplies a C5 layer's cost there, where C5 is
/// the stage that the time budget cuts, so it stays 1.
pub fn default_extension_hold(n: usize) -> usize {
    if n <= 3 {
        8
    } else {
        1
    }
}

fn is_true(v: &bool) -> bool {
    *v
}

/// `certification.milp`: a boolean, or an error that names the setting (serde's does not).
fn milp_setting<'de, D: serde::Deserializer<'de>>(d: D) -> Result<bool, D::Error> {
    let v = serde_json::Value::deserialize(d)?;
    v.as_bool()
        .ok_or_else(|| serde::de::Error::custom(format!("milp must be true or false, not {v}")))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_address_space_limit_is_read_from_proc_limits() {
        let capped = "Limit                     Soft Limit           Hard Limit           Units     \n\
                      Max cpu time              unlimited            unlimited            seconds   \n\
                      Max address space         4294967296           unlimited            bytes     \n";
        assert_eq!(parse_address_space_limit(capped), Some(4 << 30));
        let free =
            "Max address space         unlimited            unlimited            bytes     \n";
        assert_eq!(parse_address_space_limit(free), None);
        assert_eq!(parse_address_space_limit(""), None);
        // The default budget never exceeds half of this process's own limit.
        if let Some(b) = address_space_limit() {
            assert!(default_memory_mb() <= ((b >> 20) / 2).max(64));
        }
    }
}
