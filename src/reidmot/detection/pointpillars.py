"""PointPillars (Lang et al., 2019) in plain PyTorch, module-for-module as OpenPCDet builds it.

Parameter names match OpenPCDet's ``PointPillar`` so that ``pointpillar_7728.pth`` loads strictly:

* ``vfe.pfn_layers.0.linear`` (Linear 10 → 64, no bias), ``vfe.pfn_layers.0.norm`` (BatchNorm1d);
* ``backbone_2d.blocks.<i>.<j>`` (ZeroPad2d, strided Conv2d, BN, ReLU, then 3×3 Conv/BN/ReLU triples);
* ``backbone_2d.deblocks.<i>.<j>`` (ConvTranspose2d, BN, ReLU);
* ``dense_head.conv_cls`` / ``conv_box`` / ``conv_dir_cls`` (1×1 convs);
* the ``global_step`` buffer of OpenPCDet's ``Detector3DTemplate``.

Frames: pillar features are in the LiDAR frame (x forward, y left, z up, metres). The BEV pseudo-image
is ``(B, C, ny, nx)``: rows follow +y, columns follow +x, cell ``(0, 0)`` at the range's minimum corner.
"""

from __future__ import annotations

import math

import torch
from torch import nn
from torch.nn import functional as F

from reidmot.detection.anchors import decode_boxes, generate_anchors
from reidmot.detection.config import PointPillarsConfig, limit_period
from reidmot.detection.pillars import Pillars


class PFNLayer(nn.Module):
    """Linear (no bias) → BatchNorm1d (eps 1e-3, momentum 0.01) → ReLU → max over the pillar's points."""

    def __init__(self, in_channels: int, out_channels: int, last_layer: bool = True):
        super().__init__()
        self.last_layer = last_layer
        if not last_layer:
            out_channels = out_channels // 2
        self.linear = nn.Linear(in_channels, out_channels, bias=False)
        self.norm = nn.BatchNorm1d(out_channels, eps=1e-3, momentum=0.01)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        x = self.linear(x)
        x = self.norm(x.permute(0, 2, 1)).permute(0, 2, 1)
        x = F.relu(x)
        x_max = torch.max(x, dim=1, keepdim=True)[0]
        if self.last_layer:
            return x_max
        return torch.cat([x, x_max.expand_as(x)], dim=2)

    def forward_packed(self, x: torch.Tensor, pillar: torch.Tensor, num_pillars: int, num_slots: int,
                       has_padding: torch.Tensor) -> torch.Tensor:
        """Exactly :meth:`forward` of the last layer, computed on the real points only.

        The zero-padded slots of the dense ``(P, num_slots, C)`` input all map to the same value
        ``relu(BN(0))``; their contribution to the BatchNorm statistics (training mode) and to the
        max is added analytically, so the result and the running statistics equal the dense path's.

        Args:
            x: ``(M, C_in)`` features of the real points; ``pillar``: ``(M,)`` their pillar indices.
            num_pillars / num_slots: the dense shape ``(P, S)`` being emulated.
            has_padding: ``(P,)`` bool, pillars with fewer than ``S`` points.
        """
        if not self.last_layer:
            raise ValueError("the packed path supports a single (last) PFN layer only")
        y = self.linear(x)  # (M, C)
        bn = self.norm
        n_total = num_pillars * num_slots
        if self.training:
            mean = y.sum(0) / n_total
            var = (((y - mean) ** 2).sum(0) + (n_total - y.shape[0]) * mean**2) / n_total
            with torch.no_grad():
                m = bn.momentum
                bn.running_mean.mul_(1 - m).add_(m * mean.detach())
                bn.running_var.mul_(1 - m).add_(m * var.detach() * n_total / max(n_total - 1, 1))
                bn.num_batches_tracked += 1
        else:
            mean, var = bn.running_mean, bn.running_var
        scale = bn.weight / torch.sqrt(var + bn.eps)
        shift = bn.bias - mean * scale
        y = F.relu(y * scale + shift)
        pad = F.relu(shift)  # the value of every padded slot
        init = torch.where(has_padding[:, None], pad[None, :].expand(num_pillars, -1),
                           torch.full_like(pad, float("-inf"))[None, :].expand(num_pillars, -1))
        idx = pillar[:, None].expand(-1, y.shape[1])
        return init.scatter_reduce(0, idx, y, reduce="amax", include_self=True).unsqueeze(1)


class PillarVFE(nn.Module):
    """Pillar feature net: 10 features per point → ``pfn_filters[-1]`` per pillar.

    Per point: ``x, y, z, r``, the offset to the arithmetic mean of the pillar's points (3) and the
    offset to the pillar's centre (3; z relative to the centre of the z range). Padding slots are
    zeroed after the offsets are computed (as in OpenPCDet), then pass through the PFN like real points.
    """

    def __init__(self, cfg: PointPillarsConfig):
        super().__init__()
        self.voxel_size = tuple(float(v) for v in cfg.voxel_size)
        r = cfg.point_cloud_range
        self.offsets = tuple(self.voxel_size[i] / 2 + r[i] for i in range(3))
        channels = [cfg.num_point_features + 6, *cfg.pfn_filters]
        self.pfn_layers = nn.ModuleList(
            PFNLayer(channels[i], channels[i + 1], last_layer=(i == len(channels) - 2))
            for i in range(len(channels) - 1)
        )
        self.out_channels = channels[-1]
        #: use the packed (real points only) computation when the pillars carry it; same result
        self.packed = True

    def forward(self, pillars: Pillars) -> torch.Tensor:
        if self.packed and pillars.point_pillar is not None and len(self.pfn_layers) == 1:
            return self._forward_packed(pillars)
        return self._forward_dense(pillars)

    def _forward_packed(self, pillars: Pillars) -> torch.Tensor:
        pts_dense = pillars.points
        p, s = pts_dense.shape[0], pts_dense.shape[1]
        idx, slot = pillars.point_pillar, pillars.point_slot
        pts = pts_dense[idx, slot]  # (M, C)
        num = pillars.num_points.to(pts.dtype).clamp_min(1)
        sums = pts.new_zeros((p, 3)).index_add_(0, idx, pts[:, :3])
        mean = (sums / num[:, None])[idx]
        coords = pillars.coords.to(pts.dtype)[idx]
        vx, vy, vz = self.voxel_size
        ox, oy, oz = self.offsets
        centre = torch.stack([coords[:, 3] * vx + ox, coords[:, 2] * vy + oy, coords[:, 1] * vz + oz], dim=1)
        feats = torch.cat([pts, pts[:, :3] - mean, pts[:, :3] - centre], dim=1)
        has_padding = pillars.num_points < s
        return self.pfn_layers[0].forward_packed(feats, idx, p, s, has_padding).squeeze(1)

    def _forward_dense(self, pillars: Pillars) -> torch.Tensor:
        pts = pillars.points
        num = pillars.num_points.to(pts.dtype).clamp_min(1).view(-1, 1, 1)
        coords = pillars.coords.to(pts.dtype)
        mean = pts[:, :, :3].sum(dim=1, keepdim=True) / num
        f_cluster = pts[:, :, :3] - mean
        vx, vy, vz = self.voxel_size
        ox, oy, oz = self.offsets
        f_center = torch.stack(
            [
                pts[:, :, 0] - (coords[:, 3:4] * vx + ox),
                pts[:, :, 1] - (coords[:, 2:3] * vy + oy),
                pts[:, :, 2] - (coords[:, 1:2] * vz + oz),
            ],
            dim=2,
        )
        feats = torch.cat([pts, f_cluster, f_center], dim=-1)
        slots = torch.arange(pts.shape[1], device=pts.device).view(1, -1)
        mask = (slots < pillars.num_points.view(-1, 1)).unsqueeze(-1).to(pts.dtype)
        feats = feats * mask
        for pfn in self.pfn_layers:
            feats = pfn(feats)
        return feats.squeeze(1)  # (P, C)


def scatter_to_bev(
    features: torch.Tensor, coords: torch.Tensor, batch_size: int, nx: int, ny: int
) -> torch.Tensor:
    """Scatter pillar features ``(P, C)`` at ``coords (P, 4) (b, z, y, x)`` into ``(B, C, ny, nx)``."""
    c = features.shape[1]
    canvas = features.new_zeros((batch_size, c, ny * nx))
    lin = coords[:, 2] * nx + coords[:, 3]
    b = coords[:, 0]
    canvas[b, :, lin] = features
    return canvas.view(batch_size, c, ny, nx)


class BaseBEVBackbone(nn.Module):
    """Three conv blocks (zero pad + strided conv, then 3×3 convs) and transposed-conv upsampling."""

    def __init__(self, cfg: PointPillarsConfig, in_channels: int):
        super().__init__()
        c_in = [in_channels, *cfg.num_filters[:-1]]
        self.blocks = nn.ModuleList()
        self.deblocks = nn.ModuleList()
        for i, (n_layers, stride, nf) in enumerate(
            zip(cfg.layer_nums, cfg.layer_strides, cfg.num_filters, strict=True)
        ):
            layers: list[nn.Module] = [
                nn.ZeroPad2d(1),
                nn.Conv2d(c_in[i], nf, kernel_size=3, stride=stride, padding=0, bias=False),
                nn.BatchNorm2d(nf, eps=1e-3, momentum=0.01),
                nn.ReLU(),
            ]
            for _ in range(n_layers):
                layers += [
                    nn.Conv2d(nf, nf, kernel_size=3, padding=1, bias=False),
                    nn.BatchNorm2d(nf, eps=1e-3, momentum=0.01),
                    nn.ReLU(),
                ]
            self.blocks.append(nn.Sequential(*layers))
            up = cfg.upsample_strides[i]
            nu = cfg.num_upsample_filters[i]
            if up >= 1:
                self.deblocks.append(
                    nn.Sequential(
                        nn.ConvTranspose2d(nf, nu, up, stride=up, bias=False),
                        nn.BatchNorm2d(nu, eps=1e-3, momentum=0.01),
                        nn.ReLU(),
                    )
                )
            else:
                k = int(round(1 / up))
                self.deblocks.append(
                    nn.Sequential(
                        nn.Conv2d(nf, nu, k, stride=k, bias=False),
                        nn.BatchNorm2d(nu, eps=1e-3, momentum=0.01),
                        nn.ReLU(),
                    )
                )
        self.out_channels = sum(cfg.num_upsample_filters)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        ups = []
        for block, deblock in zip(self.blocks, self.deblocks, strict=True):
            x = block(x)
            ups.append(deblock(x))
        return torch.cat(ups, dim=1) if len(ups) > 1 else ups[0]


class AnchorHeadSingle(nn.Module):
    """1×1 convs predicting, per anchor, class logits, 7 box residuals and direction-bin logits."""

    def __init__(self, cfg: PointPillarsConfig, in_channels: int):
        super().__init__()
        a = cfg.num_anchors_per_location
        self.num_classes = cfg.num_classes
        self.num_dir_bins = cfg.num_dir_bins
        self.conv_cls = nn.Conv2d(in_channels, a * cfg.num_classes, kernel_size=1)
        self.conv_box = nn.Conv2d(in_channels, a * 7, kernel_size=1)
        self.conv_dir_cls = nn.Conv2d(in_channels, a * cfg.num_dir_bins, kernel_size=1)
        pi = 0.01
        nn.init.constant_(self.conv_cls.bias, -math.log((1 - pi) / pi))
        nn.init.normal_(self.conv_box.weight, mean=0.0, std=0.001)

    def forward(self, x: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
        """``(B, C, H, W)`` → cls ``(B, N, classes)``, box ``(B, N, 7)``, dir ``(B, N, bins)``, N = H·W·A."""
        b = x.shape[0]
        cls = self.conv_cls(x).permute(0, 2, 3, 1).reshape(b, -1, self.num_classes)
        box = self.conv_box(x).permute(0, 2, 3, 1).reshape(b, -1, 7)
        dirs = self.conv_dir_cls(x).permute(0, 2, 3, 1).reshape(b, -1, self.num_dir_bins)
        return cls, box, dirs


class PointPillars(nn.Module):
    """The full network: pillars → (class logits, box residuals, direction logits) per anchor."""

    def __init__(self, cfg: PointPillarsConfig | None = None):
        super().__init__()
        self.cfg = cfg or PointPillarsConfig()
        self.vfe = PillarVFE(self.cfg)
        self.backbone_2d = BaseBEVBackbone(self.cfg, self.vfe.out_channels)
        self.dense_head = AnchorHeadSingle(self.cfg, self.backbone_2d.out_channels)
        self.register_buffer("global_step", torch.zeros(1, dtype=torch.long))
        self.register_buffer("anchors", generate_anchors(self.cfg).reshape(-1, 7), persistent=False)

    def forward(self, pillars: Pillars, batch_size: int) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
        feats = self.vfe(pillars)
        gx, gy, _ = self.cfg.grid_size
        bev = scatter_to_bev(feats, pillars.coords, batch_size, gx, gy)
        return self.dense_head(self.backbone_2d(bev))

    def decode(self, box_preds: torch.Tensor, dir_preds: torch.Tensor) -> torch.Tensor:
        """Residuals ``(B, N, 7)`` + direction logits → LiDAR boxes ``(B, N, 7)`` with the heading fixed
        by the direction bin: ``heading = limit(r - offset) + offset + period * bin``."""
        anchors = self.anchors.to(box_preds.dtype)
        boxes = decode_boxes(box_preds, anchors.unsqueeze(0))
        period = 2 * math.pi / self.cfg.num_dir_bins
        dir_labels = torch.argmax(dir_preds, dim=-1).to(boxes.dtype)
        rot = limit_period(boxes[..., 6] - self.cfg.dir_offset, self.cfg.dir_limit_offset, period)
        heading = rot + self.cfg.dir_offset + period * dir_labels
        return torch.cat([boxes[..., :6], heading.unsqueeze(-1)], dim=-1)
