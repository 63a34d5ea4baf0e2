//! Witness hints by linear programming (good_lp with HiGHS): at a box centre, linearize
//! `u ↦ ω(f(c, u))` and `u ↦ f(c, u)` around the best sampled input and minimize the linearized
//! value over a trust region of `U`, keeping the linearized image inside `X`. Guarantee: none —
//! the result is only a candidate; C4 re-proves it with interval bounds before using it.

use super::net::StateNet;
use crate::interval::Interval;
use crate::system::System;
use good_lp::{constraint, variable, variables, Expression, Solution, SolverModel};

/// A candidate input for the box centre `c`, or `None` if the LP is infeasible or fails.
pub fn lp_witness(
    net: &StateNet,
    sys: &System,
    c: &[f64],
    u0: &[f64],
    trust: f64,
) -> Option<Vec<f64>> {
    let n = sys.n;
    let m = sys.m;
    let (fc, _, ju) = sys.jacobian(c, u0);
    if fc.iter().any(|v| !v.is_finite()) {
        return None;
    }
    // Gradient of ω at the image point (midpoint of the point enclosure).
    let yb: Vec<Interval> = fc.iter().map(|&v| Interval::point(v)).collect();
    let grad: Vec<f64> = net
        .gradient(&net.ibp(&yb))
        .iter()
        .map(|g| g.mid())
        .collect();
    let mut vars = variables!();
    let us: Vec<_> = (0..m)
        .map(|j| {
            let b = sys.input_box[j];
            let r = trust * (b.hi - b.lo);
            vars.add(
                variable()
                    .min((u0[j] - r).max(b.lo))
                    .max((u0[j] + r).min(b.hi)),
            )
        })
        .collect();
    // d/du ω(f(c,u)) = ∇ω(y)ᵀ J_u.
    let mut obj = Expression::from(0.0);
    for j in 0..m {
        let gj: f64 = (0..n).map(|i| grad[i] * ju[i * m + j]).sum();
        obj += gj * us[j];
    }
    let mut model = vars.minimise(obj).using(good_lp::highs);
    for i in 0..n {
        let d = sys.domain[i];
        let margin = 0.01 * (d.hi - d.lo);
        let mut e = Expression::from(fc[i]);
        for j in 0..m {
            e += ju[i * m + j] * (us[j] - u0[j]);
        }
        model = model.with(constraint!(e.clone() >= d.lo + margin));
        model = model.with(constraint!(e <= d.hi - margin));
    }
    let sol = model.solve().ok()?;
    let u: Vec<f64> = us
        .iter()
        .enumerate()
        .map(|(j, v)| {
            sol.value(*v)
                .clamp(sys.input_box[j].lo, sys.input_box[j].hi)
        })
        .collect();
    u.iter().all(|v| v.is_finite()).then_some(u)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::schema::{LayerSpec, MlpSpec};

    #[test]
    fn lp_moves_towards_lower_value() {
        // ω(x) = x2 (through one ReLU-free path: a single affine layer), so the LP must pick the
        // input that lowers the next x2, i.e. the lower end of U for the paper 2-D system.
        let sys = System::load(std::path::Path::new("examples/paper_2d.json")).unwrap();
        let spec = MlpSpec {
            layers: vec![LayerSpec {
                weights: vec![vec![0.0, 0.5, 0.0, 0.5]],
                biases: vec![0.0],
            }],
        };
        let net = StateNet::new(&spec, 2).unwrap();
        let u = lp_witness(&net, &sys, &[0.1, 0.2], &[0.0], 1.0).unwrap();
        assert_eq!(u, vec![-0.5]);
        // Infeasible: the image cannot be kept in X with margin from a state far outside.
        assert!(lp_witness(&net, &sys, &[5.0, 5.0], &[0.0], 1.0).is_none());
    }
}
