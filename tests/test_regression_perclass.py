"""Regression on the real KITTI val split: several classes in one pass (issue 15).

Reference rows: AB3DMOT's Car settings on the PointRCNN Car detections, measured with TrackEval 1.3.0 class car
(``../shared/data/README.md``: HOTA 69.76, DetA 64.59, AssA 75.64, MOTA 69.16, IDSW 28, IDF1 80.54), and today's
single-class ``ab3dmot`` Pedestrian row (``tests/test_regression_kitti.py``). The Cyclist row is reidmot's own
number (AB3DMOT's Cyclist settings, cyclist through the extended Kitti2DBox), pinned against regressions.
"""

from __future__ import annotations

import pytest

from reidmot.eval.kitti import evaluate_kitti
from reidmot.online.run import RunSettings, evaluate_run, track_run
from reidmot.tracking.config import get_preset

AB3DMOT_ROWS = {
    "car": dict(HOTA=69.76, DetA=64.59, AssA=75.64, MOTA=69.16, IDSW=28, IDF1=80.54),
    "pedestrian": dict(HOTA=31.72, DetA=21.51, AssA=47.12, MOTA=-82.62, IDSW=194, IDF1=40.56),
    "cyclist": dict(HOTA=46.64, DetA=34.35, AssA=63.40, MOTA=-46.36, IDSW=6, IDF1=47.97),
}


def _check(m, ref):
    for k in ("HOTA", "DetA", "AssA", "MOTA", "IDF1"):
        assert m[k] == pytest.approx(ref[k], abs=0.05), k
    assert m["IDSW"] == ref["IDSW"]


@pytest.fixture(scope="module")
def ab3dmot_three_classes(shared_data, tmp_path_factory):
    dets = shared_data / "kitti" / "detections"
    for c in ("Car", "Pedestrian", "Cyclist"):
        if not (dets / f"pointrcnn_{c}").is_dir():
            pytest.skip(f"no PointRCNN {c} detections in {dets}")
    out = tmp_path_factory.mktemp("ab3dmot_3cls")
    settings = RunSettings(kitti_root=str(shared_data / "kitti" / "tracking"), detections=str(dets), split="val",
                           classes=("Car", "Pedestrian", "Cyclist"))
    track_run(settings, get_preset("ab3dmot"), out, progress=False, log=lambda _m: None)
    metrics = evaluate_run(out, settings.kitti_root, "val", classes=("car", "pedestrian", "cyclist"))
    return out, settings, metrics


@pytest.mark.shared
@pytest.mark.parametrize("cls", sorted(AB3DMOT_ROWS))
def test_ab3dmot_three_classes_in_one_pass(ab3dmot_three_classes, cls):
    _, _, metrics = ab3dmot_three_classes
    _check(metrics[cls]["COMBINED"], AB3DMOT_ROWS[cls])


@pytest.mark.shared
def test_extended_route_equals_official_on_real_cars_and_pedestrians(ab3dmot_three_classes, shared_data):
    """The route that evaluates cyclists gives exactly TrackEval's official numbers when car and pedestrian
    go through it (per sequence and combined)."""
    out, settings, metrics = ab3dmot_three_classes
    from reidmot.data.kitti import KittiTracking
    from reidmot.online.run import sequence_lengths

    kitti = KittiTracking(settings.kitti_root)
    routed = evaluate_kitti(out / "data", kitti.split_root / "label_02", sequence_lengths(kitti, "val"),
                            classes=("car", "pedestrian"), route_extended=True)
    assert routed["car"] == metrics["car"] and routed["pedestrian"] == metrics["pedestrian"]


@pytest.mark.shared
def test_default_three_classes_with_poses(shared_data, tmp_path):
    """default with ORB-SLAM3 poses, three classes in one pass: cars at least as good as today's single-class
    default on cars (HOTA 75.06, IDSW 7), pedestrians today's default row (HOTA 47.18, IDSW 55)."""
    dets = shared_data / "kitti" / "detections"
    if not all((dets / f"pointrcnn_{c}").is_dir() for c in ("Car", "Pedestrian", "Cyclist")):
        pytest.skip(f"no per-class PointRCNN detections in {dets}")
    settings = RunSettings(kitti_root=str(shared_data / "kitti" / "tracking"), detections=str(dets), split="val",
                           classes=("Car", "Pedestrian", "Cyclist"), poses=str(shared_data / "kitti" / "poses" / "orbslam3"))
    track_run(settings, get_preset("default"), tmp_path, progress=False, log=lambda _m: None)
    m = evaluate_run(tmp_path, settings.kitti_root, "val", classes=("car", "pedestrian", "cyclist"))
    car, ped, cyc = (m[c]["COMBINED"] for c in ("car", "pedestrian", "cyclist"))
    assert car["HOTA"] >= 75.06 - 0.005 and car["IDSW"] <= 7
    _check(ped, dict(HOTA=47.18, DetA=45.14, AssA=49.51, MOTA=59.50, IDSW=55, IDF1=72.66))
    _check(cyc, dict(HOTA=71.50, DetA=64.97, AssA=78.89, MOTA=70.47, IDSW=1, IDF1=85.06))
