"""Simulator rendering time per frame: camera image and LiDAR scan measured separately.

For each scenario, ``--frames`` frames are rendered at full KITTI resolution (1242x375, 64 beams at
the default azimuth resolution) and each stage is timed on its own (wall clock and CPU time):

* ``camera cast``   z-buffered ray casting of every pixel (geometry only: what labels need)
* ``camera shade``  lighting, shadows, haze, blur, noise (only when images are written)
* ``png``           PNG encoding
* ``lidar``         full 360° scan: ray casting with materials, noise, dropout, reflectance
* ``lidar front``   the geometry-only LiDAR pass over the camera's view (point counts for the
  simulated detector when no scan is written)
* ``labels+dets``   projection, occlusion levels, the simulated detector

``--end-to-end N`` also times ``simulate(crowd, N frames, images and LiDAR)`` with 1 and with 2
worker processes (the files are identical either way).

    .venv/bin/python benchmarks/bench_sim_render.py [--frames 20] [--scenarios crowd,crossing]
        [--end-to-end 300] [--json out.json]
"""

from __future__ import annotations

import argparse
import json
import os
import tempfile
import time

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")
os.environ.setdefault("OMP_NUM_THREADS", "1")

import numpy as np  # noqa: E402

from reidmot.sim import SceneRunner, simulate  # noqa: E402
from reidmot.sim.camera import encode_png  # noqa: E402
from reidmot.sim.lidar import encode_velodyne  # noqa: E402
from reidmot.sim.simulate import _IMAGE, _LIDAR, _rng  # noqa: E402


class Timer:
    def __init__(self):
        self.wall: dict[str, float] = {}
        self.cpu: dict[str, float] = {}

    def __call__(self, name, fn, *a, **k):
        w, c = time.perf_counter(), time.process_time()
        out = fn(*a, **k)
        self.wall[name] = self.wall.get(name, 0.0) + time.perf_counter() - w
        self.cpu[name] = self.cpu.get(name, 0.0) + time.process_time() - c
        return out


def bench_scenario(name: str, frames: int, seed: int = 0) -> dict:
    t = Timer()
    run = t("setup (scene + kinematics)", SceneRunner, name, frames, seed)
    people = []
    n_points = []
    for f in range(frames):
        pose = run.scene.ego_poses[f]
        geom = t("body poses", run.geometry, f)
        people.append(len(geom.persons))
        cam = t("camera cast", run.renderer.cast_frame, geom, pose, True)
        img = t("camera shade", run.renderer.shade, cam, geom, pose, run.lighting, f, _rng(seed, _IMAGE, f))
        t("png", encode_png, img)
        scan, _owner = t("lidar", run.scanner.scan, geom, pose, _rng(seed, _LIDAR, f))
        t("bin", encode_velodyne, scan)
        n_points.append(len(scan))
        t("lidar front (no scan written)", run.scanner.cast_frame, geom, pose, False, True)
        t("camera cast (geometry only)", run.renderer.cast_frame, geom, pose, False)
    per = {k: 1000 * v / frames for k, v in t.wall.items() if not k.startswith("setup")}
    cpu = {k: 1000 * v / frames for k, v in t.cpu.items() if not k.startswith("setup")}
    image_ms = per["camera cast"] + per["camera shade"] + per["png"]
    lidar_ms = per["lidar"] + per["bin"]
    return {
        "scenario": name,
        "frames": frames,
        "people_drawn_per_frame": float(np.mean(people)),
        "lidar_points_per_scan": float(np.mean(n_points)),
        "setup_s": t.wall["setup (scene + kinematics)"],
        "ms_per_frame_wall": per,
        "ms_per_frame_cpu": cpu,
        "image_ms_per_frame": image_ms,
        "lidar_ms_per_frame": lidar_ms,
    }


def _cpu() -> float:
    import resource

    a, b = resource.getrusage(resource.RUSAGE_SELF), resource.getrusage(resource.RUSAGE_CHILDREN)
    return a.ru_utime + a.ru_stime + b.ru_utime + b.ru_stime


def end_to_end(frames: int, workers: int) -> tuple[float, float]:
    """Wall seconds and CPU seconds (this process and its workers) of a full crowd run."""
    with tempfile.TemporaryDirectory() as d:
        w, c = time.perf_counter(), _cpu()
        simulate("crowd", frames, 0, d, images=True, lidar=True, workers=workers)
        return time.perf_counter() - w, _cpu() - c


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--frames", type=int, default=20)
    ap.add_argument("--scenarios", default="crowd,crossing,long_occlusion,robot_moving")
    ap.add_argument("--end-to-end", type=int, default=0, metavar="N", help="also time a full N-frame crowd run")
    ap.add_argument("--json", default=None)
    args = ap.parse_args()
    print(f"cores: {os.cpu_count()}, load average: {os.getloadavg()[0]:.2f} (other processes slow the wall clock)")
    results = []
    for name in args.scenarios.split(","):
        r = bench_scenario(name, args.frames)
        results.append(r)
        print(f"\n{name}: {r['people_drawn_per_frame']:.1f} people drawn, {r['lidar_points_per_scan']:.0f} LiDAR points/scan, "
              f"setup {r['setup_s']:.1f} s")
        print(f"  {'stage':34s} {'wall ms/frame':>14s} {'cpu ms/frame':>13s}")
        for k, v in r["ms_per_frame_wall"].items():
            print(f"  {k:34s} {v:14.1f} {r['ms_per_frame_cpu'][k]:13.1f}")
        print(f"  image (cast + shade + png)        {r['image_ms_per_frame']:14.1f}")
        print(f"  LiDAR (scan + bin)                {r['lidar_ms_per_frame']:14.1f}")
    e2e = {}
    if args.end_to_end:
        for workers in (1, 2):
            load = os.getloadavg()[0]
            wall, cpu = end_to_end(args.end_to_end, workers)
            e2e[workers] = {"wall_s": wall, "cpu_s": cpu, "load_before": load}
            print(f"\nsimulate('crowd', {args.end_to_end}, images+LiDAR, workers={workers}): {wall:.1f} s wall "
                  f"({1000 * wall / args.end_to_end:.0f} ms/frame), {cpu:.1f} CPU s "
                  f"({1000 * cpu / args.end_to_end:.0f} CPU ms/frame); load average before: {load:.2f}")
    if args.json:
        with open(args.json, "w") as fh:
            json.dump({"scenarios": results, "end_to_end": e2e, "cores": os.cpu_count()}, fh, indent=1)


if __name__ == "__main__":
    main()
