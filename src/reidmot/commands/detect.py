"""``reidmot detect …``: run, train and evaluate PointPillars; write synthetic LiDAR data.

* ``reidmot detect run --data KITTI_TRACKING --checkpoint CKPT --out DIR [--split val]``
  writes ``DIR/<seq>.txt`` (AB3DMOT format) for every sequence with velodyne scans.
* ``reidmot detect train --data ROOT --out DIR [--model small|kitti] [--epochs N] …``
  trains on a KITTI object or tracking layout (e.g. the simulator's), checkpoints in ``DIR``.
* ``reidmot detect eval --data ROOT --checkpoint CKPT`` prints precision/recall at BEV IoU 0.5.
* ``reidmot detect synth --out ROOT`` writes small synthetic LiDAR sequences (tracking layout).
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path


def _parse_list(text: str | None):
    if text is None:
        return None
    return [t.strip() for t in text.split(",") if t.strip()]


def _parse_frames(text: str | None):
    """``"0-9,20"`` → ``[0..9, 20]``."""
    if text is None:
        return None
    out: list[int] = []
    for part in _parse_list(text):
        if "-" in part:
            a, b = part.split("-", 1)
            out.extend(range(int(a), int(b) + 1))
        else:
            out.append(int(part))
    return out


def _parse_sequences(text: str | None):
    """``"0000-0003,0007"`` → ``["0000", "0001", "0002", "0003", "0007"]``."""
    if text is None:
        return None
    out: list[str] = []
    for part in _parse_list(text):
        if "-" in part and all(x.isdigit() for x in part.split("-", 1)):
            a, b = part.split("-", 1)
            out.extend(f"{i:04d}" for i in range(int(a), int(b) + 1))
        else:
            out.append(part)
    return out


def _check_torch_inputs(args) -> None:
    from reidmot.commands.common import check_device, check_weights, need_torch
    from reidmot.detection.shipped import resolve_checkpoint

    need_torch(f"detect {args.detect_command}")
    check_device(args.device)
    if getattr(args, "checkpoint", None) is not None:
        args.checkpoint = str(resolve_checkpoint(args.checkpoint))  # "sim-pedestrian": the shipped detector
    check_weights(getattr(args, "checkpoint", None), "checkpoint")


def _cmd_run(args) -> int:
    _check_torch_inputs(args)
    from reidmot.data.detections import write_ab3dmot_detections
    from reidmot.data.kitti import KittiTracking
    from reidmot.detection.detector import PointPillarsDetector

    if args.threads:
        import torch

        torch.set_num_threads(args.threads)
    ds = KittiTracking(args.data)
    seqs = ds.split(args.split) if args.split else ds.sequences()
    without = [name for name in seqs if not (ds.sequence(name).root / "velodyne" / ds.sequence(name).name).is_dir()]
    if len(without) == len(seqs):  # before the network is built
        raise FileNotFoundError(f"no sequence with velodyne scans under {ds.split_root} "
                                f"(looked for velodyne/<seq>/ of {', '.join(seqs) or 'no sequence'})")
    if without:
        from reidmot.log import get_logger

        get_logger(__name__).warning(f"detect run: no velodyne scans under {ds.split_root / 'velodyne'} for "
                                     f"sequence(s) {', '.join(without)}: skipped")
    seqs = [name for name in seqs if name not in without]
    det = PointPillarsDetector(checkpoint=args.checkpoint, device=args.device, classes=_parse_list(args.classes),
                               score_thresh=args.score_thresh, default_image_size=(1242, 375),
                               score_format=args.score_format, backend=args.detector_backend,
                               nms_overlap=args.nms_overlap, allow_untrained=args.allow_untrained)
    out = Path(args.out)
    frames = _parse_frames(args.frames)
    for name in seqs:
        seq = ds.sequence(name)
        vdir = seq.root / "velodyne" / seq.name
        avail = sorted(int(p.stem) for p in vdir.glob("*.bin") if p.stem.isdigit())
        if frames is not None:
            avail = [f for f in avail if f in set(frames)]
        dets = det.detect_sequence(seq, frames=avail, progress=not args.quiet)
        write_ab3dmot_detections(out / f"{seq.name}.txt", dets, score_scale=args.score_format)
        print(f"detect run: {seq.name}: {len(dets)} detections in {len(avail)} scans → {out / (seq.name + '.txt')}")
    times = det.times.ms_per_scan()
    print("detect run: per scan " + ", ".join(f"{k} {v:.1f}" for k, v in times.items()))
    return 0


def _model_config(args):
    from reidmot.detection.config import kitti_config, small_config

    classes = tuple(_parse_list(args.classes) or ())
    if args.model == "kitti":
        cfg = kitti_config()
        if classes and set(classes) != set(cfg.class_names):
            from dataclasses import replace

            by = {a.class_name: a for a in cfg.anchors}
            cfg = replace(cfg, anchors=tuple(by[c] for c in classes))
        return cfg
    def ints(text):
        return tuple(int(v) for v in _parse_list(text))

    return small_config(
        classes=classes or ("Pedestrian",),
        x_range=(0.0, args.x_max),
        y_half=args.y_half,
        layer_nums=ints(args.layers),
        num_filters=ints(args.filters),
        num_upsample_filters=ints(args.upsample_filters),
        pfn_filters=(ints(args.filters)[0],),
    )


def _samples(args, seqs, frames):
    from reidmot.detection.train import load_samples

    return load_samples(args.data, args.layout, sequences=seqs, frames=frames)


def _print_eval(ev: dict) -> None:
    ign = f", {ev['ignored_gt']} with < {ev['min_points']} points ignored" if ev.get("min_points") else ""
    print(f"evaluation ({ev['class']}, BEV IoU ≥ {ev['iou_thresh']}, {ev['frames']} frames, "
          f"{ev['num_gt']} ground-truth boxes{ign}): AP {ev['ap']:.3f}")
    for t, r in ev["at"].items():
        print(f"  score ≥ {t}: precision {r['precision']:.3f}  recall {r['recall']:.3f}  "
              f"(tp {r['tp']}, fp {r['fp']}, fn {r['fn']})")
    for band, r in ev.get("bands", {}).items():
        at = r["at"].get("0.3") or next(iter(r["at"].values()))
        print(f"  {band} m: {r['num_gt']} boxes, AP {r['ap']:.3f}, score ≥ 0.3: precision {at['precision']:.3f} "
              f"recall {at['recall']:.3f}")


def _cmd_train(args) -> int:
    _check_torch_inputs(args)
    from reidmot.detection.train import TrainConfig, train

    cfg = _model_config(args)
    train_samples = _samples(args, _parse_sequences(args.sequences), _parse_frames(args.frames))
    val = None
    if args.val_sequences or args.val_frames:
        val = _samples(args, _parse_sequences(args.val_sequences), _parse_frames(args.val_frames))
        names = {s.name for s in val}
        train_samples = [s for s in train_samples if s.name not in names]
    tcfg = TrainConfig(epochs=args.epochs, batch_size=args.batch_size, lr=args.lr, weight_decay=args.weight_decay,
                       seed=args.seed, augment=not args.no_augment, max_iters_per_epoch=args.max_iters,
                       num_threads=args.threads)
    summary = train(cfg, tcfg, train_samples, args.out, val_samples=val, resume=not args.no_resume,
                    device=args.device, progress=not args.quiet, eval_class=args.eval_class)
    last = summary["history"][-1] if summary["history"] else {}
    print(f"detect train: {len(train_samples)} scans, {summary['epochs']} epochs; last epoch loss "
          f"{last.get('loss', float('nan')):.4f}; checkpoint {Path(args.out) / 'latest.pth'}")
    if "evaluation" in summary:
        _print_eval(summary["evaluation"])
    return 0


def add_detector_runtime_args(p) -> None:
    """``--detector-backend`` and ``--nms-overlap`` (PointPillars inference), shared with ``reidmot run``."""
    p.add_argument("--detector-backend", choices=("auto", "torch", "onnxruntime", "openvino"), default="auto",
                   help="runtime of the PointPillars network (auto: on the CPU the fastest installed, "
                        "OpenVINO > ONNX Runtime > PyTorch; PyTorch on a GPU)")
    p.add_argument("--nms-overlap", choices=("openpcdet", "exact"), default=None,
                   help="NMS overlap; unset: openpcdet for OpenPCDet checkpoints, else the checkpoint's")


def add_allow_untrained_arg(p) -> None:
    p.add_argument("--allow-untrained", action="store_true",
                   help="accept a detector checkpoint with random weights (timing only; refused by default)")


def _cmd_eval(args) -> int:
    _check_torch_inputs(args)
    from reidmot.data.atomic import atomic_write_json
    from reidmot.detection.detector import PointPillarsDetector
    from reidmot.detection.train import evaluate

    det = PointPillarsDetector(checkpoint=args.checkpoint, device=args.device, classes=None,
                               score_thresh=args.score_thresh, backend=args.detector_backend,
                               nms_overlap=args.nms_overlap, allow_untrained=args.allow_untrained)
    samples = _samples(args, _parse_sequences(args.sequences), _parse_frames(args.frames))
    if not samples:
        raise FileNotFoundError(f"no labelled scans under {args.data}")
    bands = [float(v) for v in _parse_list(args.bands)] if args.bands else None
    rules = [int(v) for v in _parse_list(str(args.min_points))]
    ev = evaluate(det, samples, class_name=args.eval_class, iou_thresh=args.iou, progress=not args.quiet,
                  min_points=rules[0], distance_bands=bands, also_min_points=rules[1:])
    _print_eval(ev)
    for other in ev.get("by_min_points", {}).values():
        _print_eval(other)
    if args.json:
        atomic_write_json(args.json, ev)
    else:
        print(json.dumps(ev["latency_ms"]))
    return 0


def _cmd_synth(args) -> int:
    from reidmot.detection.synthetic import write_synthetic_dataset

    names = write_synthetic_dataset(args.out, num_sequences=args.sequences, num_frames=args.frames, seed=args.seed,
                                    x_max=args.x_max, num_pedestrians=(args.min_peds, args.max_peds))
    print(f"detect synth: wrote sequences {', '.join(names)} under {Path(args.out) / 'training'}")
    return 0


def register(subparsers) -> None:
    """Add ``detect`` with the ``run``, ``train``, ``eval`` and ``synth`` sub-commands."""
    p = subparsers.add_parser("detect", help="PointPillars LiDAR detector: run, train, eval, synth",
                              description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    sub = p.add_subparsers(dest="detect_command", metavar="SUBCOMMAND")
    sub.required = True

    def common(q, data_help):
        q.add_argument("--data", required=True, help=data_help)
        q.add_argument("--device", default="cpu", help="torch device (cpu, cuda, cuda:1…)")
        q.add_argument("--quiet", action="store_true", help="no progress bars")

    def layout(q):  # train and eval read labelled scans of either layout
        q.add_argument("--layout", choices=("auto", "object", "tracking"), default="auto",
                       help="dataset layout: auto (detected), object (label_2/) or tracking (label_02/)")

    r = sub.add_parser("run", help="detect in every scan of a KITTI tracking layout, write AB3DMOT files")
    common(r, "KITTI tracking root (with training/velodyne/<seq>/ and calib/)")
    r.add_argument("--checkpoint", required=True, help="OpenPCDet pointpillar_7728.pth, a reidmot checkpoint, or "
                   "sim-pedestrian (the shipped pedestrian detector)")
    r.add_argument("--out", required=True, help="output folder for <seq>.txt")
    r.add_argument("--split", default=None, help="val, train, trainval, a list '0001,0006' or a seqmap file")
    r.add_argument("--frames", default=None, help="frame list/ranges, e.g. '0-99'")
    r.add_argument("--classes", default="Pedestrian", help="comma-separated classes to write")
    r.add_argument("--score-thresh", type=float, default=None, help="override the score threshold (0.1)")
    r.add_argument("--threads", type=int, default=None, help="torch CPU threads (default: torch's)")
    r.add_argument("--score-format", choices=("probability", "logit"), default="probability",
                   help="write sigmoid probabilities (OpenPCDet) or logits (PointRCNN/AB3DMOT scale)")
    add_detector_runtime_args(r)
    add_allow_untrained_arg(r)
    r.set_defaults(func=_cmd_run)

    t = sub.add_parser("train", help="train PointPillars (KITTI object or tracking layout)")
    common(t, "KITTI object root (label_2/) or tracking root (label_02/, e.g. the simulator's output)")
    t.add_argument("--out", required=True, help="checkpoint folder (latest.pth is resumed)")
    layout(t)
    t.add_argument("--model", choices=("small", "kitti"), default="small",
                   help="kitti: OpenPCDet's full model; small: reduced range/channels for CPU runs")
    t.add_argument("--classes", default=None, help="classes to train (default: small → Pedestrian, kitti → all 3)")
    t.add_argument("--x-max", type=float, default=30.72, help="small model: forward range in metres (from 0)")
    t.add_argument("--y-half", type=float, default=15.36, help="small model: lateral half-range in metres")
    t.add_argument("--layers", default="1,2,2", help="small model: extra 3x3 convs per backbone block")
    t.add_argument("--filters", default="32,64,128", help="small model: filters per backbone block")
    t.add_argument("--upsample-filters", default="64,64,64", help="small model: filters per upsampling block")
    t.add_argument("--sequences", default=None, help="training sequences (tracking layout)")
    t.add_argument("--frames", default=None, help="training frames")
    t.add_argument("--val-sequences", default=None, help="held-out sequences evaluated after training")
    t.add_argument("--val-frames", default=None, help="held-out frames evaluated after training")
    t.add_argument("--eval-class", default="Pedestrian", help="class evaluated (default: Pedestrian)")
    t.add_argument("--epochs", type=int, default=80, help="training epochs")
    t.add_argument("--batch-size", type=int, default=4, help="scans per batch")
    t.add_argument("--lr", type=float, default=0.003, help="peak learning rate (one-cycle)")
    t.add_argument("--weight-decay", type=float, default=0.01, help="AdamW weight decay")
    t.add_argument("--max-iters", type=int, default=None, help="cap iterations per epoch")
    t.add_argument("--seed", type=int, default=0, help="random seed")
    t.add_argument("--threads", type=int, default=None,
                   help="torch CPU threads (default: torch's; 1 is fastest on a busy 2-core machine)")
    t.add_argument("--no-augment", action="store_true", help="no flip / rotation / scaling augmentation")
    t.add_argument("--no-resume", action="store_true", help="start afresh instead of resuming latest.pth")
    t.set_defaults(func=_cmd_train)

    e = sub.add_parser("eval", help="precision/recall at BEV IoU on labelled scans")
    common(e, "KITTI object or tracking root with labels")
    e.add_argument("--checkpoint", required=True, help="detector checkpoint (.pth, or sim-pedestrian: the shipped one)")
    layout(e)
    e.add_argument("--sequences", default=None, help="sequences to use (comma-separated; default: all)")
    e.add_argument("--frames", default=None, help="frames to use (default: all)")
    e.add_argument("--eval-class", default="Pedestrian", help="class evaluated (default: Pedestrian)")
    e.add_argument("--iou", type=float, default=0.5, help="BEV IoU for a true positive (default: 0.5)")
    e.add_argument("--score-thresh", type=float, default=None,
        help="score threshold of the detections (default: the checkpoint's)")
    e.add_argument("--min-points", default="0",
                   help="ground truth with fewer LiDAR points inside is 'don't care'; a list (0,5) scores each rule "
                        "from one detection pass")
    e.add_argument("--bands", default=None,
                   help="also score per distance band: increasing edges in metres (BEV, from the camera), e.g. 0,10,20,36")
    e.add_argument("--json", default=None, help="also write the results to this JSON file")
    add_detector_runtime_args(e)
    add_allow_untrained_arg(e)
    e.set_defaults(func=_cmd_eval)

    s = sub.add_parser("synth", help="write small synthetic LiDAR sequences (KITTI tracking layout)")
    s.add_argument("--out", required=True, help="output root")
    s.add_argument("--sequences", type=int, default=4, help="sequences to use (comma-separated; default: all)")
    s.add_argument("--frames", type=int, default=20, help="frames to use (default: all)")
    s.add_argument("--seed", type=int, default=0, help="random seed")
    s.add_argument("--x-max", type=float, default=30.0, help="pedestrians start 3 to x-max metres ahead")
    s.add_argument("--min-peds", type=int, default=3, help="fewest pedestrians per sequence")
    s.add_argument("--max-peds", type=int, default=8, help="most pedestrians per sequence")
    s.set_defaults(func=_cmd_synth)
