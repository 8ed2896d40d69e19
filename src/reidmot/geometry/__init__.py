"""Boxes, frames, 3D IoU/GIoU and projection (NumPy; the box overlaps also have numba kernels)."""

from reidmot.geometry.boxes import (
    BOX_FIELDS,
    bev_corners,
    box_corners,
    box_volume,
    boxes_from_kitti_hwlxyzr,
    boxes_to_kitti_hwlxyzr,
    wrap_angle,
)
from reidmot.geometry.frames import Calibration, project_points, transform_boxes
from reidmot.geometry.iou import bev_iou, box3d_giou, box3d_iou, center_distance
from reidmot.geometry.projection import project_boxes_to_image

__all__ = [
    "BOX_FIELDS",
    "box_corners",
    "box_volume",
    "boxes_from_kitti_hwlxyzr",
    "boxes_to_kitti_hwlxyzr",
    "bev_corners",
    "wrap_angle",
    "box3d_giou",
    "box3d_iou",
    "bev_iou",
    "center_distance",
    "project_boxes_to_image",
    "project_points",
    "Calibration",
    "transform_boxes",
]
