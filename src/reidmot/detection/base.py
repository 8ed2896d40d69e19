"""The detector interface and the detector that reads precomputed detection files.

A detector turns a KITTI tracking :class:`~reidmot.data.kitti.Sequence` into
:class:`~reidmot.data.detections.SequenceDetections` (boxes in the rectified camera frame). The
tracking pipeline only needs :meth:`Detector.detect_sequence`.
"""

from __future__ import annotations

from collections.abc import Iterable
from pathlib import Path
from typing import Protocol, runtime_checkable

from reidmot.data.detections import Detections3D, SequenceDetections, read_detections
from reidmot.data.kitti import Sequence


@runtime_checkable
class Detector(Protocol):
    """Anything that produces per-frame 3D detections for a sequence."""

    def detect_sequence(
        self, seq: Sequence, frames: Iterable[int] | None = None, progress: bool = True
    ) -> SequenceDetections:
        """Detections of ``frames`` (default: every frame of ``seq``), camera frame boxes."""
        ...


class PrecomputedDetections:
    """Detections read from ``<detections_dir>/<seq>.txt`` (AB3DMOT comma-separated or KITTI+score).

    Args:
        detections_dir: folder with one file per sequence (e.g. ``pointrcnn_Pedestrian``).
        classes: class names to keep (``None`` keeps all).
        min_score: drop detections scoring lower (``None`` keeps all).
    """

    def __init__(
        self, detections_dir, classes: Iterable[str] | None = ("Pedestrian",), min_score: float | None = None
    ):
        self.detections_dir = Path(detections_dir)
        if not self.detections_dir.is_dir():
            raise FileNotFoundError(f"detections folder not found: {self.detections_dir}")
        self.classes = None if classes is None else tuple(classes)
        self.min_score = min_score

    def path_for(self, seq_name: str) -> Path:
        return self.detections_dir / f"{seq_name}.txt"

    def detect_sequence(
        self, seq: Sequence, frames: Iterable[int] | None = None, progress: bool = True
    ) -> SequenceDetections:
        path = self.path_for(seq.name)
        dets = read_detections(path, classes=self.classes, min_score=self.min_score)
        if frames is None:
            return dets
        wanted = {int(f) for f in frames}
        return SequenceDetections({f: d for f, d in dets.frames.items() if f in wanted}, dets.path)

    def __repr__(self) -> str:
        return (
            f"PrecomputedDetections({str(self.detections_dir)!r}, classes={self.classes}, "
            f"min_score={self.min_score})"
        )


__all__ = ["Detections3D", "Detector", "PrecomputedDetections"]
