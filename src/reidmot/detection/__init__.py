"""LiDAR detectors: the detector interface, precomputed detections, PointPillars (see docs/detection.md).

``Detector`` and ``PrecomputedDetections`` need only NumPy; the PointPillars names are imported
lazily because they need PyTorch (``OnnxPointPillarsDetector`` and ``shipped_detector`` need only onnxruntime).
"""

from reidmot.detection.base import Detector, PrecomputedDetections

_LAZY = {
    "PointPillarsDetector": "reidmot.detection.detector",
    "PointPillars": "reidmot.detection.pointpillars",
    "PointPillarsConfig": "reidmot.detection.config",
    "small_config": "reidmot.detection.config",
    "kitti_config": "reidmot.detection.config",
    "CheckpointMismatchError": "reidmot.detection.checkpoint",
    "load_weights": "reidmot.detection.checkpoint",
    "UntrainedDetectorError": "reidmot.detection.shipped",
    "SHIPPED_NAME": "reidmot.detection.shipped",
    "SHIPPED_CHECKPOINT": "reidmot.detection.shipped",
    "shipped_detector": "reidmot.detection.shipped",
    "OnnxPointPillarsDetector": "reidmot.detection.onnx_detector",
}


def __getattr__(name):
    if name in _LAZY:
        import importlib

        return getattr(importlib.import_module(_LAZY[name]), name)
    raise AttributeError(f"module 'reidmot.detection' has no attribute {name!r}")


__all__ = ["Detector", "PrecomputedDetections", *_LAZY]
