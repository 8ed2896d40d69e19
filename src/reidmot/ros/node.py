"""``reidmot ros2``: the tracker as a ROS 2 (rclpy) node.

Subscribes to a driving topic — precomputed 3D detections (``detections_topic``, a PointCloud2 table, see
:mod:`reidmot.ros.messages`) or LiDAR clouds (``lidar_topic``, PointCloud2, run through PointPillars) — plus
optional ``image_topic`` (sensor_msgs/Image), ``camera_info_topic`` (sensor_msgs/CameraInfo) and
``pose_topic`` (nav_msgs/Odometry or geometry_msgs/PoseStamped). Each driving message is paired with the image
nearest in stamp within ``sync_slop`` seconds (:class:`~reidmot.ros.sync.FrameSync`; a frame waits at most
``sync_timeout`` for its image, then is tracked on geometry alone) and goes through the one
:class:`~reidmot.online.pipeline.Pipeline`. Publishes ``markers_topic`` (visualization_msgs/MarkerArray: boxes
with per-ID colours, ID labels, velocity arrows, DELETE for tracks that died) and ``tracks_topic`` (the track
table, PointCloud2 with :data:`~reidmot.ros.messages.TRACK_FIELDS`).

Every :class:`~reidmot.tracking.config.TrackerConfig` field is a ROS parameter of the same name (start from
``preset``); ``"none"`` sets an optional field to None. ``classes`` (comma-separated, default ``Pedestrian``)
picks the tracked classes (others are dropped; several: one tracker each with its ``per_class`` settings).
Extrinsics: ``p``/``r`` of CameraInfo give ``P2`` and
``R0_rect``; the LiDAR→camera transform comes from ``Tr_velo_to_cam`` (12 numbers, row-major 3×4) or
``calib_file`` (a KITTI calibration file, which also replaces CameraInfo).

QoS (docs/robot.md): inputs default to the sensor-data profile (best effort, keep last 5), which connects to
both best-effort drivers and reliable publishers; set ``input_reliability:=reliable`` to get every frame from
a reliable publisher (a best-effort subscriber lost a third of large clouds over Fast DDS's default transport
in our measurements). Outputs are reliable, volatile, keep last 10 — what RViz, Foxglove and ``ros2 bag
record`` subscribe with.
"""

from __future__ import annotations

import dataclasses
import time

import numpy as np
import rclpy
from nav_msgs.msg import Odometry
from rcl_interfaces.msg import ParameterDescriptor
from rclpy.node import Node
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy
from sensor_msgs.msg import CameraInfo, Image, PointCloud2
from visualization_msgs.msg import MarkerArray

from reidmot.devices import check_device
from reidmot.ros import messages as M
from reidmot.ros.markers import MarkerBuilder
from reidmot.ros.sync import FrameSync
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
    "input_reliability": "best_effort",
    "input_depth": 5,
    "sync_slop": 0.05,
    "sync_timeout": 0.2,
    "frame_rate": 10.0,
    "frame_period": 0.1,  # s; stamp jumps of k >= 2 periods: the tracker predicts through the lost frames (0: off)
    "Tr_velo_to_cam": None,  # 12 numbers, row-major 3x4 (KITTI Tr_velo_to_cam)
    "calib_file": "",
    "reid_model": "",
    "reid_weights": "",
    "reid_backend": "auto",
    "reid_threads": 1,
    "reid_dim": 0,  # embedding size d of a freshly built head (0: the weights' d), as --reid-dim
    "reid_calibration": "",  # calibration JSON for emb_threshold auto ("": the sidecar next to the weights)
    "device": "cpu",  # torch device of the ReID network and the detector, as --device
    "allow_untrained": False,  # a ReID model without trained weights is refused unless this is set (timing only)
    "checkpoint": "",
    "detector_backend": "auto",  # auto | torch | onnxruntime | openvino (as --detector-backend)
    "nms_overlap": "",  # openpcdet | exact ("": the checkpoint's)
    "classes": "Pedestrian",  # comma-separated classes tracked (others dropped); several: per-class trackers
}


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


class TrackerNode(Node):
    def __init__(self, **overrides):
        super().__init__("reidmot_tracker")
        dyn = ParameterDescriptor(dynamic_typing=True)
        for name, default in _NODE_PARAMS.items():
            self.declare_parameter(name, overrides.get(name, default), dyn if default is None else ParameterDescriptor())
        preset = get_preset(self.get_parameter("preset").value or "default")
        for f in dataclasses.fields(TrackerConfig):
            if f.name != "name":
                self.declare_parameter(f.name, _parameter_default(overrides.get(f.name, getattr(preset, f.name))), dyn)
        p = self.get_parameter
        self.config = config_from_parameters(lambda n: p(n).value)
        self.get_logger().info(f"tracker: {self.config.to_dict()}")
        self.frame_rate = float(p("frame_rate").value)
        self.classes = tuple(c.strip() for c in str(p("classes").value or "").split(",") if c.strip())
        if not self.classes:
            raise ValueError(f"parameter classes: expected comma-separated class names, got {p('classes').value!r}")
        self.calib = None
        self.image_size = None
        self.tr_velo_to_cam = None
        tr = list(p("Tr_velo_to_cam").value or [])
        if tr:
            if len(tr) != 12:
                raise ValueError(f"parameter Tr_velo_to_cam needs 12 numbers (row-major 3x4), got {len(tr)}")
            self.tr_velo_to_cam = np.array(tr, dtype=np.float64).reshape(3, 4)
        if p("calib_file").value:
            from reidmot.data.calibration import read_calibration

            self.calib = read_calibration(p("calib_file").value)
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
            from reidmot.detection.detector import PointPillarsDetector

            check_device(p("device").value, "parameter device")
            self.detector = PointPillarsDetector(checkpoint=p("checkpoint").value or None, classes=self.classes,
                                                 device=str(p("device").value),
                                                 score_format="logit", backend=p("detector_backend").value,
                                                 nms_overlap=p("nms_overlap").value or None)
        self.uses_detections = self.driving == (p("detections_topic").value or None)
        self.pipeline = None
        self.sync = FrameSync(slop_ns=int(round(float(p("sync_slop").value) * 1e9)))
        self.sync_timeout = float(p("sync_timeout").value)
        self.markers = MarkerBuilder(frame_rate=self.frame_rate)
        self.frames_done = 0
        self.frames_dropped = 0

        rel = p("input_reliability").value
        if rel not in ("best_effort", "reliable"):
            raise ValueError(f"parameter input_reliability must be best_effort or reliable, got {rel!r}")
        qin = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=int(p("input_depth").value),
                         reliability=ReliabilityPolicy.BEST_EFFORT if rel == "best_effort" else ReliabilityPolicy.RELIABLE,
                         durability=DurabilityPolicy.VOLATILE)
        qout = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=10, reliability=ReliabilityPolicy.RELIABLE,
                          durability=DurabilityPolicy.VOLATILE)
        self.pub_markers = self.create_publisher(MarkerArray, p("markers_topic").value, qout)
        self.pub_tracks = self.create_publisher(PointCloud2, p("tracks_topic").value, qout)
        self.create_subscription(PointCloud2, self.driving, self._on_driving, qin, raw=True)
        self.image_topic = p("image_topic").value or None
        if self.image_topic:
            self.create_subscription(Image, self.image_topic, self._on_image, qin, raw=True)
        if p("camera_info_topic").value:
            # camera info is small and often latched: reliable + transient local would miss best-effort drivers
            self.create_subscription(CameraInfo, p("camera_info_topic").value, self._on_camera_info, qin, raw=True)
        self.camera_info_topic = p("camera_info_topic").value or None
        if p("pose_topic").value:
            from geometry_msgs.msg import PoseStamped

            kind = p("pose_type").value
            cls, self.pose_typename = (Odometry, M.ODOMETRY) if kind == "odometry" else (PoseStamped, M.POSE_STAMPED)
            self.create_subscription(cls, p("pose_topic").value, self._on_pose, qin, raw=True)
        self.tf_transforms: list = []
        self.cloud_frame: str | None = None
        self.camera_frame: str | None = None
        if self.detector is not None and self.tr_velo_to_cam is None and self.calib is None:
            try:  # tf2_msgs comes with a full ROS install (it is not on PyPI)
                from tf2_msgs.msg import TFMessage
            except ImportError:
                TFMessage = None
            if TFMessage is not None:
                qtf = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=100, reliability=ReliabilityPolicy.RELIABLE,
                                 durability=DurabilityPolicy.TRANSIENT_LOCAL)
                self.create_subscription(TFMessage, "/tf_static", self._on_tf_static, qtf, raw=True)
        self.create_timer(0.02, self._on_timer)
        if self.config.ego_motion and not p("pose_topic").value:
            self.get_logger().warning(f"preset {self.config.name!r} compensates ego-motion but no pose_topic is set: "
                                      "tracking in the camera frame")
        self.get_logger().info(f"driving topic {self.driving}, image {self.image_topic}, "
                               f"camera info {self.camera_info_topic}; inputs {rel}")

    # ------------------------------------------------------------------ callbacks
    def _on_camera_info(self, raw) -> None:
        if self.calib is None or self.image_size is None:
            msg = M.deserialize(raw, M.CAMERA_INFO)
            self.camera_frame = msg.header.frame_id
            self._camera_info = msg
            self._update_calib()

    def _on_tf_static(self, raw) -> None:
        self.tf_transforms.extend(M.deserialize(raw, M.TF_MESSAGE).transforms)
        self._update_calib()

    def _extrinsic(self):
        """LiDAR -> camera (3, 4): the parameter, else /tf_static between the cloud's and the camera's frames."""
        if self.tr_velo_to_cam is not None or self.detector is None:
            return self.tr_velo_to_cam
        if self.camera_frame is None or self.cloud_frame is None:
            return None
        return M.find_transform(self.tf_transforms, self.camera_frame, self.cloud_frame)

    def _update_calib(self) -> None:
        msg = getattr(self, "_camera_info", None)
        if msg is None or (self.calib is not None and self.image_size is not None):
            return
        tr = self._extrinsic()
        if self.detector is not None and tr is None and self.calib is None:
            return  # the detector must not run with an unknown extrinsic
        calib, size = M.calibration_from_camera_info(msg, tr)
        if self.calib is None:
            self.calib = calib
        self.image_size = size

    def _on_image(self, raw) -> None:
        msg = M.deserialize(raw, M.IMAGE)
        self.sync.add_image(M.stamp_ns(msg), M.msg_to_image(msg))
        self._process(self.sync.pop())

    def _on_pose(self, raw) -> None:
        msg = M.deserialize(raw, self.pose_typename)
        self.sync.add_pose(M.stamp_ns(msg), M.pose_from_msg(msg, self.pose_typename))

    def _on_driving(self, raw) -> None:
        msg = M.deserialize(raw, M.POINTCLOUD2)
        if self.cloud_frame is None:
            self.cloud_frame = msg.header.frame_id
            self._update_calib()
        self.sync.add(M.stamp_ns(msg), msg, time.monotonic())
        self._process(self.sync.pop(flush=self.image_topic is None))

    def _on_timer(self) -> None:
        self._process(self.sync.pop(now=time.monotonic(), timeout=self.sync_timeout))

    # ------------------------------------------------------------------ tracking
    def _ensure_pipeline(self) -> bool:
        if self.pipeline is not None:
            return True
        needs_calib = self.config.box2d_source != "detection" or self.embedder is not None or self.detector is not None
        if needs_calib and self.calib is None:
            return False
        from reidmot.online.pipeline import Pipeline

        self.pipeline = Pipeline(self.config, calib=self.calib, image_size=self.image_size, detector=self.detector,
                                 embedder=self.embedder, appearance=self.appearance,
                                 max_image_delay=self.sync.slop * 1e-9, classes=self.classes,
                                 frame_period=float(self.get_parameter("frame_period").value) or None)
        return True

    def _process(self, frames) -> None:
        from reidmot.online.pipeline import SensorFrame, StampError

        for fr in frames:
            if not self._ensure_pipeline():
                self.frames_dropped += 1
                why = (f"camera info on {self.camera_info_topic or '(no camera_info_topic)'}"
                       if getattr(self, "_camera_info", None) is None else
                       f"the LiDAR -> camera transform {self.camera_frame} <- {self.cloud_frame} (set Tr_velo_to_cam or "
                       "calib_file, or publish it on /tf_static)")
                self.get_logger().warning(f"no calibration yet, waiting for {why}: frame dropped",
                                          throttle_duration_sec=2.0)
                continue
            try:
                kw = ({"detections": M.cloud_to_detections(fr.payload)} if self.uses_detections
                      else {"points": M.cloud_to_points(fr.payload)})
                frame = SensorFrame(stamp=fr.stamp * 1e-9, image=fr.image, pose=fr.pose,
                                    image_stamp=None if fr.image_stamp is None else fr.image_stamp * 1e-9, **kw)
                res = self.pipeline.step(frame)
            except (StampError, ValueError) as err:
                self.frames_dropped += 1
                self.get_logger().warning(f"{self.driving}: {err}")
                continue
            self.frames_done += 1
            self.pub_markers.publish(M.serialize(self.markers.build(res.tracks, fr.stamp), M.MARKER_ARRAY))
            self.pub_tracks.publish(M.serialize(
                M.table_to_cloud(M.tracks_to_table(res.tracks), M.TRACK_FIELDS, fr.stamp), M.POINTCLOUD2))


    def summary(self) -> str:
        info = dict(self.pipeline.info) if self.pipeline is not None else {}
        lat = self.pipeline.latency_summary() if self.pipeline is not None else {}
        return (f"frames tracked {self.frames_done}, dropped {self.frames_dropped}; pipeline {info}; "
                f"mean ms/frame {({k: round(v, 3) for k, v in lat.items()})}")


def main(args=None, **overrides) -> int:
    import signal

    from rclpy.exceptions import NameValidationException, ParameterException
    from rclpy.executors import ExternalShutdownException

    # rclpy's own handlers (installed by init) wake the executor and shut the context down on SIGINT and SIGTERM,
    # then chain to the handler installed before: this one, which only records a Ctrl-C. Whether the spin then
    # ends by KeyboardInterrupt or by ExternalShutdownException is a race (under load CI saw both), so the exit
    # code comes from the record: 130 after Ctrl-C, 0 after a shutdown from outside (SIGTERM, a launch system).
    interrupted = []
    previous = signal.signal(signal.SIGINT, lambda signum, frame: interrupted.append(signum))
    rclpy.init(args=args)
    node = None
    rc = 0
    try:
        try:
            node = TrackerNode(**overrides)
        except (ParameterException, NameValidationException) as err:  # a bad -p value or topic name: one line
            raise ValueError(f"ROS parameter: {' '.join(str(err).split())}") from None
        rclpy.spin(node)
    except KeyboardInterrupt:  # Ctrl-C: the summary, then exit code 130 like every reidmot command
        rc = 130
    except ExternalShutdownException:  # the context was shut down: by our Ctrl-C, or from outside (normal end)
        rc = 130 if interrupted else 0
    finally:
        if node is not None:
            print(f"reidmot ros2: {node.summary()}", flush=True)
            node.destroy_node()
        if rclpy.ok():
            rclpy.shutdown()
        signal.signal(signal.SIGINT, previous)
    return rc
