"""Anchors and the residual box coder of PointPillars (OpenPCDet's ``AnchorGenerator``/``ResidualCoder``).

LiDAR boxes are ``[x, y, z, dx, dy, dz, heading]``: gravity centre in metres (x forward, y left,
z up), sizes (length along the heading, width, height) in metres, heading in radians about +z
(0 = facing +x).

Anchor layout: ``(ny, nx, num_classes, num_rotations, 7)``, flattened in that order, which is the
order of the head's output channels (``anchor * num_classes + class`` for the classification map).
"""

from __future__ import annotations

import torch

from reidmot.detection.config import PointPillarsConfig


def generate_anchors(cfg: PointPillarsConfig, device=None, dtype=torch.float32) -> torch.Tensor:
    """All anchors, ``(ny, nx, num_classes, num_rot, 7)`` LiDAR boxes (gravity centres).

    As OpenPCDet with ``align_center: False``: anchor centres run from ``x_min`` to ``x_max``
    inclusive in ``nx`` steps (and likewise for y); z is ``bottom_height + dz / 2``.
    Every class must have the same number of rotations.
    """
    nrot = {len(a.rotations) for a in cfg.anchors}
    if len(nrot) != 1:
        raise ValueError("all anchor classes must have the same number of rotations")
    r = cfg.point_cloud_range
    nx, ny = cfg.feature_map_size
    xs = (
        torch.linspace(r[0], r[3], nx, dtype=torch.float64)
        if nx > 1
        else torch.tensor([r[0]], dtype=torch.float64)
    )
    ys = (
        torch.linspace(r[1], r[4], ny, dtype=torch.float64)
        if ny > 1
        else torch.tensor([r[1]], dtype=torch.float64)
    )
    per_class = []
    for a in cfg.anchors:
        rots = torch.tensor(a.rotations, dtype=torch.float64)
        nr = rots.shape[0]
        gy, gx = torch.meshgrid(ys, xs, indexing="ij")  # (ny, nx)
        base = torch.zeros((ny, nx, nr, 7), dtype=torch.float64)
        base[..., 0] = gx[..., None]
        base[..., 1] = gy[..., None]
        base[..., 2] = a.bottom_height + a.size[2] / 2.0
        base[..., 3] = a.size[0]
        base[..., 4] = a.size[1]
        base[..., 5] = a.size[2]
        base[..., 6] = rots
        per_class.append(base)
    anchors = torch.stack(per_class, dim=2)  # (ny, nx, C, R, 7)
    return anchors.to(device=device, dtype=dtype)


def encode_boxes(boxes: torch.Tensor, anchors: torch.Tensor) -> torch.Tensor:
    """Residuals of ground-truth ``boxes`` w.r.t. ``anchors`` (both ``(..., 7)``).

    ``dx = (x_g - x_a) / d_a`` with ``d_a = sqrt(dx_a² + dy_a²)`` (same for y), ``dz = (z_g - z_a) / dz_a``,
    log size ratios, and the raw heading difference ``r_g - r_a``.
    """
    a = anchors.clone()
    g = boxes.clone()
    a[..., 3:6] = torch.clamp_min(a[..., 3:6], 1e-5)
    g[..., 3:6] = torch.clamp_min(g[..., 3:6], 1e-5)
    diag = torch.sqrt(a[..., 3] ** 2 + a[..., 4] ** 2)
    return torch.stack(
        [
            (g[..., 0] - a[..., 0]) / diag,
            (g[..., 1] - a[..., 1]) / diag,
            (g[..., 2] - a[..., 2]) / a[..., 5],
            torch.log(g[..., 3] / a[..., 3]),
            torch.log(g[..., 4] / a[..., 4]),
            torch.log(g[..., 5] / a[..., 5]),
            g[..., 6] - a[..., 6],
        ],
        dim=-1,
    )


def decode_boxes(codes: torch.Tensor, anchors: torch.Tensor) -> torch.Tensor:
    """Inverse of :func:`encode_boxes`: residuals ``(..., 7)`` → LiDAR boxes ``(..., 7)``."""
    diag = torch.sqrt(anchors[..., 3] ** 2 + anchors[..., 4] ** 2)
    return torch.stack(
        [
            codes[..., 0] * diag + anchors[..., 0],
            codes[..., 1] * diag + anchors[..., 1],
            codes[..., 2] * anchors[..., 5] + anchors[..., 2],
            torch.exp(codes[..., 3]) * anchors[..., 3],
            torch.exp(codes[..., 4]) * anchors[..., 4],
            torch.exp(codes[..., 5]) * anchors[..., 5],
            codes[..., 6] + anchors[..., 6],
        ],
        dim=-1,
    )
