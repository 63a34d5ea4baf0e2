//! The value network `ω(x) = ω̃(x, x)` (a ReLU MLP from `MlpSpec`) and the checker's own sound
//! bounds on it over a box `B`: interval bound propagation (IBP), CROWN backward linear bounds
//! (adaptive lower slopes, upper relaxation `u(z−l)/(u−l)`), CROWN-refined intermediate bounds,
//! an interval gradient (ReLU derivative `[0,1]` on unstable neurons), and the three bounds on
//! `h4(x) = ω(f(x,u)) − ω(x)` that keep the correlation through `x`: the mean-value form, CROWN
//! through both copies of the network with `f` relaxed by its mean-value form over `B` (with the
//! adaptive slopes or a leaf's), and CROWN through the network of differences of the two copies.
//! Guarantees: every returned bound holds for all `x ∈ B` in exact real arithmetic. Linear
//! coefficients are floats; every rounding error of a coefficient is charged to the constant term
//! using the known activation bounds, so the floats need not be exact.

use crate::eval::FixedUImage;
use crate::interval::rnd::{
    add_down, add_up, div_up, fadd_down, fmul_down, fmul_up, mul_up, sub_down, sub_up,
};
use crate::interval::{dot_enc, I};
use crate::schema::MlpSpec;

/// One affine layer `z = W a + b`.
#[derive(Clone, Debug)]
pub struct Dense {
    pub nin: usize,
    pub nout: usize,
    /// Row-major `nout × nin`.
    pub w: Vec<f64>,
    /// `|W|`, row-major.
    pub wabs: Vec<f64>,
    /// Transposed (`nin × nout`): column `j` of `W` is contiguous.
    pub wt: Vec<f64>,
    /// `|W|` transposed.
    pub wabs_t: Vec<f64>,
    pub b: Vec<f64>,
}

/// The network: `layers[0..L-1]` are followed by ReLU, `layers[L-1]` has one output.
#[derive(Clone, Debug)]
pub struct Net {
    /// State dimension; the network input is `2n` (lower ends, then upper ends).
    pub n: usize,
    pub layers: Vec<Dense>,
    /// First layer folded onto the diagonal input `(x, x)`: `W[i][j] + W[i][n+j]`, enclosed.
    pub w0f: Vec<I>,
}

/// Pre-activation bounds of the hidden layers over one input box, plus scratch space.
#[derive(Clone, Debug)]
pub struct Bounds {
    pub x: Vec<I>,
    pub l: Vec<Vec<f64>>,
    pub u: Vec<Vec<f64>>,
    /// The best enclosure of `ω` over the box found so far.
    pub out: I,
    /// Whether the hidden-layer bounds were already refined by CROWN.
    pub refined: bool,
    /// Whether `out` already includes the CROWN output bound for the current hidden bounds.
    pub crowned: bool,
    cur: Vec<f64>,
    cz: Vec<f64>,
    am: Vec<f64>,
    ar: Vec<f64>,
    coef: Vec<I>,
    glo: Vec<f64>,
    ghi: Vec<f64>,
    /// Lower ReLU slopes given by a leaf (`al` / `au`), one per hidden neuron, layer by layer;
    /// empty: the adaptive choice.
    alpha: Vec<f64>,
    /// All lower ReLU slopes 0 (the second pass of `refine`).
    zero_slopes: bool,
}

impl Net {
    /// Build from the model's spec for state dimension `n`; checks every shape.
    pub fn from_spec(spec: &MlpSpec, n: usize) -> Result<Net, String> {
        if spec.layers.is_empty() {
            return Err("model.network.layers is empty".into());
        }
        let mut layers = Vec::new();
        let mut nin = 2 * n;
        for (l, ls) in spec.layers.iter().enumerate() {
            let nout = ls.weights.len();
            if nout == 0 {
                return Err(format!("model.network.layers[{l}].weights has no rows"));
            }
            if ls.biases.len() != nout {
                return Err(format!(
                    "model.network.layers[{l}]: {} biases for {nout} weight rows",
                    ls.biases.len()
                ));
            }
            for (i, row) in ls.weights.iter().enumerate() {
                if row.len() != nin {
                    return Err(format!(
                        "model.network.layers[{l}].weights[{i}] has {} entries, expected {nin}{}",
                        row.len(),
                        if l == 0 { " (= 2n)" } else { "" }
                    ));
                }
            }
            let mut w = Vec::with_capacity(nout * nin);
            for row in &ls.weights {
                w.extend_from_slice(row);
            }
            let mut wt = vec![0.0; nin * nout];
            for i in 0..nout {
                for j in 0..nin {
                    wt[j * nout + i] = w[i * nin + j];
                }
            }
            layers.push(Dense {
                nin,
                nout,
                wabs: w.iter().map(|v| v.abs()).collect(),
                wabs_t: wt.iter().map(|v| v.abs()).collect(),
                w,
                wt,
                b: ls.biases.clone(),
            });
            nin = nout;
        }
        if nin != 1 {
            return Err(format!(
                "model.network: the last layer has {nin} outputs, expected 1"
            ));
        }
        let l0 = &layers[0];
        let mut w0f = Vec::with_capacity(l0.nout * n);
        for i in 0..l0.nout {
            for j in 0..n {
                w0f.push(I::point(l0.w[i * l0.nin + j]) + I::point(l0.w[i * l0.nin + n + j]));
            }
        }
        Ok(Net { n, layers, w0f })
    }

    fn hidden(&self) -> usize {
        self.layers.len() - 1
    }

    pub fn new_bounds(&self) -> Bounds {
        let h = self.hidden();
        let wmax = self
            .layers
            .iter()
            .map(|l| l.nin.max(l.nout))
            .max()
            .unwrap_or(1);
        Bounds {
            x: vec![I::ZERO; self.n],
            l: (0..h).map(|k| vec![0.0; self.layers[k].nout]).collect(),
            u: (0..h).map(|k| vec![0.0; self.layers[k].nout]).collect(),
            out: I::ENTIRE,
            refined: false,
            crowned: false,
            cur: vec![0.0; wmax],
            cz: vec![0.0; wmax],
            am: vec![0.0; wmax],
            ar: vec![0.0; wmax],
            coef: vec![I::ZERO; self.n],
            glo: vec![0.0; wmax],
            ghi: vec![0.0; wmax],
            alpha: Vec::new(),
            zero_slopes: false,
        }
    }

    /// The slopes of a leaf's `al` / `au`: two hex digits per hidden neuron, `α = k/255`.
    pub fn parse_alphas(&self, hex: &str) -> Result<Vec<f64>, String> {
        let w: usize = self.layers[..self.hidden()].iter().map(|d| d.nout).sum();
        if hex.len() != 2 * w || !hex.bytes().all(|c| c.is_ascii_hexdigit()) {
            return Err(format!(
                "slopes must be {} hex digits (two per hidden neuron), found {} characters",
                2 * w,
                hex.len()
            ));
        }
        (0..w)
            .map(|i| {
                u8::from_str_radix(&hex[2 * i..2 * i + 2], 16)
                    .map(|k| f64::from(k) / 255.0)
                    .map_err(|e| e.to_string())
            })
            .collect()
    }

    /// One end of `ω` over the box of `bd` (`lower`, else the upper end) by CROWN on
    /// CROWN-refined hidden bounds with the lower ReLU slopes `alpha` instead of the adaptive
    /// ones (any slopes in [0, 1] give a sound bound).
    pub fn end_with_alphas(&self, bd: &mut Bounds, lower: bool, alpha: &[f64]) -> f64 {
        if !bd.refined && self.hidden() >= 2 {
            self.refine(bd);
        }
        bd.alpha = alpha.to_vec();
        let mut coef = std::mem::take(&mut bd.coef);
        let sign = if lower { 1.0 } else { -1.0 };
        let mu = self.crown_linear(bd, sign, &mut coef);
        let v = Self::concretize(&coef, mu, &bd.x);
        bd.coef = coef;
        bd.alpha.clear();
        if lower {
            v
        } else {
            -v
        }
    }

    /// `ω` at a float point, enclosed (IBP on a point box).
    pub fn eval_point(&self, x: &[f64], bd: &mut Bounds) -> I {
        let b: Vec<I> = x.iter().map(|&v| I::point(v)).collect();
        self.ibp(&b, bd)
    }

    /// Layer-0 pre-activation `i` over the diagonal input: exact linear function of `x`.
    #[inline]
    fn layer0(&self, x: &[I], i: usize) -> I {
        let n = self.n;
        let mut z = I::point(self.layers[0].b[i]);
        for j in 0..n {
            z = z + self.w0f[i * n + j].mul_fast(x[j]);
        }
        z
    }

    /// IBP of layer `k ≥ 1` neuron `i` from the activation bounds of layer `k−1` (centre-radius
    /// form with `am`, `ar` prepared by `prep_act`).
    #[inline]
    fn affine_ibp(&self, k: usize, i: usize, am: &[f64], ar: &[f64]) -> I {
        let d = &self.layers[k];
        let row = &d.w[i * d.nin..(i + 1) * d.nin];
        let rowa = &d.wabs[i * d.nin..(i + 1) * d.nin];
        let (clo, chi) = dot_enc(row, am);
        let r = dot_enc(rowa, ar).1;
        let lo = sub_down(add_down(clo, d.b[i]), r);
        let hi = add_up(add_up(chi, d.b[i]), r);
        I::new(lo, hi)
    }

    /// Centre and radius of the activations `relu([l,u])` of hidden layer `k`.
    fn prep_act(k: usize, l: &[Vec<f64>], u: &[Vec<f64>], am: &mut [f64], ar: &mut [f64]) {
        for j in 0..l[k].len() {
            let a = I::new(l[k][j].max(0.0), u[k][j].max(0.0));
            am[j] = a.mid();
            ar[j] = a.rad_about(am[j]);
        }
    }

    /// Interval bound propagation over the box `x`; fills the hidden bounds and returns the
    /// output enclosure (also stored in `bd.out`).
    pub fn ibp(&self, x: &[I], bd: &mut Bounds) -> I {
        bd.x.copy_from_slice(x);
        bd.refined = false;
        bd.crowned = false;
        let h = self.hidden();
        if h == 0 {
            bd.out = self.layer0(x, 0);
            return bd.out;
        }
        for i in 0..self.layers[0].nout {
            let z = self.layer0(x, i);
            bd.l[0][i] = z.lo;
            bd.u[0][i] = z.hi;
        }
        let (mut am, mut ar) = (std::mem::take(&mut bd.am), std::mem::take(&mut bd.ar));
        for k in 1..=h {
            Self::prep_act(k - 1, &bd.l, &bd.u, &mut am, &mut ar);
            for i in 0..self.layers[k].nout {
                let z = self.affine_ibp(k, i, &am, &ar);
                if k < h {
                    bd.l[k][i] = z.lo;
                    bd.u[k][i] = z.hi;
                } else {
                    bd.out = z;
                }
            }
        }
        bd.am = am;
        bd.ar = ar;
        bd.out
    }

    /// Output enclosure from the current hidden bounds by IBP (no change to `bd.out`).
    fn ibp_out_from_hidden(&self, bd: &mut Bounds) -> I {
        let h = self.hidden();
        if h == 0 {
            return self.layer0(&bd.x, 0);
        }
        let (mut am, mut ar) = (std::mem::take(&mut bd.am), std::mem::take(&mut bd.ar));
        Self::prep_act(h - 1, &bd.l, &bd.u, &mut am, &mut ar);
        let z = self.affine_ibp(h, 0, &am, &ar);
        bd.am = am;
        bd.ar = ar;
        z
    }

    /// CROWN backward pass. `ca` holds coefficients on the activations of hidden layer `k`, and
    /// the claim being bounded is `expr = ca·a_k + mu0 + (rest already accounted)`. On return,
    /// `coef` (length n) and the returned `mu` satisfy `expr ≥ Σ_j coef_j x_j + mu` for every `x` in
    /// the box, where each `coef_j` is a fixed real inside the interval `coef[j]`.
    fn backward(&self, bd: &mut Bounds, mut k: usize, mu0: f64, coef: &mut [I]) -> f64 {
        let n = self.n;
        let mut mu = mu0;
        let mut cur = std::mem::take(&mut bd.cur);
        let mut cz = std::mem::take(&mut bd.cz);
        loop {
            let w = self.layers[k].nout;
            // Where layer k's slopes start in a leaf's `al` / `au`.
            let off: usize = self.layers[..k].iter().map(|d| d.nout).sum();
            // ReLU of hidden layer k: coefficients on a_k → on z_k.
            for i in 0..w {
                let c = cur[i];
                let (l, u) = (bd.l[k][i], bd.u[k][i]);
                cz[i] = if c == 0.0 || u <= 0.0 {
                    0.0
                } else if l >= 0.0 {
                    c
                } else if c > 0.0 {
                    // Lower relaxation relu(z) ≥ α z: the leaf's α (any f64 in [0, c] is c·α'
                    // for some α' in [0, 1]), else α = 1 if u > −l, else 0.
                    if bd.zero_slopes {
                        0.0
                    } else if !bd.alpha.is_empty() {
                        (c * bd.alpha[off + i]).clamp(0.0, c)
                    } else if u > -l {
                        c
                    } else {
                        0.0
                    }
                } else {
                    // c < 0: relu(z) ≤ s(z − l) with s ≥ u/(u−l); use slope |p| ≥ |c|·s.
                    let s = div_up(u, sub_down(u, l));
                    let p = -fmul_up(-c, s);
                    mu = fadd_down(mu, fmul_down(p, -l));
                    p
                };
            }
            let d = &self.layers[k];
            mu = fadd_down(mu, dot_enc(&cz[..w], &d.b).0);
            if k == 0 {
                for (j, cj) in coef.iter_mut().enumerate().take(n) {
                    let (plo, phi) = dot_enc(&cz[..w], &d.wt[j * w..(j + 1) * w]);
                    let (qlo, qhi) = dot_enc(&cz[..w], &d.wt[(n + j) * w..(n + j + 1) * w]);
                    *cj = I::new(add_down(plo, qlo), add_up(phi, qhi));
                }
                break;
            }
            // Affine layer k: coefficients on z_k → on a_{k−1}.
            for j in 0..d.nin {
                let (glo, ghi) = dot_enc(&cz[..w], &d.wt[j * w..(j + 1) * w]);
                let g = I::new(glo, ghi).mid();
                let err = sub_up(ghi, g).max(sub_up(g, glo));
                cur[j] = g;
                let ah = bd.u[k - 1][j].max(0.0);
                mu = fadd_down(mu, -fmul_up(err, ah));
            }
            k -= 1;
        }
        bd.cur = cur;
        bd.cz = cz;
        mu
    }

    /// Linear lower bound on `sign·ω(x)` over the box of `bd`: `sign·ω(x) ≥ coef·x + mu`.
    pub fn crown_linear(&self, bd: &mut Bounds, sign: f64, coef: &mut [I]) -> f64 {
        let n = self.n;
        let last = self.layers.len() - 1;
        let d = &self.layers[last];
        if last == 0 {
            for (j, cj) in coef.iter_mut().enumerate().take(n) {
                *cj = self.w0f[j] * I::point(sign);
            }
            return sign * d.b[0];
        }
        for j in 0..d.nin {
            bd.cur[j] = sign * d.w[j];
        }
        self.backward(bd, last - 1, sign * d.b[0], coef)
    }

    /// `min over x ∈ box of coef·x + mu`, rounded down.
    pub fn concretize(coef: &[I], mu: f64, x: &[I]) -> f64 {
        let mut s = mu;
        for (c, xi) in coef.iter().zip(x) {
            s = add_down(s, c.mul_fast(*xi).lo);
        }
        s
    }

    /// CROWN enclosure of the output from the current hidden bounds.
    pub fn crown_out(&self, bd: &mut Bounds) -> I {
        let mut coef = std::mem::take(&mut bd.coef);
        let mu = self.crown_linear(bd, 1.0, &mut coef);
        let lo = Self::concretize(&coef, mu, &bd.x);
        let mu = self.crown_linear(bd, -1.0, &mut coef);
        let hi = -Self::concretize(&coef, mu, &bd.x);
        bd.coef = coef;
        I::new(lo, hi)
    }

    /// Refine hidden layers `k ≥ 1` by CROWN with adaptive lower slopes and, where a neuron is
    /// still unstable, with all lower slopes 0 (intersected with IBP from the refined layer below).
    pub fn refine(&self, bd: &mut Bounds) {
        let h = self.hidden();
        let mut coef = std::mem::take(&mut bd.coef);
        let (mut am, mut ar) = (std::mem::take(&mut bd.am), std::mem::take(&mut bd.ar));
        for k in 1..h {
            Self::prep_act(k - 1, &bd.l, &bd.u, &mut am, &mut ar);
            let d = &self.layers[k];
            for i in 0..d.nout {
                let zi = self.affine_ibp(k, i, &am, &ar);
                let old = I::new(bd.l[k][i], bd.u[k][i]);
                let z0 = zi.meet(old);
                // A stable neuron's bounds enter no relaxation or gradient mask (only its sign
                // does), just the next layer's IBP, which CROWN supersedes: spend CROWN on
                // unstable neurons only.
                if z0.lo >= 0.0 || z0.hi <= 0.0 {
                    bd.l[k][i] = z0.lo;
                    bd.u[k][i] = z0.hi;
                    continue;
                }
                let row = &d.w[i * d.nin..(i + 1) * d.nin];
                // Adaptive lower slopes, then (while the neuron is still unstable) all slopes
                // 0: the intersection of both, as the certifier's `refine`.
                let mut z = z0;
                for zero in [false, true] {
                    if z.lo >= 0.0 || z.hi <= 0.0 {
                        break;
                    }
                    bd.zero_slopes = zero;
                    bd.cur[..d.nin].copy_from_slice(row);
                    let mu = self.backward(bd, k - 1, d.b[i], &mut coef);
                    let lo = Self::concretize(&coef, mu, &bd.x);
                    for j in 0..d.nin {
                        bd.cur[j] = -row[j];
                    }
                    let mu = self.backward(bd, k - 1, -d.b[i], &mut coef);
                    let hi = -Self::concretize(&coef, mu, &bd.x);
                    z = z.meet(I::new(lo, hi));
                }
                bd.zero_slopes = false;
                bd.l[k][i] = z.lo;
                bd.u[k][i] = z.hi;
            }
        }
        bd.am = am;
        bd.ar = ar;
        bd.coef = coef;
        bd.refined = true;
        bd.crowned = false;
        let o = self.ibp_out_from_hidden(bd);
        bd.out = bd.out.meet(o);
    }

    /// Tighten `bd.out` with CROWN (once per set of hidden bounds).
    pub fn tighten_out(&self, bd: &mut Bounds) -> I {
        if !bd.crowned {
            let c = self.crown_out(bd);
            bd.out = bd.out.meet(c);
            bd.crowned = true;
        }
        bd.out
    }

    /// Best effort: IBP already done; add CROWN on the output, then refine and CROWN again.
    pub fn tighten_full(&self, bd: &mut Bounds) -> I {
        self.tighten_out(bd);
        if !bd.refined && self.hidden() >= 2 {
            self.refine(bd);
            self.tighten_out(bd);
        }
        bd.out
    }

    /// Interval gradient of `ω(x) = ω̃(x, x)` over the box of `bd` (a slope enclosure: for
    /// `x, c` in the box, `ω(x) − ω(c) = g·(x − c)` for some `g` in it).
    pub fn grad(&self, bd: &mut Bounds, out: &mut [I]) {
        let n = self.n;
        let last = self.layers.len() - 1;
        if last == 0 {
            out[..n].copy_from_slice(&self.w0f[..n]);
            return;
        }
        let (mut glo, mut ghi) = (std::mem::take(&mut bd.glo), std::mem::take(&mut bd.ghi));
        let (mut gm, mut gr) = (std::mem::take(&mut bd.am), std::mem::take(&mut bd.ar));
        let d = &self.layers[last];
        glo[..d.nin].copy_from_slice(&d.w[..d.nin]);
        ghi[..d.nin].copy_from_slice(&d.w[..d.nin]);
        let mut k = last - 1;
        loop {
            let w = self.layers[k].nout;
            for i in 0..w {
                let (l, u) = (bd.l[k][i], bd.u[k][i]);
                let g = if u <= 0.0 {
                    I::ZERO
                } else if l >= 0.0 {
                    I::new(glo[i], ghi[i])
                } else {
                    I::new(glo[i].min(0.0), ghi[i].max(0.0))
                };
                gm[i] = g.mid();
                gr[i] = g.rad_about(gm[i]);
            }
            let d = &self.layers[k];
            let col = |j: usize| {
                let (clo, chi) = dot_enc(&gm[..w], &d.wt[j * w..(j + 1) * w]);
                let r = dot_enc(&gr[..w], &d.wabs_t[j * w..(j + 1) * w]).1;
                I::new(sub_down(clo, r), add_up(chi, r))
            };
            if k == 0 {
                for (j, o) in out.iter_mut().enumerate().take(n) {
                    *o = col(j) + col(n + j);
                }
                break;
            }
            for j in 0..d.nin {
                let g = col(j);
                glo[j] = g.lo;
                ghi[j] = g.hi;
            }
            k -= 1;
        }
        bd.glo = glo;
        bd.ghi = ghi;
        bd.am = gm;
        bd.ar = gr;
    }
}

/// Scratch for the `h4` bounds: bounds over `B`, over `F(B)`, and for point evaluations.
#[derive(Clone, Debug)]
pub struct H4Scratch {
    pub bb: Bounds,
    pub bz: Bounds,
    pub bp: Bounds,
    g1: Vec<I>,
    g2: Vec<I>,
    ca: Vec<I>,
    cg: Vec<I>,
}

impl H4Scratch {
    pub fn new(net: &Net) -> H4Scratch {
        H4Scratch {
            bb: net.new_bounds(),
            bz: net.new_bounds(),
            bp: net.new_bounds(),
            g1: vec![I::ZERO; net.n],
            g2: vec![I::ZERO; net.n],
            ca: vec![I::ZERO; net.n],
            cg: vec![I::ZERO; net.n],
        }
    }
}

/// Upper bound on `h4` over `B` by the mean-value form `h4(c) + ∇h4(B)·(B − c)` with
/// `∇h4 = Jᵀ∇ω(F(B)) − ∇ω(B)`; uses the current hidden bounds of `s.bb` (box `B`) and `s.bz`
/// (box `F(B)`).
pub fn h4_mean_value(net: &Net, s: &mut H4Scratch, b: &[I], img: &FixedUImage) -> f64 {
    let n = net.n;
    net.grad(&mut s.bb, &mut s.g1);
    net.grad(&mut s.bz, &mut s.g2);
    let wf = net.ibp(&img.fc, &mut s.bp);
    let wc = net.eval_point(&img.c, &mut s.bp);
    let mut h = I::point(wf.hi) - I::point(wc.lo);
    for k in 0..n {
        let mut gk = -s.g1[k];
        for i in 0..n {
            gk = gk + img.jac[i * n + k] * s.g2[i];
        }
        h = h + gk * (b[k] - I::point(img.c[k]));
    }
    h.hi
}

/// Upper bound on `h4` over `B` by CROWN through both network copies: `ω(z) ≤ −a·z − μ_a` over
/// `F(B)`, `ω(x) ≥ g·x + μ_g` over `B`, and `f(x) ∈ f(c) + J(x − c)`.
/// Upper bound on `h4(x) = ω(f(x)) − ω(x)` over `b` by CROWN on the differences of the two
/// copies of the network (SCHEMA.md "C4: the difference bound"): with `d(x) = f(x) − x`,
/// `δ_0 = W_0 d`, `Δa = relu(z + δ) − relu(z)`, `δ_k = W_k Δa_{k−1}` (the biases cancel) and
/// `h4 = δ_L`. Each `Δa` is bounded linearly in its `δ` (`diff_upper`, `diff_lower`); the bounds
/// of every `δ` come from the same backward pass, met with `z(f(B)) − z(B)`. Uses the hidden
/// bounds in `s.bb` (over `B`) and `s.bz` (over the image `img.z`), and
/// `d(x) ∈ f(c) − c + (J − I)(x − c)` with the image's slope enclosure `J` over `B`.
pub fn h4_difference(net: &Net, s: &H4Scratch, b: &[I], img: &FixedUImage) -> f64 {
    let nl = net.layers.len();
    if nl < 2 {
        return f64::INFINITY;
    }
    let mut dz: Vec<Vec<I>> = Vec::with_capacity(nl - 1);
    for k in 0..nl - 1 {
        let w = net.layers[k].nout;
        let mut row = Vec::with_capacity(w);
        for i in 0..w {
            let mut e = vec![I::ZERO; w];
            e[i] = I::ONE;
            let hi = diff_back(net, s, b, img, &dz, k, e.clone());
            e[i] = -I::ONE;
            let lo = -diff_back(net, s, b, img, &dz, k, e);
            let ibp = I::new(
                sub_down(s.bz.l[k][i], s.bb.u[k][i]),
                sub_up(s.bz.u[k][i], s.bb.l[k][i]),
            );
            row.push(if lo <= hi {
                I::new(lo, hi).meet(ibp)
            } else {
                ibp
            });
        }
        dz.push(row);
    }
    diff_back(net, s, b, img, &dz, nl - 1, vec![I::ONE])
}

/// `Δa ≤ s·δ + t` for one neuron with pre-activation in `[zl, zu]` at `x`, `[yl, yu]` at the
/// image and `δ ∈ [dl, du]`: `δ` where the image neuron is active, 0 where it is inactive,
/// else the chord of `max(0, δ)` (`+∞` when `δ` is unbounded: a zero slope times an infinite
/// end must not give a finite constant).
fn diff_upper(yl: f64, yu: f64, dl: f64, du: f64) -> (f64, f64) {
    if yl >= 0.0 {
        (1.0, 0.0)
    } else if yu <= 0.0 {
        (0.0, 0.0)
    } else if dl >= 0.0 {
        (1.0, 0.0)
    } else if du <= 0.0 {
        (0.0, 0.0)
    } else if !(dl.is_finite() && du.is_finite()) {
        (0.0, f64::INFINITY)
    } else {
        let sl = div_up(du, sub_down(du, dl));
        (sl, mul_up(sl, -dl))
    }
}

/// `Δa ≥ s·δ + t`: `δ` where the neuron is active at `x`, 0 where inactive, else the chord of
/// `min(0, δ)` (`−∞` when `δ` is unbounded).
fn diff_lower(zl: f64, zu: f64, dl: f64, du: f64) -> (f64, f64) {
    if zl >= 0.0 {
        (1.0, 0.0)
    } else if zu <= 0.0 {
        (0.0, 0.0)
    } else if du <= 0.0 {
        (1.0, 0.0)
    } else if dl >= 0.0 {
        (0.0, 0.0)
    } else if !(dl.is_finite() && du.is_finite()) {
        (0.0, f64::NEG_INFINITY)
    } else {
        let sl = div_up(-dl, sub_down(du, dl));
        (sl, -mul_up(sl, du))
    }
}

/// An upper bound of `lam·δ_top` over `b` (`δ_top`: the differences at the output of layer
/// `top`), backward through the differences below it (bounds `dz`) down to `d(x)`.
fn diff_back(
    net: &Net,
    s: &H4Scratch,
    b: &[I],
    img: &FixedUImage,
    dz: &[Vec<I>],
    top: usize,
    mut lam: Vec<I>,
) -> f64 {
    let n = net.n;
    let mut cst = I::ZERO;
    let mut k = top;
    loop {
        let d = &net.layers[k];
        let nin = if k == 0 { n } else { d.nin };
        let mut nu = vec![I::ZERO; nin];
        for (i, li) in lam.iter().enumerate() {
            if li.lo == 0.0 && li.hi == 0.0 {
                continue;
            }
            for (j, v) in nu.iter_mut().enumerate() {
                let w = if k == 0 {
                    net.w0f[i * n + j]
                } else {
                    I::point(d.w[i * d.nin + j])
                };
                *v = *v + w * *li;
            }
        }
        if k == 0 {
            // nu·d(x) with d(x) ∈ (f(c) − c) + (J − I)(x − c).
            let mut v = cst;
            for i in 0..n {
                v = v + nu[i] * (img.fc[i] - I::point(img.c[i]));
            }
            for j in 0..n {
                let mut q = I::ZERO;
                for i in 0..n {
                    let a = if i == j {
                        img.jac[i * n + j] - I::ONE
                    } else {
                        img.jac[i * n + j]
                    };
                    q = q + nu[i] * a;
                }
                v = v + q * (b[j] - I::point(img.c[j]));
            }
            return if v.hi.is_nan() { f64::INFINITY } else { v.hi };
        }
        let h = k - 1;
        lam = (0..nin)
            .map(|j| {
                let c = nu[j];
                if c.lo == 0.0 && c.hi == 0.0 {
                    return I::ZERO;
                }
                let (zl, zu) = (s.bb.l[h][j], s.bb.u[h][j]);
                let dd = dz[h][j];
                // The image neuron is z + δ: in z(B) + δ as well as in z(f(B)).
                let yl = s.bz.l[h][j].max(add_down(zl, dd.lo));
                let yu = s.bz.u[h][j].min(add_up(zu, dd.hi));
                if c.lo >= 0.0 {
                    let (sl, t) = diff_upper(yl, yu, dd.lo, dd.hi);
                    cst = cst + c * I::point(t);
                    c * I::point(sl)
                } else if c.hi <= 0.0 {
                    let (sl, t) = diff_lower(zl, zu, dd.lo, dd.hi);
                    cst = cst + c * I::point(t);
                    c * I::point(sl)
                } else {
                    // A coefficient of either sign: c·Δa ≤ |c|·|δ| (|Δa| ≤ |δ|).
                    cst = cst + I::new(0.0, mul_up(c.mag(), dd.mag()));
                    I::ZERO
                }
            })
            .collect();
        k = h;
    }
}

/// As `h4_crown`, with the lower ReLU slopes of a C4 leaf: `al` for the lower end of `ω` over
/// the box, `au` for its upper end over the image (SCHEMA.md "Leaf kinds"); any slopes in
/// [0, 1] give a sound bound.
pub fn h4_crown_alphas(
    net: &Net,
    s: &mut H4Scratch,
    b: &[I],
    img: &FixedUImage,
    al: &[f64],
    au: &[f64],
) -> f64 {
    s.bb.alpha = al.to_vec();
    s.bz.alpha = au.to_vec();
    let h = h4_crown(net, s, b, img);
    s.bb.alpha.clear();
    s.bz.alpha.clear();
    h
}

pub fn h4_crown(net: &Net, s: &mut H4Scratch, b: &[I], img: &FixedUImage) -> f64 {
    let n = net.n;
    let mua = net.crown_linear(&mut s.bz, -1.0, &mut s.ca);
    let mug = net.crown_linear(&mut s.bb, 1.0, &mut s.cg);
    // h4(x) ≤ −Σ a_i f_i(x) − μ_a − Σ g_k x_k − μ_g, with x = c + t.
    let mut h = I::point(-mua) - I::point(mug);
    // −μ_a and −μ_g are exact negations of lower bounds, so their sum bounds from above.
    h = I::new(h.hi, h.hi);
    for i in 0..n {
        h = h - s.ca[i] * img.fc[i];
    }
    for k in 0..n {
        let ck = I::point(img.c[k]);
        h = h - s.cg[k] * ck;
        let mut q = -s.cg[k];
        for i in 0..n {
            q = q - s.ca[i] * img.jac[i * n + k];
        }
        h = h + q * (b[k] - ck);
    }
    h.hi
}

#[cfg(test)]
mod tests {
    use super::{diff_lower, diff_upper};

    /// Where a chord is needed and the bounds of `δ` are unbounded, the relaxation is the
    /// constant `±∞`; with the neuron's phases fixed it stays exact whatever `δ`'s bounds.
    #[test]
    fn difference_relaxations_on_unbounded_deltas() {
        let inf = f64::INFINITY;
        for (dl, du) in [(-inf, 0.5), (-0.5, inf), (-inf, inf)] {
            assert_eq!(diff_upper(-1.0, 1.0, dl, du), (0.0, inf));
            assert_eq!(diff_lower(-1.0, 1.0, dl, du), (0.0, -inf));
            assert_eq!(diff_upper(0.5, 1.0, dl, du), (1.0, 0.0));
            assert_eq!(diff_lower(-2.0, -1.0, dl, du), (0.0, 0.0));
        }
    }
}
