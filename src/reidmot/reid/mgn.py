"""MGN (Wang et al., "Learning Discriminative Features with Multiple Granularities", ACM MM 2018) on
MobileNetV3-Small, as in the paper (its "Specialized ReID Architectures").

Exact structure (input 256×128; ``features[i]`` are torchvision's ``mobilenet_v3_small().features``)::

    shared trunk  features[0:7]  (stem + 6 inverted residuals)            → 40 × 16 × 8   (stride 16)
    ├─ global branch  copy of features[7:13]  (stride-2 block 9 kept)     → 576 × 8 × 4
    │     global max pool                                                 → z_g        (576)
    ├─ part-2 branch  copy of features[7:13], block 9 depthwise stride 1   → 576 × 16 × 8
    │     global max pool → z_p2 ; 2 horizontal stripes, max pool each     → z_p2_1, z_p2_2
    └─ part-3 branch  copy of features[7:13], block 9 depthwise stride 1   → 576 × 16 × 8
          global max pool → z_p3 ; 3 horizontal stripes, max pool each     → z_p3_1, z_p3_2, z_p3_3

    8 vectors × (own 1×1 reduction 576 → 256 + BN + ReLU) → concatenated 2048-d backbone feature
    → BNNeck head (Linear 2048 → d, BN1d, L2)  [the paper replaces MGN's 8 classifiers by one BNNeck head]

Stripes are contiguous row bands of near-equal height (16 rows → 8/8 and 5/6/5), computed from the static
feature-map shape so the model exports to ONNX. The three branches start from the same (optionally ImageNet)
weights and are trained independently.
"""

from __future__ import annotations

import copy

import torch
from torch import nn


def _stripe_bounds(h: int, parts: int) -> list[tuple[int, int]]:
    edges = [round(i * h / parts) for i in range(parts + 1)]
    return [(edges[i], max(edges[i + 1], edges[i] + 1)) for i in range(parts)]


class _Reduction(nn.Sequential):
    def __init__(self, cin: int, cout: int):
        super().__init__(nn.Conv2d(cin, cout, 1, bias=False), nn.BatchNorm2d(cout), nn.ReLU(inplace=True))


class MGNBackbone(nn.Module):
    """Multi-granularity feature extractor; ``forward(x) -> (B, 8 * reduction_dim)``."""

    def __init__(
        self,
        mobilenet_v3_small: nn.Module,
        reduction_dim: int = 256,
        split_at: int = 7,
        stride_block: int = 9,
    ):
        super().__init__()
        feats = mobilenet_v3_small.features
        self.trunk = nn.Sequential(*feats[:split_at])
        rest = nn.Sequential(*feats[split_at:])
        self.branch_global = copy.deepcopy(rest)
        self.branch_p2 = copy.deepcopy(rest)
        self.branch_p3 = copy.deepcopy(rest)
        for br in (self.branch_p2, self.branch_p3):
            dw = br[stride_block - split_at].block[1][0]
            dw.stride = (1, 1)
        channels = feats[-1].out_channels if hasattr(feats[-1], "out_channels") else feats[-1][0].out_channels
        self.reductions = nn.ModuleList(_Reduction(channels, reduction_dim) for _ in range(8))
        self.out_features = 8 * reduction_dim

    @staticmethod
    def _pool(x: torch.Tensor, parts: int) -> list[torch.Tensor]:
        out = [x.amax(dim=(2, 3), keepdim=True)]
        if parts > 1:
            for a, b in _stripe_bounds(int(x.shape[2]), parts):
                out.append(x[:, :, a:b].amax(dim=(2, 3), keepdim=True))
        return out

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        t = self.trunk(x)
        pooled = self._pool(self.branch_global(t), 1) + self._pool(self.branch_p2(t), 2) + self._pool(self.branch_p3(t), 3)
        feats = [red(p).flatten(1) for red, p in zip(self.reductions, pooled, strict=True)]
        return torch.cat(feats, dim=1)
