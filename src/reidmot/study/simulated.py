"""Running a study on the simulator: :func:`run_study` (the multi-seed study: scenarios × seeds × rows, resumable,
on a local process pool or Ray) and :func:`run_simulated_study` (the original two-sequence study).

``run_study`` is glue only: it checks the inputs, builds the task graph (:mod:`reidmot.study.plan`), runs it
(:mod:`reidmot.study.engine`), then writes the tables (:mod:`reidmot.study.tables`), the figures
(:mod:`reidmot.study.figures`, :mod:`reidmot.study.paper_figures`) and the README block.
"""

from __future__ import annotations

from pathlib import Path

from reidmot.online.appearance import AppearanceSettings
from reidmot.online.run import RunSettings
from reidmot.study.config import StudyConfig, study_rows
from reidmot.study.engine import machine_label, read_json
from reidmot.study.grid import format_markdown, run_grid, strategy_memory_grid
from reidmot.study.plan import build_study_tasks
from reidmot.study.tasks import simulate_sequences, train_reid_on_simulator
from reidmot.tracking.config import get_preset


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
    from reidmot.study.tables import (
        check_readme,
        collect_cells,
        readme_block,
        study_header,
        update_readme,
        write_study_tables,
    )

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
    if cfg.tuning is not None:
        log(tuning_budget(cfg, rows))
    t0 = time.time()
    run_tasks(tasks, backend=backend, workers=workers, address=address, already_done=finished, progress=progress)
    runs = (read_json(out / "runs.json") or {}).get("runs", [])
    runs.append({"started_utc": time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime(t0)),
                 "wall_s": round(time.time() - t0, 1), "tasks_run": len(tasks), "already_finished": finished,
                 "backend": backend, "workers": workers, "machine": machine_label()})
    atomic_write_json(out / "runs.json", {"runs": runs})
    cells = collect_cells(cell_paths)
    data = write_study_tables(cells, rows, cfg, out)
    from reidmot.study.figures import paired_difference_figure, publish_figures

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



def tuning_budget(cfg: StudyConfig, rows) -> str:
    """The tuned family's search budget, printed before any work: trials, validation sequences, each row's space."""
    from reidmot.study.tuning import describe_space, sample_trials

    t = cfg.tuning
    lines = [f"tuning budget: random search, {t['trials']} trials per row (the first its starting point; seed "
             f"{t['seed']}), each on the {len(cfg.validation_seeds) * len(cfg.scenarios)} validation sequences "
             f"(seeds {list(cfg.validation_seeds)} of {', '.join(cfg.scenarios)}), objective mean HOTA"]
    for row in rows:
        if row.tune is None:
            continue
        n = len(sample_trials(row.tune["space"], t["trials"], t["seed"], row.row_id))
        fixed = ", ".join(f"{k}={v}" for k, v in row.tune["fixed"].items())
        start = "preset " + cfg.preset if row.tune["kind"] == "geometry" else "the tuned geometry"
        lines.append(f"  {row.label}: {n} trial(s) from {start} ({fixed}); searches:\n"
                     + describe_space(row.tune["space"]).replace("\n", "\n  ").replace("  ", "    ", 1))
    return "\n".join(lines)
