"""The pedestrian PointPillars shipped in the package: its provenance record and its AP on held-out scans."""

from __future__ import annotations

import hashlib
import json

import numpy as np
import pytest

torch = pytest.importorskip("torch")

from reidmot.detection.detector import PointPillarsDetector  # noqa: E402
from reidmot.detection.shipped import SHIPPED_CHECKPOINT, SHIPPED_NAME, shipped_provenance  # noqa: E402


def test_shipped_provenance_matches_the_file():
    """The record beside the weights names the file's hash, the training command, seeds disjoint from every
    study/test seed, and the commit; the checkpoint is a trained reidmot checkpoint without optimiser state."""
    prov = shipped_provenance()
    assert prov["sha256"] == hashlib.sha256(SHIPPED_CHECKPOINT.read_bytes()).hexdigest()
    assert "reidmot" in prov["command"] and "detect train" in prov["command"]
    assert len(prov["commit"]) == 40
    study = set(range(100, 110)) | {200, 201, 202} | set(range(300, 400))
    used = set(prov["seeds"]["train"]) | set(prov["seeds"]["validation"]) | set(prov["seeds"]["heldout"])
    assert used and not used & study
    assert not set(prov["seeds"]["train"]) & (set(prov["seeds"]["validation"]) | set(prov["seeds"]["heldout"]))
    ckpt = torch.load(SHIPPED_CHECKPOINT, map_location="cpu", weights_only=True)
    assert ckpt["optimizer_state"] is None and int(ckpt["model_state"]["global_step"]) > 0
    assert SHIPPED_CHECKPOINT.stat().st_size < 2_000_000


def test_shipped_detector_finds_simulated_people(tmp_path):
    """AP at BEV IoU 0.5 on a small held-out simulated set (seed 640, not used in training or in the README's
    evaluation): the shipped weights detect, random ones do not."""
    from reidmot.detection.train import evaluate, load_samples
    from reidmot.sim import simulate

    for k, scenario in enumerate(("crowd", "crossing")):
        simulate(scenario, 3, 640 + k, tmp_path, seq_name=f"{k:04d}", images=False, lidar=True, progress=False)
    samples = load_samples(tmp_path, "tracking")
    det = PointPillarsDetector(checkpoint=SHIPPED_NAME, classes=None, backend="torch")
    ev = evaluate(det, samples, progress=False, distance_bands=(0, 15, 40), also_min_points=(5,))
    assert ev["num_gt"] >= 10
    assert ev["ap"] >= 0.6 and ev["at"]["0.3"]["precision"] >= 0.7
    # the bands split the ground truth; --min-points 5 from the same pass = its own evaluation
    assert sum(b["num_gt"] for b in ev["bands"].values()) == ev["num_gt"]
    assert sum(b["at"]["0.3"]["tp"] for b in ev["bands"].values()) <= ev["at"]["0.3"]["tp"] + 2
    five = evaluate(det, samples, progress=False, min_points=5)
    assert ev["by_min_points"]["5"]["num_gt"] == five["num_gt"] < ev["num_gt"]
    assert ev["by_min_points"]["5"]["ap"] == pytest.approx(five["ap"])
    random = PointPillarsDetector(config=det.cfg, classes=None, backend="torch", allow_untrained=True)
    assert evaluate(random, samples, progress=False)["ap"] < 0.1
    assert np.isfinite(ev["latency_ms"]["total_ms"])


def test_shipped_name_is_a_checkpoint_everywhere(tmp_path, capsys):
    """``--checkpoint sim-pedestrian`` resolves to the packaged file for the commands' up-front checks too."""
    from reidmot.commands.common import check_weights

    check_weights(SHIPPED_NAME, "detector checkpoint")  # no "not found"
    assert json.loads(SHIPPED_CHECKPOINT.with_suffix(".json").read_text())["name"] == SHIPPED_NAME


def test_range_crop_before_the_fov_test_changes_no_box(tmp_path):
    """reidmot's own models crop a 360° scan to the pillar grid before the FOV test: the same boxes and scores as
    the FOV test on the whole scan; OpenPCDet checkpoints keep the whole-scan FOV test."""
    from reidmot.detection.checkpoint import save_training_checkpoint
    from reidmot.detection.config import small_config
    from reidmot.detection.pointpillars import PointPillars
    from reidmot.sim import simulate

    sim = simulate("crowd", 2, 641, tmp_path / "sim", images=False, lidar=True, progress=False)
    from reidmot.data.kitti import KittiTracking

    seq = KittiTracking(sim.root).sequence("0000")
    cfg = small_config(x_range=(0.0, 20.48), y_half=10.24, layer_nums=(1, 1, 1), num_filters=(8, 8, 16),
                       num_upsample_filters=(8, 8, 8), pfn_filters=(8,), score_thresh=0.0)
    torch.manual_seed(0)
    model = PointPillars(cfg)
    model.global_step += 1
    save_training_checkpoint(tmp_path / "m.pth", model, cfg)
    det = PointPillarsDetector(checkpoint=tmp_path / "m.pth", classes=None, backend="torch")
    assert det.crop_to_range_first
    for f in range(2):
        pts = seq.read_velodyne(f)
        fast = det.predict_lidar(pts, seq.calibration(), (1242, 375))
        det.crop_to_range_first = False
        slow = det.predict_lidar(pts, seq.calibration(), (1242, 375))
        det.crop_to_range_first = True
        assert len(fast[0]) > 10
        for a, b in zip(fast, slow, strict=True):
            np.testing.assert_array_equal(a, b)
    assert not PointPillarsDetector(checkpoint={"model_state": PointPillars().state_dict()}).crop_to_range_first


def test_demo_from_sensors_tracks_the_shipped_detectors_people(tmp_path, capsys):
    """``reidmot demo --from-sensors``: simulated LiDAR → the shipped detector (ONNX Runtime) → tracks → metrics;
    the people are detected (DetA > 0), and the detector's per-scan time is printed."""
    from reidmot.cli import main

    rc = main(["demo", "--from-sensors", "--frames", "12", "--scenario", "crossing", "--out", str(tmp_path / "d"),
               "--no-video"])
    out = capsys.readouterr().out
    assert rc == 0 and "OnnxPointPillarsDetector" in out and "detector per scan (24 scans" in out
    rows = [line for line in out.splitlines() if line.startswith("default")]
    assert len(rows) == 2 and all(float(r.split()[-5]) > 0 for r in rows), out  # DetA of both runs


@pytest.mark.parametrize("extra, expected", [
    ([], "tuned"),  # the preset's 2.0 is on PointRCNN's scale: the shipped detector's tuned value replaces it
    (["--set", "output_min_score=1.5"], 1.5),  # the user's own value wins
    (["--set", "Pedestrian.output_min_score=1.0"], 2.0),  # a per-class value is the user's choice too
    (["--checkpoint", "other.pth"], 2.0),  # another detector keeps the preset's
])
def test_shipped_detector_gets_its_tuned_output_min_score(extra, expected, caplog):
    """``reidmot run --detector pointpillars --checkpoint sim-pedestrian`` with a preset: the provenance's
    ``tracker.output_min_score`` (HOTA 70 vs 8 at the preset's 2.0 on its validation seeds), with one warning."""
    from reidmot.cli import build_parser
    from reidmot.commands.tracking import _shipped_output_min_score, config_from_args
    from reidmot.detection.shipped import tuned_output_min_score

    tuned = tuned_output_min_score()
    assert tuned is not None and tuned < 2.0
    args = build_parser().parse_args(["run", "--kitti-root", "K", "--out", "O", "--detector", "pointpillars",
                                      "--checkpoint", SHIPPED_NAME, *extra])
    cfg = _shipped_output_min_score(args, config_from_args(args))
    assert cfg.output_min_score == (tuned if expected == "tuned" else expected)
    warned = [r for r in caplog.records if "tuned for the shipped detector" in r.getMessage()]
    assert len(warned) == (1 if expected == "tuned" else 0)
