"""The KITTI tracking benchmark layout: sequences, labels, frames, splits, poses.

Layout (``root`` is the folder holding ``training`` and/or ``testing``)::

    <root>/<split>/label_02/<seq>.txt     17 columns per row (see LABEL_COLUMNS)
    <root>/<split>/calib/<seq>.txt        object or tracking key style
    <root>/<split>/image_02/<seq>/<frame:06d>.png
    <root>/<split>/velodyne/<seq>/<frame:06d>.bin
    <root>/<split>/oxts/<seq>.txt

Labels are in the rectified camera frame (x right, y down, z forward; ``(x, y, z)`` the bottom
centre). ``DontCare`` rows (ignore regions, track id −1) and the ``Person`` distractor class are kept.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from reidmot.data.calibration import read_calibration
from reidmot.data.errors import DataFormatError, parse_number, token_rows
from reidmot.geometry.boxes import boxes_from_kitti_hwlxyzr
from reidmot.geometry.frames import Calibration

LABEL_COLUMNS = (
    "frame", "track_id", "type", "truncated", "occluded", "alpha", "x1", "y1", "x2", "y2",
    "h", "w", "l", "x", "y", "z", "ry",
)
KITTI_CLASSES = ("Car", "Van", "Truck", "Pedestrian", "Person", "Cyclist", "Tram", "Misc", "DontCare")

# AB3DMOT's train/val split of the 21 KITTI tracking training sequences (also the paper's).
AB3DMOT_VAL = ("0001", "0006", "0008", "0010", "0012", "0013", "0014", "0015", "0016", "0018", "0019")
AB3DMOT_TRAIN = tuple(f"{i:04d}" for i in range(21) if f"{i:04d}" not in AB3DMOT_VAL)
BUILTIN_SPLITS = {"val": AB3DMOT_VAL, "train": AB3DMOT_TRAIN, "trainval": tuple(f"{i:04d}" for i in range(21))}


@dataclass
class LabelTable:
    """All label rows of one sequence (column arrays, one entry per row)."""

    frame: np.ndarray
    track_id: np.ndarray
    type: np.ndarray
    truncated: np.ndarray
    occluded: np.ndarray
    alpha: np.ndarray
    boxes2d: np.ndarray  # (n, 4) x1 y1 x2 y2, pixels
    boxes: np.ndarray  # (n, 7) [x, y, z, ry, l, w, h], camera frame
    path: str = ""

    def __len__(self) -> int:
        return len(self.frame)

    def select(self, mask) -> LabelTable:
        m = np.asarray(mask)
        return LabelTable(*(getattr(self, f)[m] for f in (
            "frame", "track_id", "type", "truncated", "occluded", "alpha", "boxes2d", "boxes")), path=self.path)

    def in_frame(self, frame: int) -> LabelTable:
        return self.select(self.frame == frame)

    def of_class(self, *classes: str) -> LabelTable:
        return self.select(np.isin(self.type, classes))


def read_labels(path) -> LabelTable:
    """Read a KITTI tracking label file (17 space-separated columns; an 18th score column is ignored)."""
    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"label file not found: {path}")
    cols: dict[str, list] = {c: [] for c in LABEL_COLUMNS}
    linenos: list[int] = []
    for lineno, tok in token_rows(path, (17, 18), "17 space-separated columns (an 18th, a score, is ignored)"):
        linenos.append(lineno)
        for name, t in zip(LABEL_COLUMNS, tok, strict=False):
            if name == "type":
                if t not in KITTI_CLASSES:
                    raise DataFormatError(path, lineno, "type", f"unknown class {t!r}")
                cols[name].append(t)
                continue
            cols[name].append(parse_number(path, lineno, name, t))
        if cols["frame"][-1] < 0 or cols["frame"][-1] != int(cols["frame"][-1]):
            raise DataFormatError(path, lineno, "frame", f"expected a non-negative integer, got {tok[0]!r}")
    n = len(cols["frame"])
    raw = np.array([cols[k] for k in ("h", "w", "l", "x", "y", "z", "ry")], dtype=np.float64).T.reshape(n, 7)
    objects = np.flatnonzero(np.array(cols["type"], dtype=object) != "DontCare")  # DontCare rows carry ry = -10
    if len(objects):
        from reidmot.data.detections import normalise_yaw

        raw[objects, 6] = normalise_yaw(path, raw[objects, 6], [linenos[i] for i in objects])
    return LabelTable(
        frame=np.array(cols["frame"], dtype=np.int64),
        track_id=np.array(cols["track_id"], dtype=np.int64),
        type=np.array(cols["type"], dtype=object),
        truncated=np.array(cols["truncated"], dtype=np.float64),
        occluded=np.array(cols["occluded"], dtype=np.int64),
        alpha=np.array(cols["alpha"], dtype=np.float64),
        boxes2d=np.array([cols[k] for k in ("x1", "y1", "x2", "y2")], dtype=np.float64).T.reshape(n, 4),
        boxes=boxes_from_kitti_hwlxyzr(raw) if n else np.zeros((0, 7)),
        path=str(path),
    )


def read_seqmap(path) -> dict[str, tuple[int, int]]:
    """Read an ``evaluate_tracking.seqmap.*`` file: ``seq empty start end`` (end exclusive)."""
    path = Path(path)
    out = {}
    for lineno, tok in token_rows(path, (4,), "'seq empty start end'"):
        try:
            out[tok[0]] = (int(tok[2]), int(tok[3]))
        except ValueError:
            raise DataFormatError(path, lineno, "start/end", "expected integers") from None
    return out


def read_poses(path) -> np.ndarray:
    """Per-frame poses ``(n, 4, 4)`` from a KITTI odometry-style file (one row-major 3×4 per line).

    Pose ``i`` maps points of frame ``i``'s camera frame to the first frame's (world) camera frame.
    """
    path = Path(path)
    rows = []
    for lineno, tok in token_rows(path, (12,), "12 numbers (a 3x4 matrix)"):
        rows.append([parse_number(path, lineno, f"T[{k // 4}][{k % 4}]", t) for k, t in enumerate(tok)])
    out = np.tile(np.eye(4), (len(rows), 1, 1))
    if rows:
        out[:, :3, :] = np.array(rows).reshape(-1, 3, 4)
    return out


OXTS_FIELDS = (
    "lat", "lon", "alt", "roll", "pitch", "yaw", "vn", "ve", "vf", "vl", "vu", "ax", "ay", "az", "af", "al", "au",
    "wx", "wy", "wz", "wf", "wl", "wu", "posacc", "velacc", "navstat", "numsats", "posmode", "velmode", "orimode",
)


def read_oxts(path) -> np.ndarray:
    """Read a KITTI oxts file: ``(n, 30)`` GPS/IMU rows (see ``OXTS_FIELDS``)."""
    path = Path(path)
    rows = []
    for lineno, tok in token_rows(path, (30,), "30 oxts fields"):
        rows.append([parse_number(path, lineno, name, t) for name, t in zip(OXTS_FIELDS, tok, strict=True)])
    return np.array(rows).reshape(-1, 30)


def oxts_to_poses(oxts: np.ndarray, Tr_imu_to_velo=None, velo_to_rect=None) -> np.ndarray:
    """Convert oxts rows to camera-frame poses relative to the first frame, ``(n, 4, 4)``.

    Uses the Mercator projection of the KITTI devkit for the IMU poses, then conjugates by the
    IMU→camera transform when calibration is given (else returns IMU-frame poses).
    """
    if len(oxts) == 0:
        return np.zeros((0, 4, 4))
    er = 6378137.0
    scale = np.cos(oxts[0, 0] * np.pi / 180.0)
    poses = []
    for row in oxts:
        lat, lon, alt, roll, pitch, yaw = row[:6]
        tx = scale * lon * np.pi * er / 180.0
        ty = scale * er * np.log(np.tan((90.0 + lat) * np.pi / 360.0))
        rx = np.array([[1, 0, 0], [0, np.cos(roll), -np.sin(roll)], [0, np.sin(roll), np.cos(roll)]])
        ry = np.array([[np.cos(pitch), 0, np.sin(pitch)], [0, 1, 0], [-np.sin(pitch), 0, np.cos(pitch)]])
        rz = np.array([[np.cos(yaw), -np.sin(yaw), 0], [np.sin(yaw), np.cos(yaw), 0], [0, 0, 1]])
        T = np.eye(4)
        T[:3, :3] = rz @ ry @ rx
        T[:3, 3] = [tx, ty, alt]
        poses.append(T)
    poses = np.array(poses)
    poses = np.linalg.inv(poses[0])[None] @ poses
    if Tr_imu_to_velo is not None and velo_to_rect is not None:
        imu_to_velo = np.eye(4)
        imu_to_velo[:3] = np.asarray(Tr_imu_to_velo).reshape(3, 4)
        imu_to_cam = np.asarray(velo_to_rect) @ imu_to_velo
        cam_to_imu = np.linalg.inv(imu_to_cam)
        poses = imu_to_cam[None] @ poses @ cam_to_imu[None]
    return poses


@dataclass
class Sequence:
    """One sequence of the KITTI tracking layout; paths are resolved lazily."""

    root: Path  # <root>/<split>
    name: str

    @property
    def label_path(self) -> Path:
        return self.root / "label_02" / f"{self.name}.txt"

    @property
    def calib_path(self) -> Path:
        return self.root / "calib" / f"{self.name}.txt"

    @property
    def oxts_path(self) -> Path:
        return self.root / "oxts" / f"{self.name}.txt"

    def image_path(self, frame: int) -> Path:
        return self.root / "image_02" / self.name / f"{frame:06d}.png"

    def velodyne_path(self, frame: int) -> Path:
        return self.root / "velodyne" / self.name / f"{frame:06d}.bin"

    def calibration(self) -> Calibration:
        return read_calibration(self.calib_path)

    def labels(self) -> LabelTable:
        return read_labels(self.label_path)

    def has_labels(self) -> bool:
        return self.label_path.is_file()

    def num_frames(self) -> int:
        """Frame count from the labels, the images or the scans (whichever is present)."""
        counts = []
        if self.has_labels():
            lab = self.labels()
            counts.append(int(lab.frame.max()) + 1 if len(lab) else 0)
        for sub in ("image_02", "velodyne"):
            d = self.root / sub / self.name
            if d.is_dir():
                frames = [int(p.stem) for p in d.iterdir() if p.stem.isdigit()]
                if frames:
                    counts.append(max(frames) + 1)
        if not counts:
            raise FileNotFoundError(f"sequence {self.name}: no labels, images or scans under {self.root}")
        return max(counts)

    def oxts(self) -> np.ndarray | None:
        return read_oxts(self.oxts_path) if self.oxts_path.is_file() else None

    def read_velodyne(self, frame: int) -> np.ndarray:
        """The LiDAR scan of a frame, ``(n, 4)`` float32 ``x, y, z, reflectance`` in the LiDAR frame."""
        return read_velodyne(self.velodyne_path(frame))


def read_velodyne(path) -> np.ndarray:
    """A KITTI ``.bin`` scan as ``(n, 4)`` float32 (x, y, z, reflectance; LiDAR frame, metres)."""
    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"velodyne scan not found: {path}")
    raw = np.fromfile(path, dtype=np.float32)
    if raw.size % 4:
        raise DataFormatError(path, None, "points", f"{raw.size} floats is not a multiple of 4 (x, y, z, r)")
    return raw.reshape(-1, 4)


def resolve_split_root(root, split: str, subdirs: tuple[str, ...], kind: str) -> Path:
    """``root/split`` if it exists, else ``root`` itself when it holds one of ``subdirs``; a clear error otherwise."""
    root = Path(root)
    if not root.exists():
        raise FileNotFoundError(f"{kind} root not found: {root}")
    if (root / split).is_dir():
        return root / split
    if any((root / d).is_dir() for d in subdirs):
        return root
    raise FileNotFoundError(
        f"{root} is not a {kind} root: expected '{split}/' with " + ", ".join(f"{d}/" for d in subdirs[:-1])
        + f" or {subdirs[-1]}/"
    )


class KittiTracking:
    """The KITTI tracking benchmark at ``root`` (the folder with ``training``/``testing``).

    ``root`` may also point directly at ``training`` or ``testing``.
    """

    def __init__(self, root, split: str = "training"):
        self.root = Path(root)
        self.split_root = resolve_split_root(root, split, ("label_02", "calib", "image_02", "velodyne"), "KITTI tracking")

    def sequences(self) -> list[str]:
        names = set()
        for sub in ("label_02", "calib"):
            d = self.split_root / sub
            if d.is_dir():
                names.update(p.stem for p in d.glob("*.txt"))
        return sorted(names)

    def sequence(self, name: str) -> Sequence:
        name = f"{int(name):04d}" if str(name).isdigit() else str(name)
        seq = Sequence(self.split_root, name)
        if not seq.calib_path.is_file() and not seq.label_path.is_file():
            raise FileNotFoundError(
                f"sequence {name} not found under {self.split_root} (have: {', '.join(self.sequences()) or 'none'})"
            )
        return seq

    @property
    def seqmap_search(self) -> list[Path]:
        """Folders searched for ``evaluate_tracking.seqmap.<name>`` files."""
        return [self.root, self.split_root, self.root / "splits", self.root.parent / "splits"]

    def split(self, split: str) -> list[str]:
        """Sequence names of a split: a built-in name (``val``, ``train``, ``trainval``), a path to a
        seqmap file, or the name of an ``evaluate_tracking.seqmap.<name>`` file found in the root."""
        return resolve_split(split, search=self.seqmap_search)

    def seqmap(self, split: str) -> Path | None:
        """The seqmap file a split name or path refers to, or ``None`` (built-in split, sequence list)."""
        return find_seqmap(split, self.seqmap_search)


def find_seqmap(split: str, search=()) -> Path | None:
    """``split`` itself if it is a file, else the first ``<dir>/evaluate_tracking.seqmap.<split>`` found."""
    p = Path(split)
    if p.is_file():
        return p
    for d in search:
        f = Path(d) / f"evaluate_tracking.seqmap.{split}"
        if f.is_file():
            return f
    return None


def resolve_split(split: str, search=()) -> list[str]:
    """Resolve a split name or seqmap path to sequence names (see :meth:`KittiTracking.split`)."""
    seqmap = find_seqmap(split, search)
    if seqmap is not None:
        return list(read_seqmap(seqmap))
    if split in BUILTIN_SPLITS:
        return list(BUILTIN_SPLITS[split])
    if all(s.strip().isdigit() for s in split.split(",")):
        return [f"{int(s):04d}" for s in split.split(",")]
    raise ValueError(f"unknown split {split!r}: use val, train, trainval, a comma-separated list or a seqmap file")
