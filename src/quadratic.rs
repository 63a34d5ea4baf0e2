//! The quadratic Lyapunov function `ν(x) = (x−x̂)ᵀP(x−x̂)` and the linear feedback
//! `u* + K(x−x*)`: the one implementation of both inside the tool (point values as hints,
//! enclosures over boxes, gradients, the ellipsoid's bounding box and volume). The centre `x̂` is
//! a box (a point box for an exactly representable equilibrium), so every enclosure holds for
//! every centre in it. Guarantee: `bound`, `slope`, `bbox`, `volume_lower` are outward-rounded
//! and enclose the exact real values; `eval` and `volume_fraction` are f64 estimates.
// Index loops mirror the matrix formulas of certs/SCHEMA.md.
#![allow(clippy::needless_range_loop)]

use crate::interval::{round, Interval};
use crate::linalg::{self, scale};

/// `ν(x) = (x−x̂)ᵀP(x−x̂)` with `x̂` in the box `centre`.
#[derive(Clone, Debug, PartialEq)]
pub struct Quadratic {
    pub p: Vec<Vec<f64>>,
    /// The box of centres (a point box when the equilibrium is exact).
    pub centre: Vec<Interval>,
    /// The f64 centre used by point evaluations (midpoints of `centre`).
    mid: Vec<f64>,
    /// `P` passes interval Cholesky (so `dᵀPd ≥ 0`, which the centred form uses).
    pd: bool,
}

impl Quadratic {
    /// `ν` centred on the point `x`.
    pub fn at_point(p: &[Vec<f64>], x: &[f64]) -> Quadratic {
        Self::new(p, x.iter().map(|&v| Interval::point(v)).collect())
    }

    /// `ν` centred anywhere in the box `centre`.
    pub fn new(p: &[Vec<f64>], centre: Vec<Interval>) -> Quadratic {
        let mid = centre.iter().map(|c| c.mid()).collect();
        let pd = linalg::interval_cholesky(&linalg::to_imat(p)).is_some();
        Quadratic {
            p: p.to_vec(),
            centre,
            mid,
            pd,
        }
    }

    pub fn n(&self) -> usize {
        self.mid.len()
    }

    /// The f64 centre (a hint).
    pub fn centre_point(&self) -> &[f64] {
        &self.mid
    }

    /// `ν(x)` in f64 (a hint, not a bound).
    pub fn eval(&self, x: &[f64]) -> f64 {
        let n = self.n();
        let mut s = 0.0;
        for i in 0..n {
            let ei = x[i] - self.mid[i];
            let mut r = 0.0;
            for j in 0..n {
                r += self.p[i][j] * (x[j] - self.mid[j]);
            }
            s += ei * r;
        }
        s
    }

    /// `ν` of a batch of error vectors `e = x − x̂` in structure-of-arrays layout (`e[i*len + b]`
    /// is component `i` of point `b`) into `out[..len]` (f64; the data generator's hot loop).
    pub fn eval_batch(&self, e: &[f64], len: usize, out: &mut [f64]) {
        let n = self.n();
        out[..len].fill(0.0);
        for i in 0..n {
            for j in i..n {
                let c = if i == j {
                    self.p[i][i]
                } else {
                    self.p[i][j] + self.p[j][i]
                };
                if c == 0.0 {
                    continue;
                }
                let (ei, ej) = (&e[i * len..(i + 1) * len], &e[j * len..(j + 1) * len]);
                for ((o, a), b) in out[..len].iter_mut().zip(ei).zip(ej) {
                    *o += c * a * b;
                }
            }
        }
    }

    /// The error box `E = B − x̂`.
    pub fn err(&self, b: &[Interval]) -> Vec<Interval> {
        b.iter().zip(&self.centre).map(|(bi, c)| *bi - *c).collect()
    }

    /// `ν` enclosure from an error box by the two forms of SCHEMA.md, intersected: the natural
    /// one and the centred one. The centred form is what keeps `ν(B)` tight on boxes away from
    /// `x̂` when `P` is ill-conditioned: there the natural form's cross terms `2P_ij·E_i·E_j`
    /// overestimate by `O(|e|·w)` (a 1/32-box of the 4-D chain: `[−0.49, 1.29]` for a true
    /// range of `[0.30, 0.58]`), the centred one by `O(w²)`.
    pub fn of_err(&self, e: &[Interval]) -> Interval {
        let nat = self.natural(e);
        match self.centred(e) {
            Some(c) => nat.intersect(&c).unwrap_or(nat),
            None => nat,
        }
    }

    /// The centred form: with `m` the midpoint of `E` and `D = E − m`,
    /// `eᵀPe ∈ mᵀPm + Σ_i (2Pm)_i·D_i + [0, Σ_ij |P_ij|·|D_i|·|D_j|]` (`dᵀPd ≥ 0` as `P ≻ 0`).
    fn centred(&self, e: &[Interval]) -> Option<Interval> {
        if !self.pd {
            return None;
        }
        let n = e.len();
        let m: Vec<f64> = e.iter().map(|x| x.mid()).collect();
        if !m.iter().all(|v| v.is_finite()) {
            return None;
        }
        let mp: Vec<Interval> = m.iter().map(|&v| Interval::point(v)).collect();
        let d: Vec<Interval> = e.iter().zip(&mp).map(|(x, mi)| *x - *mi).collect();
        let r: Vec<f64> = d.iter().map(|x| x.mag()).collect();
        let mut s = self.natural(&mp);
        for (g, di) in self.two_p(&mp).into_iter().zip(&d) {
            s = s + g * *di;
        }
        let mut q = 0.0;
        for i in 0..n {
            for j in 0..n {
                q = round::add_up(
                    q,
                    round::mul_up(self.p[i][j].abs(), round::mul_up(r[i], r[j])),
                );
            }
        }
        Some(s + Interval::new(0.0, q))
    }

    /// The natural form `Σ_i P_ii·sqr(E_i) + Σ_{i<j} (2P_ij)·(E_i·E_j)`, summed in this order.
    fn natural(&self, e: &[Interval]) -> Interval {
        let n = e.len();
        let mut s = Interval::ZERO;
        for i in 0..n {
            s = s + scale(self.p[i][i], e[i].sqr());
        }
        for i in 0..n {
            for j in i + 1..n {
                s = s + scale(2.0 * self.p[i][j], e[i] * e[j]);
            }
        }
        s
    }

    /// `ν(B)`: encloses `ν(x)` for every `x ∈ B` and every centre in the centre box.
    pub fn bound(&self, b: &[Interval]) -> Interval {
        self.of_err(&self.err(b))
    }

    /// Gradient enclosure `2P(B − x̂)` (also a slope: `ν(y) − ν(y') = S·(y − y')` with `S` in
    /// it for `y, y' ∈ B`).
    pub fn slope(&self, b: &[Interval]) -> Vec<Interval> {
        self.two_p(&self.err(b))
    }

    /// `2P·v` for an interval vector.
    pub fn two_p(&self, v: &[Interval]) -> Vec<Interval> {
        self.p
            .iter()
            .map(|row| {
                let mut s = Interval::ZERO;
                for (pij, vj) in row.iter().zip(v) {
                    s = s + scale(2.0 * pij, *vj);
                }
                s
            })
            .collect()
    }

    /// Upper bounds on the half-widths `sqrt(c·(P⁻¹)_ii)` of `E_c` (outward-rounded).
    pub fn half_widths(&self, c: f64) -> Option<Vec<f64>> {
        let d = linalg::pinv_diag_up(&self.p)?;
        Some(
            d.iter()
                .map(|&dii| round::sqrt_up(round::mul_up(c.max(0.0), dii)))
                .collect(),
        )
    }

    /// Sound bounding box of `E_c = {ν ≤ c}` for every centre in the box: `x̂_i ± sqrt(c·(P⁻¹)_ii)`
    /// with the radius rounded up, then widened by the relative `pad` (so that a checker rounding
    /// differently still finds the box large enough). `None` if `P` fails interval Cholesky.
    pub fn bbox(&self, c: f64, pad: f64) -> Option<Vec<Interval>> {
        let r = self.half_widths(c)?;
        Some(
            self.centre
                .iter()
                .zip(&r)
                .map(|(x, &ri)| {
                    let ri = round::mul_up(ri, 1.0 + pad);
                    Interval::new(round::sub_down(x.lo, ri), round::add_up(x.hi, ri))
                })
                .collect(),
        )
    }

    /// Sound lower bound on `vol(E_c) = V_n c^{n/2} / sqrt(det P)` (interval Cholesky:
    /// `det P = Π L_ii²`; `V_n` by `V_n = V_{n−2}·2π/n` with the f64 `π`, which is below `π`).
    pub fn volume_lower(&self, c: f64) -> f64 {
        let n = self.n();
        let Some(l) = linalg::interval_cholesky(&linalg::to_imat(&self.p)) else {
            return 0.0;
        };
        let mut v = Interval::point(if n.is_multiple_of(2) { 1.0 } else { 2.0 });
        let mut k = if n.is_multiple_of(2) { 2 } else { 3 };
        while k <= n {
            v = v * Interval::point(2.0 * std::f64::consts::PI) / Interval::point(k as f64);
            k += 2;
        }
        let sqrt_det = (0..n).fold(Interval::ONE, |d, i| d * l[i][i]);
        let cn = (0..n).fold(Interval::ONE, |a, _| a * Interval::point(c).sqrt());
        let r = v * cn / sqrt_det;
        if r.lo.is_finite() {
            r.lo.max(0.0)
        } else {
            0.0
        }
    }

    /// `vol(E_c)/vol(dom)` (f64 estimate, not a claim).
    pub fn volume_fraction(&self, c: f64, dom: &[Interval]) -> f64 {
        let n = self.n();
        let det = nalgebra::DMatrix::from_fn(n, n, |i, j| self.p[i][j]).determinant();
        if !(det > 0.0 && c > 0.0) {
            return 0.0;
        }
        let vol = unit_ball(n) * c.powf(n as f64 / 2.0) / det.sqrt();
        vol / dom.iter().map(|d| d.hi - d.lo).product::<f64>()
    }
}

/// Volume of the unit ball in `n` dimensions (f64).
pub fn unit_ball(n: usize) -> f64 {
    match n {
        0 => 1.0,
        1 => 2.0,
        _ => unit_ball(n - 2) * 2.0 * std::f64::consts::PI / n as f64,
    }
}

/// The linear feedback `u = u* + K(x − x*)` (`K` is m×n; m = 0 for an autonomous system).
#[derive(Clone, Debug, PartialEq)]
pub struct LinearFeedback {
    pub k: Vec<Vec<f64>>,
    pub x_eq: Vec<f64>,
    pub u_eq: Vec<f64>,
}

impl LinearFeedback {
    pub fn new(k: &[Vec<f64>], x_eq: &[f64], u_eq: &[f64]) -> LinearFeedback {
        LinearFeedback {
            k: k.to_vec(),
            x_eq: x_eq.to_vec(),
            u_eq: u_eq.to_vec(),
        }
    }

    pub fn m(&self) -> usize {
        self.u_eq.len()
    }

    /// `u* + K(x − x*)` in f64.
    pub fn eval(&self, x: &[f64]) -> Vec<f64> {
        self.k
            .iter()
            .zip(&self.u_eq)
            .map(|(row, &u0)| {
                u0 + row
                    .iter()
                    .zip(x.iter().zip(&self.x_eq))
                    .map(|(k, (a, b))| k * (a - b))
                    .sum::<f64>()
            })
            .collect()
    }

    /// `u* + K(B − x*)` enclosed over a box.
    pub fn bound(&self, b: &[Interval]) -> Vec<Interval> {
        let e: Vec<Interval> = b.iter().zip(&self.x_eq).map(|(bi, x)| *bi - *x).collect();
        self.k
            .iter()
            .zip(&self.u_eq)
            .map(|(row, &u0)| {
                let mut s = Interval::point(u0);
                for (kj, ej) in row.iter().zip(&e) {
                    s = s + scale(*kj, *ej);
                }
                s
            })
            .collect()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn pt(x: &[f64]) -> Vec<Interval> {
        x.iter().map(|&v| Interval::point(v)).collect()
    }

    /// The centred form on the 4-D chain's ill-conditioned `P` (condition about 80): a box of
    /// width 1/64–1/32 at `ν ≈ 0.3–0.58` got `[−0.49, 1.29]` from the natural form alone.
    #[test]
    fn centred_form_keeps_an_ill_conditioned_quadratic_tight() {
        let p = vec![
            vec![17.89, 21.23, 17.0, 8.24],
            vec![21.23, 33.54, 28.04, 11.79],
            vec![17.0, 28.04, 28.38, 13.17],
            vec![8.24, 11.79, 13.17, 7.74],
        ];
        let q = Quadratic::at_point(&p, &[0.0; 4]);
        let b = [
            Interval::new(0.234375, 0.25),
            Interval::new(-0.203125, -0.1875),
            Interval::new(0.0, 0.03125),
            Interval::new(-0.125, -0.09375),
        ];
        let nat = q.natural(&q.err(&b));
        let enc = q.bound(&b);
        assert!(nat.lo < -0.4 && nat.hi > 1.2, "{nat:?}");
        // The exact range: the maximum at a corner (ν is convex), the minimum inside.
        let mut hi = f64::NEG_INFINITY;
        for mask in 0..16 {
            let x: Vec<f64> = (0..4)
                .map(|i| if mask >> i & 1 == 1 { b[i].hi } else { b[i].lo })
                .collect();
            hi = hi.max(q.eval(&x));
        }
        assert!(enc.hi >= hi && enc.hi < hi + 0.05, "{enc:?} vs max {hi}");
        assert!(enc.lo > 0.2, "{enc:?}");
    }

    /// Sampling soundness of `bound` (natural ∩ centred) for random positive definite `P` of
    /// condition up to about 1e4, interval centres and boxes from 1e-9 to 2 wide; and it is
    /// strictly tighter than the natural form on most boxes away from the centre.
    #[test]
    fn bound_contains_sampled_values_and_beats_the_natural_form() {
        use rand::{Rng, SeedableRng};
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(11);
        let (mut checked, mut tighter, mut boxes) = (0usize, 0usize, 0usize);
        for _ in 0..300 {
            let n = rng.gen_range(1..=5);
            // P = AᵀA + εI with a random, badly scaled A.
            let a: Vec<Vec<f64>> = (0..n)
                .map(|i| {
                    let s = 10f64.powf(-(i as f64) * 0.5);
                    (0..n).map(|_| s * rng.gen_range(-3.0..3.0)).collect()
                })
                .collect();
            let mut p = vec![vec![0.0; n]; n];
            for i in 0..n {
                for j in 0..n {
                    p[i][j] = (0..n).map(|k| a[k][i] * a[k][j]).sum::<f64>();
                }
                p[i][i] += 1e-3;
            }
            crate::linalg::symmetrize(&mut p);
            let xc: Vec<f64> = (0..n).map(|_| rng.gen_range(-1.0..1.0)).collect();
            let cw = if rng.gen_bool(0.5) { 0.0 } else { 1e-6 };
            let centre: Vec<Interval> = xc.iter().map(|&c| Interval::new(c, c + cw)).collect();
            let q = Quadratic::new(&p, centre);
            for _ in 0..4 {
                let w = 10f64.powf(rng.gen_range(-9.0..0.3));
                let b: Vec<Interval> = (0..n)
                    .map(|_| {
                        let lo = rng.gen_range(-2.0..2.0);
                        Interval::new(lo, lo + w * rng.gen_range(0.1..1.0))
                    })
                    .collect();
                let enc = q.bound(&b);
                let nat = q.natural(&q.err(&b));
                assert!(enc.subset_of(&nat), "{enc:?} ⊄ {nat:?}");
                boxes += 1;
                if enc.hi < nat.hi {
                    tighter += 1;
                }
                for _ in 0..50 {
                    let x: Vec<f64> = b.iter().map(|i| rng.gen_range(i.lo..=i.hi)).collect();
                    let ch: Vec<f64> = xc
                        .iter()
                        .map(|&c| c + cw * rng.gen_range(0.0..=1.0))
                        .collect();
                    // The exact value up to the f64 evaluation error, in the rigorous direction.
                    let qc = Quadratic::at_point(&p, &ch);
                    let v = qc.natural(&qc.err(&pt(&x)));
                    assert!(
                        v.hi >= enc.lo && v.lo <= enc.hi,
                        "ν({x:?}) ∈ {v:?} outside {enc:?}"
                    );
                    checked += 1;
                }
            }
        }
        assert_eq!(checked, 60_000);
        assert!(tighter * 2 > boxes, "tighter on {tighter} of {boxes} boxes");
    }

    #[test]
    fn bbox_contains_sampled_ellipsoid_points() {
        let p = vec![vec![2.0, 0.7], vec![0.7, 1.0]];
        let x_eq = [0.1, -0.2];
        let q = Quadratic::at_point(&p, &x_eq);
        let b = q.bbox(0.5, 0.0).unwrap();
        let l11 = 2f64.sqrt();
        let l21 = 0.7 / l11;
        let l22 = (1.0 - l21 * l21).sqrt();
        for k in 0..1000 {
            let t = k as f64 * 0.00628318;
            let (y1, y2) = (0.5f64.sqrt() * t.cos(), 0.5f64.sqrt() * t.sin());
            // Boundary points via Lᵀ e = y (P = LLᵀ).
            let e2 = y2 / l22;
            let e1 = (y1 - l21 * e2) / l11;
            let x = [x_eq[0] + e1, x_eq[1] + e2];
            assert!((q.eval(&x) - 0.5).abs() < 1e-12);
            assert!(b[0].contains(x[0]) && b[1].contains(x[1]));
            assert!(q
                .bound(&[Interval::point(x[0]), Interval::point(x[1])])
                .contains(q.eval(&x)));
        }
    }

    #[test]
    fn interval_centre_encloses_every_centre() {
        let p = vec![vec![2.0, 0.7], vec![0.7, 1.0]];
        let centre = vec![
            Interval::new(0.1, 0.1 + 1e-6),
            Interval::new(-0.2, -0.2 + 1e-6),
        ];
        let q = Quadratic::new(&p, centre.clone());
        let b = [Interval::new(0.3, 0.5), Interval::new(-0.1, 0.2)];
        let enc = q.bound(&b);
        let mut checked = 0;
        for (cx, cy) in [(0.1, -0.2), (0.1 + 1e-6, -0.2 + 1e-6), (0.1, -0.2 + 1e-6)] {
            let qc = Quadratic::at_point(&p, &[cx, cy]);
            for (x, y) in [(0.3, -0.1), (0.5, 0.2), (0.4, 0.0)] {
                assert!(enc.contains(qc.eval(&[x, y])));
                checked += 1;
            }
        }
        assert_eq!(checked, 9);
    }

    #[test]
    fn volumes_of_disc_and_ball() {
        let dom = [Interval::new(-1.0, 1.0), Interval::new(-1.0, 1.0)];
        let q = Quadratic::at_point(&[vec![1.0, 0.0], vec![0.0, 1.0]], &[0.0, 0.0]);
        assert!((q.volume_fraction(1.0, &dom) - std::f64::consts::PI / 4.0).abs() < 1e-12);
        let lo = q.volume_lower(1.0);
        assert!(lo <= std::f64::consts::PI && lo > std::f64::consts::PI * (1.0 - 1e-12));
        let dom3 = [Interval::new(-1.0, 1.0); 3];
        let eye3 = vec![
            vec![1.0, 0.0, 0.0],
            vec![0.0, 1.0, 0.0],
            vec![0.0, 0.0, 1.0],
        ];
        let q3 = Quadratic::at_point(&eye3, &[0.0; 3]);
        assert!((q3.volume_fraction(1.0, &dom3) - std::f64::consts::PI / 6.0).abs() < 1e-12);
    }

    #[test]
    fn feedback_bound_encloses_points() {
        let f = LinearFeedback::new(&[vec![-1.5, 0.25]], &[0.1, 0.0], &[0.3]);
        let b = [Interval::new(-0.2, 0.4), Interval::new(0.0, 1.0)];
        let enc = f.bound(&b)[0];
        for x in [[-0.2, 0.0], [0.4, 1.0], [0.1, 0.5], [-0.2, 1.0]] {
            assert!(enc.contains(f.eval(&x)[0]));
        }
    }
}
