"""The pedestrian PointPillars shipped inside the package, and the refusal of untrained detectors.

``SHIPPED_NAME`` (``"sim-pedestrian"``) may be given wherever a detector checkpoint path is expected
(``--checkpoint sim-pedestrian``, the ROS node's ``checkpoint`` parameter, ``PointPillarsDetector``); it
names ``weights/pedestrian_sim_small.pth`` (``.onnx`` beside it: the same network with its box decoding,
for :class:`~reidmot.detection.onnx_detector.OnnxPointPillarsDetector`, which needs no torch), trained by
``scripts/train_shipped_detector.sh`` with ``reidmot detect train`` on simulated LiDAR (seeds 500–539, disjoint
from every study and test seed). Its provenance (command, seeds, commit, held-out AP) is
``weights/pedestrian_sim_small.json``.

This module needs only the standard library (the command line resolves names before importing torch).
"""

from __future__ import annotations

import json
from collections.abc import Mapping
from pathlib import Path

SHIPPED_NAME = "sim-pedestrian"
WEIGHTS_DIR = Path(__file__).with_name("weights")
SHIPPED_CHECKPOINT = WEIGHTS_DIR / "pedestrian_sim_small.pth"
SHIPPED_PROVENANCE = WEIGHTS_DIR / "pedestrian_sim_small.json"
SHIPPED_ONNX = WEIGHTS_DIR / "pedestrian_sim_small.onnx"  # the same network + box decoding, for the torch-free path

UNTRAINED_HINT = (f"pass a trained checkpoint (the shipped pedestrian detector: --checkpoint {SHIPPED_NAME}; "
                  "OpenPCDet's pointpillar_7728.pth), or --allow-untrained for timing only")


class UntrainedDetectorError(ValueError):
    """A detector with random (never trained) weights was asked for without ``allow_untrained``."""


def resolve_checkpoint(checkpoint):
    """``SHIPPED_NAME`` → the packaged checkpoint's path; anything else unchanged."""
    if isinstance(checkpoint, str) and checkpoint == SHIPPED_NAME:
        if not SHIPPED_CHECKPOINT.is_file():
            raise FileNotFoundError(f"the shipped detector {SHIPPED_CHECKPOINT} is missing from this installation")
        return SHIPPED_CHECKPOINT
    return checkpoint


def shipped_provenance() -> dict:
    """The provenance record of the shipped checkpoint (command, seeds, commit, held-out evaluation)."""
    return json.loads(SHIPPED_PROVENANCE.read_text())


def tuned_output_min_score() -> float | None:
    """The tracker's ``output_min_score`` tuned for the shipped detector on its validation seeds (provenance
    ``tracker``), ``None`` when the record has none. Its scores are not PointRCNN's: the presets' 2.0 reports
    almost no tracks with it."""
    value = shipped_provenance().get("tracker", {}).get("output_min_score")
    return None if value is None else float(value)


def untrained_reason(checkpoint, ckpt: Mapping | None) -> str | None:
    """Why a detector built from ``checkpoint`` (as given) / ``ckpt`` (as read) has random weights, else ``None``.

    Random: no checkpoint at all, or a reidmot training checkpoint that never took an optimisation step
    (``global_step`` 0: saved before training). OpenPCDet checkpoints and bare state dicts are taken as they are.
    """
    if ckpt is None:
        return "PointPillars without a checkpoint has random weights: its detections are meaningless"
    meta = ckpt.get("reidmot")
    state = ckpt.get("model_state")
    if isinstance(meta, Mapping) and isinstance(state, Mapping) and "global_step" in state:
        step = state["global_step"]
        step = float(step.item() if hasattr(step, "item") else step)
        if step == 0:
            where = checkpoint if isinstance(checkpoint, (str, Path)) else "the checkpoint"
            return f"{where} was saved before any training step (global_step 0): its weights are random"
    return None


def shipped_detector(runtime: str = "auto", classes=("Pedestrian",), score_format: str = "probability",
                     threads: int | None = 1):
    """The shipped pedestrian detector.

    ``runtime``: ``"onnx"`` — :class:`~reidmot.detection.onnx_detector.OnnxPointPillarsDetector` (NumPy +
    onnxruntime, no torch); ``"torch"`` — :class:`~reidmot.detection.detector.PointPillarsDetector` (its
    ``auto`` network backend); ``"auto"`` — the ONNX one when onnxruntime is installed, else the torch one.
    """
    import importlib.util

    if runtime not in ("auto", "onnx", "torch"):
        raise ValueError(f"runtime must be auto, onnx or torch, got {runtime!r}")
    if runtime == "auto":
        runtime = "onnx" if importlib.util.find_spec("onnxruntime") is not None else "torch"
    if runtime == "onnx":
        from reidmot.detection.onnx_detector import OnnxPointPillarsDetector

        return OnnxPointPillarsDetector(SHIPPED_ONNX, classes=classes, score_format=score_format, threads=threads)
    if importlib.util.find_spec("torch") is None:
        raise ImportError("the shipped detector needs onnxruntime (pip install onnxruntime) or torch "
                          "(pip install 'reidmot[reid]')")
    from reidmot.detection.detector import PointPillarsDetector

    return PointPillarsDetector(checkpoint=SHIPPED_NAME, classes=classes, score_format=score_format, threads=threads)
