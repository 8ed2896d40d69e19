"""Regression: the presets reproduce the public AB3DMOT numbers on the real KITTI val split.

Reference (AB3DMOT's public implementation, PointRCNN Pedestrian detections, TrackEval 1.3.0,
combined over the 11 val sequences): see the README's table.
"""

from __future__ import annotations

import pytest

from reidmot.online.run import RunSettings, evaluate_run, track_run
from reidmot.tracking.config import get_preset

REFERENCE = {
    "ab3dmot": dict(HOTA=31.72, DetA=21.51, AssA=47.12, MOTA=-82.62, IDSW=194, IDF1=40.56),
    "ab3dmot_filtered": dict(HOTA=45.93, DetA=44.41, AssA=47.94, MOTA=57.69, IDSW=109, IDF1=68.43),
    "paper": dict(HOTA=37.28, DetA=30.39, AssA=45.84, MOTA=8.01, IDSW=88, IDF1=55.27),
}


@pytest.mark.shared
@pytest.mark.parametrize("preset", sorted(REFERENCE))
def test_presets_reproduce_ab3dmot(preset, shared_data, tmp_path):
    settings = RunSettings(
        kitti_root=str(shared_data / "kitti" / "tracking"),
        detections=str(shared_data / "kitti" / "detections" / "pointrcnn_Pedestrian"),
        split="val",
    )
    track_run(settings, get_preset(preset), tmp_path, progress=False)
    m = evaluate_run(tmp_path, settings.kitti_root, "val")["pedestrian"]["COMBINED"]
    ref = REFERENCE[preset]
    for k in ("HOTA", "DetA", "AssA", "MOTA", "IDF1"):
        assert m[k] == pytest.approx(ref[k], abs=0.05), k
    assert m["IDSW"] == ref["IDSW"]


@pytest.mark.shared
def test_default_preset_beats_every_reference_row(shared_data, tmp_path):
    settings = RunSettings(
        kitti_root=str(shared_data / "kitti" / "tracking"),
        detections=str(shared_data / "kitti" / "detections" / "pointrcnn_Pedestrian"),
        split="val",
        poses=str(shared_data / "kitti" / "poses" / "orbslam3"),
    )
    track_run(settings, get_preset("default"), tmp_path, progress=False)
    m = evaluate_run(tmp_path, settings.kitti_root, "val")["pedestrian"]["COMBINED"]
    assert m["HOTA"] > max(r["HOTA"] for r in REFERENCE.values()) + 0.3
    assert m["IDSW"] <= min(r["IDSW"] for r in REFERENCE.values())
