"""A multi-seed study's configuration: the built-in ``quick``/``full`` defaults, the YAML loader with its checks
(every error one line naming the file and the field) and the rows every scenario × seed is run with.

:func:`load_study_config` → :class:`StudyConfig` (its models :class:`StudyModel`); :func:`study_rows` →
:class:`StudyRow` (a tracker configuration, and a model for an appearance row). Nothing here runs anything.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass, field
from pathlib import Path

from reidmot.online.appearance import AppearanceSettings
from reidmot.study.grid import strategy_memory_grid
from reidmot.tracking.config import TrackerConfig, get_preset

#: the keys the quick and full defaults share: statistics, no replication/validation block, no tuned family
_SHARED_DEFAULTS: dict = {
    "bootstrap": {"resamples": 10000, "seed": 0},
    "statistics": {"interval": "t", "alpha": 0.05},
    "replication_seeds": [],
    "validation_seeds": [],
    "tuning": None,
    "reid_eval": True,
}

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
    **_SHARED_DEFAULTS,
    "figures": "quick",  # QUICK_FIGURES of reidmot.study.figure_config: the paper's three figures, tiny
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
    **_SHARED_DEFAULTS,
    "figures": None,  # the paper's figures (reidmot.study.figure_config); docs/study_full.yaml has them
}

_MODEL_KEYS = {"label", "model", "weights", "dim", "train", "calibrate"}
_TRAIN_KEYS = {"scenarios", "seeds", "frames", "epochs", "recipe", "model", "dim", "input_size", "warmup_epochs",
               "batch_size", "false_match_rate", *("plateau_patience", "milestones")}
TRAIN_OVERRIDES = ("plateau_patience", "milestones")  # TrainConfig fields passed through (a short schedule)
_CALIBRATE_KEYS = {"scenarios", "seeds", "frames", "false_match_rate"}
_TUNING_KEYS = {"trials", "seed", "designs", "emb_range"}
_STATISTICS_KEYS = {"interval", "alpha"}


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
    figures: dict | None = None  # the paper's figures (validated by reidmot.study.figure_config.load_figures_config)
    #: interval method (reidmot.study.statistics.INTERVAL_METHODS) and the family-wise error rate of Holm's correction
    statistics: dict = field(default_factory=lambda: {"interval": "t", "alpha": 0.05})
    #: a second, disjoint block of test seeds: a verdict is "replicated" only when both blocks agree
    replication_seeds: tuple[int, ...] = ()
    #: the seeds tuning (and calibration) may look at: never a test or replication seed
    validation_seeds: tuple[int, ...] = ()
    #: the tuned family (reidmot.study.tuning): {trials, seed, designs, emb_range}; None: only the preset family
    tuning: dict | None = None
    #: every model's mAP on the test sequences' crops (context for the header; exporting them is slow in a crowd)
    reid_eval: bool = True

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
            if not m["train"].get("seeds"):
                raise bad(f"models[{i}].train.seeds", "must list the seeds to train on (disjoint from every other "
                                                      "seed list)")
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
        from reidmot.study.figure_config import QUICK_FIGURES, load_figures_config

        fig = load_figures_config(QUICK_FIGURES if cfg["figures"] == "quick" else cfg["figures"], where)
    stats = _check_statistics(cfg["statistics"], bad)
    replication = _seed_list(cfg["replication_seeds"], "replication_seeds", bad)
    validation = _seed_list(cfg["validation_seeds"], "validation_seeds", bad)
    tuning = _check_tuning(cfg["tuning"], validation, bad)
    _check_disjoint_seeds(cfg, models, fig, replication, validation, bad)
    return StudyConfig(name=str(cfg["name"]), frames=int(cfg["frames"]), scenarios=tuple(cfg["scenarios"]),
                       seeds=tuple(int(s) for s in cfg["seeds"]), preset=str(cfg["preset"]),
                       tracker=dict(cfg["tracker"]),
                       associations=tuple(cfg["associations"]), memories=tuple(cfg["memories"]),
                       windows=tuple(int(n) for n in cfg["windows"]), models=tuple(models),
                       bootstrap=dict(cfg["bootstrap"]), figures=fig, statistics=stats,
                       replication_seeds=replication, validation_seeds=validation, tuning=tuning,
                       reid_eval=_check_bool(cfg["reid_eval"], "reid_eval", bad))


@dataclass(frozen=True)
class StudyRow:
    """A row of the study's tables: a tracker configuration and (for appearance rows) a model.

    ``family``: ``paper`` (the rows built on the config's preset, as the paper sets them) or ``tuned`` (built on
    the geometry tuned on the validation seeds, each row's own fields tuned with the same budget); ``baseline``:
    the row of its family every comparison is made with. ``tune``: for a tuned row, what the tuning searches
    (``kind`` geometry or design, ``space``, the ``fixed`` fields); its ``config`` is then the starting point.
    """

    row_id: str
    label: str
    config: TrackerConfig
    model: StudyModel | None
    family: str = "paper"
    baseline: str = "giou"
    tune: dict | None = None


#: the id of the tuned family's geometry row
TUNED_GEOMETRY = "tuned__giou"


def study_rows(cfg: StudyConfig) -> list[StudyRow]:
    """The ``paper`` family (its geometry row once, then every appearance association × memory × model), then the
    ``tuned`` family when the config has ``tuning``: the tuned geometry row, then every design × model."""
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
    if cfg.tuning is not None:
        rows += _tuned_rows(cfg, grid[0].config)
    return rows


def _tuned_rows(cfg: StudyConfig, geometry_start: TrackerConfig) -> list[StudyRow]:
    from reidmot.study.tuning import DESIGN_FIXED, GEOMETRY_SPACE, design_space, parse_design

    t = cfg.tuning
    rows = [StudyRow(TUNED_GEOMETRY, "geometry (tuned)", geometry_start.replace(name="tuned_giou"), None, "tuned",
                     TUNED_GEOMETRY, {"kind": "geometry", "space": GEOMETRY_SPACE, "fixed": {"association": "giou"}})]
    start_threshold = round(sum(t["emb_range"]) / 2, 3)  # the middle of the declared range: no calibration needed
    for m in cfg.models:
        for design in t["designs"]:
            assoc, memory = parse_design(design)
            name = f"tuned_{assoc}_{memory}"
            fixed = {**DESIGN_FIXED[assoc], "memory": memory}
            if "lost_gallery_frames" in fixed:
                fixed["lost_gallery_threshold"] = start_threshold
            start = geometry_start.replace(**fixed, emb_threshold=start_threshold, name=name)
            rows.append(StudyRow(f"tuned__{m.label}__{assoc}_{memory}", f"{assoc} / {memory} [{m.label}] (tuned)",
                                 start, m, "tuned", TUNED_GEOMETRY,
                                 {"kind": "design", "design": design, "fixed": fixed,
                                  "space": design_space(design, t["emb_range"])}))
    return rows


def _check_bool(value, name: str, bad) -> bool:
    if not isinstance(value, bool):
        raise bad(name, f"must be true or false, got {value!r}")
    return value


def _seed_list(value, name: str, bad) -> tuple[int, ...]:
    if not isinstance(value, list | tuple) or len(set(value)) != len(value) or not all(
            isinstance(s, int) and not isinstance(s, bool) for s in value):
        raise bad(name, "must be a list of distinct integers")
    return tuple(int(s) for s in value)


def _check_statistics(doc, bad) -> dict:
    from reidmot.study.statistics import INTERVAL_METHODS

    if not isinstance(doc, dict) or sorted(set(doc) - _STATISTICS_KEYS):
        raise bad("statistics", f"must be a mapping with {', '.join(sorted(_STATISTICS_KEYS))}")
    out = {"interval": doc.get("interval", "t"), "alpha": doc.get("alpha", 0.05)}
    if out["interval"] not in INTERVAL_METHODS:
        raise bad("statistics.interval", f"one of {', '.join(INTERVAL_METHODS)}, got {out['interval']!r}")
    if isinstance(out["alpha"], bool) or not isinstance(out["alpha"], int | float) or not 0 < out["alpha"] < 1:
        raise bad("statistics.alpha", f"must be a number in (0, 1), got {out['alpha']!r}")
    return out


def _check_tuning(doc, validation: tuple[int, ...], bad) -> dict | None:
    """The tuned family's budget (reidmot.study.tuning): trials per row, seed, designs, similarity range."""
    from reidmot.study.tuning import DEFAULT_EMB_RANGE, parse_design

    if doc is None:
        return None
    if not isinstance(doc, dict) or sorted(set(doc) - _TUNING_KEYS):
        raise bad("tuning", f"must be a mapping with {', '.join(sorted(_TUNING_KEYS))} (or null: no tuned family)")
    if not validation:
        raise bad("tuning", "needs validation_seeds: rows are tuned on validation seeds only")
    trials, seed = doc.get("trials", 24), doc.get("seed", 0)
    if isinstance(trials, bool) or not isinstance(trials, int) or trials < 1:
        raise bad("tuning.trials", f"must be an integer ≥ 1, got {trials!r}")
    if isinstance(seed, bool) or not isinstance(seed, int):
        raise bad("tuning.seed", f"must be an integer, got {seed!r}")
    designs = doc.get("designs", ["two_step/cma"])
    if not isinstance(designs, list) or len(set(designs)) != len(designs):
        raise bad("tuning.designs", "must be a list of distinct ASSOCIATION/MEMORY designs")
    for d in designs:
        try:
            parse_design(d)
        except ValueError as err:
            raise bad("tuning.designs", str(err)) from None
    rng = doc.get("emb_range", list(DEFAULT_EMB_RANGE))
    if (not isinstance(rng, list | tuple) or len(rng) != 2 or not all(isinstance(v, int | float) for v in rng)
            or not -1 <= rng[0] < rng[1] <= 1):
        raise bad("tuning.emb_range", f"must be [low, high] cosine similarities, -1 ≤ low < high ≤ 1, got {rng!r}")
    return {"trials": trials, "seed": seed, "designs": list(designs), "emb_range": [float(v) for v in rng]}


def _check_disjoint_seeds(cfg: dict, models, fig, replication, validation, bad) -> None:
    """Tuning/validation, training, test and replication seeds never overlap (calibration counts as tuning: it may
    use validation seeds, never test or replication seeds)."""
    test = set(cfg["seeds"])
    blocks = {"seeds": test, "replication_seeds": set(replication), "validation_seeds": set(validation)}
    names = list(blocks)
    for i, a in enumerate(names):
        for b in names[i + 1:]:
            shared = sorted(blocks[a] & blocks[b])
            if shared:
                raise bad(b, f"seeds {shared} are also in {a}: test (seeds), replication and validation seeds must "
                             "be disjoint")
    held_out = {"test": test, "replication": set(replication)}
    training = {f"models[{i}].train.seeds": set(m.train.get("seeds", ())) for i, m in enumerate(models) if m.train}
    if fig is not None:
        training["figures.train.seeds"] = set(fig["train"]["seeds"])
    for name, seeds in training.items():
        for other, block in {**held_out, "validation": set(validation)}.items():
            shared = sorted(seeds & block)
            if shared:
                raise bad(name, f"seeds {shared} are {other} seeds: train on other seeds")
    for i, m in enumerate(models):
        if m.calibrate:
            for other, block in held_out.items():
                shared = sorted(set(m.calibrate["seeds"]) & block)
                if shared:
                    raise bad(f"models[{i}].calibrate.seeds", f"seeds {shared} are {other} seeds: calibrate on "
                                                              "other seeds")
