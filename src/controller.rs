//! The switching controller of a certificate (SCHEMA.md, "What the theorem then says") and the
//! paper's greedy rule. Guarantees: `Controller::input` returns only what the certificate
//! licenses. If `x ∈ D`: `u*+K(x−x*)` when `ν(x) ≤ c1`, `clamp_U(u*+K(x−x*))` when `ν(x) ≤ cm`
//! (C2's matrix argument, when the certificate has one), the witness of a *proved* C2 leaf
//! containing `x` when `ν(x) ≤ c2`, the witness of a *proved* C4 leaf containing `x` when
//! `ω(x) ≤ ω2` (or the leaf is proved inside D). Otherwise, in the extension `D⁺ \ D`, the
//! witness of the C5 `reach` leaf of **lowest layer** containing `x`, to be held for the leaf's
//! `s` steps (`Mode::Extension::hold`; the image after them is in `D` or in a strictly lower
//! layer). Otherwise an error saying why (`OutsideD`, `NoWitness`); it never
//! invents an input. For a system without inputs (`m = 0`) every input is the empty vector and
//! the modes still say which condition applies. `ν` and `ω` are evaluated in f64 here (this is
//! the runtime controller; `ν` is centred at the midpoint of the certificate's centre box): the
//! certificate's guarantee is for exact states, so a state within rounding of a level set may be
//! classified either way; any proved leaf that contains it is a valid choice. Point location is
//! O(depth) per tree (more only on shared faces). `greedy_input` is the paper's rule and is NOT
//! certified.

use crate::error::InputError;
use crate::interval::Interval;
use crate::nn::Mlp;
use crate::partition::{AsIndex, NodeRef, PartitionIndex};
use crate::quadratic::{LinearFeedback, Quadratic};
use crate::schema::{Certificate, Leaf, LeafKind};
use crate::system::System;
use std::fmt;

/// Which branch of the switching rule produced an input.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, PartialOrd, Ord)]
pub enum Mode {
    /// `ν(x) ≤ c1`: the linear feedback `u* + K(x−x*)` (condition C1).
    Linear,
    /// `c1 < ν(x) ≤ cm`: the saturated feedback `clamp_U(u* + K(x−x*))` (C2's matrix argument).
    Saturated,
    /// `c1 < ν(x) ≤ c2`: the constant witness of the C2 leaf containing `x`.
    EllipsoidWitness,
    /// `ν(x) > c2`, `ω(x) ≤ ω2`: the constant witness of the C4 leaf containing `x`.
    ValueWitness,
    /// As `ValueWitness`, on a C4 leaf whose witness is the policy: `π(x)`.
    ValuePolicy,
    /// `x ∉ D`: the witness of the lowest-layer C5 `reach` leaf containing `x` (condition C5),
    /// to be held for `hold` steps (the leaf's `s`, 1 without it) whatever the states in
    /// between: only the state after the hold is certified to be in D or a lower layer.
    Extension { layer: u32, hold: u32 },
    /// As `Extension`, with the policy `π` as the witness: `π(x)` is applied at every step of
    /// the hold (the leaf's `s` steps, 1 without it).
    ExtensionPolicy { layer: u32, hold: u32 },
}

impl Mode {
    /// The branch's name (the same for every layer of the extension).
    pub fn name(&self) -> &'static str {
        match self {
            Mode::Linear => "linear",
            Mode::Saturated => "saturated_linear",
            Mode::EllipsoidWitness => "c2_witness",
            Mode::ValueWitness => "c4_witness",
            Mode::ValuePolicy => "c4_policy",
            Mode::Extension { .. } => "c5_witness",
            Mode::ExtensionPolicy { .. } => "c5_policy",
        }
    }

    /// The name with the layer for the extension (`c5_witness_layer_3`), as written to CSV.
    pub fn label(&self) -> String {
        match self {
            Mode::Extension { layer, .. } => format!("c5_witness_layer_{layer}"),
            Mode::ExtensionPolicy { layer, .. } => format!("c5_policy_layer_{layer}"),
            m => m.name().to_string(),
        }
    }

    /// The C5 layer of an extension step (`None` inside D).
    pub fn layer(&self) -> Option<u32> {
        match self {
            Mode::Extension { layer, .. } | Mode::ExtensionPolicy { layer, .. } => Some(*layer),
            _ => None,
        }
    }

    /// Whether the input comes from D's controller (C1, C2 or C4).
    pub fn in_d(&self) -> bool {
        self.layer().is_none()
    }
}

/// Why the certified controller has no input for a state.
#[derive(Clone, Debug, PartialEq)]
pub enum ControlError {
    /// `x` is not in the certified set (`D = {x ∈ X : ω(x) ≤ ω2} ∪ E_c2`, or `D⁺` with the
    /// extension's `reach` leaves) as far as f64 tells. `set` names it (`"D"` or `"D⁺"`).
    OutsideD {
        x: Vec<f64>,
        nu: f64,
        omega: Option<f64>,
        reason: String,
        set: &'static str,
    },
    /// `ν(x) ≤ c2` in f64 but no proved C2 (or C4) leaf and no C5 `reach` leaf contains `x`:
    /// only possible within rounding of a level set or for a certificate that does not pass the
    /// checker.
    NoWitness { x: Vec<f64>, nu: f64 },
    /// The state has the wrong dimension or is not finite.
    BadState { x: Vec<f64>, expected: usize },
}

impl fmt::Display for ControlError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            ControlError::OutsideD {
                x,
                nu,
                omega,
                reason,
                set,
            } => {
                write!(
                    f,
                    "state {x:?} is outside the certified set {set} ({reason}; ν = {nu:.6}"
                )?;
                if let Some(w) = omega {
                    write!(f, ", ω = {w:.6}")?;
                }
                write!(f, ")")
            }
            ControlError::NoWitness { x, nu } => write!(
                f,
                "no proved leaf contains state {x:?} although ν = {nu:.6} ≤ c2 in f64"
            ),
            ControlError::BadState { x, expected } => {
                write!(f, "state {x:?} must have {expected} finite components")
            }
        }
    }
}

impl std::error::Error for ControlError {}

/// A leaf whose witness the controller may use (validated: it carries `m` entries, or none when
/// `m = 0`).
fn is_witness(l: &Leaf) -> bool {
    l.t == LeafKind::Proved
}

/// The certified switching controller (plus the uncertified greedy rule).
#[derive(Clone, Debug)]
pub struct Controller {
    /// The system of the certificate's model (for `f`, `U`, `X`).
    pub system: System,
    pub n: usize,
    /// The number of inputs (0 for a system without inputs: every input is `[]`).
    pub m: usize,
    pub x_eq: Vec<f64>,
    pub u_eq: Vec<f64>,
    /// `ν(x) = (x−x̂)ᵀP(x−x̂)`, `x̂` the midpoint of the centre box in f64.
    pub nu: Quadratic,
    /// `u* + K(x−x*)`.
    pub feedback: LinearFeedback,
    pub c1: f64,
    /// C2's matrix argument covers `E_cm` with the saturated feedback (`cm = c1` without one).
    pub cm: f64,
    pub c2: f64,
    pub kappa: f64,
    pub delta_nu: f64,
    pub omega1: f64,
    pub omega2: f64,
    pub delta_omega: f64,
    pub c2_index: PartitionIndex,
    pub c4_index: PartitionIndex,
    /// The extension's tree (SCHEMA.md "C5"), when the certificate has one.
    pub c5_index: Option<PartitionIndex>,
    /// The largest layer of a C5 `reach` leaf (0 without an extension).
    pub extension_layers: u32,
    /// Steps from `D⁺` into `D` at most: per layer its longest hold, summed (`extension_layers`
    /// without holds).
    pub extension_steps: u32,
    net: Mlp,
    /// The model's policy (C5 leaves may name it as their witness).
    pub policy: Option<crate::policy::Policy>,
}

fn matrix(
    rows: &[Vec<f64>],
    r: usize,
    c: usize,
    file: &str,
    field: &str,
) -> Result<(), InputError> {
    if rows.len() != r || rows.iter().any(|row| row.len() != c) {
        return Err(InputError::new(
            file,
            field,
            format!("must be a {r}×{c} matrix"),
        ));
    }
    if rows.iter().flatten().any(|v| !v.is_finite()) {
        return Err(InputError::new(file, field, "entries must be finite"));
    }
    Ok(())
}

/// A witness `u` of a leaf that needs one: `m` finite entries, or none at all when `m = 0`.
fn check_witness(l: &Leaf, m: usize, file: &str, field: String) -> Result<(), InputError> {
    match (&l.u, m) {
        (None, 0) => Ok(()),
        (Some(_), 0) => Err(InputError::new(
            file,
            field,
            "the system has no inputs, so a leaf carries no witness",
        )),
        (Some(u), _) if u.len() == m && u.iter().all(|v| v.is_finite()) => Ok(()),
        _ => Err(InputError::new(
            file,
            field,
            format!("a {} leaf needs a witness input of {m} finite entries", l.t),
        )),
    }
}

/// Validate the extension's leaves; returns the largest layer and the steps into `D` at most
/// (per layer its longest hold, summed).
fn check_extension(
    idx: &PartitionIndex,
    m: usize,
    has_policy: bool,
    file: &str,
) -> Result<(u32, u32), InputError> {
    let mut layers = 0;
    let mut hold: std::collections::BTreeMap<u32, u32> = Default::default();
    for i in 0..idx.node_count() {
        let NodeRef::Leaf(l) = idx.node(i) else {
            continue;
        };
        let at = |f: &str| format!("conditions.c5.nodes[{i}]{f}");
        match l.t {
            LeafKind::InD | LeafKind::None => {}
            LeafKind::Reach => {
                match l.k {
                    Some(k) if k >= 1 => {
                        layers = layers.max(k);
                        let h = hold.entry(k).or_insert(1);
                        *h = (*h).max(l.s.unwrap_or(1));
                    }
                    _ => {
                        return Err(InputError::new(
                            file,
                            at(".k"),
                            "a reach leaf needs a layer k ≥ 1",
                        ))
                    }
                }
                if l.w.is_some() {
                    if l.u.is_some() || !has_policy {
                        return Err(InputError::new(
                            file,
                            at(".w"),
                            "a leaf with the policy as witness needs a model with a policy and no `u`",
                        ));
                    }
                } else {
                    check_witness(l, m, file, at(".u"))?;
                }
                if l.s.is_some_and(|s| !(2..=64).contains(&s)) {
                    return Err(InputError::new(
                        file,
                        at(".s"),
                        "a hold s must be in 2..=64 (a one-step witness has no s)",
                    ));
                }
            }
            t => {
                return Err(InputError::new(
                    file,
                    at(".t"),
                    format!("C5 leaves are in_d, reach or none, not {t}"),
                ))
            }
        }
    }
    // Layers without a leaf still take a step. `layers` comes from the file (up to u32::MAX
    // with a single leaf), so the sum is over the stored holds only, saturated.
    let extra: u64 = hold.values().map(|h| u64::from(*h) - 1).sum();
    let steps = (u64::from(layers) + extra).min(u64::from(u32::MAX)) as u32;
    Ok((layers, steps))
}

impl Controller {
    /// Build the controller of a certificate (structure is validated; the proofs are the
    /// checker's business).
    pub fn from_certificate<P: AsIndex>(cert: &Certificate<P>) -> Result<Controller, InputError> {
        Self::from_certificate_named(cert, "certificate")
    }

    /// Same, naming `file` in error messages.
    pub fn from_certificate_named<P: AsIndex>(
        cert: &Certificate<P>,
        file: &str,
    ) -> Result<Controller, InputError> {
        let system =
            System::from_spec_autonomous_ok(cert.model.system.clone(), file).map_err(|mut e| {
                e.field = format!("model.system.{}", e.field);
                e
            })?;
        let (n, m) = (system.n, system.m);
        let th = &cert.theorem;
        if th.x_eq.len() != n {
            return Err(InputError::new(
                file,
                "theorem.x_eq",
                format!("has {} entries, expected {n}", th.x_eq.len()),
            ));
        }
        if th.u_eq.len() != m {
            return Err(InputError::new(
                file,
                "theorem.u_eq",
                format!("has {} entries, expected {m}", th.u_eq.len()),
            ));
        }
        if th.centre.len() != n
            || th
                .centre
                .iter()
                .any(|[lo, hi]| !(lo.is_finite() && hi.is_finite() && lo <= hi))
        {
            return Err(InputError::new(
                file,
                "theorem.centre",
                format!("must be {n} finite intervals [lo, hi]"),
            ));
        }
        matrix(&th.p, n, n, file, "theorem.p")?;
        matrix(&th.k, m, n, file, "theorem.k")?;
        for (name, v) in [
            ("c1", th.c1),
            ("c2", th.c2),
            ("omega1", th.omega1),
            ("omega2", th.omega2),
        ] {
            if !v.is_finite() {
                return Err(InputError::new(
                    file,
                    format!("theorem.{name}"),
                    "must be finite",
                ));
            }
        }
        let net = Mlp::from_spec(&cert.model.network)
            .map_err(|e| InputError::new(file, "model.network", e))?;
        if net.input_dim() != 2 * n {
            return Err(InputError::new(
                file,
                "model.network.layers[0]",
                format!("has {} inputs, expected 2n = {}", net.input_dim(), 2 * n),
            ));
        }
        let c2_index = cert.conditions.c2.index(n, file, "conditions.c2")?;
        let c4_index = cert.conditions.c4.index(n, file, "conditions.c4")?;
        let policy = match &cert.model.policy {
            Some(ps) => Some(
                crate::policy::Policy::from_spec(ps, &system)
                    .map_err(|(f, msg)| InputError::new(file, format!("model.{f}"), msg))?,
            ),
            None => None,
        };
        for (idx, name) in [(&c2_index, "conditions.c2"), (&c4_index, "conditions.c4")] {
            for i in 0..idx.node_count() {
                if let NodeRef::Leaf(l) = idx.node(i) {
                    if l.w.is_some() {
                        // Only C4's proved leaves may name the policy (as C5's reach leaves).
                        if name != "conditions.c4"
                            || l.t != LeafKind::Proved
                            || l.u.is_some()
                            || policy.is_none()
                        {
                            return Err(InputError::new(
                                file,
                                format!("{name}.nodes[{i}].w"),
                                "only a proved C4 leaf may have the policy as witness, with no `u` and a model with a policy",
                            ));
                        }
                    } else if l.t == LeafKind::Proved {
                        check_witness(l, m, file, format!("{name}.nodes[{i}].u"))?;
                    }
                }
            }
        }
        let c5_index = match &cert.conditions.c5 {
            Some(p) => Some(p.index(n, file, "conditions.c5")?),
            None => None,
        };
        let (layers, steps) = match &c5_index {
            Some(idx) => check_extension(idx, m, policy.is_some(), file)?,
            None => (0, 0),
        };
        if th.extension_layers != layers {
            return Err(InputError::new(
                file,
                "theorem.extension_layers",
                format!(
                    "is {} but the largest layer of a C5 reach leaf is {layers}",
                    th.extension_layers
                ),
            ));
        }
        let centre: Vec<Interval> = th
            .centre
            .iter()
            .map(|[lo, hi]| Interval::new(*lo, *hi))
            .collect();
        Ok(Controller {
            system,
            n,
            m,
            x_eq: th.x_eq.clone(),
            u_eq: th.u_eq.clone(),
            nu: Quadratic::new(&th.p, centre),
            feedback: LinearFeedback::new(&th.k, &th.x_eq, &th.u_eq),
            c1: th.c1,
            cm: cert
                .conditions
                .c2_matrix
                .as_ref()
                .map_or(th.c1, |mm| mm.level),
            c2: th.c2,
            kappa: th.kappa,
            delta_nu: th.delta_nu,
            omega1: th.omega1,
            omega2: th.omega2,
            delta_omega: th.delta_omega,
            c2_index,
            c4_index,
            c5_index,
            extension_layers: layers,
            extension_steps: steps,
            net,
            policy,
        })
    }

    /// `ν(x) = (x−x̂)ᵀP(x−x̂)` in f64.
    pub fn nu(&self, x: &[f64]) -> f64 {
        self.nu.eval(x)
    }

    /// `ω(x) = ω̃(x, x)` in f64.
    pub fn omega(&self, x: &[f64]) -> f64 {
        self.net.omega(x)
    }

    /// `u* + K(x−x*)` (the empty input when `m = 0`).
    pub fn linear_input(&self, x: &[f64]) -> Vec<f64> {
        self.feedback.eval(x)
    }

    /// `π(x)` of the model's policy (the saturated feedback when the model has none; only
    /// called for leaves that name the policy, which the constructor checked).
    pub fn policy_input(&self, x: &[f64]) -> Vec<f64> {
        match &self.policy {
            Some(p) => p.eval(x),
            None => self.saturated_input(x),
        }
    }

    /// `clamp_U(u* + K(x−x*))` (the empty input when `m = 0`).
    pub fn saturated_input(&self, x: &[f64]) -> Vec<f64> {
        self.feedback
            .eval(x)
            .iter()
            .zip(&self.system.input_box)
            .map(|(v, b)| v.clamp(b.lo, b.hi))
            .collect()
    }

    /// The witness of a validated leaf (`[]` when the system has no inputs).
    fn witness(&self, l: &Leaf) -> Vec<f64> {
        l.u.clone().unwrap_or_default()
    }

    /// Whether the certificate has C5 `reach` leaves (`D⁺ ≠ D`).
    pub fn has_extension(&self) -> bool {
        self.extension_layers > 0
    }

    /// The certified set the controller covers: `"D⁺"` with an extension, else `"D"`.
    pub fn set_name(&self) -> &'static str {
        if self.has_extension() {
            "D⁺"
        } else {
            "D"
        }
    }

    /// Whether `x` is in the certified set `D⁺` (`D` without an extension; f64 evaluation).
    pub fn in_certified_set(&self, x: &[f64]) -> bool {
        self.input(x).is_ok()
    }

    /// Whether `x` is in `D` itself (D's controller applies; f64 evaluation).
    pub fn in_d(&self, x: &[f64]) -> bool {
        self.input(x).is_ok_and(|(_, m)| m.in_d())
    }

    /// The lowest-layer C5 `reach` leaf whose closed box contains `x` (ties: the first in tree
    /// order): its layer, node index and box. `None` outside the extension's reach leaves.
    pub fn extension_leaf(&self, x: &[f64]) -> Option<(u32, usize, &Leaf, Vec<[f64; 2]>)> {
        let idx = self.c5_index.as_ref()?;
        let point: Vec<[f64; 2]> = x.iter().map(|v| [*v, *v]).collect();
        idx.intersecting(&point)
            .into_iter()
            .filter(|(_, l, _)| l.t == LeafKind::Reach)
            .map(|(i, l, b)| (l.k.unwrap_or(u32::MAX), i, l, b))
            .min_by_key(|(k, i, _, _)| (*k, *i))
    }

    /// The certified switching rule (see the module doc).
    pub fn input(&self, x: &[f64]) -> Result<(Vec<f64>, Mode), ControlError> {
        if x.len() != self.n || x.iter().any(|v| !v.is_finite()) {
            return Err(ControlError::BadState {
                x: x.to_vec(),
                expected: self.n,
            });
        }
        let nu = self.nu(x);
        if !self.system.in_domain(x) {
            return Err(ControlError::OutsideD {
                x: x.to_vec(),
                nu,
                omega: None,
                reason: "not in X".into(),
                set: self.set_name(),
            });
        }
        let err = match self.input_in_d(x, nu) {
            Ok(r) => return Ok(r),
            Err(e) => e,
        };
        if let Some((layer, _, l, _)) = self.extension_leaf(x) {
            let hold = l.s.unwrap_or(1);
            if l.w.is_some() {
                return Ok((self.policy_input(x), Mode::ExtensionPolicy { layer, hold }));
            }
            return Ok((self.witness(l), Mode::Extension { layer, hold }));
        }
        Err(match err {
            ControlError::OutsideD {
                x,
                nu,
                omega,
                reason,
                ..
            } if self.c5_index.is_some() => ControlError::OutsideD {
                x,
                nu,
                omega,
                reason: format!("{reason}, and no C5 reach leaf contains it"),
                set: self.set_name(),
            },
            e => e,
        })
    }

    /// D's rule alone (C1, C2, C4).
    fn input_in_d(&self, x: &[f64], nu: f64) -> Result<(Vec<f64>, Mode), ControlError> {
        if nu <= self.c1 {
            return Ok((self.linear_input(x), Mode::Linear));
        }
        if nu <= self.cm {
            return Ok((self.saturated_input(x), Mode::Saturated));
        }
        if nu <= self.c2 {
            if let Some((_, l, _)) = self.c2_index.find(x, is_witness) {
                return Ok((self.witness(l), Mode::EllipsoidWitness));
            }
        }
        // Outside E_c2 (or on its rim without a C2 witness): x ∈ D needs ω(x) ≤ ω2, and then
        // (C3 ⇒ ω(x) > ω1) x lies in a non-excluded, hence proved, C4 leaf.
        let omega = self.omega(x);
        let leaf = self.c4_index.find(x, |l| {
            is_witness(l) && (l.d == Some(true) || omega <= self.omega2)
        });
        match leaf {
            Some((_, l, _)) if l.w.is_some() => Ok((self.policy_input(x), Mode::ValuePolicy)),
            Some((_, l, _)) => Ok((self.witness(l), Mode::ValueWitness)),
            None if nu <= self.c2 => Err(ControlError::NoWitness { x: x.to_vec(), nu }),
            None => Err(ControlError::OutsideD {
                x: x.to_vec(),
                nu,
                omega: Some(omega),
                reason: if omega > self.omega2 {
                    "ν > c2 and ω > ω2".into()
                } else {
                    "ν > c2 and no proved C4 leaf contains it".into()
                },
                set: self.set_name(),
            }),
        }
    }

    /// The paper's rule, UNCERTIFIED: `argmin ω(f(x,u))` over a grid of `grid` points per input
    /// dimension of `U` (corners included), preferring inputs that keep `f(x,u)` in `X`.
    pub fn greedy_input(&self, x: &[f64], grid: usize) -> Vec<f64> {
        let g = grid.max(2);
        let total = crate::grid::count(g, self.m).min(1 << 20);
        let mut best: Option<(bool, f64, Vec<f64>)> = None;
        let mut u = vec![0.0; self.m];
        let mut y = vec![0.0; self.n];
        for idx in 0..total {
            crate::grid::point_into(&self.system.input_box, g, idx, &mut u);
            self.system.step(x, &u, &mut y);
            let inside = self.system.in_domain(&y);
            let w = self.omega(&y);
            let better = match &best {
                None => true,
                Some((bi, bw, _)) => (inside && !bi) || (inside == *bi && w < *bw),
            };
            if better {
                best = Some((inside, w, u.clone()));
            }
        }
        best.map(|b| b.2).unwrap_or_else(|| self.u_eq.clone())
    }
}
