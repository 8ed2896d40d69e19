"""Small synthetic LiDAR sequences for tests and training checks (pedestrians among clutter on a plane).

A KITTI-HDL-64-like scanner (64 beams from −24.8° to +2°, a forward sector of azimuths) at
``sensor_height`` metres above a flat ground is ray-cast against yaw-rotated boxes: walking
pedestrians (the labelled class), and unlabelled distractors (poles, walls, bushes) plus labelled
``Car`` boxes. Points are ``x, y, z, reflectance`` in the LiDAR frame (x forward, y left, z up),
with Gaussian range noise. The output is a KITTI *tracking* layout, the same as the simulator's::

    <out_root>/training/calib/<seq>.txt
    <out_root>/training/label_02/<seq>.txt      (Pedestrian and Car rows, camera frame)
    <out_root>/training/velodyne/<seq>/<frame:06d>.bin

This is deliberately simple (boxes, not articulated bodies): it exists so that detector tests and
a CPU training check do not depend on the full simulator.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from reidmot.data.atomic import atomic_write_bytes, atomic_write_text
from reidmot.data.calibration import write_calibration
from reidmot.geometry.frames import Calibration
from reidmot.geometry.projection import project_boxes_to_image

#: KITTI-like calibration (sequence 0000 of the tracking benchmark, rounded).
KITTI_LIKE_P2 = np.array([[721.5377, 0.0, 609.5593, 44.85728], [0.0, 721.5377, 172.854, 0.2163791],
                          [0.0, 0.0, 1.0, 0.002745884]])
KITTI_LIKE_TR = np.array([[0.0, -1.0, 0.0, 0.0], [0.0, 0.0, -1.0, -0.08], [1.0, 0.0, 0.0, -0.27]])
IMAGE_SIZE = (1242, 375)


def kitti_like_calibration() -> Calibration:
    return Calibration(P2=KITTI_LIKE_P2, R0_rect=np.eye(3), Tr_velo_to_cam=KITTI_LIKE_TR)


@dataclass(frozen=True)
class ScannerConfig:
    """The virtual LiDAR: beams (degrees), azimuth sector and step (degrees), range (m), noise (m)."""

    num_beams: int = 64
    elevation_range: tuple[float, float] = (-24.8, 2.0)
    azimuth_range: tuple[float, float] = (-50.0, 50.0)
    azimuth_step: float = 0.2
    max_range: float = 70.0
    range_noise: float = 0.02
    sensor_height: float = 1.73


def ray_cast(dirs: np.ndarray, boxes: np.ndarray, ground_z: float, max_range: float):
    """First hits of rays from the origin against LiDAR boxes ``(k, 7)`` and the plane ``z = ground_z``.

    Returns ``(t (r,), hit_index (r,))``: distance along each unit ray (inf if none) and the box index
    (−1 for the ground, −2 for no hit).
    """
    r = dirs.shape[0]
    t_best = np.full(r, np.inf)
    idx = np.full(r, -2, dtype=np.int64)
    with np.errstate(divide="ignore", invalid="ignore"):
        tg = np.where(dirs[:, 2] < -1e-6, ground_z / dirs[:, 2], np.inf)
    hit = tg < max_range
    t_best[hit] = tg[hit]
    idx[hit] = -1
    for k, b in enumerate(boxes):
        c, s = np.cos(-b[6]), np.sin(-b[6])
        o = -b[:3]
        ol = np.array([c * o[0] - s * o[1], s * o[0] + c * o[1], o[2]])
        dl = np.stack([c * dirs[:, 0] - s * dirs[:, 1], s * dirs[:, 0] + c * dirs[:, 1], dirs[:, 2]], axis=1)
        e = b[3:6] / 2
        with np.errstate(divide="ignore", invalid="ignore"):
            t1 = (-e - ol) / dl
            t2 = (e - ol) / dl
        tmin = np.nanmax(np.minimum(t1, t2), axis=1)
        tmax = np.nanmin(np.maximum(t1, t2), axis=1)
        ok = (tmax >= np.maximum(tmin, 0)) & (tmin > 0) & (tmin < t_best)
        t_best[ok] = tmin[ok]
        idx[ok] = k
    return t_best, idx


def scanner_rays(cfg: ScannerConfig) -> np.ndarray:
    el = np.deg2rad(np.linspace(*cfg.elevation_range, cfg.num_beams))
    az = np.deg2rad(np.arange(cfg.azimuth_range[0], cfg.azimuth_range[1], cfg.azimuth_step))
    E, A = np.meshgrid(el, az, indexing="ij")
    return np.stack([np.cos(E) * np.cos(A), np.cos(E) * np.sin(A), np.sin(E)], axis=-1).reshape(-1, 3)


def scan(boxes: np.ndarray, reflectance: np.ndarray, rng: np.random.Generator, cfg: ScannerConfig) -> np.ndarray:
    """One scan ``(n, 4)`` float32 of the boxes (LiDAR frame, gravity centres) over the ground."""
    dirs = scanner_rays(cfg)
    t, idx = ray_cast(dirs, boxes, -cfg.sensor_height, cfg.max_range)
    ok = idx > -2
    t = t[ok] + rng.normal(0, cfg.range_noise, ok.sum())
    pts = dirs[ok] * t[:, None]
    refl = np.where(idx[ok] >= 0, reflectance[np.maximum(idx[ok], 0)], 0.15) + rng.normal(0, 0.05, ok.sum())
    return np.column_stack([pts, np.clip(refl, 0, 1)]).astype(np.float32)


def _sample_clutter(rng, n, x_max, ground):
    """Unlabelled distractors: poles, walls, bushes (LiDAR boxes, gravity centres)."""
    out = []
    for _ in range(n):
        kind = rng.integers(3)
        x, y = rng.uniform(4, x_max), rng.uniform(-0.8, 0.8) * rng.uniform(2, x_max)
        if kind == 0:  # pole / trunk
            d, h = rng.uniform(0.15, 0.4), rng.uniform(2.5, 5.0)
            size = (d, d, h)
        elif kind == 1:  # wall / fence segment
            size = (rng.uniform(2, 8), rng.uniform(0.2, 0.5), rng.uniform(1.0, 2.5))
        else:  # bush / box
            size = tuple(rng.uniform(0.6, 1.6, 3))
        out.append([x, y, ground + size[2] / 2, *size, rng.uniform(-np.pi, np.pi)])
    return np.array(out).reshape(-1, 7)


def write_synthetic_sequence(out_root, seq_name: str = "0000", num_frames: int = 20, seed: int = 0,
                             num_pedestrians: tuple[int, int] = (3, 8), num_clutter: int = 12, num_cars: int = 2,
                             x_max: float = 30.0, scanner: ScannerConfig | None = None) -> Path:
    """Write one synthetic sequence (see the module docstring); returns ``out_root/training``.

    Pedestrians (0.5–1.0 × 0.5–0.8 × 1.5–1.9 m) walk at 0.5–1.8 m/s (10 Hz frames) at 3 to
    ``x_max`` metres ahead; labels are written for those whose projection lies in the image.
    """
    rng = np.random.default_rng(seed)
    scanner = scanner or ScannerConfig()
    ground = -scanner.sensor_height
    root = Path(out_root) / "training"
    calib = kitti_like_calibration()
    write_calibration(root / "calib" / f"{seq_name}.txt", calib)
    n_ped = int(rng.integers(num_pedestrians[0], num_pedestrians[1] + 1))
    sizes = np.column_stack([rng.uniform(0.5, 1.0, n_ped), rng.uniform(0.5, 0.8, n_ped), rng.uniform(1.5, 1.9, n_ped)])
    start = np.column_stack([rng.uniform(3, x_max, n_ped), rng.uniform(-0.7, 0.7, n_ped)])
    start[:, 1] *= start[:, 0]
    heading = rng.uniform(-np.pi, np.pi, n_ped)
    speed = rng.uniform(0.5, 1.8, n_ped)
    statics = _sample_clutter(rng, num_clutter, x_max + 10, ground)
    cars = np.array([[rng.uniform(6, x_max + 10), rng.uniform(-15, 15), ground + 0.75, rng.uniform(3.6, 4.6),
                      rng.uniform(1.6, 1.9), 1.5, rng.uniform(-np.pi, np.pi)] for _ in range(num_cars)]).reshape(-1, 7)
    refl_static = rng.uniform(0.2, 0.9, len(statics) + len(cars))
    refl_ped = rng.uniform(0.1, 0.6, n_ped)
    rows = []
    for f in range(num_frames):
        xy = start + (0.1 * f * speed)[:, None] * np.column_stack([np.cos(heading), np.sin(heading)])
        peds = np.column_stack([xy, ground + sizes[:, 2] / 2, sizes, heading])
        boxes = np.concatenate([peds, statics, cars])
        pts = scan(boxes, np.concatenate([refl_ped, refl_static]), rng, scanner)
        atomic_write_bytes(root / "velodyne" / seq_name / f"{f:06d}.bin", pts.tobytes())
        labelled = [("Pedestrian", i, peds[i]) for i in range(n_ped)] + [
            ("Car", 1000 + j, cars[j]) for j in range(len(cars))]
        lidar = np.array([b for _, _, b in labelled])
        cam = calib.boxes_lidar_to_camera(lidar)
        b2d, valid = project_boxes_to_image(cam, calib.P2, image_size=IMAGE_SIZE)
        for (cls, tid, _), box, bb, ok in zip(labelled, cam, b2d, valid, strict=True):
            if not ok or box[2] <= 0.5:
                continue
            x, y, z, ry, l, w, h = box
            alpha = (ry - np.arctan2(x, z) + np.pi) % (2 * np.pi) - np.pi
            rows.append(f"{f} {tid} {cls} 0 0 {alpha:.6f} {bb[0]:.4f} {bb[1]:.4f} {bb[2]:.4f} {bb[3]:.4f} "
                        f"{h:.6f} {w:.6f} {l:.6f} {x:.6f} {y:.6f} {z:.6f} {ry:.6f}")
    atomic_write_text(root / "label_02" / f"{seq_name}.txt", "\n".join(rows) + "\n")
    return root


def write_synthetic_dataset(out_root, num_sequences: int = 4, num_frames: int = 20, seed: int = 0, **kw) -> list[str]:
    """Write ``num_sequences`` sequences ``0000, 0001, …`` (independent scenes); returns their names."""
    names = []
    for i in range(num_sequences):
        name = f"{i:04d}"
        write_synthetic_sequence(out_root, name, num_frames=num_frames, seed=seed * 1000 + i, **kw)
        names.append(name)
    return names
