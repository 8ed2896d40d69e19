"""``--rerun FILE.rrd``: the recording is read back (rerun's chunk reader) and holds the LiDAR points, the image
with projected 2D boxes, the 3D boxes labelled with the tracks' IDs frame by frame, and the BEV trails.
Skipped without the ``viz`` extra (rerun-sdk)."""

from __future__ import annotations

import pytest

pytest.importorskip("rerun")

from reidmot.cli import main  # noqa: E402
from reidmot.viz.rerun_log import read_entities  # noqa: E402

ENTITIES = {"/world/lidar": "Points3D:positions", "/world/tracks": "Boxes3D:labels", "/camera/image": "Image:buffer",
            "/camera/image/tracks": "Boxes2D:labels", "/bev/trails": "LineStrips2D:strips",
            "/world/detections": "Boxes3D:centers"}


def _labels_by_frame(entity):
    out = {}
    for b in entity["batches"]:
        for f, labels in zip(b.column("frame").to_pylist(), b.column("Boxes3D:labels").to_pylist(), strict=True):
            out[f] = sorted(int(x) for x in (labels or []))
    return out


def test_demo_recording_holds_points_image_boxes_and_ids(tmp_path, capsys):
    out = tmp_path / "demo"
    rrd = tmp_path / "demo.rrd"
    assert main(["demo", "--out", str(out), "--frames", "10", "--scenario", "crossing", "--no-video",
                 "--rerun", str(rrd)]) == 0
    ent = read_entities(rrd)
    for path, column in ENTITIES.items():
        assert path in ent and column in ent[path]["columns"], (path, sorted(ent))
        assert ent[path]["frames"] == set(range(10)), path
    logged = _labels_by_frame(ent["/world/tracks"])
    rows = (out / "runs" / "run1" / "data" / "0000.txt").read_text().splitlines()
    written = {}
    for line in rows:
        f, tid = (int(v) for v in line.split()[:2])
        written.setdefault(f, []).append(tid)
    assert any(written.values())
    for f in range(10):
        assert sorted(written.get(f, [])) == logged[f], f  # the IDs the tracker reported, frame by frame


def test_sim_recording_holds_ground_truth(tmp_path, capsys):
    rrd = tmp_path / "sim.rrd"
    assert main(["sim", "--scenario", "crossing", "--frames", "4", "--out", str(tmp_path / "sim"), "--width", "300",
                 "--height", "100", "--azimuth-res", "1.0", "--quiet", "--workers", "1", "--rerun", str(rrd)]) == 0
    ent = read_entities(rrd)
    assert {"/world/ground_truth", "/world/lidar", "/camera/image", "/bev/trails"} <= set(ent)
    labels = (tmp_path / "sim" / "training" / "label_02" / "0000.txt").read_text().splitlines()
    gt = {}
    for line in labels:
        f, tid = (int(v) for v in line.split()[:2])
        if tid >= 0:
            gt.setdefault(f, []).append(tid)
    logged = {}
    for b in ent["/world/ground_truth"]["batches"]:
        for f, lab in zip(b.column("frame").to_pylist(), b.column("Boxes3D:labels").to_pylist(), strict=True):
            logged[f] = sorted(int(x) for x in (lab or []))
    assert logged == {f: sorted(v) for f, v in gt.items()}


def test_recording_inside_the_results_folder_survives_the_swap(tmp_path):
    """``--rerun OUT/view.rrd --out OUT``: the results folder is staged and swapped in, the recording is moved in
    after it (it was refused as 'not a results folder', or deleted with the old folder on a rerun); a failed run
    writes no recording."""
    from helpers_synth import make_dataset

    root, det = make_dataset(tmp_path / "kitti", frames=8, people=2, seed=2, miss=0.0)
    out = tmp_path / "res"
    args = ["track", "--kitti-root", str(root), "--detections", str(det), "--split", "0000", "--preset", "default",
            "--out", str(out), "--no-progress", "--rerun", str(out / "view.rrd")]
    for _ in range(2):  # the second run replaces an existing results folder
        assert main(args) == 0
        assert (out / "data" / "0000.txt").is_file()
        assert read_entities(out / "view.rrd")["/world/tracks"]["frames"] == set(range(8))
    failed = tmp_path / "failed.rrd"
    assert main(["track", "--kitti-root", str(root), "--detections", str(tmp_path / "nothing"), "--split", "0000",
                 "--out", str(tmp_path / "res2"), "--no-progress", "--rerun", str(failed)]) == 2
    assert not failed.exists()


def test_rerun_recording_moves_in_on_success_and_drops_on_failure(tmp_path, capsys):
    """The one ``--rerun`` lifecycle that ``reidmot track`` and ``reidmot bag run`` share."""
    from reidmot.commands.common import rerun_recording

    with rerun_recording(None, "t") as rec:
        assert rec is None
    ok = tmp_path / "ok.rrd"
    with rerun_recording(str(ok), "t") as rec:
        rec.log_frame(0, 0.0, [])
        assert not ok.exists()  # written to a temporary file until the run ends
    assert ok.is_file() and capsys.readouterr().out == f"rerun recording: {ok}\n"
    bad = tmp_path / "bad.rrd"
    with pytest.raises(KeyboardInterrupt), rerun_recording(str(bad), "t") as rec:
        raise KeyboardInterrupt
    assert not bad.exists() and capsys.readouterr().out == ""
