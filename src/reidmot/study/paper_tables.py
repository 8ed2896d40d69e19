"""The paper's Tables I (association strategies, CMA memory) and II (memories, 2-step cascade).

Each row is (ReID model, embedding size d, tracker preset) from
:data:`reidmot.tracking.config.PAPER_TABLE_ROWS`; the geometry-only row needs no model. Rows whose
model has no weights given are skipped (and listed), so a user can reproduce the tables with their own
Market-1501 / KITTI-ReID checkpoints, on KITTI or on any KITTI-layout data with images.
"""

from __future__ import annotations

from pathlib import Path

from reidmot.online.appearance import AppearanceSettings, appearance_hook_factory
from reidmot.online.run import RunSettings, evaluate_run, track_run
from reidmot.study.grid import TABLE_KEYS, write_table
from reidmot.tracking.config import PAPER_TABLE_ROWS, get_preset

MODEL_LABELS = {None: "--", "mgn": "MGN(MN3s)", "mobilenet_v2": "MobileNetV2", "resnet18": "ResNet18"}


def paper_table_rows(table: int) -> list[tuple[str | None, int | None, str]]:
    """``(model, d, preset)`` for every row of Table ``table`` (1 or 2)."""
    if table not in (1, 2):
        raise ValueError(f"the paper has Tables 1 and 2, not {table}")
    return [(m, d, p) for t, m, d, p in PAPER_TABLE_ROWS if t == table]


def run_paper_table(table: int, settings: RunSettings, out_dir, weights: dict[str, str],
                    cache_dir: str | None = None, device: str = "cpu", allow_untrained: bool = False,
                    log=print) -> list[dict]:
    """Run every row of a table for which weights are available; returns the table rows."""
    from reidmot.reid.weights import check_trained

    out = Path(out_dir)
    for model in sorted({m for m, _, _ in paper_table_rows(table) if m is not None and m in weights}):
        check_trained(model, weights[model], allow_untrained, warn=log)  # before the first row runs
    results, skipped = [], []
    for i, (model, dim, preset) in enumerate(paper_table_rows(table)):
        hook = None
        if model is not None:
            if model not in weights:
                skipped.append(f"{MODEL_LABELS[model]} / {preset}")
                continue
            app = AppearanceSettings(model=model, weights=weights[model], embedding_dim=dim, device=device,
                                     cache_dir=cache_dir or str(out / "embed-cache"), allow_untrained=allow_untrained)
            hook = appearance_hook_factory(app, settings)
        cfg = get_preset(preset)
        run_dir = out / f"{i:02d}_{model or 'geometry'}_{preset}"
        timing = track_run(settings, cfg, run_dir, frame_hook_factory=hook, progress=False, log=lambda s: None)
        m = evaluate_run(run_dir, settings.kitti_root, settings.split)["pedestrian"]["COMBINED"]
        label = f"{MODEL_LABELS[model]} / {preset.removeprefix('paper_')}"
        rec = {"label": label, **{k: m[k] for k in TABLE_KEYS}, "time_ms": timing["total_ms_per_frame"],
               "run": str(run_dir)}
        results.append(rec)
        log(f"  {label:36s} HOTA {rec['HOTA']:6.2f}  AssA {rec['AssA']:6.2f}  IDSW {rec['IDSW']:4d}  "
            f"IDF1 {rec['IDF1']:6.2f}  {rec['time_ms']:.2f} ms/frame")
    if skipped:
        log(f"skipped (no weights given): {', '.join(skipped)}")
    write_table(results, out)
    return results
