"""Just enough of the ONNX protobuf wire format to check and merge actor files without the `onnx` package.

The vehicle runtime has onnxruntime but not `onnx` (nor protobuf's Python package), and
onnxruntime does not report a model's opset or IR version. ONNX files are protocol buffers, whose
wire format is small: a message is a sequence of (field number, wire type, value) records. This
module reads the few fields the runtime checks (ModelProto.ir_version, opset_import, whether any
initializer lives in external data) and writes the few messages needed to compose several actor
graphs into one (`compose`). Field numbers are those of onnx/onnx.proto (IR version 7 and later).
"""
import struct
from dataclasses import dataclass
from typing import Dict, Iterator, List, Sequence, Tuple, Union

VARINT, FIXED64, LENGTH, FIXED32 = 0, 1, 2, 5

# ModelProto
M_IR_VERSION, M_PRODUCER_NAME, M_GRAPH, M_OPSET_IMPORT = 1, 2, 7, 8
# OperatorSetIdProto
OS_DOMAIN, OS_VERSION = 1, 2
# GraphProto
G_NODE, G_NAME, G_INITIALIZER, G_INPUT, G_OUTPUT, G_VALUE_INFO, G_QUANT, G_SPARSE_INIT = 1, 2, 5, 11, 12, 13, 14, 15
# NodeProto
N_INPUT, N_OUTPUT, N_NAME, N_OP_TYPE, N_ATTRIBUTE = 1, 2, 3, 4, 5
# AttributeProto
A_NAME, A_I, A_G, A_GRAPHS, A_TYPE = 1, 3, 6, 11, 20
ATTR_INT = 2
# TensorProto
T_DIMS, T_DATA_TYPE, T_NAME, T_RAW_DATA, T_EXTERNAL_DATA, T_DATA_LOCATION = 1, 2, 8, 9, 13, 14
TENSOR_INT64, TENSOR_FLOAT = 7, 1
LOCATION_EXTERNAL = 1
# SparseTensorProto
S_VALUES, S_INDICES = 1, 2
# ValueInfoProto / TypeProto / TypeProto.Tensor / TensorShapeProto / Dimension
V_NAME, V_TYPE = 1, 2
TY_TENSOR = 1
TT_ELEM_TYPE, TT_SHAPE = 1, 2
SH_DIM = 1
D_VALUE, D_PARAM = 1, 2
# TensorAnnotation (quantization_annotation)
QA_TENSOR_NAME = 1

Value = Union[int, bytes]
Field = Tuple[int, int, Value]


class WireError(ValueError):
    """The bytes are not a well-formed protocol buffer (truncated, or not an ONNX file)."""


def _read_varint(buf: bytes, pos: int) -> Tuple[int, int]:
    result = 0
    shift = 0
    while True:
        if pos >= len(buf):
            raise WireError("truncated varint")
        byte = buf[pos]
        pos += 1
        result |= (byte & 0x7F) << shift
        if not byte & 0x80:
            return result, pos
        shift += 7
        if shift > 63:
            raise WireError("varint longer than 10 bytes")


def fields(buf: bytes) -> Iterator[Field]:
    """The (field number, wire type, value) records of one message; value is an int or bytes."""
    pos = 0
    end = len(buf)
    while pos < end:
        key, pos = _read_varint(buf, pos)
        number, wire = key >> 3, key & 7
        if number == 0:
            raise WireError("field number 0")
        if wire == VARINT:
            value, pos = _read_varint(buf, pos)
        elif wire == FIXED64:
            if pos + 8 > end:
                raise WireError("truncated fixed64")
            value, pos = int.from_bytes(buf[pos:pos + 8], "little"), pos + 8
        elif wire == FIXED32:
            if pos + 4 > end:
                raise WireError("truncated fixed32")
            value, pos = int.from_bytes(buf[pos:pos + 4], "little"), pos + 4
        elif wire == LENGTH:
            size, pos = _read_varint(buf, pos)
            if pos + size > end:
                raise WireError(f"field {number}: {size} bytes announced, {end - pos} left (truncated)")
            value, pos = bytes(buf[pos:pos + size]), pos + size
        else:
            raise WireError(f"field {number}: unsupported wire type {wire}")
        yield number, wire, value


def _varint(value: int) -> bytes:
    value &= (1 << 64) - 1  # negative int64 as two's complement, as protobuf does
    out = bytearray()
    while True:
        byte = value & 0x7F
        value >>= 7
        if value:
            out.append(byte | 0x80)
        else:
            out.append(byte)
            return bytes(out)


def encode(records: Sequence[Field]) -> bytes:
    out = bytearray()
    for number, wire, value in records:
        out += _varint((number << 3) | wire)
        if wire == VARINT:
            out += _varint(int(value))
        elif wire == FIXED64:
            out += int(value).to_bytes(8, "little")
        elif wire == FIXED32:
            out += int(value).to_bytes(4, "little")
        else:
            data = value.encode() if isinstance(value, str) else bytes(value)
            out += _varint(len(data)) + data
    return bytes(out)


def _str(number: int, text: str) -> Field:
    return number, LENGTH, text.encode()


@dataclass(frozen=True)
class ModelInfo:
    """What the runtime checks of an ONNX file: IR version, opsets by domain, external data."""

    ir_version: int
    opsets: Dict[str, int]
    external_data: bool
    graph: bytes


def read_model(data: bytes) -> ModelInfo:
    """Parse the top of a ModelProto; raises WireError on malformed or truncated bytes."""
    ir_version = None
    opsets = {}
    graph = None
    for number, wire, value in fields(data):
        if number == M_IR_VERSION and wire == VARINT:
            ir_version = value
        elif number == M_OPSET_IMPORT and wire == LENGTH:
            domain, version = "", None
            for n, w, v in fields(value):
                if n == OS_DOMAIN and w == LENGTH:
                    domain = v.decode("utf-8", "replace")
                elif n == OS_VERSION and w == VARINT:
                    version = v
            opsets["" if domain == "ai.onnx" else domain] = version
        elif number == M_GRAPH and wire == LENGTH:
            graph = value
    if ir_version is None or graph is None:
        raise WireError("no ir_version or no graph: not an ONNX model")
    return ModelInfo(ir_version, opsets, _has_external_data(graph), graph)


def _has_external_data(graph: bytes) -> bool:
    for number, wire, value in fields(graph):
        if number == G_INITIALIZER and wire == LENGTH:
            for n, w, v in fields(value):
                if (n == T_DATA_LOCATION and w == VARINT and v == LOCATION_EXTERNAL) or n == T_EXTERNAL_DATA:
                    return True
    return False


# --- composing graphs -------------------------------------------------------------------------

def _rename_records(records, names: Sequence[int], rename) -> List[Field]:
    return [(n, w, rename(v.decode()).encode()) if n in names and w == LENGTH else (n, w, v) for n, w, v in records]


def _rename_tensor(tensor: bytes, rename) -> bytes:
    return encode(_rename_records(fields(tensor), (T_NAME,), rename))


def _rename_node(node: bytes, rename) -> bytes:
    out = []
    for n, w, v in fields(node):
        if n in (N_INPUT, N_OUTPUT, N_NAME) and w == LENGTH:
            v = rename(v.decode()).encode()
        elif n == N_ATTRIBUTE and w == LENGTH:
            attr = []
            for an, aw, av in fields(v):
                if an in (A_G, A_GRAPHS) and aw == LENGTH:
                    av = _rename_graph(av, rename)
                attr.append((an, aw, av))
            v = encode(attr)
        out.append((n, w, v))
    return encode(out)


def _rename_graph(graph: bytes, rename) -> bytes:
    """Every tensor name in a graph (nodes, initializers, inputs, outputs, subgraphs) through `rename`."""
    out = []
    for n, w, v in fields(graph):
        if w == LENGTH:
            if n == G_NODE:
                v = _rename_node(v, rename)
            elif n == G_INITIALIZER:
                v = _rename_tensor(v, rename)
            elif n == G_SPARSE_INIT:
                v = encode([(sn, sw, _rename_tensor(sv, rename) if sn in (S_VALUES, S_INDICES) else sv)
                            for sn, sw, sv in fields(v)])
            elif n in (G_INPUT, G_OUTPUT, G_VALUE_INFO):
                v = encode(_rename_records(fields(v), (V_NAME,), rename))
            elif n == G_QUANT:
                v = encode(_rename_records(fields(v), (QA_TENSOR_NAME,), rename))
        out.append((n, w, v))
    return encode(out)


def _first_string(buf: bytes, number: int) -> str:
    for n, w, v in fields(buf):
        if n == number and w == LENGTH:
            return v.decode()
    return ""


def _tensor_value_info(name: str, shape: Sequence[Union[int, str]]) -> bytes:
    dims = [encode([(D_PARAM, LENGTH, d.encode())] if isinstance(d, str) else [(D_VALUE, VARINT, d)])
            for d in shape]
    tensor_type = encode([(TT_ELEM_TYPE, VARINT, TENSOR_FLOAT),
                          (TT_SHAPE, LENGTH, encode([(SH_DIM, LENGTH, d) for d in dims]))])
    return encode([_str(V_NAME, name), (V_TYPE, LENGTH, encode([(TY_TENSOR, LENGTH, tensor_type)]))])


def _int64_tensor(name: str, values: Sequence[int]) -> bytes:
    raw = struct.pack(f"<{len(values)}q", *values)
    return encode([(T_DIMS, VARINT, len(values)), (T_DATA_TYPE, VARINT, TENSOR_INT64), _str(T_NAME, name),
                   (T_RAW_DATA, LENGTH, raw)])


def _node(op_type: str, inputs: Sequence[str], outputs: Sequence[str], name: str, ints: Dict[str, int]) -> bytes:
    records = [_str(N_INPUT, i) for i in inputs] + [_str(N_OUTPUT, o) for o in outputs]
    records += [_str(N_NAME, name), _str(N_OP_TYPE, op_type)]
    for key, value in ints.items():
        records.append((N_ATTRIBUTE, LENGTH, encode([_str(A_NAME, key), (A_I, VARINT, value),
                                                     (A_TYPE, VARINT, ATTR_INT)])))
    return encode(records)


def compose(models: Sequence[bytes], input_name: str, input_shape: Sequence[int], output_name: str,
            item_shape: Sequence[int], batch_dim: str = "N", producer: str = "smartbsp.deploy.onnx_wire") -> bytes:
    """One model running `models` side by side on their shared input, outputs stacked on axis 1.

    Each model must have the one graph input `input_name` of shape [N, *input_shape] and the graph
    output `output_name` of shape [N, *item_shape]. Every other name of model k is prefixed `actor<k>/`, so the graphs
    cannot collide; the outputs are reshaped to [N, 1, *item_shape] and concatenated to
    [N, K, *item_shape]. The node arithmetic is untouched, so the result equals the K models run
    one by one, bit for bit. The default-domain opsets must agree.
    """
    infos = [read_model(m) for m in models]
    opsets = infos[0].opsets
    for k, info in enumerate(infos):
        if info.opsets != opsets:
            raise WireError(f"model {k} imports opsets {info.opsets}, model 0 {opsets}")
    nodes, inits, value_info = [], [], []
    stacked = []
    for k, info in enumerate(infos):
        prefix = f"actor{k}/"

        def rename(name, prefix=prefix):
            return name if name in ("", input_name) else prefix + name

        graph = _rename_graph(info.graph, rename)
        for n, w, v in fields(graph):
            if n == G_NODE:
                nodes.append(v)
            elif n in (G_INITIALIZER, G_SPARSE_INIT):
                inits.append((n, w, v))
            elif n == G_VALUE_INFO:
                value_info.append(v)
            elif n == G_OUTPUT and _first_string(v, V_NAME) == prefix + output_name:
                value_info.append(v)
        stacked.append(f"merge/actor{k}")
        nodes.append(_node("Reshape", [prefix + output_name, "merge/shape"], [stacked[-1]], f"merge/reshape{k}", {}))
    nodes.append(_node("Concat", stacked, [output_name], "merge/concat", {"axis": 1}))
    inits.append((G_INITIALIZER, LENGTH, _int64_tensor("merge/shape", [-1, 1, *item_shape])))
    graph = [(G_NODE, LENGTH, n) for n in nodes] + [_str(G_NAME, "merged")] + inits
    graph.append((G_INPUT, LENGTH, _tensor_value_info(input_name, [batch_dim, *input_shape])))
    graph.append((G_OUTPUT, LENGTH, _tensor_value_info(output_name, [batch_dim, len(models), *item_shape])))
    graph += [(G_VALUE_INFO, LENGTH, v) for v in value_info]
    model = [(M_IR_VERSION, VARINT, max(i.ir_version for i in infos)), _str(M_PRODUCER_NAME, producer),
             (M_GRAPH, LENGTH, encode(graph))]
    for domain, version in sorted(opsets.items()):
        model.append((M_OPSET_IMPORT, LENGTH, encode([_str(OS_DOMAIN, domain), (OS_VERSION, VARINT, version)])))
    return encode(model)
