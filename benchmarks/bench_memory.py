"""Tracker step time with a window gallery of N = 50 vs N = 1 (and CMA / EMA), measured side by side.

A synthetic stream of walking pedestrians with d-dimensional embeddings is tracked with the 2-step
cascade; only ``Tracker.update`` is timed. The paper saw the frame time triple from N = 1 to N = 50
(116 → 370 ms); here the similarity of all tracks to all detections is one matrix product.

    .venv/bin/python benchmarks/bench_memory.py [--people 20] [--frames 400] [--dim 512] [--repeats 5]
"""

from __future__ import annotations

import argparse
import os
import time

# A tracker's small matrix products are fastest single-threaded (and a multi-threaded BLAS on a shared
# 2-core machine is mostly noise); set before NumPy loads BLAS.
os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")
os.environ.setdefault("OMP_NUM_THREADS", "1")

import numpy as np  # noqa: E402

from reidmot.data.detections import Detections3D  # noqa: E402
from reidmot.tracking.config import get_preset  # noqa: E402
from reidmot.tracking.tracker import Tracker  # noqa: E402


def make_stream(people: int, frames: int, dim: int, seed: int = 0):
    rng = np.random.default_rng(seed)
    start = np.column_stack([rng.uniform(-10, 10, people), np.full(people, 1.6), rng.uniform(5, 40, people)])
    vel = rng.normal(0, 0.08, (people, 3))
    vel[:, 1] = 0
    ident = rng.normal(size=(people, dim)).astype(np.float32)
    stream = []
    for f in range(frames):
        keep = rng.random(people) > 0.15
        pos = start + f * vel
        boxes = np.column_stack([pos, np.zeros(people), np.full(people, 0.8), np.full(people, 0.6), np.full(people, 1.75)])
        emb = ident + 0.3 * rng.normal(size=ident.shape).astype(np.float32)
        emb /= np.linalg.norm(emb, axis=1, keepdims=True)
        stream.append(Detections3D(boxes[keep], scores=np.ones(keep.sum()), embeddings=emb[keep]))
    return stream


def time_config(cfg, stream, repeats: int) -> float:
    best = np.inf
    for _ in range(repeats):
        tr = Tracker(cfg)
        t = 0.0
        for d in stream:
            t0 = time.perf_counter()
            tr.update(d)
            t += time.perf_counter() - t0
        best = min(best, t)
    return 1000.0 * best / len(stream)


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--people", type=int, default=20)
    ap.add_argument("--frames", type=int, default=400)
    ap.add_argument("--dim", type=int, default=512)
    ap.add_argument("--repeats", type=int, default=5)
    ap.add_argument("--assoc", default="two_step", choices=("two_step", "wsum", "emb"),
                    help="two_step computes appearance only for the geometric round's leftovers; wsum/emb need all pairs")
    a = ap.parse_args()
    stream = make_stream(a.people, a.frames, a.dim)
    base = get_preset("paper").replace(association=a.assoc, min_hits=1)
    configs = {
        "window N=1": base.replace(memory="window", window_size=1),
        "window N=10": base.replace(memory="window", window_size=10),
        "window N=50": base.replace(memory="window", window_size=50),
        "cma": base.replace(memory="cma"),
        "ema": base.replace(memory="ema"),
    }
    # interleave repeats so that machine noise hits every configuration alike
    results = {k: np.inf for k in configs}
    for _ in range(a.repeats):
        for k, cfg in configs.items():
            results[k] = min(results[k], time_config(cfg, stream, 1))
    print(f"{a.assoc}: {a.people} people, {a.frames} frames, d={a.dim}, best of {a.repeats} (ms per Tracker.update)")
    for k, v in results.items():
        print(f"  {k:12s} {v:7.3f} ms   ratio to N=1: {v / results['window N=1']:.3f}")


if __name__ == "__main__":
    main()
