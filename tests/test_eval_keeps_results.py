"""Evaluation never destroys results: a class the run did not track is an error naming the tracked classes, and
an evaluation other than the recorded one (some of the tracked classes) goes beside ``metrics.json``."""

from __future__ import annotations

import json

from helpers_synth import make_dataset
from test_perclass import _multi_dataset

from reidmot.cli import main


def _error_line(capsys) -> str:
    err = capsys.readouterr().err.strip()
    lines = [ln for ln in err.splitlines() if "error:" in ln]
    assert len(lines) == 1 and "Traceback" not in err, err
    return lines[0]


def test_an_untracked_class_is_an_error_and_metrics_json_is_untouched(tmp_path, capsys):
    root, det = make_dataset(tmp_path / "kitti", frames=25, people=3)
    out = tmp_path / "res"
    run = ["run", "--kitti-root", str(root), "--detections", str(det), "--split", "0000", "--preset", "paper",
           "--out", str(out), "--no-progress"]
    assert main(run) == 0
    before = (out / "metrics.json").read_bytes()
    assert json.loads(before)["pedestrian"]["COMBINED"]["HOTA"] > 50
    names = sorted(p.name for p in out.iterdir())
    for classes in ("car", "car,pedestrian", "cyclist"):
        capsys.readouterr()
        assert main(["eval", "--results", str(out), "--kitti-root", str(root), "--eval-classes", classes]) == 2
        line = _error_line(capsys)
        assert "not tracked by this run (it tracked pedestrian)" in line and str(out / "config.yaml") in line
        assert (out / "metrics.json").read_bytes() == before and sorted(p.name for p in out.iterdir()) == names
    # reidmot run refuses it before tracking anything
    other = tmp_path / "other"
    assert main([*run[:-3], "--out", str(other), "--no-progress", "--eval-classes", "car"]) == 2
    assert "it tracked pedestrian" in _error_line(capsys) and not other.exists()


def test_an_evaluation_of_some_tracked_classes_goes_beside_metrics_json(tmp_path, capsys):
    root, det = _multi_dataset(tmp_path / "kitti")
    out = tmp_path / "res"
    assert main(["run", "--kitti-root", str(root), "--detections", str(det), "--split", "0000", "--preset",
                 "ab3dmot", "--classes", "Car,Pedestrian", "--out", str(out), "--no-progress"]) == 0
    recorded = (out / "metrics.json").read_bytes()
    assert set(json.loads(recorded)) == {"car", "pedestrian"}
    assert main(["eval", "--results", str(out), "--kitti-root", str(root), "--eval-classes", "car"]) == 0
    assert "metrics-car.json" in capsys.readouterr().out
    assert (out / "metrics.json").read_bytes() == recorded  # the recorded evaluation is kept
    car = json.loads((out / "metrics-car.json").read_text())
    assert set(car) == {"car"} and car["car"] == json.loads(recorded)["car"]
    assert set(json.loads((out / "evaluators.json").read_text())) == {"car", "pedestrian"}
    assert main(["eval", "--results", str(out), "--kitti-root", str(root), "--eval-classes", "cyclist"]) == 2
    assert "it tracked car, pedestrian" in _error_line(capsys)
    assert main(["eval", "--results", str(out), "--kitti-root", str(root)]) == 0  # the recorded one: in place
    assert json.loads((out / "metrics.json").read_bytes()) == json.loads(recorded)
