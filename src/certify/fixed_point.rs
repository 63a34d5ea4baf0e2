//! The equilibrium a certificate is about: the centre box `B̂` and its fixed-point proof
//! (SCHEMA.md, "The equilibrium and the centre box"). Guarantee: `FixedPoint::Exact` is returned
//! only when `f(x*, u*)` evaluates to the point `x*` in outward-rounded interval arithmetic, and
//! `FixedPoint::Krawczyk` only when `x* ∈ B̂ ⊆ X` and the Krawczyk test of `F(x) = g(x) − x`,
//! `g(x) = f(x, u* + K(x − x*))`, passes on `B̂` in outward-rounded interval arithmetic with a
//! margin (`K(B̂)` inside `B̂` shrunk by an eighth of its width on each side), so that the
//! checker, rounding differently in the last ulps, still sees `K(B̂) ⊆ interior(B̂)`. The
//! preconditioner `Y ≈ J_F(x*)⁻¹ = (J_g(x*) − I)⁻¹` is an f64 hint.

use crate::interval::{round, Interval};
use crate::quadratic::LinearFeedback;
use crate::schema::FixedPoint;
use crate::system::System;
use nalgebra::DMatrix;

/// The centre box and how it is proved to hold the equilibrium.
#[derive(Clone, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Centre {
    pub centre: Vec<Interval>,
    pub fixed_point: FixedPoint,
    /// `K(B̂)` of the Krawczyk test (the point box for `Exact`).
    pub image: Vec<Interval>,
    /// Boxes tried before the test passed (1 for the first box, 0 for `Exact`).
    pub attempts: usize,
}

impl Centre {
    /// Largest width of the centre box (0 for an exact equilibrium).
    pub fn width(&self) -> f64 {
        self.centre.iter().map(|c| c.width()).fold(0.0, f64::max)
    }

    /// One line for the console: the method, `B̂` and its width.
    pub fn describe(&self) -> String {
        describe(&self.centre, &self.fixed_point)
    }
}

/// One line for the console about a centre box and its proof: the method, `B̂` and its width.
pub fn describe(centre: &[Interval], fp: &FixedPoint) -> String {
    let b: Vec<String> = centre
        .iter()
        .map(|c| format!("[{:e}, {:e}]", c.lo, c.hi))
        .collect();
    let width = centre.iter().map(|c| c.width()).fold(0.0, f64::max);
    match fp {
        FixedPoint::Exact => format!(
            "exact (f(x*, u*) = x* in interval arithmetic), B̂ = [x*, x*] = [{}]",
            b.join(", ")
        ),
        FixedPoint::Krawczyk { .. } => format!(
            "Krawczyk: unique equilibrium x̂ in B̂ = [{}], width {width:.2e}",
            b.join(", ")
        ),
    }
}

/// How many times the Krawczyk box is grown (by 8×) before giving up.
const GROW_ATTEMPTS: usize = 8;
/// Initial half-width of the box in units of `ε·(1 + |x*|∞)`.
const START_ULPS: f64 = 256.0;

/// The centre box of `sys`'s equilibrium for the closed loop with gain `k` (m×n; empty for an
/// autonomous system): the point box when `f(x*, u*) = x*` is exact in interval arithmetic,
/// else a tiny Krawczyk box. Errors say why no box could be proved.
pub fn prove_centre(sys: &System, k: &[Vec<f64>]) -> Result<Centre, String> {
    let n = sys.n;
    let xi: Vec<Interval> = sys.x_eq.iter().map(|&v| Interval::point(v)).collect();
    let ui: Vec<Interval> = sys.u_eq.iter().map(|&v| Interval::point(v)).collect();
    let mut fe = vec![Interval::ZERO; n];
    sys.step_interval(&xi, &ui, &mut fe);
    if fe.iter().zip(&xi).all(|(a, b)| a == b) {
        return Ok(Centre {
            centre: xi.clone(),
            fixed_point: FixedPoint::Exact,
            image: xi,
            attempts: 0,
        });
    }
    let fb = LinearFeedback::new(k, &sys.x_eq, &sys.u_eq);
    // Y ≈ (J_g(x*) − I)⁻¹ in f64 (a hint).
    let (fx, jx, ju) = sys.jacobian(&sys.x_eq, &sys.u_eq);
    let m = sys.m;
    let mut jf = DMatrix::<f64>::zeros(n, n);
    for i in 0..n {
        for j in 0..n {
            let mut s = jx[i * n + j];
            for l in 0..m {
                s += ju[i * m + l] * fb.k[l][j];
            }
            jf[(i, j)] = s - if i == j { 1.0 } else { 0.0 };
        }
    }
    let y = jf
        .clone()
        .try_inverse()
        .filter(|y| y.iter().all(|v| v.is_finite()))
        .ok_or_else(|| {
            "the closed-loop Jacobian at x* has the eigenvalue 1 (J_g − I is singular), so the \
         Krawczyk test cannot isolate the equilibrium"
                .to_string()
        })?;
    let yv: Vec<Vec<f64>> = (0..n)
        .map(|i| (0..n).map(|j| y[(i, j)]).collect())
        .collect();
    // The Newton correction Y·F(x*) sizes the box.
    let resid: Vec<f64> = fx.iter().zip(&sys.x_eq).map(|(a, b)| a - b).collect();
    let scale = 1.0 + sys.x_eq.iter().map(|v| v.abs()).fold(0.0, f64::max);
    let mut r: Vec<f64> = (0..n)
        .map(|i| {
            let d: f64 = (0..n).map(|j| (yv[i][j] * resid[j]).abs()).sum();
            (START_ULPS * f64::EPSILON * scale).max(16.0 * d)
        })
        .collect();
    let mut last = String::new();
    for attempt in 1..=GROW_ATTEMPTS {
        let b: Vec<Interval> = (0..n)
            .map(|i| {
                Interval::new(
                    round::sub_down(sys.x_eq[i], r[i]),
                    round::add_up(sys.x_eq[i], r[i]),
                )
            })
            .collect();
        if !b.iter().zip(&sys.domain).all(|(c, d)| c.subset_of(d)) {
            return Err(format!(
                "the Krawczyk box around x* (half-widths {r:?}) leaves X before the test passes ({last})"
            ));
        }
        match krawczyk(sys, &fb, &b, &yv) {
            Ok(image) => {
                return Ok(Centre {
                    centre: b,
                    fixed_point: FixedPoint::Krawczyk { y: yv },
                    image,
                    attempts: attempt,
                })
            }
            Err(e) => last = e,
        }
        for v in &mut r {
            *v *= 8.0;
        }
    }
    Err(format!(
        "f(x*, u*) = x* is not exact in floating point and the Krawczyk test fails on every box \
         tried around x* ({last})"
    ))
}

/// The Krawczyk operator of SCHEMA.md on `b` (the checker's operation order), required inside
/// `b` with the margin of the module note. Returns `K(B̂)`.
pub fn krawczyk(
    sys: &System,
    fb: &LinearFeedback,
    b: &[Interval],
    y: &[Vec<f64>],
) -> Result<Vec<Interval>, String> {
    let (n, m) = (sys.n, sys.m);
    let xti: Vec<Interval> = b.iter().map(|v| Interval::point(v.mid())).collect();
    let ut = fb.bound(&xti);
    let mut gx = vec![Interval::ZERO; n];
    sys.step_interval(&xti, &ut, &mut gx);
    let fx: Vec<Interval> = (0..n).map(|i| gx[i] - xti[i]).collect();
    let ub = fb.bound(b);
    let (value, jx, ju) = sys.jacobian_interval(b, &ub);
    let mut jf = vec![Interval::ZERO; n * n];
    for i in 0..n {
        for k in 0..n {
            let mut v = jx[i * n + k];
            for j in 0..m {
                v = v + ju[i * m + j] * Interval::point(fb.k[j][k]);
            }
            if i == k {
                v = v - Interval::ONE;
            }
            jf[i * n + k] = v;
        }
    }
    if fx.iter().chain(&value).chain(&jf).any(|v| !v.is_finite()) {
        return Err("the closed loop or its Jacobian is unbounded on the box".into());
    }
    let mut kb = vec![Interval::ZERO; n];
    for i in 0..n {
        let mut s = xti[i];
        for j in 0..n {
            s = s - Interval::point(y[i][j]) * fx[j];
        }
        for k in 0..n {
            let mut c = if i == k {
                Interval::ONE
            } else {
                Interval::ZERO
            };
            for j in 0..n {
                c = c - Interval::point(y[i][j]) * jf[j * n + k];
            }
            s = s + c * (b[k] - xti[k]);
        }
        kb[i] = s;
    }
    for i in 0..n {
        let w = b[i].hi - b[i].lo;
        let (lo, hi) = (b[i].lo + 0.125 * w, b[i].hi - 0.125 * w);
        if !(kb[i].lo > lo && kb[i].hi < hi) {
            return Err(format!(
                "K(B̂)[{i}] = [{:e}, {:e}] is not well inside B̂[{i}] = [{:e}, {:e}]",
                kb[i].lo, kb[i].hi, b[i].lo, b[i].hi
            ));
        }
    }
    Ok(kb)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn sys(x: &str, u: &str) -> System {
        let text = format!(
            r#"{{"states": ["x1", "x2"], "inputs": ["u"], "params": {{"dt": 0.1}},
                "dynamics": ["x1 + dt*x2", "x2 + dt*(x1 + x1^3 + x2 + u)"],
                "input_box": [[-0.5, 0.5]], "domain": [[-1, 1], [-1, 1]],
                "equilibrium": {{"x": {x}, "u": {u}}}}}"#
        );
        System::from_spec(serde_json::from_str(&text).unwrap(), "t.json").unwrap()
    }

    const K: [[f64; 2]; 1] = [[-3.0, -2.5]];

    fn k() -> Vec<Vec<f64>> {
        K.iter().map(|r| r.to_vec()).collect()
    }

    #[test]
    fn binary_fractions_are_exact() {
        let c = prove_centre(&sys("[0.25, 0]", "[-0.265625]"), &k()).unwrap();
        assert_eq!(c.fixed_point, FixedPoint::Exact);
        assert_eq!(c.centre, vec![Interval::point(0.25), Interval::ZERO]);
        assert_eq!(c.width(), 0.0);
    }

    #[test]
    fn decimal_equilibria_get_a_tiny_krawczyk_box() {
        let s = sys("[0.2, 0]", "[-0.208]");
        let c = prove_centre(&s, &k()).unwrap();
        let FixedPoint::Krawczyk { y } = &c.fixed_point else {
            panic!("{c:?}")
        };
        assert!(c.width() > 0.0 && c.width() < 1e-12, "{}", c.width());
        assert!(c.centre.iter().zip(&s.x_eq).all(|(b, x)| b.contains(*x)));
        // K(B̂) is well inside B̂, and a negated preconditioner does not contract.
        assert!(c.image.iter().zip(&c.centre).all(|(k, b)| k.subset_of(b)));
        let fb = LinearFeedback::new(&k(), &s.x_eq, &s.u_eq);
        let neg: Vec<Vec<f64>> = y.iter().map(|r| r.iter().map(|v| -v).collect()).collect();
        assert!(krawczyk(&s, &fb, &c.centre, &neg).is_err());
        assert!(c.describe().contains("Krawczyk") && c.describe().contains("width"));
    }

    #[test]
    fn eigenvalue_one_is_a_clear_error() {
        // g(x) = x + 1e-30·sin(x): not exact at 0.5, and J_g − I = 0 in f64.
        let text = r#"{"states": ["x1"], "dynamics": ["x1 + 1e-30*sin(x1)"],
                       "domain": [[-1, 1]], "equilibrium": {"x": [0.5], "u": []}}"#;
        let s = System::from_spec(serde_json::from_str(text).unwrap(), "t.json").unwrap();
        let e = prove_centre(&s, &[]).unwrap_err();
        assert!(e.contains("eigenvalue 1"), "{e}");
        // At 0 it is exact (sin(0) = 0 exactly).
        let mut s0 = s.clone();
        s0.x_eq = vec![0.0];
        assert_eq!(
            prove_centre(&s0, &[]).unwrap().fixed_point,
            FixedPoint::Exact
        );
    }
}
