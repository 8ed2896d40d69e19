"""Bird's-eye-view LiDAR plots (matplotlib, PNG) for checking that returns fall on people and objects.

:func:`plot_bev_lidar` draws one frame's scan (camera frame, seen from above, coloured by height
above the ground), the ground-truth boxes with their track ids and, for simulated sequences, the
footprints of the static occluders from ``sim/<seq>/meta.json``, plus optional tracker results.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np

from reidmot.data.kitti import KittiTracking, read_poses
from reidmot.geometry.boxes import bev_corners
from reidmot.geometry.frames import transform_boxes
from reidmot.viz.video import id_colour


def _sim_occluders(ds: KittiTracking, seq: str, frame: int) -> np.ndarray:
    """Occluder boxes ``(k, 7)`` in the camera frame of ``frame`` (empty when not simulated)."""
    meta = ds.split_root.parent / "sim" / seq / "meta.json"
    if not meta.is_file():
        return np.zeros((0, 7))
    occ = json.loads(meta.read_text())["occluders"]
    if not occ:
        return np.zeros((0, 7))
    ground_y = 1.65
    wb = np.array([[o["x"], ground_y, o["z"], o["ry"], o["l"], o["w"], o["h"]] for o in occ])
    poses_path = ds.split_root.parent / "poses" / f"{seq}.txt"
    if poses_path.is_file():
        T = read_poses(poses_path)[frame]
        wb = transform_boxes(wb, np.linalg.inv(T))
    return wb


def plot_bev_lidar(
    sequence_root,
    seq_name: str,
    frame: int,
    out_path,
    results_file=None,
    x_range: float = 25.0,
    z_range: tuple[float, float] = (-5.0, 45.0),
    point_size: float = 1.0,
    dpi: int = 110,
) -> Path:
    """Write a PNG bird's-eye view of one frame's LiDAR scan with boxes (see the module docstring)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from matplotlib.patches import Polygon

    ds = KittiTracking(sequence_root)
    seq = ds.sequence(seq_name)
    calib = seq.calibration()
    fig, ax = plt.subplots(figsize=(2 * x_range / (z_range[1] - z_range[0]) * 8 + 1.5, 8), dpi=dpi)
    ax.set_facecolor("#101218")
    if seq.velodyne_path(frame).is_file():
        scan = seq.read_velodyne(frame)
        p = calib.lidar_to_rect(scan)
        keep = (np.abs(p[:, 0]) < x_range) & (p[:, 2] > z_range[0]) & (p[:, 2] < z_range[1])
        p = p[keep]
        hgt = 1.65 - p[:, 1]
        ground = hgt < 0.15
        ax.scatter(p[ground, 0], p[ground, 2], s=point_size * 0.5, c="#3a3f4b", linewidths=0)
        order = np.argsort(hgt[~ground])
        q, hq = p[~ground][order], hgt[~ground][order]
        sc = ax.scatter(q[:, 0], q[:, 2], s=point_size * 2.5, c=np.clip(hq, 0.0, 3.0), cmap="turbo", vmin=0.0,
                        vmax=3.0, linewidths=0)
        fig.colorbar(sc, ax=ax, fraction=0.04, pad=0.02, label="height above ground (m); ground returns grey")
    for b in _sim_occluders(ds, seq.name, frame):
        ax.add_patch(Polygon(bev_corners(b[None])[0], closed=True, fill=False, ec="#ff9f40", lw=1.2, ls="--"))
    if seq.has_labels():
        lab = seq.labels().in_frame(frame)
        for tid, b, occ in zip(lab.track_id, lab.boxes, lab.occluded, strict=True):
            ax.add_patch(Polygon(bev_corners(b[None])[0], closed=True, fill=False, ec="white", lw=1.0))
            ax.text(b[0] + 0.4, b[2] + 0.4, f"{tid}" + ("" if occ < 3 else " (hidden)"), color="white", fontsize=7)
    if results_file is not None:
        from reidmot.data.results import read_tracking_results

        for r in read_tracking_results(results_file):
            if int(r.frame) != frame:
                continue
            col = np.array(id_colour(r.track_id)) / 255
            ax.add_patch(Polygon(bev_corners(np.asarray(r.box)[None])[0], closed=True, fill=False, ec=col, lw=1.6))
            ax.text(r.box[0] - 1.2, r.box[2] - 1.0, str(r.track_id), color=col, fontsize=8)
    ax.plot([0, -0.87 * z_range[1]], [0, z_range[1]], color="#555", lw=0.8)
    ax.plot([0, 0.87 * z_range[1]], [0, z_range[1]], color="#555", lw=0.8)
    ax.plot([0], [0], marker="^", color="red")
    ax.set_xlim(-x_range, x_range)
    ax.set_ylim(*z_range)
    ax.set_aspect("equal")
    ax.set_xlabel("x (m, right)")
    ax.set_ylabel("z (m, forward)")
    ax.set_title(f"{seq.name} frame {frame}: LiDAR (coloured), ground truth (white), occluders (orange)")
    out_path = Path(out_path)
    out_path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(out_path, bbox_inches="tight")
    plt.close(fig)
    return out_path
