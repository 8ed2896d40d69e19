"""3D detections: the core ``Detections3D`` type and readers for detection files.

Boxes are ``[x, y, z, ry, l, w, h]`` in the rectified camera frame (x right, y down, z forward,
metres; ``(x, y, z)`` the bottom centre; ``ry`` radians about the camera y axis).

Two file formats are read:

* **AB3DMOT** (comma-separated, 15 columns, one file per sequence):
  ``frame, type, x1, y1, x2, y2, score, h, w, l, x, y, z, ry, alpha`` with
  ``type`` 1 = Pedestrian, 2 = Car, 3 = Cyclist.
* **KITTI label with a score** (space-separated, 18 columns, tracking layout):
  ``frame track_id type truncated occluded alpha x1 y1 x2 y2 h w l x y z ry score``.
"""

from __future__ import annotations

import contextlib
import threading
from collections.abc import Iterable
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from reidmot.data.errors import DataFormatError, parse_number, token_rows
from reidmot.geometry.boxes import boxes_from_kitti_hwlxyzr

AB3DMOT_TYPES = {1: "Pedestrian", 2: "Car", 3: "Cyclist"}
AB3DMOT_TYPE_IDS = {v: k for k, v in AB3DMOT_TYPES.items()}
#: how the ``scores`` of detections are expressed; every score threshold of the tracker is a logit
SCORE_SCALES = ("logit", "probability", "none")
_PROB_EPS = 1e-6  # probabilities are clipped to [eps, 1 - eps] before the logit (p = 1 -> 13.8)


def logit(p):
    """``ln(p / (1 − p))`` (probabilities clipped to ``[1e-6, 1 − 1e-6]``): a probability as a logit."""
    q = np.clip(np.asarray(p, dtype=np.float64), _PROB_EPS, 1.0 - _PROB_EPS)
    return np.log(q) - np.log1p(-q)


AB3DMOT_COLUMNS = ("frame", "type", "x1", "y1", "x2", "y2", "score", "h", "w", "l", "x", "y", "z", "ry", "alpha")


@dataclass
class Detections3D:
    """The detections of one frame.

    Attributes:
        boxes: ``(n, 7)`` ``[x, y, z, ry, l, w, h]``, camera frame, bottom centre, metres/radians.
        scores: ``(n,)`` detector confidences, held as **logits** (PointRCNN's scale, the unit of every score
            threshold): with ``score_scale="probability"`` the given scores must lie in [0, 1] and are converted
            with :func:`logit`; with ``scores=None`` there are no scores (``score_scale`` becomes ``"none"``,
            the scores read 1.0, and a tracker with a score threshold refuses them).
        score_scale: ``logit`` (default), ``probability`` (converted on construction) or ``none``.
        labels: ``(n,)`` class names (``"Pedestrian"``…).
        boxes2d: optional ``(n, 4)`` ``[x1, y1, x2, y2]`` image boxes in pixels (NaN where unknown).
        alphas: optional ``(n,)`` observation angles (radians).
        embeddings: optional ``(n, d)`` L2-normalised appearance embeddings (NaN rows: none).

    Validated on construction: finite boxes, sizes > 0, consistent lengths.
    """

    boxes: np.ndarray
    scores: np.ndarray | None = None
    labels: np.ndarray | None = None
    boxes2d: np.ndarray | None = None
    alphas: np.ndarray | None = None
    embeddings: np.ndarray | None = None
    source: str = field(default="", repr=False)
    score_scale: str = "logit"

    def __post_init__(self):
        b = np.asarray(self.boxes, dtype=np.float64)
        if b.size == 0:
            b = b.reshape(0, 7)
        if b.ndim != 2 or b.shape[1] != 7:
            raise ValueError(f"{self._where()}boxes must have shape (n, 7) [x, y, z, ry, l, w, h], got {b.shape}")
        n = b.shape[0]
        bad = ~np.all(np.isfinite(b), axis=1)
        if np.any(bad):
            i = int(np.flatnonzero(bad)[0])
            raise ValueError(f"{self._where()}box {i} has a non-finite value: {b[i].tolist()}")
        bad = np.any(b[:, 4:7] <= 0, axis=1)
        if np.any(bad):
            i = int(np.flatnonzero(bad)[0])
            raise ValueError(f"{self._where()}box {i} has a non-positive size (l, w, h) = {b[i, 4:7].tolist()}")
        self.boxes = b
        if self.score_scale not in SCORE_SCALES:
            raise ValueError(f"{self._where()}score_scale={self.score_scale!r}: expected one of {', '.join(SCORE_SCALES)}")
        if self.scores is None:
            self.score_scale = "none"
        self.scores = self._column(self.scores, "scores", np.ones(n), (n,))
        if self.score_scale != "none" and not np.all(np.isfinite(self.scores)):
            i = int(np.flatnonzero(~np.isfinite(self.scores))[0])
            raise ValueError(f"{self._where()}score {i} is not finite: {self.scores[i]}")
        if self.score_scale == "probability":
            bad = (self.scores < 0.0) | (self.scores > 1.0)
            if np.any(bad):
                i = int(np.flatnonzero(bad)[0])
                raise ValueError(f"{self._where()}score {i} = {self.scores[i]} is not a probability in [0, 1] "
                                 "(score_scale='probability')")
            self.scores = logit(self.scores)
            self.score_scale = "logit"
        self.labels = np.asarray(
            self.labels if self.labels is not None else ["Pedestrian"] * n, dtype=object
        ).reshape(n)
        self.boxes2d = self._column(self.boxes2d, "boxes2d", np.full((n, 4), np.nan), (n, 4))
        self.alphas = self._column(self.alphas, "alphas", np.full(n, np.nan), (n,))
        if self.embeddings is not None:
            e = np.asarray(self.embeddings, dtype=np.float32)
            if e.ndim != 2 or e.shape[0] != n:
                raise ValueError(f"{self._where()}embeddings must have shape ({n}, d), got {e.shape}")
            self.embeddings = e

    def _where(self) -> str:
        return f"{self.source}: " if self.source else ""

    def _column(self, value, name, default, shape):
        if value is None:
            return default
        arr = np.asarray(value, dtype=np.float64)
        if arr.shape != shape:
            raise ValueError(f"{self._where()}{name} must have shape {shape}, got {arr.shape}")
        return arr

    def __len__(self) -> int:
        return self.boxes.shape[0]

    @classmethod
    def empty(cls) -> Detections3D:
        return cls(np.zeros((0, 7)))

    def subset(self, mask_or_index) -> Detections3D:
        """The detections selected by a boolean mask or an index array."""
        idx = np.asarray(mask_or_index)
        return Detections3D(
            boxes=self.boxes[idx],
            scores=self.scores[idx],
            labels=self.labels[idx],
            boxes2d=self.boxes2d[idx],
            alphas=self.alphas[idx],
            embeddings=None if self.embeddings is None else self.embeddings[idx],
            source=self.source,
            score_scale="none" if self.score_scale == "none" else "logit",
        )


@dataclass
class SequenceDetections:
    """All detections of a sequence, indexed by frame (frames without detections give empty sets)."""

    frames: dict[int, Detections3D]
    path: str = ""

    def __getitem__(self, frame: int) -> Detections3D:
        d = self.frames.get(int(frame))
        if d is None:  # one shared, validated empty set instead of a new one per empty frame
            d = self.__dict__.get("_empty")
            if d is None:
                d = self.__dict__["_empty"] = Detections3D.empty()
        return d

    @property
    def max_frame(self) -> int:
        return max(self.frames) if self.frames else -1

    def __len__(self) -> int:
        return sum(len(d) for d in self.frames.values())


#: radians beyond ±π that a file may have from rounding π (3.1416) without a warning (it is still wrapped)
YAW_ROUNDING = 1e-3
_YAW_WARNED: set = set()  # (file, size, mtime): one warning per file, however often a run reads it


def normalise_yaw(path, ry, linenos, field: str = "ry") -> np.ndarray:
    """Yaw angles (radians) of one file's rows wrapped to [−π, π) (the range every KITTI file and the tracker use);
    when any was outside, one warning names the file, how many and the first line. ``ry = 100`` is read as
    ``100 − 32π``, never tracked and written as 100."""
    from reidmot.geometry.boxes import wrap_angle

    ry = np.asarray(ry, dtype=np.float64)
    wrapped = wrap_angle(ry)
    outside = np.flatnonzero(np.abs(ry) > np.pi + YAW_ROUNDING)  # π written as 3.1416 is not worth a warning
    if len(outside):
        p = Path(path)
        try:
            st = p.stat()
            key = (str(p.resolve()), st.st_size, st.st_mtime_ns)
        except OSError:
            key = (str(p), None, None)
        if key not in _YAW_WARNED:
            _YAW_WARNED.add(key)
            i = int(outside[0])
            note = f"{path}: {len(outside)} row(s) (first at line {linenos[i]}: {ry[i]:g})"
            collectors = _yaw_collectors()
            if collectors:
                collectors[-1].append(note)
            else:
                from reidmot.log import get_logger

                get_logger(__name__).warning(f"{field} outside [-pi, pi) in {note}: normalised to [-pi, pi)")
    return wrapped


_YAW_LOCAL = threading.local()  # per thread: the open one_yaw_warning blocks


def _yaw_collectors() -> list[list[str]]:
    if not hasattr(_YAW_LOCAL, "stack"):
        _YAW_LOCAL.stack = []
    return _YAW_LOCAL.stack


@contextlib.contextmanager
def one_yaw_warning(field: str = "ry"):
    """Within the block, the files read with a yaw outside [−π, π) are named in one warning at its end (a run
    reads a folder of files: one line, not one per file). Only the first three files are spelled out."""
    notes: list[str] = []
    _yaw_collectors().append(notes)
    try:
        yield notes
    finally:
        _yaw_collectors().remove(notes)
        if notes:
            from reidmot.log import get_logger

            shown = "; ".join(notes[:3]) + (f"; and {len(notes) - 3} more file(s)" if len(notes) > 3 else "")
            get_logger(__name__).warning(f"{field} outside [-pi, pi) in {len(notes)} file(s), normalised to "
                                         f"[-pi, pi): {shown}")


def _group(path, rows: list[tuple[int, np.ndarray, float, str, np.ndarray, float, int]]):
    if rows:  # yaw wrapped to [-pi, pi), one warning per file when any was outside
        ry = normalise_yaw(path, [r[1][3] for r in rows], [r[6] for r in rows])
        for r, v in zip(rows, ry, strict=True):
            r[1][3] = v
    by_frame: dict[int, list] = {}
    for row in rows:
        by_frame.setdefault(row[0], []).append(row)
    frames = {}
    for f, rs in sorted(by_frame.items()):
        frames[f] = Detections3D(
            boxes=np.stack([r[1] for r in rs]),
            scores=np.array([r[2] for r in rs]),
            labels=np.array([r[3] for r in rs], dtype=object),
            boxes2d=np.stack([r[4] for r in rs]),
            alphas=np.array([r[5] for r in rs]),
            source=f"{path} frame {f}",
        )
    return SequenceDetections(frames, str(path))


def _check_box(path, lineno, hwl_xyz_ry: np.ndarray):
    names = ("h", "w", "l", "x", "y", "z", "ry")
    for name, v in zip(names, hwl_xyz_ry, strict=True):
        if not np.isfinite(v):
            raise DataFormatError(path, lineno, name, f"non-finite value {v}")
    for name, v in zip(names[:3], hwl_xyz_ry[:3], strict=True):
        if v <= 0:
            raise DataFormatError(path, lineno, name, f"box size must be > 0, got {v}")


def read_ab3dmot_detections(
    path,
    classes: Iterable[str] | None = ("Pedestrian",),
    min_score: float | None = None,
    max_frame: int | None = None,
) -> SequenceDetections:
    """Read one sequence's detections in AB3DMOT's 15-column comma-separated format.

    Args:
        path: the file (e.g. ``pointrcnn_Pedestrian/0001.txt``).
        classes: class names to keep (``None`` keeps all).
        min_score: drop detections with a lower score (``None`` keeps all).
        max_frame: if given, a frame index above it is an error (frames out of range).
    """
    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"detection file not found: {path}")
    keep = None if classes is None else set(classes)
    rows = []
    for lineno, tok in token_rows(path, (15,), "15 comma-separated columns", sep=","):
        vals = [parse_number(path, lineno, name, t, finite=False) for name, t in zip(AB3DMOT_COLUMNS, tok, strict=True)]
        frame = vals[0]
        if frame != int(frame) or frame < 0:
            raise DataFormatError(path, lineno, "frame", f"expected a non-negative integer, got {tok[0]!r}")
        if max_frame is not None and frame > max_frame:
            raise DataFormatError(path, lineno, "frame",
                                  f"frame {int(frame)} is beyond the sequence's last frame {max_frame}")
        tid = int(vals[1])
        if tid not in AB3DMOT_TYPES:
            raise DataFormatError(path, lineno, "type", f"expected 1, 2 or 3, got {tok[1]!r}")
        label = AB3DMOT_TYPES[tid]
        if not np.isfinite(vals[6]):
            raise DataFormatError(path, lineno, "score", f"non-finite value {tok[6]!r}")
        raw = np.array(vals[7:14])
        _check_box(path, lineno, raw)
        if keep is not None and label not in keep:
            continue
        if min_score is not None and vals[6] < min_score:
            continue
        rows.append((int(frame), boxes_from_kitti_hwlxyzr(raw)[0], vals[6], label, np.array(vals[2:6]), vals[14], lineno))
    return _group(path, rows)


KITTI_SCORE_COLUMNS = (
    "frame", "track_id", "type", "truncated", "occluded", "alpha", "x1", "y1", "x2", "y2",
    "h", "w", "l", "x", "y", "z", "ry", "score",
)


def read_kitti_detections(
    path,
    classes: Iterable[str] | None = ("Pedestrian",),
    min_score: float | None = None,
    max_frame: int | None = None,
) -> SequenceDetections:
    """Read detections in KITTI tracking label format with an 18th score column."""
    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"detection file not found: {path}")
    keep = None if classes is None else set(classes)
    rows = []
    for lineno, tok in token_rows(path, (18,), "18 space-separated columns (KITTI + score)"):
        label = tok[2]
        vals = {n: (t if n == "type" else parse_number(path, lineno, n, t, finite=False))
                for n, t in zip(KITTI_SCORE_COLUMNS, tok, strict=True)}
        frame = vals["frame"]
        if frame != int(frame) or frame < 0:
            raise DataFormatError(path, lineno, "frame", f"expected a non-negative integer, got {tok[0]!r}")
        if max_frame is not None and frame > max_frame:
            raise DataFormatError(path, lineno, "frame",
                                  f"frame {int(frame)} is beyond the sequence's last frame {max_frame}")
        raw = np.array([vals[k] for k in ("h", "w", "l", "x", "y", "z", "ry")])
        if not np.isfinite(vals["score"]):
            raise DataFormatError(path, lineno, "score", f"non-finite value {tok[17]!r}")
        if label == "DontCare":
            continue
        _check_box(path, lineno, raw)
        if keep is not None and label not in keep:
            continue
        if min_score is not None and vals["score"] < min_score:
            continue
        rows.append((int(frame), boxes_from_kitti_hwlxyzr(raw)[0], vals["score"], label,
                     np.array([vals[k] for k in ("x1", "y1", "x2", "y2")]), vals["alpha"], lineno))
    return _group(path, rows)


def read_detections(path, **kwargs) -> SequenceDetections:
    """Read a detection file, choosing the format from its first data line (commas → AB3DMOT)."""
    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"detection file not found: {path}")
    with open(path) as fh:
        for line in fh:
            if line.strip() and not line.startswith("#"):
                if "," in line:
                    return read_ab3dmot_detections(path, **kwargs)
                return read_kitti_detections(path, **kwargs)
    return SequenceDetections({}, str(path))


SCORE_SCALE_HEADER = "# score_scale:"


def read_score_scale_header(path) -> str | None:
    """The scale a detection file declares in a leading ``# score_scale: logit|probability`` line, else ``None``."""
    with open(path) as fh:
        for lineno, line in enumerate(fh, 1):
            text = line.strip()
            if not text:
                continue
            if not text.startswith("#"):
                return None
            if text.startswith(SCORE_SCALE_HEADER):
                value = text[len(SCORE_SCALE_HEADER):].strip()
                if value not in ("logit", "probability"):
                    raise DataFormatError(path, lineno, "score_scale", f"expected logit or probability, got {value!r}")
                return value
    return None


def write_ab3dmot_detections(path, detections: SequenceDetections | dict[int, Detections3D],
                             score_scale: str | None = None) -> None:
    """Write detections in AB3DMOT's 15-column format, atomically. ``score_scale`` (``logit`` / ``probability``:
    what the written scores are) is declared in a leading ``# score_scale:`` comment line that the readers skip and
    ``reidmot run`` reads."""
    from reidmot.data.atomic import atomic_write_text

    frames = detections.frames if isinstance(detections, SequenceDetections) else detections
    lines = [] if score_scale is None else [f"{SCORE_SCALE_HEADER} {score_scale}"]
    if score_scale not in (None, "logit", "probability"):
        raise ValueError(f"score_scale={score_scale!r}: expected logit or probability")
    for f in sorted(frames):
        d = frames[f]
        for i in range(len(d)):
            x, y, z, ry, l, w, h = d.boxes[i]
            tid = AB3DMOT_TYPE_IDS.get(str(d.labels[i]), 1)
            b2 = np.nan_to_num(d.boxes2d[i], nan=-1.0)
            alpha = 0.0 if not np.isfinite(d.alphas[i]) else d.alphas[i]
            lines.append(
                f"{f},{tid},{b2[0]:.4f},{b2[1]:.4f},{b2[2]:.4f},{b2[3]:.4f},{d.scores[i]:.6f},"
                f"{h:.4f},{w:.4f},{l:.4f},{x:.4f},{y:.4f},{z:.4f},{ry:.4f},{alpha:.4f}"
            )
    atomic_write_text(path, "\n".join(lines) + ("\n" if lines else ""))


# --- several classes in one run (issue 15, perclass) ---
def detection_folders(detections, classes: Iterable[str] | None) -> dict[Path, tuple[str, ...] | None]:
    """Which folder holds which classes' detection files (``<seq>.txt`` each).

    ``detections`` is one of
      * a folder with ``<seq>.txt`` files: every class is read from it (today's layout);
      * a parent folder without ``.txt`` files whose subfolders end in ``_<Class>`` (AB3DMOT's
        ``pointrcnn_Car``, ``pointrcnn_Pedestrian``, ``pointrcnn_Cyclist``): each class from its subfolder;
      * a comma-separated list of folders, each ``Class=DIR`` or a folder ending in ``_<Class>``.

    Returns ``{folder: classes to keep from it}`` (``None``: all). Raises ``FileNotFoundError`` /
    ``ValueError`` naming the missing folder or class before any work starts.
    """
    text = str(detections)
    wanted = None if classes is None else tuple(classes)
    if "," in text or "=" in text:
        out: dict[Path, list[str]] = {}
        for item in (s.strip() for s in text.split(",")):
            if not item:
                continue
            if "=" in item:
                cls, folder = (s.strip() for s in item.split("=", 1))
            else:
                folder = item
                cls = next((c for c in (wanted or ()) if Path(folder).name.endswith(f"_{c}")), None)
                if cls is None:
                    raise ValueError(f"--detections {item}: cannot tell its class (name it Class=DIR or end the "
                                     f"folder name in _<Class>, one of {', '.join(wanted or ())})")
            if wanted is not None and cls not in wanted:
                raise ValueError(f"--detections {item}: class {cls!r} is not among the tracked classes "
                                 f"{', '.join(wanted)}")
            p = Path(folder)
            if not p.is_dir():
                raise FileNotFoundError(f"detection folder not found: {p} (class {cls})")
            out.setdefault(p, []).append(cls)
        missing = [c for c in (wanted or ()) if not any(c in v for v in out.values())]
        if missing:
            raise ValueError(f"--detections {text}: no folder for class(es) {', '.join(missing)}")
        return {p: tuple(v) for p, v in out.items()}
    p = Path(text)
    if not p.is_dir():
        raise FileNotFoundError(f"detection folder not found: {p}")
    if any(p.glob("*.txt")) or wanted is None:
        return {p: wanted}
    out = {}
    for c in wanted:
        subs = sorted(q for q in p.iterdir() if q.is_dir() and q.name.endswith(f"_{c}"))
        if len(subs) != 1:
            found = "none" if not subs else ", ".join(q.name for q in subs)
            raise FileNotFoundError(f"{p}: no <seq>.txt files and not exactly one subfolder *_{c} for class {c} "
                                    f"(found {found})")
        out[subs[0]] = (c,)
    return out


def merge_sequence_detections(parts: list[SequenceDetections], path: str = "") -> SequenceDetections:
    """The detections of several files of one sequence (e.g. one per class), frame by frame, in order."""
    if len(parts) == 1:
        return parts[0]
    frames: dict[int, Detections3D] = {}
    for f in sorted({f for p in parts for f in p.frames}):
        ds = [p.frames[f] for p in parts if f in p.frames]
        frames[f] = ds[0] if len(ds) == 1 else Detections3D(
            boxes=np.concatenate([d.boxes for d in ds]),
            scores=np.concatenate([d.scores for d in ds]),
            labels=np.concatenate([d.labels for d in ds]),
            boxes2d=np.concatenate([d.boxes2d for d in ds]),
            alphas=np.concatenate([d.alphas for d in ds]),
            source=f"{path} frame {f}",
        )
    return SequenceDetections(frames, path or " + ".join(p.path for p in parts))
