"""Projection of 3D camera-frame boxes to clipped 2D image boxes.

Boxes are ``[x, y, z, ry, l, w, h]`` in the rectified camera frame (bottom centre, y down).
A box that straddles the camera plane is cut at a near plane (``z = near`` metres): its 2D box is
the hull of the projections of its visible corners and of the points where its edges cross the
near plane. A box wholly behind the near plane, or whose 2D box falls outside the image, is
flagged invalid.
"""

from __future__ import annotations

import numpy as np

from reidmot.geometry.boxes import as_boxes, box_corners
from reidmot.geometry.frames import project_points

# the 12 edges of a box in box_corners' ordering (bottom 0-3, top 4-7)
_EDGES = np.array(
    [[0, 1], [1, 2], [2, 3], [3, 0], [4, 5], [5, 6], [6, 7], [7, 4], [0, 4], [1, 5], [2, 6], [3, 7]]
)


def project_boxes_to_image(
    boxes, P, image_size: tuple[int, int] | None = None, near: float = 0.1
) -> tuple[np.ndarray, np.ndarray]:
    """Project 3D boxes through ``P (3, 4)`` to 2D boxes ``[x1, y1, x2, y2]`` in pixels.

    Args:
        boxes: ``(n, 7)`` camera-frame boxes.
        P: the camera projection matrix (``Calibration.P2``).
        image_size: ``(width, height)`` in pixels; when given, boxes are clipped to the image.
        near: near-plane depth in metres.

    Returns:
        ``(boxes2d (n, 4), valid (n,))``; invalid rows are NaN.
    """
    b = as_boxes(boxes)
    n = b.shape[0]
    if n == 0:
        return np.zeros((0, 4)), np.zeros(0, dtype=bool)
    corners = box_corners(b)  # (n, 8, 3)
    in_front = corners[..., 2] >= near
    a = corners[:, _EDGES[:, 0]]  # (n, 12, 3)
    c = corners[:, _EDGES[:, 1]]
    fa, fc = in_front[:, _EDGES[:, 0]], in_front[:, _EDGES[:, 1]]
    crosses = fa != fc
    dz = c[..., 2] - a[..., 2]
    with np.errstate(divide="ignore", invalid="ignore"):
        t = np.where(crosses, (near - a[..., 2]) / np.where(crosses, dz, 1.0), 0.0)
    cut = a + t[..., None] * (c - a)
    cand = np.concatenate([corners, cut], axis=1)  # (n, 20, 3)
    mask = np.concatenate([in_front, crosses], axis=1)
    uv, _ = project_points(cand.reshape(-1, 3), P)
    uv = uv.reshape(n, -1, 2)
    big = np.inf
    u = np.where(mask, uv[..., 0], np.nan)
    v = np.where(mask, uv[..., 1], np.nan)
    any_visible = mask.any(axis=1)
    with np.errstate(invalid="ignore"):
        x1 = np.where(any_visible, np.nanmin(np.where(mask, u, big), axis=1), np.nan)
        x2 = np.where(any_visible, np.nanmax(np.where(mask, u, -big), axis=1), np.nan)
        y1 = np.where(any_visible, np.nanmin(np.where(mask, v, big), axis=1), np.nan)
        y2 = np.where(any_visible, np.nanmax(np.where(mask, v, -big), axis=1), np.nan)
    out = np.stack([x1, y1, x2, y2], axis=1)
    valid = any_visible.copy()
    if image_size is not None:
        w, h = image_size
        out[:, [0, 2]] = np.clip(out[:, [0, 2]], 0, w - 1)
        out[:, [1, 3]] = np.clip(out[:, [1, 3]], 0, h - 1)
        valid &= (out[:, 2] > out[:, 0]) & (out[:, 3] > out[:, 1])
    out[~valid] = np.nan
    return out, valid
