//! The checker's own network bounds for `ω(x) = ω̃(x, x)`: IBP, CROWN (adaptive lower slopes),
//! gradient enclosures, and the bounds of `h(x) = ω(f(x,u)) − ω(x)` (IBP difference, mean-value
//! form, composed CROWN). Guarantee: every enclosure contains the exact value for every point of
//! the box. The embedding is folded into the first layer as exact interval sums `w_lo + w_up`.

use crate::iv::{self, I};
use crate::schema::MlpSpec;

pub struct Net {
    pub n: usize,
    /// Per layer: (rows of interval weights, biases).
    layers: Vec<(Vec<Vec<I>>, Vec<f64>)>,
    /// f64 weights (folded) for point evaluation.
    fw: Vec<Vec<Vec<f64>>>,
}

pub struct Pass {
    /// Pre-activation enclosures of the hidden layers.
    pre: Vec<Vec<I>>,
    pub out: I,
}

impl Net {
    pub fn new(spec: &MlpSpec, n: usize) -> Result<Net, String> {
        let mut layers = Vec::new();
        let mut fw = Vec::new();
        let mut width = 2 * n;
        if spec.layers.is_empty() {
            return Err("network has no layers".into());
        }
        for (l, layer) in spec.layers.iter().enumerate() {
            if layer.weights.len() != layer.biases.len() || layer.biases.is_empty() {
                return Err(format!(
                    "layer {l}: {} weight rows, {} biases",
                    layer.weights.len(),
                    layer.biases.len()
                ));
            }
            let mut rows = Vec::new();
            let mut frows = Vec::new();
            for (r, row) in layer.weights.iter().enumerate() {
                if row.len() != width {
                    return Err(format!(
                        "layer {l} row {r}: {} inputs, expected {width}",
                        row.len()
                    ));
                }
                if l == 0 {
                    rows.push(
                        (0..n)
                            .map(|j| iv::add(iv::pt(row[j]), iv::pt(row[n + j])))
                            .collect(),
                    );
                    frows.push((0..n).map(|j| row[j] + row[n + j]).collect());
                } else {
                    rows.push(row.iter().map(|v| iv::pt(*v)).collect());
                    frows.push(row.clone());
                }
            }
            width = layer.biases.len();
            layers.push((rows, layer.biases.clone()));
            fw.push(frows);
        }
        if width != 1 {
            return Err(format!("the last layer has {width} outputs, expected 1"));
        }
        Ok(Net { n, layers, fw })
    }

    pub fn eval(&self, x: &[f64]) -> f64 {
        let mut a = x.to_vec();
        let last = self.layers.len() - 1;
        for (l, rows) in self.fw.iter().enumerate() {
            let b = &self.layers[l].1;
            a = rows
                .iter()
                .zip(b)
                .map(|(row, bi)| {
                    let z = bi + row.iter().zip(&a).map(|(w, v)| w * v).sum::<f64>();
                    if l < last {
                        z.max(0.0)
                    } else {
                        z
                    }
                })
                .collect();
        }
        a[0]
    }

    pub fn ibp(&self, b: &[I]) -> Pass {
        let mut a = b.to_vec();
        let mut pre = Vec::new();
        let last = self.layers.len() - 1;
        for (l, (rows, bias)) in self.layers.iter().enumerate() {
            let z: Vec<I> = rows
                .iter()
                .zip(bias)
                .map(|(row, bi)| {
                    row.iter()
                        .zip(&a)
                        .fold(iv::pt(*bi), |s, (w, v)| iv::add(s, iv::mul(*w, *v)))
                })
                .collect();
            if l == last {
                return Pass { pre, out: z[0] };
            }
            a = z
                .iter()
                .map(|v| iv::mk(v.lo.max(0.0), v.hi.max(0.0)))
                .collect();
            pre.push(z);
        }
        unreachable!()
    }

    /// Linear upper bound of `s·ω` (s = ±1): coefficients over x and a constant.
    pub fn crown(&self, pass: &Pass, s: f64) -> (Vec<I>, I) {
        let last = self.layers.len() - 1;
        let mut lam = vec![iv::pt(s)];
        let mut k = iv::pt(0.0);
        for l in (0..=last).rev() {
            let (rows, bias) = &self.layers[l];
            let nin = rows[0].len();
            let mut next = vec![iv::pt(0.0); nin];
            for (i, li) in lam.iter().enumerate() {
                k = iv::add(k, iv::mul(*li, iv::pt(bias[i])));
                for j in 0..nin {
                    next[j] = iv::add(next[j], iv::mul(*li, rows[i][j]));
                }
            }
            if l == 0 {
                return (next, k);
            }
            let z = &pass.pre[l - 1];
            let mut new = Vec::with_capacity(nin);
            for j in 0..nin {
                // Post-activations are >= 0: the upper end of the coefficient is valid.
                let c = next[j].hi;
                let (lo, hi) = (z[j].lo, z[j].hi);
                new.push(if lo >= 0.0 {
                    iv::pt(c)
                } else if hi <= 0.0 || c == 0.0 {
                    iv::pt(0.0)
                } else if c > 0.0 {
                    let slope = iv::div(iv::pt(hi), iv::sub(iv::pt(hi), iv::pt(lo))).hi;
                    let cs = iv::mul(iv::pt(c), iv::pt(slope));
                    k = iv::add(k, iv::mul(cs, iv::pt(-lo)));
                    cs
                } else if hi > -lo {
                    iv::pt(c)
                } else {
                    iv::pt(0.0)
                });
            }
            lam = new;
        }
        unreachable!()
    }

    /// Enclosure of ω over the box: IBP ∩ CROWN.
    pub fn range(&self, b: &[I]) -> I {
        let p = self.ibp(b);
        self.range_with(b, &p)
    }

    pub fn range_with(&self, b: &[I], p: &Pass) -> I {
        if self.layers.len() == 1 {
            return p.out;
        }
        let (cu, ku) = self.crown(p, 1.0);
        let (cl, kl) = self.crown(p, -1.0);
        let up = lin_sup(&cu, ku, b);
        let lo = -lin_sup(&cl, kl, b);
        iv::mk(p.out.lo.max(lo), p.out.hi.min(up))
    }

    /// Clarke gradient enclosure over the box of the pass.
    pub fn grad(&self, p: &Pass) -> Vec<I> {
        let last = self.layers.len() - 1;
        let mut g = vec![iv::pt(1.0)];
        for l in (0..=last).rev() {
            let rows = &self.layers[l].0;
            let nin = rows[0].len();
            let mut next = vec![iv::pt(0.0); nin];
            for (i, gi) in g.iter().enumerate() {
                for j in 0..nin {
                    next[j] = iv::add(next[j], iv::mul(*gi, rows[i][j]));
                }
            }
            if l == 0 {
                return next;
            }
            let z = &p.pre[l - 1];
            g = next
                .iter()
                .zip(z)
                .map(|(c, z)| {
                    if z.lo > 0.0 {
                        *c
                    } else if z.hi < 0.0 {
                        iv::pt(0.0)
                    } else {
                        iv::mul(*c, iv::mk(0.0, 1.0))
                    }
                })
                .collect();
        }
        unreachable!()
    }
}

pub fn lin_sup(c: &[I], k: I, b: &[I]) -> f64 {
    c.iter()
        .zip(b)
        .fold(k, |s, (ci, bi)| iv::add(s, iv::mul(*ci, *bi)))
        .hi
}

/// Upper bound of `h(x) = ω(f(x,u)) − ω(x)` over `b`, the tightest of three sound bounds.
/// `fb` encloses `f(B,u)`, `jx` (row-major n×n) the Jacobian over `B`, `fc` encloses `f(c,u)`.
pub fn step_sup(net: &Net, b: &[I], fb: &[I], jx: &[I], fc: &[I]) -> f64 {
    let n = b.len();
    let px = net.ibp(b);
    let py = net.ibp(fb);
    let wx = net.range_with(b, &px);
    let wy = net.range_with(fb, &py);
    let ibp = iv::sub(wy, wx).hi;
    let c: Vec<f64> = b.iter().map(|x| centre(*x)).collect();
    let ci: Vec<I> = c.iter().map(|v| iv::pt(*v)).collect();
    // Mean-value form.
    let hc = iv::sub(net.range(fc), net.range(&ci));
    let gx = net.grad(&px);
    let gy = net.grad(&py);
    let mut mv = hc;
    for j in 0..n {
        let mut gj = iv::neg(gx[j]);
        for k in 0..n {
            gj = iv::add(gj, iv::mul(jx[k * n + j], gy[k]));
        }
        mv = iv::add(mv, iv::mul(gj, iv::sub(b[j], ci[j])));
    }
    let mut best = ibp.min(mv.hi);
    // Composed CROWN.
    if net.layers.len() > 1 {
        let (lam, kap) = net.crown(&py, 1.0);
        let (cx, kx) = net.crown(&px, -1.0);
        let mut k = iv::add(kap, kx);
        let mut coef = cx.clone();
        for r in 0..n {
            let m = centre(lam[r]);
            k = iv::add(
                k,
                iv::add(
                    iv::mul(iv::sub(lam[r], iv::pt(m)), fb[r]),
                    iv::mul(fc[r], iv::pt(m)),
                ),
            );
            for j in 0..n {
                coef[j] = iv::add(coef[j], iv::mul(jx[r * n + j], iv::pt(m)));
            }
        }
        for j in 0..n {
            k = iv::add(k, iv::mul(cx[j], ci[j]));
            k = iv::add(k, iv::mul(coef[j], iv::sub(b[j], ci[j])));
        }
        best = best.min(k.hi);
    }
    best
}

/// A plain point inside the interval (the midpoint where finite).
pub fn centre(x: I) -> f64 {
    let m = 0.5 * x.lo + 0.5 * x.hi;
    if m.is_finite() {
        m.clamp(x.lo, x.hi)
    } else {
        0.0
    }
}
