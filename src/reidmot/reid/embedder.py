"""Embedders: a batch of image crops → L2-normalised float32 embeddings. The tracker's ReID entry point.

Stable interface (every embedder)::

    emb = embedder.embed(crops)      # crops: list of (H, W, 3) uint8 RGB numpy arrays, any sizes
    emb.shape == (len(crops), embedder.embedding_dim); emb.dtype == float32; rows have unit L2 norm
    embedder.embedding_dim, embedder.name, embedder.backend

Cosine similarity of two embeddings is then their dot product. An empty list gives a ``(0, d)`` array.
All crops are preprocessed in one place (:func:`reidmot.reid.transforms.preprocess_crops`) and sent through the
network in one batched call (chunked by ``batch_size`` to bound memory).

* :class:`TorchEmbedder` — a :class:`~reidmot.reid.models.ReIDModel` in eval mode on ``device``.
* :class:`OnnxEmbedder` — the same network exported to ONNX (:func:`reidmot.reid.export.export_onnx`), run by
  onnxruntime; agrees with the torch backend to 1e-4.
* :class:`ColorHistogramEmbedder` — NumPy only: per horizontal stripe, a joint RGB histogram; a cheap,
  deterministic appearance baseline (and a torch-free stand-in in tests).

:func:`build_embedder` makes any of them from a name.
"""

from __future__ import annotations

import json
from collections.abc import Sequence
from pathlib import Path

import numpy as np

from reidmot.reid.transforms import IMAGENET_MEAN, IMAGENET_STD, check_crop, preprocess_crops


def _l2(x: np.ndarray) -> np.ndarray:
    x = np.asarray(x, dtype=np.float32)
    n = np.linalg.norm(x, axis=1, keepdims=True)
    return (x / np.maximum(n, np.float32(1e-12))).astype(np.float32)


class Embedder:
    """Base class: subclasses implement :meth:`_embed_batch` on preprocessed ``(n, 3, H, W)`` float32 input."""

    name: str = "embedder"
    backend: str = "none"
    embedding_dim: int = 0
    input_size: tuple[int, int] = (256, 128)
    batch_size: int = 64

    def embed(self, crops: Sequence[np.ndarray]) -> np.ndarray:
        """Embed ``crops`` (list of ``(H, W, 3)`` uint8 RGB arrays) → ``(n, d)`` float32, unit L2 norm."""
        crops = list(crops)
        if not crops:
            return np.zeros((0, self.embedding_dim), dtype=np.float32)
        x = preprocess_crops(crops, self.input_size)
        out = [self._embed_batch(x[i : i + self.batch_size]) for i in range(0, len(x), self.batch_size)]
        return _l2(np.concatenate(out, axis=0))

    __call__ = embed

    def _embed_batch(self, x: np.ndarray) -> np.ndarray:  # pragma: no cover - abstract
        raise NotImplementedError

    def __repr__(self) -> str:
        return f"{type(self).__name__}(name={self.name!r}, d={self.embedding_dim}, input={self.input_size})"


class TorchEmbedder(Embedder):
    """PyTorch backend. ``model`` is a :class:`~reidmot.reid.models.ReIDModel` (put in eval mode here)."""

    backend = "torch"

    def __init__(self, model, device: str = "cpu", batch_size: int = 64, name: str | None = None):
        import torch

        self._torch = torch
        self.device = torch.device(device)
        self.model = model.to(self.device).eval()
        self.input_size = tuple(model.input_size)
        self.embedding_dim = int(model.embedding_dim)
        self.batch_size = int(batch_size)
        self.name = name or model.config.name

    def _embed_batch(self, x: np.ndarray) -> np.ndarray:
        torch = self._torch
        with torch.inference_mode():
            t = torch.from_numpy(x).to(self.device)
            return self.model(t).float().cpu().numpy()


class OnnxEmbedder(Embedder):
    """onnxruntime backend for a model exported by :func:`reidmot.reid.export.export_onnx`.

    ``model`` is a path to a ``.onnx`` file or its bytes. Input size and embedding size are read from the
    model's metadata (``reidmot.model_config``) or, failing that, from its input/output shapes.
    """

    backend = "onnx"

    def __init__(self, model, batch_size: int = 64, num_threads: int | None = None, providers=None, name: str | None = None):
        import onnxruntime as ort

        so = ort.SessionOptions()
        if num_threads:
            so.intra_op_num_threads = int(num_threads)
            so.inter_op_num_threads = 1
        # no busy-waiting worker threads: the embedder shares the CPU with the tracker and the detector
        so.add_session_config_entry("session.intra_op.allow_spinning", "0")
        src = str(model) if isinstance(model, (str, Path)) else model
        if isinstance(src, str) and not Path(src).is_file():
            raise FileNotFoundError(f"ONNX model not found: {src}")
        self.session = ort.InferenceSession(src, so, providers=providers or ["CPUExecutionProvider"])
        meta = self.session.get_modelmeta().custom_metadata_map
        cfg = json.loads(meta["reidmot.model_config"]) if "reidmot.model_config" in meta else {}
        inp = self.session.get_inputs()[0]
        self._input_name = inp.name
        shape = inp.shape
        self.input_size = tuple(cfg.get("input_size", (shape[2], shape[3])))
        out_shape = self.session.get_outputs()[0].shape
        self.embedding_dim = int(meta.get("reidmot.embedding_dim", out_shape[1]))
        self.batch_size = int(batch_size)
        self._static_batch = shape[0] if isinstance(shape[0], int) else None
        self.name = name or cfg.get("name", "onnx")

    def _embed_batch(self, x: np.ndarray) -> np.ndarray:
        if self._static_batch is not None and x.shape[0] != self._static_batch:
            return np.concatenate([self._embed_batch(x[i : i + 1]) for i in range(x.shape[0])])
        return self.session.run(None, {self._input_name: x})[0]


class ColorHistogramEmbedder(Embedder):
    """Colour-histogram descriptor (NumPy only, deterministic).

    The crop is cut into ``stripes`` horizontal bands of equal height; each band gives a joint RGB histogram
    with ``bins`` levels per channel (``bins**3`` cells), normalised to sum 1; the square roots of all bands are
    concatenated (so a dot product is the Bhattacharyya coefficient per band) and the result L2-normalised.
    ``embedding_dim = stripes * bins**3`` (default 4 × 64 = 256). Histograms are scale-invariant, so crops are
    not resized.
    """

    backend = "numpy"

    def __init__(self, bins: int = 4, stripes: int = 4):
        if bins < 1 or stripes < 1 or 256 % bins:
            raise ValueError(f"bins must divide 256 and stripes >= 1, got bins={bins}, stripes={stripes}")
        self.bins, self.stripes = int(bins), int(stripes)
        self.embedding_dim = self.stripes * self.bins**3
        self.name = f"color_histogram_{bins}x{stripes}"
        self.input_size = (0, 0)

    def embed(self, crops: Sequence[np.ndarray]) -> np.ndarray:
        crops = list(crops)
        out = np.zeros((len(crops), self.embedding_dim), dtype=np.float32)
        b = self.bins
        shift = 256 // b
        for i, c in enumerate(crops):
            img = check_crop(c, i)
            q = (img // shift).astype(np.int64)
            cell = (q[..., 0] * b + q[..., 1]) * b + q[..., 2]  # (H, W)
            H = img.shape[0]
            for s in range(self.stripes):
                y0, y1 = s * H // self.stripes, max((s + 1) * H // self.stripes, s * H // self.stripes + 1)
                band = cell[min(y0, H - 1) : min(y1, H)].ravel()
                h = np.bincount(band, minlength=b**3).astype(np.float64)
                out[i, s * b**3 : (s + 1) * b**3] = np.sqrt(h / max(h.sum(), 1.0))
        return _l2(out) if len(crops) else out

    __call__ = embed


COLOR_HISTOGRAM_NAMES = ("color_histogram", "colorhist", "histogram")


def build_embedder(
    model_name: str,
    weights=None,
    backend: str = "torch",
    device: str = "cpu",
    embedding_dim: int = 512,
    batch_size: int = 64,
    num_threads: int | None = None,
    head: str | None = None,
    input_size: tuple[int, int] | None = None,
) -> Embedder:
    """Make an embedder.

    Args:
        model_name: a zoo name (:data:`reidmot.reid.models.MODEL_NAMES`), a reidmot training checkpoint, a
            ``.onnx`` file, or ``"color_histogram"``.
        weights: for a zoo name: a reidmot checkpoint, a Torchreid OSNet checkpoint (its own 512-d feature is
            used) or a torchvision backbone state dict; ``None`` = random initialisation (for tests/benchmarks).
        backend: ``"torch"`` or ``"onnx"`` (a torch model is exported to ONNX in memory when not given a file).
        device: torch device for the torch backend (``"cpu"``, ``"cuda"``, ``"cuda:1"``).
        embedding_dim: ``d`` of a freshly built BNNeck head (ignored when a checkpoint defines it).
        num_threads: onnxruntime intra-op threads (default: onnxruntime's choice).
    """
    if model_name in COLOR_HISTOGRAM_NAMES:
        return ColorHistogramEmbedder()
    if backend not in ("torch", "onnx"):
        raise ValueError(f"backend must be 'torch' or 'onnx', got {backend!r}")
    if str(model_name).endswith(".onnx"):
        if backend != "onnx":
            raise ValueError(f"{model_name} is an ONNX file: use backend='onnx'")
        return OnnxEmbedder(model_name, batch_size=batch_size, num_threads=num_threads)
    if weights is not None and str(weights).endswith(".onnx"):
        return OnnxEmbedder(weights, batch_size=batch_size, num_threads=num_threads, name=model_name)
    from reidmot.reid.models import load_model

    model = load_model(model_name, weights=weights, embedding_dim=embedding_dim, head=head, input_size=input_size)
    if backend == "torch":
        return TorchEmbedder(model, device=device, batch_size=batch_size)
    from reidmot.reid.export import export_onnx_bytes

    return OnnxEmbedder(export_onnx_bytes(model), batch_size=batch_size, num_threads=num_threads, name=model.config.name)


__all__ = [
    "IMAGENET_MEAN",
    "IMAGENET_STD",
    "ColorHistogramEmbedder",
    "Embedder",
    "OnnxEmbedder",
    "TorchEmbedder",
    "build_embedder",
]
