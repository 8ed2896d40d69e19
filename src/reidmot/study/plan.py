"""A study's task graph: which tasks (:mod:`reidmot.study.tasks`) its config needs, each with its content key
(so a finished result is reused, and a changed input redoes exactly the tasks it feeds) and its dependencies.

:func:`build_study_tasks`: the simulations, the model trainings/calibrations, the test crops and each model's
mAP on them, one cell per (scenario, seed, row), and (with a ``figures:`` section) :func:`build_figure_tasks`.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import asdict
from pathlib import Path

from reidmot.study.config import StudyConfig, study_rows
from reidmot.study.engine import Task, digest, read_json
from reidmot.study.figure_config import DOMAIN_MODEL, SLOW_TO_TRAIN, domain_weights, figure_points, kitti_root, sim_roots
from reidmot.study.tasks import (
    calibrate_task,
    cell_task,
    direct_eval_task,
    export_crops_task,
    kitti_crops_task,
    reid_eval_task,
    simulate_task,
    train_point_task,
    train_task,
    tune_task,
)


def _file_sha(path) -> str | None:
    from reidmot.data.atomic import file_sha256

    return file_sha256(path) if path and Path(path).is_file() else None


def _file_digest(path) -> str:
    from reidmot.data.atomic import file_sha256

    return file_sha256(path)[:16]


#: bump when what a training/calibration task produces changes (its done.json is then redone)
PREP_VERSION = 2
#: bump when what a cell records changes (2: IDSW per 100 ground-truth identities, tuned rows)
CELL_VERSION = 2
#: bump when what a tune task does changes
TUNE_VERSION = 1


def build_study_tasks(cfg: StudyConfig, out, sim_cache=None, embed_cache=None, backend: str = "local",
                      allow_untrained: bool = False):
    """The study's tasks (simulations, trainings, cells) and the cells already finished.

    Returns ``(tasks, finished_cells, cell_paths)``: ``cell_paths[(scenario, seed, row_id)]`` is each cell's
    result file. The first appearance cell of every (model, sequence) computes the embeddings into the
    content-hash cache; every other row of that model on that sequence depends on it, so the embeddings are
    computed once per (model, weights, sequence) and read from the cache by every other tracker setting.
    """
    out = Path(out)
    sim_cache = Path(sim_cache) if sim_cache else out / "sim"
    embed_cache = str(embed_cache) if embed_cache else str(out / "embed-cache")
    rows = study_rows(cfg)
    tasks: list[Task] = []
    finished = 0
    cell_paths = {}
    sims: dict[str, Path] = {}  # task name -> root (each sequence simulated once, whoever needs it)
    sim_tasks: dict[str, Task] = {}  # the simulations still to run, by name

    def sim(sc: str, seed: int, frames: int, priority: int = 0) -> tuple[str, Path]:
        nonlocal finished
        name = f"sim/{sc}/{seed}" + ("" if frames == cfg.frames else f"/f{frames}")
        root = sim_cache / f"{sc}-s{seed}-f{frames}"
        if name not in sims:
            sims[name] = root
            want = {"scenario": sc, "seed": seed, "frames": frames}
            if read_json(root / "done.json") != want:
                sim_tasks[name] = Task(name, simulate_task, {"root": str(root), **want}, priority=priority)
                tasks.append(sim_tasks[name])
            else:
                finished += 1
        elif name in sim_tasks:  # already asked for: raise its priority if a training needs it
            sim_tasks[name].priority = max(sim_tasks[name].priority, priority)
        return name, root

    # label -> (task name or None, done.json of the study's training/calibration or None, key, trained?)
    model_keys: dict[str, tuple[str | None, str | None, str | None, bool]] = {}
    for m in cfg.models:
        prep = m.train or m.calibrate
        if prep:
            kind = "train" if m.train else "calibrate"
            names, roots = [], []
            for sc in prep.get("scenarios", ["long_occlusion"]):
                for seed in prep["seeds"]:
                    n, r = sim(sc, int(seed), int(prep.get("frames", 150)), priority=2)
                    names.append(n)
                    roots.append(str(r))
            key = digest({kind: prep, "model": m.model, "weights": _file_sha(m.weights), "dim": m.dim,
                           "version": PREP_VERSION})
            mdir = out / "models" / m.label
            done = read_json(mdir / "done.json")
            name = f"{kind}/{m.label}"
            if done and done.get("key") == key and Path(done.get("calibration", "")).is_file():
                finished += 1
            else:
                spec = {"out": str(mdir), "key": key, "sim_roots": roots, "model": m.model, "dim": m.dim}
                if m.train:
                    tasks.append(Task(name, train_task, {**spec, "train": m.train}, tuple(names), priority=1))
                else:
                    tasks.append(Task(name, calibrate_task, {**spec, "weights": m.weights, "calibrate": m.calibrate},
                                      tuple(names), priority=1))
            model_keys[m.label] = (name, str(mdir / "done.json"), key, bool(m.train))
        else:
            model_keys[m.label] = (None, None, _file_sha(m.weights), False)
    if cfg.figures is not None:  # the paper's figures: trainings and evaluations of the zoo, the domain part
        fig_tasks, fig_done, _ = build_figure_tasks(cfg.figures, out, sim_cache,
                                                    lambda sc, seed, frames: sim(sc, int(seed), int(frames))[0])
        tasks.extend(fig_tasks)
        finished += fig_done
    # every model's mAP on the test sequences' identities (context for the tables; never used to select anything)
    test_sims = [sim(sc, seed, cfg.frames) for sc in cfg.scenarios for seed in cfg.seeds]
    crops_dir = out / "test_crops"
    crops_key = digest({"sims": [str(r) for _, r in test_sims], "frames": cfg.frames})
    if not cfg.reid_eval:
        pass
    elif (read_json(crops_dir / "done.json") or {}).get("key") != crops_key:
        tasks.append(Task("crops/test", export_crops_task, {"out": str(crops_dir), "key": crops_key, "test_fraction": 0.99,
                                                            "roots": [str(r) for _, r in test_sims]},
                          tuple(n for n, _ in test_sims)))
    else:
        finished += 1
    for m in cfg.models if cfg.reid_eval else ():
        prep_name, weights_from, model_key, trained = model_keys[m.label]
        key = digest({"crops": crops_key, "model": m.model, "weights": model_key, "dim": m.dim})
        result = out / "models" / m.label / "test_reid.json"
        if (read_json(result) or {}).get("key") == key:
            finished += 1
            continue
        tasks.append(Task(f"reid_eval/{m.label}", reid_eval_task,
                          {"result": str(result), "key": key, "crops": str(crops_dir), "model": m.model,
                           "weights": m.weights, "dim": m.dim, "weights_from": weights_from, "trained": trained},
                          ("crops/test", *((prep_name,) if prep_name else ()))))
    tune_names = _tune_tasks(cfg, rows, out, sim, model_keys, embed_cache, allow_untrained, tasks)
    finished += sum(1 for v in tune_names.values() if v[0] is None)
    for sc in cfg.scenarios:
        for seed in (*cfg.seeds, *cfg.replication_seeds):
            sim_name, root = sim(sc, seed, cfg.frames)
            want = {"scenario": sc, "seed": seed, "frames": cfg.frames}
            first_of_model: dict[str, str] = {}
            for row in rows:
                deps = [sim_name]
                app = None
                weights_from = None
                model_key = None
                trained = False
                if row.model is not None:
                    prep_name, weights_from, model_key, trained = model_keys[row.model.label]
                    if prep_name:
                        deps.append(prep_name)
                    app = {"model": row.model.model, "weights": row.model.weights, "embedding_dim": row.model.dim,
                           "cache_dir": embed_cache, "allow_untrained": allow_untrained}
                    if row.model.label in first_of_model:
                        deps.append(first_of_model[row.model.label])
                tracker = row.config.to_dict()
                tuned_from = None
                if row.tune is not None:  # a tuned row: its configuration is read from its tuning result
                    tune_name, tuned_from, tune_key = tune_names[row.row_id]
                    tracker = {"tuned": tune_key}
                    if tune_name:
                        deps.append(tune_name)
                key = digest({"tracker": tracker, "sim": want, "model": asdict(row.model) if row.model else None,
                              "weights": model_key, "version": CELL_VERSION})
                name = f"cell/{sc}/{seed}/{row.row_id}"
                result = out / "cells" / sc / f"seed{seed}" / f"{row.row_id}.json"
                cell_paths[(sc, seed, row.row_id)] = result
                old = read_json(result)
                if old and old.get("key") == key:
                    finished += 1
                    continue
                if row.model is not None:
                    first_of_model.setdefault(row.model.label, name)
                spec = {"sim_root": str(root), "tracker": tracker, "appearance": app, "weights_from": weights_from,
                        "trained": trained, "tuned_from": tuned_from,
                        "run_dir": str(out / "runs" / sc / f"seed{seed}" / row.row_id), "result": str(result),
                        "key": key, "scenario": sc, "seed": seed, "row": row.row_id, "backend": backend}
                tasks.append(Task(name, cell_task, spec, tuple(deps)))
    return tasks, finished, cell_paths


def _tune_tasks(cfg: StudyConfig, rows, out: Path, sim, model_keys: dict, embed_cache: str, allow_untrained: bool,
                tasks: list) -> dict[str, tuple[str | None, str, str]]:
    """Append the tuned family's tune tasks to ``tasks``; returns ``{row_id: (task name or None when finished,
    done.json, key)}``. The geometry row is tuned first; every appearance row starts from its result."""
    from reidmot.study.tuning import sample_trials

    tuned = [r for r in rows if r.tune is not None]
    if not tuned:
        return {}
    sims = [sim(sc, seed, cfg.frames, priority=1) for sc in cfg.scenarios for seed in cfg.validation_seeds]
    result: dict[str, tuple[str | None, str, str]] = {}
    geometry = next(r for r in tuned if r.tune["kind"] == "geometry")
    for row in [geometry, *[r for r in tuned if r is not geometry]]:
        trials = sample_trials(row.tune["space"], cfg.tuning["trials"], cfg.tuning["seed"], row.row_id)
        deps = [n for n, _ in sims]
        spec = {"row": row.row_id, "tracker": row.config.to_dict(), "fixed": row.tune["fixed"], "trials": trials,
                "sim_roots": [str(r) for _, r in sims], "out": str(out / "tuning" / row.row_id)}
        key_obj = {"row": row.row_id, "tracker": spec["tracker"], "fixed": spec["fixed"], "trials": trials,
                   "sims": [n for n, _ in sims], "version": TUNE_VERSION}
        if row is not geometry:
            g_name, g_done, g_key = result[geometry.row_id]
            if g_name:
                deps.append(g_name)
            prep_name, weights_from, model_key, trained = model_keys[row.model.label]
            if prep_name:
                deps.append(prep_name)
            spec.update(geometry_from=g_done, weights_from=weights_from, trained=trained,
                        appearance={"model": row.model.model, "weights": row.model.weights,
                                    "embedding_dim": row.model.dim, "cache_dir": embed_cache,
                                    "allow_untrained": allow_untrained})
            key_obj.update(geometry=g_key, model=asdict(row.model), weights=model_key)
        spec["key"] = digest(key_obj)
        done = out / "tuning" / row.row_id / "done.json"
        name = f"tune/{row.row_id}"
        if (read_json(done) or {}).get("key") == spec["key"]:
            result[row.row_id] = (None, str(done), spec["key"])
        else:
            tasks.append(Task(name, tune_task, spec, tuple(deps), priority=1))
            result[row.row_id] = (name, str(done), spec["key"])
    return result


def build_figure_tasks(fig_cfg: dict, out: Path, sim_cache: Path,
                       sim_task_name: Callable[[str, int, int], str]) -> tuple[list, int, dict]:
    """The engine tasks of the paper's figures; returns ``(tasks, n_already_finished, {"needs_sims": [...]})``.

    ``needs_sims`` lists every ``(scenario, seed, frames)`` whose simulation (``sim_cache/{sc}-s{seed}-f{frames}``)
    the caller must schedule under ``sim_task_name(sc, seed, frames)``; no simulation task is created here.
    """
    out, sim_cache = Path(out), Path(sim_cache)
    fdir = out / "figures"
    tasks: list[Task] = []
    finished = 0

    def add(name, fn, spec, deps, result, priority=0):
        nonlocal finished
        done = read_json(result)
        if done and done.get("key") == spec["key"]:
            finished += 1
        else:
            tasks.append(Task(name, fn, spec, tuple(deps), priority=priority))
        return name

    needs = []
    crops = {}
    for part, frac in (("train", 0.2), ("test", 0.99)):
        roots = sim_roots(fig_cfg[part], sim_cache)
        needs += [(sc, seed, f) for sc, seed, f, _ in roots]
        deps = [sim_task_name(sc, seed, f) for sc, seed, f, _ in roots]
        d = fdir / f"{part}_crops"
        key = digest({"roots": [(sc, seed, f) for sc, seed, f, _ in roots], "test_fraction": frac})
        spec = {"out": str(d), "roots": [str(r) for *_, r in roots], "test_fraction": frac, "key": key}
        crops[part] = (add(f"figs/crops/{part}", export_crops_task, spec, deps, d / "done.json"), str(d), key)
    kitti = None
    kitti_deps = []
    root = kitti_root()
    if root and fig_cfg["kitti_seqs"]:
        kdir = fdir / "kitti_crops"
        spec = {"out": str(kdir), "root": root, "seqs": fig_cfg["kitti_seqs"],
                "key": digest({"root": root, "seqs": fig_cfg["kitti_seqs"]})}
        kitti_deps = [add("figs/crops/kitti", kitti_crops_task, spec, [], kdir / "done.json")]
        kitti = {"root": root, "cache": str(kdir), "seqs": fig_cfg["kitti_seqs"], "key": spec["key"]}
    base = {"train_crops": crops["train"][1], "test_crops": crops["test"][1], "kitti": kitti,
            "recipe": fig_cfg["recipe"], "warmup_epochs": fig_cfg["warmup_epochs"], "batch_size": fig_cfg["batch_size"]}
    data_key = {"train": crops["train"][2], "test": crops["test"][2], "kitti": kitti and kitti["key"]}
    deps = [crops["train"][0], crops["test"][0], *kitti_deps]
    for model, d in figure_points(fig_cfg):
        spec = {**base, "kind": "scratch", "model": model, "dim": d, "epochs": fig_cfg["epochs"],
                "input_size": fig_cfg["input_size"], "out": str(fdir / "models" / f"{model}-d{d}")}
        spec["key"] = digest({**{k: v for k, v in spec.items() if k not in ("out", "kitti")}, "data": data_key})
        add(f"figs/train/{model}-d{d}", train_point_task, spec, deps, Path(spec["out"]) / "done.json",
            priority=1 if model in SLOW_TO_TRAIN else 0)
    for src, path in domain_weights(fig_cfg).items():
        dom = fig_cfg["domain"]
        wkey = _file_digest(path)
        common = {**base, "model": DOMAIN_MODEL, "source": src, "init": path, "input_size": dom["input_size"]}
        spec = {**common, "out": str(fdir / "domain" / f"{src}-direct")}
        spec["key"] = digest({"direct": wkey, "data": data_key, "input_size": dom["input_size"]})
        add(f"figs/domain/{src}/direct", direct_eval_task, spec, deps, Path(spec["out"]) / "done.json")
        spec = {**common, "kind": "finetuned", "dim": 512, "epochs": dom["finetune_epochs"],
                "out": str(fdir / "domain" / f"{src}-finetuned")}
        spec["key"] = digest({**{k: v for k, v in spec.items() if k not in ("out", "kitti", "init")},
                               "weights": wkey, "data": data_key})
        add(f"figs/domain/{src}/finetune", train_point_task, spec, deps, Path(spec["out"]) / "done.json")
    return tasks, finished, {"needs_sims": list(dict.fromkeys(needs))}

