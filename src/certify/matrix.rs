//! C2 by a matrix argument, no boxes of the state space: on `E_cm` the saturated linear
//! feedback `clamp_U(u* + K(x − x*))` contracts `ν` by `(1 − κ2)` per step. Shown (SCHEMA.md,
//! "C2: the matrix argument") by interval closed-loop Jacobians over the pieces of a partition of
//! a box `L2 ⊇ bbox(E_cm)`, the saturation written as a convex combination of `K` and an auxiliary
//! gain `H` (Hu & Lin: `clamp(û + Ke) − û = ΛKe + (I − Λ)He` for a diagonal `Λ ∈ [0, 1]^m` when
//! `û + He ∈ U`), each piece and each vertex of `Λ` by the margin or vertex form of C1, with the
//! inputs that the segments through that piece can take (`piece_input_range`).
//! Guarantee: a `MatrixProof` returned here passes those tests in outward-rounded arithmetic
//! with the certifier's slack; `H`, `κ2`, the level and the pieces are hints the checker
//! re-verifies.

use super::quadratic::{self, Quad};
use super::slack;
use crate::bnb::{self, Budget, Condition, Verdict};
use crate::interval::{round, Interval};
use crate::linalg::{self, scale, IMat};
use crate::schema::{C2Matrix, Partition};

/// The most inputs whose `2^m` saturation vertices are enumerated (the checker's limit).
pub const MAX_SATURATION_INPUTS: usize = 6;

/// The data of one matrix argument: `ν`, the feedback, the auxiliary gain `H` and `κ2`.
pub struct MatrixArg<'a> {
    pub q: &'a Quad<'a>,
    pub h: Vec<Vec<f64>>,
    pub kappa2: f64,
    /// `V ⊆ U`: every input the saturated feedback (and the segment to `û`) can take on `L2`.
    pub v: Vec<Interval>,
    pi: IMat,
}

/// `u* + K(B̂ − x*) + H(L − B̂)`, the range of `û + He` over `e ∈ L − B̂`.
fn h_range(q: &Quad, h: &[Vec<f64>], l: &[Interval]) -> Vec<Interval> {
    let centre_u = q.fb.bound(&q.nu.centre);
    let d: Vec<Interval> = l.iter().zip(&q.nu.centre).map(|(a, c)| *a - *c).collect();
    h.iter()
        .zip(&centre_u)
        .map(|(row, u0)| {
            let mut s = *u0;
            for (hj, dj) in row.iter().zip(&d) {
                s = s + scale(*hj, *dj);
            }
            s
        })
        .collect()
}

/// `V = U ∩ hull(u* + K(L − x*), u* + K(B̂ − x*) + H(L − B̂))` (SCHEMA.md), `None` if empty.
pub fn input_range(q: &Quad, h: &[Vec<f64>], l: &[Interval]) -> Option<Vec<Interval>> {
    input_hull(q, h, l, &q.sys.input_box)
}

/// `W ∩ hull(u* + K(B − x*), u* + K(B̂ − x*) + H(B − B̂))` per input, `None` if empty for one.
fn input_hull(q: &Quad, h: &[Vec<f64>], b: &[Interval], w: &[Interval]) -> Option<Vec<Interval>> {
    let k = q.fb.bound(b);
    let hr = h_range(q, h, b);
    k.iter()
        .zip(&hr)
        .zip(w)
        .map(|((a, c), wi)| a.hull(c).intersect(wi))
        .collect()
}

/// The input range of one piece `B`: `V(B) = V ∩ hull(u* + K(B − x*), u* + K(B̂ − x*) + H(B − B̂))`,
/// or `V` when that is empty. Sound because a point `x(t)` of the segment from `x̂` to `x` lies
/// in some piece `B`, and its input `û + t·(clamp(û + Ke) − û)` is, per input, a convex
/// combination of `u* + K(x(t) − x*)` and `û + H(x(t) − x̂)` (SCHEMA.md).
pub fn piece_input_range(
    q: &Quad,
    h: &[Vec<f64>],
    piece: &[Interval],
    v: &[Interval],
) -> Vec<Interval> {
    input_hull(q, h, piece, v).unwrap_or_else(|| v.to_vec())
}

/// The ellipsoidal input bound of `H` at level `c`: `u* + K(B̂ − x*) ± ρ_i ⊆ U_i` with
/// `ρ_i ≥ sqrt(c·H_iP⁻¹H_iᵀ)`, so `û + He ∈ U` on all of `E_c` (as C1's bound for `K`).
pub fn h_input_ok(q: &Quad, h: &[Vec<f64>], c: f64) -> bool {
    let centre_u = q.fb.bound(&q.nu.centre);
    h.iter()
        .zip(&centre_u)
        .zip(&q.sys.input_box)
        .all(|((row, ab), ub)| {
            let Some(qi) = linalg::inv_quad_form_up(&q.nu.p, row) else {
                return false;
            };
            let rho = round::mul_up(round::sqrt_up(round::mul_up(c, qi)), 1.0 + slack::NU);
            round::sub_down(ab.lo, rho) >= ub.lo && round::add_up(ab.hi, rho) <= ub.hi
        })
}

impl<'a> MatrixArg<'a> {
    /// The argument on `L2` (its input range must be non-empty).
    pub fn new(q: &'a Quad<'a>, h: Vec<Vec<f64>>, kappa2: f64, l2: &[Interval]) -> Option<Self> {
        let v = input_range(q, &h, l2)?;
        Some(MatrixArg {
            pi: linalg::to_imat(&q.nu.p),
            q,
            h,
            kappa2,
            v,
        })
    }

    /// The interval matrices `J_x + J_u(ΛK + (I − Λ)H)` over `(piece, V)`, one per vertex
    /// `Λ ∈ {0, 1}^m`, and the Jacobians' finiteness.
    fn matrices(&self, piece: &[Interval]) -> Option<Vec<IMat>> {
        let (n, m) = (self.q.sys.n, self.q.sys.m);
        let v = piece_input_range(self.q, &self.h, piece, &self.v);
        let (_, jx, ju) = self.q.sys.jacobian_interval(piece, &v);
        if !jx.iter().chain(&ju).all(|v| v.is_finite()) {
            return None;
        }
        let k = &self.q.fb.k;
        let mut out = Vec::with_capacity(1 << m);
        for mask in 0..(1usize << m) {
            let mut mm = vec![vec![Interval::ZERO; n]; n];
            for i in 0..n {
                for j in 0..n {
                    let mut s = jx[i * n + j];
                    for l in 0..m {
                        let g = if mask >> l & 1 == 1 {
                            k[l][j]
                        } else {
                            self.h[l][j]
                        };
                        s = s + scale(g, ju[i * m + l]);
                    }
                    mm[i][j] = s;
                }
            }
            out.push(mm);
        }
        Some(out)
    }

    /// Whether every vertex matrix over `piece` satisfies `MᵀPM ⪯ (1−κ2)P` (margin, scaled or
    /// vertex form, in the checker's order, with the certifier's slack).
    pub fn piece_ok(&self, piece: &[Interval]) -> bool {
        self.matrices(piece).is_some_and(|ms| {
            ms.iter().all(|mm| {
                quadratic::margin_form(&self.pi, mm, self.kappa2)
                    || quadratic::scaled_form(&self.pi, mm, self.kappa2)
                    || quadratic::vertex_form(&self.pi, mm, self.kappa2)
            })
        })
    }

    /// The size of the Jacobian's variation over `piece` (sum of the vertex matrices' Frobenius
    /// radii), to choose the split that helps most.
    fn spread(&self, piece: &[Interval]) -> f64 {
        match self.matrices(piece) {
            None => f64::INFINITY,
            Some(ms) => ms
                .iter()
                .map(|mm| mm.iter().flatten().map(|v| v.rad() * v.rad()).sum::<f64>())
                .sum(),
        }
    }
}

impl Condition for MatrixArg<'_> {
    type Witness = ();
    fn assess(&self, b: &[Interval], _depth: usize) -> Verdict<()> {
        if self.piece_ok(b) {
            return Verdict::Local;
        }
        // Split where the halves' Jacobians vary least (the worse half counts).
        let mut best: Option<(usize, f64)> = None;
        for j in 0..b.len() {
            let Some(mid) = bnb::split_point(b[j].lo, b[j].hi) else {
                continue;
            };
            let mut lo = b.to_vec();
            lo[j] = Interval::new(b[j].lo, mid);
            let mut hi = b.to_vec();
            hi[j] = Interval::new(mid, b[j].hi);
            let s = self.spread(&lo).max(self.spread(&hi));
            if best.is_none_or(|(_, bs)| s < bs) {
                best = Some((j, s));
            }
        }
        match best {
            Some((j, _)) => Verdict::Split(Some(j)),
            None => Verdict::Unknown("the piece cannot be split further".into()),
        }
    }
    fn witness_to_json(&self, _: &()) -> Vec<f64> {
        Vec::new()
    }
}

/// Limits of one matrix argument's partition.
#[derive(Clone, Copy, Debug)]
pub struct PieceBudget {
    pub max_pieces: u64,
    pub max_depth: usize,
    pub time_limit: Option<std::time::Duration>,
}

/// The matrix argument at level `c` with gain `h` and margin `kappa2`: the partition of
/// `L2 = bbox(E_c)` (padded) into pieces that pass, if every condition holds.
pub fn prove_at(
    q: &Quad,
    c: f64,
    h: &[Vec<f64>],
    kappa2: f64,
    budget: &PieceBudget,
) -> Option<Partition> {
    if q.sys.m > MAX_SATURATION_INPUTS || !(c > 0.0) {
        return None;
    }
    let l2 = quadratic::region_in_domain(q, c)?;
    if !h_input_ok(q, h, c) {
        return None;
    }
    let arg = MatrixArg::new(q, h.to_vec(), kappa2, &l2)?;
    let b = Budget {
        max_depth: budget.max_depth,
        time_limit: budget.time_limit,
        stop_on_failure: true,
        max_leaves: Some(budget.max_pieces),
    };
    let out = bnb::solve(&arg, &l2, &b, None);
    out.complete()
        .then(|| bnb::to_partition_with(&l2, &out, |_: &()| Vec::new(), |_, _, _| {}))
}

/// Fractions `θ` of `K` tried as the auxiliary gain `H = θK` (`θ < 1` lets `E_cm` reach beyond
/// the level where `u* + K(x − x*)` itself stays in `U`).
const THETAS: [f64; 5] = [1.0, 0.6, 0.35, 0.2, 0.1];
/// Margins `κ2` tried, as fractions of C1's `κ` (a smaller margin admits a larger box; `δν`
/// becomes `κ2·c1`): the first with every `θ`, the others with the best `θ` only.
const KAPPA_FRACTIONS: [f64; 3] = [0.125, 1.0, 1.0 / 64.0];

/// The largest level `c ∈ [c_lo, c_hi]` whose matrix argument passes, over the gains
/// `H = θK` and the margins of `KAPPA_FRACTIONS`·`kappa`: a coarse search with few pieces
/// ranks the combinations, the best is refined with the full piece budget; `deadline` ends the
/// search with the best level found so far. `None` when not even `c_lo` passes (or the
/// system has too many inputs).
pub fn search(
    q: &Quad,
    c_lo: f64,
    c_hi: f64,
    kappa: f64,
    budget: &PieceBudget,
    deadline: Option<std::time::Instant>,
) -> Option<C2Matrix> {
    let m = q.sys.m;
    if m > MAX_SATURATION_INPUTS || !(c_lo > 0.0) || !(c_hi >= c_lo) {
        return None;
    }
    let out_of_time = || deadline.is_some_and(|d| std::time::Instant::now() >= d);
    let coarse = PieceBudget {
        max_pieces: budget.max_pieces.min(64),
        ..*budget
    };
    let gain = |theta: f64| -> Vec<Vec<f64>> {
        q.fb.k
            .iter()
            .map(|r| r.iter().map(|v| v * theta).collect())
            .collect()
    };
    // Log-scale bisection of the largest passing level (`lo` passes, `hi` fails).
    let largest = |h: &[Vec<f64>], kappa2: f64, b: &PieceBudget, lo0: f64, steps: usize| {
        prove_at(q, lo0, h, kappa2, b)?;
        if prove_at(q, c_hi, h, kappa2, b).is_some() {
            return Some(c_hi);
        }
        let (mut lo, mut hi) = (lo0, c_hi);
        for _ in 0..steps {
            if hi / lo < 1.0 + 1e-3 || out_of_time() {
                break;
            }
            let mid = (lo * hi).sqrt();
            if prove_at(q, mid, h, kappa2, b).is_some() {
                lo = mid;
            } else {
                hi = mid;
            }
        }
        Some(lo)
    };
    let mut best: Option<(f64, f64, f64)> = None; // (level, theta, kappa2)
    let consider = |theta: f64, kf: f64, best: &mut Option<(f64, f64, f64)>| {
        if out_of_time() {
            return;
        }
        let kappa2 = kappa * kf;
        if let Some(c) = largest(&gain(theta), kappa2, &coarse, c_lo, 16) {
            if best.is_none_or(|(bc, _, _)| c > bc * (1.0 + 1e-9)) {
                *best = Some((c, theta, kappa2));
            }
        }
    };
    // Without inputs there is no gain to vary.
    let thetas: &[f64] = if m == 0 { &THETAS[..1] } else { &THETAS };
    for &theta in thetas {
        consider(theta, KAPPA_FRACTIONS[0], &mut best);
    }
    let theta_best = best.map_or(1.0, |b| b.1);
    for &kf in &KAPPA_FRACTIONS[1..] {
        consider(theta_best, kf, &mut best);
    }
    let (c0, theta, kappa2) = best?;
    // Refine the best combination with the full piece budget (it may pass higher).
    let h = gain(theta);
    let c = if budget.max_pieces > coarse.max_pieces && !out_of_time() {
        largest(&h, kappa2, budget, c0, 10).unwrap_or(c0)
    } else {
        c0
    };
    let partition = prove_at(q, c, &h, kappa2, budget)?;
    Some(C2Matrix {
        level: c,
        kappa: kappa2,
        h,
        partition,
    })
}

/// The number of pieces (leaves) of a matrix argument's partition.
pub fn pieces(p: &Partition) -> u64 {
    p.nodes
        .iter()
        .filter(|n| matches!(n, crate::schema::Node::Leaf(_)))
        .count() as u64
}
