"""KITTI tracking result files: one per sequence, rows
``frame id type truncated occluded alpha x1 y1 x2 y2 h w l x y z ry score``
(boxes in the rectified camera frame, ``(x, y, z)`` the bottom centre; 2D boxes in pixels).
"""

from __future__ import annotations

from collections.abc import Iterable
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from reidmot.data.atomic import atomic_write_text
from reidmot.data.errors import DataFormatError, parse_number, token_rows
from reidmot.data.kitti import LABEL_COLUMNS


@dataclass
class ResultRow:
    frame: int
    track_id: int
    label: str
    alpha: float
    box2d: np.ndarray  # x1 y1 x2 y2
    box: np.ndarray  # x y z ry l w h
    score: float

    def format(self) -> str:
        x, y, z, ry, l, w, h = (float(v) for v in self.box)
        b2 = [(-1.0 if not np.isfinite(v) else float(v)) for v in self.box2d]
        alpha = self.alpha if np.isfinite(self.alpha) else -10.0
        return (
            f"{self.frame} {self.track_id} {self.label} 0 0 {alpha:.6f} "
            f"{b2[0]:.4f} {b2[1]:.4f} {b2[2]:.4f} {b2[3]:.4f} "
            f"{h:.6f} {w:.6f} {l:.6f} {x:.6f} {y:.6f} {z:.6f} {ry:.6f} {self.score:.6f}"
        )


def rows_from_tracks(frame: int, tracks) -> list[ResultRow]:
    """Result rows for the :class:`~reidmot.tracking.tracker.TrackOutput` list of one frame."""
    return [ResultRow(frame, t.track_id, t.label, t.alpha, t.box2d, t.box, t.score) for t in tracks]


def filter_by_mean_score(rows: list[ResultRow], min_mean_score: float | None) -> list[ResultRow]:
    """AB3DMOT's post-processing: drop every row of tracks whose mean row score is below the threshold."""
    if min_mean_score is None or not rows:
        return rows
    sums: dict[int, list[float]] = {}
    for r in rows:
        s = sums.setdefault(r.track_id, [0.0, 0])
        s[0] += r.score
        s[1] += 1
    keep = {tid for tid, (s, n) in sums.items() if s / n >= min_mean_score}
    return [r for r in rows if r.track_id in keep]


def drop_rows_without_box2d(rows: Iterable[ResultRow]) -> list[ResultRow]:
    """Rows whose 2D box is unknown cannot be scored by a 2D-box evaluator; drop them."""
    return [r for r in rows if np.all(np.isfinite(r.box2d))]


def write_tracking_results(path, rows: Iterable[ResultRow]) -> Path:
    """Write one sequence's rows atomically, sorted by frame then track id."""
    rows = sorted(rows, key=lambda r: (r.frame, r.track_id))
    text = "".join(r.format() + "\n" for r in rows)
    return atomic_write_text(path, text)


def _result_row_numbers(path, lineno: int, tok: list[str], non_negative: bool = False) -> list[float]:
    """The numbers of one result row (the type column reads 0.0); frame and track id must be integers
    (a ``3.7`` frame is an error naming file, line and field, never truncated to 3), ``>= 0`` with
    ``non_negative`` (label files, which this reader also shows, have track id -1 for DontCare)."""
    names = (*LABEL_COLUMNS, "score")
    v = [0.0 if i == 2 else parse_number(path, lineno, names[i], t) for i, t in enumerate(tok)]
    for i in (0, 1):
        if v[i] != int(v[i]) or (non_negative and v[i] < 0):
            kind = "a non-negative integer" if non_negative else "an integer"
            raise DataFormatError(path, lineno, names[i], f"expected {kind}, got {tok[i]!r}")
    return v


def read_tracking_results(path) -> list[ResultRow]:
    """Read a KITTI tracking result file (17 or 18 columns)."""
    path = Path(path)
    out = []
    for lineno, tok in token_rows(path, (17, 18), "17 or 18 columns"):
        v = _result_row_numbers(path, lineno, tok)
        h, w, l, x, y, z, ry = v[10:17]
        out.append(ResultRow(int(v[0]), int(v[1]), tok[2], v[5], np.array(v[6:10]),
                             np.array([x, y, z, ry, l, w, h]), v[17] if len(tok) == 18 else 1.0))
    return out


def validate_tracking_results(path, num_frames: int | None = None) -> int:
    """Check a result file before an evaluator reads it; returns its number of rows.

    Every row is parsed as :func:`read_tracking_results` parses it (17 or 18 columns, numbers where numbers belong:
    a :class:`~reidmot.data.errors.DataFormatError` names file, line and field), frames and track ids must be
    non-negative integers, frames below ``num_frames``, and the file must end with a newline: a last line
    without one is a cut-off write (this project's writer always ends a row with a newline).
    """
    path = Path(path)
    with open(path, "rb") as fh:
        data = fh.read()
    if data and not data.endswith(b"\n"):
        last = data.count(b"\n") + 1
        raise DataFormatError(path, last, None, "the last line has no newline: the file was cut off while written")
    rows = 0
    for lineno, tok in token_rows(path, (17, 18), "17 or 18 columns"):
        frame = _result_row_numbers(path, lineno, tok, non_negative=True)[0]
        if num_frames is not None and frame >= num_frames:
            raise DataFormatError(path, lineno, "frame", f"frame {tok[0]} is beyond the sequence's last frame "
                                                         f"{num_frames - 1}")
        rows += 1
    return rows
