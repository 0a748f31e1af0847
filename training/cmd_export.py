"""Export trained actors to ONNX: five actor files (opset 13, IR 7), merged.onnx and manifest.json.

The graphs are built with onnx.helper from the trained weights (not torch.onnx.export; see
docs/onnx.md), re-opened and checked against the contract, and compared with torch on a quick
sample. `smartbsp verify` is the full parity check.

Examples:
  smartbsp export training/pretrained --out deploy/models
  smartbsp verify deploy/models --checkpoints training/pretrained
"""
import logging

log = logging.getLogger("smartbsp.export")


def add_arguments(parser):
    parser.add_argument("checkpoints", metavar="CHECKPOINTS", help="checkpoints folder from `smartbsp train`")
    from smartbsp import validate as v

    parser.add_argument("--out", required=True, metavar="MODELS", type=v.OUT_DIR,
                        help="models folder to write (replaced only once the new one is verified)")


def run(args) -> int:
    from .export import export

    out = export(args.checkpoints, args.out)
    log.info("wrote %s", out)
    return 0
