"""rosbag2 (MCAP or sqlite3) replay and writing with ``rosbags`` — no ROS installation needed.

* :class:`BagWriter` / :func:`kitti_to_bag`: a KITTI-layout sequence (real or simulated) → a rosbag2 with
  LiDAR clouds, camera images, CameraInfo, precomputed detections, odometry and the static LiDAR→camera
  transform (topics :data:`DEFAULT_TOPICS`; encodings in :mod:`reidmot.ros.messages`).
* :func:`run_bag`: replay a bag through the :class:`~reidmot.online.pipeline.Pipeline` and write the usual
  results folder (``config.yaml``, ``data/<seq>.txt``, ``timing.json``) plus ``tracks/``, a rosbag2 (MCAP)
  with the tracks as ``visualization_msgs/MarkerArray`` and as a track table, which Foxglove and
  ``ros2 bag play`` open.

The frame number of a result row is the index of the driving message (detections or LiDAR) in the bag.
"""

from __future__ import annotations

import shutil
import tempfile
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from reidmot.ros import messages as M
from reidmot.ros.sync import FrameSync

#: topics written by :func:`kitti_to_bag` (and the defaults of ``reidmot bag run``)
DEFAULT_TOPICS = {
    "lidar": "/reidmot/points",
    "detections": "/reidmot/detections",
    "image": "/camera/image_raw",
    "camera_info": "/camera/camera_info",
    "pose": "/reidmot/odom",
    "tf_static": "/tf_static",
}
TRACK_TOPICS = {"markers": "/reidmot/tracks/markers", "tracks": "/reidmot/tracks"}
#: stamp of frame 0 in written bags (ns); frame f is at +f × period
BASE_STAMP_NS = 1_700_000_000_000_000_000
_STORAGE = {"mcap": "MCAP", "sqlite3": "SQLITE3"}


def _writer(path: Path, storage: str):
    from rosbags.rosbag2 import StoragePlugin, Writer

    if storage not in _STORAGE:
        raise ValueError(f"storage must be one of {sorted(_STORAGE)}, got {storage!r}")
    return Writer(path, version=9, storage_plugin=getattr(StoragePlugin, _STORAGE[storage]))


class BagWriter:
    """Writes a rosbag2 atomically (into a temporary folder renamed at the end)."""

    def __init__(self, path, storage: str = "mcap"):
        self.path = Path(path)
        self.path.parent.mkdir(parents=True, exist_ok=True)
        self._tmp = Path(tempfile.mkdtemp(prefix=f".{self.path.name}.", dir=self.path.parent)) / "bag"
        self._w = _writer(self._tmp, storage)
        self._w.open()
        self._conns: dict[str, object] = {}

    def write(self, topic: str, typename: str, msg, stamp_ns: int) -> None:
        conn = self._conns.get(topic)
        if conn is None:
            conn = self._conns[topic] = self._w.add_connection(topic, typename, typestore=M.TYPESTORE)
        self._w.write(conn, int(stamp_ns), M.serialize(msg, typename))

    def abort(self) -> None:
        """Drop what was written (nothing appears at ``path``)."""
        try:
            self._w.close()
        finally:
            shutil.rmtree(self._tmp.parent, ignore_errors=True)

    def close(self) -> Path:
        self._w.close()
        if self.path.exists():
            shutil.rmtree(self.path)
        self._tmp.rename(self.path)
        shutil.rmtree(self._tmp.parent, ignore_errors=True)
        return self.path


def kitti_to_bag(kitti_root, seq_name: str, out, detections=None, poses=None, storage: str = "mcap",
                 images: bool = True, lidar: bool = True, num_frames: int | None = None, period: float = 0.1,
                 progress: bool = False, score_scale: str = "auto") -> Path:
    """Convert one KITTI-layout sequence (``training/{calib,image_02,velodyne}``) to a rosbag2.

    Args:
        detections: detection file (AB3DMOT or KITTI+score) written as the detections topic, or ``None``.
            Its scores are written as logits (the unit of every score threshold, what ``bag run`` and the node
            read): ``score_scale`` says what the file holds (``auto``: its ``# score_scale:`` header, else logits
            when a score lies outside [0, 1], else an error asking which — as ``reidmot track --score-scale``).
        poses: pose file (3×4 per line, camera → first frame) written as odometry, or ``None``.
    """
    from reidmot.data.detections import read_detections
    from reidmot.data.kitti import KittiTracking, read_poses
    from reidmot.online.appearance import _read_image
    from reidmot.online.run import _image_size

    seq = KittiTracking(kitti_root).sequence(seq_name)
    calib = seq.calibration()
    n = num_frames if num_frames is not None else seq.num_frames()
    dets = read_detections(detections, max_frame=n - 1) if detections else None
    if dets is not None:
        from reidmot.data.detections import read_score_scale_header
        from reidmot.online.run import _resolve_score_scale, to_logit_scale

        head = read_score_scale_header(detections)
        scale = _resolve_score_scale(score_scale, {seq_name: dets}, str(detections),
                                     {str(detections): head} if head else None)
        dets = to_logit_scale(dets, scale)
    pose_arr = read_poses(poses) if poses else None
    if pose_arr is not None and len(pose_arr) < n:
        raise ValueError(f"{poses}: {len(pose_arr)} poses for the {n} frames of sequence {seq_name}")
    size = _image_size(seq)
    w = BagWriter(out, storage)
    step = int(round(period * 1e9))
    frames = range(n)
    if progress:
        from tqdm import tqdm

        frames = tqdm(frames, desc=f"bag {seq_name}", unit="frame", disable=None)
    try:
        for f in frames:
            s = BASE_STAMP_NS + f * step
            if f == 0:
                w.write(DEFAULT_TOPICS["tf_static"], M.TF_MESSAGE, M.tf_static_msg(calib.Tr_velo_to_cam, s), s)
            w.write(DEFAULT_TOPICS["camera_info"], M.CAMERA_INFO, M.camera_info_msg(calib, size, s), s)
            if pose_arr is not None:
                w.write(DEFAULT_TOPICS["pose"], M.ODOMETRY, M.odometry_msg(pose_arr[f], s), s)
            if images:
                img = _read_image(seq.image_path(f))
                if img is not None:
                    w.write(DEFAULT_TOPICS["image"], M.IMAGE, M.image_to_msg(img, s), s)
            if lidar and seq.velodyne_path(f).is_file():
                w.write(DEFAULT_TOPICS["lidar"], M.POINTCLOUD2, M.points_to_cloud(seq.read_velodyne(f), s), s)
            if dets is not None:
                w.write(DEFAULT_TOPICS["detections"], M.POINTCLOUD2, M.detections_to_cloud(dets[f], s), s)
    except BaseException:  # an error or Ctrl-C: no partial bag and no temporary folder left behind
        w.abort()
        raise
    return w.close()


# ---------------------------------------------------------------------- reading
@dataclass
class BagTopics:
    """Which topics drive the pipeline. One of ``lidar``/``detections`` is needed; ``None`` = not used."""

    lidar: str | None = None
    detections: str | None = None
    image: str | None = None
    camera_info: str | None = None
    pose: str | None = None
    tf_static: str | None = DEFAULT_TOPICS["tf_static"]

    @property
    def driving(self) -> str:
        return self.detections or self.lidar


_EXPECTED = {"lidar": (M.POINTCLOUD2,), "detections": (M.POINTCLOUD2,), "image": (M.IMAGE,),
             "camera_info": (M.CAMERA_INFO,), "pose": (M.ODOMETRY, M.POSE_STAMPED,
                                                     "geometry_msgs/msg/PoseWithCovarianceStamped"),
             "tf_static": (M.TF_MESSAGE,)}


def _listing(available: dict, counts: dict) -> str:
    return ", ".join(f"{t} [{ty}, {counts.get(t, 0)} msgs]" for t, ty in sorted(available.items())) or "no topics"


def check_topics(bag_path, available: dict, counts: dict, topics: BagTopics) -> None:
    """Raise ``ValueError`` naming the topic and listing the bag's topics for a missing topic or wrong type."""
    if topics.driving is None:
        raise ValueError("give --detections-topic or --lidar-topic: nothing drives the pipeline")
    for role, expected in _EXPECTED.items():
        topic = getattr(topics, role)
        if topic is None or (role == "tf_static" and topic not in available):
            continue
        if topic not in available:
            raise ValueError(f"{bag_path}: topic {topic} ({role}) is not in the bag; it has: "
                             f"{_listing(available, counts)}")
        if available[topic] not in expected:
            raise ValueError(f"{bag_path}: topic {topic} ({role}) has type {available[topic]}, expected "
                             f"{' or '.join(expected)}; the bag has: {_listing(available, counts)}")
        if counts.get(topic, 0) == 0:
            raise ValueError(f"{bag_path}: topic {topic} ({role}) has no messages; the bag has: "
                             f"{_listing(available, counts)}")


@dataclass
class BagFrames:
    """What :func:`read_bag_frames` found besides the frames."""

    calib: object | None = None
    image_size: tuple | None = None
    skipped: list = field(default_factory=list)
    extrinsic: str | None = None  # where the LiDAR -> camera transform came from
    extrinsic_missing: str | None = None  # why it is unknown (the detector refuses to run then)
    close: object = None  # closes the bag (iterating the frames to the end does it too)


class BagReadError(ValueError):
    """A bag that cannot be read: truncated, corrupt, or not a rosbag2 storage file (one line, exit 2)."""


def _is_storage_error(err: BaseException) -> bool:
    """An error of the bag's storage or of decoding its bytes (rosbags' reader and deserialiser, sqlite, the
    chunk decompressors), as opposed to an error of the code that consumes the messages."""
    import sqlite3
    import struct

    # the last four: what decoding garbage bytes raises (a length of 2**32, a slice past the buffer)
    return (isinstance(err, (sqlite3.Error, struct.error, EOFError, OverflowError, IndexError, UnicodeDecodeError,
                             MemoryError))
            or type(err).__module__.split(".")[0] in ("rosbags", "zstandard", "lz4", "mcap"))


def _storage_files(bag_path: Path) -> str:
    files = sorted(p.name for p in bag_path.iterdir() if p.suffix in (".mcap", ".db3")) if bag_path.is_dir() else []
    return ", ".join(str(bag_path / f) for f in files) or str(bag_path)


def _bag_error(bag_path: Path, err: BaseException, where: str = "") -> BagReadError:
    reason = " ".join(str(err).split()) or type(err).__name__
    return BagReadError(f"{_storage_files(bag_path)}: {where}cannot be read ({reason}): the bag is truncated or "
                        "corrupt (was it copied or recorded completely?)")


def read_bag_frames(bag_path, topics: BagTopics, max_image_delay: float = 0.05, tr_velo_to_cam=None,
                    calib=None):
    """``(BagFrames, generator of SensorFrame)`` for a bag. The calibration comes from ``calib`` if given, else
    the first CameraInfo (+ ``tr_velo_to_cam``, else the bag's static transform velodyne→camera)."""
    from rosbags.rosbag2 import Reader

    from reidmot.online.pipeline import SensorFrame

    bag_path = Path(bag_path)
    if not bag_path.exists():
        raise FileNotFoundError(f"bag not found: {bag_path}")
    if bag_path.is_file():  # the .mcap / .db3 inside a rosbag2 folder
        if not (bag_path.parent / "metadata.yaml").is_file():
            raise ValueError(f"{bag_path}: give the rosbag2 folder (with metadata.yaml), not a lone storage file")
        bag_path = bag_path.parent
    try:
        reader = Reader(bag_path)
        reader.open()
    except Exception as err:
        if _is_storage_error(err):
            raise _bag_error(bag_path, err) from None
        raise
    available = {c.topic: c.msgtype for c in reader.connections}
    counts: dict[str, int] = {}
    for c in reader.connections:
        counts[c.topic] = counts.get(c.topic, 0) + c.msgcount
    try:
        check_topics(bag_path, available, counts, topics)
    except ValueError:
        reader.close()
        raise
    info = BagFrames()
    conns = {c.topic: c for c in reader.connections}

    def first(topic):
        gen = reader.messages(connections=[conns[topic]])
        try:
            for conn, _, raw in gen:
                return M.deserialize(raw, conn.msgtype)
            return None
        except Exception as err:
            if _is_storage_error(err):
                raise _bag_error(bag_path, err, f"{topic}: the first message ") from None
            raise
        finally:
            gen.close()

    closed = []

    def close_once():  # the caller (on an error) and the frames generator (when collected) may both close
        if not closed:
            closed.append(True)
            reader.close()

    info.close = close_once  # for a caller that stops before iterating the frames

    try:
        if calib is None and topics.camera_info is not None:
            cam_info = first(topics.camera_info)
            tr = tr_velo_to_cam
            info.extrinsic = "given" if tr is not None else None
            if tr is None and topics.lidar is not None:
                # LiDAR -> camera: the static transform between the cloud's frame and the camera's frame
                parent, child = cam_info.header.frame_id, first(topics.lidar).header.frame_id
                transforms = []
                if topics.tf_static in conns:
                    for conn, _, raw in reader.messages(connections=[conns[topics.tf_static]]):
                        transforms.extend(M.deserialize(raw, conn.msgtype).transforms)
                tr = M.find_transform(transforms, parent, child)
                if tr is not None:
                    info.extrinsic = f"{topics.tf_static}: {parent} <- {child}"
                else:
                    have = ", ".join(f"{t.header.frame_id} <- {t.child_frame_id}" for t in transforms) or "none"
                    info.extrinsic_missing = (f"{bag_path}: no static transform {parent} <- {child} (camera info frame <- "
                                              f"cloud frame) on {topics.tf_static} (it has: {have}); give --calib FILE")
            info.calib, info.image_size = M.calibration_from_camera_info(cam_info, tr)
        elif calib is not None:
            info.calib = calib
            info.extrinsic = "calibration file"
    except Exception as err:
        reader.close()
        if _is_storage_error(err):  # e.g. a corrupt /tf_static message
            raise _bag_error(bag_path, err) from None
        raise
    wanted = [conns[t] for t in (topics.driving, topics.image, topics.pose) if t is not None]
    slop = int(round(max_image_delay * 1e9))

    def messages():  # (conn, message): a storage or decoding error is one line naming the bag and the message
        count = 0
        topic = None
        try:
            for conn, _, raw in reader.messages(connections=wanted):
                count += 1
                topic = conn.topic
                yield conn, M.deserialize(raw, conn.msgtype)
        except Exception as err:
            if _is_storage_error(err):
                at = f"the message after {count} ({topic}) " if topic is not None else "the messages "
                raise _bag_error(bag_path, err, at) from None
            raise

    def frames():
        sync = FrameSync(slop_ns=slop)
        try:
            for conn, msg in messages():
                st = M.stamp_ns(msg)
                if conn.topic == topics.image:
                    sync.add_image(st, M.msg_to_image(msg))
                elif conn.topic == topics.pose:
                    sync.add_pose(st, M.pose_from_msg(msg, conn.msgtype))
                else:
                    sync.add(st, msg)
                for fr in sync.pop(flush=topics.image is None):
                    yield _sensor_frame(fr, topics, SensorFrame)
            for fr in sync.pop(flush=True):
                yield _sensor_frame(fr, topics, SensorFrame)
        finally:
            close_once()

    return info, frames()


def _sensor_frame(fr, topics: BagTopics, SensorFrame):
    kw = {}
    if topics.detections is not None:
        kw["detections"] = M.cloud_to_detections(fr.payload, source=f"{topics.detections} @ {fr.stamp} ns")
    else:
        kw["points"] = M.cloud_to_points(fr.payload)
    return SensorFrame(stamp=fr.stamp * 1e-9, image=fr.image,
                       image_stamp=None if fr.image_stamp is None else fr.image_stamp * 1e-9, pose=fr.pose, **kw)


def percentiles(values_ms) -> dict:
    a = np.asarray(values_ms, dtype=np.float64)
    if a.size == 0:
        return {"p50": float("nan"), "p95": float("nan"), "max": float("nan"), "mean": float("nan")}
    return {"p50": float(np.percentile(a, 50)), "p95": float(np.percentile(a, 95)), "max": float(a.max()),
            "mean": float(a.mean())}


def _check_replay(bag_path, info: BagFrames, config, detector, embedder) -> None:
    """Refuse, before any work, a replay that needs a calibration or an extrinsic the bag does not give."""
    if info.calib is None and (config.box2d_source != "detection" or embedder is not None or detector is not None):
        what = ("box2d_source=" + repr(config.box2d_source)) if config.box2d_source != "detection" else (
            "the ReID branch" if embedder is not None else "the LiDAR detector")
        raise ValueError(f"{bag_path}: {what} needs the camera calibration: give --camera-info-topic "
                         "(sensor_msgs/CameraInfo) or --calib FILE")
    if detector is not None and info.extrinsic is None:
        raise ValueError(info.extrinsic_missing or f"{bag_path}: the LiDAR detector needs the LiDAR -> camera transform: "
                         "give --calib FILE")


def run_bag(bag_path, topics: BagTopics, config, out, seq_name: str = "0000", detector=None, embedder=None,
            appearance=None, max_image_delay: float = 0.05, tr_velo_to_cam=None, calib=None, frame_rate: float = 10.0,
            frame_period: float | None = 0.1,
            observer=None, log=print, run_info: dict | None = None, classes: tuple[str, ...] | None = None) -> dict:
    """Replay a bag through the pipeline; write the results folder and ``tracks/``. Returns the timing summary.

    The folder is written into a staging folder and swapped in complete (a failed or interrupted replay leaves
    ``out`` as it was); an existing ``out`` that is not a results folder is refused before any work.

    ``classes``: the detection classes tracked (others are dropped), each with its per-class settings
    (:class:`~reidmot.online.pipeline.Pipeline`); ``None``: every detection, one tracker with ``config`` as given."""
    import yaml

    from reidmot.data.atomic import atomic_write_json, atomic_write_text
    from reidmot.data.results import (
        drop_rows_without_box2d,
        filter_by_mean_score,
        rows_from_tracks,
        write_tracking_results,
    )
    from reidmot.log import get_logger
    from reidmot.online.pipeline import STAGES, Pipeline, StampError
    from reidmot.online.run import _is_results_folder, _staging_dir, _swap_in
    from reidmot.ros.markers import MarkerBuilder

    out = Path(out)
    if not _is_results_folder(out):
        raise ValueError(f"--out {out} exists and is not a results folder (no config.yaml): choose a new or empty "
                         "folder")
    info, frames = read_bag_frames(bag_path, topics, max_image_delay, tr_velo_to_cam, calib)
    try:
        _check_replay(bag_path, info, config, detector, embedder)
    except ValueError:
        info.close()
        raise
    pipe = Pipeline(config, calib=info.calib, image_size=info.image_size, detector=detector, embedder=embedder,
                    appearance=appearance, max_image_delay=max_image_delay, frame_period=frame_period or None,
                    classes=None if classes is None else tuple(classes))
    final, stage = out, _staging_dir(out)  # everything is written into a staging folder, swapped in at the end
    if stage.exists():
        shutil.rmtree(stage)
    stage.mkdir(parents=True)
    out = stage
    try:
        atomic_write_text(out / "config.yaml", yaml.safe_dump(
            {"tracker": config.to_dict(), "run": {"bag": str(bag_path), "topics": topics.__dict__, "sequence": seq_name,
                                                   "max_image_delay": max_image_delay, "frame_period": frame_period,
                                                   **(run_info or {})}},
            sort_keys=False))
        markers = MarkerBuilder(frame_rate=frame_rate)
        tracks_bag = BagWriter(out / "tracks", "mcap")
        rows, per_frame = [], {k: [] for k in (*STAGES, "total")}
        index = 0
        t0 = time.perf_counter()
        done = False
        try:
            for frame in frames:
                frame.index = index
                try:
                    res = pipe.step(frame)
                except StampError as err:
                    get_logger(__name__).warning(f"{bag_path}: {topics.driving}: {err}")
                    info.skipped.append(frame.stamp)
                    continue
                index += 1
                rows.extend(rows_from_tracks(res.index, res.tracks))
                for k, v in res.latency.items():
                    per_frame[k].append(v)
                per_frame["total"].append(res.total_ms)
                s = int(round(res.stamp * 1e9))
                tracks_bag.write(TRACK_TOPICS["markers"], M.MARKER_ARRAY, markers.build(res.tracks, s), s)
                tracks_bag.write(TRACK_TOPICS["tracks"], M.POINTCLOUD2,
                                 M.table_to_cloud(M.tracks_to_table(res.tracks), M.TRACK_FIELDS, s), s)
                if observer is not None:
                    observer(res, frame, pipe)
            done = True
        finally:
            if done:
                tracks_bag.close()
            else:
                tracks_bag.abort()
        wall = time.perf_counter() - t0
        rows = filter_by_mean_score(rows, config.post_min_mean_score)
        rows = drop_rows_without_box2d(rows)
        write_tracking_results(out / "data" / f"{seq_name}.txt", rows)
        timing = {"frames": index, "frames_rejected": len(info.skipped), "wall_seconds": wall,
                  "latency_ms": {k: percentiles(v) for k, v in per_frame.items()}, "pipeline": dict(pipe.info),
                  "ms_per_frame": pipe.latency_summary()}
        atomic_write_json(out / "timing.json", timing)
    except BaseException:  # an error or Ctrl-C: the previous results stay as they were, no partial folder
        info.close()
        shutil.rmtree(stage, ignore_errors=True)
        raise
    _swap_in(stage, final)
    out = final
    log(f"replayed {index} frames of {bag_path} ({len(info.skipped)} rejected) in {wall:.1f} s; "
        f"results {out / 'data' / (seq_name + '.txt')}, tracks bag {out / 'tracks'}")
    pi = pipe.info
    if embedder is not None:
        log(f"appearance: {pi['crops_embedded']} crops embedded; frames on geometry alone: {pi['frames_geometry_only']} "
            f"(no image {pi['images_missing']}, image too far in time {pi['images_stale']})")
    total = timing["latency_ms"]["total"]
    log(f"latency per frame: p50 {total['p50']:.1f} ms, p95 {total['p95']:.1f} ms, max {total['max']:.1f} ms")
    return timing
