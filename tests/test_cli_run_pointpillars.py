"""``reidmot run --detector pointpillars``: raw LiDAR scans → detections → tracks → metrics, end to end."""

from __future__ import annotations

import json

import pytest

from reidmot.cli import main

torch = pytest.importorskip("torch")


def test_run_with_pointpillars_on_simulated_scans(tmp_path, capsys):
    from reidmot.sim import simulate

    sim = simulate("crossing", 2, 0, tmp_path / "sim", images=False, lidar=True)
    out = tmp_path / "res"
    rc = main(["run", "--kitti-root", str(sim.root), "--split", str(sim.root / "evaluate_tracking.seqmap.sim"),
               "--detector", "pointpillars", "--allow-untrained", "--preset", "paper", "--out", str(out),
               "--no-progress"])
    assert rc == 0
    assert (out / "data" / "0000.txt").is_file()
    cfg = (out / "config.yaml").read_text()
    assert "pointpillars" in cfg
    m = json.loads((out / "metrics.json").read_text())["pedestrian"]["COMBINED"]
    assert "HOTA" in m  # random weights: the numbers mean nothing, the pipeline must run
    assert "COMBINED" in capsys.readouterr().out


def test_run_builds_the_detector_for_every_tracked_class(tmp_path, monkeypatch, capsys):
    """``--classes Car,Pedestrian --detector pointpillars``: the detector outputs both classes (its default
    keeps pedestrians only, which left the Car tracker without detections)."""
    import reidmot.detection.detector as det_mod

    seen = {}

    class Recorder:
        def __init__(self, **kw):
            seen.update(kw)
            raise ValueError("detector built")

    monkeypatch.setattr(det_mod, "PointPillarsDetector", Recorder)
    rc = main(["run", "--kitti-root", str(tmp_path), "--detector", "pointpillars", "--classes", "Car,Pedestrian",
               "--detector-backend", "torch", "--out", str(tmp_path / "o"), "--no-progress"])
    assert rc == 2 and "detector built" in capsys.readouterr().err
    assert tuple(seen["classes"]) == ("Car", "Pedestrian") and seen["backend"] == "torch"
