"""Camera rendering: z-buffered ray casting of the scene, Lambert shading with per-frame lighting,
soft contact shadows, distance haze, vignetting, a slight optical blur and sensor noise."""

from __future__ import annotations

import io
from dataclasses import dataclass

import numpy as np

from reidmot.sim import raycast as rc
from reidmot.sim.cast import GROUND, NONE, Blocks, CastResult, FrameGeometry, cast, cast_static
from reidmot.sim.raycast import dot3, mm3
from reidmot.sim.rig import CameraModel


@dataclass
class Lighting:
    """Per-sequence light: sun direction (world, pointing *from* the sun), and per-frame intensity."""

    sun: np.ndarray  # (3,) unit vector, y down
    intensity: np.ndarray  # (F,) multiplier around 1
    ambient: float = 0.42
    diffuse: float = 0.75


def make_lighting(num_frames: int, rng: np.random.Generator) -> Lighting:
    """A sun high in the sky with drifting clouds: intensity varies smoothly, sometimes quickly."""
    az = rng.uniform(-np.pi, np.pi)
    el = rng.uniform(0.5, 1.1)
    sun = np.array([np.cos(el) * np.cos(az), np.sin(el), np.cos(el) * np.sin(az)])  # y down: sun above -> +y
    f = np.arange(num_frames)
    knots = rng.uniform(0.0, 1.0, size=num_frames // 40 + 3)
    xs = f / 40.0
    i0 = np.floor(xs).astype(int)
    fr = xs - i0
    fr = fr * fr * (3 - 2 * fr)
    clouds = knots[i0] * (1 - fr) + knots[i0 + 1] * fr
    slow = 0.08 * np.sin(2 * np.pi * f / 311.0 + rng.uniform(0, 2 * np.pi))
    return Lighting(sun=sun / np.linalg.norm(sun), intensity=1.0 + slow - 0.28 * clouds + 0.1)


class CameraRenderer:
    """Casts camera rays for a frame and turns the hits into an 8-bit RGB image."""

    def __init__(self, camera: CameraModel, ground_y: float, noise: float = 0.012):
        self.camera = camera
        self.ground_y = ground_y
        self.noise = noise
        self._static: dict = {}
        self._dirs_key = None
        self._dirs = None
        self._vig = None

    def _rays(self, pose: np.ndarray):
        R, tr = pose[:3, :3], pose[:3, 3]
        origin = R @ self.camera.centre + tr
        key = R.tobytes()
        if self._dirs_key != key:
            dirs = self.camera.directions()
            self._dirs = dirs if np.array_equal(R, np.eye(3)) else mm3(dirs, R.T)
            self._dirs_key = key
        return origin, self._dirs

    def _vignette(self, H: int, W: int) -> np.ndarray:
        if self._vig is None or self._vig.shape != (H, W):
            self._vig = _vignette_map(H, W)
        return self._vig

    def cast_frame(self, geom: FrameGeometry, pose: np.ndarray, shade: bool) -> CastResult:
        """Cast every pixel's ray (``pose``: camera-to-world of this frame)."""
        R, tr = pose[:3, :3], pose[:3, 3]
        origin, dirs = self._rays(pose)

        def windows(centres, radii, corners=None):
            return self.camera.windows((centres - tr) @ R, radii, None if corners is None else (corners - tr) @ R)

        key = (pose.tobytes(), shade, id(geom.occluders))
        static = self._static.get(key)
        if static is None:
            static = cast_static(geom, origin, dirs, windows, shade=shade)
            if len(self._static) > 3:  # a moving robot: keep only recent poses
                self._static.clear()
            self._static[key] = static  # a static robot: every frame reuses it
        blocks = Blocks(
            spheres=lambda c, r: self.camera.sphere_blocks(rc.mm3(c - tr, R), r),
            capsules=lambda a, b, r: self.camera.capsule_blocks(rc.mm3(a - tr, R), rc.mm3(b - tr, R), r),
        )
        return cast(geom, origin, dirs, windows, blocks, shade=shade, static=static)

    def shade(self, res: CastResult, geom: FrameGeometry, pose: np.ndarray, light: Lighting, frame: int,
              rng: np.random.Generator) -> np.ndarray:
        """An ``(H, W, 3)`` uint8 image from a shaded cast."""
        H, W = res.t.shape
        I = float(light.intensity[frame])
        ndotl = np.clip(-dot3(res.normal, light.sun.astype(np.float32)), 0.0, 1.0)
        direct = np.ones((H, W), dtype=np.float32)
        # soft contact shadows on the ground around each person's feet
        if geom.persons:
            R, tr = pose[:3, :3], pose[:3, 3]
            origin, dirs = self._rays(pose)
            feet = np.column_stack([geom.person_ground[:, 0], np.full(len(geom.person_ground), self.ground_y),
                                    geom.person_ground[:, 1]])
            wins = self.camera.windows((feet - tr) @ R, np.full(len(feet), 0.9))
            shift = -light.sun[[0, 2]] / max(abs(light.sun[1]), 0.3) * 0.35
            for (fx, _fy, fz), blocks in zip(feet, wins, strict=True):
                for r0, r1, c0, c1 in blocks:
                    own = res.owner[r0:r1, c0:c1] == GROUND
                    if not own.any():
                        continue
                    tt = res.t[r0:r1, c0:c1][own]
                    d = dirs[r0:r1, c0:c1][own]
                    px = origin[0] + tt * d[:, 0] - (fx + shift[0])
                    pz = origin[2] + tt * d[:, 2] - (fz + shift[1])
                    fac = 1.0 - 0.8 * np.exp(-(px * px + pz * pz) / 0.16)
                    blk = direct[r0:r1, c0:c1]
                    blk[own] = np.minimum(blk[own], fac)
        light_map = I * (light.ambient + light.diffuse * ndotl * direct)
        sky = res.owner == NONE
        light_map[sky] = 0.95 + 0.1 * I
        img = res.albedo * light_map[..., None]
        # haze with distance, then vignetting
        tt = np.where(np.isfinite(res.t), res.t, 1e4).astype(np.float32)
        haze = (1.0 - np.exp(-tt / 700.0))[..., None]
        img += (np.array([0.75, 0.8, 0.86], dtype=np.float32) * (0.9 + 0.1 * I) - img) * haze
        img *= self._vignette(H, W)[..., None]
        img = np.clip(img, 0, 1, out=img) ** np.float32(1 / 2.2)
        # slight optical blur ([1, 2, 1] / 4 both ways)
        b = img.copy()
        b[1:-1] = 0.5 * img[1:-1] + 0.25 * (img[:-2] + img[2:])
        img[:, 1:-1] = 0.5 * b[:, 1:-1] + 0.25 * (b[:, :-2] + b[:, 2:])
        img[:, 0], img[:, -1] = b[:, 0], b[:, -1]
        gain = np.float32(1.0 + rng.normal(0, 0.01))
        img *= gain
        img += rng.standard_normal(size=img.shape, dtype=np.float32) * np.float32(self.noise)
        return (np.clip(img, 0, 1) * 255 + 0.5).astype(np.uint8)


def _vignette_map(H: int, W: int) -> np.ndarray:
    yy, xx = np.mgrid[0:H, 0:W]
    r2 = ((xx - W / 2) / (W / 2)) ** 2 * 0.6 + ((yy - H / 2) / (H / 2)) ** 2 * 0.25
    return (1.0 - 0.22 * r2).astype(np.float32)


def encode_png(img: np.ndarray, compress_level: int = 1) -> bytes:
    """PNG bytes of an ``(H, W, 3)`` uint8 image (Pillow; deterministic)."""
    from PIL import Image

    buf = io.BytesIO()
    Image.fromarray(np.ascontiguousarray(img)).save(buf, format="PNG", compress_level=compress_level)
    return buf.getvalue()
