"""The ``figures:`` section of a study config (the paper's ReID figures): its validation, defaults and inputs.

What each part means is described in :mod:`reidmot.study.paper_figures`; the tasks that produce the figures'
numbers are built by :func:`reidmot.study.plan.build_figure_tasks`.
"""

from __future__ import annotations

import warnings
from pathlib import Path

#: Torchreid MODEL_ZOO.md, "Same-domain ReID", osnet_x0_25 (Rank-1 (mAP)): market1501 91.2 (75.0), msmt17 61.4
#: (29.5) — https://github.com/KaiyangZhou/deep-person-reid/blob/master/docs/MODEL_ZOO.md. Published, not measured
#: here (only 2 Market-1501 crops exist offline). The MSMT17 file has 1041 classes = the MSMT17 training
#: identities, i.e. the same-domain model (not the combineall one).
TORCHREID_REFERENCE_MAP = {"market": 0.750, "msmt17": 0.295}
REFERENCE_SOURCE = "Torchreid MODEL_ZOO.md, same-domain ReID, osnet_x0_25"
DOMAIN_MODEL = "osnet_x0_25"
DEFAULT_WEIGHTS = {"market": "reid/weights/osnet_x0_25_market1501.pt", "msmt17": "reid/weights/osnet_x0_25_msmt17.pth"}
KITTI_EVAL_SEQS = ("0001", "0016")  # the sequences with camera images in ../shared/data
SCRATCH_NOTE = "trained from scratch: no ImageNet weights offline"
#: 3–6× the CPU time of a ResNet-18 epoch (docs/study.md): started first, so that no worker idles at the end
SLOW_TO_TRAIN = ("vit_b_16", "swin_t", "vit_b_32", "resnet50")

_KEYS = {"train", "test", "recipe", "epochs", "input_size", "zoo", "dims", "domain", "fps", "batch_size",
         "warmup_epochs", "kitti_seqs"}
_SET_KEYS = {"scenarios", "seeds", "frames"}

#: the ``--quick`` study's figures: 2 models × 2 d, 1 epoch, 30 frames, one scenario × one seed each.
QUICK_FIGURES: dict = {
    "train": {"scenarios": ["crowd"], "seeds": [200], "frames": 30},  # crowd: enough identities for P×K batches
    "test": {"scenarios": ["crossing"], "seeds": [100], "frames": 30},  # a --quick test sequence: simulated anyway
    "recipe": "paper",
    "epochs": 1,
    "input_size": [32, 16],
    "zoo": ["resnet18", "mobilenet_v3_small"],
    "dims": {"models": ["resnet18", "mobilenet_v3_small"], "values": [128, 256]},
    "domain": {"weights": {"market": None}, "finetune_epochs": 1, "input_size": [64, 32]},
    "fps": {"backends": ["torch", "onnxruntime"], "threads": 1, "batch": 1, "iters": 5},
}


def load_figures_config(doc: dict | None, where: str) -> dict | None:
    """Validate a ``figures:`` section (``None``: no figures); returns it normalised with every default filled.

    Errors are one line naming ``where`` and the field. Missing domain weights are not an error: that part is
    skipped with one warning naming the file (:func:`domain_weights`, when the tasks are built).
    """
    from reidmot.reid.models import EMBEDDING_DIMS, MODEL_NAMES
    from reidmot.reid.training import PRESETS
    from reidmot.sim import SCENARIOS

    if doc is None:
        return None

    def bad(field, msg):
        return ValueError(f"{where}: field figures.{field}: {msg}")

    if not isinstance(doc, dict):
        raise ValueError(f"{where}: field figures: must be a mapping ({', '.join(sorted(_KEYS))})")
    unknown = sorted(set(doc) - _KEYS)
    if unknown:
        raise bad(unknown[0], f"unknown field (known: {', '.join(sorted(_KEYS))})")

    def int_field(name, value, lo=1):
        if not isinstance(value, int) or isinstance(value, bool) or value < lo:
            raise bad(name, f"must be an integer ≥ {lo}, got {value!r}")
        return value

    def crop_set(name):
        s = doc.get(name)
        if not isinstance(s, dict):
            raise bad(name, "must be a mapping with scenarios, seeds, frames")
        extra = sorted(set(s) - _SET_KEYS)
        if extra:
            raise bad(f"{name}.{extra[0]}", f"unknown field (known: {', '.join(sorted(_SET_KEYS))})")
        sc = s.get("scenarios")
        if not isinstance(sc, list) or not sc:
            raise bad(f"{name}.scenarios", "must be a non-empty list")
        bad_sc = [x for x in sc if x not in SCENARIOS]
        if bad_sc:
            raise bad(f"{name}.scenarios", f"unknown scenario {bad_sc[0]!r} (one of {', '.join(SCENARIOS)})")
        seeds = s.get("seeds")
        if (not isinstance(seeds, list) or not seeds or len(set(seeds)) != len(seeds)
                or not all(isinstance(x, int) and not isinstance(x, bool) for x in seeds)):
            raise bad(f"{name}.seeds", "must be a non-empty list of distinct integers")
        frames = int_field(f"{name}.frames", s.get("frames"), 2)
        return {"scenarios": list(sc), "seeds": list(seeds), "frames": frames}

    train, test = crop_set("train"), crop_set("test")
    shared = sorted(set(train["seeds"]) & set(test["seeds"]))
    if shared:
        raise bad("train.seeds", f"seed(s) {shared} are also test seeds: train on other seeds")
    recipe = doc.get("recipe", "paper")
    if recipe not in PRESETS:
        raise bad("recipe", f"unknown recipe {recipe!r} (one of {', '.join(PRESETS)})")

    def size(name, value):
        if (not isinstance(value, list | tuple) or len(value) != 2
                or not all(isinstance(v, int) and not isinstance(v, bool) and v >= 16 for v in value)):
            raise bad(name, f"must be [height, width], integers ≥ 16, got {value!r}")
        return [int(v) for v in value]

    input_size = size("input_size", doc.get("input_size", [64, 32]))
    zoo = doc.get("zoo", [])
    if not isinstance(zoo, list) or not all(isinstance(m, str) for m in zoo):
        raise bad("zoo", "must be a list of model names")
    for m in zoo:
        if m not in MODEL_NAMES:
            raise bad("zoo", f"unknown model {m!r} (one of {', '.join(MODEL_NAMES)})")
    dims = doc.get("dims") or {"models": [], "values": []}
    if not isinstance(dims, dict) or sorted(set(dims) - {"models", "values"}):
        raise bad("dims", "must be a mapping with models and values")
    dmodels, dvalues = dims.get("models", []), dims.get("values", [])
    if not isinstance(dmodels, list) or any(m not in MODEL_NAMES for m in dmodels):
        raise bad("dims.models", f"must be a list of model names (one of {', '.join(MODEL_NAMES)})")
    if not isinstance(dvalues, list) or any(v not in EMBEDDING_DIMS for v in dvalues) or len(set(dvalues)) != len(dvalues):
        raise bad("dims.values", f"must be distinct values among {', '.join(map(str, EMBEDDING_DIMS))}")
    if dmodels and not dvalues:
        raise bad("dims.values", "must be non-empty when dims.models is given")
    if not zoo and not dmodels:
        raise bad("zoo", "zoo and dims.models are both empty: nothing to train")
    domain = doc.get("domain", {})
    if domain is not None:
        if not isinstance(domain, dict) or sorted(set(domain) - {"weights", "finetune_epochs", "input_size"}):
            raise bad("domain", "must be a mapping with weights, finetune_epochs, input_size (or null: no domain part)")
        weights = domain.get("weights", {"market": None, "msmt17": None})
        if not isinstance(weights, dict) or sorted(set(weights) - set(DEFAULT_WEIGHTS)):
            raise bad("domain.weights", f"must map sources ({', '.join(DEFAULT_WEIGHTS)}) to weight files")
        domain = {"weights": {k: (None if v is None else str(v)) for k, v in weights.items()},
                  "finetune_epochs": int_field("domain.finetune_epochs", domain.get("finetune_epochs", 3)),
                  "input_size": size("domain.input_size", domain.get("input_size", [128, 64]))}
    fps = doc.get("fps", {})
    if not isinstance(fps, dict) or sorted(set(fps) - {"backends", "threads", "batch", "iters"}):
        raise bad("fps", "must be a mapping with backends, threads, batch, iters")
    backends = fps.get("backends", ["torch", "onnxruntime"])
    if not isinstance(backends, list) or not backends or any(b not in ("torch", "onnxruntime") for b in backends):
        raise bad("fps.backends", f"must be a non-empty list of torch, onnxruntime, got {backends!r}")
    fps = {"backends": list(dict.fromkeys(backends)), "threads": int_field("fps.threads", fps.get("threads", 1)),
           "batch": int_field("fps.batch", fps.get("batch", 1)), "iters": int_field("fps.iters", fps.get("iters", 20))}
    kitti_seqs = doc.get("kitti_seqs", list(KITTI_EVAL_SEQS))
    if not isinstance(kitti_seqs, list) or not all(isinstance(s, str) for s in kitti_seqs):
        raise bad("kitti_seqs", "must be a list of KITTI sequence names such as '0016'")
    return {"train": train, "test": test, "recipe": recipe, "epochs": int_field("epochs", doc.get("epochs", 3)),
            "input_size": input_size, "zoo": list(zoo), "dims": {"models": list(dmodels), "values": list(dvalues)},
            "domain": domain, "fps": fps, "batch_size": int_field("batch_size", doc.get("batch_size", 32), 2),
            "warmup_epochs": int_field("warmup_epochs", doc.get("warmup_epochs", 1), 0),
            "kitti_seqs": list(kitti_seqs)}


def figure_points(cfg: dict) -> list[tuple[str, int]]:
    """Every (model, d) trained: the zoo at d = 128, then the d sweep (no duplicates, in that order)."""
    pts = [(m, 128) for m in cfg["zoo"]] + [(m, d) for m in cfg["dims"]["models"] for d in cfg["dims"]["values"]]
    return list(dict.fromkeys(pts))


def sim_roots(crop_set: dict, sim_cache: Path) -> list[tuple[str, int, int, Path]]:
    """``(scenario, seed, frames, folder)`` of every simulated sequence of a ``train``/``test`` crop set."""
    f = crop_set["frames"]
    return [(sc, seed, f, sim_cache / f"{sc}-s{seed}-f{f}") for sc in crop_set["scenarios"] for seed in crop_set["seeds"]]


def domain_weights(cfg: dict, warn=None) -> dict[str, str]:
    """``{source: weights file}`` for the sources whose file exists; one warning per missing file."""
    from reidmot.data.shared import shared_data_dir

    if cfg["domain"] is None:
        return {}
    warn = warn or (lambda msg: warnings.warn(msg, stacklevel=3))
    shared = shared_data_dir()
    found = {}
    for src, path in cfg["domain"]["weights"].items():
        if path is None:
            path = str(shared / DEFAULT_WEIGHTS[src]) if shared else f"$REIDMOT_SHARED_DATA/{DEFAULT_WEIGHTS[src]}"
        if Path(path).is_file():
            found[src] = path
        else:
            warn(f"figures: domain part for {src} skipped: no weights file {path}")
    return found


def kitti_root() -> str | None:
    """The real KITTI tracking root of ``$REIDMOT_SHARED_DATA`` when its camera images are there, else ``None``."""
    from reidmot.data.shared import shared_data_dir

    d = shared_data_dir()
    root = d / "kitti" / "tracking" if d else None
    return str(root) if root and (root / "training" / "image_02").is_dir() else None

