//! Writing ONNX files (the exporter of `export-onnx` and the graphs of `export-vnnlib`): a small
//! builder over the `prost` types. Guarantees: every float tensor is DOUBLE, so the weights in
//! the file are the model's bit for bit; inputs are DOUBLE `[1, k]` tensors; opset 17.

use super::proto::{
    attribute_proto, tensor_proto, tensor_shape_proto, type_proto, AttributeProto, GraphProto,
    ModelProto, NodeProto, OperatorSetIdProto, StringStringEntryProto, TensorProto,
    TensorShapeProto, TypeProto, ValueInfoProto,
};
use crate::schema::MlpSpec;
use prost::Message;

/// The opset the exporter writes.
pub const OPSET: i64 = 17;

/// A graph under construction; names are generated (`t0`, `t1`, …).
#[derive(Debug, Default)]
pub struct Builder {
    nodes: Vec<NodeProto>,
    inits: Vec<TensorProto>,
    next: usize,
}

pub fn attr_int(name: &str, v: i64) -> AttributeProto {
    AttributeProto {
        name: Some(name.into()),
        r#type: Some(attribute_proto::AttributeType::Int as i32),
        i: Some(v),
        ..Default::default()
    }
}

pub fn attr_float(name: &str, v: f32) -> AttributeProto {
    AttributeProto {
        name: Some(name.into()),
        r#type: Some(attribute_proto::AttributeType::Float as i32),
        f: Some(v),
        ..Default::default()
    }
}

fn value_info(name: &str, dims: &[usize]) -> ValueInfoProto {
    ValueInfoProto {
        name: Some(name.into()),
        r#type: Some(TypeProto {
            value: Some(type_proto::Value::TensorType(type_proto::Tensor {
                elem_type: Some(tensor_proto::DataType::Double as i32),
                shape: Some(TensorShapeProto {
                    dim: dims
                        .iter()
                        .map(|&d| tensor_shape_proto::Dimension {
                            value: Some(tensor_shape_proto::dimension::Value::DimValue(d as i64)),
                            ..Default::default()
                        })
                        .collect(),
                }),
            })),
            ..Default::default()
        }),
        ..Default::default()
    }
}

impl Builder {
    pub fn new() -> Builder {
        Builder::default()
    }

    fn fresh(&mut self) -> String {
        self.next += 1;
        format!("t{}", self.next - 1)
    }

    /// A DOUBLE initializer of shape `dims`.
    pub fn constant(&mut self, dims: &[usize], data: &[f64]) -> String {
        debug_assert_eq!(dims.iter().product::<usize>(), data.len());
        let name = self.fresh();
        self.inits.push(TensorProto {
            name: Some(name.clone()),
            dims: dims.iter().map(|&d| d as i64).collect(),
            data_type: Some(tensor_proto::DataType::Double as i32),
            double_data: data.to_vec(),
            ..Default::default()
        });
        name
    }

    /// A 1-D INT64 initializer (shapes, axes, slice bounds).
    pub fn ints(&mut self, data: &[i64]) -> String {
        let name = self.fresh();
        self.inits.push(TensorProto {
            name: Some(name.clone()),
            dims: vec![data.len() as i64],
            data_type: Some(tensor_proto::DataType::Int64 as i32),
            int64_data: data.to_vec(),
            ..Default::default()
        });
        name
    }

    /// A node with one output (returned).
    pub fn op(&mut self, op: &str, inputs: &[&str], attrs: Vec<AttributeProto>) -> String {
        let out = self.fresh();
        self.nodes.push(NodeProto {
            name: Some(format!("{op}_{}", self.nodes.len())),
            op_type: Some(op.into()),
            input: inputs.iter().map(|s| s.to_string()).collect(),
            output: vec![out.clone()],
            attribute: attrs,
            ..Default::default()
        });
        out
    }

    /// `x Wᵀ + b` for `x` of shape `[1, in]` (Gemm with `transB = 1`, as PyTorch writes
    /// `Linear`).
    pub fn gemm(&mut self, x: &str, w: &[Vec<f64>], b: &[f64]) -> String {
        let (nout, nin) = (w.len(), w.first().map_or(0, |r| r.len()));
        let flat: Vec<f64> = w.iter().flatten().copied().collect();
        let wn = self.constant(&[nout, nin], &flat);
        let bn = self.constant(&[nout], b);
        self.op("Gemm", &[x, &wn, &bn], vec![attr_int("transB", 1)])
    }

    /// The MLP `spec` on `x` (`[1, in]`): Gemm, then Relu after every layer but the last.
    pub fn mlp(&mut self, x: &str, spec: &MlpSpec) -> String {
        let mut h = x.to_string();
        for (l, layer) in spec.layers.iter().enumerate() {
            h = self.gemm(&h, &layer.weights, &layer.biases);
            if l + 1 < spec.layers.len() {
                h = self.op("Relu", &[&h], vec![]);
            }
        }
        h
    }

    /// Columns `[a, b)` of a `[1, k]` tensor.
    pub fn cols(&mut self, x: &str, a: usize, b: usize) -> String {
        let s = self.ints(&[a as i64]);
        let e = self.ints(&[b as i64]);
        let ax = self.ints(&[1]);
        self.op("Slice", &[x, &s, &e, &ax], vec![])
    }

    /// Concatenate `[1, k]` tensors along axis 1.
    pub fn concat(&mut self, parts: &[&str]) -> String {
        self.op("Concat", parts, vec![attr_int("axis", 1)])
    }

    /// The serialized model with these DOUBLE inputs and outputs and metadata.
    pub fn finish(
        self,
        inputs: &[(&str, Vec<usize>)],
        outputs: &[(&str, Vec<usize>)],
        metadata: &[(String, String)],
    ) -> Vec<u8> {
        let graph = GraphProto {
            name: Some("dosverify".into()),
            node: self.nodes,
            initializer: self.inits,
            input: inputs.iter().map(|(n, d)| value_info(n, d)).collect(),
            output: outputs.iter().map(|(n, d)| value_info(n, d)).collect(),
            ..Default::default()
        };
        let model = ModelProto {
            ir_version: Some(8),
            producer_name: Some("dosverify".into()),
            producer_version: Some(crate::TOOL_VERSION.into()),
            opset_import: vec![OperatorSetIdProto {
                domain: Some(String::new()),
                version: Some(OPSET),
            }],
            graph: Some(graph),
            metadata_props: metadata
                .iter()
                .map(|(k, v)| StringStringEntryProto {
                    key: Some(k.clone()),
                    value: Some(v.clone()),
                })
                .collect(),
            ..Default::default()
        };
        model.encode_to_vec()
    }

    /// Rename the last node's output to `name` (graph outputs get readable names).
    pub fn rename_last(&mut self, name: &str) {
        if let Some(n) = self.nodes.last_mut() {
            n.output = vec![name.to_string()];
        }
    }
}
