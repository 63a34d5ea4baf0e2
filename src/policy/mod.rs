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
    /// The layers as rows (weights `out×in`, biases), for the interval passes, without the
    /// hidden neurons that no output depends on (`live_layers`).
    layers: Vec<(Vec<Vec<f64>>, Vec<f64>)>,
}

/// The network's layers as rows without its dead hidden neurons: those whose outgoing weights
/// into live neurons are all zero (the outputs are live). An untrained policy is the linear
/// channel beside a residual whose output weights are zero, and that is the policy kept on every
/// bundled 4–6-state example, so its interval passes would otherwise spend nine tenths of their
/// time on neurons that cannot matter. Exact: a dropped term is a product `0·a`, which `scale`
/// makes an exact zero, and adding an exact zero to these sums changes no bit.
fn live_layers(spec: &crate::schema::MlpSpec) -> Vec<(Vec<Vec<f64>>, Vec<f64>)> {
    let nl = spec.layers.len();
    // live[l][j]: neuron j of layer l's output matters.
    let mut live: Vec<Vec<bool>> = spec
        .layers
        .iter()
        .map(|l| vec![true; l.biases.len()])
        .collect();
    for l in (0..nl.saturating_sub(1)).rev() {
        let next = &spec.layers[l + 1].weights;
        for j in 0..live[l].len() {
            live[l][j] = next
                .iter()
                .zip(&live[l + 1])
                .any(|(row, &on)| on && row[j] != 0.0);
        }
    }
    spec.layers
        .iter()
        .enumerate()
        .map(|(l, layer)| {
            let keep_in = |row: &Vec<f64>| -> Vec<f64> {
                if l == 0 {
                    row.clone()
                } else {
                    row.iter()
                        .zip(&live[l - 1])
                        .filter(|(_, &on)| on)
                        .map(|(w, _)| *w)
                        .collect()
                }
            };
            let rows = layer
                .weights
                .iter()
                .zip(&live[l])
                .filter(|(_, &on)| on)
                .map(|(row, _)| keep_in(row))
                .collect();
            let biases = layer
                .biases
                .iter()
                .zip(&live[l])
                .filter(|(_, &on)| on)
                .map(|(b, _)| *b)
                .collect();
            (rows, biases)
        })
        .collect()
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
        let layers = live_layers(&spec.network);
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
    ///
    /// This is C5's inner loop with a policy witness (about two thirds of a cart-pole layer), so
    /// it skips what cannot change the sums: the first layer's product with the identity is `W_1`
    /// itself, and rows of inactive neurons are zero. Both are exact (a tight product with 0 or
    /// 1 is exact, and adding a zero to a sum that started at `+0` changes no bit), so the result
    /// is bit for bit the plain product's, which the unit test compares against.
    pub fn jacobian(&self, b: &[Interval]) -> (Vec<Interval>, Vec<Vec<Interval>>) {
        let n = b.len();
        let (z, pre) = self.net_interval(b);
        let last = self.layers.len() - 1;
        // Rows of the current layer's Jacobian (row-major, n per neuron) and which are zero.
        let mut ja: Vec<Interval> = Vec::new();
        let mut zero: Vec<bool> = Vec::new();
        let mut jz: Vec<Interval> = Vec::new();
        for (l, (w, _)) in self.layers.iter().enumerate() {
            jz.clear();
            jz.resize(w.len() * n, Interval::ZERO);
            if l == 0 {
                for (row, out) in w.iter().zip(jz.chunks_mut(n)) {
                    for (o, wij) in out.iter_mut().zip(row) {
                        if *wij != 0.0 {
                            *o = Interval::point(*wij);
                        }
                    }
                }
            } else {
                for (row, out) in w.iter().zip(jz.chunks_mut(n)) {
                    for (k, wik) in row.iter().enumerate() {
                        if *wik == 0.0 || zero[k] {
                            continue;
                        }
                        for (o, a) in out.iter_mut().zip(&ja[k * n..(k + 1) * n]) {
                            *o = *o + scale(*wik, *a);
                        }
                    }
                }
            }
            zero.clear();
            zero.resize(w.len(), false);
            if l < last {
                for ((row, zi), zr) in jz.chunks_mut(n).zip(&pre[l]).zip(zero.iter_mut()) {
                    *zr = relu_slope(zi.lo, zi.hi, row);
                }
            }
            std::mem::swap(&mut ja, &mut jz);
        }
        let v = self.unclamped_interval(&z);
        let mut out: Vec<Vec<Interval>> = ja.chunks(n).map(|r| r.to_vec()).collect();
        for (row, (vi, u)) in out.iter_mut().zip(v.iter().zip(&self.ubox)) {
            clamp_slope(*vi, *u, row);
        }
        (self.clamp_interval(&v), out)
    }
}

/// Multiply a Jacobian row by the clamp's slope for the unclamped range `v` in `[u.lo, u.hi]`:
/// 1 strictly inside U, 0 where `v` stays on one side of it, else `[0, 1]`.
fn clamp_slope(v: Interval, u: Interval, row: &mut [Interval]) {
    if v.lo >= u.lo && v.hi <= u.hi {
        return;
    }
    if v.hi <= u.lo || v.lo >= u.hi {
        row.iter_mut().for_each(|e| *e = Interval::ZERO);
    } else {
        row.iter_mut().for_each(|e| *e = e.hull(&Interval::ZERO));
    }
}

/// Multiply a Jacobian row by the ReLU's slope over `[lo, hi]`: 1, 0, or `[0, 1]`.
/// Returns whether the row is now zero (an inactive neuron).
fn relu_slope(lo: f64, hi: f64, row: &mut [Interval]) -> bool {
    if lo >= 0.0 {
        return false;
    }
    if hi <= 0.0 {
        row.iter_mut().for_each(|e| *e = Interval::ZERO);
        true
    } else {
        row.iter_mut().for_each(|e| *e = e.hull(&Interval::ZERO));
        false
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

#[cfg(test)]
mod tests {
    use super::*;
    use rand::{Rng, SeedableRng};

    /// `p` with every layer of `spec`, no neuron dropped.
    fn unpruned(p: &Policy, spec: &PolicySpec) -> Policy {
        Policy {
            layers: spec
                .network
                .layers
                .iter()
                .map(|l| (l.weights.clone(), l.biases.clone()))
                .collect(),
            ..p.clone()
        }
    }

    /// The plain forward-mode product (the oracle; on `unpruned` layers): every term summed, no
    /// row skipped.
    fn jacobian_plain(p: &Policy, b: &[Interval]) -> Vec<Vec<Interval>> {
        let n = b.len();
        let (z, pre) = p.net_interval(b);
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
        let last = p.layers.len() - 1;
        for (l, (w, _)) in p.layers.iter().enumerate() {
            let mut jz: Vec<Vec<Interval>> = w
                .iter()
                .map(|row| {
                    (0..n)
                        .map(|j| {
                            let mut s = Interval::ZERO;
                            for (k, wik) in row.iter().enumerate() {
                                s = s + scale(*wik, ja[k][j]);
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
        let v = p.unclamped_interval(&z);
        for (row, (vi, u)) in ja.iter_mut().zip(v.iter().zip(&p.ubox)) {
            clamp_slope(*vi, *u, row);
        }
        ja
    }

    #[test]
    fn the_fast_jacobian_is_the_plain_product_bit_for_bit() {
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(5);
        let (mut compared, mut inactive, mut unstable, mut dropped) = (0usize, 0, 0, 0);
        for file in ["examples/cartpole.json", "examples/quadrotor2d.json"] {
            let sys = System::load(std::path::Path::new(file)).expect("bundled system");
            let (n, m) = (sys.n, sys.m);
            for trial in 0..8 {
                let k: Vec<Vec<f64>> = (0..m)
                    .map(|_| (0..n).map(|_| rng.gen_range(-3.0..3.0)).collect())
                    .collect();
                let mut spec = train::linear_channel_network(&k, &sys.x_eq, 12, trial);
                // Trained-looking weights: the residual's output row no longer zero, and some
                // exact zeros kept (the linear channel's), which the fast path skips.
                // The last two trials keep the untrained policy, whose residual is all dead.
                for l in spec.layers.iter_mut().filter(|_| trial < 6) {
                    for row in &mut l.weights {
                        for v in row.iter_mut() {
                            if *v != 0.0 || rng.gen_bool(0.3) {
                                *v += rng.gen_range(-0.3..0.3);
                            }
                        }
                    }
                    for v in &mut l.biases {
                        *v += rng.gen_range(-0.2..0.2);
                    }
                }
                let spec = PolicySpec {
                    network: spec,
                    centre: "equilibrium".into(),
                };
                let p = Policy::from_spec(&spec, &sys).expect("shapes fit");
                let widths =
                    |ls: &[(Vec<Vec<f64>>, Vec<f64>)]| ls.iter().map(|l| l.1.len()).sum::<usize>();
                let full: usize = spec.network.layers.iter().map(|l| l.biases.len()).sum();
                dropped += full - widths(&p.layers);
                let full = unpruned(&p, &spec);
                for _ in 0..200 {
                    let side = 0.5f64.powi(rng.gen_range(1..9));
                    let b: Vec<Interval> = sys
                        .domain
                        .iter()
                        .map(|d| {
                            let w = d.width() * side;
                            let lo = rng.gen_range(d.lo..d.hi - w);
                            Interval::new(lo, lo + w)
                        })
                        .collect();
                    let (_, pre) = p.net_interval(&b);
                    for z in pre.iter().flatten() {
                        inactive += usize::from(z.hi <= 0.0);
                        unstable += usize::from(z.lo < 0.0 && z.hi > 0.0);
                    }
                    let (_, fast) = p.jacobian(&b);
                    let plain = jacobian_plain(&full, &b);
                    assert_eq!(
                        p.bound(&b),
                        full.bound(&b),
                        "{file}: the pruned range differs"
                    );
                    for (rf, rp) in fast.iter().zip(&plain) {
                        for (a, c) in rf.iter().zip(rp) {
                            assert_eq!(
                                (a.lo.to_bits(), a.hi.to_bits()),
                                (c.lo.to_bits(), c.hi.to_bits()),
                                "{file}: {a:?} against {c:?} on {b:?}"
                            );
                            compared += 1;
                        }
                    }
                }
            }
        }
        // Not vacuous: every entry (m·n = 4 and 12), and both skipped (inactive) and widened rows
        // occurred.
        assert_eq!(compared, 8 * 200 * (4 + 2 * 6), "every entry compared");
        assert!(
            inactive > 1_000 && unstable > 1_000,
            "{inactive} {unstable}"
        );
        // Both untrained policies per system drop their residual (12 neurons in each of 2 layers).
        assert!(dropped >= 2 * 2 * 24, "{dropped}");
        eprintln!(
            "{compared} entries, {inactive} inactive and {unstable} unstable neurons, {dropped} dropped"
        );
    }
}
