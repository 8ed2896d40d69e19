"""``reidmot study``: experiment grids that reproduce and extend the paper's tables."""

from __future__ import annotations

from pathlib import Path

from reidmot.commands.common import int_list


def cmd_grid(args) -> int:
    from reidmot.commands.tracking import appearance_settings_from_args
    from reidmot.online.run import RunSettings
    from reidmot.study.grid import format_markdown, run_grid, strategy_memory_grid
    from reidmot.tracking.config import get_preset

    settings = RunSettings(kitti_root=args.kitti_root, detections=args.detections, split=args.split, poses=args.poses)
    app = None
    if args.reid_model and args.reid_model != "color_histogram":
        from reidmot.commands.common import check_device, check_weights, need_torch

        need_torch(f"--reid-model {args.reid_model}")
        check_device(args.device)
        check_weights(args.reid_weights, "ReID weights")
    if args.reid_model:
        app = appearance_settings_from_args(args, args.embed_cache or f"{args.out}/embed-cache")
    base = get_preset(args.preset)
    if args.emb_threshold is not None:
        base = base.replace(emb_threshold=args.emb_threshold)
    rows = strategy_memory_grid(base, associations=args.assoc.split(","),
                                memories=args.memory.split(","), windows=int_list(args.window, "--window"))
    results = run_grid(rows, settings, args.out, app)
    print(format_markdown(results))
    print(f"table: {args.out}/table.md, table.csv, table.json")
    return 0


def cmd_simulated(args) -> int:
    if args.config or args.quick:
        return _cmd_simulated_grid(args)
    if args.backend != "local" or args.address or args.seeds or args.readme:
        raise ValueError("--backend, --address, --seeds and --readme belong to the multi-seed study: "
                         "give --config FILE or --quick")
    from reidmot.study.simulated import run_simulated_study

    run_simulated_study(args.out, scenario=args.scenario, frames=args.frames or 150,
                        test_seeds=int_list(args.test_seeds, "--test-seeds"),
                        train_seeds=int_list(args.train_seeds, "--train-seeds"), reid_model=args.reid_model,
                        reid_weights=args.reid_weights, embedding_dim=args.reid_dim, epochs=args.epochs,
                        memories=args.memory.split(","), windows=int_list(args.window, "--window"),
                        preset=args.preset, allow_untrained=args.allow_untrained)
    return 0


def _cmd_simulated_grid(args) -> int:
    from reidmot.study.config import load_study_config
    from reidmot.study.simulated import run_study

    seeds = int_list(args.seeds, "--seeds") if args.seeds else None
    cfg = load_study_config(args.config, quick=args.quick, overrides={"frames": args.frames, "seeds": seeds},
                            figures=not args.no_figures)
    data = run_study(cfg, args.out, backend=args.backend, workers=args.workers, address=args.address,
                     sim_cache=args.sim_cache, embed_cache=args.embed_cache, progress=not args.no_progress,
                     allow_untrained=args.allow_untrained, readme=args.readme)
    print((Path(args.out) / "study_differences.md").read_text())
    print(f"tables: {args.out}/study_cells.md/.csv, study_differences.md/.csv, study.json "
          f"({len(data['cells'])} cell rows, {len(data['differences'])} paired differences)")
    return 0


def cmd_paper_table(args) -> int:
    from reidmot.online.run import RunSettings
    from reidmot.study.grid import format_markdown
    from reidmot.study.paper_tables import run_paper_table

    weights = {}
    for item in args.weights or []:
        if "=" not in item:
            raise ValueError(f"--weights expects MODEL=PATH (mgn, mobilenet_v2, resnet18), got {item!r}")
        k, v = item.split("=", 1)
        weights[k.strip()] = v.strip()
    from reidmot.commands.common import check_device, check_weights, need_torch

    need_torch("study paper-table")
    check_device(args.device)
    for path in weights.values():
        check_weights(path, "ReID weights")
    settings = RunSettings(kitti_root=args.kitti_root, detections=args.detections, split=args.split)
    results = run_paper_table(args.table, settings, args.out, weights, device=args.device,
                              allow_untrained=args.allow_untrained)
    print(format_markdown(results, title=f"Table {'I' if args.table == 1 else 'II'}"))
    return 0


def register(sub) -> None:
    from reidmot.commands.tracking import add_reid_arguments

    p = sub.add_parser("study", help="experiment grids (the paper's Tables I and II and beyond)")
    ss = p.add_subparsers(dest="study_command", metavar="STUDY")
    ss.required = True
    g = ss.add_parser("grid", help="association × memory grid on a KITTI-layout dataset")
    g.add_argument("--kitti-root", required=True, help="KITTI tracking root (with training/)")
    g.add_argument("--detections", required=True, help="folder of per-sequence detection files")
    g.add_argument("--split", default="val", help="val | train | seqmap file | 0001,0006 (default: val)")
    g.add_argument("--poses", help="folder of per-sequence pose files")
    g.add_argument("--preset", default="paper", help="tracker preset every row starts from (default: paper)")
    g.add_argument("--assoc", default="giou,emb,wsum,two_step",
        help="comma-separated association strategies (giou, emb, wsum, two_step)")
    g.add_argument("--memory", default="cma", help="comma-separated appearance memories (window, cma, ema)")
    g.add_argument("--window", default="1,10,50", help="comma-separated window sizes N for the window memory")
    add_reid_arguments(g)
    g.add_argument("--embed-cache", help="folder for cached embeddings")
    g.add_argument("--device", default="cpu", help="torch device (cpu, cuda)")
    g.add_argument("--out", required=True, help="output folder (one results folder per row, the table as Markdown)")
    g.set_defaults(func=cmd_grid)
    t = ss.add_parser("paper-table", help="the rows of the paper's Table I (associations) or II (memories)")
    t.add_argument("--table", type=int, choices=(1, 2), required=True,
        help="the paper's table to run (1: associations, 2: memories)")
    t.add_argument("--kitti-root", required=True, help="KITTI tracking root (with training/)")
    t.add_argument("--detections", required=True, help="folder of per-sequence detection files")
    t.add_argument("--split", default="val", help="val | train | seqmap file | 0001,0006 (default: val)")
    t.add_argument("--weights", action="append", metavar="MODEL=PATH",
                   help="ReID checkpoint per model: mgn (d=128), mobilenet_v2 (d=2048), resnet18 (d=128); repeatable")
    t.add_argument("--device", default="cpu", help="torch device (cpu, cuda)")
    t.add_argument("--allow-untrained", action="store_true", help="accept weights whose ReID head is untrained "
                                                                 "(timing only)")
    t.add_argument("--out", required=True, help="output folder (one results folder per row, the table as Markdown)")
    t.set_defaults(func=cmd_paper_table)
    s = ss.add_parser("simulated", help="train ReID on simulated crops, then the grid on held-out simulated scenes")
    s.add_argument("--out", required=True, help="output folder (one results folder per row, the table as Markdown)")
    s.add_argument("--scenario", default="long_occlusion", help="simulated scenario")
    s.add_argument("--config", help="multi-seed study: YAML file of scenarios × seeds × rows (see docs/study.md)")
    s.add_argument("--quick", action="store_true",
        help="multi-seed study: the built-in quick grid (2 scenarios × 3 seeds, colour histogram); --config overrides it")
    s.add_argument("--backend", default="local", choices=("local", "ray"),
        help="multi-seed study: local process pool (default) or Ray tasks (pip install -e '.[study]')")
    s.add_argument("--address", help="multi-seed study, --backend ray: address of an existing Ray cluster")
    s.add_argument("--workers", type=int, default=1, help="multi-seed study: tasks in flight at once (default 1: in "
                                                           "this process; on a Ray cluster: its CPUs)")
    s.add_argument("--seeds", help="multi-seed study: comma-separated test seeds (overrides the config)")
    s.add_argument("--sim-cache", help="multi-seed study: folder of simulated sequences to reuse (default OUT/sim)")
    s.add_argument("--embed-cache", help="multi-seed study: embedding cache folder (default OUT/embed-cache)")
    s.add_argument("--no-progress", action="store_true", help="multi-seed study: no progress bar")
    s.add_argument("--no-figures", action="store_true", help="multi-seed study: skip the paper's figures (the "
                                                             "config's figures: section; docs/study.md)")
    s.add_argument("--readme", help="multi-seed study: Markdown file whose block between the lines "
                                    "'<!-- reidmot study NAME: begin -->' and '... end -->' gets the verdicts and tables")
    s.add_argument("--frames", type=int, help="frames per simulated sequence (default 150; overrides the config)")
    s.add_argument("--test-seeds", default="100,101", help="comma-separated seeds of the held-out test sequences")
    s.add_argument("--train-seeds", default="200,201,202",
        help="comma-separated seeds of the sequences the ReID network is trained on")
    s.add_argument("--reid-model", default="resnet18", help="ReID model (zoo name, checkpoint, .onnx or color_histogram)")
    s.add_argument("--reid-weights", help="ReID weights file")
    s.add_argument("--reid-dim", type=int, default=128, help="embedding size d")
    s.add_argument("--epochs", type=int, default=6, help="ReID training epochs")
    s.add_argument("--memory", default="cma,ema,window", help="comma-separated appearance memories (window, cma, ema)")
    s.add_argument("--window", default="1,10,50", help="comma-separated window sizes N for the window memory")
    s.add_argument("--preset", default="paper", help="tracker preset every row starts from (default: paper)")
    s.add_argument("--allow-untrained", action="store_true", help="accept --reid-weights without a trained ReID "
                                                                 "head (timing only)")
    s.set_defaults(func=cmd_simulated)
