"""OSNet (Zhou et al., "Omni-Scale Feature Learning for Person Re-Identification", ICCV 2019), in PyTorch.

Written from the paper and laid out with **Torchreid's module and parameter names** (``conv1.conv.weight``,
``conv2.0.conv2a.conv1.weight``, ``conv2.0.gate.fc1.weight``, ``fc.0.weight``, ``classifier.weight``…), so the
Torchreid model-zoo checkpoints load with ``strict=True`` (the classifier aside when the class count differs).

Structure (input 256×128 RGB, ImageNet-normalised)::

    conv1   7×7/2 conv + BN + ReLU              → C0 × 128 × 64
    maxpool 3×3/2                               → C0 × 64 × 32
    conv2   2 OSBlocks + (1×1 conv, 2×2 avgpool) → C1 × 32 × 16
    conv3   2 OSBlocks + (1×1 conv, 2×2 avgpool) → C2 × 16 × 8
    conv4   2 OSBlocks                          → C3 × 16 × 8
    conv5   1×1 conv + BN + ReLU                → C3 × 16 × 8
    global average pool, fc = Linear(C3, 512) + BN1d + ReLU  → the 512-d feature
    classifier Linear(512, num_classes)

with ``(C0, C1, C2, C3)`` = ``(64, 256, 384, 512) × width`` for x1.0 / x0.75 / x0.5 / x0.25. An OSBlock runs
four
streams of 1, 2, 3, 4 stacked "lite" 3×3 convolutions (1×1 conv then depthwise 3×3, BN, ReLU) on a bottleneck
of ``C/4`` channels, fuses them with a shared channel gate (aggregation gate), projects back with a 1×1 conv
and adds the (projected) identity.
"""

from __future__ import annotations

import torch
import torch.nn.functional as F
from torch import nn

OSNET_CHANNELS = {
    "osnet_x1_0": (64, 256, 384, 512),
    "osnet_x0_75": (48, 192, 288, 384),
    "osnet_x0_5": (32, 128, 192, 256),
    "osnet_x0_25": (16, 64, 96, 128),
}


class ConvLayer(nn.Module):
    """Convolution + BatchNorm (or affine InstanceNorm) + ReLU."""

    def __init__(self, in_channels, out_channels, kernel_size, stride=1, padding=0, groups=1, IN=False):
        super().__init__()
        self.conv = nn.Conv2d(in_channels, out_channels, kernel_size, stride=stride, padding=padding, bias=False, groups=groups)
        self.bn = nn.InstanceNorm2d(out_channels, affine=True) if IN else nn.BatchNorm2d(out_channels)
        self.relu = nn.ReLU(inplace=True)

    def forward(self, x):
        return self.relu(self.bn(self.conv(x)))


class Conv1x1(nn.Module):
    """1×1 convolution + BN + ReLU."""

    def __init__(self, in_channels, out_channels, stride=1, groups=1):
        super().__init__()
        self.conv = nn.Conv2d(in_channels, out_channels, 1, stride=stride, padding=0, bias=False, groups=groups)
        self.bn = nn.BatchNorm2d(out_channels)
        self.relu = nn.ReLU(inplace=True)

    def forward(self, x):
        return self.relu(self.bn(self.conv(x)))


class Conv1x1Linear(nn.Module):
    """1×1 convolution + BN, no activation."""

    def __init__(self, in_channels, out_channels, stride=1):
        super().__init__()
        self.conv = nn.Conv2d(in_channels, out_channels, 1, stride=stride, padding=0, bias=False)
        self.bn = nn.BatchNorm2d(out_channels)

    def forward(self, x):
        return self.bn(self.conv(x))


class LightConv3x3(nn.Module):
    """Lite 3×3 convolution: 1×1 (linear) then depthwise 3×3, BN, ReLU."""

    def __init__(self, in_channels, out_channels):
        super().__init__()
        self.conv1 = nn.Conv2d(in_channels, out_channels, 1, stride=1, padding=0, bias=False)
        self.conv2 = nn.Conv2d(out_channels, out_channels, 3, stride=1, padding=1, bias=False, groups=out_channels)
        self.bn = nn.BatchNorm2d(out_channels)
        self.relu = nn.ReLU(inplace=True)

    def forward(self, x):
        return self.relu(self.bn(self.conv2(self.conv1(x))))


class ChannelGate(nn.Module):
    """Aggregation gate: global average pool, 1×1 conv (C → C/16), ReLU, 1×1 conv (→ C), sigmoid, rescale."""

    def __init__(self, in_channels, num_gates=None, reduction=16):
        super().__init__()
        num_gates = in_channels if num_gates is None else num_gates
        self.global_avgpool = nn.AdaptiveAvgPool2d(1)
        self.fc1 = nn.Conv2d(in_channels, in_channels // reduction, kernel_size=1, bias=True, padding=0)
        self.relu = nn.ReLU(inplace=True)
        self.fc2 = nn.Conv2d(in_channels // reduction, num_gates, kernel_size=1, bias=True, padding=0)
        self.gate_activation = nn.Sigmoid()

    def forward(self, x):
        g = self.global_avgpool(x)
        g = self.gate_activation(self.fc2(self.relu(self.fc1(g))))
        return x * g


class OSBlock(nn.Module):
    """Omni-scale residual block (four streams with receptive fields 3, 5, 7, 9, shared gate)."""

    def __init__(self, in_channels, out_channels, IN=False, bottleneck_reduction=4):
        super().__init__()
        mid = out_channels // bottleneck_reduction
        self.conv1 = Conv1x1(in_channels, mid)
        self.conv2a = LightConv3x3(mid, mid)
        self.conv2b = nn.Sequential(LightConv3x3(mid, mid), LightConv3x3(mid, mid))
        self.conv2c = nn.Sequential(*(LightConv3x3(mid, mid) for _ in range(3)))
        self.conv2d = nn.Sequential(*(LightConv3x3(mid, mid) for _ in range(4)))
        self.gate = ChannelGate(mid)
        self.conv3 = Conv1x1Linear(mid, out_channels)
        self.downsample = Conv1x1Linear(in_channels, out_channels) if in_channels != out_channels else None
        self.IN = nn.InstanceNorm2d(out_channels, affine=True) if IN else None

    def forward(self, x):
        identity = x
        x1 = self.conv1(x)
        x2 = self.gate(self.conv2a(x1)) + self.gate(self.conv2b(x1)) + self.gate(self.conv2c(x1)) + self.gate(self.conv2d(x1))
        x3 = self.conv3(x2)
        if self.downsample is not None:
            identity = self.downsample(identity)
        out = x3 + identity
        if self.IN is not None:
            out = self.IN(out)
        return F.relu(out)


class OSNet(nn.Module):
    """OSNet with Torchreid's layout. ``forward`` returns the 512-d ``fc`` feature (before the classifier).

    Args:
        channels: ``(C0, C1, C2, C3)`` (see :data:`OSNET_CHANNELS`).
        num_classes: size of the Torchreid classifier (kept so zoo checkpoints load strictly; 0 drops it).
        feature_dim: output of ``fc`` (512 in the zoo).
    """

    def __init__(self, channels, num_classes: int = 0, layers=(2, 2, 2), feature_dim: int = 512, IN: bool = False):
        super().__init__()
        c = channels
        self.conv1 = ConvLayer(3, c[0], 7, stride=2, padding=3, IN=IN)
        self.maxpool = nn.MaxPool2d(3, stride=2, padding=1)
        self.conv2 = self._make_layer(layers[0], c[0], c[1], reduce_spatial_size=True, IN=IN)
        self.conv3 = self._make_layer(layers[1], c[1], c[2], reduce_spatial_size=True)
        self.conv4 = self._make_layer(layers[2], c[2], c[3], reduce_spatial_size=False)
        self.conv5 = Conv1x1(c[3], c[3])
        self.global_avgpool = nn.AdaptiveAvgPool2d(1)
        self.fc = nn.Sequential(nn.Linear(c[3], feature_dim), nn.BatchNorm1d(feature_dim), nn.ReLU(inplace=True))
        self.feature_dim = feature_dim
        self.classifier = nn.Linear(feature_dim, num_classes) if num_classes else None
        self._init_params()

    @staticmethod
    def _make_layer(n, in_channels, out_channels, reduce_spatial_size, IN=False):
        blocks = [OSBlock(in_channels, out_channels, IN=IN)]
        blocks += [OSBlock(out_channels, out_channels, IN=IN) for _ in range(1, n)]
        if reduce_spatial_size:
            blocks.append(nn.Sequential(Conv1x1(out_channels, out_channels), nn.AvgPool2d(2, stride=2)))
        return nn.Sequential(*blocks)

    def _init_params(self):
        for m in self.modules():
            if isinstance(m, nn.Conv2d):
                nn.init.kaiming_normal_(m.weight, mode="fan_out", nonlinearity="relu")
                if m.bias is not None:
                    nn.init.constant_(m.bias, 0)
            elif isinstance(m, (nn.BatchNorm2d, nn.BatchNorm1d, nn.InstanceNorm2d)) and m.weight is not None:
                nn.init.constant_(m.weight, 1)
                nn.init.constant_(m.bias, 0)
            elif isinstance(m, nn.Linear):
                nn.init.normal_(m.weight, 0, 0.01)
                if m.bias is not None:
                    nn.init.constant_(m.bias, 0)

    def featuremaps(self, x):
        x = self.maxpool(self.conv1(x))
        return self.conv5(self.conv4(self.conv3(self.conv2(x))))

    def forward(self, x):
        v = self.global_avgpool(self.featuremaps(x)).flatten(1)
        return self.fc(v)


def build_osnet(name: str, num_classes: int = 0) -> OSNet:
    if name not in OSNET_CHANNELS:
        raise ValueError(f"unknown OSNet variant {name!r}; choose from {sorted(OSNET_CHANNELS)}")
    return OSNet(OSNET_CHANNELS[name], num_classes=num_classes)


def read_torchreid_state_dict(path) -> dict[str, torch.Tensor]:
    """A Torchreid checkpoint as a plain state dict (``state_dict`` wrapper and ``module.`` prefixes
    removed)."""
    from reidmot.reid.weights import load_weights

    obj = load_weights(path)  # weights_only=True; one-line errors naming the file (never full unpickling)
    if isinstance(obj, dict) and "state_dict" in obj and isinstance(obj["state_dict"], dict):
        obj = obj["state_dict"]
    if not isinstance(obj, dict):
        raise ValueError(f"{path}: not a state dict (got {type(obj).__name__})")
    return {(k[7:] if k.startswith("module.") else k): v for k, v in obj.items()}


def load_torchreid_osnet(model: OSNet, path) -> tuple[list[str], list[str]]:
    """Load a Torchreid OSNet checkpoint into ``model``; returns ``(missing, unexpected)`` key lists.

    Every non-classifier key must match exactly (else :class:`ValueError` naming the keys). The classifier is
    loaded when ``model`` has one of the same shape, and otherwise reported as missing/unexpected.
    """
    sd = read_torchreid_state_dict(path)
    own = model.state_dict()
    cls_keys = [k for k in sd if k.startswith("classifier.")]
    if model.classifier is None or any(k not in own or own[k].shape != sd[k].shape for k in cls_keys):
        sd = {k: v for k, v in sd.items() if not k.startswith("classifier.")}
    else:
        cls_keys = []
    bad_shape = [k for k in sd if k in own and own[k].shape != sd[k].shape]
    if bad_shape:
        raise ValueError(f"{path}: shape mismatch for {bad_shape[:5]} (wrong OSNet width?)")
    res = model.load_state_dict(sd, strict=False)
    missing = [k for k in res.missing_keys if not k.startswith("classifier.")]
    if missing or res.unexpected_keys:
        raise ValueError(f"{path}: missing keys {missing[:8]}, unexpected keys {list(res.unexpected_keys)[:8]}")
    return list(res.missing_keys), cls_keys
