"""``reidmot reid {train,eval,calibrate,export,bench}`` — thin command-line layer over :mod:`reidmot.reid`."""

from __future__ import annotations

import argparse
import csv
import sys
from pathlib import Path

from reidmot.data.atomic import atomic_write_csv, atomic_write_json


def _add_data_args(p: argparse.ArgumentParser, train: bool) -> None:
    g = p.add_argument_group("data")
    g.add_argument(
        "--data", required=True, help="dataset root: Market-1501 layout, a folder of identities, or a KITTI tracking root"
    )
    g.add_argument(
        "--format",
        dest="data_format",
        choices=("market", "folder", "kitti"),
        default="market",
        help="layout of --data (default: market; the simulator writes this layout too)",
    )
    g.add_argument(
        "--kitti-cache",
        help="where KITTI-ReID crops are written (format kitti; default <out>/kitti_reid for train, required for eval)",
    )
    if train:
        g.add_argument(
            "--train-seqs", nargs="*", default=None, help="KITTI training sequences (default: the AB3DMOT train split)"
        )
    g.add_argument("--eval-seqs", nargs="*", default=None, help="KITTI evaluation sequences (default: the AB3DMOT val split)")
    g.add_argument(
        "--eval-fraction", type=float, default=0.0, help="format folder: fraction of identities held out for query/gallery"
    )


def _kitti_seqs(args, train: bool):
    from reidmot.data.kitti import AB3DMOT_TRAIN, AB3DMOT_VAL

    tr = tuple(args.train_seqs) if train and args.train_seqs is not None else (AB3DMOT_TRAIN if train else ())
    ev = tuple(args.eval_seqs) if args.eval_seqs is not None else AB3DMOT_VAL
    return tr, ev


def _size(v):
    return tuple(int(x) for x in v) if v else None


def cmd_train(args) -> int:
    from reidmot.commands.common import check_device, check_weights

    check_device(args.device)
    check_weights(args.init, "--init checkpoint")
    from reidmot.reid.training import TrainConfig, train

    train_seqs, eval_seqs = _kitti_seqs(args, True) if args.data_format == "kitti" else ((), ())
    pretrained = args.pretrained
    if pretrained == "imagenet":
        pretrained = True
    cfg = TrainConfig.from_preset(
        args.preset,
        data=args.data,
        data_format=args.data_format,
        out_dir=args.out,
        model=args.model,
        embedding_dim=args.dim,
        pretrained=pretrained or False,
        init=args.init,
        input_size=_size(args.input_size),
        optimizer=args.optimizer,
        lr=args.lr,
        weight_decay=args.weight_decay,
        batch_size=args.batch_size,
        num_instances=args.num_instances,
        epochs=args.epochs,
        warmup_epochs=args.warmup_epochs,
        scheduler=args.scheduler,
        margin=args.margin,
        label_smoothing=args.label_smoothing,
        amp=args.amp,
        device=args.device,
        seed=args.seed,
        num_workers=args.workers,
        eval_every=args.eval_every,
        max_batches_per_epoch=args.max_batches,
        kitti_cache=args.kitti_cache,
        train_sequences=train_seqs,
        eval_sequences=eval_seqs,
        eval_fraction=args.eval_fraction,
        val_fraction=args.val_fraction,
        augment=not args.no_augment,
        progress=not args.quiet,
    )
    if args.threads:
        import torch

        torch.set_num_threads(args.threads)
    result = train(cfg, resume=(True if args.resume == "auto" else args.resume) if args.resume else False)
    if result.get("rank", 0) != 0:  # torchrun: only rank 0 reports
        return 0
    last = result["history"][-1] if result["history"] else {}
    print(f"{result['split']}")
    test = result.get("test")
    print(
        f"trained {len(result['history'])} epochs; last loss {last.get('loss', float('nan')):.4f}; "
        f"best validation mAP {result['best_mAP']:.4f} ({result['val_identities']} held-out training ids); "
        f"checkpoint {result['last']}; metrics {result['metrics_csv']}"
    )
    if test:
        print(f"test (once, {Path(test['checkpoint']).name}): mAP {test['mAP'] * 100:.2f}  rank-1 {test['rank1'] * 100:.2f}")
    return 0


def _append_results_csv(path: Path, row: dict) -> None:
    rows = []
    if path.is_file():
        with open(path, newline="") as fh:
            rows = list(csv.DictReader(fh))
    rows.append({k: str(v) for k, v in row.items()})
    cols = list(row)
    for r in rows:
        cols += [k for k in r if k not in cols]
    atomic_write_csv(path, rows, cols)


def _check_model_inputs(args) -> None:
    """Device, model file and weights file checked before any data is read (one line each, exit 2)."""
    from reidmot.commands.common import check_device, check_weights
    from reidmot.reid.names import HANDCRAFTED_MODELS, MODEL_NAMES

    check_device(args.device if getattr(args, "backend", "torch") != "onnx" else "cpu")
    model = getattr(args, "model", None)
    if model and model not in MODEL_NAMES + HANDCRAFTED_MODELS:
        if not Path(model).is_file():
            raise ValueError(f"--model {model!r}: neither a model name ({', '.join(MODEL_NAMES + HANDCRAFTED_MODELS)}) "
                             "nor an existing checkpoint / .onnx file")
        check_weights(model, "model")
    check_weights(getattr(args, "weights", None), "weights")


def cmd_eval(args) -> int:
    _check_model_inputs(args)
    from reidmot.reid.datasets import load_reid_split
    from reidmot.reid.embedder import build_embedder
    from reidmot.reid.evaluation import evaluate_embedder

    if args.data_format == "kitti" and not args.kitti_cache:
        raise ValueError("--format kitti needs --kitti-cache DIR (where the crops are cut to)")
    _, eval_seqs = _kitti_seqs(args, False) if args.data_format == "kitti" else ((), ())
    split = load_reid_split(
        args.data,
        args.data_format,
        cache_dir=args.kitti_cache,
        eval_sequences=eval_seqs,
        eval_fraction=args.eval_fraction,
        progress=not args.quiet,
    )
    import importlib.util

    if importlib.util.find_spec("torch") is not None:  # an untrained baseline gives the same numbers every run
        import torch

        torch.manual_seed(args.seed)
    emb = build_embedder(
        args.model,
        weights=args.weights,
        backend=args.backend,
        device=args.device,
        embedding_dim=args.dim,
        batch_size=args.batch_size,
        num_threads=args.threads,
        input_size=_size(args.input_size),
    )
    m = evaluate_embedder(emb, split.query, split.gallery, batch_size=args.batch_size or 64, progress=not args.quiet)
    res = {
        "model": getattr(emb, "name", args.model),
        "weights": args.weights,
        "backend": emb.backend,
        "embedding_dim": emb.embedding_dim,
        "data": str(args.data),
        "format": args.data_format,
        "domain": args.domain or "",
        **m.as_dict(),
    }
    print(f"{split.summary()}")
    print(
        f"{res['model']} (d={res['embedding_dim']}, {res['backend']}): mAP {m.mAP * 100:.2f}  "
        f"rank-1 {m.rank(1) * 100:.2f}  rank-5 {m.rank(5) * 100:.2f}  rank-10 {m.rank(10) * 100:.2f}  "
        f"({m.num_valid_queries}/{m.num_queries} queries, {m.num_gallery} gallery)"
    )
    if args.output:
        atomic_write_json(args.output, res)
    if args.results_csv:
        _append_results_csv(
            Path(args.results_csv),
            {k: res[k] for k in ("model", "embedding_dim", "domain", "backend", "mAP", "rank1", "rank5", "rank10", "data")},
        )
    return 0


def cmd_calibrate(args) -> int:
    from reidmot.data.kitti import AB3DMOT_VAL
    from reidmot.reid.calibration import calibrate_embedder, calibration_samples, write_calibration
    from reidmot.reid.datasets import load_reid_split
    from reidmot.reid.embedder import build_embedder
    from reidmot.reid.weights import check_trained

    check_trained(args.model, args.weights, args.allow_untrained)  # warns through the logger
    seqs = ()
    if args.data_format == "kitti":
        if not args.kitti_cache:
            raise ValueError("--format kitti needs --kitti-cache DIR (where the crops are cut to)")
        from reidmot.data.kitti import AB3DMOT_TRAIN

        seqs = tuple(args.seqs) if args.seqs else AB3DMOT_TRAIN
        evaluated = sorted(set(seqs) & set(AB3DMOT_VAL))
        if evaluated and not args.allow_val_seqs:
            raise ValueError(f"--seqs {' '.join(evaluated)}: part of the AB3DMOT val split that tracking is evaluated "
                             f"on; calibrate on other sequences (or --allow-val-seqs if you evaluate elsewhere)")
    split = load_reid_split(args.data, args.data_format, cache_dir=args.kitti_cache, train_sequences=seqs,
                            progress=not args.quiet)
    samples = calibration_samples(split)  # a validation set: every labelled crop in it, each once
    emb = build_embedder(args.model, weights=args.weights, backend=args.backend, device=args.device,
                         embedding_dim=args.dim, num_threads=args.threads, input_size=_size(args.input_size))
    rec = calibrate_embedder(emb, samples, args.false_match_rate, max_images=args.max_images,
                             progress=not args.quiet)
    rec.update(data=str(args.data), format=args.data_format, sequences=list(seqs))
    path, png = write_calibration(rec, args.model, args.weights, output=args.output)
    q = rec["same"]["quantiles"]
    print(f"{rec['embedder']['name']} on {rec['num_images']} crops / {rec['num_identities']} ids: "
          f"same-identity cosine median {q['0.5']:.3f} (5 % {q['0.05']:.3f}), different-identity median "
          f"{rec['diff']['quantiles']['0.5']:.3f} (99 % {rec['diff']['quantiles']['0.99']:.3f})")
    print(f"threshold {rec['threshold']:.4f} for false-match rate {rec['false_match_rate']:g} "
          f"(reached {rec['false_match_rate_reached']:.4f}); true-match rate {rec['true_match_rate']:.3f} "
          f"(at 0.9: {rec['true_match_rate_at_0.9']:.3f})")
    print(f"wrote {path}" + (f" and {png}" if png else ""))
    return 0


def cmd_export(args) -> int:
    args.device = "cpu"
    _check_model_inputs(args)
    import numpy as np

    from reidmot.reid.embedder import OnnxEmbedder, TorchEmbedder
    from reidmot.reid.export import export_onnx
    from reidmot.reid.models import load_model

    model = load_model(args.model, weights=args.weights, embedding_dim=args.dim, input_size=_size(args.input_size))
    path = export_onnx(model, args.onnx, opset=args.opset)
    msg = f"wrote {path} ({model.config.name}, d={model.embedding_dim}, input {model.input_size[0]}x{model.input_size[1]})"
    if not args.no_check:
        rng = np.random.default_rng(0)
        crops = [
            rng.integers(0, 256, (int(rng.integers(40, 200)), int(rng.integers(20, 100)), 3), dtype=np.uint8) for _ in range(4)
        ]
        diff = float(np.abs(TorchEmbedder(model).embed(crops) - OnnxEmbedder(path).embed(crops)).max())
        msg += f"; max |torch - onnx| = {diff:.2e}"
        if diff > 1e-4:
            print(msg, file=sys.stderr)
            raise ValueError(f"ONNX output differs from PyTorch by {diff:.2e} (> 1e-4)")
    print(msg)
    return 0


def cmd_bench(args) -> int:
    from reidmot.commands.common import check_device

    check_device(args.device)
    from reidmot.reid.bench import (
        bench_models,
        plot_fps_vs_map,
        plot_map_vs_dim,
        read_map_csv,
        write_rows_csv,
    )
    from reidmot.reid.models import MODEL_NAMES

    models = args.models or list(MODEL_NAMES)
    bad = [m for m in models if m not in MODEL_NAMES]
    if bad:
        raise ValueError(f"unknown model(s) {bad}; choose from {', '.join(MODEL_NAMES)}")
    rows = bench_models(
        models,
        args.dims,
        tuple(args.batches),
        iters=args.iters,
        warmup=args.warmup,
        threads=args.threads,
        onnx=not args.no_onnx,
        device=args.device,
        input_size=_size(args.input_size),
        progress=not args.quiet,
    )
    out = Path(args.out)
    write_rows_csv(out / "bench_reid.csv", rows)
    keys = [k for k in rows[0] if k.endswith(tuple(f"_b{b}" for b in args.batches))] if rows else []
    print(f"{'model':<20}{'d':>6}{'params':>12}" + "".join(f"{k:>16}" for k in keys))
    for r in rows:
        print(f"{r['model']:<20}{r['embedding_dim']:>6}{r['params']:>12,}" + "".join(f"{r[k]:>16.1f}" for k in keys))
    print(f"wrote {out / 'bench_reid.csv'}")
    if args.map_csv:
        maps = read_map_csv(args.map_csv)
        for p in (plot_fps_vs_map(rows, maps, out / "fps_vs_map.png"), plot_map_vs_dim(maps, out / "map_vs_dim.png")):
            if p is not None:
                print(f"wrote {p}")
    return 0


def register(subparsers) -> None:
    from reidmot.commands.common import missing_module, register_missing
    from reidmot.reid.names import EMBEDDING_DIMS, HANDCRAFTED_MODELS, MODEL_NAMES, TRAIN_PRESETS

    help_text = "ReID models: train, evaluate, export to ONNX, benchmark"
    missing = missing_module("torch", "torchvision")
    if missing:
        register_missing(subparsers, "reid", missing, help_text)
        return
    PRESETS = TRAIN_PRESETS
    model_list = ", ".join(MODEL_NAMES + HANDCRAFTED_MODELS)

    p = subparsers.add_parser("reid", help=help_text)
    sub = p.add_subparsers(dest="reid_command", metavar="SUBCOMMAND")
    sub.required = True

    t = sub.add_parser("train", help="train a ReID model (CE + batch-hard triplet, P×K batches)")
    _add_data_args(t, train=True)
    t.add_argument("--out", required=True, help="run folder: last.pt, best.pt, metrics.csv")
    t.add_argument("--model", default="resnet18", choices=MODEL_NAMES, help="backbone (default: resnet18)")
    t.add_argument("--dim", type=int, default=512, help=f"embedding size d (paper: {EMBEDDING_DIMS})")
    t.add_argument("--preset", default="paper", choices=tuple(PRESETS), help="training recipe (default: paper)")
    t.add_argument("--pretrained", help="'imagenet' (torchvision weights from the local cache) or a weights file")
    t.add_argument(
        "--init",
        help="start from a reidmot or Torchreid checkpoint (classifier re-initialised), "
        "e.g. a Market model for KITTI fine-tuning",
    )
    t.add_argument("--input-size", nargs=2, type=int, metavar=("H", "W"), help="input size (default 256 128)")
    for name, typ in (
        ("optimizer", str),
        ("lr", float),
        ("weight-decay", float),
        ("batch-size", int),
        ("num-instances", int),
        ("epochs", int),
        ("warmup-epochs", int),
        ("scheduler", str),
        ("margin", float),
        ("label-smoothing", float),
    ):
        t.add_argument(f"--{name}", type=typ, default=None, help="override the preset")
    t.add_argument("--amp", action="store_true", help="mixed precision (float16 on CUDA, bfloat16 on CPU)")
    t.add_argument("--device", default="cpu", help="torch device (cpu, cuda)")
    t.add_argument("--seed", type=int, default=0, help="random seed")
    t.add_argument("--workers", type=int, default=0, help="data-loader worker processes")
    t.add_argument("--threads", type=int, default=0, help="torch CPU threads (0: torch's default)")
    t.add_argument("--eval-every", type=int, default=1, help="validate every N epochs (0: never)")
    t.add_argument("--val-fraction", type=float, default=None,
                   help="share of the TRAINING identities held out for model selection and the plateau schedule "
                        "(default 0.1, at least 2 ids; 0: none); the test split is evaluated once, at the end")
    t.add_argument("--max-batches", type=int, default=None, help="cap on batches per epoch (quick runs)")
    t.add_argument(
        "--resume", nargs="?", const="auto", default=None, help="resume from <out>/last.pt, or from the given checkpoint"
    )
    t.add_argument("--no-augment", action="store_true", help="no flip / pad-crop / random erasing")
    t.add_argument("--quiet", action="store_true", help="no progress bar")
    t.set_defaults(func=cmd_train)

    e = sub.add_parser("eval", help="mAP and CMC rank-1/5/10 (Market-1501 protocol)")
    _add_data_args(e, train=False)
    e.add_argument("--model", required=True,
                   help=f"a zoo name ({model_list}), a reidmot checkpoint or an .onnx file")
    e.add_argument("--weights", help="checkpoint for a zoo name (reidmot, Torchreid OSNet, .onnx)")
    e.add_argument("--backend", choices=("auto", "torch", "onnx"), default="auto",
                   help="auto (default): onnxruntime on CPU when installed, else torch")
    e.add_argument("--dim", type=int, default=None, help="d of an untrained BNNeck head (default 512)")
    e.add_argument("--input-size", nargs=2, type=int, metavar=("H", "W"), help="input size H W (default: the model's, 256 128)")
    e.add_argument("--device", default="cpu", help="torch device (cpu, cuda)")
    e.add_argument("--batch-size", type=int, default=None, help="crops per chunk (default 8 on CPU, 64 on GPU)")
    e.add_argument("--threads", type=int, default=1, help="CPU threads of torch / onnxruntime (default 1)")
    e.add_argument("--seed", type=int, default=0,
                   help="seed of the random initialisation of a model without trained weights (default 0)")
    e.add_argument("--domain", help="label stored with the results, e.g. market-to-kitti (quote it if it holds '>')")
    e.add_argument("--output", help="write the metrics as JSON here")
    e.add_argument("--results-csv", help="append a row (model, embedding_dim, domain, mAP, …) to this CSV")
    e.add_argument("--quiet", action="store_true", help="no progress bar")
    e.set_defaults(func=cmd_eval)

    x = sub.add_parser("export", help="export a model to ONNX (checked against PyTorch to 1e-4)")
    x.add_argument("--model", required=True, help="zoo name or reidmot checkpoint")
    x.add_argument("--weights", help="weights for a zoo name")
    x.add_argument("--onnx", required=True, help="output .onnx file")
    x.add_argument("--dim", type=int, default=None, help="d of a new BNNeck head (refused when the weights fix d)")
    x.add_argument("--input-size", nargs=2, type=int, metavar=("H", "W"), help="input size H W (default: the model's, 256 128)")
    x.add_argument("--opset", type=int, default=17, help="ONNX opset version")
    x.add_argument("--no-check", action="store_true", help="skip the PyTorch/onnxruntime comparison")
    x.set_defaults(func=cmd_export)

    c = sub.add_parser("calibrate", help="similarity threshold for a false-match rate, measured on validation crops")
    c.add_argument("--model", required=True, help="zoo name, reidmot checkpoint, .onnx file or 'color_histogram'")
    c.add_argument("--weights", help="weights for a zoo name; the calibration is written beside them")
    c.add_argument("--data", required=True, help="VALIDATION crops with identities (never the data you evaluate on): "
                                                 "Market layout, identity folders, or a KITTI tracking root")
    c.add_argument("--format", dest="data_format", choices=("market", "folder", "kitti"), default="market",
                   help="layout of --data (default: market)")
    c.add_argument("--kitti-cache", help="format kitti: where the crops are cut to")
    c.add_argument("--seqs", nargs="*", help="format kitti: sequences (default: the AB3DMOT train split)")
    c.add_argument("--allow-val-seqs", action="store_true", help="format kitti: allow AB3DMOT val sequences")
    c.add_argument("--false-match-rate", type=float, default=0.01,
                   help="share of different-identity pairs accepted at the threshold (default 0.01)")
    c.add_argument("--output", help="calibration JSON (default: <weights>.calibration.json; a PNG plot beside it)")
    c.add_argument("--max-images", type=int, default=3000, help="random subset of at most this many crops")
    c.add_argument("--backend", choices=("auto", "torch", "onnx"), default="auto",
                   help="auto (default): onnxruntime on CPU when installed, else torch")
    c.add_argument("--dim", type=int, default=None, help="d of an untrained BNNeck head")
    c.add_argument("--input-size", nargs=2, type=int, metavar=("H", "W"), help="input size H W (default: the model's, 256 128)")
    c.add_argument("--device", default="cpu", help="torch device (cpu, cuda)")
    c.add_argument("--threads", type=int, default=1, help="CPU threads of torch / onnxruntime (default 1)")
    c.add_argument("--allow-untrained", action="store_true", help="calibrate a model without trained weights")
    c.add_argument("--quiet", action="store_true", help="no progress bar")
    c.set_defaults(func=cmd_calibrate)

    b = sub.add_parser("bench", help="parameters and crops/s of every model × d, PyTorch vs onnxruntime")
    b.add_argument("--models", nargs="*", default=None, help="default: every zoo model")
    b.add_argument("--dims", nargs="*", type=int, default=list(EMBEDDING_DIMS), help="embedding sizes d to measure")
    b.add_argument("--batches", nargs="*", type=int, default=[1, 16], help="batch sizes to measure")
    b.add_argument("--iters", type=int, default=10, help="timed iterations")
    b.add_argument("--warmup", type=int, default=2, help="untimed warm-up iterations")
    b.add_argument("--threads", type=int, default=2, help="torch CPU threads (0: torch's default)")
    b.add_argument("--device", default="cpu", help="torch device (cpu, cuda)")
    b.add_argument("--input-size", nargs=2, type=int, metavar=("H", "W"), help="input size H W (default: the model's, 256 128)")
    b.add_argument("--no-onnx", action="store_true", help="PyTorch only (skip onnxruntime)")
    b.add_argument("--map-csv", help="mAP results (model, embedding_dim, mAP) for the two plots")
    b.add_argument("--out", default="results/bench_reid", help="output folder (CSV and plots)")
    b.add_argument("--quiet", action="store_true", help="no progress bar")
    b.set_defaults(func=cmd_bench)
