"""Geometry-only tracker throughput on real KITTI detections: compiled (numba) vs NumPy overlap engine, one run.

Detections are read once (file reading excluded); the timed part is ``Tracker.update`` only, one
fresh tracker per sequence, over all frames of the chosen split (KITTI val: 11 sequences, 3908
frames; 16814 PointRCNN Pedestrian detections). For each preset the two engines are run
``--repeats`` times **interleaved** (numba, numpy, numba, numpy, ...) after one warm-up each, so that
the load of a shared machine hits both alike; the best and the median are reported as frames/s and
detections/s in process CPU time and wall clock, and the only ratio printed is numba / NumPy of this
run. The engine is switched with ``REIDMOT_NO_NUMBA`` (read on every overlap call).

AB3DMOT's own throughput is **not** measured here (its code is not installed; see
``docs/benchmarks-tracker.md``): the figures of issue 2 are printed as a labelled reference, never
as a ratio.

``--jit`` also measures the first call's cost in fresh processes: numba import + compile with an
empty cache (``NUMBA_CACHE_DIR`` a new folder), then import + load from that cache.

    .venv/bin/python benchmarks/bench_tracker.py [--presets ab3dmot,paper] [--repeats 5] [--jit]
        [--detections DIR] [--kitti-root DIR] [--split val] [--json out.json]

Skips with a message when the data (by default ``reidmot.data.shared.shared_data_dir()``) is absent.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")
os.environ.setdefault("OMP_NUM_THREADS", "1")

from reidmot.data.detections import read_detections  # noqa: E402
from reidmot.data.kitti import KittiTracking  # noqa: E402
from reidmot.data.shared import shared_data_dir  # noqa: E402
from reidmot.geometry.iou import NO_NUMBA_ENV, numba_enabled  # noqa: E402
from reidmot.online.run import sequence_lengths  # noqa: E402
from reidmot.tracking.config import get_preset  # noqa: E402
from reidmot.tracking.tracker import Tracker  # noqa: E402

#: AB3DMOT's tracker frames/s, measured on this machine for issue 2 (an earlier date, not in this run):
#: a reference figure only, never divided into a ratio here
AB3DMOT_REFERENCE_FPS = {"ab3dmot": 342.0, "paper": 199.0}


def load_frames(det_dir: Path, kitti_root: Path, split: str = "val", classes=("Pedestrian",)) -> list[list]:
    """Per sequence, the list of per-frame ``Detections3D`` (``None`` for frames without any)."""
    kitti = KittiTracking(kitti_root)
    sequences = []
    for name, n in sequence_lengths(kitti, split).items():
        dets = read_detections(det_dir / f"{name}.txt", classes=tuple(classes), max_frame=n - 1)
        sequences.append([dets[f] if len(dets[f]) else None for f in range(n)])
    return sequences


def val_frames_or_none(det_dir=None, kitti_root=None, split: str = "val"):
    """The frames of :func:`load_frames` (by default the shared KITTI val PointRCNN Pedestrian ones), or
    ``None`` (with a message) when the data is absent."""
    shared = shared_data_dir()
    if det_dir is None or kitti_root is None:
        if shared is None:
            print("skipped: the shared KITTI data (../shared/data or $REIDMOT_SHARED_DATA) is not available")
            return None
        det_dir = det_dir or shared / "kitti" / "detections" / "pointrcnn_Pedestrian"
        kitti_root = kitti_root or shared / "kitti" / "tracking"
    det_dir, kitti_root = Path(det_dir), Path(kitti_root)
    for p in (det_dir, kitti_root):
        if not p.is_dir():
            print(f"skipped: {p} is not a folder")
            return None
    return load_frames(det_dir, kitti_root, split)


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


def run_engine(sequences, preset: str, engine: str) -> tuple[float, float]:
    """:func:`run_once` with the overlap engine ``"numba"`` or ``"numpy"``."""
    old = os.environ.get(NO_NUMBA_ENV)
    os.environ[NO_NUMBA_ENV] = "1" if engine == "numpy" else "0"
    try:
        return run_once(sequences, preset)
    finally:
        if old is None:
            del os.environ[NO_NUMBA_ENV]
        else:
            os.environ[NO_NUMBA_ENV] = old


_FIRST_CALL = """
import time
t0 = time.perf_counter()
import numpy as np
from reidmot.geometry.iou import box3d_giou
box3d_giou(np.ones((2, 7)), np.ones((3, 7)))
t1 = time.perf_counter()
from reidmot.tracking.kalman import CompactKalman
CompactKalman().update(np.zeros((26, 26))[:2, :10], np.ones((26, 26))[:2, 10:14], np.ones((2, 7)))
print(t1 - t0, time.perf_counter() - t1)
"""


def jit_cost() -> dict:
    """Seconds of import + first ``box3d_giou`` call, then of the first ``CompactKalman.update``, in a fresh
    process: empty numba cache, then cached; and with the NumPy engine (``REIDMOT_NO_NUMBA=1``, no numba)."""
    out = {}
    with tempfile.TemporaryDirectory() as cache:
        env = dict(os.environ, NUMBA_CACHE_DIR=cache)
        env.pop(NO_NUMBA_ENV, None)
        for key in ("cold", "cached", "numpy_engine"):
            e = dict(env, **{NO_NUMBA_ENV: "1"}) if key == "numpy_engine" else env
            res = subprocess.run([sys.executable, "-c", _FIRST_CALL], env=e, capture_output=True, text=True, check=True)
            giou, kalman = (float(v) for v in res.stdout.split()[-2:])
            out[key] = {"giou": giou, "kalman": kalman}
    return out


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--presets", default="ab3dmot,paper")
    ap.add_argument("--repeats", type=int, default=5)
    ap.add_argument("--detections", help="folder of per-sequence detection files (default: shared PointRCNN Pedestrian)")
    ap.add_argument("--kitti-root", help="KITTI tracking root (default: the shared one)")
    ap.add_argument("--split", default="val")
    ap.add_argument("--jit", action="store_true", help="also measure the first call's JIT cost (cold / cached)")
    ap.add_argument("--json", help="also write the results here")
    args = ap.parse_args(argv)
    sequences = val_frames_or_none(args.detections, args.kitti_root, args.split)
    if sequences is None:
        return 0
    engines = ["numba", "numpy"] if numba_enabled() else ["numpy"]
    if engines == ["numpy"]:
        print(f"numba not available (or {NO_NUMBA_ENV} set): NumPy engine only")
    n_frames = sum(len(s) for s in sequences)
    n_dets = sum(len(d) for s in sequences for d in s if d is not None)
    load0 = os.getloadavg()
    print(f"{platform.node()} {platform.machine()} {os.cpu_count()} CPUs, Python {platform.python_version()}, "
          f"{time.strftime('%Y-%m-%d %H:%M UTC', time.gmtime())}, load average {load0[0]:.2f}")
    print(f"{args.split}: {len(sequences)} sequences, {n_frames} frames, {n_dets} detections")
    results = {"frames": n_frames, "detections": n_dets, "load_before": load0, "presets": {}}
    header = f"{'preset':<10} {'engine':<6} {'clock':<5} {'best fps':>9} {'median fps':>11} {'best det/s':>11} {'µs/frame':>9}"
    print(header)
    for preset in args.presets.split(","):
        runs = {e: [] for e in engines}
        for e in engines:
            run_engine(sequences, preset, e)  # warm-up (and the JIT / cache load)
        for _ in range(args.repeats):
            for e in engines:
                runs[e].append(run_engine(sequences, preset, e))
        res = {}
        for e in engines:
            res[e] = {}
            for clock, k in (("cpu", 1), ("wall", 0)):
                secs = [r[k] for r in runs[e]]
                best, med = min(secs), statistics.median(secs)
                res[e][clock] = {"best_fps": n_frames / best, "median_fps": n_frames / med,
                                 "best_dets_per_s": n_dets / best, "best_us_per_frame": best / n_frames * 1e6,
                                 "seconds": secs}
                print(f"{preset:<10} {e:<6} {clock:<5} {n_frames / best:>9.0f} {n_frames / med:>11.0f} "
                      f"{n_dets / best:>11.0f} {best / n_frames * 1e6:>9.1f}")
        if len(engines) == 2:
            for clock in ("cpu", "wall"):
                r = res["numba"][clock]["best_fps"] / res["numpy"][clock]["best_fps"]
                rm = res["numba"][clock]["median_fps"] / res["numpy"][clock]["median_fps"]
                res[f"numba_over_numpy_{clock}"] = {"best": r, "median": rm}
                print(f"{preset:<10} numba / numpy ({clock}, this run): best {r:.2f}×, median {rm:.2f}×")
        if preset in AB3DMOT_REFERENCE_FPS:
            print(f"{preset:<10} reference, not measured in this run: AB3DMOT {AB3DMOT_REFERENCE_FPS[preset]:.0f} "
                  "frames/s (issue 2, same machine, earlier date)")
        results["presets"][preset] = res
    results["load_after"] = os.getloadavg()
    print(f"load average after: {results['load_after'][0]:.2f}")
    if args.jit and "numba" in engines:
        jit = jit_cost()
        results["first_call_seconds"] = jit
        for key, what in (("cold", "numba, empty cache"), ("cached", "numba, from the cache"),
                          ("numpy_engine", "NumPy engine")):
            print(f"first calls in a fresh process ({what}): import + box3d_giou {jit[key]['giou']:.2f} s, "
                  f"then CompactKalman.update {jit[key]['kalman']:.2f} s")
    if args.json:
        with open(args.json, "w") as fh:
            json.dump(results, fh, indent=2)
    return 0


if __name__ == "__main__":
    sys.exit(main())
