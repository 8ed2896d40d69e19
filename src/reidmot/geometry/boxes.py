"""3D boxes in the KITTI rectified camera frame.

A box is ``[x, y, z, ry, l, w, h]``: ``(x, y, z)`` the bottom centre in metres (camera frame: x right,
y down, z forward), ``ry`` the rotation about the camera y axis in radians (0 = heading along +x),
``l`` the length along the heading, ``w`` the width and ``h`` the height (all metres).
KITTI label/detection files store the same box as ``h, w, l, x, y, z, ry``.
"""

from __future__ import annotations

import numpy as np

BOX_FIELDS = ("x", "y", "z", "ry", "l", "w", "h")


def as_boxes(boxes) -> np.ndarray:
    """Return ``boxes`` as a float64 ``(n, 7)`` array (a single box becomes ``(1, 7)``)."""
    arr = np.asarray(boxes, dtype=np.float64)
    if arr.ndim == 1:
        arr = arr[None, :]
    if arr.ndim != 2 or arr.shape[1] != 7:
        raise ValueError(f"boxes must have shape (n, 7) [x, y, z, ry, l, w, h], got {arr.shape}")
    return arr


def wrap_angle(angle):
    """Wrap angles (radians) to ``[-pi, pi)``."""
    return (np.asarray(angle) + np.pi) % (2.0 * np.pi) - np.pi


def boxes_from_kitti_hwlxyzr(hwlxyzr) -> np.ndarray:
    """Convert KITTI's ``h, w, l, x, y, z, ry`` column order to ``[x, y, z, ry, l, w, h]``."""
    a = np.asarray(hwlxyzr, dtype=np.float64).reshape(-1, 7)
    return a[:, [3, 4, 5, 6, 2, 1, 0]].copy()


def boxes_to_kitti_hwlxyzr(boxes) -> np.ndarray:
    """Convert ``[x, y, z, ry, l, w, h]`` to KITTI's ``h, w, l, x, y, z, ry`` column order."""
    b = as_boxes(boxes)
    return b[:, [6, 5, 4, 0, 1, 2, 3]].copy()


def box_volume(boxes) -> np.ndarray:
    """Volumes ``l * w * h`` in cubic metres, shape ``(n,)``."""
    b = as_boxes(boxes)
    return b[:, 4] * b[:, 5] * b[:, 6]


def bev_corners(boxes) -> np.ndarray:
    """Bird's-eye-view footprints in the camera x–z plane, ``(n, 4, 2)`` as ``(x, z)``.

    Corners are ordered counter-clockwise in the ``(x, z)`` plane (positive shoelace area).
    The heading direction ``(cos ry, -sin ry)`` follows KITTI: a rotation ``ry`` about the
    downward y axis turns +x towards -z.
    """
    b = as_boxes(boxes)
    c, s = np.cos(b[:, 3]), np.sin(b[:, 3])
    hl, hw = b[:, 4] / 2.0, b[:, 5] / 2.0
    # local (forward, lateral) offsets, CCW in the (x, z) plane
    fwd = np.stack([hl, -hl, -hl, hl], axis=1)
    lat = np.stack([hw, hw, -hw, -hw], axis=1)
    # camera frame: x = x0 + c*fwd + s*lat ; z = z0 - s*fwd + c*lat   (R_y(ry) applied to (fwd, 0, lat))
    x = b[:, 0:1] + c[:, None] * fwd + s[:, None] * lat
    z = b[:, 2:3] - s[:, None] * fwd + c[:, None] * lat
    pts = np.stack([x, z], axis=2)
    # make orientation CCW in (x, z)
    area = _shoelace(pts)
    flip = area < 0
    if np.any(flip):
        pts[flip] = pts[flip][:, ::-1]
    return pts


def _shoelace(poly: np.ndarray) -> np.ndarray:
    """Signed area of polygons ``(..., k, 2)``."""
    x, y = poly[..., 0], poly[..., 1]
    return 0.5 * np.sum(x * np.roll(y, -1, axis=-1) - np.roll(x, -1, axis=-1) * y, axis=-1)


def box_corners(boxes) -> np.ndarray:
    """The 8 corners of each box in the camera frame, ``(n, 8, 3)``.

    Corners 0–3 are the bottom face (at ``y``), 4–7 the top face (at ``y - h``: y points down),
    each face in the same order as :func:`bev_corners`.
    """
    b = as_boxes(boxes)
    bev = bev_corners(b)
    n = b.shape[0]
    out = np.empty((n, 8, 3))
    out[:, :4, 0] = bev[..., 0]
    out[:, :4, 2] = bev[..., 1]
    out[:, 4:, 0] = bev[..., 0]
    out[:, 4:, 2] = bev[..., 1]
    out[:, :4, 1] = b[:, 1:2]
    out[:, 4:, 1] = (b[:, 1] - b[:, 6])[:, None]
    return out


def points_in_boxes(points, boxes) -> np.ndarray:
    """Boolean ``(n_points, n_boxes)``: which camera-frame points lie inside which boxes."""
    p = np.asarray(points, dtype=np.float64).reshape(-1, 3)
    b = as_boxes(boxes)
    dx = p[:, None, 0] - b[None, :, 0]
    dz = p[:, None, 2] - b[None, :, 2]
    c, s = np.cos(b[:, 3]), np.sin(b[:, 3])
    fwd = c * dx - s * dz
    lat = s * dx + c * dz
    dy = b[None, :, 1] - p[:, None, 1]  # height above the bottom (y down)
    return (
        (np.abs(fwd) <= b[:, 4] / 2)
        & (np.abs(lat) <= b[:, 5] / 2)
        & (dy >= 0)
        & (dy <= b[:, 6])
    )
