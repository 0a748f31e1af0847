"""The actors' ONNX graphs, built node by node with `onnx.helper` from trained weights.

Why not `torch.onnx.export`: in torch 2.13 the default (dynamo) exporter cannot go below opset 18
for this graph and writes IR version 10, which onnxruntime 1.10/1.11 and TensorRT 8.2 (JetPack 4.6
on the Nano) do not load; the legacy TorchScript exporter still writes opset 13 but is deprecated
and will go away. An actor is a handful of operators, so its graph is written here directly, in the
contract's form, and a test checks it against the legacy exporter while that still exists.

Padding: the torch actor pads with 1.0 (free) before each convolution. TensorRT's ONNX parser up to
8.2 accepts only zero constant padding (onnx-tensorrt: "Assertion failed: mode == constant &&
value == 0"; non-zero values came after 8.2), so the files do not use a Pad node. Instead the graph
runs on activations shifted down by 1, whose padding is 0: pad1(h) = pad0(h - 1) + 1, so
conv(pad1(h)) + b = conv(pad0(h - 1)) + b + sum(W), a zero-padded Conv with a folded per-channel
bias (`folded_bias`, summed in float64). The input is shifted once (grid - 1: free 0, occupied -1),
and between layers relu(z) - 1 = max(z - 1, -1) is a Clip at -1 of a Conv whose folded bias
includes the -1. The same function up to float32 rounding (a few 1e-7 on probs), and each layer is
one Conv with its bias and activation, which onnxruntime fuses into a single kernel (docs/onnx.md).

Graph of one actor with L conv layers (docs/onnx.md, "The contract"; L = 2 for the paper):
  grid [N,1,5,5] -> Sub(1) -> Conv(3x3, zero pads, folded bias) -> Clip(-1, max) -> ...
  -> Conv(1, 3x3, zero pads, folded bias) [-> Relu for the `paper` variant] -> Reshape [N,5,5]
  -> Softmax(axis=1) -> probs
"""
from typing import Sequence

import numpy as np
import onnx
from onnx import TensorProto, helper, numpy_helper

from deploy.models_contract import BATCH_DIM, INPUT_NAME, IR_VERSION, OPSET, OUTPUT_NAME
from smartbsp.grid import RINGS, SECTORS

PAPER_SHAPE = (SECTORS, RINGS)
PRODUCER = "smartbsp.training.onnx_graph"
PAD_VALUE = 1.0  # the actor pads its input and its hidden layer with 1.0 (training/networks.py)


def _names(layer: int):
    """Initializer names of conv layer `layer` (1-based): weight and folded bias."""
    return f"conv{layer}.weight", f"conv{layer}.folded_bias"


def folded_bias(weight: np.ndarray, bias: np.ndarray, hidden: bool) -> np.ndarray:
    """[C_out] the bias of a zero-padded Conv on activations shifted by -1 that computes
    conv(pad(h, 1.0)) + bias (minus 1 more for a hidden layer, whose Clip at -1 is then relu - 1);
    summed in float64, rounded once to float32."""
    folded = bias.astype(np.float64) + weight.astype(np.float64).sum(axis=(1, 2, 3)) - (PAD_VALUE if hidden else 0.0)
    return folded.astype(np.float32)


def actor_weights(actor) -> dict:
    """A torch Actor as the graphs' float32 weights: per layer the weight [C_out, C_in, 3, 3] and
    the folded bias [C_out], and the variant."""
    sd = {k: v.detach().cpu().numpy().astype(np.float32) for k, v in actor.state_dict().items()}
    layers = range(1, actor.layers + 1)
    return {"weights": [sd[f"conv{i}.weight"] for i in layers],
            "biases": [folded_bias(sd[f"conv{i}.weight"], sd[f"conv{i}.bias"], i < actor.layers) for i in layers],
            "variant": actor.variant}


def _io(out_shape: Sequence, grid_shape: Sequence):
    grid = helper.make_tensor_value_info(INPUT_NAME, TensorProto.FLOAT, [BATCH_DIM, 1, *grid_shape])
    probs = helper.make_tensor_value_info(OUTPUT_NAME, TensorProto.FLOAT, [BATCH_DIM, *out_shape])
    return grid, probs


def _model(graph) -> onnx.ModelProto:
    model = helper.make_model(graph, opset_imports=[helper.make_opsetid("", OPSET)], producer_name=PRODUCER)
    model.ir_version = IR_VERSION
    return model


def _conv_nodes(layers: int, final_relu: bool, groups: int = 1) -> list:
    """grid -> "logits": the input shifted by -1, per layer a zero-padded Conv with its folded bias,
    Clip at -1 between layers [and Relu after the last]; the same nodes for one actor's file and,
    with `groups` = K, for the merged graph (where the hidden C -> C layers are grouped)."""
    nodes = [helper.make_node("Sub", [INPUT_NAME, "pad_value"], ["shifted"], name="shift")]
    source = "shifted"
    for i in range(1, layers + 1):
        last = i == layers
        group = {"group": groups} if 1 < i < layers and groups > 1 else {}
        out = "logits" if last and not final_relu else f"conv{i}"
        nodes.append(helper.make_node("Conv", [source, *_names(i)], [out], kernel_shape=[3, 3],
                                      pads=[1, 1, 1, 1], name=f"conv{i}", **group))
        if not last:
            source = f"hidden{i}"
            nodes.append(helper.make_node("Clip", [out, "clip_min", "clip_max"], [source], name=f"clip{i}"))
        elif final_relu:
            nodes.append(helper.make_node("Relu", [out], ["logits"], name=f"relu{i}"))
    return nodes


def _initializers(weights: Sequence[np.ndarray], biases: Sequence[np.ndarray]) -> list:
    inits = [numpy_helper.from_array(np.array(PAD_VALUE, dtype=np.float32), "pad_value"),
             numpy_helper.from_array(np.array(-PAD_VALUE, dtype=np.float32), "clip_min"),
             # a finite max: TensorRT 8.2's parser wants both bounds as initializers
             numpy_helper.from_array(np.array(np.finfo(np.float32).max, dtype=np.float32), "clip_max")]
    for i, (w, b) in enumerate(zip(weights, biases), start=1):
        inits += [numpy_helper.from_array(w, _names(i)[0]), numpy_helper.from_array(b, _names(i)[1])]
    return inits


def actor_model(weights: dict, name: str = "smartbsp_actor", grid_shape: Sequence = PAPER_SHAPE) -> onnx.ModelProto:
    """One actor's ONNX model (the contract's per-actor file: grid [N,1,S,R] -> probs [N,S,R]) from
    `actor_weights(actor)`, for a grid of `grid_shape` (S, R)."""
    nodes = _conv_nodes(len(weights["weights"]), weights["variant"] == "paper")
    nodes += [
        helper.make_node("Reshape", ["logits", "shape"], ["logits2d"], name="reshape"),
        helper.make_node("Softmax", ["logits2d"], [OUTPUT_NAME], axis=1, name="softmax_rows"),
    ]
    inits = _initializers(weights["weights"], weights["biases"])
    inits.append(numpy_helper.from_array(np.array([-1, *grid_shape], dtype=np.int64), "shape"))
    grid, probs = _io(list(grid_shape), grid_shape)
    return _model(helper.make_graph(nodes, name, [grid], [probs], initializer=inits))


def merged_model(weights: Sequence[dict], name: str = "smartbsp_actors",
                 grid_shape: Sequence = PAPER_SHAPE) -> onnx.ModelProto:
    """All actors as one graph: grid [N,1,S,R] -> probs [N, K actors, S rows, R columns].

    The first Conv maps the grid to all K*C channels (the actors' first layers stacked); each hidden
    C -> C Conv is grouped (group = K), so actor k's channels see only actor k's; the last Conv
    (K*C -> K) has block-diagonal weights, actor k's logits reading only its own C channels, and
    Softmax runs over the rows (axis 2). The zeros add exact zeros, so each actor computes what its
    own file computes: under onnxruntime the merged graph agrees with the files to float32 rounding
    (about 1e-7), in one call. This form is the fastest measured (docs/onnx.md, "The merged graph"):
    a grouped last Conv runs slowly in onnxruntime, block-diagonal hidden layers do 5x the work.
    """
    shapes = {(w["variant"], tuple(x.shape for x in w["weights"])) for w in weights}
    if len(shapes) != 1:
        raise ValueError(f"actors of different variants or shapes cannot be merged: {sorted(shapes)}")
    first = weights[0]
    layers = len(first["weights"])
    nodes = _conv_nodes(layers, first["variant"] == "paper", groups=len(weights))
    nodes.append(helper.make_node("Softmax", ["logits"], [OUTPUT_NAME], axis=2, name="softmax_rows"))
    stacked_w = [np.concatenate([w["weights"][i] for w in weights], axis=0) for i in range(layers - 1)]
    k, channels = len(weights), first["weights"][-1].shape[1]
    last = np.zeros((k, k * channels, 3, 3), dtype=np.float32)
    for i, w in enumerate(weights):
        last[i, i * channels:(i + 1) * channels] = w["weights"][-1][0]
    stacked_w.append(last)
    stacked_b = [np.concatenate([w["biases"][i] for w in weights], axis=0) for i in range(layers)]
    grid, probs = _io([len(weights), *grid_shape], grid_shape)
    return _model(helper.make_graph(nodes, name, [grid], [probs], initializer=_initializers(stacked_w, stacked_b)))


def weights_from_model(model: onnx.ModelProto) -> dict:
    """The weights of an actor file written by `actor_model` (by initializer name), for `merged_model`."""
    inits = {t.name: numpy_helper.to_array(t) for t in model.graph.initializer}
    layers = 0
    while all(n in inits for n in _names(layers + 1)):
        layers += 1
    if layers < 2:
        raise ValueError(f"not an actor graph from {PRODUCER}: no initializers {list(_names(layers + 1))}")
    variant = "paper" if any(n.op_type == "Relu" and n.output[0] == "logits" for n in model.graph.node) else "linear"
    return {"weights": [inits[_names(i)[0]] for i in range(1, layers + 1)],
            "biases": [inits[_names(i)[1]] for i in range(1, layers + 1)], "variant": variant}
