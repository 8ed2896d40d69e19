"""Readers and writers: KITTI tracking/object layouts, detection files, calibration, poses."""

from reidmot.data.calibration import parse_calibration, read_calibration, write_calibration
from reidmot.data.detections import (
    Detections3D,
    SequenceDetections,
    read_ab3dmot_detections,
    read_detections,
    read_kitti_detections,
    write_ab3dmot_detections,
)
from reidmot.data.errors import DataFormatError
from reidmot.data.kitti import KittiTracking, LabelTable, Sequence, read_labels, read_poses, read_seqmap

__all__ = [
    "DataFormatError",
    "Detections3D",
    "KittiTracking",
    "LabelTable",
    "Sequence",
    "SequenceDetections",
    "parse_calibration",
    "read_ab3dmot_detections",
    "read_calibration",
    "read_detections",
    "read_kitti_detections",
    "read_labels",
    "read_poses",
    "read_seqmap",
    "write_ab3dmot_detections",
    "write_calibration",
]
