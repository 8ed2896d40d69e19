"""Compiled (numba) pairwise overlaps of yaw-rotated boxes: the fast engine of :mod:`reidmot.geometry.iou`.

Imported lazily by :mod:`reidmot.geometry.iou` on the first overlap call (importing numba costs a few
hundred ms, which the CLI and the demo should not pay for nothing); the NumPy engine there stays the
reference and the fallback (``REIDMOT_NO_NUMBA=1``, or numba not installed).

Same definitions and the same decisions as the NumPy engine (see that module's docstring), one pair
at a time in a plain loop:

* B is moved by the same tie-breaking translation (``shift_x, shift_z``: "simulation of simplicity"),
  so identical boxes, touching and collinear edges get the same treatment as there.
* **Intersection** by Green's theorem: each edge of one rectangle is clipped against the other
  rectangle's two slabs (Liang–Barsky in the other box's own axes: ``|u| <= l/2``, ``|v| <= w/2``)
  and contributes ``(t_hi - t_lo) · cross(p_i, p_{i+1}) / 2``. The rate of a slab's two lines along
  an edge are exact opposites (the edge's direction in the other box's axes, ``±du``, ``±dv``), so a
  parallel edge is wholly in or wholly out, as with the NumPy engine's ``±1e-200`` device.
* **Convex hull** of ``A ∪ B``: A's edges with all of B's corners inside their line, B's edges with
  all of A's inside, and the bridges ``a_i → b_k`` / ``b_k → a_i`` picked by the four signs of the
  side table (``q = ±4``, exactly as :func:`reidmot.geometry.iou._bridges`).

Coordinates are taken relative to A's centre (both areas are sums over closed boundaries, so this
changes nothing but the rounding). Results agree with the NumPy engine to rounding (~1e-15).
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

#: a box's corner i is centre + F_i·hl·û + L_i·hw·v̂ (counter-clockwise in the x–z plane)
_F = (1.0, -1.0, -1.0, 1.0)
_L = (1.0, 1.0, -1.0, -1.0)


@njit(cache=True)
def _sign(x: float) -> float:
    return 1.0 if x > 0.0 else (-1.0 if x < 0.0 else 0.0)


@njit(cache=True)
def _clip(ex0, ez0, ex1, ez1, cos_o, sin_o, hl_o, hw_o, ox, oz, cross2):
    """The area term ``(t_hi - t_lo) · cross / 2`` of the edge ``(ex0, ez0) → (ex1, ez1)``
    (relative coordinates) clipped to the other rectangle (centre ``(ox, oz)``, axes from
    ``cos_o, sin_o``, half sizes ``hl_o, hw_o``); ``cross2`` is ``cross(p0, p1) / 2``."""
    px, pz = ex0 - ox, ez0 - oz
    u0 = cos_o * px - sin_o * pz  # û = (c, -s)
    v0 = sin_o * px + cos_o * pz  # v̂ = (s, c)
    dx, dz = ex1 - ex0, ez1 - ez0
    du = cos_o * dx - sin_o * dz
    dv = sin_o * dx + cos_o * dz
    t_lo, t_hi = 0.0, 1.0
    # the four lines: side = s0 + t·rate > 0 inside; lines 1, 3: hl ± u, lines 0, 2: hw ∓ v
    for k in range(4):
        if k == 0:
            s0, r = hw_o - v0, -dv
        elif k == 1:
            s0, r = hl_o + u0, du
        elif k == 2:
            s0, r = hw_o + v0, dv
        else:
            s0, r = hl_o - u0, -du
        if r > 0.0:
            t = -s0 / r
            if t > t_lo:
                t_lo = t
        elif r < 0.0:
            t = -s0 / r
            if t < t_hi:
                t_hi = t
        elif s0 <= 0.0:
            return 0.0
    if t_hi > t_lo:
        return (t_hi - t_lo) * cross2
    return 0.0


@njit(cache=True)
def _sides(px, pz, ox, oz, cos_o, sin_o, hl_o, hw_o, out, i):
    """Signs of the side values of the point ``p`` w.r.t. the four edge lines of the other box:
    ``out[i, k]``."""
    qx, qz = px - ox, pz - oz
    u = cos_o * qx - sin_o * qz
    v = sin_o * qx + cos_o * qz
    out[i, 0] = _sign(hw_o - v)
    out[i, 1] = _sign(hl_o + u)
    out[i, 2] = _sign(hw_o + v)
    out[i, 3] = _sign(hl_o - u)


@njit(cache=True)
def overlaps(boxes_a, boxes_b, mode, shift_x, shift_z):
    """Pairwise overlaps ``(n, m)`` of boxes ``[x, y, z, ry, l, w, h]``: ``mode`` 0 BEV IoU, 1 3D IoU,
    2 3D GIoU (the formulas of :func:`reidmot.geometry.iou._overlaps` and ``bev_iou``)."""
    n, m = boxes_a.shape[0], boxes_b.shape[0]
    out = np.empty((n, m))
    half_pi = 0.5 * math.pi
    eps = 1e-9
    ca = np.empty((n, 4, 2))  # A's corners relative to its own centre
    cb = np.empty((m, 4, 2))
    trig_a = np.empty((n, 4))  # cos, sin, hl, hw
    trig_b = np.empty((m, 4))
    for side in range(2):
        boxes = boxes_a if side == 0 else boxes_b
        corners = ca if side == 0 else cb
        trig = trig_a if side == 0 else trig_b
        for j in range(boxes.shape[0]):
            ry = boxes[j, 3]
            c, s = math.cos(ry), math.cos(ry - half_pi)
            hl, hw = 0.5 * abs(boxes[j, 4]), 0.5 * abs(boxes[j, 5])
            trig[j, 0], trig[j, 1], trig[j, 2], trig[j, 3] = c, s, hl, hw
            for i in range(4):
                f, lat = _F[i] * hl, _L[i] * hw
                corners[j, i, 0] = f * c + lat * s
                corners[j, i, 1] = -f * s + lat * c
    pa = np.empty((4, 2))
    pb = np.empty((4, 2))
    sign_ab = np.empty((4, 4))  # [corner of A, line of B]
    sign_ba = np.empty((4, 4))  # [corner of B, line of A]
    for i in range(n):
        a = boxes_a[i]
        c_a, s_a, hl_a, hw_a = trig_a[i, 0], trig_a[i, 1], trig_a[i, 2], trig_a[i, 3]
        for k in range(4):
            pa[k, 0], pa[k, 1] = ca[i, k, 0], ca[i, k, 1]
        for j in range(m):
            b = boxes_b[j]
            c_b, s_b, hl_b, hw_b = trig_b[j, 0], trig_b[j, 1], trig_b[j, 2], trig_b[j, 3]
            ox = (b[0] + shift_x) - a[0]  # B's centre relative to A's (B moved by the shift)
            oz = (b[2] + shift_z) - a[2]
            for k in range(4):
                pb[k, 0], pb[k, 1] = ox + cb[j, k, 0], oz + cb[j, k, 1]
            inter = 0.0
            for k in range(4):
                k1 = (k + 1) % 4
                cr = 0.5 * (pa[k, 0] * pa[k1, 1] - pa[k, 1] * pa[k1, 0])
                inter += _clip(pa[k, 0], pa[k, 1], pa[k1, 0], pa[k1, 1], c_b, s_b, hl_b, hw_b, ox, oz, cr)
                cr = 0.5 * (pb[k, 0] * pb[k1, 1] - pb[k, 1] * pb[k1, 0])
                inter += _clip(pb[k, 0], pb[k, 1], pb[k1, 0], pb[k1, 1], c_a, s_a, hl_a, hw_a, 0.0, 0.0, cr)
            inter = max(inter, 0.0)
            if mode == 0:
                area_a = a[4] * a[5]
                area_b = b[4] * b[5]
                out[i, j] = inter / max(area_a + area_b - inter, eps)
                continue
            overlap = min(a[1], b[1]) - max(a[1] - a[6], b[1] - b[6])
            inter3 = inter * max(overlap, 0.0)
            union = (a[4] * a[5] * a[6] + b[4] * b[5] * b[6]) - inter3
            iou = inter3 / max(union, eps)
            if mode == 1:
                out[i, j] = iou
                continue
            for k in range(4):
                _sides(pa[k, 0], pa[k, 1], ox, oz, c_b, s_b, hl_b, hw_b, sign_ab, k)
                _sides(pb[k, 0], pb[k, 1], 0.0, 0.0, c_a, s_a, hl_a, hw_a, sign_ba, k)
            hull = 0.0
            for k in range(4):
                k1 = (k + 1) % 4
                if sign_ba[0, k] + sign_ba[1, k] + sign_ba[2, k] + sign_ba[3, k] > 3.0:  # A's edge k
                    hull += 0.5 * (pa[k, 0] * pa[k1, 1] - pa[k, 1] * pa[k1, 0])
                if sign_ab[0, k] + sign_ab[1, k] + sign_ab[2, k] + sign_ab[3, k] > 3.0:  # B's edge k
                    hull += 0.5 * (pb[k, 0] * pb[k1, 1] - pb[k, 1] * pb[k1, 0])
            for ia in range(4):
                ia0 = (ia + 3) % 4
                for kb in range(4):
                    kb0 = (kb + 3) % 4
                    q = (sign_ab[ia, kb] - sign_ab[ia, kb0]) - (sign_ba[kb, ia] - sign_ba[kb, ia0])
                    if q > 3.0:  # a_i -> b_k
                        hull += 0.5 * (pa[ia, 0] * pb[kb, 1] - pa[ia, 1] * pb[kb, 0])
                    elif q < -3.0:  # b_k -> a_i
                        hull -= 0.5 * (pa[ia, 0] * pb[kb, 1] - pa[ia, 1] * pb[kb, 0])
            enclose = hull * (a[6] + b[6] - overlap)
            out[i, j] = iou + union / max(enclose, eps) - 1.0
    return out
