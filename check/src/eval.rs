//! Direct (recursive) interval evaluation of expression trees, with forward-mode interval
//! derivatives. Guarantee: the value enclosure contains `f(v)` for every `v` in the argument box,
//! and the derivative enclosure contains every (Clarke generalized) partial derivative there.

use crate::expr::{BinOp, Expr, Func};
use crate::iv::{self, I};

/// Value enclosure over the box `vars`.
pub fn value(e: &Expr, vars: &[I]) -> I {
    match e {
        Expr::Num(v) => iv::pt(*v),
        Expr::Var(i) => vars[*i],
        Expr::Neg(a) => iv::neg(value(a, vars)),
        Expr::Bin(op, a, b) => {
            let (x, y) = (value(a, vars), value(b, vars));
            match op {
                BinOp::Add => iv::add(x, y),
                BinOp::Sub => iv::sub(x, y),
                BinOp::Mul => iv::mul(x, y),
                BinOp::Div => iv::div(x, y),
            }
        }
        Expr::PowI(a, k) => iv::powi(value(a, vars), *k),
        Expr::Pow(a, b) => iv::powf(value(a, vars), value(b, vars)),
        Expr::Call(f, args) => {
            let x = value(&args[0], vars);
            match f {
                Func::Sin => iv::sin(x),
                Func::Cos => iv::cos(x),
                Func::Tan => iv::tan(x),
                Func::Exp => iv::exp(x),
                Func::Log => iv::ln(x),
                Func::Sqrt => iv::sqrt(x),
                Func::Tanh => iv::tanh(x),
                Func::Abs => iv::abs(x),
                Func::Min => iv::min(x, value(&args[1], vars)),
                Func::Max => iv::max(x, value(&args[1], vars)),
            }
        }
    }
}

/// Value and gradient enclosures over the box `vars`.
pub fn with_grad(e: &Expr, vars: &[I]) -> (I, Vec<I>) {
    let nv = vars.len();
    let zero = || vec![iv::pt(0.0); nv];
    let scale = |g: &[I], c: I| g.iter().map(|x| iv::mul(*x, c)).collect::<Vec<_>>();
    let comb = |g: &[I], c: I, h: &[I], d: I| {
        g.iter()
            .zip(h)
            .map(|(x, y)| iv::add(iv::mul(*x, c), iv::mul(*y, d)))
            .collect::<Vec<_>>()
    };
    match e {
        Expr::Num(v) => (iv::pt(*v), zero()),
        Expr::Var(i) => {
            let mut g = zero();
            g[*i] = iv::pt(1.0);
            (vars[*i], g)
        }
        Expr::Neg(a) => {
            let (v, g) = with_grad(a, vars);
            (iv::neg(v), scale(&g, iv::pt(-1.0)))
        }
        Expr::Bin(op, a, b) => {
            let (x, gx) = with_grad(a, vars);
            let (y, gy) = with_grad(b, vars);
            match op {
                BinOp::Add => (iv::add(x, y), comb(&gx, iv::pt(1.0), &gy, iv::pt(1.0))),
                BinOp::Sub => (iv::sub(x, y), comb(&gx, iv::pt(1.0), &gy, iv::pt(-1.0))),
                BinOp::Mul => (iv::mul(x, y), comb(&gx, y, &gy, x)),
                BinOp::Div => {
                    let q = iv::div(x, y);
                    let inv = iv::div(iv::pt(1.0), y);
                    (q, comb(&gx, inv, &gy, iv::neg(iv::mul(q, inv))))
                }
            }
        }
        Expr::PowI(a, k) => {
            let (x, g) = with_grad(a, vars);
            let d = iv::mul(iv::pt(*k as f64), iv::powi(x, k - 1));
            (iv::powi(x, *k), scale(&g, d))
        }
        Expr::Pow(a, b) => {
            let (x, gx) = with_grad(a, vars);
            let (y, gy) = with_grad(b, vars);
            let r = iv::powf(x, y);
            let da = iv::mul(y, iv::powf(x, iv::sub(y, iv::pt(1.0))));
            let db = iv::mul(r, iv::ln(x));
            (r, comb(&gx, da, &gy, db))
        }
        Expr::Call(f, args) => {
            let (x, g) = with_grad(&args[0], vars);
            match f {
                Func::Min | Func::Max => {
                    let (y, gy) = with_grad(&args[1], vars);
                    let (v, first_wins, second_wins) = if *f == Func::Min {
                        (iv::min(x, y), x.hi < y.lo, y.hi < x.lo)
                    } else {
                        (iv::max(x, y), x.lo > y.hi, y.lo > x.hi)
                    };
                    let grad = if first_wins {
                        g
                    } else if second_wins {
                        gy
                    } else {
                        g.iter().zip(&gy).map(|(p, q)| iv::hull(*p, *q)).collect()
                    };
                    (v, grad)
                }
                _ => {
                    let (v, d) = match f {
                        Func::Sin => (iv::sin(x), iv::cos(x)),
                        Func::Cos => (iv::cos(x), iv::neg(iv::sin(x))),
                        Func::Tan => {
                            let t = iv::tan(x);
                            (t, iv::add(iv::pt(1.0), iv::sq(t)))
                        }
                        Func::Exp => {
                            let t = iv::exp(x);
                            (t, t)
                        }
                        Func::Log => (iv::ln(x), iv::div(iv::pt(1.0), x)),
                        Func::Sqrt => {
                            let s = iv::sqrt(x);
                            (s, iv::div(iv::pt(0.5), s))
                        }
                        Func::Tanh => {
                            let t = iv::tanh(x);
                            (t, iv::sub(iv::pt(1.0), iv::sq(t)))
                        }
                        Func::Abs => {
                            let d = if x.lo > 0.0 {
                                iv::pt(1.0)
                            } else if x.hi < 0.0 {
                                iv::pt(-1.0)
                            } else {
                                iv::mk(-1.0, 1.0)
                            };
                            (iv::abs(x), d)
                        }
                        Func::Min | Func::Max => unreachable!("handled above"),
                    };
                    (v, scale(&g, d))
                }
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::expr::parse;
    use std::collections::BTreeMap;

    #[test]
    fn encloses_samples_and_derivatives() {
        let vars = vec!["x".to_string(), "y".to_string()];
        let srcs = [
            "x + 0.1*y",
            "y + 0.1*(x + x^3 + y)",
            "sin(x)*exp(y) - max(x, y)^2",
            "sqrt(x + 3)/(y + 5) + abs(x - y) + tanh(x*y)",
        ];
        for s in srcs {
            let e = parse(s, &vars, &BTreeMap::new()).unwrap();
            let b = [iv::mk(-0.7, 0.4), iv::mk(0.1, 0.9)];
            let (v, g) = with_grad(&e, &b);
            assert_eq!(value(&e, &b), v);
            for i in 0..=10 {
                for j in 0..=10 {
                    let p = [
                        (-0.7 + 1.1 * i as f64 / 10.0).min(0.4),
                        (0.1 + 0.8 * j as f64 / 10.0).min(0.9),
                    ];
                    let pi = [iv::pt(p[0]), iv::pt(p[1])];
                    let pv = value(&e, &pi);
                    assert!(v.lo <= pv.lo && pv.hi <= v.hi, "{s} at {p:?}");
                    // Central differences, kept inside the box, against the gradient enclosure.
                    for k in 0..2 {
                        let h = 1e-6;
                        let mut a = p;
                        let mut c = p;
                        a[k] = (a[k] + h).min(b[k].hi);
                        c[k] = (c[k] - h).max(b[k].lo);
                        let fa = value(&e, &[iv::pt(a[0]), iv::pt(a[1])]).lo;
                        let fc = value(&e, &[iv::pt(c[0]), iv::pt(c[1])]).lo;
                        let fd = (fa - fc) / (a[k] - c[k]);
                        assert!(
                            g[k].lo - 1e-4 <= fd && fd <= g[k].hi + 1e-4,
                            "{s} d{k} at {p:?}: {fd} vs {:?}",
                            g[k]
                        );
                    }
                }
            }
        }
    }
}
