"""Warm start: run every code path of a tracker configuration once, before the first real frame.

The first association in a fresh process pays for importing numba and loading (or, on a fresh install,
compiling) the compiled kernels (:mod:`reidmot.geometry._iou_numba`, :mod:`reidmot.tracking._kalman_numba`,
``cache=True``: compiled once per install, then loaded from ``__pycache__``), SciPy's assignment solver and
NumPy's first calls; that was 1.4–2.3 s measured on this machine (issue 20), during which a live stream loses its
frames. :func:`warm_up_tracker` drives a throwaway tracker built like the real one through a few synthetic frames
(predict, geometric and appearance association, Kalman update, birth, coasting, output and deletion), so that
the real tracker's first frame costs what its hundredth does. The real tracker is not touched.

NumPy and SciPy only (no torch): the embedder's warm-up is the pipeline's
(:meth:`reidmot.online.pipeline.Pipeline.warm_up`).
"""

from __future__ import annotations

import time

import numpy as np

from reidmot.data.detections import Detections3D
from reidmot.tracking.config import TrackerConfig

#: synthetic frames the throwaway tracker sees: two people side by side, walking; one of them hides for a while
_WARM_FRAMES = 6


def _frame(k: int, labels: tuple[str, ...], dim: int) -> Detections3D:
    """Frame ``k`` of the synthetic scene: per label, two pedestrians 0.8 m apart at 10 m, walking along x;
    the second hides in frames 2–3 (so a track coasts and an appearance round runs)."""
    boxes, names = [], []
    for j, label in enumerate(labels):
        for p in range(2):
            if p == 1 and k in (2, 3):
                continue
            boxes.append([-1.0 + 0.8 * p + 0.1 * k + 3.0 * j, 1.6, 10.0, 0.1, 0.8, 0.6, 1.7])
            names.append(label)
    n = len(boxes)
    emb = np.zeros((n, dim), dtype=np.float32)
    emb[np.arange(n), np.arange(n) % dim] = 1.0  # unit vectors: one identity per person
    return Detections3D(np.asarray(boxes), scores=np.full(n, 5.0), labels=np.asarray(names, dtype=object),
                        embeddings=emb)


def warm_up_tracker(config: TrackerConfig, classes=None, P2=None, image_size=None, embedding_dim: int = 8) -> float:
    """Run a throwaway tracker (built like the pipeline's, :func:`reidmot.tracking.multiclass.build_tracker`) over
    a few synthetic frames, with embeddings when the configuration uses them, through ``Tracker.update``'s
    on-demand interface (``embed=``) as the pipeline calls it. Returns the seconds it took (the first call in a
    process: the cost of everything loaded or compiled; later calls: milliseconds)."""
    from reidmot.tracking.multiclass import build_tracker

    t0 = time.perf_counter()
    labels = ("Pedestrian",) if classes is None else tuple(classes)
    cfg = config.replace(birth_min_score=None, output_min_score=None)  # the synthetic scores pass every rule anyway
    if P2 is None and cfg.box2d_source != "detection":
        P2 = np.array([[700.0, 0.0, 600.0, 0.0], [0.0, 700.0, 180.0, 0.0], [0.0, 0.0, 1.0, 0.0]])
        image_size = image_size or (1242, 375)
    tracker = build_tracker(cfg, classes, P2=P2, image_size=image_size)
    pose = np.eye(4) if cfg.ego_motion else None
    for k in range(_WARM_FRAMES):
        dets = _frame(k, labels, embedding_dim)
        rows = dets.embeddings
        dets.embeddings = None

        def embed(idx, _rows=rows):
            return _rows[np.asarray(idx, dtype=np.int64)]

        tracker.update(dets, pose=pose, embed=embed)
    tracker.update(Detections3D.empty(), pose=pose)
    return time.perf_counter() - t0
