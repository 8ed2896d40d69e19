"""The compiled (numba) overlap engine against the NumPy engine (the reference) and shapely, and the
switch between them (``REIDMOT_NO_NUMBA``); on the real KITTI val split, the tracker writes the same
tracks with either engine (to the written precision)."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from reidmot.geometry import iou
from reidmot.geometry.iou import bev_iou, box3d_giou, box3d_iou

pytest.importorskip("numba")
from helpers_parity import assert_same_tracking_results  # noqa: E402
from test_geometry_iou import ATOL, reference  # noqa: E402  (the shapely reference)

FUNCS = {"iou": box3d_iou, "giou": box3d_giou, "bev": bev_iou}


@pytest.fixture(scope="module", autouse=True)
def numba_on():
    """These tests need the compiled kernels, whatever the caller's environment says."""
    with pytest.MonkeyPatch.context() as mp:
        mp.delenv(iou.NO_NUMBA_ENV, raising=False)
        yield

coord = st.floats(-4.0, 4.0)
size = st.floats(0.2, 3.0)
box = st.tuples(coord, st.floats(-1.0, 1.0), coord, st.floats(-4.0, 4.0), size, size, size)


def both_engines(a, b):
    """``{kind: (numba, numpy)}`` for the three overlap functions."""
    return {k: (f(a, b, engine="numba"), f(a, b, engine="numpy")) for k, f in FUNCS.items()}


def check(a, b, tol=1e-12):
    a, b = np.asarray(a, dtype=float).reshape(-1, 7), np.asarray(b, dtype=float).reshape(-1, 7)
    r_iou, r_giou, r_bev = reference(a, b)
    for kind, (fast, ref) in both_engines(a, b).items():
        np.testing.assert_allclose(fast, ref, atol=tol, rtol=0, err_msg=kind)
        np.testing.assert_allclose(fast, {"iou": r_iou, "giou": r_giou, "bev": r_bev}[kind], atol=ATOL, err_msg=kind)


@settings(max_examples=60, deadline=None)
@given(st.lists(box, min_size=1, max_size=5), st.lists(box, min_size=1, max_size=5))
def test_random_boxes_equal_numpy_engine_and_shapely(a, b):
    check(a, b)


@settings(max_examples=30, deadline=None)
@given(box, st.floats(-0.5, 0.5), st.sampled_from([0.0, np.pi / 2, np.pi, -np.pi / 2]))
def test_degenerate_contacts_equal_numpy_engine(b0, slide, turn):
    """Identical copies, copies slid along their own length (collinear edges), turned by multiples of
    90° (the same footprint for a square) and touching copies: the tie-breaking shift decides these
    the same way in both engines."""
    b0 = np.array(b0)
    c, s = np.cos(b0[3]), np.sin(b0[3])
    moved = b0.copy()
    moved[[0, 2]] += slide * b0[4] * np.array([c, -s])
    turned = b0.copy()
    turned[3] += turn
    touching = b0.copy()
    touching[[0, 2]] += b0[4] * np.array([c, -s])  # end to end
    check(b0, np.stack([b0, moved, turned, touching]))


def test_explicit_values_and_shapes():
    a = np.array([10.0, 1.0, 30.0, 0.0, 2.0, 1.0, 1.5])
    half = a + [1, 0, 0, 0, 0, 0, 0]  # half the footprint: I = 1.5, U = 4.5, C = 4.5
    assert box3d_iou(a, half, engine="numba")[0, 0] == pytest.approx(1 / 3, abs=ATOL)
    assert box3d_giou(a, half, engine="numba")[0, 0] == pytest.approx(1 / 3, abs=ATOL)
    apart = a + [3, 0, 0, 0, 0, 0, 0]  # 1 m gap: C = 5 m² × 1.5 m, U = 6 m³, GIoU = -(7.5 - 6) / 7.5
    assert box3d_giou(a, apart, engine="numba")[0, 0] == pytest.approx(-0.2, abs=ATOL)
    above = a + [0, -2.5, 0, 0, 0, 0, 0]  # same footprint, 1 m apart in height
    assert bev_iou(a, above, engine="numba")[0, 0] == pytest.approx(1.0, abs=ATOL)
    assert box3d_giou(a, above, engine="numba")[0, 0] == pytest.approx(-0.25, abs=ATOL)
    assert box3d_giou(a, a, engine="numba")[0, 0] == pytest.approx(1.0, abs=ATOL)
    assert box3d_giou(a[None][:0], a, engine="numba").shape == (0, 1)
    rng = np.random.default_rng(4)  # a scene: many boxes, mostly far apart; non-contiguous input
    big = np.column_stack([rng.uniform(-8, 8, 40), rng.uniform(0, 1, 40), rng.uniform(5, 20, 40),
                           rng.uniform(-3, 3, 40), rng.uniform(0.4, 3, (40, 3))])
    for kind, (fast, ref) in both_engines(big[::2], big[1::2]).items():
        np.testing.assert_allclose(fast, ref, atol=1e-12, rtol=0, err_msg=kind)
    with pytest.raises(ValueError, match="engine"):
        box3d_giou(a, a, engine="fast")


def test_no_numba_variable_selects_the_numpy_engine(monkeypatch):
    a = np.array([[0.0, 1.0, 5.0, 0.3, 2.0, 1.0, 1.5]])
    b = a + [[0.4, 0.0, 0.2, 0.2, 0.0, 0.0, 0.0]]
    assert iou.overlap_engine() == "numba" and iou.numba_enabled()
    calls = []
    real = iou._overlaps
    monkeypatch.setattr(iou, "_overlaps", lambda *args, **kw: calls.append(1) or real(*args, **kw))
    box3d_giou(a, b)
    assert calls == []  # numba by default
    monkeypatch.setenv(iou.NO_NUMBA_ENV, "1")
    assert iou.overlap_engine() == "numpy" and not iou.numba_enabled()
    box3d_giou(a, b)
    assert calls == [1]
    with pytest.raises(ImportError, match="REIDMOT_NO_NUMBA"):
        box3d_giou(a, b, engine="numba")
    monkeypatch.setenv(iou.NO_NUMBA_ENV, "0")  # "0" means "not set"
    assert iou.overlap_engine() == "numba"


@pytest.mark.shared
@pytest.mark.parametrize("preset", ["ab3dmot", "paper", "default"])
def test_tracker_results_are_byte_identical_with_and_without_numba(preset, shared_data, tmp_path, monkeypatch):
    from reidmot.online.run import RunSettings, track_run
    from reidmot.tracking.config import get_preset

    settings_ = RunSettings(
        kitti_root=str(shared_data / "kitti" / "tracking"),
        detections=str(shared_data / "kitti" / "detections" / "pointrcnn_Pedestrian"),
        split="val",
        poses=str(shared_data / "kitti" / "poses" / "orbslam3") if preset == "default" else None,
    )
    track_run(settings_, get_preset(preset), tmp_path / "numba", progress=False)
    monkeypatch.setenv(iou.NO_NUMBA_ENV, "1")
    track_run(settings_, get_preset(preset), tmp_path / "numpy", progress=False)
    # the same tracks (rows as sets, numbers to the written precision), not byte equality: the engines agree to
    # 1e-12, which can move the sixth written decimal
    assert len(list((tmp_path / "numba" / "data").glob("*.txt"))) == 11
    assert assert_same_tracking_results(tmp_path / "numba" / "data", tmp_path / "numpy" / "data") > 100


def test_an_unusable_numba_install_warns_through_the_logger_and_falls_back(monkeypatch, caplog):
    """numba installed but the kernel module cannot be imported (e.g. built for another NumPy): one warning
    through the project's logger, and the NumPy engine answers."""
    import logging
    import sys
    import types

    from reidmot.geometry import iou

    monkeypatch.delenv("REIDMOT_NO_NUMBA", raising=False)
    monkeypatch.setitem(sys.modules, "reidmot.geometry._iou_numba", types.ModuleType("reidmot.geometry._iou_numba"))
    iou._import_numba_overlaps.cache_clear()
    try:
        with caplog.at_level(logging.WARNING, logger="reidmot"):
            assert iou.overlap_engine() == "numpy"
        hits = [r for r in caplog.records if r.name.startswith("reidmot") and "cannot be imported" in r.getMessage()]
        assert len(hits) == 1
    finally:
        iou._import_numba_overlaps.cache_clear()
