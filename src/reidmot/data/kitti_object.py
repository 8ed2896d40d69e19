"""The KITTI object (3D detection) benchmark layout: one calibration, label, image and scan per frame.

Layout (``root`` holds ``training`` and/or ``testing``, or is one of them)::

    <root>/<split>/calib/<frame:06d>.txt      object key style (P2:, R0_rect:, Tr_velo_to_cam:)
    <root>/<split>/label_2/<frame:06d>.txt    15 columns (16 with a score), see OBJECT_LABEL_COLUMNS
    <root>/<split>/image_2/<frame:06d>.png
    <root>/<split>/velodyne/<frame:06d>.bin   float32 x, y, z, reflectance (LiDAR frame)

Label boxes are in the rectified camera frame (x right, y down, z forward, metres; ``(x, y, z)``
the bottom centre), returned as ``[x, y, z, ry, l, w, h]``.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from reidmot.data.calibration import read_calibration
from reidmot.data.errors import DataFormatError, parse_number, token_rows
from reidmot.data.kitti import KITTI_CLASSES, read_velodyne, resolve_split_root
from reidmot.geometry.boxes import boxes_from_kitti_hwlxyzr
from reidmot.geometry.frames import Calibration

OBJECT_LABEL_COLUMNS = (
    "type",
    "truncated",
    "occluded",
    "alpha",
    "x1",
    "y1",
    "x2",
    "y2",
    "h",
    "w",
    "l",
    "x",
    "y",
    "z",
    "ry",
)


@dataclass
class ObjectLabels:
    """The objects of one frame (column arrays, one entry per object)."""

    type: np.ndarray  # (n,) class names
    truncated: np.ndarray  # (n,) 0..1
    occluded: np.ndarray  # (n,) 0..3
    alpha: np.ndarray  # (n,) observation angle, radians
    boxes2d: np.ndarray  # (n, 4) x1 y1 x2 y2, pixels
    boxes: np.ndarray  # (n, 7) [x, y, z, ry, l, w, h], camera frame
    scores: np.ndarray | None = None  # (n,) when the file has a 16th column
    path: str = ""

    def __len__(self) -> int:
        return len(self.type)

    def select(self, mask) -> ObjectLabels:
        m = np.asarray(mask)
        return ObjectLabels(
            self.type[m],
            self.truncated[m],
            self.occluded[m],
            self.alpha[m],
            self.boxes2d[m],
            self.boxes[m],
            None if self.scores is None else self.scores[m],
            self.path,
        )

    def of_class(self, *classes: str) -> ObjectLabels:
        return self.select(np.isin(self.type, classes))


def read_object_labels(path) -> ObjectLabels:
    """Read a KITTI object ``label_2`` file (15 space-separated columns, optionally a 16th score)."""
    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"label file not found: {path}")
    rows: list[list[float]] = []
    types: list[str] = []
    scores: list[float] = []
    ncols = None
    for lineno, tok in token_rows(path, (15, 16), "15 space-separated columns (16 with a score)"):
        if ncols is not None and len(tok) != ncols:
            raise DataFormatError(
                path, lineno, None, f"expected {ncols} columns like the first row, got {len(tok)}"
            )
        ncols = len(tok)
        if tok[0] not in KITTI_CLASSES:
            raise DataFormatError(path, lineno, "type", f"unknown class {tok[0]!r}")
        vals = [parse_number(path, lineno, name, t)
                for name, t in zip((*OBJECT_LABEL_COLUMNS[1:], "score"), tok[1:], strict=False)]
        if tok[0] != "DontCare":
            for name, v in zip(("h", "w", "l"), vals[7:10], strict=True):
                if v <= 0:
                    raise DataFormatError(path, lineno, name, f"box size must be > 0, got {v}")
        types.append(tok[0])
        rows.append(vals[:14])
        if ncols == 16:
            scores.append(vals[14])
    a = np.array(rows, dtype=np.float64).reshape(-1, 14)
    return ObjectLabels(
        type=np.array(types, dtype=object),
        truncated=a[:, 0].copy(),
        occluded=a[:, 1].astype(np.int64),
        alpha=a[:, 2].copy(),
        boxes2d=a[:, 3:7].copy(),
        boxes=boxes_from_kitti_hwlxyzr(a[:, 7:14]) if len(a) else np.zeros((0, 7)),
        scores=np.array(scores) if ncols == 16 else None,
        path=str(path),
    )


class KittiObject:
    """The KITTI object benchmark at ``root`` (the folder with ``training``/``testing``, or one of them)."""

    def __init__(self, root, split: str = "training"):
        self.root = Path(root)
        self.split_root = resolve_split_root(root, split, ("calib", "label_2", "image_2", "velodyne"), "KITTI object")

    def frames(self) -> list[int]:
        """Frame indices that have a calibration file (sorted)."""
        d = self.split_root / "calib"
        if not d.is_dir():
            return []
        return sorted(int(p.stem) for p in d.glob("*.txt") if p.stem.isdigit())

    def calib_path(self, frame: int) -> Path:
        return self.split_root / "calib" / f"{int(frame):06d}.txt"

    def label_path(self, frame: int) -> Path:
        return self.split_root / "label_2" / f"{int(frame):06d}.txt"

    def image_path(self, frame: int) -> Path:
        return self.split_root / "image_2" / f"{int(frame):06d}.png"

    def velodyne_path(self, frame: int) -> Path:
        return self.split_root / "velodyne" / f"{int(frame):06d}.bin"

    def calibration(self, frame: int) -> Calibration:
        return read_calibration(self.calib_path(frame))

    def labels(self, frame: int) -> ObjectLabels:
        return read_object_labels(self.label_path(frame))

    def has_labels(self, frame: int) -> bool:
        return self.label_path(frame).is_file()

    def velodyne(self, frame: int) -> np.ndarray:
        """``(n, 4)`` float32 ``x, y, z, reflectance`` in the LiDAR frame."""
        return read_velodyne(self.velodyne_path(frame))

    def image_size(self, frame: int) -> tuple[int, int] | None:
        """``(width, height)`` of the left colour image, or ``None`` when it is absent."""
        p = self.image_path(frame)
        if not p.is_file():
            return None
        from PIL import Image

        with Image.open(p) as im:
            return im.size

    def __len__(self) -> int:
        return len(self.frames())
