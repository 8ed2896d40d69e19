"""PointPillars without PyTorch: NumPy pillarisation and post-processing around one ONNX graph on ONNX Runtime.

:func:`export_detector_onnx` (needs torch, run once when the model is shipped) writes the whole network **with
the box decoding** as one graph, and the model's configuration as the graph's ``reidmot_config`` metadata:

* inputs ``points (P, S, C)`` float32, ``num_points (P,)`` int64, ``coords (P, 4)`` int64 ``(batch, z, y, x)``
  (the pillars of :func:`pillarize_numpy`, the same as :func:`reidmot.detection.pillars.pillarize`'s);
* outputs ``cls (1, N, classes)`` logits and ``boxes (1, N, 7)`` decoded LiDAR boxes
  ``[x, y, z, dx, dy, dz, heading]`` (gravity centre, metres, radians) for the ``N`` anchors.

:class:`OnnxPointPillarsDetector` then needs only NumPy and onnxruntime (``pip install onnxruntime``): the FOV
crop, pillarisation, sigmoid/score threshold/top-k, rotated BEV NMS and the LiDAR → camera conversion are the
NumPy code shared with :class:`reidmot.detection.detector.PointPillarsDetector` (:mod:`reidmot.detection.scan`,
:mod:`reidmot.detection.nms`). Its detections equal the PyTorch detector's within 1e-4 (tested).
"""

from __future__ import annotations

import json
import time
from collections.abc import Iterable
from pathlib import Path

import numpy as np

from reidmot.data.detections import Detections3D, SequenceDetections, logit
from reidmot.data.kitti import Sequence
from reidmot.detection.config import PointPillarsConfig
from reidmot.detection.nms import nms_rotated_bev
from reidmot.detection.scan import StageTimes, detect_sequence, fov_mask, lidar_boxes_to_detections, near_grid_mask

INPUTS = ("points", "num_points", "coords")
OUTPUTS = ("cls", "boxes")
META_KEY = "reidmot_config"


def export_detector_onnx(model, path=None, opset: int = 17) -> bytes:
    """The ONNX graph of ``model`` (a :class:`~reidmot.detection.pointpillars.PointPillars`): network + decoding,
    with its configuration as metadata (module docstring); also written to ``path`` (atomically) if given."""

    import onnx
    import torch

    from reidmot.detection.runtime import _WholeNetwork, traced_onnx_graph

    class _Decoded(torch.nn.Module):
        def __init__(self, m):
            super().__init__()
            self.net, self.m = _WholeNetwork(m), m

        def forward(self, points, num_points, coords):
            cls, box, dirs = self.net(points, num_points, coords)
            return cls, self.m.decode(box, dirs)

    cfg = model.cfg
    graph = onnx.load_from_string(traced_onnx_graph(_Decoded(model), model, opset, OUTPUTS))
    entry = graph.metadata_props.add()
    entry.key, entry.value = META_KEY, json.dumps(cfg.to_dict())
    data = graph.SerializeToString()
    if path is not None:
        from reidmot.data.atomic import atomic_write_bytes

        atomic_write_bytes(path, data)
    return data


def pillarize_numpy(points: np.ndarray, point_cloud_range, voxel_size, max_points: int = 32,
                    max_pillars: int = 40000):
    """:func:`reidmot.detection.pillars.pillarize` in NumPy (same pillars, same order, same slots).

    Returns ``(points (P, max_points, C) float32, num_points (P,) int64, coords (P, 4) int64 (batch 0, z, y, x))``.
    """
    pts = np.asarray(points, dtype=np.float32)
    if pts.ndim != 2 or pts.shape[1] < 3:
        raise ValueError(f"points must have shape (n, >=3), got {pts.shape}")
    c = pts.shape[1]
    rmin = np.asarray(point_cloud_range[:3], dtype=np.float32)
    rmax = np.asarray(point_cloud_range[3:], dtype=np.float32)
    vs = np.asarray(voxel_size, dtype=np.float32)
    grid = np.round((rmax - rmin) / vs).astype(np.int64)
    if int(grid[2]) != 1:
        raise ValueError(f"pillarize expects a single voxel along z, the grid has {int(grid[2])}")
    with np.errstate(invalid="ignore"):
        idx3 = np.floor((pts[:, :3] - rmin) / vs)
    finite = np.isfinite(pts[:, :3]).all(axis=1)
    idx3 = np.where(finite[:, None], idx3, -1).astype(np.int64)
    inside = ((idx3 >= 0) & (idx3 < grid)).all(axis=1)
    pts, idx3 = pts[inside], idx3[inside]
    if len(pts) == 0:
        return (np.zeros((0, max_points, c), np.float32), np.zeros(0, np.int64), np.zeros((0, 4), np.int64))
    nx = int(grid[0])
    lin = idx3[:, 1] * nx + idx3[:, 0]
    uniq, first, inverse = np.unique(lin, return_index=True, return_inverse=True)
    appearance = np.argsort(first, kind="stable")  # pillars by their first point in scan order
    rank = np.empty_like(appearance)
    rank[appearance] = np.arange(len(appearance))
    pillar = rank[inverse.reshape(-1)]
    order = np.argsort(pillar, kind="stable")  # points grouped by pillar, scan order inside each
    counts = np.bincount(pillar, minlength=len(uniq))
    starts = np.cumsum(counts) - counts
    slot = np.empty(len(pillar), dtype=np.int64)
    slot[order] = np.arange(len(pillar)) - starts[pillar[order]]
    num_pillars = min(len(uniq), int(max_pillars))
    keep = (pillar < num_pillars) & (slot < max_points)
    out = np.zeros((num_pillars, max_points, c), dtype=np.float32)
    out[pillar[keep], slot[keep]] = pts[keep]
    cells = uniq[appearance[:num_pillars]]
    coords = np.stack([np.zeros_like(cells), np.zeros_like(cells), cells // nx, cells % nx], axis=1)
    return out, np.minimum(counts[:num_pillars], max_points).astype(np.int64), coords.astype(np.int64)


def postprocess_numpy(cls_logits: np.ndarray, boxes: np.ndarray, cfg: PointPillarsConfig):
    """:func:`reidmot.detection.detector.postprocess` in NumPy: ``(boxes (k, 7), scores (k,), labels (k,))``."""
    with np.errstate(over="ignore"):
        probs = 1.0 / (1.0 + np.exp(-cls_logits.astype(np.float32)))
    labels = np.argmax(probs, axis=-1)
    scores = probs[np.arange(len(probs)), labels]
    keep = np.nonzero(scores >= cfg.score_thresh)[0]
    if len(keep) == 0:
        return np.zeros((0, 7)), np.zeros(0), np.zeros(0, dtype=np.int64)
    top = keep[np.argsort(-scores[keep], kind="stable")[: cfg.nms_pre_max]]
    tb = boxes[top]
    finite = np.isfinite(tb).all(axis=1) & (tb[:, 3:6] > 0).all(axis=1)
    top = top[finite]
    sel = nms_rotated_bev(boxes[top], scores[top], cfg.nms_thresh, post_max=cfg.nms_post_max, overlap=cfg.nms_overlap)
    chosen = top[np.asarray(sel, dtype=np.int64)]
    return boxes[chosen].astype(np.float64), scores[chosen].astype(np.float64), labels[chosen].astype(np.int64)


class OnnxPointPillarsDetector:
    """PointPillars from an ONNX graph of :func:`export_detector_onnx`, on ONNX Runtime, without PyTorch.

    Same interface as :class:`~reidmot.detection.detector.PointPillarsDetector` (``detect_scan``,
    ``detect_sequence``, ``predict_lidar``, ``times``, ``cfg``); ``threads`` are ONNX Runtime's intra-op threads.
    """

    backend = "onnxruntime"
    trained = True  # only trained models are exported (reidmot.detection.shipped)

    def __init__(self, path, classes: Iterable[str] | None = ("Pedestrian",), score_thresh: float | None = None,
                 score_format: str = "probability", threads: int | None = 1,
                 default_image_size: tuple[int, int] | None = None):
        try:
            import onnxruntime as ort
        except ImportError as err:
            raise ImportError("the ONNX PointPillars needs onnxruntime: pip install onnxruntime "
                              "(or 'reidmot[lidar]')") from err
        if score_format not in ("probability", "logit"):
            raise ValueError(f"score_format must be 'probability' or 'logit', got {score_format!r}")
        path = Path(path)
        if not path.is_file():
            raise FileNotFoundError(f"ONNX detector not found: {path}")
        opts = ort.SessionOptions()
        opts.intra_op_num_threads = int(threads or 1)
        opts.inter_op_num_threads = 1
        opts.graph_optimization_level = ort.GraphOptimizationLevel.ORT_ENABLE_ALL
        self.session = ort.InferenceSession(str(path), sess_options=opts, providers=["CPUExecutionProvider"])
        meta = self.session.get_modelmeta().custom_metadata_map
        if META_KEY not in meta:
            raise ValueError(f"{path}: not a reidmot PointPillars graph (no {META_KEY!r} metadata)")
        cfg = PointPillarsConfig.from_dict(json.loads(meta[META_KEY]))
        if score_thresh is not None:
            from dataclasses import replace

            cfg = replace(cfg, score_thresh=float(score_thresh))
        self.cfg = cfg
        self.classes = None if classes is None else tuple(classes)
        if self.classes is not None:
            unknown = [c for c in self.classes if c not in cfg.class_names]
            if unknown:
                raise ValueError(f"classes {unknown} are not predicted by this model (it has {list(cfg.class_names)})")
        self.score_format = score_format
        self.default_image_size = default_image_size
        self.times = StageTimes()
        self.threads = int(threads or 1)
        self.path = path

    def predict_lidar(self, points: np.ndarray, calib=None, image_size: tuple[int, int] | None = None):
        """``(boxes (k, 7) LiDAR [x, y, z, dx, dy, dz, heading], scores (k,), labels (k,) 0-based)``."""
        cfg = self.cfg
        pts = np.asarray(points, dtype=np.float32)
        if pts.ndim != 2 or pts.shape[1] < cfg.num_point_features:
            raise ValueError(f"points must have shape (n, {cfg.num_point_features}), got {pts.shape}")
        pts = pts[:, : cfg.num_point_features]
        t0 = time.perf_counter()
        if cfg.fov_points_only and calib is not None and image_size is not None:
            pts = pts[near_grid_mask(pts, cfg)]
            pts = pts[fov_mask(pts, calib, image_size)]
        p, n, c = pillarize_numpy(pts, cfg.point_cloud_range, cfg.voxel_size, cfg.max_points_per_pillar,
                                  cfg.max_pillars_test)
        t1 = time.perf_counter()
        if len(p) == 0:
            self.times.add(t1 - t0, 0.0, 0.0)
            return np.zeros((0, 7)), np.zeros(0), np.zeros(0, dtype=np.int64)
        cls, boxes = self.session.run(list(OUTPUTS), {"points": p, "num_points": n, "coords": c})
        t2 = time.perf_counter()
        out = postprocess_numpy(cls[0], boxes[0], cfg)
        self.times.add(t1 - t0, t2 - t1, time.perf_counter() - t2)
        return out

    def detect_scan(self, points: np.ndarray, calib, image_size: tuple[int, int] | None = None,
                    source: str = "") -> Detections3D:
        """Detect in one scan (``(n, 4)`` LiDAR points, metres); camera-frame boxes as ``PointPillarsDetector``."""
        image_size = image_size or self.default_image_size
        boxes, scores, labels = self.predict_lidar(points, calib, image_size)
        t0 = time.perf_counter()
        if self.score_format == "logit":
            scores = logit(scores)
        dets = lidar_boxes_to_detections(boxes, scores, labels, self.cfg.class_names, calib, image_size, self.classes,
                                         source)
        self.times.postprocess += time.perf_counter() - t0
        return dets

    def detect_sequence(self, seq: Sequence, frames: Iterable[int] | None = None,
                        progress: bool = True) -> SequenceDetections:
        """Detect in every frame (or ``frames``) of a KITTI tracking sequence with velodyne scans."""
        return detect_sequence(self, seq, frames, progress)

    def __repr__(self) -> str:
        return (f"OnnxPointPillarsDetector({self.path.name}, classes={self.classes}, grid={self.cfg.grid_size[:2]}, "
                f"score_thresh={self.cfg.score_thresh}, onnxruntime, {self.threads} thread(s))")
