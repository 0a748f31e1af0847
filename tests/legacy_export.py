"""torch's deprecated TorchScript ONNX exporter, as the tests' outside reference for actor files."""
import io
import warnings

import pytest


def legacy_onnx(actor, batch_dim: str = "N") -> bytes:
    """`actor` exported with `dynamo=False, opset_version=13` and a dynamic batch named `batch_dim`.
    Skips the calling test once that exporter is gone: there is then nothing to compare with."""
    import torch

    buf = io.BytesIO()
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            torch.onnx.export(actor, torch.ones(2, 1, 5, 5), buf, dynamo=False, opset_version=13,
                              input_names=["grid"], output_names=["probs"],
                              dynamic_axes={"grid": {0: batch_dim}, "probs": {0: batch_dim}})
    except Exception as exc:
        pytest.skip(f"legacy torch.onnx exporter unavailable: {exc}")
    return buf.getvalue()
