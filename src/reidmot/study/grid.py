"""Experiment grids over association strategies and appearance memories (the paper's Tables I and II).

A grid is a list of named tracker configurations run on the same detections with the same
embeddings (computed once and cached), each scored with TrackEval; the result is a table with the
paper's columns (HOTA, AssA, MOTA, IDSW, IDF1, Time in ms per frame) written as Markdown, CSV and JSON.
"""

from __future__ import annotations

import itertools
from dataclasses import dataclass
from pathlib import Path

from reidmot.data.atomic import atomic_write_csv, atomic_write_json, atomic_write_text
from reidmot.online.appearance import AppearanceSettings, appearance_hook_factory, resolve_emb_threshold
from reidmot.online.run import RunSettings, evaluate_run, track_run
from reidmot.tracking.config import TrackerConfig
from reidmot.tracking.multiclass import uses_appearance

TABLE_KEYS = ("HOTA", "DetA", "AssA", "MOTA", "IDSW", "IDF1")
#: what the time column measures: detections come from files, so the detector is NOT included (the paper's
#: 57 ms GIoU row includes PointPillars; `reidmot run --detector pointpillars` prints the end-to-end time)
TIME_COLUMN = "Time (ms/frame: tracker + crops + ReID, no detector)"


@dataclass(frozen=True)
class GridRow:
    """One row of a grid: a label and the tracker configuration to run."""

    label: str
    config: TrackerConfig


def strategy_memory_grid(base: TrackerConfig, associations=("giou", "emb", "wsum", "two_step"),
                         memories=("cma",), windows=(1,)) -> list[GridRow]:
    """Rows for every association × memory (× window size for ``window``); ``giou`` appears once."""
    rows = []
    if "giou" in associations:
        rows.append(GridRow("giou (geometry only)", base.replace(association="giou", name="giou")))
    for assoc, mem in itertools.product([a for a in associations if a != "giou"], memories):
        sizes = windows if mem == "window" else (None,)
        for n in sizes:
            label = f"{assoc} / {mem}" + (f" N={n}" if n is not None else "")
            cfg = base.replace(association=assoc, memory=mem, window_size=n or base.window_size,
                               name=label.replace(" / ", "_").replace(" ", "_"))
            rows.append(GridRow(label, cfg))
    return rows


def run_grid(rows: list[GridRow], settings: RunSettings, out_dir, appearance: AppearanceSettings | None,
             embedder=None, progress: bool = True, log=print) -> list[dict]:
    """Run every row; returns one dict per row with the metrics and the per-frame time."""
    out = Path(out_dir)
    results = []
    hook_factory = appearance_hook_factory(appearance, settings, embedder=embedder) if appearance else None
    # emb_threshold: auto -> calibrated, once per row; an unresolvable 'auto' fails before the first run
    configs = [resolve_emb_threshold(row.config, appearance, embedder) for row in rows]
    for i, (row, config) in enumerate(zip(rows, configs, strict=True)):
        run_dir = out / f"{i:02d}_{row.config.name}"
        # per class (a class override may turn appearance on where the base fields say giou)
        hook = hook_factory if (hook_factory is not None and uses_appearance(config, settings.classes)) else None
        timing = track_run(settings, config, run_dir, frame_hook_factory=hook, progress=False, log=lambda s: None)
        m = evaluate_run(run_dir, settings.kitti_root, settings.split)["pedestrian"]["COMBINED"]
        rec = {"label": row.label, **{k: m[k] for k in TABLE_KEYS}, "time_ms": timing["total_ms_per_frame"],
               "tracker_ms": 1000.0 * timing["tracker_seconds"] / max(timing["frames"], 1), "run": str(run_dir)}
        results.append(rec)
        log(f"  {row.label:32s} HOTA {rec['HOTA']:6.2f}  AssA {rec['AssA']:6.2f}  IDSW {rec['IDSW']:4d}  "
            f"IDF1 {rec['IDF1']:6.2f}  {rec['time_ms']:.2f} ms/frame")
    write_table(results, out)
    return results


def format_markdown(results: list[dict], title: str | None = None) -> str:
    head = ("| Assoc. / memory | HOTA | DetA | AssA | MOTA | IDSW | IDF1 | " + TIME_COLUMN + " |\n"
            "|---|---|---|---|---|---|---|---|\n")
    lines = [f"| {r['label']} | {r['HOTA']:.2f} | {r['DetA']:.2f} | {r['AssA']:.2f} | {r['MOTA']:.2f} | "
             f"{r['IDSW']} | {r['IDF1']:.2f} | {r['time_ms']:.2f} |" for r in results]
    return (f"**{title}**\n\n" if title else "") + head + "\n".join(lines) + "\n"


def write_table(results: list[dict], out_dir) -> None:
    out = Path(out_dir)
    atomic_write_json(out / "table.json", results)
    atomic_write_text(out / "table.md", format_markdown(results))
    atomic_write_csv(out / "table.csv", results, ["label", *TABLE_KEYS, "time_ms"])
