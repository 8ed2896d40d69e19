"""Two jobs for appearance that geometry cannot do (issue 19, item 2); NumPy + SciPy only.

* :class:`LostTrackGallery` — a track deleted after ``max_age`` missed frames keeps its appearance here for
  ``keep_frames`` more frames. A new detection that no live track took may *re-take* a lost identity when
  its embedding agrees (cosine similarity ≥ ``threshold``) and the distance is walkable in the time elapsed
  (the motion-plausibility bound: bird's-eye distance ≤ ``max_speed_mps`` · elapsed seconds + ``slack_m``).
  One detection re-takes at most one identity and the reverse (Hungarian on similarity over feasible pairs).
* :func:`ambiguous_pairs` and :func:`ambiguity_assignment` — appearance consulted *only* where geometry is
  ambiguous: a pair is decided by geometry alone when its detection and its track each have exactly one
  feasible partner; the feasible pairs of a detection or a track with two or more feasible partners are
  assigned by appearance (least ``1 − similarity``, geometry breaking ties), all among feasible pairs.

Conventions as in :mod:`reidmot.tracking.association`: matrices are ``(n_det, n_trk)``; positions are the
bird's-eye ``(x, z)`` of the bottom centre in metres in the tracking frame (KITTI camera frame: x right,
z forward, or the world frame with ego motion); embeddings are L2-normalised rows.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.optimize import linear_sum_assignment


@dataclass(frozen=True)
class GalleryMatch:
    """A detection that re-takes a lost identity: detection index, the lost track's id, its similarity and the
    frames since the track was last seen."""

    det: int
    track_id: int
    similarity: float
    elapsed_frames: int


class LostTrackGallery:
    """The appearance of dead tracks, kept for a few seconds, and the rule that lets a detection re-take one.

    Args:
        keep_frames: frames a lost track stays re-takeable after it was lost (deleted; e.g. 50 = 5 s at 10 Hz).
        threshold: least cosine similarity between a detection's embedding and the lost track's.
        max_speed_mps: the fastest walking speed believed (m/s): the motion-plausibility bound.
        frame_dt: seconds per frame (KITTI: 0.1).
        slack_m: metres added to the bound (detection noise, the lost track's position error).
    """

    def __init__(self, keep_frames: int, threshold: float, max_speed_mps: float, frame_dt: float = 0.1,
                 slack_m: float = 1.0):
        if keep_frames < 1:
            raise ValueError(f"LostTrackGallery: keep_frames must be ≥ 1, got {keep_frames}")
        if not -1.0 <= threshold <= 1.0:
            raise ValueError(f"LostTrackGallery: threshold is a cosine similarity in [-1, 1], got {threshold}")
        if max_speed_mps <= 0 or frame_dt <= 0 or slack_m < 0:
            raise ValueError(f"LostTrackGallery: max_speed_mps and frame_dt must be > 0 and slack_m ≥ 0, got "
                             f"{max_speed_mps}, {frame_dt}, {slack_m}")
        self.keep_frames = int(keep_frames)
        self.threshold = float(threshold)
        self.max_speed_mps = float(max_speed_mps)
        self.frame_dt = float(frame_dt)
        self.slack_m = float(slack_m)
        self._ids = np.zeros(0, dtype=np.int64)
        self._emb: np.ndarray | None = None  # (G, d)
        self._pos = np.zeros((0, 2))
        self._seen = np.zeros(0, dtype=np.int64)  # frame index a lost track was last seen (matched)
        self._lost = np.zeros(0, dtype=np.int64)  # frame index it was lost (entered the gallery)

    def __len__(self) -> int:
        return len(self._ids)

    @property
    def track_ids(self) -> np.ndarray:
        return self._ids.copy()

    def add(self, track_id: int, embedding: np.ndarray, position_xz, last_seen_frame: int,
            lost_frame: int | None = None) -> None:
        """Keep a dying track: its appearance ``(d,)`` (or ``(k, d)`` gallery rows, averaged and normalised),
        bird's-eye position ``(x, z)`` in metres, the frame it was last matched in (the walking bound counts from
        there) and the frame it was lost in (default: the same; ``keep_frames`` counts from there)."""
        e = np.asarray(embedding, dtype=np.float32)
        if e.ndim == 2:
            e = e.mean(axis=0)
        norm = float(np.linalg.norm(e))
        if e.ndim != 1 or not np.isfinite(e).all() or norm == 0.0:
            raise ValueError(f"LostTrackGallery.add: track {track_id}: embedding must be a finite non-zero (d,) "
                             f"or (k, d) array, got shape {np.shape(embedding)}")
        e = e / norm
        if self._emb is not None and e.shape[0] != self._emb.shape[1]:
            raise ValueError(f"LostTrackGallery.add: track {track_id}: embedding size {e.shape[0]}, the gallery "
                             f"holds size {self._emb.shape[1]}")
        pos = np.asarray(position_xz, dtype=float).reshape(2)
        if not np.isfinite(pos).all():
            raise ValueError(f"LostTrackGallery.add: track {track_id}: position must be finite, got {pos}")
        self.remove(track_id)
        self._ids = np.append(self._ids, int(track_id))
        self._emb = e[None] if self._emb is None or len(self._emb) == 0 else np.vstack([self._emb, e[None]])
        self._pos = np.vstack([self._pos, pos[None]])
        self._seen = np.append(self._seen, int(last_seen_frame))
        self._lost = np.append(self._lost, int(last_seen_frame if lost_frame is None else lost_frame))

    def remove(self, track_id: int) -> None:
        self._keep(self._ids != int(track_id))

    def expire(self, frame: int) -> None:
        """Forget the lost tracks lost more than ``keep_frames`` frames before ``frame``."""
        self._keep(frame - self._lost <= self.keep_frames)

    def _keep(self, mask: np.ndarray) -> None:
        if mask.all():
            return
        self._ids, self._pos, self._seen, self._lost = self._ids[mask], self._pos[mask], self._seen[mask], self._lost[mask]
        if self._emb is not None:
            self._emb = self._emb[mask]

    def reachable(self, det_positions_xz: np.ndarray, frame: int) -> np.ndarray:
        """``(n_det, G)``: whether a person could have walked from each lost track's last position to each
        detection in the frames elapsed (``distance ≤ max_speed · elapsed · frame_dt + slack``)."""
        det = np.asarray(det_positions_xz, dtype=float).reshape(-1, 2)
        elapsed = (frame - self._seen).astype(float)
        dist = np.linalg.norm(det[:, None, :] - self._pos[None, :, :], axis=2)
        return (dist <= self.max_speed_mps * elapsed * self.frame_dt + self.slack_m) & (elapsed[None, :] > 0)

    def match(self, det_embeddings: np.ndarray, det_positions_xz: np.ndarray, frame: int) -> list[GalleryMatch]:
        """The detections (rows of ``det_embeddings``, normalised) that re-take a lost identity at ``frame``:
        feasible pairs (similarity ≥ threshold, reachable, not expired), one-to-one by the largest total
        similarity. The re-taken identities leave the gallery."""
        self.expire(frame)
        emb = np.asarray(det_embeddings, dtype=np.float32)
        if len(self) == 0 or len(emb) == 0:
            return []
        if emb.ndim != 2 or emb.shape[1] != self._emb.shape[1]:
            raise ValueError(f"LostTrackGallery.match: embeddings of shape {emb.shape}, the gallery holds size "
                             f"{self._emb.shape[1]}")
        sim = emb @ self._emb.T
        feasible = (sim >= self.threshold) & self.reachable(det_positions_xz, frame)
        if not feasible.any():
            return []
        cost = np.where(feasible, 1.0 - sim, 1e6)
        rows, cols = linear_sum_assignment(cost)
        out = [GalleryMatch(int(r), int(self._ids[c]), float(sim[r, c]), int(frame - self._seen[c]))
               for r, c in zip(rows, cols, strict=True) if feasible[r, c]]
        for m in out:
            self.remove(m.track_id)
        return sorted(out, key=lambda m: m.det)


def ambiguous_pairs(feasible: np.ndarray) -> np.ndarray:
    """``(n_det, n_trk)`` mask of the feasible pairs whose detection or track has ≥ 2 feasible partners: the
    pairs where geometry alone is ambiguous and appearance is consulted."""
    f = np.asarray(feasible, dtype=bool)
    if f.size == 0:
        return f.copy()
    per_det = f.sum(axis=1, keepdims=True)
    per_trk = f.sum(axis=0, keepdims=True)
    return f & ((per_det >= 2) | (per_trk >= 2))


def ambiguity_assignment(geo_affinity: np.ndarray, feasible: np.ndarray,
                         similarity: np.ndarray | None) -> tuple[np.ndarray, np.ndarray]:
    """Pairs ``(k, 2)`` as ``(det, trk)`` among ``feasible`` pairs, and per pair whether appearance decided it.

    Unambiguous feasible pairs (one partner each way) are taken as they are. The ambiguous ones are assigned
    one-to-one by the least ``1 − similarity`` (``similarity`` ``(n_det, n_trk)``, ``nan`` where a detection has
    no embedding: that pair falls back to geometry), ties broken by the larger geometric affinity; without
    any similarity (``None``) by geometry alone, which makes this the gated geometric assignment.
    """
    f = np.asarray(feasible, dtype=bool)
    aff = np.asarray(geo_affinity, dtype=float)
    if f.shape != aff.shape or (similarity is not None and np.shape(similarity) != f.shape):
        raise ValueError(f"ambiguity_assignment: shapes {aff.shape}, {f.shape}, "
                         f"{None if similarity is None else np.shape(similarity)} differ")
    amb = ambiguous_pairs(f)
    clear = np.argwhere(f & ~amb)
    pairs = [tuple(p) for p in clear]
    by_app = [False] * len(pairs)
    if amb.any():
        # geometry in [0, 1) as a tie-breaker (affinities are GIoU/IoU in [-1, 1] or −metres: rank them)
        ranks = np.zeros_like(aff)
        vals = aff[amb]
        ranks[amb] = (np.argsort(np.argsort(-vals, kind="stable"), kind="stable") + 1) / (len(vals) + 1)
        if similarity is None:
            app_cost = np.zeros_like(aff)
            has = np.zeros_like(f)
        else:
            sim = np.asarray(similarity, dtype=float)
            has = ~np.isnan(sim)
            app_cost = np.where(has, 1.0 - np.nan_to_num(sim), 1.0)
        cost = np.where(amb, 2.0 * app_cost + 1e-3 * ranks, 1e6)
        rows, cols = linear_sum_assignment(cost)
        for r, c in zip(rows, cols, strict=True):
            if amb[r, c]:
                pairs.append((int(r), int(c)))
                by_app.append(bool(has[r, c]))
    if not pairs:
        return np.zeros((0, 2), dtype=np.int64), np.zeros(0, dtype=bool)
    order = np.argsort([p[0] for p in pairs], kind="stable")
    return np.asarray(pairs, dtype=np.int64)[order], np.asarray(by_app, dtype=bool)[order]


def track_descriptor(memory, index: int) -> np.ndarray | None:
    """The appearance a dying track leaves in the gallery: its template (``cma``/``ema``) or the mean of its
    window (``window``), ``None`` when it never had an embedding."""
    templates = getattr(memory, "templates", None)
    if templates is not None and getattr(memory, "dim", None):
        if memory.counts[index] == 0:
            return None
        return np.asarray(templates[index], dtype=np.float32)
    gallery = getattr(memory, "gallery", None)
    if gallery is not None and getattr(memory, "dim", None):
        rows = gallery[index][memory.filled[index]]
        return rows.mean(axis=0) if len(rows) else None
    return None
