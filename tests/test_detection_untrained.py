"""Untrained detectors are refused in one place (PointPillarsDetector), so every command, the node and the Pipeline's
users get the same one-line refusal; ``allow_untrained`` for timing runs."""

from __future__ import annotations

import pytest

torch = pytest.importorskip("torch")

from reidmot.cli import main  # noqa: E402
from reidmot.detection.checkpoint import save_training_checkpoint  # noqa: E402
from reidmot.detection.config import small_config  # noqa: E402
from reidmot.detection.detector import PointPillarsDetector  # noqa: E402
from reidmot.detection.pointpillars import PointPillars  # noqa: E402
from reidmot.detection.shipped import UntrainedDetectorError  # noqa: E402

TINY = dict(x_range=(0.0, 10.24), y_half=5.12, layer_nums=(1, 1, 1), num_filters=(8, 8, 16),
            num_upsample_filters=(8, 8, 8), pfn_filters=(8,))


def _checkpoint(path, steps: int):
    cfg = small_config(**TINY)
    torch.manual_seed(0)
    model = PointPillars(cfg)
    model.global_step += steps  # what one optimisation step of reidmot.detection.train does
    save_training_checkpoint(path, model, cfg)
    return path


def test_random_weights_are_refused_unless_allowed(tmp_path, caplog):
    with pytest.raises(UntrainedDetectorError, match="without a checkpoint has random weights.*--allow-untrained"):
        PointPillarsDetector()
    never = _checkpoint(tmp_path / "never.pth", steps=0)
    with pytest.raises(UntrainedDetectorError, match="before any training step"):
        PointPillarsDetector(checkpoint=never)
    with pytest.raises(UntrainedDetectorError):
        PointPillarsDetector(checkpoint=torch.load(never, weights_only=True))  # the same as a dict
    assert PointPillarsDetector(checkpoint=_checkpoint(tmp_path / "one.pth", steps=1)).trained
    import logging

    with caplog.at_level(logging.WARNING, logger="reidmot"):
        det = PointPillarsDetector(checkpoint=never, allow_untrained=True)
    assert det.trained is False
    assert [r for r in caplog.records if "untrained detector allowed" in r.getMessage()]


@pytest.mark.parametrize("command", ["detect", "run"])
def test_commands_refuse_random_weights_in_one_line(tmp_path, capsys, command):
    """``detect run`` with a never-trained checkpoint and ``run --detector pointpillars`` without one: exit 2,
    one line naming the way out; ``--allow-untrained`` gets past the check (and then fails on the empty root)."""
    from reidmot.detection.synthetic import write_synthetic_dataset

    root = tmp_path / "data"
    write_synthetic_dataset(root, num_sequences=1, num_frames=1, seed=1, x_max=9.0)
    if command == "detect":
        argv = ["detect", "run", "--data", str(root), "--checkpoint", str(_checkpoint(tmp_path / "n.pth", 0)),
                "--out", str(tmp_path / "o"), "--quiet"]
    else:
        argv = ["run", "--kitti-root", str(root), "--detector", "pointpillars", "--detector-backend", "torch",
                "--out", str(tmp_path / "o"), "--no-progress"]
    rc = main(argv)
    err = capsys.readouterr().err.strip().splitlines()
    assert rc == 2 and len(err) == 1 and "untrained detector" in err[0] and "--allow-untrained" in err[0]
    rc = main([*argv, "--allow-untrained"])
    err = capsys.readouterr().err
    assert "untrained detector:" not in err


def test_the_ros_node_refuses_a_lidar_topic_without_a_checkpoint(capsys):
    """``reidmot ros2 -p lidar_topic:=…`` and no checkpoint: one line, exit 2, before the node spins."""
    pytest.importorskip("rclpy")
    import os

    rc = main(["ros2", "--ros-args", "-p", f"lidar_topic:=/reidmot_untrained_{os.getpid()}/points"])
    err = [line for line in capsys.readouterr().err.strip().splitlines() if "is deprecated" not in line]
    assert rc == 2 and len(err) == 1 and "untrained detector" in err[0], err  # (rclpy's first import warns)
