"""The robot's whole frame from raw sensors: the shipped pedestrian detector + tracker + on-demand appearance on the
simulator's ``crowd`` scene, against the same tracker and appearance on the simulator's precomputed detections,
the two pipelines alternating frame by frame (same frames, same run). CPU milliseconds per frame (process time:
on a loaded machine the wall clock measures the neighbours), p50 / p95 / max per stage; target (issue 23) p95 ≤ 100 ms.

Reuses ``bench_online.py``'s scene, embedder (OSNet x0.25, ONNX Runtime, 1 thread) and replay; the tracker is
``paper_2_step`` with the on-demand policy (``reidmot.tracking.config.ON_DEMAND_DEFAULT``). The detector runs on
one thread: ``--runtime onnx`` (NumPy + ONNX Runtime, the default) or ``torch`` (``PointPillarsDetector``, its
``auto`` network backend).

    .venv/bin/python benchmarks/bench_lidar_pipeline.py --frames 40 --out results/bench_lidar_pipeline
"""

from __future__ import annotations

import argparse
import os
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))

import bench_online as bo  # noqa: E402


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--frames", type=int, default=40)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--out", type=Path, default=Path("results/bench_lidar_pipeline"))
    ap.add_argument("--runtime", choices=("onnx", "torch"), default="onnx")
    a = ap.parse_args()
    from reidmot.data.atomic import atomic_write_json
    from reidmot.data.shared import shared_data_dir
    from reidmot.detection.shipped import shipped_detector, tuned_output_min_score
    from reidmot.online.appearance import AppearanceSettings
    from reidmot.online.pipeline import Pipeline, SensorFrame
    from reidmot.tracking.config import ON_DEMAND_DEFAULT, get_preset

    weights = None
    if shared_data_dir() is not None:
        w = shared_data_dir() / "reid" / "weights" / "osnet_x0_25_market1501.pt"
        weights = str(w) if w.is_file() else None
    seq, dets, images, calib = bo.scene(a.out, "crowd", a.frames, a.seed, lidar=True)
    size = (images[0].shape[1], images[0].shape[0])
    app = AppearanceSettings(model="osnet_x0_25", weights=weights, backend="onnx", allow_untrained=weights is None)
    base = get_preset("paper_2_step").replace(**ON_DEMAND_DEFAULT)
    threshold = tuned_output_min_score()
    if threshold is None:
        raise SystemExit("the shipped detector's provenance records no tuned output_min_score")
    detector = shipped_detector(runtime=a.runtime, score_format="logit", threads=1)
    pipes = {
        "precomputed detections": Pipeline(base, calib=calib, image_size=size, embedder=bo.make_embedder(weights, None),
                                           appearance=app),
        "shipped detector": Pipeline(base.replace(output_min_score=threshold), calib=calib, image_size=size,
                                     detector=detector, embedder=bo.make_embedder(weights, None), appearance=app),
    }
    for p in pipes.values():
        p.warm_up()
    frames = {
        "precomputed detections": [SensorFrame(stamp=0.1 * f, detections=dets[f], image=images[f])
                                   for f in range(a.frames)],
        "shipped detector": [SensorFrame(stamp=0.1 * f, points=seq.read_velodyne(f), image=images[f])
                             for f in range(a.frames)],
    }
    load0 = os.getloadavg()
    per = {name: {} for name in pipes}
    for i in range(a.frames):
        for name in (list(pipes) if i % 2 == 0 else list(pipes)[::-1]):
            c0 = time.process_time()
            res = pipes[name].step(frames[name][i])
            bo._collect(per[name], res, 1000.0 * (time.process_time() - c0))
    load1 = os.getloadavg()
    out = {name: {k: bo.percentiles(v) for k, v in p.items()} for name, p in per.items()}
    rec = {"frames": a.frames, "runtime": a.runtime, "detector": repr(detector), "load": [load0, load1],
           "reid_weights": weights, "policy": ON_DEMAND_DEFAULT, "results": out}
    a.out.mkdir(parents=True, exist_ok=True)
    atomic_write_json(a.out / "bench_lidar_pipeline.json", rec, default=str)
    print(f"crowd, {a.frames} frames, CPU ms per frame (process time), load {load0[0]:.1f} → {load1[0]:.1f}; "
          f"detector {detector!r}")
    for name, r in out.items():
        print(f"  {name}: " + "; ".join(f"{k} p50 {v['p50']:.1f} p95 {v['p95']:.1f}" for k, v in r.items()
                                         if isinstance(v, dict) and "p95" in v))
    for k in ("total_cpu", "total"):
        ratio = out["shipped detector"][k]["p95"] / max(out["precomputed detections"][k]["p95"], 1e-9)
        print(f"  p95 {k} (ms): shipped detector {out['shipped detector'][k]['p95']:.1f}, precomputed "
              f"{out['precomputed detections'][k]['p95']:.1f}: {ratio:.2f}× (same run); target 100 ms")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
