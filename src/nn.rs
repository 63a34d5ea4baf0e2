//! Tiny dense ReLU MLP in `f64` with hand-written forward and backward passes, and the Adam
//! optimizer: the one f64 network of the tool (loading and validating a spec, `ω(x) = ω̃(x, x)`,
//! training). Guarantees: `forward` computes exactly the function the `MlpSpec` describes
//! (ReLU after every layer but the last, affine output); `to_spec`/`from_spec` round-trip the
//! parameters bit for bit; `backward` is the exact gradient (checked against finite differences
//! in the tests). Nothing here is used for a proof: the certifier re-reads the spec.

use crate::schema::{LayerSpec, MlpSpec};
use rand::Rng;

/// A ReLU MLP. Parameters live in one flat vector (layer by layer: weights `out×in` row-major,
/// then biases) so optimizers treat them as a plain vector.
#[derive(Clone, Debug, PartialEq)]
pub struct Mlp {
    widths: Vec<usize>,
    params: Vec<f64>,
    /// Offset of each layer's weights in `params`; its biases follow the weights.
    offsets: Vec<usize>,
}

/// Reusable buffers for one forward/backward pass (activations per layer and deltas).
#[derive(Clone, Debug, Default)]
pub struct Workspace {
    /// `acts[0]` is the input, `acts[l+1]` the output of layer `l` (after ReLU on hidden layers).
    acts: Vec<Vec<f64>>,
    delta: Vec<f64>,
    delta_prev: Vec<f64>,
}

fn layout(widths: &[usize]) -> (Vec<usize>, usize) {
    let mut offsets = Vec::with_capacity(widths.len() - 1);
    let mut off = 0;
    for w in widths.windows(2) {
        offsets.push(off);
        off += w[0] * w[1] + w[1];
    }
    (offsets, off)
}

/// `Σ a_j b_j` with four independent partial sums (so the compiler can vectorize it; the order
/// is fixed, so results are deterministic).
#[inline]
fn dot(a: &[f64], b: &[f64]) -> f64 {
    let mut acc = [0.0f64; 4];
    let (ac, ar) = a.split_at(a.len() - a.len() % 4);
    let (bc, br) = b[..a.len()].split_at(ac.len());
    for (x, y) in ac.chunks_exact(4).zip(bc.chunks_exact(4)) {
        for k in 0..4 {
            acc[k] += x[k] * y[k];
        }
    }
    let mut s = (acc[0] + acc[1]) + (acc[2] + acc[3]);
    for (x, y) in ar.iter().zip(br) {
        s += x * y;
    }
    s
}

/// Validate widths: at least input and output, all positive, scalar output (a value network).
pub fn check_widths(widths: &[usize]) -> Result<(), String> {
    check_shape(widths)?;
    if *widths.last().unwrap() != 1 {
        return Err("the output width must be 1".into());
    }
    Ok(())
}

/// Validate widths of a network with any output width (a policy): at least input and output,
/// all positive.
pub fn check_shape(widths: &[usize]) -> Result<(), String> {
    if widths.len() < 2 {
        return Err("a network needs at least an input and an output width".into());
    }
    if let Some(i) = widths.iter().position(|&w| w == 0) {
        return Err(format!("width {i} is 0"));
    }
    Ok(())
}

impl Mlp {
    /// He-initialized weights (normal, variance 2/fan_in) and zero biases; the output layer uses
    /// Xavier (variance 1/fan_in) since it is affine. Panics on invalid `widths` (see
    /// `check_widths`; settings are validated before this is called).
    pub fn new<R: Rng>(widths: &[usize], rng: &mut R) -> Mlp {
        check_shape(widths).expect("invalid MLP widths");
        let (offsets, total) = layout(widths);
        let mut params = vec![0.0; total];
        let nl = widths.len() - 1;
        for l in 0..nl {
            let (fin, fout) = (widths[l], widths[l + 1]);
            let std = if l + 1 < nl {
                (2.0 / fin as f64).sqrt()
            } else {
                (1.0 / fin as f64).sqrt()
            };
            for p in &mut params[offsets[l]..offsets[l] + fin * fout] {
                *p = std * normal(rng);
            }
        }
        Mlp {
            widths: widths.to_vec(),
            params,
            offsets,
        }
    }

    pub fn widths(&self) -> &[usize] {
        &self.widths
    }
    pub fn input_dim(&self) -> usize {
        self.widths[0]
    }
    pub fn params(&self) -> &[f64] {
        &self.params
    }
    pub fn params_mut(&mut self) -> &mut [f64] {
        &mut self.params
    }
    pub fn num_params(&self) -> usize {
        self.params.len()
    }

    pub fn workspace(&self) -> Workspace {
        Workspace {
            acts: self.widths.iter().map(|&w| vec![0.0; w]).collect(),
            delta: Vec::with_capacity(*self.widths.iter().max().unwrap()),
            delta_prev: Vec::with_capacity(*self.widths.iter().max().unwrap()),
        }
    }

    /// Whether `ws` has this network's layer widths (workspaces may be shared across networks).
    fn fits(&self, ws: &Workspace) -> bool {
        ws.acts.len() == self.widths.len()
            && ws.acts.iter().zip(&self.widths).all(|(a, &w)| a.len() == w)
    }

    /// Output at `z` (allocates a workspace; use `forward_ws` in loops).
    pub fn forward(&self, z: &[f64]) -> f64 {
        self.forward_ws(z, &mut self.workspace())
    }

    /// Output at `z`, keeping the activations in `ws` for a following `backward`.
    pub fn forward_ws(&self, z: &[f64], ws: &mut Workspace) -> f64 {
        assert_eq!(z.len(), self.widths[0], "network input dimension");
        if !self.fits(ws) {
            *ws = self.workspace();
        }
        ws.acts[0].copy_from_slice(z);
        self.forward_from_input(ws)
    }

    /// `ω(x) = ω̃(x, x)`: the network at the hyper-interval embedding of the singleton `{x}`
    /// (the one f64 evaluation of the value function in the tool; input dimension `2n`).
    pub fn omega_ws(&self, x: &[f64], ws: &mut Workspace) -> f64 {
        let n = x.len();
        assert_eq!(2 * n, self.widths[0], "network input dimension");
        if !self.fits(ws) {
            *ws = self.workspace();
        }
        ws.acts[0][..n].copy_from_slice(x);
        ws.acts[0][n..].copy_from_slice(x);
        self.forward_from_input(ws)
    }

    /// `ω(x)` with a per-thread workspace (no allocation after the first call on a thread).
    pub fn omega(&self, x: &[f64]) -> f64 {
        thread_local! {
            static WS: std::cell::RefCell<Workspace> = std::cell::RefCell::new(Workspace::default());
        }
        WS.with(|w| self.omega_ws(x, &mut w.borrow_mut()))
    }

    /// All outputs at `z` (a policy's `m` outputs), keeping the activations in `ws` for a
    /// following `backward_vec`.
    pub fn forward_vec_ws<'w>(&self, z: &[f64], ws: &'w mut Workspace) -> &'w [f64] {
        assert_eq!(z.len(), self.widths[0], "network input dimension");
        if !self.fits(ws) {
            *ws = self.workspace();
        }
        ws.acts[0].copy_from_slice(z);
        self.forward_from_input(ws);
        &ws.acts[self.widths.len() - 1]
    }

    /// The output width.
    pub fn output_dim(&self) -> usize {
        *self.widths.last().expect("widths")
    }

    fn forward_from_input(&self, ws: &mut Workspace) -> f64 {
        let nl = self.widths.len() - 1;
        for l in 0..nl {
            let (fin, fout) = (self.widths[l], self.widths[l + 1]);
            let w = &self.params[self.offsets[l]..self.offsets[l] + fin * fout];
            let b = &self.params[self.offsets[l] + fin * fout..self.offsets[l] + fin * fout + fout];
            let (prev, next) = ws.acts.split_at_mut(l + 1);
            let x = &prev[l];
            let y = &mut next[0];
            for i in 0..fout {
                let s = b[i] + dot(&w[i * fin..(i + 1) * fin], x);
                y[i] = if l + 1 < nl { s.max(0.0) } else { s };
            }
        }
        ws.acts[nl][0]
    }

    /// Accumulate `seed · ∂out/∂θ` into `grad` (length `num_params`), using the activations of
    /// the last `forward_ws` on `ws`. ReLU'(0) is taken as 0.
    pub fn backward(&self, seed: f64, ws: &mut Workspace, grad: &mut [f64]) {
        self.backward_vec(&[seed], ws, grad)
    }

    /// Accumulate `Σ_i seeds_i · ∂out_i/∂θ` into `grad` (one seed per output), using the
    /// activations of the last forward pass on `ws`. ReLU'(0) is taken as 0.
    pub fn backward_vec(&self, seeds: &[f64], ws: &mut Workspace, grad: &mut [f64]) {
        let nl = self.widths.len() - 1;
        ws.delta.clear();
        ws.delta.extend_from_slice(seeds);
        for l in (0..nl).rev() {
            let (fin, fout) = (self.widths[l], self.widths[l + 1]);
            let off = self.offsets[l];
            let w = &self.params[off..off + fin * fout];
            let x = &ws.acts[l];
            {
                let (gw, gb) = grad[off..off + fin * fout + fout].split_at_mut(fin * fout);
                for i in 0..fout {
                    let d = ws.delta[i];
                    if d == 0.0 {
                        continue;
                    }
                    gb[i] += d;
                    let grow = &mut gw[i * fin..(i + 1) * fin];
                    for j in 0..fin {
                        grow[j] += d * x[j];
                    }
                }
            }
            if l == 0 {
                break;
            }
            ws.delta_prev.clear();
            ws.delta_prev.resize(fin, 0.0);
            for i in 0..fout {
                let d = ws.delta[i];
                if d == 0.0 {
                    continue;
                }
                let row = &w[i * fin..(i + 1) * fin];
                for (dp, &wij) in ws.delta_prev.iter_mut().zip(row) {
                    *dp += d * wij;
                }
            }
            // Through the ReLU of layer l-1: active where its output is positive.
            for (dp, &xj) in ws.delta_prev.iter_mut().zip(x) {
                if xj <= 0.0 {
                    *dp = 0.0;
                }
            }
            std::mem::swap(&mut ws.delta, &mut ws.delta_prev);
        }
    }

    /// `∂(Σ_i seeds_i·out_i)/∂input` at the activations of the last forward pass on `ws`
    /// (ReLU'(0) taken as 0): the input gradient, e.g. of `ω` at a state.
    pub fn input_gradient(&self, seeds: &[f64], ws: &Workspace) -> Vec<f64> {
        let nl = self.widths.len() - 1;
        let mut delta = seeds.to_vec();
        for l in (0..nl).rev() {
            let (fin, fout) = (self.widths[l], self.widths[l + 1]);
            let w = &self.params[self.offsets[l]..self.offsets[l] + fin * fout];
            let mut prev = vec![0.0; fin];
            for (i, &d) in delta.iter().enumerate().take(fout) {
                if d == 0.0 {
                    continue;
                }
                for (p, &wij) in prev.iter_mut().zip(&w[i * fin..(i + 1) * fin]) {
                    *p += d * wij;
                }
            }
            if l > 0 {
                for (p, &a) in prev.iter_mut().zip(&ws.acts[l]) {
                    if a <= 0.0 {
                        *p = 0.0;
                    }
                }
            }
            delta = prev;
        }
        delta
    }

    pub fn to_spec(&self) -> MlpSpec {
        let nl = self.widths.len() - 1;
        let layers = (0..nl)
            .map(|l| {
                let (fin, fout) = (self.widths[l], self.widths[l + 1]);
                let off = self.offsets[l];
                LayerSpec {
                    weights: (0..fout)
                        .map(|i| self.params[off + i * fin..off + (i + 1) * fin].to_vec())
                        .collect(),
                    biases: self.params[off + fin * fout..off + fin * fout + fout].to_vec(),
                }
            })
            .collect();
        MlpSpec { layers }
    }

    /// Rebuild from a spec; checks that shapes chain, the output is scalar and all values are
    /// finite.
    pub fn from_spec(spec: &MlpSpec) -> Result<Mlp, String> {
        let net = Self::from_spec_any(spec)?;
        check_widths(&net.widths)?;
        Ok(net)
    }

    /// As `from_spec`, for any output width (a policy).
    pub fn from_spec_any(spec: &MlpSpec) -> Result<Mlp, String> {
        if spec.layers.is_empty() {
            return Err("network has no layers".into());
        }
        let first = &spec.layers[0];
        if first.weights.is_empty() {
            return Err("layer 0 has no rows".into());
        }
        let mut widths = vec![first.weights[0].len()];
        for (l, layer) in spec.layers.iter().enumerate() {
            let fin = *widths.last().unwrap();
            let fout = layer.weights.len();
            if layer.biases.len() != fout {
                return Err(format!(
                    "layer {l}: {fout} weight rows but {} biases",
                    layer.biases.len()
                ));
            }
            if let Some(i) = layer.weights.iter().position(|r| r.len() != fin) {
                return Err(format!(
                    "layer {l}: row {i} has {} entries, expected {fin}",
                    layer.weights[i].len()
                ));
            }
            widths.push(fout);
        }
        check_shape(&widths)?;
        let (offsets, total) = layout(&widths);
        let mut params = Vec::with_capacity(total);
        for (l, layer) in spec.layers.iter().enumerate() {
            for r in &layer.weights {
                params.extend_from_slice(r);
            }
            params.extend_from_slice(&layer.biases);
            if params.iter().any(|v| !v.is_finite()) {
                return Err(format!("layer {l} has a non-finite parameter"));
            }
        }
        Ok(Mlp {
            widths,
            params,
            offsets,
        })
    }
}

/// Standard normal by Box–Muller (deterministic given the RNG stream).
fn normal<R: Rng>(rng: &mut R) -> f64 {
    let u1: f64 = 1.0 - rng.gen::<f64>(); // (0, 1]
    let u2: f64 = rng.gen::<f64>();
    (-2.0 * u1.ln()).sqrt() * (std::f64::consts::TAU * u2).cos()
}

/// Adam (Kingma & Ba) with bias correction; the learning rate is passed per step so a schedule
/// can drive it.
#[derive(Clone, Debug)]
pub struct Adam {
    m: Vec<f64>,
    v: Vec<f64>,
    t: i32,
    pub beta1: f64,
    pub beta2: f64,
    pub eps: f64,
}

impl Adam {
    pub fn new(n: usize) -> Adam {
        Adam {
            m: vec![0.0; n],
            v: vec![0.0; n],
            t: 0,
            beta1: 0.9,
            beta2: 0.999,
            eps: 1e-8,
        }
    }

    pub fn step(&mut self, params: &mut [f64], grad: &[f64], lr: f64) {
        self.t += 1;
        let c1 = 1.0 - self.beta1.powi(self.t);
        let c2 = 1.0 - self.beta2.powi(self.t);
        for i in 0..params.len() {
            let g = grad[i];
            self.m[i] = self.beta1 * self.m[i] + (1.0 - self.beta1) * g;
            self.v[i] = self.beta2 * self.v[i] + (1.0 - self.beta2) * g * g;
            let mh = self.m[i] / c1;
            let vh = self.v[i] / c2;
            params[i] -= lr * mh / (vh.sqrt() + self.eps);
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::SeedableRng;
    use rand_chacha::ChaCha8Rng;

    #[test]
    fn spec_roundtrip_bit_for_bit() {
        let mut rng = ChaCha8Rng::seed_from_u64(1);
        let net = Mlp::new(&[4, 7, 5, 1], &mut rng);
        let spec = net.to_spec();
        let text = serde_json::to_string(&spec).unwrap();
        let back: MlpSpec = serde_json::from_str(&text).unwrap();
        let net2 = Mlp::from_spec(&back).unwrap();
        assert_eq!(net, net2);
        for (a, b) in net.params().iter().zip(net2.params()) {
            assert_eq!(a.to_bits(), b.to_bits());
        }
    }

    #[test]
    fn from_spec_rejects_bad_shapes() {
        let mut rng = ChaCha8Rng::seed_from_u64(1);
        let mut spec = Mlp::new(&[2, 3, 1], &mut rng).to_spec();
        spec.layers[1].weights[0].push(0.0);
        assert!(Mlp::from_spec(&spec).unwrap_err().contains("layer 1"));
        let mut spec = Mlp::new(&[2, 3, 1], &mut rng).to_spec();
        spec.layers[0].biases[1] = f64::NAN;
        assert!(Mlp::from_spec(&spec).unwrap_err().contains("non-finite"));
        let mut spec = Mlp::new(&[2, 3, 1], &mut rng).to_spec();
        spec.layers[1].weights.push(vec![0.0; 3]);
        spec.layers[1].biases.push(0.0);
        assert!(Mlp::from_spec(&spec).unwrap_err().contains("output"));
        assert!(check_widths(&[2, 0, 1]).is_err());
    }

    #[test]
    fn forward_matches_spec_semantics() {
        let mut rng = ChaCha8Rng::seed_from_u64(3);
        let net = Mlp::new(&[2, 3, 1], &mut rng);
        let spec = net.to_spec();
        let z = [0.3, -0.7];
        let h: Vec<f64> = (0..3)
            .map(|i| {
                (spec.layers[0].biases[i]
                    + spec.layers[0].weights[i][0] * z[0]
                    + spec.layers[0].weights[i][1] * z[1])
                    .max(0.0)
            })
            .collect();
        let y = spec.layers[1].biases[0]
            + (0..3)
                .map(|i| spec.layers[1].weights[0][i] * h[i])
                .sum::<f64>();
        assert!((net.forward(&z) - y).abs() < 1e-15);
        assert_eq!(net.omega(&[0.5]), net.forward(&[0.5, 0.5]));
    }

    /// Finite-difference check of the backward pass on a loss that mixes two evaluations (as the
    /// physics residual does).
    #[test]
    fn gradient_matches_finite_differences() {
        let mut rng = ChaCha8Rng::seed_from_u64(7);
        let mut net = Mlp::new(&[4, 6, 5, 1], &mut rng);
        // Non-zero biases so that ReLU kinks are not hit exactly at zero inputs.
        for p in net.params_mut() {
            *p += 0.05 * normal(&mut rng);
        }
        let za = [0.3, -0.2, 0.5, 0.1];
        let zb = [-0.4, 0.6, -0.1, 0.9];
        let xi = 0.3;
        let loss = |n: &Mlp| {
            let r = n.forward(&za) - n.forward(&zb) - xi * (1.0 - n.forward(&zb));
            r * r
        };
        let mut ws = net.workspace();
        let mut grad = vec![0.0; net.num_params()];
        let a = net.forward_ws(&za, &mut ws);
        net.backward(0.0, &mut ws, &mut grad); // seed 0 must be a no-op
        assert!(grad.iter().all(|&g| g == 0.0));
        let b = net.forward(&zb);
        let r = a - b - xi * (1.0 - b);
        net.forward_ws(&za, &mut ws);
        net.backward(2.0 * r, &mut ws, &mut grad);
        net.forward_ws(&zb, &mut ws);
        net.backward(-2.0 * r * (1.0 - xi), &mut ws, &mut grad);
        let h = 1e-6;
        let mut worst: f64 = 0.0;
        for (i, &gi) in grad.iter().enumerate() {
            let mut p = net.clone();
            p.params_mut()[i] += h;
            let mut q = net.clone();
            q.params_mut()[i] -= h;
            let fd = (loss(&p) - loss(&q)) / (2.0 * h);
            worst = worst.max((fd - gi).abs() / (1.0 + fd.abs()));
        }
        assert!(worst < 1e-6, "worst relative gradient error {worst}");
    }

    #[test]
    fn adam_minimizes_a_quadratic() {
        let mut x = vec![3.0, -2.0];
        let mut opt = Adam::new(2);
        for _ in 0..2000 {
            let g = vec![2.0 * (x[0] - 1.0), 20.0 * (x[1] + 0.5)];
            opt.step(&mut x, &g, 0.01);
        }
        assert!(
            (x[0] - 1.0).abs() < 1e-3 && (x[1] + 0.5).abs() < 1e-3,
            "{x:?}"
        );
    }
}
