"""ROS 2 messages ↔ NumPy, with the pure-Python ``rosbags`` type store (ROS 2 Jazzy definitions).

One codec serves the bag reader/writer and the rclpy node: the node exchanges CDR bytes with rclpy
(``raw=True`` subscriptions, ``publish(bytes)``) and decodes/encodes them here, so no message is converted
by two different code paths.

Conventions (docs/robot.md):

* **LiDAR**: ``sensor_msgs/PointCloud2`` with float32 fields ``x, y, z, intensity`` in the LiDAR frame.
* **Image**: ``sensor_msgs/Image``, ``rgb8``/``bgr8``/``mono8``/``rgba8``/``bgra8``.
* **Camera**: ``sensor_msgs/CameraInfo``: ``p`` = KITTI ``P2`` (rectified camera → pixels), ``r`` = KITTI
  ``R0_rect`` (reference camera → rectified camera, ROS's "rectification matrix").
* **Detections** (precomputed 3D boxes): ``sensor_msgs/PointCloud2`` used as a table, one "point" per
  detection, little-endian float64 fields :data:`DETECTION_FIELDS`, in the rectified camera frame
  (KITTI: x right, y down, z forward; ``(x, y, z)`` the bottom centre). ``frame_id`` ``camera_rect``.
* **Tracks** (machine-readable output): the same table layout with :data:`TRACK_FIELDS`.
* **Pose**: ``nav_msgs/Odometry`` (or ``geometry_msgs/PoseStamped``): the camera's pose in the first frame's
  camera frame (the KITTI pose-file convention), as position + quaternion.
"""

from __future__ import annotations

import numpy as np
from rosbags.typesys import Stores, get_typestore
from rosbags.typesys.base import Nodetype

TYPESTORE = get_typestore(Stores.ROS2_JAZZY)

POINTCLOUD2 = "sensor_msgs/msg/PointCloud2"
IMAGE = "sensor_msgs/msg/Image"
CAMERA_INFO = "sensor_msgs/msg/CameraInfo"
ODOMETRY = "nav_msgs/msg/Odometry"
POSE_STAMPED = "geometry_msgs/msg/PoseStamped"
MARKER_ARRAY = "visualization_msgs/msg/MarkerArray"
TF_MESSAGE = "tf2_msgs/msg/TFMessage"

#: columns of a detections table (PointCloud2, float64 each); class: 1 Pedestrian, 2 Car, 3 Cyclist
DETECTION_FIELDS = ("x", "y", "z", "ry", "l", "w", "h", "score", "alpha", "x1", "y1", "x2", "y2", "class")
#: columns of a track table (PointCloud2, float64 each), in the table's frame (``frame_id``): ``x y z`` the box's
#: bottom centre (m), ``qx qy qz qw`` its orientation, ``ry`` the KITTI yaw (rad, about the camera y axis), ``l w h``
#: (m), ``vx vy vz`` the velocity in metres per **second**, ``class`` as in :data:`CLASS_IDS`, confirmed 0/1, and
#: the Kalman covariance, isotropic per axis: ``var_pos`` (m²), ``cov_pos_vel`` (m²/s), ``var_vel`` (m²/s²) (NaN:
#: not given)
TRACK_FIELDS = ("track_id", "class", "x", "y", "z", "qx", "qy", "qz", "qw", "ry", "l", "w", "h", "vx", "vy", "vz",
                "score", "hits", "age", "time_since_update", "confirmed", "var_pos", "cov_pos_vel", "var_vel")
CLASS_IDS = {"Pedestrian": 1, "Car": 2, "Cyclist": 3}
CLASS_NAMES = {v: k for k, v in CLASS_IDS.items()}

_FLOAT32, _FLOAT64 = 7, 8
_PF_SIZES = {1: 1, 2: 1, 3: 2, 4: 2, 5: 4, 6: 4, 7: 4, 8: 8}
_PF_DTYPES = {1: "i1", 2: "u1", 3: "i2", 4: "u2", 5: "i4", 6: "u4", 7: "f4", 8: "f8"}
_BASE_DEFAULTS = {"string": "", "bool": False, "float32": 0.0, "float64": 0.0}
_NUMPY_BASE = {"float32": np.float32, "float64": np.float64, "uint8": np.uint8, "int8": np.int8, "uint16": np.uint16,
               "int16": np.int16, "uint32": np.uint32, "int32": np.int32, "uint64": np.uint64, "int64": np.int64}


# ---------------------------------------------------------------------- generic construction
def _default(field_type):
    nodetype, detail = field_type
    if nodetype == Nodetype.BASE:
        return _BASE_DEFAULTS.get(detail[0], 0)
    if nodetype == Nodetype.NAME:
        return make(detail)
    sub, length = detail
    if sub[0] == Nodetype.BASE and sub[1][0] in _NUMPY_BASE:
        return np.zeros(length if nodetype == Nodetype.ARRAY else 0, dtype=_NUMPY_BASE[sub[1][0]])
    return [_default(sub) for _ in range(length if nodetype == Nodetype.ARRAY else 0)]


def make(typename: str, **fields):
    """A ``rosbags`` message of ``typename`` with the given fields and zero/empty defaults for the others."""
    cls = TYPESTORE.types[typename]
    _, defs = TYPESTORE.fielddefs[typename]
    kw = {}
    for name, ftype in defs:
        kw[name] = fields.pop(name) if name in fields else _default(ftype)
    if fields:
        raise TypeError(f"{typename} has no field(s) {sorted(fields)}")
    return cls(**kw)


def serialize(msg, typename: str) -> bytes:
    return bytes(TYPESTORE.serialize_cdr(msg, typename))


def deserialize(data, typename: str):
    return TYPESTORE.deserialize_cdr(bytes(data) if not isinstance(data, (bytes, memoryview)) else data, typename)


def header(stamp_ns: int, frame_id: str):
    return make("std_msgs/msg/Header", stamp=make("builtin_interfaces/msg/Time", sec=int(stamp_ns // 1_000_000_000),
                                                  nanosec=int(stamp_ns % 1_000_000_000)), frame_id=frame_id)


def stamp_ns(msg) -> int:
    """Header stamp of a message in nanoseconds."""
    s = msg.header.stamp
    return int(s.sec) * 1_000_000_000 + int(s.nanosec)


# ---------------------------------------------------------------------- point clouds and tables
def _cloud(stamp: int, frame_id: str, names, dtype_code: int, columns: np.ndarray):
    size = _PF_SIZES[dtype_code]
    k = len(names)
    fields = [make("sensor_msgs/msg/PointField", name=n, offset=i * size, datatype=dtype_code, count=1)
              for i, n in enumerate(names)]
    data = np.ascontiguousarray(columns, dtype="<" + _PF_DTYPES[dtype_code]).reshape(-1, k)
    n = data.shape[0]
    return make(POINTCLOUD2, header=header(stamp, frame_id), height=1, width=n, fields=fields, is_bigendian=False,
                point_step=k * size, row_step=k * size * n, data=np.frombuffer(data.tobytes(), dtype=np.uint8),
                is_dense=True)


def cloud_fields(msg) -> dict[str, np.ndarray]:
    """Every field of a PointCloud2 as a float64 column (count-1 fields; NaN-padded rows kept)."""
    n = int(msg.width) * int(msg.height)
    raw = np.asarray(msg.data, dtype=np.uint8)
    step = int(msg.point_step)
    if n == 0:
        return {f.name: np.zeros(0) for f in msg.fields}
    if step <= 0:
        raise ValueError(f"PointCloud2 has point_step {step} for {n} points")
    for f in msg.fields:
        if f.datatype in _PF_SIZES and int(f.offset) + _PF_SIZES[f.datatype] > step:
            raise ValueError(f"PointCloud2 field {f.name!r} at offset {f.offset} does not fit point_step {step}")
    if int(msg.height) > 1 and int(msg.row_step) < step * int(msg.width):
        raise ValueError(f"PointCloud2 row_step {msg.row_step} is shorter than width {msg.width} x point_step {step}")
    need = n * step if int(msg.height) <= 1 else (int(msg.height) - 1) * int(msg.row_step) + step * int(msg.width)
    if raw.size < need:
        raise ValueError(f"PointCloud2 holds {raw.size} bytes for {n} points of {step} bytes")
    rows = raw[: n * step].reshape(n, step) if int(msg.row_step) == step * int(msg.width) else _rows(msg, raw)
    out = {}
    order = ">" if msg.is_bigendian else "<"
    for f in msg.fields:
        if f.datatype not in _PF_DTYPES:
            raise ValueError(f"PointCloud2 field {f.name!r} has unknown datatype {f.datatype}")
        size = _PF_SIZES[f.datatype]
        col = rows[:, f.offset: f.offset + size].copy().view(order + _PF_DTYPES[f.datatype]).reshape(n)
        out[f.name] = col.astype(np.float64)
    return out


def _rows(msg, raw):
    step, width = int(msg.point_step), int(msg.width)
    return np.concatenate([raw[r * int(msg.row_step): r * int(msg.row_step) + step * width].reshape(width, step)
                           for r in range(int(msg.height))])


def points_to_cloud(points: np.ndarray, stamp: int, frame_id: str = "velodyne"):
    """``(n, 4)`` ``x y z intensity`` (LiDAR frame) → PointCloud2 (float32)."""
    p = np.asarray(points, dtype=np.float32).reshape(-1, 4)
    return _cloud(stamp, frame_id, ("x", "y", "z", "intensity"), _FLOAT32, p)


def cloud_to_points(msg) -> np.ndarray:
    """PointCloud2 → ``(n, 4)`` float32 ``x y z intensity`` (intensity 0 when absent; non-finite points dropped)."""
    cols = cloud_fields(msg)
    missing = [c for c in ("x", "y", "z") if c not in cols]
    if missing:
        raise ValueError(f"PointCloud2 has no field(s) {missing} (it has {sorted(cols)})")
    inten = cols.get("intensity", cols.get("reflectance", np.zeros_like(cols["x"])))
    pts = np.column_stack([cols["x"], cols["y"], cols["z"], inten]).astype(np.float32)
    return pts[np.all(np.isfinite(pts[:, :3]), axis=1)]


def table_to_cloud(table: np.ndarray, names, stamp: int, frame_id: str = "camera_rect"):
    return _cloud(stamp, frame_id, names, _FLOAT64, np.asarray(table, dtype=np.float64).reshape(-1, len(names)))


def detections_to_cloud(dets, stamp: int, frame_id: str = "camera_rect"):
    """:class:`~reidmot.data.detections.Detections3D` → detections table (see the module docstring)."""
    n = len(dets)
    cls = np.array([CLASS_IDS.get(str(label), 0) for label in dets.labels], dtype=np.float64).reshape(n)
    table = np.column_stack([dets.boxes, dets.scores, dets.alphas, dets.boxes2d, cls]) if n else np.zeros((0, 14))
    return table_to_cloud(table, DETECTION_FIELDS, stamp, frame_id)


def cloud_to_detections(msg, source: str = "", drop_invalid: bool = False):
    from reidmot.data.detections import Detections3D

    cols = cloud_fields(msg)
    missing = [c for c in ("x", "y", "z", "ry", "l", "w", "h") if c not in cols]
    if missing:
        raise ValueError(f"detections PointCloud2 has no field(s) {missing} (it has {sorted(cols)}; "
                         f"expected {list(DETECTION_FIELDS)})")
    if drop_invalid:
        cols, _ = drop_invalid_detections(cols)
    n = len(cols["x"])
    boxes = np.column_stack([cols[c] for c in ("x", "y", "z", "ry", "l", "w", "h")]) if n else np.zeros((0, 7))
    nan = np.full(n, np.nan)
    scores = cols.get("score")  # no score field: unscored (a tracker with a score threshold refuses them)
    b2 = np.column_stack([cols.get(c, nan) for c in ("x1", "y1", "x2", "y2")]) if n else np.zeros((0, 4))
    labels = [CLASS_NAMES.get(int(c), "Pedestrian") if np.isfinite(c) else "Pedestrian"
              for c in cols.get("class", np.ones(n))]
    return Detections3D(boxes, scores=scores, labels=labels, boxes2d=b2, alphas=cols.get("alpha", nan), source=source)


def drop_invalid_detections(cols: dict) -> tuple[dict, int]:
    """The rows of a detections table whose box (and score, when there is one) is finite with sizes > 0, and how
    many rows were dropped (the ROS node tracks what remains and reports the rest)."""
    box = np.column_stack([cols[c] for c in ("x", "y", "z", "ry", "l", "w", "h")])
    ok = np.all(np.isfinite(box), axis=1) & np.all(box[:, 4:7] > 0, axis=1)
    if "score" in cols:
        ok &= np.isfinite(cols["score"])
    bad = int((~ok).sum())
    return ({k: v[ok] for k, v in cols.items()} if bad else cols), bad


def detections_from_cloud_checked(msg, source: str = ""):
    """The node's reader: (detections of the valid rows, rows dropped) — see :func:`drop_invalid_detections`."""
    cols = cloud_fields(msg)
    missing = [c for c in ("x", "y", "z", "ry", "l", "w", "h") if c not in cols]
    if missing:
        return cloud_to_detections(msg, source), 0  # raises, naming the fields
    _, bad = drop_invalid_detections(cols)
    return cloud_to_detections(msg, source, drop_invalid=True), bad


def box_pose(box, transform=None) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """A KITTI box ``[x, y, z, ry, l, w, h]`` (camera frame) → (bottom centre, geometric centre, quaternion
    ``(x, y, z, w)``) in the frame ``transform`` (3×4, that frame ← camera frame; ``None``: the camera frame)."""
    x, y, z, ry, _, _, h = (float(v) for v in box)
    bottom, centre = np.array([x, y, z]), np.array([x, y - h / 2, z])  # y points down
    R = np.array([[np.cos(ry), 0.0, np.sin(ry)], [0.0, 1.0, 0.0], [-np.sin(ry), 0.0, np.cos(ry)]])  # yaw about y
    if transform is not None:
        T = np.asarray(transform, dtype=np.float64).reshape(3, 4)
        bottom, centre, R = T[:, :3] @ bottom + T[:, 3], T[:, :3] @ centre + T[:, 3], T[:, :3] @ R
    return bottom, centre, quaternion_from_matrix(R)


def track_covariances(tracker) -> dict:
    """Track ID (as reported) → (var_pos m², cov_pos_vel m²/frame, var_vel m²/frame²) of the Kalman filter, for a
    ``Tracker`` or a ``MultiClassTracker`` (``None``: empty). The filter's covariance is isotropic per axis."""
    if tracker is None:
        return {}
    from reidmot.tracking.multiclass import MultiClassTracker

    out = {}
    if isinstance(tracker, MultiClassTracker):
        for c, t in tracker.trackers.items():
            for tid, P in zip(t.ids.tolist(), t.P, strict=True):
                gid = tracker.reported_id(c, tid)
                if gid is not None:
                    out[gid] = (float(P[0, 0]), float(P[0, 7]), float(P[7, 7]))
    else:
        for tid, P in zip(tracker.ids.tolist(), tracker.P, strict=True):
            out[int(tid)] = (float(P[0, 0]), float(P[0, 7]), float(P[7, 7]))
    return out


def tracks_to_table(tracks, frame_rate: float = 10.0, transform=None, covariances=None) -> np.ndarray:
    """Track list → rows of :data:`TRACK_FIELDS`: velocity in metres per second (``frame_rate`` frames per
    second), positions and velocities mapped by ``transform`` (3×4, output frame ← camera frame; ``None``:
    camera frame), covariances from ``covariances`` (track ID → (var_pos m², cov_pos_vel m²/frame, var_vel
    m²/frame²), converted to seconds; missing: NaN)."""
    rot = None if transform is None else np.asarray(transform, dtype=np.float64).reshape(3, 4)[:, :3]
    rows = []
    for t in tracks:
        bottom, _, q = box_pose(t.box, transform)
        v = np.asarray(t.velocity, dtype=np.float64) * frame_rate
        if rot is not None:
            v = rot @ v
        a, b, c = (covariances or {}).get(int(t.track_id), (np.nan, np.nan, np.nan))
        rows.append([t.track_id, CLASS_IDS.get(str(t.label), 0), *bottom, *q, *np.asarray(t.box)[3:7], *v, t.score,
                     t.hits, t.age, t.time_since_update, 1.0 if t.state != "tentative" else 0.0,
                     a, b * frame_rate, c * frame_rate ** 2])
    return np.array(rows, dtype=np.float64).reshape(-1, len(TRACK_FIELDS))


# ---------------------------------------------------------------------- images and calibration
_ENCODINGS = {"rgb8": (3, [0, 1, 2]), "bgr8": (3, [2, 1, 0]), "rgba8": (4, [0, 1, 2]), "bgra8": (4, [2, 1, 0]),
              "mono8": (1, [0, 0, 0])}


def image_to_msg(image: np.ndarray, stamp: int, frame_id: str = "camera"):
    img = np.ascontiguousarray(image, dtype=np.uint8)
    h, w = img.shape[:2]
    return make(IMAGE, header=header(stamp, frame_id), height=h, width=w, encoding="rgb8", is_bigendian=0,
                step=w * 3, data=np.frombuffer(img.tobytes(), dtype=np.uint8))


def msg_to_image(msg) -> np.ndarray:
    """sensor_msgs/Image → ``(H, W, 3)`` RGB uint8."""
    enc = str(msg.encoding).lower()
    if enc not in _ENCODINGS:
        raise ValueError(f"image encoding {msg.encoding!r} is not supported (use one of {sorted(_ENCODINGS)})")
    ch, order = _ENCODINGS[enc]
    h, w, step = int(msg.height), int(msg.width), int(msg.step)
    if h <= 0 or w <= 0:
        raise ValueError(f"image of {w}x{h} pixels is empty")
    raw = np.asarray(msg.data, dtype=np.uint8)
    if raw.size < h * step or step < w * ch:
        raise ValueError(f"image of {w}x{h} {enc} needs {h * step} bytes with step {step}, has {raw.size}")
    img = raw[: h * step].reshape(h, step)[:, : w * ch].reshape(h, w, ch)
    return np.ascontiguousarray(img[:, :, order])


def camera_info_msg(calib, image_size, stamp: int, frame_id: str = "camera"):
    """CameraInfo holding ``P2`` in ``p`` and ``R0_rect`` in ``r`` (see the module docstring)."""
    P2 = np.asarray(calib.P2, dtype=np.float64)
    return make(CAMERA_INFO, header=header(stamp, frame_id), width=int(image_size[0]), height=int(image_size[1]),
                distortion_model="plumb_bob", d=np.zeros(5), k=P2[:, :3].reshape(9).copy(),
                r=np.asarray(calib.R0_rect, dtype=np.float64).reshape(9).copy(), p=P2.reshape(12).copy())


def calibration_from_camera_info(msg, tr_velo_to_cam=None):
    """:class:`~reidmot.geometry.frames.Calibration` from CameraInfo (+ the LiDAR→camera extrinsic)."""
    from reidmot.geometry.frames import Calibration

    P = np.asarray(msg.p, dtype=np.float64).reshape(3, 4)
    R = np.asarray(msg.r, dtype=np.float64).reshape(3, 3)
    if not (np.all(np.isfinite(P)) and np.all(np.isfinite(R))):
        raise ValueError("CameraInfo has a non-finite number in p or r")
    if not np.any(P):
        raise ValueError("CameraInfo has an all-zero projection matrix p")
    if P[0, 0] <= 0 or P[1, 1] <= 0 or abs(np.linalg.det(P[:, :3])) < 1e-9 * abs(P[0, 0] * P[1, 1]):
        raise ValueError(f"CameraInfo projection matrix p is singular or has a focal length <= 0 (fx {P[0, 0]:g}, "
                         f"fy {P[1, 1]:g})")
    if int(msg.width) <= 0 or int(msg.height) <= 0:
        raise ValueError(f"CameraInfo has an image size of {msg.width}x{msg.height} pixels")
    if not np.any(R):
        R = np.eye(3)
    elif not np.allclose(R @ R.T, np.eye(3), atol=1e-3) or np.linalg.det(R) <= 0:
        raise ValueError("CameraInfo rectification matrix r is not a rotation")
    Tr = np.eye(4)[:3] if tr_velo_to_cam is None else np.asarray(tr_velo_to_cam, dtype=np.float64).reshape(3, 4)
    return Calibration(P2=P, R0_rect=R, Tr_velo_to_cam=Tr), (int(msg.width), int(msg.height))


# ---------------------------------------------------------------------- poses and transforms
def quaternion_from_matrix(R: np.ndarray) -> np.ndarray:
    """``(3, 3)`` rotation → unit quaternion ``(x, y, z, w)`` (Shepperd's method)."""
    R = np.asarray(R, dtype=np.float64)
    tr = np.trace(R)
    if tr > 0:
        s = 2.0 * np.sqrt(tr + 1.0)
        q = [(R[2, 1] - R[1, 2]) / s, (R[0, 2] - R[2, 0]) / s, (R[1, 0] - R[0, 1]) / s, 0.25 * s]
    else:
        i = int(np.argmax(np.diag(R)))
        j, k = (i + 1) % 3, (i + 2) % 3
        s = 2.0 * np.sqrt(1.0 + R[i, i] - R[j, j] - R[k, k])
        q = [0.0, 0.0, 0.0, (R[k, j] - R[j, k]) / s]
        q[i] = 0.25 * s
        q[j] = (R[j, i] + R[i, j]) / s
        q[k] = (R[k, i] + R[i, k]) / s
    q = np.array(q)
    return q / np.linalg.norm(q)


def matrix_from_quaternion(q) -> np.ndarray:
    x, y, z, w = (float(v) for v in q)
    n = x * x + y * y + z * z + w * w
    if n <= 0 or not np.isfinite(n):
        raise ValueError(f"quaternion {list(q)} has no rotation (zero or non-finite norm)")
    s = 2.0 / n
    return np.array([[1 - s * (y * y + z * z), s * (x * y - z * w), s * (x * z + y * w)],
                     [s * (x * y + z * w), 1 - s * (x * x + z * z), s * (y * z - x * w)],
                     [s * (x * z - y * w), s * (y * z + x * w), 1 - s * (x * x + y * y)]])


def _pose_msg(T):
    T = np.asarray(T, dtype=np.float64)
    q = quaternion_from_matrix(T[:3, :3])
    return make("geometry_msgs/msg/Pose", position=make("geometry_msgs/msg/Point", x=T[0, 3], y=T[1, 3], z=T[2, 3]),
                orientation=make("geometry_msgs/msg/Quaternion", x=q[0], y=q[1], z=q[2], w=q[3]))


def _pose_matrix(p) -> np.ndarray:
    T = np.eye(4)
    o = p.orientation
    T[:3, :3] = matrix_from_quaternion((o.x, o.y, o.z, o.w))
    T[:3, 3] = (p.position.x, p.position.y, p.position.z)
    return T


def odometry_msg(pose, stamp: int, frame_id: str = "camera_world", child: str = "camera_rect"):
    return make(ODOMETRY, header=header(stamp, frame_id), child_frame_id=child,
                pose=make("geometry_msgs/msg/PoseWithCovariance", pose=_pose_msg(pose)))


def pose_from_msg(msg, typename: str) -> np.ndarray:
    """``(4, 4)`` pose from nav_msgs/Odometry, geometry_msgs/PoseStamped or PoseWithCovarianceStamped."""
    p = msg.pose
    if typename in (ODOMETRY, "geometry_msgs/msg/PoseWithCovarianceStamped"):
        p = p.pose
    return _pose_matrix(p)


def tf_static_msg(T, stamp: int, parent: str = "camera", child: str = "velodyne"):
    """TFMessage with one transform; ``T`` maps ``child`` coordinates into ``parent`` (KITTI Tr_velo_to_cam)."""
    T = np.vstack([np.asarray(T, dtype=np.float64).reshape(3, 4), [0, 0, 0, 1]])
    q = quaternion_from_matrix(T[:3, :3])
    tf = make("geometry_msgs/msg/TransformStamped", header=header(stamp, parent), child_frame_id=child,
              transform=make("geometry_msgs/msg/Transform",
                             translation=make("geometry_msgs/msg/Vector3", x=T[0, 3], y=T[1, 3], z=T[2, 3]),
                             rotation=make("geometry_msgs/msg/Quaternion", x=q[0], y=q[1], z=q[2], w=q[3])))
    return make(TF_MESSAGE, transforms=[tf])


def transform_matrix(tf) -> np.ndarray:
    """``(3, 4)`` from a geometry_msgs/TransformStamped."""
    r, t = tf.transform.rotation, tf.transform.translation
    return np.column_stack([matrix_from_quaternion((r.x, r.y, r.z, r.w)), [t.x, t.y, t.z]])


def find_transform(transforms, parent: str, child: str):
    """``(3, 4)`` mapping ``child`` coordinates into ``parent`` from a list of TransformStamped, or ``None``.

    The transforms form a graph (each edge usable in either direction; leading ``/`` ignored; a later transform
    between the same two frames replaces an earlier one): the result is the product along the shortest chain,
    e.g. ``camera ← base_link ← velodyne`` as a robot's ``/tf_static`` publishes it."""
    def norm(name):
        return str(name).lstrip("/")

    edges: dict[str, dict[str, np.ndarray]] = {}
    for tf in transforms:
        p, c = norm(tf.header.frame_id), norm(tf.child_frame_id)
        T = np.vstack([transform_matrix(tf), [0, 0, 0, 1]])  # p <- c
        edges.setdefault(c, {})[p] = T  # edges[f][g]: g <- f
        edges.setdefault(p, {})[c] = np.linalg.inv(T)
    start, goal = norm(child), norm(parent)
    if start == goal:
        return np.eye(4)[:3]
    # breadth first from the child; acc maps the child's coordinates into the frame reached
    seen = {start: np.eye(4)}
    frontier = [start]
    while frontier:
        nxt = []
        for f in frontier:
            for g, T in edges.get(f, {}).items():  # T: g <- f
                if g not in seen:
                    seen[g] = T @ seen[f]
                    if g == goal:
                        return seen[g][:3]
                    nxt.append(g)
        frontier = nxt
    return None
