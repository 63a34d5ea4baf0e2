//! The checker's own policy `u = π(x) = clamp_U(u* + (π̃(x) − π̃(x*)))` (SCHEMA.md, "The
//! policy"): interval bound propagation of the ReLU network `π̃`, its interval Jacobian (ReLU and
//! clamp slopes `0`, `1` or `[0, 1]` from the pre-activation bounds), the closed loop's one-step
//! image `f(B, π(B))` (natural extension ∩ mean-value form about the midpoint; with `f(c, π(c))`
//! for C4's bounds) and the held
//! images of a C5 witness (one step from the previous enclosure ∩ the chain-rule form about the
//! midpoint's trajectory). Written independently of the tool on purpose. Guarantee: every
//! enclosure contains the exact real values for every point of the box.

use crate::eval::{Dual, Dynamics, FixedUImage, MAXD};
use crate::interval::I;
use crate::schema::PolicySpec;

/// A policy ready for interval evaluation.
#[derive(Clone, Debug)]
pub struct Policy {
    /// `(weights out×in row-major, biases)` per layer.
    layers: Vec<(Vec<f64>, Vec<f64>, usize, usize)>,
    centred: bool,
    ueq: Vec<f64>,
    ubox: Vec<I>,
    /// `π̃(x*)` enclosed (zeros when not centred).
    at_eq: Vec<I>,
}

impl Policy {
    /// From the model's spec; `Err` names the field under `policy`.
    pub fn new(
        spec: &PolicySpec,
        n: usize,
        xeq: &[f64],
        ueq: &[f64],
        ubox: &[I],
    ) -> Result<Policy, String> {
        let m = ueq.len();
        let centred = match spec.centre.as_str() {
            "equilibrium" => true,
            "none" => false,
            c => {
                return Err(format!(
                    "policy.centre: \"{c}\" is not \"equilibrium\" or \"none\""
                ))
            }
        };
        if spec.network.layers.is_empty() {
            return Err("policy.network: no layers".into());
        }
        let mut fin = n;
        let mut layers = Vec::new();
        for (l, layer) in spec.network.layers.iter().enumerate() {
            let fout = layer.weights.len();
            if fout == 0 || layer.biases.len() != fout {
                return Err(format!(
                    "policy.network.layers[{l}]: {fout} weight rows and {} biases",
                    layer.biases.len()
                ));
            }
            if let Some(i) = layer.weights.iter().position(|r| r.len() != fin) {
                return Err(format!(
                    "policy.network.layers[{l}].weights[{i}]: {} entries, expected {fin}",
                    layer.weights[i].len()
                ));
            }
            let w: Vec<f64> = layer.weights.iter().flatten().copied().collect();
            if w.iter().chain(&layer.biases).any(|v| !v.is_finite()) {
                return Err(format!(
                    "policy.network.layers[{l}]: a parameter is not finite"
                ));
            }
            layers.push((w, layer.biases.clone(), fin, fout));
            fin = fout;
        }
        if fin != m {
            return Err(format!(
                "policy.network: {fin} outputs, but the system has m = {m} inputs"
            ));
        }
        let layers = without_dead_neurons(layers);
        let mut p = Policy {
            layers,
            centred,
            ueq: ueq.to_vec(),
            ubox: ubox.to_vec(),
            at_eq: vec![I::ZERO; m],
        };
        if centred {
            let x: Vec<I> = xeq.iter().map(|&v| I::point(v)).collect();
            p.at_eq = p.ibp(&x).0;
        }
        Ok(p)
    }

    /// IBP of `π̃` over `b`: the outputs and the hidden pre-activation bounds.
    fn ibp(&self, b: &[I]) -> (Vec<I>, Vec<Vec<I>>) {
        let mut a = b.to_vec();
        let mut pre = Vec::new();
        let last = self.layers.len() - 1;
        for (l, (w, bias, fin, fout)) in self.layers.iter().enumerate() {
            let mut z = Vec::with_capacity(*fout);
            for i in 0..*fout {
                let mut s = I::point(bias[i]);
                for j in 0..*fin {
                    s = s + I::point(w[i * fin + j]) * a[j];
                }
                z.push(s);
            }
            if l < last {
                a = z.iter().map(|v| v.relu()).collect();
                pre.push(z);
            } else {
                a = z;
            }
        }
        (a, pre)
    }

    fn unclamped(&self, z: &[I]) -> Vec<I> {
        if !self.centred {
            return z.to_vec();
        }
        z.iter()
            .zip(&self.at_eq)
            .zip(&self.ueq)
            .map(|((v, a), u)| I::point(*u) + (*v - *a))
            .collect()
    }

    fn clamp(&self, v: &[I]) -> Vec<I> {
        v.iter()
            .zip(&self.ubox)
            .map(|(v, u)| I {
                lo: v.lo.max(u.lo).min(u.hi),
                hi: v.hi.max(u.lo).min(u.hi),
            })
            .collect()
    }

    /// `π(B) ⊆ U`.
    pub fn bound(&self, b: &[I]) -> Vec<I> {
        self.clamp(&self.unclamped(&self.ibp(b).0))
    }

    /// `π(B)` and the interval Jacobian of `π` over `B`, m×n row-major. The first layer's
    /// Jacobian is `W_1` itself, and the rows of inactive neurons (zero) are skipped in the next
    /// product: both only leave out exact zeros.
    pub fn jacobian(&self, b: &[I]) -> (Vec<I>, Vec<I>) {
        let n = b.len();
        let (z, pre) = self.ibp(b);
        let mut ja: Vec<I> = Vec::new();
        let mut dead: Vec<bool> = Vec::new();
        let last = self.layers.len() - 1;
        for (l, (w, _, fin, fout)) in self.layers.iter().enumerate() {
            let mut jz = vec![I::ZERO; fout * n];
            for i in 0..*fout {
                let row = &mut jz[i * n..(i + 1) * n];
                if l == 0 {
                    for (j, e) in row.iter_mut().enumerate() {
                        *e = I::point(w[i * fin + j]);
                    }
                    continue;
                }
                for k in 0..*fin {
                    let wik = w[i * fin + k];
                    if wik == 0.0 || dead[k] {
                        continue;
                    }
                    for (e, a) in row.iter_mut().zip(&ja[k * n..(k + 1) * n]) {
                        *e = *e + I::point(wik) * *a;
                    }
                }
            }
            dead = vec![false; *fout];
            if l < last {
                for i in 0..*fout {
                    dead[i] = slope(pre[l][i].lo, pre[l][i].hi, &mut jz[i * n..(i + 1) * n]);
                }
            }
            ja = jz;
        }
        let v = self.unclamped(&z);
        for (i, (vi, u)) in v.iter().zip(&self.ubox).enumerate() {
            let row = &mut ja[i * n..(i + 1) * n];
            if vi.lo >= u.lo && vi.hi <= u.hi {
                continue;
            }
            if vi.hi <= u.lo || vi.lo >= u.hi {
                row.iter_mut().for_each(|e| *e = I::ZERO);
            } else {
                row.iter_mut().for_each(|e| *e = e.hull(I::ZERO));
            }
        }
        (self.clamp(&v), ja)
    }
}

/// A ReLU's slope over `[lo, hi]` applied to a Jacobian row: 1, 0 or `[0, 1]`; whether the row
/// is now zero.
fn slope(lo: f64, hi: f64, row: &mut [I]) -> bool {
    if lo >= 0.0 {
        return false;
    }
    if hi <= 0.0 {
        row.iter_mut().for_each(|e| *e = I::ZERO);
        true
    } else {
        row.iter_mut().for_each(|e| *e = e.hull(I::ZERO));
        false
    }
}

/// The layers without the hidden neurons no output depends on: a neuron is dead when every
/// weight from it into a live neuron of the next layer is zero (the outputs are live). Its
/// terms in the sums are exact zeros, so dropping it changes no enclosure; an untrained policy
/// (the linear channel beside a residual with zero output weights) keeps `2m` of its hidden
/// neurons per layer.
fn without_dead_neurons(
    layers: Vec<(Vec<f64>, Vec<f64>, usize, usize)>,
) -> Vec<(Vec<f64>, Vec<f64>, usize, usize)> {
    let nl = layers.len();
    let mut live: Vec<Vec<bool>> = layers.iter().map(|l| vec![true; l.3]).collect();
    for l in (0..nl - 1).rev() {
        let (w, _, fin, fout) = &layers[l + 1];
        for j in 0..*fin {
            live[l][j] = (0..*fout).any(|i| live[l + 1][i] && w[i * fin + j] != 0.0);
        }
    }
    let mut out = Vec::with_capacity(nl);
    for (l, (w, bias, fin, fout)) in layers.iter().enumerate() {
        let cols: Vec<usize> = if l == 0 {
            (0..*fin).collect()
        } else {
            (0..*fin).filter(|&j| live[l - 1][j]).collect()
        };
        let rows: Vec<usize> = (0..*fout).filter(|&i| live[l][i]).collect();
        let mut w2 = Vec::with_capacity(rows.len() * cols.len());
        for &i in &rows {
            w2.extend(cols.iter().map(|&j| w[i * fin + j]));
        }
        let b2 = rows.iter().map(|&i| bias[i]).collect();
        out.push((w2, b2, cols.len(), rows.len()));
    }
    out
}

/// A C5 witness: a constant input or the policy.
#[derive(Clone, Copy, Debug)]
pub enum Witness<'a> {
    Const(&'a [f64]),
    Policy(&'a Policy),
}

/// One closed-loop step over `b`: the image enclosure (natural ∩ mean value about the midpoint)
/// and the closed loop's interval Jacobian over `b` (n×n row-major).
pub fn step(dynm: &Dynamics, w: Witness, b: &[I]) -> (Vec<I>, Vec<I>) {
    let (z, jac, _) = step_parts(dynm, w, b);
    (z, jac)
}

/// The closed loop under the policy over `b` in the form C4's bounds read (SCHEMA.md "C4 with
/// the policy"): the image `z`, the midpoint `c`, `f(c, π(c))` and the Jacobian `J_x + J_u·J_π`.
pub fn image(dynm: &Dynamics, p: &Policy, b: &[I], img: &mut FixedUImage) {
    let (z, jac, fc) = step_parts(dynm, Witness::Policy(p), b);
    img.z = z;
    img.jac = jac;
    img.fc = fc;
    for (c, x) in img.c.iter_mut().zip(b) {
        *c = x.mid();
    }
}

/// `step`'s image and Jacobian, and the enclosure of the midpoint's image.
fn step_parts(dynm: &Dynamics, w: Witness, b: &[I]) -> (Vec<I>, Vec<I>, Vec<I>) {
    let (n, m) = (dynm.n, dynm.m);
    let nd = n + m;
    let (ub, jp) = match w {
        Witness::Const(u) => (u.iter().map(|&v| I::point(v)).collect::<Vec<_>>(), None),
        Witness::Policy(p) => {
            let (ub, jp) = p.jacobian(b);
            (ub, Some(jp))
        }
    };
    let mut vars = [Dual::constant(I::ZERO); 2 * MAXD];
    for k in 0..n {
        vars[k] = Dual::var(b[k], k, nd);
    }
    for j in 0..m {
        vars[n + j] = Dual::var(ub[j], n + j, nd);
    }
    let mut out = [Dual::constant(I::ZERO); MAXD];
    dynm.eval_dual(&vars[..nd], &mut out[..n]);
    let c: Vec<I> = b.iter().map(|x| I::point(x.mid())).collect();
    let uc = match w {
        Witness::Const(_) => ub.clone(),
        Witness::Policy(p) => p.bound(&c),
    };
    let mut fc = vec![I::ZERO; n];
    dynm.eval_box(&c, &uc, &mut fc);
    let mut jac = vec![I::ZERO; n * n];
    let mut z = vec![I::ZERO; n];
    for i in 0..n {
        let mut mv = fc[i];
        for k in 0..n {
            let mut d = out[i].d[k];
            if let Some(jp) = &jp {
                for j in 0..m {
                    d = d + out[i].d[n + j] * jp[j * n + k];
                }
            }
            jac[i * n + k] = d;
            mv = mv + d * (b[k] - c[k]);
        }
        z[i] = out[i].v.meet(mv);
    }
    (z, jac, fc)
}

/// The held images `Y_1..Y_steps` of `b` under `w` (SCHEMA.md "Held images"): `Y_j` is one step
/// from `Y_{j−1}` intersected with `C_j + M_j·(B − c)`, `C_j ⊇ g^j(c)`, `M_j = J(Y_{j−1})·M_{j−1}`.
/// `visit(j, Y_j)` returns whether to go on.
pub fn held(
    dynm: &Dynamics,
    w: Witness,
    b: &[I],
    steps: usize,
    mut visit: impl FnMut(usize, &[I]) -> Result<bool, String>,
) -> Result<(), String> {
    let n = dynm.n;
    let c: Vec<I> = b.iter().map(|x| I::point(x.mid())).collect();
    let d: Vec<I> = b.iter().zip(&c).map(|(x, m)| *x - *m).collect();
    let mut y = b.to_vec();
    let mut cj = c;
    let mut mj: Vec<I> = Vec::new();
    for j in 1..=steps {
        let (next, jac) = step(dynm, w, &y);
        mj = if j == 1 {
            jac
        } else {
            let mut m2 = vec![I::ZERO; n * n];
            for r in 0..n {
                for k in 0..n {
                    let mut s = I::ZERO;
                    for l in 0..n {
                        s = s + jac[r * n + l] * mj[l * n + k];
                    }
                    m2[r * n + k] = s;
                }
            }
            m2
        };
        // The midpoint is a point box at the first step: its image needs no Jacobian.
        cj = if j == 1 {
            let u = match w {
                Witness::Const(u) => u.iter().map(|&v| I::point(v)).collect(),
                Witness::Policy(p) => p.bound(&cj),
            };
            let mut img = vec![I::ZERO; n];
            dynm.eval_box(&cj, &u, &mut img);
            img
        } else {
            step(dynm, w, &cj).0
        };
        for i in 0..n {
            let mut cf = cj[i];
            for k in 0..n {
                cf = cf + mj[i * n + k] * d[k];
            }
            y[i] = next[i].meet(cf);
        }
        if !visit(j, &y)? {
            break;
        }
    }
    Ok(())
}
