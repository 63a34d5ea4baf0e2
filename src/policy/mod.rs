//! The closed-loop policy `u = π(x) = clamp_U(u* + π̃(x) − π̃(x*))` (SCHEMA.md, "The policy"): a
//! ReLU network `π̃: R^n → R^m` saturated into `U` by construction. Here: its f64 evaluation
//! (the runtime controller, training), and the enclosures the certifier proves with — the range
//! of `π` over a box, its interval Jacobian, and the closed-loop image `f(B, π(B))` by the
//! mean-value form. Guarantee: for every point of the box, `bound`, `jacobian` and
//! `closed_loop_image` enclose the exact real values (outward-rounded interval arithmetic; a
//! ReLU or clamp whose argument's interval meets its kink gets the slope `[0, 1]`, which holds
//! for the one-sided derivatives along any segment, so the mean-value form stays valid for this
//! piecewise-linear `π`).

pub mod train;

use crate::interval::Interval;
use crate::linalg::scale;
use crate::nn::{Mlp, Workspace};
use crate::schema::PolicySpec;
use crate::system::System;

/// How `π̃` is centred (`PolicySpec.centre`).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Centre {
    /// `u = clamp_U(u* + π̃(x) − π̃(x*))`: `π(x*) = u*` exactly.
    Equilibrium,
    /// `u = clamp_U(π̃(x))`.
    None,
}

impl Centre {
    pub fn name(self) -> &'static str {
        match self {
            Centre::Equilibrium => "equilibrium",
            Centre::None => "none",
        }
    }
}

/// A policy with its network and the data of its saturation.
#[derive(Clone, Debug)]
pub struct Policy {
    pub net: Mlp,
    pub centre: Centre,
    pub u_eq: Vec<f64>,
    pub x_eq: Vec<f64>,
    pub ubox: Vec<Interval>,
    /// `π̃(x*)` in f64 (runtime) and enclosed (proofs); zeros for `Centre::None`.
    at_eq: Vec<f64>,
    at_eq_i: Vec<Interval>,
    /// The layers as rows (weights `out×in`, biases), for the interval passes.
    layers: Vec<(Vec<Vec<f64>>, Vec<f64>)>,
}

/// Why a policy does not fit its system (the field of `policy` at fault, and the message).
pub type PolicyError = (String, String);

impl Policy {
    /// The policy of a model file for `sys`: shapes `n → … → m`, finite parameters, a known
    /// centre. Errors name the field under `policy`.
    pub fn from_spec(spec: &PolicySpec, sys: &System) -> Result<Policy, PolicyError> {
        let (n, m) = (sys.n, sys.m);
        if m == 0 {
            return Err((
                "policy".into(),
                "the system has no inputs, so it takes no policy".into(),
            ));
        }
        let centre = match spec.centre.as_str() {
            "equilibrium" => Centre::Equilibrium,
            "none" => Centre::None,
            other => {
                return Err((
                    "policy.centre".into(),
                    format!("\"{other}\" is not \"equilibrium\" or \"none\""),
                ))
            }
        };
        let net =
            Mlp::from_spec_any(&spec.network).map_err(|e| ("policy.network".to_string(), e))?;
        if net.input_dim() != n {
            return Err((
                "policy.network.layers[0].weights".into(),
                format!(
                    "the policy takes {} inputs, the system has n = {n} states",
                    net.input_dim()
                ),
            ));
        }
        if net.output_dim() != m {
            let last = spec.network.layers.len() - 1;
            return Err((
                format!("policy.network.layers[{last}].weights"),
                format!(
                    "the policy has {} outputs, the system has m = {m} inputs",
                    net.output_dim()
                ),
            ));
        }
        let layers = spec
            .network
            .layers
            .iter()
            .map(|l| (l.weights.clone(), l.biases.clone()))
            .collect();
        let mut p = Policy {
            net,
            centre,
            u_eq: sys.u_eq.clone(),
            x_eq: sys.x_eq.clone(),
            ubox: sys.input_box.clone(),
            at_eq: vec![0.0; m],
            at_eq_i: vec![Interval::ZERO; m],
            layers,
        };
        if centre == Centre::Equilibrium {
            let mut ws = p.net.workspace();
            p.at_eq = p.net.forward_vec_ws(&sys.x_eq, &mut ws).to_vec();
            let xe: Vec<Interval> = sys.x_eq.iter().map(|&v| Interval::point(v)).collect();
            p.at_eq_i = p.net_interval(&xe).0;
        }
        Ok(p)
    }

    /// The spec written to a model file.
    pub fn to_spec(&self) -> PolicySpec {
        PolicySpec {
            network: self.net.to_spec(),
            centre: self.centre.name().into(),
        }
    }

    pub fn n(&self) -> usize {
        self.net.input_dim()
    }

    pub fn m(&self) -> usize {
        self.net.output_dim()
    }

    /// The unclamped `u* + (π̃(x) − π̃(x*))` from the network output `z` (f64).
    fn unclamped(&self, z: &[f64]) -> Vec<f64> {
        match self.centre {
            Centre::Equilibrium => z
                .iter()
                .zip(&self.at_eq)
                .zip(&self.u_eq)
                .map(|((v, a), u)| u + (v - a))
                .collect(),
            Centre::None => z.to_vec(),
        }
    }

    /// `π(x)` in f64 (the runtime controller).
    pub fn eval(&self, x: &[f64]) -> Vec<f64> {
        thread_local! {
            static WS: std::cell::RefCell<Workspace> = std::cell::RefCell::new(Workspace::default());
        }
        WS.with(|w| self.eval_ws(x, &mut w.borrow_mut()))
    }

    /// `π(x)` with a workspace (whose activations a `backward_vec` can then use).
    pub fn eval_ws(&self, x: &[f64], ws: &mut Workspace) -> Vec<f64> {
        let z = self.net.forward_vec_ws(x, ws).to_vec();
        self.clamp(&self.unclamped(&z))
    }

    /// The unclamped value and the clamp's slope per input (1 inside `U`, 0 outside) at `x`.
    pub fn eval_parts(&self, x: &[f64], ws: &mut Workspace) -> (Vec<f64>, Vec<f64>) {
        let z = self.net.forward_vec_ws(x, ws).to_vec();
        let v = self.unclamped(&z);
        let slope = v
            .iter()
            .zip(&self.ubox)
            .map(|(v, b)| if *v > b.lo && *v < b.hi { 1.0 } else { 0.0 })
            .collect();
        (v, slope)
    }

    /// Componentwise clamp to `U`.
    pub fn clamp(&self, v: &[f64]) -> Vec<f64> {
        v.iter()
            .zip(&self.ubox)
            .map(|(v, b)| v.clamp(b.lo, b.hi))
            .collect()
    }

    /// IBP of `π̃` over `b`: the output and every hidden layer's pre-activation bounds.
    fn net_interval(&self, b: &[Interval]) -> (Vec<Interval>, Vec<Vec<Interval>>) {
        let mut a: Vec<Interval> = b.to_vec();
        let mut pre = Vec::with_capacity(self.layers.len());
        let last = self.layers.len() - 1;
        for (l, (w, bias)) in self.layers.iter().enumerate() {
            let z: Vec<Interval> = w
                .iter()
                .zip(bias)
                .map(|(row, &b0)| {
                    let mut s = Interval::point(b0);
                    for (wij, aj) in row.iter().zip(&a) {
                        s = s + scale(*wij, *aj);
                    }
                    s
                })
                .collect();
            if l < last {
                a = z.iter().map(|v| v.relu()).collect();
                pre.push(z);
            } else {
                a = z;
            }
        }
        (a, pre)
    }

    /// The unclamped `u* + (π̃(B) − π̃(x*))` enclosed.
    fn unclamped_interval(&self, z: &[Interval]) -> Vec<Interval> {
        match self.centre {
            Centre::Equilibrium => z
                .iter()
                .zip(&self.at_eq_i)
                .zip(&self.u_eq)
                .map(|((v, a), u)| Interval::point(*u) + (*v - *a))
                .collect(),
            Centre::None => z.to_vec(),
        }
    }

    fn clamp_interval(&self, v: &[Interval]) -> Vec<Interval> {
        v.iter()
            .zip(&self.ubox)
            .map(|(v, u)| Interval::new(v.lo.clamp(u.lo, u.hi), v.hi.clamp(u.lo, u.hi)))
            .collect()
    }

    /// `π(B) ⊆ U`, enclosed by interval bound propagation.
    pub fn bound(&self, b: &[Interval]) -> Vec<Interval> {
        let (z, _) = self.net_interval(b);
        self.clamp_interval(&self.unclamped_interval(&z))
    }

    /// `π(B)` and an interval Jacobian `J` (m×n) of `π` over `B`: `π(x) − π(y) ∈ J·(x − y)` for
    /// `x, y ∈ B` (forward mode: `J = D_clamp·W_L·D_{L−1}·…·D_1·W_1`, the `D` from the IBP
    /// pre-activation bounds).
    pub fn jacobian(&self, b: &[Interval]) -> (Vec<Interval>, Vec<Vec<Interval>>) {
        let n = b.len();
        let (z, pre) = self.net_interval(b);
        // J of the current activations w.r.t. x, rows = neurons.
        let mut ja: Vec<Vec<Interval>> = (0..n)
            .map(|i| {
                (0..n)
                    .map(|j| {
                        if i == j {
                            Interval::ONE
                        } else {
                            Interval::ZERO
                        }
                    })
                    .collect()
            })
            .collect();
        let last = self.layers.len() - 1;
        for (l, (w, _)) in self.layers.iter().enumerate() {
            let mut jz: Vec<Vec<Interval>> = w
                .iter()
                .map(|row| {
                    (0..n)
                        .map(|j| {
                            let mut s = Interval::ZERO;
                            for (k, wik) in row.iter().enumerate() {
                                if *wik != 0.0 {
                                    s = s + scale(*wik, ja[k][j]);
                                }
                            }
                            s
                        })
                        .collect()
                })
                .collect();
            if l < last {
                for (row, zi) in jz.iter_mut().zip(&pre[l]) {
                    relu_slope(zi.lo, zi.hi, row);
                }
            }
            ja = jz;
        }
        let v = self.unclamped_interval(&z);
        for (row, (vi, u)) in ja.iter_mut().zip(v.iter().zip(&self.ubox)) {
            // The clamp: slope 1 strictly inside U, 0 where v stays on one side of it.
            if vi.lo >= u.lo && vi.hi <= u.hi {
                continue;
            }
            if vi.hi <= u.lo || vi.lo >= u.hi {
                row.iter_mut().for_each(|e| *e = Interval::ZERO);
            } else {
                row.iter_mut().for_each(|e| *e = e.hull(&Interval::ZERO));
            }
        }
        (self.clamp_interval(&v), ja)
    }
}

/// Multiply a Jacobian row by the ReLU's slope over `[lo, hi]`: 1, 0, or `[0, 1]`.
fn relu_slope(lo: f64, hi: f64, row: &mut [Interval]) {
    if lo >= 0.0 {
        return;
    }
    if hi <= 0.0 {
        row.iter_mut().for_each(|e| *e = Interval::ZERO);
    } else {
        row.iter_mut().for_each(|e| *e = e.hull(&Interval::ZERO));
    }
}

/// The closed loop under `π` over `B`: `z ⊇ f(B, π(B))` (the natural extension with the range
/// `π(B)`, intersected with the mean-value form `f(c, π(c)) + (J_x + J_u·J_π)(B − c)` about the
/// box midpoint `c`), and the closed-loop interval Jacobian (n×n, row-major).
pub fn closed_loop_image(
    sys: &System,
    pol: &Policy,
    b: &[Interval],
) -> (Vec<Interval>, Vec<Interval>) {
    let (n, m) = (sys.n, sys.m);
    let (ub, jp) = pol.jacobian(b);
    let (fx, jx, ju) = sys.jacobian_interval(b, &ub);
    let c: Vec<Interval> = b.iter().map(|x| Interval::point(x.mid())).collect();
    let uc = pol.bound(&c);
    let mut fc = vec![Interval::ZERO; n];
    sys.step_interval(&c, &uc, &mut fc);
    let mut jcl = vec![Interval::ZERO; n * n];
    for i in 0..n {
        for j in 0..n {
            let mut s = jx[i * n + j];
            for l in 0..m {
                s = s + ju[i * m + l] * jp[l][j];
            }
            jcl[i * n + j] = s;
        }
    }
    let img = (0..n)
        .map(|i| {
            let mut mv = fc[i];
            for j in 0..n {
                mv = mv + jcl[i * n + j] * (b[j] - c[j]);
            }
            fx[i].intersect(&mv).unwrap_or(fx[i])
        })
        .collect();
    (img, jcl)
}
