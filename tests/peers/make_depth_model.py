"""Writes the tiny ONNX depth models tests/onnx_depth.rs runs (needs the `onnx` package).

usage: make_depth_model.py KIND OUT.onnx
  ramp       input [1, 1, 96, 160]; depth 2 + 0.1 * row metres, whatever the image
  rgb        input [1, 3, h, w] (dynamic size); depth 10 m + 0 * mean of the channels
  far        input [1, 1, 96, 160]; depth 500 m everywhere (beyond the prior's range)
  bad-input  input [1, 4, 96, 160] (four channels: outside the contract)
  scene      input [1, 1, 96, 160]; depth = OUT.onnx.npy (the exact depth of one view)
"""
import sys

import numpy as np
import onnx
from onnx import TensorProto, helper, numpy_helper

H, W = 96, 160


def model(channels, height, width, nodes, inits, out_shape):
    graph = helper.make_graph(
        nodes,
        "tiny_depth",
        [helper.make_tensor_value_info("image", TensorProto.FLOAT, [1, channels, height, width])],
        [helper.make_tensor_value_info("depth", TensorProto.FLOAT, out_shape)],
        inits,
    )
    m = helper.make_model(graph, opset_imports=[helper.make_opsetid("", 13)])
    m.ir_version = 8
    onnx.checker.check_model(m)
    return m


def constant_plus_zero(depth, channels=1, height=H, width=W, out_shape=(1, 1, H, W)):
    zero = numpy_helper.from_array(np.zeros((1,), np.float32), "zero")
    value = numpy_helper.from_array(np.asarray(depth, np.float32), "value")
    nodes = [
        helper.make_node("ReduceMean", ["image"], ["mean"], axes=[1], keepdims=1),
        helper.make_node("Mul", ["mean", "zero"], ["z"]),
        helper.make_node("Add", ["z", "value"], ["depth"]),
    ]
    return model(channels, height, width, nodes, [zero, value], list(out_shape))


kind, out = sys.argv[1], sys.argv[2]
if kind == "ramp":
    ramp = (2.0 + 0.1 * np.arange(H, dtype=np.float32))[:, None] * np.ones((H, W), np.float32)
    m = constant_plus_zero(ramp[None, None])
elif kind == "rgb":
    m = constant_plus_zero(np.full((1,), 10.0, np.float32), 3, "h", "w", (1, 1, "h", "w"))
elif kind == "far":
    m = constant_plus_zero(np.full((1, 1, H, W), 500.0, np.float32))
elif kind == "bad-input":
    m = constant_plus_zero(np.full((1, 1, H, W), 5.0, np.float32), channels=4)
elif kind == "scene":
    m = constant_plus_zero(np.load(out + ".npy").astype(np.float32).reshape(1, 1, H, W))
else:
    sys.exit(f"unknown kind {kind}")
onnx.save(m, out)
