"""Real-time budget of the streaming pipeline: embed every detection vs embeddings on demand, in one run.

The simulator's ``crowd`` and ``long_occlusion`` scenes (precomputed 3D detections, camera images, 10 Hz stamps) are
replayed frame by frame through :class:`reidmot.online.pipeline.Pipeline` with the ``paper_2_step`` tracker (2-step
cascade, CMA memory) and OSNet x0.25 (Market-1501 weights from the shared data when present) on onnxruntime with one
thread. Two pipelines step **alternately on the same frames** (so a change of machine load hits both alike):

* ``every``: ``embed_policy: all``, every detection cropped and embedded each frame (the behaviour before issue 20);
* ``on_demand``: the tracker asks for what it uses (``--policy``, default :data:`DEFAULT_ON_DEMAND`).

Reported per scene and policy: p50 / p95 / max milliseconds per frame (whole frame and each stage), crops per
frame (mean, p95), and the on-demand / every ratios; and, in a **fresh process** per case (``--fresh-frames``
frames of ``crowd``, on demand), the first frame's cost against the median frame, with and without
:meth:`Pipeline.warm_up`. Both pipelines are warmed up before the first timed frame.

Budget (issue 20): p95 ≤ 50 ms per frame with two_step + OSNet on ``crowd`` on a quiet machine (≤ 100 ms under load);
the first frame within 2× the median.

A LiDAR configuration (its own code path, :func:`bench_pointpillars`; ``--skip-pointpillars`` leaves it out) runs the
detector on the scans of ``crowd`` (the shipped pedestrian detector ``sim-pedestrian`` unless ``--checkpoint``) before the
same embedder and tracker.

    .venv/bin/python benchmarks/bench_online.py --frames 100 --out results/bench_online --skip-pointpillars
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import subprocess
import sys
import time
from pathlib import Path

import numpy as np

BUDGET_MS = 50.0  # p95 per frame, quiet machine (issue 20); under load: LOADED_BUDGET_MS
LOADED_BUDGET_MS = 100.0
SCENES = ("crowd", "long_occlusion")
#: the on-demand policy of this benchmark: the one chosen on validation seeds (reidmot.tracking.config)
from reidmot.tracking.config import ON_DEMAND_DEFAULT as DEFAULT_ON_DEMAND  # noqa: E402


def percentiles(values) -> dict:
    a = np.asarray(values, dtype=np.float64)
    if a.size == 0:
        return {"p50": float("nan"), "p95": float("nan"), "max": float("nan"), "mean": float("nan")}
    return {"p50": float(np.percentile(a, 50)), "p95": float(np.percentile(a, 95)), "max": float(a.max()),
            "mean": float(a.mean())}


def _collect(per: dict, res, cpu_ms: float) -> None:
    for k, v in res.latency.items():
        per.setdefault(k, []).append(v)
    per.setdefault("total", []).append(res.total_ms)
    per.setdefault("total_cpu", []).append(cpu_ms)  # process CPU time: less sensitive to other jobs
    per.setdefault("crops", []).append(res.crops)
    per.setdefault("detections", []).append(len(res.detections))


def replay_alternating(pipes: dict, frames) -> dict:
    """Step every pipeline through ``frames``, alternating them frame by frame; per pipeline, every frame counts
    (they were warmed up)."""
    per = {name: {} for name in pipes}
    order = list(pipes)
    for i, fr in enumerate(frames):
        for name in order if i % 2 == 0 else order[::-1]:  # neither always goes first
            c0 = time.process_time()
            res = pipes[name].step(fr)
            _collect(per[name], res, 1000.0 * (time.process_time() - c0))
    out = {}
    for name, p in per.items():
        out[name] = {k: percentiles(v) for k, v in p.items()}
        out[name]["frames"] = len(p["total"])
        out[name]["first_frame_ms"] = p["total"][0]
    return out


def scene(out: Path, name: str, frames: int, seed: int, lidar: bool):
    """The simulated scene (written once under ``out``): (sequence, detections, images, calibration)."""
    from reidmot.data.detections import read_detections
    from reidmot.data.kitti import KittiTracking
    from reidmot.online.appearance import _read_image
    from reidmot.sim import simulate

    root = out / f"sim_{name}"
    marker = root / "bench_scene.json"
    want = {"scenario": name, "frames": frames, "seed": seed, "lidar": lidar}
    have = json.loads(marker.read_text()) if marker.is_file() else {}
    if not (have and all(have[k] == want[k] for k in ("scenario", "seed")) and have["frames"] >= frames
            and (have["lidar"] or not lidar)):  # a longer scene (or one with LiDAR) serves a shorter run
        t0 = time.perf_counter()
        simulate(name, frames, seed, root, seq_name="0000", images=True, lidar=lidar, progress=sys.stderr.isatty())
        marker.write_text(json.dumps(want))
        print(f"simulated {name} ({frames} frames) in {time.perf_counter() - t0:.0f} s", flush=True)
    seq = KittiTracking(root).sequence("0000")
    dets = read_detections(root / "detections" / "0000.txt")
    images = [_read_image(seq.image_path(f)) for f in range(frames)]
    return seq, dets, images, seq.calibration()


def make_embedder(weights, input_size, threads: int = 1):
    from reidmot.reid.embedder import build_embedder

    return build_embedder("osnet_x0_25", weights=weights, backend="onnx", num_threads=threads, input_size=input_size)


def bench_precomputed(out: Path, frames: int, seed: int, weights, input_size, policy: dict,
                      small_input=None) -> dict:
    """Every scene: the policies alternately through one Pipeline each (every detection and on demand with the
    same embedder; with ``small_input``, also on demand with the network run at that input size)."""
    from reidmot.online.appearance import AppearanceSettings
    from reidmot.online.pipeline import Pipeline, SensorFrame
    from reidmot.tracking.config import get_preset

    embedder = make_embedder(weights, input_size)
    app = AppearanceSettings(model="osnet_x0_25", weights=weights, backend="onnx", allow_untrained=weights is None)
    base = get_preset("paper_2_step")
    configs = {"every": (base.replace(embed_policy="all"), embedder), "on_demand": (base.replace(**policy), embedder)}
    if small_input:
        configs[f"on_demand {small_input[0]}x{small_input[1]}"] = (base.replace(**policy),
                                                                   make_embedder(weights, small_input))
    results = {}
    for name in SCENES:
        seq, dets, images, calib = scene(out, name, frames, seed, lidar=name == "crowd")
        size = (images[0].shape[1], images[0].shape[0])
        fr = [SensorFrame(stamp=0.1 * f, detections=dets[f], image=images[f]) for f in range(frames)]
        pipes = {k: Pipeline(c, calib=calib, image_size=size, embedder=e, appearance=app)
                 for k, (c, e) in configs.items()}
        for p in pipes.values():
            p.warm_up()
        results[name] = replay_alternating(pipes, fr)
    return results


_FRESH = r"""
import json, sys, time
import numpy as np
from reidmot.data.detections import read_detections
from reidmot.data.kitti import KittiTracking
from reidmot.online.appearance import AppearanceSettings, _read_image
from reidmot.online.pipeline import Pipeline, SensorFrame
from reidmot.reid.embedder import build_embedder
from reidmot.tracking.config import get_preset
a = json.loads(sys.argv[1])
t_start = time.perf_counter()
emb = build_embedder("osnet_x0_25", weights=a["weights"], backend="onnx", num_threads=1,
                     input_size=tuple(a["input_size"]) if a["input_size"] else None)
seq = KittiTracking(a["root"]).sequence("0000")
dets = read_detections(a["root"] + "/detections/0000.txt")
images = [_read_image(seq.image_path(f)) for f in range(a["frames"])]
app = AppearanceSettings(model="osnet_x0_25", weights=a["weights"], backend="onnx", allow_untrained=a["weights"] is None)
pipe = Pipeline(get_preset("paper_2_step").replace(**a["policy"]), calib=seq.calibration(),
                image_size=(images[0].shape[1], images[0].shape[0]), embedder=emb, appearance=app)
warm = pipe.warm_up() if a["warm_up"] else None
ms, crops = [], []
for f in range(a["frames"]):
    t0 = time.perf_counter()
    r = pipe.step(SensorFrame(stamp=0.1 * f, detections=dets[f], image=images[f]))
    ms.append(1000.0 * (time.perf_counter() - t0))
    crops.append(r.crops)
print(json.dumps({"ms": ms, "crops": crops, "warm_up_s": warm, "import_to_ready_s": time.perf_counter() - t_start}))
"""


def bench_first_frame(out: Path, frames: int, weights, input_size, policy: dict) -> dict:
    """A fresh Python process per case: the first tracked frame's cost against the median, with and without the
    warm-up step (the import of reidmot and the build of the embedder come before either and are not counted), with
    the numba kernels' on-disk cache in place and with an empty one (``NUMBA_CACHE_DIR``: a fresh install, where the
    kernels are compiled)."""
    import tempfile

    root = str(out / "sim_crowd")
    res = {}
    for cold in (False, True):
        for warm in (True, False):
            arg = json.dumps({"root": root, "frames": frames, "weights": weights, "policy": policy, "warm_up": warm,
                              "input_size": list(input_size) if input_size else None})
            with tempfile.TemporaryDirectory() as cache:
                env = dict(os.environ, **({"NUMBA_CACHE_DIR": cache} if cold else {}))
                p = subprocess.run([sys.executable, "-c", _FRESH, arg], capture_output=True, text=True, check=True,
                                   env=env)
            r = json.loads(p.stdout.strip().splitlines()[-1])
            med = float(np.median(r["ms"][1:]))
            early = int(np.argmax(r["ms"][:3]))  # frame 0 has no tracks yet: the first association is frame 1
            res[("empty numba cache, " if cold else "") + ("warm_up" if warm else "no_warm_up")] = {
                "first_ms": r["ms"][0], "median_ms": med, "ratio": r["ms"][0] / med, "warm_up_s": r["warm_up_s"],
                "first_crops": r["crops"][0], "worst_of_first_3_ms": r["ms"][early], "worst_frame": early,
                "worst_ratio": r["ms"][early] / med, "ms_first_5": r["ms"][:5]}
    return res


def bench_pointpillars(out: Path, frames: int, seed: int, weights, input_size, checkpoint) -> dict:
    """The LiDAR configuration: PointPillars on the ``crowd`` scans, then the same embedder (every detection) and
    tracker. ``checkpoint``: ``sim-pedestrian`` (the shipped detector, the default) or a checkpoint file."""
    from reidmot.detection.detector import PointPillarsDetector
    from reidmot.online.appearance import AppearanceSettings
    from reidmot.online.pipeline import Pipeline, SensorFrame
    from reidmot.tracking.config import get_preset

    seq, _, images, calib = scene(out, "crowd", frames, seed, lidar=True)
    embedder = make_embedder(weights, input_size)
    app = AppearanceSettings(model="osnet_x0_25", weights=weights, backend="onnx", allow_untrained=weights is None)
    det = PointPillarsDetector(checkpoint=checkpoint, score_format="logit", threads=1)
    size = (images[0].shape[1], images[0].shape[0])
    fr = [SensorFrame(stamp=0.1 * f, points=seq.read_velodyne(f), image=images[f]) for f in range(frames)]
    pipe = Pipeline(get_preset("paper_2_step"), calib=calib, image_size=size, detector=det, embedder=embedder,
                    appearance=app)
    pipe.warm_up()
    return replay_alternating({"pointpillars": pipe}, fr)["pointpillars"]


def _parse_size(text: str | None):
    if not text:
        return None
    h, w = (int(v) for v in text.lower().split("x"))
    return (h, w)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--frames", type=int, default=100)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--out", default="results/bench_online")
    ap.add_argument("--reid-weights", default=None, help="OSNet x0.25 weights (default: the shared data's)")
    ap.add_argument("--input-size", default=None, help="embedder input HxW, e.g. 128x64 (default: the model's)")
    ap.add_argument("--small-input", default="128x64", help="also on demand at this input size ('' : not)")
    ap.add_argument("--policy", default=None, help="on-demand TrackerConfig fields as JSON (default: DEFAULT_ON_DEMAND)")
    ap.add_argument("--fresh-frames", type=int, default=40, help="frames tracked in each fresh process")
    ap.add_argument("--skip-pointpillars", action="store_true", help="leave out the LiDAR configuration (slow)")
    ap.add_argument("--only-first-frame", action="store_true",
                    help="redo only the fresh-process part, into the existing bench_online.json of --out")
    ap.add_argument("--checkpoint", default="sim-pedestrian",
                    help="PointPillars checkpoint (default: sim-pedestrian, the shipped pedestrian detector)")
    a = ap.parse_args()

    import torch

    torch.set_num_threads(1)
    from reidmot.data.shared import shared_data_dir

    out = Path(a.out)
    out.mkdir(parents=True, exist_ok=True)
    weights = a.reid_weights
    if weights is None and shared_data_dir() is not None:
        w = shared_data_dir() / "reid" / "weights" / "osnet_x0_25_market1501.pt"
        weights = str(w) if w.is_file() else None
    input_size = _parse_size(a.input_size)
    policy = dict(DEFAULT_ON_DEMAND, **(json.loads(a.policy) if a.policy else {}))
    if a.only_first_frame:
        rec = json.loads((out / "bench_online.json").read_text())
        rec["results"]["first_frame"] = bench_first_frame(out, min(a.fresh_frames, a.frames), weights, input_size,
                                                          policy)
        rec["machine"]["load_average_first_frame"] = os.getloadavg()
        (out / "bench_online.json").write_text(json.dumps(rec, indent=2))
        print_report(rec["results"], rec["machine"], a.frames)
        return
    load_before = os.getloadavg()
    t0 = time.perf_counter()
    results = {"precomputed": bench_precomputed(out, a.frames, a.seed, weights, input_size, policy,
                                                _parse_size(a.small_input))}
    results["first_frame"] = bench_first_frame(out, min(a.fresh_frames, a.frames), weights, input_size, policy)
    if not a.skip_pointpillars:
        results["pointpillars"] = bench_pointpillars(out, a.frames, a.seed, weights, input_size, a.checkpoint)
    machine = {"cpu": platform.processor() or platform.machine(), "cores": os.cpu_count(),
               "load_average_before": load_before, "load_average_after": os.getloadavg(),
               "python": platform.python_version(), "onnx_threads": 1, "reid_weights": weights,
               "input_size": input_size, "policy": policy, "wall_s": time.perf_counter() - t0,
               "pointpillars_checkpoint": a.checkpoint}
    (out / "bench_online.json").write_text(json.dumps({"machine": machine, "results": results}, indent=2))
    print_report(results, machine, a.frames)
    print(f"\n{out / 'bench_online.json'}")


def print_report(results: dict, machine: dict, frames: int) -> None:
    la = machine["load_average_before"][0], machine["load_average_after"][0]
    print(f"two_step + OSNet x0.25 (onnxruntime, 1 thread, input {machine['input_size'] or 'the model default'}), "
          f"{frames} frames per scene, the two policies alternating frame by frame; load average {la[0]:.1f} → "
          f"{la[1]:.1f} on {machine['cores']} cores; on-demand policy {machine['policy']}")
    for name, r in results["precomputed"].items():
        e = r["every"]
        pols = list(r)
        print(f"\n{name} ({e['detections']['mean']:.1f} detections/frame): ms per frame, p50 / p95 / max")
        print("| stage | " + " | ".join(pols) + " |\n|---|" + "---|" * len(pols))
        for k in ("project_crop", "embed", "track", "total", "total_cpu"):
            print(f"| {k} | " + " | ".join(" / ".join(f"{r[p][k][q]:.1f}" for q in ("p50", "p95", "max"))
                                           for p in pols) + " |")
        print("| crops/frame (mean / p95 / max) | " + " | ".join(
            f"{r[p]['crops']['mean']:.1f} / {r[p]['crops']['p95']:.0f} / {r[p]['crops']['max']:.0f}" for p in pols)
            + " |")
        for p in pols[1:]:
            o = r[p]
            print(f"{p} / every: total p50 {o['total']['p50'] / e['total']['p50']:.2f}, p95 "
                  f"{o['total']['p95'] / e['total']['p95']:.2f}, CPU p95 {o['total_cpu']['p95'] / e['total_cpu']['p95']:.2f}"
                  f", crops {o['crops']['mean'] / max(e['crops']['mean'], 1e-9):.2f}")
            if name == "crowd":
                p95 = o["total"]["p95"]
                print(f"  target p95 ≤ {BUDGET_MS:.0f} ms (quiet) / ≤ {LOADED_BUDGET_MS:.0f} ms (loaded): {p} p95 "
                      f"{p95:.1f} ms wall, {o['total_cpu']['p95']:.1f} ms CPU: {'met' if p95 <= BUDGET_MS else 'missed'}"
                      f" (quiet target), {'met' if p95 <= LOADED_BUDGET_MS else 'missed'} (loaded target)")
    ff = results["first_frame"]
    print("\nfirst frame in a fresh process (crowd, on demand):")
    for k, v in ff.items():
        print(f"  {k}: first frame {v['first_ms']:.1f} ms, worst of the first 3 (frame {v['worst_frame']}) "
              f"{v['worst_of_first_3_ms']:.1f} ms vs median {v['median_ms']:.1f} ms = {v['worst_ratio']:.2f}×"
              + (f"; warm-up {v['warm_up_s']['total']:.2f} s before it" if v["warm_up_s"] else ""))
    if "pointpillars" in results:
        r = results["pointpillars"]
        print("\npointpillars (LiDAR detector + every detection embedded): ms per frame")
        for k in ("detect", "project_crop", "embed", "track", "total"):
            print(f"  {k}: p50 {r[k]['p50']:.1f}, p95 {r[k]['p95']:.1f}, max {r[k]['max']:.1f}")


if __name__ == "__main__":
    main()
