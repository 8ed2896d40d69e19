"""Data association: affinity matrices, solvers and the four strategies, read top to bottom.

Conventions: matrices are ``(n_det, n_trk)``; an *affinity* is larger-is-better (GIoU, −distance,
cosine similarity), a *cost* smaller-is-better. Two ways to apply a threshold (docs/association.md):

* :func:`solve` — assign on every pair, then reject the pairs below the threshold (AB3DMOT's code;
  the geometric stage of the ``ab3dmot``/``paper`` presets, ``geometry_gating="after"``);
* :func:`solve_gated` — infeasible pairs are excluded *before* the assignment: the matching has the
  most feasible pairs, and the least total cost among those (the appearance stages, and geometry
  with ``geometry_gating="before"``).

For the greedy matcher with a cost bound both give the same pairs.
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
    #: per pair, True when it was accepted although its geometric affinity is below the geometry
    #: threshold (an appearance-only match: recovery_update / recovery_tracks act on these)
    appearance_only: np.ndarray | None = None

    @classmethod
    def none(cls, n_det: int, n_trk: int) -> Matches:
        return cls(np.zeros((0, 2), dtype=np.int64), np.arange(n_det), np.arange(n_trk), np.zeros(0, dtype=np.int64),
                   np.zeros(0, dtype=bool))


def geometry_affinity(det_boxes: np.ndarray, trk_boxes: np.ndarray, metric: str) -> np.ndarray:
    """Affinity ``(n_det, n_trk)`` between detection and predicted track boxes ``[x, y, z, ry, l, w, h]``."""
    if metric == "giou_3d":
        return box3d_giou(det_boxes, trk_boxes)
    if metric == "iou_3d":
        return box3d_iou(det_boxes, trk_boxes)
    if metric == "dist_3d":
        return -center_distance(det_boxes, trk_boxes)
    raise ValueError(f"unknown geometry metric {metric!r}")


def _greedy_pairs(cost: np.ndarray, max_cost: float | None = None,
                  feasible: np.ndarray | None = None) -> list[tuple[int, int]]:
    """AB3DMOT's greedy pass as a list of ``(det, trk)``: visit pairs by increasing cost (stable,
    row-major on ties), take a pair if both ends are free; stop once ``min(n_det, n_trk)`` are taken.

    With ``max_cost``, only the pairs with ``cost <= max_cost`` are visited (and returned). Those
    are the pairs the greedy pass would take and the threshold would keep: every other pair comes
    after all of them in the visiting order, so it can neither take an end from them nor survive
    the threshold. With ``feasible`` (a boolean mask like ``cost``), only those pairs are visited
    (:func:`solve_gated`).
    """
    n_det, n_trk = cost.shape
    det_used = [False] * n_det
    trk_used = [False] * n_trk
    pairs = []
    limit = min(n_det, n_trk)
    if max_cost is None and feasible is None:
        order = np.argsort(cost, axis=None, kind="stable")
    else:
        flat = cost.ravel()
        visit = np.ones(flat.shape, dtype=bool) if feasible is None else np.asarray(feasible, dtype=bool).ravel()
        if max_cost is not None:
            visit &= flat <= max_cost
        order = np.flatnonzero(visit)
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


def solve_gated(cost: np.ndarray, feasible: np.ndarray, matcher: str) -> Matches:
    """Threshold before assignment: only ``feasible`` pairs can be chosen.

    Hungarian: among the matchings made of feasible pairs only, one with the most pairs and, among
    those, the least total cost (infeasible pairs get a cost larger than any sum of feasible ones,
    so the assignment never trades a feasible pair for a cheaper infeasible one). Greedy: visit the
    feasible pairs by increasing cost, take a pair if both ends are free.
    """
    n_det, n_trk = cost.shape
    if n_det == 0 or n_trk == 0 or not feasible.any():
        return Matches.none(n_det, n_trk)
    rows = np.flatnonzero(feasible.any(axis=1))
    cols = np.flatnonzero(feasible.any(axis=0))
    sub_ok = feasible[np.ix_(rows, cols)]
    sub = cost[np.ix_(rows, cols)]
    if matcher == "greedy":
        found = np.array(_greedy_pairs(sub, feasible=sub_ok), dtype=np.int64).reshape(-1, 2)
        r, c = found[:, 0], found[:, 1]
    else:
        lo, hi = sub[sub_ok].min(), sub[sub_ok].max()
        big = (hi - lo + 1.0) * (min(sub.shape) + 1)
        r, c = linear_sum_assignment(np.where(sub_ok, sub - lo, big))
        keep = sub_ok[r, c]
        r, c = r[keep], c[keep]
    pairs = np.stack([rows[r], cols[c]], axis=1).astype(np.int64).reshape(-1, 2)
    det_free = np.ones(n_det, dtype=bool)
    trk_free = np.ones(n_trk, dtype=bool)
    det_free[pairs[:, 0]] = trk_free[pairs[:, 1]] = False
    return Matches(pairs, np.flatnonzero(det_free), np.flatnonzero(trk_free), np.zeros(len(pairs), dtype=np.int64))


def _geometric_stage(config: TrackerConfig, aff: np.ndarray) -> Matches:
    """Geometry only (``giou``, the first round of ``two_step``), per ``geometry_gating``."""
    if config.geometry_gating == "before":
        return solve_gated(-aff, aff >= config.geometry_threshold, config.matcher)
    return solve(-aff, -config.geometry_threshold, config.matcher)  # affinity >= thr <=> -affinity <= -thr


def _flag_appearance_only(matches: Matches, aff: np.ndarray, threshold: float) -> Matches:
    p = matches.pairs
    matches.appearance_only = aff[p[:, 0], p[:, 1]] < threshold if len(p) else np.zeros(0, dtype=bool)
    if matches.stage is None:
        matches.stage = np.zeros(len(p), dtype=np.int64)
    return matches


def associate(
    config: TrackerConfig,
    det_boxes: np.ndarray,
    trk_boxes: np.ndarray,
    similarity=None,
    recoverable: np.ndarray | None = None,
    affinity: np.ndarray | None = None,
    on_geometric=None,
) -> tuple[Matches, np.ndarray]:
    """Run the configured strategy. Returns the matches and the geometric affinity matrix.

    ``similarity (n_det, n_trk)`` holds cosine similarities, NaN where either side has no embedding;
    every strategy falls back to geometry for such pairs, so with no embeddings at all each one
    gives exactly the geometry-only result. It may also be a callable ``f(det_idx, trk_idx)`` returning
    the sub-matrix for those rows and columns: ``two_step`` then computes appearance only for the
    detections and tracks left over by the geometric round (so a large gallery costs little).

    ``recoverable (n_trk,)`` (bool) marks the tracks that may take an *appearance-only* match (one
    whose geometric affinity is below ``geometry_threshold``); ``None``: every track. The tracker
    passes its confirmed tracks when ``recovery_tracks="confirmed"``. Every returned pair carries
    ``Matches.appearance_only``.

    ``affinity``: the geometric affinity matrix when the caller computed it already (it is not computed again).
    ``on_geometric(matches)``: with a callable ``similarity`` and ``two_step``, called once with the geometric
    round's matches before ``similarity`` is (the tracker's on-demand embeddings decide there what to embed).
    """
    n_det, n_trk = len(det_boxes), len(trk_boxes)
    if n_det == 0 or n_trk == 0:
        return Matches.none(n_det, n_trk), np.zeros((n_det, n_trk))
    aff = geometry_affinity(det_boxes, trk_boxes, config.geometry_metric) if affinity is None else affinity
    thr = config.geometry_threshold
    if similarity is None:  # no appearance at all: every strategy is the geometry-only one
        matches = _geometric_stage(config, aff)  # every kept pair passed the geometry threshold
        matches.appearance_only = np.zeros(len(matches.pairs), dtype=bool)
        return matches, aff
    if config.appearance_when_ambiguous and config.association in ("giou", "two_step"):  # issue 19
        return _ambiguity_stage(config, aff, similarity, det_boxes, trk_boxes, recoverable), aff
    if callable(similarity):
        if config.association == "two_step":
            matches = _geometric_stage(config, aff)
            if on_geometric is not None:
                on_geometric(matches)
            ud, ut = matches.unmatched_dets, matches.unmatched_trks
            if recoverable is not None:
                ut = ut[recoverable[ut]]
            if len(ud) == 0 or len(ut) == 0:
                return _flag_appearance_only(matches, aff, thr), aff
            sub = np.asarray(similarity(ud, ut), dtype=np.float64)
            full = np.full((n_det, n_trk), np.nan)
            full[np.ix_(ud, ut)] = sub
            has_sub = np.isfinite(full)
            if not has_sub.any():
                return _flag_appearance_only(matches, aff, thr), aff
            matches = _appearance_recovery(config, matches, det_boxes, trk_boxes, np.where(has_sub, full, 0.0),
                                           has_sub, recoverable)
            return _flag_appearance_only(matches, aff, thr), aff
        similarity = similarity(np.arange(n_det), np.arange(n_trk))
    geo_ok = aff >= thr
    has_sim = np.isfinite(similarity)
    sim = np.where(has_sim, similarity, 0.0)
    # an appearance-only pair (geometry below its threshold) needs a recoverable track
    may_recover = np.ones_like(geo_ok) if recoverable is None else geo_ok | recoverable[None, :]

    # 1. geometry only (also the first stage of two_step)
    if config.association in ("giou", "two_step") or not has_sim.any():
        matches = _geometric_stage(config, aff)
        if config.association == "two_step" and has_sim.any():
            matches = _appearance_recovery(config, matches, det_boxes, trk_boxes, sim, has_sim, recoverable)
        return _flag_appearance_only(matches, aff, thr), aff

    # 2. appearance only: cost 1 − S, feasible when S ≥ emb_threshold (before the assignment);
    #    pairs without embeddings are judged by geometry
    if config.association == "emb":
        cost = np.where(has_sim, 1.0 - sim, 1.0 - aff)
        feasible = np.where(has_sim, (sim >= config.emb_threshold) & may_recover, geo_ok)
        return _flag_appearance_only(solve_gated(cost, feasible, config.matcher), aff, thr), aff

    # 3. weighted sum: C = w (1 − GIoU) + (1 − w)(1 − S); no embedding → C = 1 − GIoU. A pair is
    #    feasible when it passes the geometric gate, the appearance gate and the cost bound.
    w = config.wsum_weight
    geo_cost = 1.0 - aff
    cost = np.where(has_sim, w * geo_cost + (1.0 - w) * (1.0 - sim), geo_cost)
    limit = 1.0 - thr if config.wsum_cost_threshold is None else config.wsum_cost_threshold
    geo_gate = thr if config.wsum_geometry_gate is None else config.wsum_geometry_gate
    feasible = (cost <= limit) & np.where(has_sim, (aff >= geo_gate) & may_recover, geo_ok)
    if config.wsum_emb_gate is not None:
        feasible &= ~has_sim | (sim >= config.wsum_emb_gate)
    return _flag_appearance_only(solve_gated(cost, feasible, config.matcher), aff, thr), aff


def _ambiguity_stage(config, aff, similarity, det_boxes, trk_boxes, recoverable) -> Matches:
    """``appearance_when_ambiguous``: the geometric stage with appearance consulted only where a detection or a
    track has two or more feasible partners (:func:`reidmot.tracking.gallery.ambiguity_assignment`), then, for
    ``two_step``, the appearance round on the leftovers."""
    from reidmot.tracking.gallery import ambiguity_assignment

    n_det, n_trk = aff.shape
    sim = similarity(np.arange(n_det), np.arange(n_trk)) if callable(similarity) else similarity
    sim = None if sim is None else np.asarray(sim, dtype=np.float64)
    pairs, _ = ambiguity_assignment(aff, aff >= config.geometry_threshold, sim)
    free_d = np.ones(n_det, dtype=bool)
    free_t = np.ones(n_trk, dtype=bool)
    free_d[pairs[:, 0]] = False
    free_t[pairs[:, 1]] = False
    matches = Matches(pairs, np.flatnonzero(free_d), np.flatnonzero(free_t), np.zeros(len(pairs), dtype=np.int64))
    if config.association == "two_step" and sim is not None and np.isfinite(sim).any():
        has = np.isfinite(sim)
        matches = _appearance_recovery(config, matches, det_boxes, trk_boxes, np.where(has, sim, 0.0), has,
                                       recoverable)
    return _flag_appearance_only(matches, aff, config.geometry_threshold)


def _appearance_recovery(config, matches, det_boxes, trk_boxes, sim, has_sim, recoverable=None) -> Matches:
    """Second round of ``two_step``: among the leftovers (only ``recoverable`` tracks, if given),
    Hungarian on ``1 − S`` over the pairs with ``S ≥ emb_threshold`` (and within
    ``two_step_max_distance``), infeasible pairs excluded before the assignment."""
    ud, ut = matches.unmatched_dets, matches.unmatched_trks
    if recoverable is not None:
        ut = ut[recoverable[ut]]
    if len(ud) == 0 or len(ut) == 0:
        return matches
    s = sim[np.ix_(ud, ut)]
    ok = has_sim[np.ix_(ud, ut)] & (s >= config.emb_threshold)
    if config.two_step_max_distance is not None:
        d = det_boxes[ud][:, None, [0, 2]] - trk_boxes[ut][None, :, [0, 2]]
        ok &= np.hypot(d[..., 0], d[..., 1]) <= config.two_step_max_distance
    if not ok.any():
        return matches
    second = solve_gated(1.0 - s, ok, "hungarian")
    if len(second.pairs) == 0:
        return matches
    new_pairs = np.stack([ud[second.pairs[:, 0]], ut[second.pairs[:, 1]]], axis=1)
    pairs = np.concatenate([matches.pairs, new_pairs])
    stage = np.concatenate([matches.stage, np.ones(len(new_pairs), dtype=np.int64)])
    taken_trk = np.zeros(len(trk_boxes), dtype=bool)
    taken_trk[new_pairs[:, 1]] = True
    unmatched_trks = matches.unmatched_trks[~taken_trk[matches.unmatched_trks]]
    return Matches(pairs, ud[second.unmatched_dets], unmatched_trks, stage)
