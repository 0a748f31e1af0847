"""The models-folder contract, defined once: export writes it, verify and the runtime check it.

A models folder holds `manifest.json` (format `smartbsp.models/1`, its `grid`, one entry per actor
with its file and sha256) and one ONNX file per actor: input `grid` float32 [N, 1, S, R], output
`probs` float32 [N, S, R] (each column a softmax over the S rows), opset 13 of the default domain,
IR version 7, no external data, so that onnxruntime 1.10+ and TensorRT 8.2 (JetPack 4.6) load it.
docs/onnx.md documents it; a folder that follows it, wherever it came from, runs in every command.
"""
MANIFEST = "manifest.json"
FORMAT = "smartbsp.models/1"
MERGED = "merged.onnx"  # optional: all actors in one graph (manifest key `merged`)
OPSET = 13
IR_VERSION = 7
INPUT_NAME = "grid"
OUTPUT_NAME = "probs"
BATCH_DIM = "N"  # the dynamic batch dimension's name
