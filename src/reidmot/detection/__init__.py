"""LiDAR detectors: the detector interface, precomputed detections, PointPillars."""
