"""ReID embedder on CPU: crops/s for torch vs onnxruntime × 1 vs 2 threads × chunk 8 vs 64, in ONE run.

Every configuration embeds the same list of crops through the public ``Embedder.embed`` (preprocessing in
chunks included). Configurations are timed round-robin (one call of each per round, ``--rounds`` rounds) so that
a change of machine load hits all of them alike; the median over rounds is reported, with ratios only between
configurations of this run.

    PYTHONPATH=src python benchmarks/bench_reid_threads.py --rounds 5 --crops 64 [--out results/bench_reid_threads]
"""

from __future__ import annotations

import argparse
import itertools
import json
import os
import platform
import time
from pathlib import Path

import numpy as np


def _crops(n: int, seed: int = 0) -> list[np.ndarray]:
    rng = np.random.default_rng(seed)
    # pedestrian-like crop sizes of KITTI at 5–25 m: 40–200 px tall, aspect 0.41
    hs = rng.integers(40, 200, n)
    return [rng.integers(0, 256, (int(h), max(8, int(0.41 * h)), 3), dtype=np.uint8) for h in hs]


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--model", default="osnet_x0_25")
    ap.add_argument("--weights", default=None, help="default: the real OSNet x0.25 Market weights when present")
    ap.add_argument("--crops", type=int, default=64)
    ap.add_argument("--rounds", type=int, default=5)
    ap.add_argument("--threads", type=int, nargs="*", default=[1, 2])
    ap.add_argument("--chunks", type=int, nargs="*", default=[8, 64])
    ap.add_argument("--out", default="results/bench_reid_threads")
    args = ap.parse_args(argv)

    import torch

    from reidmot.data.shared import shared_data_dir
    from reidmot.reid.embedder import build_embedder

    weights = args.weights
    if weights is None:
        d = shared_data_dir()
        cand = d / "reid" / "weights" / "osnet_x0_25_market1501.pt" if d is not None else None
        weights = str(cand) if cand is not None and cand.is_file() and args.model == "osnet_x0_25" else None
    crops = _crops(args.crops)
    configs = list(itertools.product(("torch", "onnx"), args.threads, args.chunks))
    embedders = {}
    for backend, threads, chunk in configs:
        embedders[(backend, threads, chunk)] = build_embedder(args.model, weights=weights, backend=backend,
                                                              num_threads=threads, batch_size=chunk)
    ref = None
    times: dict = {c: [] for c in configs}
    max_diff = 0.0
    for r in range(args.rounds + 1):  # round 0 is the warm-up
        for c in configs:
            emb = embedders[c]
            if c[0] == "torch":
                torch.set_num_threads(c[1])  # process-wide: set for each torch call
            t0 = time.perf_counter()
            out = emb.embed(crops)
            dt = time.perf_counter() - t0
            if r == 0:
                ref = out if ref is None else ref
                max_diff = max(max_diff, float(np.abs(out - ref).max()))
            else:
                times[c].append(dt)
    rows = []
    for c in configs:
        med = float(np.median(times[c]))
        rows.append({"backend": c[0], "threads": c[1], "chunk": c[2], "crops_per_s": args.crops / med,
                     "median_s": med, "all_s": times[c]})
    base = next(r for r in rows if (r["backend"], r["threads"], r["chunk"]) == ("torch", 1, args.chunks[0]))
    for r in rows:
        r[f"vs_torch_1thread_chunk{args.chunks[0]}"] = r["crops_per_s"] / base["crops_per_s"]
    meta = {"model": args.model, "weights": weights, "crops": args.crops, "rounds": args.rounds,
            "max_abs_diff_between_configs": max_diff, "machine": platform.machine(), "cpus": os.cpu_count(),
            "load_avg": os.getloadavg(), "torch": torch.__version__, "date": time.strftime("%Y-%m-%d %H:%M UTC",
                                                                                            time.gmtime())}
    try:
        import onnxruntime

        meta["onnxruntime"] = onnxruntime.__version__
    except ImportError:  # pragma: no cover
        pass
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    (out / "bench_reid_threads.json").write_text(json.dumps({"meta": meta, "rows": rows}, indent=1))
    key = f"vs_torch_1thread_chunk{args.chunks[0]}"
    lines = [f"| backend | threads | chunk | crops/s | × torch/1 thread/chunk {args.chunks[0]} (same run) |",
             "|---|---|---|---|---|"]
    lines += [f"| {r['backend']} | {r['threads']} | {r['chunk']} | {r['crops_per_s']:.1f} | {r[key]:.2f} |"
              for r in rows]
    print(json.dumps(meta))
    print("\n".join(lines))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
