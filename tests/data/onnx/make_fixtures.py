#!/usr/bin/env python3
"""Generate the ONNX fixtures of tests/onnx*.rs with onnx.helper (pip install onnx numpy).

The files are committed: the tests never need Python. Re-run from the repository root with
    python3 tests/data/onnx/make_fixtures.py
The weights are seeded, float32 (as PyTorch writes them), and the graphs follow PyTorch's
export patterns (Gemm with transB=1, MatMul + Add, Clip, shape arithmetic).
"""

import os

import numpy as np
import onnx
from onnx import TensorProto, helper, numpy_helper

HERE = os.path.dirname(os.path.abspath(__file__))
rng = np.random.default_rng(26)


def f32(a):
    return np.asarray(a, dtype=np.float32)


def init(name, a):
    return numpy_helper.from_array(np.asarray(a), name)


def save(name, nodes, inputs, outputs, inits, opset=17):
    g = helper.make_graph(nodes, name, inputs, outputs, inits)
    m = helper.make_model(g, opset_imports=[helper.make_opsetid("", opset)],
                          producer_name="make_fixtures.py")
    m.ir_version = 8
    onnx.save(m, os.path.join(HERE, name + ".onnx"))


def fin(name, dims):
    return helper.make_tensor_value_info(name, TensorProto.FLOAT, dims)


# A value network ω(x) on the 2-D paper system: Gemm (transB=1) + Relu, batch dimension symbolic.
w1, b1 = f32(rng.normal(0, 0.7, (16, 2))), f32(rng.normal(0, 0.2, 16))
w2, b2 = f32(rng.normal(0, 0.3, (16, 16))), f32(rng.normal(0, 0.2, 16))
w3, b3 = f32(rng.normal(0, 0.3, (1, 16))), f32([0.1])
save("value_gemm", [
    helper.make_node("Gemm", ["x", "w1", "b1"], ["h1"], transB=1),
    helper.make_node("Relu", ["h1"], ["a1"]),
    helper.make_node("Gemm", ["a1", "w2", "b2"], ["h2"], transB=1),
    helper.make_node("Relu", ["h2"], ["a2"]),
    helper.make_node("Gemm", ["a2", "w3", "b3"], ["omega"], transB=1),
], [fin("x", ["batch", 2])], [fin("omega", ["batch", 1])],
    [init("w1", w1), init("b1", b1), init("w2", w2), init("b2", b2), init("w3", w3), init("b3", b3)])

# The same kind of network written with MatMul + Add, LeakyRelu, a Constant, Sub and Neg.
m1, c1 = f32(rng.normal(0, 0.7, (2, 12))), f32(rng.normal(0, 0.2, 12))
m2, c2 = f32(rng.normal(0, 0.3, (12, 1))), f32([0.25])
save("value_matmul", [
    helper.make_node("MatMul", ["x", "m1"], ["z1"]),
    helper.make_node("Add", ["z1", "c1"], ["h1"]),
    helper.make_node("LeakyRelu", ["h1"], ["a1"], alpha=0.125),
    helper.make_node("MatMul", ["a1", "m2"], ["z2"]),
    helper.make_node("Constant", [], ["k"], value=helper.make_tensor("k", TensorProto.FLOAT, [1], [0.5])),
    helper.make_node("Sub", ["z2", "k"], ["z3"]),
    helper.make_node("Neg", ["z3"], ["z4"]),
    helper.make_node("Add", ["z4", "c2"], ["omega"]),
], [fin("x", [1, 2])], [fin("omega", [1, 1])],
    [init("m1", m1), init("c1", c1), init("m2", m2), init("c2", c2)])

# A policy u(x) for the 2-D paper system (m = 1, U = [-0.5, 0.5]): clamps written three ways
# (Clip, Max/Min, and Relu) on three outputs summed back... one output: Clip of the MLP.
p1, q1 = f32(rng.normal(0, 0.8, (8, 2))), f32(rng.normal(0, 0.2, 8))
p2, q2 = f32(rng.normal(0, 0.4, (1, 8))), f32([0.0])
lo, hi = f32([-0.5]), f32([0.5])
save("policy_clip", [
    helper.make_node("Gemm", ["x", "p1", "q1"], ["h"], transB=1),
    helper.make_node("Relu", ["h"], ["a"]),
    helper.make_node("Gemm", ["a", "p2", "q2"], ["v"], transB=1),
    helper.make_node("Clip", ["v", "lo", "hi"], ["u"]),
], [fin("x", [1, 2])], [fin("u", [1, 1])],
    [init("p1", p1), init("q1", q1), init("p2", p2), init("q2", q2), init("lo", lo), init("hi", hi)])
save("policy_maxmin", [
    helper.make_node("Gemm", ["x", "p1", "q1"], ["h"], transB=1),
    helper.make_node("Relu", ["h"], ["a"]),
    helper.make_node("Gemm", ["a", "p2", "q2"], ["v"], transB=1),
    helper.make_node("Max", ["v", "lo"], ["w"]),
    helper.make_node("Min", ["w", "hi"], ["u"]),
], [fin("x", [1, 2])], [fin("u", [1, 1])],
    [init("p1", p1), init("q1", q1), init("p2", p2), init("q2", q2), init("lo", lo), init("hi", hi)])
# clamp(v, lo, hi) = lo + relu(v - lo) - relu(v - hi)
save("policy_relu_clamp", [
    helper.make_node("Gemm", ["x", "p1", "q1"], ["h"], transB=1),
    helper.make_node("Relu", ["h"], ["a"]),
    helper.make_node("Gemm", ["a", "p2", "q2"], ["v"], transB=1),
    helper.make_node("Sub", ["v", "lo"], ["d1"]),
    helper.make_node("Relu", ["d1"], ["r1"]),
    helper.make_node("Sub", ["v", "hi"], ["d2"]),
    helper.make_node("Relu", ["d2"], ["r2"]),
    helper.make_node("Add", ["lo", "r1"], ["s"]),
    helper.make_node("Sub", ["s", "r2"], ["u"]),
], [fin("x", [1, 2])], [fin("u", [1, 1])],
    [init("p1", p1), init("q1", q1), init("p2", p2), init("q2", q2), init("lo", lo), init("hi", hi)])

# Opset-9 forms (attributes instead of inputs): Clip min/max, Unsqueeze/ReduceSum axes, Slice.
save("old_opset", [
    helper.make_node("Slice", ["x"], ["s"], starts=[0], ends=[1], axes=[1]),
    helper.make_node("Unsqueeze", ["s"], ["u"], axes=[0]),
    helper.make_node("ReduceSum", ["u"], ["r"], axes=[0], keepdims=0),
    helper.make_node("Clip", ["r"], ["y"], min=-0.25, max=0.25),
], [fin("x", [1, 2])], [fin("y", [1, 1])], [], opset=9)

# Bad inputs.
save("bad_op", [helper.make_node("Tanh", ["x"], ["y"])], [fin("x", [1, 2])], [fin("y", [1, 2])], [])
save("bad_dynamic_reshape", [
    helper.make_node("Cast", ["x"], ["s"], to=TensorProto.INT64),
    helper.make_node("Reshape", ["x", "s"], ["y"]),
], [fin("x", [2])], [fin("y", [2])], [])
save("bad_int_input", [helper.make_node("Identity", ["x"], ["y"])],
     [helper.make_tensor_value_info("x", TensorProto.INT64, [1, 2])],
     [helper.make_tensor_value_info("y", TensorProto.INT64, [1, 2])], [])
save("bad_bool_weight", [helper.make_node("MatMul", ["x", "w"], ["y"])],
     [fin("x", [1, 2])], [fin("y", [1, 2])],
     [helper.make_tensor("w", TensorProto.BOOL, [2, 2], [True, False, False, True])])
save("bad_no_shape", [helper.make_node("Relu", ["x"], ["y"])],
     [helper.make_tensor_value_info("x", TensorProto.FLOAT, None)], [fin("y", [1, 2])], [])
save("bad_huge_constant", [
    helper.make_node("ConstantOfShape", ["shape"], ["z"]),
    helper.make_node("Add", ["x", "z"], ["y"]),
], [fin("x", [1, 2])], [fin("y", [1, 2])],
    [init("shape", np.asarray([1 << 20, 1 << 20], dtype=np.int64))])
save("bad_skip_connection", [
    helper.make_node("Gemm", ["x", "w1", "b1"], ["h1"], transB=1),
    helper.make_node("Relu", ["h1"], ["a1"]),
    helper.make_node("Gemm", ["a1", "w3", "b3"], ["o1"], transB=1),
    helper.make_node("ReduceSum", ["x"], ["xs"], axes=[1], keepdims=1),
    helper.make_node("Add", ["o1", "xs"], ["omega"]),
], [fin("x", [1, 2])], [fin("omega", [1, 1])],
    [init("w1", w1), init("b1", b1), init("w3", f32(rng.normal(0, 0.3, (1, 16)))), init("b3", b3)],
    opset=11)
with open(os.path.join(HERE, "bad_truncated.onnx"), "wb") as f:
    data = open(os.path.join(HERE, "value_gemm.onnx"), "rb").read()
    f.write(data[: len(data) // 2])
# Reference outputs by onnx's own evaluator (float32) at seeded points: the tests compare the
# imported networks against them.
import json

from onnx.reference import ReferenceEvaluator

ref = {}
pts = rng.uniform(-1, 1, (20, 2)).astype(np.float32)
for name in ["value_gemm", "value_matmul", "policy_clip", "policy_maxmin", "policy_relu_clamp",
             "old_opset"]:
    sess = ReferenceEvaluator(os.path.join(HERE, name + ".onnx"))
    rows = []
    for p in pts:
        (y,) = sess.run(None, {"x": p.reshape(1, 2)})
        rows.append([float(v) for v in p] + [float(v) for v in np.ravel(y)])
    ref[name] = rows
with open(os.path.join(HERE, "reference.json"), "w") as f:
    json.dump(ref, f, indent=1)
print("fixtures written to", HERE)
