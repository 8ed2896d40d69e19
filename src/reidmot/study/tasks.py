"""What one task of a study does: simulate a sequence, train or calibrate a ReID model, export crops, evaluate a
model's mAP, track and score one cell (scenario, seed, row), and the paper figures' trainings/evaluations.

Every task is a top-level function ``fn(spec) -> dict`` (picklable for a process pool or Ray) that writes its
own result file atomically under a content key and returns at once when a result of the same key exists
(:func:`reidmot.study.engine.finished_result`). Which tasks a study needs, with which keys and dependencies, is
decided by :mod:`reidmot.study.plan`.
"""

from __future__ import annotations

from pathlib import Path

from reidmot.online.appearance import AppearanceSettings
from reidmot.online.run import RunSettings, track_run
from reidmot.study.config import TRAIN_OVERRIDES
from reidmot.study.engine import finished_result, machine_label, read_json
from reidmot.study.statistics import CELL_METRICS, IDSW_RATE
from reidmot.tracking.config import TrackerConfig


def simulate_sequences(root: Path, scenario: str, frames: int, seeds, images=True, lidar=False, first: int = 0,
                       progress: bool = True) -> Path:
    from reidmot.sim import simulate

    for i, seed in enumerate(seeds):
        simulate(scenario, frames, seed, root, seq_name=f"{first + i:04d}", images=images, lidar=lidar,
                 progress=progress)
    return root


def train_reid_on_simulator(out: Path, scenario: str, frames: int, seeds, model: str = "resnet18",
                            embedding_dim: int = 128, epochs: int = 6, input_size=(128, 64),
                            recipe: str = "strong_baseline", extra_scenarios=(), progress: bool = True,
                            warmup_epochs: int = 1, batch_size: int = 32, sim_roots=None, **train_overrides) -> str:
    """Simulate training sequences (``scenario`` and any ``extra_scenarios``, each with every seed; or take the
    already simulated ``sim_roots``), export their crops (20 % of the identities held out as the validation
    query/gallery), train with the ``recipe`` preset; returns the best checkpoint path (the epoch picked on a
    further 10 % of the training identities held out by :func:`reidmot.reid.training.train`)."""
    from reidmot.reid.training import TrainConfig, train
    from reidmot.sim import export_reid_crops

    if sim_roots is None:
        sim_root = out / "train_sim"
        for j, sc in enumerate((scenario, *extra_scenarios)):
            simulate_sequences(sim_root, sc, frames, seeds, images=True, first=j * len(seeds), progress=False)
        sim_roots = sim_root
    else:
        sim_roots = [Path(r) for r in sim_roots]
    crops = out / "train_crops"
    from reidmot.data.atomic import atomic_write_json

    key = {"sources": [str(r) for r in sim_roots] if isinstance(sim_roots, list) else str(sim_roots),
           "test_fraction": 0.2}
    if (read_json(crops / "export.json") or {}).get("key") != key:  # an interrupted export is redone
        counts = export_reid_crops(sim_roots, crops, test_fraction=0.2)
        atomic_write_json(crops / "export.json", {"key": key, "counts": counts})
    cfg = TrainConfig.from_preset(recipe, data=str(crops), out_dir=str(out / "reid"), model=model,
                                  embedding_dim=embedding_dim, epochs=epochs, input_size=input_size,
                                  warmup_epochs=warmup_epochs, batch_size=batch_size, device="cpu", progress=progress,
                                  **train_overrides)
    res = train(cfg, resume=_can_resume(Path(cfg.out_dir) / "last.pt", cfg))
    return res.get("best") or res["last"]


def _can_resume(last: Path, cfg) -> bool:
    """Whether an interrupted training of exactly this configuration left ``last.pt`` to continue from."""
    if not last.is_file():
        return False
    from reidmot.reid.weights import load_weights

    try:
        ck = load_weights(last)
    except Exception:  # noqa: BLE001 - a torn or foreign file: train from the start
        return False
    return isinstance(ck, dict) and ck.get("train_config") == cfg.to_dict()


def calibrate_on_crops(model: str, weights, dim, crops, output, false_match_rate: float | None = None,
                       heldout_only: bool = True) -> dict:
    """Calibrate ``model``'s similarity threshold on the crops of a Market-style folder ``crops`` and write the
    record to ``output`` (JSON + PNG); returns it.

    ``heldout_only``: only the query/gallery identities (those a training run held out: never a gradient step on
    them); otherwise every identity of the folder (a model the study does not train).
    """
    from reidmot.data.market1501 import ReIDSample
    from reidmot.reid.calibration import DEFAULT_FALSE_MATCH_RATE, calibrate_embedder, write_calibration
    from reidmot.reid.datasets import load_reid_split
    from reidmot.reid.embedder import build_embedder

    split = load_reid_split(crops, "market")
    samples = split.query + split.gallery
    if not heldout_only and split.train:
        off = max([x.pid for x in samples] + [0]) + 1  # training ids are relabelled 0..C-1: keep them apart
        samples = samples + [ReIDSample(x.path, x.pid + off, x.camid) for x in split.train]
    emb = build_embedder(model, weights=weights, embedding_dim=dim)
    rec = calibrate_embedder(emb, samples, DEFAULT_FALSE_MATCH_RATE if false_match_rate is None else false_match_rate)
    rec.update(data=str(crops), format="market", identities="held-out validation" if heldout_only else "all")
    write_calibration(rec, model, weights, output=output)
    return rec




def simulate_task(spec: dict) -> dict:
    """Simulate one (scenario, seed) sequence (camera images, no LiDAR) unless its marker says it exists."""
    from reidmot.data.atomic import atomic_write_json

    root = Path(spec["root"])
    marker = root / "done.json"
    want = {"scenario": spec["scenario"], "seed": spec["seed"], "frames": spec["frames"]}
    if read_json(marker) != want:
        simulate_sequences(root, spec["scenario"], spec["frames"], [spec["seed"]], images=True, progress=False)
        atomic_write_json(marker, want)
    return want


def train_task(spec: dict) -> dict:
    """Train a ReID model on simulated crops of other seeds (once: a finished model is reused)."""
    from reidmot.data.atomic import atomic_write_json

    out = Path(spec["out"])
    done = read_json(out / "done.json")
    if done and done.get("key") == spec["key"] and Path(done["weights"]).is_file():
        return done
    import torch

    torch.set_num_threads(1)  # one CPU per task (inline runs too): see reidmot.study.engine.one_thread_per_task
    t = spec["train"]
    model = spec.get("model") or t.get("model", "resnet18")
    dim = t.get("dim", spec.get("dim") or 128)
    weights = train_reid_on_simulator(out, t.get("scenarios", ["long_occlusion"])[0], t.get("frames", 150),
                                      t["seeds"], model, dim, t.get("epochs", 6),
                                      tuple(t.get("input_size", (128, 64))), recipe=t.get("recipe", "paper"),
                                      extra_scenarios=tuple(t.get("scenarios", ["long_occlusion"])[1:]), progress=False,
                                      warmup_epochs=t.get("warmup_epochs", 1), batch_size=t.get("batch_size", 32),
                                      sim_roots=spec.get("sim_roots"),
                                      **{k: (tuple(t[k]) if k == "milestones" else t[k]) for k in TRAIN_OVERRIDES if k in t})
    # the threshold for emb_threshold 'auto': calibrated on the training seeds' held-out identities (query/gallery
    # of train_crops: never trained on, never a test seed)
    cal = calibrate_on_crops(model, weights, None, out / "train_crops", out / "calibration.json",
                             t.get("false_match_rate"), heldout_only=True)
    rec = {"key": spec["key"], "weights": str(weights), "calibration": str(out / "calibration.json"),
           "threshold": cal["threshold"]}
    atomic_write_json(out / "done.json", rec)
    return rec


def calibrate_task(spec: dict) -> dict:
    """Calibrate a model the study does not train on crops of other (simulated) seeds, once."""
    from reidmot.data.atomic import atomic_write_json
    from reidmot.sim import export_reid_crops

    out = Path(spec["out"])
    done = read_json(out / "done.json")
    if done and done.get("key") == spec["key"] and Path(done.get("calibration", "")).is_file():
        return done
    crops = out / "calibration_crops"
    export_reid_crops([Path(r) for r in spec["sim_roots"]], crops, test_fraction=0.99)
    cal = calibrate_on_crops(spec["model"], spec.get("weights"), spec.get("dim"), crops, out / "calibration.json",
                             spec["calibrate"].get("false_match_rate"), heldout_only=False)
    rec = {"key": spec["key"], "weights": spec.get("weights"), "calibration": str(out / "calibration.json"),
           "threshold": cal["threshold"]}
    atomic_write_json(out / "done.json", rec)
    return rec


def export_crops_task(spec: dict) -> dict:
    """Export the ground-truth crops of the simulated ``roots`` to ``out`` (``test_fraction`` of the identities as
    query/gallery), once per content key (``done.json``)."""
    from reidmot.data.atomic import atomic_write_json
    from reidmot.sim import export_reid_crops

    out = Path(spec["out"])
    done = finished_result(out / "done.json", spec["key"])
    if done:
        return done
    counts = export_reid_crops([Path(r) for r in spec["roots"]], out, test_fraction=spec["test_fraction"])
    rec = {"key": spec["key"], "counts": counts}
    atomic_write_json(out / "done.json", rec)
    return rec


def reid_eval_task(spec: dict) -> dict:
    """mAP / rank-1 of one study model on the test sequences' identities (Market-1501 protocol), once."""
    from reidmot.data.atomic import atomic_write_json
    from reidmot.reid.datasets import load_reid_split
    from reidmot.reid.embedder import build_embedder
    from reidmot.reid.evaluation import evaluate_embedder

    result = Path(spec["result"])
    done = finished_result(result, spec["key"])
    if done:
        return done
    weights = spec.get("weights")
    if spec.get("weights_from") and spec.get("trained"):
        weights = read_json(spec["weights_from"])["weights"]
    split = load_reid_split(spec["crops"], "market")
    emb = build_embedder(spec["model"], weights=weights, embedding_dim=spec.get("dim"))
    m = evaluate_embedder(emb, split.query, split.gallery, progress=False)
    rec = {"key": spec["key"], "mAP": float(m.mAP), "rank1": float(m.rank(1)), "num_queries": int(m.num_valid_queries),
           "num_gallery": int(m.num_gallery), "identities": len({x.pid for x in split.query})}
    atomic_write_json(result, rec)
    return rec


def ground_truth_identities(sim_root) -> int:
    """Distinct ``Pedestrian`` track ids in a simulated sequence's labels (the denominator of IDSW per 100 ids)."""
    labels = sorted((Path(sim_root) / "training" / "label_02").glob("*.txt"))
    if len(labels) != 1:
        raise RuntimeError(f"{sim_root}: expected one label file, found {len(labels)}")
    ids = set()
    for line in labels[0].read_text().splitlines():
        parts = line.split()
        if len(parts) > 2 and parts[2] == "Pedestrian" and int(parts[1]) >= 0:
            ids.add(int(parts[1]))
    return len(ids)


def _appearance(spec: dict, config: TrackerConfig) -> tuple[TrackerConfig, AppearanceSettings | None]:
    """A cell's appearance settings (the study's trained weights and calibration filled in) and its config with
    ``emb_threshold: auto`` resolved; ``(config, None)`` for a geometry-only cell."""
    if not spec.get("appearance"):
        return config, None
    from reidmot.online.appearance import resolve_emb_threshold

    app = dict(spec["appearance"])
    done = read_json(spec["weights_from"]) if spec.get("weights_from") else None
    if app.get("weights") is None and done and spec.get("trained"):
        app["weights"] = done["weights"]
    if done and done.get("calibration"):
        app["calibration"] = done["calibration"]
    settings = AppearanceSettings(**app)
    return resolve_emb_threshold(config, settings), settings  # 'auto' → the calibrated threshold


def score_sequence(sim_root, config: TrackerConfig, appearance: AppearanceSettings | None, run_dir) -> dict:
    """Track one simulated sequence with ``config`` (embeddings by ``appearance``, or none) into ``run_dir``
    (replaced) and score it with TrackEval: :data:`~reidmot.study.statistics.SEQUENCE_METRICS` plus ``time_ms``
    (per frame) and ``embeddings_cached`` (``None``: geometry only)."""
    import shutil

    from reidmot.online.run import evaluate_run

    sim_root = Path(sim_root)
    settings = RunSettings(kitti_root=str(sim_root), detections=str(sim_root / "detections"),
                           split=str(sim_root / "evaluate_tracking.seqmap.sim"))
    hook = None
    if appearance is not None:
        from reidmot.online.appearance import appearance_hook_factory

        hook = appearance_hook_factory(appearance, settings, log=lambda s: None)
    run_dir = Path(run_dir)
    if run_dir.exists():
        shutil.rmtree(run_dir)
    timing = track_run(settings, config, run_dir, frame_hook_factory=hook, progress=False, log=lambda s: None)
    metrics = evaluate_run(run_dir, settings.kitti_root, settings.split)["pedestrian"]
    seqs = [s for s in metrics if s != "COMBINED"]
    if len(seqs) != 1:
        raise RuntimeError(f"{sim_root}: expected one sequence, found {len(seqs)}")
    m = metrics[seqs[0]]
    state = read_json(run_dir / "state.json") or {}
    app_info = state.get("sequences", {}).get(seqs[0], {}).get("appearance")
    gt_ids = ground_truth_identities(sim_root)
    return {**{k: float(m[k]) for k in CELL_METRICS}, "gt_identities": gt_ids,
            IDSW_RATE: 100.0 * float(m["IDSW"]) / max(gt_ids, 1), "time_ms": float(timing["total_ms_per_frame"]),
            "embeddings_cached": None if app_info is None else bool(app_info.get("cached"))}


def cell_task(spec: dict) -> dict:
    """Track one sequence with one row's configuration and score it; writes the cell's JSON atomically.

    ``spec["tuned_from"]``: the row's tuning result (``done.json`` of :func:`tune_task`), whose best
    configuration replaces ``spec["tracker"]``."""
    import time

    from reidmot.data.atomic import atomic_write_json

    result_path = Path(spec["result"])
    done = finished_result(result_path, spec["key"])
    if done:
        return done
    tracker = spec["tracker"]
    if spec.get("tuned_from"):
        tracker = _tuned(spec["tuned_from"])["best"]
    config, app = _appearance(spec, TrackerConfig.from_dict(tracker))
    t0 = time.perf_counter()
    scores = score_sequence(spec["sim_root"], config, app, spec["run_dir"])
    rec = {"key": spec["key"], "scenario": spec["scenario"], "seed": spec["seed"], "row": spec["row"],
           **{k: v for k, v in scores.items() if k != "embeddings_cached"},
           "emb_threshold": config.emb_threshold if app is not None else None,
           "wall_s": time.perf_counter() - t0, "backend": spec.get("backend"), "machine": machine_label(),
           # whether this cell read its embeddings from the cache (None: geometry only)
           "embeddings_cached": scores["embeddings_cached"]}
    atomic_write_json(result_path, rec)
    return rec


def _tuned(path) -> dict:
    rec = read_json(path)
    if not rec or "best" not in rec:
        raise RuntimeError(f"{path}: no tuning result (run its tune task first)")
    return rec


def tune_task(spec: dict) -> dict:
    """Tune one row on the validation sequences: every trial (field overrides on the starting point, the first
    empty) tracked and scored on every sequence; the best mean HOTA wins (ties: the earlier trial). Writes
    ``trials.csv`` (every trial's overrides and mean metrics) and ``done.json`` (key, best configuration, its
    validation scores, the budget) in ``spec["out"]``.

    ``spec["geometry_from"]``: the tuned geometry's ``done.json``; its best configuration (with the row's
    ``fixed`` fields) is the starting point of an appearance row."""
    import json
    import time

    from reidmot.data.atomic import atomic_write_csv, atomic_write_json

    out = Path(spec["out"])
    done = finished_result(out / "done.json", spec["key"])
    if done:
        return done
    t0 = time.perf_counter()
    start = dict(spec["tracker"])
    if spec.get("geometry_from"):
        start = {**_tuned(spec["geometry_from"])["best"], "name": start.get("name", "custom")}
    start.update(spec.get("fixed", {}))
    base = TrackerConfig.from_dict(start)
    base, app = _appearance(spec, base)
    rows, best, best_score = [], None, -float("inf")
    for i, overrides in enumerate(spec["trials"]):
        config = base.replace(**overrides)
        per_seq = [score_sequence(root, config, app, out / "runs" / f"trial{i:03d}" / Path(root).name)
                   for root in spec["sim_roots"]]
        mean = {k: sum(s[k] for s in per_seq) / len(per_seq) for k in ("HOTA", "AssA", "IDSW", IDSW_RATE, "IDF1")}
        rows.append({"trial": i, "overrides": json.dumps(overrides, sort_keys=True), **{k: round(v, 4) for k, v in
                                                                                       mean.items()}})
        if mean["HOTA"] > best_score:
            best, best_score = (i, config, mean), mean["HOTA"]
    import shutil

    shutil.rmtree(out / "runs", ignore_errors=True)  # the trials' tracks: only their scores are kept
    atomic_write_csv(out / "trials.csv", rows, ["trial", "overrides", "HOTA", "AssA", "IDSW", IDSW_RATE, "IDF1"])
    i, config, mean = best
    rec = {"key": spec["key"], "row": spec["row"], "best": config.to_dict(), "best_trial": i,
           "best_overrides": spec["trials"][i], "validation": {k: round(v, 4) for k, v in mean.items()},
           "start_validation": rows[0], "trials": len(spec["trials"]), "sequences": len(spec["sim_roots"]),
           "wall_s": round(time.perf_counter() - t0, 1)}
    atomic_write_json(out / "done.json", rec)
    return rec


# ------------------------------------------------------------------------------ the paper figures' tasks


def _write_json(path, obj) -> None:
    from reidmot.data.atomic import atomic_write_json

    atomic_write_json(Path(path), obj, indent=1, sort_keys=True)



def kitti_crops_task(spec: dict) -> dict:
    """Cut the real KITTI-ReID crops once (the cache is keyed by every input)."""
    from reidmot.reid.datasets import load_reid_split

    out = Path(spec["out"])
    done = finished_result(out / "done.json", spec["key"])
    if done:
        return done
    split = load_reid_split(spec["root"], "kitti", cache_dir=out, eval_sequences=tuple(spec["seqs"]), progress=False)
    rec = {"key": spec["key"], "query": len(split.query), "gallery": len(split.gallery)}
    _write_json(out / "done.json", rec)
    return rec


def _evaluate(embedder, spec: dict) -> dict:
    """mAP on the simulator's held-out identities and (when given) on the KITTI crops."""
    from reidmot.reid.datasets import load_reid_split
    from reidmot.reid.evaluation import evaluate_embedder

    res = {}
    sim = load_reid_split(spec["test_crops"], "market")
    res["sim_mAP"] = float(evaluate_embedder(embedder, sim.query, sim.gallery, progress=False).mAP)
    res["sim_queries"] = len(sim.query)
    res["kitti_mAP"] = None
    if spec.get("kitti"):
        k = spec["kitti"]
        split = load_reid_split(k["root"], "kitti", cache_dir=k["cache"], eval_sequences=tuple(k["seqs"]), progress=False)
        res["kitti_mAP"] = float(evaluate_embedder(embedder, split.query, split.gallery, progress=False).mAP)
        res["kitti_queries"] = len(split.query)
    return res


def train_point_task(spec: dict) -> dict:
    """Train one (model, d) on the simulator's training crops, then evaluate it (``done.json`` keyed)."""
    import time

    import torch

    from reidmot.reid.embedder import build_embedder
    from reidmot.reid.training import TrainConfig, train

    out = Path(spec["out"])
    done = finished_result(out / "done.json", spec["key"])
    if done:
        return done
    torch.set_num_threads(1)
    t0 = time.perf_counter()
    cfg = TrainConfig.from_preset(spec["recipe"], data=spec["train_crops"], out_dir=str(out / "train"),
                                  model=spec["model"], embedding_dim=spec["dim"], epochs=spec["epochs"],
                                  input_size=tuple(spec["input_size"]), warmup_epochs=spec["warmup_epochs"],
                                  batch_size=spec["batch_size"], device="cpu", progress=False, init=spec.get("init"))
    res = train(cfg)
    weights = res.get("best") or res["last"]
    emb = build_embedder(spec["model"], weights=weights, backend="torch", num_threads=1)
    epoch_s = [float(h["time_s"]) for h in res["history"]]
    rec = {"key": spec["key"], "kind": spec["kind"], "model": spec["model"], "dim": spec["dim"],
           "source": spec.get("source"), "weights": weights, "val_mAP": float(res["best_mAP"]),
           "train_identities": int(res["num_classes"]), "val_identities": int(res["val_identities"]),
           "epochs": spec["epochs"], "epoch_s": epoch_s, "train_s": time.perf_counter() - t0, **_evaluate(emb, spec)}
    _write_json(out / "done.json", rec)
    return rec


def direct_eval_task(spec: dict) -> dict:
    """Evaluate published weights as they are (source→simulator, source→KITTI)."""
    import torch

    from reidmot.reid.embedder import build_embedder

    out = Path(spec["out"])
    done = finished_result(out / "done.json", spec["key"])
    if done:
        return done
    torch.set_num_threads(1)
    emb = build_embedder(spec["model"], weights=spec["init"], backend="torch", num_threads=1,
                         input_size=tuple(spec["input_size"]))
    rec = {"key": spec["key"], "kind": "direct", "model": spec["model"], "source": spec["source"],
           "weights": spec["init"], **_evaluate(emb, spec)}
    _write_json(out / "done.json", rec)
    return rec
