"""Pillarisation of a LiDAR point cloud in plain torch (no spconv, no custom ops).

Points are ``(n, 4+)`` ``x, y, z, reflectance`` in the LiDAR frame (metres). The space inside
``point_cloud_range`` is cut into pillars of ``voxel_size[0] × voxel_size[1]`` metres that span the
whole z range. The semantics follow spconv's ``VoxelGenerator`` as used by OpenPCDet:

* a point belongs to pillar ``floor((p - range_min) / voxel_size)``; points outside the grid are dropped;
* pillars are numbered in order of their first point in the scan, and only the first ``max_pillars``
  are kept (points of later pillars are dropped);
* each pillar keeps its first ``max_points`` points in scan order; unused slots are zero.
"""

from __future__ import annotations

from dataclasses import dataclass

import torch


@dataclass
class Pillars:
    """The pillars of one scan (or a batch, see :func:`collate_pillars`).

    Attributes:
        points: ``(P, max_points, C)`` point features per pillar, zero-padded, LiDAR frame.
        num_points: ``(P,)`` number of real points in each pillar (≥ 1).
        coords: ``(P, 4)`` integer ``(batch, z, y, x)`` pillar indices (OpenPCDet's order).
        point_pillar: ``(M,)`` pillar index of every kept point (the packed view of ``points``:
            ``points[point_pillar[k], point_slot[k]]`` is kept point ``k``), or ``None``.
        point_slot: ``(M,)`` slot of every kept point inside its pillar, or ``None``.
    """

    points: torch.Tensor
    num_points: torch.Tensor
    coords: torch.Tensor
    point_pillar: torch.Tensor | None = None
    point_slot: torch.Tensor | None = None

    def __len__(self) -> int:
        return int(self.points.shape[0])

    def to(self, device) -> Pillars:
        def mv(t):
            return None if t is None else t.to(device)

        return Pillars(self.points.to(device), self.num_points.to(device), self.coords.to(device),
                       mv(self.point_pillar), mv(self.point_slot))


def pillarize(
    points,
    point_cloud_range,
    voxel_size,
    max_points: int = 32,
    max_pillars: int = 40000,
    batch_index: int = 0,
) -> Pillars:
    """Group points into pillars.

    Args:
        points: ``(n, C)`` tensor or array (C ≥ 3), LiDAR frame, metres.
        point_cloud_range: ``[x_min, y_min, z_min, x_max, y_max, z_max]`` (metres).
        voxel_size: ``(dx, dy, dz)`` (metres); ``dz`` should span the z range (one pillar along z).
        max_points: points kept per pillar.
        max_pillars: pillars kept (first appearance order).
        batch_index: value written in ``coords[:, 0]``.
    """
    pts = torch.as_tensor(points)
    if pts.ndim != 2 or pts.shape[1] < 3:
        raise ValueError(f"points must have shape (n, >=3), got {tuple(pts.shape)}")
    pts = pts.to(torch.float32)
    device = pts.device
    c = pts.shape[1]
    rmin = torch.tensor(point_cloud_range[:3], dtype=torch.float32, device=device)
    rmax = torch.tensor(point_cloud_range[3:], dtype=torch.float32, device=device)
    vs = torch.tensor(voxel_size, dtype=torch.float32, device=device)
    grid = torch.round((rmax - rmin) / vs).to(torch.int64)
    if int(grid[2]) != 1:
        raise ValueError(f"pillarize expects a single voxel along z, the grid has {int(grid[2])}")
    idx3 = torch.floor((pts[:, :3] - rmin) / vs).to(torch.int64)
    inside = ((idx3 >= 0) & (idx3 < grid)).all(dim=1) & torch.isfinite(pts[:, :3]).all(dim=1)
    pts = pts[inside]
    idx3 = idx3[inside]
    empty = Pillars(
        torch.zeros((0, max_points, c), dtype=torch.float32, device=device),
        torch.zeros(0, dtype=torch.int64, device=device),
        torch.zeros((0, 4), dtype=torch.int64, device=device),
        torch.zeros(0, dtype=torch.int64, device=device),
        torch.zeros(0, dtype=torch.int64, device=device),
    )
    if pts.shape[0] == 0:
        return empty
    nx = int(grid[0])
    lin = idx3[:, 1] * nx + idx3[:, 0]  # (n,) pillar id on the y-major grid
    n = lin.shape[0]
    order = torch.arange(n, device=device)
    uniq, inverse = torch.unique(lin, sorted=True, return_inverse=True)
    first = torch.full((uniq.shape[0],), n, dtype=torch.int64, device=device)
    first = first.scatter_reduce(0, inverse, order, reduce="amin")
    # pillar rank by first appearance
    appearance = torch.argsort(first)
    rank_of_uniq = torch.empty_like(appearance)
    rank_of_uniq[appearance] = torch.arange(appearance.shape[0], device=device)
    pillar = rank_of_uniq[inverse]  # (n,) pillar number of each point
    # slot of each point inside its pillar: position among the pillar's points in scan order
    sort_idx = torch.argsort(pillar * n + order)  # stable by construction (unique keys)
    sorted_pillar = pillar[sort_idx]
    counts = torch.bincount(sorted_pillar, minlength=int(uniq.shape[0]))
    starts = torch.cumsum(counts, 0) - counts
    slot_sorted = torch.arange(n, device=device) - starts[sorted_pillar]
    slot = torch.empty_like(slot_sorted)
    slot[sort_idx] = slot_sorted
    num_pillars = min(int(uniq.shape[0]), int(max_pillars))
    keep = (pillar < num_pillars) & (slot < max_points)
    out = torch.zeros((num_pillars, max_points, c), dtype=torch.float32, device=device)
    out[pillar[keep], slot[keep]] = pts[keep]
    num = torch.clamp(counts[:num_pillars], max=max_points)
    pillar_cells = uniq[appearance[:num_pillars]]
    coords = torch.stack(
        [
            torch.full_like(pillar_cells, int(batch_index)),
            torch.zeros_like(pillar_cells),
            pillar_cells // nx,
            pillar_cells % nx,
        ],
        dim=1,
    )
    return Pillars(out, num, coords, pillar[keep], slot[keep])


def collate_pillars(items: list[Pillars]) -> Pillars:
    """Concatenate per-scan pillars into one batch (``coords[:, 0]`` must already hold the batch index)."""
    packed = all(p.point_pillar is not None for p in items)
    offsets = torch.cumsum(torch.tensor([0] + [len(p) for p in items[:-1]]), 0).tolist()
    return Pillars(
        torch.cat([p.points for p in items]),
        torch.cat([p.num_points for p in items]),
        torch.cat([p.coords for p in items]),
        torch.cat([p.point_pillar + o for p, o in zip(items, offsets, strict=True)]) if packed else None,
        torch.cat([p.point_slot for p in items]) if packed else None,
    )
