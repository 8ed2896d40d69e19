"""The simulated sensor rig: a KITTI-like left colour camera and a 64-beam spinning LiDAR.

Both sensors are described by a grid of unit ray directions plus a way to find, for a bounding
sphere, the block(s) of the grid whose rays can hit it ("windows"), so each primitive is only
tested against the rays that can see it.

Calibration (written to ``calib/<seq>.txt``):

* ``P2 = K [I | t2]`` with KITTI's intrinsics (``fx = fy = 721.5377``, ``cx = 609.5593``,
  ``cy = 172.854`` at 1242x375, scaled with the image size) and ``t2 = (0.06, 0, 0)``: the colour
  camera sits 6 cm left of the reference camera, so its centre is at ``-t2`` in the rectified frame.
* ``R0_rect = I`` (the simulated rig is already rectified).
* ``Tr_velo_to_cam``: the exact axis change LiDAR (x fwd, y left, z up) → camera (x right, y down,
  z fwd), with the LiDAR 8 cm above and 27 cm behind the camera (like KITTI's rig).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from reidmot.geometry.frames import Calibration

KITTI_SIZE = (1242, 375)
KITTI_K = (721.5377, 721.5377, 609.5593, 172.854)
LIDAR_IN_CAMERA = np.array([0.0, -0.08, -0.27])  # LiDAR origin in the rectified camera frame
# the 12 edges of a box given as 8 corners (bottom 0-3, top 4-7, same order)
_BOX_EDGES = np.array([[0, 1], [1, 2], [2, 3], [3, 0], [4, 5], [5, 6], [6, 7], [7, 4], [0, 4], [1, 5], [2, 6], [3, 7]])
VELO_TO_CAM_R = np.array([[0.0, -1.0, 0.0], [0.0, 0.0, -1.0], [1.0, 0.0, 0.0]])


@dataclass
class CameraModel:
    """A pinhole camera: image size, intrinsics and the offset ``t2`` of ``P2 = K [I | t2]``."""

    width: int = KITTI_SIZE[0]
    height: int = KITTI_SIZE[1]
    t2: np.ndarray = field(default_factory=lambda: np.array([0.06, 0.0, 0.0]))

    def __post_init__(self):
        s = self.width / KITTI_SIZE[0]
        sy = self.height / KITTI_SIZE[1]
        fx, fy, cx, cy = KITTI_K
        self.K = np.array([[fx * s, 0, cx * s], [0, fy * s, cy * sy], [0, 0, 1.0]])
        self._dirs = None

    @property
    def P2(self) -> np.ndarray:
        return self.K @ np.hstack([np.eye(3), self.t2[:, None]])

    @property
    def centre(self) -> np.ndarray:
        """The camera centre in the rectified camera frame."""
        return -self.t2

    def directions(self) -> np.ndarray:
        """Unit ray directions ``(H, W, 3)`` through pixel centres ``(u, v) = (col, row)``, camera axes."""
        if self._dirs is None:
            u, v = np.meshgrid(np.arange(self.width, dtype=np.float64), np.arange(self.height, dtype=np.float64))
            fx, fy, cx, cy = self.K[0, 0], self.K[1, 1], self.K[0, 2], self.K[1, 2]
            d = np.stack([(u - cx) / fx, (v - cy) / fy, np.ones_like(u)], axis=2)
            self._dirs = d / np.linalg.norm(d, axis=2, keepdims=True)
        return self._dirs

    def windows(self, centres_cam: np.ndarray, radii: np.ndarray, corners_cam: np.ndarray | None = None
                ) -> list[list[tuple[int, int, int, int]]]:
        """Pixel blocks ``(r0, r1, c0, c1)`` (end-exclusive) that bounding spheres can cover.

        ``centres_cam`` are rectified-camera coordinates; an empty list means off-screen. With
        ``corners_cam (n, 8, 3)`` (box corners), boxes wholly in front of the camera get the tight
        bounding rectangle of their projected corners.
        """
        c = centres_cam - self.centre[None, :]
        fx, fy, cx, cy = self.K[0, 0], self.K[1, 1], self.K[0, 2], self.K[1, 2]
        out = []
        for i, ((x, y, z), r) in enumerate(zip(c, radii, strict=True)):
            if z + r <= 0.05:
                out.append([])
                continue
            if corners_cam is not None:
                cc = corners_cam[i] - self.centre[None, :]
                front = cc[:, 2] > 0.05
                if not front.any():
                    out.append([])
                    continue
                pts = [cc[front]]
                if not front.all():  # add where the box edges cross the near plane
                    a, b = cc[_BOX_EDGES[:, 0]], cc[_BOX_EDGES[:, 1]]
                    cross = front[_BOX_EDGES[:, 0]] != front[_BOX_EDGES[:, 1]]
                    tt = (0.05 - a[cross, 2]) / (b[cross, 2] - a[cross, 2])
                    pts.append(a[cross] + tt[:, None] * (b[cross] - a[cross]))
                pts = np.concatenate(pts)
                us = pts[:, 0] / pts[:, 2]
                vs = pts[:, 1] / pts[:, 2]
                c0, c1 = int(np.floor(cx + fx * us.min())) - 1, int(np.ceil(cx + fx * us.max())) + 2
                r0, r1 = int(np.floor(cy + fy * vs.min())) - 1, int(np.ceil(cy + fy * vs.max())) + 2
                c0, c1 = max(c0, 0), min(c1, self.width)
                r0, r1 = max(r0, 0), min(r1, self.height)
                out.append([(r0, r1, c0, c1)] if (c1 > c0 and r1 > r0) else [])
                continue
            if z - r <= 0.05:
                out.append([(0, self.height, 0, self.width)])
                continue
            us = ((x - r) / (z - r), (x - r) / (z + r), (x + r) / (z - r), (x + r) / (z + r))
            vs = ((y - r) / (z - r), (y - r) / (z + r), (y + r) / (z - r), (y + r) / (z + r))
            c0 = int(np.floor(cx + fx * min(us))) - 1
            c1 = int(np.ceil(cx + fx * max(us))) + 2
            r0 = int(np.floor(cy + fy * min(vs))) - 1
            r1 = int(np.ceil(cy + fy * max(vs))) + 2
            c0, c1 = max(c0, 0), min(c1, self.width)
            r0, r1 = max(r0, 0), min(r1, self.height)
            out.append([(r0, r1, c0, c1)] if (c1 > c0 and r1 > r0) else [])
        return out


    def sphere_blocks(self, centres_cam: np.ndarray, radii: np.ndarray):
        """Vectorized :meth:`windows` for spheres: ``(index, r0, r1, c0, c1)`` arrays, one block per
        visible sphere (``index`` says which sphere)."""
        c = np.asarray(centres_cam, dtype=np.float64).reshape(-1, 3) - self.centre[None, :]
        r = np.asarray(radii, dtype=np.float64)
        fx, fy, cx, cy = self.K[0, 0], self.K[1, 1], self.K[0, 2], self.K[1, 2]
        x, y, z = c[:, 0], c[:, 1], c[:, 2]
        # the part of the sphere in front of the near plane has x/z, y/z between these corner values
        zn = np.maximum(z - r, 0.05)
        zf = np.maximum(z + r, 0.05)
        us = np.stack([(x - r) / zn, (x - r) / zf, (x + r) / zn, (x + r) / zf])
        vs = np.stack([(y - r) / zn, (y - r) / zf, (y + r) / zn, (y + r) / zf])
        c0 = np.clip(np.floor(cx + fx * us.min(0)) - 1, 0, self.width).astype(np.int64)
        c1 = np.clip(np.ceil(cx + fx * us.max(0)) + 2, 0, self.width).astype(np.int64)
        r0 = np.clip(np.floor(cy + fy * vs.min(0)) - 1, 0, self.height).astype(np.int64)
        r1 = np.clip(np.ceil(cy + fy * vs.max(0)) + 2, 0, self.height).astype(np.int64)
        ok = (z + r > 0.05) & (c1 > c0) & (r1 > r0)
        idx = np.flatnonzero(ok)
        return idx, r0[idx], r1[idx], c0[idx], c1[idx]


    def capsule_blocks(self, a_cam: np.ndarray, b_cam: np.ndarray, radii: np.ndarray):
        """Blocks of capsules (segments ``a``–``b`` with radii): the union of the end spheres' blocks
        (exact: a capsule is the convex hull of its end spheres, and projection keeps hulls)."""
        n = len(radii)
        ia, ra0, ra1, ca0, ca1 = self.sphere_blocks(a_cam, radii)
        ib, rb0, rb1, cb0, cb1 = self.sphere_blocks(b_cam, radii)
        big = np.iinfo(np.int64).max
        r0 = np.full(n, big)
        r1 = np.full(n, -1)
        c0 = np.full(n, big)
        c1 = np.full(n, -1)
        for idx, q0, q1, p0, p1 in ((ia, ra0, ra1, ca0, ca1), (ib, rb0, rb1, cb0, cb1)):
            r0[idx] = np.minimum(r0[idx], q0)
            r1[idx] = np.maximum(r1[idx], q1)
            c0[idx] = np.minimum(c0[idx], p0)
            c1[idx] = np.maximum(c1[idx], p1)
        idx = np.flatnonzero(r1 >= 0)
        return idx, r0[idx], r1[idx], c0[idx], c1[idx]


@dataclass
class LidarModel:
    """A spinning multi-beam LiDAR: ``beams`` evenly spaced elevations from ``fov_up`` to ``fov_down``
    (degrees) and one column per ``azimuth_res`` degrees over 360°."""

    beams: int = 64
    fov_up: float = 2.0
    fov_down: float = -24.8
    azimuth_res: float = 0.18
    max_range: float = 100.0

    def __post_init__(self):
        self.cols = int(round(360.0 / self.azimuth_res))
        self.d_az = 2 * np.pi / self.cols
        self.el_max = np.radians(self.fov_up)
        self.d_el = np.radians(self.fov_up - self.fov_down) / (self.beams - 1)
        self._dirs = None

    @property
    def elevations(self) -> np.ndarray:
        return self.el_max - np.arange(self.beams) * self.d_el

    @property
    def azimuths(self) -> np.ndarray:
        """Column azimuths (radians, LiDAR frame, 0 = forward, positive to the left), from -pi."""
        return -np.pi + (np.arange(self.cols) + 0.5) * self.d_az

    def directions(self) -> np.ndarray:
        """Unit directions ``(beams, cols, 3)`` in the LiDAR frame."""
        if self._dirs is None:
            el, az = np.meshgrid(self.elevations, self.azimuths, indexing="ij")
            self._dirs = np.stack([np.cos(el) * np.cos(az), np.cos(el) * np.sin(az), np.sin(el)], axis=2)
        return self._dirs

    def column_range(self, az_lo: float, az_hi: float) -> tuple[int, int]:
        """Columns whose azimuth lies in ``[az_lo, az_hi]`` (no wrap)."""
        c0 = int(np.floor((az_lo + np.pi) / self.d_az))
        c1 = int(np.ceil((az_hi + np.pi) / self.d_az)) + 1
        return max(c0, 0), min(c1, self.cols)

    def windows(self, centres_lidar: np.ndarray, radii: np.ndarray, col_lo: int = 0, col_hi: int | None = None,
                corners_lidar: np.ndarray | None = None):
        """Blocks ``(r0, r1, c0, c1)`` of the beam x column grid a bounding sphere can cover (split at ±pi),
        restricted to columns ``[col_lo, col_hi)`` and expressed relative to ``col_lo``. With box
        corners ``(n, 8, 3)`` the azimuth span is the (tight) span of the corners."""
        col_hi = self.cols if col_hi is None else col_hi
        out = []
        for i, ((x, y, z), r) in enumerate(zip(centres_lidar, radii, strict=True)):
            dist = float(np.sqrt(x * x + y * y + z * z))
            if dist <= r + 0.05:
                blocks = [(0, self.beams, 0, self.cols)]
            else:
                a = float(np.arcsin(min(1.0, r / dist)))
                az = float(np.arctan2(y, x))
                el = float(np.arctan2(z, np.hypot(x, y)))
                r0 = int(np.floor((self.el_max - (el + a)) / self.d_el)) - 1
                r1 = int(np.ceil((self.el_max - (el - a)) / self.d_el)) + 2
                r0, r1 = max(r0, 0), min(r1, self.beams)
                if r1 <= r0:
                    out.append([])
                    continue
                lo, hi = az - a - self.d_az, az + a + self.d_az
                if corners_lidar is not None:
                    cc = corners_lidar[i]
                    daz = (np.arctan2(cc[:, 1], cc[:, 0]) - az + np.pi) % (2 * np.pi) - np.pi
                    inside = np.min(np.hypot(cc[:, 0], cc[:, 1])) < 1e-3
                    if not inside and daz.max() - daz.min() < np.pi * 0.9:
                        lo, hi = az + daz.min() - self.d_az, az + daz.max() + self.d_az
                spans = []
                if lo < -np.pi:
                    spans += [(lo + 2 * np.pi, np.pi), (-np.pi, hi)]
                elif hi > np.pi:
                    spans += [(lo, np.pi), (-np.pi, hi - 2 * np.pi)]
                else:
                    spans.append((lo, hi))
                blocks = []
                for s0, s1 in spans:
                    c0, c1 = self.column_range(s0, s1)
                    blocks.append((r0, r1, c0, c1))
            res = []
            for r0, r1, c0, c1 in blocks:
                c0, c1 = max(c0, col_lo), min(c1, col_hi)
                if c1 > c0:
                    res.append((r0, r1, c0 - col_lo, c1 - col_lo))
            out.append(res)
        return out

    def sphere_blocks(self, centres_lidar, radii, col_lo=0, col_hi=None):
        """Vectorized :meth:`LidarModel.windows` for spheres: ``(index, r0, r1, c0, c1)`` arrays (a sphere
        straddling the ±pi seam gives two blocks); columns relative to ``col_lo``."""
        col_hi = self.cols if col_hi is None else col_hi
        c = np.asarray(centres_lidar, dtype=np.float64).reshape(-1, 3)
        r = np.asarray(radii, dtype=np.float64)
        x, y, z = c[:, 0], c[:, 1], c[:, 2]
        dist = np.sqrt(x * x + y * y + z * z)
        close = dist <= r + 0.05
        a = np.arcsin(np.clip(r / np.maximum(dist, 1e-9), 0.0, 1.0))
        az = np.arctan2(y, x)
        el = np.arctan2(z, np.hypot(x, y))
        r0 = np.clip(np.floor((self.el_max - (el + a)) / self.d_el).astype(np.int64) - 1, 0, self.beams)
        r1 = np.clip(np.ceil((self.el_max - (el - a)) / self.d_el).astype(np.int64) + 2, 0, self.beams)
        lo = az - a - self.d_az
        hi = az + a + self.d_az
        r0 = np.where(close, 0, r0)
        r1 = np.where(close, self.beams, r1)
        lo = np.where(close, -np.pi, lo)
        hi = np.where(close, np.pi, hi)
        spans = [  # (index mask, lo, hi): the main span and the part wrapped around the seam
            (np.ones(len(r), bool), np.maximum(lo, -np.pi), np.minimum(hi, np.pi)),
            (lo < -np.pi, lo + 2 * np.pi, np.full(len(r), np.pi)),
            (hi > np.pi, np.full(len(r), -np.pi), hi - 2 * np.pi),
        ]
        out = []
        for m, s0, s1 in spans:
            c0 = np.floor((s0 + np.pi) / self.d_az).astype(np.int64)
            c1 = np.ceil((s1 + np.pi) / self.d_az).astype(np.int64) + 1
            c0 = np.maximum(np.clip(c0, 0, self.cols), col_lo)
            c1 = np.minimum(np.clip(c1, 0, self.cols), col_hi)
            ok = m & (c1 > c0) & (r1 > r0)
            idx = np.flatnonzero(ok)
            out.append((idx, r0[idx], r1[idx], c0[idx] - col_lo, c1[idx] - col_lo))
        return tuple(np.concatenate([o[k] for o in out]) for k in range(5))

    def capsule_blocks(self, a_l, b_l, radii, col_lo=0, col_hi=None):
        """Blocks of capsules for the LiDAR: beams from the enclosing sphere (elevation can bulge between
        the ends), columns from the union of the end spheres' azimuth spans (azimuth is monotonic along a
        segment). Capsules whose ends straddle the ±pi seam use the enclosing sphere."""
        a_l = np.asarray(a_l, dtype=np.float64).reshape(-1, 3)
        b_l = np.asarray(b_l, dtype=np.float64).reshape(-1, 3)
        radii = np.asarray(radii, dtype=np.float64)
        centre = (a_l + b_l) / 2
        rad = np.linalg.norm(b_l - a_l, axis=1) / 2 + radii
        idx, r0, r1, c0, c1 = self.sphere_blocks(centre, rad, col_lo, col_hi)
        ia, _, _, ca0, ca1 = self.sphere_blocks(a_l, radii, col_lo, col_hi)
        ib, _, _, cb0, cb1 = self.sphere_blocks(b_l, radii, col_lo, col_hi)
        n = len(radii)
        cnt = np.bincount(idx, minlength=n)
        ca = np.bincount(ia, minlength=n)
        cb = np.bincount(ib, minlength=n)
        simple = (cnt == 1) & (ca == 1) & (cb == 1)
        lo = np.zeros(n, dtype=np.int64)
        hi = np.zeros(n, dtype=np.int64)
        lo[ia], hi[ia] = ca0, ca1
        lo2 = np.zeros(n, dtype=np.int64)
        hi2 = np.zeros(n, dtype=np.int64)
        lo2[ib], hi2[ib] = cb0, cb1
        # a capsule's end sphere may be cut away by the column range: keep the enclosing block then
        span_ok = simple & (np.maximum(hi, hi2) - np.minimum(lo, lo2) < (self.cols // 2))
        sel = span_ok[idx]
        c0 = np.where(sel, np.minimum(lo, lo2)[idx], c0)
        c1 = np.where(sel, np.maximum(hi, hi2)[idx], c1)
        return idx, r0, r1, c0, c1


def make_calibration(camera: CameraModel) -> Calibration:
    """The rig's calibration (see the module docstring)."""
    t = -VELO_TO_CAM_R @ np.zeros(3) + LIDAR_IN_CAMERA  # LiDAR origin maps to LIDAR_IN_CAMERA
    Tr = np.hstack([VELO_TO_CAM_R, t[:, None]])
    return Calibration(P2=camera.P2, R0_rect=np.eye(3), Tr_velo_to_cam=Tr,
                       extra={"P0": camera.K @ np.hstack([np.eye(3), np.zeros((3, 1))]),
                              "P1": camera.K @ np.hstack([np.eye(3), np.array([[-0.54], [0], [0]])]),
                              "P3": camera.K @ np.hstack([np.eye(3), np.array([[-0.48], [0], [0]])])})
