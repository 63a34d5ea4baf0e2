//! The prepared context of a certificate (built by `theorem.rs`, completed with the local box by
//! `local.rs`) and the enclosures several steps share: `ν(B)` around the centre box `B̂`, the
//! linear feedback, the closed loop `g(x) = f(x, u* + K(x − x*))` with its interval Jacobian, the
//! escalating ω bounds, the witness rules and the test `B ⊆ D`. Guarantees: every enclosure holds
//! for every point of its argument box and for every equilibrium `x̂` in `B̂` (`ν` uses
//! `E = B − B̂`), so claims proved with them hold for the unknown `x̂`.

use super::{box_subset, fmt_box, fmt_vec};
use crate::eval::{Dual, Dynamics, FixedUImage, MAXD};
use crate::interval::{rnd, I};
use crate::net::{H4Scratch, Net};
use crate::schema::Leaf;

/// Which condition a partition proves.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub(crate) enum Cond {
    C1,
    C2,
    C3,
    C4,
    C5,
}

impl Cond {
    pub(crate) fn name(self) -> &'static str {
        match self {
            Cond::C1 => "C1",
            Cond::C2 => "C2",
            Cond::C3 => "C3",
            Cond::C4 => "C4",
            Cond::C5 => "C5",
        }
    }
    pub(crate) fn key(self) -> &'static str {
        match self {
            Cond::C1 => "c1",
            Cond::C2 => "c2",
            Cond::C3 => "c3",
            Cond::C4 => "c4",
            Cond::C5 => "c5",
        }
    }
}

/// How a leaf was verified (for statistics).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub(crate) enum How {
    Excluded,
    Local,
    Level,
    Natural,
    MeanValue,
    Crown,
    Difference,
    InD,
    Reach,
    NotClaimed,
}

pub(crate) const HOWS: [How; 10] = [
    How::Excluded,
    How::Local,
    How::Level,
    How::Natural,
    How::MeanValue,
    How::Crown,
    How::Difference,
    How::InD,
    How::Reach,
    How::NotClaimed,
];

/// Leaf counts by [`How`].
pub(crate) type HowCounts = [u64; 10];

impl How {
    pub(crate) fn name(self) -> &'static str {
        match self {
            How::Excluded => "excluded",
            How::Local => "local",
            How::Level => "level",
            How::Natural => "natural",
            How::MeanValue => "mean_value",
            How::Crown => "crown",
            How::Difference => "difference",
            How::InD => "in_d",
            How::Reach => "reach",
            How::NotClaimed => "none",
        }
    }
    pub(crate) fn idx(self) -> usize {
        HOWS.iter().position(|h| *h == self).unwrap_or(0)
    }
}

/// Everything the later steps need, prepared once.
pub(crate) struct Ctx {
    pub n: usize,
    pub m: usize,
    pub dynm: Dynamics,
    /// The nominal equilibrium `x*`, `u*`.
    pub xs: Vec<f64>,
    pub us: Vec<f64>,
    /// P, n×n row-major, and as point intervals.
    pub p: Vec<f64>,
    pub pi: Vec<I>,
    /// An enclosure of the Cholesky factor of P (lower triangle, row-major).
    pub chol: Vec<I>,
    /// K, m×n row-major.
    pub k: Vec<f64>,
    /// The centre box `B̂` holding the equilibrium `x̂`; `exact` when it is `[x*, x*]`.
    pub centre: Vec<I>,
    pub exact: bool,
    pub dom: Vec<I>,
    pub ubox: Vec<I>,
    pub net: Net,
    pub c1: f64,
    pub c2: f64,
    /// C2's matrix argument covers `E_cm` (`matrix`; set by step 4b, `cm = c1` without one).
    pub cm: f64,
    pub matrix: bool,
    pub one_m_kappa: I,
    pub dnu: f64,
    pub w1: f64,
    pub w2: f64,
    pub dw: f64,
    /// C1's local box `L` (set by step 4; empty before).
    pub local: Vec<I>,
    /// The model's policy (SCHEMA.md "The policy"), when it has one.
    pub policy: Option<crate::policy::Policy>,
}

/// Per-thread scratch space.
pub(crate) struct Scratch {
    pub h4: H4Scratch,
    pub img: FixedUImage,
    /// Node stack of the C5 tree query, each node with its box.
    pub stack: Vec<(u32, [I; crate::eval::MAXD])>,
}

impl Scratch {
    pub(crate) fn new(ctx: &Ctx) -> Scratch {
        Scratch {
            h4: H4Scratch::new(&ctx.net),
            img: FixedUImage::new(ctx.n),
            stack: Vec::with_capacity(256),
        }
    }
}

impl Ctx {
    /// `ν(B)`, `E = B − B̂` (see [`nu_of_err`]).
    pub(crate) fn nu(&self, b: &[I]) -> I {
        let n = self.n;
        let mut e = [I::ZERO; MAXD];
        for i in 0..n {
            e[i] = b[i] - self.centre[i];
        }
        nu_of_err(&self.p, &e[..n])
    }

    /// Slope enclosure of ν over a box `Y`: `ν(y) − ν(y') = S·(y − y')` with `S ∈ 2P(Y − B̂)`.
    pub(crate) fn nu_slope(&self, y: &[I], out: &mut [I]) {
        let n = self.n;
        for i in 0..n {
            let mut s = I::ZERO;
            for j in 0..n {
                s = s + I::point(2.0 * self.p[i * n + j]) * (y[j] - self.centre[j]);
            }
            out[i] = s;
        }
    }

    /// `u* + K(B − x*)` (empty without inputs).
    pub(crate) fn u_lin(&self, b: &[I]) -> Vec<I> {
        (0..self.m)
            .map(|j| {
                let mut s = I::point(self.us[j]);
                for k in 0..self.n {
                    s = s + I::point(self.k[j * self.n + k]) * (b[k] - I::point(self.xs[k]));
                }
                s
            })
            .collect()
    }

    /// The closed loop over `B`: `value[i] ⊇ g_i(B)` (natural extension) and the interval Jacobian
    /// `jac = J_x + J_u·K` of `g` (row-major n×n; a slope enclosure of `g` over `B`), with `J_x`,
    /// `J_u` over `(B, u* + K(B − x*))`.
    pub(crate) fn closed_loop_jacobian(&self, b: &[I], value: &mut [I], jac: &mut [I]) {
        let (n, m) = (self.n, self.m);
        let nd = n + m;
        let ul = self.u_lin(b);
        let mut vars = [Dual::constant(I::ZERO); 2 * MAXD];
        for k in 0..n {
            vars[k] = Dual::var(b[k], k, nd);
        }
        for j in 0..m {
            vars[n + j] = Dual::var(ul[j], n + j, nd);
        }
        let mut out = [Dual::constant(I::ZERO); MAXD];
        self.dynm.eval_dual(&vars[..nd], &mut out[..n]);
        for i in 0..n {
            value[i] = out[i].v;
            for k in 0..n {
                let mut v = out[i].d[k];
                for j in 0..m {
                    v = v + out[i].d[n + j] * I::point(self.k[j * n + k]);
                }
                jac[i * n + k] = v;
            }
        }
    }

    /// The closed-loop image over `B` in `img`: `z ⊇ g(B)` (natural extension intersected with the
    /// mean-value form about the midpoint `c`), `fc ⊇ g(c)`, the slopes `jac`.
    pub(crate) fn closed_loop_image(&self, b: &[I], img: &mut FixedUImage) {
        let n = self.n;
        let mut value = [I::ZERO; MAXD];
        self.closed_loop_jacobian(b, &mut value[..n], &mut img.jac);
        let mut cb = [I::ZERO; MAXD];
        for k in 0..n {
            img.c[k] = b[k].mid();
            cb[k] = I::point(img.c[k]);
        }
        let uc = self.u_lin(&cb[..n]);
        self.dynm.eval_box(&cb[..n], &uc, &mut img.fc);
        for i in 0..n {
            let mut mv = img.fc[i];
            for k in 0..n {
                mv = mv + img.jac[i * n + k] * (b[k] - cb[k]);
            }
            img.z[i] = value[i].meet(mv);
        }
    }

    /// The witness of a leaf that needs one (`what` names it): none without inputs, else `u ∈ U`.
    /// The witness of a C5 `reach` (or C4 `proved`) leaf: the policy when the leaf says
    /// `w: "policy"` (then it carries no `u`, and the model must have a policy), else its `u`.
    pub(crate) fn c5_witness<'a>(
        &'a self,
        leaf: &'a Leaf,
        what: &str,
    ) -> Result<crate::policy::Witness<'a>, String> {
        match leaf.w {
            Some(crate::schema::WitnessKind::Policy) => {
                if leaf.u.is_some() {
                    return Err(format!(
                        "a {what} leaf with the policy as witness (`w`) must carry no `u`"
                    ));
                }
                match &self.policy {
                    Some(p) => Ok(crate::policy::Witness::Policy(p)),
                    None => Err(format!(
                        "a {what} leaf names the policy as witness, but the model has no policy"
                    )),
                }
            }
            None => Ok(crate::policy::Witness::Const(self.witness(leaf, what)?)),
        }
    }

    pub(crate) fn witness<'a>(&self, leaf: &'a Leaf, what: &str) -> Result<&'a [f64], String> {
        if self.m == 0 {
            if leaf.u.is_some() {
                return Err(format!(
                    "witness on a system without inputs: a {what} leaf must carry no `u`"
                ));
            }
            return Ok(&[]);
        }
        let Some(u) = &leaf.u else {
            return Err(format!("{what} leaf without a witness input `u`"));
        };
        if u.len() != self.m {
            return Err(format!(
                "witness u has {} entries, expected {}",
                u.len(),
                self.m
            ));
        }
        for (j, (v, b)) in u.iter().zip(&self.ubox).enumerate() {
            if !b.contains(*v) {
                return Err(format!(
                    "witness u = {} is outside U (u[{j}] = {v} ∉ [{}, {}])",
                    fmt_vec(u),
                    b.lo,
                    b.hi
                ));
            }
        }
        Ok(u)
    }

    /// `f(B, u) ⊆ X` for the image in `img`.
    pub(crate) fn image_in_domain(&self, img: &FixedUImage) -> Result<(), String> {
        if !box_subset(&img.z, &self.dom) {
            return Err(format!(
                "f(B, u) ⊆ {} is not provably inside X = {}",
                fmt_box(&img.z),
                fmt_box(&self.dom)
            ));
        }
        Ok(())
    }

    /// Escalating ω bounds over `b` until `ok` holds: IBP, CROWN, refined CROWN.
    pub(crate) fn omega_until(
        &self,
        b: &[I],
        sc: &mut Scratch,
        ok: impl Fn(I) -> bool,
    ) -> (bool, I) {
        let bd = &mut sc.h4.bb;
        let w = self.net.ibp(b, bd);
        if ok(w) {
            return (true, w);
        }
        let w = self.net.tighten_out(bd);
        if ok(w) {
            return (true, w);
        }
        let w = self.net.tighten_full(bd);
        (ok(w), w)
    }

    /// The end of `ω` over the leaf's box (after `omega_until` on it: the hidden bounds in the
    /// scratch are that box's, refined) given by the leaf's slopes `al` (`lower`) or `au`;
    /// `None` when the leaf has none; an error when they do not fit the network.
    pub(crate) fn omega_end_alpha(
        &self,
        sc: &mut Scratch,
        leaf: Option<&crate::schema::Leaf>,
        lower: bool,
    ) -> Result<Option<f64>, String> {
        let Some(leaf) = leaf else {
            return Ok(None);
        };
        let (hex, name) = if lower {
            (&leaf.al, "al")
        } else {
            (&leaf.au, "au")
        };
        let Some(hex) = hex else {
            return Ok(None);
        };
        let alpha = self
            .net
            .parse_alphas(hex)
            .map_err(|e| format!("`{name}`: {e}"))?;
        Ok(Some(self.net.end_with_alphas(&mut sc.h4.bb, lower, &alpha)))
    }

    /// `B ⊆ D = {ω ≤ ω2} ∪ E_c2`: `ν_hi(B) ≤ c2` or `ω_hi(B) ≤ ω2`; `Err((ν_hi, ω_hi))` if neither
    /// is proved.
    pub(crate) fn in_d(&self, b: &[I], sc: &mut Scratch) -> Result<(), (f64, f64)> {
        let nu = self.nu(b);
        if nu.hi <= self.c2 {
            return Ok(());
        }
        let w2 = self.w2;
        let (ok, w) = self.omega_until(b, sc, |w| w.hi <= w2);
        if ok {
            Ok(())
        } else {
            Err((nu.hi, w.hi))
        }
    }
}

/// `eᵀPe` over the error box `E` (`P` n×n row-major, positive definite: the theorem's interval
/// Cholesky ran before any leaf is read): the natural form `Σ P_ii sqr(E_i) + Σ_{i<j}
/// (2P_ij)(E_i E_j)` met with the centred form `mᵀPm + (2Pm)·D + [0, Σ|P_ij||D_i||D_j|]`
/// (`m` = mid `E`, `D = E − m`; `dᵀPd ≥ 0`).
pub(crate) fn nu_of_err(p: &[f64], e: &[I]) -> I {
    let n = e.len();
    let nat = nu_natural(p, e);
    let mut m = [I::ZERO; MAXD];
    let mut d = [I::ZERO; MAXD];
    for i in 0..n {
        let mi = e[i].mid();
        if !mi.is_finite() {
            return nat;
        }
        m[i] = I::point(mi);
        d[i] = e[i] - mi;
    }
    let mut s = nu_natural(p, &m[..n]);
    let mut q = 0.0;
    for i in 0..n {
        let mut g = I::ZERO;
        for j in 0..n {
            g = g + I::point(2.0 * p[i * n + j]) * m[j];
            q = rnd::add_up(
                q,
                rnd::mul_up(p[i * n + j].abs(), rnd::mul_up(d[i].mag(), d[j].mag())),
            );
        }
        s = s + g * d[i];
    }
    nat.meet(s + I::new(0.0, q))
}

fn nu_natural(p: &[f64], e: &[I]) -> I {
    let n = e.len();
    let mut s = I::ZERO;
    for i in 0..n {
        s = s + I::point(p[i * n + i]) * e[i].sqr();
        for j in i + 1..n {
            s = s + I::point(2.0 * p[i * n + j]) * (e[i] * e[j]);
        }
    }
    s
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Sampling soundness of the checker's own `ν` enclosure (it is re-implemented here on
    /// purpose): random positive definite `P` (condition up to about 1e4), boxes from 1e-9 to 2
    /// wide; each sampled value, enclosed by the natural form at the point, meets the box's
    /// enclosure, which never exceeds the natural form and is tighter on most boxes.
    #[test]
    fn nu_enclosure_contains_sampled_values() {
        let mut state = 0x9e3779b97f4a7c15u64;
        let mut rnd01 = move || {
            state ^= state << 13;
            state ^= state >> 7;
            state ^= state << 17;
            (state >> 11) as f64 / (1u64 << 53) as f64
        };
        let (mut checked, mut tighter, mut boxes) = (0usize, 0usize, 0usize);
        for _ in 0..300 {
            let n = 1 + (rnd01() * 5.0) as usize % 5;
            let a: Vec<f64> = (0..n * n)
                .map(|k| 10f64.powf(-((k / n) as f64) * 0.5) * (6.0 * rnd01() - 3.0))
                .collect();
            let mut p = vec![0.0; n * n];
            for i in 0..n {
                for j in 0..n {
                    p[i * n + j] = (0..n).map(|k| a[k * n + i] * a[k * n + j]).sum::<f64>();
                }
                p[i * n + i] += 1e-3;
            }
            for i in 0..n {
                for j in 0..i {
                    p[i * n + j] = p[j * n + i];
                }
            }
            for _ in 0..4 {
                let w = 10f64.powf(-9.0 + 9.3 * rnd01());
                let e: Vec<I> = (0..n)
                    .map(|_| {
                        let lo = 4.0 * rnd01() - 2.0;
                        I::new(lo, lo + w * (0.1 + 0.9 * rnd01()))
                    })
                    .collect();
                let enc = nu_of_err(&p, &e);
                let nat = nu_natural(&p, &e);
                assert!(enc.lo >= nat.lo && enc.hi <= nat.hi, "{enc:?} vs {nat:?}");
                boxes += 1;
                if enc.hi < nat.hi {
                    tighter += 1;
                }
                for _ in 0..50 {
                    let x: Vec<I> = e
                        .iter()
                        .map(|b| I::point((b.lo + (b.hi - b.lo) * rnd01()).min(b.hi)))
                        .collect();
                    let v = nu_natural(&p, &x);
                    assert!(v.hi >= enc.lo && v.lo <= enc.hi, "{v:?} outside {enc:?}");
                    checked += 1;
                }
            }
        }
        assert_eq!(checked, 60_000);
        assert!(tighter * 2 > boxes, "tighter on {tighter} of {boxes} boxes");
    }
}
