"""PointPillars as a tracker-ready detector: raw LiDAR scan → camera-frame :class:`Detections3D`.

Per scan (``detect_scan``):

1. (``fov_points_only``) keep the points that project into the image, with OpenPCDet's rule
   (:func:`fov_mask`);
2. pillarise (torch), run the network, decode boxes in the LiDAR frame
   (``[x, y, z, dx, dy, dz, heading]``, gravity centre);
3. post-process like OpenPCDet (sigmoid, best class per anchor, score ≥ ``score_thresh``,
   top ``nms_pre_max``, class-agnostic rotated BEV NMS at ``nms_thresh``, ``nms_post_max`` kept);
4. convert to the rectified camera frame (``[x, y, z, ry, l, w, h]``, bottom centre) through the
   calibration, keep boxes in the camera's field of view (centre in front of the camera and a
   valid projected 2D box), project their 2D boxes (clipped to the image when its size is known),
   compute the observation angle ``alpha = ry - atan2(x, z)``, and keep the requested classes.
"""

from __future__ import annotations

import time
from collections.abc import Iterable
from pathlib import Path

import numpy as np
import torch

from reidmot.data.detections import Detections3D, SequenceDetections, logit
from reidmot.data.kitti import Sequence
from reidmot.detection.checkpoint import config_from_checkpoint, load_weights, read_checkpoint
from reidmot.detection.config import PointPillarsConfig
from reidmot.detection.nms import nms_rotated_bev
from reidmot.detection.pillars import pillarize
from reidmot.detection.pointpillars import PointPillars
from reidmot.detection.scan import (  # noqa: F401  (fov_mask, near_grid_mask: part of this module's API)
    StageTimes,
    detect_sequence,
    fov_mask,
    image_size_of,
    lidar_boxes_to_detections,
    near_grid_mask,
)
from reidmot.detection.shipped import UNTRAINED_HINT, UntrainedDetectorError, resolve_checkpoint, untrained_reason
from reidmot.geometry.frames import Calibration


def postprocess(cls_logits: torch.Tensor, boxes: torch.Tensor, cfg: PointPillarsConfig):
    """OpenPCDet's class-agnostic post-processing for one scan.

    Args:
        cls_logits: ``(N, num_classes)`` raw logits per anchor.
        boxes: ``(N, 7)`` decoded LiDAR boxes.

    Returns:
        ``(boxes (k, 7), scores (k,), labels (k,) 0-based class indices)`` as NumPy arrays.
    """
    scores, labels = torch.max(torch.sigmoid(cls_logits.float()), dim=-1)
    keep = scores >= cfg.score_thresh
    scores, labels, boxes = scores[keep], labels[keep], boxes[keep]
    if scores.numel() == 0:
        return np.zeros((0, 7)), np.zeros(0), np.zeros(0, dtype=np.int64)
    top_scores, top = torch.topk(scores, k=min(cfg.nms_pre_max, scores.numel()))
    top_boxes = boxes[top]
    finite = torch.isfinite(top_boxes).all(dim=1) & (top_boxes[:, 3:6] > 0).all(dim=1)
    idx = torch.nonzero(finite).squeeze(1)
    sel = nms_rotated_bev(top_boxes[idx], top_scores[idx], cfg.nms_thresh, post_max=cfg.nms_post_max,
                          overlap=cfg.nms_overlap)
    chosen = top[idx[torch.as_tensor(sel, dtype=torch.long)]]
    return (
        boxes[chosen].detach().cpu().double().numpy(),
        scores[chosen].detach().cpu().double().numpy(),
        labels[chosen].detach().cpu().numpy().astype(np.int64),
    )


def resolve_backend(backend: str, device) -> str:
    """The network runtime for ``backend`` (``"auto"``: the fastest installed one on the CPU, see
    ``docs/benchmarks-detection.md``; PyTorch on other devices)."""
    from reidmot.detection.runtime import BACKENDS

    if backend not in (*BACKENDS, "auto"):
        raise ValueError(f"detector backend must be one of {('auto', *BACKENDS)}, got {backend!r}")
    device = torch.device(device)
    if backend == "auto":
        if device.type != "cpu":
            return "torch"
        import importlib.util

        for name in ("openvino", "onnxruntime"):
            if importlib.util.find_spec(name) is not None:
                return name
        return "torch"
    if backend != "torch" and device.type != "cpu":
        raise ValueError(f"detector backend {backend!r} runs on the CPU only; use backend='torch' on {device}")
    if backend != "torch":  # missing here, not at the first scan (mid-run, as an ImportError traceback)
        import importlib.util

        if importlib.util.find_spec(backend) is None:
            extra = "openvino" if backend == "openvino" else "reid"
            raise ValueError(f"detector backend {backend!r} needs {backend}, which is not installed: "
                             f"pip install 'reidmot[{extra}]' (or --detector-backend torch)")
    return backend


class PointPillarsDetector:
    """PointPillars producing :class:`Detections3D` in the rectified camera frame.

    Args:
        checkpoint: ``None`` (random initialisation: for tests and training only), a path to an
            OpenPCDet checkpoint (``model_state``, loaded strictly with the KITTI architecture) or
            to a reidmot training checkpoint (architecture rebuilt from the stored config), or a
            checkpoint dict.
        device: torch device (``"cpu"``, ``"cuda"``…).
        classes: class names to output (``None``: every class of the model).
        config: architecture to use when ``checkpoint`` is ``None`` (default: OpenPCDet's KITTI model);
            a given config overrides the checkpoint's post-processing settings but must match its shapes.
        score_thresh: override the config's score threshold.
        default_image_size: ``(width, height)`` used when the sequence has no image for a frame.
        score_format: ``"probability"`` (OpenPCDet's sigmoid scores in [0, 1]) or ``"logit"``
            (``log(p / (1 - p))``, the scale of PointRCNN's AB3DMOT detections, for tracker presets
            whose score thresholds were tuned on those).
        backend: runtime of the whole network (:mod:`reidmot.detection.runtime`): ``"torch"``,
            ``"onnxruntime"``, ``"openvino"``, or ``"auto"`` (on the CPU the fastest one installed:
            OpenVINO, then ONNX Runtime, then PyTorch; PyTorch on a GPU). The ONNX-based ones export the
            network on the first scan (a few seconds) and keep a snapshot of the weights.
        threads: CPU threads of the ONNX-based runtimes (default: ``torch.get_num_threads()``).
        nms_overlap: override the config's NMS overlap (``"openpcdet"``, the default for OpenPCDet
            checkpoints, or ``"exact"``).
        allow_untrained: accept random weights (no checkpoint, or a reidmot checkpoint saved before any
            training step) with a warning, for timing runs and tests; by default they raise
            :class:`~reidmot.detection.shipped.UntrainedDetectorError` (one line). ``checkpoint`` may be
            ``"sim-pedestrian"``, the pedestrian detector shipped in the package
            (:mod:`reidmot.detection.shipped`).
    """

    def __init__(
        self,
        checkpoint=None,
        device="cpu",
        classes: Iterable[str] | None = ("Pedestrian",),
        config: PointPillarsConfig | None = None,
        score_thresh: float | None = None,
        default_image_size: tuple[int, int] | None = None,
        score_format: str = "probability",
        backend: str = "auto",
        threads: int | None = None,
        nms_overlap: str | None = None,
        allow_untrained: bool = False,
    ):
        if score_format not in ("probability", "logit"):
            raise ValueError(f"score_format must be 'probability' or 'logit', got {score_format!r}")
        self.score_format = score_format
        checkpoint = resolve_checkpoint(checkpoint)
        ckpt = None
        if checkpoint is not None:
            ckpt = read_checkpoint(checkpoint) if isinstance(checkpoint, (str, Path)) else dict(checkpoint)
        reason = untrained_reason(checkpoint, ckpt)
        if reason is not None:  # the one place every caller (run, detect, bag, node, Pipeline users) goes through
            if not allow_untrained:
                raise UntrainedDetectorError(f"untrained detector: {reason}; {UNTRAINED_HINT}")
            from reidmot.log import get_logger

            get_logger(__name__).warning(f"untrained detector allowed (allow_untrained, timing only): {reason}")
        self.trained = reason is None
        # reidmot's own models (e.g. the shipped one, on 360° scans) drop the points far outside the pillar grid
        # before the FOV test (it is most of the time of a scan); OpenPCDet checkpoints and random KITTI models
        # keep OpenPCDet's exact order of operations (FOV test on the whole scan)
        self.crop_to_range_first = isinstance(ckpt, dict) and isinstance(ckpt.get("reidmot"), dict)
        cfg = config or (config_from_checkpoint(ckpt) if ckpt is not None else PointPillarsConfig())
        from dataclasses import replace

        if score_thresh is not None:
            cfg = replace(cfg, score_thresh=float(score_thresh))
        if nms_overlap is not None:
            cfg = replace(cfg, nms_overlap=nms_overlap)
        self.cfg = cfg
        self.device = torch.device(device)
        self.model = PointPillars(cfg)
        if ckpt is not None:
            load_weights(
                self.model, ckpt, source=str(checkpoint) if isinstance(checkpoint, (str, Path)) else None
            )
        self.model.to(self.device).eval()
        self.classes = None if classes is None else tuple(classes)
        if self.classes is not None:
            unknown = [c for c in self.classes if c not in cfg.class_names]
            if unknown:
                raise ValueError(
                    f"classes {unknown} are not predicted by this model (it has {list(cfg.class_names)})"
                )
        self.default_image_size = default_image_size
        self.times = StageTimes()
        self.backend = resolve_backend(backend, self.device)
        self.threads = threads
        self._runner = None

    @classmethod
    def from_model(cls, model: PointPillars, classes: Iterable[str] | None = ("Pedestrian",),
                   device=None) -> PointPillarsDetector:
        """Wrap an in-memory model (e.g. right after training); its weights are shared, not copied."""
        det = cls.__new__(cls)
        det.cfg = model.cfg
        det.model = model.eval()
        det.device = torch.device(device) if device is not None else next(model.parameters()).device
        det.model.to(det.device)
        det.classes = None if classes is None else tuple(classes)
        det.default_image_size = None
        det.score_format = "probability"
        det.times = StageTimes()
        det.trained = True  # the caller's model (training, evaluation): its state is the caller's to judge
        det.crop_to_range_first = False
        det.backend, det.threads, det._runner = "torch", None, None  # the weights may still change
        return det

    def network(self):
        """The :class:`~reidmot.detection.runtime.NetworkRunner` of :attr:`backend` (built on first use)."""
        if self._runner is None:
            from reidmot.detection.runtime import NetworkRunner

            self._runner = NetworkRunner(self.model, self.backend, threads=self.threads)
        return self._runner

    # ------------------------------------------------------------------ one scan
    @torch.no_grad()
    def predict_lidar(
        self, points: np.ndarray, calib: Calibration | None = None, image_size: tuple[int, int] | None = None
    ):
        """Raw predictions for one scan in the LiDAR frame.

        Returns ``(boxes (k, 7) [x, y, z, dx, dy, dz, heading], scores (k,), labels (k,) 0-based)``.
        """
        pts = np.asarray(points, dtype=np.float32)
        if pts.ndim != 2 or pts.shape[1] < self.cfg.num_point_features:
            raise ValueError(f"points must have shape (n, {self.cfg.num_point_features}), got {pts.shape}")
        pts = pts[:, : self.cfg.num_point_features]
        runner = self.network()  # (a one-off export for the ONNX-based backends, outside the stage times)
        t0 = time.perf_counter()
        if self.cfg.fov_points_only and calib is not None and image_size is not None:
            if getattr(self, "crop_to_range_first", False):
                pts = pts[near_grid_mask(pts, self.cfg)]
            pts = pts[fov_mask(pts, calib, image_size)]
        cfg = self.cfg
        pillars = pillarize(
            torch.from_numpy(np.ascontiguousarray(pts)),
            cfg.point_cloud_range,
            cfg.voxel_size,
            cfg.max_points_per_pillar,
            cfg.max_pillars_test,
        ).to(self.device)
        t1 = time.perf_counter()
        cls, box, dirs = runner(pillars) if len(pillars) else self.model(pillars, batch_size=1)
        boxes = self.model.decode(box, dirs)
        if self.device.type == "cuda":
            torch.cuda.synchronize(self.device)
        t2 = time.perf_counter()
        out = postprocess(cls[0], boxes[0], cfg)
        t3 = time.perf_counter()
        self.times.add(t1 - t0, t2 - t1, t3 - t2)
        return out

    def detect_scan(
        self,
        points: np.ndarray,
        calib: Calibration,
        image_size: tuple[int, int] | None = None,
        source: str = "",
    ) -> Detections3D:
        """Detect in one scan.

        Args:
            points: ``(n, 4)`` ``x, y, z, reflectance`` in the LiDAR frame (metres).
            calib: the frame's calibration (LiDAR → rectified camera → image).
            image_size: ``(width, height)`` of the left colour image, pixels; ``None`` skips clipping
                and the point/box FOV tests that need it (boxes must still be in front of the camera).
        """
        image_size = image_size or self.default_image_size
        boxes, scores, labels = self.predict_lidar(points, calib, image_size)
        t0 = time.perf_counter()
        if self.score_format == "logit":
            scores = logit(scores)
        dets = lidar_boxes_to_detections(
            boxes, scores, labels, self.cfg.class_names, calib, image_size, self.classes, source
        )
        self.times.postprocess += time.perf_counter() - t0
        return dets

    # ------------------------------------------------------------------ sequences
    def detect_sequence(
        self, seq: Sequence, frames: Iterable[int] | None = None, progress: bool = True
    ) -> SequenceDetections:
        """Detect in every frame (or ``frames``) of a KITTI tracking sequence with velodyne scans.

        Frames without a scan raise ``FileNotFoundError``; frames without an image use
        ``default_image_size``.
        """
        return detect_sequence(self, seq, frames, progress)

    def __repr__(self) -> str:
        return (
            f"PointPillarsDetector(classes={self.classes}, device={self.device}, "
            f"grid={self.cfg.grid_size[:2]}, score_thresh={self.cfg.score_thresh}, backend={self.backend})"
        )
