"""``reidmot bag run | from-kitti``: rosbag2 (MCAP / sqlite3) replay through the streaming pipeline, and
KITTI-layout sequences converted to bags. Needs the ``bag`` extra (``rosbags``; no ROS install)."""

from __future__ import annotations

import argparse
from pathlib import Path

import rosbags  # noqa: F401  (the optional extra: a missing one is reported by cli.py)

from reidmot.commands.common import parse_classes, rerun_recording
from reidmot.commands.tracking import add_reid_arguments
from reidmot.tracking.config import PRESETS


def add_tracker_arguments(p: argparse.ArgumentParser) -> None:
    """Tracker, ReID and detector options shared by ``bag run`` and ``ros2``."""
    t = p.add_argument_group("tracker")
    t.add_argument("--preset", default="default", choices=sorted(PRESETS), help="named tracker settings")
    t.add_argument("--config", help="YAML file with TrackerConfig fields (instead of --preset)")
    t.add_argument("--set", action="append", metavar="KEY=VALUE",
                   help="override a TrackerConfig field (repeatable); Class.KEY=VALUE for one class (Car.max_age=2)")
    t.add_argument("--classes", default="Pedestrian",
                   help="comma-separated detection classes tracked (others are dropped); several: one tracker each, "
                        "with its per-class settings")
    a = p.add_argument_group("appearance (ReID)")
    a.add_argument("--assoc", choices=("giou", "emb", "wsum", "two_step"), help="association strategy")
    a.add_argument("--memory", choices=("window", "cma", "ema"), help="appearance memory")
    add_reid_arguments(a)  # the same ReID options (and checks) as track/run
    a.add_argument("--device", default="cpu", help="torch device for the ReID network and the detector (cpu, cuda)")
    d = p.add_argument_group("detector")
    d.add_argument("--detector", default="none", choices=("none", "pointpillars"),
                   help="pointpillars: detect in the LiDAR topic (else the detections topic is used)")
    d.add_argument("--checkpoint", help="PointPillars checkpoint (OpenPCDet pointpillar_7728.pth)")
    from reidmot.commands.detect import add_detector_runtime_args  # --detector-backend, --nms-overlap

    add_detector_runtime_args(d)
    p.add_argument("--max-image-delay", type=float, default=0.05,
                   help="largest |image stamp - LiDAR stamp| (seconds) at which the image is used")
    p.add_argument("--frame-period", type=float, default=0.1,
                   help="sensor period (s) of the motion model: when stamps jump by k >= 2 periods the tracker predicts "
                        "through the lost frames (0: off)")


def build_components(args):
    """``(config, detector, embedder, appearance settings, info)`` from the shared arguments."""
    from reidmot.commands.tracking import appearance_settings_from_args, config_from_args
    from reidmot.online.appearance import AppearanceSettings, resolve_emb_threshold

    cfg = config_from_args(args)
    classes = parse_classes(args.classes)
    info = {"classes": list(classes)}
    from reidmot.commands.tracking import _check_torch_inputs

    _check_torch_inputs(args, cfg)  # torch, --device, weights and checkpoint usable: before any network is built
    detector = embedder = None
    app = AppearanceSettings(model="none")
    if args.reid_model:
        if not cfg.uses_appearance:
            from reidmot.log import get_logger

            get_logger(__name__).warning(f"--reid-model {args.reid_model}: association {cfg.association!r} is "
                                         "geometry only, embeddings are computed but unused (choose --assoc emb, "
                                         "wsum or two_step)")
        from reidmot.online.appearance import EmbedderFactory
        from reidmot.reid.weights import check_trained

        app = appearance_settings_from_args(args, None)
        check_trained(app.model, app.weights, app.allow_untrained)  # refuse a random network first
        embedder = EmbedderFactory(app).get()
        info["reid"] = app.describe()
    cfg = resolve_emb_threshold(cfg, app if args.reid_model else None, embedder)
    if args.detector == "pointpillars":
        from reidmot.detection.detector import PointPillarsDetector

        detector = PointPillarsDetector(checkpoint=args.checkpoint, device=args.device, classes=classes,
                                        score_format="logit", backend=args.detector_backend,
                                        nms_overlap=args.nms_overlap, allow_untrained=args.allow_untrained)
        info["detector"] = {"name": "pointpillars", "checkpoint": args.checkpoint, "backend": args.detector_backend}
    return cfg, detector, embedder, app, info


def _read_calib(path):
    if path is None:
        return None
    from reidmot.data.calibration import read_calibration

    return read_calibration(path)


def _check_eval_inputs(args) -> None:
    """``--kitti-root``: the labels of the evaluated sequences exist (checked before the replay, not after it)."""
    from reidmot.data.kitti import KittiTracking

    kitti = KittiTracking(args.kitti_root)
    split = args.split or args.seq
    names = kitti.split(split) if args.split else [args.seq]
    missing = [str(kitti.sequence(n).label_path) for n in names if not kitti.sequence(n).has_labels()]
    if missing:
        raise FileNotFoundError(f"--kitti-root {args.kitti_root}: no labels to evaluate against: {', '.join(missing)}")


def cmd_run(args) -> int:
    from reidmot.ros.bag import BagTopics, run_bag

    if args.detector == "pointpillars" and not args.lidar_topic:
        raise ValueError("--detector pointpillars needs --lidar-topic")
    if args.detector == "none" and not args.detections_topic:
        raise ValueError("give --detections-topic (precomputed 3D detections), or --lidar-topic with "
                         "--detector pointpillars")
    if not Path(args.bag).exists():
        raise FileNotFoundError(f"--bag {args.bag}: not found")
    calib = _read_calib(args.calib)
    if args.kitti_root:
        _check_eval_inputs(args)
    cfg, detector, embedder, app, info = build_components(args)  # builds the networks: after the cheap checks
    topics = BagTopics(lidar=args.lidar_topic, detections=args.detections_topic if args.detector == "none" else None,
                       image=args.image_topic, camera_info=args.camera_info_topic, pose=args.pose_topic)
    with rerun_recording(args.rerun, "reidmot bag run") as rec:
        run_bag(args.bag, topics, cfg, args.out, seq_name=args.seq, detector=detector, embedder=embedder,
                appearance=app, max_image_delay=args.max_image_delay, calib=calib,
                observer=rec.observe if rec is not None else None,
                run_info=info, frame_period=args.frame_period, classes=tuple(info["classes"]))
    if args.kitti_root:
        from reidmot.commands.tracking import _run_eval

        _run_eval(args.out, args.kitti_root, args.split or args.seq, tuple(c.lower() for c in info["classes"]))
    return 0


def cmd_from_kitti(args) -> int:
    from reidmot.ros.bag import kitti_to_bag

    path = kitti_to_bag(args.kitti_root, args.seq, args.out, detections=args.detections, poses=args.poses,
                        storage=args.storage, images=not args.no_images, lidar=not args.no_lidar,
                        num_frames=args.frames, progress=not args.quiet, score_scale=args.score_scale)
    print(f"bag: {path}")
    return 0


def register(sub) -> None:
    from reidmot.ros.bag import DEFAULT_TOPICS

    bag = sub.add_parser("bag", help="rosbag2 replay (MCAP/sqlite3) and conversion (needs reidmot[bag])")
    bsub = bag.add_subparsers(dest="bag_command", metavar="BAG_COMMAND")
    bsub.required = True

    p = bsub.add_parser("run", help="replay a bag through the tracking pipeline → results folder + tracks bag",
                        formatter_class=argparse.ArgumentDefaultsHelpFormatter)
    p.add_argument("--bag", required=True, help="rosbag2 folder (or .mcap / .db3 inside one)")
    p.add_argument("--out", required=True, help="results folder (config.yaml, data/<seq>.txt, timing.json, tracks/)")
    p.add_argument("--seq", default="0000", help="sequence name of the result file")
    p.add_argument("--detections-topic", default=None,
                   help=f"precomputed 3D detections (PointCloud2 table, docs/robot.md; written as "
                        f"{DEFAULT_TOPICS['detections']})")
    p.add_argument("--lidar-topic", default=None, help=f"PointCloud2 LiDAR scans (e.g. {DEFAULT_TOPICS['lidar']})")
    p.add_argument("--image-topic", default=None, help=f"sensor_msgs/Image (e.g. {DEFAULT_TOPICS['image']})")
    p.add_argument("--camera-info-topic", default=None,
                   help=f"sensor_msgs/CameraInfo, p = P2, r = R0_rect (e.g. {DEFAULT_TOPICS['camera_info']})")
    p.add_argument("--pose-topic", default=None, help=f"nav_msgs/Odometry or PoseStamped (e.g. {DEFAULT_TOPICS['pose']})")
    p.add_argument("--calib", default=None, help="KITTI calibration file (instead of CameraInfo + /tf_static)")
    p.add_argument("--kitti-root", default=None, help="evaluate against this KITTI-layout root's labels")
    p.add_argument("--split", default=None, help="split/seqmap for the evaluation (unset: --seq)")
    p.add_argument("--rerun", type=Path, default=None, metavar="FILE.rrd", help="write a rerun recording")
    add_tracker_arguments(p)
    p.set_defaults(func=cmd_run)

    p = bsub.add_parser("from-kitti", help="convert a KITTI-layout sequence to a rosbag2",
                        formatter_class=argparse.ArgumentDefaultsHelpFormatter)
    p.add_argument("--kitti-root", required=True, help="KITTI tracking root (with training/) or a split folder")
    p.add_argument("--seq", required=True, help="sequence name, e.g. 0016")
    p.add_argument("--out", required=True, help="bag folder to write")
    p.add_argument("--detections", default=None, help="detection file of the sequence (written as detections)")
    p.add_argument("--poses", default=None, help="pose file of the sequence (written as odometry)")
    p.add_argument("--score-scale", default="auto", choices=("auto", "logit", "probability"),
                   help="scale of the detection file's scores (written to the bag as logits): auto = the file's "
                        "'# score_scale:' header, else logit when a score lies outside [0, 1], else an error")
    p.add_argument("--storage", default="mcap", choices=("mcap", "sqlite3"), help="bag storage format")
    p.add_argument("--frames", type=int, default=None, help="first N frames only")
    p.add_argument("--no-images", action="store_true", help="leave the camera images out of the bag")
    p.add_argument("--no-lidar", action="store_true", help="leave the LiDAR scans out of the bag")
    p.add_argument("--quiet", action="store_true", help="no progress bar")
    p.set_defaults(func=cmd_from_kitti)
