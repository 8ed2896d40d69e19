"""Embeddings on demand vs every detection (issue 20): paired differences on the simulator, through the study's tasks.

For every (scenario, seed) sequence the study's own task functions simulate it (``simulate_task``) and track and
score it (``cell_task``: ``track_run`` + TrackEval) once per embedding policy, all rows of one sequence sharing one
embedding cache (the network runs once per sequence, whatever the policy); a replay of the same tracker on the same
cached embeddings counts the crops each policy asks for. The differences ``on-demand − every detection`` per
sequence are summarised with the study's paired bootstrap (95 % interval, Student-t beside it) and verdicts.

Two phases, kept apart:

* ``--phase validate``: validation seeds (default 300–303, disjoint from the study's test seeds 100–109 and its
  training seeds 200–202) × candidate on-demand policies; picks the cheapest policy (fewest crops per frame) whose
  HOTA and IDSW show no detectable loss against every detection (:func:`pick_policy`).
* ``--phase test``: the test seeds (default 100–109) with the chosen policy (``--policy`` JSON, default: the
  validation phase's pick) against every detection.

    .venv/bin/python benchmarks/study_on_demand.py --phase validate --out results/on_demand
    .venv/bin/python benchmarks/study_on_demand.py --phase test --out results/on_demand
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import time
from pathlib import Path

import numpy as np

METRICS = ("HOTA", "AssA", "IDSW", "IDF1")


def _study_functions():
    """The study's public task and statistics functions, wherever the study keeps them (it is being restructured:
    ``reidmot.study.tasks`` / ``statistics`` after the split, ``simulated`` / ``uncertainty`` before)."""
    try:
        from reidmot.study.tasks import cell_task, simulate_task
    except ImportError:  # before the split
        from reidmot.study.simulated import cell_task, simulate_task
    try:
        from reidmot.study.statistics import paired_bootstrap, verdict
    except ImportError:
        from reidmot.study.uncertainty import paired_bootstrap, verdict
    return simulate_task, cell_task, paired_bootstrap, verdict


def simulate(out: Path, scenarios, seeds, frames: int, log=print) -> dict:
    simulate_task, *_ = _study_functions()
    roots = {}
    for sc in scenarios:
        for seed in seeds:
            root = out / "sim" / f"{sc}-s{seed}-f{frames}"
            t0 = time.perf_counter()
            simulate_task({"root": str(root), "scenario": sc, "seed": int(seed), "frames": int(frames)})
            log(f"  sim {sc} seed {seed}: {time.perf_counter() - t0:.0f} s")
            roots[(sc, int(seed))] = root
    return roots


#: the on-demand policies tried on the validation seeds (TrackerConfig fields over embed_policy: on_demand)
CANDIDATES = {
    "k5_near1.0": {"embed_refresh_every": 5, "embed_refresh_near": 1.0},
    "k10_near1.0": {"embed_refresh_every": 10, "embed_refresh_near": 1.0},
    "k10_near0.5": {"embed_refresh_every": 10, "embed_refresh_near": 0.5},
    "k10": {"embed_refresh_every": 10, "embed_refresh_near": None},
    "k20": {"embed_refresh_every": 20, "embed_refresh_near": None},
    "k10_max8": {"embed_refresh_every": 10, "embed_refresh_near": None, "embed_max_crops": 8},
    "k20_max4": {"embed_refresh_every": 20, "embed_refresh_near": None, "embed_max_crops": 4},
    # added after the first pass over the validation seeds showed that a budget is what bounds the frame (the
    # first frame's births, periodic refreshes of tracks born together): more refreshes under a budget
    "k3_max8": {"embed_refresh_every": 3, "embed_refresh_near": None, "embed_max_crops": 8},
    "k5_max6": {"embed_refresh_every": 5, "embed_refresh_near": None, "embed_max_crops": 6},
    "k5_near1.0_max8": {"embed_refresh_every": 5, "embed_refresh_near": 1.0, "embed_max_crops": 8},
    "k10_max6": {"embed_refresh_every": 10, "embed_refresh_near": None, "embed_max_crops": 6},
    "k2": {"embed_refresh_every": 2, "embed_refresh_near": None},
}
PRESET = "paper_2_step"


def calibrate(out: Path, model: str, weights, val_roots) -> float:
    """The embedder's similarity threshold at 1 % false matches, on crops of the validation seeds (never a test
    seed), through the study's own calibration function."""
    try:
        from reidmot.study.tasks import calibrate_on_crops
    except ImportError:
        from reidmot.study.simulated import calibrate_on_crops
    from reidmot.data.atomic import atomic_write_json
    from reidmot.sim import export_reid_crops

    rec_path = out / "calibration" / "threshold.json"
    want = {"model": model, "weights": weights, "roots": sorted(str(r) for r in val_roots)}
    if rec_path.is_file():
        rec = json.loads(rec_path.read_text())
        if rec.get("key") == want:
            return float(rec["threshold"])
    crops = out / "val_crops"  # also the validation identities of benchmarks/bench_embedder_cpu.py
    marker = {"roots": want["roots"], "test_fraction": 0.99}
    if not (crops / "export.json").is_file() or json.loads((crops / "export.json").read_text()) != marker:
        export_reid_crops(list(val_roots), crops, test_fraction=0.99)
        atomic_write_json(crops / "export.json", marker)
    cal = calibrate_on_crops(model, weights, None, crops, out / "calibration" / "calibration.json", heldout_only=False)
    atomic_write_json(rec_path, {"key": want, "threshold": float(cal["threshold"])})
    return float(cal["threshold"])


def run_cells(out: Path, roots: dict, rows: dict, model: str, weights, log=print) -> dict:
    """``{row: {(scenario, seed): cell record}}`` through the study's ``cell_task`` (a finished cell of the same key
    is read back); every row of a sequence shares one embedding cache."""
    _, cell_task, _, _ = _study_functions()
    from reidmot.study.engine import digest

    res: dict = {}
    for (sc, seed), root in roots.items():
        for name, cfg in rows.items():
            tracker = cfg.to_dict()
            app = {"model": model, "weights": weights, "cache_dir": str(out / "embed-cache")}
            key = digest({"tracker": tracker, "sim": str(root), "app": app, "v": 1})
            t0 = time.perf_counter()
            rec = cell_task({"sim_root": str(root), "tracker": tracker, "appearance": app, "weights_from": None,
                             "trained": False, "run_dir": str(out / "runs" / sc / f"seed{seed}" / name),
                             "result": str(out / "cells" / sc / f"seed{seed}" / f"{name}.json"), "key": key,
                             "scenario": sc, "seed": seed, "row": name, "backend": "local"})
            res.setdefault(name, {})[(sc, seed)] = rec
            log(f"  {sc} seed {seed} {name}: HOTA {rec['HOTA']:.2f} IDSW {rec['IDSW']:.0f} ({time.perf_counter() - t0:.0f} s)")
    return res


def count_crops(out: Path, roots: dict, rows: dict, model: str, weights) -> dict:
    """``{row: {(scenario, seed): embedded detections per frame}}``: the same tracker on the same cached embeddings,
    replayed through the streaming Pipeline as ``track_run`` does, reading what it asked for."""
    from reidmot.data.kitti import KittiTracking
    from reidmot.online.appearance import AppearanceSettings, appearance_hook_factory
    from reidmot.online.pipeline import Pipeline, SensorFrame
    from reidmot.online.run import FRAME_PERIOD, RunSettings, check_inputs, sequence_lengths

    res: dict = {}
    for (sc, seed), root in roots.items():
        settings = RunSettings(kitti_root=str(root), detections=str(root / "detections"),
                               split=str(root / "evaluate_tracking.seqmap.sim"))
        kitti = KittiTracking(root)
        lengths = sequence_lengths(kitti, settings.split)
        (name, num), = lengths.items()
        dets = check_inputs(settings, rows["every"], kitti, lengths, appearance=True).detections[name]
        make = appearance_hook_factory(AppearanceSettings(model=model, weights=weights,
                                                          cache_dir=str(out / "embed-cache")), settings)
        hook = make(kitti.sequence(name), dets, num)
        for row, cfg in rows.items():
            pipe = Pipeline(cfg, classes=settings.classes)
            per_frame = [pipe.step(SensorFrame(stamp=f * FRAME_PERIOD, detections=hook(f, dets[f]), index=f)).crops
                         for f in range(num)]
            st = pipe.tracker.embed_stats
            res.setdefault(row, {})[(sc, seed)] = {"embedded_per_frame": st["embedded"] / num, "crops": per_frame,
                                                   "detections_per_frame": sum(len(dets[f]) for f in range(num)) / num,
                                                   "by_priority": st["by_priority"]}
    return res


def compare(cells: dict, crops: dict, baseline: str = "every") -> dict:
    """Per row: paired differences ``row − every`` over the sequences (study's paired bootstrap, 95 %), verdicts,
    and embedded detections per frame."""
    _, _, paired_bootstrap, verdict = _study_functions()
    seqs = sorted(cells[baseline])
    out = {}
    for row in cells:
        d = {}
        for m in METRICS:
            diff = paired_bootstrap([cells[baseline][s][m] for s in seqs], [cells[row][s][m] for s in seqs])
            d[m] = {**diff, "verdict": verdict(m, diff), "mean_row": float(np.mean([cells[row][s][m] for s in seqs])),
                    "mean_every": float(np.mean([cells[baseline][s][m] for s in seqs]))}
        per_frame = [crops[row][s]["embedded_per_frame"] for s in seqs]
        pooled = np.concatenate([crops[row][s]["crops"] for s in seqs])  # crops of every frame of every sequence
        out[row] = {"metrics": d, "embedded_per_frame": float(np.mean(per_frame)),
                    "crops_p95": float(np.percentile(pooled, 95)), "crops_max": int(pooled.max()),
                    "detections_per_frame": float(np.mean([crops[row][s]["detections_per_frame"] for s in seqs])),
                    "sequences": len(seqs)}
    return out


def pick_policy(summary: dict) -> str:
    """The cheapest on-demand row that shows no detectable loss against every detection on any of HOTA, AssA,
    IDSW, IDF1 (the 95 % paired-bootstrap interval does not exclude zero on the worse side); ``every`` when none
    qualifies. Cheapest: the fewest crops in the 95th-percentile frame over all frames (what the per-frame budget
    pays), then the fewest per frame on average. (The first pass judged HOTA and IDSW only and picked k5_max6,
    whose AssA interval lies below zero: the rule was made strict before any test seed was run.)"""
    ok = [r for r in summary if r != "every" and all(summary[r]["metrics"][m]["verdict"] != "hurts"
                                                     for m in METRICS)]
    return min(ok, key=lambda r: (summary[r]["crops_p95"], summary[r]["embedded_per_frame"])) if ok else "every"


def markdown(summary: dict, title: str) -> str:
    lines = [f"**{title}**", "",
             "| policy | embedded / frame (of detections) | crops p95 / max | "
             + " | ".join(f"Δ{m} [95 % CI]" for m in METRICS)
             + " | verdict HOTA / IDSW |", "|---|---|---|" + "---|" * len(METRICS) + "---|"]
    for row, s in summary.items():
        cells = []
        for m in METRICS:
            d = s["metrics"][m]
            cells.append(f"{d['mean']:+.2f} [{d['lo']:+.2f}, {d['hi']:+.2f}]")
        v = f"{s['metrics']['HOTA']['verdict']} / {s['metrics']['IDSW']['verdict']}" if row != "every" else "—"
        lines.append(f"| {row} | {s['embedded_per_frame']:.1f} ({s['detections_per_frame']:.1f}) | "
                     f"{s['crops_p95']:.0f} / {s['crops_max']} | " + " | ".join(cells) + f" | {v} |")
    every = summary["every"]["metrics"]
    lines.append("")
    lines.append("every detection: " + ", ".join(f"{m} {every[m]['mean_every']:.2f}" for m in METRICS)
                 + f" (mean over {summary['every']['sequences']} sequences)")
    return "\n".join(lines)


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--phase", choices=("simulate", "validate", "prepare", "test"), required=True,
                    help="prepare: the test seeds' every-detection cells and embeddings only (no result to look at)")
    ap.add_argument("--out", default="results/on_demand")
    ap.add_argument("--scenarios", default="crowd,long_occlusion")
    ap.add_argument("--seeds", default=None, help="comma-separated (default: 300-303 validate, 100-109 test)")
    ap.add_argument("--val-seeds", default="300,301,302,303", help="the seeds the threshold is calibrated on")
    ap.add_argument("--frames", type=int, default=100)
    ap.add_argument("--model", default="osnet_x0_25", help="ReID model: a zoo name or an .onnx file")
    ap.add_argument("--weights", default=None, help="default: the shared OSNet x0.25 Market-1501 weights")
    ap.add_argument("--policy", default=None, help="test phase: the on-demand fields as JSON (default: the pick)")
    a = ap.parse_args()
    out = Path(a.out)
    scenarios = a.scenarios.split(",")
    if a.phase == "simulate":
        simulate(out, scenarios, [int(s) for s in a.seeds.split(",")], a.frames)
        return 0
    from reidmot.data.atomic import atomic_write_json, atomic_write_text
    from reidmot.tracking.config import get_preset

    weights = a.weights
    if weights is None and not a.model.endswith(".onnx"):
        from reidmot.data.shared import shared_data_dir

        weights = str(shared_data_dir() / "reid" / "weights" / "osnet_x0_25_market1501.pt")
    val_seeds = [int(s) for s in a.val_seeds.split(",")]
    seeds = [int(s) for s in a.seeds.split(",")] if a.seeds else (val_seeds if a.phase == "validate"
                                                                   else list(range(100, 110)))
    if a.phase == "prepare":
        roots = simulate(out, scenarios, list(range(100, 110)) if not a.seeds else seeds, a.frames)
        run_cells(out, roots, {"every": get_preset(PRESET).replace(
            emb_threshold=calibrate(out, a.model, weights, simulate(out, scenarios, val_seeds, a.frames).values()),
            embed_policy="all")}, a.model, weights, log=lambda s: None)
        return 0
    if a.phase == "test" and set(seeds) & set(val_seeds):
        raise SystemExit(f"--seeds {seeds}: the test seeds must be disjoint from the validation seeds {val_seeds}")
    val_roots = simulate(out, scenarios, val_seeds, a.frames)
    threshold = calibrate(out, a.model, weights, val_roots.values())
    print(f"similarity threshold {threshold:.3f} (1 % false matches on the validation seeds' crops)")
    base = get_preset(PRESET).replace(emb_threshold=threshold)
    rows = {"every": base.replace(embed_policy="all")}
    if a.phase == "validate":
        rows.update({k: base.replace(embed_policy="on_demand", **v) for k, v in CANDIDATES.items()})
        roots = val_roots
    else:
        if a.policy:
            policy = json.loads(a.policy)
        else:
            picked = json.loads((out / "validate.json").read_text())
            policy = CANDIDATES[picked["picked"]] if picked["picked"] != "every" else {}
        rows["on_demand"] = base.replace(embed_policy="on_demand", **policy)
        roots = simulate(out, scenarios, seeds, a.frames)
    t0 = time.perf_counter()
    cells = run_cells(out, roots, rows, a.model, weights)
    crops = count_crops(out, roots, rows, a.model, weights)
    summary = compare(cells, crops)
    title = (f"{a.phase}: {PRESET} + {Path(a.model).name}, {len(roots)} sequences ({', '.join(scenarios)}, seeds "
             f"{seeds[0]}–{seeds[-1]}, {a.frames} frames), on demand − every detection")
    rec = {"phase": a.phase, "seeds": seeds, "scenarios": scenarios, "frames": a.frames, "model": a.model,
           "weights": weights, "threshold": threshold, "rows": {k: v.to_dict() for k, v in rows.items()},
           "summary": summary, "wall_s": time.perf_counter() - t0, "load_average": os.getloadavg(),
           "per_sequence": {r: {f"{sc}/{seed}": {**{m: c[m] for m in METRICS}, **crops[r][(sc, seed)]}
                                for (sc, seed), c in v.items()} for r, v in cells.items()}}
    if a.phase == "validate":
        rec["picked"] = pick_policy(summary)
        title += f"; picked: {rec['picked']}"
    atomic_write_json(out / f"{a.phase}.json", rec)
    md = markdown(summary, title)
    atomic_write_text(out / f"{a.phase}.md", md + "\n")
    print(md)
    return 0


if __name__ == "__main__":
    sys.exit(main())
