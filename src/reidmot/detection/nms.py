"""Rotated bird's-eye-view IoU and NMS for LiDAR boxes ``[x, y, z, dx, dy, dz, heading]``.

The footprint of a box is the rectangle of size ``dx × dy`` centred at ``(x, y)`` and rotated by
``heading`` about +z (LiDAR frame, metres). Intersections are computed exactly with the batched
convex-polygon clipping of :mod:`reidmot.geometry.iou` on the CPU (float64); NMS only evaluates
pairs whose circumscribed circles overlap, so it stays fast for thousands of spread-out boxes.
Semantics follow OpenPCDet's ``nms_gpu``: a box is suppressed when its IoU with a kept,
higher-scoring box is strictly greater than the threshold.

Two overlap measures (``overlap``): ``"exact"`` (float64, exact on touching and collinear edges) and
``"openpcdet"``, OpenPCDet's own float32 routine, which counts corners up to 1 cm outside a box as
inside (:mod:`reidmot.detection._openpcdet_iou`): its IoU is never lower than the exact one, so pairs
near a small threshold are suppressed there and kept by the exact measure.
"""

from __future__ import annotations

import sys

import numpy as np

from reidmot.geometry.iou import polygon_intersection_area


def _np(x) -> np.ndarray:
    torch = sys.modules.get("torch")  # a tensor means torch is loaded; never import it here (the ONNX path)
    if torch is not None and isinstance(x, torch.Tensor):
        return x.detach().cpu().double().numpy()
    return np.asarray(x, dtype=np.float64)


def bev_corners_lidar(boxes) -> np.ndarray:
    """Counter-clockwise BEV corners ``(n, 4, 2)`` (x, y) of LiDAR boxes ``(n, 7)``."""
    b = _np(boxes).reshape(-1, 7)
    c, s = np.cos(b[:, 6]), np.sin(b[:, 6])
    hx, hy = b[:, 3] / 2, b[:, 4] / 2
    lx = np.stack([hx, -hx, -hx, hx], axis=1)
    ly = np.stack([hy, hy, -hy, -hy], axis=1)
    x = b[:, 0:1] + c[:, None] * lx - s[:, None] * ly
    y = b[:, 1:2] + s[:, None] * lx + c[:, None] * ly
    return np.stack([x, y], axis=2)


def _pair_iou(ca, cb, area_a, area_b) -> np.ndarray:
    inter = polygon_intersection_area(ca, cb)
    return inter / np.maximum(area_a + area_b - inter, 1e-8)


#: the overlap measures of :func:`nms_rotated_bev` and :func:`rotated_bev_iou`
NMS_OVERLAPS = ("exact", "openpcdet")
#: a corner this far outside a box (metres) still counts as inside for OpenPCDet's overlap
OPENPCDET_MARGIN = 0.01


def _check_overlap(overlap: str) -> None:
    if overlap not in NMS_OVERLAPS:
        raise ValueError(f"nms overlap must be one of {NMS_OVERLAPS}, got {overlap!r}")


def _openpcdet_kernels():
    try:
        from reidmot.detection import _openpcdet_iou
    except ImportError as err:
        raise ImportError(f"nms_overlap='openpcdet' needs numba ({err}); use nms_overlap='exact'") from err
    return _openpcdet_iou


def rotated_bev_iou(boxes_a, boxes_b, overlap: str = "exact") -> np.ndarray:
    """Dense pairwise rotated BEV IoU ``(n, m)`` of LiDAR boxes (use for small n·m).

    ``overlap="openpcdet"`` gives OpenPCDet's float32 IoU (returned as float64)."""
    _check_overlap(overlap)
    a, b = _np(boxes_a).reshape(-1, 7), _np(boxes_b).reshape(-1, 7)
    if len(a) == 0 or len(b) == 0:
        return np.zeros((len(a), len(b)))
    if overlap == "openpcdet":
        k = _openpcdet_kernels()
        return k.iou_bev_matrix(np.ascontiguousarray(a, dtype=np.float32),
                                np.ascontiguousarray(b, dtype=np.float32)).astype(np.float64)
    ca, cb = bev_corners_lidar(a), bev_corners_lidar(b)
    n, m = len(a), len(b)
    pa = np.broadcast_to(ca[:, None], (n, m, 4, 2))
    pb = np.broadcast_to(cb[None, :], (n, m, 4, 2))
    return _pair_iou(pa, pb, (a[:, 3] * a[:, 4])[:, None], (b[:, 3] * b[:, 4])[None, :])


def nms_rotated_bev(
    boxes, scores, iou_thresh: float, pre_max: int | None = None, post_max: int | None = None,
    overlap: str = "exact",
):
    """Greedy rotated BEV NMS.

    Args:
        boxes: ``(n, 7)`` LiDAR boxes (tensor or array).
        scores: ``(n,)`` scores; boxes are visited in decreasing score order.
        iou_thresh: suppress a box whose BEV IoU with a kept box is ``> iou_thresh``.
        pre_max: keep only the ``pre_max`` best boxes before NMS.
        post_max: return at most ``post_max`` boxes.
        overlap: ``"exact"`` or ``"openpcdet"`` (OpenPCDet's float32 overlap with its 1 cm corner
            margin; the boxes are then taken as float32, as OpenPCDet's CUDA/CPU routine does).

    Returns:
        ``np.ndarray`` of indices into ``boxes``, best score first.
    """
    _check_overlap(overlap)
    b = _np(boxes).reshape(-1, 7)
    s = _np(scores).reshape(-1)
    if len(b) != len(s):
        raise ValueError(f"{len(b)} boxes but {len(s)} scores")
    if len(b) == 0:
        return np.zeros(0, dtype=np.int64)
    order = np.argsort(-s, kind="stable")
    if pre_max is not None:
        order = order[:pre_max]
    bb = b[order]
    k = len(bb)
    radius = 0.5 * np.hypot(bb[:, 3], bb[:, 4])
    pair_iou = None
    if overlap == "openpcdet":  # the 1 cm margin reaches √2 cm beyond a box's circumscribed circle
        radius = radius + 1.5 * OPENPCDET_MARGIN
        bb32 = np.ascontiguousarray(bb, dtype=np.float32)
        pair_iou = _openpcdet_kernels().iou_bev_pairs
    corners = bev_corners_lidar(bb)
    area = bb[:, 3] * bb[:, 4]
    alive = np.ones(k, dtype=bool)
    keep = []
    # greedy: take the best alive box, suppress the alive boxes overlapping it; the IoU is only
    # evaluated for alive boxes whose circumscribed circle meets the kept box's
    for i in range(k):
        if not alive[i]:
            continue
        keep.append(i)
        alive[i] = False
        if post_max is not None and len(keep) >= post_max:
            break
        rest = np.flatnonzero(alive[i + 1 :]) + i + 1
        if len(rest) == 0:
            break
        d = np.hypot(bb[rest, 0] - bb[i, 0], bb[rest, 1] - bb[i, 1])
        cand = rest[d < radius[i] + radius[rest]]
        if len(cand) == 0:
            continue
        if pair_iou is not None:
            iou = pair_iou(bb32[i], bb32[cand])
        else:
            iou = _pair_iou(np.broadcast_to(corners[i], (len(cand), 4, 2)), corners[cand], area[i], area[cand])
        alive[cand[iou > iou_thresh]] = False
    return order[np.array(keep, dtype=np.int64)]
