"""HOTA / CLEAR / Identity metrics on KITTI through TrackEval's ``Kitti2DBox`` evaluator.

TrackEval reads ``GT_FOLDER/label_02/<seq>.txt`` and ``GT_FOLDER/evaluate_tracking.seqmap.<split>``;
its own ``val`` seqmap is not AB3DMOT's split, so a private folder with symlinks and a seqmap for
exactly the requested sequences is assembled for every evaluation and every folder is passed
explicitly (no plots, nothing written next to the data).
"""

from __future__ import annotations

import contextlib
import io
import os
import tempfile
from pathlib import Path

import numpy as np

METRIC_KEYS = ("HOTA", "DetA", "AssA", "LocA", "MOTA", "MOTP", "IDSW", "Frag", "IDF1", "MT", "ML")
PERCENT_KEYS = ("HOTA", "DetA", "AssA", "LocA", "MOTA", "MOTP", "IDF1")


def _link(src: Path, dst: Path) -> None:
    dst.parent.mkdir(parents=True, exist_ok=True)
    try:
        os.symlink(src.resolve(), dst)
    except OSError:
        import shutil

        shutil.copyfile(src, dst)


# --- classes beyond car and pedestrian (issue 15, perclass) ---
#: the classes TrackEval's Kitti2DBox (and the official KITTI tracking devkit) evaluates
OFFICIAL_CLASSES = ("car", "pedestrian")
#: classes evaluated by reidmot's extension of Kitti2DBox: {class: (ground-truth class, distractor classes)}.
#: Same rules as the official classes (2D box IoU ≥ 0.5, DontCare regions, unmatched boxes ≤ 25 px high
#: ignored, ground truth with occlusion > 2 or truncation > 0 ignored); the only choice is the distractor:
#: the devkit lets a tracker match Van (for car) or Person sitting (for pedestrian) without penalty, and
#: KITTI has no such class for cyclists, so none is used.
EXTENDED_CLASSES: dict[str, tuple[str, tuple[str, ...]]] = {"cyclist": ("cyclist", ())}
#: the official classes' own rules, for cross-checking the extension's route (see ``route_extended``)
_OFFICIAL_RULES: dict[str, tuple[str, tuple[str, ...]]] = {"car": ("car", ("van",)), "pedestrian": ("pedestrian", ("person",))}


def evaluator_name(cls: str, route_extended: bool = False) -> str:
    """Which evaluator produces the numbers of class ``cls`` (printed and stored with the metrics)."""
    import trackeval

    version = getattr(trackeval, "__version__", "")
    tag = f"TrackEval {version}".strip()
    if cls in OFFICIAL_CLASSES and not route_extended:
        return f"{tag} Kitti2DBox (official class)"
    gt, distractors = EXTENDED_CLASSES.get(cls) or _OFFICIAL_RULES[cls]
    return (f"{tag} Kitti2DBox extended by reidmot (class {cls}: ground truth {gt}, distractors "
            f"{', '.join(distractors) or 'none'}; same matching and ignore rules)")


def _extended_dataset(trackeval, rules: dict[str, tuple[str, tuple[str, ...]]]):
    """Kitti2DBox that also evaluates the classes in ``rules`` with the pedestrian code path re-targeted:
    for such a class, ``pedestrian`` is mapped onto its ground-truth class id and ``person`` (the distractor)
    onto its distractor's id (or an id no row has) while TrackEval's own preprocessing runs."""
    base = trackeval.datasets.Kitti2DBox

    class Kitti2DBoxExtended(base):
        def __init__(self, config):
            cfg = dict(config)
            requested = [c.lower() for c in cfg["CLASSES_TO_EVAL"]]
            cfg["CLASSES_TO_EVAL"] = [c for c in requested if c in base_classes] or ["car"]
            super().__init__(cfg)
            self.valid_classes = [*base_classes, *rules]
            self.class_list = requested

        def get_raw_seq_data(self, tracker, seq):
            # load the distractor classes of the re-routed classes too (the base adds van / person only
            # when car / pedestrian are evaluated)
            extra = [d for c in self.class_list if c in rules for d in rules[c][1]]
            saved = self.class_list
            self.class_list = [*saved, *(d for d in extra if d not in saved)]
            try:
                return super().get_raw_seq_data(tracker, seq)
            finally:
                self.class_list = saved

        def get_preprocessed_seq_data(self, raw_data, cls):
            if cls not in rules:
                return super().get_preprocessed_seq_data(raw_data, cls)
            gt, distractors = rules[cls]
            if len(distractors) > 1:
                raise ValueError(f"class {cls}: at most one distractor class is supported")
            ids = self.class_name_to_class_id
            self.class_name_to_class_id = dict(
                ids, pedestrian=ids[gt], person=ids[distractors[0]] if distractors else -1)
            try:
                return super().get_preprocessed_seq_data(raw_data, "pedestrian")
            finally:
                self.class_name_to_class_id = ids

    base_classes = [c for c in OFFICIAL_CLASSES]
    return Kitti2DBoxExtended


def evaluate_kitti(
    results_dir,
    label_dir,
    sequences: dict[str, int],
    classes=("pedestrian",),
    route_extended: bool = False,
) -> dict:
    """Evaluate result files against KITTI ground truth.

    Args:
        results_dir: folder with ``<seq>.txt`` result files (KITTI tracking format); a missing
            sequence file counts as "no tracks".
        label_dir: folder with the ground-truth ``<seq>.txt`` label files (``label_02``).
        sequences: ``{seq: number_of_frames}``.
        classes: ``pedestrian``, ``car`` (TrackEval's ``Kitti2DBox``) and/or ``cyclist`` (its extension,
            see :data:`EXTENDED_CLASSES`).
        route_extended: evaluate car / pedestrian through the extension's route too (with their official
            distractors): for cross-checking that route against the official one; the numbers must agree.

    Returns:
        ``{class: {seq or "COMBINED": {metric: value}}}`` with HOTA, DetA, AssA, LocA, MOTA, MOTP,
        IDF1 in percent and IDSW, Frag, MT, ML as counts.
    """
    import trackeval  # imported lazily: slow to import

    results_dir, label_dir = Path(results_dir), Path(label_dir)
    if not label_dir.is_dir():
        raise FileNotFoundError(f"ground-truth label folder not found: {label_dir}")
    for seq in sequences:
        if not (label_dir / f"{seq}.txt").is_file():
            raise FileNotFoundError(f"no ground truth for sequence {seq}: {label_dir / (seq + '.txt')}")
    with tempfile.TemporaryDirectory(prefix="reidmot-eval-") as tmp:
        tmp = Path(tmp)
        gt = tmp / "gt"
        (gt / "label_02").mkdir(parents=True)
        with open(gt / "evaluate_tracking.seqmap.reidmot", "w") as fh:
            for seq, n in sequences.items():
                fh.write(f"{seq} empty 000000 {int(n):06d}\n")
                _link(label_dir / f"{seq}.txt", gt / "label_02" / f"{seq}.txt")
        trk = tmp / "trackers" / "run" / "data"
        trk.mkdir(parents=True)
        for seq in sequences:
            src = results_dir / f"{seq}.txt"
            if src.is_file():
                _link(src, trk / f"{seq}.txt")
            else:
                (trk / f"{seq}.txt").write_text("")
        eval_config = {
            "USE_PARALLEL": False, "PRINT_RESULTS": False, "PRINT_ONLY_COMBINED": True, "PRINT_CONFIG": False,
            "TIME_PROGRESS": False, "DISPLAY_LESS_PROGRESS": True, "OUTPUT_SUMMARY": False,
            "OUTPUT_EMPTY_CLASSES": False, "OUTPUT_DETAILED": False, "PLOT_CURVES": False,
            "BREAK_ON_ERROR": True, "RETURN_ON_ERROR": False, "LOG_ON_ERROR": str(tmp / "error.log"),
        }
        dataset_config = {
            "GT_FOLDER": str(gt), "TRACKERS_FOLDER": str(tmp / "trackers"), "OUTPUT_FOLDER": str(tmp / "out"),
            "TRACKERS_TO_EVAL": ["run"], "CLASSES_TO_EVAL": list(classes), "SPLIT_TO_EVAL": "reidmot",
            "INPUT_AS_ZIP": False, "PRINT_CONFIG": False, "TRACKER_SUB_FOLDER": "data", "OUTPUT_SUB_FOLDER": "",
        }
        evaluator = trackeval.Evaluator(eval_config)
        unknown = [c for c in classes if c not in OFFICIAL_CLASSES and c not in EXTENDED_CLASSES]
        if unknown:
            raise ValueError(f"cannot evaluate class(es) {', '.join(unknown)}: choose from "
                             f"{', '.join((*OFFICIAL_CLASSES, *EXTENDED_CLASSES))}")
        rules = {c: EXTENDED_CLASSES[c] for c in classes if c in EXTENDED_CLASSES}
        if route_extended:
            rules.update({c: _OFFICIAL_RULES[c] for c in classes if c in _OFFICIAL_RULES})
        if rules:
            dataset = _extended_dataset(trackeval, rules)(dataset_config)
        else:
            dataset = trackeval.datasets.Kitti2DBox(dataset_config)
        metrics = [trackeval.metrics.HOTA({"PRINT_CONFIG": False}),
                   trackeval.metrics.CLEAR({"PRINT_CONFIG": False, "THRESHOLD": 0.5}),
                   trackeval.metrics.Identity({"PRINT_CONFIG": False, "THRESHOLD": 0.5})]
        with contextlib.redirect_stdout(io.StringIO()):
            raw, _ = evaluator.evaluate([dataset], metrics)
    res = raw[dataset.get_name()]["run"]
    out: dict = {}
    for cls in classes:
        out[cls] = {}
        for seq, per_cls in res.items():
            m = per_cls[cls]
            key = "COMBINED" if seq == "COMBINED_SEQ" else seq
            out[cls][key] = _summarise(m)
    return out


def _summarise(m: dict) -> dict:
    h, c, i = m["HOTA"], m["CLEAR"], m["Identity"]
    return {
        "HOTA": 100 * float(np.mean(h["HOTA"])),
        "DetA": 100 * float(np.mean(h["DetA"])),
        "AssA": 100 * float(np.mean(h["AssA"])),
        "LocA": 100 * float(np.mean(h["LocA"])),
        "MOTA": 100 * float(c["MOTA"]),
        "MOTP": 100 * float(c["MOTP"]),
        "IDSW": int(c["IDSW"]),
        "Frag": int(c["Frag"]),
        "IDF1": 100 * float(i["IDF1"]),
        "MT": int(c["MT"]),
        "ML": int(c["ML"]),
    }


def format_table(metrics_by_seq: dict, keys=METRIC_KEYS, title: str | None = None) -> str:
    """A terminal table: one row per sequence, ``COMBINED`` last."""
    seqs = [s for s in metrics_by_seq if s != "COMBINED"] + (["COMBINED"] if "COMBINED" in metrics_by_seq else [])
    header = ["sequence", *keys]
    rows = []
    for s in seqs:
        m = metrics_by_seq[s]
        rows.append([s] + [f"{m[k]:.2f}" if k in PERCENT_KEYS else f"{m[k]}" for k in keys])
    widths = [max(len(str(r[j])) for r in [header, *rows]) for j in range(len(header))]
    lines = []
    if title:
        lines.append(title)
    lines.append("  ".join(h.rjust(w) if j else h.ljust(w) for j, (h, w) in enumerate(zip(header, widths, strict=True))))
    lines.append("  ".join("-" * w for w in widths))
    for r in rows:
        if r[0] == "COMBINED":
            lines.append("  ".join("-" * w for w in widths))
        lines.append("  ".join(str(v).rjust(w) if j else str(v).ljust(w) for j, (v, w) in enumerate(zip(r, widths, strict=True))))
    return "\n".join(lines)


def metrics_to_csv(metrics_by_seq: dict, keys=METRIC_KEYS) -> str:
    lines = ["sequence," + ",".join(keys)]
    for s, m in metrics_by_seq.items():
        lines.append(s + "," + ",".join(f"{m[k]:.4f}" if k in PERCENT_KEYS else str(m[k]) for k in keys))
    return "\n".join(lines) + "\n"
