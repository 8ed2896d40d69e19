"""``reidmot sim``: write a simulated KITTI-layout sequence (and optionally ReID crops)."""

from __future__ import annotations

import argparse
import os
import sys
import time
from pathlib import Path


def register(subparsers) -> None:
    from reidmot.sim.scenarios import DEFAULT_SCENARIO, SCENARIOS

    p = subparsers.add_parser(
        "sim",
        help="simulate a scenario: camera images, LiDAR, ground truth and 3D detections in KITTI layout",
        description="Simulate a robot-view scenario and write it in the KITTI tracking layout "
        "(training/{label_02,calib,image_02,velodyne}, poses/, detections/, evaluate_tracking.seqmap.sim).",
        formatter_class=argparse.ArgumentDefaultsHelpFormatter,
    )
    p.add_argument("--scenario", choices=SCENARIOS, default=DEFAULT_SCENARIO, help="which simulated scene")
    p.add_argument("--frames", type=int, default=150, help="number of frames (10 per second)")
    p.add_argument("--seed", type=int, default=0, help="random seed (the scene and the sensor noise)")
    p.add_argument("--out", type=Path, required=True, help="output root (other sequences there are kept)")
    p.add_argument("--seq", default="0000", help="sequence name")
    p.add_argument("--no-images", action="store_true", help="do not render camera images")
    p.add_argument("--no-lidar", action="store_true", help="do not write LiDAR scans")
    p.add_argument("--width", type=int, default=1242, help="image width (the intrinsics scale with it)")
    p.add_argument("--height", type=int, default=375, help="image height")
    p.add_argument("--azimuth-res", type=float, default=0.18, help="LiDAR azimuth resolution (degrees)")
    p.add_argument("--reid-crops", type=Path, default=None, metavar="DIR",
                   help="also export Market-1501-style ReID crops of every identity to DIR")
    p.add_argument("--workers", type=int, default=min(2, os.cpu_count() or 1),
                   help="processes rendering frames in parallel (the output does not depend on it)")
    p.add_argument("--quiet", action="store_true", help="no progress bar")
    p.add_argument("--format", choices=("kitti", "rosbag2"), default="kitti",
                   help="rosbag2: also write the sequence as a bag (LiDAR, image, CameraInfo, detections, odometry; "
                        "needs reidmot[bag])")
    p.add_argument("--bag", type=Path, default=None, help="bag folder for --format rosbag2 (default: <out>/bags/<seq>)")
    p.add_argument("--storage", choices=("mcap", "sqlite3"), default="mcap", help="bag storage for --format rosbag2")
    p.add_argument("--rerun", type=Path, default=None, metavar="FILE.rrd",
                   help="write a rerun recording of the scene (points, image, ground-truth boxes; needs reidmot[viz])")
    p.set_defaults(func=run)


def run(args) -> int:
    from reidmot.sim import SimConfig, export_reid_crops, simulate

    for flag, value, low in (("--frames", args.frames, 1), ("--width", args.width, 16), ("--height", args.height, 16),
                             ("--workers", args.workers, 1)):
        if value < low:
            raise ValueError(f"{flag} must be >= {low}, got {value}")
    if not 0.0 < args.azimuth_res <= 10.0:
        raise ValueError(f"--azimuth-res must be in (0, 10] degrees, got {args.azimuth_res}")
    import importlib.util

    for wanted, module, extra in ((args.format == "rosbag2", "rosbags", "bag"), (args.rerun is not None, "rerun", "viz")):
        if wanted and importlib.util.find_spec(module) is None:
            flag = "--format rosbag2" if module == "rosbags" else "--rerun"
            raise ValueError(f"{flag} needs {module}, which is not installed: pip install 'reidmot[{extra}]'")
    cfg = SimConfig(image_width=args.width, image_height=args.height, lidar_azimuth_res=args.azimuth_res)
    t0 = time.perf_counter()
    res = simulate(args.scenario, args.frames, args.seed, args.out, seq_name=args.seq, images=not args.no_images,
                   lidar=not args.no_lidar, progress=not args.quiet and sys.stderr.isatty(), config=cfg, workers=args.workers)
    dt = time.perf_counter() - t0
    print(f"simulated {args.scenario!r} seed {args.seed}: {args.frames} frames in {dt:.1f} s "
          f"({dt / args.frames * 1000:.0f} ms/frame)")
    print(f"  labels      {res.label_path}")
    print(f"  calibration {res.calib_path}")
    print(f"  detections  {res.detections_path}")
    print(f"  poses       {res.poses_path}")
    print(f"  seqmap      {res.seqmap_path}")
    if res.image_dir:
        print(f"  images      {res.image_dir}")
    if res.velodyne_dir:
        print(f"  velodyne    {res.velodyne_dir}")
    if args.reid_crops is not None:
        info = export_reid_crops(res, args.reid_crops)
        print(f"  reid crops  {args.reid_crops} ({info})")
    if args.format == "rosbag2":
        from reidmot.ros.bag import kitti_to_bag
        bag = kitti_to_bag(res.root, args.seq, args.bag or Path(args.out) / "bags" / args.seq,
                           detections=res.detections_path, poses=res.poses_path, storage=args.storage,
                           images=not args.no_images, lidar=not args.no_lidar, num_frames=args.frames,
                           score_scale="logit")  # the simulated detector's scores are logits
        print(f"  rosbag2     {bag} ({args.storage})")
    if args.rerun is not None:
        from reidmot.viz.rerun_log import log_kitti_sequence

        print(f"  rerun       {log_kitti_sequence(res.root, args.seq, args.rerun, num_frames=args.frames)}")
    return 0
