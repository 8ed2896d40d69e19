"""Pairwise IoU3D / GIoU3D / BEV IoU of rotated boxes, checked against a shapely reference.

These are the tests of the NumPy engine (the reference; forced for the whole module with
``REIDMOT_NO_NUMBA=1``; the numba engine is checked against it in ``test_geometry_iou_numba.py``).
Both code paths are exercised: the all-against-all table of small matrices and the row-blocked
A-vs-B / B-vs-A tables of large ones (forced with ``monkeypatch`` on the size thresholds).
"""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from reidmot.geometry import iou
from reidmot.geometry.boxes import bev_corners
from reidmot.geometry.iou import bev_iou, box3d_giou, box3d_iou, convex_hull_area, polygon_intersection_area

shapely = pytest.importorskip("shapely")
from shapely.geometry import MultiPoint, Polygon  # noqa: E402

# the box functions move B by 1e-9 m to break ties (simulation of simplicity): results are exact
# to about 1e-9 × the perimeter
ATOL = 1e-7


def reference(a: np.ndarray, b: np.ndarray):
    """Per-pair shapely BEV intersection and hull areas, then the 3D IoU / GIoU / BEV IoU."""
    ca, cb = bev_corners(a), bev_corners(b)
    n, m = len(a), len(b)
    iou3, giou3, biou = np.zeros((n, m)), np.zeros((n, m)), np.zeros((n, m))
    for i in range(n):
        pa = Polygon(ca[i])
        for j in range(m):
            pb = Polygon(cb[j])
            inter = pa.intersection(pb).area
            hull = pa.union(pb).convex_hull.area
            top_a, bot_a, top_b, bot_b = a[i, 1] - a[i, 6], a[i, 1], b[j, 1] - b[j, 6], b[j, 1]
            h_ov = max(0.0, min(bot_a, bot_b) - max(top_a, top_b))
            h_un = max(bot_a, bot_b) - min(top_a, top_b)
            inter3 = inter * h_ov
            union3 = a[i, 4] * a[i, 5] * a[i, 6] + b[j, 4] * b[j, 5] * b[j, 6] - inter3
            iou3[i, j] = inter3 / union3
            giou3[i, j] = inter3 / union3 - (hull * h_un - union3) / (hull * h_un)
            biou[i, j] = inter / (pa.area + pb.area - inter)
    return iou3, giou3, biou


def check(a, b):
    a, b = np.asarray(a, dtype=float).reshape(-1, 7), np.asarray(b, dtype=float).reshape(-1, 7)
    r_iou, r_giou, r_bev = reference(a, b)
    np.testing.assert_allclose(box3d_iou(a, b), r_iou, atol=ATOL)
    np.testing.assert_allclose(box3d_giou(a, b), r_giou, atol=ATOL)
    np.testing.assert_allclose(bev_iou(a, b), r_bev, atol=ATOL)


@pytest.fixture(scope="module", autouse=True)
def numpy_engine():
    """Every test here runs the NumPy engine."""
    with pytest.MonkeyPatch.context() as mp:
        mp.setenv(iou.NO_NUMBA_ENV, "1")
        assert iou.overlap_engine() == "numpy"
        yield


@pytest.fixture(params=["small", "large"])
def path(request, monkeypatch):
    """Run a test on the all-against-all table (small) or on row blocks of 3 pairs (large)."""
    if request.param == "small":
        monkeypatch.setattr(iou, "_SMALL_PAIRS", 10**9)
    else:
        monkeypatch.setattr(iou, "_SMALL_PAIRS", 0)
        monkeypatch.setattr(iou, "_MAX_PAIRS_PER_BLOCK", 3)
    return request.param


coord = st.floats(-4.0, 4.0)
size = st.floats(0.2, 3.0)
yaw = st.floats(-4.0, 4.0)
box = st.tuples(coord, st.floats(-1.0, 1.0), coord, yaw, size, size, size)


@settings(max_examples=40, deadline=None)
@given(st.lists(box, min_size=1, max_size=4), st.lists(box, min_size=1, max_size=5))
def test_random_boxes_match_shapely_small_path(a, b):
    check(a, b)


@settings(max_examples=25, deadline=None)
@given(st.lists(box, min_size=1, max_size=4), st.lists(box, min_size=1, max_size=5))
def test_random_boxes_match_shapely_large_path(a, b):
    old = iou._SMALL_PAIRS, iou._MAX_PAIRS_PER_BLOCK
    iou._SMALL_PAIRS, iou._MAX_PAIRS_PER_BLOCK = 0, 3
    try:
        check(a, b)
    finally:
        iou._SMALL_PAIRS, iou._MAX_PAIRS_PER_BLOCK = old


@settings(max_examples=20, deadline=None)
@given(box, st.floats(-3.2, 3.2), st.floats(-0.5, 0.5))
def test_copies_of_a_box_rotated_and_slid_along_an_axis(b0, turn, slide):
    """Identical, rotated by multiples of 90° (same footprint when square) and collinear copies."""
    b0 = np.array(b0)
    c, s = np.cos(b0[3]), np.sin(b0[3])
    moved = b0.copy()
    moved[[0, 2]] += slide * b0[4] * np.array([c, -s])  # slide along its own length: collinear edges
    flipped = b0.copy()
    flipped[3] += np.pi  # the same footprint
    check(b0, np.stack([b0, moved, flipped]))


def test_explicit_cases(path):
    a = np.array([10.0, 1.0, 30.0, 0.0, 2.0, 1.0, 1.5])
    cases = {
        "identical": (a, 1.0, 1.0),
        "touching side by side": (a + [2, 0, 0, 0, 0, 0, 0], 0.0, None),
        "touching, turned by π": (a + [2, 0, 0, np.pi, 0, 0, 0], 0.0, None),
        "touching end to end": (a + [0, 0, 1, 0, 0, 0, 0], 0.0, None),
        "corner contact": (a + [2, 0, 1, 0, 0, 0, 0], 0.0, None),
        "rotated identical": (np.array([10.0, 1.0, 30.0, 0.7, 2.0, 1.0, 1.5]), None, None),
        "half, collinear edges": (a + [1, 0, 0, 0, 0, 0, 0], 1 / 3, 1 / 3),
        "contained, sharing an edge": (np.array([10.5, 1.0, 30.0, 0.0, 1.0, 1.0, 1.5]), 0.5, 0.5),
        "square footprint turned 90°": (np.array([10.0, 1.0, 30.0, np.pi / 2, 1.0, 2.0, 1.5]), 1.0, 1.0),
        "contained": (np.array([10.1, 0.9, 30.1, 0.3, 0.5, 0.4, 1.0]), None, None),
        "disjoint": (np.array([20.0, 1.0, 30.0, 0.3, 2.0, 1.0, 1.5]), 0.0, None),
        "height-only overlap (above)": (a + [0, -3, 0, 0, 0, 0, 0], 0.0, None),
    }
    for name, (b, want_iou, want_giou) in cases.items():
        check(a if name != "rotated identical" else b, b)
        aa = a if name != "rotated identical" else b
        got_iou, got_giou = box3d_iou(aa, b)[0, 0], box3d_giou(aa, b)[0, 0]
        if want_iou is not None:
            assert got_iou == pytest.approx(want_iou, abs=ATOL), name
        if want_giou is not None:
            assert got_giou == pytest.approx(want_giou, abs=ATOL), name
    # same BEV footprint, stacked in height: IoU 0, GIoU = -(gap) / (extent)
    above = a + [0, -2.5, 0, 0, 0, 0, 0]  # spans y in [-3, -1.5] vs [-0.5, 1]
    assert bev_iou(a, above)[0, 0] == pytest.approx(1.0, abs=ATOL)
    assert box3d_iou(a, above)[0, 0] == pytest.approx(0.0, abs=ATOL)
    assert box3d_giou(a, above)[0, 0] == pytest.approx(-1.0 / 4.0, abs=ATOL)
    assert box3d_giou(a, a)[0, 0] == pytest.approx(1.0, abs=ATOL)


def test_shapes_empty_and_symmetry(path):
    rng = np.random.default_rng(0)
    a = np.column_stack([rng.uniform(-3, 3, 6), rng.uniform(0, 1, 6), rng.uniform(5, 9, 6),
                         rng.uniform(-3, 3, 6), rng.uniform(0.4, 2, (6, 3))])
    b = a[:4] + rng.normal(0, 0.3, (4, 7)) * [1, 0.1, 1, 1, 0, 0, 0]
    g = box3d_giou(a, b)
    assert g.shape == (6, 4)
    np.testing.assert_allclose(g, box3d_giou(b, a).T, atol=ATOL)
    assert box3d_giou(a[:0], b).shape == (0, 4) and bev_iou(a, b[:0]).shape == (6, 0)
    assert np.all(box3d_iou(a, b) >= 0) and np.all(box3d_iou(a, b) <= 1 + ATOL)
    assert np.all(g > -1) and np.all(g <= 1 + ATOL)
    assert box3d_giou(a[0], b[0]).shape == (1, 1)  # a single box is a (1, 7) set


def test_many_boxes_blocked_equals_small_path(monkeypatch):
    rng = np.random.default_rng(1)
    a = np.column_stack([rng.uniform(-8, 8, 30), rng.uniform(0, 1, 30), rng.uniform(5, 20, 30),
                         rng.uniform(-3, 3, 30), rng.uniform(0.4, 3, (30, 3))])
    b = a[::-1][:25] + rng.normal(0, 0.5, (25, 7)) * [1, 0.1, 1, 1, 0, 0, 0]
    monkeypatch.setattr(iou, "_SMALL_PAIRS", 10**9)
    small = box3d_giou(a, b)
    monkeypatch.setattr(iou, "_SMALL_PAIRS", 0)
    monkeypatch.setattr(iou, "_MAX_PAIRS_PER_BLOCK", 50)  # 2 rows per block: 15 blocks
    np.testing.assert_allclose(box3d_giou(a, b), small, atol=1e-12)
    r_iou, r_giou, _ = reference(a[:8], b[:8])
    np.testing.assert_allclose(small[:8, :8], r_giou, atol=ATOL)


# --------------------------------------------------------------------------- general polygons
def _quads(rng, k):
    boxes = np.column_stack([rng.uniform(-2, 2, k), np.zeros(k), rng.uniform(-2, 2, k),
                             rng.uniform(-3.2, 3.2, k), rng.uniform(0.3, 3, k), rng.uniform(0.3, 3, k), np.ones(k)])
    return bev_corners(boxes)


def test_polygon_intersection_area_matches_shapely_and_is_exact_on_contacts():
    rng = np.random.default_rng(2)
    pa, pb = _quads(rng, 60), _quads(rng, 60)
    want = [Polygon(x).intersection(Polygon(y)).area for x, y in zip(pa, pb, strict=True)]
    np.testing.assert_allclose(polygon_intersection_area(pa, pb), want, atol=1e-12)
    assert polygon_intersection_area(pa[:, None], pb[None, :5]).shape == (60, 5)  # broadcasting
    sq = np.array([[0.0, 0.0], [1.0, 0.0], [1.0, 1.0], [0.0, 1.0]]) + 100.0
    tri = np.array([[0.0, 0.0], [2.0, 0.0], [0.0, 2.0]]) + 100.0
    assert polygon_intersection_area(sq, sq) == pytest.approx(1.0, abs=1e-12)  # identical
    assert polygon_intersection_area(sq, sq + [1, 0]) == pytest.approx(0.0, abs=1e-12)  # touching
    assert polygon_intersection_area(sq, sq + [1, 1]) == pytest.approx(0.0, abs=1e-12)  # corner
    assert polygon_intersection_area(sq, sq + [0.5, 0]) == pytest.approx(0.5, abs=1e-12)  # collinear
    assert polygon_intersection_area(sq, (sq - 100) * 0.5 + 100) == pytest.approx(0.25, abs=1e-12)  # shared corner
    assert polygon_intersection_area(tri, sq) == pytest.approx(1.0, abs=1e-12)  # k = 3 against k = 4
    assert polygon_intersection_area(sq, sq + [3, 0]) == 0.0  # disjoint
    assert polygon_intersection_area(np.zeros((0, 4, 2)), np.zeros((0, 4, 2))).shape == (0,)


def test_convex_hull_area_matches_shapely():
    rng = np.random.default_rng(3)
    pts = rng.normal(size=(40, 8, 2))
    pts[:10, 4] = pts[:10, 0]  # duplicates
    pts[10:20, 5] = 0.5 * (pts[10:20, 1] + pts[10:20, 2])  # collinear points
    want = [MultiPoint(p).convex_hull.area for p in pts]
    np.testing.assert_allclose(convex_hull_area(pts), want, atol=1e-12)
    corners = _quads(rng, 30).reshape(15, 8, 2)  # two rectangles per set, as for GIoU
    want = [MultiPoint(p).convex_hull.area for p in corners]
    np.testing.assert_allclose(convex_hull_area(corners), want, atol=1e-12)
    assert convex_hull_area(np.zeros((0, 8, 2))).shape == (0,)
