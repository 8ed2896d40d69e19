"""Geometry-only tracker throughput on the real KITTI val Pedestrian sequences (PointRCNN detections).

Detections are read once (file reading excluded); the timed part is ``Tracker.update`` only, one
fresh tracker per sequence, over all frames of the 11 val sequences (3908 frames, 16814
detections). Each preset is run ``--repeats`` times; the best and the median are reported as
frames/s and detections/s, in wall clock and in process CPU time (a loaded machine inflates the
first), with the ratio to AB3DMOT's own throughput measured on the same machine (342 frames/s with
its Pedestrian defaults, 199 frames/s with the paper's settings; see issue 2).

    .venv/bin/python benchmarks/bench_tracker.py [--presets ab3dmot,paper] [--repeats 5] [--json out.json]

Skips with a message when the shared data (``reidmot.data.shared.shared_data_dir()``) is absent.
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import sys
import time

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")
os.environ.setdefault("OMP_NUM_THREADS", "1")

from reidmot.data.detections import read_detections  # noqa: E402
from reidmot.data.kitti import KittiTracking  # noqa: E402
from reidmot.data.shared import shared_data_dir  # noqa: E402
from reidmot.online.run import sequence_lengths  # noqa: E402
from reidmot.tracking.config import get_preset  # noqa: E402
from reidmot.tracking.tracker import Tracker  # noqa: E402

#: AB3DMOT's tracker frames/s on this machine (issue 2's reference table)
AB3DMOT_FPS = {"ab3dmot": 342.0, "paper": 199.0}


def load_frames(shared) -> list[list]:
    """Per sequence, the list of per-frame ``Detections3D`` (``None`` for frames without any)."""
    kitti = KittiTracking(shared / "kitti" / "tracking")
    det_dir = shared / "kitti" / "detections" / "pointrcnn_Pedestrian"
    sequences = []
    for name, n in sequence_lengths(kitti, "val").items():
        dets = read_detections(det_dir / f"{name}.txt", classes=("Pedestrian",), max_frame=n - 1)
        sequences.append([dets[f] if len(dets[f]) else None for f in range(n)])
    return sequences


def val_frames_or_none():
    """The KITTI val Pedestrian frames of :func:`load_frames`, or ``None`` (with a message) when the
    shared data is absent."""
    shared = shared_data_dir()
    if shared is None or not (shared / "kitti" / "detections" / "pointrcnn_Pedestrian").is_dir():
        print("skipped: the shared KITTI data (../shared/data or $REIDMOT_SHARED_DATA) is not available")
        return None
    return load_frames(shared)


def run_once(sequences, preset: str) -> tuple[float, float]:
    """(wall, cpu) seconds spent in ``Tracker.update`` over all sequences."""
    config = get_preset(preset)
    wall = cpu = 0.0
    for frames in sequences:
        tracker = Tracker(config)
        update = tracker.update
        w0, c0 = time.perf_counter(), time.process_time()
        for dets in frames:
            update(dets)
        wall += time.perf_counter() - w0
        cpu += time.process_time() - c0
    return wall, cpu


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--presets", default="ab3dmot,paper")
    ap.add_argument("--repeats", type=int, default=5)
    ap.add_argument("--json", help="also write the results here")
    args = ap.parse_args(argv)
    sequences = val_frames_or_none()
    if sequences is None:
        return 0
    n_frames = sum(len(s) for s in sequences)
    n_dets = sum(len(d) for s in sequences for d in s if d is not None)
    print(f"KITTI val Pedestrian: {len(sequences)} sequences, {n_frames} frames, {n_dets} detections")
    print(f"{'preset':<10} {'clock':<5} {'best fps':>9} {'median fps':>11} {'best det/s':>11} {'× AB3DMOT':>10}")
    results = {}
    for preset in args.presets.split(","):
        run_once(sequences, preset)  # warm-up
        runs = [run_once(sequences, preset) for _ in range(args.repeats)]
        res = {"frames": n_frames, "detections": n_dets}
        for clock, k in (("wall", 0), ("cpu", 1)):
            secs = [r[k] for r in runs]
            best, med = min(secs), statistics.median(secs)
            res[clock] = {"best_fps": n_frames / best, "median_fps": n_frames / med, "best_dets_per_s": n_dets / best,
                          "median_dets_per_s": n_dets / med, "seconds": secs}
            ratio = res[clock]["best_fps"] / AB3DMOT_FPS[preset] if preset in AB3DMOT_FPS else float("nan")
            res[clock]["ratio_vs_ab3dmot"] = ratio
            print(f"{preset:<10} {clock:<5} {n_frames / best:>9.0f} {n_frames / med:>11.0f} {n_dets / best:>11.0f} "
                  f"{ratio:>9.1f}×")
        results[preset] = res
    if args.json:
        with open(args.json, "w") as fh:
            json.dump(results, fh, indent=2)
    return 0


if __name__ == "__main__":
    sys.exit(main())
