"""Data association: affinity matrices, solvers and the four strategies, read top to bottom.

Conventions: matrices are ``(n_det, n_trk)``; an *affinity* is larger-is-better (GIoU, −distance,
cosine similarity), a *cost* smaller-is-better. A solver returns candidate pairs; a threshold rule
then rejects pairs, exactly like AB3DMOT (the threshold is applied after the assignment).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.optimize import linear_sum_assignment

from reidmot.geometry.iou import box3d_giou, box3d_iou, center_distance
from reidmot.tracking.config import TrackerConfig


@dataclass
class Matches:
    """Result of an association: ``pairs (k, 2)`` as ``(det, trk)``, unmatched det and trk indices."""

    pairs: np.ndarray
    unmatched_dets: np.ndarray
    unmatched_trks: np.ndarray
    #: per pair, which stage produced it: 0 geometry/fused, 1 appearance recovery (two_step)
    stage: np.ndarray | None = None

    @classmethod
    def none(cls, n_det: int, n_trk: int) -> Matches:
        return cls(np.zeros((0, 2), dtype=np.int64), np.arange(n_det), np.arange(n_trk), np.zeros(0, dtype=np.int64))


def geometry_affinity(det_boxes: np.ndarray, trk_boxes: np.ndarray, metric: str) -> np.ndarray:
    """Affinity ``(n_det, n_trk)`` between detection and predicted track boxes ``[x, y, z, ry, l, w, h]``."""
    if metric == "giou_3d":
        return box3d_giou(det_boxes, trk_boxes)
    if metric == "iou_3d":
        return box3d_iou(det_boxes, trk_boxes)
    if metric == "dist_3d":
        return -center_distance(det_boxes, trk_boxes)
    raise ValueError(f"unknown geometry metric {metric!r}")


def _greedy_pairs(cost: np.ndarray, max_cost: float | None = None) -> list[tuple[int, int]]:
    """AB3DMOT's greedy pass as a list of ``(det, trk)``: visit pairs by increasing cost (stable,
    row-major on ties), take a pair if both ends are free; stop once ``min(n_det, n_trk)`` are taken.

    With ``max_cost``, only the pairs with ``cost <= max_cost`` are visited (and returned). Those
    are the pairs the greedy pass would take and the threshold would keep: every other pair comes
    after all of them in the visiting order, so it can neither take an end from them nor survive
    the threshold.
    """
    n_det, n_trk = cost.shape
    det_used = [False] * n_det
    trk_used = [False] * n_trk
    pairs = []
    limit = min(n_det, n_trk)
    if max_cost is None:
        order = np.argsort(cost, axis=None, kind="stable")
    else:
        flat = cost.ravel()
        order = np.flatnonzero(flat <= max_cost)
        order = order[np.argsort(flat[order], kind="stable")]
    for index in order.tolist():
        d, t = divmod(index, n_trk)
        if not det_used[d] and not trk_used[t]:
            det_used[d] = trk_used[t] = True
            pairs.append((d, t))
            if len(pairs) == limit:
                break
    return pairs


def greedy_assignment(cost: np.ndarray) -> np.ndarray:
    """AB3DMOT's greedy matching: visit pairs by increasing cost, take a pair if both ends are free."""
    if cost.shape[0] == 0 or cost.shape[1] == 0:
        return np.zeros((0, 2), dtype=np.int64)
    return np.array(_greedy_pairs(cost), dtype=np.int64).reshape(-1, 2)


def hungarian_assignment(cost: np.ndarray) -> np.ndarray:
    """Optimal assignment minimising the total cost (SciPy's ``linear_sum_assignment``)."""
    if cost.shape[0] == 0 or cost.shape[1] == 0:
        return np.zeros((0, 2), dtype=np.int64)
    r, c = linear_sum_assignment(cost)
    return np.stack([r, c], axis=1).astype(np.int64)


def solve(cost: np.ndarray, accept: np.ndarray | float, matcher: str) -> Matches:
    """Assign on ``cost``, then keep the accepted pairs (the small bookkeeping of a frame's handful
    of pairs is done on Python lists).

    ``accept`` is a boolean matrix like ``cost``, or a number: the largest cost a kept pair may
    have (``cost <= accept``; the greedy pass then visits only those pairs, with the same result).
    """
    n_det, n_trk = cost.shape
    if n_det == 0 or n_trk == 0:
        return Matches.none(n_det, n_trk)
    max_cost = None if isinstance(accept, np.ndarray) else float(accept)
    if matcher == "greedy":
        pairs = _greedy_pairs(cost, max_cost)
        if max_cost is None:
            ok = accept.ravel().tolist()
            pairs = [(d, t) for d, t in pairs if ok[d * n_trk + t]]
    else:
        rows, cols = linear_sum_assignment(cost)
        keep = cost[rows, cols] <= max_cost if max_cost is not None else accept[rows, cols]
        pairs = list(zip(rows[keep].tolist(), cols[keep].tolist(), strict=True))
    det_free = [True] * n_det
    trk_free = [True] * n_trk
    for d, t in pairs:
        det_free[d] = trk_free[t] = False
    return Matches(
        np.array(pairs, dtype=np.int64).reshape(-1, 2),
        np.array([d for d in range(n_det) if det_free[d]], dtype=np.int64),
        np.array([t for t in range(n_trk) if trk_free[t]], dtype=np.int64),
        np.zeros(len(pairs), dtype=np.int64),
    )


def associate(
    config: TrackerConfig,
    det_boxes: np.ndarray,
    trk_boxes: np.ndarray,
    similarity=None,
) -> tuple[Matches, np.ndarray]:
    """Run the configured strategy. Returns the matches and the geometric affinity matrix.

    ``similarity (n_det, n_trk)`` holds cosine similarities, NaN where either side has no embedding;
    every strategy falls back to geometry for such pairs, so with no embeddings at all each one
    gives exactly the geometry-only result. It may also be a callable ``f(det_idx, trk_idx)`` returning
    the sub-matrix for those rows and columns: ``two_step`` then computes appearance only for the
    detections and tracks left over by the geometric round (so a large gallery costs little).
    """
    n_det, n_trk = len(det_boxes), len(trk_boxes)
    if n_det == 0 or n_trk == 0:
        return Matches.none(n_det, n_trk), np.zeros((n_det, n_trk))
    aff = geometry_affinity(det_boxes, trk_boxes, config.geometry_metric)
    max_geo_cost = -config.geometry_threshold  # affinity >= threshold <=> cost -affinity <= -threshold
    if similarity is None:  # no appearance at all: every strategy is the geometry-only one
        return solve(-aff, max_geo_cost, config.matcher), aff
    if callable(similarity):
        if config.association == "two_step":
            matches = solve(-aff, max_geo_cost, config.matcher)
            ud, ut = matches.unmatched_dets, matches.unmatched_trks
            if len(ud) == 0 or len(ut) == 0:
                return matches, aff
            sub = np.asarray(similarity(ud, ut), dtype=np.float64)
            full = np.full((n_det, n_trk), np.nan)
            full[np.ix_(ud, ut)] = sub
            has_sub = np.isfinite(full)
            if not has_sub.any():
                return matches, aff
            return _appearance_recovery(config, matches, det_boxes, trk_boxes, np.where(has_sub, full, 0.0), has_sub), aff
        similarity = similarity(np.arange(n_det), np.arange(n_trk))
    geo_ok = aff >= config.geometry_threshold
    has_sim = np.zeros_like(geo_ok) if similarity is None else np.isfinite(similarity)
    sim = np.zeros_like(aff) if similarity is None else np.where(has_sim, similarity, 0.0)

    # 1. geometry only (also the first stage of two_step)
    if config.association in ("giou", "two_step") or not has_sim.any():
        matches = solve(-aff, max_geo_cost, config.matcher)
        if config.association == "two_step" and has_sim.any():
            matches = _appearance_recovery(config, matches, det_boxes, trk_boxes, sim, has_sim)
        return matches, aff

    # 2. appearance only: cost 1 − S; pairs without embeddings are judged by geometry
    if config.association == "emb":
        cost = np.where(has_sim, 1.0 - sim, 1.0 - aff)
        accept = np.where(has_sim, sim >= config.emb_threshold, geo_ok)
        return solve(cost, accept, config.matcher), aff

    # 3. weighted sum: C = w (1 − GIoU) + (1 − w)(1 − S); no embedding → C = 1 − GIoU
    w = config.wsum_weight
    geo_cost = 1.0 - aff
    cost = np.where(has_sim, w * geo_cost + (1.0 - w) * (1.0 - sim), geo_cost)
    limit = 1.0 - config.geometry_threshold if config.wsum_cost_threshold is None else config.wsum_cost_threshold
    return solve(cost, limit, config.matcher), aff


def _appearance_recovery(config, matches, det_boxes, trk_boxes, sim, has_sim) -> Matches:
    """Second round of ``two_step``: Hungarian on appearance among the leftovers, S ≥ emb_threshold."""
    ud, ut = matches.unmatched_dets, matches.unmatched_trks
    if len(ud) == 0 or len(ut) == 0:
        return matches
    s = sim[np.ix_(ud, ut)]
    ok = has_sim[np.ix_(ud, ut)] & (s >= config.emb_threshold)
    if config.two_step_max_distance is not None:
        d = det_boxes[ud][:, None, [0, 2]] - trk_boxes[ut][None, :, [0, 2]]
        ok &= np.hypot(d[..., 0], d[..., 1]) <= config.two_step_max_distance
    if not ok.any():
        return matches
    second = solve(1.0 - s, ok, "hungarian")
    if len(second.pairs) == 0:
        return matches
    new_pairs = np.stack([ud[second.pairs[:, 0]], ut[second.pairs[:, 1]]], axis=1)
    pairs = np.concatenate([matches.pairs, new_pairs])
    stage = np.concatenate([matches.stage, np.ones(len(new_pairs), dtype=np.int64)])
    return Matches(pairs, ud[second.unmatched_dets], ut[second.unmatched_trks], stage)
