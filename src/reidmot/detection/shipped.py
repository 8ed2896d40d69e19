"""The pedestrian PointPillars shipped inside the package, and the refusal of untrained detectors.

``SHIPPED_NAME`` (``"sim-pedestrian"``) may be given wherever a detector checkpoint path is expected
(``--checkpoint sim-pedestrian``, the ROS node's ``checkpoint`` parameter, ``PointPillarsDetector``); it
names ``weights/pedestrian_sim_small.pth``, trained by ``scripts/train_shipped_detector.sh`` with
``reidmot detect train`` on simulated LiDAR (seeds 500–539, disjoint from every study and test seed). Its
provenance (command, seeds, commit, held-out AP) is ``weights/pedestrian_sim_small.json``.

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


def shipped_detector(**kwargs):
    """A :class:`~reidmot.detection.detector.PointPillarsDetector` with the shipped pedestrian weights
    (keyword arguments are passed on: ``score_format``, ``backend``, ``threads``…; needs torch)."""
    from reidmot.detection.detector import PointPillarsDetector

    kwargs.setdefault("classes", ("Pedestrian",))
    return PointPillarsDetector(checkpoint=SHIPPED_NAME, **kwargs)
