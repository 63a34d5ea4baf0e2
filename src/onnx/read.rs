//! Reading an ONNX file into the scalar graph of `crate::graph`: every shape is fixed at import
//! (symbolic input dimensions are taken as 1, the batch of one of VNN-COMP; `Shape`, `Gather`,
//! `Reshape`, … on shapes are evaluated), constants are folded in interval arithmetic (exact
//! points stay points), and each tensor operator becomes scalar primitives. Guarantees: the
//! graph computes, over the reals, the function the file denotes (float precision casts are
//! identities: the network is verified over the reals, as VNN-COMP tools do); whatever cannot
//! be mapped is an `InputError` naming the node (`graph.node[i]`, its name and op) or the input;
//! files above `MAX_FILE_BYTES`, tensors above `tensor::MAX_ELEMS` elements and graphs above
//! `MAX_NODES` nodes / `MAX_TERMS` linear terms are refused before they are allocated.

use super::proto::{
    tensor_proto, tensor_shape_proto, type_proto, AttributeProto, ModelProto, NodeProto,
    TensorProto,
};
use super::tensor::{axis, broadcast_shape, numel, strides, Tensor, Val, MAX_ELEMS};
use crate::error::InputError;
use crate::graph::{Graph, Id, Prim};
use crate::interval::Interval;
use prost::Message;
use std::collections::HashMap;
use std::path::Path;

/// The largest ONNX file read (bytes).
pub const MAX_FILE_BYTES: u64 = 256 << 20;
/// The largest scalar graph built (nodes).
pub const MAX_NODES: usize = 1 << 22;
/// The most linear terms (weights) all nodes of the scalar graph may hold together.
pub const MAX_TERMS: usize = 1 << 24;

/// The ops the importer maps.
pub const SUPPORTED_OPS: &[&str] = &[
    "Add",
    "Cast",
    "Clip",
    "Concat",
    "Constant",
    "ConstantOfShape",
    "Cos",
    "Div",
    "Flatten",
    "Gather",
    "Gemm",
    "Identity",
    "LeakyRelu",
    "MatMul",
    "Max",
    "Min",
    "Mul",
    "Neg",
    "ReduceSum",
    "Relu",
    "Reshape",
    "Shape",
    "Sin",
    "Slice",
    "Squeeze",
    "Sub",
    "Transpose",
    "Unsqueeze",
];

/// An imported network.
#[derive(Clone, Debug)]
pub struct Imported {
    /// The file (for messages).
    pub file: String,
    pub graph: Graph,
    /// Graph inputs (name, static shape), concatenated in this order into the graph's inputs.
    pub inputs: Vec<(String, Vec<usize>)>,
    /// Graph outputs (name, shape), concatenated in this order into the graph's outputs.
    pub outputs: Vec<(String, Vec<usize>)>,
    /// Per scalar node: the ONNX node that created it (`None` for inputs).
    pub origin: Vec<Option<u32>>,
    /// Per ONNX node: `graph.node[i]` with its name and op, for messages.
    pub labels: Vec<String>,
    /// `metadata_props` of the model.
    pub metadata: Vec<(String, String)>,
}

impl Imported {
    /// The label of the ONNX node that made scalar node `id` (or "a graph input").
    pub fn label_of(&self, id: Id) -> String {
        match self.origin.get(id as usize).copied().flatten() {
            Some(k) => self.labels[k as usize].clone(),
            None => "a graph input".into(),
        }
    }
    /// The metadata value under `key`.
    pub fn meta(&self, key: &str) -> Option<&str> {
        self.metadata
            .iter()
            .find(|(k, _)| k == key)
            .map(|(_, v)| v.as_str())
    }
}

/// Read and import an ONNX file (size-checked before it is read).
pub fn read(path: &Path) -> Result<Imported, InputError> {
    let file = path.display().to_string();
    let len = std::fs::metadata(path)
        .map_err(|e| InputError::new(&file, "", format!("cannot read: {e}")))?
        .len();
    if len > MAX_FILE_BYTES {
        return Err(InputError::new(
            &file,
            "",
            format!("the file has {len} bytes, more than the limit of {MAX_FILE_BYTES}"),
        ));
    }
    let bytes =
        std::fs::read(path).map_err(|e| InputError::new(&file, "", format!("cannot read: {e}")))?;
    decode(&bytes, &file)
}

/// Import an ONNX model from its bytes (`file` names it in messages).
pub fn decode(bytes: &[u8], file: &str) -> Result<Imported, InputError> {
    if bytes.len() as u64 > MAX_FILE_BYTES {
        return Err(InputError::new(
            file,
            "",
            "the model exceeds the size limit",
        ));
    }
    let model = ModelProto::decode(bytes)
        .map_err(|e| InputError::new(file, "", format!("not an ONNX model (protobuf: {e})")))?;
    lower(&model, file)
}

/// `Ok` or the error naming `field`.
fn at<T>(r: Result<T, String>, file: &str, field: &str) -> Result<T, InputError> {
    r.map_err(|m| InputError::new(file, field, m))
}

fn dtype_name(t: i32) -> String {
    tensor_proto::DataType::try_from(t)
        .map(|d| d.as_str_name().to_string())
        .unwrap_or_else(|_| format!("type {t}"))
}

/// Import a decoded model.
pub fn lower(model: &ModelProto, file: &str) -> Result<Imported, InputError> {
    let graph = model
        .graph
        .as_ref()
        .ok_or_else(|| InputError::new(file, "graph", "the model has no graph"))?;
    let mut cx = Ctx {
        g: Graph::default(),
        origin: Vec::new(),
        cur: None,
        vals: HashMap::new(),
        terms: 0,
    };
    for (i, t) in graph.initializer.iter().enumerate() {
        let field = format!("graph.initializer[{i}] \"{}\"", t.name());
        let v = at(tensor_of(t), file, &field)?;
        cx.vals.insert(t.name().to_string(), v);
    }
    // Inputs: graph inputs that are not initializers, their elements in order.
    let mut inputs = Vec::new();
    let mut n_inputs = 0usize;
    for (i, vi) in graph.input.iter().enumerate() {
        if cx.vals.contains_key(vi.name()) {
            continue;
        }
        let field = format!("graph.input[{i}] \"{}\"", vi.name());
        let shape = at(input_shape(vi), file, &field)?;
        let n = at(numel(&shape), file, &field)?;
        inputs.push((vi.name().to_string(), shape, n_inputs, n));
        n_inputs += n;
    }
    if n_inputs > MAX_NODES {
        return Err(InputError::new(
            file,
            "graph.input",
            "too many input elements",
        ));
    }
    cx.g = Graph::with_inputs(n_inputs);
    cx.origin = vec![None; n_inputs];
    for (name, shape, start, n) in &inputs {
        let ids = (*start as Id..(*start + *n) as Id).collect();
        cx.vals
            .insert(name.clone(), Val::S(Tensor::new(shape.clone(), ids)));
    }
    let labels: Vec<String> = graph
        .node
        .iter()
        .enumerate()
        .map(|(i, n)| format!("graph.node[{i}] \"{}\" (op {})", n.name(), n.op_type()))
        .collect();
    for (i, n) in graph.node.iter().enumerate() {
        cx.cur = Some(i as u32);
        let field = format!("graph.node[{i}]");
        let what = format!("node \"{}\" (op {})", n.name(), n.op_type());
        let mut ins = Vec::with_capacity(n.input.len());
        for name in &n.input {
            if name.is_empty() {
                ins.push(None);
                continue;
            }
            match cx.vals.get(name) {
                Some(v) => ins.push(Some(v.clone())),
                None => {
                    return Err(InputError::new(
                        file,
                        field,
                        format!("{what}: input \"{name}\" is not defined before this node"),
                    ))
                }
            }
        }
        let outs = cx
            .node(n, ins)
            .map_err(|m| InputError::new(file, &field, format!("{what}: {m}")))?;
        if outs.len() < n.output.len() {
            return Err(InputError::new(
                file,
                field,
                format!("{what}: {} outputs are not supported", n.output.len()),
            ));
        }
        for (name, v) in n.output.iter().zip(outs) {
            if !name.is_empty() {
                cx.vals.insert(name.clone(), v);
            }
        }
    }
    cx.cur = None;
    let mut outputs = Vec::new();
    for (i, vo) in graph.output.iter().enumerate() {
        let field = format!("graph.output[{i}] \"{}\"", vo.name());
        let v = cx.vals.get(vo.name()).cloned().ok_or_else(|| {
            InputError::new(file, &field, "the output is not computed by any node")
        })?;
        let ids: Vec<Id> = match v {
            Val::S(t) => t.data,
            Val::F(t) => {
                let mut ids = Vec::new();
                for c in t.data {
                    ids.push(at(cx.push(Prim::Const(c)), file, &field)?);
                }
                ids
            }
            Val::I(_) => {
                return Err(InputError::new(
                    file,
                    field,
                    "the output is an integer tensor (float outputs only)",
                ))
            }
        };
        outputs.push((vo.name().to_string(), v_shape(&cx.vals[vo.name()])));
        cx.g.outputs.extend(ids);
    }
    if cx.g.outputs.is_empty() {
        return Err(InputError::new(
            file,
            "graph.output",
            "the graph has no output",
        ));
    }
    Ok(Imported {
        file: file.to_string(),
        graph: cx.g,
        inputs: inputs.into_iter().map(|(n, s, _, _)| (n, s)).collect(),
        outputs,
        origin: cx.origin,
        labels,
        metadata: model
            .metadata_props
            .iter()
            .map(|p| (p.key().to_string(), p.value().to_string()))
            .collect(),
    })
}

fn v_shape(v: &Val) -> Vec<usize> {
    v.shape().to_vec()
}

/// The static shape of a graph input (symbolic dimensions are 1); a non-float input is an
/// error.
fn input_shape(vi: &super::proto::ValueInfoProto) -> Result<Vec<usize>, String> {
    let tt = match vi.r#type.as_ref().and_then(|t| t.value.as_ref()) {
        Some(type_proto::Value::TensorType(tt)) => tt,
        _ => return Err("the input is not a tensor".into()),
    };
    let et = tt.elem_type();
    if et != tensor_proto::DataType::Float as i32 && et != tensor_proto::DataType::Double as i32 {
        return Err(format!(
            "the input has element type {} (only FLOAT and DOUBLE inputs are read)",
            dtype_name(et)
        ));
    }
    let shape = tt
        .shape
        .as_ref()
        .ok_or("the input has no shape (a static shape is needed)")?;
    let mut out = Vec::new();
    for (k, d) in shape.dim.iter().enumerate() {
        match &d.value {
            Some(tensor_shape_proto::dimension::Value::DimValue(v)) if *v > 0 => {
                out.push(usize::try_from(*v).map_err(|_| format!("dimension {k} is too large"))?)
            }
            Some(tensor_shape_proto::dimension::Value::DimValue(v)) => {
                return Err(format!(
                    "dimension {k} is {v} (dimensions must be positive)"
                ))
            }
            // A symbolic (batch) dimension: one sample.
            Some(tensor_shape_proto::dimension::Value::DimParam(_)) | None => out.push(1),
        }
    }
    Ok(out)
}

/// Decode an initializer or attribute tensor (size-checked first).
pub fn tensor_of(t: &TensorProto) -> Result<Val, String> {
    if t.data_location() == tensor_proto::DataLocation::External {
        return Err("tensors stored in external files are not supported".into());
    }
    if t.segment.is_some() {
        return Err("segmented tensors are not supported".into());
    }
    let mut shape = Vec::with_capacity(t.dims.len());
    for &d in &t.dims {
        if d < 0 {
            return Err(format!("negative dimension {d}"));
        }
        shape.push(usize::try_from(d).map_err(|_| "dimension too large".to_string())?);
    }
    let n = numel(&shape)?;
    let raw = t.raw_data.as_deref();
    let dt = t.data_type();
    let bad_len = |got: usize| format!("holds {got} values for {n} elements of shape {shape:?}");
    use tensor_proto::DataType as D;
    let val = match D::try_from(dt) {
        Ok(D::Float) => {
            let v: Vec<f64> = match raw {
                Some(r) => {
                    if r.len() != 4 * n {
                        return Err(bad_len(r.len() / 4));
                    }
                    r.chunks_exact(4)
                        .map(|c| f32::from_le_bytes([c[0], c[1], c[2], c[3]]) as f64)
                        .collect()
                }
                None => {
                    if t.float_data.len() != n {
                        return Err(bad_len(t.float_data.len()));
                    }
                    t.float_data.iter().map(|&x| x as f64).collect()
                }
            };
            Val::F(Tensor::new(shape, points(&v)?))
        }
        Ok(D::Double) => {
            let v: Vec<f64> = match raw {
                Some(r) => {
                    if r.len() != 8 * n {
                        return Err(bad_len(r.len() / 8));
                    }
                    r.chunks_exact(8)
                        .map(|c| f64::from_le_bytes(c.try_into().expect("8 bytes")))
                        .collect()
                }
                None => {
                    if t.double_data.len() != n {
                        return Err(bad_len(t.double_data.len()));
                    }
                    t.double_data.clone()
                }
            };
            Val::F(Tensor::new(shape, points(&v)?))
        }
        Ok(D::Int64) => {
            let v: Vec<i64> = match raw {
                Some(r) => {
                    if r.len() != 8 * n {
                        return Err(bad_len(r.len() / 8));
                    }
                    r.chunks_exact(8)
                        .map(|c| i64::from_le_bytes(c.try_into().expect("8 bytes")))
                        .collect()
                }
                None => {
                    if t.int64_data.len() != n {
                        return Err(bad_len(t.int64_data.len()));
                    }
                    t.int64_data.clone()
                }
            };
            Val::I(Tensor::new(shape, v))
        }
        Ok(D::Int32) => {
            let v: Vec<i64> = match raw {
                Some(r) => {
                    if r.len() != 4 * n {
                        return Err(bad_len(r.len() / 4));
                    }
                    r.chunks_exact(4)
                        .map(|c| i32::from_le_bytes([c[0], c[1], c[2], c[3]]) as i64)
                        .collect()
                }
                None => {
                    if t.int32_data.len() != n {
                        return Err(bad_len(t.int32_data.len()));
                    }
                    t.int32_data.iter().map(|&x| x as i64).collect()
                }
            };
            Val::I(Tensor::new(shape, v))
        }
        _ => {
            return Err(format!(
                "tensor \"{}\" has element type {} (only FLOAT, DOUBLE, INT32 and INT64 tensors \
                 are read)",
                t.name(),
                dtype_name(dt)
            ))
        }
    };
    Ok(val)
}

fn points(v: &[f64]) -> Result<Vec<Interval>, String> {
    v.iter()
        .map(|&x| {
            if x.is_finite() {
                Ok(Interval::point(x))
            } else {
                Err(format!("non-finite value {x}"))
            }
        })
        .collect()
}

/// One element of a float operand: a constant or a node.
#[derive(Clone, Copy, Debug, PartialEq)]
enum El {
    C(Interval),
    V(Id),
}

#[derive(Clone, Copy, Debug, PartialEq, Eq)]
enum Bin {
    Add,
    Sub,
    Mul,
    Div,
}

struct Ctx {
    g: Graph,
    origin: Vec<Option<u32>>,
    cur: Option<u32>,
    vals: HashMap<String, Val>,
    terms: usize,
}

fn attr<'a>(n: &'a NodeProto, name: &str) -> Option<&'a AttributeProto> {
    n.attribute.iter().find(|a| a.name() == name)
}
fn attr_i(n: &NodeProto, name: &str, default: i64) -> i64 {
    attr(n, name).and_then(|a| a.i).unwrap_or(default)
}
fn attr_f(n: &NodeProto, name: &str, default: f64) -> f64 {
    attr(n, name)
        .and_then(|a| a.f)
        .map_or(default, |f| f as f64)
}
fn attr_ints(n: &NodeProto, name: &str) -> Option<Vec<i64>> {
    attr(n, name).map(|a| a.ints.clone())
}

/// Operand `k` (present), or an error.
fn input(ins: &[Option<Val>], k: usize) -> Result<&Val, String> {
    ins.get(k)
        .and_then(|v| v.as_ref())
        .ok_or_else(|| format!("input {k} is missing"))
}

/// A constant integer operand (shapes, axes, indices).
fn ints(v: &Val, what: &str) -> Result<Vec<i64>, String> {
    match v {
        Val::I(t) => Ok(t.data.clone()),
        _ => Err(format!(
            "{what} is {} (it must be a constant integer tensor: shapes that depend on the \
             input's values cannot be fixed at import)",
            v.kind()
        )),
    }
}

/// A float operand's elements (an integer tensor is a type error).
fn els(v: &Val, k: usize) -> Result<Tensor<El>, String> {
    match v {
        Val::F(t) => Ok(Tensor::new(
            t.shape.clone(),
            t.data.iter().map(|&c| El::C(c)).collect(),
        )),
        Val::S(t) => Ok(Tensor::new(
            t.shape.clone(),
            t.data.iter().map(|&i| El::V(i)).collect(),
        )),
        Val::I(_) => Err(format!(
            "input {k} is an integer tensor where a float tensor is expected"
        )),
    }
}

/// Move every element of a generic tensor operation through `f` for the three kinds.
fn map_val(
    v: &Val,
    f: impl Fn(&[usize]) -> Result<(Vec<usize>, Vec<usize>), String>,
) -> Result<Val, String> {
    // `f` gives the output shape and, per output element, the flat source index.
    let (shape, idx) = f(v.shape())?;
    Ok(match v {
        Val::F(t) => Val::F(Tensor::new(shape, idx.iter().map(|&i| t.data[i]).collect())),
        Val::I(t) => Val::I(Tensor::new(shape, idx.iter().map(|&i| t.data[i]).collect())),
        Val::S(t) => Val::S(Tensor::new(shape, idx.iter().map(|&i| t.data[i]).collect())),
    })
}

/// Flat source indices of a tensor of shape `out` whose element `idx` comes from `f(idx)`.
fn index_map(out: &[usize], mut f: impl FnMut(&[usize]) -> usize) -> Result<Vec<usize>, String> {
    let n = numel(out)?;
    let mut v = Vec::with_capacity(n);
    let mut idx = vec![0usize; out.len()];
    for _ in 0..n {
        v.push(f(&idx));
        for d in (0..out.len()).rev() {
            idx[d] += 1;
            if idx[d] < out[d] {
                break;
            }
            idx[d] = 0;
        }
    }
    Ok(v)
}

fn flat(idx: &[usize], st: &[usize]) -> usize {
    idx.iter().zip(st).map(|(i, s)| i * s).sum()
}

impl Ctx {
    fn push(&mut self, p: Prim) -> Result<Id, String> {
        if self.g.nodes.len() >= MAX_NODES {
            return Err(format!("the graph exceeds {MAX_NODES} scalar nodes"));
        }
        if let Prim::Linear { terms, .. } = &p {
            self.terms += terms.len();
            if self.terms > MAX_TERMS {
                return Err(format!("the graph exceeds {MAX_TERMS} weights"));
            }
        }
        let id = self.g.push(p);
        self.origin.push(self.cur);
        Ok(id)
    }

    /// An element as a node (constants become `Const` nodes).
    fn node_of(&mut self, e: El) -> Result<Id, String> {
        match e {
            El::V(i) => Ok(i),
            El::C(c) => self.push(Prim::Const(c)),
        }
    }

    fn node(&mut self, n: &NodeProto, ins: Vec<Option<Val>>) -> Result<Vec<Val>, String> {
        let domain = n.domain();
        if !(domain.is_empty() || domain == "ai.onnx") {
            return Err(format!("ops of domain \"{domain}\" are not supported"));
        }
        let op = n.op_type();
        let one = |v: Val| Ok(vec![v]);
        match op {
            "Add" => one(self.binary(Bin::Add, input(&ins, 0)?, input(&ins, 1)?)?),
            "Sub" => one(self.binary(Bin::Sub, input(&ins, 0)?, input(&ins, 1)?)?),
            "Mul" => one(self.binary(Bin::Mul, input(&ins, 0)?, input(&ins, 1)?)?),
            "Div" => one(self.binary(Bin::Div, input(&ins, 0)?, input(&ins, 1)?)?),
            "Neg" => one(self.neg(input(&ins, 0)?)?),
            "Relu" | "Sin" | "Cos" | "LeakyRelu" => {
                let alpha = attr_f(n, "alpha", 0.01);
                one(self.unary(op, alpha, input(&ins, 0)?)?)
            }
            "Identity" => one(input(&ins, 0)?.clone()),
            "Cast" => one(self.cast(n, input(&ins, 0)?)?),
            "MatMul" => one(self.matmul(input(&ins, 0)?, input(&ins, 1)?)?),
            "Gemm" => one(self.gemm(n, &ins)?),
            "Max" | "Min" => {
                let mut acc = input(&ins, 0)?.clone();
                for k in 1..ins.len() {
                    acc = self.extremum(op == "Max", &acc, input(&ins, k)?)?;
                }
                one(acc)
            }
            "Clip" => one(self.clip(n, &ins)?),
            "Constant" => one(constant(n)?),
            "Shape" => {
                let s = input(&ins, 0)?.shape();
                let r = s.len() as i64;
                let clampi = |v: i64| (if v < 0 { v + r } else { v }).clamp(0, r) as usize;
                let (a, b) = (clampi(attr_i(n, "start", 0)), clampi(attr_i(n, "end", r)));
                let dims: Vec<i64> = s[a..b.max(a)].iter().map(|&d| d as i64).collect();
                one(Val::I(Tensor::new(vec![dims.len()], dims)))
            }
            "ConstantOfShape" => {
                let shape = ints(input(&ins, 0)?, "the shape")?;
                let shape = dims_of(&shape)?;
                let n_el = numel(&shape)?;
                let v = match attr(n, "value").and_then(|a| a.t.as_ref()) {
                    Some(t) => tensor_of(t)?,
                    None => Val::F(Tensor::new(vec![1], vec![Interval::ZERO])),
                };
                one(match v {
                    Val::F(t) if t.data.len() == 1 => {
                        Val::F(Tensor::new(shape, vec![t.data[0]; n_el]))
                    }
                    Val::I(t) if t.data.len() == 1 => {
                        Val::I(Tensor::new(shape, vec![t.data[0]; n_el]))
                    }
                    _ => return Err("the value attribute must hold one element".into()),
                })
            }
            "Reshape" => {
                let data = input(&ins, 0)?;
                let spec = ints(input(&ins, 1)?, "the shape input")?;
                let allowzero = attr_i(n, "allowzero", 0) != 0;
                let shape = reshape_dims(data.shape(), &spec, allowzero)?;
                one(with_shape(data, shape))
            }
            "Flatten" => {
                let data = input(&ins, 0)?;
                let s = data.shape();
                let a = attr_i(n, "axis", 1);
                let a = if a < 0 { a + s.len() as i64 } else { a };
                if !(0..=s.len() as i64).contains(&a) {
                    return Err(format!("axis {a} out of range"));
                }
                let a = a as usize;
                let shape = vec![s[..a].iter().product(), s[a..].iter().product()];
                one(with_shape(data, shape))
            }
            "Unsqueeze" | "Squeeze" => {
                let data = input(&ins, 0)?;
                let axes = match ins.get(1).and_then(|v| v.as_ref()) {
                    Some(v) => Some(ints(v, "the axes input")?),
                    None => attr_ints(n, "axes"),
                };
                let s = data.shape().to_vec();
                let shape = if op == "Unsqueeze" {
                    let axes = axes.ok_or("Unsqueeze needs axes")?;
                    let r = s.len() + axes.len();
                    let mut ax: Vec<usize> =
                        axes.iter().map(|&a| axis(a, r)).collect::<Result<_, _>>()?;
                    ax.sort_unstable();
                    ax.dedup();
                    if ax.len() != axes.len() {
                        return Err("repeated axes".into());
                    }
                    let mut it = s.iter();
                    (0..r)
                        .map(|d| {
                            if ax.contains(&d) {
                                1
                            } else {
                                *it.next().expect("rank")
                            }
                        })
                        .collect()
                } else {
                    match axes {
                        Some(a) if !a.is_empty() => {
                            let ax: Vec<usize> = a
                                .iter()
                                .map(|&a| axis(a, s.len()))
                                .collect::<Result<_, _>>()?;
                            if ax.iter().any(|&d| s[d] != 1) {
                                return Err("Squeeze of a dimension that is not 1".into());
                            }
                            s.iter()
                                .enumerate()
                                .filter(|(d, _)| !ax.contains(d))
                                .map(|(_, &v)| v)
                                .collect()
                        }
                        _ => s.iter().copied().filter(|&d| d != 1).collect(),
                    }
                };
                one(with_shape(data, shape))
            }
            "Transpose" => {
                let data = input(&ins, 0)?;
                let s = data.shape().to_vec();
                let perm: Vec<usize> = match attr_ints(n, "perm") {
                    Some(p) => p
                        .iter()
                        .map(|&a| axis(a, s.len()))
                        .collect::<Result<_, _>>()?,
                    None => (0..s.len()).rev().collect(),
                };
                let mut seen = perm.clone();
                seen.sort_unstable();
                if seen != (0..s.len()).collect::<Vec<_>>() {
                    return Err(format!("perm {perm:?} is not a permutation"));
                }
                let st = strides(&s);
                one(map_val(data, |_| {
                    let out: Vec<usize> = perm.iter().map(|&p| s[p]).collect();
                    let idx =
                        index_map(&out, |i| perm.iter().zip(i).map(|(&p, &k)| k * st[p]).sum())?;
                    Ok((out, idx))
                })?)
            }
            "Gather" => {
                let data = input(&ins, 0)?;
                let idx_v = input(&ins, 1)?;
                let indices = ints(idx_v, "the indices input")?;
                let ishape = idx_v.shape().to_vec();
                let s = data.shape().to_vec();
                if s.is_empty() {
                    return Err("Gather of a scalar".into());
                }
                let a = axis(attr_i(n, "axis", 0), s.len())?;
                let dim = s[a] as i64;
                let idx: Vec<usize> = indices
                    .iter()
                    .map(|&k| {
                        let k2 = if k < 0 { k + dim } else { k };
                        if (0..dim).contains(&k2) {
                            Ok(k2 as usize)
                        } else {
                            Err(format!("index {k} out of range for dimension {dim}"))
                        }
                    })
                    .collect::<Result<_, _>>()?;
                let st = strides(&s);
                let mut out = s[..a].to_vec();
                out.extend(&ishape);
                out.extend(&s[a + 1..]);
                let ist = strides(&ishape);
                let r = ishape.len();
                one(map_val(data, |_| {
                    let m = index_map(&out, |i| {
                        let k = flat(&i[a..a + r], &ist);
                        let mut src = flat(&i[..a], &st[..a]) + idx[k] * st[a];
                        src += flat(&i[a + r..], &st[a + 1..]);
                        src
                    })?;
                    Ok((out.clone(), m))
                })?)
            }
            "Slice" => one(self.slice(n, &ins)?),
            "Concat" => {
                let vs: Vec<&Val> = (0..ins.len())
                    .map(|k| input(&ins, k))
                    .collect::<Result<_, _>>()?;
                one(self.concat(attr_i(n, "axis", 0), &vs)?)
            }
            "ReduceSum" => {
                let data = input(&ins, 0)?;
                let axes = match ins.get(1).and_then(|v| v.as_ref()) {
                    Some(v) => Some(ints(v, "the axes input")?),
                    None => attr_ints(n, "axes"),
                };
                let keep = attr_i(n, "keepdims", 1) != 0;
                let noop = attr_i(n, "noop_with_empty_axes", 0) != 0;
                one(self.reduce_sum(data, axes, keep, noop)?)
            }
            _ => Err(format!(
                "op {op} is not supported (supported: {})",
                SUPPORTED_OPS.join(", ")
            )),
        }
    }

    fn binary(&mut self, op: Bin, a: &Val, b: &Val) -> Result<Val, String> {
        let out = broadcast_shape(a.shape(), b.shape())?;
        if let (Val::I(x), Val::I(y)) = (a, b) {
            let (x, y) = (x.broadcast_to(&out)?, y.broadcast_to(&out)?);
            let data = x
                .data
                .iter()
                .zip(&y.data)
                .map(|(&p, &q)| {
                    match op {
                        Bin::Add => p.checked_add(q),
                        Bin::Sub => p.checked_sub(q),
                        Bin::Mul => p.checked_mul(q),
                        Bin::Div => p.checked_div(q),
                    }
                    .ok_or_else(|| "integer overflow or division by zero".to_string())
                })
                .collect::<Result<_, _>>()?;
            return Ok(Val::I(Tensor::new(out, data)));
        }
        let (x, y) = (
            els(a, 0)?.broadcast_to(&out)?,
            els(b, 1)?.broadcast_to(&out)?,
        );
        if let (Val::F(_), Val::F(_)) = (a, b) {
            let data = x
                .data
                .iter()
                .zip(&y.data)
                .map(|(p, q)| match (p, q) {
                    (El::C(p), El::C(q)) => match op {
                        Bin::Add => *p + *q,
                        Bin::Sub => *p - *q,
                        Bin::Mul => *p * *q,
                        Bin::Div => *p / *q,
                    },
                    _ => unreachable!("constant operands"),
                })
                .collect();
            return Ok(Val::F(Tensor::new(out, data)));
        }
        let mut ids = Vec::with_capacity(x.data.len());
        let one = Interval::ONE;
        for (p, q) in x.data.iter().zip(&y.data) {
            let node = match (op, *p, *q) {
                (Bin::Add, El::V(i), El::V(j)) => Prim::Linear {
                    terms: vec![(i, one), (j, one)],
                    bias: Interval::ZERO,
                },
                (Bin::Add, El::V(i), El::C(c)) | (Bin::Add, El::C(c), El::V(i)) => Prim::Linear {
                    terms: vec![(i, one)],
                    bias: c,
                },
                (Bin::Sub, El::V(i), El::V(j)) => Prim::Linear {
                    terms: vec![(i, one), (j, -one)],
                    bias: Interval::ZERO,
                },
                (Bin::Sub, El::V(i), El::C(c)) => Prim::Linear {
                    terms: vec![(i, one)],
                    bias: -c,
                },
                (Bin::Sub, El::C(c), El::V(i)) => Prim::Linear {
                    terms: vec![(i, -one)],
                    bias: c,
                },
                (Bin::Mul, El::V(i), El::V(j)) if i == j => Prim::Sqr(i),
                (Bin::Mul, El::V(i), El::V(j)) => Prim::Mul(i, j),
                (Bin::Mul, El::V(i), El::C(c)) | (Bin::Mul, El::C(c), El::V(i)) => Prim::Linear {
                    terms: vec![(i, c)],
                    bias: Interval::ZERO,
                },
                (Bin::Div, El::V(i), El::C(c)) => {
                    if c.contains_zero() {
                        return Err("division by a constant that is (or may be) zero".into());
                    }
                    Prim::Linear {
                        terms: vec![(i, one / c)],
                        bias: Interval::ZERO,
                    }
                }
                (Bin::Div, _, El::V(_)) => {
                    return Err("division by a non-constant tensor is not supported".into())
                }
                (_, El::C(_), El::C(_)) => unreachable!("one operand is not constant"),
            };
            ids.push(self.push(node)?);
        }
        Ok(Val::S(Tensor::new(out, ids)))
    }

    fn neg(&mut self, a: &Val) -> Result<Val, String> {
        Ok(match a {
            Val::I(t) => Val::I(Tensor::new(
                t.shape.clone(),
                t.data
                    .iter()
                    .map(|&v| v.checked_neg().ok_or("integer overflow"))
                    .collect::<Result<_, _>>()?,
            )),
            Val::F(t) => Val::F(Tensor::new(
                t.shape.clone(),
                t.data.iter().map(|&c| -c).collect(),
            )),
            Val::S(t) => {
                let mut ids = Vec::with_capacity(t.data.len());
                for &i in &t.data {
                    ids.push(self.push(Prim::Linear {
                        terms: vec![(i, -Interval::ONE)],
                        bias: Interval::ZERO,
                    })?);
                }
                Val::S(Tensor::new(t.shape.clone(), ids))
            }
        })
    }

    fn unary(&mut self, op: &str, alpha: f64, a: &Val) -> Result<Val, String> {
        if op == "LeakyRelu" && !(0.0..=1.0).contains(&alpha) {
            return Err(format!(
                "LeakyRelu alpha {alpha} outside [0, 1] is not supported"
            ));
        }
        match a {
            Val::I(_) => {
                Err("input 0 is an integer tensor where a float tensor is expected".into())
            }
            Val::F(t) => {
                let g = Graph::with_inputs(1);
                let p = prim_of(op, 0, alpha);
                let data = t.data.iter().map(|&c| g.ibp_node(&p, &[c], &[c])).collect();
                Ok(Val::F(Tensor::new(t.shape.clone(), data)))
            }
            Val::S(t) => {
                let mut ids = Vec::with_capacity(t.data.len());
                for &i in &t.data {
                    ids.push(self.push(prim_of(op, i, alpha))?);
                }
                Ok(Val::S(Tensor::new(t.shape.clone(), ids)))
            }
        }
    }

    fn cast(&mut self, n: &NodeProto, a: &Val) -> Result<Val, String> {
        use tensor_proto::DataType as D;
        let to = attr_i(n, "to", 0) as i32;
        let is_float = to == D::Float as i32 || to == D::Double as i32;
        let is_int = to == D::Int64 as i32 || to == D::Int32 as i32;
        match (a, is_float, is_int) {
            (Val::F(_) | Val::S(_), true, _) => Ok(a.clone()),
            (Val::I(t), true, _) => Ok(Val::F(Tensor::new(
                t.shape.clone(),
                t.data
                    .iter()
                    .map(|&v| {
                        let f = v as f64;
                        if f as i64 == v && f.abs() < 9.007_199_254_740_992e15 {
                            Interval::point(f)
                        } else {
                            Interval::new(f.next_down(), f.next_up())
                        }
                    })
                    .collect(),
            ))),
            (Val::I(_), _, true) => Ok(a.clone()),
            (Val::F(t), _, true) => Ok(Val::I(Tensor::new(
                t.shape.clone(),
                t.data
                    .iter()
                    .map(|c| {
                        if c.is_point() && c.lo.trunc() == c.lo && c.lo.abs() < 9e15 {
                            Ok(c.lo as i64)
                        } else {
                            Err(format!("cannot cast {c:?} to an integer exactly"))
                        }
                    })
                    .collect::<Result<_, _>>()?,
            ))),
            (Val::S(_), _, true) => Err(
                "a cast of a non-constant tensor to integers (a shape or index \
                 computed from the input's values cannot be fixed at import)"
                    .into(),
            ),
            _ => Err(format!("cast to {} is not supported", dtype_name(to))),
        }
    }

    fn matmul(&mut self, a: &Val, b: &Val) -> Result<Val, String> {
        let (x, y) = (els(a, 0)?, els(b, 1)?);
        let (mut xs, mut ys) = (x.shape.clone(), y.shape.clone());
        if xs.is_empty() || ys.is_empty() {
            return Err("MatMul of a scalar".into());
        }
        let (sq_a, sq_b) = (xs.len() == 1, ys.len() == 1);
        if sq_a {
            xs.insert(0, 1);
        }
        if sq_b {
            ys.push(1);
        }
        let (m, k) = (xs[xs.len() - 2], xs[xs.len() - 1]);
        let (k2, nn) = (ys[ys.len() - 2], ys[ys.len() - 1]);
        if k != k2 {
            return Err(format!("inner dimensions {k} and {k2} differ"));
        }
        let batch = broadcast_shape(&xs[..xs.len() - 2], &ys[..ys.len() - 2])?;
        let mut xb = batch.clone();
        xb.extend([m, k]);
        let mut yb = batch.clone();
        yb.extend([k, nn]);
        let x = Tensor::new(xs, x.data).broadcast_to(&xb)?;
        let y = Tensor::new(ys, y.data).broadcast_to(&yb)?;
        let nb: usize = batch.iter().product();
        let mut out = batch.clone();
        if !sq_a {
            out.push(m);
        }
        if !sq_b {
            out.push(nn);
        }
        numel(&out)?;
        let mut res = Vec::with_capacity(nb * m * nn);
        for bi in 0..nb {
            for i in 0..m {
                for j in 0..nn {
                    let pairs = (0..k).map(|t| {
                        (
                            x.data[bi * m * k + i * k + t],
                            y.data[bi * k * nn + t * nn + j],
                        )
                    });
                    res.push(self.dot(pairs)?);
                }
            }
        }
        self.finish_els(out, res)
    }

    /// `Σ p·q` of element pairs: a constant, or a `Linear` node (one factor of each product
    /// must be constant).
    fn dot(&mut self, pairs: impl Iterator<Item = (El, El)>) -> Result<El, String> {
        let mut bias = Interval::ZERO;
        let mut terms = Vec::new();
        for (p, q) in pairs {
            match (p, q) {
                (El::C(a), El::C(b)) => bias = bias + a * b,
                (El::V(i), El::C(c)) | (El::C(c), El::V(i)) => {
                    if !(c.is_point() && c.lo == 0.0) {
                        terms.push((i, c));
                    }
                }
                (El::V(_), El::V(_)) => {
                    return Err(
                        "a product of two non-constant tensors (MatMul/Gemm with both \
                                operands depending on the input) is not supported"
                            .into(),
                    )
                }
            }
        }
        if terms.is_empty() {
            return Ok(El::C(bias));
        }
        Ok(El::V(self.push(Prim::Linear { terms, bias })?))
    }

    /// A tensor of elements as a value: constant if every element is, else symbolic.
    fn finish_els(&mut self, shape: Vec<usize>, v: Vec<El>) -> Result<Val, String> {
        if v.iter().all(|e| matches!(e, El::C(_))) {
            let data = v
                .into_iter()
                .map(|e| match e {
                    El::C(c) => c,
                    El::V(_) => unreachable!(),
                })
                .collect();
            return Ok(Val::F(Tensor::new(shape, data)));
        }
        let mut ids = Vec::with_capacity(v.len());
        for e in v {
            ids.push(self.node_of(e)?);
        }
        Ok(Val::S(Tensor::new(shape, ids)))
    }

    fn gemm(&mut self, n: &NodeProto, ins: &[Option<Val>]) -> Result<Val, String> {
        let (a, b) = (els(input(ins, 0)?, 0)?, els(input(ins, 1)?, 1)?);
        if a.shape.len() != 2 || b.shape.len() != 2 {
            return Err("Gemm needs two matrices".into());
        }
        let alpha = Interval::point(attr_f(n, "alpha", 1.0));
        let beta = Interval::point(attr_f(n, "beta", 1.0));
        let (ta, tb) = (attr_i(n, "transA", 0) != 0, attr_i(n, "transB", 0) != 0);
        let (m, k) = if ta {
            (a.shape[1], a.shape[0])
        } else {
            (a.shape[0], a.shape[1])
        };
        let (k2, nn) = if tb {
            (b.shape[1], b.shape[0])
        } else {
            (b.shape[0], b.shape[1])
        };
        if k != k2 {
            return Err(format!("inner dimensions {k} and {k2} differ"));
        }
        let c = match ins.get(2).and_then(|v| v.as_ref()) {
            Some(v) => Some(els(v, 2)?.broadcast_to(&[m, nn])?),
            None => None,
        };
        numel(&[m, nn])?;
        let ael = |i: usize, t: usize| {
            if ta {
                a.data[t * m + i]
            } else {
                a.data[i * k + t]
            }
        };
        let bel = |t: usize, j: usize| {
            if tb {
                b.data[j * k + t]
            } else {
                b.data[t * nn + j]
            }
        };
        let scale = |e: El, s: Interval| match e {
            El::C(c) => El::C(c * s),
            v => v,
        };
        let mut res = Vec::with_capacity(m * nn);
        for i in 0..m {
            for j in 0..nn {
                // alpha multiplies the constant factor of each product (exact when alpha = 1).
                let mut pairs: Vec<(El, El)> = (0..k)
                    .map(|t| {
                        let (p, q) = (ael(i, t), bel(t, j));
                        match (p, q) {
                            (El::V(_), El::C(_)) => (p, scale(q, alpha)),
                            _ => (scale(p, alpha), q),
                        }
                    })
                    .collect();
                if let Some(c) = &c {
                    pairs.push((c.data[i * nn + j], El::C(beta)));
                }
                res.push(self.dot(pairs.into_iter())?);
            }
        }
        self.finish_els(vec![m, nn], res)
    }

    fn extremum(&mut self, max: bool, a: &Val, b: &Val) -> Result<Val, String> {
        let out = broadcast_shape(a.shape(), b.shape())?;
        if let (Val::I(x), Val::I(y)) = (a, b) {
            let (x, y) = (x.broadcast_to(&out)?, y.broadcast_to(&out)?);
            let data = x
                .data
                .iter()
                .zip(&y.data)
                .map(|(&p, &q)| if max { p.max(q) } else { p.min(q) })
                .collect();
            return Ok(Val::I(Tensor::new(out, data)));
        }
        let (x, y) = (
            els(a, 0)?.broadcast_to(&out)?,
            els(b, 1)?.broadcast_to(&out)?,
        );
        let mut res = Vec::with_capacity(x.data.len());
        for (p, q) in x.data.iter().zip(&y.data) {
            res.push(match (*p, *q) {
                (El::C(p), El::C(q)) => El::C(if max { p.max(q) } else { p.min(q) }),
                (El::V(i), El::C(c)) | (El::C(c), El::V(i)) => {
                    if !c.is_point() {
                        return Err("Max/Min with an inexact constant is not supported".into());
                    }
                    El::V(self.push(if max {
                        Prim::MaxC(i, c.lo)
                    } else {
                        Prim::MinC(i, c.lo)
                    })?)
                }
                (El::V(_), El::V(_)) => {
                    return Err("Max/Min of two non-constant tensors is not supported".into())
                }
            });
        }
        self.finish_els(out, res)
    }

    fn clip(&mut self, n: &NodeProto, ins: &[Option<Val>]) -> Result<Val, String> {
        let x = input(ins, 0)?.clone();
        let bound = |k: usize, name: &str, default: f64| -> Result<Option<Val>, String> {
            if ins.len() > 1 || attr(n, name).is_none() {
                return Ok(ins.get(k).and_then(|v| v.clone()));
            }
            Ok(Some(Val::F(Tensor::new(
                vec![],
                vec![Interval::point(attr_f(n, name, default))],
            ))))
        };
        let lo = bound(1, "min", f64::NEG_INFINITY)?;
        let hi = bound(2, "max", f64::INFINITY)?;
        let mut v = x;
        if let Some(lo) = lo {
            v = self.extremum(true, &v, &lo)?;
        }
        if let Some(hi) = hi {
            v = self.extremum(false, &v, &hi)?;
        }
        Ok(v)
    }

    fn slice(&mut self, n: &NodeProto, ins: &[Option<Val>]) -> Result<Val, String> {
        let data = input(ins, 0)?;
        let s = data.shape().to_vec();
        let opt = |k: usize, name: &str| -> Result<Option<Vec<i64>>, String> {
            match ins.get(k).and_then(|v| v.as_ref()) {
                Some(v) => Ok(Some(ints(v, name)?)),
                None => Ok(None),
            }
        };
        let (starts, ends, axes, steps) = if ins.len() > 1 {
            (
                opt(1, "starts")?.ok_or("Slice needs starts")?,
                opt(2, "ends")?.ok_or("Slice needs ends")?,
                opt(3, "axes")?,
                opt(4, "steps")?,
            )
        } else {
            (
                attr_ints(n, "starts").ok_or("Slice needs starts")?,
                attr_ints(n, "ends").ok_or("Slice needs ends")?,
                attr_ints(n, "axes"),
                None,
            )
        };
        let axes: Vec<usize> = match axes {
            Some(a) => a
                .iter()
                .map(|&a| axis(a, s.len()))
                .collect::<Result<_, _>>()?,
            None => (0..starts.len()).collect(),
        };
        let steps = steps.unwrap_or_else(|| vec![1; starts.len()]);
        if ends.len() != starts.len() || axes.len() != starts.len() || steps.len() != starts.len() {
            return Err("starts, ends, axes and steps differ in length".into());
        }
        // Per axis: first index and step (defaults: the whole axis).
        let mut first = vec![0i64; s.len()];
        let mut step = vec![1i64; s.len()];
        let mut out = s.clone();
        for (t, &a) in axes.iter().enumerate() {
            let d = s[a] as i64;
            let st = steps[t];
            if st == 0 {
                return Err("a step of 0".into());
            }
            let norm = |v: i64| if v < 0 { v.saturating_add(d) } else { v };
            let (b, e) = if st > 0 {
                (norm(starts[t]).clamp(0, d), norm(ends[t]).clamp(0, d))
            } else {
                (
                    norm(starts[t]).clamp(0, d - 1),
                    norm(ends[t]).clamp(-1, d - 1),
                )
            };
            let len = if st > 0 {
                if e > b {
                    (e - b + st - 1) / st
                } else {
                    0
                }
            } else if b > e {
                (b - e + (-st) - 1) / (-st)
            } else {
                0
            };
            first[a] = b;
            step[a] = st;
            out[a] = len as usize;
        }
        let st = strides(&s);
        map_val(data, |_| {
            let idx = index_map(&out, |i| {
                i.iter()
                    .enumerate()
                    .map(|(d, &k)| ((first[d] + k as i64 * step[d]) as usize) * st[d])
                    .sum()
            })?;
            Ok((out.clone(), idx))
        })
    }

    fn concat(&mut self, ax: i64, vs: &[&Val]) -> Result<Val, String> {
        let first = vs.first().ok_or("Concat of nothing")?;
        let r = first.shape().len();
        let a = axis(ax, r)?;
        let mut out = first.shape().to_vec();
        out[a] = 0;
        for v in vs {
            let s = v.shape();
            if s.len() != r || (0..r).any(|d| d != a && s[d] != out[d]) {
                return Err(format!(
                    "shapes {:?} and {s:?} do not concatenate",
                    first.shape()
                ));
            }
            out[a] += s[a];
        }
        numel(&out)?;
        // Output element → (operand, its flat index).
        let mut src = Vec::new();
        let mut off = 0;
        let bounds: Vec<(usize, usize)> = vs
            .iter()
            .map(|v| {
                let b = (off, v.shape()[a]);
                off += v.shape()[a];
                b
            })
            .collect();
        let stv: Vec<Vec<usize>> = vs.iter().map(|v| strides(v.shape())).collect();
        let idx = index_map(&out, |i| {
            let k = bounds
                .iter()
                .position(|&(o, l)| i[a] >= o && i[a] < o + l)
                .expect("covers");
            let mut j = i.to_vec();
            j[a] -= bounds[k].0;
            src.push(k);
            flat(&j, &stv[k])
        })?;
        if vs.iter().all(|v| matches!(v, Val::I(_))) {
            let data = idx
                .iter()
                .zip(&src)
                .map(|(&i, &k)| match vs[k] {
                    Val::I(t) => t.data[i],
                    _ => unreachable!(),
                })
                .collect();
            return Ok(Val::I(Tensor::new(out, data)));
        }
        let parts: Vec<Tensor<El>> = vs
            .iter()
            .enumerate()
            .map(|(k, v)| els(v, k))
            .collect::<Result<_, _>>()?;
        let v = idx
            .iter()
            .zip(&src)
            .map(|(&i, &k)| parts[k].data[i])
            .collect();
        self.finish_els(out, v)
    }

    fn reduce_sum(
        &mut self,
        data: &Val,
        axes: Option<Vec<i64>>,
        keep: bool,
        noop: bool,
    ) -> Result<Val, String> {
        let s = data.shape().to_vec();
        let ax: Vec<usize> = match axes {
            Some(a) if !a.is_empty() => a
                .iter()
                .map(|&a| axis(a, s.len()))
                .collect::<Result<_, _>>()?,
            _ if noop => return Ok(data.clone()),
            _ => (0..s.len()).collect(),
        };
        let kept: Vec<usize> = s
            .iter()
            .enumerate()
            .map(|(d, &v)| if ax.contains(&d) { 1 } else { v })
            .collect();
        let out: Vec<usize> = if keep {
            kept.clone()
        } else {
            s.iter()
                .enumerate()
                .filter(|(d, _)| !ax.contains(d))
                .map(|(_, &v)| v)
                .collect()
        };
        let n_out = numel(&kept)?;
        let kst = strides(&kept);
        // Group the source elements by their reduced index.
        let mut groups: Vec<Vec<usize>> = vec![Vec::new(); n_out];
        let all = index_map(&s, |i| {
            i.iter()
                .enumerate()
                .map(|(d, &k)| if ax.contains(&d) { 0 } else { k * kst[d] })
                .sum()
        })?;
        for (src, &g) in all.iter().enumerate() {
            groups[g].push(src);
        }
        if let Val::I(t) = data {
            let d = groups
                .iter()
                .map(|g| {
                    g.iter()
                        .try_fold(0i64, |acc, &i| acc.checked_add(t.data[i]))
                        .ok_or("integer overflow")
                })
                .collect::<Result<_, _>>()?;
            return Ok(Val::I(Tensor::new(out, d)));
        }
        let x = els(data, 0)?;
        let mut res = Vec::with_capacity(n_out);
        for g in &groups {
            let pairs = g.iter().map(|&i| (x.data[i], El::C(Interval::ONE)));
            res.push(self.dot(pairs)?);
        }
        self.finish_els(out, res)
    }
}

fn prim_of(op: &str, i: Id, alpha: f64) -> Prim {
    match op {
        "Relu" => Prim::Relu(i),
        "Sin" => Prim::Sin(i),
        "Cos" => Prim::Cos(i),
        _ => Prim::LeakyRelu(i, alpha),
    }
}

fn with_shape(v: &Val, shape: Vec<usize>) -> Val {
    match v {
        Val::F(t) => Val::F(Tensor::new(shape, t.data.clone())),
        Val::I(t) => Val::I(Tensor::new(shape, t.data.clone())),
        Val::S(t) => Val::S(Tensor::new(shape, t.data.clone())),
    }
}

fn dims_of(v: &[i64]) -> Result<Vec<usize>, String> {
    v.iter()
        .map(|&d| {
            usize::try_from(d)
                .ok()
                .filter(|&d| d <= MAX_ELEMS)
                .ok_or_else(|| format!("dimension {d} is negative or too large"))
        })
        .collect()
}

/// The output shape of `Reshape` (0 copies a dimension unless `allowzero`, −1 is inferred).
fn reshape_dims(s: &[usize], spec: &[i64], allowzero: bool) -> Result<Vec<usize>, String> {
    let total: usize = s.iter().product();
    let mut out = Vec::with_capacity(spec.len());
    let mut infer = None;
    for (k, &d) in spec.iter().enumerate() {
        match d {
            -1 => {
                if infer.replace(k).is_some() {
                    return Err("two -1 dimensions".into());
                }
                out.push(1);
            }
            0 if !allowzero => out.push(*s.get(k).ok_or("a 0 dimension beyond the rank")?),
            d if d >= 0 => out.push(dims_of(&[d])?[0]),
            d => return Err(format!("dimension {d}")),
        }
    }
    let known = numel(&out)?;
    if let Some(k) = infer {
        if known == 0 || !total.is_multiple_of(known) {
            return Err(format!(
                "cannot infer a dimension reshaping {s:?} to {spec:?}"
            ));
        }
        out[k] = total / known;
    }
    if numel(&out)? != total {
        return Err(format!("cannot reshape {s:?} to {spec:?}"));
    }
    Ok(out)
}

/// The value of a `Constant` node.
fn constant(n: &NodeProto) -> Result<Val, String> {
    let a = n.attribute.first().ok_or("a Constant without a value")?;
    Ok(match a.name() {
        "value" => tensor_of(a.t.as_ref().ok_or("value without a tensor")?)?,
        "value_float" => Val::F(Tensor::new(vec![], points(&[a.f() as f64])?)),
        "value_floats" => {
            let v: Vec<f64> = a.floats.iter().map(|&x| x as f64).collect();
            Val::F(Tensor::new(vec![v.len()], points(&v)?))
        }
        "value_int" => Val::I(Tensor::new(vec![], vec![a.i()])),
        "value_ints" => Val::I(Tensor::new(vec![a.ints.len()], a.ints.clone())),
        other => {
            return Err(format!(
                "the Constant attribute {other} ({}) is not supported",
                a.r#type().as_str_name()
            ))
        }
    })
}
