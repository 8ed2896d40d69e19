"""``reidmot tune``: choose a score threshold on a split with ground truth, never on the evaluated split.

The output thresholds (``output_min_score``, ``birth_min_score``, ``post_min_mean_score``) are logits and depend on
the detector: a detector whose scores mean something else needs its own value. :func:`tune_thresholds` tracks the
tuning split (KITTI *train* by default) once per candidate, scores each with TrackEval, and writes the best as a
preset YAML that records the sequences it was tuned on; ``reidmot run --config`` refuses to evaluate that preset on
any of them.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import yaml

from reidmot.data.atomic import atomic_write_text
from reidmot.data.kitti import KittiTracking
from reidmot.data.results import write_tracking_results
from reidmot.online.run import RunSettings, check_inputs, sequence_lengths, track_sequence
from reidmot.tracking.config import TrackerConfig
from reidmot.tracking.multiclass import uses_ego_motion

TUNABLE = ("output_min_score", "birth_min_score", "post_min_mean_score")
_QUANTILES = (0.2, 0.4, 0.6, 0.7, 0.8, 0.85, 0.9, 0.925, 0.95, 0.975)  # finer where the output threshold lies


def tuned_sequences(path) -> list[str]:
    """The sequences a preset written by ``reidmot tune`` was tuned on (``[]`` for any other YAML)."""
    try:
        data = yaml.safe_load(Path(path).read_text()) or {}
    except (OSError, yaml.YAMLError):
        return []
    tuned = data.get("tuned") if isinstance(data, dict) else None
    return [str(s) for s in tuned.get("sequences", [])] if isinstance(tuned, dict) else []


def candidate_values(detections: dict) -> list[float | None]:
    """``None`` (no filter) and quantiles (:data:`_QUANTILES`) of all detection scores (logits): a scale-free grid."""
    scores = np.concatenate([d.scores for sd in detections.values() for d in sd.frames.values() if len(d)] or [[]])
    if scores.size == 0:
        return [None]
    qs = sorted({round(float(v), 2) for v in np.quantile(scores, _QUANTILES)})
    return [None, *qs]


def tune_thresholds(settings: RunSettings, config: TrackerConfig, out_dir, field: str = "output_min_score",
                    metric: str = "HOTA", values=None, evaluated_split: str | None = "val",
                    progress: bool = False) -> dict:
    """Track ``settings.split`` with every candidate value of ``field`` and keep the best ``metric``.

    Returns ``{"best", "best_metric", "scores": {value: metric}, "table", "preset_path"}`` and writes
    ``<out>/preset.yaml`` (``tracker:`` the tuned config; ``tuned:`` field, value, split, sequences, scores).
    """
    from reidmot.eval.kitti import METRIC_KEYS, evaluate_kitti

    if field not in TUNABLE:
        raise ValueError(f"cannot tune {field!r}: expected one of {', '.join(TUNABLE)}")
    if metric not in METRIC_KEYS:
        raise ValueError(f"--metric {metric!r}: expected one of {', '.join(METRIC_KEYS)}")
    shadowed = [c for c in (settings.classes or ()) if field in config.per_class.get(c, {})]
    if shadowed:  # the candidates replace the base field: a class's own value would win, every score the same
        raise ValueError(f"cannot tune {field}: class(es) {', '.join(shadowed)} set their own value in per_class "
                         f"of TrackerConfig {config.name!r}, which would override every candidate")
    out = Path(out_dir)
    kitti = KittiTracking(settings.kitti_root)
    lengths = sequence_lengths(kitti, settings.split)
    if evaluated_split:
        overlap = sorted(set(lengths) & set(kitti.split(evaluated_split)))
        if overlap:
            raise ValueError(f"tuning split {settings.split!r} shares sequence(s) {', '.join(overlap)} with the evaluated "
                             f"split {evaluated_split!r}: tune on other sequences (e.g. --split train)")
    missing_gt = [s for s in lengths if not kitti.sequence(s).has_labels()]
    if missing_gt:
        raise FileNotFoundError(f"tuning needs ground truth: no label_02 file for sequence(s) {', '.join(missing_gt)}")
    checked = check_inputs(settings, config, kitti, lengths)
    cands = list(values) if values is not None else candidate_values(checked.detections)
    scores: dict = {}
    rows_md = [f"| {field} | {' | '.join(('HOTA', 'AssA', 'IDSW', 'IDF1'))} |", "|---|---|---|---|---|"]
    classes = tuple(settings.classes) if settings.classes else None  # as track_run: each class its own settings
    for i, value in enumerate(cands):
        cfg = config.replace(**{field: value})
        run_dir = out / "runs" / f"{i:02d}"
        for name, n in lengths.items():
            seq = kitti.sequence(name)
            poses = checked.poses.get(name) if uses_ego_motion(cfg, classes) else None
            res = track_sequence(seq, checked.detections[name], cfg, n, poses=poses, progress=progress,
                                 classes=classes)
            write_tracking_results(run_dir / "data" / f"{name}.txt", res.rows)
        m = evaluate_kitti(run_dir / "data", kitti.split_root / "label_02", lengths)["pedestrian"]["COMBINED"]
        scores[value] = m[metric]
        rows_md.append(f"| {value} | {m['HOTA']:.2f} | {m['AssA']:.2f} | {m['IDSW']} | {m['IDF1']:.2f} |")
    lower_is_better = metric in ("IDSW", "Frag", "ML")
    best = (min if lower_is_better else max)(scores, key=lambda v: scores[v])
    tuned = config.replace(**{field: best}, name=f"{config.name}_tuned")
    doc = {
        "tracker": tuned.to_dict(),
        "tuned": {"field": field, "value": best, "metric": metric, "best_metric": float(scores[best]),
                  "split": str(settings.split), "sequences": sorted(lengths), "score_scale": checked.score_scale,
                  "detections": str(settings.detections), "base": config.name,
                  "scores": {str(k): float(v) for k, v in scores.items()}},
    }
    preset_path = atomic_write_text(out / "preset.yaml", yaml.safe_dump(doc, sort_keys=False))
    return {"best": best, "best_metric": float(scores[best]), "scores": scores, "table": "\n".join(rows_md),
            "preset_path": str(preset_path)}
