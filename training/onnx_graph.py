"""The actor's ONNX graph, built node by node with `onnx.helper` from trained weights.

Why not `torch.onnx.export`: in torch 2.13 the default (dynamo) exporter cannot go below opset 18
for this graph and writes IR version 10, which onnxruntime 1.10/1.11 and TensorRT 8.2 (JetPack 4.6
on the Nano) do not load; the legacy TorchScript exporter still writes opset 13 but is deprecated
and will go away. The actor is seven operators, so the graph is written here directly, in the
contract's exact form, and a test checks it against the legacy exporter while that still exists.

Graph of one actor (DESIGN.md, "ONNX actor files"):
  grid [N,1,5,5] -> Pad(1, value 1.0) -> Conv(C, 3x3) -> Relu -> Pad(1, value 1.0) -> Conv(1, 3x3)
  [-> Relu for the `paper` variant] -> Reshape [N,5,5] -> Softmax(axis=1) -> probs [N,5,5]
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


def actor_weights(actor) -> dict:
    """float32 numpy weights of a torch Actor: w1 [C,1,3,3], b1 [C], w2 [1,C,3,3], b2 [1], variant."""
    sd = {k: v.detach().cpu().numpy().astype(np.float32) for k, v in actor.state_dict().items()}
    return {"w1": sd["conv1.weight"], "b1": sd["conv1.bias"], "w2": sd["conv2.weight"], "b2": sd["conv2.bias"],
            "variant": actor.variant}


def _conv_nodes(prefix: str, final_relu: bool, groups: int = 1):
    """Pad -> Conv -> Relu -> Pad -> Conv [-> Relu]: the node list; the last output is `<prefix>logits`."""
    p = prefix
    nodes = [
        helper.make_node("Pad", [INPUT_NAME, p + "pads", p + "pad_value"], [p + "padded1"], mode="constant",
                         name=p + "pad1"),
        helper.make_node("Conv", [p + "padded1", p + "conv1.weight", p + "conv1.bias"], [p + "conv1"],
                         kernel_shape=[3, 3], name=p + "conv1"),
        helper.make_node("Relu", [p + "conv1"], [p + "hidden"], name=p + "relu1"),
        helper.make_node("Pad", [p + "hidden", p + "pads", p + "pad_value"], [p + "padded2"], mode="constant",
                         name=p + "pad2"),
        helper.make_node("Conv", [p + "padded2", p + "conv2.weight", p + "conv2.bias"],
                         [p + ("conv2" if final_relu else "logits")], kernel_shape=[3, 3], group=groups,
                         name=p + "conv2"),
    ]
    if final_relu:
        nodes.append(helper.make_node("Relu", [p + "conv2"], [p + "logits"], name=p + "relu2"))
    return nodes


def _pad_initializers(prefix: str):
    pads = np.array([0, 0, 1, 1, 0, 0, 1, 1], dtype=np.int64)  # [begin N, C, H, W, end N, C, H, W]
    return [numpy_helper.from_array(pads, prefix + "pads"),
            numpy_helper.from_array(np.array(1.0, dtype=np.float32), prefix + "pad_value")]


def _io(out_shape: Sequence):
    grid = helper.make_tensor_value_info(INPUT_NAME, TensorProto.FLOAT, [BATCH_DIM, 1, SECTORS, RINGS])
    probs = helper.make_tensor_value_info(OUTPUT_NAME, TensorProto.FLOAT, [BATCH_DIM, *out_shape])
    return grid, probs


def _model(graph) -> onnx.ModelProto:
    model = helper.make_model(graph, opset_imports=[helper.make_opsetid("", OPSET)], producer_name=PRODUCER)
    model.ir_version = IR_VERSION
    return model


def actor_model(weights: dict, name: str = "smartbsp_actor") -> onnx.ModelProto:
    """One actor's ONNX model (the contract's per-actor file) from `actor_weights(actor)`."""
    final_relu = weights["variant"] == "paper"
    nodes = _conv_nodes("", final_relu)
    nodes += [
        helper.make_node("Reshape", ["logits", "shape"], ["logits2d"], name="reshape"),
        helper.make_node("Softmax", ["logits2d"], [OUTPUT_NAME], axis=1, name="softmax_rows"),
    ]
    inits = _pad_initializers("") + [
        numpy_helper.from_array(weights["w1"], "conv1.weight"),
        numpy_helper.from_array(weights["b1"], "conv1.bias"),
        numpy_helper.from_array(weights["w2"], "conv2.weight"),
        numpy_helper.from_array(weights["b2"], "conv2.bias"),
        numpy_helper.from_array(np.array([-1, SECTORS, RINGS], dtype=np.int64), "shape"),
    ]
    grid, probs = _io([SECTORS, RINGS])
    return _model(helper.make_graph(nodes, name, [grid], [probs], initializer=inits))


def conv_as_matrix(weight: np.ndarray, bias: np.ndarray, pad_value: float = 1.0):
    """A 3x3 convolution over a padded 5x5 grid as an affine map on the flattened grid: (A, c).

    For input h [C_in, 5, 5] padded by 1 with `pad_value`, `conv(pad(h)) = h.reshape(-1) @ A + c` with
    A [C_in*25, C_out*25] holding copies of the weights (no arithmetic) and c [C_out*25] the bias plus
    the weights that fall on the padding, summed in float64.
    """
    c_out, c_in = weight.shape[:2]
    a = np.zeros((c_in, SECTORS, RINGS, c_out, SECTORS, RINGS), dtype=np.float32)
    border = np.zeros((c_out, SECTORS, RINGS), dtype=np.float64)
    w64 = weight.astype(np.float64)
    for i in range(SECTORS):
        for j in range(RINGS):
            for dy in range(3):
                for dx in range(3):
                    ii, jj = i + dy - 1, j + dx - 1
                    if 0 <= ii < SECTORS and 0 <= jj < RINGS:
                        a[:, ii, jj, :, i, j] = weight[:, :, dy, dx].T
                    else:
                        border[:, i, j] += pad_value * w64[:, :, dy, dx].sum(axis=1)
    c = border + bias.astype(np.float64)[:, None, None]
    return a.reshape(c_in * SECTORS * RINGS, c_out * SECTORS * RINGS), c.reshape(-1).astype(np.float32)


def merged_model(weights: Sequence[dict], name: str = "smartbsp_actors") -> onnx.ModelProto:
    """All actors as one graph: grid [N,1,5,5] -> probs [N, K actors, 5 rows, 5 columns].

    Each actor's two padded convolutions on the fixed 5x5 grid are affine maps, written here as
    their exact matrices (`conv_as_matrix`): one Gemm [25 -> K*C*25] computes every actor's hidden
    layer, one batched MatMul [K, C*25 -> 25] every actor's logits. Per actor this is the same
    function as its own file up to float32 summation order (about 1e-7); in onnxruntime it costs one
    actor file's time for all K (no padding copies, no NCHWc reorders), for one grid and for 2^16.
    (A convolution form, Conv + border offset + block-diagonal Conv, was measured 20-40% slower for
    one grid and 3x slower for 2^16.) Rows that see the same inputs tie exactly in exact arithmetic;
    in float32 neither torch's convolution nor onnxruntime's (nor this form) gives every position
    bit-identical arithmetic, so such ties come out as 1-ulp near-ties on either side, which is why
    parity reports argmax differences within a margin of 1e-6 as ties (training/parity.py).
    """
    variants = {w["variant"] for w in weights}
    if len(variants) != 1:
        raise ValueError(f"actors of different variants cannot be merged: {sorted(variants)}")
    final_relu = variants.pop() == "paper"
    k = len(weights)
    cells = SECTORS * RINGS
    first = [conv_as_matrix(w["w1"], w["b1"]) for w in weights]
    second = [conv_as_matrix(w["w2"], w["b2"]) for w in weights]
    hidden = first[0][0].shape[1]
    nodes = [
        helper.make_node("Reshape", [INPUT_NAME, "flat_shape"], ["grid_flat"], name="flatten"),
        helper.make_node("Gemm", ["grid_flat", "layer1.matrix", "layer1.offset"], ["layer1"], name="layer1"),
        helper.make_node("Relu", ["layer1"], ["hidden"], name="relu1"),
        helper.make_node("Reshape", ["hidden", "hidden_shape"], ["hidden_by_actor"], name="split_actors"),
        helper.make_node("Transpose", ["hidden_by_actor"], ["hidden_actor_major"], perm=[1, 0, 2], name="actor_major"),
        helper.make_node("MatMul", ["hidden_actor_major", "layer2.matrix"], ["layer2"], name="layer2"),
        helper.make_node("Add", ["layer2", "layer2.offset"], ["layer2_biased" if final_relu else "logits"],
                         name="layer2_offset"),
    ]
    if final_relu:
        nodes.append(helper.make_node("Relu", ["layer2_biased"], ["logits"], name="relu2"))
    nodes += [
        helper.make_node("Transpose", ["logits"], ["logits_batch_major"], perm=[1, 0, 2], name="batch_major"),
        helper.make_node("Reshape", ["logits_batch_major", "out_shape"], ["logits_grid"], name="unflatten"),
        helper.make_node("Softmax", ["logits_grid"], [OUTPUT_NAME], axis=2, name="softmax_rows"),
    ]
    inits = [
        numpy_helper.from_array(np.array([-1, cells], dtype=np.int64), "flat_shape"),
        numpy_helper.from_array(np.concatenate([a for a, _ in first], axis=1), "layer1.matrix"),
        numpy_helper.from_array(np.concatenate([c for _, c in first]), "layer1.offset"),
        numpy_helper.from_array(np.array([-1, k, hidden], dtype=np.int64), "hidden_shape"),
        numpy_helper.from_array(np.stack([a for a, _ in second]), "layer2.matrix"),
        numpy_helper.from_array(np.stack([c for _, c in second])[:, None, :], "layer2.offset"),
        numpy_helper.from_array(np.array([-1, k, SECTORS, RINGS], dtype=np.int64), "out_shape"),
    ]
    grid, probs = _io([k, SECTORS, RINGS])
    return _model(helper.make_graph(nodes, name, [grid], [probs], initializer=inits))


def weights_from_model(model: onnx.ModelProto) -> dict:
    """The weights of an actor file written by `actor_model` (by initializer name), for `merged_model`."""
    inits = {t.name: numpy_helper.to_array(t) for t in model.graph.initializer}
    missing = [n for n in ("conv1.weight", "conv1.bias", "conv2.weight", "conv2.bias") if n not in inits]
    if missing:
        raise ValueError(f"not an actor graph from {PRODUCER}: no initializer {missing}")
    variant = "paper" if any(n.op_type == "Relu" and n.output[0] == "logits" for n in model.graph.node) else "linear"
    return {"w1": inits["conv1.weight"], "b1": inits["conv1.bias"], "w2": inits["conv2.weight"],
            "b2": inits["conv2.bias"], "variant": variant}
