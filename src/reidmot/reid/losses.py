"""Training losses: batch-hard triplet loss (Hermans et al. 2017) and cross-entropy, summed as in the paper.

``L_total = L_ce + L_triplet`` (paper Eq. 2). The triplet term works on the L2-normalised embeddings
``f_norm`` with Euclidean distances (``||a - b|| = sqrt(2 - 2 a·b)`` for unit vectors, so distances lie in
[0, 2]); for every anchor the hardest positive (farthest same-identity sample) and the hardest negative (closest
other-identity sample) of the batch are mined, and ``relu(d_ap - d_an + margin)`` is averaged over the anchors
that have both.
"""

from __future__ import annotations

import torch
import torch.nn.functional as F


def pairwise_euclidean(x: torch.Tensor) -> torch.Tensor:
    """``(B, B)`` Euclidean distances between rows of ``x`` (numerically safe square root)."""
    sq = (x * x).sum(dim=1, keepdim=True)
    d2 = (sq + sq.T - 2.0 * (x @ x.T)).clamp_min(1e-12)
    return d2.sqrt()


def batch_hard_triplet_loss(embeddings: torch.Tensor, labels: torch.Tensor, margin: float = 1.0) -> torch.Tensor:
    """Batch-hard triplet loss; ``margin`` in distance units (paper: 1.0; strong baseline: 0.3)."""
    d = pairwise_euclidean(embeddings.float())
    same = labels[:, None] == labels[None, :]
    eye = torch.eye(len(labels), dtype=torch.bool, device=labels.device)
    pos_mask = same & ~eye
    neg_mask = ~same
    valid = pos_mask.any(dim=1) & neg_mask.any(dim=1)
    if not bool(valid.any()):
        return embeddings.sum() * 0.0
    d_ap = torch.where(pos_mask, d, torch.full_like(d, -1.0)).amax(dim=1)
    d_an = torch.where(neg_mask, d, torch.full_like(d, float("inf"))).amin(dim=1)
    return F.relu(d_ap - d_an + margin)[valid].mean()


class ReIDLoss(torch.nn.Module):
    """``ce_weight · CE(logits, y) + triplet_weight · triplet(f_norm, y)``; returns (total, parts dict)."""

    def __init__(self, margin: float = 1.0, label_smoothing: float = 0.0, ce_weight: float = 1.0, triplet_weight: float = 1.0):
        super().__init__()
        self.margin, self.label_smoothing = float(margin), float(label_smoothing)
        self.ce_weight, self.triplet_weight = float(ce_weight), float(triplet_weight)

    def forward(self, f_norm: torch.Tensor, logits: torch.Tensor, labels: torch.Tensor):
        ce = F.cross_entropy(logits.float(), labels, label_smoothing=self.label_smoothing)
        tri = batch_hard_triplet_loss(f_norm, labels, self.margin)
        total = self.ce_weight * ce + self.triplet_weight * tri
        acc = (logits.argmax(dim=1) == labels).float().mean()
        return total, {"ce": ce.detach(), "triplet": tri.detach(), "acc": acc.detach()}
