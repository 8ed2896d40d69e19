"""Paired comparisons of tracker configurations over sequences (the project's rule for any claim
that one setting beats another: the mean per-sequence difference with its 95 % interval)."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from reidmot.online.appearance import AppearanceSettings, appearance_hook_factory, resolve_emb_threshold
from reidmot.online.run import RunSettings, evaluate_run, track_run
from reidmot.study.statistics import paired_difference
from reidmot.tracking.config import TrackerConfig
from reidmot.tracking.multiclass import uses_appearance

PER_SEQUENCE_KEYS = ("HOTA", "AssA", "IDSW", "IDF1", "MOTA")


def per_sequence_metrics(datasets: dict[str, RunSettings], configs: dict[str, TrackerConfig], out_dir,
                         appearance: AppearanceSettings | None, log=print) -> dict[str, dict[str, dict]]:
    """Run every configuration on every dataset; ``{config: {dataset/seq: metrics}}``. ``emb_threshold: auto`` is
    resolved from ``appearance``'s calibration for every configuration before the first run (or refused)."""
    out = Path(out_dir)
    hooks = {name: appearance_hook_factory(appearance, s) for name, s in datasets.items()} if appearance else {}
    # a class override may turn appearance on (or off) where the base fields say otherwise: ask every class
    configs = {label: resolve_emb_threshold(cfg, appearance)
               if any(uses_appearance(cfg, s.classes) for s in datasets.values()) else cfg
               for label, cfg in configs.items()}
    result: dict[str, dict[str, dict]] = {}
    for label, cfg in configs.items():
        per_seq = result.setdefault(label, {})
        for name, settings in datasets.items():
            run_dir = out / name / label
            hook = hooks.get(name) if uses_appearance(cfg, settings.classes) else None
            track_run(settings, cfg, run_dir, frame_hook_factory=hook, progress=False, log=lambda s: None)
            metrics = evaluate_run(run_dir, settings.kitti_root, settings.split)["pedestrian"]
            for seq, m in metrics.items():
                if seq != "COMBINED":
                    per_seq[f"{name}/{seq}"] = {k: float(m[k]) for k in PER_SEQUENCE_KEYS}
        log(f"  {label:40s} " + "  ".join(
            f"{k} {np.mean([m[k] for m in per_seq.values()]):7.2f}" for k in ("HOTA", "AssA", "IDSW")))
    return result


def compare(results: dict[str, dict[str, dict]], baseline: str, other: str, keys=("HOTA", "AssA", "IDSW")) -> dict:
    """Paired differences ``other − baseline`` over the sequences both were run on."""
    seqs = sorted(set(results[baseline]) & set(results[other]))
    return {k: paired_difference([results[baseline][s][k] for s in seqs], [results[other][s][k] for s in seqs])
            for k in keys}
