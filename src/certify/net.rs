//! Sound bounds for the learned value function `ω(x) = ω̃(x, x)` over boxes: interval bound
//! propagation (IBP), CROWN backward linear bounds (with adaptive or given lower slopes `α`, and
//! on IBP or CROWN-refined intermediate bounds), interval gradients, and the bounds of the
//! one-step change `h(x) = ω(f(x,u)) − ω(x)`: mean-value, CROWN through the composed graph (with
//! adaptive or optimized slopes), and CROWN through the network of differences of the two copies.
//! The slope optimization is only a hint: any slopes in `[0, 1]` give a sound bound.
//! Guarantee: every returned interval encloses the exact real value for every point of the box
//! (all arithmetic outward-rounded, or f64 dot products whose rounding is covered by an explicit
//! error bound `γ·Σ|terms|`; the first layer's folding `W[:, :n] + W[:, n:]` is kept as an
//! interval matrix so that no rounding of the weights is ever trusted).

use crate::bnb::Method;
use crate::interval::{round, Interval};
use crate::schema::MlpSpec;
use crate::system::System;

/// One affine layer; `w` is row-major `nout × nin`.
#[derive(Clone, Debug)]
struct Dense {
    nin: usize,
    nout: usize,
    w: Vec<Interval>,
    b: Vec<f64>,
    /// Midpoint–radius form of `w` for the fast IBP: `w ⊆ wm ± wr`, `wa = |wm|`.
    wm: Vec<f64>,
    wa: Vec<f64>,
    wr: Vec<f64>,
    /// Some weight has a nonzero radius (the folded first layer).
    radial: bool,
}

impl Dense {
    fn new(nin: usize, nout: usize, w: Vec<Interval>, b: Vec<f64>) -> Dense {
        let wm: Vec<f64> = w.iter().map(|x| x.mid()).collect();
        let wr: Vec<f64> = w
            .iter()
            .zip(&wm)
            .map(|(x, &m)| round::sub_up(x.hi, m).max(round::sub_up(m, x.lo)).max(0.0))
            .collect();
        let radial = wr.iter().any(|&r| r > 0.0);
        Dense {
            nin,
            nout,
            wa: wm.iter().map(|v| v.abs()).collect(),
            wm,
            wr,
            radial,
            w,
            b,
        }
    }

    /// Sound enclosure of `W a + b` for `a` in the box `c ± r` (`am = |c| + r`), in
    /// midpoint–radius form: `W c + b ± (|W| r + wr·am + E)`, where `E` bounds the rounding
    /// errors of the f64 dot products (`γ = 2(k+4)·2⁻⁵³` of the absolute sums, any summation
    /// order, plus an underflow guard). The same range as interval arithmetic up to `E`, with
    /// two or three vectorizable dot products per output instead of interval products.
    fn affine(&self, c: &[f64], r: &[f64], ca: &[f64], am: &[f64], out: &mut [Interval]) {
        let k = self.nin;
        let gamma = 2.0 * (k as f64 + 4.0) * f64::EPSILON * 0.5;
        for (i, o) in out.iter_mut().enumerate().take(self.nout) {
            let rm = &self.wm[i * k..(i + 1) * k];
            let ra = &self.wa[i * k..(i + 1) * k];
            let zc = self.b[i] + dot(rm, c);
            let mut zr = dot(ra, r);
            let mut sabs = self.b[i].abs() + dot(ra, ca);
            if self.radial {
                let rr = &self.wr[i * k..(i + 1) * k];
                let extra = dot(rr, am);
                zr += extra;
                sabs += extra;
            }
            // E covers the rounding of zc, zr and sabs themselves (γ is twice what is needed).
            let e = round::add_up(round::mul_up(gamma, round::add_up(sabs, zr)), 1e-300);
            let rad = round::add_up(zr, e);
            *o = if zc.is_finite() && rad.is_finite() {
                Interval::new(round::sub_down(zc, rad), round::add_up(zc, rad))
            } else {
                Interval::ENTIRE
            };
        }
    }
}

/// `Σ a_j b_j` in f64 (four partial sums, fixed order); its rounding error is covered by the
/// caller's `γ` bound.
#[inline]
fn dot(a: &[f64], b: &[f64]) -> f64 {
    let mut acc = [0.0f64; 4];
    let m = a.len() - a.len() % 4;
    for (x, y) in a[..m].chunks_exact(4).zip(b[..m].chunks_exact(4)) {
        for k in 0..4 {
            acc[k] += x[k] * y[k];
        }
    }
    let mut s = (acc[0] + acc[1]) + (acc[2] + acc[3]);
    for (x, y) in a[m..].iter().zip(&b[m..]) {
        s += x * y;
    }
    s
}

/// Midpoint–radius form of a box: `b ⊆ c ± r` (radius rounded up), `|c|`, `|c| + r`.
fn mid_rad(
    b: &[Interval],
    c: &mut Vec<f64>,
    r: &mut Vec<f64>,
    ca: &mut Vec<f64>,
    am: &mut Vec<f64>,
) {
    c.clear();
    r.clear();
    ca.clear();
    am.clear();
    for x in b {
        let m = x.mid();
        let rad = round::sub_up(x.hi, m).max(round::sub_up(m, x.lo)).max(0.0);
        c.push(m);
        r.push(rad);
        ca.push(m.abs());
        am.push(round::add_up(m.abs(), rad));
    }
}

/// The state-space network `ω(x) = ω̃(x, x)`: ReLU after every layer but the last.
#[derive(Clone, Debug)]
pub struct StateNet {
    n: usize,
    layers: Vec<Dense>,
    /// Start of each hidden layer's slopes in an `Alphas`, then their total.
    alpha_offs: Vec<usize>,
    /// The f64 network (hints: sampling, witness ranking).
    mlp: crate::nn::Mlp,
}

/// Per-layer pre-activation bounds of the hidden layers (from IBP) and the output enclosure.
#[derive(Clone, Debug)]
pub struct Ibp {
    pub pre: Vec<Vec<Interval>>,
    pub out: Interval,
    /// Whether `pre` was tightened by `StateNet::refine`.
    pub refined: bool,
}

/// One f64 CROWN backward pass with given slopes (`StateNet::relaxed_forward`).
struct RelaxedPass {
    nus: Vec<Vec<f64>>,
    cst: f64,
}

/// Buffers of one CROWN backward pass (`StateNet::backward_ws`).
#[derive(Default)]
struct BackWs {
    lam: Vec<f64>,
    next: Vec<f64>,
    abs: Vec<f64>,
    rad: Vec<f64>,
    al: Vec<f64>,
}

/// Projected-gradient steps of the slope optimization (`StateNet::optimize_alpha`); the gain
/// levels off by about 20 (`examples/bench_bounds`).
pub const ALPHA_STEPS: usize = 20;

/// Lower ReLU slopes `α ∈ [0, 1]`, one per hidden neuron (layer by layer), quantized to
/// `k/255` so that a certificate can carry them as two hex digits each (SCHEMA.md, leaf `al` /
/// `au`). Any value in `[0, 1]` gives a sound CROWN bound; the quantization only fixes which.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct Alphas {
    q: Vec<u8>,
    /// Start of each hidden layer in `q`, then `q.len()`.
    offs: Vec<usize>,
}

impl Alphas {
    /// Quantize `a` (one slope per hidden neuron) for a network with hidden-layer offsets
    /// `offs` (`StateNet::alpha_offs`).
    fn quantize(a: &[f64], offs: &[usize]) -> Alphas {
        Alphas {
            q: a.iter()
                .map(|v| (v.clamp(0.0, 1.0) * 255.0).round() as u8)
                .collect(),
            offs: offs.to_vec(),
        }
    }

    /// The slopes as f64 (`k/255`), flat.
    pub fn values(&self) -> Vec<f64> {
        self.q.iter().map(|&k| f64::from(k) / 255.0).collect()
    }

    /// The hex form written to certificates.
    pub fn to_hex(&self) -> String {
        self.q.iter().map(|k| format!("{k:02x}")).collect()
    }
}

impl StateNet {
    /// Fold the embedding into the first layer. The spec is validated by `nn::Mlp::from_spec`
    /// (shapes chain, finite values, scalar output); the input must be `2n`.
    pub fn new(spec: &MlpSpec, n: usize) -> Result<StateNet, String> {
        let mlp = crate::nn::Mlp::from_spec(spec)?;
        if mlp.input_dim() != 2 * n {
            return Err(format!(
                "the network has {} inputs, expected 2n = {}",
                mlp.input_dim(),
                2 * n
            ));
        }
        let layers: Vec<Dense> = spec
            .layers
            .iter()
            .enumerate()
            .map(|(l, layer)| {
                let w: Vec<Interval> = if l == 0 {
                    // The folding W[:, :n] + W[:, n:] stays an interval: no rounding is trusted.
                    layer
                        .weights
                        .iter()
                        .flat_map(|row| {
                            (0..n)
                                .map(move |j| Interval::point(row[j]) + Interval::point(row[n + j]))
                        })
                        .collect()
                } else {
                    layer
                        .weights
                        .iter()
                        .flatten()
                        .map(|&v| Interval::point(v))
                        .collect()
                };
                Dense::new(
                    if l == 0 { n } else { layer.weights[0].len() },
                    layer.biases.len(),
                    w,
                    layer.biases.clone(),
                )
            })
            .collect();
        let hidden: &[Dense] = &layers[..layers.len() - 1];
        let alpha_offs = std::iter::once(0)
            .chain(hidden.iter().scan(0, |o, d| {
                *o += d.nout;
                Some(*o)
            }))
            .collect();
        Ok(StateNet {
            n,
            layers,
            alpha_offs,
            mlp,
        })
    }

    pub fn n(&self) -> usize {
        self.n
    }

    /// The number of affine layers (hidden layers + 1).
    pub fn depth(&self) -> usize {
        self.layers.len()
    }

    /// `ω(x)` in f64 (a hint: sampling, witness choice, plots).
    pub fn eval(&self, x: &[f64]) -> f64 {
        self.mlp.omega(x)
    }

    /// Interval bound propagation over the box `b`.
    pub fn ibp(&self, b: &[Interval]) -> Ibp {
        if b.iter().any(|x| !x.is_finite()) {
            return self.ibp_intervals(b);
        }
        let mut pre = Vec::with_capacity(self.layers.len() - 1);
        let last = self.layers.len() - 1;
        let (mut c, mut r, mut ca, mut am) = (Vec::new(), Vec::new(), Vec::new(), Vec::new());
        mid_rad(b, &mut c, &mut r, &mut ca, &mut am);
        for (l, d) in self.layers.iter().enumerate() {
            let mut z = vec![Interval::ZERO; d.nout];
            d.affine(&c, &r, &ca, &am, &mut z);
            if l < last {
                let a: Vec<Interval> = z.iter().map(|v| v.relu()).collect();
                mid_rad(&a, &mut c, &mut r, &mut ca, &mut am);
                pre.push(z);
            } else {
                return Ibp {
                    pre,
                    out: z[0],
                    refined: false,
                };
            }
        }
        unreachable!("network has at least one layer")
    }

    /// IBP in plain interval arithmetic (used for unbounded boxes, where the midpoint–radius
    /// form has no finite midpoint).
    fn ibp_intervals(&self, b: &[Interval]) -> Ibp {
        let mut a: Vec<Interval> = b.to_vec();
        let mut pre = Vec::with_capacity(self.layers.len() - 1);
        let last = self.layers.len() - 1;
        for (l, d) in self.layers.iter().enumerate() {
            let z: Vec<Interval> = (0..d.nout)
                .map(|i| {
                    let row = &d.w[i * d.nin..(i + 1) * d.nin];
                    row.iter()
                        .zip(&a)
                        .fold(Interval::point(d.b[i]), |s, (w, v)| s + *w * *v)
                })
                .collect();
            if l < last {
                a = z.iter().map(|v| v.relu()).collect();
                pre.push(z);
            } else {
                return Ibp {
                    pre,
                    out: z[0],
                    refined: false,
                };
            }
        }
        unreachable!("network has at least one layer")
    }

    /// CROWN bound on `sign·ω` over `b` given hidden pre-activation bounds `pre` (from IBP):
    /// returns an upper bound of `sign·ω(x)` (sign = ±1). Lower ReLU slopes are chosen
    /// adaptively (1 where the neuron is mostly active, else 0); any slope in [0,1] is valid.
    /// Also returns the linear coefficients over `x` (intervals) and the constant (only its
    /// upper end is meaningful: the lower end is `−∞`), so callers can compose.
    ///
    /// The backward pass runs in f64 with a rounding-error bound instead of interval products
    /// (the hot loop of every proof): the coefficients over hidden post-activations `a ≥ 0` only
    /// need an upper end, so each is one f64 `ĉ ≥ Σ λ_i w_ij` (the f64 sum plus `γ·Σ|λ_i w_ij|`,
    /// as in `Dense::affine`); a relaxed neuron's slope is rounded up, which is still a valid
    /// upper relaxation `a ≤ s'(z − l)` for any `s' ≥ u/(u − l)`. Only the first layer's
    /// coefficients over `x` (any sign) are intervals, in midpoint–radius form.
    pub fn crown_linear(&self, pre: &[Vec<Interval>], sign: f64) -> (Vec<Interval>, Interval) {
        self.backward(pre, self.layers.len() - 1, &[sign], None)
    }

    /// As `crown_linear`, with the lower ReLU slopes `α` of the hidden neurons given (one per
    /// hidden neuron, layer by layer, in `[0, 1]`; see `Alphas`) instead of chosen adaptively.
    pub fn crown_linear_alpha(
        &self,
        pre: &[Vec<Interval>],
        sign: f64,
        alpha: &Alphas,
    ) -> (Vec<Interval>, Interval) {
        self.backward(pre, self.layers.len() - 1, &[sign], Some(alpha))
    }

    /// The CROWN backward pass from the output of layer `top` with coefficients `lam0` on it
    /// (the output's `[sign]`, or `±e_i` for one neuron of a hidden layer when its bounds are
    /// refined): an upper bound `lam0·z_top(x) ≤ coef·x + cst` over the box of `pre`.
    fn backward(
        &self,
        pre: &[Vec<Interval>],
        top: usize,
        lam0: &[f64],
        alpha: Option<&Alphas>,
    ) -> (Vec<Interval>, Interval) {
        self.backward_ws(pre, top, lam0, alpha, &mut BackWs::default())
    }

    /// `backward` with its buffers in `ws` (`refine` runs thousands of passes per box).
    fn backward_ws(
        &self,
        pre: &[Vec<Interval>],
        top: usize,
        lam0: &[f64],
        alpha: Option<&Alphas>,
        ws: &mut BackWs,
    ) -> (Vec<Interval>, Interval) {
        let BackWs {
            lam,
            next,
            abs,
            rad,
            al,
        } = ws;
        // Coefficients over the output of layer `l` (exact f64 numbers).
        lam.clear();
        lam.extend_from_slice(lam0);
        let mut cst = 0.0f64;
        for l in (0..=top).rev() {
            let d = &self.layers[l];
            let gamma = 2.0 * (d.nout as f64 + 4.0) * f64::EPSILON * 0.5;
            // cst += λ·b, rounded up.
            let (s, sa) = lam.iter().zip(&d.b).fold((0.0, 0.0), |(s, sa), (li, bi)| {
                (s + li * bi, sa + (li * bi).abs())
            });
            let e = round::add_up(round::mul_up(gamma, sa), 1e-300);
            cst = round::add_up(cst, round::add_up(s, e));
            // next = Wᵀλ with |W|ᵀ|λ| (and, for interval weights, the radius part).
            next.clear();
            next.resize(d.nin, 0.0);
            abs.clear();
            abs.resize(d.nin, 0.0);
            rad.clear();
            rad.resize(d.nin, 0.0);
            for (i, &li) in lam.iter().enumerate() {
                if li == 0.0 {
                    continue;
                }
                let la = li.abs();
                let k = i * d.nin..(i + 1) * d.nin;
                for ((nj, aj), (w, wa)) in next
                    .iter_mut()
                    .zip(abs.iter_mut())
                    .zip(d.wm[k.clone()].iter().zip(&d.wa[k.clone()]))
                {
                    *nj += li * w;
                    *aj += la * wa;
                }
                if d.radial {
                    for (rj, wr) in rad.iter_mut().zip(&d.wr[k]) {
                        *rj += la * wr;
                    }
                }
            }
            // The error bound of each sum: γ·(its absolute sum) + an underflow guard; none for
            // `λ = ±e_i` on exact weights (a refined neuron's first step), where each sum is
            // one exact product `±w_ij`.
            let exact = !d.radial && {
                let mut nz = lam.iter().filter(|&&v| v != 0.0);
                matches!((nz.next(), nz.next()), (Some(&v), None) if v.abs() == 1.0)
            };
            let err = |j: usize| {
                if exact {
                    0.0
                } else {
                    round::add_up(round::mul_up(gamma, round::add_up(abs[j], rad[j])), 1e-300)
                }
            };
            if l == 0 {
                let coef = (0..d.nin)
                    .map(|j| {
                        let r = round::add_up(rad[j], err(j));
                        if next[j].is_finite() && r.is_finite() {
                            Interval::new(round::sub_down(next[j], r), round::add_up(next[j], r))
                        } else {
                            Interval::ENTIRE
                        }
                    })
                    .collect();
                return (coef, Interval::new(f64::NEG_INFINITY, cst));
            }
            // `next` is over the previous layer's post-activations a = relu(z) >= 0, so for an
            // upper bound any f64 at or above each coefficient is a valid scalar coefficient.
            let zb = &pre[l - 1];
            if let Some(a) = alpha {
                al.clear();
                al.extend(
                    a.q[a.offs[l - 1]..a.offs[l]]
                        .iter()
                        .map(|&k| f64::from(k) / 255.0),
                );
            }
            let al = alpha.map(|_| &*al);
            lam.clear();
            lam.extend((0..d.nin).map(|j| {
                let c = if exact {
                    next[j]
                } else {
                    round::add_up(next[j], round::add_up(rad[j], err(j)))
                };
                let z = zb[j];
                if z.lo >= 0.0 {
                    c
                } else if z.hi <= 0.0 || c == 0.0 {
                    0.0
                } else if c > 0.0 {
                    // a <= s (z - l) for any s >= u/(u-l): the chord or steeper; c·s is
                    // rounded up, which only steepens it.
                    let s = round::div_up(z.hi, round::sub_down(z.hi, z.lo));
                    let cs = round::mul_up(c, s);
                    cst = round::add_up(cst, round::mul_up(cs, -z.lo));
                    cs
                } else if let Some(al) = &al {
                    // c < 0: a >= α z for any α in [0, 1]; any f64 in [c, 0] is c·α' for
                    // some α' in [0, 1], so the rounded product needs only the clamp.
                    (c * al[j]).clamp(c, 0.0)
                } else if z.hi > -z.lo {
                    // c < 0: a >= alpha z with alpha in {0, 1}.
                    c
                } else {
                    0.0
                }
            }));
        }
        unreachable!()
    }

    /// Hidden pre-activation bounds tightened by CROWN: for layers `k ≥ 1`, each neuron still
    /// unstable under IBP (from the refined layer below) gets both ends from a backward pass
    /// over the refined layers below it with adaptive lower slopes and, while it is still
    /// unstable, from one with all lower slopes 0, intersected with IBP (layer 0 is affine in `x`, where
    /// IBP is already exact up to rounding). The output enclosure is IBP from the refined last
    /// hidden layer, intersected with `ibp.out`. Sound for any input `ibp` of the same box.
    pub fn refine(&self, b: &[Interval], ibp: &Ibp) -> Ibp {
        let last = self.layers.len() - 1;
        let mut pre = ibp.pre.clone();
        if last < 2 || b.iter().any(|x| !x.is_finite()) {
            return Ibp {
                pre,
                out: ibp.out,
                refined: true,
            };
        }
        let (mut c, mut r, mut ca, mut am) = (Vec::new(), Vec::new(), Vec::new(), Vec::new());
        let mut unit = Vec::new();
        let zero = Alphas::quantize(&vec![0.0; self.hidden_width()], &self.alpha_offs);
        let mut ws = BackWs::default();
        for k in 1..=last {
            let d = &self.layers[k];
            let a: Vec<Interval> = pre[k - 1].iter().map(|v| v.relu()).collect();
            mid_rad(&a, &mut c, &mut r, &mut ca, &mut am);
            let mut z = vec![Interval::ZERO; d.nout];
            d.affine(&c, &r, &ca, &am, &mut z);
            if k == last {
                let out = z[0].intersect(&ibp.out).unwrap_or(ibp.out);
                return Ibp {
                    pre,
                    out,
                    refined: true,
                };
            }
            for (i, zi) in z.iter_mut().enumerate() {
                let mut v = zi.intersect(&pre[k][i]).unwrap_or(*zi);
                // Adaptive lower slopes, then all zero: the two relaxations are tight in
                // different places, and their intersection is narrower than either (side-0.5
                // boxes: the refined width 0.65 → 0.58 × the cheap one, bench_bounds). The
                // second pass runs only while the neuron is still unstable.
                for a in [None, Some(&zero)] {
                    if v.lo >= 0.0 || v.hi <= 0.0 {
                        break;
                    }
                    unit.clear();
                    unit.resize(d.nout, 0.0);
                    unit[i] = 1.0;
                    let (cu, ku) = self.backward_ws(&pre, k, &unit, a, &mut ws);
                    unit[i] = -1.0;
                    let (cl, kl) = self.backward_ws(&pre, k, &unit, a, &mut ws);
                    let crown = Interval::new(-linear_sup(&cl, kl, b), linear_sup(&cu, ku, b));
                    v = v.intersect(&crown).unwrap_or(v);
                }
                *zi = v;
            }
            pre[k] = z;
        }
        unreachable!("network has at least one layer")
    }

    /// The number of hidden neurons (the length of an `Alphas`).
    pub fn hidden_width(&self) -> usize {
        *self.alpha_offs.last().expect("at least the 0 offset")
    }

    /// Lower ReLU slopes for `crown_linear_alpha` that make the upper bound of `sign·ω` over
    /// `b` small, by projected gradient steps on the (f64, unrounded) CROWN bound as a function
    /// of the slopes, from the adaptive choice. A hint only: whatever it returns, the bound
    /// computed with it is sound. Returns the best slopes seen, quantized (`Alphas`).
    pub fn optimize_alpha(
        &self,
        b: &[Interval],
        pre: &[Vec<Interval>],
        sign: f64,
        steps: usize,
    ) -> Alphas {
        let last = self.layers.len() - 1;
        let mid: Vec<f64> = b.iter().map(|x| x.mid()).collect();
        let rad: Vec<f64> = b.iter().zip(&mid).map(|(x, m)| x.hi - m).collect();
        let mut alpha: Vec<f64> = Vec::with_capacity(self.hidden_width());
        for z in pre.iter().take(last) {
            alpha.extend(z.iter().map(|z| if z.hi > -z.lo { 1.0 } else { 0.0 }));
        }
        let mut grad = vec![0.0; alpha.len()];
        // Adam on the slopes: the bound is piecewise linear in α, its gradient jumps.
        let lr = 0.1;
        let (mut m1, mut m2) = (vec![0.0; alpha.len()], vec![0.0; alpha.len()]);
        let mut best = (f64::INFINITY, Alphas::quantize(&alpha, &self.alpha_offs));
        for step in 0..=steps {
            let q = Alphas::quantize(&alpha, &self.alpha_offs);
            let v = self.relaxed_bound(pre, sign, &q.values(), &mid, &rad, &mut grad);
            if v < best.0 {
                best = (v, q);
            }
            let gmax = grad.iter().fold(0.0f64, |m, g| m.max(g.abs()));
            if step == steps || gmax == 0.0 || !v.is_finite() {
                break;
            }
            let t = (step + 1) as i32;
            let (c1, c2) = (1.0 - 0.9f64.powi(t), 1.0 - 0.999f64.powi(t));
            for ((a, g), (m, v)) in alpha.iter_mut().zip(&grad).zip(m1.iter_mut().zip(&mut m2)) {
                *m = 0.9 * *m + 0.1 * g;
                *v = 0.999 * *v + 0.001 * g * g;
                *a = (*a - lr * (*m / c1) / ((*v / c2).sqrt() + 1e-12)).clamp(0.0, 1.0);
            }
        }
        best.1
    }

    /// Read slopes written by `Alphas::to_hex` for this network (its hidden width).
    pub fn alphas_from_hex(&self, hex: &str) -> Result<Alphas, String> {
        let w = self.hidden_width();
        if hex.len() != 2 * w || !hex.bytes().all(|c| c.is_ascii_hexdigit()) {
            return Err(format!(
                "expected {} hex digits (one byte per hidden neuron), got {:?}",
                2 * w,
                hex
            ));
        }
        let q = (0..w)
            .map(|i| u8::from_str_radix(&hex[2 * i..2 * i + 2], 16).map_err(|e| e.to_string()))
            .collect::<Result<Vec<u8>, String>>()?;
        Ok(Alphas {
            q,
            offs: self.alpha_offs.clone(),
        })
    }

    /// The CROWN upper bound of `sign·ω` over the box `mid ± rad` in plain f64 with slopes
    /// `alpha` (the objective of `optimize_alpha`), and its gradient in `grad` (zero for the
    /// slopes it does not use). Not a bound: rounding is ignored.
    fn relaxed_bound(
        &self,
        pre: &[Vec<Interval>],
        sign: f64,
        alpha: &[f64],
        mid: &[f64],
        rad: &[f64],
        grad: &mut [f64],
    ) -> f64 {
        let pass = self.relaxed_forward(pre, sign, alpha);
        let value = pass.cst
            + pass.nus[0]
                .iter()
                .zip(mid.iter().zip(rad))
                .map(|(c, (m, r))| c * m + c.abs() * r)
                .sum::<f64>();
        let gnu: Vec<f64> = pass.nus[0]
            .iter()
            .zip(mid.iter().zip(rad))
            .map(|(c, (m, r))| m + c.signum() * r)
            .collect();
        self.relaxed_adjoint(pre, alpha, &pass, gnu, grad);
        value
    }

    /// The f64 CROWN backward pass of `sign·ω` with slopes `alpha`, keeping every layer's
    /// coefficients (`lams[l]` over the output of layer `l`, `nus[l] = W_lᵀ lams[l]`; `nus[0]`
    /// is over `x`) and the constant, for `relaxed_adjoint`.
    fn relaxed_forward(&self, pre: &[Vec<Interval>], sign: f64, alpha: &[f64]) -> RelaxedPass {
        let last = self.layers.len() - 1;
        let offs = &self.alpha_offs;
        let mut lams: Vec<Vec<f64>> = vec![Vec::new(); last + 1];
        let mut nus: Vec<Vec<f64>> = vec![Vec::new(); last + 1];
        lams[last] = vec![sign];
        let mut cst = 0.0;
        for l in (0..=last).rev() {
            let d = &self.layers[l];
            cst += lams[l].iter().zip(&d.b).map(|(a, b)| a * b).sum::<f64>();
            let mut nu = vec![0.0; d.nin];
            for (i, &li) in lams[l].iter().enumerate() {
                if li != 0.0 {
                    for (nj, w) in nu.iter_mut().zip(&d.wm[i * d.nin..(i + 1) * d.nin]) {
                        *nj += li * w;
                    }
                }
            }
            if l > 0 {
                let zb = &pre[l - 1];
                lams[l - 1] = (0..d.nin)
                    .map(|j| {
                        let (c, z) = (nu[j], zb[j]);
                        if z.lo >= 0.0 {
                            c
                        } else if z.hi <= 0.0 || c == 0.0 {
                            0.0
                        } else if c > 0.0 {
                            let s = z.hi / (z.hi - z.lo);
                            cst += c * s * -z.lo;
                            c * s
                        } else {
                            c * alpha[offs[l - 1] + j]
                        }
                    })
                    .collect();
            }
            nus[l] = nu;
        }
        RelaxedPass { nus, cst }
    }

    /// The gradient over the slopes (in `grad`, zero for the slopes the pass does not use) of
    /// an objective `cst + φ(nus[0])` of a `relaxed_forward` pass, given `gnu = ∂φ/∂nus[0]`.
    fn relaxed_adjoint(
        &self,
        pre: &[Vec<Interval>],
        alpha: &[f64],
        pass: &RelaxedPass,
        mut gnu: Vec<f64>,
        grad: &mut [f64],
    ) {
        let last = self.layers.len() - 1;
        let offs = &self.alpha_offs;
        let nus = &pass.nus;
        // Adjoints: g over nus[l] (then over lams[l]), bottom up.
        grad.iter_mut().for_each(|g| *g = 0.0);
        for l in 0..=last {
            let d = &self.layers[l];
            // nu = W_lᵀ lam_l and cst += lam_l·b_l.
            let glam: Vec<f64> = (0..d.nout)
                .map(|i| {
                    d.b[i]
                        + d.wm[i * d.nin..(i + 1) * d.nin]
                            .iter()
                            .zip(&gnu)
                            .map(|(w, g)| w * g)
                            .sum::<f64>()
                })
                .collect();
            if l == last {
                break;
            }
            // lams[l] = relax(nus[l + 1]) neuron by neuron.
            let zb = &pre[l];
            gnu = (0..d.nout)
                .map(|j| {
                    let (c, z) = (nus[l + 1][j], zb[j]);
                    if z.lo >= 0.0 {
                        glam[j]
                    } else if z.hi <= 0.0 || c == 0.0 {
                        0.0
                    } else if c > 0.0 {
                        let s = z.hi / (z.hi - z.lo);
                        glam[j] * s + s * -z.lo
                    } else {
                        grad[offs[l] + j] = glam[j] * c;
                        glam[j] * alpha[offs[l] + j]
                    }
                })
                .collect();
        }
    }

    /// An upper bound of `lam·δ_top` (the differences at the output of layer `top`) over the
    /// box, by the backward pass of `difference_sup` through the differences below `top`
    /// (`dz`: their bounds), ending in `bottom`, the enclosure of a linear form in `d(x)`.
    fn difference_back(
        &self,
        top: usize,
        mut lam: Vec<Interval>,
        ibp_x: &Ibp,
        ibp_y: &Ibp,
        dz: &[Vec<Interval>],
        bottom: &impl Fn(&[Interval]) -> Interval,
    ) -> f64 {
        let mut cst = Interval::ZERO;
        let mut l = top;
        loop {
            let d = &self.layers[l];
            let mut nu = vec![Interval::ZERO; d.nin];
            for (i, li) in lam.iter().enumerate().take(d.nout) {
                if li.lo == 0.0 && li.hi == 0.0 {
                    continue;
                }
                for (nj, w) in nu.iter_mut().zip(&d.w[i * d.nin..(i + 1) * d.nin]) {
                    *nj = *nj + *w * *li;
                }
            }
            if l == 0 {
                let v = cst + bottom(&nu);
                return if v.hi.is_nan() { f64::INFINITY } else { v.hi };
            }
            let (zx, zy, dl) = (&ibp_x.pre[l - 1], &ibp_y.pre[l - 1], &dz[l - 1]);
            lam = nu
                .iter()
                .enumerate()
                .map(|(j, c)| {
                    if c.lo == 0.0 && c.hi == 0.0 {
                        return Interval::ZERO;
                    }
                    // c·Δa = m·Δa + (c − m)·Δa with |c − m| ≤ r and |Δa| ≤ |δ|.
                    let m = c.mid();
                    let r = (*c - Interval::point(m)).mag();
                    cst = cst + Interval::point(r) * Interval::point(dl[j].mag());
                    // The image neuron is `z + δ`: also in `z(B) + δ`.
                    let y = (zx[j] + dl[j]).intersect(&zy[j]).unwrap_or(zy[j]);
                    let (s, t) = difference_relaxation(zx[j], y, dl[j], m > 0.0);
                    cst = cst + Interval::point(m) * Interval::point(t);
                    Interval::point(m) * Interval::point(s)
                })
                .collect();
            l -= 1;
        }
    }

    /// The adaptive lower slopes of `crown_linear` (1 where a neuron is mostly active), flat.
    fn adaptive_alpha(&self, pre: &[Vec<Interval>]) -> Vec<f64> {
        let last = self.layers.len() - 1;
        let mut alpha: Vec<f64> = Vec::with_capacity(self.hidden_width());
        for z in pre.iter().take(last) {
            alpha.extend(z.iter().map(|z| if z.hi > -z.lo { 1.0 } else { 0.0 }));
        }
        alpha
    }

    /// Lower ReLU slopes for the composed one-step bound (`crown_step_sup`): those of the lower
    /// end of `ω` over the box `b` (`pre_x`) and of the upper end over the image (`pre_y`),
    /// optimized together by projected gradient steps on the f64 form of the composed bound
    /// `sup_x [Λ·(f(c) + J(x − c)) + κ_y − C·x − κ_x]`, from the adaptive choice. The two ends
    /// optimized apart loosen the composed bound (their linear parts stop cancelling), so the
    /// objective is the composition itself. A hint only: any slopes give a sound bound. Returns
    /// `(α_x, α_y)`, the best seen, quantized.
    pub fn optimize_step_alphas(
        &self,
        b: &[Interval],
        pre_x: &[Vec<Interval>],
        pre_y: &[Vec<Interval>],
        jx: &[Interval],
        fc: &[Interval],
        steps: usize,
    ) -> (Alphas, Alphas) {
        let n = b.len();
        let c: Vec<f64> = b.iter().map(|x| x.mid()).collect();
        let rad: Vec<f64> = b.iter().zip(&c).map(|(x, m)| x.hi - m).collect();
        let jm: Vec<f64> = jx.iter().map(|j| j.mid()).collect();
        let jr: Vec<f64> = jx.iter().zip(&jm).map(|(j, m)| j.hi - m).collect();
        let fcm: Vec<f64> = fc.iter().map(|v| v.mid()).collect();
        let w = self.hidden_width();
        let mut alpha = self.adaptive_alpha(pre_x);
        alpha.extend(self.adaptive_alpha(pre_y));
        let split = |a: &[f64]| {
            (
                Alphas::quantize(&a[..w], &self.alpha_offs),
                Alphas::quantize(&a[w..], &self.alpha_offs),
            )
        };
        let mut grad = vec![0.0; 2 * w];
        let (mut m1, mut m2) = (vec![0.0; 2 * w], vec![0.0; 2 * w]);
        let lr = 0.1;
        let mut best = (f64::INFINITY, split(&alpha));
        for step in 0..=steps {
            let (qx, qy) = split(&alpha);
            let (ax, ay) = (qx.values(), qy.values());
            let px = self.relaxed_forward(pre_x, -1.0, &ax);
            let py = self.relaxed_forward(pre_y, 1.0, &ay);
            let (cx, lam) = (&px.nus[0], &py.nus[0]);
            let g: Vec<f64> = (0..n)
                .map(|j| cx[j] + (0..n).map(|k| lam[k] * jm[k * n + j]).sum::<f64>())
                .collect();
            let mut v = px.cst + py.cst;
            for k in 0..n {
                v += lam[k] * fcm[k]
                    + lam[k].abs() * (0..n).map(|j| jr[k * n + j] * rad[j]).sum::<f64>();
            }
            for j in 0..n {
                v += cx[j] * c[j] + g[j].abs() * rad[j];
            }
            if v < best.0 {
                best = (v, (qx, qy));
            }
            if step == steps || !v.is_finite() {
                break;
            }
            let gc: Vec<f64> = (0..n).map(|j| c[j] + g[j].signum() * rad[j]).collect();
            let gl: Vec<f64> = (0..n)
                .map(|k| {
                    fcm[k]
                        + (0..n)
                            .map(|j| {
                                g[j].signum() * jm[k * n + j] * rad[j]
                                    + lam[k].signum() * jr[k * n + j] * rad[j]
                            })
                            .sum::<f64>()
                })
                .collect();
            let (gx, gy) = grad.split_at_mut(w);
            self.relaxed_adjoint(pre_x, &ax, &px, gc, gx);
            self.relaxed_adjoint(pre_y, &ay, &py, gl, gy);
            if grad.iter().all(|g| *g == 0.0) {
                break;
            }
            let t = (step + 1) as i32;
            let (c1, c2) = (1.0 - 0.9f64.powi(t), 1.0 - 0.999f64.powi(t));
            for ((a, g), (m, v)) in alpha.iter_mut().zip(&grad).zip(m1.iter_mut().zip(&mut m2)) {
                *m = 0.9 * *m + 0.1 * g;
                *v = 0.999 * *v + 0.001 * g * g;
                *a = (*a - lr * (*m / c1) / ((*v / c2).sqrt() + 1e-12)).clamp(0.0, 1.0);
            }
        }
        best.1
    }

    /// Enclosure of `ω` over `b`: the intersection of IBP and CROWN.
    pub fn bounds(&self, b: &[Interval]) -> Interval {
        let ibp = self.ibp(b);
        self.bounds_with(b, &ibp)
    }

    /// As `bounds`, reusing an IBP pass.
    pub fn bounds_with(&self, b: &[Interval], ibp: &Ibp) -> Interval {
        if self.layers.len() == 1 {
            return ibp.out;
        }
        let up = {
            let (coef, cst) = self.crown_linear(&ibp.pre, 1.0);
            linear_sup(&coef, cst, b)
        };
        let lo = {
            let (coef, cst) = self.crown_linear(&ibp.pre, -1.0);
            -linear_sup(&coef, cst, b)
        };
        Interval::new(ibp.out.lo.max(lo), ibp.out.hi.min(up))
    }

    /// `sup_B ω ≤ level`, shown by IBP alone when it suffices, else by CROWN's upper bound
    /// (cheaper than `bounds` when only one side matters).
    pub fn upper_at_most(&self, b: &[Interval], level: impl Fn(f64) -> bool) -> bool {
        let ibp = self.ibp(b);
        if level(ibp.out.hi) {
            return true;
        }
        if self.layers.len() == 1 {
            return false;
        }
        let (coef, cst) = self.crown_linear(&ibp.pre, 1.0);
        level(ibp.out.hi.min(linear_sup(&coef, cst, b)))
    }

    /// `inf_B ω` passes `test`, by IBP alone when it suffices, else by CROWN's lower bound.
    pub fn lower_passes(&self, b: &[Interval], test: impl Fn(f64) -> bool) -> bool {
        let ibp = self.ibp(b);
        if test(ibp.out.lo) {
            return true;
        }
        if self.layers.len() == 1 {
            return false;
        }
        let (coef, cst) = self.crown_linear(&ibp.pre, -1.0);
        test(ibp.out.lo.max(-linear_sup(&coef, cst, b)))
    }

    /// The bounds beyond the cheap one (IBP ∩ CROWN on IBP intermediate bounds), for a box where
    /// it failed: one end of `ω` over `b` (`lower`: the lower end, else the upper) from CROWN on
    /// CROWN-refined intermediate bounds, then with slopes optimized for that end, until `ok`
    /// holds for the end. `None`: not shown; `Some(None)`: shown by the refined bounds (which the
    /// checker recomputes itself); `Some(Some(α))`: shown only with the slopes `α`, which the
    /// certificate must carry (leaf `al` / `au`, SCHEMA.md).
    pub fn escalate(
        &self,
        b: &[Interval],
        lower: bool,
        ok: impl Fn(f64) -> bool,
        alpha_worth: impl Fn(f64) -> bool,
    ) -> Option<Option<Alphas>> {
        if self.layers.len() < 3 || b.iter().any(|x| !x.is_finite()) {
            return None;
        }
        let ibp = self.refine(b, &self.ibp(b));
        let sign = if lower { -1.0 } else { 1.0 };
        let end = |coef: &[Interval], cst: Interval| {
            let v = linear_sup(coef, cst, b);
            let o = if lower { -ibp.out.lo } else { ibp.out.hi };
            sign * v.min(o)
        };
        let (c, k) = self.crown_linear(&ibp.pre, sign);
        let e = end(&c, k);
        if ok(e) {
            return Some(None);
        }
        if !alpha_worth(e) {
            return None;
        }
        let a = self.optimize_alpha(b, &ibp.pre, sign, ALPHA_STEPS);
        let (c, k) = self.crown_linear_alpha(&ibp.pre, sign, &a);
        ok(end(&c, k)).then_some(Some(a))
    }

    /// The end of `ω` over `b` that CROWN on refined intermediate bounds with the slopes `a`
    /// gives (what the checker recomputes for a leaf with `al` / `au`).
    pub fn end_with_alphas(&self, b: &[Interval], lower: bool, a: &Alphas) -> f64 {
        let ibp = self.refine(b, &self.ibp(b));
        let sign = if lower { -1.0 } else { 1.0 };
        let (c, k) = self.crown_linear_alpha(&ibp.pre, sign, a);
        sign * linear_sup(&c, k, b)
    }

    /// Interval enclosure of the (Clarke) gradient of `ω` over `b`, given IBP pre-activations
    /// (ReLU derivative 0, 1 or [0, 1]). The backward pass runs in midpoint–radius form
    /// (`g ⊆ m ± r`): per weight three f64 products instead of an interval product, the
    /// rounding of the f64 sums covered by `γ·(absolute sum)` as in `Dense::affine`.
    pub fn gradient(&self, ibp: &Ibp) -> Vec<Interval> {
        let last = self.layers.len() - 1;
        let (mut gm, mut gr) = (vec![1.0f64], vec![0.0f64]);
        let (mut nm, mut nr, mut na) = (Vec::new(), Vec::new(), Vec::new());
        for l in (0..=last).rev() {
            let d = &self.layers[l];
            let gamma = 2.0 * (d.nout as f64 + 4.0) * f64::EPSILON * 0.5;
            for v in [&mut nm, &mut nr, &mut na] {
                v.clear();
                v.resize(d.nin, 0.0);
            }
            for (i, (&m, &r)) in gm.iter().zip(&gr).enumerate() {
                if m == 0.0 && r == 0.0 {
                    continue;
                }
                let ma = m.abs();
                let k = i * d.nin..(i + 1) * d.nin;
                // (m ± r)(w ± ρ) ⊆ m·w ± (|m|ρ + r|w| + rρ).
                for (((mj, rj), aj), (w, wa)) in nm
                    .iter_mut()
                    .zip(nr.iter_mut())
                    .zip(na.iter_mut())
                    .zip(d.wm[k.clone()].iter().zip(&d.wa[k.clone()]))
                {
                    *mj += m * w;
                    *aj += ma * wa;
                    *rj += r * wa;
                }
                if d.radial {
                    for (rj, wr) in nr.iter_mut().zip(&d.wr[k]) {
                        *rj += (ma + r) * wr;
                    }
                }
            }
            // Radii rounded up: the f64 sums' errors are at most γ·(|m|-sum + r-sum).
            for j in 0..d.nin {
                let e = round::add_up(round::mul_up(gamma, round::add_up(na[j], nr[j])), 1e-300);
                nr[j] = round::add_up(nr[j], e);
            }
            let enclose = |m: f64, r: f64| {
                if m.is_finite() && r.is_finite() {
                    Interval::new(round::sub_down(m, r), round::add_up(m, r))
                } else {
                    Interval::ENTIRE
                }
            };
            if l == 0 {
                return (0..d.nin).map(|j| enclose(nm[j], nr[j])).collect();
            }
            let zb = &ibp.pre[l - 1];
            gm.clear();
            gr.clear();
            for j in 0..d.nin {
                let z = zb[j];
                let (m, r) = if z.lo > 0.0 {
                    (nm[j], nr[j])
                } else if z.hi < 0.0 {
                    (0.0, 0.0)
                } else {
                    // [0, 1]·[m − r, m + r] = hull(0, m ± r), back in midpoint–radius form.
                    let g = enclose(nm[j], nr[j]);
                    let (lo, hi) = (g.lo.min(0.0), g.hi.max(0.0));
                    let c = 0.5 * (lo + hi);
                    (c, round::sub_up(hi, c).max(round::sub_up(c, lo)))
                };
                gm.push(m);
                gr.push(r);
            }
        }
        unreachable!()
    }
}

/// `sup_{x ∈ b} (cst + Σ coef_j x_j)` rounded up.
pub fn linear_sup(coef: &[Interval], cst: Interval, b: &[Interval]) -> f64 {
    let mut s = cst;
    for (c, x) in coef.iter().zip(b) {
        s = s + *c * *x;
    }
    s.hi
}

/// Bound of the one-step change `h(x) = ω(f(x, u)) − ω(x)` over a box for a fixed input.
#[derive(Clone, Debug)]
pub struct StepBound {
    /// Enclosure of `f(B, u)`.
    pub image: Vec<Interval>,
    /// Upper bound of `h` over the box.
    pub sup: f64,
    /// Which bound gave `sup`.
    pub method: Method,
    /// Upper bound of `h` at the box centre.
    pub centre: Interval,
    /// The part of the mean-value bound due to the spread over the box.
    pub spread: f64,
    /// The two bounds separately (each is sound on its own).
    pub mean_value_sup: f64,
    pub ibp_sup: f64,
    pub crown_sup: f64,
    /// When `sup` is the composed CROWN bound with optimized slopes: those of the lower end of
    /// `ω` over the box and of its upper end over the image (the leaf's `al`, `au`).
    pub slopes: Option<(Alphas, Alphas)>,
}

/// The parts of the one-step bound that depend only on the box (not on the input): computed
/// once per box and shared by every candidate witness.
#[derive(Clone, Debug)]
pub struct BoxSide {
    refined: bool,
    pub ibp: Ibp,
    /// Enclosure of ω over the box (IBP ∩ CROWN).
    pub omega: Interval,
    grad: Vec<Interval>,
    /// CROWN upper bound of −ω (coefficients, constant).
    neg_lin: (Vec<Interval>, Interval),
    centre: Vec<f64>,
    centre_i: Vec<Interval>,
    /// Lower bound of ω at the centre.
    omega_c_lo: f64,
}

impl BoxSide {
    pub fn new(net: &StateNet, b: &[Interval]) -> BoxSide {
        BoxSide::with_ibp(net, b, net.ibp(b))
    }

    /// As `new`, on CROWN-refined intermediate bounds (`StateNet::refine`): tighter enclosure,
    /// gradient and linear bound, at the cost of a backward pass per unstable neuron.
    pub fn refined(net: &StateNet, b: &[Interval]) -> BoxSide {
        BoxSide::with_ibp(net, b, net.refine(b, &net.ibp(b)))
    }

    /// Whether the intermediate bounds are refined (then the step bound refines the image's).
    pub fn is_refined(&self) -> bool {
        self.refined
    }

    fn with_ibp(net: &StateNet, b: &[Interval], ibp: Ibp) -> BoxSide {
        let refined = ibp.refined;
        let omega = net.bounds_with(b, &ibp);
        let grad = net.gradient(&ibp);
        let neg_lin = if net.layers.len() > 1 {
            net.crown_linear(&ibp.pre, -1.0)
        } else {
            (vec![Interval::ENTIRE; b.len()], Interval::ENTIRE)
        };
        let centre: Vec<f64> = b.iter().map(|i| i.mid()).collect();
        let centre_i: Vec<Interval> = centre.iter().map(|&v| Interval::point(v)).collect();
        // A point box: IBP is as tight as CROWN there, at a third of the cost.
        let omega_c_lo = net.ibp(&centre_i).out.lo;
        BoxSide {
            refined,
            ibp,
            omega,
            grad,
            neg_lin,
            centre,
            centre_i,
            omega_c_lo,
        }
    }
}

/// Upper bound of `h(x) = ω(f(x,u)) − ω(x)` over `b`: the tightest of the IBP difference, the
/// mean-value form `h(c) + ∇h(B)·(B − c)` with `∇h = J_f(B,u)ᵀ ∇ω(f(B,u)) − ∇ω(B)`, and CROWN
/// through the composed graph.
pub fn step_bound(net: &StateNet, sys: &System, b: &[Interval], u: &[f64]) -> StepBound {
    step_bound_with(net, sys, b, &BoxSide::new(net, b), u)
}

/// As `step_bound`, reusing the box side.
pub fn step_bound_with(
    net: &StateNet,
    sys: &System,
    b: &[Interval],
    xs: &BoxSide,
    u: &[f64],
) -> StepBound {
    let n = sys.n;
    let ui: Vec<Interval> = u.iter().map(|&v| Interval::point(v)).collect();
    let (fx, jx, _) = sys.jacobian_interval(b, &ui);
    let mut fc = vec![Interval::ZERO; n];
    sys.step_interval(&xs.centre_i, &ui, &mut fc);
    step_bound_of_image(net, b, xs, fx, &jx, &fc, None)
}

/// As `step_bound_with` on the refined box side `xr`, and where the bound stays above
/// `target`, also the difference bound (`difference_sup`) and then the composed CROWN bound
/// with slopes optimized for it (`crown_step_sup_alpha`): the escalation of a C4 box. The
/// slopes that win are returned in `slopes`; the checker recomputes the bound with exactly them.
pub fn step_bound_slopes(
    net: &StateNet,
    sys: &System,
    b: &[Interval],
    xr: &BoxSide,
    u: &[f64],
    target: f64,
) -> StepBound {
    let n = sys.n;
    let ui: Vec<Interval> = u.iter().map(|&v| Interval::point(v)).collect();
    let (fx, jx, _) = sys.jacobian_interval(b, &ui);
    let mut fc = vec![Interval::ZERO; n];
    sys.step_interval(&xr.centre_i, &ui, &mut fc);
    step_bound_of_image(net, b, xr, fx, &jx, &fc, Some(target))
}

/// As `step_bound_with` for the closed loop under the policy, `h(x) = ω(f(x, π(x))) − ω(x)`:
/// the same three bounds on the closed loop's image, its interval Jacobian `J_x + J_u·J_π`
/// (valid along any segment for the piecewise-linear `π`, see `policy::closed_loop_image`) and
/// the midpoint's image `f(c, π(c))`. The checker recomputes exactly this form (SCHEMA.md "C4
/// with the policy").
pub fn step_bound_policy(
    net: &StateNet,
    sys: &System,
    pol: &crate::policy::Policy,
    b: &[Interval],
    xs: &BoxSide,
    escalate: Option<f64>,
) -> StepBound {
    let (fx, jx) = crate::policy::closed_loop_image(sys, pol, b);
    let uc = pol.bound(&xs.centre_i);
    let mut fc = vec![Interval::ZERO; sys.n];
    sys.step_interval(&xs.centre_i, &uc, &mut fc);
    step_bound_of_image(net, b, xs, fx, &jx, &fc, escalate)
}

/// The one-step bound from an enclosure `fx` of the image of `b`, the slope matrix `jx` of the
/// map over `b` (n×n, row-major) and an enclosure `fc` of the midpoint's image. With
/// `escalate = Some(t)` and a best bound above `t`, the difference bound is tried, then the
/// composed bound with optimized slopes.
fn step_bound_of_image(
    net: &StateNet,
    b: &[Interval],
    xs: &BoxSide,
    fx: Vec<Interval>,
    jx: &[Interval],
    fc: &[Interval],
    escalate: Option<f64>,
) -> StepBound {
    let n = b.len();
    let ibp_y = if xs.refined {
        net.refine(&fx, &net.ibp(&fx))
    } else {
        net.ibp(&fx)
    };
    let y_lin = if net.layers.len() > 1 {
        Some(net.crown_linear(&ibp_y.pre, 1.0))
    } else {
        None
    };
    let w_y_hi = match &y_lin {
        Some((c, k)) => ibp_y.out.hi.min(linear_sup(c, *k, &fx)),
        None => ibp_y.out.hi,
    };
    let ibp_sup = round::sub_up(w_y_hi, xs.omega.lo);
    // Mean-value form around the centre. `fc` is a point up to rounding (up to the policy's
    // enclosure at the midpoint): IBP alone is as tight as CROWN there.
    let w_fc_hi = net.ibp(fc).out.hi;
    // Only the upper end of h(c) enters an upper bound.
    let h_c = Interval::new(f64::NEG_INFINITY, round::sub_up(w_fc_hi, xs.omega_c_lo));
    let gy = net.gradient(&ibp_y);
    let mut mv = h_c;
    for j in 0..n {
        let mut gj = -xs.grad[j];
        for k in 0..n {
            gj = gj + jx[k * n + j] * gy[k];
        }
        mv = mv + gj * (b[j] - xs.centre_i[j]);
    }
    let spread = round::sub_up(mv.hi, h_c.hi).max(0.0);
    let crown = match &y_lin {
        Some(lin) => crown_step_sup(lin, &xs.neg_lin, b, &fx, jx, fc, &xs.centre),
        None => f64::INFINITY,
    };
    let (mut sup, mut method) = if mv.hi <= ibp_sup {
        (mv.hi, Method::MeanValue)
    } else {
        (ibp_sup, Method::Ibp)
    };
    if crown < sup {
        sup = crown;
        method = Method::Crown;
    }
    let mut slopes = None;
    // The C4 margin (`value.rs`) allows for 2 % of the spread: escalate where that misses.
    let misses = |sup: f64| escalate.is_some_and(|t| sup + 0.02 * spread > t);
    if net.layers.len() > 1 && misses(sup) {
        let d = difference_sup(net, b, &xs.ibp, &ibp_y, jx, fc);
        if d < sup {
            sup = d;
            method = Method::Difference;
        }
    }
    if net.layers.len() > 1 && misses(sup) {
        let (s_alpha, ax, ay) =
            crown_step_sup_alpha(net, b, &xs.ibp, &ibp_y, &fx, jx, fc, ALPHA_STEPS);
        if s_alpha < sup {
            sup = s_alpha;
            method = Method::Crown;
            slopes = Some((ax, ay));
        }
    }
    StepBound {
        image: fx,
        sup,
        method,
        centre: h_c,
        spread,
        mean_value_sup: mv.hi,
        ibp_sup,
        crown_sup: crown,
        slopes,
    }
}

/// Linear bounds `Δa ≤ s·δ + t` (`upper`) or `Δa ≥ s·δ + t` of one neuron's difference
/// `Δa = relu(z + δ) − relu(z)`, given bounds `z` of its pre-activation at `x`, `y` at the image
/// point (`z + δ`) and `d` of `δ`. Always `Δa ∈ hull(0, δ)` (ReLU is monotone and 1-Lipschitz);
/// at an image neuron that is active `Δa ≤ δ` (`relu(z) ≥ z`), inactive `Δa ≤ 0`; at an active
/// neuron of `x` `Δa ≥ δ`, inactive `Δa ≥ 0`; else the chord of `max(0, δ)` (resp.
/// `min(0, δ)`) over `d`, its slope rounded up (any larger slope through the same end is valid).
/// Where that chord is needed and `d` is unbounded, the bound is the constant `±∞`.
fn difference_relaxation(z: Interval, y: Interval, d: Interval, upper: bool) -> (f64, f64) {
    let unbounded = !(d.lo.is_finite() && d.hi.is_finite());
    // The neuron's own phases first: with both fixed, `Δa` is `δ` or 0 exactly.
    if upper {
        if y.lo >= 0.0 {
            (1.0, 0.0)
        } else if y.hi <= 0.0 {
            (0.0, 0.0)
        } else if d.lo >= 0.0 {
            (1.0, 0.0)
        } else if d.hi <= 0.0 {
            (0.0, 0.0)
        } else if unbounded {
            (0.0, f64::INFINITY)
        } else {
            // max(0, δ) ≤ s(δ − d.lo) with s ≥ d.hi/(d.hi − d.lo).
            let s = round::div_up(d.hi, round::sub_down(d.hi, d.lo));
            (s, round::mul_up(s, -d.lo))
        }
    } else if z.lo >= 0.0 {
        (1.0, 0.0)
    } else if z.hi <= 0.0 {
        (0.0, 0.0)
    } else if d.hi <= 0.0 {
        (1.0, 0.0)
    } else if d.lo >= 0.0 {
        (0.0, 0.0)
    } else if unbounded {
        (0.0, f64::NEG_INFINITY)
    } else {
        // min(0, δ) ≥ s(δ − d.hi) with s ≥ −d.lo/(d.hi − d.lo).
        let s = round::div_up(-d.lo, round::sub_down(d.hi, d.lo));
        (s, -round::mul_up(s, d.hi))
    }
}

/// The difference bound on `h(x) = ω(f(x)) − ω(x)` over `b` (SCHEMA.md "C4: the difference
/// bound"): CROWN on the network of differences of the two copies, `δ_1 = W_1 d(x)`,
/// `Δa = relu(z + δ) − relu(z)`, `δ_{l+1} = W_{l+1} Δa` (biases cancel), `h = δ_L`, with the
/// displacement `d(x) = f(x) − x ∈ f(c) − c + (J − I)(x − c)`. The relaxations of `Δa` are
/// linear in `δ` with errors of the size of `δ`, the step, not of the box: on a fine time step
/// this is far tighter than bounding the two copies apart (`crown_step_sup`). `ibp_x`, `ibp_y`:
/// the hidden pre-activation bounds over `b` and over the image `Y ∋ f(x)`; `jx`, `fc`: the
/// slope matrix over `b` and an enclosure of `f(c)`. Intermediate bounds of every `δ` come from
/// the same backward pass, intersected with `z(Y) − z(B)`. Sound in outward-rounded interval
/// arithmetic.
pub fn difference_sup(
    net: &StateNet,
    b: &[Interval],
    ibp_x: &Ibp,
    ibp_y: &Ibp,
    jx: &[Interval],
    fc: &[Interval],
) -> f64 {
    let n = b.len();
    let last = net.layers.len() - 1;
    if last == 0 {
        return f64::INFINITY;
    }
    let c: Vec<Interval> = b.iter().map(|x| Interval::point(x.mid())).collect();
    // d(x) ∈ dc + A (x − c), A = J − I.
    let dc: Vec<Interval> = (0..n).map(|k| fc[k] - c[k]).collect();
    let a: Vec<Interval> = (0..n * n)
        .map(|kj| {
            if kj / n == kj % n {
                jx[kj] - Interval::point(1.0)
            } else {
                jx[kj]
            }
        })
        .collect();
    let bc: Vec<Interval> = (0..n).map(|j| b[j] - c[j]).collect();
    // The enclosure of `nu·d(x)` over the box.
    let bottom = |nu: &[Interval]| -> Interval {
        let mut v = Interval::ZERO;
        for k in 0..n {
            v = v + nu[k] * dc[k];
        }
        for j in 0..n {
            let mut q = Interval::ZERO;
            for k in 0..n {
                q = q + nu[k] * a[k * n + j];
            }
            v = v + q * bc[j];
        }
        v
    };
    let mut dz: Vec<Vec<Interval>> = Vec::with_capacity(last);
    for l in 0..last {
        let w = net.layers[l].nout;
        let mut row = Vec::with_capacity(w);
        for i in 0..w {
            let mut e = vec![Interval::ZERO; w];
            e[i] = Interval::point(1.0);
            let hi = net.difference_back(l, e.clone(), ibp_x, ibp_y, &dz, &bottom);
            e[i] = Interval::point(-1.0);
            let lo = -net.difference_back(l, e, ibp_x, ibp_y, &dz, &bottom);
            let d = Interval::new(lo.min(hi), hi.max(lo));
            // δ = z(y) − z(x) also lies in z(Y) − z(B).
            let by_ibp = ibp_y.pre[l][i] - ibp_x.pre[l][i];
            row.push(if lo <= hi {
                d.intersect(&by_ibp).unwrap_or(d)
            } else {
                by_ibp
            });
        }
        dz.push(row);
    }
    net.difference_back(last, vec![Interval::point(1.0)], ibp_x, ibp_y, &dz, &bottom)
}

/// The composed CROWN bound of `step_bound_of_image` with lower slopes optimized for it
/// (`StateNet::optimize_step_alphas`) on the intermediate bounds `ibp_x` of the box and `ibp_y`
/// of the image `y`: the upper bound and the slopes `(α_x, α_y)` that give it.
#[allow(clippy::too_many_arguments)]
pub fn crown_step_sup_alpha(
    net: &StateNet,
    b: &[Interval],
    ibp_x: &Ibp,
    ibp_y: &Ibp,
    y: &[Interval],
    jx: &[Interval],
    fc: &[Interval],
    steps: usize,
) -> (f64, Alphas, Alphas) {
    let (ax, ay) = net.optimize_step_alphas(b, &ibp_x.pre, &ibp_y.pre, jx, fc, steps);
    let sup = crown_step_sup_given(net, b, ibp_x, ibp_y, y, jx, fc, &ax, &ay);
    (sup, ax, ay)
}

/// The composed CROWN bound with the lower slopes `α_x` (lower end of `ω` over `b`) and `α_y`
/// (upper end over the image `y`) given.
#[allow(clippy::too_many_arguments)]
pub fn crown_step_sup_given(
    net: &StateNet,
    b: &[Interval],
    ibp_x: &Ibp,
    ibp_y: &Ibp,
    y: &[Interval],
    jx: &[Interval],
    fc: &[Interval],
    ax: &Alphas,
    ay: &Alphas,
) -> f64 {
    let y_lin = net.crown_linear_alpha(&ibp_y.pre, 1.0, ay);
    let x_lin = net.crown_linear_alpha(&ibp_x.pre, -1.0, ax);
    let c: Vec<f64> = b.iter().map(|i| i.mid()).collect();
    crown_step_sup(&y_lin, &x_lin, b, y, jx, fc, &c)
}

/// CROWN through the composed graph: `ω(y) ≤ Λ·y + κ` over `Y = f(B,u)` and
/// `ω(x) ≥ −(C·x + K)` over `B`, with `y = f(x,u)` relaxed by its mean-value form
/// `f(c) + J(B)(x − c)`; the coefficients on `x − c` of both networks are added before the sup
/// over the box, which keeps the correlation through `x`. `Λ = m + [−r, r]` is split so that the
/// interval part is bounded by `|Y|` (valid since `y ∈ Y`).
fn crown_step_sup(
    y_lin: &(Vec<Interval>, Interval),
    x_neg_lin: &(Vec<Interval>, Interval),
    b: &[Interval],
    y: &[Interval],
    jx: &[Interval],
    fc: &[Interval],
    c: &[f64],
) -> f64 {
    let n = b.len();
    let (lam, kap) = (&y_lin.0, y_lin.1);
    let (cx, kx) = (&x_neg_lin.0, x_neg_lin.1);
    let mut cst = kap + kx;
    let mut coef: Vec<Interval> = cx.to_vec();
    for k in 0..n {
        let m = lam[k].mid();
        let rest = lam[k] - m;
        cst = cst + rest * y[k] + fc[k] * m;
        for j in 0..n {
            coef[j] = coef[j] + jx[k * n + j] * m;
        }
    }
    for j in 0..n {
        // C_j x_j = C_j (x_j − c_j) + C_j c_j; the first part is in `coef`.
        cst = cst + cx[j] * c[j];
        cst = cst + coef[j] * (b[j] - c[j]);
    }
    cst.hi
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::schema::LayerSpec;
    use proptest::prelude::*;
    use rand::{Rng, SeedableRng};

    pub(crate) fn random_net(n: usize, widths: &[usize], seed: u64) -> MlpSpec {
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(seed);
        let mut nin = 2 * n;
        let mut layers = Vec::new();
        for &w in widths.iter().chain(std::iter::once(&1)) {
            layers.push(LayerSpec {
                weights: (0..w)
                    .map(|_| (0..nin).map(|_| rng.gen_range(-1.0..1.0)).collect())
                    .collect(),
                biases: (0..w).map(|_| rng.gen_range(-0.5..0.5)).collect(),
            });
            nin = w;
        }
        MlpSpec { layers }
    }

    proptest! {
        #![proptest_config(ProptestConfig::with_cases(300))]
        #[test]
        fn bounds_and_gradients_contain_samples(seed in 0u64..1000, c in proptest::collection::vec(-1.0f64..1.0, 2), w in proptest::collection::vec(0.0f64..0.8, 2), ts in proptest::collection::vec((0.0f64..=1.0, 0.0f64..=1.0), 16)) {
            let spec = random_net(2, &[8, 6], seed);
            let net = StateNet::new(&spec, 2).unwrap();
            let b: Vec<Interval> = c.iter().zip(&w).map(|(c, w)| Interval::new(c - w / 2.0, c + w / 2.0)).collect();
            let ibp = net.ibp(&b);
            let enc = net.bounds_with(&b, &ibp);
            prop_assert!(enc.lo <= ibp.out.hi && enc.subset_of(&ibp.out));
            let g = net.gradient(&ibp);
            for (s, t) in &ts {
                let x = [b[0].lo + s * (b[0].hi - b[0].lo), b[1].lo + t * (b[1].hi - b[1].lo)];
                let v = net.eval(&x);
                prop_assert!(enc.contains(v), "ω({x:?}) = {v} not in {enc:?}");
                // Finite-difference gradient at a random point is inside the enclosure when the
                // step stays inside the box (one-sided differences inside it).
                for j in 0..2 {
                    let h = 1e-7;
                    let mut xp = x;
                    xp[j] = (xp[j] + h).min(b[j].hi);
                    let dx = xp[j] - x[j];
                    if dx > 1e-9 {
                        let fd = (net.eval(&xp) - v) / dx;
                        prop_assert!(g[j].lo - 1e-5 <= fd && fd <= g[j].hi + 1e-5, "grad {j}: {fd} not in {:?}", g[j]);
                    }
                }
            }
        }
    }

    /// The interval-arithmetic backward passes that `crown_linear` and `gradient` replaced
    /// (interval products throughout): the reference the f64 passes must match.
    fn reference_passes(
        net: &StateNet,
        pre: &[Vec<Interval>],
        sign: f64,
    ) -> (f64, Vec<Interval>, Vec<Interval>) {
        let last = net.layers.len() - 1;
        let mut lam = vec![Interval::point(sign)];
        let mut cst = Interval::ZERO;
        let mut g = vec![Interval::ONE];
        for l in (0..=last).rev() {
            let d = &net.layers[l];
            for (i, li) in lam.iter().enumerate() {
                cst = cst + *li * d.b[i];
            }
            let mut next = vec![Interval::ZERO; d.nin];
            let mut gn = vec![Interval::ZERO; d.nin];
            for i in 0..d.nout {
                for j in 0..d.nin {
                    next[j] = next[j] + lam[i] * d.w[i * d.nin + j];
                    gn[j] = gn[j] + g[i] * d.w[i * d.nin + j];
                }
            }
            if l == 0 {
                return (cst.hi, next, gn);
            }
            let zb = &pre[l - 1];
            g = gn
                .iter()
                .zip(zb)
                .map(|(c, z)| {
                    if z.lo > 0.0 {
                        *c
                    } else if z.hi < 0.0 {
                        Interval::ZERO
                    } else {
                        *c * Interval::new(0.0, 1.0)
                    }
                })
                .collect();
            lam = next
                .iter()
                .zip(zb)
                .map(|(c, z)| {
                    let c = c.hi;
                    if z.lo >= 0.0 {
                        Interval::point(c)
                    } else if z.hi <= 0.0 || c == 0.0 {
                        Interval::ZERO
                    } else if c > 0.0 {
                        let s = round::div_up(z.hi, round::sub_down(z.hi, z.lo));
                        let cs = Interval::point(c) * s;
                        cst = cst + cs * Interval::point(-z.lo);
                        cs
                    } else if z.hi > -z.lo {
                        Interval::point(c)
                    } else {
                        Interval::ZERO
                    }
                })
                .collect();
        }
        unreachable!()
    }

    /// The f64 backward passes equal the interval reference up to rounding (so they are neither
    /// looser nor, which would be unsound, tighter), and contain sampled values; on deep nets,
    /// boxes from 1e-9 to 1 wide. Counts what it compared.
    #[test]
    fn f64_backward_passes_match_the_interval_reference() {
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(5);
        let (mut compared, mut sampled) = (0, 0);
        for seed in 0..60u64 {
            let n = 3;
            let net = StateNet::new(&random_net(n, &[24, 16, 12], seed), n).unwrap();
            let w = 10f64.powf(rng.gen_range(-9.0..0.0));
            let b: Vec<Interval> = (0..n)
                .map(|_| {
                    let c = rng.gen_range(-1.0..1.0);
                    Interval::new(c - w, c + w)
                })
                .collect();
            let ibp = net.ibp(&b);
            let g = net.gradient(&ibp);
            for sign in [1.0, -1.0] {
                let (coef, cst) = net.crown_linear(&ibp.pre, sign);
                let (rcst, rcoef, rg) = reference_passes(&net, &ibp.pre, sign);
                let tol = |v: f64| 1e-9 * (1.0 + v.abs());
                assert!(
                    (cst.hi - rcst).abs() <= tol(rcst),
                    "constant {} vs {rcst}",
                    cst.hi
                );
                for j in 0..n {
                    for (a, r) in [(coef[j], rcoef[j]), (g[j], rg[j])] {
                        assert!(
                            (a.lo - r.lo).abs() <= tol(r.lo) && (a.hi - r.hi).abs() <= tol(r.hi),
                            "{a:?} vs {r:?}"
                        );
                        assert!(a.lo <= a.hi);
                    }
                }
                let sup = linear_sup(&coef, cst, &b);
                for _ in 0..50 {
                    let x: Vec<f64> = b.iter().map(|i| rng.gen_range(i.lo..=i.hi)).collect();
                    let v = sign * net.eval(&x);
                    assert!(
                        v <= sup + 1e-12,
                        "sign {sign}: {v} above the CROWN bound {sup}"
                    );
                    sampled += 1;
                }
                compared += 1;
            }
        }
        assert_eq!(compared, 120);
        assert_eq!(sampled, 6000);
    }

    /// The refined intermediate bounds, CROWN with any slopes (random, optimized, all 0, all 1)
    /// and the escalation contain sampled values of `ω` and of every hidden pre-activation; the
    /// refined bounds are never wider than IBP's and the optimized slopes never looser than the
    /// adaptive ones by more than rounding. Counts what it checked.
    #[test]
    fn refined_and_slope_bounds_contain_samples() {
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(28);
        let (mut boxes, mut samples, mut narrower, mut opt_wins, mut zero_wins) = (0, 0, 0, 0, 0);
        for seed in 0..40u64 {
            let n = 3;
            let net = StateNet::new(&random_net(n, &[16, 12, 8], seed), n).unwrap();
            let w = 10f64.powf(rng.gen_range(-3.0..0.0));
            let b: Vec<Interval> = (0..n)
                .map(|_| {
                    let c = rng.gen_range(-1.0..1.0);
                    Interval::new(c - w, c + w)
                })
                .collect();
            let ibp = net.ibp(&b);
            let r = net.refine(&b, &ibp);
            assert!(r.refined && r.out.subset_of(&ibp.out));
            for (lr, li) in r.pre.iter().zip(&ibp.pre) {
                for (zr, zi) in lr.iter().zip(li) {
                    assert!(zr.subset_of(zi), "refined {zr:?} not inside IBP {zi:?}");
                }
            }
            narrower += usize::from(
                r.pre[1..]
                    .iter()
                    .flatten()
                    .zip(ibp.pre[1..].iter().flatten())
                    .any(|(a, c)| a.width() < c.width()),
            );
            // The all-zero pass counts: layer 1 (over the unrefined layer 0) narrower than IBP
            // ∩ the adaptive pass alone.
            for (i, (zr, zi)) in r.pre[1].iter().zip(&ibp.pre[1]).enumerate() {
                let mut unit = vec![0.0; net.layers[1].nout];
                unit[i] = 1.0;
                let (cu, ku) = net.backward(&ibp.pre, 1, &unit, None);
                unit[i] = -1.0;
                let (cl, kl) = net.backward(&ibp.pre, 1, &unit, None);
                let adaptive = Interval::new(-linear_sup(&cl, kl, &b), linear_sup(&cu, ku, &b));
                let one_pass = zi.intersect(&adaptive).unwrap_or(*zi);
                zero_wins += usize::from(zr.width() < one_pass.width() - 1e-12);
            }
            let width = net.hidden_width();
            let random = Alphas::quantize(
                &(0..width)
                    .map(|_| rng.gen_range(0.0..=1.0))
                    .collect::<Vec<_>>(),
                &net.alpha_offs,
            );
            let zeros = net.alphas_from_hex(&"00".repeat(width)).unwrap();
            let ones = net.alphas_from_hex(&"ff".repeat(width)).unwrap();
            let mut ends = Vec::new();
            for sign in [1.0, -1.0] {
                let opt = net.optimize_alpha(&b, &r.pre, sign, ALPHA_STEPS);
                for a in [&random, &zeros, &ones, &opt] {
                    let (c, k) = net.crown_linear_alpha(&r.pre, sign, a);
                    ends.push((sign, linear_sup(&c, k, &b)));
                }
                let (c, k) = net.crown_linear(&r.pre, sign);
                let adaptive = linear_sup(&c, k, &b);
                let optimized = ends.last().unwrap().1;
                assert!(
                    optimized <= adaptive + 1e-9 * (1.0 + adaptive.abs()),
                    "optimized {optimized} above adaptive {adaptive}"
                );
                opt_wins += usize::from(optimized < adaptive - 1e-12);
                assert_eq!(net.alphas_from_hex(&opt.to_hex()).unwrap(), opt);
            }
            let esc_lo = net.escalate(&b, true, |_| true, |_| true);
            assert_eq!(
                esc_lo,
                Some(None),
                "a trivially true test is shown by the refined bound"
            );
            for _ in 0..100 {
                let x: Vec<f64> = b.iter().map(|i| rng.gen_range(i.lo..=i.hi)).collect();
                let v = net.eval(&x);
                for &(sign, sup) in &ends {
                    assert!(
                        sign * v <= sup + 1e-12,
                        "sign {sign}: {v} above the slope bound {sup}"
                    );
                }
                assert!(r.out.contains(v));
                // Hidden pre-activations of the f64 network at x.
                let mut a = x.clone();
                for (l, d) in net.layers[..net.layers.len() - 1].iter().enumerate() {
                    let z: Vec<f64> = (0..d.nout)
                        .map(|i| {
                            d.b[i] + (0..d.nin).map(|j| d.wm[i * d.nin + j] * a[j]).sum::<f64>()
                        })
                        .collect();
                    for (zi, bi) in z.iter().zip(&r.pre[l]) {
                        assert!(
                            bi.lo - 1e-9 <= *zi && *zi <= bi.hi + 1e-9,
                            "layer {l}: {zi} outside {bi:?}"
                        );
                    }
                    a = z.iter().map(|v| v.max(0.0)).collect();
                }
                samples += 1;
            }
            boxes += 1;
        }
        assert_eq!((boxes, samples), (40, 4000));
        assert!(
            narrower >= 10,
            "refinement narrowed a hidden bound on only {narrower} boxes"
        );
        assert!(
            opt_wins >= 10,
            "optimized slopes beat the adaptive ones only {opt_wins} times"
        );
        assert!(
            zero_wins >= 10,
            "the all-zero pass narrowed a layer-1 bound only {zero_wins} times"
        );
    }

    #[test]
    fn slopes_from_hex_reject_bad_strings() {
        let net = StateNet::new(&random_net(2, &[4, 3], 1), 2).unwrap();
        assert!(net.alphas_from_hex(&"7f".repeat(7)).is_ok());
        for bad in ["", "7f", &"7f".repeat(8), &"zz".repeat(7)] {
            assert!(net.alphas_from_hex(bad).is_err(), "{bad:?} accepted");
        }
    }

    #[test]
    fn crown_alone_is_sound_and_often_tighter() {
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(11);
        let mut tighter = 0;
        for seed in 0..80u64 {
            let net = StateNet::new(&random_net(2, &[12, 9], seed), 2).unwrap();
            let c = [rng.gen_range(-1.0..1.0), rng.gen_range(-1.0..1.0)];
            let w = rng.gen_range(0.01..0.5);
            let b = [
                Interval::new(c[0] - w, c[0] + w),
                Interval::new(c[1] - w, c[1] + w),
            ];
            let ibp = net.ibp(&b);
            let (cu, ku) = net.crown_linear(&ibp.pre, 1.0);
            let (cl, kl) = net.crown_linear(&ibp.pre, -1.0);
            let up = linear_sup(&cu, ku, &b);
            let lo = -linear_sup(&cl, kl, &b);
            for _ in 0..100 {
                let x = [
                    rng.gen_range(b[0].lo..=b[0].hi),
                    rng.gen_range(b[1].lo..=b[1].hi),
                ];
                let v = net.eval(&x);
                assert!(
                    lo - 1e-12 <= v && v <= up + 1e-12,
                    "{v} not in CROWN [{lo}, {up}]"
                );
            }
            tighter += usize::from(up - lo < ibp.out.hi - ibp.out.lo);
        }
        assert!(tighter >= 20, "CROWN tighter than IBP only {tighter} times");
    }

    #[test]
    fn step_bound_contains_samples() {
        let sys = System::load(std::path::Path::new("examples/paper_2d.json")).unwrap();
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(7);
        let mut mv_wins = 0;
        let mut crown_wins = 0;
        for seed in 0..60u64 {
            let net = StateNet::new(&random_net(2, &[10, 10], seed), 2).unwrap();
            let c = [rng.gen_range(-0.9..0.9), rng.gen_range(-0.9..0.9)];
            let w = if seed % 2 == 0 {
                rng.gen_range(0.0005..0.01)
            } else {
                rng.gen_range(0.01..0.3)
            };
            let b = [
                Interval::new(c[0] - w, c[0] + w),
                Interval::new(c[1] - w, c[1] + w),
            ];
            let u = [rng.gen_range(-0.5..0.5)];
            let sb = step_bound(&net, &sys, &b, &u);
            // The same on refined intermediate bounds (box and image).
            let sr = step_bound_with(&net, &sys, &b, &BoxSide::refined(&net, &b), &u);
            for _ in 0..50 {
                let x = [
                    rng.gen_range(b[0].lo..=b[0].hi),
                    rng.gen_range(b[1].lo..=b[1].hi),
                ];
                let mut y = [0.0; 2];
                sys.step(&x, &u, &mut y);
                let h = net.eval(&y) - net.eval(&x);
                assert!(
                    h <= sb.sup + 1e-12,
                    "h = {h} > sup {} ({:?})",
                    sb.sup,
                    sb.method
                );
                assert!(
                    h <= sb.mean_value_sup + 1e-12,
                    "h = {h} > mean-value sup {}",
                    sb.mean_value_sup
                );
                assert!(h <= sb.ibp_sup + 1e-12, "h = {h} > ibp sup {}", sb.ibp_sup);
                assert!(
                    h <= sb.crown_sup + 1e-12,
                    "h = {h} > crown sup {}",
                    sb.crown_sup
                );
                assert!(sb.image[0].contains(y[0]) && sb.image[1].contains(y[1]));
                assert!(h <= sr.sup + 1e-12, "h = {h} > refined sup {}", sr.sup);
                assert!(h <= sr.crown_sup + 1e-12 && h <= sr.mean_value_sup + 1e-12);
            }
            mv_wins += usize::from(sb.method == Method::MeanValue);
            crown_wins += usize::from(sb.method == Method::Crown);
        }
        // The mean-value form must actually be exercised (it wins on the small boxes).
        assert!(
            mv_wins + crown_wins >= 10,
            "linear forms won only {mv_wins} + {crown_wins} times"
        );
        assert!(
            crown_wins >= 3,
            "composed CROWN won only {crown_wins} times"
        );
    }

    /// An enclosure of the exact `ω(f(x, u)) − ω(x)` at the point `x` (interval evaluation).
    fn sampled_step(net: &StateNet, sys: &System, x: &[f64], u: &[Interval]) -> Interval {
        let xi: Vec<Interval> = x.iter().map(|&v| Interval::point(v)).collect();
        let mut y = vec![Interval::ZERO; x.len()];
        sys.step_interval(&xi, u, &mut y);
        net.bounds(&y) - net.bounds(&xi)
    }

    /// Where a chord is needed and the bounds of `δ` are unbounded, the relaxation is the
    /// constant `±∞` (a zero slope times an infinite end must not become a finite bound).
    #[test]
    fn difference_relaxation_is_infinite_on_unbounded_deltas() {
        let z = Interval::new(-1.0, 1.0);
        for d in [
            Interval::new(f64::NEG_INFINITY, 0.5),
            Interval::new(-0.5, f64::INFINITY),
            Interval::ENTIRE,
        ] {
            assert_eq!(difference_relaxation(z, z, d, true).1, f64::INFINITY);
            assert_eq!(difference_relaxation(z, z, d, false).1, f64::NEG_INFINITY);
        }
        // Fixed phases need no chord and stay exact.
        let on = Interval::new(0.5, 1.0);
        assert_eq!(
            difference_relaxation(on, on, Interval::ENTIRE, true),
            (1.0, 0.0)
        );
        assert_eq!(
            difference_relaxation(on, on, Interval::ENTIRE, false),
            (1.0, 0.0)
        );
    }

    /// The difference bound and the composed bound with optimized slopes (C4's escalation):
    /// every sampled `ω(f(x, u)) − ω(x)` lies below both, on IBP and on refined intermediate
    /// bounds, on random networks of one to three hidden layers, at the paper's time step and at
    /// a ten times finer one. Guards: the samples are counted, and the difference bound must
    /// beat the composed CROWN bound on most boxes at the fine step (where it is built to win)
    /// and the slopes must improve it on some.
    #[test]
    fn difference_and_slope_bounds_contain_samples() {
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(28);
        let (mut checked, mut diff_wins, mut fine_boxes, mut alpha_wins) = (0usize, 0, 0, 0);
        for dt in [0.1, 0.01] {
            let mut spec: serde_json::Value =
                serde_json::from_str(&std::fs::read_to_string("examples/paper_2d.json").unwrap())
                    .unwrap();
            spec["params"]["dt"] = serde_json::json!(dt);
            let sys =
                System::from_spec(serde_json::from_value(spec).unwrap(), "paper_2d.json").unwrap();
            for seed in 0..60u64 {
                let widths: &[usize] = match seed % 3 {
                    0 => &[12],
                    1 => &[10, 10],
                    _ => &[8, 8, 8],
                };
                let net = StateNet::new(&random_net(2, widths, seed), 2).unwrap();
                let c = [rng.gen_range(-0.9..0.9), rng.gen_range(-0.9..0.9)];
                let w = rng.gen_range(0.002..0.2);
                let b = [
                    Interval::new(c[0] - w, c[0] + w),
                    Interval::new(c[1] - w, c[1] + w),
                ];
                let u = [rng.gen_range(-0.5..0.5)];
                let ui = [Interval::point(u[0])];
                let (fx, jx, _) = sys.jacobian_interval(&b, &ui);
                let ci: Vec<Interval> = b.iter().map(|x| Interval::point(x.mid())).collect();
                let mut fc = vec![Interval::ZERO; 2];
                sys.step_interval(&ci, &ui, &mut fc);
                let (ix, iy) = (net.ibp(&b), net.ibp(&fx));
                let (rx, ry) = (net.refine(&b, &ix), net.refine(&fx, &iy));
                let d_cheap = difference_sup(&net, &b, &ix, &iy, &jx, &fc);
                let d_ref = difference_sup(&net, &b, &rx, &ry, &jx, &fc);
                let (a_sup, ax, ay) = crown_step_sup_alpha(&net, &b, &rx, &ry, &fx, &jx, &fc, 20);
                // The same slopes recomputed (what the checker does with the leaf's hex).
                let (ax2, ay2) = (
                    net.alphas_from_hex(&ax.to_hex()).unwrap(),
                    net.alphas_from_hex(&ay.to_hex()).unwrap(),
                );
                let a_again = crown_step_sup_given(&net, &b, &rx, &ry, &fx, &jx, &fc, &ax2, &ay2);
                assert_eq!(a_sup, a_again);
                let sr = step_bound_with(&net, &sys, &b, &BoxSide::refined(&net, &b), &u);
                for _ in 0..40 {
                    let x = [
                        rng.gen_range(b[0].lo..=b[0].hi),
                        rng.gen_range(b[1].lo..=b[1].hi),
                    ];
                    let h = sampled_step(&net, &sys, &x, &ui);
                    for (name, v) in [
                        ("difference (IBP)", d_cheap),
                        ("difference (refined)", d_ref),
                        ("composed with slopes", a_sup),
                    ] {
                        // `h` encloses the exact change: no tolerance.
                        assert!(
                            h.lo <= v,
                            "h ∈ {h:?} above the {name} bound {v} (seed {seed}, dt {dt})"
                        );
                        checked += 1;
                    }
                }
                if dt < 0.05 && net.layers.len() > 1 {
                    fine_boxes += 1;
                    diff_wins += usize::from(d_ref < sr.crown_sup);
                }
                alpha_wins += usize::from(a_sup < sr.crown_sup);
            }
        }
        assert_eq!(checked, 2 * 60 * 40 * 3);
        assert!(
            2 * diff_wins > fine_boxes,
            "the difference bound beat composed CROWN on {diff_wins} of {fine_boxes} boxes at dt = 0.01"
        );
        assert!(
            alpha_wins >= 10,
            "optimized slopes improved only {alpha_wins} bounds"
        );
    }

    /// C4's closed-loop bound under a random ReLU policy (kinks and the clamp inside the boxes):
    /// every sampled `ω(f(x, π(x))) − ω(x)` lies below each of its three bounds, and every image
    /// in its enclosure.
    #[test]
    fn policy_step_bound_contains_samples() {
        let sys = System::load(std::path::Path::new("examples/paper_2d.json")).unwrap();
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(11);
        let (mut checked, mut linear_wins, mut kinked) = (0usize, 0usize, 0usize);
        for seed in 0..60u64 {
            let net = StateNet::new(&random_net(2, &[10, 10], seed), 2).unwrap();
            // A policy net 2 → 6 → 1 (random_net's input is 2n, so build it here).
            let layer = |rows: usize, cols: usize, rng: &mut rand_chacha::ChaCha8Rng| LayerSpec {
                weights: (0..rows)
                    .map(|_| (0..cols).map(|_| rng.gen_range(-0.5..0.5)).collect())
                    .collect(),
                biases: (0..rows).map(|_| rng.gen_range(-0.5..0.5)).collect(),
            };
            let spec = crate::schema::PolicySpec {
                network: MlpSpec {
                    layers: vec![layer(6, 2, &mut rng), layer(1, 6, &mut rng)],
                },
                centre: if seed % 2 == 0 { "equilibrium" } else { "none" }.into(),
            };
            let pol = crate::policy::Policy::from_spec(&spec, &sys).unwrap();
            let c = [rng.gen_range(-0.9..0.9), rng.gen_range(-0.9..0.9)];
            let w = if seed % 2 == 0 {
                rng.gen_range(0.0005..0.01)
            } else {
                rng.gen_range(0.01..0.3)
            };
            let b = [
                Interval::new(c[0] - w, c[0] + w),
                Interval::new(c[1] - w, c[1] + w),
            ];
            let xs = BoxSide::new(&net, &b);
            let sb = step_bound_policy(&net, &sys, &pol, &b, &xs, None);
            // Escalated everywhere (target −∞): the difference bound and the slopes as well.
            let sr = step_bound_policy(
                &net,
                &sys,
                &pol,
                &b,
                &BoxSide::refined(&net, &b),
                Some(f64::NEG_INFINITY),
            );
            let mut us = Vec::new();
            for _ in 0..50 {
                let x = [
                    rng.gen_range(b[0].lo..=b[0].hi),
                    rng.gen_range(b[1].lo..=b[1].hi),
                ];
                let u = pol.eval(&x);
                us.push(u[0]);
                let mut y = [0.0; 2];
                sys.step(&x, &u, &mut y);
                let h = net.eval(&y) - net.eval(&x);
                for (name, v) in [
                    ("sup", sb.sup),
                    ("mean-value", sb.mean_value_sup),
                    ("ibp", sb.ibp_sup),
                    ("crown", sb.crown_sup),
                    ("refined", sr.sup),
                ] {
                    assert!(h <= v + 1e-12, "h = {h} > {name} bound {v} (seed {seed})");
                }
                assert!(sb.image[0].contains(y[0]) && sb.image[1].contains(y[1]));
                checked += 1;
            }
            // The input varies over the box: the bound is about a policy, not a constant.
            let spread = us.iter().fold(f64::NEG_INFINITY, |a, &b| a.max(b))
                - us.iter().fold(f64::INFINITY, |a, &b| a.min(b));
            kinked += usize::from(spread > 1e-9);
            linear_wins += usize::from(sb.method != Method::Ibp);
        }
        assert_eq!(checked, 3000);
        assert!(kinked >= 40, "the policy varied on only {kinked} boxes");
        assert!(
            linear_wins >= 10,
            "linear forms won only {linear_wins} times"
        );
    }
}
