"""The simulator's files: the KITTI readers read all of them, the same seed gives the same bytes."""

from __future__ import annotations

import hashlib
from pathlib import Path

import numpy as np
import pytest

from reidmot.data import KittiTracking, read_calibration, read_detections, read_poses, read_seqmap
from reidmot.data.kitti import read_velodyne
from reidmot.sim import SCENARIOS, SimConfig, simulate

LOW = SimConfig(image_width=310, image_height=94, lidar_azimuth_res=1.0)


def _digest(root: Path) -> dict[str, str]:
    return {str(p.relative_to(root)): hashlib.sha256(p.read_bytes()).hexdigest()
            for p in sorted(root.rglob("*")) if p.is_file()}


@pytest.fixture(scope="module")
def sim(tmp_path_factory):
    root = tmp_path_factory.mktemp("sim")
    res = simulate("crossing", 8, 7, root, seq_name="0003", config=LOW)
    return root, res


def test_readers_read_every_output(sim):
    root, res = sim
    ds = KittiTracking(root)
    assert ds.sequences() == ["0003"]
    seq = ds.sequence("0003")
    assert seq.num_frames() == 8
    lab = seq.labels()
    assert len(lab) > 0 and set(lab.type) <= {"Pedestrian", "Person"}
    assert set(np.unique(lab.occluded)) <= {0, 1, 2, 3}
    assert set(np.unique(lab.truncated)) <= {0, 1, 2}
    assert np.all(lab.boxes[:, 4:7] > 0) and np.all(lab.boxes2d[:, 2] > lab.boxes2d[:, 0])
    calib = read_calibration(res.calib_path)
    assert calib.P2.shape == (3, 4) and np.allclose(calib.R0_rect, np.eye(3))
    dets = read_detections(res.detections_path, max_frame=7)
    assert len(dets) > 0
    assert all(set(d.labels) == {"Pedestrian"} for d in dets.frames.values())
    poses = read_poses(res.poses_path)
    assert poses.shape == (8, 4, 4) and np.allclose(poses[0], np.eye(4))
    assert read_seqmap(res.seqmap_path) == {"0003": (0, 8)}
    assert ds.split(str(res.seqmap_path)) == ["0003"]
    for f in range(8):
        assert seq.image_path(f).is_file()
        scan = read_velodyne(seq.velodyne_path(f))
        assert scan.shape[1] == 4 and len(scan) > 1000
    from PIL import Image

    with Image.open(seq.image_path(0)) as im:
        assert im.size == (310, 94) and im.mode == "RGB"


def test_detections_correlate_with_points(sim):
    root, res = sim
    rows = np.loadtxt(res.objects_path, comments="#")
    pts, det = rows[:, 5], rows[:, 7]
    if det.any() and (~det.astype(bool)).any():
        assert pts[det == 1].mean() > pts[det == 0].mean()


def test_same_seed_same_bytes(tmp_path):
    a, b = tmp_path / "a", tmp_path / "b"
    simulate("long_occlusion", 5, 11, a, config=LOW)
    simulate("long_occlusion", 5, 11, b, config=LOW)
    da, db = _digest(a), _digest(b)
    assert da == db and len(da) > 10
    c = tmp_path / "c"
    simulate("long_occlusion", 5, 12, c, config=LOW)
    assert _digest(c)["training/label_02/0000.txt"] != da["training/label_02/0000.txt"]


def test_workers_give_the_same_files(tmp_path):
    simulate("crowd", 4, 5, tmp_path / "one", config=LOW, workers=1)
    simulate("crowd", 4, 5, tmp_path / "two", config=LOW, workers=2)
    assert _digest(tmp_path / "one") == _digest(tmp_path / "two")


def test_rerun_leaves_no_stale_frames(tmp_path):
    simulate("crossing", 5, 0, tmp_path, config=LOW)
    simulate("crossing", 3, 1, tmp_path, config=LOW)
    assert sorted(p.name for p in (tmp_path / "training" / "image_02" / "0000").iterdir()) == [
        "000000.png", "000001.png", "000002.png"]
    simulate("crossing", 3, 1, tmp_path, images=False, lidar=False, config=LOW)
    assert not (tmp_path / "training" / "image_02" / "0000").exists()
    assert not (tmp_path / "training" / "velodyne" / "0000").exists()


def test_labels_do_not_depend_on_sensor_flags(tmp_path):
    full, bare = tmp_path / "full", tmp_path / "bare"
    simulate("crowd", 3, 2, full, config=LOW)
    simulate("crowd", 3, 2, bare, images=False, lidar=False, config=LOW)
    for rel in ("training/label_02/0000.txt", "detections/0000.txt", "poses/0000.txt", "training/calib/0000.txt"):
        assert (full / rel).read_bytes() == (bare / rel).read_bytes(), rel
    assert not (bare / "training" / "image_02" / "0000").exists()


def test_several_sequences_in_one_root(tmp_path):
    for i, name in enumerate(SCENARIOS):
        simulate(name, 3, i, tmp_path, seq_name=f"{i:04d}", images=False, lidar=False, config=LOW)
    assert KittiTracking(tmp_path).sequences() == ["0000", "0001", "0002", "0003"]
    assert list(read_seqmap(tmp_path / "evaluate_tracking.seqmap.sim")) == ["0000", "0001", "0002", "0003"]
    # rerunning a sequence replaces its row only
    simulate("crossing", 4, 0, tmp_path, seq_name="0001", images=False, lidar=False, config=LOW)
    assert read_seqmap(tmp_path / "evaluate_tracking.seqmap.sim")["0001"] == (0, 4)
    assert read_seqmap(tmp_path / "evaluate_tracking.seqmap.sim")["0002"] == (0, 3)


def test_unknown_scenario(tmp_path):
    with pytest.raises(ValueError, match="unknown scenario"):
        simulate("nope", 3, 0, tmp_path)


def test_cli_sim(tmp_path, capsys):
    from reidmot.cli import main

    out = tmp_path / "cli"
    rc = main(["sim", "--scenario", "robot_moving", "--frames", "4", "--seed", "3", "--out", str(out), "--no-images",
               "--width", "310", "--height", "94", "--azimuth-res", "1.0", "--quiet"])
    assert rc == 0
    text = capsys.readouterr().out
    assert "labels" in text and "velodyne" in text
    assert (out / "training" / "velodyne" / "0000" / "000003.bin").is_file()
    assert not (out / "training" / "image_02").exists()
    rc = main(["sim", "--scenario", "crossing", "--frames", "0", "--out", str(out)])
    assert rc == 2
