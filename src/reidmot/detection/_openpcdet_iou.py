"""OpenPCDet's rotated BEV overlap (``iou3d_nms`` CPU routine ``box_overlap`` / ``iou_bev``), reproduced in
float32 with numba: the ``nms_overlap="openpcdet"`` mode of :func:`reidmot.detection.nms.nms_rotated_bev`.

The routine, for two LiDAR boxes ``[x, y, z, dx, dy, dz, heading]`` (written here from its definition):

1. the four corners of each box, rotated about its centre by its heading (float32 throughout);
2. candidate vertices of the intersection polygon: every point where an edge of A and an edge of B
   cross *properly* (both orientation products strictly positive, after a bounding-box rejection), then
   every corner of B that lies in A and every corner of A that lies in B, where "lies in" is tested in
   the other box's axes with a **margin of 1 cm**: ``|u| < dx/2 + 0.01`` and ``|v| < dy/2 + 0.01``;
3. the candidates sorted by their angle (``atan2``) about their mean (a bubble sort: stable, ascending);
4. the area of the fan from the first sorted vertex, ``|Σ cross(p_k - p_0, p_{k+1} - p_0)| / 2``;
5. ``IoU = overlap / max(area_a + area_b - overlap, 1e-8)``.

Because of the margin, a corner up to 1 cm outside the other box becomes a vertex of the polygon: the
overlap is never smaller than the exact one (it is larger when boxes touch or nearly overlap, e.g. two
boxes side by side with a gap below 1 cm get the area of the gap), and pairs near a small NMS threshold
(0.01 for the KITTI model) are suppressed where the exact overlap keeps them. Float32 rounding (and the
libm's ``cosf``/``sinf``/``atan2f``) make the values agree with OpenPCDet's to float32 precision, not
bit for bit on every platform.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

_MARGIN = np.float32(1e-2)
_EPS = np.float32(1e-8)
_TWO = np.float32(2.0)
_ZERO = np.float32(0.0)


@njit(cache=True)
def _corners(box, out):
    """Rotated corners ``(4, 2)`` (float32) of ``box``: ``(x1, y1), (x2, y1), (x2, y2), (x1, y2)``."""
    cx, cy = box[0], box[1]
    hx, hy = box[3] / _TWO, box[4] / _TWO
    x1, y1, x2, y2 = cx - hx, cy - hy, cx + hx, cy + hy
    c, s = math.cos(box[6]), math.sin(box[6])
    xs = (x1, x2, x2, x1)
    ys = (y1, y1, y2, y2)
    for k in range(4):
        px, py = xs[k] - cx, ys[k] - cy
        out[k, 0] = px * c + py * (-s) + cx
        out[k, 1] = px * s + py * c + cy


@njit(cache=True)
def _inside(box, px, py):
    """Corner-in-box test with OpenPCDet's 1 cm margin."""
    c, s = math.cos(-box[6]), math.sin(-box[6])
    dx, dy = px - box[0], py - box[1]
    u = dx * c + dy * (-s)
    v = dx * s + dy * c
    return abs(u) < box[3] / _TWO + _MARGIN and abs(v) < box[4] / _TWO + _MARGIN


@njit(cache=True)
def _orient(ax, ay, bx, by, ox, oy):
    """``(a - o) × (b - o)`` in OpenPCDet's argument order ``cross(p1=a, p2=b, p0=o)``."""
    return (ax - ox) * (by - oy) - (bx - ox) * (ay - oy)


@njit(cache=True)
def _edge_cross(p1x, p1y, p0x, p0y, q1x, q1y, q0x, q0y, pts, cnt):
    """Append the proper crossing of the segments ``p0 → p1`` and ``q0 → q1`` to ``pts``; new count."""
    if not (min(p0x, p1x) <= max(q0x, q1x) and min(q0x, q1x) <= max(p0x, p1x)
            and min(p0y, p1y) <= max(q0y, q1y) and min(q0y, q1y) <= max(p0y, p1y)):
        return cnt
    s1 = _orient(q0x, q0y, p1x, p1y, p0x, p0y)
    s2 = _orient(p1x, p1y, q1x, q1y, p0x, p0y)
    s3 = _orient(p0x, p0y, q1x, q1y, q0x, q0y)
    s4 = _orient(q1x, q1y, p1x, p1y, q0x, q0y)
    if not (s1 * s2 > _ZERO and s3 * s4 > _ZERO):
        return cnt
    s5 = _orient(q1x, q1y, p1x, p1y, p0x, p0y)
    if abs(s5 - s1) > _EPS:
        pts[cnt, 0] = (s5 * q0x - s1 * q1x) / (s5 - s1)
        pts[cnt, 1] = (s5 * q0y - s1 * q1y) / (s5 - s1)
    else:
        a0, b0, c0 = p0y - p1y, p1x - p0x, p0x * p1y - p1x * p0y
        a1, b1, c1 = q0y - q1y, q1x - q0x, q0x * q1y - q1x * q0y
        d = a0 * b1 - a1 * b0
        pts[cnt, 0] = (b0 * c1 - b1 * c0) / d
        pts[cnt, 1] = (a1 * c0 - a0 * c1) / d
    return cnt + 1


@njit(cache=True)
def _overlap(box_a, box_b, ca, cb, pts, ang):
    _corners(box_a, ca)
    _corners(box_b, cb)
    cnt = 0
    for i in range(4):
        i1 = (i + 1) % 4
        for j in range(4):
            j1 = (j + 1) % 4
            cnt = _edge_cross(ca[i1, 0], ca[i1, 1], ca[i, 0], ca[i, 1], cb[j1, 0], cb[j1, 1], cb[j, 0], cb[j, 1], pts, cnt)
    for k in range(4):
        if _inside(box_a, cb[k, 0], cb[k, 1]):
            pts[cnt, 0], pts[cnt, 1] = cb[k, 0], cb[k, 1]
            cnt += 1
        if _inside(box_b, ca[k, 0], ca[k, 1]):
            pts[cnt, 0], pts[cnt, 1] = ca[k, 0], ca[k, 1]
            cnt += 1
    if cnt < 3:
        return _ZERO
    mx, my = _ZERO, _ZERO
    for k in range(cnt):  # the mean, accumulated in the order the vertices were found
        mx += pts[k, 0]
        my += pts[k, 1]
    mx /= np.float32(cnt)
    my /= np.float32(cnt)
    for k in range(cnt):
        ang[k] = math.atan2(pts[k, 1] - my, pts[k, 0] - mx)
    for j in range(cnt - 1):  # bubble sort by angle, swapping only when strictly greater
        for i in range(cnt - j - 1):
            if ang[i] > ang[i + 1]:
                ang[i], ang[i + 1] = ang[i + 1], ang[i]
                pts[i, 0], pts[i + 1, 0] = pts[i + 1, 0], pts[i, 0]
                pts[i, 1], pts[i + 1, 1] = pts[i + 1, 1], pts[i, 1]
    area = _ZERO
    for k in range(cnt - 1):
        ax, ay = pts[k, 0] - pts[0, 0], pts[k, 1] - pts[0, 1]
        bx, by = pts[k + 1, 0] - pts[0, 0], pts[k + 1, 1] - pts[0, 1]
        area += ax * by - ay * bx
    return abs(area) / _TWO


@njit(cache=True)
def iou_bev_pairs(box, boxes):
    """OpenPCDet's BEV IoU of one float32 box ``(7,)`` with each of ``boxes (k, 7)``: ``(k,)`` float32."""
    out = np.empty(boxes.shape[0], dtype=np.float32)
    ca = np.empty((4, 2), dtype=np.float32)
    cb = np.empty((4, 2), dtype=np.float32)
    pts = np.empty((24, 2), dtype=np.float32)
    ang = np.empty(24, dtype=np.float32)
    sa = box[3] * box[4]
    for j in range(boxes.shape[0]):
        b = boxes[j]
        s = _overlap(box, b, ca, cb, pts, ang)
        out[j] = s / max(sa + b[3] * b[4] - s, _EPS)
    return out


@njit(cache=True)
def iou_bev_matrix(boxes_a, boxes_b):
    """Pairwise OpenPCDet BEV IoU ``(n, m)`` float32 of float32 boxes ``(n, 7)`` and ``(m, 7)``."""
    out = np.empty((boxes_a.shape[0], boxes_b.shape[0]), dtype=np.float32)
    for i in range(boxes_a.shape[0]):
        out[i] = iou_bev_pairs(boxes_a[i], boxes_b)
    return out
