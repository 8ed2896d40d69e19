"""The online 3D multi-object tracker: ``Tracker.update(detections) -> tracks``.

One ``Tracker`` per sequence; track IDs start at 1 and are allocated by the instance (no global
counter). Each call runs the staged life cycle, top to bottom:

1. **predict** every track with the constant-velocity Kalman filter;
2. **associate** detections with predicted boxes (strategy from the config: geometry, appearance,
   weighted sum or 2-step cascade);
3. **update** matched tracks (orientation-corrected Kalman update, appearance memory);
4. **birth**: unmatched detections (above ``birth_min_score``) start new tracks;
5. **output** the reportable tracks, then **delete** tracks unmatched for ``max_age`` frames.

All track states live in arrays (``x (T, 10)``, ``P (T, 10, 10)``…), so steps 1 and 3 are batched.
Boxes are ``[x, y, z, ry, l, w, h]`` in the rectified camera frame of the *current* frame (bottom
centre, y down). With ``ego_motion`` and a pose per frame, tracks are kept in the first frame's
camera frame and mapped back for output. Nothing is read from disk.
"""

from __future__ import annotations

import time
from dataclasses import dataclass

import numpy as np

from reidmot.data.detections import Detections3D
from reidmot.geometry.frames import pose_to_4x4, transform_boxes
from reidmot.geometry.projection import project_boxes_to_image
from reidmot.tracking.association import Matches, associate
from reidmot.tracking.config import TrackerConfig
from reidmot.tracking.kalman import BatchKalman, KalmanModel, orientation_correction, within_range
from reidmot.tracking.memory import build_memory

TENTATIVE, CONFIRMED, COASTING = "tentative", "confirmed", "coasting"


@dataclass(frozen=True)
class TrackOutput:
    """A reported track in the current frame.

    ``box`` is ``[x, y, z, ry, l, w, h]`` (current camera frame, bottom centre); ``box2d`` is
    ``[x1, y1, x2, y2]`` pixels (source per ``TrackerConfig.box2d_source``; NaN when unknown);
    ``velocity`` is ``(vx, vy, vz)`` in metres per frame.
    """

    track_id: int
    box: np.ndarray
    score: float
    box2d: np.ndarray
    label: str
    alpha: float
    state: str
    hits: int
    age: int
    time_since_update: int
    velocity: np.ndarray


class Tracker:
    """Online AB3DMOT-style tracker with optional appearance.

    Args:
        config: a :class:`TrackerConfig` (e.g. ``get_preset("paper")``).
        P2: optional ``(3, 4)`` camera matrix, needed when ``box2d_source`` projects 3D boxes.
        image_size: optional ``(width, height)`` to clip projected 2D boxes.
        kalman: noise model (AB3DMOT's by default).
    """

    def __init__(self, config: TrackerConfig, P2=None, image_size=None, kalman: KalmanModel | None = None):
        self.config = config
        self.P2 = None if P2 is None else np.asarray(P2, dtype=np.float64)
        self.image_size = image_size
        if config.box2d_source != "detection" and self.P2 is None:
            raise ValueError(f"box2d_source={config.box2d_source!r} needs the camera matrix P2")
        self.kf = BatchKalman(kalman)
        self.frame_count = 0
        self._next_id = 1
        self._world_from_cam: np.ndarray | None = None
        self.memory = build_memory(config.memory, config.window_size, config.ema_alpha, config.ema_convention)
        self.last_matches: Matches | None = None
        #: cumulative wall time of each stage over all update() calls, seconds
        self.stage_seconds = {"predict": 0.0, "associate": 0.0, "update": 0.0, "birth_output": 0.0}
        self._alloc(0)

    # ------------------------------------------------------------------ track arrays
    def _alloc(self, n):
        self.x = np.zeros((n, 10))
        self.P = np.zeros((n, 10, 10))
        self.ids = np.zeros(n, dtype=np.int64)
        self.hits = np.zeros(n, dtype=np.int64)
        self.streak = np.zeros(n, dtype=np.int64)
        self.age = np.zeros(n, dtype=np.int64)
        self.tsu = np.zeros(n, dtype=np.int64)  # time since update (frames)
        self.det_box2d = np.zeros((n, 4))
        self.det_score = np.zeros(n)
        self.det_alpha = np.zeros(n)
        self.det_label = np.zeros(n, dtype=object)
        self.score_sum = np.zeros(n)
        self.matched_now = np.zeros(n, dtype=bool)

    _ARRAYS = ("x", "P", "ids", "hits", "streak", "age", "tsu", "det_box2d", "det_score", "det_alpha",
               "det_label", "score_sum", "matched_now")

    def __len__(self) -> int:
        return len(self.ids)

    @property
    def num_tracks(self) -> int:
        return len(self.ids)

    def reset(self) -> None:
        """Forget every track and restart ID allocation (a new sequence)."""
        self.__init__(self.config, self.P2, self.image_size, self.kf.model)

    # ------------------------------------------------------------------ main step
    def update(self, detections: Detections3D | None, pose=None) -> list[TrackOutput]:
        """Process one frame and return the tracks to report in it.

        Args:
            detections: this frame's detections (camera frame of this frame); ``None`` = none.
                ``detections.embeddings`` (optional, L2-normalised, NaN rows = missing) feed the
                appearance association.
            pose: optional ``(3, 4)``/``(4, 4)`` pose of this frame's camera in the world (first
                frame) camera frame; used when ``config.ego_motion`` is on.
        """
        cfg = self.config
        dets = detections if detections is not None else Detections3D.empty()
        self.frame_count += 1
        det_boxes = dets.boxes
        world_from_cam = None
        if cfg.ego_motion and pose is not None:
            world_from_cam = pose_to_4x4(pose)
            if len(dets):
                det_boxes = transform_boxes(det_boxes, world_from_cam)
        self._world_from_cam = world_from_cam

        # 1. predict
        clock = time.perf_counter
        t0 = clock()
        self.x, self.P = self.kf.predict(self.x, self.P)
        self.tsu += 1
        self.age += 1
        self.matched_now[:] = False

        # 2. associate
        t1 = clock()
        similarity = None
        if cfg.uses_appearance and dets.embeddings is not None and len(self) and len(dets):
            similarity = self.memory.similarity(dets.embeddings).T  # (n_det, T)
        matches, _ = associate(cfg, det_boxes, self.x[:, :7], similarity)
        self.last_matches = matches

        # 3. update matched tracks
        t2 = clock()
        if len(matches.pairs):
            d_idx, t_idx = matches.pairs[:, 0], matches.pairs[:, 1]
            z = det_boxes[d_idx].copy()
            x = self.x[t_idx].copy()
            x[:, 3], z[:, 3] = orientation_correction(x[:, 3], z[:, 3])
            x, P = self.kf.update(x, self.P[t_idx], z)
            x[:, 3] = within_range(x[:, 3])
            self.x[t_idx], self.P[t_idx] = x, P
            self.tsu[t_idx] = 0
            self.hits[t_idx] += 1
            self.streak[t_idx] += 1
            self.matched_now[t_idx] = True
            self.det_box2d[t_idx] = dets.boxes2d[d_idx]
            self.det_score[t_idx] = dets.scores[d_idx]
            self.det_alpha[t_idx] = dets.alphas[d_idx]
            self.det_label[t_idx] = dets.labels[d_idx]
            self.score_sum[t_idx] += dets.scores[d_idx]
            if dets.embeddings is not None:
                self.memory.update(t_idx, dets.embeddings[d_idx])
        unmatched_trk = np.ones(len(self), dtype=bool)
        if len(matches.pairs):
            unmatched_trk[matches.pairs[:, 1]] = False
        self.streak[unmatched_trk] = 0

        # 4. birth
        t3 = clock()
        new = matches.unmatched_dets
        if cfg.birth_min_score is not None and len(new):
            new = new[dets.scores[new] >= cfg.birth_min_score]
        self._birth(det_boxes, dets, new)

        # 5. output, then delete
        out = self._output()
        alive = self.tsu < cfg.max_age
        if not alive.all():
            self._keep(alive)
        t4 = clock()
        st = self.stage_seconds
        st["predict"] += t1 - t0
        st["associate"] += t2 - t1
        st["update"] += t3 - t2
        st["birth_output"] += t4 - t3
        return out

    # ------------------------------------------------------------------ helpers
    def _birth(self, det_boxes, dets: Detections3D, idx: np.ndarray) -> None:
        n = len(idx)
        if n == 0:
            return
        x, P = self.kf.initiate(det_boxes[idx])
        new = {
            "x": x, "P": P,
            "ids": np.arange(self._next_id, self._next_id + n),
            "hits": np.ones(n, dtype=np.int64), "streak": np.ones(n, dtype=np.int64),
            "age": np.zeros(n, dtype=np.int64), "tsu": np.zeros(n, dtype=np.int64),
            "det_box2d": dets.boxes2d[idx], "det_score": dets.scores[idx], "det_alpha": dets.alphas[idx],
            "det_label": dets.labels[idx].astype(object), "score_sum": dets.scores[idx].astype(np.float64),
            "matched_now": np.ones(n, dtype=bool),
        }
        self._next_id += n
        for k in self._ARRAYS:
            setattr(self, k, np.concatenate([getattr(self, k), new[k]]))
        self.memory.add(None if dets.embeddings is None else dets.embeddings[idx], n)

    def _keep(self, mask: np.ndarray) -> None:
        for k in self._ARRAYS:
            setattr(self, k, getattr(self, k)[mask])
        self.memory.keep(mask)

    def _reportable(self) -> np.ndarray:
        cfg = self.config
        hits = self.streak if cfg.count_consecutive_hits else self.hits
        ok = self.tsu < cfg.max_age
        warm = cfg.output_initial_frames and self.frame_count <= cfg.min_hits
        ok &= (hits >= cfg.min_hits) | warm
        if not cfg.output_coasting:
            ok &= self.tsu == 0
        if cfg.output_min_score is not None:
            ok &= self.score_sum / np.maximum(self.hits, 1) >= cfg.output_min_score
        return ok

    def _output(self) -> list[TrackOutput]:
        cfg = self.config
        sel = np.flatnonzero(self._reportable())
        if len(sel) == 0:
            return []
        boxes = self.x[sel, :7].copy()
        vel = self.x[sel, 7:10].copy()
        if self._world_from_cam is not None:
            cam_from_world = np.linalg.inv(self._world_from_cam)
            boxes = transform_boxes(boxes, cam_from_world)
            vel = vel @ cam_from_world[:3, :3].T
        box2d = self.det_box2d[sel].copy()
        if cfg.box2d_source != "detection":
            proj, valid = project_boxes_to_image(boxes, self.P2, self.image_size)
            if cfg.box2d_source == "projection":
                box2d = proj
            else:
                use = ~self.matched_now[sel] | ~np.all(np.isfinite(box2d), axis=1)
                box2d[use] = proj[use]
        if cfg.score_source == "mean":
            scores = self.score_sum[sel] / np.maximum(self.hits[sel], 1)
        else:
            scores = self.det_score[sel]
        hits = self.streak if cfg.count_consecutive_hits else self.hits
        out = []
        for j, i in enumerate(sel):
            if self.tsu[i] > 0:
                state = COASTING
            elif hits[i] >= cfg.min_hits:
                state = CONFIRMED
            else:
                state = TENTATIVE
            out.append(TrackOutput(
                track_id=int(self.ids[i]), box=boxes[j], score=float(scores[j]), box2d=box2d[j],
                label=str(self.det_label[i]), alpha=float(self.det_alpha[i]), state=state,
                hits=int(self.hits[i]), age=int(self.age[i]), time_since_update=int(self.tsu[i]),
                velocity=vel[j],
            ))
        return out
