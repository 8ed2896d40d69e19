"""Real-time budget of the streaming pipeline: the simulator's ``crowd`` scene replayed frame by frame (10 Hz
stamps) through :class:`reidmot.online.pipeline.Pipeline`; p50 / p95 / max milliseconds per frame for every stage.

Two configurations, measured in the same run:

* ``precomputed``: the simulator's 3D detections + OSNet x0.25 (Market-1501 weights from the shared data when
  present, else random) on onnxruntime with 1 thread, ``paper_2_step`` association (2-step cascade, CMA memory);
* ``pointpillars``: PointPillars (OpenPCDet KITTI architecture; random weights unless ``--checkpoint``: the timing
  is that of the real network, the detections are meaningless) on the LiDAR scans, same embedder and tracker.

Budget: p95 of the whole frame ≤ 100 ms (the 10 Hz sensor period).

    .venv/bin/python benchmarks/bench_online.py --frames 100 --out results/bench_online
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import time
from pathlib import Path

import numpy as np

BUDGET_MS = 100.0


def percentiles(values) -> dict:
    a = np.asarray(values, dtype=np.float64)
    return {"p50": float(np.percentile(a, 50)), "p95": float(np.percentile(a, 95)), "max": float(a.max())}


def replay(pipe, frames, warmup: int = 3) -> dict:
    warmup = min(warmup, len(frames) // 4)
    from reidmot.online.pipeline import STAGES

    per = {k: [] for k in (*STAGES, "total", "total_cpu")}
    dets = []
    for i, fr in enumerate(frames):
        c0 = time.process_time()
        res = pipe.step(fr)
        cpu = 1000.0 * (time.process_time() - c0)
        if i < warmup:
            continue
        for k, v in res.latency.items():
            per[k].append(v)
        per["total"].append(res.total_ms)
        per["total_cpu"].append(cpu)  # process CPU time: less sensitive to other jobs on a shared machine
        dets.append(len(res.detections))
    out = {k: percentiles(v) for k, v in per.items()}
    out["detections_per_frame"] = float(np.mean(dets)) if dets else 0.0
    out["frames"] = len(per["total"])
    return out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--frames", type=int, default=100)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--out", default="results/bench_online")
    ap.add_argument("--reid-weights", default=None, help="OSNet x0.25 weights (default: the shared data's)")
    ap.add_argument("--checkpoint", default=None, help="PointPillars checkpoint (default: random weights)")
    ap.add_argument("--skip-pointpillars", action="store_true")
    a = ap.parse_args()

    import torch

    torch.set_num_threads(1)
    from reidmot.data.detections import read_detections
    from reidmot.data.kitti import KittiTracking
    from reidmot.data.shared import shared_data_dir
    from reidmot.online.appearance import AppearanceSettings, _read_image
    from reidmot.online.pipeline import Pipeline, SensorFrame
    from reidmot.reid.embedder import build_embedder
    from reidmot.sim import simulate
    from reidmot.tracking.config import get_preset

    out = Path(a.out)
    sim_root = out / "sim"
    if not (sim_root / "detections" / "0000.txt").is_file():
        t0 = time.perf_counter()
        simulate("crowd", a.frames, a.seed, sim_root, seq_name="0000", images=True, lidar=True, progress=True)
        print(f"simulated crowd ({a.frames} frames) in {time.perf_counter() - t0:.0f} s")
    seq = KittiTracking(sim_root).sequence("0000")
    calib = seq.calibration()
    dets = read_detections(sim_root / "detections" / "0000.txt")  # the cached scene may be longer than --frames
    images = [_read_image(seq.image_path(f)) for f in range(a.frames)]
    size = (images[0].shape[1], images[0].shape[0])
    weights = a.reid_weights
    if weights is None and shared_data_dir() is not None:
        w = shared_data_dir() / "reid" / "weights" / "osnet_x0_25_market1501.pt"
        weights = str(w) if w.is_file() else None
    embedder = build_embedder("osnet_x0_25", weights=weights, backend="onnx", num_threads=1)
    # without the shared weights the network is untrained: fine for timing, which is all this measures
    app = AppearanceSettings(model="osnet_x0_25", weights=weights, backend="onnx", allow_untrained=weights is None)
    cfg = get_preset("paper_2_step")
    results = {}

    frames = [SensorFrame(stamp=0.1 * f, detections=dets[f], image=images[f]) for f in range(a.frames)]
    pipe = Pipeline(cfg, calib=calib, image_size=size, embedder=embedder, appearance=app)
    results["precomputed"] = replay(pipe, frames)

    if not a.skip_pointpillars:
        from reidmot.detection.detector import PointPillarsDetector

        det = PointPillarsDetector(checkpoint=a.checkpoint, score_format="logit")
        frames = [SensorFrame(stamp=0.1 * f, points=seq.read_velodyne(f), image=images[f]) for f in range(a.frames)]
        pipe = Pipeline(cfg, calib=calib, image_size=size, detector=det, embedder=embedder, appearance=app)
        results["pointpillars"] = replay(pipe, frames)

    machine = {"cpu": platform.processor() or platform.machine(), "cores": os.cpu_count(), "load_average": os.getloadavg(),
               "python": platform.python_version(), "torch_threads": torch.get_num_threads(), "onnx_threads": 1,
               "reid_weights": weights, "pointpillars_checkpoint": a.checkpoint}
    out.mkdir(parents=True, exist_ok=True)
    (out / "bench_online.json").write_text(json.dumps({"machine": machine, "results": results}, indent=2))
    print(f"crowd scene, {a.frames} frames (first 3 = warm-up, not counted); ms per frame; budget p95 ≤ {BUDGET_MS:.0f} ms; "
          f"load average {machine['load_average'][0]:.1f} on {machine['cores']} cores")
    for name, r in results.items():
        print(f"\n{name} ({r['detections_per_frame']:.1f} detections/frame, {r['frames']} frames)")
        print("| stage | p50 | p95 | max |\n|---|---|---|---|")
        for k in ("detect", "project_crop", "embed", "track", "total", "total_cpu"):
            s = r[k]
            print(f"| {k} | {s['p50']:.2f} | {s['p95']:.2f} | {s['max']:.2f} |")
        verdict = "met" if r["total"]["p95"] <= BUDGET_MS else "missed"
        print(f"budget {verdict}: p95 {r['total']['p95']:.1f} ms vs {BUDGET_MS:.0f} ms")
    print(f"\n{out / 'bench_online.json'}")


if __name__ == "__main__":
    main()
