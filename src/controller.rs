//! The switching controller of a certificate (SCHEMA.md, "What the theorem then says") and the
//! paper's greedy rule. Guarantees: `Controller::input` returns only what the certificate
//! licenses — `u*+K(x−x*)` when `ν(x) ≤ c1`, the witness of a *proved* C2 leaf containing `x`
//! when `ν(x) ≤ c2`, the witness of a *proved* C4 leaf containing `x` when `x ∈ D` — and
//! otherwise an error saying why (`OutsideD`, `NoWitness`); it never invents an input.
//! `ν` and `ω` are evaluated in f64 here (this is the runtime controller): the certificate's
//! guarantee is for exact states, so a state within rounding of a level set may be classified
//! either way; any proved leaf that contains it is a valid choice. `greedy_input` is the paper's
//! rule and is NOT certified.

use crate::error::InputError;
use crate::nn::Mlp;
use crate::partition::PartitionIndex;
use crate::quadratic::{LinearFeedback, Quadratic};
use crate::schema::{Certificate, Leaf, LeafKind, Node};
use crate::system::System;
use serde_json::json;
use std::fmt;

/// Which branch of the switching rule produced an input.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, PartialOrd, Ord)]
pub enum Mode {
    /// `ν(x) ≤ c1`: the linear feedback `u* + K(x−x*)` (condition C1).
    Linear,
    /// `c1 < ν(x) ≤ c2`: the constant witness of the C2 leaf containing `x`.
    EllipsoidWitness,
    /// `ν(x) > c2`, `ω(x) ≤ ω2`: the constant witness of the C4 leaf containing `x`.
    ValueWitness,
}

impl Mode {
    pub fn name(&self) -> &'static str {
        match self {
            Mode::Linear => "linear",
            Mode::EllipsoidWitness => "c2_witness",
            Mode::ValueWitness => "c4_witness",
        }
    }
}

/// Why the certified controller has no input for a state.
#[derive(Clone, Debug, PartialEq)]
pub enum ControlError {
    /// `x` is not in the certified set `D = {x ∈ X : ω(x) ≤ ω2} ∪ E_c2` (as far as f64 tells).
    OutsideD {
        x: Vec<f64>,
        nu: f64,
        omega: Option<f64>,
        reason: String,
    },
    /// `ν(x) ≤ c2` in f64 but no proved C2 (or C4) leaf contains `x`: only possible within
    /// rounding of a level set or for a certificate that does not pass the checker.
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
            } => {
                write!(
                    f,
                    "state {x:?} is outside the certified set D ({reason}; ν = {nu:.6}"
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

fn is_witness(l: &Leaf) -> bool {
    l.t == LeafKind::Proved && l.u.is_some()
}

/// The certified switching controller (plus the uncertified greedy rule).
#[derive(Clone, Debug)]
pub struct Controller {
    /// The system of the certificate's model (for `f`, `U`, `X`).
    pub system: System,
    pub n: usize,
    pub m: usize,
    pub x_eq: Vec<f64>,
    pub u_eq: Vec<f64>,
    /// `ν(x) = (x−x*)ᵀP(x−x*)`.
    pub nu: Quadratic,
    /// `u* + K(x−x*)`.
    pub feedback: LinearFeedback,
    pub c1: f64,
    pub c2: f64,
    pub kappa: f64,
    pub delta_nu: f64,
    pub omega1: f64,
    pub omega2: f64,
    pub delta_omega: f64,
    pub c2_index: PartitionIndex,
    pub c4_index: PartitionIndex,
    net: Mlp,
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

impl Controller {
    /// Build the controller of a certificate (structure is validated; the proofs are the
    /// checker's business).
    pub fn from_certificate(cert: &Certificate) -> Result<Controller, InputError> {
        Self::from_certificate_named(cert, "certificate")
    }

    /// Same, naming `file` in error messages.
    pub fn from_certificate_named(
        cert: &Certificate,
        file: &str,
    ) -> Result<Controller, InputError> {
        let system = System::from_spec(cert.model.system.clone(), file).map_err(|mut e| {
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
        let c2_index = PartitionIndex::new(&cert.conditions.c2, n, file, "conditions.c2")?;
        let c4_index = PartitionIndex::new(&cert.conditions.c4, n, file, "conditions.c4")?;
        for (idx, name) in [(&c2_index, "conditions.c2"), (&c4_index, "conditions.c4")] {
            for (i, node) in idx.nodes().iter().enumerate() {
                if let Node::Leaf(l) = node {
                    if l.t == LeafKind::Proved {
                        match &l.u {
                            Some(u) if u.len() == m && u.iter().all(|v| v.is_finite()) => {}
                            _ => {
                                return Err(InputError::new(
                                    file,
                                    format!("{name}.nodes[{i}].u"),
                                    format!(
                                        "a proved leaf needs a witness input of {m} finite entries"
                                    ),
                                ))
                            }
                        }
                    }
                }
            }
        }
        Ok(Controller {
            system,
            n,
            m,
            x_eq: th.x_eq.clone(),
            u_eq: th.u_eq.clone(),
            nu: Quadratic::at_point(&th.p, &th.x_eq),
            feedback: LinearFeedback::new(&th.k, &th.x_eq, &th.u_eq),
            c1: th.c1,
            c2: th.c2,
            kappa: th.kappa,
            delta_nu: th.delta_nu,
            omega1: th.omega1,
            omega2: th.omega2,
            delta_omega: th.delta_omega,
            c2_index,
            c4_index,
            net,
        })
    }

    /// `ν(x) = (x−x*)ᵀP(x−x*)` in f64.
    pub fn nu(&self, x: &[f64]) -> f64 {
        self.nu.eval(x)
    }

    /// `ω(x) = ω̃(x, x)` in f64.
    pub fn omega(&self, x: &[f64]) -> f64 {
        self.net.omega(x)
    }

    /// `u* + K(x−x*)`.
    pub fn linear_input(&self, x: &[f64]) -> Vec<f64> {
        self.feedback.eval(x)
    }

    /// Whether `x` is in the certified set `D` (f64 evaluation of ν and ω).
    pub fn in_certified_set(&self, x: &[f64]) -> bool {
        self.input(x).is_ok()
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
            });
        }
        if nu <= self.c1 {
            return Ok((self.linear_input(x), Mode::Linear));
        }
        if nu <= self.c2 {
            if let Some((_, l, _)) = self.c2_index.find(x, is_witness) {
                return Ok((l.u.clone().expect("witness"), Mode::EllipsoidWitness));
            }
        }
        // Outside E_c2 (or on its rim without a C2 witness): x ∈ D needs ω(x) ≤ ω2, and then
        // (C3 ⇒ ω(x) > ω1) x lies in a non-excluded, hence proved, C4 leaf.
        let omega = self.omega(x);
        let leaf = self.c4_index.find(x, |l| {
            is_witness(l) && (l.d == Some(true) || omega <= self.omega2)
        });
        match leaf {
            Some((_, l, _)) => Ok((l.u.clone().expect("witness"), Mode::ValueWitness)),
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

    /// The controller as data: the rule, its parameters, and every proved leaf box with its input.
    pub fn to_json(&self) -> serde_json::Value {
        let boxes = |idx: &PartitionIndex, with_d: bool| -> Vec<serde_json::Value> {
            idx.leaves()
                .into_iter()
                .filter(|(_, l)| is_witness(l))
                .map(|(b, l)| {
                    let lo: Vec<f64> = b.iter().map(|v| v[0]).collect();
                    let hi: Vec<f64> = b.iter().map(|v| v[1]).collect();
                    if with_d {
                        json!({"lo": lo, "hi": hi, "u": l.u, "in_d": l.d == Some(true)})
                    } else {
                        json!({"lo": lo, "hi": hi, "u": l.u})
                    }
                })
                .collect()
        };
        json!({
            "format": "dosverify-controller",
            "rule": "with e = x - x_eq and nu = e'Pe: if nu <= c1 then u = u_eq + K e; \
                     else if nu <= c2 then u = the input of a c2 box containing x; \
                     else if omega(x) <= omega2 (omega = the certificate's network at (x, x)) \
                     then u = the input of a c4 box containing x; else x is outside the \
                     certified set. Boxes are closed; on a shared face any containing box works.",
            "x_eq": self.x_eq,
            "u_eq": self.u_eq,
            "P": self.nu.p,
            "K": self.feedback.k,
            "c1": self.c1,
            "c2": self.c2,
            "omega1": self.omega1,
            "omega2": self.omega2,
            "c2_boxes": boxes(&self.c2_index, false),
            "c4_boxes": boxes(&self.c4_index, true),
        })
    }
}
