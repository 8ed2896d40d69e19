"""The streaming pipeline: one sensor frame in, tracks out.

``Pipeline.step(frame)`` runs, for one :class:`SensorFrame`:

1. **detect**: the LiDAR detector on ``frame.points`` (unless the frame already carries 3D detections);
2. **project_crop**: the detections the tracker asks for (``TrackerConfig.embed_policy``: every detection, or on
   demand) projected through the camera matrix, clipped, cut at the pedestrian aspect
   (:class:`~reidmot.online.appearance.AppearanceSettings`) — only when an embedder is set, the frame has an image
   *and* that image is recent enough (``max_image_delay``);
3. **embed**: one batched ``Embedder.embed`` call over those crops (made from inside the tracker's update, through
   the ``embed`` callable it is handed; timed as its own stages);
4. **track**: ``Tracker.update`` (geometry alone for detections without an embedding).

:meth:`Pipeline.warm_up` (idempotent) loads/compiles everything the first frame needs before it comes: the ROS
node, the demo and the benchmark call it.

Each stage's wall time of the last frame is in :attr:`FrameResult.latency` (milliseconds) and summed over
all frames in :attr:`Pipeline.stage_seconds`. A frame without an image, or whose image is older/newer than
``max_image_delay`` seconds, is tracked on geometry alone (counted in :attr:`Pipeline.info`; one warning per
condition and pipeline, through the ``reidmot`` logger). Stamps must strictly increase: a duplicate or
out-of-order stamp raises :class:`StampError` before anything is changed, so a caller (the ROS node) can drop
that frame and carry on.

The tracker steps one frame per call (its Kalman model is in metres per *frame*): feed frames at the rate
the presets assume (10 Hz for KITTI and the simulator); stamps order frames and pair images, they do not
change the motion model.
Every consumer — the KITTI runner, the simulator demo, bag replay, the ROS 2 node and the benchmark — goes
through this class; the tracker is built in one place, :func:`make_tracker`.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field

import numpy as np

from reidmot.data.detections import Detections3D
from reidmot.geometry.frames import Calibration
from reidmot.tracking.config import TrackerConfig
from reidmot.tracking.multiclass import needs_projection

#: the stages of one frame, in order (keys of ``FrameResult.latency`` and ``Pipeline.stage_seconds``)
STAGES = ("detect", "project_crop", "embed", "track")


class StampError(ValueError):
    """A frame whose stamp does not follow the previous one (duplicate or out of order)."""


def make_tracker(config: TrackerConfig, classes=None, P2=None, image_size=None):
    """The one place a tracker is built for the online path: one :class:`Tracker` for one class (or the
    config as given), a multi-class tracker with per-class settings for several classes."""
    from reidmot.tracking.multiclass import build_tracker

    return build_tracker(config, classes, P2=P2, image_size=image_size)


@dataclass
class SensorFrame:
    """One synchronised sensor frame.

    Attributes:
        stamp: time of the LiDAR sweep / detections, seconds (strictly increasing over a stream).
        points: ``(n, 4)`` ``x, y, z, intensity`` in the LiDAR frame (run through the detector), or ``None``.
        detections: precomputed 3D detections in the rectified camera frame (win over ``points``).
        image: ``(H, W, 3)`` RGB uint8 camera image, or ``None``.
        image_stamp: time of ``image`` (``None``: taken to be ``stamp``).
        pose: optional ``(3, 4)``/``(4, 4)`` camera-to-world (first frame) pose, for ego-motion.
        index: frame number written in result rows (default: the pipeline's frame counter).
    """

    stamp: float
    points: np.ndarray | None = None
    detections: Detections3D | None = None
    image: np.ndarray | None = None
    image_stamp: float | None = None
    pose: np.ndarray | None = None
    index: int | None = None


@dataclass
class FrameResult:
    """What :meth:`Pipeline.step` returns for one frame."""

    index: int
    stamp: float
    tracks: list
    detections: Detections3D
    latency: dict  # stage -> milliseconds of this frame (STAGES)
    used_image: bool  # the appearance branch ran on this frame's image
    image_status: str  # "used", "none" (no image), "stale", "no_embedder", "no_detections", "precomputed"
    #: detections whose embedding the tracker asked for and got this frame (crops cut and embedded, or rows read
    #: from precomputed embeddings); the tracker's embed_policy decides which (reidmot.tracking.embeddings)
    crops: int = 0

    @property
    def total_ms(self) -> float:
        return float(sum(self.latency.values()))


@dataclass
class Pipeline:
    """Detector → projection → crops → embedder → tracker, one frame at a time.

    Args:
        config: tracker settings.
        calib: camera/LiDAR calibration (``P2`` projects the rectified camera frame; ``R0_rect`` and
            ``Tr_velo_to_cam`` map LiDAR points for the detector). Needed for the detector, for embedding and
            for ``box2d_source`` other than ``"detection"``.
        image_size: ``(width, height)`` pixels, for clipping projected boxes (default: from the first image,
            else KITTI's 1242×375 when a calibration is given).
        detector: object with ``detect_scan(points, calib, image_size) -> Detections3D`` (PointPillars).
        embedder: object with ``embed(list of crops) -> (k, d)`` (``reidmot.reid.build_embedder``).
        appearance: crop settings (``min_crop_height``, ``min_crop_width``, ``crop_aspect``).
        max_image_delay: largest ``|image_stamp − stamp|`` (seconds) at which the image is still used.
        classes: detection classes tracked, each with its own settings (``config.for_class``); detections of
            other classes are dropped (as the detection-file readers do). ``None``: every detection, one tracker
            with ``config`` as given.
        frame_period: the sensor period the tracker's motion model assumes (seconds; ``None``: off). When the
            stamps jump by ``k ≥ 2`` periods (frames lost upstream, e.g. best-effort QoS), the tracker first steps
            through the ``k − 1`` missing frames without detections (at most ``max_gap_frames``), so predictions
            and track ages stay in frames.
        embed_budget_ms: milliseconds of embedding allowed per frame (``None``: no budget): turned into the
            tracker's ``max_crops`` for the frame from the embedder's measured milliseconds per crop (running mean;
            first from :meth:`warm_up`; at least 1), on top of ``TrackerConfig.embed_max_crops``.

    Embeddings on demand: the tracker is handed a callable that cuts and embeds the crops of the detections it
    asks for (``TrackerConfig.embed_policy``: every detection, or only those association and memory need), in
    one batch per frame; the returned :attr:`FrameResult.detections` carry those rows (NaN for the others).
    """

    config: TrackerConfig
    calib: Calibration | None = None
    image_size: tuple[int, int] | None = None
    detector: object | None = None
    embedder: object | None = None
    appearance: object | None = None
    max_image_delay: float = 0.05
    classes: tuple[str, ...] | None = None
    frame_period: float | None = None
    max_gap_frames: int = 50
    embed_budget_ms: float | None = None
    stage_seconds: dict = field(default_factory=lambda: dict.fromkeys(STAGES, 0.0))
    info: dict = field(default_factory=lambda: {"frames": 0, "frames_geometry_only": 0, "images_stale": 0,
                                                "images_missing": 0, "crops_embedded": 0, "crops_skipped": 0,
                                                "crops_not_requested": 0, "frames_inserted": 0})

    def __post_init__(self):
        if self.appearance is None:
            from reidmot.online.appearance import AppearanceSettings

            self.appearance = AppearanceSettings(model="none")
        if self.embedder is not None:  # the KITTI runner's checks: no untrained network, 'auto' from its calibration
            from reidmot.online.appearance import refuse_untrained_embedder, resolve_emb_threshold

            refuse_untrained_embedder(self.embedder, self.appearance)
            self.config = resolve_emb_threshold(self.config, None, self.embedder)
        if self.image_size is None and self.calib is not None and needs_projection(self.config, self.classes):
            self.image_size = (1242, 375)
        from reidmot.tracking.multiclass import appearance_classes

        self._embed_labels = appearance_classes(self.config, self.classes)  # None: every detection is embedded
        self.tracker = None
        self._last_stamp: float | None = None
        self._warned: set[str] = set()
        self._warm_up_seconds: dict | None = None
        self._seconds_per_crop: float | None = None  # the embedder's running mean (embed_budget_ms)

    # ------------------------------------------------------------------ helpers
    def _ensure_tracker(self, image) -> None:
        if self.tracker is not None:
            return
        if self.image_size is None and image is not None:
            self.image_size = (int(image.shape[1]), int(image.shape[0]))
        P2 = self.calib.P2 if self.calib is not None else None
        self.tracker = make_tracker(self.config, self.classes, P2=P2, image_size=self.image_size)

    def _warn_once(self, key: str, message: str) -> None:
        """One warning per condition and pipeline, through the project's logger (``reidmot.log``)."""
        if key not in self._warned:
            self._warned.add(key)
            from reidmot.log import get_logger

            get_logger(__name__).warning(message)

    def check_stamp(self, stamp: float) -> None:
        """Raise :class:`StampError` unless ``stamp`` is finite and after the previous frame's."""
        if not np.isfinite(stamp):
            raise StampError(f"frame stamp {stamp!r} is not a finite number of seconds")
        if self._last_stamp is not None and stamp <= self._last_stamp:
            kind = "duplicate" if stamp == self._last_stamp else "out-of-order"
            raise StampError(f"{kind} frame stamp {stamp:.9f} s: the previous frame was at {self._last_stamp:.9f} s "
                             "(stamps must strictly increase; frame rejected)")

    @property
    def frames(self) -> int:
        return self.info["frames"]

    def warm_up(self) -> dict:
        """Load and compile everything the first frame would, before it comes (idempotent: later calls return
        the first call's timings and do nothing).

        Runs a throwaway tracker with this pipeline's settings through a few synthetic frames
        (:func:`reidmot.tracking.warmup.warm_up_tracker`: numba kernels loaded from their on-disk cache or
        compiled, SciPy's solver, every stage of the configured association), the embedder once on dummy crops
        (a batch of one and a full chunk: onnxruntime's first runs allocate and pick kernels), the crop path, and
        the detector's own ``warm_up()`` when it has one. The pipeline's tracker and counters are not touched.
        Returns seconds per part (``tracker``, ``embedder``, ``detector``, ``total``).
        """
        if self._warm_up_seconds is not None:
            return self._warm_up_seconds
        from reidmot.tracking.warmup import warm_up_tracker

        clock = time.perf_counter
        t0 = clock()
        P2 = self.calib.P2 if self.calib is not None else None
        sec = {"tracker": warm_up_tracker(self.config, self.classes, P2=P2, image_size=self.image_size,
                                          embedding_dim=int(getattr(self.embedder, "embedding_dim", 0) or 8))}
        t1 = clock()
        if self.embedder is not None:
            from reidmot.online.appearance import warm_up_embedder

            per_crop = warm_up_embedder(self.embedder, self.appearance, P2)
            if self._seconds_per_crop is None:
                self._seconds_per_crop = per_crop
        t2 = clock()
        if self.detector is not None and callable(getattr(self.detector, "warm_up", None)):
            self.detector.warm_up()
        t3 = clock()
        sec.update(embedder=t2 - t1, detector=t3 - t2, total=t3 - t0)
        self._warm_up_seconds = sec
        return sec

    # ------------------------------------------------------------------ one frame
    def step(self, frame: SensorFrame) -> FrameResult:
        """Track one frame; see the module docstring. Raises :class:`StampError` for a bad stamp."""
        stamp = float(frame.stamp)
        self.check_stamp(stamp)
        clock = time.perf_counter
        lat = dict.fromkeys(STAGES, 0.0)
        self._ensure_tracker(frame.image)
        index = self.info["frames"] if frame.index is None else int(frame.index)

        # 1. detect
        t0 = clock()
        dets = frame.detections
        if dets is None:
            if frame.points is not None and self.detector is not None:
                if self.calib is None:
                    raise ValueError("the LiDAR detector needs a calibration (Tr_velo_to_cam, R0_rect, P2)")
                dets = self.detector.detect_scan(frame.points, self.calib, self.image_size)
            else:
                if frame.points is not None:
                    self._warn_once("no_detector", "frames carry LiDAR points but the pipeline has no detector "
                                    "and the frames no detections: nothing is tracked")
                dets = Detections3D.empty()
        if self.classes is not None and len(dets):
            keep = np.isin(dets.labels.astype(str), list(self.classes))
            if not keep.all():
                dets = dets.subset(keep)
        lat["detect"] = clock() - t0

        # 2-3. appearance: the tracker asks for the crops it needs (embed_policy), cut and embedded in one batch
        status = self._appearance_status(frame, dets)
        embed = None
        if status == "used":
            from reidmot.online.appearance import FrameCropEmbedder

            wanted = None if self._embed_labels is None else np.isin(dets.labels.astype(str), self._embed_labels)
            embed = FrameCropEmbedder(self.embedder, frame.image, dets.boxes, self.calib.P2, self.appearance, wanted)
        elif status in ("none", "stale") and self.embedder is not None:
            self.info["frames_geometry_only"] += 1

        # 4. track (first through frames lost upstream, when a frame period is set)
        if self.classes is None and self.config.per_class and len(dets):
            self._check_unapplied_class_settings(dets)
        t0 = clock()
        gap = self._missing_frames(stamp)
        for _ in range(gap):
            self.tracker.update(Detections3D.empty(), pose=frame.pose)
        tracks = self.tracker.update(dets, pose=frame.pose, embed=embed, max_crops=self._crop_budget())
        lat["track"] = clock() - t0
        crops = int(self.tracker.last_frame_crops)
        if embed is not None:  # the embedding ran inside the tracker's update: counted as its own stages
            lat["project_crop"], lat["embed"] = embed.crop_seconds, embed.embed_seconds
            lat["track"] = max(lat["track"] - embed.crop_seconds - embed.embed_seconds, 0.0)
            self.info["crops_embedded"] += int(embed.used.sum())
            self.info["crops_skipped"] += int((embed.requested & ~embed.used).sum())
            self.info["crops_not_requested"] += int((~embed.requested).sum())
            if embed.used.any() and embed.embed_seconds > 0:
                per = embed.embed_seconds / int(embed.used.sum())
                self._seconds_per_crop = per if self._seconds_per_crop is None else 0.8 * self._seconds_per_crop + 0.2 * per
            dets = embed.attach(dets)

        for k, v in lat.items():
            self.stage_seconds[k] += v
        self.info["frames"] += 1
        self._last_stamp = stamp
        return FrameResult(index, stamp, tracks, dets, {k: 1000.0 * v for k, v in lat.items()},
                           status == "used", status, crops)

    def _crop_budget(self) -> int | None:
        """This frame's ``max_crops`` from ``embed_budget_ms`` and the measured milliseconds per crop; at least one
        crop, so that the running mean keeps being measured (at 0 one slow frame would stop embedding for good)."""
        if self.embed_budget_ms is None or self._seconds_per_crop is None:
            return None
        return max(int(self.embed_budget_ms / (1000.0 * self._seconds_per_crop)), 1)

    def _check_unapplied_class_settings(self, dets: Detections3D) -> None:
        """Without ``classes`` one tracker with the base settings tracks every detection: a class whose
        ``per_class`` overrides would change its settings is warned about once (they are not applied)."""
        base = self.config
        for label in sorted(set(dets.labels.tolist())):
            if f"per_class:{label}" in self._warned:
                continue
            own = base.for_class(label)
            changed = [k for k, v in base.per_class.get(label, {}).items() if k != "appearance" and v != getattr(base, k)]
            if own.uses_appearance != base.uses_appearance:
                changed.append("appearance")
            if changed:
                self._warn_once(f"per_class:{label}", f"detections of class {label}: its per_class settings "
                                f"({', '.join(changed)}) are not applied, since the pipeline tracks every detection "
                                "with the base settings (Pipeline(classes=...) tracks each class with its own)")

    def _missing_frames(self, stamp: float) -> int:
        if not self.frame_period or self._last_stamp is None:
            return 0
        k = int(round((stamp - self._last_stamp) / self.frame_period))
        if k < 2:
            return 0
        n = min(k - 1, self.max_gap_frames)
        self.info["frames_inserted"] += n
        self._warn_once("gap", f"stamps jumped by {k} frame periods ({self.frame_period * 1000:.0f} ms): the tracker "
                        f"predicted through {n} missing frame(s) (counted in Pipeline.info['frames_inserted'])")
        return n

    def _appearance_status(self, frame: SensorFrame, dets: Detections3D) -> str:
        if self.embedder is None:
            return "no_embedder"
        if len(dets) == 0:
            return "no_detections"
        if dets.embeddings is not None:
            return "precomputed"
        if frame.image is None:
            self.info["images_missing"] += 1
            self._warn_once("image_missing", "a frame with detections has no camera image: tracked on geometry alone "
                            "(counted in Pipeline.info['images_missing'])")
            return "none"
        img_stamp = frame.stamp if frame.image_stamp is None else frame.image_stamp
        if abs(float(img_stamp) - float(frame.stamp)) > self.max_image_delay:
            self.info["images_stale"] += 1
            self._warn_once("image_stale", f"camera image {abs(img_stamp - frame.stamp) * 1000:.0f} ms away from the "
                            f"LiDAR frame (max_image_delay {self.max_image_delay * 1000:.0f} ms): tracked on geometry "
                            "alone (counted in Pipeline.info['images_stale'])")
            return "stale"
        if self.calib is None:
            raise ValueError("embedding crops needs the camera matrix P2 (calibration)")
        return "used"

    def latency_summary(self) -> dict:
        """Mean milliseconds per frame of every stage over the frames seen so far."""
        n = max(self.info["frames"], 1)
        return {k: 1000.0 * v / n for k, v in self.stage_seconds.items()}
