//! Recognising a plain ReLU MLP (the model format's `MlpSpec`) in an imported scalar graph, as
//! PyTorch exports one (Gemm, or MatMul + Add; Relu, LeakyRelu, Sub, Neg, Constant; clamps with
//! Relu, Min, Max or Clip). Guarantees: the returned MLP computes exactly, in real arithmetic,
//! the graph's function: `LeakyRelu`, `max(z, c)` and `min(z, c)` are rewritten into ReLUs by
//! identities (`max(z, αz) = relu(z) − α·relu(−z)`, `max(z, c) = c + relu(z − c)`,
//! `min(z, c) = c − relu(c − z)`), and affine maps are composed only when every product and sum
//! of the composition is exact in f64 (checked by error-free transformations); anything else is
//! an error naming the ONNX node.

use super::read::Imported;
use crate::graph::{Id, Prim};
use crate::interval::Interval;
use crate::schema::{LayerSpec, MlpSpec};
use std::collections::BTreeMap;

/// An affine form over basis elements (graph inputs and ReLU outputs, by node id).
#[derive(Clone, Debug, Default, PartialEq)]
struct Form {
    terms: BTreeMap<Id, f64>,
    bias: f64,
}

/// `a·b` if it is exact in f64 (TwoProduct by a fused multiply-add; not trusted near
/// underflow, where the error term may not be representable).
fn exact_mul(a: f64, b: f64) -> Option<f64> {
    if a == 0.0 || b == 0.0 {
        return Some(0.0);
    }
    let p = a * b;
    if !p.is_finite() || p.abs() < f64::MIN_POSITIVE * 9007199254740992.0 {
        return None;
    }
    (a.mul_add(b, -p) == 0.0).then_some(p)
}

/// `a + b` if it is exact in f64 (TwoSum).
fn exact_add(a: f64, b: f64) -> Option<f64> {
    let s = a + b;
    let bb = s - a;
    let e = (a - (s - bb)) + (b - bb);
    (s.is_finite() && e == 0.0).then_some(s)
}

fn point(c: Interval) -> Option<f64> {
    c.is_point().then_some(c.lo)
}

/// What the rewrite of one graph node is: an affine form, or a new ReLU of an affine form.
struct Net {
    forms: Vec<Form>,
    /// Per basis id: its layer (inputs 0, a ReLU one more than its argument).
    layer: BTreeMap<Id, usize>,
    /// ReLU basis elements: their argument forms (new ids beyond the graph for rewritten ones).
    relu_arg: BTreeMap<Id, Form>,
    next: Id,
}

impl Net {
    fn depth(&self, f: &Form) -> Option<usize> {
        f.terms.keys().map(|k| self.layer[k]).max()
    }

    fn relu(&mut self, arg: Form, what: &dyn Fn() -> String) -> Result<Form, String> {
        let d = match self.depth(&arg) {
            None => {
                // A ReLU of a constant is a constant.
                return Ok(Form {
                    terms: BTreeMap::new(),
                    bias: arg.bias.max(0.0),
                });
            }
            Some(d) => d,
        };
        if arg.terms.keys().any(|k| self.layer[k] != d) {
            return Err(format!(
                "{}: a ReLU whose argument mixes layers (a skip connection) is not a plain MLP",
                what()
            ));
        }
        let id = self.next;
        self.next += 1;
        self.layer.insert(id, d + 1);
        self.relu_arg.insert(id, arg);
        Ok(Form {
            terms: BTreeMap::from([(id, 1.0)]),
            bias: 0.0,
        })
    }
}

/// `Σ w_k·f_k + b`, exactly or not at all.
fn combine(parts: &[(f64, &Form)], bias: f64) -> Option<Form> {
    let mut out = Form {
        terms: BTreeMap::new(),
        bias,
    };
    for (w, f) in parts {
        out.bias = exact_add(out.bias, exact_mul(*w, f.bias)?)?;
        for (k, c) in &f.terms {
            let p = exact_mul(*w, *c)?;
            let e = out.terms.entry(*k).or_insert(0.0);
            *e = exact_add(*e, p)?;
        }
    }
    out.terms.retain(|_, c| *c != 0.0);
    Some(out)
}

/// The MLP of the graph's outputs (all of one depth), over its `n_inputs` inputs.
pub fn extract(imp: &Imported) -> Result<MlpSpec, String> {
    let g = &imp.graph;
    let mut net = Net {
        forms: Vec::with_capacity(g.nodes.len()),
        layer: BTreeMap::new(),
        relu_arg: BTreeMap::new(),
        next: g.nodes.len() as Id,
    };
    let inexact = |k: usize| {
        format!(
            "{}: composing this node into the affine layer is not exact in f64 (the imported MLP \
             would differ from the file's network)",
            imp.label_of(k as Id)
        )
    };
    for (k, p) in g.nodes.iter().enumerate() {
        let what = || imp.label_of(k as Id);
        let single = |c: f64, f: &Form| combine(&[(c, f)], 0.0);
        let f = match p {
            Prim::Input(_) => {
                net.layer.insert(k as Id, 0);
                Form {
                    terms: BTreeMap::from([(k as Id, 1.0)]),
                    bias: 0.0,
                }
            }
            Prim::Const(c) => Form {
                terms: BTreeMap::new(),
                bias: point(*c).ok_or_else(|| inexact(k))?,
            },
            Prim::Linear { terms, bias } => {
                let mut parts = Vec::with_capacity(terms.len());
                for (j, w) in terms {
                    parts.push((
                        point(*w).ok_or_else(|| inexact(k))?,
                        &net.forms[*j as usize],
                    ));
                }
                combine(&parts, point(*bias).ok_or_else(|| inexact(k))?)
                    .ok_or_else(|| inexact(k))?
            }
            Prim::Relu(a) => net.relu(net.forms[*a as usize].clone(), &what)?,
            Prim::LeakyRelu(a, al) => {
                let z = net.forms[*a as usize].clone();
                let pos = net.relu(z.clone(), &what)?;
                let negz = single(-1.0, &z).ok_or_else(|| inexact(k))?;
                let neg = net.relu(negz, &what)?;
                combine(&[(1.0, &pos), (-al, &neg)], 0.0).ok_or_else(|| inexact(k))?
            }
            Prim::MaxC(a, c) => {
                let z = net.forms[*a as usize].clone();
                let sh = combine(&[(1.0, &z)], -c).ok_or_else(|| inexact(k))?;
                let r = net.relu(sh, &what)?;
                combine(&[(1.0, &r)], *c).ok_or_else(|| inexact(k))?
            }
            Prim::MinC(a, c) => {
                let z = net.forms[*a as usize].clone();
                let sh = combine(&[(-1.0, &z)], *c).ok_or_else(|| inexact(k))?;
                let r = net.relu(sh, &what)?;
                combine(&[(-1.0, &r)], *c).ok_or_else(|| inexact(k))?
            }
            Prim::Mul(..) | Prim::Sqr(_) | Prim::Sin(_) | Prim::Cos(_) => {
                return Err(format!(
                    "{}: a product or a trigonometric function is not part of a ReLU MLP",
                    what()
                ))
            }
        };
        net.forms.push(f);
    }
    let outs: Vec<Form> = g
        .outputs
        .iter()
        .map(|&o| net.forms[o as usize].clone())
        .collect();
    let depth = outs.iter().filter_map(|f| net.depth(f)).max().unwrap_or(0);
    for (o, f) in g.outputs.iter().zip(&outs) {
        if f.terms.keys().any(|k| net.layer[k] != depth) {
            return Err(format!(
                "{}: the outputs mix layers of the network (a skip connection), which is not a \
                 plain MLP",
                imp.label_of(*o)
            ));
        }
    }
    // The used basis elements of each layer, from the outputs down.
    let mut used: Vec<Vec<Id>> = vec![Vec::new(); depth + 1];
    used[0] = (0..g.n_inputs as Id).collect();
    let mut want: Vec<Id> = outs.iter().flat_map(|f| f.terms.keys().copied()).collect();
    for d in (1..=depth).rev() {
        want.sort_unstable();
        want.dedup();
        used[d] = want.clone();
        want = want
            .iter()
            .flat_map(|k| net.relu_arg[k].terms.keys().copied().collect::<Vec<_>>())
            .collect();
    }
    if used.iter().skip(1).any(|l| l.is_empty()) {
        return Err("a hidden layer of the MLP has no neuron that reaches the outputs".into());
    }
    let row = |f: &Form, basis: &[Id]| -> Vec<f64> {
        basis
            .iter()
            .map(|k| f.terms.get(k).copied().unwrap_or(0.0))
            .collect()
    };
    let mut layers = Vec::with_capacity(depth + 1);
    for d in 1..=depth {
        let args: Vec<&Form> = used[d].iter().map(|k| &net.relu_arg[k]).collect();
        layers.push(LayerSpec {
            weights: args.iter().map(|f| row(f, &used[d - 1])).collect(),
            biases: args.iter().map(|f| f.bias).collect(),
        });
    }
    layers.push(LayerSpec {
        weights: outs.iter().map(|f| row(f, &used[depth])).collect(),
        biases: outs.iter().map(|f| f.bias).collect(),
    });
    Ok(MlpSpec { layers })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn exactness_checks() {
        assert_eq!(exact_mul(0.5, 3.0), Some(1.5));
        assert_eq!(exact_mul(0.1, 3.0), None);
        assert_eq!(exact_add(0.1, 0.0), Some(0.1));
        assert_eq!(exact_add(0.1, 0.2), None);
        assert_eq!(exact_add(1.0, 2.0), Some(3.0));
    }
}
