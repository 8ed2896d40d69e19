"""Comparisons for floating-point code run on two backends (or two library versions): outputs agree to a
tolerance, and collections whose order ties make arbitrary are compared as sets.

Two detections whose scores differ by 1e-8 may come out in either order from torch and onnxruntime; a test that
compares the two lists row by row then fails although the detections are the same. These helpers match the rows
one to one first (Hungarian assignment on the largest absolute difference), then check every matched pair.
"""

from __future__ import annotations

import numpy as np
from scipy.optimize import linear_sum_assignment


def wrapped_angle_difference(a, b) -> np.ndarray:
    """``|a - b|`` for angles in radians, taken on the circle (π and -π are the same yaw)."""
    d = np.mod(np.asarray(a, float) - np.asarray(b, float) + np.pi, 2 * np.pi) - np.pi
    return np.abs(d)


def match_rows(got, want, angle_columns=(), what="row") -> np.ndarray:
    """Pair the rows of ``got`` with those of ``want`` ``(n, k)`` one to one so that the largest absolute
    difference of a pair is small; returns, for each row of ``want``, the index of its row in ``got``.

    Columns in ``angle_columns`` are compared on the circle. Raises ``AssertionError`` when the counts differ.
    """
    got, want = np.asarray(got, float), np.asarray(want, float)
    if got.shape != want.shape:
        raise AssertionError(f"{what}s: shapes differ, got {got.shape}, want {want.shape}")
    if len(want) == 0:
        return np.zeros(0, int)
    diff = np.abs(want[:, None, :] - got[None, :, :])
    for c in angle_columns:
        diff[:, :, c] = wrapped_angle_difference(want[:, None, c], got[None, :, c])
    cost = diff.max(axis=2)
    rows, cols = linear_sum_assignment(cost)
    order = np.empty(len(want), int)
    order[rows] = cols
    return order


def assert_same_rows(got, want, atol, angle_columns=(), what="row") -> float:
    """``got`` and ``want`` hold the same rows up to ``atol`` (absolute, per value), in any order; returns the
    largest difference of a matched pair."""
    got, want = np.asarray(got, float), np.asarray(want, float)
    order = match_rows(got, want, angle_columns, what)
    if len(want) == 0:
        return 0.0
    paired = got[order]
    diff = np.abs(paired - want)
    for c in angle_columns:
        diff[:, c] = wrapped_angle_difference(paired[:, c], want[:, c])
    worst = diff.max(axis=1)
    bad = np.flatnonzero(worst > atol)
    if len(bad):
        i = int(bad[0])
        raise AssertionError(f"{len(bad)} of {len(want)} {what}s have no match within {atol}: "
                             f"want {want[i].tolist()}, nearest {paired[i].tolist()} (|diff| {worst[i]:.3g})")
    return float(worst.max())


def assert_same_detections(got, want, atol: float, pixel_atol: float | None = None) -> float:
    """Two ``Detections3D`` hold the same detections as a set: equal labels, boxes ``[x, y, z, ry, l, w, h]``
    (ry on the circle) and scores within ``atol``, image boxes within ``pixel_atol`` (pixels; default
    ``1000 * atol``), in any order. Returns the largest matched difference of boxes and scores."""
    assert len(got) == len(want), f"{len(got)} detections, want {len(want)}"
    labels = sorted(set(np.asarray(want.labels).tolist()) | set(np.asarray(got.labels).tolist()))
    worst = 0.0
    pixel_atol = 1000 * atol if pixel_atol is None else pixel_atol
    for label in labels:
        g = np.flatnonzero(np.asarray(got.labels) == label)
        w = np.flatnonzero(np.asarray(want.labels) == label)
        assert len(g) == len(w), f"{label}: {len(g)} detections, want {len(w)}"
        g_rows = np.column_stack([got.boxes[g], got.scores[g]])
        w_rows = np.column_stack([want.boxes[w], want.scores[w]])
        order = match_rows(g_rows, w_rows, angle_columns=(3,), what=f"{label} detection")
        worst = max(worst, assert_same_rows(g_rows, w_rows, atol, angle_columns=(3,), what=f"{label} detection"))
        if want.boxes2d is not None or got.boxes2d is not None:
            assert want.boxes2d is not None and got.boxes2d is not None, "only one side has image boxes"
            np.testing.assert_allclose(got.boxes2d[g][order], want.boxes2d[w], atol=pixel_atol,
                                       err_msg=f"{label} image boxes")
    return worst


def assert_same_tracking_results(got_dir, want_dir, atol: float = 2e-6) -> int:
    """Two folders of KITTI tracking result files (``<seq>.txt``) hold the same tracks: the same files, the same
    ``(frame, track id, type)`` rows in each, and every number of a row within ``atol`` (the writer rounds to
    6 decimals, so two engines whose values differ by 1e-13 may differ in the last written digit). Returns the
    number of rows compared."""
    from pathlib import Path

    from reidmot.data.results import read_tracking_results

    got_dir, want_dir = Path(got_dir), Path(want_dir)
    names = sorted(p.name for p in want_dir.glob("*.txt"))
    assert names == sorted(p.name for p in got_dir.glob("*.txt")), "different result files"
    total = 0
    for name in names:
        got = {(r.frame, r.track_id, r.label): r for r in read_tracking_results(got_dir / name)}
        want = {(r.frame, r.track_id, r.label): r for r in read_tracking_results(want_dir / name)}
        assert got.keys() == want.keys(), f"{name}: rows {sorted(got.keys() ^ want.keys())[:3]} on one side only"
        for key, w in want.items():
            g = got[key]
            a = np.r_[g.alpha, g.box2d, g.box, g.score]
            b = np.r_[w.alpha, w.box2d, w.box, w.score]
            diff = np.abs(a - b)
            diff[[0, 8]] = wrapped_angle_difference(a[[0, 8]], b[[0, 8]])  # alpha and ry
            assert diff.max() <= atol, f"{name} frame {key[0]} track {key[1]}: {a.tolist()} vs {b.tolist()}"
        total += len(want)
    return total
