"""Every calibration a run needs is read and checked for every sequence before the first one is tracked: a file
without ``P2`` (or, with a LiDAR detector, without ``R0_rect`` / ``Tr_velo_to_cam``) is one line naming the file and
the matrix, exit 2, and no sequence was tracked (no ``.partial`` folder)."""

from __future__ import annotations

import pytest
from helpers_synth import make_dataset

from reidmot.cli import main
from reidmot.data.errors import DataFormatError
from reidmot.data.kitti import KittiTracking
from reidmot.online.run import RunSettings, check_inputs, sequence_lengths
from reidmot.tracking.config import get_preset

SEQS = ("0000", "0001", "0002", "0003", "0004")


def _dataset(tmp_path):
    root = tmp_path / "kitti"
    for i, seq in enumerate(SEQS):
        make_dataset(root, seq=seq, frames=12, people=2, seed=i)  # one detections folder, one file per sequence
    return root, root / "detections"


def _drop_key(calib_file, key):
    lines = calib_file.read_text().splitlines()
    kept = [ln for ln in lines if not ln.startswith(f"{key}:") and not ln.startswith(f"{key} ")]
    assert len(kept) == len(lines) - 1
    calib_file.write_text("\n".join(kept) + "\n")


def test_a_calibration_without_p2_in_the_last_sequence_stops_the_run_before_the_first(tmp_path, capsys):
    root, det = _dataset(tmp_path)
    bad = root / "training" / "calib" / "0004.txt"
    _drop_key(bad, "P2")
    out = tmp_path / "res"
    rc = main(["run", "--kitti-root", str(root), "--detections", str(det), "--split", ",".join(SEQS),
               "--preset", "paper", "--set", "box2d_source=projection", "--out", str(out), "--no-progress"])
    err = capsys.readouterr().err.strip()
    assert rc == 2 and len(err.splitlines()) == 1, err
    assert f"{bad}: field 'P2': missing" in err
    assert not out.exists() and not (tmp_path / ".res.partial").exists()  # nothing was tracked


@pytest.mark.parametrize("key", ["R0_rect", "Tr_velo_to_cam"])
def test_a_lidar_detector_needs_the_lidar_to_camera_matrices_of_every_sequence(tmp_path, key):
    root, det = _dataset(tmp_path)
    for seq in SEQS:
        (root / "training" / "velodyne" / seq).mkdir(parents=True)
    bad = root / "training" / "calib" / "0003.txt"
    _drop_key(bad, key)
    kitti = KittiTracking(root)
    settings = RunSettings(kitti_root=str(root), detections=None, split=",".join(SEQS))
    lengths = sequence_lengths(kitti, settings.split)
    config = get_preset("paper")
    with pytest.raises(DataFormatError, match=rf"{bad}: field '{key}': missing: needed for moving LiDAR points"):
        check_inputs(settings, config, kitti, lengths, detector=object())
    # detections from files and no projection: the LiDAR matrices are not needed, nothing is refused
    files = RunSettings(kitti_root=str(root), detections=str(det), split=",".join(SEQS))
    assert set(check_inputs(files, config, kitti, lengths).detections) == set(SEQS)
