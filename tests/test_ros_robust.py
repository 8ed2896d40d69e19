"""The ROS 2 node as a robot runs it for hours, in process: messages are fed to the node's own subscription
callbacks (no DDS discovery, so no timing races under load) and what it publishes is recorded. Malformed
messages, calibration changes, time jumps, a slow tracker, runtime parameters and the output conventions.
Skipped without rclpy (the ``ros`` extra)."""

from __future__ import annotations

import os
import re
import time

import numpy as np
import pytest

pytest.importorskip("rclpy")
pytest.importorskip("diagnostic_msgs")

from reidmot.data.detections import Detections3D  # noqa: E402
from reidmot.geometry.frames import Calibration  # noqa: E402
from reidmot.ros import messages as M  # noqa: E402

P2 = np.array([[721.5377, 0.0, 609.5593, 44.85728], [0.0, 721.5377, 172.854, 0.2163791], [0.0, 0.0, 1.0, 0.002745884]])
BASE = 1_700_000_000_000_000_000
PERIOD = 100_000_000
NS = f"/reidmot_robust_{os.getpid()}"


def dets_at(f: int) -> Detections3D:
    b = np.array([[-2.0 + 0.05 * f, 1.6, 10.0, 0.0, 0.8, 0.6, 1.75], [2.5 - 0.04 * f, 1.6, 14.0, 0.0, 0.8, 0.6, 1.75]])
    return Detections3D(b, scores=np.full(2, 5.0))


def image_at(f: int, size=(1242, 375)) -> np.ndarray:
    img = np.full((size[1], size[0], 3), 90, dtype=np.uint8)
    img[100:300, 400:500] = (200, 30, 30)
    img[120:260, 800:860] = (30, 30, 200)
    return img


@pytest.fixture
def make_node(monkeypatch):
    import rclpy

    from reidmot.ros.node import TrackerNode

    published: list[tuple[str, bytes]] = []

    def record(self, pub, data):
        published.append((pub.topic_name, bytes(data)))

    monkeypatch.setattr(TrackerNode, "_publish", record)
    rclpy.init(domain_id=150 + os.getpid() % 50)
    nodes = []

    def make(**kw):
        kw = {"detections_topic": f"{NS}/dets", "markers_topic": f"{NS}/markers", "tracks_topic": f"{NS}/tracks",
              "status_topic": f"{NS}/status", "diagnostics_topic": f"{NS}/diagnostics", "ego_motion": False, **kw}
        node = TrackerNode(**kw)
        node.published = published
        nodes.append(node)
        return node

    try:
        yield make
    finally:
        for n in nodes:
            n.destroy_node()
        rclpy.shutdown()


def feed(node, key: str, msg, typename: str | None = None) -> None:
    """Deliver one message (or raw bytes) through the node's own subscription callback, as the executor would."""
    raw = msg if isinstance(msg, bytes) else M.serialize(msg, typename)
    node._subs[key].callback(raw)


def frame(node, f: int, image=True, dets=None, stamp=None) -> None:
    s = BASE + f * PERIOD if stamp is None else stamp
    if image is True:
        feed(node, "image", M.image_to_msg(image_at(f), s), M.IMAGE)
    elif image is not None:
        feed(node, "image", image, M.IMAGE)
    feed(node, "driving", M.detections_to_cloud(dets_at(f) if dets is None else dets, s), M.POINTCLOUD2)
    assert node.worker.wait_idle(10)


def camera_info(stamp=BASE, P=P2, size=(1242, 375)):
    return M.camera_info_msg(Calibration(P2=P), size, stamp)


def tables(node) -> list[np.ndarray]:
    out = []
    for topic, data in node.published:
        if topic == f"{NS}/tracks":
            cols = M.cloud_fields(M.deserialize(data, M.POINTCLOUD2))
            out.append(np.column_stack([cols[c] for c in M.TRACK_FIELDS]).reshape(-1, len(M.TRACK_FIELDS)))
    return out


def log_lines(text: str, pattern: str) -> int:
    return sum(1 for line in text.splitlines() if re.search(pattern, line))


def test_malformed_messages_keep_the_node_running_with_one_line_each_and_it_recovers(make_node, capfd):
    node = make_node(image_topic=f"{NS}/image", camera_info_topic=f"{NS}/info", reid_model="color_histogram",
                     association="two_step", log_throttle=60.0)
    # a CameraInfo with an all-zero P before any good one: ignored, frames wait for a calibration
    zero = camera_info()
    zero.p = np.zeros(12)
    for _ in range(3):
        feed(node, "camera_info", zero, M.CAMERA_INFO)
    frame(node, 0)
    assert node.counts["dropped_no_calibration"] == 1 and node.calib is None
    feed(node, "camera_info", camera_info(), M.CAMERA_INFO)  # a good one replaces it
    frame(node, 1)
    assert node.counts["tracked"] == 1 and node.pipeline.info["crops_embedded"] == 2
    # images the node cannot use: 16UC1, a wrong step, a size that contradicts CameraInfo -> geometry alone
    deep = M.make(M.IMAGE, header=M.header(0, "camera"), height=375, width=1242, encoding="16UC1", step=2484,
                  data=np.zeros(375 * 2484, dtype=np.uint8))
    short = M.image_to_msg(image_at(0), 0)
    short.step = 1000
    small = M.image_to_msg(image_at(0, (640, 480)), 0)
    f = 2
    for bad in (deep, short, small):
        for _ in range(3):
            bad.header = M.header(BASE + f * PERIOD, "camera")
            frame(node, f, image=bad)
            f += 1
    assert node.counts["tracked"] == 10 and node.counts["without_image"] == 9
    assert node.pipeline.info["crops_embedded"] == 2  # none of the bad images was cut
    # detections: a NaN row (dropped, the other tracked), garbage bytes, a table without box fields, empty
    nan = dets_at(f).boxes.copy()
    nan[0, 0] = np.nan
    table = M.table_to_cloud(np.column_stack([nan, np.full(2, 5.0)]), ("x", "y", "z", "ry", "l", "w", "h", "score"),
                             BASE + f * PERIOD)
    feed(node, "image", M.image_to_msg(image_at(f), BASE + f * PERIOD), M.IMAGE)
    feed(node, "driving", table, M.POINTCLOUD2)
    assert node.worker.wait_idle(10)
    assert node.counts["tracked"] == 11 and node.pipeline.info["crops_embedded"] == 3  # the valid row's crop
    f += 1
    feed(node, "driving", b"\x00\x01\x00\x00garbage")
    feed(node, "driving", M.table_to_cloud(np.zeros((1, 2)), ("a", "b"), BASE + f * PERIOD), M.POINTCLOUD2)
    feed(node, "image", b"\x00\x01\x00\x00")
    feed(node, "camera_info", b"\x00\x01\x00\x00")
    frame(node, f, dets=Detections3D(np.zeros((0, 7)), scores=np.zeros(0)))
    # the garbage and the table without box fields: counted drops (every received frame tracked or dropped)
    assert node.counts["dropped_invalid"] == 2 and node.counts["tracked"] == 12
    dropped = sum(v for k, v in node.counts.items() if k.startswith("dropped_"))
    assert node.counts["received"] == node.counts["tracked"] + dropped
    # recovery: a good frame uses its image again
    f += 1
    frame(node, f)
    assert node.counts["tracked"] == 13 and node.pipeline.info["crops_embedded"] == 5
    # a changed CameraInfo is applied; a zero one after a good one is reported and ignored
    feed(node, "camera_info", camera_info(P=P2 * np.array([[1.1], [1.1], [1.0]])), M.CAMERA_INFO)
    f += 1
    frame(node, f)
    assert np.isclose(node.pipeline.calib.P2[0, 0], 1.1 * P2[0, 0])
    assert np.isclose(node.pipeline.tracker.P2[0, 0], 1.1 * P2[0, 0])
    feed(node, "camera_info", zero, M.CAMERA_INFO)
    f += 1
    frame(node, f)
    assert np.isclose(node.pipeline.calib.P2[0, 0], 1.1 * P2[0, 0])
    text = capfd.readouterr().err
    # one line per condition (the throttle is 60 s here), each naming what was wrong
    for pattern in ("all-zero projection matrix", "16UC1", "step 1000", "640x480 pixels, CameraInfo says",
                    "detection rows dropped", "no field", "camera calibration changed"):
        assert log_lines(text, pattern) == 1, (pattern, text)
    assert log_lines(text, r"\.callback|Traceback") == 0, text
    assert log_lines(text, "message dropped: ") == 2, text  # garbage bytes on image, camera info: one line each
    assert log_lines(text, r"dropped: /reidmot_robust_\d+/dets: not a PointCloud2") == 1, text


def test_time_jumps_reset_the_tracker_and_gaps_are_logged_every_time(make_node, capfd):
    node = make_node(box2d_source="detection", min_hits=1)
    for f in range(5):
        frame(node, f, image=None)
    first_ids = set(tables(node)[-1][:, 0].astype(int))
    # two 5 s gaps: one warning each, the tracker predicts through (tracks die of max_age, new IDs)
    frame(node, 54, image=None)
    frame(node, 104, image=None)
    # a small step back (less than reset_on_jump_back): dropped, counted
    frame(node, 103, image=None)
    assert node.counts["dropped_out_of_order"] == 1
    # the player restarts at the first stamp: the tracker is reset, IDs start again, markers cleared
    n_pub = len(node.published)
    for f in range(3):
        frame(node, f, image=None)
    text = capfd.readouterr().err
    assert log_lines(text, r"stamps jumped forward by 5\.00 s") == 2, text
    assert log_lines(text, "time jumped back") == 1, text
    assert node.counts["resets"] == 1 and node.counts["tracked"] == 10
    assert set(tables(node)[-1][:, 0].astype(int)) == first_ids
    markers = [M.deserialize(d, M.MARKER_ARRAY) for t, d in node.published[n_pub:] if t == f"{NS}/markers"]
    assert markers[0].markers[0].action == 3  # DELETEALL before the new run's markers
    assert node.pipeline.info["frames"] == 3


def test_a_slow_tracker_drops_old_frames_counted_and_predicts_through(make_node, monkeypatch):
    from reidmot.online.pipeline import Pipeline

    node = make_node(box2d_source="detection", min_hits=1)
    step = Pipeline.step

    def slow(self, fr):
        time.sleep(0.4)  # much slower than feeding 12 small messages, even under load
        return step(self, fr)

    monkeypatch.setattr(Pipeline, "step", slow)
    for f in range(12):  # 12 frames faster than the tracker: the executor side never blocks
        feed(node, "driving", M.detections_to_cloud(dets_at(f), BASE + f * PERIOD), M.POINTCLOUD2)
    assert node.worker.wait_idle(10)
    c = node.counts
    assert c["received"] == 12 and c["tracked"] + c["dropped_busy"] == 12 and c["dropped_busy"] >= 6
    assert len(node.dropped_stamps) == c["dropped_busy"] and all(cause == "busy" for cause, _ in node.dropped_stamps)
    first = min(M.stamp_ns(M.deserialize(d, M.POINTCLOUD2)) for t, d in node.published if t == f"{NS}/tracks")
    # one predicted step per stamp skipped after the first tracked frame
    assert node.pipeline.info["frames_inserted"] == sum(s > first for _, s in node.dropped_stamps)
    assert node._last_tracked_stamp == BASE + 11 * PERIOD  # the newest frame is always tracked
    assert len(tables(node)[-1]) == 2  # both people still tracked (one ID each) through the skipped stamps
    assert {int(i) for t in tables(node) for i in t[:, 0]} == {1, 2}


def test_runtime_parameters_apply_from_the_next_frame_or_are_refused_with_the_reason(make_node):
    from rclpy.parameter import Parameter

    node = make_node(box2d_source="detection")
    frame(node, 0, image=None)
    (res,) = node.set_parameters([Parameter("max_age", value=3)])
    assert res.successful
    (res,) = node.set_parameters([Parameter("min_hits", value=2)])  # before the next frame: both apply
    assert res.successful
    frame(node, 1, image=None)
    assert node.pipeline.tracker.config.max_age == 3 and node.config.max_age == 3
    assert node.pipeline.tracker.config.min_hits == 2
    (res,) = node.set_parameters([Parameter("sync_timeout", value=0.5)])
    assert res.successful and node.runtime["sync_timeout"] == 0.5
    refused = {"memory": "ema", "ego_motion": True, "detections_topic": "/other",
               "max_age": "abc", "association": "two_step", "sync_slop": -1.0}
    reasons = {}
    for name, value in refused.items():
        (res,) = node.set_parameters([Parameter(name, value=value)])
        assert not res.successful, name
        reasons[name] = res.reason
    frame(node, 2, image=None)
    assert node.pipeline.tracker.config.max_age == 3 and node.pipeline.tracker.config.memory == "cma"
    assert "memory" in reasons["memory"] and "restart the node" in reasons["memory"]
    assert "ego_motion" in reasons["ego_motion"] and "read once at start" in reasons["detections_topic"]
    assert "max_age" in reasons["max_age"] and "appearance" in reasons["association"]
    assert "sync_slop" in reasons["sync_slop"]
    assert node.get_parameter("max_age").value == 3  # a refused value is not stored either


def test_an_unexpected_error_checking_a_parameter_is_a_refusal_not_the_end_of_the_node(make_node, monkeypatch):
    from rclpy.parameter import Parameter

    import reidmot.ros.node as node_module

    node = make_node(box2d_source="detection")
    frame(node, 0, image=None)

    def broken(*a, **kw):
        raise KeyError("boom")

    monkeypatch.setattr(node_module, "refusal", broken)
    (res,) = node.set_parameters([Parameter("max_age", value=4)])
    assert not res.successful and res.reason == "KeyError: 'boom'", res.reason
    frame(node, 1, image=None)
    assert node.counts["tracked"] == 2 and node.get_parameter("max_age").value != 4


def test_outputs_in_the_output_frame_with_class_velocity_covariance_and_marker_lifetime(make_node):
    # base_link <- camera_rect: x forward = z_cam, y left = -x_cam, z up = -y_cam, camera 1.5 m above base_link
    T = np.array([[0.0, 0, 1, 0.2], [-1, 0, 0, 0], [0, -1, 0, 1.5]])
    node = make_node(box2d_source="detection", min_hits=1, output_frame="base_link",
                     output_transform=T.reshape(-1).tolist(), marker_lifetime=0.3)
    for f in range(6):
        frame(node, f, image=None)
    tab = tables(node)[-1]
    col = {c: i for i, c in enumerate(M.TRACK_FIELDS)}
    row = tab[np.argmin(tab[:, col["y"]] * -1)]  # person A: left of the camera -> largest y in base_link
    box = dets_at(5).boxes[0]
    assert np.allclose(row[[col["x"], col["y"], col["z"]]], T[:, :3] @ box[:3] + T[:, 3], atol=0.1)
    assert row[col["class"]] == M.CLASS_IDS["Pedestrian"]
    # A walks +0.05 m/frame along x_cam = 0.5 m/s along -y of base_link
    assert np.allclose(row[[col["vx"], col["vy"], col["vz"]]], [0.0, -0.5, 0.0], atol=0.1)
    assert row[col["var_pos"]] > 0 and row[col["var_vel"]] > 0 and np.isfinite(row[col["cov_pos_vel"]])
    cloud = M.deserialize([d for t, d in node.published if t == f"{NS}/tracks"][-1], M.POINTCLOUD2)
    assert cloud.header.frame_id == "base_link"
    arrays = [M.deserialize(d, M.MARKER_ARRAY) for t, d in node.published if t == f"{NS}/markers"]
    assert arrays[0].markers[0].action == 3  # DELETEALL when the node starts
    boxes = [m for m in arrays[-1].markers if m.ns == "box"]
    assert all(m.header.frame_id == "base_link" and abs(m.lifetime.nanosec - 3e8) < 1 for m in boxes)
    node.close()
    last = M.deserialize([d for t, d in node.published if t == f"{NS}/markers"][-1], M.MARKER_ARRAY)
    assert [m.action for m in last.markers] == [3]  # DELETEALL when it stops
    status = [M.deserialize(d, "std_msgs/msg/String").data for t, d in node.published if t == f"{NS}/status"]
    assert status == ["ready", "stopped"]


def test_an_output_frame_without_its_transform_is_refused(make_node):
    with pytest.raises(ValueError, match="output_frame 'base_link' needs output_transform"):
        make_node(output_frame="base_link")


def test_diagnostics_report_rates_latency_drops_and_warn_when_images_stop(make_node):
    node = make_node(image_topic=f"{NS}/image", camera_info_topic=f"{NS}/info", box2d_source="detection",
                     image_timeout=0.2, reid_model="color_histogram", association="two_step")
    feed(node, "camera_info", camera_info(), M.CAMERA_INFO)
    for f in range(3):
        frame(node, f)
    time.sleep(0.3)
    frame(node, 3, image=None)  # the images stopped: released by the sync timeout
    time.sleep(0.3)
    node._on_timer()
    assert node.worker.wait_idle(5)
    node._on_diagnostics()
    diag = M.deserialize([d for t, d in node.published if t == f"{NS}/diagnostics"][-1],
                         "diagnostic_msgs/msg/DiagnosticArray")
    (status,) = diag.status
    values = {kv.key: kv.value for kv in status.values}
    assert status.level == 1 and "no image for" in status.message, status.message
    assert float(values["latency reply p95 (ms)"]) >= 0 and "latency track p50 (ms)" in values
    assert values["tracked"] == "4" and values["without image"] == "1" and values["tracks alive"] == "2"
    assert float(values["rate driving (Hz)"]) > 0 and values["dropped busy"] == "0"


def test_find_transform_follows_a_chain_of_static_transforms():
    rng = np.random.default_rng(0)

    def rigid():
        q = rng.normal(size=4)
        T = np.eye(4)
        T[:3, :3] = M.matrix_from_quaternion(q / np.linalg.norm(q))
        T[:3, 3] = rng.normal(size=3)
        return T

    cam_from_base, base_from_lidar = rigid(), rigid()
    tfs = M.tf_static_msg(cam_from_base[:3], 0, "camera", "base_link").transforms + \
        M.tf_static_msg(base_from_lidar[:3], 0, "base_link", "velodyne").transforms + \
        M.tf_static_msg(rigid()[:3], 0, "base_link", "imu").transforms
    assert np.allclose(M.find_transform(tfs, "camera", "velodyne"), (cam_from_base @ base_from_lidar)[:3], atol=1e-9)
    assert np.allclose(M.find_transform(tfs, "velodyne", "/camera"),
                       np.linalg.inv(cam_from_base @ base_from_lidar)[:3], atol=1e-9)
    assert M.find_transform(tfs, "camera", "gps") is None


def test_condition_log_counts_every_occurrence_and_throttles_the_lines():
    from reidmot.ros.health import ConditionLog, condition_key

    now = [0.0]
    lines: list[str] = []
    log = ConditionLog(lines.append, throttle_s=10.0, clock=lambda: now[0])
    for i in range(5):
        log.report(condition_key(f"step {1000 + i}"), f"bad step {1000 + i}")
        now[0] += 1.0
    log.report("other", "another condition")
    now[0] = 11.0
    log.report(condition_key("step 7"), "bad step 7")
    assert lines == ["bad step 1000", "another condition", "bad step 7 [6 times so far, 4 since the last report]"]
    assert log.counts[condition_key("step 1")] == 6


def test_latest_frame_worker_keeps_the_newest_and_returns_what_it_dropped():
    import threading

    from reidmot.ros.worker import LatestFrameWorker

    gate, started = threading.Event(), threading.Event()
    done: list[int] = []

    def process(i):
        started.set()
        gate.wait(5)
        done.append(i)

    w = LatestFrameWorker(process, lambda item, exc: None, depth=1)
    assert w.submit(0) == []
    assert started.wait(5)  # 0 is in progress (an event, not a sleep: the thread may start late under load)
    assert w.submit(1) == [] and w.submit(2) == [1] and w.submit(3) == [2]
    gate.set()
    assert w.wait_idle(5) and done == [0, 3]
    ended, left = w.stop(1.0)
    assert ended and left == []


def test_images_are_not_subscribed_without_an_embedder(make_node):
    """Only the appearance branch reads images: without reid_model the node does not decode 1.4 MB per frame."""
    assert "image" not in make_node(image_topic=f"{NS}/image")._subs
    assert "image" in make_node(image_topic=f"{NS}/image", reid_model="color_histogram", association="two_step")._subs


def test_track_covariances_of_several_classes_are_keyed_by_the_reported_ids():
    from reidmot.tracking.config import get_preset
    from reidmot.tracking.multiclass import MultiClassTracker

    tracker = MultiClassTracker(get_preset("default").replace(min_hits=1, ego_motion=False, box2d_source="detection"),
                                ("Car", "Pedestrian"))
    boxes = np.array([[2.0, 1.6, 15.0, 0.0, 4.0, 1.8, 1.5], [-2.0, 1.6, 10.0, 0.0, 0.8, 0.6, 1.7]])
    for f in range(3):
        b = boxes.copy()
        b[:, 0] += 0.05 * f
        dets = Detections3D(b, scores=np.full(2, 5.0), labels=np.array(["Car", "Pedestrian"]))
        tracks = tracker.update(dets)
    cov = M.track_covariances(tracker)
    # each class's tracker numbers its own track 1; the table needs the IDs the tracker reported
    assert sorted(cov) == sorted(t.track_id for t in tracks) and len(cov) == 2
    for c, t in tracker.trackers.items():
        (P,) = t.P
        assert cov[tracker.reported_id(c, int(t.ids[0]))] == (float(P[0, 0]), float(P[0, 7]), float(P[7, 7]))


def test_the_shipped_detector_gets_its_tuned_output_min_score(make_node):
    """``checkpoint:=sim-pedestrian`` with the preset's output_min_score (2.0, PointRCNN logits): the node tracks
    with the value tuned for the shipped detector and reports it as the parameter; a value the user set is kept."""
    from reidmot.detection.shipped import tuned_output_min_score

    tuned = tuned_output_min_score()
    assert tuned is not None and tuned != 2.0
    lidar = {"detections_topic": "", "lidar_topic": f"{NS}/points", "checkpoint": "sim-pedestrian"}
    node = make_node(**lidar)
    assert node.config.output_min_score == tuned
    assert node.get_parameter("output_min_score").value == tuned
    kept = make_node(**lidar, output_min_score=1.5)
    assert kept.config.output_min_score == 1.5
