"""``reidmot detect run|train|eval|synth`` end to end, and the precomputed-detections detector."""

from __future__ import annotations

import numpy as np
import pytest

torch = pytest.importorskip("torch")

from reidmot.cli import main  # noqa: E402
from reidmot.data import KittiTracking, read_detections  # noqa: E402
from reidmot.detection.base import Detector, PrecomputedDetections  # noqa: E402
from reidmot.detection.checkpoint import save_training_checkpoint  # noqa: E402
from reidmot.detection.config import small_config  # noqa: E402
from reidmot.detection.detector import PointPillarsDetector  # noqa: E402
from reidmot.detection.pointpillars import PointPillars  # noqa: E402
from reidmot.detection.synthetic import ScannerConfig, write_synthetic_dataset  # noqa: E402

SCANNER = ScannerConfig(num_beams=24, azimuth_step=0.6)
TINY = ["--x-max", "10.24", "--y-half", "5.12", "--layers", "1,1,1", "--filters", "8,8,16",
        "--upsample-filters", "8,8,8"]


@pytest.fixture(scope="module")
def synth_root(tmp_path_factory):
    root = tmp_path_factory.mktemp("synth_cli")
    write_synthetic_dataset(root, num_sequences=2, num_frames=3, seed=5, x_max=9.0, num_clutter=4,
                            num_pedestrians=(2, 4), scanner=SCANNER)
    return root


def tiny_checkpoint(path):
    cfg = small_config(x_range=(0.0, 10.24), y_half=5.12, layer_nums=(1, 1, 1), num_filters=(8, 8, 16),
                       num_upsample_filters=(8, 8, 8), pfn_filters=(8,), score_thresh=0.0)
    torch.manual_seed(0)
    save_training_checkpoint(path, PointPillars(cfg), cfg)
    return path


def test_detect_run_writes_ab3dmot_files(synth_root, tmp_path, capsys):
    ckpt = tiny_checkpoint(tmp_path / "tiny.pth")
    out = tmp_path / "dets"
    rc = main(["detect", "run", "--data", str(synth_root), "--checkpoint", str(ckpt), "--out", str(out),
               "--split", "0000,0001", "--quiet", "--allow-untrained"])
    assert rc == 0
    text = capsys.readouterr().out
    assert "pillarize_ms" in text
    for seq in ("0000", "0001"):
        dets = read_detections(out / f"{seq}.txt")
        assert set(dets.frames) == {0, 1, 2} and len(dets) > 0
        d = dets[0]
        assert (d.boxes[:, 2] > 0).all() and set(d.labels) == {"Pedestrian"}
        assert np.isfinite(d.boxes2d).all()
    # the same detections through the library API and through the precomputed-file detector
    seq = KittiTracking(synth_root).sequence("0000")
    det = PointPillarsDetector(checkpoint=ckpt, default_image_size=(1242, 375), allow_untrained=True)
    assert isinstance(det, Detector)
    live = det.detect_sequence(seq, frames=[0], progress=False)
    pre = PrecomputedDetections(out)
    assert isinstance(pre, Detector)
    filed = pre.detect_sequence(seq, frames=[0])
    assert set(filed.frames) == {0}
    np.testing.assert_allclose(filed[0].boxes, live[0].boxes, atol=1e-3)
    np.testing.assert_allclose(filed[0].scores, live[0].scores, atol=1e-5)
    np.testing.assert_allclose(filed[0].boxes2d, live[0].boxes2d, atol=1e-3)


def test_detect_train_and_eval(synth_root, tmp_path, capsys):
    out = tmp_path / "train"
    rc = main(["detect", "train", "--data", str(synth_root), "--out", str(out), *TINY, "--sequences", "0000",
               "--val-sequences", "0001", "--epochs", "1", "--batch-size", "3", "--quiet"])
    assert rc == 0
    text = capsys.readouterr().out
    assert "detect train: 3 scans, 1 epochs" in text and "precision" in text and "recall" in text
    assert (out / "latest.pth").is_file() and (out / "metrics.json").is_file()
    rc = main(["detect", "eval", "--data", str(synth_root), "--checkpoint", str(out / "latest.pth"),
               "--sequences", "0001", "--score-thresh", "0.0", "--json", str(tmp_path / "ev.json"), "--quiet"])
    assert rc == 0
    assert "AP" in capsys.readouterr().out and (tmp_path / "ev.json").is_file()


def test_detect_synth_and_errors(tmp_path, capsys):
    rc = main(["detect", "synth", "--out", str(tmp_path / "s"), "--sequences", "1", "--frames", "1"])
    assert rc == 0
    assert (tmp_path / "s" / "training" / "velodyne" / "0000" / "000000.bin").is_file()
    assert (tmp_path / "s" / "training" / "label_02" / "0000.txt").read_text().strip()
    rc = main(["detect", "run", "--data", str(tmp_path / "s"), "--checkpoint", str(tmp_path / "missing.pth"),
               "--out", str(tmp_path / "o")])
    assert rc == 2 and "checkpoint not found" in capsys.readouterr().err
    with pytest.raises(FileNotFoundError):
        PrecomputedDetections(tmp_path / "nope")


def test_detect_run_names_sequences_without_scans_before_work(synth_root, tmp_path, capsys):
    """A sequence without velodyne scans is one logger warning naming it (on stderr, not a print among the
    results); no scans at all is a one-line error before the network is built."""
    import shutil

    root = tmp_path / "data"
    shutil.copytree(synth_root, root)
    train = KittiTracking(root).split_root
    shutil.rmtree(train / "velodyne" / "0001")
    ckpt = tiny_checkpoint(tmp_path / "tiny.pth")
    rc = main(["detect", "run", "--data", str(root), "--checkpoint", str(ckpt), "--out", str(tmp_path / "d"),
               "--split", "0000,0001", "--quiet", "--allow-untrained"])
    cap = capsys.readouterr()
    assert rc == 0 and (tmp_path / "d" / "0000.txt").is_file() and not (tmp_path / "d" / "0001.txt").exists()
    warned = [line for line in cap.err.splitlines() if line.startswith("warning:") and "0001" in line]
    assert len(warned) == 1 and "skipped" in warned[0] and "0001" not in cap.out
    shutil.rmtree(train / "velodyne")
    rc = main(["detect", "run", "--data", str(root), "--checkpoint", str(ckpt), "--out", str(tmp_path / "e"),
               "--split", "0000,0001", "--quiet", "--allow-untrained"])
    err = capsys.readouterr().err
    assert rc == 2 and "no sequence with velodyne scans" in err and len(err.strip().splitlines()) == 1


def test_detect_train_and_eval_share_the_layout_option():
    """``--layout`` (one definition) on both commands that read labelled scans; ``run`` reads the tracking layout."""
    from reidmot.cli import build_parser

    parser = build_parser()
    for cmd, extra in (("train", ["--out", "o"]), ("eval", ["--checkpoint", "c.pth"])):
        assert parser.parse_args(["detect", cmd, "--data", "d", *extra]).layout == "auto"
        assert parser.parse_args(["detect", cmd, "--data", "d", *extra, "--layout", "object"]).layout == "object"
        with pytest.raises(SystemExit):
            parser.parse_args(["detect", cmd, "--data", "d", *extra, "--layout", "objects"])
    assert not hasattr(parser.parse_args(["detect", "run", "--data", "d", "--checkpoint", "c", "--out", "o"]),
                       "layout")


def test_tune_refuses_the_detector_flags_it_would_ignore(tmp_path, capsys):
    """``reidmot tune`` tracks detection files only: ``--detector pointpillars`` is one error (exit 2), not a run
    on whatever ``--detections`` holds."""
    rc = main(["tune", "--kitti-root", str(tmp_path), "--detections", str(tmp_path), "--out", str(tmp_path / "t"),
               "--detector", "pointpillars", "--checkpoint", "sim-pedestrian"])
    err = capsys.readouterr().err
    assert rc == 2 and "reidmot detect run" in err and "--detector pointpillars" in err
