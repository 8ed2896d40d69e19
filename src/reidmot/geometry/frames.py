"""Coordinate frames of a KITTI-style sensor rig: LiDAR (velodyne), rectified camera, image.

* LiDAR frame: x forward, y left, z up (metres).
* Rectified camera frame (``rect``): x right, y down, z forward (metres); all 3D boxes live here.
* Image: pixel ``(u, v)`` of the left colour camera (``P2``).

``Calibration`` holds the matrices and moves points between these frames. Parsing of calibration
files lives in :mod:`reidmot.data.calibration`.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from reidmot.geometry.boxes import as_boxes, wrap_angle


def _to_h(points: np.ndarray) -> np.ndarray:
    return np.concatenate([points, np.ones((points.shape[0], 1))], axis=1)


def _as_4x4(m: np.ndarray) -> np.ndarray:
    out = np.eye(4)
    m = np.asarray(m, dtype=np.float64)
    out[: m.shape[0], : m.shape[1]] = m
    return out


@dataclass(frozen=True)
class Calibration:
    """Camera/LiDAR calibration of one sequence (or one object-benchmark frame).

    Attributes:
        P2: ``(3, 4)`` projection of the rectified camera frame to left-colour-image pixels.
        R0_rect: ``(3, 3)`` rectifying rotation (reference camera → rectified camera).
        Tr_velo_to_cam: ``(3, 4)`` rigid transform LiDAR → reference camera.
        Tr_imu_to_velo: ``(3, 4)`` rigid transform IMU → LiDAR, when the file has it.
        extra: any other matrices in the file (``P0``, ``P1``, ``P3``…), by key.
    """

    P2: np.ndarray
    R0_rect: np.ndarray = field(default_factory=lambda: np.eye(3))
    Tr_velo_to_cam: np.ndarray = field(default_factory=lambda: np.eye(4)[:3])
    Tr_imu_to_velo: np.ndarray | None = None
    extra: dict = field(default_factory=dict)

    def __post_init__(self):
        for name, shape in (("P2", (3, 4)), ("R0_rect", (3, 3)), ("Tr_velo_to_cam", (3, 4))):
            arr = np.asarray(getattr(self, name), dtype=np.float64)
            if arr.shape != shape:
                raise ValueError(f"Calibration.{name} must have shape {shape}, got {arr.shape}")
            if not np.all(np.isfinite(arr)):
                raise ValueError(f"Calibration.{name} contains non-finite values")
            object.__setattr__(self, name, arr)

    # ------------------------------------------------------------------ matrices
    @property
    def velo_to_rect(self) -> np.ndarray:
        """``(4, 4)`` homogeneous transform LiDAR → rectified camera."""
        return _as_4x4(self.R0_rect) @ _as_4x4(self.Tr_velo_to_cam)

    @property
    def rect_to_velo(self) -> np.ndarray:
        """``(4, 4)`` homogeneous transform rectified camera → LiDAR."""
        return np.linalg.inv(self.velo_to_rect)

    # ------------------------------------------------------------------ points
    def lidar_to_rect(self, points) -> np.ndarray:
        """LiDAR points ``(n, 3+)`` (extra columns ignored) → rectified camera ``(n, 3)``."""
        p = np.asarray(points, dtype=np.float64)[:, :3]
        return (_to_h(p) @ self.velo_to_rect.T)[:, :3]

    def rect_to_lidar(self, points) -> np.ndarray:
        """Rectified camera points ``(n, 3)`` → LiDAR ``(n, 3)``."""
        p = np.asarray(points, dtype=np.float64)[:, :3]
        return (_to_h(p) @ self.rect_to_velo.T)[:, :3]

    def rect_to_image(self, points) -> tuple[np.ndarray, np.ndarray]:
        """Project rectified camera points ``(n, 3)`` → pixels ``(n, 2)`` and depths ``(n,)``.

        Points at or behind the camera (depth ≤ 0) give non-finite pixels; check the depth.
        """
        return project_points(points, self.P2)

    # ------------------------------------------------------------------ boxes
    def boxes_lidar_to_camera(self, boxes_lidar) -> np.ndarray:
        """LiDAR boxes ``[x, y, z, dx, dy, dz, heading]`` (gravity centre, OpenPCDet) → camera boxes.

        Returns ``[x, y, z, ry, l, w, h]`` with ``(x, y, z)`` the bottom centre in the rectified
        camera frame and ``ry = -heading - pi/2`` (exact when the rig's camera y axis is vertical).
        """
        b = np.asarray(boxes_lidar, dtype=np.float64).reshape(-1, 7)
        xyz = self.lidar_to_rect(b[:, :3])
        l, w, h = b[:, 3], b[:, 4], b[:, 5]
        xyz[:, 1] += h / 2.0
        ry = wrap_angle(-b[:, 6] - np.pi / 2.0)
        return np.column_stack([xyz, ry, l, w, h])

    def boxes_camera_to_lidar(self, boxes) -> np.ndarray:
        """Camera boxes ``[x, y, z, ry, l, w, h]`` → LiDAR boxes ``[x, y, z, dx, dy, dz, heading]``."""
        b = as_boxes(boxes)
        centre = b[:, :3].copy()
        centre[:, 1] -= b[:, 6] / 2.0
        xyz = self.rect_to_lidar(centre)
        heading = wrap_angle(-b[:, 3] - np.pi / 2.0)
        return np.column_stack([xyz, b[:, 4], b[:, 5], b[:, 6], heading])


def project_points(points, P) -> tuple[np.ndarray, np.ndarray]:
    """Project camera-frame points ``(n, 3)`` with a ``(3, 4)`` matrix → ``(uv (n, 2), depth (n,))``."""
    p = np.asarray(points, dtype=np.float64).reshape(-1, 3)
    P = np.asarray(P, dtype=np.float64)
    hom = _to_h(p) @ P.T
    depth = hom[:, 2]
    with np.errstate(divide="ignore", invalid="ignore"):
        uv = hom[:, :2] / depth[:, None]
    uv[depth <= 0] = np.nan
    return uv, depth


def pose_to_4x4(pose) -> np.ndarray:
    """A ``(3, 4)`` or ``(4, 4)`` rigid pose as ``(4, 4)``."""
    return _as_4x4(np.asarray(pose, dtype=np.float64).reshape(-1, 4)[:3])


def transform_boxes(boxes, T) -> np.ndarray:
    """Apply a rigid camera-frame transform ``T (4, 4)`` to boxes ``[x, y, z, ry, l, w, h]``.

    The bottom centre is transformed as a point; the yaw changes by the rotation about the y axis
    (``ry' = ry + atan2(R[0, 2], R[0, 0])``: a rotation by θ about the camera's y axis, ``R = R_y(θ)``, turns the
    heading ``(cos ry, 0, −sin ry)`` into ``(cos(ry + θ), 0, −sin(ry + θ))``); sizes are kept.
    """
    b = as_boxes(boxes).copy()
    T = pose_to_4x4(T)
    b[:, :3] = (_to_h(b[:, :3]) @ T.T)[:, :3]
    yaw = np.arctan2(T[0, 2], T[0, 0])
    b[:, 3] = wrap_angle(b[:, 3] + yaw)
    return b
