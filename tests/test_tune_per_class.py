"""Review fix: ``reidmot tune`` tracked every candidate with the base fields only, while ``reidmot run`` tracks each
class with ``config.for_class(c)``: a Pedestrian override (or per-class appearance) was ignored while tuning, so
the tuned value was chosen for a different tracker than the one it is then run with."""

from __future__ import annotations

from helpers_synth import make_dataset

from reidmot.online.run import RunSettings, evaluate_run, track_run
from reidmot.online.tune import tune_thresholds
from reidmot.tracking.config import get_preset


def test_tune_scores_the_tracker_that_run_uses(tmp_path):
    root, det = make_dataset(tmp_path / "kitti", frames=25, people=3, seed=2, miss=0.0)
    settings = RunSettings(kitti_root=str(root), detections=str(det), split="0000")
    cfg = get_preset("ab3dmot").with_class_override("Pedestrian", birth_min_score=1e6)  # no track is born
    res = tune_thresholds(settings, cfg, tmp_path / "tune", values=[None], evaluated_split=None)
    track_run(settings, cfg, tmp_path / "run", progress=False, log=lambda s: None)
    run_hota = evaluate_run(tmp_path / "run", str(root), "0000")["pedestrian"]["COMBINED"]["HOTA"]
    assert res["best_metric"] == run_hota
    base = tune_thresholds(settings, get_preset("ab3dmot"), tmp_path / "tune_base", values=[None], evaluated_split=None)
    assert base["best_metric"] > run_hota  # the override matters: the test tells the two trackers apart


def test_tune_refuses_a_field_a_tracked_class_overrides(tmp_path):
    """Every candidate replaces the base field; a Pedestrian override of that field would win over all of them
    (the same score for every candidate, a 'best' value that changes nothing)."""
    import pytest

    root, det = make_dataset(tmp_path / "kitti", frames=5, people=1, seed=2)
    settings = RunSettings(kitti_root=str(root), detections=str(det), split="0000")
    cfg = get_preset("ab3dmot").with_class_override("Pedestrian", output_min_score=1.0)
    with pytest.raises(ValueError, match="cannot tune output_min_score: class.*Pedestrian"):
        tune_thresholds(settings, cfg, tmp_path / "tune", values=[None, 2.0], evaluated_split=None)
    assert not (tmp_path / "tune").exists()
