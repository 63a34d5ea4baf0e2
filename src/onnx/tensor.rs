//! Static-shape tensors of the ONNX importer: constant floats (intervals: exact points unless a
//! constant computation rounded), constant integers (shapes and indices) and symbolic floats
//! (one scalar graph node per element), with numpy broadcasting and the index arithmetic of the
//! shape operators. Guarantees: every element count is checked against `MAX_ELEMS` (with
//! overflow checks) before anything is allocated.

use crate::graph::Id;
use crate::interval::Interval;

/// The largest tensor (elements) an imported file may create.
pub const MAX_ELEMS: usize = 1 << 24;

/// A row-major tensor.
#[derive(Clone, Debug, PartialEq)]
pub struct Tensor<T> {
    pub shape: Vec<usize>,
    pub data: Vec<T>,
}

/// A value of the graph being imported.
#[derive(Clone, Debug, PartialEq)]
pub enum Val {
    /// A constant float tensor.
    F(Tensor<Interval>),
    /// A constant integer tensor (shapes, indices, axes).
    I(Tensor<i64>),
    /// A float tensor that depends on the graph inputs.
    S(Tensor<Id>),
}

impl Val {
    pub fn shape(&self) -> &[usize] {
        match self {
            Val::F(t) => &t.shape,
            Val::I(t) => &t.shape,
            Val::S(t) => &t.shape,
        }
    }
    pub fn kind(&self) -> &'static str {
        match self {
            Val::F(_) => "a constant float tensor",
            Val::I(_) => "an integer tensor",
            Val::S(_) => "a non-constant tensor",
        }
    }
}

/// Element count of `shape`, or an error if it overflows or exceeds `MAX_ELEMS`.
pub fn numel(shape: &[usize]) -> Result<usize, String> {
    let mut n: usize = 1;
    for &d in shape {
        n = n
            .checked_mul(d)
            .filter(|&n| n <= MAX_ELEMS)
            .ok_or_else(|| {
                format!("a tensor of shape {shape:?} exceeds the limit of {MAX_ELEMS} elements")
            })?;
    }
    Ok(n)
}

/// Row-major strides.
pub fn strides(shape: &[usize]) -> Vec<usize> {
    let mut s = vec![1; shape.len()];
    for i in (0..shape.len().saturating_sub(1)).rev() {
        s[i] = s[i + 1] * shape[i + 1];
    }
    s
}

impl<T: Clone> Tensor<T> {
    pub fn new(shape: Vec<usize>, data: Vec<T>) -> Tensor<T> {
        debug_assert_eq!(shape.iter().product::<usize>(), data.len());
        Tensor { shape, data }
    }

    /// The tensor of shape `out` whose element at index `idx` is `self[f(idx)]` (a gather of
    /// elements by a flat source index).
    pub fn remap(
        &self,
        out: Vec<usize>,
        f: impl Fn(&[usize]) -> usize,
    ) -> Result<Tensor<T>, String> {
        let n = numel(&out)?;
        let mut data = Vec::with_capacity(n);
        let mut idx = vec![0usize; out.len()];
        for _ in 0..n {
            data.push(self.data[f(&idx)].clone());
            for d in (0..out.len()).rev() {
                idx[d] += 1;
                if idx[d] < out[d] {
                    break;
                }
                idx[d] = 0;
            }
        }
        Ok(Tensor::new(out, data))
    }

    /// Broadcast to `out` (numpy rules; `out` must be a valid broadcast of `self.shape`).
    pub fn broadcast_to(&self, out: &[usize]) -> Result<Tensor<T>, String> {
        if self.shape == out {
            return Ok(self.clone());
        }
        let off = out.len() - self.shape.len();
        let st = strides(&self.shape);
        let shape = self.shape.clone();
        self.remap(out.to_vec(), |idx| {
            let mut k = 0;
            for (d, &s) in shape.iter().enumerate() {
                if s != 1 {
                    k += idx[off + d] * st[d];
                }
            }
            k
        })
    }
}

/// The numpy broadcast of two shapes.
pub fn broadcast_shape(a: &[usize], b: &[usize]) -> Result<Vec<usize>, String> {
    let n = a.len().max(b.len());
    let mut out = vec![0; n];
    for i in 0..n {
        let da = if i + a.len() >= n {
            a[i + a.len() - n]
        } else {
            1
        };
        let db = if i + b.len() >= n {
            b[i + b.len() - n]
        } else {
            1
        };
        out[i] = if da == db || db == 1 {
            da
        } else if da == 1 {
            db
        } else {
            return Err(format!("shapes {a:?} and {b:?} do not broadcast"));
        };
    }
    numel(&out)?;
    Ok(out)
}

/// Normalise an axis (negative counts from the end) for a tensor of rank `rank`.
pub fn axis(a: i64, rank: usize) -> Result<usize, String> {
    let r = rank as i64;
    let v = if a < 0 { a + r } else { a };
    if (0..r).contains(&v) {
        Ok(v as usize)
    } else {
        Err(format!("axis {a} is out of range for rank {rank}"))
    }
}
