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
}

impl Quadratic {
    /// `ν` centred on the point `x`.
    pub fn at_point(p: &[Vec<f64>], x: &[f64]) -> Quadratic {
        Self::new(p, x.iter().map(|&v| Interval::point(v)).collect())
    }

    /// `ν` centred anywhere in the box `centre`.
    pub fn new(p: &[Vec<f64>], centre: Vec<Interval>) -> Quadratic {
        let mid = centre.iter().map(|c| c.mid()).collect();
        Quadratic {
            p: p.to_vec(),
            centre,
            mid,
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

    /// `ν` enclosure from an error box by the formula of SCHEMA.md:
    /// `Σ_i P_ii·sqr(E_i) + Σ_{i<j} (2P_ij)·(E_i·E_j)`, summed in this order.
    pub fn of_err(&self, e: &[Interval]) -> Interval {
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
