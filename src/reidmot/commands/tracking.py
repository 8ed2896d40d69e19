"""``reidmot track | eval | run | demo``: tracking and evaluation from the command line."""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from reidmot.tracking.config import PRESETS, TrackerConfig, coerce_field, get_preset


def load_config(path) -> TrackerConfig:
    """``--config FILE``: always a file (a missing one is an error, never parsed as YAML text)."""
    p = Path(path)
    if not p.is_file():
        raise FileNotFoundError(f"--config {p}: file not found")
    return TrackerConfig.from_yaml(p)


def split_class_key(key: str) -> tuple[str | None, str]:
    """``"Car.max_age"`` → ``("Car", "max_age")``; ``"max_age"`` → ``(None, "max_age")`` (per-class settings,
    issue 15). The value is converted separately, by the same function as for a plain key."""
    cls, dot, name = key.strip().rpartition(".")
    if not dot:
        return None, name
    if not cls or not name:
        raise ValueError(f"--set {key}: expected Class.field=value (e.g. Car.max_age=2)")
    return cls, name


def config_from_args(args) -> TrackerConfig:
    """Preset (or YAML file), then ``--set key=value`` overrides (coerced by each field's declared type), then
    the dedicated flags. ``--set Class.key=value`` overrides a field for one class only (``TrackerConfig.per_class``)."""
    cfg = load_config(args.config) if getattr(args, "config", None) else get_preset(args.preset)
    changes = {}
    class_changes: dict[str, dict] = {}
    for item in getattr(args, "set", None) or []:
        if "=" not in item:
            raise ValueError(f"--set expects key=value, got {item!r}")
        k, v = item.split("=", 1)
        cls, k = split_class_key(k)
        if cls is None:
            changes[k] = coerce_field(TrackerConfig, k, v, where="--set ")
        else:
            class_changes.setdefault(cls, {})[k] = coerce_field(TrackerConfig, k, v, where=f"--set per_class[{cls}]: ")
    for flag, key in (("assoc", "association"), ("memory", "memory"), ("window", "window_size"),
                      ("ema_alpha", "ema_alpha"), ("wsum_weight", "wsum_weight"), ("emb_threshold", "emb_threshold")):
        v = getattr(args, flag, None)
        if v is not None:
            changes[key] = v
    if getattr(args, "ego_motion", False):
        changes["ego_motion"] = True
    cfg = cfg.replace(**changes) if changes else cfg
    for cls, ch in class_changes.items():
        cfg = cfg.with_class_override(cls, **ch)
    _warn_without_effect(cfg, changes, class_changes, getattr(args, "classes", None))
    return cfg


def _warn_without_effect(cfg: TrackerConfig, changes: dict, class_changes: dict, classes_arg) -> None:
    """A base field that every tracked class overrides (``--set max_age=8`` on ``ab3dmot``, whose Pedestrian
    settings carry ``max_age: 4``), or a class that is not tracked, changes nothing: say so, once each."""
    if not isinstance(classes_arg, str):
        return
    classes = [c.strip() for c in classes_arg.split(",") if c.strip()]
    if not classes:
        return
    from reidmot.log import get_logger

    log = get_logger(__name__)
    for k in changes:
        shadow = [c for c in classes if k in (cfg.per_class or {}).get(c, {})]
        if len(shadow) == len(classes):
            vals = ", ".join(f"{c}.{k}={cfg.for_class(c).to_dict()[k]}" for c in shadow)
            log.warning(f"{k}={changes[k]} has no effect: {cfg.name!r} sets it per class ({vals}); "
                        f"use --set {shadow[0]}.{k}=... to change it")
    for cls in class_changes:
        if cls not in classes:
            log.warning(f"--set {cls}.…: class {cls} is not tracked (--classes {','.join(classes)}); no effect")


def describe_config(cfg: TrackerConfig, classes=None) -> str:
    """The printed configuration: every base field, then each tracked class's overrides."""
    lines = [f"tracker preset: {cfg.name}"]
    lines += [f"  {k}: {v}" for k, v in cfg.to_dict().items() if k != "per_class"]
    shown = list(classes) if classes else list(cfg.per_class)
    for c in shown:
        diff = {k: v for k, v in cfg.for_class(c).to_dict().items()
                if k not in ("per_class", "name") and v != getattr(cfg, k)}
        lines.append(f"  class {c}: " + (", ".join(f"{k}={v}" for k, v in diff.items()) or "(base settings)"))
    return "\n".join(lines)


def show_progress(args) -> bool:
    """Progress bars only on a terminal (no carriage returns or escape codes in a log file or a pipe)."""
    return not getattr(args, "no_progress", False) and sys.stderr.isatty()


def emb_threshold_arg(text: str):
    """``--emb-threshold``: a cosine similarity in [-1, 1] or ``auto`` (the embedder's calibrated threshold)."""
    if text.strip().lower() == "auto":
        return "auto"
    try:
        v = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a number in [-1, 1] or 'auto', got {text!r}") from None
    if not -1.0 <= v <= 1.0:
        raise argparse.ArgumentTypeError(f"expected a number in [-1, 1] or 'auto', got {text!r}")
    return v


def add_reid_arguments(a, threshold: bool = True) -> None:
    """The ReID options shared by ``track``/``run`` and the ``study`` commands."""
    if threshold:
        a.add_argument("--emb-threshold", type=emb_threshold_arg,
                       help="appearance similarity threshold, or 'auto': the ReID model's calibrated threshold "
                            "('reidmot reid calibrate'; the paper presets keep 0.9)")
    a.add_argument("--reid-model",
                   help="ReID model: a zoo name (osnet_x0_25, resnet18, mobilenet_v2, mgn…; needs the reid extra), "
                        "color_histogram (no torch), a checkpoint .pt or an .onnx file")
    a.add_argument("--reid-weights", help="ReID weights file")
    a.add_argument("--reid-backend", default="auto", choices=("auto", "torch", "onnx"),
                   help="auto (default): onnxruntime on CPU when installed, else torch")
    a.add_argument("--reid-dim", type=int, default=None, help="embedding size d of the ReID head")
    a.add_argument("--reid-threads", type=int, default=1, help="CPU threads of the ReID network (default 1)")
    a.add_argument("--reid-calibration", help="calibration JSON for emb_threshold auto (unset: the sidecar "
                                              "<weights>.calibration.json)")
    a.add_argument("--allow-untrained", action="store_true",
                   help="accept a ReID model or a detector checkpoint without trained weights (random networks "
                        "match almost anything: for timing runs only)")


def appearance_settings_from_args(args, cache_dir: str):
    from reidmot.online.appearance import AppearanceSettings

    return AppearanceSettings(model=args.reid_model, weights=args.reid_weights, backend=args.reid_backend,
                              embedding_dim=args.reid_dim, device=args.device, cache_dir=cache_dir,
                              num_threads=args.reid_threads, allow_untrained=args.allow_untrained,
                              calibration=args.reid_calibration)


def add_track_arguments(p: argparse.ArgumentParser) -> None:
    g = p.add_argument_group("data")
    g.add_argument("--kitti-root", required=True, help="KITTI tracking root (with training/) or a split folder")
    g.add_argument("--detections", help="folder of per-sequence detection files (AB3DMOT or KITTI+score); for "
                   "several classes: a parent of *_<Class> folders (pointrcnn_Car, …) or Class=DIR,Class=DIR")
    g.add_argument("--split", default="val", help="val | train | trainval | seqmap file | 0001,0006 (default: val)")
    g.add_argument("--classes", default="Pedestrian",
                   help="comma-separated detection classes; several are tracked in one pass, one tracker each")
    g.add_argument("--min-score", type=float, default=None,
                   help="drop detections below this score (in the unit of the detection files)")
    g.add_argument("--score-scale", default="auto", choices=("auto", "logit", "probability"),
                   help="scale of the detection scores: logit (PointRCNN), probability (in [0, 1]) or auto (default: "
                        "logit when any score lies outside [0, 1], else an error asking which). Score thresholds are "
                        "logits; probabilities are converted with ln(p / (1 - p))")
    g.add_argument("--poses", help="folder of per-sequence pose files (for --ego-motion)")
    g.add_argument("--out", required=True, help="results folder (config.yaml, data/<seq>.txt, timing.json…)")
    g.add_argument("--resume", action="store_true",
                   help="skip sequences already written with the same config and unchanged inputs (also continues an "
                        "interrupted run)")
    g.add_argument("--no-progress", action="store_true", help="no progress bars (they are off anyway when stderr is "
                                                              "not a terminal)")
    g.add_argument("--rerun", type=Path, default=None, metavar="FILE.rrd",
                   help="write a rerun recording (points, image with 2D boxes, 3D boxes with IDs, BEV trails; "
                        "needs reidmot[viz])")
    t = p.add_argument_group("tracker")
    t.add_argument("--preset", default="default", choices=sorted(PRESETS), help="named tracker settings")
    t.add_argument("--config", help="YAML file with TrackerConfig fields (instead of --preset; e.g. from reidmot tune)")
    t.add_argument("--set", action="append", metavar="KEY=VALUE",
                   help="override a TrackerConfig field, checked against its type (repeatable; null for None); "
                        "Class.KEY=VALUE for one class (Car.max_age=2)")
    t.add_argument("--ego-motion", action="store_true", help="compensate ego-motion with --poses")
    a = p.add_argument_group("appearance (ReID)")
    a.add_argument("--assoc", choices=("giou", "emb", "wsum", "two_step"), help="association strategy")
    a.add_argument("--memory", choices=("window", "cma", "ema"), help="appearance memory")
    a.add_argument("--window", type=int, help="window gallery size N")
    a.add_argument("--ema-alpha", type=float, help="EMA memory: weight alpha of the new detection's embedding (paper 0.9)")
    a.add_argument("--wsum-weight", type=float, help="wsum: weight w of the geometric cost (paper 0.5)")
    add_reid_arguments(a)
    a.add_argument("--embed-cache", help="folder for cached embeddings (default: <out>/../.embed-cache)")
    a.add_argument("--device", default="cpu", help="torch device for the ReID network and the detector (cpu, cuda)")
    d = p.add_argument_group("detector")
    d.add_argument("--detector", default="file", choices=("file", "pointpillars"),
                   help="file: read --detections; pointpillars: run on the velodyne scans")
    d.add_argument("--checkpoint", help="detector checkpoint (OpenPCDet pointpillar_7728.pth)")
    d.add_argument("--detector-score-format", default="logit", choices=("logit", "probability"),
                   help="scores of the detector's output: logit (default; the scale of PointRCNN's scores that the "
                        "presets' score thresholds use) or probability")
    from reidmot.commands.detect import add_detector_runtime_args  # --detector-backend, --nms-overlap

    add_detector_runtime_args(d)


def _refuse_tuned_split(args) -> None:
    """A preset written by ``reidmot tune`` is never run on the sequences it was tuned on."""
    if not getattr(args, "config", None):
        return
    from reidmot.data.kitti import KittiTracking
    from reidmot.online.tune import tuned_sequences

    tuned = set(tuned_sequences(args.config))
    if tuned:
        overlap = sorted(tuned & set(KittiTracking(args.kitti_root).split(args.split)))
        if overlap:
            raise ValueError(f"--config {args.config} was tuned on sequence(s) {', '.join(overlap)} of --split "
                             f"{args.split!r}: evaluate it on other sequences (e.g. --split val)")


def parse_eval_classes(text: str | None, tracked=()) -> tuple[str, ...]:
    """``--eval-classes`` as given (checked), else the tracked classes (lower case), else pedestrian."""
    from reidmot.online.run import EVAL_CLASSES

    if not text:
        return tuple(str(c).lower() for c in tracked) if tracked else ("pedestrian",)
    classes = tuple(c.strip().lower() for c in text.split(",") if c.strip())
    bad = [c for c in classes if c not in EVAL_CLASSES]
    if bad or not classes:
        raise ValueError(f"--eval-classes {text!r}: expected a comma-separated list of {', '.join(EVAL_CLASSES)}")
    return classes


def _print_config(cfg: TrackerConfig, checked, classes=None) -> None:
    print(f"detection scores read as {checked.score_scale}\n" + describe_config(cfg, classes))


def _check_torch_inputs(args, cfg: TrackerConfig, classes=None) -> None:
    """torch installed, the device usable, weights and checkpoints readable: before any input is read."""
    from reidmot.commands.common import check_device, check_weights, need_torch
    from reidmot.tracking.multiclass import uses_appearance

    reid = bool(uses_appearance(cfg, classes) and args.reid_model and args.reid_model not in ("color_histogram", "colorhist"))
    if args.detector == "pointpillars":
        need_torch("--detector pointpillars")
    if reid and not str(args.reid_model).endswith(".onnx"):
        need_torch(f"--reid-model {args.reid_model}")
    if args.detector == "pointpillars" or (reid and args.reid_backend == "torch"):
        check_device(args.device)
    if reid:
        check_weights(args.reid_weights, "ReID weights")
        if Path(args.reid_model).is_file():
            check_weights(args.reid_model, "ReID model")
    if args.detector == "pointpillars":
        check_weights(args.checkpoint, "detector checkpoint")


def _shipped_output_min_score(args, cfg: TrackerConfig) -> TrackerConfig:
    """With the shipped detector (``--checkpoint sim-pedestrian``), the preset's ``output_min_score`` (PointRCNN's
    logit scale) is replaced by the one tuned for it on its validation seeds, unless the user set the field
    (``--config``, ``--set [Class.]output_min_score=``); one line says so."""
    from reidmot.detection.shipped import SHIPPED_NAME, tuned_output_min_score

    if args.checkpoint != SHIPPED_NAME or getattr(args, "config", None):
        return cfg
    if any(split_class_key(item.split("=", 1)[0])[1] == "output_min_score" for item in getattr(args, "set", None) or []):
        return cfg
    tuned = tuned_output_min_score()
    if tuned is None or tuned == cfg.output_min_score:
        return cfg
    from reidmot.log import get_logger

    get_logger(__name__).warning(
        f"output_min_score {cfg.output_min_score} -> {tuned}: the value tuned for the shipped detector "
        f"{SHIPPED_NAME} on its validation seeds (the preset's is on PointRCNN's score scale); "
        "--set output_min_score=... overrides it")
    return cfg.replace(output_min_score=tuned)


def _run_track(args, before_commit=None) -> dict:
    from reidmot.commands.common import parse_classes
    from reidmot.online.run import RunSettings, track_run

    cfg = config_from_args(args)
    if args.detector == "file" and not args.detections:
        raise ValueError("--detections is required with --detector file")
    _refuse_tuned_split(args)
    settings = RunSettings(
        kitti_root=args.kitti_root, detections=args.detections, split=args.split,
        classes=parse_classes(args.classes), min_score=args.min_score, poses=args.poses,
        score_scale=args.detector_score_format if args.detector == "pointpillars" else args.score_scale,
    )
    detector = None
    from reidmot.online.appearance import emb_threshold_is_auto
    from reidmot.tracking.multiclass import uses_appearance

    appearance_on = uses_appearance(cfg, settings.classes)  # the base fields or any tracked class's override
    _check_torch_inputs(args, cfg, settings.classes)
    if args.detector == "file":
        from reidmot.data.detections import detection_folders

        detection_folders(settings.detections, settings.classes)  # a missing class folder fails before any work
    if args.detector == "pointpillars":
        cfg = _shipped_output_min_score(args, cfg)
        from reidmot.detection.detector import PointPillarsDetector

        detector = PointPillarsDetector(checkpoint=args.checkpoint, device=args.device, classes=settings.classes,
                                        score_format=args.detector_score_format, backend=args.detector_backend,
                                        nms_overlap=args.nms_overlap, allow_untrained=args.allow_untrained)
        settings.extra["detector"] = {"name": "pointpillars", "checkpoint": args.checkpoint,
                                      "score_format": args.detector_score_format}
    hook_factory = None
    if appearance_on and args.reid_model:
        from reidmot.online.appearance import appearance_hook_factory, resolve_emb_threshold

        app = appearance_settings_from_args(args, args.embed_cache or str(Path(args.out).parent / ".embed-cache"))
        hook_factory = appearance_hook_factory(app, settings)  # refuses an untrained model before any work
        auto = emb_threshold_is_auto(cfg)
        before = cfg
        cfg = resolve_emb_threshold(cfg, app)
        settings.extra["reid"] = app.describe()
        if auto:
            t = cfg.emb_threshold if before.emb_threshold == "auto" else next(
                o["emb_threshold"] for c, o in cfg.per_class.items()
                if before.per_class[c].get("emb_threshold") == "auto")
            settings.extra["reid"]["emb_threshold_auto"] = t
            print(f"emb_threshold auto -> {t:.4f} (calibrated)")
    elif emb_threshold_is_auto(cfg):
        from reidmot.online.appearance import resolve_emb_threshold

        # geometry-only association: the threshold is unused but still resolved (or refused) for the record
        cfg = resolve_emb_threshold(cfg, appearance_settings_from_args(args, None) if args.reid_model else None)
    elif appearance_on:
        print(f"note: association {cfg.association!r} without --reid-model: no embeddings, geometry decides")
    elif args.reid_model:
        from reidmot.log import get_logger

        get_logger(__name__).warning(f"--reid-model {args.reid_model} is not used: no tracked class "
                                     f"({', '.join(settings.classes)}) feeds embeddings into association (association "
                                     f"{cfg.association!r}; choose --assoc emb, wsum or two_step, and appearance is "
                                     "off for non-person classes unless Class.appearance=true)")

    def commit(stage):  # the summary first, then (run) the evaluation, then the folder is swapped in
        import json

        _print_timing(json.loads((Path(stage) / "timing.json").read_text()))
        if before_commit is not None:
            before_commit(stage)

    from reidmot.commands.common import rerun_recording

    with rerun_recording(getattr(args, "rerun", None), "reidmot run") as rec:
        timing = track_run(settings, cfg, args.out, detector=detector, frame_hook_factory=hook_factory,
                           resume=args.resume, progress=show_progress(args), before_commit=commit,
                           on_checked=lambda checked: _print_config(cfg, checked, settings.classes),
                           frame_observer_factory=rec.kitti_observer if rec is not None else None)
    print(f"results: {args.out}/data/")
    return timing


def _print_timing(timing: dict) -> None:
    print(f"tracked {timing['frames']} frames, {timing['detections']} detections: "
          f"tracker {timing['tracker_fps']:.0f} frames/s, {timing['detections_per_second']:.0f} detections/s "
          f"(file I/O excluded)")
    print("ms/frame: " + ", ".join(f"{k} {v:.3f}" for k, v in timing["ms_per_frame"].items()))
    print(f"time per frame: {timing['total_ms_per_frame']:.2f} ms (tracker + projection/cropping + ReID embedding"
          + (f"); end to end with the detector: {timing['end_to_end_ms_per_frame']:.2f} ms"
             if timing.get("end_to_end_ms_per_frame") is not None else "; detections read from files)"))


def _run_eval(results, kitti_root, split, classes, allow_missing=False, force_split=False, title=None) -> dict:
    from reidmot.eval.kitti import evaluator_name, format_table
    from reidmot.online.run import evaluate_run

    lines = []
    metrics = evaluate_run(results, kitti_root, split, classes=classes, allow_missing=allow_missing,
                           force_split=force_split, log=lines.append)
    for cls, table in metrics.items():
        print(format_table(table, title=f"{cls} — {title or results}\nevaluator: {evaluator_name(cls)}"))
    for line in lines:
        print(line.replace(str(results), str(title)) if title else line)
    return metrics


def cmd_track(args) -> int:
    _run_track(args)
    return 0


def _tracked_classes(results) -> tuple[str, ...]:
    """The classes recorded in a results folder's config.yaml (empty when unknown)."""
    import yaml

    p = Path(results) / "config.yaml"
    if not p.is_file():
        return ()
    run = (yaml.safe_load(p.read_text()) or {}).get("run") or {}
    return tuple(run.get("classes") or ())


def cmd_eval(args) -> int:
    _run_eval(args.results, args.kitti_root, args.split,
              parse_eval_classes(args.eval_classes, _tracked_classes(args.results)),
              allow_missing=args.allow_missing, force_split=args.force_split)
    return 0


def cmd_run(args) -> int:
    from reidmot.online.run import check_eval_classes

    tracked = tuple(c.strip() for c in args.classes.split(",") if c.strip())
    classes = parse_eval_classes(args.eval_classes, tracked)
    check_eval_classes(classes, tracked, f"--classes {args.classes}")  # before any tracking

    def evaluate(stage):  # inside the staging folder: results and metrics are swapped in together
        _run_eval(stage, args.kitti_root, None, classes, title=args.out)

    _run_track(args, before_commit=evaluate)
    return 0


def cmd_demo(args) -> int:
    from reidmot.online.demo import run_demo

    run_demo(Path(args.out), frames=args.frames, seed=args.seed, scenario=args.scenario,
             preset=args.preset, video=not args.no_video, rerun=args.rerun, from_sensors=args.from_sensors)
    return 0


def cmd_tune(args) -> int:
    from reidmot.online.tune import TUNABLE, tune_thresholds

    if args.detector != "file":  # tune_thresholds reads detection files; the detector flags would be ignored
        raise ValueError(f"reidmot tune reads --detections files, not --detector {args.detector}: write them first "
                         "with reidmot detect run --checkpoint ... --score-format logit")
    cfg = config_from_args(args)
    from reidmot.online.run import RunSettings

    settings = RunSettings(kitti_root=args.kitti_root, detections=args.detections, split=args.split,
                           classes=tuple(c.strip() for c in args.classes.split(",")), poses=args.poses,
                           score_scale=args.score_scale)
    if args.field not in TUNABLE:
        raise ValueError(f"--field {args.field!r}: expected one of {', '.join(TUNABLE)}")
    result = tune_thresholds(settings, cfg, args.out, field=args.field, metric=args.metric,
                             values=[float(v) for v in args.values.split(",")] if args.values else None,
                             evaluated_split=args.not_split, progress=show_progress(args))
    print(result["table"])
    print(f"best {args.field} = {result['best']} ({args.metric} {result['best_metric']:.2f} on split "
          f"{args.split!r}); preset: {result['preset_path']}")
    print(f"use it: reidmot run --config {result['preset_path']} --split val …")
    return 0


def register(sub) -> None:
    p = sub.add_parser("track", help="track a KITTI-layout dataset → results folder")
    add_track_arguments(p)
    p.set_defaults(func=cmd_track)

    p = sub.add_parser("eval", help="evaluate a results folder with TrackEval (HOTA, CLEAR, Identity)")
    p.add_argument("--results", required=True, help="results folder (with data/<seq>.txt)")
    p.add_argument("--kitti-root", required=True, help="KITTI tracking root with the ground truth (label_02)")
    p.add_argument("--split", default=None,
                   help="default: the split recorded in the folder's config.yaml; another one needs --force-split")
    p.add_argument("--force-split", action="store_true",
                   help="evaluate another split than the recorded one (writes metrics-<split>.json, never metrics.json)")
    p.add_argument("--allow-missing", action="store_true",
                   help="score missing result files as sequences without tracks (default: an error listing them)")
    p.add_argument("--eval-classes", default=None,
                   help="classes to evaluate: pedestrian, car, cyclist (default: the classes tracked, from config.yaml)")
    p.set_defaults(func=cmd_eval)

    p = sub.add_parser("run", help="track, then evaluate")
    add_track_arguments(p)
    p.add_argument("--eval-classes", default=None, help="classes to evaluate (default: the --classes tracked)")
    p.set_defaults(func=cmd_run)

    from reidmot.sim.scenarios import SCENARIOS

    p = sub.add_parser("demo", help="simulate a scene, track it, evaluate it (no download needed)")
    p.add_argument("--out", default="results/demo", help="output folder (default: results/demo)")
    p.add_argument("--frames", type=int, default=120, help="frames to simulate (default: 120)")
    p.add_argument("--seed", type=int, default=0, help="random seed of the scene (default: 0)")
    p.add_argument("--scenario", default="long_occlusion", choices=SCENARIOS,
                   help="simulated scenario (default: long_occlusion)")
    p.add_argument("--preset", default="default", choices=sorted(PRESETS), help="tracker preset (default: default)")
    p.add_argument("--no-video", action="store_true", help="skip the annotated GIFs")
    p.add_argument("--rerun", type=Path, default=None, metavar="FILE.rrd",
                   help="write a rerun recording of the ReID run (needs reidmot[viz])")
    p.add_argument("--from-sensors", action="store_true",
                   help="detect with the shipped pedestrian PointPillars on the simulated LiDAR instead of the "
                        "simulator's detection model (needs onnxruntime: pip install 'reidmot[lidar]'; no torch)")
    p.set_defaults(func=cmd_demo)

    p = sub.add_parser("tune", help="choose score thresholds on a split with ground truth → a preset YAML")
    add_track_arguments(p)
    p.set_defaults(split="train")
    for action in p._actions:
        if action.dest == "split":
            action.help = "the split with ground truth to tune on (default: train; never the evaluated split)"
        elif action.dest == "out":
            action.help = "output folder: preset.yaml and one results folder per candidate under runs/"
    p.add_argument("--field", default="output_min_score",
                   help="threshold to tune: output_min_score (default), birth_min_score or post_min_mean_score")
    p.add_argument("--values", help="comma-separated candidates (in logits; default: quantiles of the detection scores)")
    p.add_argument("--metric", default="HOTA", help="metric to maximise (default: HOTA)")
    p.add_argument("--not-split", default="val",
                   help="the split the preset will be evaluated on: tuning on any of its sequences is refused "
                        "(default: val)")
    p.set_defaults(func=cmd_tune)
