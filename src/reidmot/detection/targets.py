"""Anchor target assignment (OpenPCDet's ``AxisAlignedTargetAssigner``, ``MATCH_HEIGHT: False``).

Each class's anchors are matched only to that class's ground truth by the *nearest* BEV IoU: boxes
are snapped to the closest axis-aligned orientation (0 or 90°) and compared as axis-aligned
rectangles in the LiDAR x–y plane. Per class, an anchor is

* positive if its best IoU ≥ ``matched_threshold``, or if it is the best anchor of some ground-truth box;
* negative (background, label 0) if its best IoU < ``unmatched_threshold``;
* ignored (label −1) otherwise.

Positives regress the residuals of their matched box (:func:`reidmot.detection.anchors.encode_boxes`).
"""

from __future__ import annotations

import math

import torch

from reidmot.detection.anchors import encode_boxes
from reidmot.detection.config import PointPillarsConfig, limit_period


def nearest_bev_iou(boxes_a: torch.Tensor, boxes_b: torch.Tensor) -> torch.Tensor:
    """Pairwise IoU ``(n, m)`` of LiDAR boxes snapped to the nearest axis-aligned orientation."""

    def aabb(b):
        rot = limit_period(b[:, 6], 0.5, math.pi).abs()
        swap = rot >= math.pi / 4
        dx = torch.where(swap, b[:, 4], b[:, 3])
        dy = torch.where(swap, b[:, 3], b[:, 4])
        return torch.stack([b[:, 0] - dx / 2, b[:, 1] - dy / 2, b[:, 0] + dx / 2, b[:, 1] + dy / 2], dim=1)

    a, b = aabb(boxes_a), aabb(boxes_b)
    lt = torch.maximum(a[:, None, :2], b[None, :, :2])
    rb = torch.minimum(a[:, None, 2:], b[None, :, 2:])
    wh = (rb - lt).clamp_min(0)
    inter = wh[..., 0] * wh[..., 1]
    area_a = (a[:, 2] - a[:, 0]) * (a[:, 3] - a[:, 1])
    area_b = (b[:, 2] - b[:, 0]) * (b[:, 3] - b[:, 1])
    return inter / (area_a[:, None] + area_b[None, :] - inter).clamp_min(1e-6)


def _assign_one_class(anchors: torch.Tensor, gt: torch.Tensor, cls_index: int, matched: float, unmatched: float):
    """Labels ``(n,)`` (``cls_index``, 0 or −1) and residual targets ``(n, 7)`` for one class's anchors."""
    n = anchors.shape[0]
    labels = torch.full((n,), -1, dtype=torch.long, device=anchors.device)
    targets = torch.zeros((n, 7), dtype=anchors.dtype, device=anchors.device)
    if gt.shape[0] == 0:
        labels[:] = 0
        return labels, targets
    overlap = nearest_bev_iou(anchors, gt)  # (n, m)
    a2g_max, a2g_arg = overlap.max(dim=1)
    g2a_max = overlap.max(dim=0).values
    g2a_max = torch.where(g2a_max == 0, torch.full_like(g2a_max, -1.0), g2a_max)
    forced = torch.nonzero(overlap == g2a_max[None, :])[:, 0]
    labels[a2g_max >= matched] = cls_index
    labels[a2g_max < unmatched] = 0
    labels[forced] = cls_index
    fg = labels > 0
    targets[fg] = encode_boxes(gt[a2g_arg[fg]], anchors[fg])
    return labels, targets


def assign_targets(
    anchors: torch.Tensor, gt_boxes: torch.Tensor, gt_labels: torch.Tensor, cfg: PointPillarsConfig
) -> tuple[torch.Tensor, torch.Tensor]:
    """Targets for one scan.

    Args:
        anchors: ``(ny, nx, num_classes, num_rot, 7)`` from :func:`generate_anchors`.
        gt_boxes: ``(m, 7)`` LiDAR boxes.
        gt_labels: ``(m,)`` 1-based class indices into ``cfg.class_names``.

    Returns:
        ``labels (N,)`` (class index ≥ 1 positive, 0 background, −1 ignored) and ``box_targets (N, 7)``,
        in the head's flattened anchor order ``(y, x, class, rotation)``.
    """
    ny, nx, nc, nr, _ = anchors.shape
    labels = torch.empty((ny, nx, nc, nr), dtype=torch.long, device=anchors.device)
    targets = torch.empty((ny, nx, nc, nr, 7), dtype=anchors.dtype, device=anchors.device)
    gt_boxes = gt_boxes.to(anchors)
    for c, acfg in enumerate(cfg.anchors):
        mask = gt_labels == c + 1
        lab, tgt = _assign_one_class(
            anchors[:, :, c].reshape(-1, 7), gt_boxes[mask], c + 1, acfg.matched_threshold, acfg.unmatched_threshold
        )
        labels[:, :, c] = lab.view(ny, nx, nr)
        targets[:, :, c] = tgt.view(ny, nx, nr, 7)
    return labels.reshape(-1), targets.reshape(-1, 7)
