"""PointPillars (OpenPCDet's KITTI architecture) per scan on real full KITTI scans: PyTorch vs ONNX Runtime vs
OpenVINO for the whole network, measured side by side in one run, with their outputs compared.

Per scan, wall clock and process CPU time of ``detect_scan`` (FOV crop + pillarisation, network, box decoding,
post-processing) for each backend; the backends run **interleaved** (scan 0 on every backend, scan 1 on every
backend, ...) after one warm-up each, ``--repeats`` times over the 3 scans, so that a loaded machine slows
them alike. Printed: the median per-scan times, the stage split (``pillarize`` / ``network`` /
``postprocess``), the ratio of each backend to PyTorch **in this run**, and the largest difference of the raw
network outputs and of the final boxes/scores against PyTorch. ``--breakdown`` also times the PyTorch
network's parts (pillar feature net, scatter, 2D backbone, head) to show where the time goes.

The weights are random but realistic (seeded; BatchNorm running statistics drawn away from 0/1), since the
published checkpoint is not available here: the network cost does not depend on the weights. With random
weights every score is ≈ 0.01, so ``--score-thresh 0`` (the default) sends the top 4096 boxes through NMS,
the worst case for post-processing.

    python benchmarks/bench_pointpillars.py [--data ../shared/data/kitti/object] [--repeats 3] [--threads 2]
        [--backends torch,onnxruntime,openvino] [--breakdown] [--device cpu] [--json out.json]

``--model shipped`` times the shipped pedestrian detector (``sim-pedestrian``, its trained weights and its score
threshold 0.1) on ``--sim-frames`` scans of the simulator's ``crowd`` scene (seed 0, 360° 64-beam scans, written
under ``--sim-out``) instead of OpenPCDet's architecture on the KITTI scans.
"""

from __future__ import annotations

import argparse
import importlib.util
import json
import os
import platform
import sys
import time
from pathlib import Path

import numpy as np


def realistic_model(seed: int = 0):
    import torch

    from reidmot.detection.pointpillars import PointPillars

    torch.manual_seed(seed)
    model = PointPillars()
    g = torch.Generator().manual_seed(seed)
    for m in model.modules():
        if isinstance(m, (torch.nn.BatchNorm1d, torch.nn.BatchNorm2d)):
            m.running_mean.copy_(torch.rand(m.running_mean.shape, generator=g) * 0.2 - 0.1)
            m.running_var.copy_(torch.rand(m.running_var.shape, generator=g) + 0.5)
    return model.eval()


def breakdown(det, scans, repeats: int) -> dict:
    """Median ms of the PyTorch network's parts on the scans (pillar feature net, scatter, backbone, head)."""
    import torch

    from reidmot.detection.detector import fov_mask
    from reidmot.detection.pillars import pillarize
    from reidmot.detection.pointpillars import scatter_to_bev

    m, cfg = det.model, det.cfg
    times = {"pfn": [], "scatter": [], "backbone": [], "head": [], "decode": []}
    gx, gy, _ = cfg.grid_size
    with torch.no_grad():
        for _ in range(repeats):
            for pts, calib, size in scans:
                p = pts[fov_mask(pts, calib, size)][:, :4]
                pil = pillarize(torch.from_numpy(np.ascontiguousarray(p)), cfg.point_cloud_range, cfg.voxel_size,
                                cfg.max_points_per_pillar, cfg.max_pillars_test)
                t0 = time.perf_counter()
                f = m.vfe(pil)
                t1 = time.perf_counter()
                bev = scatter_to_bev(f, pil.coords, 1, gx, gy)
                t2 = time.perf_counter()
                x = m.backbone_2d(bev)
                t3 = time.perf_counter()
                cls, box, dirs = m.dense_head(x)
                t4 = time.perf_counter()
                m.decode(box, dirs)
                t5 = time.perf_counter()
                for k, a, b in (("pfn", t0, t1), ("scatter", t1, t2), ("backbone", t2, t3), ("head", t3, t4),
                                ("decode", t4, t5)):
                    times[k].append(1000 * (b - a))
    return {k: float(np.median(v)) for k, v in times.items()}


def sim_scans(out: Path, frames: int) -> list:
    """``(points, calib, image size)`` of the first ``frames`` scans of the simulated ``crowd`` scene (seed 0)."""
    from reidmot.data.kitti import KittiTracking
    from reidmot.sim import simulate

    if not (out / "training" / "velodyne" / "0000" / f"{frames - 1:06d}.bin").is_file():
        simulate("crowd", frames, 0, out, seq_name="0000", images=False, lidar=True, progress=False)
    seq = KittiTracking(out).sequence("0000")
    return [(seq.read_velodyne(f), seq.calibration(), (1242, 375)) for f in range(frames)]


#: --variants: architecture choices around the shipped model (timing only: random weights, AP not measured here)
VARIANTS = {
    "shipped (35.84 × 30.72 m, 0.16 m pillars, 32/32/64, up 32)": {},
    "range 25.6 × 20.48 m": {"x_range": (0.0, 25.6), "y_half": 10.24},
    "pillars 0.32 m (112 × 96)": {"voxel_size": (0.32, 0.32, 4.0)},
    "filters 16/16/32, up 16": {"num_filters": (16, 16, 32), "num_upsample_filters": (16, 16, 16), "pfn_filters": (16,)},
    "filters 64/64/128, up 64": {"num_filters": (64, 64, 128), "num_upsample_filters": (64, 64, 64), "pfn_filters": (64,)},
}


def time_variants(scans, threads: int, backends, repeats: int) -> dict:
    """Median detect_scan ms per variant of the shipped architecture and backend (random weights, same scans)."""
    from dataclasses import asdict

    from reidmot.detection.checkpoint import read_checkpoint
    from reidmot.detection.config import PointPillarsConfig, small_config
    from reidmot.detection.detector import PointPillarsDetector
    from reidmot.detection.shipped import SHIPPED_CHECKPOINT

    base = PointPillarsConfig.from_dict(dict(read_checkpoint(SHIPPED_CHECKPOINT)["reidmot"]["config"]))
    out = {}
    for name, change in VARIANTS.items():
        kw = {k: v for k, v in asdict(base).items() if k in ("layer_nums", "num_filters", "num_upsample_filters",
                                                               "pfn_filters", "voxel_size")}
        x0, y0, _, x1, y1, _ = base.point_cloud_range
        kw.update({"x_range": (x0, x1), "y_half": y1})
        kw.update(change)
        cfg = small_config(**kw)
        row = {"grid": list(cfg.grid_size[:2])}
        for b in backends:
            det = PointPillarsDetector(config=cfg, classes=None, backend=b, threads=threads, allow_untrained=True)
            det.crop_to_range_first = True  # as for a trained reidmot checkpoint
            det.detect_scan(*scans[0])
            det.times = type(det.times)()
            wall = []
            for _ in range(repeats):
                for sc in scans:
                    t0 = time.perf_counter()
                    det.detect_scan(*sc)
                    wall.append(1000 * (time.perf_counter() - t0))
            row[b] = {"wall_ms": float(np.median(wall)), "network_ms": det.times.ms_per_scan()["network_ms"]}
        out[name] = row
    return out


def run(args) -> dict:
    import torch

    from reidmot.data.kitti_object import KittiObject
    from reidmot.detection.detector import PointPillarsDetector
    from reidmot.detection.runtime import export_onnx

    torch.set_num_threads(args.threads)
    if args.model == "shipped":
        scans = sim_scans(args.sim_out, args.sim_frames)
        from reidmot.detection.checkpoint import config_from_checkpoint, load_weights, read_checkpoint
        from reidmot.detection.pointpillars import PointPillars
        from reidmot.detection.shipped import SHIPPED_CHECKPOINT

        state = read_checkpoint(SHIPPED_CHECKPOINT)
        model = PointPillars(config_from_checkpoint(state))
        load_weights(model, state)
        model.eval()
    else:
        ds = KittiObject(args.data)
        scans = [(ds.velodyne(f), ds.calibration(f), ds.image_size(f)) for f in ds.frames()]
        model = realistic_model()
        state = {"model_state": model.state_dict()}
        if args.score_thresh is None:
            args.score_thresh = 0.0
    t0 = time.perf_counter()
    graph = export_onnx(model)
    export_s = time.perf_counter() - t0
    backends = [b for b in args.backends.split(",") if b == "torch" or importlib.util.find_spec(b) is not None]
    missing = sorted(set(args.backends.split(",")) - set(backends))
    if missing:
        print(f"not installed, skipped: {', '.join(missing)}")
    dets = {}
    build_s = {}
    for b in backends:
        det = PointPillarsDetector(state, device=args.device, classes=None, score_thresh=args.score_thresh,
                                   backend=b, threads=args.threads)
        t0 = time.perf_counter()
        if b != "torch":
            from reidmot.detection.runtime import NetworkRunner

            det._runner = NetworkRunner(det.model, b, threads=args.threads, onnx=graph)
        det.network()
        build_s[b] = time.perf_counter() - t0
        det.detect_scan(*scans[0])  # warm-up
        det.times = type(det.times)()
        dets[b] = det
    wall = {b: [] for b in backends}
    cpu = {b: [] for b in backends}
    outputs = {b: [] for b in backends}
    load0 = os.getloadavg()
    for r in range(args.repeats):
        for pts, calib, size in scans:
            for b in backends:
                w0, c0 = time.perf_counter(), time.process_time()
                d = dets[b].detect_scan(pts, calib, size)
                wall[b].append(1000 * (time.perf_counter() - w0))
                cpu[b].append(1000 * (time.process_time() - c0))
                if r == 0:
                    outputs[b].append(d)
    load1 = os.getloadavg()
    # raw network outputs on every scan, against PyTorch
    raw_diff = {}
    from reidmot.detection.detector import fov_mask
    from reidmot.detection.pillars import pillarize

    cfg = model.cfg
    with torch.no_grad():
        pillars = []
        for pts, calib, size in scans:
            p = pts[fov_mask(pts, calib, size)][:, :4]
            pillars.append(pillarize(torch.from_numpy(np.ascontiguousarray(p)), cfg.point_cloud_range, cfg.voxel_size,
                                     cfg.max_points_per_pillar, cfg.max_pillars_test))
        ref = [dets["torch"].network()(p) for p in pillars] if "torch" in dets else None
        for b in backends:
            if ref is None or b == "torch":
                continue
            got = [dets[b].network()(p) for p in pillars]
            raw_diff[b] = max(float((x - y).abs().max()) for o, rf in zip(got, ref, strict=True)
                              for x, y in zip(o, rf, strict=True))
    rows = {}
    for b in backends:
        per = np.array(dets[b].times.per_scan) * 1000
        row = {"wall_ms": float(np.median(wall[b])), "cpu_ms": float(np.median(cpu[b])),
               "pillarize_ms": float(np.median(per[:, 0])), "network_ms": float(np.median(per[:, 1])),
               "postprocess_ms": float(np.median(per[:, 2])), "build_s": build_s[b],
               "detections": [len(d) for d in outputs[b]]}
        if "torch" in backends and b != "torch":
            row["wall_ratio_vs_torch"] = float(np.median(wall["torch"]) / np.median(wall[b]))
            row["cpu_ratio_vs_torch"] = float(np.median(cpu["torch"]) / np.median(cpu[b]))
            row["network_ratio_vs_torch"] = float(np.median(np.array(dets["torch"].times.per_scan)[:, 1])
                                                  / np.median(per[:, 1] / 1000))
            row["raw_max_abs_diff"] = raw_diff[b]
            same = [len(a) == len(t) for a, t in zip(outputs[b], outputs["torch"], strict=True)]
            row["same_box_count_every_scan"] = all(same)
            if all(same):
                row["box_max_abs_diff"] = max((float(np.abs(a.boxes - t.boxes).max()) if len(a) else 0.0)
                                              for a, t in zip(outputs[b], outputs["torch"], strict=True))
                row["score_max_abs_diff"] = max((float(np.abs(a.scores - t.scores).max()) if len(a) else 0.0)
                                                for a, t in zip(outputs[b], outputs["torch"], strict=True))
        rows[b] = row
    out = {"scans": len(scans), "repeats": args.repeats, "threads": args.threads, "score_thresh": args.score_thresh,
           "export_s": export_s, "load_before": load0, "load_after": load1, "backends": rows}
    if args.breakdown and "torch" in dets:
        out["torch_breakdown_ms"] = breakdown(dets["torch"], scans, 1)
    if getattr(args, "variants", False):
        out["variants"] = time_variants(scans, args.threads, backends, args.repeats)
    return out


def main(argv=None) -> int:
    from reidmot.data.shared import shared_data_dir

    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    default = shared_data_dir()
    ap.add_argument("--data", type=Path, default=None if default is None else default / "kitti" / "object")
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--threads", type=int, default=2, help="CPU threads of every backend")
    ap.add_argument("--backends", default="torch,onnxruntime,openvino")
    ap.add_argument("--score-thresh", type=float, default=None,
                    help="default: 0 for the KITTI model (worst case for NMS), the checkpoint's for --model shipped")
    ap.add_argument("--model", choices=("kitti", "shipped"), default="kitti",
                    help="kitti: OpenPCDet's architecture on the KITTI scans; shipped: sim-pedestrian on simulated scans")
    ap.add_argument("--sim-frames", type=int, default=20, help="--model shipped: simulated crowd scans")
    ap.add_argument("--sim-out", type=Path, default=Path("results/bench_pointpillars_sim"))
    ap.add_argument("--variants", action="store_true",
                    help="--model shipped: also time range/pillar-size/channel variants (random weights)")
    ap.add_argument("--breakdown", action="store_true", help="also time the PyTorch network's parts")
    ap.add_argument("--device", default="cpu")
    ap.add_argument("--json", type=Path, default=None)
    args = ap.parse_args(argv)
    if args.model == "kitti" and (args.data is None or not (args.data / "training" / "velodyne").is_dir()):
        print("bench_pointpillars: KITTI object scans not found (../shared/data/kitti/object); skipped")
        return 0
    print(f"{platform.node()} {platform.machine()} {os.cpu_count()} CPUs, "
          f"{time.strftime('%Y-%m-%d %H:%M UTC', time.gmtime())}, {args.threads} threads")
    res = run(args)
    print(f"ONNX export of the whole network: {res['export_s']:.1f} s; load average {res['load_before'][0]:.1f} "
          f"→ {res['load_after'][0]:.1f}")
    print("| backend | wall ms/scan | CPU ms/scan | pillarize | network | post-process | × PyTorch (wall, this run) "
          "| × PyTorch (network) | max Δ raw | max Δ boxes | max Δ scores |")
    print("|---|---|---|---|---|---|---|---|---|---|---|")
    for b, r in res["backends"].items():
        ratio = f"{r['wall_ratio_vs_torch']:.2f}×" if "wall_ratio_vs_torch" in r else "–"
        nratio = f"{r['network_ratio_vs_torch']:.2f}×" if "network_ratio_vs_torch" in r else "–"
        raw = f"{r['raw_max_abs_diff']:.1e}" if "raw_max_abs_diff" in r else "–"
        bx = f"{r['box_max_abs_diff']:.1e}" if "box_max_abs_diff" in r else "–"
        sc = f"{r['score_max_abs_diff']:.1e}" if "score_max_abs_diff" in r else "–"
        print(f"| {b} | {r['wall_ms']:.0f} | {r['cpu_ms']:.0f} | {r['pillarize_ms']:.0f} | {r['network_ms']:.0f} | "
              f"{r['postprocess_ms']:.0f} | {ratio} | {nratio} | {raw} | {bx} | {sc} |")
    if "torch_breakdown_ms" in res:
        print("PyTorch network parts, ms (one pass):", json.dumps({k: round(v, 1) for k, v in res["torch_breakdown_ms"].items()}))
    if "variants" in res:
        names = [b for b in res["backends"]]
        print("| variant (random weights, timing only) | grid | " + " | ".join(f"{b} ms/scan (network)" for b in names)
              + " |")
        print("|---|---|" + "---|" * len(names))
        for v, r in res["variants"].items():
            print(f"| {v} | {r['grid'][0]} × {r['grid'][1]} | "
                  + " | ".join(f"{r[b]['wall_ms']:.0f} ({r[b]['network_ms']:.0f})" for b in names) + " |")
    if args.json:
        from reidmot.data.atomic import atomic_write_json

        atomic_write_json(args.json, {"python": sys.version.split()[0], "machine": platform.machine(), **res})
    return 0


if __name__ == "__main__":
    sys.exit(main())
