//! Conditions C1 and C2 of the theorem (DESIGN.md), the ν-side of the certificate: the local
//! box of C1 (the LMI margin `β` test of SCHEMA.md), the C1 and C2 branch-and-bound conditions,
//! the caps and hints of their levels, and the paper's non-formal grid `c2`. Guarantee: a leaf
//! judged `proved`, `excluded` or `local` satisfies exactly the SCHEMA.md rule of its kind,
//! evaluated in outward-rounded interval arithmetic with the slack of `slack.rs` (so that a
//! checker rounding slightly differently still accepts it); samples only choose witnesses and
//! split dimensions or make the search give up early ("unknown"), they never prove anything.

use super::levels::{level_search, Attempt};
use super::slack;
use crate::bnb::{self, Budget, Condition, Method, Outcome, Verdict};
use crate::grid;
use crate::interval::{round, Interval};
use crate::linalg::{self, scale, IMat};
use crate::quadratic::{LinearFeedback, Quadratic};
use crate::schema::LocalMethod;
use crate::settings::BaselineSettings;
use crate::system::System;
use rayon::prelude::*;

/// Shared data of the C1/C2 proofs: the system, `ν` and the linear feedback.
pub struct Quad<'a> {
    pub sys: &'a System,
    pub nu: Quadratic,
    pub fb: LinearFeedback,
}

fn pt(x: &[f64]) -> Vec<Interval> {
    x.iter().map(|&v| Interval::point(v)).collect()
}

/// Midpoint by the bisection rule (plain f64, inside the box).
fn centre(b: &[Interval]) -> Vec<f64> {
    b.iter()
        .map(|x| (0.5 * (x.lo + x.hi)).clamp(x.lo, x.hi))
        .collect()
}

impl<'a> Quad<'a> {
    /// `ν` centred at the equilibrium `x*` of `sys`, feedback `u* + K(x − x*)`.
    pub fn new(sys: &'a System, p: &[Vec<f64>], k: &[Vec<f64>]) -> Quad<'a> {
        Quad {
            sys,
            nu: Quadratic::at_point(p, &sys.x_eq),
            fb: LinearFeedback::new(k, &sys.x_eq, &sys.u_eq),
        }
    }

    /// `ν` centred anywhere in the box `centre` (a Krawczyk box of the equilibrium), feedback
    /// `u* + K(x − x*)` with the nominal `x*`, `u*`.
    pub fn with_centre(
        sys: &'a System,
        p: &[Vec<f64>],
        k: &[Vec<f64>],
        centre: Vec<crate::interval::Interval>,
    ) -> Quad<'a> {
        Quad {
            sys,
            nu: Quadratic::new(p, centre),
            fb: LinearFeedback::new(k, &sys.x_eq, &sys.u_eq),
        }
    }

    pub fn n(&self) -> usize {
        self.sys.n
    }

    /// `E = B − x̂`.
    pub fn err(&self, b: &[Interval]) -> Vec<Interval> {
        self.nu.err(b)
    }

    /// `u* + K(B − x*)` in intervals.
    pub fn u_lin(&self, b: &[Interval]) -> Vec<Interval> {
        self.fb.bound(b)
    }

    /// `u* + K(x − x*)` in f64.
    pub fn u_lin_f64(&self, x: &[f64]) -> Vec<f64> {
        self.fb.eval(x)
    }

    pub fn nu(&self, x: &[f64]) -> f64 {
        self.nu.eval(x)
    }

    pub fn nu_i(&self, b: &[Interval]) -> Interval {
        self.nu.bound(b)
    }

    /// `2P·v` for an interval vector.
    fn two_p(&self, v: &[Interval]) -> Vec<Interval> {
        self.nu.two_p(v)
    }

    /// Closed-loop interval Jacobian `J_x + J_u·K` over `(B, u*+K(B−x*))`, and `f` over it.
    fn closed_loop_jac(&self, b: &[Interval]) -> (Vec<Interval>, IMat) {
        let n = self.n();
        let m = self.sys.m;
        let ub = self.u_lin(b);
        let (fx, jx, ju) = self.sys.jacobian_interval(b, &ub);
        let mut mm = vec![vec![Interval::ZERO; n]; n];
        for i in 0..n {
            for j in 0..n {
                let mut s = jx[i * n + j];
                for l in 0..m {
                    s = s + scale(self.fb.k[l][j], ju[i * m + l]);
                }
                mm[i][j] = s;
            }
        }
        (fx, mm)
    }

    /// `h1(x) = ν(f(x, u*+K(x−x*))) − (1−κ)ν(x)` enclosed over `B` (natural extension) and
    /// the gradient enclosure over `B`; `None` values mean "unbounded".
    fn h1_natural(&self, b: &[Interval], one_m_kappa: Interval) -> Interval {
        let ub = self.u_lin(b);
        let mut f = vec![Interval::ZERO; self.n()];
        self.sys.step_interval(b, &ub, &mut f);
        self.nu_i(&f) - one_m_kappa * self.nu_i(b)
    }

    /// Upper bounds on `sup h1(B)` by the natural extension and the mean-value form, plus the
    /// gradient enclosure (for choosing a split dimension).
    pub fn h1_sup(&self, b: &[Interval], kappa: f64) -> (f64, f64, Vec<Interval>) {
        let omk = Interval::ONE - kappa;
        let nat = self.h1_natural(b, omk);
        let c = centre(b);
        let hc = self.h1_natural(&pt(&c), omk);
        let (fx, mm) = self.closed_loop_jac(b);
        let e = self.err(b);
        let gf = self.two_p(&self.err(&fx));
        let ge = self.two_p(&e);
        let n = self.n();
        let mut grad = vec![Interval::ZERO; n];
        for (j, g) in grad.iter_mut().enumerate() {
            let mut s = Interval::ZERO;
            for i in 0..n {
                s = s + mm[i][j] * gf[i];
            }
            *g = s - omk * ge[j];
        }
        let mut mv = hc;
        for j in 0..n {
            mv = mv + grad[j] * (b[j] - c[j]);
        }
        (nat.hi, mv.hi, grad)
    }

    /// `h2(x) = ν(f(x,u)) − ν(x)` over `B` for a constant `u`: `(f(B,u), sup natural, sup
    /// mean-value, gradient)`.
    pub fn h2_sup(&self, b: &[Interval], u: &[f64]) -> (Vec<Interval>, f64, f64, Vec<Interval>) {
        let n = self.n();
        let ui = pt(u);
        let (fx, jx, _) = self.sys.jacobian_interval(b, &ui);
        let nat = self.nu_i(&fx) - self.nu_i(b);
        let c = pt(&centre(b));
        let mut fc = vec![Interval::ZERO; n];
        self.sys.step_interval(&c, &ui, &mut fc);
        let hc = self.nu_i(&fc) - self.nu_i(&c);
        let gf = self.two_p(&self.err(&fx));
        let ge = self.two_p(&self.err(b));
        let mut grad = vec![Interval::ZERO; n];
        for (j, g) in grad.iter_mut().enumerate() {
            let mut s = Interval::ZERO;
            for i in 0..n {
                s = s + jx[i * n + j] * gf[i];
            }
            *g = s - ge[j];
        }
        let mut mv = hc;
        for j in 0..n {
            mv = mv + grad[j] * (b[j] - c[j].lo);
        }
        (fx, nat.hi, mv.hi, grad)
    }

    /// The local box `L = x* + [−r, r]` (outward).
    pub fn local_box(&self, r: &[f64]) -> Vec<Interval> {
        self.sys
            .x_eq
            .iter()
            .zip(r)
            .map(|(&x, &ri)| Interval::point(x) + Interval::new(-ri, ri))
            .collect()
    }

    /// Whether the SCHEMA.md local argument holds on `L = x* + [−r, r]` (see `local_method`).
    pub fn local_ok(&self, r: &[f64], kappa: f64) -> bool {
        self.local_method(r, kappa).is_some()
    }

    /// The SCHEMA.md local argument on `L = x* + [−r, r]`: `L ⊆ X`, the centre box inside `L`,
    /// and `MᵀPM ⪯ (1−κ)P` for every `M` in the interval closed-loop Jacobian 𝐌 over `L`, by the
    /// margin form (`(1−κ)P − A_cᵀPA_c − βI` passes interval Cholesky) or, when that fails, the
    /// vertex form (`(1−κ)P − A_vᵀPA_v` at every vertex of 𝐌). Both keep a slack so that the
    /// checker's own rounding also passes. Returns the form that holds.
    pub fn local_method(&self, r: &[f64], kappa: f64) -> Option<LocalMethod> {
        if r.iter().any(|&v| !(v > 0.0) || !v.is_finite()) {
            return None;
        }
        let l = self.local_box(r);
        if !l.iter().zip(&self.sys.domain).all(|(a, d)| a.subset_of(d)) {
            return None;
        }
        if !self.nu.centre.iter().zip(&l).all(|(c, a)| c.subset_of(a)) {
            return None;
        }
        let (_, mm) = self.closed_loop_jac(&l);
        if !mm.iter().flatten().all(|v| v.is_finite()) {
            return None;
        }
        let pi = linalg::to_imat(&self.nu.p);
        if margin_form(&pi, &mm, kappa) {
            return Some(LocalMethod::Margin);
        }
        if vertex_form(&pi, &mm, kappa) {
            return Some(LocalMethod::Vertices);
        }
        scaled_form(&pi, &mm, kappa).then_some(LocalMethod::Scaled)
    }
}

/// The most vertices the vertex form enumerates (the checker's limit).
pub const MAX_VERTEX_ENTRIES: usize = 12;

/// `(1−κ)P − AᵀPA − σI` passes interval Cholesky, `A` an interval matrix.
fn contracts(pi: &IMat, a: &IMat, kappa: f64, sigma: f64) -> bool {
    let n = pi.len();
    let pa = linalg::imat_mul(pi, a);
    let apa = linalg::imat_mul(&linalg::imat_transpose(a), &pa);
    let omk = Interval::ONE - kappa;
    let mut s = vec![vec![Interval::ZERO; n]; n];
    for i in 0..n {
        for j in 0..n {
            s[i][j] = omk * pi[i][j] - apa[i][j];
            if i == j {
                s[i][j] = s[i][j] - sigma;
            }
        }
    }
    linalg::interval_cholesky(&s).is_some()
}

/// The margin form of SCHEMA.md: `A_c = mid(𝐌)`, `δ ≥ ‖rad(𝐌)‖_F`,
/// `β = 2‖P·A_c‖_F·δ + ‖P‖_F·δ²` (inflated by the slack).
pub(crate) fn margin_form(pi: &IMat, mm: &IMat, kappa: f64) -> bool {
    let ac: Vec<Vec<f64>> = mm
        .iter()
        .map(|r| r.iter().map(|v| v.mid()).collect())
        .collect();
    let rad: IMat = mm
        .iter()
        .map(|r| r.iter().map(|v| Interval::point(v.rad())).collect())
        .collect();
    if !ac.iter().flatten().all(|v| v.is_finite()) {
        return false;
    }
    let delta = linalg::frobenius_up(&rad);
    let aci = linalg::to_imat(&ac);
    let pac = linalg::imat_mul(pi, &aci);
    let beta = round::add_up(
        round::mul_up(round::mul_up(2.0, linalg::frobenius_up(&pac)), delta),
        round::mul_up(linalg::frobenius_up(pi), round::mul_up(delta, delta)),
    );
    let beta = round::mul_up(beta, 1.0 + slack::NU) + 1e-300;
    contracts(pi, &aci, kappa, beta)
}

/// The scaled margin form of SCHEMA.md: the margin of `rad(𝐌)` measured where `ν = |z|²`
/// (`z = Lᵀe`, `P = LLᵀ`): `R̃ = |Lᵀ|·rad(𝐌)·|L⁻ᵀ|`, `δ̃ ≥ ‖R̃‖_F`, `β = 2δ̃ + δ̃²` (inflated by
/// the slack), `(1 − κ − β)P − A_cᵀPA_c ≻ 0`. Unlike the margin form it does not depend on the
/// states' units, which matters for an ill-conditioned `P` (positions and velocities of
/// different scales in 6-D).
pub(crate) fn scaled_form(pi: &IMat, mm: &IMat, kappa: f64) -> bool {
    let n = pi.len();
    let Some(l) = linalg::interval_cholesky(pi) else {
        return false;
    };
    let ac: Vec<Vec<f64>> = mm
        .iter()
        .map(|r| r.iter().map(|v| v.mid()).collect())
        .collect();
    if !ac.iter().flatten().all(|v| v.is_finite()) {
        return false;
    }
    let linv = linalg::inv_lower_mag(&l);
    let mut t = vec![vec![0.0; n]; n];
    for i in 0..n {
        for j in 0..n {
            let mut s = 0.0;
            for k in 0..n {
                let r = round::up((mm[k][j].hi - ac[k][j]).max(ac[k][j] - mm[k][j].lo));
                s = round::add_up(s, round::mul_up(l[k][i].mag(), r));
            }
            t[i][j] = s;
        }
    }
    let mut d2 = 0.0;
    for ti in &t {
        for lj in &linv {
            let mut s = 0.0;
            for (a, b) in ti.iter().zip(lj) {
                s = round::add_up(s, round::mul_up(*a, *b));
            }
            d2 = round::add_up(d2, round::mul_up(s, s));
        }
    }
    let delta = round::sqrt_up(d2);
    let beta = round::add_up(round::mul_up(2.0, delta), round::mul_up(delta, delta));
    let beta = round::mul_up(beta, 1.0 + slack::NU) + 1e-300;
    if !(beta < 1.0) {
        return false;
    }
    let aci = linalg::to_imat(&ac);
    let pa = linalg::imat_mul(pi, &aci);
    let apa = linalg::imat_mul(&linalg::imat_transpose(&aci), &pa);
    let f = Interval::ONE - kappa - beta;
    let sigma = slack::NU * linalg::frobenius_up(pi) + 1e-300;
    let mut sm = vec![vec![Interval::ZERO; n]; n];
    for i in 0..n {
        for j in 0..n {
            sm[i][j] = f * pi[i][j] - apa[i][j];
            if i == j {
                sm[i][j] = sm[i][j] - sigma;
            }
        }
    }
    linalg::interval_cholesky(&sm).is_some()
}

/// The vertex form: every vertex `A_v` of 𝐌 (entries of nonzero width at either end) has
/// `(1−κ)P − A_vᵀPA_v ≻ 0` with a relative slack; `false` beyond `MAX_VERTEX_ENTRIES`.
pub(crate) fn vertex_form(pi: &IMat, mm: &IMat, kappa: f64) -> bool {
    let n = pi.len();
    let varying: Vec<(usize, usize)> = (0..n)
        .flat_map(|i| (0..n).map(move |j| (i, j)))
        .filter(|&(i, j)| mm[i][j].lo < mm[i][j].hi)
        .collect();
    if varying.len() > MAX_VERTEX_ENTRIES {
        return false;
    }
    let sigma = slack::NU * linalg::frobenius_up(pi) + 1e-300;
    let mut a: IMat = mm
        .iter()
        .map(|r| r.iter().map(|v| Interval::point(v.lo)).collect())
        .collect();
    for mask in 0..(1usize << varying.len()) {
        for (b, &(i, j)) in varying.iter().enumerate() {
            let v = mm[i][j];
            a[i][j] = Interval::point(if mask >> b & 1 == 1 { v.hi } else { v.lo });
        }
        if !contracts(pi, &a, kappa, sigma) {
            return false;
        }
    }
    true
}

/// Condition C1 at level `c1` (SCHEMA.md leaf rules).
pub struct C1Cond<'a> {
    pub q: &'a Quad<'a>,
    pub c1: f64,
    pub kappa: f64,
    /// `L` shrunk by a relative hair, for the `B ⊆ L` test.
    pub local_inner: Vec<Interval>,
}

impl<'a> C1Cond<'a> {
    pub fn new(q: &'a Quad<'a>, c1: f64, kappa: f64, r: &[f64]) -> Self {
        let local_inner = q
            .sys
            .x_eq
            .iter()
            .zip(r)
            .map(|(&x, &ri)| {
                let s = ri * (1.0 - slack::LOCAL_INNER);
                Interval::new(x - s, x + s)
            })
            .collect();
        C1Cond {
            q,
            c1,
            kappa,
            local_inner,
        }
    }
}

fn split_by_grad(b: &[Interval], grad: &[Interval]) -> Option<usize> {
    let mut best: Option<(usize, f64)> = None;
    for (j, (x, g)) in b.iter().zip(grad).enumerate() {
        if bnb::split_point(x.lo, x.hi).is_none() {
            continue;
        }
        let s = g.mag() * (x.hi - x.lo);
        let s = if s.is_finite() { s } else { f64::MAX };
        if best.is_none_or(|(_, bs)| s > bs) {
            best = Some((j, s));
        }
    }
    best.map(|(j, _)| j)
}

impl Condition for C1Cond<'_> {
    type Witness = Vec<f64>;
    fn assess(&self, b: &[Interval], _depth: usize) -> Verdict<Vec<f64>> {
        let q = self.q;
        let nu = q.nu_i(b);
        if nu.lo > self.c1 * (1.0 + slack::NU) {
            return Verdict::Excluded;
        }
        if b.iter().zip(&self.local_inner).all(|(a, l)| a.subset_of(l)) {
            return Verdict::Local;
        }
        // Inputs are in U on all of E_c1 by the ellipsoidal bound (checked with the level), so
        // a leaf only needs the contraction.
        let c = centre(b);
        let (nat, mv, grad) = q.h1_sup(b, self.kappa);
        let target = -slack::NU * self.c1;
        if mv <= target || nat <= target {
            let method = if mv <= nat {
                Method::MeanValue
            } else {
                Method::Ibp
            };
            return Verdict::Proved {
                witness: None,
                method,
                slopes: None,
            };
        }
        // Proved violation at the centre (all in intervals at the point).
        let cp = pt(&c);
        if q.nu_i(&cp).hi <= self.c1 {
            let h = q.h1_natural(&cp, Interval::ONE - self.kappa);
            if h.lo > 0.0 {
                return Verdict::Refuted {
                    point: c,
                    why: "nu(f(x, u*+Ke)) > (1-kappa) nu(x) at this point".into(),
                };
            }
        }
        Verdict::Split(split_by_grad(b, &grad))
    }
    fn witness_to_json(&self, w: &Vec<f64>) -> Vec<f64> {
        w.clone()
    }
}

/// Condition C2 on the annulus `c1 ≤ ν ≤ c2` (SCHEMA.md leaf rules).
pub struct C2Cond<'a> {
    pub q: &'a Quad<'a>,
    pub c1: f64,
    /// Boxes inside `E_cm` are covered by C2's matrix argument (`cm = c1` without one).
    pub cm: f64,
    pub c2: f64,
    pub delta_nu: f64,
    /// Candidate constant inputs (corners, grid of U, u*), tried after the clipped feedback.
    pub candidates: Vec<Vec<f64>>,
    /// Dense grid of U used only to decide to give up early at a box centre.
    pub dense: Vec<Vec<f64>>,
}

impl<'a> C2Cond<'a> {
    pub fn new(
        q: &'a Quad<'a>,
        c1: f64,
        cm: f64,
        c2: f64,
        delta_nu: f64,
        witness_grid: usize,
        dense_grid: usize,
    ) -> Self {
        let mut candidates = grid::input_grid(&q.sys.input_box, witness_grid);
        candidates.push(q.sys.u_eq.clone());
        let dense = grid::input_grid(&q.sys.input_box, dense_grid);
        C2Cond {
            q,
            c1,
            cm,
            c2,
            delta_nu,
            candidates,
            dense,
        }
    }

    /// Sample points of a box: centre and corners (centre and face centres for n > 4).
    fn samples(b: &[Interval]) -> Vec<Vec<f64>> {
        let n = b.len();
        let c = centre(b);
        let mut s = vec![c.clone()];
        if n <= 4 {
            for mask in 0..(1usize << n) {
                s.push(
                    (0..n)
                        .map(|j| if mask >> j & 1 == 1 { b[j].hi } else { b[j].lo })
                        .collect(),
                );
            }
        } else {
            for j in 0..n {
                let mut a = c.clone();
                a[j] = b[j].lo;
                s.push(a.clone());
                a[j] = b[j].hi;
                s.push(a);
            }
        }
        s
    }

    /// Worst sampled `ν(f(x,u)) − ν(x)` (infinite if `f(x,u) ∉ X`).
    fn score(&self, xs: &[Vec<f64>], u: &[f64], fx: &mut [f64]) -> f64 {
        let mut worst = f64::NEG_INFINITY;
        for x in xs {
            self.q.sys.step(x, u, fx);
            if !self.q.sys.in_domain(fx) {
                return f64::INFINITY;
            }
            let d = self.q.nu(fx) - self.q.nu(x);
            if !d.is_finite() {
                return f64::INFINITY;
            }
            worst = worst.max(d);
        }
        worst
    }

    fn clipped_feedback(&self, x: &[f64]) -> Vec<f64> {
        self.q
            .u_lin_f64(x)
            .iter()
            .zip(&self.q.sys.input_box)
            .map(|(v, u)| v.clamp(u.lo, u.hi))
            .collect()
    }
}

impl Condition for C2Cond<'_> {
    type Witness = Vec<f64>;
    fn assess(&self, b: &[Interval], _depth: usize) -> Verdict<Vec<f64>> {
        let q = self.q;
        // c2 = cm: C2 is vacuous beyond the matrix argument (which covers E_cm; without one
        // cm = c1 and the level set ν = c1 lies in E_c1, proved by C1), the fallback of the
        // level search when larger levels outgrow their budget.
        if self.c2 == self.cm {
            return Verdict::Excluded;
        }
        let nu = q.nu_i(b);
        if nu.lo > self.c2 * (1.0 + slack::NU) || nu.hi < self.cm * (1.0 - slack::NU) {
            return Verdict::Excluded;
        }
        let xs = Self::samples(b);
        let mut fx = vec![0.0; q.n()];
        // Witness: rank the clipped feedback and the candidates by the decrease at the centre,
        // then take the best worst case over all samples among the top few.
        let fb = self.clipped_feedback(&xs[0]);
        let mut ranked: Vec<(f64, usize)> = std::iter::once(&fb)
            .chain(&self.candidates)
            .enumerate()
            .map(|(i, u)| (self.score(&xs[..1], u, &mut fx), i))
            .collect();
        ranked.sort_by(|a, b| a.0.total_cmp(&b.0).then(a.1.cmp(&b.1)));
        let pick = |i: usize| if i == 0 { &fb } else { &self.candidates[i - 1] };
        let mut best_u = pick(ranked[0].1).clone();
        let mut best = f64::INFINITY;
        for &(_, i) in ranked.iter().take(3) {
            let s = self.score(&xs, pick(i), &mut fx);
            if s < best {
                best = s;
                best_u = pick(i).clone();
            }
        }
        let target = -self.delta_nu - slack::NU * self.c2.max(self.delta_nu);
        let mut grad_for_split = None;
        if best.is_finite() {
            let (f, nat, mv, grad) = q.h2_sup(b, &best_u);
            let in_x = f.iter().zip(&q.sys.domain).all(|(a, d)| a.subset_of(d));
            if in_x && (mv <= target || nat <= target) {
                let method = if mv <= nat {
                    Method::MeanValue
                } else {
                    Method::Ibp
                };
                return Verdict::Proved {
                    witness: Some(best_u),
                    method,
                    slopes: None,
                };
            }
            grad_for_split = Some(grad);
        }
        // Give up early (a hint, not a claim) when no input of the dense grid achieves the
        // decrease at the centre while the centre lies in the annulus.
        let c = &xs[0];
        let nc = q.nu(c);
        let centre_fails = !(self.score(&xs[..1], &best_u, &mut fx) <= -self.delta_nu);
        if centre_fails && nc >= self.c1 && nc <= self.c2 {
            let single = [c.clone()];
            let ok = self
                .dense
                .iter()
                .chain(std::iter::once(&self.clipped_feedback(c)))
                .any(|u| self.score(&single, u, &mut fx) <= -self.delta_nu);
            if !ok {
                return Verdict::Unknown(
                    "no input of the U-grid decreases nu by delta_nu at the box centre (sampled)"
                        .into(),
                );
            }
        }
        match grad_for_split {
            Some(g) => Verdict::Split(split_by_grad(b, &g)),
            None => Verdict::Split(None),
        }
    }
    fn witness_to_json(&self, w: &Vec<f64>) -> Vec<f64> {
        w.clone()
    }
}

/// Largest `c` (f64 hint) with `bbox(E_c) ⊆ X`, slightly reduced; 0 if `P` is not SPD.
pub fn c_domain_cap(q: &Quad) -> f64 {
    let Some(d) = linalg::pinv_diag_up(&q.nu.p) else {
        return 0.0;
    };
    let mut c = f64::INFINITY;
    for ((x, dom), dii) in q.sys.x_eq.iter().zip(&q.sys.domain).zip(&d) {
        let r = (x - dom.lo).min(dom.hi - x);
        c = c.min(r * r / dii);
    }
    let mut c = c * (1.0 - 1e-6);
    // Make sure the padded sound box really fits (shrink a little until it does).
    for _ in 0..60 {
        if region_in_domain(q, c).is_some() {
            return c;
        }
        c *= 1.0 - 1e-6;
    }
    0.0
}

/// The C1/C2 region for level `c`: padded sound `bbox(E_c)`, if it lies inside `X`.
pub fn region_in_domain(q: &Quad, c: f64) -> Option<Vec<Interval>> {
    let r = q.nu.bbox(c, slack::REGION_PAD)?;
    r.iter()
        .zip(&q.sys.domain)
        .all(|(a, d)| a.subset_of(d))
        .then_some(r)
}

/// The ellipsoidal input bound of SCHEMA.md at level `c`: for every input `i`,
/// `[a_i − ρ_i, b_i + ρ_i] ⊆ U_i` with `[a_i, b_i] ⊇ u*_i + K_i(B̂ − x*)` and
/// `ρ_i ≥ sqrt(c·K_iP⁻¹K_iᵀ)`, so `u* + K(x − x*) ∈ U` on all of `E_c` (Cauchy–Schwarz).
pub fn input_bound_ok(q: &Quad, c: f64) -> bool {
    let centre_u = q.fb.bound(&q.nu.centre);
    q.fb.k
        .iter()
        .zip(&centre_u)
        .zip(&q.sys.input_box)
        .all(|((row, ab), ub)| {
            let Some(qi) = linalg::inv_quad_form_up(&q.nu.p, row) else {
                return false;
            };
            // The certifier's slack: ρ is taken a little larger than the checker's.
            let rho = round::mul_up(round::sqrt_up(round::mul_up(c, qi)), 1.0 + slack::NU);
            round::sub_down(ab.lo, rho) >= ub.lo && round::add_up(ab.hi, rho) <= ub.hi
        })
}

/// The largest level `c` (up to a relative hair) with `input_bound_ok`, `+∞` without inputs.
pub fn c_input_cap(q: &Quad) -> f64 {
    let centre_u = q.fb.bound(&q.nu.centre);
    let mut c = f64::INFINITY;
    for ((row, ab), ub) in q.fb.k.iter().zip(&centre_u).zip(&q.sys.input_box) {
        let Some(qi) = linalg::inv_quad_form_up(&q.nu.p, row) else {
            return 0.0;
        };
        let room = round::sub_down(ab.lo, ub.lo).min(round::sub_down(ub.hi, ab.hi));
        if !(room > 0.0) {
            return 0.0;
        }
        if qi > 0.0 {
            c = c.min(round::div_down(round::mul_down(room, room), qi));
        }
    }
    if c.is_infinite() {
        return c;
    }
    let mut c = c * (1.0 - 1e-6);
    for _ in 0..60 {
        if input_bound_ok(q, c) {
            return c;
        }
        c *= 1.0 - 1e-6;
    }
    0.0
}

/// The largest level `c` (up to a relative hair) whose padded region `bbox(E_c)` lies inside the
/// local box `x* + [−r, r]` shrunk as in `C1Cond`, so that C1 is one `local` leaf; 0 if none.
pub fn local_level(q: &Quad, r: &[f64]) -> f64 {
    let Some(d) = linalg::pinv_diag_up(&q.nu.p) else {
        return 0.0;
    };
    let mut c = f64::INFINITY;
    for ((ri, dii), (x, cb)) in r.iter().zip(&d).zip(q.sys.x_eq.iter().zip(&q.nu.centre)) {
        // Room between the centre box and the shrunk local box, in this dimension.
        let inner = ri * (1.0 - slack::LOCAL_INNER);
        let room = (x + inner - cb.hi).min(cb.lo - (x - inner));
        if !(room > 0.0) {
            return 0.0;
        }
        c = c.min(room * room / dii);
    }
    let inner = C1Cond::new(q, 0.0, 0.0, r).local_inner;
    let mut c = c * (1.0 - 1e-6);
    for _ in 0..60 {
        let fits =
            q.nu.bbox(c, slack::REGION_PAD)
                .is_some_and(|b| b.iter().zip(&inner).all(|(a, l)| a.subset_of(l)));
        if fits {
            return c;
        }
        c *= 1.0 - 1e-6;
    }
    0.0
}

/// The local box of C1: `r_i = sqrt(c_L·(P⁻¹)_ii)` for the largest `c_L` (bisection in log
/// scale, 40 steps) that passes `local_ok`. Returns `(r, c_L)` or `None`.
pub fn local_radius(q: &Quad, kappa: f64, c_hi: f64) -> Option<(Vec<f64>, f64)> {
    let d = linalg::pinv_diag_up(&q.nu.p)?;
    let r_of = |c: f64| -> Vec<f64> { d.iter().map(|v| (c * v).sqrt()).collect() };
    if !(c_hi > 0.0) {
        return None;
    }
    if q.local_ok(&r_of(c_hi), kappa) {
        return Some((r_of(c_hi), c_hi));
    }
    // Find some passing level by shrinking.
    let mut lo = c_hi;
    let mut found = false;
    for _ in 0..60 {
        lo *= 0.25;
        if q.local_ok(&r_of(lo), kappa) {
            found = true;
            break;
        }
    }
    if !found {
        return None;
    }
    let mut hi = (lo * 4.0).min(c_hi);
    for _ in 0..40 {
        let mid = (lo * hi).sqrt();
        if q.local_ok(&r_of(mid), kappa) {
            lo = mid;
        } else {
            hi = mid;
        }
        if hi / lo < 1.0 + 1e-4 {
            break;
        }
    }
    Some((r_of(lo), lo))
}

/// Grow the local box one dimension at a time (greedy, round-robin, at most doubling a
/// radius per round): the Jacobian variation that limits `L` usually depends on a few states
/// only, so the box can stretch along the others until inputs or `X` stop it.
pub fn grow_local_box(q: &Quad, kappa: f64, r: &mut [f64]) {
    for _round in 0..8 {
        let mut grew = false;
        for j in 0..r.len() {
            let base = r[j];
            let ok = |s: f64, r: &mut [f64]| {
                r[j] = base * s;
                let v = q.local_ok(r, kappa);
                r[j] = base;
                v
            };
            if !ok(1.0 + 1e-3, r) {
                continue;
            }
            let (mut lo, mut hi) = (1.0 + 1e-3, 2.0);
            if ok(hi, r) {
                lo = hi;
            } else {
                for _ in 0..12 {
                    let mid = 0.5 * (lo + hi);
                    if ok(mid, r) {
                        lo = mid;
                    } else {
                        hi = mid;
                    }
                }
            }
            r[j] = base * lo;
            grew = true;
        }
        if !grew {
            break;
        }
    }
}

/// Sampling hint for `c1`: on a tensor grid of `X` (`pts` per dimension), the smallest `ν(x)`
/// at a point where the linear feedback leaves `U` or `h1(x) > 0` (f64); `c_hi` if none.
pub fn sampled_c1(q: &Quad, kappa: f64, c_hi: f64, pts: usize) -> f64 {
    let n = q.n();
    let pts = pts.max(2);
    let total = pts.pow(n as u32);
    let dom = &q.sys.domain;
    (0..total)
        .into_par_iter()
        .map(|idx| {
            let x = grid::point(dom, pts, idx);
            let v = q.nu(&x);
            if !(v <= c_hi) {
                return f64::INFINITY;
            }
            let u = q.u_lin_f64(&x);
            if u.iter().zip(&q.sys.input_box).any(|(a, b)| !b.contains(*a)) {
                return v;
            }
            let mut fx = vec![0.0; n];
            q.sys.step(&x, &u, &mut fx);
            let h = q.nu(&fx) - (1.0 - kappa) * v;
            if h > 0.0 || !h.is_finite() {
                v
            } else {
                f64::INFINITY
            }
        })
        .reduce(|| c_hi, f64::min)
}

/// Run C1 at level `c` (None if the region does not fit in `X`).
pub fn run_c1(
    q: &Quad,
    c: f64,
    kappa: f64,
    r: &[f64],
    budget: &Budget,
) -> Option<(Vec<Interval>, Outcome<Vec<f64>>)> {
    let region = region_in_domain(q, c)?;
    let cond = C1Cond::new(q, c, kappa, r);
    let out = crate::progress::solve(&cond, &region, budget, false, &format!("C1 at c = {c:.4e}"));
    Some((region, out))
}

/// Settings of a C2 run.
#[derive(Clone, Copy, Debug)]
pub struct C2Params {
    pub c1: f64,
    /// The matrix argument's level (`c1` without one).
    pub cm: f64,
    pub delta_nu: f64,
    pub witness_grid: usize,
    pub dense_grid: usize,
}

/// Run C2 at level `c2` (None if the region does not fit in `X`).
pub fn run_c2(
    q: &Quad,
    c2: f64,
    prm: &C2Params,
    budget: &Budget,
) -> Option<(Vec<Interval>, Outcome<Vec<f64>>)> {
    let region = region_in_domain(q, c2)?;
    let cond = C2Cond::new(
        q,
        prm.c1,
        prm.cm,
        c2,
        prm.delta_nu,
        prm.witness_grid,
        prm.dense_grid,
    );
    let out = crate::progress::solve(
        &cond,
        &region,
        budget,
        false,
        &format!("C2 at c = {c2:.4e}"),
    );
    Some((region, out))
}

/// The paper's non-formal grid `c2`: on a tensor grid of `X` (`pts` per dimension) and a grid of
/// `U` (`upts` per input), the smallest `ν(x) ≥ c1` at a grid point where no grid input gives
/// `f(x,u) ∈ X` and `ν(f(x,u)) < ν(x)`; if there is none, the largest `ν` on the grid.
/// Not a claim.
pub fn grid_c2(q: &Quad, c1: f64, pts: usize, upts: usize) -> f64 {
    let n = q.n();
    let pts = pts.max(2);
    let total = pts.pow(n as u32);
    let us = grid::input_grid(&q.sys.input_box, upts);
    let dom = &q.sys.domain;
    // Running minimum of the bad levels (non-negative f64 order = bit order): points above it
    // cannot lower the result, so skipping them leaves it unchanged (and deterministic).
    let running = std::sync::atomic::AtomicU64::new(f64::INFINITY.to_bits());
    let (bad, top) = (0..total)
        .into_par_iter()
        .map(|idx| {
            let x = grid::point(dom, pts, idx);
            let v = q.nu(&x);
            if v < c1 || v >= f64::from_bits(running.load(std::sync::atomic::Ordering::Relaxed)) {
                return (f64::INFINITY, v);
            }
            let mut fx = vec![0.0; n];
            let ok = us.iter().any(|u| {
                q.sys.step(&x, u, &mut fx);
                q.sys.in_domain(&fx) && q.nu(&fx) < v
            });
            if !ok {
                running.fetch_min(v.to_bits(), std::sync::atomic::Ordering::Relaxed);
            }
            (if ok { f64::INFINITY } else { v }, v)
        })
        .reduce(
            || (f64::INFINITY, f64::NEG_INFINITY),
            |a, b| (a.0.min(b.0), a.1.max(b.1)),
        );
    if bad.is_finite() {
        bad
    } else {
        top
    }
}

/// Leaf counts of a partition.
#[derive(Clone, Debug, Default, PartialEq, serde::Serialize)]
pub struct LeafCounts {
    pub proved: u64,
    pub excluded: u64,
    pub local: u64,
    pub unknown: u64,
    pub refuted: u64,
    pub max_depth: usize,
}

impl LeafCounts {
    pub fn of(s: &bnb::Stats) -> Self {
        LeafCounts {
            proved: s.proved,
            excluded: s.excluded,
            local: s.local,
            unknown: s.unknown,
            refuted: s.refuted,
            max_depth: s.max_depth_reached,
        }
    }
}

/// What the C1/C2 proofs established, with run facts (informational; a plan file of a sharded
/// certification stores the proof without them).
#[derive(Clone, Debug, serde::Serialize, serde::Deserialize)]
#[serde(deny_unknown_fields)]
pub struct EllipsoidProof {
    /// The `P` and `K` it is for.
    pub p: Vec<Vec<f64>>,
    pub k: Vec<Vec<f64>>,
    pub c1: f64,
    pub c2: f64,
    pub kappa: f64,
    pub delta_nu: f64,
    pub c1_proof: crate::schema::C1Proof,
    pub c2_proof: crate::schema::Partition,
    /// C2's matrix argument on `E_cm` (none: C2 by boxes alone).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub c2_matrix: Option<crate::schema::C2Matrix>,
    /// The centre box `B̂` of `ν` and its fixed-point proof.
    pub centre: super::fixed_point::Centre,
    #[serde(skip)]
    pub facts: EllipsoidFacts,
}

/// Run facts of the C1/C2 proofs (not part of any claim).
#[derive(Clone, Debug, Default, serde::Serialize)]
pub struct EllipsoidFacts {
    pub local_radius: Vec<f64>,
    /// The level `c_L` that shaped the local box (`r_i = sqrt(c_L (P⁻¹)_ii)`).
    pub local_level: f64,
    /// Upper limits of the searches: inputs feasible for `K` on `E_c`, and `bbox(E_c) ⊆ X`.
    pub c_input_cap: f64,
    pub c_domain_cap: f64,
    /// Sampling hint for `c1` (smallest sampled violation level, not a claim; computed when no
    /// start levels were given).
    pub c1_sampled: Option<f64>,
    /// The paper's non-formal grid level (computed when no start levels were given).
    pub c2_grid: Option<f64>,
    pub c1_leaves: LeafCounts,
    pub c2_leaves: LeafCounts,
    pub c1_attempts: Vec<Attempt>,
    pub c2_attempts: Vec<Attempt>,
    pub seconds_local: f64,
    pub seconds_c1: f64,
    pub seconds_c2: f64,
    pub seconds_grid: f64,
    /// The matrix argument's level and pieces (0 without one), and its seconds.
    pub c2_matrix_level: f64,
    pub c2_matrix_pieces: u64,
    pub seconds_matrix: f64,
}

fn default_grid_points(n: usize) -> usize {
    match n {
        1 => 10_001,
        2 => 501,
        3 => 63,
        _ => ((250_000f64).powf(1.0 / n as f64).floor() as usize).max(3),
    }
}

/// Prove C1 and C2 for the given `P`, `K`: the largest levels `c1`, `c2` whose
/// branch-and-bound proofs close, searched from their sampled hints down, or from `start` (the
/// levels of an earlier proof, e.g. a model's) when given (deterministic: same inputs, same
/// result, any thread count, unless a time limit is set). Errors name what failed.
pub fn prove_ellipsoids(
    sys: &System,
    p: &[Vec<f64>],
    k: &[Vec<f64>],
    settings: &BaselineSettings,
    start: Option<(f64, f64)>,
) -> Result<EllipsoidProof, String> {
    let n = sys.n;
    if p.len() != n || p.iter().any(|r| r.len() != n) {
        return Err(format!("P must be {n}×{n}"));
    }
    if k.len() != sys.m || k.iter().any(|r| r.len() != n) {
        return Err(format!("K must be {}×{n}", sys.m));
    }
    if !linalg::is_spd(p) {
        return Err("P is not bitwise symmetric and provably positive definite".into());
    }
    if !k.iter().flatten().all(|v| v.is_finite()) {
        return Err("K has non-finite entries".into());
    }
    // The equilibrium: f(x*, u*) = x* exactly in interval arithmetic, or a Krawczyk box B̂
    // holding the unique fixed point x̂ of the closed loop (the local argument is centred on it).
    let centre = super::fixed_point::prove_centre(sys, k)?;
    let q = Quad::with_centre(sys, p, k, centre.centre.clone());
    let settings = &settings.resolved(sys);
    let kappa = settings.kappa();
    let c_dom = c_domain_cap(&q);
    let c_in = c_input_cap(&q);
    let c_hi = c_dom.min(c_in);
    if !(c_hi > 0.0) {
        return Err(format!(
            "no level fits: bbox(E_c) ⊆ X needs c ≤ {c_dom:.3e}, inputs in U need c ≤ {c_in:.3e}"
        ));
    }
    let t = std::time::Instant::now();
    let (mut r, c_l) = local_radius(&q, kappa, c_hi).ok_or_else(|| {
        format!(
            "the C1 local argument fails for every local box: the closed loop has no decay \
             margin kappa = {kappa} that survives the nonlinearity (try a smaller kappa or a \
             larger kappa_design)"
        )
    })?;
    grow_local_box(&q, kappa, &mut r);
    let seconds_local = t.elapsed().as_secs_f64();
    let gp = settings
        .grid_points
        .unwrap_or_else(|| default_grid_points(n));

    // C1: the largest level whose ellipsoid lies in the local box (one `local` leaf: the matrix
    // argument covers all of E_c1), or with `c1_search` from the sampled hint (or the start
    // level) down, proving the part outside the local box by branch-and-bound.
    let t = std::time::Instant::now();
    let c_loc = local_level(&q, &r).min(c_hi);
    if !(c_loc > 0.0) {
        return Err(format!(
            "no ellipsoid fits in the local box x* ± {r:?} (local level {c_l:.3e})"
        ));
    }
    let c1_hint = (start.is_none() && settings.c1_search).then(|| sampled_c1(&q, kappa, c_hi, gp));
    let d1 = settings.max_depth_c1.unwrap_or(10 * n).min(200);
    let b1 = settings.budget(d1, n);
    let mut c1_attempts = Vec::new();
    let c1_hi = match start {
        Some((c1, _)) => c1.min(c_hi),
        None if settings.c1_search => c1_hint.unwrap_or(c_hi) * (1.0 - settings.c1_backoff),
        None => c_loc,
    };
    // At the local level C1 is one `local` leaf (the ellipsoid lies in the local box): that
    // search must not fail on a clock that ran out meanwhile.
    let b1_local = Budget {
        time_limit: None,
        ..b1.clone()
    };
    let found = level_search(
        c_loc.min(c1_hi),
        c1_hi,
        settings.level_backoff,
        |c| {
            let b = if c <= c_loc { &b1_local } else { &b1 };
            run_c1(&q, c, kappa, &r, b).map(|(_, o)| o)
        },
        &mut c1_attempts,
    );
    let Some((c1, out1)) = found else {
        return Err(format!(
            "C1 could not be proved even at the local level c = {c_l:.3e}"
        ));
    };
    let reg1 = region_in_domain(&q, c1).expect("proved level has a region");
    let cond1 = C1Cond::new(&q, c1, kappa, &r);
    let c1_partition = bnb::to_partition(&cond1, &reg1, &out1);
    let seconds_c1 = t.elapsed().as_secs_f64();

    // The paper's non-formal grid c2 (also the hint of the C2 search).
    let t = std::time::Instant::now();
    let c2_grid = start
        .is_none()
        .then(|| grid_c2(&q, c1, gp, settings.grid_inputs));
    let seconds_grid = t.elapsed().as_secs_f64();

    // C2's matrix argument: the saturated feedback contracts ν on E_cm (no boxes); δν is then
    // at most κ2·c1, which the contraction gives on the annulus c1 ≤ ν ≤ cm.
    let t = std::time::Instant::now();
    let mut delta_nu = settings.delta_nu.unwrap_or(settings.delta_nu_rel * c1);
    let matrix = if settings.c2_matrix {
        let pb = super::matrix::PieceBudget {
            max_pieces: settings.matrix_pieces,
            max_depth: 8 * n,
            time_limit: settings
                .time_limit_s
                .map(std::time::Duration::from_secs_f64),
        };
        let beat = crate::progress::heartbeat("C2 matrix argument");
        let deadline = settings
            .clock
            .remaining()
            .map(|d| std::time::Instant::now() + d);
        let found = super::matrix::search(&q, c1, c_dom, kappa, &pb, deadline);
        drop(beat);
        found.and_then(|mat| {
            let room = round::mul_down(round::mul_down(mat.kappa, c1), 1.0 - slack::NU);
            if settings.delta_nu.is_some_and(|d| d > room) {
                // An explicit δν larger than the contraction gives: boxes only.
                return None;
            }
            delta_nu = delta_nu.min(room);
            Some(mat)
        })
    } else {
        None
    };
    let cm = matrix.as_ref().map_or(c1, |mat| mat.level);
    let seconds_matrix = t.elapsed().as_secs_f64();
    if let Some(mat) = &matrix {
        crate::progress::line(&format!(
            "  C2 matrix argument: the saturated feedback contracts ν on E_cm, cm = {cm:.4e} ({} pieces, κ2 = {:.2e}, {seconds_matrix:.1} s)",
            super::matrix::pieces(&mat.partition),
            mat.kappa
        ));
    }

    // C2 by boxes: from the grid hint (capped by bbox(E_c2) ⊆ X) down to cm.
    let t = std::time::Instant::now();
    let d2 = settings.max_depth_c2.unwrap_or(12 * n).min(200);
    let b2 = settings.budget(d2, n);
    let prm = C2Params {
        cm,
        c1,
        delta_nu,
        witness_grid: settings.witness_grid,
        dense_grid: settings.dense_grid,
    };
    let mut c2_attempts = Vec::new();
    let boxes = settings.c2_boxes.unwrap_or(n <= 3) || matrix.is_none();
    let c2_hi = match (start, c2_grid) {
        _ if !boxes => cm,
        (Some((_, c2)), _) => c2.min(c_dom),
        (None, Some(g)) => (g * (1.0 - settings.level_backoff)).min(c_dom),
        (None, None) => c_dom,
    };
    // At c2 = cm every box is excluded (the annulus is covered by the matrix argument or by
    // C1), so that search is one leaf and must not fail on a clock that ran out meanwhile.
    let b2_vacuous = Budget {
        time_limit: None,
        ..b2.clone()
    };
    let found = level_search(
        cm,
        c2_hi.max(cm),
        settings.level_backoff,
        |c| {
            let b = if c <= cm { &b2_vacuous } else { &b2 };
            run_c2(&q, c, &prm, b).map(|(_, o)| o)
        },
        &mut c2_attempts,
    );
    let Some((c2, out2)) = found else {
        return Err(format!(
            "C2 could not be proved even on the level set nu = c1 = {c1:.6e} (try a smaller \
             delta_nu than {delta_nu})"
        ));
    };
    let reg2 = region_in_domain(&q, c2).expect("proved level has a region");
    let cond2 = C2Cond::new(
        &q,
        c1,
        cm,
        c2,
        delta_nu,
        settings.witness_grid,
        settings.dense_grid,
    );
    let c2_partition = bnb::to_partition(&cond2, &reg2, &out2);
    let seconds_c2 = t.elapsed().as_secs_f64();
    Ok(EllipsoidProof {
        p: p.to_vec(),
        k: k.to_vec(),
        c1,
        c2,
        kappa,
        delta_nu,
        c1_proof: crate::schema::C1Proof {
            local_method: q
                .local_method(&r, kappa)
                .ok_or("the local argument no longer holds on the grown local box")?,
            local_radius: r.clone(),
            partition: c1_partition,
        },
        c2_proof: c2_partition,
        c2_matrix: matrix.clone(),
        centre,
        facts: EllipsoidFacts {
            local_radius: r,
            local_level: c_l,
            c_input_cap: c_in,
            c_domain_cap: c_dom,
            c1_sampled: c1_hint,
            c2_grid,
            c1_leaves: LeafCounts::of(&out1.stats),
            c2_leaves: LeafCounts::of(&out2.stats),
            c1_attempts,
            c2_attempts,
            seconds_local,
            seconds_c1,
            seconds_c2,
            seconds_grid,
            c2_matrix_level: matrix.as_ref().map_or(0.0, |mm| mm.level),
            c2_matrix_pieces: matrix
                .as_ref()
                .map_or(0, |mm| super::matrix::pieces(&mm.partition)),
            seconds_matrix,
        },
    })
}
