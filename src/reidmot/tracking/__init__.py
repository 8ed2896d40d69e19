"""Tracking: Kalman filter, appearance memory, association, tracker (NumPy/SciPy only: no torch)."""

from reidmot.tracking.config import PRESETS, TrackerConfig, get_preset, register_preset
from reidmot.tracking.multiclass import MultiClassTracker, build_tracker
from reidmot.tracking.tracker import Tracker, TrackOutput

__all__ = ["PRESETS", "MultiClassTracker", "TrackOutput", "Tracker", "TrackerConfig", "build_tracker", "get_preset",
           "register_preset"]
