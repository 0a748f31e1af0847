"""The actors' ONNX graphs, built node by node with `onnx.helper` from trained weights.

Why not `torch.onnx.export`: in torch 2.13 the default (dynamo) exporter cannot go below opset 18
for this graph and writes IR version 10, which onnxruntime 1.10/1.11 and TensorRT 8.2 (JetPack 4.6
on the Nano) do not load; the legacy TorchScript exporter still writes opset 13 but is deprecated
and will go away. An actor is a handful of operators, so its graph is written here directly, in the
contract's form, and a test checks it against the legacy exporter while that still exists.

Padding: the torch actor pads with 1.0 (free) before each convolution. TensorRT's ONNX parser up to
8.2 accepts only zero constant padding (onnx-tensorrt: "Assertion failed: mode == constant &&
value == 0"; non-zero values came after 8.2), so the files do not use a Pad node. Instead each
convolution pads with zeros (Conv's own `pads`) and a constant [C, 5, 5] offset adds what the 1.0
padding and the bias contribute at each position (`border_offset`, summed in float64): the same
function up to float32 summation order (about 1e-7).

Graph of one actor (DESIGN.md, "ONNX actor files"):
  grid [N,1,5,5] -> Conv(C, 3x3, zero pads) -> Add(conv1.offset) -> Relu -> Conv(1, 3x3, zero pads)
  -> Add(conv2.offset) [-> Relu for the `paper` variant] -> Reshape [N,5,5] -> Softmax(axis=1) -> probs
"""
from typing import Sequence

import numpy as np
import onnx
from onnx import TensorProto, helper, numpy_helper

from smartbsp.grid import RINGS, SECTORS

OPSET = 13
IR_VERSION = 7
INPUT_NAME = "grid"
OUTPUT_NAME = "probs"
BATCH_DIM = "N"
PRODUCER = "smartbsp.training.onnx_graph"
PAD_VALUE = 1.0  # the actor pads its input and its hidden layer with 1.0 (training/networks.py)
WEIGHT_NAMES = ("conv1.weight", "conv1.offset", "conv2.weight", "conv2.offset")


def border_offset(weight: np.ndarray, bias: np.ndarray, pad_value: float = PAD_VALUE) -> np.ndarray:
    """[C_out, 5, 5] what a 3x3 convolution's padding (of `pad_value`) and bias add at each position.

    conv(pad(h, pad_value)) + bias == conv(pad(h, 0)) + border_offset(weight, bias) in exact
    arithmetic; the sums here are in float64, rounded once to float32.
    """
    w = weight.astype(np.float64).sum(axis=1)  # [C_out, 3, 3]: the padding is the same in every channel
    ring = np.zeros((SECTORS + 2, RINGS + 2))
    ring[0, :] = ring[-1, :] = ring[:, 0] = ring[:, -1] = pad_value
    out = np.zeros((weight.shape[0], SECTORS, RINGS))
    for dy in range(3):
        for dx in range(3):
            out += w[:, dy, dx, None, None] * ring[None, dy:dy + SECTORS, dx:dx + RINGS]
    return (out + bias.astype(np.float64)[:, None, None]).astype(np.float32)


def actor_weights(actor) -> dict:
    """A torch Actor as the graphs' float32 weights: w1 [C,1,3,3], o1 [C,5,5], w2 [1,C,3,3], o2 [1,5,5]."""
    sd = {k: v.detach().cpu().numpy().astype(np.float32) for k, v in actor.state_dict().items()}
    return {"w1": sd["conv1.weight"], "o1": border_offset(sd["conv1.weight"], sd["conv1.bias"]),
            "w2": sd["conv2.weight"], "o2": border_offset(sd["conv2.weight"], sd["conv2.bias"]),
            "variant": actor.variant}


def _io(out_shape: Sequence):
    grid = helper.make_tensor_value_info(INPUT_NAME, TensorProto.FLOAT, [BATCH_DIM, 1, SECTORS, RINGS])
    probs = helper.make_tensor_value_info(OUTPUT_NAME, TensorProto.FLOAT, [BATCH_DIM, *out_shape])
    return grid, probs


def _model(graph) -> onnx.ModelProto:
    model = helper.make_model(graph, opset_imports=[helper.make_opsetid("", OPSET)], producer_name=PRODUCER)
    model.ir_version = IR_VERSION
    return model


def _conv_nodes(final_relu: bool) -> list:
    """grid -> "logits": zero-padded Conv plus offsets, Relu, zero-padded Conv plus offsets [, Relu];
    the same nodes for one actor's file and for the merged graph (whose weights are stacked)."""
    nodes = [
        helper.make_node("Conv", [INPUT_NAME, "conv1.weight"], ["conv1"], kernel_shape=[3, 3], pads=[1, 1, 1, 1],
                         name="conv1"),
        helper.make_node("Add", ["conv1", "conv1.offset"], ["conv1_offset"], name="conv1_offset"),
        helper.make_node("Relu", ["conv1_offset"], ["hidden"], name="relu1"),
        helper.make_node("Conv", ["hidden", "conv2.weight"], ["conv2"], kernel_shape=[3, 3], pads=[1, 1, 1, 1],
                         name="conv2"),
        helper.make_node("Add", ["conv2", "conv2.offset"], ["conv2_offset" if final_relu else "logits"],
                         name="conv2_offset"),
    ]
    if final_relu:
        nodes.append(helper.make_node("Relu", ["conv2_offset"], ["logits"], name="relu2"))
    return nodes


def actor_model(weights: dict, name: str = "smartbsp_actor") -> onnx.ModelProto:
    """One actor's ONNX model (the contract's per-actor file) from `actor_weights(actor)`."""
    final_relu = weights["variant"] == "paper"
    nodes = _conv_nodes(final_relu)
    nodes += [
        helper.make_node("Reshape", ["logits", "shape"], ["logits2d"], name="reshape"),
        helper.make_node("Softmax", ["logits2d"], [OUTPUT_NAME], axis=1, name="softmax_rows"),
    ]
    inits = [numpy_helper.from_array(weights[key], name) for key, name in zip(("w1", "o1", "w2", "o2"), WEIGHT_NAMES)]
    inits.append(numpy_helper.from_array(np.array([-1, SECTORS, RINGS], dtype=np.int64), "shape"))
    grid, probs = _io([SECTORS, RINGS])
    return _model(helper.make_graph(nodes, name, [grid], [probs], initializer=inits))


def merged_model(weights: Sequence[dict], name: str = "smartbsp_actors") -> onnx.ModelProto:
    """All actors as one graph: grid [N,1,5,5] -> probs [N, K actors, 5 rows, 5 columns].

    Conv(1 -> K*C, zero pads) + offsets -> Relu -> Conv(K*C -> K, zero pads, block-diagonal weights:
    actor k sees only its own C channels) + offsets [-> Relu] -> Softmax over the rows (axis 2).
    The zeros of the block-diagonal weights add exact zeros, so each actor computes what its own
    file computes, with the same convolution kernels: under onnxruntime the merged graph agrees with
    the files to float32 rounding (about 1e-7 for a 20-channel actor), in one call. A dense-matrix
    form (Gemm + batched MatMul on the flattened grid) was measured too: 15% faster for 20 channels
    but 2x slower for 64, and 2-3x less accurate for the trained 64-channel actors (logits up to
    180), so the convolution form is the one exported.
    """
    variants = {w["variant"] for w in weights}
    if len(variants) != 1:
        raise ValueError(f"actors of different variants cannot be merged: {sorted(variants)}")
    final_relu = variants.pop() == "paper"
    k = len(weights)
    channels = weights[0]["w1"].shape[0]
    w2 = np.zeros((k, k * channels, 3, 3), dtype=np.float32)
    for i, w in enumerate(weights):
        w2[i, i * channels:(i + 1) * channels] = w["w2"][0]
    nodes = _conv_nodes(final_relu)
    nodes.append(helper.make_node("Softmax", ["logits"], [OUTPUT_NAME], axis=2, name="softmax_rows"))
    inits = [
        numpy_helper.from_array(np.concatenate([w["w1"] for w in weights], axis=0), "conv1.weight"),
        numpy_helper.from_array(np.concatenate([w["o1"] for w in weights], axis=0), "conv1.offset"),
        numpy_helper.from_array(w2, "conv2.weight"),
        numpy_helper.from_array(np.concatenate([w["o2"] for w in weights], axis=0), "conv2.offset"),
    ]
    grid, probs = _io([k, SECTORS, RINGS])
    return _model(helper.make_graph(nodes, name, [grid], [probs], initializer=inits))


def weights_from_model(model: onnx.ModelProto) -> dict:
    """The weights of an actor file written by `actor_model` (by initializer name), for `merged_model`."""
    inits = {t.name: numpy_helper.to_array(t) for t in model.graph.initializer}
    missing = [n for n in WEIGHT_NAMES if n not in inits]
    if missing:
        raise ValueError(f"not an actor graph from {PRODUCER}: no initializer {missing}")
    variant = "paper" if any(n.op_type == "Relu" and n.output[0] == "logits" for n in model.graph.node) else "linear"
    w1, o1, w2, o2 = (inits[n] for n in WEIGHT_NAMES)
    return {"w1": w1, "o1": o1, "w2": w2, "o2": o2, "variant": variant}
