"""``reidmot ros2``: the tracker as a ROS 2 (rclpy) node that a robot can run for hours.

Subscribes to a driving topic — precomputed 3D detections (``detections_topic``, a PointCloud2 table, see
:mod:`reidmot.ros.messages`) or LiDAR clouds (``lidar_topic``, PointCloud2, run through PointPillars) — plus
optional ``image_topic`` (sensor_msgs/Image), ``camera_info_topic`` (sensor_msgs/CameraInfo) and
``pose_topic`` (nav_msgs/Odometry or geometry_msgs/PoseStamped). Each driving message is paired with the image
nearest in stamp within ``sync_slop`` seconds (:class:`~reidmot.ros.sync.FrameSync`; a frame waits at most
``sync_timeout`` for its image, then is tracked on geometry alone) and goes through the one
:class:`~reidmot.online.pipeline.Pipeline`.

How it stays up (docs/robot.md):

* **Callbacks never raise.** A malformed message (any field, encoding, size, NaN, a zero or singular camera
  matrix, an empty cloud) is counted per condition and logged once, then at most every ``log_throttle``
  seconds with its count (:class:`~reidmot.ros.health.ConditionLog`); the frame is tracked on what remains
  (bad detection rows dropped, an unusable image: geometry alone) or dropped. A later good CameraInfo replaces
  a bad one; a changed one is applied from the next frame.
* **Latest frame.** Tracking runs on a worker thread (:class:`~reidmot.ros.worker.LatestFrameWorker`): the
  executor only decodes and synchronises. When the worker is busy, at most ``queue_depth`` frames wait and older
  ones are dropped (counted, with their stamps); the tracker predicts through the skipped stamps
  (``frame_period``).
* **Warm start.** Models are loaded and kernels compiled (``Pipeline.warm_up``) before the node subscribes;
  then it logs ``ready`` and publishes ``ready`` on ``status_topic`` (std_msgs/String, reliable, transient local).
* **Time.** A stamp more than ``reset_on_jump_back`` seconds before the last tracked one (a bag restarted, a
  simulated clock reset) resets the tracker with one log line; a forward jump of at least ``gap_warn`` seconds
  is logged every time; smaller out-of-order stamps are dropped and counted.
* **Health.** ``diagnostics_topic`` (``/diagnostics``, diagnostic_msgs/DiagnosticArray, every
  ``diagnostics_period`` s): input rates, per-stage latency p50/p95, drops by cause, frames without image, tracks
  alive; WARN when images stop arriving or stamps jump.
* **Parameters.** ``ros2 param set`` of a tracker setting applies from the next frame, checked like ``--set``,
  or is refused with the reason (:mod:`reidmot.ros.params`); node settings read at start are refused.
* **Shutdown.** SIGINT/SIGTERM end the spin within 0.1 s; the worker gets 0.5 s to finish its frame; markers
  are cleared (DELETEALL), the summary printed; exit 130/143 (:func:`main`).

Publishes ``markers_topic`` (visualization_msgs/MarkerArray: boxes with per-ID colours, ID labels, velocity
arrows, DELETE for tracks that died, ``marker_lifetime``) and ``tracks_topic`` (the track table, PointCloud2
with :data:`~reidmot.ros.messages.TRACK_FIELDS`: class, velocity in m/s, covariance), both in
``output_frame`` (``camera_rect`` or the frame that ``output_transform`` maps the camera frame into).

Every :class:`~reidmot.tracking.config.TrackerConfig` field is a ROS parameter of the same name (start from
``preset``); ``"none"`` sets an optional field to None.

QoS: ``input_reliability`` ``auto`` (default) subscribes best effort until the publishers are known, then
reliable when every publisher of a topic is reliable (large messages from a default publisher then arrive
complete) and best effort otherwise; ``best_effort``/``reliable`` fix it. Outputs are reliable, volatile, keep
last 10 — what RViz, Foxglove and ``ros2 bag record`` subscribe with.
"""

from __future__ import annotations

import dataclasses
import threading
import time
from collections import deque

import numpy as np
import rclpy
from rcl_interfaces.msg import ParameterDescriptor, SetParametersResult
from rclpy.node import Node
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy

from reidmot.devices import check_device
from reidmot.ros import messages as M
from reidmot.ros.health import OK, WARN, ConditionLog, LatencyStats, RateMeter, condition_key, diagnostic_array
from reidmot.ros.markers import MarkerBuilder
from reidmot.ros.params import RUNTIME_NODE_PARAMS, apply_config, refusal
from reidmot.ros.sync import FrameSync
from reidmot.ros.worker import LatestFrameWorker
from reidmot.tracking.config import TrackerConfig, coerce_field, get_preset

_NODE_PARAMS = {
    "preset": "default",
    "detections_topic": "",  # exactly one of detections_topic / lidar_topic drives the pipeline
    "lidar_topic": "",
    "image_topic": "",
    "camera_info_topic": "",
    "pose_topic": "",
    "pose_type": "odometry",  # odometry | pose_stamped
    "markers_topic": "/reidmot/tracks/markers",
    "tracks_topic": "/reidmot/tracks",
    "status_topic": "/reidmot/status",  # std_msgs/String, transient local: "ready" once warmed up, "stopped"
    "diagnostics_topic": "/diagnostics",
    "diagnostics_period": 1.0,  # s
    "input_reliability": "auto",  # auto | best_effort | reliable
    "input_depth": 5,
    "queue_depth": 1,  # frames that may wait while one is tracked (older ones are dropped)
    "sync_slop": 0.05,
    "sync_timeout": 0.2,
    "frame_rate": 10.0,
    "frame_period": 0.1,  # s; stamp jumps of k >= 2 periods: the tracker predicts through the lost frames (0: off)
    "reset_on_jump_back": 0.5,  # s; a stamp this much before the last tracked one resets the tracker
    "gap_warn": 1.0,  # s; forward stamp jumps at least this long are logged every time
    "image_timeout": 2.0,  # s without an image (while frames arrive): diagnostics WARN
    "log_throttle": 10.0,  # s between two log lines of one condition (each with its count)
    "output_frame": "camera_rect",
    "output_transform": None,  # 12 numbers, row-major 3x4: output_frame <- camera_rect
    "marker_lifetime": 0.5,  # s (0: markers never expire)
    "Tr_velo_to_cam": None,  # 12 numbers, row-major 3x4 (KITTI Tr_velo_to_cam)
    "calib_file": "",
    "reid_model": "",
    "reid_weights": "",
    "reid_backend": "auto",
    "reid_threads": 1,
    "reid_dim": 0,  # embedding size d of a freshly built head (0: the weights' d), as --reid-dim
    "reid_calibration": "",  # calibration JSON for emb_threshold auto ("": the sidecar next to the weights)
    "device": "cpu",  # torch device of the ReID network and the detector, as --device
    "allow_untrained": False,  # a network without trained weights is refused unless this is set (timing only)
    "checkpoint": "",
    "detector_backend": "auto",  # auto | torch | onnxruntime | openvino (as --detector-backend)
    "nms_overlap": "",  # openpcdet | exact ("": the checkpoint's)
    "classes": "Pedestrian",  # comma-separated classes tracked (others dropped); several: per-class trackers
}
#: a camera matrix for checks and warm-up before the real CameraInfo arrived (KITTI's P2, 1242x375)
_PLACEHOLDER_P2 = np.array([[721.5377, 0.0, 609.5593, 44.85728], [0.0, 721.5377, 172.854, 0.2163791],
                            [0.0, 0.0, 1.0, 0.002745884]])
_DROP_CAUSES = ("busy", "no_calibration", "out_of_order", "invalid", "shutdown")


def make_marker_sample():
    """A MarkerArray with one track's markers (box, label, arrow), for warming up the codec."""
    from types import SimpleNamespace

    track = SimpleNamespace(track_id=1, box=np.array([0.0, 1.6, 10.0, 0.0, 0.8, 0.6, 1.7]), velocity=np.zeros(3),
                            time_since_update=0)
    return MarkerBuilder(lifetime=0.5).build([track], 0)


def config_from_parameters(get) -> TrackerConfig:
    """TrackerConfig from ``get(name) -> value or None`` (None: keep the preset's value)."""
    cfg = get_preset(get("preset") or "default")
    changes = {}
    for f in dataclasses.fields(TrackerConfig):
        if f.name == "name":
            continue
        v = get(f.name)
        if v is None:
            continue
        if isinstance(v, str) and not v.strip() and f.name != "per_class":
            changes[f.name] = None
            continue
        # the same type check as --set and YAML (per_class travels as YAML text: ROS has no mapping parameter)
        changes[f.name] = coerce_field(TrackerConfig, f.name, v, where="ROS parameter ")
    return cfg.replace(**changes) if changes else cfg


def _parameter_default(value):
    """A TrackerConfig value as a ROS parameter value (mappings as YAML text)."""
    if isinstance(value, dict):
        import yaml

        return yaml.safe_dump(value, default_flow_style=True).strip()
    return value


def _matrix_parameter(value, name: str) -> np.ndarray | None:
    vals = list(value or [])
    if not vals:
        return None
    if len(vals) != 12 or not all(np.isfinite(float(v)) for v in vals):
        raise ValueError(f"parameter {name} needs 12 finite numbers (row-major 3x4), got {len(vals)}")
    return np.array(vals, dtype=np.float64).reshape(3, 4)


class TrackerNode(Node):
    def __init__(self, **overrides):
        super().__init__("reidmot_tracker")
        self._closed = False
        self._pub_lock = threading.Lock()
        dyn = ParameterDescriptor(dynamic_typing=True)
        for name, default in _NODE_PARAMS.items():
            self.declare_parameter(name, overrides.get(name, default), dyn if default is None else ParameterDescriptor())
        preset = get_preset(self.get_parameter("preset").value or "default")
        self._tracker_fields = [f.name for f in dataclasses.fields(TrackerConfig) if f.name != "name"]
        for name in self._tracker_fields:
            self.declare_parameter(name, _parameter_default(overrides.get(name, getattr(preset, name))), dyn)
        p = self.get_parameter
        self.log = self.get_logger()
        self.conditions = ConditionLog(self.log.warning, throttle_s=float(p("log_throttle").value))
        self.config = config_from_parameters(lambda n: p(n).value)
        self.log.info(f"tracker: {self.config.to_dict()}")
        self.frame_rate = float(p("frame_rate").value)
        self.classes = tuple(c.strip() for c in str(p("classes").value or "").split(",") if c.strip())
        if not self.classes:
            raise ValueError(f"parameter classes: expected comma-separated class names, got {p('classes').value!r}")
        self.runtime = {n: float(p(n).value) for n in RUNTIME_NODE_PARAMS}
        self.image_timeout = float(p("image_timeout").value)
        self._check_runtime_values(self.runtime)
        self.tr_velo_to_cam = _matrix_parameter(p("Tr_velo_to_cam").value, "Tr_velo_to_cam")
        self.output_frame = str(p("output_frame").value or "camera_rect")
        self.output_transform = _matrix_parameter(p("output_transform").value, "output_transform")
        if self.output_transform is None and self.output_frame != "camera_rect":
            raise ValueError(f"parameter output_frame {self.output_frame!r} needs output_transform (12 numbers, row-major "
                             f"3x4: {self.output_frame} <- camera_rect); tf2 cannot be installed from PyPI to look it up "
                             "(docs/robot.md)")
        self.calib = None  # the calibration frames are tracked with (CameraInfo + extrinsic, or calib_file)
        self.image_size = None
        self._calib_fixed = False  # calib_file: CameraInfo does not replace it
        if p("calib_file").value:
            from reidmot.data.calibration import read_calibration

            self.calib = read_calibration(p("calib_file").value)
            self._calib_fixed = True
        self._camera_info = None  # the last valid CameraInfo (rosbags message)
        self._camera_key = None  # its p, r and size, to tell a changed one from a repeat
        self._calib_version = 0  # bumped whenever self.calib/image_size change; the worker applies it
        self.detector = self.embedder = None
        self.appearance = None
        if p("reid_model").value:
            from reidmot.online.appearance import AppearanceSettings, EmbedderFactory
            from reidmot.reid.weights import check_trained

            self.appearance = AppearanceSettings(model=p("reid_model").value, weights=p("reid_weights").value or None,
                                                 backend=p("reid_backend").value,
                                                 num_threads=int(p("reid_threads").value),
                                                 embedding_dim=int(p("reid_dim").value) or None,
                                                 calibration=p("reid_calibration").value or None,
                                                 device=str(p("device").value),
                                                 allow_untrained=bool(p("allow_untrained").value))
            if self.appearance.backend != "onnx" and self.appearance.model not in ("color_histogram", "colorhist"):
                check_device(self.appearance.device, "parameter device")  # no GPU: one line, not a torch traceback
            check_trained(self.appearance.model, self.appearance.weights, self.appearance.allow_untrained)
            self.embedder = EmbedderFactory(self.appearance).get()
        from reidmot.online.appearance import resolve_emb_threshold

        self.config = resolve_emb_threshold(self.config, self.appearance, self.embedder)  # "auto": calibrated
        det_topic, lidar_topic = p("detections_topic").value or None, p("lidar_topic").value or None
        if (det_topic is None) == (lidar_topic is None):
            raise ValueError("set exactly one of the parameters detections_topic (precomputed 3D detections) and "
                             f"lidar_topic (PointCloud2 for PointPillars); got {det_topic!r} and {lidar_topic!r}")
        self.driving = det_topic or lidar_topic
        if lidar_topic is not None:
            self.detector = self._build_detector()
            self._apply_shipped_threshold(preset)
        self.uses_detections = det_topic is not None
        rel = p("input_reliability").value
        if rel not in ("auto", "best_effort", "reliable"):
            raise ValueError(f"parameter input_reliability must be auto, best_effort or reliable, got {rel!r}")
        self.input_reliability = rel

        # warm start: models are loaded above; compile and run every kernel before saying ready
        t0 = time.perf_counter()
        self._warm_up()
        self.warm_up_s = time.perf_counter() - t0

        self.pipeline = None
        self._last_tracked_stamp: int | None = None  # ns, worker thread
        self._pending_config: TrackerConfig | None = None
        self._applied_calib_version = 0
        self.sync = FrameSync(slop_ns=int(round(self.runtime["sync_slop"] * 1e9)))
        self._sync_lock = threading.Lock()
        self.markers = MarkerBuilder(frame_id=self.output_frame, frame_rate=self.frame_rate,
                                     transform=self.output_transform, lifetime=self.runtime["marker_lifetime"])
        self.counts = {"received": 0, "tracked": 0, "missing_upstream": 0, "without_image": 0, "resets": 0,
                       "stamp_jumps": 0, **{f"dropped_{c}": 0 for c in _DROP_CAUSES}}
        self.dropped_stamps: deque = deque(maxlen=20)  # (cause, stamp ns) of the last dropped frames
        self.latency = LatencyStats()
        self.rates = {k: RateMeter() for k in ("driving", "image", "camera_info", "pose")}
        self._last_received_stamp: int | None = None
        self._jump_seen = False  # a stamp jump since the last diagnostics message
        self._tracks_alive = 0
        self.worker = LatestFrameWorker(self._track, self._on_worker_error, depth=int(p("queue_depth").value))

        qout = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=10, reliability=ReliabilityPolicy.RELIABLE,
                          durability=DurabilityPolicy.VOLATILE)
        qlatch = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=1, reliability=ReliabilityPolicy.RELIABLE,
                            durability=DurabilityPolicy.TRANSIENT_LOCAL)
        from diagnostic_msgs.msg import DiagnosticArray
        from sensor_msgs.msg import CameraInfo, Image, PointCloud2
        from std_msgs.msg import String
        from visualization_msgs.msg import MarkerArray

        self.pub_markers = self.create_publisher(MarkerArray, p("markers_topic").value, qout)
        self.pub_tracks = self.create_publisher(PointCloud2, p("tracks_topic").value, qout)
        self.pub_status = self.create_publisher(String, p("status_topic").value, qlatch)
        self.pub_diag = self.create_publisher(DiagnosticArray, p("diagnostics_topic").value, qout)
        self.image_topic = p("image_topic").value or None
        if self.image_topic and self.embedder is None:  # only the appearance branch reads images
            self.log.info(f"image_topic {self.image_topic} is not subscribed: without reid_model no image is used")
            self.image_topic = None
        self.camera_info_topic = p("camera_info_topic").value or None
        self.pose_topic = p("pose_topic").value or None
        self._inputs = {"driving": (PointCloud2, self.driving, self._on_driving)}
        if self.image_topic:
            self._inputs["image"] = (Image, self.image_topic, self._on_image)
        if self.camera_info_topic:
            self._inputs["camera_info"] = (CameraInfo, self.camera_info_topic, self._on_camera_info)
        if self.pose_topic:
            from geometry_msgs.msg import PoseStamped
            from nav_msgs.msg import Odometry

            kind = p("pose_type").value
            cls, self.pose_typename = (Odometry, M.ODOMETRY) if kind == "odometry" else (PoseStamped, M.POSE_STAMPED)
            self._inputs["pose"] = (cls, self.pose_topic, self._on_pose)
        self._subs: dict = {}
        self._sub_reliability: dict = {}
        self._input_depth = int(p("input_depth").value)
        for key in self._inputs:
            self._subscribe(key, "reliable" if rel == "reliable" else "best_effort")
        self.tf_transforms: list = []
        self.cloud_frame: str | None = None
        self.camera_frame: str | None = None
        if self.detector is not None and self.tr_velo_to_cam is None and self.calib is None:
            try:  # tf2_msgs comes with a full ROS install (it is not on PyPI: docs/robot.md)
                from tf2_msgs.msg import TFMessage
            except ImportError:
                TFMessage = None
            if TFMessage is not None:
                qtf = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=100, reliability=ReliabilityPolicy.RELIABLE,
                                 durability=DurabilityPolicy.TRANSIENT_LOCAL)
                self.create_subscription(TFMessage, "/tf_static", self._guarded(self._on_tf_static, "/tf_static"),
                                         qtf, raw=True)
        self.create_timer(0.02, self._guarded(self._on_timer, "sync timer"))
        self.create_timer(max(float(p("diagnostics_period").value), 0.05), self._guarded(self._on_diagnostics, "diag"))
        if rel == "auto":
            self.create_timer(1.0, self._guarded(self._match_publishers, "qos"))
        self.add_on_set_parameters_callback(self._on_set_parameters)
        if self.config.ego_motion and not self.pose_topic:
            self.log.warning(f"preset {self.config.name!r} compensates ego-motion but no pose_topic is set: "
                             "tracking in the camera frame")
        self._publish(self.pub_markers, M.serialize(self.markers.delete_all(self._now_ns()), M.MARKER_ARRAY))
        self._publish(self.pub_status, M.serialize(M.make("std_msgs/msg/String", data="ready"), "std_msgs/msg/String"))
        self.log.info(f"ready: models loaded and kernels compiled in {self.warm_up_s:.2f} s; driving topic {self.driving}, "
                      f"image {self.image_topic}, camera info {self.camera_info_topic}; inputs {rel}")

    # ------------------------------------------------------------------ construction helpers
    def _build_detector(self):
        """The one place the node builds its LiDAR detector (the factory refuses untrained weights)."""
        from reidmot.detection.detector import PointPillarsDetector

        p = self.get_parameter
        check_device(p("device").value, "parameter device")
        return PointPillarsDetector(checkpoint=p("checkpoint").value or None, classes=self.classes,
                                    device=str(p("device").value),
                                    score_format="logit", backend=p("detector_backend").value,
                                    nms_overlap=p("nms_overlap").value or None,
                                    allow_untrained=bool(p("allow_untrained").value))

    def _apply_shipped_threshold(self, preset: TrackerConfig) -> None:
        """With the shipped detector (``checkpoint:=sim-pedestrian``) and ``output_min_score`` left at the preset's
        value (PointRCNN's logit scale: almost no tracks with this detector), the value tuned for it on its
        validation seeds is applied, to the config and to the parameter, with one log line."""
        from rclpy.parameter import Parameter

        from reidmot.detection.shipped import SHIPPED_NAME, tuned_output_min_score

        if self.get_parameter("checkpoint").value != SHIPPED_NAME:
            return
        tuned = tuned_output_min_score()
        if tuned is None or self.config.output_min_score != preset.output_min_score or tuned == preset.output_min_score:
            return
        self.log.warning(f"output_min_score {preset.output_min_score} -> {tuned}: the value tuned for the shipped "
                         f"detector {SHIPPED_NAME} on its validation seeds (the preset's is on PointRCNN's score "
                         "scale); set the parameter output_min_score to another value to override it")
        self.config = self.config.replace(output_min_score=tuned)
        self.set_parameters([Parameter("output_min_score", value=tuned)])

    def _new_pipeline(self, calib, image_size):
        from reidmot.online.pipeline import Pipeline

        period = self.runtime["frame_period"]
        return Pipeline(self.config, calib=calib, image_size=image_size, detector=self.detector,
                        embedder=self.embedder, appearance=self.appearance, max_image_delay=self.runtime["sync_slop"],
                        classes=self.classes, frame_period=period or None)

    def _warm_up(self) -> None:
        """Compile the tracker's kernels and run the embedder (and detector) once on a throwaway pipeline with a
        placeholder camera, so that the first real frame costs what the hundredth does."""
        from reidmot.geometry.frames import Calibration

        calib = self.calib or Calibration(P2=_PLACEHOLDER_P2,
                                          Tr_velo_to_cam=self.tr_velo_to_cam if self.tr_velo_to_cam is not None
                                          else np.array([[0.0, -1, 0, 0], [0, 0, -1, 0], [1, 0, 0, 0]]))
        self._new_pipeline(calib, (1242, 375)).warm_up()
        # rosbags generates each message type's (de)serializer on first use: make them now, not on the first frames
        from reidmot.data.detections import Detections3D
        from reidmot.geometry.frames import Calibration as _C

        dets = Detections3D(np.array([[0.0, 1.6, 10.0, 0.0, 0.8, 0.6, 1.7]]), scores=np.ones(1))
        samples = [(M.POINTCLOUD2, M.detections_to_cloud(dets, 0)), (M.POINTCLOUD2, M.points_to_cloud(np.zeros((1, 4)), 0)),
                   (M.IMAGE, M.image_to_msg(np.zeros((2, 2, 3), np.uint8), 0)),
                   (M.CAMERA_INFO, M.camera_info_msg(_C(P2=_PLACEHOLDER_P2), (1242, 375), 0)),
                   (M.MARKER_ARRAY, MarkerBuilder(lifetime=0.5).build([], 0)), (M.ODOMETRY, M.odometry_msg(np.eye(4), 0)),
                   ("std_msgs/msg/String", M.make("std_msgs/msg/String", data="ready")),
                   ("diagnostic_msgs/msg/DiagnosticArray", diagnostic_array(0, "x", "x", OK, "ok", {"a": "1"}))]
        for typename, msg in samples:
            M.deserialize(M.serialize(msg, typename), typename)
        box = make_marker_sample()
        M.deserialize(M.serialize(box, M.MARKER_ARRAY), M.MARKER_ARRAY)

    @staticmethod
    def _check_runtime_values(values: dict) -> None:
        for name, v in values.items():
            if not np.isfinite(v) or v < 0:
                raise ValueError(f"parameter {name} must be a number >= 0 (seconds), got {v!r}")

    def _qos(self, reliability: str) -> QoSProfile:
        return QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=self._input_depth,
                          reliability=ReliabilityPolicy.RELIABLE if reliability == "reliable"
                          else ReliabilityPolicy.BEST_EFFORT, durability=DurabilityPolicy.VOLATILE)

    def _subscribe(self, key: str, reliability: str) -> None:
        cls, topic, cb = self._inputs[key]
        old = self._subs.pop(key, None)
        if old is not None:
            self.destroy_subscription(old)
        self._subs[key] = self.create_subscription(cls, topic, self._guarded(cb, topic), self._qos(reliability), raw=True)
        self._sub_reliability[key] = reliability

    def _match_publishers(self) -> None:
        """``input_reliability auto``: reliable where every publisher of a topic is reliable (large messages from a
        default publisher arrive complete), best effort as soon as one is not (a reliable reader would not match it)."""
        for key, (_, topic, _) in self._inputs.items():
            pubs = self.get_publishers_info_by_topic(topic)
            if not pubs:
                continue
            want = "reliable" if all(i.qos_profile.reliability == ReliabilityPolicy.RELIABLE for i in pubs) \
                else "best_effort"
            if want != self._sub_reliability[key]:
                self._subscribe(key, want)
                self.log.info(f"{topic}: {len(pubs)} publisher(s), subscribing {want.replace('_', ' ')}")

    # ------------------------------------------------------------------ small helpers
    def _now_ns(self) -> int:
        return self.get_clock().now().nanoseconds

    def _publish(self, pub, data: bytes) -> None:
        with self._pub_lock:
            if not self._closed:
                pub.publish(data)

    def _report(self, what: str, err) -> None:
        text = f"{what}: {' '.join(str(err).split())}"
        self.conditions.report(condition_key(text), text)

    def _guarded(self, fn, what: str):
        """A callback that never raises into the executor: any error is a counted, throttled condition."""
        def run(*a):
            try:
                fn(*a)
            except Exception as err:  # noqa: BLE001  (a callback must never end the node)
                self._report(f"{what}: message dropped", f"{type(err).__name__}: {err}")
        return run

    def _drop(self, cause: str, stamp: int | None, why: str) -> None:
        self.counts[f"dropped_{cause}"] += 1
        if stamp is not None:
            self.dropped_stamps.append((cause, int(stamp)))
        # throttled per cause *and* reason: a second kind of bad input is logged even while the first repeats
        self.conditions.report(f"drop:{cause}:{condition_key(why)}", f"frame {'' if stamp is None else f'{stamp * 1e-9:.3f} s '}"
                               f"dropped: {why} (dropped so far: {self.counts[f'dropped_{cause}']})")

    # ------------------------------------------------------------------ callbacks (executor thread)
    def _on_camera_info(self, raw) -> None:
        self.rates["camera_info"].tick()
        msg = M.deserialize(raw, M.CAMERA_INFO)
        try:
            calib, size = M.calibration_from_camera_info(msg, None)  # validated here; extrinsic below
        except ValueError as err:
            self._report(f"{self.camera_info_topic}: CameraInfo ignored", err)
            return
        new_key = (np.asarray(msg.p).tobytes(), np.asarray(msg.r).tobytes(), size)
        if self._camera_info is not None and new_key == self._camera_key:
            return
        first = self._camera_info is None
        self._camera_info, self._camera_key = msg, new_key
        self.camera_frame = msg.header.frame_id
        if self._update_calib():
            self.log.info(f"{self.camera_info_topic}: camera calibration {'received' if first else 'changed'} "
                          f"({size[0]}x{size[1]}, fx {calib.P2[0, 0]:g}): applied from the next frame")

    def _on_tf_static(self, raw) -> None:
        self.tf_transforms.extend(M.deserialize(raw, M.TF_MESSAGE).transforms)
        self._update_calib()

    def _extrinsic(self):
        """LiDAR -> camera (3, 4): the parameter, else /tf_static (a chain of static transforms) between the
        cloud's and the camera's frames."""
        if self.tr_velo_to_cam is not None or self.detector is None:
            return self.tr_velo_to_cam
        if self.camera_frame is None or self.cloud_frame is None:
            return None
        return M.find_transform(self.tf_transforms, self.camera_frame, self.cloud_frame)

    def _update_calib(self) -> bool:
        """The calibration from the last valid CameraInfo (and the extrinsic); True when it changed."""
        msg = self._camera_info
        if msg is None:
            return False
        tr = self._extrinsic()
        if self.detector is not None and tr is None and self.calib is None:
            return False  # the detector must not run with an unknown extrinsic
        calib, size = M.calibration_from_camera_info(msg, tr)
        if self._calib_fixed:  # calib_file wins; CameraInfo gives the image size
            if self.image_size == size:
                return False
            self.image_size = size
        else:
            self.calib, self.image_size = calib, size
        self._calib_version += 1
        return True

    def _on_image(self, raw) -> None:
        self.rates["image"].tick()
        msg = M.deserialize(raw, M.IMAGE)
        stamp = M.stamp_ns(msg)
        try:
            img = M.msg_to_image(msg)
            if self.image_size is not None and (img.shape[1], img.shape[0]) != tuple(self.image_size):
                raise ValueError(f"image of {img.shape[1]}x{img.shape[0]} pixels, CameraInfo says "
                                 f"{self.image_size[0]}x{self.image_size[1]}")
        except ValueError as err:
            self._report(f"{self.image_topic}: image not used (frame tracked on geometry alone)", err)
            img = None  # still releases the frame of this stamp, without an image
        with self._sync_lock:
            self.sync.add_image(stamp, img)
            frames = self.sync.pop()
        self._submit(frames)

    def _on_pose(self, raw) -> None:
        self.rates["pose"].tick()
        msg = M.deserialize(raw, self.pose_typename)
        pose = M.pose_from_msg(msg, self.pose_typename)
        if not np.all(np.isfinite(pose)):
            raise ValueError("pose has a non-finite number")
        with self._sync_lock:
            self.sync.add_pose(M.stamp_ns(msg), pose)

    def _on_driving(self, raw) -> None:
        self.rates["driving"].tick()
        arrival = time.monotonic()
        self.counts["received"] += 1
        try:  # an undecodable message is a counted drop too: received = tracked + dropped
            msg = M.deserialize(raw, M.POINTCLOUD2)
        except Exception as err:  # noqa: BLE001  (rosbags raises several types on truncated CDR)
            self._drop("invalid", None, f"{self.driving}: not a PointCloud2 ({type(err).__name__}: "
                       f"{' '.join(str(err).split())})")
            return
        stamp = M.stamp_ns(msg)
        try:
            if self.uses_detections:
                payload, bad = M.detections_from_cloud_checked(msg, source=f"{self.driving} @ {stamp} ns")
                if bad:
                    self._report(f"{self.driving}: detection rows dropped", f"{bad} row(s) with a non-finite value or "
                                 "a size <= 0 (the other detections are tracked)")
            else:
                payload = M.cloud_to_points(msg)
                if len(payload) == 0:
                    self._report(f"{self.driving}: point cloud", "empty (or no finite point): tracked without "
                                 "detections")
        except ValueError as err:
            self._drop("invalid", stamp, f"{self.driving}: {' '.join(str(err).split())}")
            return
        if self.cloud_frame is None:
            self.cloud_frame = msg.header.frame_id
            if self._update_calib():
                self.log.info("LiDAR -> camera transform found: calibration applied from the next frame")
        self._watch_receive_stamp(stamp)
        with self._sync_lock:
            self.sync.add(stamp, payload, arrival)
            frames = self.sync.pop(flush=self.image_topic is None)
        self._submit(frames)

    def _watch_receive_stamp(self, stamp: int) -> None:
        """Frames lost before the node (stamp gaps of the received stream) and forward jumps, logged."""
        last, self._last_received_stamp = self._last_received_stamp, stamp
        period = self.runtime["frame_period"]
        if last is None or stamp <= last or not period:
            return
        gap = (stamp - last) * 1e-9
        k = int(round(gap / period))
        if k >= 2:
            self.counts["missing_upstream"] += k - 1
        if gap >= self.runtime["gap_warn"]:
            self.counts["stamp_jumps"] += 1
            self._jump_seen = True
            self.log.warning(f"{self.driving}: stamps jumped forward by {gap:.2f} s ({max(k - 1, 0)} frame periods "
                             "without a message): the tracker predicts through the gap")
        elif k >= 2:
            self.conditions.report("missing_upstream", f"{self.driving}: {k - 1} frame(s) missing before the node "
                                   f"(stamp gap {gap * 1000:.0f} ms; {self.counts['missing_upstream']} missing so far, "
                                   f"of {self.counts['received']} received): lost in transport? (docs/robot.md)")

    def _on_timer(self) -> None:
        with self._sync_lock:
            frames = self.sync.pop(now=time.monotonic(), timeout=self.runtime["sync_timeout"])
        self._submit(frames)

    def _submit(self, frames) -> None:
        for fr in frames:
            for old in self.worker.submit(fr):
                self._drop("busy", old.stamp, "tracking is slower than the sensor (the latest frame is kept; the "
                           "tracker predicts through the skipped stamp)")

    # ------------------------------------------------------------------ tracking (worker thread)
    def _ensure_pipeline(self) -> bool:
        if self.pipeline is not None:
            return True
        needs_calib = self.config.box2d_source != "detection" or self.embedder is not None or self.detector is not None
        if needs_calib and self.calib is None:
            return False
        # the kernels and the embedder were warmed up at start (process-wide); the camera does not change them
        self.pipeline = self._new_pipeline(self.calib, self.image_size)
        self._applied_calib_version = self._calib_version
        return True

    def _apply_pending(self) -> None:
        cfg, self._pending_config = self._pending_config, None
        if cfg is not None:
            self.config = cfg
            if self.pipeline is not None:
                self.pipeline.config = cfg
                if self.pipeline.tracker is not None:
                    apply_config(self.pipeline.tracker, cfg, self.classes)
        pipe = self.pipeline
        if pipe is None:
            return
        pipe.frame_period = self.runtime["frame_period"] or None
        pipe.max_image_delay = self.runtime["sync_slop"]
        self.markers.lifetime = self.runtime["marker_lifetime"]
        if self._applied_calib_version != self._calib_version:  # a new or changed CameraInfo / transform
            self._applied_calib_version = self._calib_version
            pipe.calib, pipe.image_size = self.calib, self.image_size
            tr = pipe.tracker
            for t in ([] if tr is None else [tr, *getattr(tr, "trackers", {}).values()]):
                t.P2 = None if self.calib is None else np.asarray(self.calib.P2, dtype=np.float64)
                t.image_size = self.image_size

    def _reset(self, stamp: int, last: int) -> None:
        self.counts["resets"] += 1
        self._jump_seen = True
        self.pipeline = None
        self._last_tracked_stamp = None
        self.log.warning(f"{self.driving}: time jumped back by {(last - stamp) * 1e-9:.2f} s (from {last * 1e-9:.3f} s "
                         f"to {stamp * 1e-9:.3f} s: a replay restarted or the clock was reset): tracker reset, "
                         "track IDs start again at 1")
        self._publish(self.pub_markers, M.serialize(self.markers.delete_all(stamp), M.MARKER_ARRAY))

    def _track(self, fr) -> None:
        from reidmot.online.pipeline import SensorFrame, StampError

        self._apply_pending()
        last = self._last_tracked_stamp
        if last is not None and fr.stamp < last - self.runtime["reset_on_jump_back"] * 1e9:
            self._reset(fr.stamp, last)
        elif last is not None and fr.stamp <= last:
            self._drop("out_of_order", fr.stamp, f"{'duplicate' if fr.stamp == last else 'out-of-order'} frame stamp "
                       f"(the last tracked frame was at {last * 1e-9:.3f} s)")
            return
        if not self._ensure_pipeline():
            why = (f"camera info on {self.camera_info_topic or '(no camera_info_topic)'}" if self._camera_info is None
                   else f"the LiDAR -> camera transform {self.camera_frame} <- {self.cloud_frame} (set Tr_velo_to_cam "
                   "or calib_file, or publish it on /tf_static)")
            self._drop("no_calibration", fr.stamp, f"no calibration yet, waiting for {why}")
            return
        self._apply_pending()
        kw = {"detections": fr.payload} if self.uses_detections else {"points": fr.payload}
        frame = SensorFrame(stamp=fr.stamp * 1e-9, image=fr.image, pose=fr.pose,
                            image_stamp=None if fr.image_stamp is None else fr.image_stamp * 1e-9, **kw)
        try:
            res = self.pipeline.step(frame)
        except (StampError, ValueError) as err:
            self._drop("invalid", fr.stamp, f"{self.driving}: {' '.join(str(err).split())}")
            return
        self._last_tracked_stamp = fr.stamp
        if self.image_topic and fr.image is None and len(res.detections):
            self.counts["without_image"] += 1
            self.conditions.report("without_image", f"frame tracked without an image within sync_slop "
                                   f"({self.counts['without_image']} of {self.counts['tracked'] + 1} tracked so far): "
                                   "images late, lost in transport or unusable (docs/robot.md)")
        covs = M.track_covariances(self.pipeline.tracker)
        markers = M.serialize(self.markers.build(res.tracks, fr.stamp), M.MARKER_ARRAY)
        table = M.serialize(M.table_to_cloud(M.tracks_to_table(res.tracks, self.frame_rate, self.output_transform, covs),
                                             M.TRACK_FIELDS, fr.stamp, self.output_frame), M.POINTCLOUD2)
        self._publish(self.pub_markers, markers)
        self._publish(self.pub_tracks, table)
        self.counts["tracked"] += 1
        self._tracks_alive = len(res.tracks)
        for k, v in res.latency.items():
            self.latency.add(k, v)
        if fr.arrival:
            self.latency.add("reply", 1000.0 * (time.monotonic() - fr.arrival))

    def _on_worker_error(self, fr, err) -> None:
        self._drop("invalid", getattr(fr, "stamp", None), f"{type(err).__name__}: {' '.join(str(err).split())}")

    # ------------------------------------------------------------------ parameters (executor thread)
    def _on_set_parameters(self, params) -> SetParametersResult:
        changes = {prm.name: prm.value for prm in params}
        fixed = sorted(n for n in changes if n in _NODE_PARAMS and n not in RUNTIME_NODE_PARAMS)
        if fixed:
            return SetParametersResult(successful=False, reason=f"{', '.join(fixed)}: read once at start (topics, QoS, "
                                       "models, calibration sources, output frame): restart the node to change it")
        runtime = dict(self.runtime)
        try:
            for n in changes:
                if n in RUNTIME_NODE_PARAMS:
                    runtime[n] = float(changes[n])
            self._check_runtime_values(runtime)
            new_cfg = self.config
            if any(n in self._tracker_fields for n in changes):
                new_cfg = config_from_parameters(lambda n: changes[n] if n in changes else self.get_parameter(n).value)
                from reidmot.online.appearance import resolve_emb_threshold

                new_cfg = resolve_emb_threshold(new_cfg, self.appearance, self.embedder)
                P2 = self.calib.P2 if self.calib is not None else _PLACEHOLDER_P2
                why = refusal(self._pending_config or self.config, new_cfg, self.classes, P2=P2,
                              image_size=self.image_size or (1242, 375))
                if why is not None:
                    return SetParametersResult(successful=False, reason=why)
        except (TypeError, ValueError) as err:
            return SetParametersResult(successful=False, reason=" ".join(str(err).split()))
        except Exception as err:  # noqa: BLE001  (an error raised into rclpy here would end the node)
            return SetParametersResult(successful=False, reason=f"{type(err).__name__}: {' '.join(str(err).split())}")
        if new_cfg is not self.config:
            self._pending_config = new_cfg
        self.runtime = runtime
        if "sync_slop" in changes:
            with self._sync_lock:
                self.sync.slop = int(round(runtime["sync_slop"] * 1e9))
        self.log.info(f"parameters {', '.join(f'{k}={v!r}' for k, v in changes.items())}: applied from the next frame")
        return SetParametersResult(successful=True)

    # ------------------------------------------------------------------ diagnostics (executor thread)
    def _on_diagnostics(self) -> None:
        values = {f"rate {k} (Hz)": f"{m.rate():.2f}" for k, m in self.rates.items() if k == "driving" or
                  (k in self._inputs)}
        for k, (p50, p95) in sorted(self.latency.percentiles().items()):
            values[f"latency {k} p50 (ms)"] = f"{p50:.1f}"
            values[f"latency {k} p95 (ms)"] = f"{p95:.1f}"
        values.update({k.replace("_", " "): str(v) for k, v in self.counts.items()})
        values["frames queued"] = str(self.worker.pending())
        values["tracks alive"] = str(self._tracks_alive)
        values["malformed or unusable messages"] = str(sum(v for k, v in self.conditions.counts.items()
                                                           if not k.startswith(("drop:", "missing_upstream",
                                                                                "without_image"))))
        level, problems = OK, []
        silent = self.rates["image"].silent_for() if self.image_topic else None
        recent = self.rates["driving"].silent_for()
        if self.image_topic and recent is not None and recent < 1.0:
            gone = self.rates["image"].last is None or silent > self.image_timeout
            if gone:
                problems.append("no image for " + ("ever" if silent is None else f"{silent:.1f} s"))
        if self._jump_seen:
            self._jump_seen = False
            problems.append("stamps jumped")
        if problems:
            level = WARN
        msg = diagnostic_array(self._now_ns(), "reidmot_tracker: pipeline", self.get_name(), level,
                               "; ".join(problems) or "ok", values)
        self._publish(self.pub_diag, M.serialize(msg, "diagnostic_msgs/msg/DiagnosticArray"))

    # ------------------------------------------------------------------ end
    def close(self, worker_timeout: float = 0.5) -> bool:
        """Stop tracking (the frame in progress gets ``worker_timeout`` s), clear the markers, say ``stopped``.
        Returns whether the worker thread ended."""
        ended, left = self.worker.stop(worker_timeout)
        with self._sync_lock:
            left += self.sync.pop(flush=True)
        for fr in left:
            self.counts["dropped_shutdown"] += 1
            self.dropped_stamps.append(("shutdown", fr.stamp))
        if not ended:
            self.counts["dropped_shutdown"] += 1  # the frame in progress is not published
        try:
            self._publish(self.pub_markers, M.serialize(self.markers.delete_all(self._now_ns()), M.MARKER_ARRAY))
            self._publish(self.pub_status, M.serialize(M.make("std_msgs/msg/String", data="stopped"),
                                                       "std_msgs/msg/String"))
        finally:
            with self._pub_lock:
                self._closed = True
        return ended

    def summary(self) -> str:
        c = self.counts
        drops = {k[len("dropped_"):]: v for k, v in c.items() if k.startswith("dropped_") and v}
        info = dict(self.pipeline.info) if self.pipeline is not None else {}
        lat = {k: (round(a, 1), round(b, 1)) for k, (a, b) in self.latency.percentiles().items()}
        bad = {k: v for k, v in self.conditions.counts.items() if not k.startswith(("drop:", "missing_upstream",
                                                                                     "without_image"))}
        return (f"frames received {c['received']}, tracked {c['tracked']}, dropped {sum(drops.values())} {drops}; "
                f"missing upstream {c['missing_upstream']}, without image {c['without_image']}, resets {c['resets']}; "
                f"malformed/unusable {bad}; pipeline {info}; latency p50/p95 ms {lat}")

    def destroy_node(self):
        if not self._closed:
            self.close()
        return super().destroy_node()


_SIGNAL_EXIT = {2: 130, 15: 143}  # SIGINT, SIGTERM: 128 + signal number, as a shell reports them


def main(args=None, **overrides) -> int:
    """Run the node until SIGINT/SIGTERM (exit 130/143) or an external shutdown (0).

    The node owns both signals (rclpy's handlers are off): a handler records the signal, the spin runs in
    0.1 s slices and ends on the record, so the exit code never depends on which way rclpy noticed a signal,
    and a frame in progress (e.g. a PointPillars inference) delays the exit by at most 0.5 s: if the worker has
    not finished by then the process ends without waiting for it. After a signal the process ends here
    (``os._exit`` once the node is closed and the summary flushed), without the interpreter's teardown."""
    import os
    import signal
    import sys

    from rclpy.exceptions import NameValidationException, ParameterException
    from rclpy.executors import ExternalShutdownException, SingleThreadedExecutor
    from rclpy.signals import SignalHandlerOptions

    received: list[int] = []

    class _Stop(BaseException):
        pass

    spinning = []

    def on_signal(signum, frame):
        received.append(signum)
        if not spinning:  # still starting (loading models, warming up): stop right away
            raise _Stop

    previous = {s: signal.signal(s, on_signal) for s in (signal.SIGINT, signal.SIGTERM)}
    node = None
    rc = 0
    ended = True
    try:
        rclpy.init(args=args, signal_handler_options=SignalHandlerOptions.NO)
        try:
            try:
                node = TrackerNode(**overrides)
            except (ParameterException, NameValidationException) as err:  # a bad -p value or topic name: one line
                raise ValueError(f"ROS parameter: {' '.join(str(err).split())}") from None
            executor = SingleThreadedExecutor()
            executor.add_node(node)
            spinning.append(True)
            while not received and rclpy.ok():
                executor.spin_once(timeout_sec=0.1)
        except ExternalShutdownException:  # the context was shut down from outside (normal end)
            pass
        except _Stop:
            pass
        if received:
            rc = _SIGNAL_EXIT.get(received[0], 128 + received[0])
    except _Stop:
        rc = _SIGNAL_EXIT.get(received[0], 128 + received[0]) if received else 130
    finally:
        spinning.append(True)  # a second signal during cleanup only records itself
        try:
            if node is not None:
                ended = node.close()
                print(f"reidmot ros2: {node.summary()}", flush=True)
                node.destroy_node()
        finally:
            if rclpy.ok():
                rclpy.shutdown()
            for s, h in previous.items():
                signal.signal(s, h)
    if received or not ended:
        # a signal: the node is closed and the summary printed; ending the process here keeps the exit within the
        # time budget (interpreter teardown with torch/onnxruntime loaded took seconds under load) and never waits
        # for a worker still inside a long computation
        sys.stdout.flush()
        sys.stderr.flush()
        os._exit(rc)
    return rc
