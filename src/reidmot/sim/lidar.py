"""LiDAR simulation: a spinning multi-beam scanner ray-cast against the same scene as the camera,
with range noise, dropout and reflectance, written as KITTI ``velodyne/*.bin`` (float32 x, y, z, r
in the LiDAR frame)."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from reidmot.sim.cast import NONE, Blocks, CastResult, FrameGeometry, cast, cast_static
from reidmot.sim.raycast import dot3, mm3
from reidmot.sim.rig import LIDAR_IN_CAMERA, VELO_TO_CAM_R, LidarModel


@dataclass
class LidarNoise:
    """Range noise ``sigma = range_sigma + range_sigma_per_m * range`` (metres); dropout probability
    ``dropout + far_dropout * (range / max_range)^2`` (plus ``dark_dropout`` on very dark surfaces);
    reflectance noise (absolute)."""

    range_sigma: float = 0.01
    range_sigma_per_m: float = 0.0006
    dropout: float = 0.04
    far_dropout: float = 0.35
    dark_dropout: float = 0.25
    reflectance_sigma: float = 0.02


class LidarScanner:
    """Casts the LiDAR's rays from its pose in a frame."""

    def __init__(self, lidar: LidarModel, fov_deg: float = 50.0):
        self.lidar = lidar
        self.fov_cols = lidar.column_range(-np.radians(fov_deg), np.radians(fov_deg))
        self._static: dict = {}
        self._dirs: dict = {}

    def frame_axes(self, pose: np.ndarray):
        """LiDAR origin (world) and the world directions of the LiDAR axes (columns) for a camera pose."""
        R, tr = pose[:3, :3], pose[:3, 3]
        origin = R @ LIDAR_IN_CAMERA + tr
        Rl = R @ VELO_TO_CAM_R  # LiDAR axes in world coordinates (columns)
        return origin, Rl

    def cast_frame(self, geom: FrameGeometry, pose: np.ndarray, shade: bool,
                   front_only: bool = False) -> tuple[CastResult, np.ndarray, np.ndarray]:
        """Cast all beams (or, with ``front_only``, just the columns within ±50° of forward, which cover the
        camera's view). Returns ``(result, origin, world_dirs)``."""
        origin, Rl = self.frame_axes(pose)
        c0, c1 = self.fov_cols if front_only else (0, self.lidar.cols)
        dkey = (Rl.tobytes(), c0, c1)
        dirs = self._dirs.get(dkey)
        if dirs is None:
            if len(self._dirs) > 3:
                self._dirs.clear()
            dirs = self._dirs[dkey] = mm3(self.lidar.directions()[:, c0:c1], Rl.T)

        def windows(centres, radii, corners=None):
            return self.lidar.windows((centres - origin) @ Rl, radii, c0, c1,
                                      None if corners is None else (corners - origin) @ Rl)

        key = (pose.tobytes(), shade, front_only, id(geom.occluders))
        static = self._static.get(key)
        if static is None:
            static = cast_static(geom, origin, dirs, windows, shade=shade, max_t=self.lidar.max_range)
            if len(self._static) > 3:
                self._static.clear()
            self._static[key] = static
        blocks = Blocks(
            spheres=lambda c, r: self.lidar.sphere_blocks(mm3(c - origin, Rl), r, c0, c1),
            capsules=lambda a, b, r: self.lidar.capsule_blocks(mm3(a - origin, Rl), mm3(b - origin, Rl), r, c0, c1),
        )

        res = cast(geom, origin, dirs, windows, blocks, shade=shade, max_t=self.lidar.max_range, static=static)
        return res, origin, dirs

    def scan(self, geom: FrameGeometry, pose: np.ndarray, rng: np.random.Generator | None,
             noise: LidarNoise | None = None, return_cast: bool = False):
        """One full scan: ``(points (n, 4) float32 [x, y, z, reflectance] in the LiDAR frame, owner (n,))``
        (and the noise-free :class:`CastResult` with ``return_cast``).

        ``rng=None`` gives the noise-free scan (no dropout, exact ranges).
        """
        noise = noise or LidarNoise()
        res, origin, dirs = self.cast_frame(geom, pose, shade=True)
        hit = (res.owner != NONE) & np.isfinite(res.t)
        t = res.t[hit]
        d = dirs[hit]
        owner = res.owner[hit]
        alb = res.albedo[hit].astype(np.float64)
        nrm = res.normal[hit].astype(np.float64)
        luma = dot3(alb, (0.3, 0.59, 0.11))
        cosi = np.abs((nrm * d).sum(axis=1))
        refl = 0.05 + 0.7 * luma * (0.35 + 0.65 * cosi)
        if rng is not None:
            t = t + rng.normal(0.0, 1.0, size=t.shape) * (noise.range_sigma + noise.range_sigma_per_m * t)
            p_drop = noise.dropout + noise.far_dropout * (t / self.lidar.max_range) ** 2 + noise.dark_dropout * (luma < 0.06)
            keep = rng.uniform(size=t.shape) >= p_drop
            refl = refl + rng.normal(0.0, noise.reflectance_sigma, size=refl.shape)
            t, d, owner, refl = t[keep], d[keep], owner[keep], refl[keep]
        _, Rl = self.frame_axes(pose)
        pts = mm3(t[:, None] * d, Rl)  # world offsets -> LiDAR axes
        out = np.column_stack([pts, np.clip(refl, 0.0, 0.99)]).astype(np.float32)
        return (out, owner, res) if return_cast else (out, owner)


def encode_velodyne(points: np.ndarray) -> bytes:
    """KITTI ``.bin`` bytes of ``(n, 4)`` float32 points."""
    return np.ascontiguousarray(points, dtype="<f4").tobytes()
