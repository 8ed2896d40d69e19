"""Vectorized pairwise overlap measures for yaw-rotated 3D boxes.

All box functions take ``boxes_a (n, 7)`` and ``boxes_b (m, 7)`` as ``[x, y, z, ry, l, w, h]`` in the
rectified camera frame (``(x, y, z)`` the bottom centre, y down; metres and radians) and return an
``(n, m)`` matrix. The bird's-eye view (BEV) is the camera ``x``–``z`` plane; heights are the
intervals ``[y - h, y]``.

Definitions (following AB3DMOT / Rezatofighi et al.):

* ``I = area(A ∩ B in BEV) * overlap of the height intervals``
* ``U = vol(A) + vol(B) - I``;  ``IoU3D = I / U``
* ``C = area(convex hull of A ∪ B in BEV) * extent of the union of the height intervals``
* ``GIoU3D = I / U - (C - U) / C``   (in ``(-1, 1]``)

How the BEV terms of boxes are computed, with no Python loop over pairs and a fixed number of NumPy
calls per matrix (small matrices — a few detections × a few tracks, the usual tracking case — cost
little more than a single pair):

1. **Side table.** For every pair, the signed distance of each corner of one rectangle to each edge
   line of the other (``> 0`` inside) and its rate of change along each edge of the first, in both
   orders, plus the cross products of the corners. It is one stack of small matrix products of
   homogeneous corner/edge rows with edge-line columns, and those come from one linear map of the
   products of per-box parameters (:func:`_footprint_maps`).
2. **Intersection** by Green's theorem: the boundary of ``A ∩ B`` is the part of A's edges inside
   B plus the part of B's edges inside A. Each edge is clipped against the other rectangle's two
   slabs (Cyrus–Beck) and contributes ``(t_hi - t_lo) · cross(p_i, p_{i+1}) / 2``.
3. **Convex hull** of ``A ∪ B``: its edges are A's edges with every corner of B on their inner side,
   B's edges with every corner of A on their inner side, and the *bridges* ``a_i → b_k`` (or
   ``b_k → a_i``) with both neighbours of each end on their left — four signs that are already in
   the side table. ``2 · area = Σ cross(start, end)`` over the hull edges.

Degenerate configurations (identical boxes, touching or collinear edges, a corner on an edge) are
resolved by *simulation of simplicity*: B is moved by a fixed translation of 1e-9 m in a generic
direction (:data:`_SHIFT`), so that no side value is a coincidental zero. Every decision is then that
of one valid configuration, and the results differ from the exact ones by less than about 1e-9 m ×
the perimeter (identical boxes give IoU = 1 - O(1e-9), touching boxes IoU = 0). This needs the
rounding error of the coordinates to stay well below 1e-9 m, i.e. coordinates up to ~1e5 m.

Small matrices (at most :data:`_SMALL_PAIRS` pairs) compare all ``n + m`` boxes with all in one
table (part of it unused: fewer, larger NumPy calls); larger ones build the A-vs-B and B-vs-A
side values separately, in row blocks of about :data:`_MAX_PAIRS_PER_BLOCK` pairs, which bounds
the temporary memory (about 2 KiB per pair), and clip edges only for the pairs that no edge line
of either rectangle separates (:func:`_block_terms`; in a scene most pairs are far apart).

:func:`polygon_intersection_area` (general convex polygons, used by the LiDAR NMS) resolves
degenerate contacts exactly instead, by symbolic perturbation: a side value within a tolerance of
zero takes the sign it would have if B were moved by an infinitesimal translation.
"""

from __future__ import annotations

import functools
import os

import numpy as np

from reidmot.geometry.boxes import _shoelace, as_boxes

#: set to a non-empty value other than ``0`` to use the NumPy engine even when numba is installed
NO_NUMBA_ENV = "REIDMOT_NO_NUMBA"

_EPS = 1e-9
#: B is moved by this translation (metres, a generic direction) before anything is evaluated:
#: "simulation of simplicity". Identical boxes, touching or collinear edges and corners on edges
#: then stop being exact coincidences (side values of the order of 1e-9 m instead of rounding noise
#: around zero), every decision is that of one valid configuration, and areas change by less than
#: 1e-9 m × the perimeter (relative errors below 1e-8 for boxes of a few dm).
_SHIFT = 1e-9 * np.array([np.cos(0.9372310543), np.sin(0.9372310543)])
#: matrices with more pairs than this are processed in row blocks of about this many pairs
_MAX_PAIRS_PER_BLOCK = 4096
#: general polygons: side values within this (relative to the squared largest edge) of zero are
#: ties, broken by the sign they take when B moves by an infinitesimal ε·_TIE_V
_TOL_SIDE = 1e-9
#: general polygons: |rate| at or below this (relative, as above) means an edge parallel to a line
_TOL_PARALLEL = 1e-10
_TIE_V = np.array([np.cos(0.9372310543), np.sin(0.9372310543)])
#: stands for "no bound" / "empty" in the Cyrus–Beck parameters of parallel edges
_BIG = 1e300

#: a box's corner i is centre + F_i·hl·û + L_i·hw·v̂ (counter-clockwise in the x–z plane)
_CORNER_F = np.array([1.0, -1.0, -1.0, 1.0])
_CORNER_L = np.array([1.0, 1.0, -1.0, -1.0])
_PREV = np.array([3, 0, 1, 2])  # index of the previous corner / edge
_NEXT = np.array([1, 2, 3, 0])
#: (x, y) @ _ROT90 = (-y, x), the left normal of an edge; a @ (b @ _HALF_ROT) = cross(a, b) / 2
_ROT90 = np.array([[0.0, 1.0], [-1.0, 0.0]])
_HALF_ROT = -0.5 * _ROT90


# ---------------------------------------------------------------------------------------------
# general convex polygons
# ---------------------------------------------------------------------------------------------
def _fold(op, arr: np.ndarray) -> np.ndarray:
    """Reduce the (short) last axis with a binary ufunc by slicing (faster than ``ufunc.reduce``)."""
    out = arr[..., 0]
    for i in range(1, arr.shape[-1]):
        out = op(out, arr[..., i])
    return out


def _tie_signs(edges: np.ndarray) -> np.ndarray:
    """``sign(cross(e, v))`` per edge ``(..., k, 2) → (..., k)``: how the tie direction ``v`` moves a
    point across the edge's line."""
    return np.sign(edges[..., 0] * _TIE_V[1] - edges[..., 1] * _TIE_V[0])


def _clip_edges(side: np.ndarray, rate: np.ndarray, tie: np.ndarray, edge_cross: np.ndarray,
                tol_side: float, tol_parallel: float) -> np.ndarray:
    """Twice the area contributed by the parts of X's edges inside Y (Cyrus–Beck), ``(...)``.

    Args:
        side: ``(..., i, j)`` side value of X's vertex ``i`` w.r.t. Y's edge line ``j`` (``> 0`` inside).
        rate: ``(..., i, j)`` its change along X's edge ``i`` (vertex ``i`` at ``t = 0``, ``i + 1`` at 1).
        tie: ``(..., 1, j)`` sign given to a side value within ``tol_side`` of zero.
        edge_cross: ``(..., i)`` ``cross(p_i, p_{i+1})`` of X's edges.
    """
    sign = np.where(np.abs(side) <= tol_side, tie, np.sign(side))
    parallel = np.abs(rate) <= tol_parallel
    # a parallel edge is wholly inside (bound t >= -BIG: none) or wholly outside (t >= BIG: empty)
    r = np.where(parallel, 1.0, rate)
    t = np.where(parallel, sign * _BIG, side) / -r  # side + t·rate = 0
    t_lo = np.maximum(_fold(np.maximum, np.where(r > 0, t, -np.inf)), 0.0)
    t_hi = np.minimum(_fold(np.minimum, np.where(r < 0, t, np.inf)), 1.0)
    return _fold(np.add, np.maximum(t_hi - t_lo, 0.0) * edge_cross)


def polygon_intersection_area(poly_a: np.ndarray, poly_b: np.ndarray) -> np.ndarray:
    """Area of the intersection of convex counter-clockwise polygons, batched.

    ``poly_a (..., ka, 2)`` and ``poly_b (..., kb, 2)`` (batch shapes broadcast) → ``(...)``, any
    length unit. The polygons must be strictly convex (no repeated or collinear consecutive
    vertices). Shared or collinear edges and touching polygons are handled exactly (see the module
    docstring; tolerances relative to the largest edge).
    """
    a = np.asarray(poly_a, dtype=np.float64)
    b = np.asarray(poly_b, dtype=np.float64)
    shape = np.broadcast_shapes(a.shape[:-2], b.shape[:-2])
    a = np.broadcast_to(a, shape + a.shape[-2:]).reshape(-1, a.shape[-2], 2)
    b = np.broadcast_to(b, shape + b.shape[-2:]).reshape(-1, b.shape[-2], 2)
    if a.shape[0] == 0:
        return np.zeros(shape)
    origin = b[:, :1, :]  # per-pair origin: keeps the cross products small
    a, b = a - origin, b - origin
    ea = np.roll(a, -1, axis=1) - a
    eb = np.roll(b, -1, axis=1) - b
    na, nb = ea @ _ROT90, eb @ _ROT90  # left (inward) normals
    scale = max(np.abs(ea).max(), np.abs(eb).max())
    tol_side, tol_par = _TOL_SIDE * scale * scale, _TOL_PARALLEL * scale * scale
    # side of a vertex p w.r.t. the line through q along e: cross(e, p - q) = n·p - n·q
    side_ab = a @ nb.transpose(0, 2, 1) - np.einsum("pkx,pkx->pk", nb, b)[:, None, :]
    side_ba = b @ na.transpose(0, 2, 1) - np.einsum("pkx,pkx->pk", na, a)[:, None, :]
    cross_a = a[..., 0] * ea[..., 1] - a[..., 1] * ea[..., 0]  # cross(p_i, p_{i+1})
    cross_b = b[..., 0] * eb[..., 1] - b[..., 1] * eb[..., 0]
    # B is the polygon moved by the tie-breaking translation δ: the side of A's vertex w.r.t. B's
    # edge f changes by -cross(f, δ), that of B's vertex w.r.t. A's edge e by +cross(e, δ)
    area2 = (_clip_edges(side_ab, ea @ nb.transpose(0, 2, 1), -_tie_signs(eb)[:, None, :], cross_a, tol_side, tol_par)
             + _clip_edges(side_ba, eb @ na.transpose(0, 2, 1), _tie_signs(ea)[:, None, :], cross_b, tol_side, tol_par))
    return np.maximum(0.5 * area2, 0.0).reshape(shape)


def convex_hull_area(points: np.ndarray) -> np.ndarray:
    """Area of the convex hull of point sets, batched: ``(..., k, 2)`` → ``(...)``, any length unit.

    General point sets: any order, duplicates and collinear points allowed. A directed segment
    ``p_i → p_j`` between two distinct points is a hull edge iff every point lies strictly on its
    left or on the closed segment itself (so that of collinear hull points only the outermost pair
    counts, and a fully collinear set gets both directions, area 0); of coincident points only the
    first one is used. ``area = ½ Σ cross(p_i, p_j)`` over the hull edges. O(k³) per set, vectorized;
    meant for small ``k`` (the box functions use the two-rectangle hull of the module docstring).
    Tolerances are relative to the spread of each set (``1e-12`` of its squared radius).
    """
    pts = np.asarray(points, dtype=np.float64)
    batch_shape = pts.shape[:-2]
    k = pts.shape[-2]
    p = pts.reshape(-1, k, 2)
    if p.shape[0] == 0 or k < 3:
        return np.zeros(batch_shape)
    p = p - p.mean(axis=1, keepdims=True)
    tol = 1e-12 * (p * p).sum(-1).max(axis=1)[:, None, None] + 1e-300  # (B, 1, 1)
    d = p[:, None, :, :] - p[:, :, None, :]  # (B, i, j, 2): p_j - p_i
    dist2 = (d * d).sum(-1)  # (B, i, j)
    earlier = np.tril(np.ones((k, k), dtype=bool), -1)  # j < i
    duplicate = ((dist2 <= tol) & earlier).any(axis=2)  # p_i coincides with an earlier point
    # cross(d_ij, p_l - p_i) and dot(p_l - p_i, d_ij) for every point l: (B, i, j, l)
    rel = d  # p_l - p_i is d[:, i, l]
    crs = d[:, :, :, None, 0] * rel[:, :, None, :, 1] - d[:, :, :, None, 1] * rel[:, :, None, :, 0]
    dot = d[:, :, :, None, 0] * rel[:, :, None, :, 0] + d[:, :, :, None, 1] * rel[:, :, None, :, 1]
    scale = np.sqrt(dist2)[..., None] * np.sqrt(tol[..., None])  # |d| × length tolerance
    on_segment = (np.abs(crs) <= scale) & (dot >= -scale) & (dot <= dist2[..., None] + scale)
    edge = ((crs > scale) | on_segment).all(axis=3) & (dist2 > tol)
    edge &= ~duplicate[:, :, None] & ~duplicate[:, None, :]
    cross_ij = p[:, :, None, 0] * p[:, None, :, 1] - p[:, :, None, 1] * p[:, None, :, 0]
    return (0.5 * np.where(edge, cross_ij, 0.0).sum(axis=(1, 2))).reshape(batch_shape)


# ---------------------------------------------------------------------------------------------
# boxes: rectangles in the bird's-eye view
# ---------------------------------------------------------------------------------------------
#: a box's parameters ``u = [cx, cz, c, s, l, w, 1]`` (centre in x–z, ``c, s = cos ry, sin ry``, length
#: and width, metres); the linear maps of :func:`_footprint_maps` act on all products ``u_a · u_b``
_U = ("cx", "cz", "c", "s", "l", "w", "one")
#: the monomials the maps are written in, as (factor a, factor b, coefficient)
_MONOMIALS = {
    "cx": ("cx", "one", 1.0), "cz": ("cz", "one", 1.0), "c": ("c", "one", 1.0), "s": ("s", "one", 1.0),
    "hlc": ("l", "c", 0.5), "hls": ("l", "s", 0.5), "hwc": ("w", "c", 0.5), "hws": ("w", "s", 0.5),
    "hl": ("l", "one", 0.5), "hw": ("w", "one", 0.5), "one": ("one", "one", 1.0),
    "c_cx": ("c", "cx", 1.0), "s_cx": ("s", "cx", 1.0), "c_cz": ("c", "cz", 1.0), "s_cz": ("s", "cz", 1.0),
}


def _footprint_maps() -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Linear maps ``(49, ·)`` from the products ``u ⊗ u`` of a box's parameters to its table entries.

    In the (x, z) plane the forward axis is ``û = (c, -s)`` and the lateral axis ``v̂ = (s, c)``;
    corner ``i`` is ``centre + F_i·hl·û + L_i·hw·v̂`` (``hl, hw = l/2, w/2``; counter-clockwise)
    and edge ``e_i`` runs from corner ``i`` to corner ``i + 1``.

    * rows (8 per box, homogeneous): the 4 corners ``[x, z, 1]``, then the 4 edges reversed
      ``[-dx, -dz, 0]`` — a row times a line gives the side value of a corner, or minus its rate
      along an edge;
    * lines (4 per box): ``[n_x, n_z, k]`` with the
      unit inward normal ``n``, the side of a point ``p`` being ``n·p + k`` (metres, ``> 0``
      inside). Edge 0 lies at lateral ``+hw`` (``n = -v̂``), edge 1 at forward ``-hl`` (``n = û``),
      edge 2 at lateral ``-hw`` (``n = v̂``), edge 3 at forward ``+hl`` (``n = -û``), and
      ``k = h - n·centre`` with ``û·centre = c·cx - s·cz`` and ``v̂·centre = s·cx + c·cz``;
    * then 4 cross columns ``[z, -x, 0] / 2`` of the corners ``q_k``, so that a corner row times one
      is ``cross(p_i, q_k) / 2``;
    * turned edges (4 per box): ``(e_z, -e_x) / 2``, so that ``p_i ·`` it is ``cross(p_i, e_i) / 2``.
    """
    index = {name: i for i, name in enumerate(_U)}
    rows = np.zeros((7, 7, 8, 3))
    lines = np.zeros((7, 7, 8, 3))
    turned = np.zeros((7, 7, 4, 2))

    def put(target, at, coefs: dict[str, float], scale: float = 1.0) -> None:
        for name, coef in coefs.items():
            a, b, k = _MONOMIALS[name]
            target[(index[a], index[b]) + at] += scale * k * coef

    for i in range(4):
        f, lat = _CORNER_F[i], _CORNER_L[i]
        px = {"cx": 1.0, "hlc": f, "hws": lat}  # F·hl·û + L·hw·v̂ = (F·hl·c + L·hw·s,
        pz = {"cz": 1.0, "hls": -f, "hwc": lat}  # -F·hl·s + L·hw·c)
        put(rows, (i, 0), px)
        put(rows, (i, 1), pz)
        put(rows, (i, 2), {"one": 1.0})
        put(lines, (4 + i, 0), pz, 0.5)  # cross(p, q) / 2 = (p_x q_z - p_z q_x) / 2
        put(lines, (4 + i, 1), px, -0.5)
        df, dl = _CORNER_F[(i + 1) % 4] - f, _CORNER_L[(i + 1) % 4] - lat
        ex, ez = {"hlc": df, "hws": dl}, {"hls": -df, "hwc": dl}  # edge i
        put(rows, (4 + i, 0), ex, -1.0)
        put(rows, (4 + i, 1), ez, -1.0)
        put(turned, (i, 0), ez, 0.5)
        put(turned, (i, 1), ex, -0.5)
    alpha = {"c_cx": 1.0, "s_cz": -1.0}  # û·centre
    beta = {"s_cx": 1.0, "c_cz": 1.0}  # v̂·centre
    by_line = (  # n_x, n_z, h, n·centre = sign · (α or β)
        ({"s": -1.0}, {"c": -1.0}, "hw", beta, -1.0),  # n = -v̂
        ({"c": 1.0}, {"s": -1.0}, "hl", alpha, 1.0),  # n = û
        ({"s": 1.0}, {"c": 1.0}, "hw", beta, 1.0),  # n = v̂
        ({"c": -1.0}, {"s": 1.0}, "hl", alpha, -1.0),  # n = -û
    )
    for j, (nx, nz, h, n_centre, sgn) in enumerate(by_line):
        put(lines, (j, 0), nx)
        put(lines, (j, 1), nz)
        put(lines, (j, 2), {h: 1.0})
        put(lines, (j, 2), n_centre, -sgn)
    return rows.reshape(49, 24), lines.reshape(49, 24), turned.reshape(49, 8)


_M_ROWS, _M_LINES, _M_TURNED = _footprint_maps()
#: one map for all: rows (24 columns), edge lines (12), cross columns (12), turned edges (8)
_M_ALL = np.concatenate([_M_ROWS, _M_LINES, _M_TURNED], axis=1)
#: only the products u_a · u_b that the map uses (15 of 49): their factors and the map's rows
_USED = np.flatnonzero(np.abs(_M_ALL).sum(axis=1))
_FACTOR_A, _FACTOR_B = np.divmod(_USED, 7)
_M_USED = np.ascontiguousarray(_M_ALL[_USED])
_PHASE = np.array([0.0, np.pi / 2])  # cos(ry - π/2) = sin(ry)
#: added to the rates: exactly opposite for the two lines of a slab (lines 0, 1 | lines 2, 3)
_SLAB_EPS = np.array([[1e-200], [1e-200], [-1e-200], [-1e-200]])
_ONES4 = np.ones(4)
_ONES16 = np.ones(16)


class _Footprints:
    """The BEV rectangles of ``boxes (K, 7)``: the first ``n`` of set A, the others of set B, which are
    moved by :data:`_SHIFT`.

    Attributes:
        rows: ``(K, 8, 3)`` corner and reversed-edge rows (see :func:`_footprint_maps`).
        lines: ``(3, 4, K)`` ``[coordinate, line, box]`` edge lines; ``cross (3, 4, K)`` the cross
            columns of the corners.
        half_cross: ``(K, 4)`` ``cross(p_i, p_{i+1}) / 2`` per edge; ``half_cross_t`` its ``(4, K)``
            transpose.
    """

    def __init__(self, boxes: np.ndarray, n: int):
        K = boxes.shape[0]
        u = np.concatenate([boxes[:, 0:3:2], np.cos(boxes[:, 3:4] - _PHASE), np.abs(boxes[:, 4:6]),
                            np.ones((K, 1))], axis=1)
        u[n:, :2] += _SHIFT  # B moved by the tie-breaking translation
        out = (u[:, _FACTOR_A] * u[:, _FACTOR_B]) @ _M_USED
        self.rows = out[:, :24].reshape(K, 8, 3)
        columns = out[:, 24:48].reshape(K, 8, 3).transpose(2, 1, 0)
        self.lines, self.cross = columns[:, :4], columns[:, 4:]
        self.half_cross = np.vecdot(self.rows[:, :4, :2], out[:, 48:].reshape(K, 4, 2))
        self.half_cross_t = self.half_cross.T


def _clip_table(f: _Footprints, X: slice, Y: slice, hull: bool):
    """Cyrus–Beck of the rectangles ``X`` (edges) against the rectangles ``Y`` (slabs), every pair.

    The side table ``rows_X @ lines_Y`` is ``[x, row, (line, y)]`` (one stack of small matrix
    products): side values of X's corners w.r.t. Y's edge lines (rows 0–3) and minus their rates
    along X's edges (rows 4–7). Y's lines ``k`` and ``k + 2`` (the two halves of the last axis)
    bound a slab with opposite normals, so opposite rates: along an edge the smaller of its two
    crossing parameters enters the slab and the larger one leaves it. The rates of a parallel edge
    w.r.t. the two lines (zero or rounding noise) are exact opposites, made non-zero by ``±1e-200``
    (:data:`_SLAB_EPS`): its two parameters are then huge, with signs that give "no bound" when its
    start corner is inside both lines and an empty interval otherwise (side values are never zero,
    see :data:`_SHIFT`).

    Returns: the area contributed by X's edges inside Y ``(|X|, |Y|)``; with ``hull``, also the
    area contributed to the convex hull by Y's own edges (those with all four of X's corners
    inside their line), the signs ``(|X|, 4, 4, |Y|)`` ``[x, corner, line, y]`` of the side values
    and the half cross products ``(|X|, 4, 4, |Y|)`` ``[x, corner i, corner k, y]``.
    """
    rows = f.rows[X]
    nx, ny = rows.shape[0], f.lines[0, 0, Y].shape[0]
    lines = f.lines[:, :, Y].reshape(3, 4 * ny)
    if nx * ny <= 256:  # one small matrix product
        table = (rows.reshape(8 * nx, 3) @ lines).reshape(nx, 8, 4 * ny)  # (x, 8, 4·y)
    else:  # a stack of small ones (never a multi-threaded BLAS call on a large matrix)
        table = rows @ lines
    side = table[:, :4]
    t = (side.reshape(nx, 4, 4, ny) / (table[:, 4:].reshape(nx, 4, 4, ny) + _SLAB_EPS)).reshape(nx, 4, 4 * ny)
    half = 2 * ny
    lo = np.minimum(t[..., :half], t[..., half:])  # (x, i, (k, y)) per slab
    hi = np.maximum(t[..., :half], t[..., half:])
    t_lo = np.maximum(np.maximum(lo[..., :ny], lo[..., ny:]), 0.0)  # (x, i, y)
    t_hi = np.minimum(np.minimum(hi[..., :ny], hi[..., ny:]), 1.0)
    inter = (f.half_cross[X, None, :] @ np.maximum(t_hi - t_lo, 0.0))[:, 0]
    if not hull:
        return inter, None, None, None
    sign = np.sign(side)
    inside = np.maximum(_ONES4 @ sign - 3.0, 0.0)  # 1 iff all 4 corners inside the line
    own = _ONES4 @ (inside.reshape(nx, 4, ny) * f.half_cross_t[:, Y])
    half_cross = (rows[:, :4] @ f.cross[:, :, Y].reshape(3, 4 * ny)).reshape(nx, 4, 4, ny)
    return inter, own, sign.reshape(nx, 4, 4, ny), half_cross


def _steps(sign: np.ndarray) -> np.ndarray:
    """``sign(line j) - sign(line j - 1)`` per corner: ``(x, 4, 4, y)``."""
    return sign - sign.take(_PREV, axis=2)


def _bridges(step_ab: np.ndarray, step_ba: np.ndarray, half_cross_ab: np.ndarray) -> np.ndarray:
    """The area contributed to the hull of ``A ∪ B`` by the bridges between A's and B's corners.

    ``a_i → b_k`` is a hull edge iff ``b_k`` is outside A's line ``i`` and inside line ``i - 1``
    and ``a_i`` is inside B's line ``k`` and outside line ``k - 1`` (both neighbours of each end
    on its left); ``b_k → a_i`` iff all four are reversed: in terms of :func:`_steps`,
    ``q = step_ab[a, i, k, b] - step_ba[b, k, i, a]`` is ``+4`` or ``-4``. ``half_cross_ab
    (n, 4, 4, m)`` holds ``cross(a_i, b_k) / 2``.
    """
    n, m = step_ab.shape[0], step_ab.shape[3]
    q = step_ab - step_ba.transpose(3, 2, 1, 0)
    return _ONES16 @ (np.trunc(0.25 * q) * half_cross_ab).reshape(n, 16, m)


#: matrices with at most this many pairs compare all boxes with all in one table (a part of it is
#: unused); larger ones take the row-blocked path of :func:`_block_terms`. The cross-over was
#: measured on the tracker's own matrices (KITTI val, ``ab3dmot`` and ``paper`` presets).
_SMALL_PAIRS = 48


def _side_tables(f: _Footprints, R: slice, B: slice):
    """The side values of the A rectangles ``R`` w.r.t. B's edge lines and of B's w.r.t. A's.

    Returns ``ab (|R|, 4, 4, |B|)`` ``[a, corner of A, line of B, b]`` and ``ba (|B|, 4, 4, |R|)``
    ``[b, corner of B, line of A, a]`` (metres, ``> 0`` inside; see :func:`_clip_table`), their
    signs laid out ``[a, corner of A, line of B, b]`` and ``[a, line of A, corner of B, b]``, and
    the sums of the signs over the four corners per line, ``(|R|, 4, |B|)`` each (``4``: all
    corners inside the line, ``-4``: all outside, so that the line separates the two rectangles).
    """
    rows_a, rows_b = f.rows[R, :4], f.rows[B, :4]
    nr, m = rows_a.shape[0], rows_b.shape[0]
    ab = (rows_a.reshape(4 * nr, 3) @ f.lines[:, :, B].reshape(3, 4 * m)).reshape(nr, 4, 4, m)
    ba = (rows_b.reshape(4 * m, 3) @ f.lines[:, :, R].reshape(3, 4 * nr)).reshape(m, 4, 4, nr)
    sign_ab = np.sign(ab)
    sign_ba = np.ascontiguousarray(np.sign(ba).transpose(3, 2, 1, 0))
    line_ab = (_ONES4 @ sign_ab.reshape(nr, 4, 4 * m)).reshape(nr, 4, m)  # sums over the corner axes
    return ab, ba, sign_ab, sign_ba, line_ab, _ONES4 @ sign_ba


def _clip_candidates(ab, ba, half_cross_a, half_cross_b, ia, ib) -> np.ndarray:
    """Intersection areas of the pairs ``(ia[p], ib[p])`` only, ``(p,)``: Cyrus–Beck as in
    :func:`_clip_table`, on the gathered side values of both directions.

    The rate of a side value along an edge is the difference of its values at the edge's two
    corners; a slab's second line takes exactly the opposite rate of its first (the two lines are
    parallel), so that an edge parallel to a slab gets the same treatment as in :func:`_clip_table`.
    """
    side = np.concatenate([ab[ia, :, :, ib], ba[ib, :, :, ia]])  # (2p, corner, line)
    rate = side[:, _NEXT, :2] - side[:, :, :2] + 1e-200  # along edge i, w.r.t. lines 0, 1 (never exactly 0)
    t_in = side[:, :, :2] / -rate  # side + t·rate = 0 (line k), and for its partner k + 2 (rate -rate)
    t_out = side[:, :, 2:] / rate
    lo = np.minimum(t_in, t_out)  # per slab
    hi = np.maximum(t_in, t_out)
    t_lo = np.maximum(np.maximum(lo[..., 0], lo[..., 1]), 0.0)  # (2p, edge)
    t_hi = np.minimum(np.minimum(hi[..., 0], hi[..., 1]), 1.0)
    c = np.vecdot(np.maximum(t_hi - t_lo, 0.0), np.concatenate([half_cross_a[ia], half_cross_b[ib]]))
    p = len(ia)
    return np.maximum(c[:p] + c[p:], 0.0)


def _block_terms(f: _Footprints, R: slice, B: slice, hull: bool):
    """BEV intersection and hull areas of the A rows ``R`` against all of B (the large-matrix path).

    Both side tables are built for every pair (the hull needs their signs), but the clipping for
    the intersection runs only on the pairs that no edge line of either rectangle separates: for
    the others the intersection is empty (exactly what the clipping would give), and in a scene
    most pairs are far apart.
    """
    ab, ba, sign_ab, sign_ba, line_ab, line_ba = _side_tables(f, R, B)
    nr, m = ab.shape[0], ab.shape[3]
    together = np.minimum(line_ab, line_ba).min(axis=1) > -4.0  # no separating line
    ia, ib = np.nonzero(together)
    inter = np.zeros((nr, m))
    if len(ia):
        inter[ia, ib] = _clip_candidates(ab, ba, f.half_cross[R], f.half_cross[B], ia, ib)
    if not hull:
        return inter, None
    # hull edges: B's edges with all of A's corners inside their line, A's with all of B's, bridges
    own = (_ONES4 @ (np.maximum(line_ab - 3.0, 0.0) * f.half_cross_t[:, B])
           + (f.half_cross[R, None, :] @ np.maximum(line_ba - 3.0, 0.0))[:, 0])
    half_cross = (f.rows[R][:, :4] @ f.cross[:, :, B].reshape(3, 4 * m)).reshape(nr, 4, 4, m)
    # the bridges a_i -> b_k (q = +4) and b_k -> a_i (q = -4), as in _bridges, both steps laid out [a, i, k, b]
    q = (sign_ab - sign_ab.take(_PREV, axis=2)) - (sign_ba - sign_ba.take(_PREV, axis=1))
    return inter, own + _ONES16 @ (np.trunc(0.25 * q) * half_cross).reshape(nr, 16, m)


def _bev_terms(a: np.ndarray, b: np.ndarray, hull: bool):
    """BEV intersection areas ``(n, m)`` (m²) and, with ``hull``, the areas of the convex hulls."""
    n, m = len(a), len(b)
    f = _Footprints(np.concatenate([a, b]), n)
    A, B = slice(0, n), slice(n, n + m)
    if n * m <= _SMALL_PAIRS:
        c, own, sign, half_cross = _clip_table(f, slice(None), slice(None), hull)
        inter = np.maximum(c[A, B] + c[B, A].T, 0.0)
        if not hull:
            return inter, None
        step = _steps(sign)
        return inter, own[A, B] + own[B, A].T + _bridges(step[A, :, :, B], step[B, :, :, A], half_cross[A, :, :, B])
    inter = np.empty((n, m))
    hull_area = np.empty((n, m)) if hull else None
    rows_per_block = max(1, _MAX_PAIRS_PER_BLOCK // m)
    for r0 in range(0, n, rows_per_block):
        R = slice(r0, min(r0 + rows_per_block, n))
        inter[R], h = _block_terms(f, R, B, hull)
        if hull:
            hull_area[R] = h
    return inter, hull_area


# ---------------------------------------------------------------------------------------------
# engines: compiled (numba) when available, this module's NumPy code as the reference and fallback
# ---------------------------------------------------------------------------------------------
@functools.cache
def _import_numba_overlaps():
    """The compiled kernel :func:`reidmot.geometry._iou_numba.overlaps`, or ``None`` when numba is absent
    (imported on first use: importing numba costs a few hundred ms)."""
    try:
        from reidmot.geometry._iou_numba import overlaps
    except ModuleNotFoundError:
        return None
    except ImportError as exc:  # installed but unusable (e.g. built for another NumPy)
        from reidmot.log import get_logger

        get_logger(__name__).warning(f"numba is installed but cannot be imported ({exc}); using the NumPy overlap "
                                     "engine")
        return None
    return overlaps


def numba_enabled() -> bool:
    """Whether the compiled kernels are used: numba importable and ``REIDMOT_NO_NUMBA`` unset (or ``0``).

    The variable is read on every call, so that a process can compare both engines."""
    return os.environ.get(NO_NUMBA_ENV, "") in ("", "0") and _import_numba_overlaps() is not None


def _numba_overlaps():
    return _import_numba_overlaps() if os.environ.get(NO_NUMBA_ENV, "") in ("", "0") else None


def overlap_engine() -> str:
    """``"numba"`` or ``"numpy"``: the engine the box overlap functions use by default."""
    return "numba" if numba_enabled() else "numpy"


_MODES = {"bev": 0, "iou": 1, "giou": 2}


def _dispatch(boxes_a, boxes_b, kind: str, engine: str | None) -> np.ndarray:
    if engine not in (None, "numba", "numpy"):
        raise ValueError(f"engine must be 'numba', 'numpy' or None, got {engine!r}")
    a, b = as_boxes(boxes_a), as_boxes(boxes_b)
    if len(a) == 0 or len(b) == 0:
        return np.zeros((len(a), len(b)))
    kernel = None if engine == "numpy" else _numba_overlaps()
    if kernel is None:
        if engine == "numba":
            raise ImportError(f"engine='numba' needs numba installed and {NO_NUMBA_ENV} unset")
        if kind == "bev":
            return _bev_iou_numpy(a, b)
        return _overlaps(a, b, generalized=kind == "giou")
    return kernel(np.ascontiguousarray(a), np.ascontiguousarray(b), _MODES[kind], float(_SHIFT[0]), float(_SHIFT[1]))


def _bev_iou_numpy(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    inter = _bev_terms(a, b, hull=False)[0]
    area_a = (a[:, 4] * a[:, 5])[:, None]
    area_b = b[:, 4] * b[:, 5]
    return inter / np.maximum(area_a + area_b - inter, _EPS)


def _overlaps(a: np.ndarray, b: np.ndarray, generalized: bool) -> np.ndarray:
    """The NumPy engine's 3D IoU / GIoU of non-empty box arrays ``(n, 7)``, ``(m, 7)``."""
    inter_bev, hull_bev = _bev_terms(a, b, hull=generalized)
    # height intervals [y - h, y] (y down): overlap = min(bottoms) - max(tops) (negative when apart);
    # the union of the two intervals then spans h_a + h_b - overlap
    overlap = np.minimum(a[:, 1:2], b[:, 1]) - np.maximum((a[:, 1] - a[:, 6])[:, None], b[:, 1] - b[:, 6])
    inter = inter_bev * np.maximum(overlap, 0.0)
    union = (a[:, 4] * a[:, 5] * a[:, 6])[:, None] + b[:, 4] * b[:, 5] * b[:, 6] - inter
    iou = inter / np.maximum(union, _EPS)
    if not generalized:
        return iou
    enclose = hull_bev * (a[:, 6:7] + b[:, 6] - overlap)
    # I/U - (C - U)/C = I/U + U/C - 1
    return iou + union / np.maximum(enclose, _EPS) - 1.0


def bev_iou(boxes_a, boxes_b, engine: str | None = None) -> np.ndarray:
    """Pairwise IoU of the rotated bird's-eye-view footprints, ``(n, m)``.

    ``engine``: ``None`` (numba when available, else NumPy), ``"numba"`` or ``"numpy"`` (the reference);
    the same for :func:`box3d_iou` and :func:`box3d_giou`."""
    return _dispatch(boxes_a, boxes_b, "bev", engine)


def box3d_iou(boxes_a, boxes_b, engine: str | None = None) -> np.ndarray:
    """Pairwise 3D IoU of yaw-rotated boxes, ``(n, m)`` in ``[0, 1]``."""
    return _dispatch(boxes_a, boxes_b, "iou", engine)


def box3d_giou(boxes_a, boxes_b, engine: str | None = None) -> np.ndarray:
    """Pairwise 3D generalized IoU (AB3DMOT's ``giou_3d``), ``(n, m)`` in ``(-1, 1]``."""
    return _dispatch(boxes_a, boxes_b, "giou", engine)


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
    "numba_enabled",
    "overlap_engine",
    "polygon_intersection_area",
    "_shoelace",
]
