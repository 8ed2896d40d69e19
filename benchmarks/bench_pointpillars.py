"""Per-stage latency of PointPillars (OpenPCDet's KITTI architecture) on real full KITTI scans.

Stages (per scan, wall clock):

* ``pillarize``: FOV crop of the raw scan + pillarisation (torch);
* ``network``: pillar feature net, scatter, 2D backbone, head and box decoding;
* ``postprocess``: score threshold, top-k, rotated BEV NMS, LiDAR → camera conversion, FOV test, 2D projection.

The weights are random (the published checkpoint is not available here): the network cost does not
depend on the weights, but post-processing does (random weights score ≈ 0.01, below the 0.1 threshold),
so the benchmark also runs with ``score_thresh = 0`` (4096 boxes into NMS: the worst case).

Usage::

    python benchmarks/bench_pointpillars.py [--data ../shared/data/kitti/object] [--repeats 3]
        [--threads 1,2] [--device cpu] [--json out.json]
"""

from __future__ import annotations

import argparse
import json
import platform
import sys
import time
from pathlib import Path

import numpy as np


def run(data: Path, repeats: int, threads: list[int], device: str, packed: bool) -> list[dict]:
    import torch

    from reidmot.data.kitti_object import KittiObject
    from reidmot.detection.detector import PointPillarsDetector

    ds = KittiObject(data)
    frames = ds.frames()
    scans = [(ds.velodyne(f), ds.calibration(f), ds.image_size(f)) for f in frames]
    rows = []
    for n_threads in threads:
        torch.set_num_threads(n_threads)
        for thresh in (0.1, 0.0):
            torch.manual_seed(0)
            det = PointPillarsDetector(classes=None, device=device, score_thresh=thresh)
            det.model.vfe.packed = packed
            pts, calib, size = scans[0]
            det.detect_scan(pts, calib, size)  # warm-up
            det.times = type(det.times)()
            counts = []
            t0 = time.perf_counter()
            for _ in range(repeats):
                for pts, calib, size in scans:
                    counts.append(len(det.detect_scan(pts, calib, size)))
            wall = (time.perf_counter() - t0) / (repeats * len(scans))
            per = np.array(det.times.per_scan) * 1000
            rows.append({
                "device": device, "threads": n_threads, "score_thresh": thresh, "scans": len(per),
                "points_per_scan": float(np.mean([len(s[0]) for s in scans])),
                "pillarize_ms": float(np.median(per[:, 0])), "network_ms": float(np.median(per[:, 1])),
                "postprocess_ms": float(np.median(per[:, 2])), "total_ms": float(np.median(per.sum(1))),
                "wall_ms_mean": 1000 * wall, "detections_mean": float(np.mean(counts)),
            })
            print(json.dumps(rows[-1]), flush=True)
    return rows


def main(argv=None) -> int:
    from reidmot.data.shared import shared_data_dir

    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    default = shared_data_dir()
    ap.add_argument("--data", type=Path, default=None if default is None else default / "kitti" / "object")
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--threads", default="1,2")
    ap.add_argument("--device", default="cpu")
    ap.add_argument("--dense-pfn", action="store_true", help="use the dense (OpenPCDet-style) PFN path")
    ap.add_argument("--json", type=Path, default=None)
    args = ap.parse_args(argv)
    if args.data is None or not (args.data / "training" / "velodyne").is_dir():
        print("bench_pointpillars: KITTI object scans not found (../shared/data/kitti/object); skipped")
        return 0
    rows = run(args.data, args.repeats, [int(t) for t in args.threads.split(",")], args.device, not args.dense_pfn)
    print("\n| device | threads | score thresh | pillarize ms | network ms | post-process ms | total ms | dets |")
    print("|---|---|---|---|---|---|---|---|")
    for r in rows:
        print(f"| {r['device']} | {r['threads']} | {r['score_thresh']} | {r['pillarize_ms']:.1f} | "
              f"{r['network_ms']:.1f} | {r['postprocess_ms']:.1f} | {r['total_ms']:.1f} | {r['detections_mean']:.0f} |")
    if args.json:
        from reidmot.data.atomic import atomic_write_json

        atomic_write_json(args.json, {"python": sys.version.split()[0], "machine": platform.machine(),
                                      "processor": platform.processor(), "rows": rows})
    return 0


if __name__ == "__main__":
    sys.exit(main())
