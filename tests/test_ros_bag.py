"""rosbag2 replay: a simulated scene written as a bag replays to the same KITTI results as the folder run;
bad bags are named with what they hold. Skipped without the ``ros`` extra (rosbags)."""

from __future__ import annotations

import numpy as np
import pytest

pytest.importorskip("rosbags")

from reidmot.cli import main  # noqa: E402
from reidmot.ros import messages as M  # noqa: E402
from reidmot.ros.bag import DEFAULT_TOPICS, BagTopics, BagWriter, read_bag_frames  # noqa: E402


def _has(module: str) -> bool:
    import importlib.util

    return importlib.util.find_spec(module) is not None


@pytest.fixture(scope="module")
def sim_bag(tmp_path_factory):
    out = tmp_path_factory.mktemp("simbag")
    rc = main(["sim", "--scenario", "long_occlusion", "--frames", "30", "--seed", "3", "--out", str(out / "sim"),
               "--width", "400", "--height", "150", "--azimuth-res", "1.0", "--quiet", "--workers", "1",
               "--format", "rosbag2", "--storage", "sqlite3"])
    assert rc == 0
    return out / "sim"


def test_simulated_bag_replays_to_the_folder_results(sim_bag, tmp_path, capsys):
    root = sim_bag
    assert main(["track", "--kitti-root", str(root), "--detections", str(root / "detections"), "--poses",
                 str(root / "poses"), "--split", str(root / "evaluate_tracking.seqmap.sim"), "--preset", "default",
                 "--out", str(tmp_path / "folder"), "--no-progress"]) == 0
    folder = (tmp_path / "folder" / "data" / "0000.txt").read_text()
    # the sqlite3 bag written by `sim --format rosbag2`, and an MCAP one from `bag from-kitti`
    assert main(["bag", "from-kitti", "--kitti-root", str(root), "--seq", "0000", "--detections",
                 str(root / "detections" / "0000.txt"), "--poses", str(root / "poses" / "0000.txt"),
                 "--out", str(tmp_path / "mcap"), "--quiet"]) == 0
    for bag in (root / "bags" / "0000", tmp_path / "mcap"):
        out = tmp_path / f"bag_{bag.name}"
        rerun = ["--rerun", str(out / "view.rrd")] if bag.name == "mcap" and _has("rerun") else []
        assert main(["bag", "run", "--bag", str(bag), "--detections-topic", DEFAULT_TOPICS["detections"],
                     "--image-topic", DEFAULT_TOPICS["image"], "--camera-info-topic", DEFAULT_TOPICS["camera_info"],
                     "--pose-topic", DEFAULT_TOPICS["pose"], "--preset", "default", "--out", str(out), *rerun]) == 0
        if rerun:
            from reidmot.viz.rerun_log import read_entities

            ent = read_entities(out / "view.rrd")
            assert {"/world/tracks", "/camera/image", "/camera/image/tracks", "/bev/trails"} <= set(ent)
            assert ent["/world/tracks"]["frames"] == set(range(30))
        got = (out / "data" / "0000.txt").read_text()
        assert got == folder and len(got.splitlines()) > 30
        # the tracks bag: one MarkerArray and one track table per frame, IDs as in the results
        _, frames = read_bag_frames(out / "tracks", BagTopics(lidar="/reidmot/tracks"))
        assert sum(1 for _ in frames) == 30
    from rosbags.rosbag2 import Reader

    with Reader(tmp_path / "bag_mcap" / "tracks") as r:
        topics = {c.topic: c.msgtype for c in r.connections}
        assert topics == {"/reidmot/tracks/markers": M.MARKER_ARRAY, "/reidmot/tracks": M.POINTCLOUD2}
        rows_ids = {int(line.split()[1]) for line in folder.splitlines()}
        marker_ids, deleted = set(), set()
        for conn, _, raw in r.messages():
            msg = M.deserialize(raw, conn.msgtype)
            if conn.msgtype == M.MARKER_ARRAY:
                for mk in msg.markers:
                    (deleted if mk.action == 2 else marker_ids).add(mk.id)
            else:
                table = M.cloud_fields(msg)
                assert set(table) == set(M.TRACK_FIELDS)
        assert rows_ids <= marker_ids and deleted  # tracks that died were deleted


def test_bad_bags_name_the_topic_and_list_the_bag(sim_bag, tmp_path, capsys):
    bag = str(sim_bag / "bags" / "0000")
    rc = main(["bag", "run", "--bag", bag, "--detections-topic", "/nope", "--out", str(tmp_path / "a")])
    err = capsys.readouterr().err
    assert rc == 2 and "topic /nope (detections) is not in the bag" in err
    assert "/reidmot/detections [sensor_msgs/msg/PointCloud2, 30 msgs]" in err and "/camera/image_raw" in err
    rc = main(["bag", "run", "--bag", bag, "--detections-topic", DEFAULT_TOPICS["image"], "--out", str(tmp_path / "b")])
    err = capsys.readouterr().err
    assert rc == 2 and "topic /camera/image_raw (detections) has type sensor_msgs/msg/Image, expected " \
                       "sensor_msgs/msg/PointCloud2" in err
    # box2d_source=detection_or_projection (preset default) needs P2: no camera info → clear error
    rc = main(["bag", "run", "--bag", bag, "--detections-topic", DEFAULT_TOPICS["detections"], "--out",
               str(tmp_path / "c")])
    err = capsys.readouterr().err
    assert rc == 2 and "needs the camera calibration: give --camera-info-topic" in err
    # a topic present but empty
    w = BagWriter(tmp_path / "empty", "mcap")
    w.write("/cloud", M.POINTCLOUD2, M.points_to_cloud(np.zeros((3, 4)), 5), 5)
    w._w.add_connection("/cam_info", M.CAMERA_INFO, typestore=M.TYPESTORE)
    w.close()
    rc = main(["bag", "run", "--bag", str(tmp_path / "empty"), "--lidar-topic", "/cloud", "--detector",
               "pointpillars", "--allow-untrained", "--camera-info-topic", "/cam_info", "--out", str(tmp_path / "d")])
    err = capsys.readouterr().err
    assert rc == 2 and "topic /cam_info (camera_info) has no messages" in err, err


def test_message_codecs_round_trip():
    from reidmot.data.detections import Detections3D

    rng = np.random.default_rng(0)
    d = Detections3D(np.column_stack([rng.normal(size=(5, 4)), rng.uniform(0.3, 2, (5, 3))]), scores=rng.normal(size=5),
                     labels=["Pedestrian", "Car", "Cyclist", "Pedestrian", "Car"], boxes2d=rng.uniform(0, 100, (5, 4)),
                     alphas=rng.normal(size=5))
    back = M.cloud_to_detections(M.deserialize(M.serialize(M.detections_to_cloud(d, 7), M.POINTCLOUD2), M.POINTCLOUD2))
    for a in ("boxes", "scores", "boxes2d", "alphas"):
        assert np.array_equal(getattr(back, a), getattr(d, a))  # float64: bit-exact
    assert list(back.labels) == list(d.labels)
    img = rng.integers(0, 255, (7, 9, 3), dtype=np.uint8)
    msg = M.deserialize(M.serialize(M.image_to_msg(img, 3), M.IMAGE), M.IMAGE)
    assert np.array_equal(M.msg_to_image(msg), img)
    msg.encoding = "bgr8"
    assert np.array_equal(M.msg_to_image(msg), img[:, :, ::-1])
    pts = rng.normal(size=(11, 4)).astype(np.float32)
    assert np.array_equal(M.cloud_to_points(M.points_to_cloud(pts, 1)), pts)


def test_lidar_extrinsic_from_tf_static_or_a_clear_error(sim_bag, tmp_path, capsys):
    from reidmot.data.kitti import KittiTracking
    from reidmot.ros.bag import kitti_to_bag

    calib = KittiTracking(sim_bag).sequence("0000").calibration()
    bag = sim_bag / "bags" / "0000"
    topics = BagTopics(lidar=DEFAULT_TOPICS["lidar"], camera_info=DEFAULT_TOPICS["camera_info"])
    info, _ = read_bag_frames(bag, topics)
    assert info.extrinsic == "/tf_static: camera <- velodyne"
    assert np.allclose(info.calib.Tr_velo_to_cam, calib.Tr_velo_to_cam, atol=1e-12)
    assert np.array_equal(info.calib.P2, calib.P2) and np.array_equal(info.calib.R0_rect, calib.R0_rect)
    # the inverse direction is found too
    T = np.vstack([calib.Tr_velo_to_cam, [0, 0, 0, 1]])
    inv = M.tf_static_msg(np.linalg.inv(T)[:3], 0, parent="velodyne", child="camera").transforms
    assert np.allclose(M.find_transform(inv, "/camera", "velodyne"), calib.Tr_velo_to_cam, atol=1e-12)
    # a bag without /tf_static: the LiDAR detector is refused before it runs, naming what is missing
    kitti_to_bag(sim_bag, "0000", tmp_path / "notf", num_frames=1, images=False)
    from rosbags.rosbag2 import Reader

    with Reader(tmp_path / "notf") as r:
        assert "/tf_static" in {c.topic for c in r.connections}
    w = BagWriter(tmp_path / "bare", "mcap")
    with Reader(tmp_path / "notf") as r:
        for conn, t, raw in r.messages():
            if conn.topic != "/tf_static":
                w.write(conn.topic, conn.msgtype, M.deserialize(raw, conn.msgtype), t)
    w.close()
    rc = main(["bag", "run", "--bag", str(tmp_path / "bare"), "--lidar-topic", DEFAULT_TOPICS["lidar"], "--detector",
               "pointpillars", "--allow-untrained", "--camera-info-topic", DEFAULT_TOPICS["camera_info"],
               "--preset", "paper", "--out", str(tmp_path / "o")])
    err = capsys.readouterr().err
    assert rc == 2 and "no static transform camera <- velodyne (camera info frame <- cloud frame) on /tf_static " \
                       "(it has: none); give --calib FILE" in err, err
    assert not (tmp_path / "o").exists()


def test_bag_with_a_duplicate_stamp_rejects_that_frame(tmp_path, caplog):
    import json

    from reidmot.data.detections import Detections3D
    from reidmot.ros.bag import run_bag
    from reidmot.tracking.config import get_preset

    d = Detections3D(np.array([[1.0, 1.6, 10.0, 0.0, 0.8, 0.6, 1.75]]), scores=[5.0], boxes2d=[[500, 100, 540, 200]])
    w = BagWriter(tmp_path / "dup", "sqlite3")
    for i, s in enumerate((0, 0, 100_000_000, 200_000_000)):
        w.write("/dets", M.POINTCLOUD2, M.detections_to_cloud(d, s), i + 1)  # log times increase; stamp 0 twice
    w.close()
    import logging

    with caplog.at_level(logging.WARNING, logger="reidmot"):
        timing = run_bag(tmp_path / "dup", BagTopics(detections="/dets"), get_preset("paper").replace(min_hits=1),
                         tmp_path / "out", log=lambda s: None)
    dup = "/dets: duplicate frame stamp 0.000000000 s"
    assert [r for r in caplog.records if r.name.startswith("reidmot") and dup in r.getMessage()]
    assert timing["frames"] == 3 and timing["frames_rejected"] == 1
    rows = (tmp_path / "out" / "data" / "0000.txt").read_text().splitlines()
    assert [r.split()[:2] for r in rows] == [["0", "1"], ["1", "1"], ["2", "1"]]
    assert json.loads((tmp_path / "out" / "timing.json").read_text())["frames_rejected"] == 1


def test_bag_run_tracks_the_given_classes_with_their_own_settings(tmp_path):
    """``bag run --classes``: only those classes are tracked (a Car is not tracked as a pedestrian by default),
    several classes get one tracker each with their per-class settings (``--set Car.…``)."""
    from reidmot.data.detections import Detections3D

    boxes = np.array([[1.0, 1.6, 10.0, 0.0, 0.8, 0.6, 1.75], [-4.0, 1.6, 15.0, 0.0, 4.0, 1.7, 1.5]])
    d = Detections3D(boxes, scores=[5.0, 5.0], labels=["Pedestrian", "Car"],
                     boxes2d=[[500, 100, 540, 200], [200, 120, 330, 190]])
    w = BagWriter(tmp_path / "two", "sqlite3")
    for f in range(4):
        s = f * 100_000_000
        w.write("/dets", M.POINTCLOUD2, M.detections_to_cloud(d, s), s + 1)
    w.close()

    def types(out):
        return sorted({r.split()[2] for r in (out / "data" / "0000.txt").read_text().splitlines()})

    base = ["bag", "run", "--bag", str(tmp_path / "two"), "--detections-topic", "/dets", "--preset", "paper",
            "--set", "min_hits=1"]
    assert main([*base, "--out", str(tmp_path / "ped")]) == 0
    assert types(tmp_path / "ped") == ["Pedestrian"]
    assert main([*base, "--classes", "Pedestrian,Car", "--set", "Car.output_min_score=9.0",
                 "--out", str(tmp_path / "both")]) == 0
    assert types(tmp_path / "both") == ["Pedestrian"]  # the Car's own threshold (9 > its score 5) hides it
    assert main([*base, "--classes", "Pedestrian,Car", "--out", str(tmp_path / "both2")]) == 0
    assert types(tmp_path / "both2") == ["Car", "Pedestrian"]


def test_bag_run_passes_the_detector_options_and_classes(tmp_path, monkeypatch, capsys):
    """``bag run --detector pointpillars`` builds the detector with --detector-backend, --nms-overlap and the
    tracked classes, like ``reidmot run``."""
    pytest.importorskip("torch")
    import reidmot.detection.detector as det_mod

    seen = {}

    class Recorder:
        def __init__(self, **kw):
            seen.update(kw)
            raise ValueError("detector built")

    monkeypatch.setattr(det_mod, "PointPillarsDetector", Recorder)
    (tmp_path / "none").mkdir()
    rc = main(["bag", "run", "--bag", str(tmp_path / "none"), "--lidar-topic", "/points", "--detector",
               "pointpillars", "--detector-backend", "torch", "--nms-overlap", "exact", "--classes",
               "Pedestrian,Cyclist", "--out", str(tmp_path / "o")])
    assert rc == 2 and "detector built" in capsys.readouterr().err
    assert seen["backend"] == "torch" and seen["nms_overlap"] == "exact"
    assert tuple(seen["classes"]) == ("Pedestrian", "Cyclist")


def test_from_kitti_writes_logits_whatever_the_file_scale(tmp_path):
    """A detection file of probabilities (declared by its header, or by --score-scale) becomes logits in the bag
    (the unit bag run and the node read); scores that are all in [0, 1] without a declaration are refused."""
    from helpers_synth import make_dataset

    from reidmot.data.detections import Detections3D, logit, read_detections, write_ab3dmot_detections
    from reidmot.ros.bag import kitti_to_bag

    root, det = make_dataset(tmp_path / "kitti", frames=5, people=2, seed=1, miss=0.0)
    sd = read_detections(det / "0000.txt")
    probs = {f: Detections3D(d.boxes, scores=np.linspace(0.2, 0.9, len(d)), labels=d.labels, boxes2d=d.boxes2d,
                             alphas=d.alphas, score_scale="probability") for f, d in sd.frames.items()}
    p = tmp_path / "prob.txt"
    write_ab3dmot_detections(p, {f: Detections3D(d.boxes, scores=np.linspace(0.2, 0.9, len(d)), labels=d.labels,
                                                 boxes2d=d.boxes2d, alphas=d.alphas) for f, d in sd.frames.items()},
                             score_scale="probability")
    kitti_to_bag(root, "0000", tmp_path / "bag", detections=p, images=False, lidar=False)
    _, frames = read_bag_frames(tmp_path / "bag", BagTopics(detections=DEFAULT_TOPICS["detections"]))
    got = [fr.detections.scores for fr in frames]
    assert len(got) == 5
    for f, s in enumerate(got):
        np.testing.assert_allclose(s, probs[f].scores, rtol=1e-9)
        np.testing.assert_allclose(s, logit(np.linspace(0.2, 0.9, len(s))), rtol=1e-9)
    # the same scores without the header: ambiguous, refused before the bag is written
    bare = tmp_path / "bare.txt"
    bare.write_text("".join(line + "\n" for line in p.read_text().splitlines() if not line.startswith("#")))
    with pytest.raises(ValueError, match="cannot be told"):
        kitti_to_bag(root, "0000", tmp_path / "bag2", detections=bare, images=False, lidar=False)
    assert not (tmp_path / "bag2").exists()
    assert main(["bag", "from-kitti", "--kitti-root", str(root), "--seq", "0000", "--detections", str(bare),
                 "--score-scale", "probability", "--no-images", "--no-lidar", "--quiet",
                 "--out", str(tmp_path / "bag3")]) == 0
    _, frames = read_bag_frames(tmp_path / "bag3", BagTopics(detections=DEFAULT_TOPICS["detections"]))
    np.testing.assert_allclose(next(iter(frames)).detections.scores, probs[0].scores, rtol=1e-9)


def test_a_detections_table_without_scores_is_unscored():
    """No ``score`` field: the detections carry no scores (a tracker with a score threshold refuses them),
    instead of every detection reading as logit 1.0."""
    from reidmot.data.detections import Detections3D

    boxes = np.array([[1.0, 1.6, 10.0, 0.0, 0.8, 0.6, 1.75]])
    msg = M.table_to_cloud(boxes, ("x", "y", "z", "ry", "l", "w", "h"), 0)
    d = M.cloud_to_detections(msg)
    assert d.score_scale == "none" and len(d) == 1
    full = M.cloud_to_detections(M.detections_to_cloud(Detections3D(boxes, scores=[2.5]), 0))
    assert full.score_scale == "logit" and full.scores.tolist() == [2.5]


@pytest.mark.filterwarnings("error::pytest.PytestUnraisableExceptionWarning")  # the reader closed twice
def test_a_failed_replay_leaves_the_previous_results_folder(tmp_path):
    """bag run writes its results folder complete or not at all: an error (or Ctrl-C) mid-replay leaves the
    previous folder as it was and no partial folder; a folder that is not a results folder is refused."""
    from reidmot.data.detections import Detections3D
    from reidmot.ros.bag import run_bag
    from reidmot.tracking.config import get_preset

    d = Detections3D(np.array([[1.0, 1.6, 10.0, 0.0, 0.8, 0.6, 1.75]]), scores=[5.0], boxes2d=[[500, 100, 540, 200]])
    w = BagWriter(tmp_path / "b", "sqlite3")
    for f in range(5):
        w.write("/dets", M.POINTCLOUD2, M.detections_to_cloud(d, f * 100_000_000), f + 1)
    w.close()
    out = tmp_path / "out"
    run_bag(tmp_path / "b", BagTopics(detections="/dets"), get_preset("paper").replace(min_hits=1), out,
            log=lambda s: None)
    before = {p.relative_to(out): p.read_bytes() for p in out.rglob("*") if p.is_file()}
    assert {"config.yaml", "timing.json", "data/0000.txt"} <= {str(p) for p in before}

    def boom(res, frame, pipe):
        if res.index == 2:
            raise KeyboardInterrupt

    with pytest.raises(KeyboardInterrupt):
        run_bag(tmp_path / "b", BagTopics(detections="/dets"), get_preset("paper").replace(min_hits=3), out,
                observer=boom, log=lambda s: None)
    after = {p.relative_to(out): p.read_bytes() for p in out.rglob("*") if p.is_file()}
    assert after == before
    assert sorted(p.name for p in tmp_path.iterdir()) == ["b", "out"]  # no staging folder left
    other = tmp_path / "notes"
    other.mkdir()
    (other / "todo.txt").write_text("mine")
    with pytest.raises(ValueError, match="not a results folder"):
        run_bag(tmp_path / "b", BagTopics(detections="/dets"), get_preset("paper"), other, log=lambda s: None)
    assert [p.name for p in other.iterdir()] == ["todo.txt"]


def test_bag_run_checks_the_evaluation_and_calibration_inputs_first(tmp_path, capsys):
    """A --kitti-root without labels for the replayed sequence, or a missing --calib file, is one line (exit 2)
    before the replay: no results folder appears."""
    from reidmot.data.detections import Detections3D

    d = Detections3D(np.array([[1.0, 1.6, 10.0, 0.0, 0.8, 0.6, 1.75]]), scores=[5.0], boxes2d=[[500, 100, 540, 200]])
    w = BagWriter(tmp_path / "b", "sqlite3")
    for f in range(3):
        w.write("/dets", M.POINTCLOUD2, M.detections_to_cloud(d, f * 100_000_000), f + 1)
    w.close()
    kitti = tmp_path / "kitti" / "training"
    (kitti / "calib").mkdir(parents=True)
    (kitti / "label_02").mkdir()
    (kitti / "calib" / "0000.txt").write_text("")
    base = ["bag", "run", "--bag", str(tmp_path / "b"), "--detections-topic", "/dets", "--preset", "paper"]
    assert main([*base, "--kitti-root", str(tmp_path / "kitti"), "--out", str(tmp_path / "o1")]) == 2
    err = capsys.readouterr().err
    assert "no labels to evaluate against" in err and "label_02/0000.txt" in err and len(err.splitlines()) == 1
    assert not (tmp_path / "o1").exists()
    assert main([*base, "--calib", str(tmp_path / "nope.txt"), "--out", str(tmp_path / "o2")]) == 2
    assert "nope.txt" in capsys.readouterr().err and not (tmp_path / "o2").exists()


def test_bag_run_checks_the_device_before_building_networks(tmp_path, capsys):
    """``--device cuda`` without a GPU (ReID on torch) is one line, exit 2 — it was a CUDA traceback from the
    network build; a missing --bag is named before any network is built."""
    torch = pytest.importorskip("torch")
    if torch.cuda.is_available():
        pytest.skip("this machine has a GPU")
    d = tmp_path / "b"
    d.mkdir()
    rc = main(["bag", "run", "--bag", str(d), "--detections-topic", "/d", "--reid-model", "osnet_x0_25",
               "--reid-backend", "torch", "--device", "cuda:0", "--assoc", "two_step", "--allow-untrained",
               "--out", str(tmp_path / "o")])
    err = capsys.readouterr().err
    assert rc == 2 and "--device cuda:0: no CUDA GPU" in err and len(err.strip().splitlines()) == 1, err
    rc = main(["bag", "run", "--bag", str(tmp_path / "missing"), "--detections-topic", "/d", "--reid-model",
               "osnet_x0_25", "--assoc", "two_step", "--allow-untrained", "--out", str(tmp_path / "o")])
    err = capsys.readouterr().err
    assert rc == 2 and "--bag" in err and "missing: not found" in err and "warning" not in err, err


def test_an_interrupted_conversion_leaves_nothing(tmp_path, monkeypatch):
    """Ctrl-C (or an error) while ``bag from-kitti`` writes: no bag and no temporary folder are left."""
    from helpers_synth import make_dataset

    from reidmot.ros.bag import kitti_to_bag

    root, det = make_dataset(tmp_path / "kitti", frames=5, people=2, seed=1, miss=0.0)
    real = M.detections_to_cloud
    calls = []

    def interrupt(d, s, *a):
        calls.append(s)
        if len(calls) == 3:
            raise KeyboardInterrupt
        return real(d, s, *a)

    monkeypatch.setattr(M, "detections_to_cloud", interrupt)
    out = tmp_path / "bags" / "0000"
    with pytest.raises(KeyboardInterrupt):
        kitti_to_bag(root, "0000", out, detections=det / "0000.txt", images=False, lidar=False)
    assert list((tmp_path / "bags").iterdir()) == []
