"""Vectorized ray/primitive intersections (NumPy) shared by the camera renderer and the LiDAR.

Every function takes one ray origin ``o (3,)`` and unit directions ``d (n, 3)`` (all in the same
frame, metres) and returns ``t (n,)``: the distance to the nearest hit in front of the origin, or
``inf`` where the ray misses. Some also return surface normals and local coordinates for shading.

Frames here follow the simulator's *world* frame = the first frame's rectified camera frame:
x right, y down, z forward; the ground is the plane ``y = ground_y``.
"""

from __future__ import annotations

import numpy as np

EPS = 1e-6
INF = np.inf


def ray_plane_y(o, d, y):
    """Rays against the horizontal plane ``Y = y`` (hit only from above when ``y > o_y``)."""
    dy = d[:, 1]
    with np.errstate(divide="ignore", invalid="ignore"):
        t = (y - o[1]) / dy
    return np.where((t > EPS) & np.isfinite(t), t, INF)


def ray_ellipsoid(o, d, center, axes_inv):
    """Rays against an ellipsoid ``|A (p - c)| = 1`` with ``A = axes_inv`` (inverse of the semi-axis matrix).

    Returns ``(t, q)``: distances and hit points in the ellipsoid's unit-sphere coordinates ``q = A (p - c)``.
    The world normal at a hit is ``A^T q`` (normalise it).
    """
    o_l = axes_inv @ (o - center)
    d_l = d @ axes_inv.T
    a = np.einsum("ij,ij->i", d_l, d_l)
    b = d_l @ o_l
    c = o_l @ o_l - 1.0
    disc = b * b - a * c
    ok = disc > 0
    sq = np.sqrt(np.where(ok, disc, 0.0))
    t = (-b - sq) / a
    ok &= t > EPS
    t = np.where(ok, t, INF)
    q = o_l[None, :] + np.where(ok, t, 0.0)[:, None] * d_l
    return t, q


def ray_capsule(o, d, pa, pb, r):
    """Rays against a capsule (segment ``pa``–``pb`` with radius ``r``).

    Returns ``(t, s)``: distances and the hit's parameter along the axis (0 at ``pa``, 1 at ``pb``).
    """
    ba = pb - pa
    oa = o - pa
    baba = ba @ ba
    bard = d @ ba
    baoa = ba @ oa
    rdoa = d @ oa
    oaoa = oa @ oa
    a = baba - bard * bard
    b = baba * rdoa - baoa * bard
    c = baba * oaoa - baoa * baoa - r * r * baba
    h = b * b - a * c
    t = np.full(d.shape[0], INF)
    ok = h >= 0
    with np.errstate(divide="ignore", invalid="ignore"):
        tb = (-b - np.sqrt(np.where(ok, h, 0.0))) / a
    y = baoa + tb * bard
    body = ok & (y > 0) & (y < baba) & (tb > EPS) & (np.abs(a) > 1e-12)
    t[body] = tb[body]
    # caps: the sphere at pa (y <= 0) or at pb (y >= baba)
    rest = ok & ~body
    if np.any(rest):
        use_a = y <= 0
        for cen, sel in ((pa, rest & use_a), (pb, rest & ~use_a)):
            if not np.any(sel):
                continue
            oc = o - cen
            bb = d[sel] @ oc
            cc = oc @ oc - r * r
            hh = bb * bb - cc
            tc = -bb - np.sqrt(np.where(hh > 0, hh, 0.0))
            good = (hh > 0) & (tc > EPS)
            idx = np.flatnonzero(sel)
            t[idx[good]] = tc[good]
    hit = np.isfinite(t)
    p = o[None, :] + np.where(hit, t, 0.0)[:, None] * d
    s = np.clip(((p - pa) @ ba) / max(baba, 1e-12), 0.0, 1.0)
    return t, s


def capsule_normals(p, pa, pb, s):
    """Outward unit normals at capsule surface points ``p`` with axis parameters ``s``."""
    n = p - (pa[None, :] + s[:, None] * (pb - pa)[None, :])
    return n / np.maximum(np.linalg.norm(n, axis=1, keepdims=True), 1e-9)


def yaw_matrix(ry: float) -> np.ndarray:
    """Rotation about the (downward) y axis by ``ry``: local +x maps to ``(cos ry, 0, -sin ry)``."""
    c, s = np.cos(ry), np.sin(ry)
    return np.array([[c, 0.0, s], [0.0, 1.0, 0.0], [-s, 0.0, c]])


def ray_box(o, d, center, ry, half):
    """Rays against a yaw-rotated box (centre, yaw about y, half extents along local x, y, z).

    Returns ``(t, local_hit (n, 3), face_axis (n,))``: the hit point in box coordinates and the
    index of the face's axis (0: ±x, 1: ±y, 2: ±z); the face sign is the sign of the local hit.
    """
    R = yaw_matrix(ry)
    o_l = R.T @ (o - center)
    d_l = d @ R  # == (R.T @ d.T).T
    safe = np.where(np.abs(d_l) < 1e-12, 1e-12, d_l)
    t1 = (-half[None, :] - o_l[None, :]) / safe
    t2 = (half[None, :] - o_l[None, :]) / safe
    tlo = np.minimum(t1, t2)
    thi = np.maximum(t1, t2)
    tmin = tlo.max(axis=1)
    tmax = thi.min(axis=1)
    axis = tlo.argmax(axis=1)
    ok = (tmax >= tmin) & (tmin > EPS)
    t = np.where(ok, tmin, INF)
    local = o_l[None, :] + np.where(ok, tmin, 0.0)[:, None] * d_l
    return t, local, axis


def box_normals(local, axis, ry):
    """World normals of box hits from :func:`ray_box` outputs."""
    n_l = np.zeros_like(local)
    rows = np.arange(local.shape[0])
    n_l[rows, axis] = np.sign(local[rows, axis])
    return n_l @ yaw_matrix(ry).T


def ray_vcylinder(o, d, cx, cz, r, y_top, y_bot):
    """Rays against a vertical cylinder (axis parallel to y) between ``y_top < y_bot`` (y down), with a top cap.

    Returns ``(t, on_side)``.
    """
    ox, oz = o[0] - cx, o[2] - cz
    dx, dz = d[:, 0], d[:, 2]
    a = dx * dx + dz * dz
    b = ox * dx + oz * dz
    c = ox * ox + oz * oz - r * r
    disc = b * b - a * c
    ok = (disc > 0) & (a > 1e-12)
    with np.errstate(divide="ignore", invalid="ignore"):
        ts = (-b - np.sqrt(np.where(ok, disc, 0.0))) / a
    ys = o[1] + ts * d[:, 1]
    side = ok & (ts > EPS) & (ys >= y_top) & (ys <= y_bot)
    t = np.where(side, ts, INF)
    with np.errstate(divide="ignore", invalid="ignore"):
        tc = (y_top - o[1]) / d[:, 1]
    px = ox + tc * dx
    pz = oz + tc * dz
    cap = np.isfinite(tc) & (tc > EPS) & (px * px + pz * pz <= r * r)
    t = np.where(cap & (tc < t), tc, t)
    return t, side & (t == ts)
