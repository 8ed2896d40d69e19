"""Tracking: Kalman filter, appearance memory, association, tracker (NumPy/SciPy only: no torch)."""

from reidmot.tracking.config import PRESETS, TrackerConfig, get_preset, register_preset
from reidmot.tracking.tracker import Tracker, TrackOutput

__all__ = ["PRESETS", "TrackOutput", "Tracker", "TrackerConfig", "get_preset", "register_preset"]
