"""Embedders: a batch of image crops → L2-normalised float32 embeddings. The tracker's ReID entry point.

Stable interface (every embedder)::

    emb = embedder.embed(crops)      # crops: list of (H, W, 3) uint8 RGB numpy arrays, any sizes
    emb.shape == (len(crops), embedder.embedding_dim); emb.dtype == float32; rows have unit L2 norm
    embedder.embedding_dim, embedder.name, embedder.backend

Cosine similarity of two embeddings is then their dot product. An empty list gives a ``(0, d)`` array.
All crops are preprocessed in one place (:func:`reidmot.reid.transforms.preprocess_crops`), in bounded chunks of
``batch_size`` crops (default 8 on CPU, 64 on a GPU): each chunk is preprocessed and embedded before the next one,
so memory stays bounded and per-crop speed stays at its CPU optimum (a batch of 64 is about 2× slower per crop
than 8 on a CPU; ``docs/benchmarks-reid.md``).

* :class:`TorchEmbedder` — a :class:`~reidmot.reid.models.ReIDModel` in eval mode on ``device``.
* :class:`OnnxEmbedder` — the same network exported to ONNX (:func:`reidmot.reid.export.export_onnx`), run by
  onnxruntime; agrees with the torch backend to 1e-5. Its input size and mean/std come from the file's metadata.
* :class:`ColorHistogramEmbedder` — NumPy only: per horizontal stripe, a joint RGB histogram; a cheap,
  deterministic appearance baseline (and a torch-free stand-in in tests).

Threads: ``num_threads`` (default 1) is applied to torch (``torch.set_num_threads``, process-wide) and to the
onnxruntime session (intra-op threads). One thread is the default because the embedder shares the CPU with the
tracker and the detector: under load two torch threads were 20× slower than one here.

:func:`build_embedder` makes any of them from a name.
"""

from __future__ import annotations

import json
from collections.abc import Sequence
from pathlib import Path

import numpy as np

from reidmot.reid.transforms import IMAGENET_MEAN, IMAGENET_STD, check_crop, preprocess_crops
from reidmot.reid.weights import COLOR_HISTOGRAM_NAMES

#: crops per chunk on a CPU (preprocessed and embedded together); see docs/benchmarks-reid.md
DEFAULT_CPU_BATCH = 8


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
    batch_size: int = DEFAULT_CPU_BATCH
    mean: tuple[float, ...] = tuple(float(v) for v in IMAGENET_MEAN)  # per instance for ONNX files (metadata)
    std: tuple[float, ...] = tuple(float(v) for v in IMAGENET_STD)
    #: the calibrated similarity threshold record (``reidmot reid calibrate``), or ``None``; set by build_embedder
    calibration: dict | None = None

    @property
    def calibrated_threshold(self) -> float | None:
        return None if self.calibration is None else float(self.calibration["threshold"])

    def embed(self, crops: Sequence[np.ndarray]) -> np.ndarray:
        """Embed ``crops`` (list of ``(H, W, 3)`` uint8 RGB arrays) → ``(n, d)`` float32, unit L2 norm.

        Crops are preprocessed and embedded chunk by chunk (``batch_size`` crops at a time)."""
        crops = list(crops)
        if not crops:
            return np.zeros((0, self.embedding_dim), dtype=np.float32)
        b = max(1, int(self.batch_size))
        out = []
        for i in range(0, len(crops), b):
            try:
                x = preprocess_crops(crops[i : i + b], self.input_size, self.mean, self.std)
            except ValueError as err:  # name the crop by its index in the whole list
                msg = str(err)
                if msg.startswith("crop "):
                    j, rest = msg[5:].split(":", 1)
                    raise ValueError(f"crop {int(j) + i}:{rest}") from None
                raise
            out.append(self._embed_batch(x))
        return _l2(np.concatenate(out, axis=0))

    __call__ = embed

    def _embed_batch(self, x: np.ndarray) -> np.ndarray:  # pragma: no cover - abstract
        raise NotImplementedError

    def __repr__(self) -> str:
        return f"{type(self).__name__}(name={self.name!r}, d={self.embedding_dim}, input={self.input_size})"


class TorchEmbedder(Embedder):
    """PyTorch backend. ``model`` is a :class:`~reidmot.reid.models.ReIDModel` (put in eval mode here)."""

    backend = "torch"

    def __init__(self, model, device: str = "cpu", batch_size: int | None = None, name: str | None = None,
                 num_threads: int | None = None):
        import torch

        self._torch = torch
        if num_threads:
            torch.set_num_threads(int(num_threads))  # process-wide: torch has no per-module thread pool
        self.num_threads = torch.get_num_threads()
        self.device = torch.device(device)
        if batch_size is None:
            batch_size = DEFAULT_CPU_BATCH if self.device.type == "cpu" else 64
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
    ``graph_optimization``: onnxruntime's level (``none``, ``basic``, ``extended``, ``all``: the default; on this CPU
    ``all`` and ``basic`` embed at the same speed, ``benchmarks/bench_embedder_cpu.py``).
    """

    backend = "onnx"

    def __init__(self, model, batch_size: int | None = None, num_threads: int | None = 1, providers=None,
                 name: str | None = None, graph_optimization: str = "all"):
        import onnxruntime as ort

        levels = {"none": ort.GraphOptimizationLevel.ORT_DISABLE_ALL, "basic": ort.GraphOptimizationLevel.ORT_ENABLE_BASIC,
                  "extended": ort.GraphOptimizationLevel.ORT_ENABLE_EXTENDED, "all": ort.GraphOptimizationLevel.ORT_ENABLE_ALL}
        if graph_optimization not in levels:
            raise ValueError(f"graph_optimization must be one of {', '.join(levels)}, got {graph_optimization!r}")
        so = ort.SessionOptions()
        so.graph_optimization_level = levels[graph_optimization]  # "all" is onnxruntime's default
        if num_threads:
            so.intra_op_num_threads = int(num_threads)
        so.inter_op_num_threads = 1
        self.num_threads = int(num_threads) if num_threads else 0  # 0: onnxruntime's choice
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
        # the normalisation the network was exported with (ImageNet's when the file does not say)
        self.mean = np.asarray(json.loads(meta["reidmot.mean"]), np.float32) if "reidmot.mean" in meta else IMAGENET_MEAN
        self.std = np.asarray(json.loads(meta["reidmot.std"]), np.float32) if "reidmot.std" in meta else IMAGENET_STD
        if self.mean.shape != (3,) or self.std.shape != (3,) or not np.all(self.std > 0):
            raise ValueError(f"{model if isinstance(model, (str, Path)) else 'ONNX model'}: metadata reidmot.mean/"
                             f"reidmot.std must be 3 numbers each (std > 0)")
        self.batch_size = int(batch_size) if batch_size else DEFAULT_CPU_BATCH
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


BACKENDS = ("auto", "torch", "onnx")


def onnxruntime_available() -> bool:
    import importlib.util

    return importlib.util.find_spec("onnxruntime") is not None and importlib.util.find_spec("onnx") is not None


def resolve_backend(backend: str, device: str = "cpu", model_name: str = "", weights=None) -> str:
    """``auto`` → ``onnx`` on a CPU when onnxruntime is installed, else ``torch``; an ``.onnx`` model is ``onnx``."""
    if backend not in BACKENDS:
        raise ValueError(f"backend must be one of {', '.join(BACKENDS)}, got {backend!r}")
    if str(model_name).endswith(".onnx") or (weights is not None and str(weights).endswith(".onnx")):
        return "onnx"
    if backend == "auto":
        return "onnx" if str(device) == "cpu" and onnxruntime_available() else "torch"
    return backend


def _onnx_cache_dir() -> Path:
    import os

    return Path(os.environ.get("REIDMOT_CACHE_DIR", Path.home() / ".cache" / "reidmot")) / "onnx"


def _cached_onnx_bytes(model, model_name: str, weights) -> bytes:
    """ONNX export of ``model``; cached on disk under a hash of the weights file, the model config and the torch
    version when the weights are a file (trained networks), so the export (1–10 s) runs once per model."""
    import hashlib

    import torch

    from reidmot.data.atomic import atomic_write_bytes
    from reidmot.reid.export import DEFAULT_OPSET, export_onnx_bytes

    src = weights if weights is not None else (model_name if Path(str(model_name)).is_file() else None)
    if src is None:
        return export_onnx_bytes(model)
    h = hashlib.sha256()
    with open(src, "rb") as fh:
        for chunk in iter(lambda: fh.read(1 << 20), b""):
            h.update(chunk)
    h.update(json.dumps([model.config.to_dict(), torch.__version__, DEFAULT_OPSET, "v1"], sort_keys=True).encode())
    path = _onnx_cache_dir() / f"{model.config.name}-{h.hexdigest()[:24]}.onnx"
    if path.is_file():
        return path.read_bytes()
    data = export_onnx_bytes(model)
    try:
        atomic_write_bytes(path, data)
    except OSError:  # a read-only home: the in-memory export is enough
        pass
    return data


def build_embedder(
    model_name: str,
    weights=None,
    backend: str = "auto",
    device: str = "cpu",
    embedding_dim: int | None = None,
    batch_size: int | None = None,
    num_threads: int | None = 1,
    head: str | None = None,
    input_size: tuple[int, int] | None = None,
    calibration=None,
) -> Embedder:
    """Make an embedder.

    Args:
        model_name: a zoo name (:data:`reidmot.reid.models.MODEL_NAMES`), a reidmot training checkpoint, a
            ``.onnx`` file (always run by onnxruntime), or ``"color_histogram"``.
        weights: for a zoo name: a reidmot checkpoint, a Torchreid OSNet checkpoint (its own 512-d feature is
            used) or a torchvision backbone state dict; ``None`` = random initialisation (for tests/benchmarks;
            the tracking commands refuse it, :func:`reidmot.reid.weights.check_trained`).
        backend: ``"auto"`` (default: onnxruntime on a CPU when installed — the torch model is exported on the
            fly, cached on disk for a weights file — else torch), ``"torch"`` or ``"onnx"``.
        device: torch device for the torch backend (``"cpu"``, ``"cuda"``, ``"cuda:1"``).
        embedding_dim: ``d`` of a freshly built BNNeck head; refused when it contradicts the weights (a
            checkpoint's d, or Torchreid OSNet's own 512-d feature). ``None``: the weights' d, else 512.
        batch_size: crops per chunk (default 8 on CPU, 64 on a GPU).
        num_threads: CPU threads, applied to torch (``torch.set_num_threads``) and to onnxruntime (intra-op);
            default 1; ``None`` or 0 leaves the libraries' defaults.
        calibration: a calibration JSON (``reidmot reid calibrate``); default: the sidecar next to the weights
            (``<weights>.calibration.json``) when it exists. Sets ``embedder.calibration``.
    """
    from reidmot.reid.calibration import load_calibration

    if model_name in COLOR_HISTOGRAM_NAMES:
        emb = ColorHistogramEmbedder()
        emb.calibration = load_calibration(model_name, weights, calibration) if calibration else None
        return emb
    backend = resolve_backend(backend, device, model_name, weights)
    if str(model_name).endswith(".onnx"):
        emb = OnnxEmbedder(model_name, batch_size=batch_size, num_threads=num_threads)
    elif weights is not None and str(weights).endswith(".onnx"):
        emb = OnnxEmbedder(weights, batch_size=batch_size, num_threads=num_threads, name=model_name)
    else:
        from reidmot.reid.models import load_model

        model = load_model(model_name, weights=weights, embedding_dim=embedding_dim, head=head, input_size=input_size)
        if backend == "torch":
            emb = TorchEmbedder(model, device=device, batch_size=batch_size, num_threads=num_threads)
        else:
            emb = OnnxEmbedder(_cached_onnx_bytes(model, model_name, weights), batch_size=batch_size,
                               num_threads=num_threads, name=model.config.name)
        emb.trained = bool(getattr(model, "trained", True))
    emb.calibration = load_calibration(model_name, weights, calibration)
    return emb


__all__ = [
    "IMAGENET_MEAN",
    "IMAGENET_STD",
    "ColorHistogramEmbedder",
    "Embedder",
    "OnnxEmbedder",
    "TorchEmbedder",
    "build_embedder",
]
