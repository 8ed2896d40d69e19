"""Tracking: Kalman filter, appearance memory, association, tracker (NumPy/SciPy only: no torch)."""
