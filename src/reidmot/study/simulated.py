"""The paper's question on the simulator: does appearance help when people hide behind occluders?

1. simulate held-out test sequences of a scenario (default ``long_occlusion``) with camera images;
2. unless ReID weights are given, simulate *other* sequences (other seeds, other identities), export
   their ground-truth crops as a Market-1501-style folder and train a small ReID network on them (CPU);
3. run the strategy × memory grid (geometry, appearance only, weighted sum, 2-step) on the test
   sequences with the trained embedder and print/write the table (Markdown, CSV, JSON).
"""

from __future__ import annotations

from dataclasses import asdict, dataclass
from pathlib import Path

from reidmot.online.appearance import AppearanceSettings
from reidmot.online.run import RunSettings, track_run
from reidmot.study.engine import digest, finished_result, read_json
from reidmot.study.grid import format_markdown, run_grid, strategy_memory_grid
from reidmot.tracking.config import TrackerConfig, get_preset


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


def run_simulated_study(out, scenario: str = "long_occlusion", frames: int = 150, test_seeds=(100, 101),
                        train_seeds=(200, 201, 202), reid_model: str = "resnet18", reid_weights: str | None = None,
                        embedding_dim: int = 128, epochs: int = 6, memories=("cma", "ema", "window"),
                        windows=(1, 10, 50), preset: str = "paper", allow_untrained: bool = False,
                        log=print) -> list[dict]:
    out = Path(out)
    if reid_weights is not None:  # refuse an untrained network before simulating anything
        from reidmot.reid.weights import check_trained

        check_trained(reid_model, reid_weights, allow_untrained, warn=log)
    if reid_weights is None and reid_model != "color_histogram":
        log(f"[1/3] training {reid_model} (d={embedding_dim}) on simulated crops (seeds {list(train_seeds)})")
        reid_weights = train_reid_on_simulator(out, scenario, frames, train_seeds, reid_model, embedding_dim, epochs)
    log(f"[2/3] simulating test sequences (seeds {list(test_seeds)})")
    test_root = simulate_sequences(out / "test_sim", scenario, frames, test_seeds, images=True)
    if reid_model != "color_histogram":
        from reidmot.sim import export_reid_crops

        # every test identity as query/gallery: held-out ReID evaluation (`reidmot reid eval --data …/test_crops`)
        export_reid_crops(test_root, out / "test_crops", test_fraction=0.99)
    settings = RunSettings(kitti_root=str(test_root), detections=str(test_root / "detections"),
                           split=str(test_root / "evaluate_tracking.seqmap.sim"))
    app = AppearanceSettings(model=reid_model, weights=reid_weights, cache_dir=str(out / "embed-cache"),
                             allow_untrained=allow_untrained)
    base = get_preset(preset)
    rows = strategy_memory_grid(base, memories=memories, windows=windows)
    log(f"[3/3] running {len(rows)} tracker configurations")
    results = run_grid(rows, settings, out / "grid", app, log=log)
    log(format_markdown(results, title=f"{scenario}: {len(test_seeds)} sequences × {frames} frames, "
                                      f"ReID {reid_model} ({reid_weights}), base preset {preset}"))
    return results


# ---------------------------------------------------------------------------------------------------------
# The multi-seed study (issue 11): scenarios × seeds × rows (association × memory × model), one cell per
# (scenario, seed, row), run by reidmot.study.engine (local process pool or Ray), resumable, with bootstrap
# intervals and paired differences to the geometry row (reidmot.study.tables).
# ---------------------------------------------------------------------------------------------------------

#: ``--quick``: 2 scenarios × 3 seeds, the colour-histogram descriptor (no training): minutes on a laptop.
QUICK_CONFIG: dict = {
    "name": "quick",
    "frames": 30,
    "scenarios": ["crossing", "long_occlusion"],
    "seeds": [100, 101, 102],
    "preset": "paper",
    "tracker": {},
    "associations": ["giou", "emb", "wsum", "two_step"],
    "memories": ["cma"],
    "windows": [10],
    "models": [{"label": "hist", "model": "color_histogram"}],
    "bootstrap": {"resamples": 10000, "seed": 0},
    "figures": "quick",  # QUICK_FIGURES of reidmot.study.paper_figures: the paper's three figures, tiny
}

#: the full study's defaults (issue 11 item 1); a config file overrides any key
FULL_CONFIG: dict = {
    "name": "full",
    "frames": 150,
    "scenarios": ["crossing", "crowd", "long_occlusion", "robot_moving"],
    "seeds": list(range(100, 110)),
    "preset": "paper",
    "tracker": {},
    "associations": ["giou", "emb", "wsum", "two_step"],
    "memories": ["cma", "ema", "window"],
    "windows": [1, 10, 50],
    "models": [{"label": "hist", "model": "color_histogram"}],
    "bootstrap": {"resamples": 10000, "seed": 0},
    "figures": None,  # the paper's figures (reidmot.study.paper_figures); docs/study_full.yaml has them
}

_MODEL_KEYS = {"label", "model", "weights", "dim", "train", "calibrate"}
_TRAIN_KEYS = {"scenarios", "seeds", "frames", "epochs", "recipe", "model", "dim", "input_size", "warmup_epochs",
               "batch_size", "false_match_rate", *("plateau_patience", "milestones")}
_TRAIN_OVERRIDES = ("plateau_patience", "milestones")  # TrainConfig fields passed through (a short schedule)
_CALIBRATE_KEYS = {"scenarios", "seeds", "frames", "false_match_rate"}


@dataclass(frozen=True)
class StudyModel:
    """A ReID model of the study: a zoo name / checkpoint / ``color_histogram``, or one trained first."""

    label: str
    model: str
    weights: str | None = None
    dim: int | None = None
    train: dict | None = None  # train on crops of other seeds first (see train_reid_on_simulator), then calibrate
    calibrate: dict | None = None  # an untrained model: calibrate on crops of these other seeds (emb_threshold auto)


@dataclass(frozen=True)
class StudyConfig:
    name: str
    frames: int
    scenarios: tuple[str, ...]
    seeds: tuple[int, ...]
    preset: str
    tracker: dict  # tracker fields every row overrides on top of the preset (e.g. issue 10's gates)
    associations: tuple[str, ...]
    memories: tuple[str, ...]
    windows: tuple[int, ...]
    models: tuple[StudyModel, ...]
    bootstrap: dict
    figures: dict | None = None  # the paper's figures (validated by reidmot.study.paper_figures.load_figures_config)

    def to_dict(self) -> dict:
        d = asdict(self)
        d["models"] = [{k: v for k, v in asdict(m).items() if v is not None} for m in self.models]
        return d


def load_study_config(path=None, quick: bool = False, overrides: dict | None = None,
                      figures: bool = True) -> StudyConfig:
    """The built-in ``quick`` or ``full`` defaults, updated by the YAML file ``path`` and ``overrides``.

    Every error names the file and the field.
    """
    import yaml

    from reidmot.sim import SCENARIOS

    cfg = dict(QUICK_CONFIG if quick else FULL_CONFIG)
    where = "--quick" if quick else "the full study's defaults"
    if path is not None:
        p = Path(path)
        if not p.is_file():
            raise FileNotFoundError(f"--config {p}: no such file")
        doc = yaml.safe_load(p.read_text()) or {}
        if not isinstance(doc, dict):
            raise ValueError(f"{p}: a study config is a mapping of fields ({', '.join(FULL_CONFIG)})")
        unknown = sorted(set(doc) - set(FULL_CONFIG))
        if unknown:
            raise ValueError(f"{p}: unknown field(s) {', '.join(unknown)} (known: {', '.join(FULL_CONFIG)})")
        cfg.update(doc)
        where = str(p)
    cfg.update({k: v for k, v in (overrides or {}).items() if v is not None})

    def bad(field_name, msg):
        return ValueError(f"{where}: field {field_name}: {msg}")

    for key in ("scenarios", "seeds", "associations", "memories", "windows", "models"):
        if not isinstance(cfg[key], list | tuple) or not cfg[key]:
            raise bad(key, "must be a non-empty list")
    unknown_sc = [s for s in cfg["scenarios"] if s not in SCENARIOS]
    if unknown_sc:
        raise bad("scenarios", f"unknown scenario(s) {', '.join(map(str, unknown_sc))} (one of {', '.join(SCENARIOS)})")
    if not isinstance(cfg["frames"], int) or cfg["frames"] < 2:
        raise bad("frames", f"must be an integer ≥ 2, got {cfg['frames']!r}")
    if len(set(cfg["seeds"])) != len(cfg["seeds"]) or not all(isinstance(s, int) for s in cfg["seeds"]):
        raise bad("seeds", "must be distinct integers")
    if "giou" not in cfg["associations"]:
        raise bad("associations", "must include giou: the geometry row every appearance row is compared with")
    models = []
    for i, m in enumerate(cfg["models"]):
        if not isinstance(m, dict) or "model" not in m or "label" not in m:
            raise bad(f"models[{i}]", "needs at least label and model")
        extra = sorted(set(m) - _MODEL_KEYS)
        if extra:
            raise bad(f"models[{i}]", f"unknown key(s) {', '.join(extra)} (known: {', '.join(sorted(_MODEL_KEYS))})")
        if m.get("train") is not None:
            extra = sorted(set(m["train"]) - _TRAIN_KEYS)
            if extra:
                raise bad(f"models[{i}].train", f"unknown key(s) {', '.join(extra)}")
            overlap = set(m["train"].get("seeds", ())) & set(cfg["seeds"])
            if overlap:
                raise bad(f"models[{i}].train.seeds", f"seeds {sorted(overlap)} are test seeds: train on other seeds")
        if m.get("calibrate") is not None:
            if m.get("train") is not None:
                raise bad(f"models[{i}].calibrate", "a model the study trains is calibrated on its own held-out "
                                                    "training identities: drop calibrate")
            c = m["calibrate"]
            if not isinstance(c, dict) or not c.get("seeds"):
                raise bad(f"models[{i}].calibrate", "must be a mapping with seeds (and scenarios, frames)")
            extra = sorted(set(c) - _CALIBRATE_KEYS)
            if extra:
                raise bad(f"models[{i}].calibrate", f"unknown key(s) {', '.join(extra)} "
                                                    f"(known: {', '.join(sorted(_CALIBRATE_KEYS))})")
            overlap = set(c["seeds"]) & set(cfg["seeds"])
            if overlap:
                raise bad(f"models[{i}].calibrate.seeds", f"seeds {sorted(overlap)} are test seeds: calibrate on "
                                                          "other seeds")
            unknown_sc = [x for x in c.get("scenarios", ()) if x not in SCENARIOS]
            if unknown_sc:
                raise bad(f"models[{i}].calibrate.scenarios", f"unknown scenario(s) {', '.join(map(str, unknown_sc))}")
        if m.get("train") is not None:
            unknown_sc = [x for x in m["train"].get("scenarios", ()) if x not in SCENARIOS]
            if unknown_sc:
                raise bad(f"models[{i}].train.scenarios", f"unknown scenario(s) {', '.join(map(str, unknown_sc))}")
        if m.get("weights") and not Path(m["weights"]).is_file():
            raise bad(f"models[{i}].weights", f"no such file {m['weights']}")
        models.append(StudyModel(label=str(m["label"]), model=str(m["model"]), weights=m.get("weights"),
                                 dim=m.get("dim"), train=m.get("train"), calibrate=m.get("calibrate")))
    if len({m.label for m in models}) != len(models):
        raise bad("models", "labels must be distinct")
    if not isinstance(cfg["tracker"], dict):
        raise bad("tracker", "must be a mapping of tracker parameters")
    base = get_preset(cfg["preset"]).to_dict()
    tracker = TrackerConfig.from_dict({**base, **cfg["tracker"]}, where=f"{where}: field tracker: ")
    from reidmot.online.appearance import emb_threshold_is_auto

    if emb_threshold_is_auto(tracker):  # every model row takes its model's calibrated threshold (study_rows)
        from reidmot.reid.calibration import load_calibration

        for i, m in enumerate(models):
            if m.train is not None or m.calibrate is not None:
                continue  # calibrated by the study itself (train_task / calibrate_task), before its cells run
            try:
                rec = load_calibration(m.model, m.weights)
            except ValueError as err:
                raise bad(f"models[{i}]", str(err)) from None
            if rec is None:
                raise bad(f"models[{i}]", f"{m.label}: emb_threshold auto (field tracker) needs a calibration, but "
                                          f"{m.model!r} has none (no {m.weights or 'weights'}.calibration.json): run "
                                          "'reidmot reid calibrate', give the model a calibrate: {seeds: …} "
                                          "section, or give a number")
    fig = None
    if figures and cfg.get("figures") is not None:
        from reidmot.study.paper_figures import QUICK_FIGURES, load_figures_config

        fig = load_figures_config(QUICK_FIGURES if cfg["figures"] == "quick" else cfg["figures"], where)
        if fig is not None:
            overlap = set(fig["train"]["seeds"]) & set(cfg["seeds"])
            if overlap:
                raise bad("figures.train.seeds", f"seeds {sorted(overlap)} are test seeds: train on other seeds")
    return StudyConfig(name=str(cfg["name"]), frames=int(cfg["frames"]), scenarios=tuple(cfg["scenarios"]),
                       seeds=tuple(int(s) for s in cfg["seeds"]), preset=str(cfg["preset"]),
                       tracker=dict(cfg["tracker"]),
                       associations=tuple(cfg["associations"]), memories=tuple(cfg["memories"]),
                       windows=tuple(int(n) for n in cfg["windows"]), models=tuple(models),
                       bootstrap=dict(cfg["bootstrap"]), figures=fig)


@dataclass(frozen=True)
class StudyRow:
    """A row of the study's tables: a tracker configuration and (for appearance rows) a model."""

    row_id: str
    label: str
    config: TrackerConfig
    model: StudyModel | None


def study_rows(cfg: StudyConfig) -> list[StudyRow]:
    """The geometry row once, then every appearance association × memory × model."""
    base = get_preset(cfg.preset)
    if cfg.tracker:
        base = TrackerConfig.from_dict({**base.to_dict(), **cfg.tracker}, where="study config: field tracker: ")
    grid = strategy_memory_grid(base, associations=cfg.associations, memories=cfg.memories, windows=cfg.windows)
    rows = [StudyRow("giou", grid[0].label, grid[0].config, None)]
    from reidmot.online.appearance import resolve_emb_threshold

    for m in cfg.models:
        app = AppearanceSettings(model=m.model, weights=m.weights)
        for g in grid[1:]:
            # 'auto': this model's calibrated threshold; a model the study trains or calibrates has none yet and
            # keeps 'auto' until its cell runs (cell_task resolves it from the study's calibration file)
            config = g.config if (m.train or m.calibrate) else resolve_emb_threshold(g.config, app)
            rows.append(StudyRow(f"{m.label}__{g.config.name}", f"{g.label} [{m.label}]", config, m))
    return rows


def _file_sha(path) -> str | None:
    from reidmot.data.atomic import file_sha256

    return file_sha256(path) if path and Path(path).is_file() else None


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
                                      **{k: (tuple(t[k]) if k == "milestones" else t[k]) for k in _TRAIN_OVERRIDES if k in t})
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


def cell_task(spec: dict) -> dict:
    """Track one sequence with one row's configuration and score it; writes the cell's JSON atomically."""
    import shutil
    import time

    from reidmot.data.atomic import atomic_write_json

    result_path = Path(spec["result"])
    done = finished_result(result_path, spec["key"])
    if done:
        return done
    sim_root = Path(spec["sim_root"])
    settings = RunSettings(kitti_root=str(sim_root), detections=str(sim_root / "detections"),
                           split=str(sim_root / "evaluate_tracking.seqmap.sim"))
    config = TrackerConfig.from_dict(spec["tracker"])
    hook = None
    if spec.get("appearance"):
        from reidmot.online.appearance import appearance_hook_factory, resolve_emb_threshold

        app = dict(spec["appearance"])
        done = read_json(spec["weights_from"]) if spec.get("weights_from") else None
        if app.get("weights") is None and done and spec.get("trained"):
            app["weights"] = done["weights"]
        if done and done.get("calibration"):
            app["calibration"] = done["calibration"]
        config = resolve_emb_threshold(config, AppearanceSettings(**app))  # 'auto' → the calibrated threshold
        hook = appearance_hook_factory(AppearanceSettings(**app), settings, log=lambda s: None)
    run_dir = Path(spec["run_dir"])
    if run_dir.exists():
        shutil.rmtree(run_dir)
    t0 = time.perf_counter()
    timing = track_run(settings, config, run_dir, frame_hook_factory=hook, progress=False, log=lambda s: None)
    from reidmot.online.run import evaluate_run

    metrics = evaluate_run(run_dir, settings.kitti_root, settings.split)["pedestrian"]
    seqs = [s for s in metrics if s != "COMBINED"]
    if len(seqs) != 1:
        raise RuntimeError(f"{sim_root}: expected one sequence, found {len(seqs)}")
    m = metrics[seqs[0]]
    from reidmot.study.tables import CELL_METRICS

    state = read_json(run_dir / "state.json") or {}
    app_info = state.get("sequences", {}).get(seqs[0], {}).get("appearance")

    rec = {"key": spec["key"], "scenario": spec["scenario"], "seed": spec["seed"], "row": spec["row"],
           **{k: float(m[k]) for k in CELL_METRICS}, "time_ms": float(timing["total_ms_per_frame"]),
           "emb_threshold": config.emb_threshold if spec.get("appearance") else None,
           "wall_s": time.perf_counter() - t0, "backend": spec.get("backend"), "machine": _machine(),
           # whether this cell read its embeddings from the cache (None: geometry only)
           "embeddings_cached": None if app_info is None else bool(app_info.get("cached"))}
    atomic_write_json(result_path, rec)
    return rec


def _machine() -> str:
    from reidmot.study.figures import machine_label

    return machine_label()


#: bump when what a training/calibration task produces changes (its done.json is then redone)
PREP_VERSION = 2


def build_study_tasks(cfg: StudyConfig, out, sim_cache=None, embed_cache=None, backend: str = "local",
                      allow_untrained: bool = False):
    """The study's tasks (simulations, trainings, cells) and the cells already finished.

    Returns ``(tasks, finished_cells, cell_paths)``: ``cell_paths[(scenario, seed, row_id)]`` is each cell's
    result file. The first appearance cell of every (model, sequence) computes the embeddings into the
    content-hash cache; every other row of that model on that sequence depends on it, so the embeddings are
    computed once per (model, weights, sequence) and read from the cache by every other tracker setting.
    """
    from reidmot.study.engine import Task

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
        from reidmot.study.paper_figures import build_figure_tasks

        fig_tasks, fig_done, _ = build_figure_tasks(cfg.figures, out, sim_cache,
                                                    lambda sc, seed, frames: sim(sc, int(seed), int(frames))[0])
        tasks.extend(fig_tasks)
        finished += fig_done
    # every model's mAP on the test sequences' identities (context for the tables; never used to select anything)
    test_sims = [sim(sc, seed, cfg.frames) for sc in cfg.scenarios for seed in cfg.seeds]
    crops_dir = out / "test_crops"
    crops_key = digest({"sims": [str(r) for _, r in test_sims], "frames": cfg.frames})
    if (read_json(crops_dir / "done.json") or {}).get("key") != crops_key:
        tasks.append(Task("crops/test", export_crops_task, {"out": str(crops_dir), "key": crops_key, "test_fraction": 0.99,
                                                            "roots": [str(r) for _, r in test_sims]},
                          tuple(n for n, _ in test_sims)))
    else:
        finished += 1
    for m in cfg.models:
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
    for sc in cfg.scenarios:
        for seed in cfg.seeds:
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
                key = digest({"tracker": tracker, "sim": want, "model": asdict(row.model) if row.model else None,
                               "weights": model_key})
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
                        "trained": trained,
                        "run_dir": str(out / "runs" / sc / f"seed{seed}" / row.row_id), "result": str(result),
                        "key": key, "scenario": sc, "seed": seed, "row": row.row_id, "backend": backend}
                tasks.append(Task(name, cell_task, spec, tuple(deps)))
    return tasks, finished, cell_paths


def run_study(cfg: StudyConfig, out, backend: str = "local", workers: int = 1, address: str | None = None,
              sim_cache=None, embed_cache=None, progress: bool = True, log=print,
              allow_untrained: bool = False, readme=None) -> dict:
    """Run (or resume) the whole grid, then write the tables; returns the tables' data.

    A model given by name/weights (not trained by the study) that is untrained is refused here, before anything
    is simulated, unless ``allow_untrained`` (timing runs). ``readme``: a Markdown file whose block between
    this study's marker lines (:func:`reidmot.study.tables.readme_markers`) is replaced by the verdicts and the
    overall differences (checked before any work)."""
    import time

    import yaml

    from reidmot.data.atomic import atomic_write_json, atomic_write_text
    from reidmot.study.engine import check_backend, run_tasks
    from reidmot.study.tables import check_readme, collect_cells, readme_block, update_readme, write_study_tables

    check_backend(backend, address)
    if readme is not None:
        check_readme(readme, cfg.name)
    from reidmot.reid.weights import check_trained

    for m in cfg.models:
        if m.train is None:
            check_trained(m.model, m.weights, allow_untrained, warn=log)
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    atomic_write_text(out / "study_config.yaml", yaml.safe_dump(cfg.to_dict(), sort_keys=False))
    tasks, finished, cell_paths = build_study_tasks(cfg, out, sim_cache, embed_cache, backend, allow_untrained)
    rows = study_rows(cfg)
    log(f"study {cfg.name}: {len(cfg.scenarios)} scenario(s) × {len(cfg.seeds)} seed(s) × {len(rows)} row(s) = "
        f"{len(cell_paths)} cells; {len(tasks)} task(s) to run, {finished} already finished; backend {backend}")
    t0 = time.time()
    run_tasks(tasks, backend=backend, workers=workers, address=address, already_done=finished, progress=progress)
    runs = (read_json(out / "runs.json") or {}).get("runs", [])
    runs.append({"started_utc": time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime(t0)),
                 "wall_s": round(time.time() - t0, 1), "tasks_run": len(tasks), "already_finished": finished,
                 "backend": backend, "workers": workers, "machine": _machine()})
    atomic_write_json(out / "runs.json", {"runs": runs})
    cells = collect_cells(cell_paths)
    data = write_study_tables(cells, rows, cfg, out)
    from reidmot.study.figures import paired_difference_figure

    backends = ", ".join(sorted({str(c.get("backend")) for c in cells.values()}))
    machines = ", ".join(sorted({str(c.get("machine")) for c in cells.values()}))
    png, _ = paired_difference_figure(data["differences"], out / "figures" / "paired_differences.png",
                                      title=f"Study {cfg.name}", backend=backends, machine=machines)
    log(f"figure: {png} (+ .csv)")
    if cfg.figures is not None:
        from reidmot.study.paper_figures import write_paper_figures

        for p in write_paper_figures(cfg.figures, out, log=log):
            log(f"figure: {p}")
    if readme is not None:
        figs = publish_figures(out / "figures", Path(readme).resolve().parent / "docs" / "figures" / f"study-{cfg.name}")
        links = "".join(f"![{p.stem}]({p.relative_to(Path(readme).resolve().parent).as_posix()})\n"
                        for p in figs if p.suffix == ".png")
        update_readme(readme, cfg.name, readme_block(data, cfg, header=study_header(cfg, out, runs, len(cell_paths)))
                      + ("\n**Figures** (PNG + the CSV behind each, copied from `OUT/figures`):\n\n" + links if links else ""))
        log(f"updated the study {cfg.name} block of {readme}")
    return data


FIGURE_NAMES = ("paired_differences", "fps_vs_map", "map_vs_dim", "domain_gap")


def publish_figures(src: Path, dest: Path) -> list[Path]:
    """Copy the study's figures (PNG + CSV) to ``dest`` (beside a README, to be committed); returns the copies."""
    from reidmot.data.atomic import atomic_write_bytes

    copies = []
    for name in FIGURE_NAMES:
        for ext in (".png", ".csv"):
            f = src / f"{name}{ext}"
            if f.is_file():
                target = dest / f.name
                if not target.is_file() or target.read_bytes() != f.read_bytes():
                    target.parent.mkdir(parents=True, exist_ok=True)
                    atomic_write_bytes(target, f.read_bytes())
                copies.append(target)
    return copies


def study_header(cfg: StudyConfig, out: Path, runs: list[dict], n_cells: int) -> str:
    """What was run, with which models (thresholds, held-out mAP) and how long it took: the README block's head.

    The time is the sum over the runs that computed something (a rerun from the cache leaves the text as it was).
    """
    worked = [r for r in runs if r["tasks_run"]]  # a rerun from the cache adds nothing: the text stays as it was
    lines = [f"{len(cfg.scenarios)} scenarios ({', '.join(cfg.scenarios)}) × {len(cfg.seeds)} held-out seeds "
             f"({cfg.frames} frames each) × {len(study_rows(cfg))} rows = {n_cells} cells; preset `{cfg.preset}`"
             + (f" with {', '.join(f'{k}: {v}' for k, v in cfg.tracker.items())}" if cfg.tracker else "") + "."]
    for m in cfg.models:
        done = read_json(out / "models" / m.label / "done.json") or {}
        desc = f"`{m.label}`: {m.model}" + (f" (d = {m.dim})" if m.dim else "")
        if m.train:
            t = m.train
            tm = read_json(Path(done.get("weights", "")).parent / "test_metrics.json") if done.get("weights") else None
            desc += (f", trained by the study ({t.get('recipe', 'paper')} recipe, {t.get('epochs', 6)} epochs, input "
                     f"{'×'.join(map(str, t.get('input_size', (128, 64))))}) on seeds {t['seeds']} of "
                     f"{', '.join(t.get('scenarios', ['long_occlusion']))}")
            if tm:
                desc += f"; mAP {100 * tm['mAP']:.1f} on {tm.get('num_queries', '?')} queries of held-out training identities"
        ev = read_json(out / "models" / m.label / "test_reid.json")
        if ev:
            desc += (f"; on the {ev['identities']} test identities (never trained or calibrated on): mAP "
                     f"{100 * ev['mAP']:.1f}, rank-1 {100 * ev['rank1']:.1f} ({ev['num_queries']} queries)")
        if done.get("threshold") is not None:
            desc += f"; similarity threshold {done['threshold']:.3f} (calibrated: 1 % false matches on other seeds)"
        lines.append("- " + desc)
    if worked:
        lines.append(f"\nComputed in {sum(r['wall_s'] for r in worked) / 60:.0f} min of wall time over "
                     f"{len(worked)} run(s) ({sum(r['tasks_run'] for r in worked)} tasks; "
                     + "; ".join(f"{r['started_utc']}: {r['wall_s'] / 60:.0f} min, {r['tasks_run']} tasks, backend "
                                 f"{r['backend']}, {r['workers']} workers" for r in worked)
                     + f"; {worked[-1]['machine']}).")
    return "\n".join(lines) + "\n\n"
