"""Vectorized pairwise overlap measures for yaw-rotated 3D boxes.

All functions take ``boxes_a (n, 7)`` and ``boxes_b (m, 7)`` as ``[x, y, z, ry, l, w, h]`` in the
rectified camera frame (``(x, y, z)`` the bottom centre, y down) and return an ``(n, m)`` matrix.
The bird's-eye view is the camera ``x``–``z`` plane; heights are intervals ``[y - h, y]``.

No Python loop runs over pairs: the intersection of two rotated rectangles is computed by clipping
each edge of one rectangle against the other (Cyrus–Beck), and the convex hull needed by GIoU by
pruning reflex vertices of the angle-sorted corner set; both are batched over all ``n * m`` pairs.

Definitions (following AB3DMOT / Rezatofighi et al.):

* ``I = area(A ∩ B in BEV) * overlap of the height intervals``
* ``U = vol(A) + vol(B) - I``;  ``IoU3D = I / U``
* ``C = area(convex hull of A ∪ B in BEV) * extent of the union of the height intervals``
* ``GIoU3D = I / U - (C - U) / C``   (in ``(-1, 1]``)
"""

from __future__ import annotations

import numpy as np

from reidmot.geometry.boxes import _shoelace, as_boxes, bev_corners, box_volume

_EPS = 1e-9


def _cross(ax, ay, bx, by):
    return ax * by - ay * bx


def _fold(op, arr: np.ndarray, axis: int) -> np.ndarray:
    """Reduce a short axis with a binary ufunc by slicing (much faster than ``ufunc.reduce`` on tiny axes)."""
    arr = np.moveaxis(arr, axis, 0)
    out = arr[0]
    for i in range(1, arr.shape[0]):
        out = op(out, arr[i])
    return out


def polygon_intersection_area(poly_a: np.ndarray, poly_b: np.ndarray) -> np.ndarray:
    """Area of the intersection of convex CCW polygons, batched: ``(..., k, 2)`` each → ``(...)``.

    Uses Green's theorem: the boundary of ``A ∩ B`` consists of the parts of A's edges inside B
    and the parts of B's edges inside A. Each edge is clipped against the other polygon's
    half-planes (Cyrus–Beck). Edges lying on the other polygon's boundary are counted once (A's
    edges use closed half-planes, B's open ones), so identical or edge-sharing boxes are exact.
    """
    a = np.asarray(poly_a, dtype=np.float64)
    b = np.asarray(poly_b, dtype=np.float64)
    shape = np.broadcast_shapes(a.shape[:-2], b.shape[:-2])
    a = np.ascontiguousarray(np.broadcast_to(a, shape + a.shape[-2:])).reshape(-1, a.shape[-2], 2)
    b = np.ascontiguousarray(np.broadcast_to(b, shape + b.shape[-2:])).reshape(-1, b.shape[-2], 2)
    area = _clipped_edges_area(a, b, closed=True) + _clipped_edges_area(b, a, closed=False)
    return np.maximum(area, 0.0).reshape(shape)


def _clipped_edges_area(edges_of: np.ndarray, clip_by: np.ndarray, closed: bool) -> np.ndarray:
    """Sum over edges of ``edges_of`` (P, k, 2) of ``cross(p0, p1) / 2`` for the part inside ``clip_by``."""
    px, py = edges_of[..., 0], edges_of[..., 1]  # (P, k)
    dx = np.roll(px, -1, axis=1) - px
    dy = np.roll(py, -1, axis=1) - py
    qx, qy = clip_by[..., 0], clip_by[..., 1]  # (P, k2)
    ex = np.roll(qx, -1, axis=1) - qx
    ey = np.roll(qy, -1, axis=1) - qy
    # side of p0 w.r.t. clip edge j: cross(e_j, p0 - q_j) >= 0 is inside (left of a CCW edge);
    # along the edge p(t) = p0 + t d the side changes by t * cross(e_j, d).
    s0 = ex[:, None, :] * (py[:, :, None] - qy[:, None, :]) - ey[:, None, :] * (px[:, :, None] - qx[:, None, :])
    ds = ex[:, None, :] * dy[:, :, None] - ey[:, None, :] * dx[:, :, None]
    elen = np.abs(ex) + np.abs(ey)
    dlen = np.abs(dx) + np.abs(dy)
    tol = 1e-10 * (elen[:, None, :] * (dlen[:, :, None] + 1.0))
    parallel = np.abs(ds) <= tol
    out_par = parallel & ((s0 < -tol) if closed else (s0 <= tol))
    safe = np.where(parallel, 1.0, ds)
    t_cross = -s0 / safe
    t_lo = np.maximum(_fold(np.maximum, np.where(~parallel & (ds > 0), t_cross, 0.0), 2), 0.0)
    t_hi = np.minimum(_fold(np.minimum, np.where(~parallel & (ds < 0), t_cross, 1.0), 2), 1.0)
    valid = (~_fold(np.logical_or, out_par, 2)) & (t_hi > t_lo)
    # cross(p0 + lo d, p0 + hi d) = (hi - lo) * cross(p0, d)
    contrib = np.where(valid, (t_hi - t_lo) * (px * dy - py * dx), 0.0)
    return 0.5 * _fold(np.add, contrib, 1)


def convex_hull_area(points: np.ndarray) -> np.ndarray:
    """Area of the convex hull of point sets, batched: ``(..., k, 2)`` → ``(...)``.

    Points are sorted by angle about their centroid and the strictly reflex vertices of the resulting
    star-shaped polygon are pruned until none is left. A reflex vertex of a polygon that is star-shaped
    about an interior point is never a hull vertex, so all of them can go at once; duplicate and
    collinear points may stay, as they add nothing to the area. At most ``k - 3`` rounds are needed.
    """
    pts = np.asarray(points, dtype=np.float64)
    batch_shape = pts.shape[:-2]
    k = pts.shape[-2]
    p = pts.reshape(-1, k, 2)
    nb = p.shape[0]
    if nb == 0:
        return np.zeros(batch_shape)
    cx = p[..., 0].mean(axis=1, keepdims=True)
    cy = p[..., 1].mean(axis=1, keepdims=True)
    order = np.argsort(np.arctan2(p[..., 1] - cy, p[..., 0] - cx), axis=1)
    x = np.take_along_axis(p[..., 0], order, axis=1) - cx
    y = np.take_along_axis(p[..., 1], order, axis=1) - cy
    scale2 = (x * x + y * y).max(axis=1, keepdims=True) + 1e-300
    n = np.full(nb, k)
    idx = np.arange(k)[None, :]
    rows = np.arange(nb)[:, None]
    for _ in range(k):
        nn = n[:, None]
        ip = (idx - 1) % nn
        inx = (idx + 1) % nn
        xp, yp, xn, yn = x[rows, ip], y[rows, ip], x[rows, inx], y[rows, inx]
        turn = (x - xp) * (yn - y) - (y - yp) * (xn - x)
        reflex = (idx < nn) & (turn < -1e-12 * scale2)
        if not reflex.any():
            break
        keep = (idx < nn) & ~reflex
        order = np.argsort(~keep, axis=1, kind="stable")
        x = np.take_along_axis(x, order, axis=1)
        y = np.take_along_axis(y, order, axis=1)
        n = keep.sum(axis=1)
    nn = n[:, None]
    inx = (idx + 1) % nn
    contrib = np.where(idx < nn, x * y[rows, inx] - y * x[rows, inx], 0.0)
    return np.abs(0.5 * contrib.sum(axis=1)).reshape(batch_shape)


def _pairwise_bev(boxes_a: np.ndarray, boxes_b: np.ndarray):
    ca = bev_corners(boxes_a)  # (n, 4, 2)
    cb = bev_corners(boxes_b)
    n, m = ca.shape[0], cb.shape[0]
    pa = np.broadcast_to(ca[:, None], (n, m, 4, 2))
    pb = np.broadcast_to(cb[None, :], (n, m, 4, 2))
    return pa, pb


def _height_terms(a: np.ndarray, b: np.ndarray):
    top_a, bot_a = a[:, 1] - a[:, 6], a[:, 1]  # y down: top = y - h
    top_b, bot_b = b[:, 1] - b[:, 6], b[:, 1]
    lo = np.maximum(top_a[:, None], top_b[None, :])
    hi = np.minimum(bot_a[:, None], bot_b[None, :])
    overlap = np.maximum(hi - lo, 0.0)
    union_extent = np.maximum(bot_a[:, None], bot_b[None, :]) - np.minimum(top_a[:, None], top_b[None, :])
    return overlap, union_extent


def bev_iou(boxes_a, boxes_b) -> np.ndarray:
    """Pairwise IoU of the rotated bird's-eye-view footprints, ``(n, m)``."""
    a, b = as_boxes(boxes_a), as_boxes(boxes_b)
    if len(a) == 0 or len(b) == 0:
        return np.zeros((len(a), len(b)))
    pa, pb = _pairwise_bev(a, b)
    inter = polygon_intersection_area(pa, pb)
    area_a = (a[:, 4] * a[:, 5])[:, None]
    area_b = (b[:, 4] * b[:, 5])[None, :]
    return inter / np.maximum(area_a + area_b - inter, _EPS)


def _overlaps(boxes_a, boxes_b, generalized: bool) -> np.ndarray:
    a, b = as_boxes(boxes_a), as_boxes(boxes_b)
    if len(a) == 0 or len(b) == 0:
        return np.zeros((len(a), len(b)))
    pa, pb = _pairwise_bev(a, b)
    inter_bev = polygon_intersection_area(pa, pb)
    h_overlap, h_union = _height_terms(a, b)
    inter = inter_bev * h_overlap
    union = box_volume(a)[:, None] + box_volume(b)[None, :] - inter
    iou = inter / np.maximum(union, _EPS)
    if not generalized:
        return iou
    hull = convex_hull_area(np.concatenate([pa, pb], axis=2))
    enclose = hull * h_union
    return iou - (enclose - union) / np.maximum(enclose, _EPS)


def box3d_iou(boxes_a, boxes_b) -> np.ndarray:
    """Pairwise 3D IoU of yaw-rotated boxes, ``(n, m)`` in ``[0, 1]``."""
    return _overlaps(boxes_a, boxes_b, generalized=False)


def box3d_giou(boxes_a, boxes_b) -> np.ndarray:
    """Pairwise 3D generalized IoU (AB3DMOT's ``giou_3d``), ``(n, m)`` in ``(-1, 1]``."""
    return _overlaps(boxes_a, boxes_b, generalized=True)


def center_distance(boxes_a, boxes_b) -> np.ndarray:
    """Pairwise Euclidean distance between box centres (bottom centre lifted by h/2), metres."""
    a, b = as_boxes(boxes_a), as_boxes(boxes_b)
    ca = a[:, :3].copy()
    ca[:, 1] -= a[:, 6] / 2
    cb = b[:, :3].copy()
    cb[:, 1] -= b[:, 6] / 2
    return np.linalg.norm(ca[:, None, :] - cb[None, :, :], axis=-1)


__all__ = [
    "box3d_giou",
    "box3d_iou",
    "bev_iou",
    "center_distance",
    "convex_hull_area",
    "polygon_intersection_area",
    "_shoelace",
]
