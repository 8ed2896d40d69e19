"""``reidmot track | eval | run | demo``: tracking and evaluation from the command line."""

from __future__ import annotations

import argparse
from pathlib import Path

from reidmot.tracking.config import PRESETS, TrackerConfig, get_preset


def _parse_value(text: str):
    import yaml

    return yaml.safe_load(text)


def config_from_args(args) -> TrackerConfig:
    """Preset (or YAML file), then ``--set key=value`` overrides, then the dedicated flags."""
    cfg = TrackerConfig.from_yaml(args.config) if getattr(args, "config", None) else get_preset(args.preset)
    changes = {}
    for item in getattr(args, "set", None) or []:
        if "=" not in item:
            raise ValueError(f"--set expects key=value, got {item!r}")
        k, v = item.split("=", 1)
        changes[k.strip()] = _parse_value(v)
    for flag, key in (("assoc", "association"), ("memory", "memory"), ("window", "window_size"),
                      ("ema_alpha", "ema_alpha"), ("wsum_weight", "wsum_weight"), ("emb_threshold", "emb_threshold")):
        v = getattr(args, flag, None)
        if v is not None:
            changes[key] = v
    if getattr(args, "ego_motion", False):
        changes["ego_motion"] = True
    return cfg.replace(**changes) if changes else cfg


def add_track_arguments(p: argparse.ArgumentParser) -> None:
    g = p.add_argument_group("data")
    g.add_argument("--kitti-root", required=True, help="KITTI tracking root (with training/) or a split folder")
    g.add_argument("--detections", help="folder of per-sequence detection files (AB3DMOT or KITTI+score)")
    g.add_argument("--split", default="val", help="val | train | trainval | seqmap file | 0001,0006 (default: val)")
    g.add_argument("--classes", default="Pedestrian", help="comma-separated detection classes to keep")
    g.add_argument("--min-score", type=float, default=None, help="drop detections below this score")
    g.add_argument("--poses", help="folder of per-sequence pose files (for --ego-motion)")
    g.add_argument("--out", required=True, help="results folder (config.yaml, data/<seq>.txt, timing.json…)")
    g.add_argument("--resume", action="store_true", help="skip sequences already written with the same config")
    g.add_argument("--no-progress", action="store_true")
    g.add_argument("--rerun", type=Path, default=None, metavar="FILE.rrd",
                   help="write a rerun recording (points, image with 2D boxes, 3D boxes with IDs, BEV trails; "
                        "needs reidmot[viz])")
    t = p.add_argument_group("tracker")
    t.add_argument("--preset", default="default", choices=sorted(PRESETS), help="named tracker settings")
    t.add_argument("--config", help="YAML file with TrackerConfig fields (instead of --preset)")
    t.add_argument("--set", action="append", metavar="KEY=VALUE", help="override a TrackerConfig field (repeatable)")
    t.add_argument("--ego-motion", action="store_true", help="compensate ego-motion with --poses")
    a = p.add_argument_group("appearance (ReID)")
    a.add_argument("--assoc", choices=("giou", "emb", "wsum", "two_step"), help="association strategy")
    a.add_argument("--memory", choices=("window", "cma", "ema"), help="appearance memory")
    a.add_argument("--window", type=int, help="window gallery size N")
    a.add_argument("--ema-alpha", type=float)
    a.add_argument("--wsum-weight", type=float)
    a.add_argument("--emb-threshold", type=float)
    a.add_argument("--reid-model", help="ReID model name (e.g. osnet_x0_25, mobilenet_v2, colorhist)")
    a.add_argument("--reid-weights", help="ReID weights file")
    a.add_argument("--reid-backend", default="torch", choices=("torch", "onnx"))
    a.add_argument("--reid-dim", type=int, default=None, help="embedding size d of the ReID head")
    a.add_argument("--embed-cache", help="folder for cached embeddings (default: <out>/../.embed-cache)")
    a.add_argument("--device", default="cpu")
    d = p.add_argument_group("detector")
    d.add_argument("--detector", default="file", choices=("file", "pointpillars"),
                   help="file: read --detections; pointpillars: run on the velodyne scans")
    d.add_argument("--checkpoint", help="detector checkpoint (OpenPCDet pointpillar_7728.pth)")
    d.add_argument("--detector-score-format", default="logit", choices=("logit", "probability"),
                   help="scores of the detector's output: logit (default; the scale of PointRCNN's scores that the "
                        "presets' score thresholds use) or probability")


def _run_track(args) -> dict:
    from reidmot.online.run import RunSettings, track_run

    cfg = config_from_args(args)
    if args.detector == "file" and not args.detections:
        raise ValueError("--detections is required with --detector file")
    settings = RunSettings(
        kitti_root=args.kitti_root, detections=args.detections, split=args.split,
        classes=tuple(c.strip() for c in args.classes.split(",")), min_score=args.min_score, poses=args.poses,
    )
    detector = None
    if args.detector == "pointpillars":
        from reidmot.detection.detector import PointPillarsDetector

        detector = PointPillarsDetector(checkpoint=args.checkpoint, device=args.device,
                                        score_format=args.detector_score_format)
        settings.extra["detector"] = {"name": "pointpillars", "checkpoint": args.checkpoint,
                                      "score_format": args.detector_score_format}
    hook_factory = None
    if cfg.uses_appearance and args.reid_model:
        from reidmot.online.appearance import AppearanceSettings, appearance_hook_factory

        app = AppearanceSettings(model=args.reid_model, weights=args.reid_weights, backend=args.reid_backend,
                                 embedding_dim=args.reid_dim, device=args.device,
                                 cache_dir=args.embed_cache or str(Path(args.out).parent / ".embed-cache"))
        settings.extra["reid"] = app.describe()
        hook_factory = appearance_hook_factory(app, settings)
    elif cfg.uses_appearance:
        print(f"note: association {cfg.association!r} without --reid-model: no embeddings, geometry decides")
    print(f"tracker preset: {cfg.name}\n" + "\n".join(f"  {k}: {v}" for k, v in cfg.to_dict().items()))
    rec = None
    if getattr(args, "rerun", None):
        from reidmot.viz import rerun_logger

        rec = rerun_logger(args.rerun, app_id="reidmot run")
    timing = track_run(settings, cfg, args.out, detector=detector, frame_hook_factory=hook_factory,
                       resume=args.resume, progress=not args.no_progress,
                       frame_observer_factory=rec.kitti_observer if rec is not None else None)
    if rec is not None:
        print(f"rerun recording: {rec.close()}")
    print(f"tracked {timing['frames']} frames, {timing['detections']} detections: "
          f"tracker {timing['tracker_fps']:.0f} frames/s, {timing['detections_per_second']:.0f} detections/s "
          f"(file I/O excluded)")
    stages = ", ".join(f"{k} {v:.3f}" for k, v in timing["ms_per_frame"].items())
    print(f"ms/frame: {stages}")
    print(f"results: {args.out}/data/")
    return timing


def _run_eval(results, kitti_root, split, classes) -> dict:
    from reidmot.eval.kitti import format_table
    from reidmot.online.run import evaluate_run

    metrics = evaluate_run(results, kitti_root, split, classes=classes)
    for cls, table in metrics.items():
        print(format_table(table, title=f"{cls} — {results}"))
    print(f"metrics: {Path(results) / 'metrics.json'}, {Path(results) / 'metrics.csv'}")
    return metrics


def cmd_track(args) -> int:
    _run_track(args)
    return 0


def cmd_eval(args) -> int:
    _run_eval(args.results, args.kitti_root, args.split, tuple(c.lower() for c in args.eval_classes.split(",")))
    return 0


def cmd_run(args) -> int:
    _run_track(args)
    _run_eval(args.out, args.kitti_root, args.split, tuple(c.lower() for c in args.eval_classes.split(",")))
    return 0


def cmd_demo(args) -> int:
    from reidmot.online.demo import run_demo

    run_demo(Path(args.out), frames=args.frames, seed=args.seed, scenario=args.scenario,
             preset=args.preset, video=not args.no_video, rerun=args.rerun)
    return 0


def register(sub) -> None:
    p = sub.add_parser("track", help="track a KITTI-layout dataset → results folder")
    add_track_arguments(p)
    p.set_defaults(func=cmd_track)

    p = sub.add_parser("eval", help="evaluate a results folder with TrackEval (HOTA, CLEAR, Identity)")
    p.add_argument("--results", required=True, help="results folder (with data/<seq>.txt)")
    p.add_argument("--kitti-root", required=True)
    p.add_argument("--split", default="val")
    p.add_argument("--eval-classes", default="pedestrian", help="TrackEval classes: pedestrian, car")
    p.set_defaults(func=cmd_eval)

    p = sub.add_parser("run", help="track, then evaluate")
    add_track_arguments(p)
    p.add_argument("--eval-classes", default="pedestrian")
    p.set_defaults(func=cmd_run)

    p = sub.add_parser("demo", help="simulate a scene, track it, evaluate it (no download needed)")
    p.add_argument("--out", default="results/demo")
    p.add_argument("--frames", type=int, default=120)
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--scenario", default="long_occlusion")
    p.add_argument("--preset", default="default", choices=sorted(PRESETS))
    p.add_argument("--no-video", action="store_true")
    p.add_argument("--rerun", type=Path, default=None, metavar="FILE.rrd",
                   help="write a rerun recording of the ReID run (needs reidmot[viz])")
    p.set_defaults(func=cmd_demo)

