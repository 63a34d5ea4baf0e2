//! The images of a box under a C5 witness held for `s` steps — a constant input `u`, or the
//! model's policy `π` applied at every step — as in SCHEMA.md ("C5", "Held images"): `Y_0 = B`,
//! and `Y_j` is the one-step enclosure of the image of `Y_{j−1}` (natural extension ∩ mean-value
//! form about its midpoint) intersected with the chain-rule form `C_j + M_j·(B − c)` about the
//! trajectory of the box's midpoint `c` (`C_j ⊇ g^j(c)`, `M_j = J_g(Y_{j−1})·M_{j−1}`, `M_0 = I`).
//! Guarantee: `Y_j ⊇ g^j(B)` for the exact real closed loop `g` (outward-rounded arithmetic;
//! the chain rule along the segment from `c` to `x` with the interval Jacobians over the
//! enclosures, valid for the piecewise-linear policy with ReLU and clamp slopes in `[0, 1]`).
//! Why the second form: a box's enclosure iterated step by step grows with `|J|^s` (the
//! wrapping effect), while `M_j` follows `J^s`, which a stabilizing closed loop contracts.

use crate::interval::Interval;
use crate::policy::{self, Policy};
use crate::system::System;

/// A C5 witness: one constant input, or the policy.
#[derive(Clone, Copy, Debug)]
pub enum Witness<'a> {
    Const(&'a [f64]),
    Policy(&'a Policy),
}

/// One step of the closed loop under `w` over `b`: the enclosure of `g(b)` (natural ∩ mean
/// value about the midpoint) and the interval Jacobian of `g` over `b` (n×n, row-major).
pub fn step(sys: &System, w: Witness, b: &[Interval]) -> (Vec<Interval>, Vec<Interval>) {
    match w {
        Witness::Policy(p) => policy::closed_loop_image(sys, p, b),
        Witness::Const(u) => {
            let n = sys.n;
            let ui: Vec<Interval> = u.iter().map(|&v| Interval::point(v)).collect();
            let (fx, jx, _) = sys.jacobian_interval(b, &ui);
            let c: Vec<Interval> = b.iter().map(|x| Interval::point(x.mid())).collect();
            let mut fc = vec![Interval::ZERO; n];
            sys.step_interval(&c, &ui, &mut fc);
            let img = (0..n)
                .map(|i| {
                    let mut mv = fc[i];
                    for j in 0..n {
                        mv = mv + jx[i * n + j] * (b[j] - c[j]);
                    }
                    fx[i].intersect(&mv).unwrap_or(fx[i])
                })
                .collect();
            (img, jx)
        }
    }
}

/// The enclosure of `g(c)` for a point box `c`: the interval evaluation of `f(c, w(c))` alone.
fn point_image(sys: &System, w: Witness, c: &[Interval]) -> Vec<Interval> {
    let u: Vec<Interval> = match w {
        Witness::Const(u) => u.iter().map(|&v| Interval::point(v)).collect(),
        Witness::Policy(p) => p.bound(c),
    };
    let mut out = vec![Interval::ZERO; sys.n];
    sys.step_interval(c, &u, &mut out);
    out
}

/// Visit the enclosures `Y_1, …, Y_steps` of `g^j(b)` in order (module doc); `visit(j, Y_j)`
/// returns whether to go on. With one step this is exactly `step`'s image.
pub fn images(
    sys: &System,
    w: Witness,
    b: &[Interval],
    steps: usize,
    mut visit: impl FnMut(usize, &[Interval]) -> bool,
) {
    let n = sys.n;
    let c: Vec<Interval> = b.iter().map(|x| Interval::point(x.mid())).collect();
    let d: Vec<Interval> = b.iter().zip(&c).map(|(x, m)| *x - *m).collect();
    let mut y = b.to_vec();
    let mut cj = c;
    let mut mj: Vec<Interval> = (0..n * n)
        .map(|e| {
            if e / n == e % n {
                Interval::ONE
            } else {
                Interval::ZERO
            }
        })
        .collect();
    for j in 1..=steps {
        let (next, jac) = step(sys, w, &y);
        if j > 1 {
            // M_j = J_g(Y_{j−1})·M_{j−1}; C_j ⊇ g(C_{j−1}).
            let mut m2 = vec![Interval::ZERO; n * n];
            for r in 0..n {
                for k in 0..n {
                    let mut s = Interval::ZERO;
                    for l in 0..n {
                        s = s + jac[r * n + l] * mj[l * n + k];
                    }
                    m2[r * n + k] = s;
                }
            }
            mj = m2;
        } else {
            mj = jac;
        }
        // The centre is a point box at the first step: its image needs no Jacobians, which
        // would be half of a one-step reach test under the policy.
        cj = if j == 1 {
            point_image(sys, w, &cj)
        } else {
            step(sys, w, &cj).0
        };
        y = (0..n)
            .map(|i| {
                let mut cf = cj[i];
                for k in 0..n {
                    cf = cf + mj[i * n + k] * d[k];
                }
                next[i].intersect(&cf).unwrap_or(next[i])
            })
            .collect();
        if !y.iter().all(|v| v.is_finite()) || !visit(j, &y) {
            return;
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::{Rng, SeedableRng};

    #[test]
    fn the_centre_image_is_the_one_step_image_of_the_point() {
        // `images` takes the centre's first image from `point_image`; on a point box it must
        // be exactly `step`'s image (so the shortcut changes no reach test), under constant
        // inputs and under a policy.
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(11);
        let mut compared = 0usize;
        for file in [
            "examples/paper_2d.json",
            "examples/pendulum.json",
            "examples/cartpole.json",
            "examples/quadrotor2d.json",
        ] {
            let sys = System::load(std::path::Path::new(file)).expect("bundled system");
            let k: Vec<Vec<f64>> = (0..sys.m)
                .map(|_| (0..sys.n).map(|_| rng.gen_range(-2.0..2.0)).collect())
                .collect();
            let spec = crate::schema::PolicySpec {
                network: policy::train::linear_channel_network(&k, &sys.x_eq, 4, 3),
                centre: "equilibrium".into(),
            };
            let pol = Policy::from_spec(&spec, &sys).expect("shapes fit");
            for _ in 0..300 {
                let c: Vec<Interval> = sys
                    .domain
                    .iter()
                    .map(|d| Interval::point(rng.gen_range(d.lo..=d.hi)))
                    .collect();
                let u: Vec<f64> = sys
                    .input_box
                    .iter()
                    .map(|b| rng.gen_range(b.lo..=b.hi))
                    .collect();
                for w in [Witness::Const(&u), Witness::Policy(&pol)] {
                    let fast = point_image(&sys, w, &c);
                    let full = step(&sys, w, &c).0;
                    for (a, b) in fast.iter().zip(&full) {
                        assert!(a.lo == b.lo && a.hi == b.hi, "{file}: {a:?} against {b:?}");
                        compared += 1;
                    }
                }
            }
        }
        assert_eq!(
            compared,
            300 * 2 * (2 + 2 + 4 + 6),
            "every coordinate compared"
        );
    }
}
