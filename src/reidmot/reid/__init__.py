"""ReID: backbones, BNNeck heads, losses, samplers, training, evaluation, embedders (torch / onnxruntime).

Public API (imported lazily, so ``from reidmot.reid import ColorHistogramEmbedder`` works without torch)::

    build_model(name, embedding_dim=512, num_classes=0, pretrained=False, head="bnneck", input_size=None)
    build_embedder(model_name, weights=None, backend="torch"|"onnx", device="cpu", embedding_dim=512)
    Embedder / TorchEmbedder / OnnxEmbedder / ColorHistogramEmbedder   .embed(list of HxWx3 uint8 RGB) -> (n, d)
    export_onnx(model, path)
    TrainConfig, train, PRESETS
    MODEL_NAMES, EMBEDDING_DIMS

See ``docs/reid.md``.
"""

from __future__ import annotations

import importlib

_EXPORTS = {
    "build_model": "reidmot.reid.models",
    "load_model": "reidmot.reid.models",
    "model_from_checkpoint": "reidmot.reid.models",
    "ReIDModel": "reidmot.reid.models",
    "ModelConfig": "reidmot.reid.models",
    "BNNeckHead": "reidmot.reid.models",
    "MODEL_NAMES": "reidmot.reid.models",
    "EMBEDDING_DIMS": "reidmot.reid.models",
    "Embedder": "reidmot.reid.embedder",
    "TorchEmbedder": "reidmot.reid.embedder",
    "OnnxEmbedder": "reidmot.reid.embedder",
    "ColorHistogramEmbedder": "reidmot.reid.embedder",
    "build_embedder": "reidmot.reid.embedder",
    "preprocess_crops": "reidmot.reid.transforms",
    "export_onnx": "reidmot.reid.export",
    "TrainConfig": "reidmot.reid.training",
    "PRESETS": "reidmot.reid.training",
    "train": "reidmot.reid.training",
    "evaluate_embedder": "reidmot.reid.evaluation",
}

__all__ = sorted(_EXPORTS)


def __getattr__(name: str):
    mod = _EXPORTS.get(name)
    if mod is None:
        raise AttributeError(f"module 'reidmot.reid' has no attribute {name!r}")
    return getattr(importlib.import_module(mod), name)
