"""The NumPy parts of a PointPillars scan shared by every runtime (no torch): OpenPCDet's FOV point filter, the
crop to the pillar grid, LiDAR boxes → camera-frame :class:`Detections3D`, and the per-stage timer."""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from reidmot.data.detections import Detections3D
from reidmot.data.kitti import Sequence
from reidmot.detection.config import PointPillarsConfig
from reidmot.geometry.boxes import wrap_angle
from reidmot.geometry.frames import Calibration
from reidmot.geometry.projection import project_boxes_to_image


@dataclass
class StageTimes:
    """Accumulated wall-clock seconds per stage (pillarisation, network, post-processing)."""

    pillarize: float = 0.0
    network: float = 0.0
    postprocess: float = 0.0
    scans: int = 0
    per_scan: list = field(default_factory=list)

    def add(self, p: float, n: float, q: float) -> None:
        self.pillarize += p
        self.network += n
        self.postprocess += q
        self.scans += 1
        self.per_scan.append((p, n, q))

    def ms_per_scan(self) -> dict[str, float]:
        k = max(self.scans, 1)
        return {
            "pillarize_ms": 1000 * self.pillarize / k,
            "network_ms": 1000 * self.network / k,
            "postprocess_ms": 1000 * self.postprocess / k,
            "total_ms": 1000 * (self.pillarize + self.network + self.postprocess) / k,
        }


def fov_mask(points: np.ndarray, calib: Calibration, image_size: tuple[int, int]) -> np.ndarray:
    """Points (LiDAR frame) in the ``(width, height)`` image by OpenPCDet's rule (``get_fov_flag``).

    OpenPCDet's KITTI pipeline (``calibration_kitti.py`` ``lidar_to_rect`` and ``rect_to_img``, used by
    ``kitti_dataset.py`` ``get_fov_flag``) works in float32 and, for ``q = P2 · [x, y, z, 1]`` of a rectified
    point, takes the pixel as ``q[:2] / z`` (the **rectified z**) and the depth as ``q[2] - P2[2, 3]``
    (``= z`` for KITTI's P2), and keeps ``0 ≤ u < w``, ``0 ≤ v < h``, ``depth ≥ 0``. The exact pinhole
    projection (:meth:`Calibration.rect_to_image`, used everywhere else) divides by the projective depth
    ``q[2] = z + P2[2, 3]``: KITTI's colour camera sits ``P2[2, 3]`` (2.7–5 mm) along the optical axis from
    the rectified reference camera, so the two pixels differ by a factor ``(z + t) / z`` and points near
    the image border (11–26 per scan on the real scans) fall on different sides of it. The network was
    trained on OpenPCDet's filter, so the detector uses it; everything that projects boxes or points for
    their own sake uses the exact projection.
    """
    f32 = np.float32
    pts = np.asarray(points, dtype=f32)[:, :3]
    hom = np.hstack((pts, np.ones((pts.shape[0], 1), dtype=f32)))
    rect = np.dot(hom, np.dot(calib.Tr_velo_to_cam.astype(f32).T, calib.R0_rect.astype(f32).T))
    p2 = calib.P2.astype(f32)
    rect_hom = np.hstack((rect, np.ones((rect.shape[0], 1), dtype=f32)))
    q = np.dot(rect_hom, p2.T)
    w, h = image_size
    with np.errstate(invalid="ignore", divide="ignore"):
        uv = (q[:, 0:2].T / rect_hom[:, 2]).T
        depth = q[:, 2] - p2.T[3, 2]
        return (uv[:, 0] >= 0) & (uv[:, 0] < w) & (uv[:, 1] >= 0) & (uv[:, 1] < h) & (depth >= 0)


def near_grid_mask(points: np.ndarray, cfg: PointPillarsConfig) -> np.ndarray:
    """Points (LiDAR frame) within one pillar of the x–y range of ``cfg``: a superset of the points that
    :func:`~reidmot.detection.pillars.pillarize` keeps, so cropping to it first changes no pillar (both tests
    keep the scan order) and spares the FOV test the rest of a 360° scan."""
    x0, y0, _, x1, y1, _ = cfg.point_cloud_range
    mx, my = cfg.voxel_size[0], cfg.voxel_size[1]
    x, y = points[:, 0], points[:, 1]
    return (x >= x0 - mx) & (x <= x1 + mx) & (y >= y0 - my) & (y <= y1 + my)


def lidar_boxes_to_detections(
    boxes_lidar: np.ndarray,
    scores: np.ndarray,
    labels: np.ndarray,
    class_names: tuple[str, ...],
    calib: Calibration,
    image_size: tuple[int, int] | None,
    classes: tuple[str, ...] | None = None,
    source: str = "",
) -> Detections3D:
    """LiDAR boxes → camera-frame detections restricted to the camera FOV (see the module docstring)."""
    if len(boxes_lidar) == 0:
        return Detections3D.empty()
    cam = calib.boxes_lidar_to_camera(boxes_lidar)
    centre = cam[:, :3].copy()
    centre[:, 1] -= cam[:, 6] / 2
    boxes2d, valid = project_boxes_to_image(cam, calib.P2, image_size=image_size)
    in_front = centre[:, 2] > 0
    if image_size is not None:
        uv, depth = calib.rect_to_image(centre)
        w, h = image_size
        with np.errstate(invalid="ignore"):
            in_front &= (depth > 0) & (uv[:, 0] >= 0) & (uv[:, 0] < w) & (uv[:, 1] >= 0) & (uv[:, 1] < h)
    names = np.array([class_names[int(i)] for i in labels], dtype=object)
    keep = valid & in_front
    if classes is not None:
        keep &= np.isin(names, list(classes))
    cam = cam[keep]
    alphas = wrap_angle(cam[:, 3] - np.arctan2(cam[:, 0], cam[:, 2]))
    return Detections3D(
        boxes=cam,
        scores=scores[keep],
        labels=names[keep],
        boxes2d=boxes2d[keep],
        alphas=alphas,
        source=source,
    )


def image_size_of(seq: Sequence, frame: int) -> tuple[int, int] | None:
    """``(width, height)`` of the frame's left colour image, ``None`` when the sequence has none."""
    p = seq.image_path(frame)
    if not p.is_file():
        return None
    from PIL import Image

    with Image.open(p) as im:
        return im.size


def detect_sequence(detector, seq: Sequence, frames=None, progress: bool = True):
    """``detector.detect_scan`` on every frame (or ``frames``) of a KITTI tracking sequence's velodyne scans →
    :class:`SequenceDetections`. Frames without a scan raise ``FileNotFoundError``; the frames share one image size,
    read from the first image found, else ``detector.default_image_size``."""
    from tqdm import tqdm

    from reidmot.data.detections import SequenceDetections
    from reidmot.data.kitti import read_velodyne

    calib = seq.calibration()
    frame_list = list(range(seq.num_frames())) if frames is None else [int(f) for f in frames]
    out: dict[int, Detections3D] = {}
    size = None
    for f in tqdm(frame_list, desc=f"PointPillars {seq.name}", disable=None if progress else True, unit="scan"):
        points = read_velodyne(seq.velodyne_path(f))
        if size is None:
            size = image_size_of(seq, f)
        out[f] = detector.detect_scan(points, calib, size or detector.default_image_size,
                                      source=f"{seq.name} frame {f}")
    return SequenceDetections(out, path=str(seq.root / "velodyne" / seq.name))
