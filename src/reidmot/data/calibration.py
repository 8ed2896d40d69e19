"""Reading and writing KITTI calibration files (object and tracking key styles)."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from reidmot.data.atomic import atomic_write_text
from reidmot.data.errors import DataFormatError
from reidmot.geometry.frames import Calibration

# tracking-benchmark spellings → object-benchmark spellings
_KEY_ALIASES = {"R_rect": "R0_rect", "Tr_velo_cam": "Tr_velo_to_cam", "Tr_imu_velo": "Tr_imu_to_velo"}
_SIZES = {"R0_rect": 9, "Tr_velo_to_cam": 12, "Tr_imu_to_velo": 12}


#: what each calibration matrix is needed for (the message when a file lacks one that a run needs)
CALIBRATION_USES = {
    "P2": "projecting boxes into the left colour image",
    "R0_rect": "moving LiDAR points into the rectified camera frame",
    "Tr_velo_to_cam": "moving LiDAR points into the camera frame",
}


def parse_calibration(text: str, path="<string>", required: tuple[str, ...] = ("P2",)) -> Calibration:
    """Parse calibration text written as ``KEY: v1 v2 …`` or ``KEY v1 v2 …`` (both KITTI styles).

    ``required``: matrices that must be present (``P2`` always; ``R0_rect`` and ``Tr_velo_to_cam`` where LiDAR
    points are used: without them they would silently read as identities)."""
    mats: dict[str, np.ndarray] = {}
    for lineno, line in enumerate(text.splitlines(), 1):
        line = line.strip()
        if not line:
            continue
        key, _, rest = line.partition(" ")
        key = key.rstrip(":")
        if ":" in key:  # "P2:1.0 ..." without a space is not KITTI, but be explicit
            raise DataFormatError(path, lineno, key, "expected 'KEY: values'")
        key = _KEY_ALIASES.get(key, key)
        try:
            vals = np.array([float(t) for t in rest.split()])
        except ValueError:
            raise DataFormatError(path, lineno, key, "expected numbers after the key") from None
        expected = _SIZES.get(key, 12 if key.startswith("P") else None)
        if expected is not None and vals.size != expected:
            raise DataFormatError(path, lineno, key, f"expected {expected} numbers, got {vals.size}")
        if not np.all(np.isfinite(vals)):
            raise DataFormatError(path, lineno, key, "non-finite value")
        mats[key] = vals
    if "P2" not in mats:
        raise DataFormatError(path, None, "P2", "missing: the left colour camera's projection matrix is required")
    for key in required:
        if key not in mats:
            use = CALIBRATION_USES.get(key, "this run")
            raise DataFormatError(path, None, key, f"missing: needed for {use}")
    return Calibration(
        P2=mats["P2"].reshape(3, 4),
        R0_rect=mats["R0_rect"].reshape(3, 3) if "R0_rect" in mats else np.eye(3),
        Tr_velo_to_cam=mats["Tr_velo_to_cam"].reshape(3, 4) if "Tr_velo_to_cam" in mats else np.eye(4)[:3],
        Tr_imu_to_velo=mats["Tr_imu_to_velo"].reshape(3, 4) if "Tr_imu_to_velo" in mats else None,
        extra={k: v for k, v in mats.items() if k not in ("P2", "R0_rect", "Tr_velo_to_cam", "Tr_imu_to_velo")},
    )


def read_calibration(path, required: tuple[str, ...] = ("P2",)) -> Calibration:
    """Read a KITTI calibration file (``calib/<seq>.txt`` or object-benchmark ``calib/<frame>.txt``); the
    matrices in ``required`` must be present (see :func:`parse_calibration`)."""
    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"calibration file not found: {path}")
    return parse_calibration(path.read_text(), path, required=required)


def format_calibration(calib: Calibration, style: str = "object") -> str:
    """Calibration as text, in ``object`` (``R0_rect:``) or ``tracking`` (``R_rect``) key style."""
    if style not in ("object", "tracking"):
        raise ValueError("style must be 'object' or 'tracking'")

    def row(key, m):
        if style == "tracking":
            key = {v: k for k, v in _KEY_ALIASES.items()}.get(key, key)
            sep = "" if key.startswith("P") else ""
            return f"{key}{':' if key.startswith('P') else ''}{sep} " + " ".join(f"{v:.12e}" for v in np.ravel(m))
        return f"{key}: " + " ".join(f"{v:.12e}" for v in np.ravel(m))

    lines = []
    for k in ("P0", "P1"):
        lines.append(row(k, calib.extra.get(k, calib.P2)))
    lines.append(row("P2", calib.P2))
    lines.append(row("P3", calib.extra.get("P3", calib.P2)))
    lines.append(row("R0_rect", calib.R0_rect))
    lines.append(row("Tr_velo_to_cam", calib.Tr_velo_to_cam))
    if calib.Tr_imu_to_velo is not None:
        lines.append(row("Tr_imu_to_velo", calib.Tr_imu_to_velo))
    return "\n".join(lines) + "\n"


def write_calibration(path, calib: Calibration, style: str = "object") -> Path:
    """Write a calibration file atomically."""
    return atomic_write_text(path, format_calibration(calib, style))
