"""ONNX export of ReID models (``reidmot reid export --onnx``).

The exported graph takes ``input`` ``(batch, 3, H, W)`` float32 (ImageNet-normalised RGB, see
:mod:`reidmot.reid.transforms`; the batch axis is dynamic) and returns ``embedding`` ``(batch, d)`` float32,
L2-normalised. Metadata (``reidmot.model_config`` JSON with name / d / input size, ``reidmot.embedding_dim``,
``reidmot.mean``, ``reidmot.std``, and ``reidmot.trained = false`` for a model without trained weights)
lets :class:`~reidmot.reid.embedder.OnnxEmbedder` preprocess exactly as the
torch backend does. Uses the TorchScript-based exporter (``dynamo=False``), which needs no extra packages.
"""

from __future__ import annotations

import copy
import io
import json
import warnings
from pathlib import Path

import torch

from reidmot.data.atomic import atomic_write_bytes
from reidmot.reid.transforms import IMAGENET_MEAN, IMAGENET_STD
from reidmot.reid.weights import model_trained_metadata

DEFAULT_OPSET = 17


class _InferenceWrapper(torch.nn.Module):
    def __init__(self, model):
        super().__init__()
        self.model = model

    def forward(self, x):
        return self.model(x)


def export_onnx_bytes(model, opset: int = DEFAULT_OPSET, dynamic_batch: bool = True) -> bytes:
    """Serialise ``model`` (a :class:`~reidmot.reid.models.ReIDModel`) to ONNX bytes, with reidmot metadata."""
    import onnx

    m = copy.deepcopy(model).cpu().eval()
    h, w = model.input_size
    dummy = torch.zeros(2, 3, h, w)
    buf = io.BytesIO()
    # nn.MultiheadAttention's fused fast path (aten::_native_multi_head_attention) has no ONNX symbolic:
    # switch it off while tracing so ViTs export too, and restore the user's setting afterwards.
    # Constant folding is left to onnxruntime (it folds at session creation; tracing-time folding is slow).
    fastpath = torch.backends.mha.get_fastpath_enabled()
    torch.backends.mha.set_fastpath_enabled(False)
    try:
        with warnings.catch_warnings(), torch.no_grad():
            warnings.simplefilter("ignore")
            torch.onnx.export(
                _InferenceWrapper(m),
                (dummy,),
                buf,
                input_names=["input"],
                output_names=["embedding"],
                dynamic_axes={"input": {0: "batch"}, "embedding": {0: "batch"}} if dynamic_batch else None,
                opset_version=opset,
                dynamo=False,
                do_constant_folding=False,
            )
    finally:
        torch.backends.mha.set_fastpath_enabled(fastpath)
    proto = onnx.load_from_string(buf.getvalue())
    cfg = model.config.to_dict()
    cfg["embedding_dim"] = int(model.embedding_dim)
    meta = {
        "reidmot.model_config": json.dumps(cfg),
        "reidmot.embedding_dim": str(int(model.embedding_dim)),
        "reidmot.mean": json.dumps([float(v) for v in IMAGENET_MEAN]),
        "reidmot.std": json.dumps([float(v) for v in IMAGENET_STD]),
    }
    meta.update(model_trained_metadata(model))  # "reidmot.trained": false for an untrained model
    for k, v in meta.items():
        p = proto.metadata_props.add()
        p.key, p.value = k, v
    return proto.SerializeToString()


def export_onnx(model, path, opset: int = DEFAULT_OPSET, dynamic_batch: bool = True) -> Path:
    """Export ``model`` to ``path`` (written atomically); returns the path."""
    return atomic_write_bytes(Path(path), export_onnx_bytes(model, opset, dynamic_batch))
