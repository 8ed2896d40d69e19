"""A tiny synthetic KITTI tracking layout for tests that must run without ../shared."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from reidmot.data.calibration import write_calibration
from reidmot.data.detections import Detections3D, write_ab3dmot_detections
from reidmot.geometry.boxes import boxes_to_kitti_hwlxyzr
from reidmot.geometry.frames import Calibration
from reidmot.geometry.projection import project_boxes_to_image

P2 = np.array([[721.5377, 0.0, 609.5593, 44.85728], [0.0, 721.5377, 172.854, 0.2163791], [0.0, 0.0, 1.0, 0.002745884]])


def make_dataset(root: Path, seq: str = "0000", frames: int = 30, people: int = 3, seed: int = 0, miss: float = 0.1):
    """Write labels, calib and noisy detections for ``people`` walkers. Returns (root, det_dir)."""
    rng = np.random.default_rng(seed)
    calib = Calibration(P2=P2)
    split = root / "training"
    write_calibration(split / "calib" / f"{seq}.txt", calib)
    starts = np.column_stack([rng.uniform(-6, 6, people), np.full(people, 1.6), rng.uniform(8, 25, people)])
    vel = np.column_stack([rng.uniform(-0.15, 0.15, people), np.zeros(people), rng.uniform(-0.1, 0.1, people)])
    label_lines = []
    dets = {}
    for f in range(frames):
        boxes = []
        for i in range(people):
            x, y, z = starts[i] + f * vel[i]
            ry = float(np.arctan2(-vel[i, 2], vel[i, 0]))
            boxes.append([x, y, z, ry, 0.8, 0.6, 1.75])
        boxes = np.array(boxes)
        b2, valid = project_boxes_to_image(boxes, P2, (1242, 375))
        raw = boxes_to_kitti_hwlxyzr(boxes)
        for i in range(people):
            if not valid[i]:
                continue
            h, w, l, x, y, z, ry = raw[i]
            label_lines.append(
                f"{f} {i} Pedestrian 0 0 0.0 {b2[i, 0]:.2f} {b2[i, 1]:.2f} {b2[i, 2]:.2f} {b2[i, 3]:.2f} "
                f"{h:.3f} {w:.3f} {l:.3f} {x:.3f} {y:.3f} {z:.3f} {ry:.3f}"
            )
        keep = valid & (rng.random(people) > miss)
        noisy = boxes[keep].copy()
        noisy[:, [0, 2]] += rng.normal(0, 0.05, (len(noisy), 2))
        if len(noisy):
            dets[f] = Detections3D(noisy, scores=rng.uniform(2, 8, len(noisy)), boxes2d=b2[keep], alphas=np.zeros(len(noisy)))
    (split / "label_02").mkdir(parents=True, exist_ok=True)
    (split / "label_02" / f"{seq}.txt").write_text("\n".join(label_lines) + "\n")
    det_dir = root / "detections"
    write_ab3dmot_detections(det_dir / f"{seq}.txt", dets)
    (root / "evaluate_tracking.seqmap.synth").write_text(f"{seq} empty 000000 {frames:06d}\n")
    return root, det_dir
