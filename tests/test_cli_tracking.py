"""End-to-end tests of ``reidmot track``, ``eval`` and ``run`` on a tiny synthetic KITTI layout."""

from __future__ import annotations

import json

import pytest
from helpers_synth import make_dataset

from reidmot.cli import main


@pytest.fixture
def synth(tmp_path):
    return make_dataset(tmp_path / "kitti", frames=30, people=3)


def test_track_then_eval(synth, tmp_path, capsys):
    root, det = synth
    out = tmp_path / "res"
    rc = main(["track", "--kitti-root", str(root), "--detections", str(det), "--split", "0000",
               "--preset", "paper", "--set", "min_hits=2", "--out", str(out), "--no-progress"])
    assert rc == 0
    text = capsys.readouterr().out
    assert "frames/s" in text
    assert (out / "data" / "0000.txt").is_file() and (out / "config.yaml").is_file()
    timing = json.loads((out / "timing.json").read_text())
    assert timing["frames"] == 30 and timing["tracker_fps"] > 0
    rc = main(["eval", "--results", str(out), "--kitti-root", str(root), "--split", "0000"])
    assert rc == 0
    metrics = json.loads((out / "metrics.json").read_text())["pedestrian"]["COMBINED"]
    assert metrics["HOTA"] > 50 and metrics["IDSW"] <= 2
    assert "HOTA" in capsys.readouterr().out
    assert (out / "metrics.csv").read_text().startswith("sequence,HOTA")


def test_run_and_resume(synth, tmp_path, capsys):
    root, det = synth
    out = tmp_path / "res"
    args = ["run", "--kitti-root", str(root), "--detections", str(det), "--split", "0000",
            "--preset", "ab3dmot", "--out", str(out), "--no-progress"]
    assert main(args) == 0
    first = (out / "data" / "0000.txt").read_bytes()
    assert main([*args, "--resume"]) == 0
    assert (out / "data" / "0000.txt").read_bytes() == first  # deterministic, resumable
    mtime = (out / "data" / "0000.txt").stat().st_mtime_ns
    assert main([*args, "--resume"]) == 0
    assert (out / "data" / "0000.txt").stat().st_mtime_ns == mtime  # skipped: same config, same inputs
    det_file = det / "0000.txt"
    det_file.write_text("\n".join(det_file.read_text().splitlines()[:20]) + "\n")  # the detections changed
    assert main([*args, "--resume"]) == 0
    assert (out / "data" / "0000.txt").read_bytes() != first  # re-tracked
    assert "COMBINED" in capsys.readouterr().out


def test_clear_errors(synth, tmp_path, capsys):
    root, det = synth
    assert main(["track", "--kitti-root", str(tmp_path / "nope"), "--detections", str(det),
                 "--out", str(tmp_path / "o"), "--no-progress"]) == 2
    assert "KITTI tracking root not found" in capsys.readouterr().err
    assert main(["track", "--kitti-root", str(root), "--detections", str(det), "--split", "0007",
                 "--out", str(tmp_path / "o"), "--no-progress"]) == 2
    assert "sequence 0007 not found" in capsys.readouterr().err
    bad = tmp_path / "baddet"
    bad.mkdir()
    (bad / "0000.txt").write_text("0,1,1,2,3,4,5.0,1.7,0.6,0.8,1.0,1.6,12.0,0.1,0\n0,1,1,2,3,4,5.0,1.7,0.0,0.8,1,1.6,12,0.1,0\n")
    assert main(["track", "--kitti-root", str(root), "--detections", str(bad), "--split", "0000",
                 "--out", str(tmp_path / "o"), "--no-progress"]) == 2
    err = capsys.readouterr().err
    assert "0000.txt:2: field 'w'" in err
    (bad / "0000.txt").write_text("500,1,1,2,3,4,5.0,1.7,0.6,0.8,1.0,1.6,12.0,0.1,0\n")
    assert main(["track", "--kitti-root", str(root), "--detections", str(bad), "--split", "0000",
                 "--out", str(tmp_path / "o"), "--no-progress"]) == 2
    assert "beyond the sequence's last frame" in capsys.readouterr().err


def test_short_pose_file_is_an_error(synth, tmp_path, capsys):
    root, det = synth
    poses = tmp_path / "poses"
    poses.mkdir()
    (poses / "0000.txt").write_text("1 0 0 0 0 1 0 0 0 0 1 0\n" * 10)
    assert main(["track", "--kitti-root", str(root), "--detections", str(det), "--split", "0000", "--preset", "default",
                 "--poses", str(poses), "--out", str(tmp_path / "o"), "--no-progress"]) == 2
    assert "10 poses for the 30 frames of sequence 0000" in capsys.readouterr().err


# ------------------------------------------------------------------ review fixes: per-class settings seams
def test_per_class_appearance_override_gets_embeddings(synth, tmp_path, capsys):
    """A base geometry-only preset with ``Pedestrian.association=two_step``: the class uses appearance, so
    --reid-model must feed it (it was reported as 'not used' and no embedding was computed)."""
    root, det = synth
    out = tmp_path / "res"
    rc = main(["track", "--kitti-root", str(root), "--detections", str(det), "--split", "0000", "--preset", "paper",
               "--set", "Pedestrian.association=two_step", "--reid-model", "color_histogram", "--out", str(out),
               "--no-progress"])
    assert rc == 0
    assert "is not used" not in capsys.readouterr().err
    state = json.loads((out / "state.json").read_text())["sequences"]["0000"]
    assert "appearance" in state and state["appearance"]["frames_with_detections"] > 0


def test_per_class_emb_threshold_auto_is_resolved(synth, tmp_path, capsys):
    """``Pedestrian.emb_threshold=auto`` is resolved from the calibration like the base field (it reached the
    Tracker unresolved and was refused there)."""
    import yaml

    root, det = synth
    cal = tmp_path / "hist.calibration.json"
    cal.write_text(json.dumps({"threshold": 0.625}))
    out = tmp_path / "res"
    rc = main(["track", "--kitti-root", str(root), "--detections", str(det), "--split", "0000", "--preset", "paper",
               "--assoc", "two_step", "--set", "Pedestrian.emb_threshold=auto", "--reid-model", "color_histogram",
               "--reid-calibration", str(cal), "--out", str(out), "--no-progress"])
    assert rc == 0, capsys.readouterr().err
    saved = yaml.safe_load((out / "config.yaml").read_text())["tracker"]
    assert saved["per_class"]["Pedestrian"]["emb_threshold"] == 0.625 and saved["emb_threshold"] == 0.9
    assert "emb_threshold auto -> 0.6250" in capsys.readouterr().out


def test_paired_study_resolves_emb_threshold_auto(synth, tmp_path):
    """reidmot.study.paired ran configs with emb_threshold 'auto' unresolved (refused by the Tracker mid-study)."""
    from reidmot.online.appearance import AppearanceSettings
    from reidmot.online.run import RunSettings
    from reidmot.study.paired import per_sequence_metrics
    from reidmot.tracking.config import get_preset

    root, det = synth
    cal = tmp_path / "hist.calibration.json"
    cal.write_text(json.dumps({"threshold": 0.625}))
    app = AppearanceSettings(model="color_histogram", calibration=str(cal))
    cfg = get_preset("paper").replace(association="two_step", emb_threshold="auto", min_hits=1)
    res = per_sequence_metrics({"s": RunSettings(kitti_root=str(root), detections=str(det), split="0000")},
                               {"two_step": cfg}, tmp_path / "runs", app, log=lambda s: None)
    assert set(res["two_step"]) == {"s/0000"}
    saved = (tmp_path / "runs" / "s" / "two_step" / "config.yaml").read_text()
    assert "emb_threshold: 0.625" in saved
