"""Configuration of the PointPillars detector (defaults = OpenPCDet's ``kitti_models/pointpillar.yaml``).

All lengths are metres in the LiDAR frame (x forward, y left, z up); angles are radians.
The defaults reproduce the architecture of OpenPCDet's published KITTI checkpoint
``pointpillar_7728.pth`` exactly, so that its ``model_state`` loads strictly.
:func:`small_config` is a reduced variant (smaller range and channels) for CPU training checks.
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass, field, fields, replace


@dataclass(frozen=True)
class AnchorConfig:
    """One class's anchors (OpenPCDet ``ANCHOR_GENERATOR_CONFIG`` entry).

    Attributes:
        class_name: KITTI class name (``"Car"``, ``"Pedestrian"``, ``"Cyclist"``).
        size: anchor ``(dx, dy, dz)`` = (length, width, height), metres.
        bottom_height: z of the anchor's bottom face in the LiDAR frame, metres.
        rotations: anchor headings in radians (OpenPCDet writes ``[0, 1.57]``).
        matched_threshold: nearest-BEV IoU at or above which an anchor is positive.
        unmatched_threshold: IoU below which an anchor is negative (between: ignored).
    """

    class_name: str
    size: tuple[float, float, float]
    bottom_height: float
    rotations: tuple[float, ...] = (0.0, 1.57)
    matched_threshold: float = 0.6
    unmatched_threshold: float = 0.45


KITTI_ANCHORS = (
    AnchorConfig("Car", (3.9, 1.6, 1.56), -1.78, matched_threshold=0.6, unmatched_threshold=0.45),
    AnchorConfig("Pedestrian", (0.8, 0.6, 1.73), -0.6, matched_threshold=0.5, unmatched_threshold=0.35),
    AnchorConfig("Cyclist", (1.76, 0.6, 1.73), -0.6, matched_threshold=0.5, unmatched_threshold=0.35),
)


@dataclass(frozen=True)
class PointPillarsConfig:
    """Every knob of the model, its targets, losses and post-processing.

    Attributes:
        point_cloud_range: ``[x_min, y_min, z_min, x_max, y_max, z_max]`` in metres (LiDAR frame).
        voxel_size: pillar size ``(dx, dy, dz)`` in metres (one pillar spans the whole z range).
        max_points_per_pillar: points kept per pillar (the first ones in scan order).
        max_pillars_train / max_pillars_test: pillars kept per scan (first appearance order).
        num_point_features: input features per point (x, y, z, reflectance).
        pfn_filters: output channels of the pillar feature net (one entry = one PFN layer).
        layer_nums / layer_strides / num_filters: the three backbone blocks.
        upsample_strides / num_upsample_filters: the transposed-conv "deblocks".
        anchors: one :class:`AnchorConfig` per class, in class-index order.
        num_dir_bins / dir_offset / dir_limit_offset: the direction classifier.
        score_thresh: minimum sigmoid score kept after decoding.
        nms_thresh / nms_pre_max / nms_post_max: class-agnostic rotated BEV NMS.
        cls_weight / loc_weight / dir_weight: loss weights; ``code_weights`` per box residual.
        focal_alpha / focal_gamma: sigmoid focal loss; ``smooth_l1_beta``: box loss.
        fov_points_only: keep only points that project into the image (OpenPCDet's KITTI setting, with its
            projection rule: see :func:`reidmot.detection.detector.fov_mask`).
        nms_overlap: the NMS overlap measure, ``"exact"`` or ``"openpcdet"`` (OpenPCDet's float32 routine that
            counts corners up to 1 cm outside a box as inside; the default when an OpenPCDet checkpoint is
            loaded, see :func:`reidmot.detection.checkpoint.config_from_checkpoint`).
    """

    point_cloud_range: tuple[float, float, float, float, float, float] = (
        0.0,
        -39.68,
        -3.0,
        69.12,
        39.68,
        1.0,
    )
    voxel_size: tuple[float, float, float] = (0.16, 0.16, 4.0)
    max_points_per_pillar: int = 32
    max_pillars_train: int = 16000
    max_pillars_test: int = 40000
    num_point_features: int = 4
    pfn_filters: tuple[int, ...] = (64,)
    layer_nums: tuple[int, ...] = (3, 5, 5)
    layer_strides: tuple[int, ...] = (2, 2, 2)
    num_filters: tuple[int, ...] = (64, 128, 256)
    upsample_strides: tuple[int, ...] = (1, 2, 4)
    num_upsample_filters: tuple[int, ...] = (128, 128, 128)
    anchors: tuple[AnchorConfig, ...] = KITTI_ANCHORS
    num_dir_bins: int = 2
    dir_offset: float = 0.78539
    dir_limit_offset: float = 0.0
    score_thresh: float = 0.1
    nms_thresh: float = 0.01
    nms_pre_max: int = 4096
    nms_post_max: int = 500
    cls_weight: float = 1.0
    loc_weight: float = 2.0
    dir_weight: float = 0.2
    code_weights: tuple[float, ...] = (1.0,) * 7
    focal_alpha: float = 0.25
    focal_gamma: float = 2.0
    smooth_l1_beta: float = 1.0 / 9.0
    fov_points_only: bool = True
    nms_overlap: str = "exact"
    class_names: tuple[str, ...] = field(init=False)

    def __post_init__(self):
        object.__setattr__(self, "class_names", tuple(a.class_name for a in self.anchors))
        if len(self.point_cloud_range) != 6 or len(self.voxel_size) != 3:
            raise ValueError("point_cloud_range needs 6 numbers and voxel_size 3")
        for i in range(3):
            extent = self.point_cloud_range[i + 3] - self.point_cloud_range[i]
            if extent <= 0 or self.voxel_size[i] <= 0:
                raise ValueError(f"empty point_cloud_range/voxel_size along axis {i}")
        n = len(self.layer_nums)
        if not (len(self.layer_strides) == len(self.num_filters) == n):
            raise ValueError("layer_nums, layer_strides and num_filters must have the same length")
        if not (len(self.upsample_strides) == len(self.num_upsample_filters) == n):
            raise ValueError("upsample_strides and num_upsample_filters must match the number of blocks")
        if len(self.code_weights) != 7:
            raise ValueError("code_weights needs 7 entries (x, y, z, dx, dy, dz, heading)")
        if self.nms_overlap not in ("exact", "openpcdet"):
            raise ValueError(f"nms_overlap must be 'exact' or 'openpcdet', got {self.nms_overlap!r}")
        if not self.anchors:
            raise ValueError("at least one anchor class is required")
        nz = self.grid_size[2]
        if nz != 1:
            raise ValueError(
                f"PointPillars needs a single pillar along z, got {nz} (voxel_size[2] must span the range)"
            )
        if self.grid_size[0] % self.feature_map_stride or self.grid_size[1] % self.feature_map_stride:
            raise ValueError(f"grid {self.grid_size[:2]} is not divisible by the feature-map stride")

    # ------------------------------------------------------------------ derived sizes
    @property
    def grid_size(self) -> tuple[int, int, int]:
        """Pillars along ``(x, y, z)`` (OpenPCDet rounds the range / voxel-size ratio)."""
        r, v = self.point_cloud_range, self.voxel_size
        return tuple(int(round((r[i + 3] - r[i]) / v[i])) for i in range(3))

    @property
    def feature_map_stride(self) -> int:
        """Stride of the head's feature map w.r.t. the pillar grid (2 for the KITTI model)."""
        s = self.layer_strides[0]
        return int(s / self.upsample_strides[0])

    @property
    def feature_map_size(self) -> tuple[int, int]:
        """``(nx, ny)`` of the head's feature map."""
        gx, gy, _ = self.grid_size
        return gx // self.feature_map_stride, gy // self.feature_map_stride

    @property
    def num_classes(self) -> int:
        return len(self.anchors)

    @property
    def num_anchors_per_location(self) -> int:
        return sum(len(a.rotations) for a in self.anchors)

    # ------------------------------------------------------------------ (de)serialisation
    def to_dict(self) -> dict:
        d = asdict(self)
        d.pop("class_names")
        return d

    @classmethod
    def from_dict(cls, d: dict) -> PointPillarsConfig:
        known = {f.name for f in fields(cls) if f.init}
        unknown = set(d) - known - {"class_names"}
        if unknown:
            raise ValueError(f"unknown PointPillarsConfig fields: {sorted(unknown)}")
        kw = {k: v for k, v in d.items() if k in known}
        if "anchors" in kw:
            kw["anchors"] = tuple(
                a
                if isinstance(a, AnchorConfig)
                else AnchorConfig(**{**a, "size": tuple(a["size"]), "rotations": tuple(a["rotations"])})
                for a in kw["anchors"]
            )
        for k, v in list(kw.items()):
            if isinstance(v, list):
                kw[k] = tuple(v)
        return cls(**kw)


def kitti_config(**overrides) -> PointPillarsConfig:
    """OpenPCDet's KITTI PointPillars (Car, Pedestrian, Cyclist), optionally with overrides."""
    return replace(PointPillarsConfig(), **overrides)


def small_config(
    classes: tuple[str, ...] = ("Pedestrian",),
    x_range: tuple[float, float] = (0.0, 30.72),
    y_half: float = 15.36,
    **overrides,
) -> PointPillarsConfig:
    """A reduced model for CPU training checks: a smaller range, half the channels, fewer layers.

    The default grid is 192 × 192 pillars of 0.16 m (30.72 m × 30.72 m); the 2D backbone has
    blocks of 1/2/2 convolutions with 32/64/128 filters and 64-channel upsampling.
    """
    by_name = {a.class_name: a for a in KITTI_ANCHORS}
    unknown = [c for c in classes if c not in by_name]
    if unknown:
        raise ValueError(f"no anchor defaults for classes {unknown}; known: {sorted(by_name)}")
    base = dict(
        point_cloud_range=(x_range[0], -y_half, -3.0, x_range[1], y_half, 1.0),
        pfn_filters=(32,),
        layer_nums=(1, 2, 2),
        num_filters=(32, 64, 128),
        num_upsample_filters=(64, 64, 64),
        anchors=tuple(by_name[c] for c in classes),
        max_pillars_train=8000,
        max_pillars_test=12000,
    )
    base.update(overrides)
    return PointPillarsConfig(**base)


def limit_period(val, offset: float = 0.5, period: float = math.pi):
    """OpenPCDet's ``limit_period``: ``val - floor(val / period + offset) * period`` (tensor or array)."""
    import numpy as np

    try:
        import torch

        if isinstance(val, torch.Tensor):
            return val - torch.floor(val / period + offset) * period
    except ImportError:  # pragma: no cover - torch is optional for the config module
        pass
    return val - np.floor(val / period + offset) * period
