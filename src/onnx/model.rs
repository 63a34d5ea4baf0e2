//! The model file's networks as ONNX graphs and back: `export_value` / `export_policy` write
//! `ω̃` (input `[1, 2n]`) or `π̃` (input `[1, n]`) as Gemm + Relu layers with DOUBLE weights, and
//! the model's other fields (system, `α`, baseline, training) as the metadata entry
//! `dosverify.model`; `value_network` / `policy_network` recognise the network of an imported
//! file. Guarantees: an exported network imports back to the same `MlpSpec` bit for bit; an
//! `n`-input value network `ω(x)` becomes the `2n`-input `ω̃(l, u) = ω((l + u)/2)` only through
//! weights `W/2, W/2` whose halving is exact (else `W, 0`, i.e. `ω̃(l, u) = ω(l)`), so that the
//! certificate's `ω(x) = ω̃(x, x)` (first layer folded as `W[:, :n] + W[:, n:]`) is exactly the
//! file's `ω(x)`.

use super::mlp;
use super::read::Imported;
use super::write::Builder;
use crate::schema::{LayerSpec, MlpSpec, ModelFile};

/// The metadata key holding the model's other fields.
pub const META_KEY: &str = "dosverify.model";

/// The model without its networks, as JSON (the metadata entry).
pub fn metadata(model: &ModelFile) -> String {
    let mut v = serde_json::to_value(model).expect("a model serializes");
    if let Some(o) = v.as_object_mut() {
        o.remove("network");
        o.remove("policy");
    }
    serde_json::to_string(&v).expect("json")
}

/// `ω̃` of the model as an ONNX file: input `x` `[1, 2n]` (lower ends, then upper ends), output
/// `omega` `[1, 1]`.
pub fn export_value(model: &ModelFile) -> Vec<u8> {
    let n = model.system.states.len();
    let mut b = Builder::new();
    b.mlp("x", &model.network);
    b.rename_last("omega");
    b.finish(
        &[("x", vec![1, 2 * n])],
        &[("omega", vec![1, 1])],
        &[(META_KEY.into(), metadata(model))],
    )
}

/// `π̃` of the model's policy as an ONNX file (input `x` `[1, n]`, output `pi` `[1, m]`; the
/// centre and the clamp to `U` are the model format's, recorded in the metadata), or `None`
/// when the model has no policy.
pub fn export_policy(model: &ModelFile) -> Option<Vec<u8>> {
    let p = model.policy.as_ref()?;
    let (n, m) = (model.system.states.len(), model.system.inputs.len());
    let mut b = Builder::new();
    b.mlp("x", &p.network);
    b.rename_last("pi");
    let mut meta = vec![(META_KEY.into(), metadata(model))];
    meta.push(("dosverify.policy.centre".into(), p.centre.clone()));
    Some(b.finish(&[("x", vec![1, n])], &[("pi", vec![1, m])], &meta))
}

fn shapes(imp: &Imported) -> (usize, usize) {
    (imp.graph.n_inputs, imp.graph.outputs.len())
}

/// The value network `ω̃` (input `2n`) of an imported file whose network is `ω̃` itself (input
/// `2n`) or `ω(x)` (input `n`, embedded exactly; see the module note). One output.
pub fn value_network(imp: &Imported, n: usize) -> Result<(MlpSpec, &'static str), String> {
    let (nin, nout) = shapes(imp);
    if nout != 1 {
        return Err(format!(
            "a value network has one output; the graph has {nout} output elements"
        ));
    }
    if nin != n && nin != 2 * n {
        return Err(format!(
            "the graph has {nin} input elements; a value network takes the state (n = {n}) or \
             the hyper-interval embedding (2n = {})",
            2 * n
        ));
    }
    let spec = mlp::extract(imp)?;
    if nin == 2 * n {
        return Ok((spec, "hyper-interval (2n inputs, taken as is)"));
    }
    Ok(embed(spec, n))
}

/// `ω(x)` (first layer `W`, `n` columns) as `ω̃` on `(l, u)`: `[W/2, W/2]` when every halving is
/// exact, else `[W, 0]`; both fold back to exactly `W`.
pub fn embed(mut spec: MlpSpec, n: usize) -> (MlpSpec, &'static str) {
    let first = &spec.layers[0];
    let halves_exact = first.weights.iter().flatten().all(|&w| {
        let h = w * 0.5;
        w == 0.0 || (h.is_normal() && h * 2.0 == w)
    });
    let weights = first
        .weights
        .iter()
        .map(|row| {
            debug_assert_eq!(row.len(), n);
            if halves_exact {
                row.iter().chain(row.iter()).map(|&w| w * 0.5).collect()
            } else {
                row.iter()
                    .copied()
                    .chain(std::iter::repeat_n(0.0, row.len()))
                    .collect()
            }
        })
        .collect();
    spec.layers[0] = LayerSpec {
        weights,
        biases: first.biases.clone(),
    };
    let how = if halves_exact {
        "state input embedded as ω̃(l, u) = ω((l + u)/2) (weights W/2, W/2; exact)"
    } else {
        "state input embedded as ω̃(l, u) = ω(l) (weights W, 0; exact)"
    };
    (spec, how)
}

/// The policy network `π̃` (input `n`, output `m`) of an imported file.
pub fn policy_network(imp: &Imported, n: usize, m: usize) -> Result<MlpSpec, String> {
    let (nin, nout) = shapes(imp);
    if nin != n || nout != m {
        return Err(format!(
            "a policy maps the state (n = {n}) to the inputs (m = {m}); the graph has {nin} \
             input and {nout} output elements"
        ));
    }
    mlp::extract(imp)
}
