"""PointPillars losses (OpenPCDet's ``AnchorHeadTemplate``).

* classification: sigmoid focal loss (α = 0.25, γ = 2) over all non-ignored anchors, one-hot targets
  without the background column, normalised by the number of positives;
* box: weighted smooth-L1 (β = 1/9) on the 7 residuals of positive anchors, with the heading residual
  replaced by the sin-difference ``sin(a - b) = sin a cos b - cos a sin b``;
* direction: softmax cross-entropy over ``num_dir_bins`` bins of ``limit_period(heading - dir_offset, 0, 2π)``.

Each term is summed over anchors and divided by the batch size, then weighted (1 / 2 / 0.2 by default).
"""

from __future__ import annotations

import math

import torch
from torch.nn import functional as F

from reidmot.detection.config import PointPillarsConfig, limit_period


def sigmoid_focal_loss(logits: torch.Tensor, targets: torch.Tensor, alpha: float, gamma: float) -> torch.Tensor:
    """Element-wise focal loss; ``logits`` and one-hot ``targets`` of the same shape."""
    p = torch.sigmoid(logits)
    alpha_w = targets * alpha + (1 - targets) * (1 - alpha)
    pt = targets * (1.0 - p) + (1.0 - targets) * p
    bce = F.binary_cross_entropy_with_logits(logits, targets, reduction="none")
    return alpha_w * pt.pow(gamma) * bce


def smooth_l1(diff: torch.Tensor, beta: float) -> torch.Tensor:
    a = diff.abs()
    return torch.where(a < beta, 0.5 * a * a / beta, a - 0.5 * beta)


def add_sin_difference(pred: torch.Tensor, target: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
    """Replace the heading residual (index 6) by ``sin(p)cos(t)`` and ``cos(p)sin(t)``."""
    p6, t6 = pred[..., 6:7], target[..., 6:7]
    pred = torch.cat([pred[..., :6], torch.sin(p6) * torch.cos(t6)], dim=-1)
    target = torch.cat([target[..., :6], torch.cos(p6) * torch.sin(t6)], dim=-1)
    return pred, target


def direction_targets(anchors: torch.Tensor, box_targets: torch.Tensor, cfg: PointPillarsConfig) -> torch.Tensor:
    """Direction bin of the ground-truth heading ``anchor heading + residual`` (``(B, N)`` long)."""
    rot = box_targets[..., 6] + anchors[..., 6]
    period = 2 * math.pi / cfg.num_dir_bins
    off = limit_period(rot - cfg.dir_offset, 0.0, 2 * math.pi)
    return torch.floor(off / period).long().clamp(0, cfg.num_dir_bins - 1)


def pointpillars_loss(
    cls_preds: torch.Tensor,
    box_preds: torch.Tensor,
    dir_preds: torch.Tensor,
    labels: torch.Tensor,
    box_targets: torch.Tensor,
    anchors: torch.Tensor,
    cfg: PointPillarsConfig,
) -> tuple[torch.Tensor, dict[str, float]]:
    """Total loss and its parts.

    Args:
        cls_preds / box_preds / dir_preds: ``(B, N, C)``, ``(B, N, 7)``, ``(B, N, bins)`` head outputs.
        labels: ``(B, N)`` long; > 0 positive class index, 0 background, −1 ignored.
        box_targets: ``(B, N, 7)`` residual targets (meaningful where positive).
        anchors: ``(N, 7)`` LiDAR anchors.
    """
    b = cls_preds.shape[0]
    cared = labels >= 0
    pos = labels > 0
    neg = labels == 0
    pos_norm = pos.sum(dim=1, keepdim=True).float().clamp_min(1.0)
    cls_w = (neg.float() + pos.float()) / pos_norm
    reg_w = pos.float() / pos_norm
    one_hot = torch.zeros((*labels.shape, cfg.num_classes + 1), dtype=cls_preds.dtype, device=cls_preds.device)
    one_hot.scatter_(-1, (labels * cared.long()).unsqueeze(-1), 1.0)
    one_hot = one_hot[..., 1:]
    cls_loss = (sigmoid_focal_loss(cls_preds, one_hot, cfg.focal_alpha, cfg.focal_gamma) * cls_w.unsqueeze(-1)).sum()
    cls_loss = cls_loss / b * cfg.cls_weight

    p, t = add_sin_difference(box_preds, box_targets)
    code_w = torch.tensor(cfg.code_weights, dtype=p.dtype, device=p.device)
    diff = torch.where(torch.isnan(t), torch.zeros_like(t), (p - t)) * code_w
    loc_loss = (smooth_l1(diff, cfg.smooth_l1_beta) * reg_w.unsqueeze(-1)).sum() / b * cfg.loc_weight

    dir_t = direction_targets(anchors.unsqueeze(0), box_targets, cfg)
    ce = F.cross_entropy(dir_preds.reshape(-1, cfg.num_dir_bins), dir_t.reshape(-1), reduction="none").view_as(reg_w)
    dir_loss = (ce * reg_w).sum() / b * cfg.dir_weight

    total = cls_loss + loc_loss + dir_loss
    parts = {
        "loss": float(total.detach()),
        "cls": float(cls_loss.detach()),
        "loc": float(loc_loss.detach()),
        "dir": float(dir_loss.detach()),
        "positives": float(pos.sum()) / b,
    }
    return total, parts
