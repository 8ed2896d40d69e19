"""GIoU3D matrix of N×M rotated boxes: reidmot's ``box3d_giou`` (numba and NumPy engines) against per-pair shapely.

The reference computes, for every pair, the BEV intersection (``Polygon.intersection``) and the
convex hull of the union (``union(...).convex_hull``) with shapely, then the same 3D GIoU formula;
it is also the accuracy check (the largest absolute difference of each engine is printed). Boxes are
random pedestrian-sized boxes in a 12 m × 12 m area. Each timing is the best of ``--repeats`` runs of
enough calls to last about ``--min-time`` seconds, in process CPU time; all three are measured in the
same run, and the ratios printed are between them (shapely / engine, NumPy / numba).

    .venv/bin/python benchmarks/bench_giou.py [--sizes 5,20,100] [--repeats 5] [--json out.json]
"""

from __future__ import annotations

import argparse
import json
import os
import time

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")
os.environ.setdefault("OMP_NUM_THREADS", "1")

import numpy as np  # noqa: E402
from shapely.geometry import Polygon  # noqa: E402

from reidmot.geometry.boxes import bev_corners  # noqa: E402
from reidmot.geometry.iou import box3d_giou, numba_enabled  # noqa: E402


def random_boxes(rng: np.random.Generator, n: int) -> np.ndarray:
    """``(n, 7)`` boxes ``[x, y, z, ry, l, w, h]`` (camera frame): pedestrians and a few larger ones."""
    return np.column_stack([
        rng.uniform(-6, 6, n), rng.uniform(1.0, 2.0, n), rng.uniform(8, 20, n), rng.uniform(-np.pi, np.pi, n),
        rng.uniform(0.4, 2.0, n), rng.uniform(0.4, 1.2, n), rng.uniform(1.4, 1.9, n),
    ])


def giou_shapely(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Per-pair shapely GIoU3D (AB3DMOT's definition)."""
    ca, cb = bev_corners(a), bev_corners(b)
    out = np.empty((len(a), len(b)))
    for i in range(len(a)):
        pa = Polygon(ca[i])
        top_a, bot_a, vol_a = a[i, 1] - a[i, 6], a[i, 1], a[i, 4] * a[i, 5] * a[i, 6]
        for j in range(len(b)):
            pb = Polygon(cb[j])
            inter = pa.intersection(pb).area
            hull = pa.union(pb).convex_hull.area
            top_b, bot_b = b[j, 1] - b[j, 6], b[j, 1]
            inter3 = inter * max(0.0, min(bot_a, bot_b) - max(top_a, top_b))
            union3 = vol_a + b[j, 4] * b[j, 5] * b[j, 6] - inter3
            enclose = hull * (max(bot_a, bot_b) - min(top_a, top_b))
            out[i, j] = inter3 / union3 - (enclose - union3) / enclose
    return out


def best_time(fn, repeats: int, min_time: float) -> tuple[float, float]:
    """Best (wall, cpu) seconds per call over ``repeats`` batches of calls lasting ``min_time``."""
    t0 = time.perf_counter()
    fn()
    once = max(time.perf_counter() - t0, 1e-7)
    calls = max(1, int(min_time / once))
    best_wall = best_cpu = float("inf")
    for _ in range(repeats):
        w0, c0 = time.perf_counter(), time.process_time()
        for _ in range(calls):
            fn()
        best_wall = min(best_wall, (time.perf_counter() - w0) / calls)
        best_cpu = min(best_cpu, (time.process_time() - c0) / calls)
    return best_wall, best_cpu


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--sizes", default="5,20,100", help="comma-separated N (N×N matrices)")
    ap.add_argument("--repeats", type=int, default=5)
    ap.add_argument("--min-time", type=float, default=0.2, help="seconds per timed batch")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--json", help="also write the results here")
    args = ap.parse_args(argv)
    rng = np.random.default_rng(args.seed)
    rows = []
    engines = ["numba", "numpy"] if numba_enabled() else ["numpy"]
    print(f"{'N×M':>9} " + " ".join(f"{e + ' µs':>10}" for e in engines) + f" {'shapely µs':>11} "
          + " ".join(f"{'shapely/' + e:>14}" for e in engines) + (f" {'numpy/numba':>11}" if len(engines) == 2 else "")
          + " " + " ".join(f"{'|Δ| ' + e:>11}" for e in engines))
    for n in [int(s) for s in args.sizes.split(",")]:
        a, b = random_boxes(rng, n), random_boxes(rng, n)
        ref_val = giou_shapely(a, b)
        row = {"n": n, "m": n}
        for e in engines:
            row[f"{e}_max_abs_diff"] = float(np.abs(box3d_giou(a, b, engine=e) - ref_val).max())
            row[f"{e}_cpu_us"] = best_time(lambda a=a, b=b, e=e: box3d_giou(a, b, engine=e), args.repeats,
                                           args.min_time)[1] * 1e6
        row["shapely_cpu_us"] = best_time(lambda a=a, b=b: giou_shapely(a, b), max(1, args.repeats // 2),
                                          args.min_time)[1] * 1e6
        for e in engines:
            row[f"shapely_over_{e}"] = row["shapely_cpu_us"] / row[f"{e}_cpu_us"]
        if len(engines) == 2:
            row["numpy_over_numba"] = row["numpy_cpu_us"] / row["numba_cpu_us"]
        rows.append(row)
        print(f"{n:>4}×{n:<4} " + " ".join(f"{row[e + '_cpu_us']:>10.1f}" for e in engines)
              + f" {row['shapely_cpu_us']:>11.1f} " + " ".join(f"{row['shapely_over_' + e]:>13.1f}×" for e in engines)
              + (f" {row['numpy_over_numba']:>10.1f}×" if len(engines) == 2 else "")
              + " " + " ".join(f"{row[e + '_max_abs_diff']:>11.1e}" for e in engines))
    if args.json:
        with open(args.json, "w") as fh:
            json.dump(rows, fh, indent=2)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
