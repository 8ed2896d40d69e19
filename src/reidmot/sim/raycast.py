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


def mm3(a: np.ndarray, M: np.ndarray) -> np.ndarray:
    """``a @ M`` for ``a (..., 3)`` and ``M (3, k)`` by column arithmetic (BLAS is slow for such thin products)."""
    a0, a1, a2 = a[..., 0], a[..., 1], a[..., 2]
    return np.stack([a0 * M[0, j] + a1 * M[1, j] + a2 * M[2, j] for j in range(M.shape[1])], axis=-1)


def dot3(a: np.ndarray, v) -> np.ndarray:
    """``a @ v`` for ``a (..., 3)`` and a 3-vector ``v``."""
    return a[..., 0] * v[0] + a[..., 1] * v[1] + a[..., 2] * v[2]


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
    d_l = mm3(d, axes_inv.T)
    a = dot3(d_l * d_l, (1.0, 1.0, 1.0))
    b = dot3(d_l, o_l)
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
    bard = dot3(d, ba)
    baoa = ba @ oa
    rdoa = dot3(d, oa)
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
            bb = dot3(d[sel], oc)
            cc = oc @ oc - r * r
            hh = bb * bb - cc
            tc = -bb - np.sqrt(np.where(hh > 0, hh, 0.0))
            good = (hh > 0) & (tc > EPS)
            idx = np.flatnonzero(sel)
            t[idx[good]] = tc[good]
    hit = np.isfinite(t)
    p = o[None, :] + np.where(hit, t, 0.0)[:, None] * d
    s = np.clip(dot3(p - pa, ba) / max(baba, 1e-12), 0.0, 1.0)
    return t, s


def capsule_pair_t(o, d, pa, pb, r):
    """Ray ``i`` against capsule ``i`` for paired arrays (``d, pa, pb (N, 3)``, ``r (N,)``): ``t (N,)``.

    The first entry into a capsule is the first entry into its cylinder body (within the segment)
    or into one of its two end spheres, whichever comes first.
    """
    ba = pb - pa
    oa = o[None, :] - pa
    ob = o[None, :] - pb
    baba = dot3(ba, ba.T)
    baoa = dot3(ba, oa.T)
    oaoa = dot3(oa, oa.T)
    obob = dot3(ob, ob.T)
    bard = dot3(d, ba.T)
    rdoa = dot3(d, oa.T)
    rdob = dot3(d, ob.T)
    r2 = r * r
    a = baba - bard * bard
    b = baba * rdoa - baoa * bard
    c = baba * oaoa - baoa * baoa - r2 * baba
    h = b * b - a * c
    with np.errstate(divide="ignore", invalid="ignore"):
        tb = (-b - np.sqrt(np.maximum(h, 0.0))) / a
    y = baoa + tb * bard
    t = np.where((h >= 0) & (y > 0) & (y < baba) & (tb > EPS) & (a > 1e-12), tb, INF)
    for bb, cc in ((rdoa, oaoa - r2), (rdob, obob - r2)):
        hh = bb * bb - cc
        ts = -bb - np.sqrt(np.maximum(hh, 0.0))
        t = np.where((hh > 0) & (ts > EPS) & (ts < t), ts, t)
    return t


def ellipsoid_pair_t(o, d, centres, axes_inv):
    """Ray ``i`` against ellipsoid ``i`` (``centres (N, 3)``, ``axes_inv (N, 3, 3)``): ``t (N,)``."""
    rel = o[None, :] - centres
    o_l = axes_inv[:, :, 0] * rel[:, 0:1] + axes_inv[:, :, 1] * rel[:, 1:2] + axes_inv[:, :, 2] * rel[:, 2:3]
    d_l = axes_inv[:, :, 0] * d[:, 0:1] + axes_inv[:, :, 1] * d[:, 1:2] + axes_inv[:, :, 2] * d[:, 2:3]
    a = dot3(d_l, d_l.T)
    b = dot3(d_l, o_l.T)
    c = dot3(o_l, o_l.T) - 1.0
    disc = b * b - a * c
    t = (-b - np.sqrt(np.maximum(disc, 0.0))) / a
    return np.where((disc > 0) & (t > EPS), t, INF)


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
    d_l = mm3(d, R)  # == (R.T @ d.T).T
    lo = [None, None, None]
    hi = [None, None, None]
    with np.errstate(divide="ignore", invalid="ignore"):
        for k in range(3):
            dk = d_l[:, k]
            inv = 1.0 / np.where(np.abs(dk) < 1e-12, 1e-12, dk)
            a = (-half[k] - o_l[k]) * inv
            b = (half[k] - o_l[k]) * inv
            lo[k] = np.minimum(a, b)
            hi[k] = np.maximum(a, b)
    tmin = np.maximum(np.maximum(lo[0], lo[1]), lo[2])
    tmax = np.minimum(np.minimum(hi[0], hi[1]), hi[2])
    ok = (tmax >= tmin) & (tmin > EPS)
    t = np.where(ok, tmin, INF)
    axis = np.where(tmin == lo[0], 0, np.where(tmin == lo[1], 1, 2))
    local = o_l[None, :] + np.where(ok, tmin, 0.0)[:, None] * d_l
    return t, local, axis


def box_normals(local, axis, ry):
    """World normals of box hits from :func:`ray_box` outputs."""
    n_l = np.zeros_like(local)
    rows = np.arange(local.shape[0])
    n_l[rows, axis] = np.sign(local[rows, axis])
    return mm3(n_l, yaw_matrix(ry).T)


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
