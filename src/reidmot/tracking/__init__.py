"""Tracking: Kalman filter, appearance memory, association, tracker (NumPy/SciPy only: no torch).

The names below are imported on first use (PEP 562), so that ``reidmot.tracking.config`` (the command line's
presets) does not pull in SciPy through the tracker.
"""

from __future__ import annotations

import importlib

_EXPORTS = {
    "PRESETS": "reidmot.tracking.config", "TrackerConfig": "reidmot.tracking.config",
    "get_preset": "reidmot.tracking.config", "register_preset": "reidmot.tracking.config",
    "Tracker": "reidmot.tracking.tracker", "TrackOutput": "reidmot.tracking.tracker",
    "MultiClassTracker": "reidmot.tracking.multiclass", "build_tracker": "reidmot.tracking.multiclass",
    "ON_DEMAND_DEFAULT": "reidmot.tracking.config", "FrameEmbeddings": "reidmot.tracking.embeddings",
    "warm_up_tracker": "reidmot.tracking.warmup",
}

__all__ = ["ON_DEMAND_DEFAULT", "PRESETS", "FrameEmbeddings", "MultiClassTracker", "TrackOutput", "Tracker",
           "TrackerConfig", "build_tracker", "get_preset", "register_preset", "warm_up_tracker"]


def __getattr__(name: str):
    if name in _EXPORTS:
        return getattr(importlib.import_module(_EXPORTS[name]), name)
    raise AttributeError(f"module 'reidmot.tracking' has no attribute {name!r}")


def __dir__():
    return sorted(list(globals()) + list(_EXPORTS))
