"""rerun recordings (``--rerun FILE.rrd``; the ``viz`` extra, rerun-sdk).

Entities, all on the ``frame`` timeline (and ``stamp`` in seconds), 3D in the KITTI rectified camera frame
(x right, y down, z forward):

* ``world/lidar``        Points3D, the LiDAR scan mapped into the camera frame;
* ``world/detections``   Boxes3D, this frame's 3D detections (grey);
* ``world/tracks``       Boxes3D, the reported tracks, labelled and coloured (class id) by track ID;
* ``camera/image``       Image, with ``camera/image/tracks`` (Boxes2D: the tracks projected through ``P2``);
* ``bev/trails``         LineStrips2D, each track's bird's-eye-view path ``(x, z)`` so far; ``bev/tracks`` Points2D.

Open with ``rerun FILE.rrd``. The recording is written to a temporary file and moved to ``FILE.rrd`` by
:meth:`RerunLogger.close` (atomically; :meth:`RerunLogger.abort` drops it), so a ``FILE.rrd`` inside a results
folder survives the folder being staged and swapped in, and a failed run leaves no partial recording.
"""

from __future__ import annotations

import os
import shutil
import tempfile
from pathlib import Path

import numpy as np
import rerun as rr

from reidmot.geometry.projection import project_boxes_to_image


def _image_or_none(path):
    from reidmot.data.kitti_reid import read_image_rgb

    return read_image_rgb(path) if Path(path).is_file() else None


def _box_parts(boxes: np.ndarray):
    b = np.asarray(boxes, dtype=np.float64).reshape(-1, 7)
    centres = np.column_stack([b[:, 0], b[:, 1] - b[:, 6] / 2, b[:, 2]])
    half = np.column_stack([b[:, 4], b[:, 6], b[:, 5]]) / 2
    quats = np.column_stack([np.zeros(len(b)), np.sin(b[:, 3] / 2), np.zeros(len(b)), np.cos(b[:, 3] / 2)])
    return centres, half, quats


class RerunLogger:
    """Logs pipeline frames to an ``.rrd`` file; :meth:`observe` takes ``(FrameResult, SensorFrame, Pipeline)``."""

    def __init__(self, path, app_id: str = "reidmot", calib=None):
        self.path = Path(path)
        self._tmpdir = Path(tempfile.mkdtemp(prefix="reidmot-rerun-"))
        self.rec = rr.RecordingStream(app_id)
        self.rec.save(str(self._tmpdir / self.path.name))
        self.calib = calib
        self.trails: dict[int, list] = {}

    def observe(self, res, frame=None, pipe=None) -> None:
        calib = self.calib if self.calib is not None else getattr(pipe, "calib", None)
        points = None if frame is None else frame.points
        image = None if frame is None else frame.image
        self.log_frame(res.index, res.stamp, res.tracks, res.detections, points=points, image=image, calib=calib)

    def log_frame(self, index: int, stamp: float, tracks, detections=None, points=None, image=None, calib=None,
                  entity: str = "world/tracks") -> None:
        rec = self.rec
        rec.set_time("frame", sequence=int(index))
        rec.set_time("stamp", duration=float(stamp))
        if points is not None and len(points):
            xyz = calib.lidar_to_rect(points) if calib is not None else np.asarray(points)[:, :3]
            rec.log("world/lidar", rr.Points3D(xyz, radii=0.02))
        if detections is not None:
            c, h, q = _box_parts(detections.boxes)
            rec.log("world/detections", rr.Boxes3D(centers=c, half_sizes=h, quaternions=q, colors=[(160, 160, 160)]))
        ids = np.array([int(t.track_id) for t in tracks], dtype=np.int64)
        boxes = np.array([t.box for t in tracks], dtype=np.float64).reshape(-1, 7)
        c, h, q = _box_parts(boxes)
        labels = [str(i) for i in ids]
        rec.log(entity, rr.Boxes3D(centers=c, half_sizes=h, quaternions=q, labels=labels, class_ids=ids))
        if image is not None:
            rec.log("camera/image", rr.Image(image))
            if calib is not None:
                b2, valid = project_boxes_to_image(boxes, calib.P2, (image.shape[1], image.shape[0]))
                rec.log("camera/image/tracks", rr.Boxes2D(array=b2[valid], array_format=rr.Box2DFormat.XYXY,
                                                          labels=[lb for lb, v in zip(labels, valid, strict=True) if v],
                                                          class_ids=ids[valid]))
        for i, b in zip(ids, boxes, strict=True):
            self.trails.setdefault(int(i), []).append((b[0], b[2]))
        live = [int(i) for i in ids]
        rec.log("bev/trails", rr.LineStrips2D([np.array(self.trails[i]) for i in live], labels=labels,
                                              class_ids=ids))
        rec.log("bev/tracks", rr.Points2D(boxes[:, [0, 2]], labels=labels, class_ids=ids, radii=0.2))

    def kitti_observer(self, seq):
        """An observer for :func:`reidmot.online.run.track_sequence` that adds the sequence's image and scan."""
        calib = seq.calibration()
        self.trails = {}

        def observe(res) -> None:
            f = res.index
            pts = seq.read_velodyne(f) if seq.velodyne_path(f).is_file() else None
            self.log_frame(f, res.stamp, res.tracks, res.detections, points=pts, image=_image_or_none(seq.image_path(f)),
                           calib=calib)

        return observe

    def close(self) -> Path:
        """Finish the recording and move it to ``path`` (atomically); returns ``path``."""
        self.rec.flush()
        self.rec.disconnect()
        self.path.parent.mkdir(parents=True, exist_ok=True)
        partial = self.path.with_name(f".{self.path.name}.partial")
        shutil.move(str(self._tmpdir / self.path.name), partial)  # a copy when the temp folder is on another disk
        os.replace(partial, self.path)
        shutil.rmtree(self._tmpdir, ignore_errors=True)
        return self.path

    def abort(self) -> None:
        """Drop the recording (a failed run): nothing is written at ``path``."""
        try:
            self.rec.disconnect()
        finally:
            shutil.rmtree(self._tmpdir, ignore_errors=True)


def log_kitti_sequence(root, seq_name: str, path, num_frames: int | None = None) -> Path:
    """A KITTI-layout sequence (e.g. fresh from the simulator): scans, images and the ground-truth boxes with
    their track IDs (as ``world/ground_truth``) and BEV trails."""
    from types import SimpleNamespace

    from reidmot.data.kitti import KittiTracking

    seq = KittiTracking(root).sequence(seq_name)
    calib = seq.calibration()
    labels = seq.labels() if seq.has_labels() else None
    n = num_frames or seq.num_frames()
    log = RerunLogger(path, app_id=f"reidmot sim {seq_name}", calib=calib)
    for f in range(n):
        tracks = []
        if labels is not None:
            rows = labels.in_frame(f)
            for tid, box in zip(rows.track_id, rows.boxes, strict=True):
                if tid >= 0:
                    tracks.append(SimpleNamespace(track_id=int(tid), box=box))
        pts = seq.read_velodyne(f) if seq.velodyne_path(f).is_file() else None
        log.log_frame(f, f * 0.1, tracks, points=pts, image=_image_or_none(seq.image_path(f)), calib=calib,
                      entity="world/ground_truth")
    return log.close()


def read_entities(path) -> dict[str, dict]:
    """``{entity path: {"rows": n, "columns": [...], "frames": sorted frame numbers}}`` of a recording (reads it
    back with rerun's chunk reader), for tests and checks."""
    from rerun.chunk import RrdReader

    out: dict[str, dict] = {}
    for chunk in RrdReader(str(path)).stream():
        batch = chunk.to_record_batch()
        e = out.setdefault(chunk.entity_path, {"rows": 0, "columns": set(), "frames": set(), "batches": []})
        e["rows"] += chunk.num_rows
        e["columns"] |= set(batch.schema.names)
        if "frame" in batch.schema.names:
            e["frames"] |= set(batch.column("frame").to_pylist())
        e["batches"].append(batch)
    return out
