"""The ROS 2 node for real: start ``reidmot ros2`` in a subprocess, publish simulated frames (detections, images,
CameraInfo) on the loopback interface only, and read the tracks back. Skipped without rclpy (the ``ros`` extra)."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

pytest.importorskip("rclpy")
pytest.importorskip("rosbags")

from reidmot.data.detections import Detections3D  # noqa: E402
from reidmot.geometry.frames import Calibration  # noqa: E402
from reidmot.online.pipeline import Pipeline, SensorFrame  # noqa: E402
from reidmot.ros import messages as M  # noqa: E402
from reidmot.tracking.config import get_preset  # noqa: E402

P2 = np.array([[721.5377, 0.0, 609.5593, 44.85728], [0.0, 721.5377, 172.854, 0.2163791], [0.0, 0.0, 1.0, 0.002745884]])
FRAMES = 36
OCCLUDED = range(12, 23)  # person A unseen for 11 frames: survives with max_age 12, not with the preset's 10
BASE = 1_700_000_000_000_000_000
NS = f"/reidmot_test_{os.getpid()}"  # topics of this test run only


def scene():
    rng = np.random.default_rng(7)
    out = []
    for f in range(FRAMES):
        boxes = []
        if f not in OCCLUDED:
            boxes.append([-2.0 + 0.05 * f, 1.6, 10.0, 0.0, 0.8, 0.6, 1.75])
        boxes.append([2.5 - 0.04 * f, 1.6, 14.0, 0.0, 0.8, 0.6, 1.75])
        b = np.array(boxes)
        b[:, [0, 2]] += rng.normal(0, 0.02, (len(b), 2))
        out.append(Detections3D(b, scores=np.full(len(b), 5.0)))
    return out


def image_of(dets):
    """Each person painted as a rectangle of its own colour (A red, B blue) on grey, where it projects."""
    from reidmot.geometry.projection import project_boxes_to_image

    img = np.full((375, 1242, 3), 90, dtype=np.uint8)
    b2, valid = project_boxes_to_image(dets.boxes, P2, (1242, 375))
    for box, (x1, y1, x2, y2), ok in zip(dets.boxes, b2, valid, strict=True):
        if ok:
            img[int(y1):int(y2), int(x1):int(x2)] = (200, 30, 30) if box[2] < 12 else (30, 30, 200)
    return img


def offline_tracks(cfg, embedder=None, info=None):
    pipe = Pipeline(cfg, calib=Calibration(P2=P2), image_size=(1242, 375), embedder=embedder)
    out = []
    for f, d in enumerate(scene()):
        tracks = pipe.step(SensorFrame(stamp=(BASE + f * 100_000_000) * 1e-9, detections=d, image=image_of(d))).tracks
        out.append(M.tracks_to_table(tracks, 10.0, None, M.track_covariances(pipe.tracker)))
    if info is not None:
        info.update(pipe.info)
    return out


def stop_node_process(client_node, proc, log, sig) -> None:
    """End a test's rclpy client, then send ``sig`` to the node process (killed after 20 s) and close its log."""
    import rclpy

    client_node.destroy_node()
    rclpy.shutdown()
    proc.send_signal(sig)
    try:
        proc.wait(timeout=20)
    except subprocess.TimeoutExpired:
        proc.kill()
    log.close()


@pytest.fixture
def ros_env(monkeypatch):
    env = {"ROS_DOMAIN_ID": str(100 + os.getpid() % 100), "ROS_AUTOMATIC_DISCOVERY_RANGE": "LOCALHOST",
           "RMW_IMPLEMENTATION": "rmw_fastrtps_cpp"}
    for k, v in env.items():
        monkeypatch.setenv(k, v)
    monkeypatch.delenv("ROS_LOCALHOST_ONLY", raising=False)
    src = str(Path(__file__).resolve().parents[1] / "src")
    monkeypatch.setenv("PYTHONPATH", src + os.pathsep + os.environ.get("PYTHONPATH", ""))
    return env


def test_node_tracks_through_an_occlusion_with_persistent_ids(ros_env, tmp_path):
    import rclpy
    from rclpy.qos import QoSProfile, ReliabilityPolicy
    from sensor_msgs.msg import CameraInfo, Image, PointCloud2

    log = open(tmp_path / "node.log", "w")  # noqa: SIM115
    node_proc = subprocess.Popen(
        [sys.executable, "-m", "reidmot.cli", "ros2", "--fastdds-profile", "--ros-args", "-p", "input_reliability:=reliable",
         "-p", f"image_topic:={NS}/image", "-p", f"camera_info_topic:={NS}/info", "-p", f"detections_topic:={NS}/dets",
         "-p", f"markers_topic:={NS}/markers", "-p", f"tracks_topic:={NS}/tracks",
         "-p", "max_age:=12", "-p", "ego_motion:=false", "-p", "sync_timeout:=5.0", "-p", "association:=two_step",
         "-p", "reid_model:=color_histogram"],
        stdout=log, stderr=subprocess.STDOUT)
    rclpy.init()
    node = rclpy.create_node("reidmot_test_publisher")
    try:
        qos = QoSProfile(depth=50, reliability=ReliabilityPolicy.RELIABLE)
        pub_det = node.create_publisher(PointCloud2, f"{NS}/dets", qos)
        pub_img = node.create_publisher(Image, f"{NS}/image", qos)
        pub_info = node.create_publisher(CameraInfo, f"{NS}/info", qos)
        got: dict[int, np.ndarray] = {}
        markers: list = []

        def on_tracks(raw):
            msg = M.deserialize(raw, M.POINTCLOUD2)
            cols = M.cloud_fields(msg)
            got[M.stamp_ns(msg)] = np.column_stack([cols[c] for c in M.TRACK_FIELDS]).reshape(-1, len(M.TRACK_FIELDS))

        node.create_subscription(PointCloud2, f"{NS}/tracks", on_tracks, qos, raw=True)
        from visualization_msgs.msg import MarkerArray

        node.create_subscription(MarkerArray, f"{NS}/markers",
                                 lambda raw: markers.append(M.deserialize(raw, M.MARKER_ARRAY)), qos, raw=True)

        def spin_until(cond, timeout):
            end = time.monotonic() + timeout
            while not cond() and time.monotonic() < end:
                rclpy.spin_once(node, timeout_sec=0.05)
                assert node_proc.poll() is None, (tmp_path / "node.log").read_text()
            return cond()

        assert spin_until(lambda: min(p.get_subscription_count() for p in (pub_det, pub_img, pub_info)) > 0
                          and node.count_publishers(f"{NS}/tracks") > 0, 60), (tmp_path / "node.log").read_text()
        calib = Calibration(P2=P2)
        info_sent = False
        for f, dets in enumerate(scene()):
            s = BASE + f * 100_000_000
            pub_info.publish(M.serialize(M.camera_info_msg(calib, (1242, 375), s), M.CAMERA_INFO))
            if not info_sent:  # the node tracks only once it has the calibration (box2d projection needs P2)
                assert spin_until(lambda: "camera calibration received" in (tmp_path / "node.log").read_text(), 20), \
                    (tmp_path / "node.log").read_text()  # a log line, not a fixed wait: the node may be slow under load
                info_sent = True
            pub_img.publish(M.serialize(M.image_to_msg(image_of(dets), s), M.IMAGE))
            pub_det.publish(M.serialize(M.detections_to_cloud(dets, s), M.POINTCLOUD2))
            assert spin_until(lambda s=s: s in got, 20), f"no tracks for frame {f}: " + (tmp_path / "node.log").read_text()
        # an out-of-order frame (the stamp of frame 34 again: less than reset_on_jump_back before the last one)
        # is rejected with a message, not tracked
        n_before = len(got)
        old = BASE + (FRAMES - 2) * 100_000_000
        pub_img.publish(M.serialize(M.image_to_msg(image_of(scene()[FRAMES - 2]), old), M.IMAGE))
        pub_det.publish(M.serialize(M.detections_to_cloud(scene()[FRAMES - 2], old), M.POINTCLOUD2))
        assert spin_until(lambda: "out-of-order frame stamp" in (tmp_path / "node.log").read_text(), 20)
        spin_until(lambda: False, 0.5)
        assert len(got) == n_before
    finally:
        stop_node_process(node, node_proc, log, signal.SIGINT)
    assert node_proc.returncode == 130, (tmp_path / "node.log").read_text()  # Ctrl-C: summary, then exit 130

    tables = [got[BASE + f * 100_000_000] for f in range(FRAMES)]
    from reidmot.reid.embedder import ColorHistogramEmbedder

    cfg = get_preset("default").replace(max_age=12, ego_motion=False, association="two_step")
    info: dict = {}
    expected = offline_tracks(cfg, ColorHistogramEmbedder(), info)
    # the node embedded the crops of every frame's image, as the offline pipeline did
    text = (tmp_path / "node.log").read_text()
    assert f"frames received {FRAMES + 1}, tracked {FRAMES}, dropped 1 {{'out_of_order': 1}}" in text, text
    assert f"'crops_embedded': {info['crops_embedded']}," in text and info["crops_embedded"] == 2 * FRAMES - len(OCCLUDED)
    assert "'frames_geometry_only': 0" in text
    for f, (a, b) in enumerate(zip(tables, expected, strict=True)):
        assert np.array_equal(a, b), f"frame {f}: node {a[:, :3]} vs offline {b[:, :3]}"
    # person A (x < 0 before the occlusion) keeps its ID across it
    X = M.TRACK_FIELDS.index("x")
    before = tables[OCCLUDED.start - 1]
    after = tables[OCCLUDED.stop + 1]
    id_a = int(before[before[:, X] < 0.5, 0][0])
    id_b = int(before[before[:, X] > 1.0, 0][0])
    a_after = after[np.abs(after[:, X] - (-2.0 + 0.05 * (OCCLUDED.stop + 1))) < 0.5]
    assert int(a_after[0, 0]) == id_a and id_b in after[:, 0].astype(int) and id_a != id_b
    assert {int(r[0]) for t in tables for r in t} == {id_a, id_b}
    # with the preset's max_age (10) the same occlusion breaks A's identity: the parameter reached the tracker
    short = offline_tracks(get_preset("default").replace(ego_motion=False, association="two_step"),
                           ColorHistogramEmbedder())
    assert len({int(r[0]) for t in short for r in t}) == 3
    # markers: a box, a label and an arrow per track; colours fixed per ID
    boxes = [m for ma in markers for m in ma.markers if m.ns == "box" and m.action == 0]
    colours = {}
    for m in boxes:
        colours.setdefault(m.id, (m.color.r, m.color.g, m.color.b))
        assert colours[m.id] == (m.color.r, m.color.g, m.color.b)
    assert set(colours) == {id_a, id_b} and any(m.ns == "label" and m.text == str(id_a) for ma in markers
                                                 for m in ma.markers)


def test_node_passes_classes_and_detector_options(monkeypatch):
    """The node's ``classes`` reach the Pipeline (per-class trackers) and the detector, with
    ``detector_backend``/``nms_overlap``, as ``reidmot run``/``bag run`` pass them."""
    import rclpy

    import reidmot.detection.detector as det_mod
    from reidmot.ros.node import TrackerNode

    seen = {}

    class Recorder:
        def __init__(self, **kw):
            seen.update(kw)
            raise ValueError("detector built")

    monkeypatch.setattr(det_mod, "PointPillarsDetector", Recorder)
    rclpy.init(domain_id=100 + os.getpid() % 100)
    try:
        with pytest.raises(ValueError, match="detector built"):
            TrackerNode(lidar_topic=f"{NS}/points", detector_backend="torch", nms_overlap="exact",
                        classes="Pedestrian,Cyclist")
        assert seen["backend"] == "torch" and seen["nms_overlap"] == "exact"
        assert tuple(seen["classes"]) == ("Pedestrian", "Cyclist")
        node = TrackerNode(detections_topic=f"{NS}/dets", classes="Car,Pedestrian", box2d_source="detection")
        try:
            assert node._ensure_pipeline() and node.pipeline.classes == ("Car", "Pedestrian")
        finally:
            node.destroy_node()
    finally:
        rclpy.shutdown()


def test_a_bad_ros_parameter_is_one_line(capsys):
    """``-p input_depth:=abc`` (wrong type) or an invalid topic name: one line, exit 2, no traceback."""
    from reidmot.cli import main

    for arg, what in (("input_depth:=abc", "input_depth"), ("detections_topic:=bad topic", "bad topic")):
        rc = main(["ros2", "--ros-args", "-p", arg])
        err = capsys.readouterr().err
        assert rc == 2 and "reidmot ros2: error: ROS parameter" in err and what in err, err
        assert len(err.strip().splitlines()) == 1, err


def test_node_resolves_emb_threshold_auto_from_a_calibration_file(tmp_path):
    """``-p emb_threshold:=auto -p reid_calibration:=FILE``: the node's tracker uses the calibrated threshold
    (the node had no way to name a calibration file that is not the weights' sidecar)."""
    import json

    import rclpy

    from reidmot.ros.node import TrackerNode

    cal = tmp_path / "cal.json"
    cal.write_text(json.dumps({"threshold": 0.7312}))
    rclpy.init(domain_id=100 + os.getpid() % 100)
    try:
        node = TrackerNode(detections_topic=f"{NS}/dets", reid_model="color_histogram", emb_threshold="auto",
                           association="two_step", reid_calibration=str(cal))
        try:
            assert node.config.emb_threshold == 0.7312
        finally:
            node.destroy_node()
    finally:
        rclpy.shutdown()


def test_a_cuda_device_without_a_gpu_is_one_line(capsys):
    """``-p device:=cuda`` on a machine without a GPU: one line naming the parameter, exit 2 (it was a torch
    traceback from the detector's construction)."""
    import torch

    from reidmot.cli import main

    if torch.cuda.is_available():
        pytest.skip("this machine has a GPU")
    rc = main(["ros2", "--ros-args", "-p", "device:=cuda", "-p", f"lidar_topic:={NS}/points"])
    err = capsys.readouterr().err
    assert rc == 2 and "parameter device cuda: no CUDA GPU" in err, err
    assert len(err.strip().splitlines()) == 1, err
    rc = main(["ros2", "--ros-args", "-p", "device:=cuda", "-p", f"lidar_topic:={NS}/points", "-p",
               "reid_model:=osnet_x0_25", "-p", "allow_untrained:=true"])  # the embedder is built first
    err = capsys.readouterr().err
    assert rc == 2 and "parameter device cuda: no CUDA GPU" in err and len(err.strip().splitlines()) == 1, err
    import rclpy

    from reidmot.ros.node import TrackerNode

    rclpy.init(domain_id=100 + os.getpid() % 100)
    try:  # no network runs on the device: accepted, as reidmot track/bag run accept it
        TrackerNode(detections_topic=f"{NS}/dets", device="cuda", reid_model="color_histogram").destroy_node()
    finally:
        rclpy.shutdown()


def _launch_command(launch_file: Path, **args) -> list[str]:
    """The command of the shipped ROS 2 YAML launch description, its substitutions resolved as ``ros2 launch``
    does (``$(dirname)``, ``$(var NAME)`` with the arguments' defaults); ``reidmot`` run from this checkout."""
    import re
    import shlex

    import yaml

    entries = yaml.safe_load(launch_file.read_text())["launch"]
    values = {e["arg"]["name"]: e["arg"].get("default", "") for e in entries if "arg" in e}
    values.update(args)
    (exe,) = [e["executable"] for e in entries if "executable" in e]

    def resolve(text):
        text = re.sub(r"\$\(var (\w+)\)", lambda m: values[m.group(1)], text)
        return text.replace("$(dirname)", str(launch_file.parent))

    cmd = shlex.split(resolve(exe["cmd"]))
    assert cmd[:2] == ["reidmot", "ros2"], cmd
    return [sys.executable, "-m", "reidmot.cli", *cmd[1:]]


def test_the_shipped_launch_description_starts_the_node_with_the_shipped_parameters(ros_env, tmp_path):
    """reidmot.launch.yaml runs ``reidmot ros2 --ros-args --params-file reidmot_params.yaml``: the node starts with
    the file's settings, says ready, and a runtime change over the parameter service applies or is refused."""
    import rclpy
    from rclpy.parameter import Parameter
    from rclpy.parameter_client import AsyncParameterClient

    from reidmot.commands.ros import SHIPPED

    cmd = _launch_command(SHIPPED["launch"], fastdds="--fastdds-profile")
    params_file = cmd[cmd.index("--params-file") + 1]
    assert Path(params_file) == SHIPPED["params"] and SHIPPED["params"].is_file()
    log = open(tmp_path / "node.log", "w")  # noqa: SIM115
    proc = subprocess.Popen(cmd, stdout=log, stderr=subprocess.STDOUT)
    rclpy.init()
    node = rclpy.create_node("reidmot_test_param_client")
    try:
        end = time.monotonic() + 120
        while "ready: models loaded" not in (tmp_path / "node.log").read_text() and time.monotonic() < end:
            assert proc.poll() is None, (tmp_path / "node.log").read_text()
            time.sleep(0.1)
        text = (tmp_path / "node.log").read_text()
        # the file's values (the preset's would be ego_motion True and no topics)
        # (the file names an image topic; without a reid_model the node does not subscribe it)
        assert "image_topic /camera/image_raw is not subscribed" in text, text
        assert "driving topic /reidmot/detections, image None, camera info /camera/camera_info; inputs auto" in text, text
        assert "'ego_motion': False" in text and "'min_hits': 5" in text, text  # the preset has True and 3
        client = AsyncParameterClient(node, "reidmot_tracker")
        assert client.wait_for_services(timeout_sec=60), text

        def call(name, value):
            fut = client.set_parameters([Parameter(name, value=value)])
            rclpy.spin_until_future_complete(node, fut, timeout_sec=30)
            assert fut.done(), (tmp_path / "node.log").read_text()
            return fut.result().results[0]

        ok = call("max_age", 12)
        refused = call("memory", "ema")
        assert ok.successful and not refused.successful and "restart the node" in refused.reason, refused.reason
        get = client.get_parameters(["max_age", "memory"])
        rclpy.spin_until_future_complete(node, get, timeout_sec=30)
        assert [v.integer_value for v in get.result().values][:1] == [12] and get.result().values[1].string_value == "cma"
    finally:
        stop_node_process(node, proc, log, signal.SIGTERM)
    text = (tmp_path / "node.log").read_text()
    assert proc.returncode == 143 and "parameters max_age=12: applied from the next frame" in text, text
