"""ReID throughput benchmark: parameters and crops/s per model × d, PyTorch vs onnxruntime (CPU by default).

Writes ``<out>/bench_reid.csv`` and prints a Markdown table for ``docs/benchmarks-reid.md``. Same numbers as
``reidmot reid bench`` (this script only adds the Markdown output and the machine description).

    .venv/bin/python benchmarks/bench_reid.py --models resnet18 mgn --dims 128 2048 --iters 5 --out /tmp/b
"""

from __future__ import annotations

import argparse
import os
import platform

from reidmot.reid.bench import bench_models, write_rows_csv
from reidmot.reid.models import EMBEDDING_DIMS, MODEL_NAMES


def markdown(rows, batches) -> str:
    cols = [f"{be}_fps_b{b}" for b in batches for be in ("torch", "onnx")]
    head = "| model | d | params (M) | " + " | ".join(c.replace("_fps_b", " b") for c in cols) + " |"
    lines = [head, "|" + "---|" * (3 + len(cols))]
    for r in rows:
        vals = " | ".join(f"{r[c]:.1f}" if c in r else "–" for c in cols)
        lines.append(f"| {r['model']} | {r['embedding_dim']} | {r['params'] / 1e6:.2f} | {vals} |")
    return "\n".join(lines)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--models", nargs="*", default=list(MODEL_NAMES))
    ap.add_argument("--dims", nargs="*", type=int, default=[128])
    ap.add_argument("--batches", nargs="*", type=int, default=[1, 16])
    ap.add_argument("--iters", type=int, default=5)
    ap.add_argument("--warmup", type=int, default=1)
    ap.add_argument("--threads", type=int, default=2)
    ap.add_argument("--no-onnx", action="store_true")
    ap.add_argument("--out", default="results/bench_reid")
    a = ap.parse_args()
    rows = bench_models(a.models, a.dims or list(EMBEDDING_DIMS), tuple(a.batches), a.iters, a.warmup, a.threads,
                        onnx=not a.no_onnx)
    path = write_rows_csv(os.path.join(a.out, "bench_reid.csv"), rows)
    print(f"machine: {platform.processor() or platform.machine()}, {os.cpu_count()} logical CPUs, "
          f"{a.threads} threads, load average {os.getloadavg()[0]:.1f}")
    print(markdown(rows, a.batches))
    print(f"wrote {path}")


if __name__ == "__main__":
    main()
