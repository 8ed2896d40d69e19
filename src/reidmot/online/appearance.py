"""The appearance branch: project 3D detections into the image, crop, embed, attach to detections.

Per frame (the paper's pipeline): every 3D detection ``[x, y, z, ry, l, w, h]`` (camera frame,
bottom centre) is projected through the sequence's ``P2`` and clipped to the image; crops that are
behind the camera, empty or smaller than ``min_crop_height × min_crop_width`` pixels are skipped and
flagged (their embedding row is NaN, so the tracker uses geometry for them); the remaining crops go
through **one** batched ``Embedder.embed`` call. A frame whose image is missing or unreadable is
tracked on geometry alone, with a single warning per sequence.

Embeddings are cached per (model, weights, embedding size, backend, sequence, detections, images,
crop settings) under a content hash, so sweeping association/memory settings never re-runs the
network. The cache also keeps the per-frame projection/cropping and embedding times measured when it
was filled, so latency can still be reported from a cached run.
"""

from __future__ import annotations

import hashlib
import io
import json
import time
from dataclasses import asdict, dataclass
from pathlib import Path

import numpy as np

from reidmot.data.atomic import atomic_write_bytes, file_sha256
from reidmot.data.detections import Detections3D, SequenceDetections
from reidmot.data.kitti import Sequence
from reidmot.data.kitti_reid import crop_boxes, normalize_aspect
from reidmot.geometry.projection import project_boxes_to_image
from reidmot.log import get_logger

_LOG = get_logger(__name__)


@dataclass
class AppearanceSettings:
    """Which embedder to use and how to cut crops.

    Attributes:
        model: ReID model name (``reidmot.reid.build_embedder``: zoo name, checkpoint, ``.onnx``,
            ``color_histogram``).
        weights: weights file or ``None``.
        backend: ``auto`` (onnxruntime on a CPU when installed, else torch), ``torch`` or ``onnx``.
        embedding_dim: ``d`` of a freshly built head (``None``: the weights' d).
        device: torch device.
        num_threads: CPU threads of the embedder (torch and onnxruntime), default 1.
        batch_size: crops per chunk (``None``: 8 on CPU, 64 on a GPU).
        input_size: ``(H, W)`` pixels the crops are resized to for the network (``None``: the model's own, e.g.
            256×128 for OSNet; a zoo model's weights run at any size, ``benchmarks/bench_embedder_cpu.py``).
        allow_untrained: accept a model without trained weights (timing runs only); by default such a model
            is refused before any work starts (:func:`reidmot.reid.weights.check_trained`).
        calibration: calibration JSON for ``emb_threshold: auto`` (``None``: the sidecar next to the
            weights, ``<weights>.calibration.json``).
        min_crop_height, min_crop_width: smallest crop embedded, pixels.
        crop_aspect: width/height the crop is cut at around the projected box's centre (the projected
            hull of a 3D box is ~1.5× wider than the person; 0.41 is KITTI's mean pedestrian aspect,
            :data:`reidmot.data.kitti_reid.PEDESTRIAN_ASPECT`); ``None`` keeps the projected box.
        cache_dir: where embeddings are cached (``None``: no cache).
    """

    model: str
    weights: str | None = None
    backend: str = "auto"
    embedding_dim: int | None = None
    device: str = "cpu"
    min_crop_height: int = 16
    min_crop_width: int = 6
    crop_aspect: float | None = 0.41
    cache_dir: str | None = None
    num_threads: int | None = 1
    batch_size: int | None = None
    allow_untrained: bool = False
    calibration: str | None = None
    input_size: tuple[int, int] | None = None  # (H, W) the network is run at; None: the model's (issue 20)

    def describe(self) -> dict:
        d = asdict(self)
        if d["input_size"] is None:  # added by issue 20: a run that does not set it records what it did before
            del d["input_size"]
        return d


def cut_detection_crops(image: np.ndarray, boxes2d: np.ndarray, valid: np.ndarray, min_h: int, min_w: int):
    """Crops for the valid 2D boxes ``[x1, y1, x2, y2]`` whose part inside the image is at least
    ``min_h × min_w`` pixels; returns (crops, used mask). Cutting is :func:`reidmot.data.kitti_reid.crop_boxes`."""
    h, w = image.shape[:2]
    used = valid.copy()
    if used.any():
        b = boxes2d[used]
        inside_w = np.minimum(b[:, 2], w) - np.maximum(b[:, 0], 0)
        inside_h = np.minimum(b[:, 3], h) - np.maximum(b[:, 1], 0)
        used[used] = (inside_h >= min_h) & (inside_w >= min_w)
    return crop_boxes(image, boxes2d[used]), used


def embed_frame(embedder, image: np.ndarray, boxes: np.ndarray, P2: np.ndarray, settings: AppearanceSettings,
                wanted: np.ndarray | None = None):
    """The appearance branch of one frame, shared by the KITTI runner and the streaming pipeline: project the
    3D ``boxes`` through ``P2``, clip, cut at ``settings.crop_aspect``, skip crops under ``min_crop_height ×
    min_crop_width`` and embed the rest in **one** ``embedder.embed`` call. ``wanted`` (a boolean mask,
    ``None``: all) limits cutting and embedding to those detections (e.g. the classes whose appearance is on);
    the others get NaN rows and do not count as embedded.

    Returns ``(rows, used, crop_seconds, embed_seconds)``: ``rows`` ``(n, d)`` float32 with NaN rows for the
    skipped detections (``None`` when no crop was embedded), ``used`` the mask of embedded detections.
    """
    t0 = time.perf_counter()
    h, w = image.shape[:2]
    boxes2d, valid = project_boxes_to_image(boxes, P2, (w, h))
    if wanted is not None:
        valid = valid & np.asarray(wanted, dtype=bool)
    if settings.crop_aspect is not None and valid.any():
        boxes2d[valid] = normalize_aspect(boxes2d[valid], settings.crop_aspect)
    crops, used = cut_detection_crops(image, boxes2d, valid, settings.min_crop_height, settings.min_crop_width)
    t1 = time.perf_counter()
    emb = embedder.embed(crops) if crops else None
    t2 = time.perf_counter()
    rows = None
    if emb is not None:
        rows = np.full((len(boxes), emb.shape[1]), np.nan, dtype=np.float32)
        rows[used] = emb
    return rows, used, t1 - t0, t2 - t1


def warm_up_embedder(embedder, settings: AppearanceSettings | None = None, P2: np.ndarray | None = None) -> float:
    """Run ``embedder`` before the first frame: on a grey dummy crop (a batch of one), twice on a full chunk of
    ``embedder.batch_size`` crops (onnxruntime's first run of a batch shape allocates its buffers and picks its
    kernels), and, with a camera matrix ``P2``, through :func:`embed_frame` (projection, crop cutting) on a grey
    image with one pedestrian-sized box 8 m ahead. Returns the seconds per crop of the last full chunk."""
    crop = np.full((128, 64, 3), 127, dtype=np.uint8)
    embedder.embed([crop])
    batch = max(int(getattr(embedder, "batch_size", 1) or 1), 1)
    if batch > 1:
        embedder.embed([crop] * batch)
    t0 = time.perf_counter()
    embedder.embed([crop] * batch)
    per_crop = (time.perf_counter() - t0) / batch
    if P2 is not None:
        image = np.full((375, 1242, 3), 127, dtype=np.uint8)
        box = np.array([[0.0, 1.6, 8.0, 0.0, 0.8, 0.6, 1.7]])
        embed_frame(embedder, image, box, P2, settings or AppearanceSettings(model="none"))
    return per_crop


class FrameCropEmbedder:
    """``embed(indices) -> (k, d)`` for one frame of the streaming pipeline: the crops of the detections asked
    for (and ``wanted``) are cut and embedded in one :func:`embed_frame` call per request (the tracker makes one per
    frame); rows are NaN for a detection without a usable crop. Keeps what it did: ``requested``/``used`` masks,
    ``crop_seconds``/``embed_seconds``, and :meth:`attach` puts the rows on the detections."""

    def __init__(self, embedder, image: np.ndarray, boxes: np.ndarray, P2: np.ndarray, settings: AppearanceSettings,
                 wanted: np.ndarray | None = None):
        self.embedder, self.image, self.boxes, self.P2, self.settings = embedder, image, boxes, P2, settings
        n = len(boxes)
        self.wanted = None if wanted is None else np.asarray(wanted, dtype=bool)
        self.requested = np.zeros(n, dtype=bool)
        self.used = np.zeros(n, dtype=bool)
        self.rows: np.ndarray | None = None
        self.crop_seconds = self.embed_seconds = 0.0
        self.calls = 0

    def __call__(self, indices) -> np.ndarray:
        idx = np.asarray(indices, dtype=np.int64)
        ask = np.zeros(len(self.boxes), dtype=bool)
        ask[idx] = True
        if self.wanted is not None:
            ask &= self.wanted
        self.requested |= ask
        self.calls += 1
        rows, used, crop_s, emb_s = embed_frame(self.embedder, self.image, self.boxes, self.P2, self.settings, ask)
        self.crop_seconds += crop_s
        self.embed_seconds += emb_s
        if rows is not None:
            if self.rows is None:
                self.rows = np.full_like(rows, np.nan)
            self.rows[used] = rows[used]
            self.used |= used
            return rows[idx]
        return np.full((len(idx), int(self.embedder.embedding_dim)), np.nan, dtype=np.float32)

    def attach(self, dets: Detections3D) -> Detections3D:
        """``dets`` with the rows embedded this frame (NaN for the others); unchanged when none was."""
        return dets if self.rows is None else attach_embeddings(dets, self.rows)


def attach_embeddings(dets: Detections3D, embeddings: np.ndarray) -> Detections3D:
    """``dets`` with ``embeddings`` attached; everything else (scores and their scale included) unchanged."""
    return Detections3D(dets.boxes, dets.scores, dets.labels, dets.boxes2d, dets.alphas, embeddings=embeddings,
                        source=dets.source, score_scale=dets.score_scale)


def _read_image(path: Path, unreadable: list | None = None) -> np.ndarray | None:
    """The RGB image, or ``None`` when the file is missing or unreadable (truncated, not an image); an
    unreadable file's path and reason are appended to ``unreadable``."""
    if not path.is_file():
        return None
    try:
        from PIL import Image

        with Image.open(path) as im:
            return np.asarray(im.convert("RGB"))
    except (OSError, ValueError, SyntaxError) as err:
        if unreadable is not None:
            unreadable.append((path, " ".join(str(err).split()) or type(err).__name__))
        return None


def _file_digest(path) -> str:
    if path is None:
        return "none"
    p = Path(path)
    if not p.is_file():
        return f"name:{path}"
    return file_sha256(p)


def cache_key(settings: AppearanceSettings, seq: Sequence, detections: SequenceDetections, num_frames: int,
              embed_labels=None) -> str:
    """Content hash of everything the embeddings depend on (``embed_labels``: the classes embedded, ``None``: all)."""
    h = hashlib.sha256()
    h.update(json.dumps({
        **({} if embed_labels is None else {"labels": sorted(map(str, embed_labels))}),
        "model": settings.model, "weights": _file_digest(settings.weights), "dim": settings.embedding_dim,
        "model_file": _file_digest(settings.model) if str(settings.model).endswith((".pt", ".pth", ".onnx")) else "",
        "backend": settings.backend, "min_h": settings.min_crop_height, "min_w": settings.min_crop_width,
        "aspect": settings.crop_aspect,
        **({} if settings.input_size is None else {"input_size": list(settings.input_size)}),
        "seq": seq.name, "frames": num_frames,
    }, sort_keys=True).encode())
    for f in range(num_frames):
        d = detections[f]
        if len(d):
            h.update(f.to_bytes(4, "little"))
            h.update(np.ascontiguousarray(d.boxes).tobytes())
    img_dir = seq.root / "image_02" / seq.name
    if img_dir.is_dir():
        for p in sorted(img_dir.iterdir()):
            st = p.stat()
            h.update(f"{p.name}:{st.st_size}:{st.st_mtime_ns}".encode())  # ns: a rewrite within a second counts
    h.update(_file_digest(seq.calib_path).encode())
    return h.hexdigest()[:32]


class AppearanceHook:
    """Attaches cached or freshly computed embeddings to each frame's detections."""

    def __init__(self, embeddings: dict[int, np.ndarray], stage_seconds: dict, info: dict):
        self.embeddings = embeddings
        self.stage_seconds = stage_seconds
        self.info = info

    def __call__(self, frame: int, dets: Detections3D) -> Detections3D:
        e = self.embeddings.get(frame)
        if e is None or len(dets) == 0:
            return dets
        return attach_embeddings(dets, e)


def compute_sequence_embeddings(
    embedder, seq: Sequence, detections: SequenceDetections, num_frames: int,
    settings: AppearanceSettings, progress: bool = False, embed_labels=None,
):
    """Embed every detection of a sequence (only those labelled one of ``embed_labels`` when given; the others
    get NaN rows, never cut or embedded). Returns (embeddings by frame, stage seconds, info)."""
    wanted_labels = None if embed_labels is None else [str(c) for c in embed_labels]
    calib = seq.calibration()
    out: dict[int, np.ndarray] = {}
    t_crop = t_emb = 0.0
    missing = skipped = embedded = 0
    unreadable: list = []
    dim = None
    frames = range(num_frames)
    if progress:
        from tqdm import tqdm

        frames = tqdm(frames, desc=f"embed {seq.name}", unit="frame", leave=False, disable=None)
    for f in frames:
        dets = detections[f]
        wanted = None if wanted_labels is None else np.isin(dets.labels.astype(str), wanted_labels)
        if len(dets) == 0 or (wanted is not None and not wanted.any()):
            continue
        t0 = time.perf_counter()
        image = _read_image(seq.image_path(f), unreadable)
        if image is None:
            missing += 1
            continue
        t_read = time.perf_counter() - t0  # reading the image counts as projection/cropping here
        rows, used, crop_s, emb_s = embed_frame(embedder, image, dets.boxes, calib.P2, settings, wanted)
        t_crop += t_read + crop_s
        t_emb += emb_s
        skipped += int((len(dets) if wanted is None else wanted.sum()) - used.sum())
        embedded += int(used.sum())
        if rows is not None:
            dim = rows.shape[1]
            out[f] = rows
    frames_with_dets = sum(1 for f in range(num_frames) if len(detections[f]))
    if unreadable:
        path, why = unreadable[0]
        more = f" (and {len(unreadable) - 1} more)" if len(unreadable) > 1 else ""
        _LOG.warning(f"{path}: not a readable image ({why}){more}: tracked on geometry alone")
    if missing:
        _LOG.warning(
            f"sequence {seq.name}: {missing} of {frames_with_dets} frames with detections have no readable image "
            f"under {seq.root / 'image_02' / seq.name}; those frames are tracked on geometry alone")
    info = {"frames_missing_image": missing, "crops_skipped": skipped, "crops_embedded": embedded, "dim": dim,
            "frames_with_detections": frames_with_dets}
    return out, {"project_crop": t_crop, "embed": t_emb}, info


def _save_cache(path: Path, embeddings: dict, stage_seconds: dict, info: dict) -> None:
    buf = io.BytesIO()
    frames = np.array(sorted(embeddings), dtype=np.int64)
    arrays = {f"f{f}": embeddings[f] for f in frames}
    np.savez(buf, frames=frames, meta=np.frombuffer(json.dumps({"stage_seconds": stage_seconds, "info": info}).encode(),
                                                   dtype=np.uint8), **arrays)
    atomic_write_bytes(path, buf.getvalue())


def _load_cache(path: Path):
    with np.load(path) as z:
        frames = z["frames"]
        emb = {int(f): z[f"f{f}"] for f in frames}
        meta = json.loads(bytes(z["meta"]).decode())
    return emb, meta["stage_seconds"], meta["info"]


class EmbedderFactory:
    """Builds the embedder on first use only (a fully cached run never loads the network)."""

    def __init__(self, settings: AppearanceSettings):
        self.settings = settings
        self._embedder = None
        self.builds = 0

    def get(self):
        if self._embedder is None:
            from reidmot.reid.embedder import build_embedder

            st = self.settings
            self._embedder = build_embedder(st.model, weights=st.weights, backend=st.backend, device=st.device,
                                            embedding_dim=st.embedding_dim, num_threads=st.num_threads,
                                            batch_size=st.batch_size, calibration=st.calibration,
                                            input_size=None if st.input_size is None else tuple(st.input_size))
            self.builds += 1
        return self._embedder


def refuse_untrained_embedder(embedder, settings: AppearanceSettings | None = None) -> None:
    """``ValueError`` for an embedder object built without trained weights (``embedder.trained is False``) unless
    ``settings.allow_untrained``: the check of the KITTI runner and of the streaming Pipeline."""
    if getattr(embedder, "trained", True) is False and not (settings is not None and settings.allow_untrained):
        raise ValueError(f"untrained appearance model {getattr(embedder, 'name', embedder)!r}: pass trained weights "
                         f"(or allow_untrained for timing only)")


def appearance_hook_factory(settings: AppearanceSettings, run_settings=None, embedder=None, log=None):
    """``f(seq, detections, num_frames) -> AppearanceHook`` for :func:`reidmot.online.run.track_run`.

    ``embedder`` overrides the one built from ``settings`` (any object with ``embed(crops)``). An untrained
    model is refused here, before any sequence is read, unless ``settings.allow_untrained`` (then a warning,
    through ``log(line)`` when given, else the project's logger).
    """
    if embedder is None:
        from reidmot.reid.weights import check_trained

        check_trained(settings.model, settings.weights, settings.allow_untrained, warn=log)
    else:
        refuse_untrained_embedder(embedder, settings)
    factory = EmbedderFactory(settings)

    def make(seq: Sequence, detections: SequenceDetections, num_frames: int, embed_labels=None) -> AppearanceHook:
        cache_path = None
        if settings.cache_dir:
            key = cache_key(settings, seq, detections, num_frames, embed_labels)
            cache_path = Path(settings.cache_dir) / f"{seq.name}-{key}.npz"
            if cache_path.is_file():
                emb, st, info = _load_cache(cache_path)
                info = dict(info, cached=True)
                return AppearanceHook(emb, {k: v for k, v in st.items()}, info)
        emb_obj = embedder if embedder is not None else factory.get()
        emb, st, info = compute_sequence_embeddings(emb_obj, seq, detections, num_frames, settings,
                                                    embed_labels=embed_labels)
        if cache_path is not None:
            _save_cache(cache_path, emb, st, info)
        return AppearanceHook(emb, st, dict(info, cached=False))

    make.factory = factory
    return make


def emb_threshold_is_auto(cfg) -> bool:
    """Whether ``cfg`` asks for the calibrated threshold anywhere: the base field or a class's override
    (``per_class: {Pedestrian: {emb_threshold: auto}}``)."""
    return cfg.emb_threshold == "auto" or any(o.get("emb_threshold") == "auto" for o in cfg.per_class.values())


def resolve_emb_threshold(cfg, settings: AppearanceSettings | None = None, embedder=None):
    """``cfg`` with ``emb_threshold: auto`` replaced by the embedder's calibrated threshold (a copy), before a
    Tracker is built, in the base fields and in every class's overrides; other configs are returned unchanged.

    The threshold comes from ``embedder.calibration`` when an embedder object is given, else from the
    calibration file of ``settings`` (``settings.calibration`` or the sidecar next to the weights,
    :func:`reidmot.reid.calibration.load_calibration`). No calibration: ``ValueError`` saying how to make one.
    """
    if not emb_threshold_is_auto(cfg):
        return cfg
    rec = getattr(embedder, "calibration", None) if embedder is not None else None
    if rec is None and settings is not None:
        from reidmot.reid.calibration import load_calibration

        rec = load_calibration(settings.model, settings.weights, settings.calibration)
    if rec is None:
        what = "no appearance model was given" if settings is None and embedder is None else (
            f"no calibration for ReID model {settings.model if settings else getattr(embedder, 'name', '?')!r}"
            + (f" (looked for {settings.weights}.calibration.json)" if settings is not None and settings.weights else ""))
        raise ValueError(f"TrackerConfig.emb_threshold: 'auto' needs a calibrated embedder, but {what}: run "
                         f"'reidmot reid calibrate --model M --weights W --data VALIDATION_CROPS' or give a number")
    t = float(rec["threshold"])
    per_class = {c: dict(o, emb_threshold=t) if o.get("emb_threshold") == "auto" else dict(o)
                 for c, o in cfg.per_class.items()}
    return cfg.replace(per_class=per_class, **({"emb_threshold": t} if cfg.emb_threshold == "auto" else {}))
