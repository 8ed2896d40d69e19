"""The study's tables: every cell a mean over sequences with its 95 % bootstrap interval, every appearance
row its paired difference to the geometry row on the same sequences with the paired-bootstrap interval
and a verdict (:mod:`reidmot.study.statistics`). Per scenario and ``all`` (every scenario's sequences
pooled). Written as CSV and Markdown (and JSON), atomically.
"""

from __future__ import annotations

import json
from pathlib import Path

from reidmot.data.atomic import atomic_write_csv, atomic_write_json, atomic_write_text
from reidmot.study.config import study_rows
from reidmot.study.engine import read_json
from reidmot.study.statistics import (
    CELL_METRICS,
    DEFAULT_RESAMPLES,
    DIFF_METRICS,
    bootstrap_mean,
    paired_bootstrap,
    verdict,
)

ALL = "all"


def collect_cells(cell_paths: dict) -> dict:
    """``{(scenario, seed, row_id): record}`` from the cells' result files; a missing one is an error."""
    missing = [str(p) for p in cell_paths.values() if not Path(p).is_file()]
    if missing:
        raise FileNotFoundError(f"{len(missing)} study cell(s) have no result: {', '.join(missing[:5])}")
    return {k: json.loads(Path(p).read_text()) for k, p in cell_paths.items()}


def _groups(cells: dict, scenarios, seeds):
    """``[(group, [(scenario, seed), ...])]``: each scenario's seeds, then every sequence pooled."""
    groups = [(sc, [(sc, s) for s in seeds]) for sc in scenarios]
    if len(scenarios) > 1:
        groups.append((ALL, [(sc, s) for sc in scenarios for s in seeds]))
    return groups


def study_tables(cells: dict, rows, scenarios, seeds, resamples: int = DEFAULT_RESAMPLES, seed: int = 0):
    """``(cell_rows, diff_rows)``: flat dicts, one per (group, row) and per (group, appearance row, metric)."""
    cell_rows, diff_rows = [], []
    geometry = rows[0].row_id
    for group, seqs in _groups(cells, scenarios, seeds):
        for row in rows:
            rec = {"scenario": group, "row": row.row_id, "label": row.label, "n": len(seqs)}
            for k in CELL_METRICS:
                b = bootstrap_mean([cells[(sc, s, row.row_id)][k] for sc, s in seqs], resamples=resamples, seed=seed)
                rec.update({k: b["mean"], f"{k}_lo": b["lo"], f"{k}_hi": b["hi"]})
            rec["time_ms"] = sum(cells[(sc, s, row.row_id)]["time_ms"] for sc, s in seqs) / len(seqs)
            cell_rows.append(rec)
            if row.model is None:
                continue
            for k in DIFF_METRICS:
                base = [cells[(sc, s, geometry)][k] for sc, s in seqs]
                other = [cells[(sc, s, row.row_id)][k] for sc, s in seqs]
                d = paired_bootstrap(base, other, resamples=resamples, seed=seed)
                diff_rows.append({"scenario": group, "row": row.row_id, "label": row.label, "metric": k,
                                  "n": d["n"], "diff": d["mean"], "lo": d["lo"], "hi": d["hi"],
                                  "t_lo": d["t_lo"], "t_hi": d["t_hi"], "verdict": verdict(k, d),
                                  "t_verdict": verdict(k, {"lo": d["t_lo"], "hi": d["t_hi"]})})
    return cell_rows, diff_rows


def _ci(mean, lo, hi, signed=False) -> str:
    f = "{:+.2f}" if signed else "{:.2f}"
    if lo != lo:  # nan: one sequence
        return f.format(mean)
    return f"{f.format(mean)} [{f.format(lo)}, {f.format(hi)}]"


def cells_markdown(cell_rows) -> str:
    head = ("| Scenario | Row | n | " + " | ".join(CELL_METRICS) + " | Time (ms/frame) |\n|"
            + "---|" * (len(CELL_METRICS) + 4) + "\n")
    body = [f"| {r['scenario']} | {r['label']} | {r['n']} | "
            + " | ".join(_ci(r[k], r[f"{k}_lo"], r[f"{k}_hi"]) for k in CELL_METRICS) + f" | {r['time_ms']:.2f} |"
            for r in cell_rows]
    return head + "\n".join(body) + "\n"


def diffs_markdown(diff_rows) -> str:
    by = {}
    for r in diff_rows:
        by.setdefault((r["scenario"], r["label"], r["n"]), {})[r["metric"]] = r
    head = ("| Scenario | Row − geometry | n | " + " | ".join(DIFF_METRICS) + " |\n|"
            + "---|" * (len(DIFF_METRICS) + 3) + "\n")
    body = [f"| {sc} | {label} | {n} | " + " | ".join(
        f"{_ci(m[k]['diff'], m[k]['lo'], m[k]['hi'], signed=True)} {m[k]['verdict']}"
        + ("*" if m[k]["t_verdict"] != m[k]["verdict"] else "") for k in DIFF_METRICS) + " |"
        for (sc, label, n), m in by.items()]
    return head + "\n".join(body) + "\n"


def summarise_verdicts(verdicts: dict[str, str]) -> str:
    """One phrase for a row in one scenario from its per-metric verdicts (``{metric: verdict}``):
    the common verdict when all agree, else each verdict with the metrics that gave it."""
    kinds = list(dict.fromkeys(verdicts.values()))
    if len(kinds) == 1:
        return kinds[0]
    return "; ".join(f"{k}: {', '.join(m for m, v in verdicts.items() if v == k)}" for k in kinds)


def verdicts_markdown(diff_rows) -> str:
    """Rows × scenarios (and ``all``): each appearance row's verdict per scenario, from its intervals."""
    scen = list(dict.fromkeys(r["scenario"] for r in diff_rows))
    table: dict[str, dict[str, dict[str, str]]] = {}
    for r in diff_rows:
        table.setdefault(r["label"], {}).setdefault(r["scenario"], {})[r["metric"]] = r["verdict"]
    head = "| Row | " + " | ".join(scen) + " |\n|" + "---|" * (len(scen) + 1) + "\n"
    body = [f"| {label} | " + " | ".join(summarise_verdicts(per[sc]) if sc in per else "" for sc in scen) + " |"
            for label, per in table.items()]
    return head + "\n".join(body) + "\n"


def _diffs_footnote(diff_rows) -> str:
    n = sum(r["t_verdict"] != r["verdict"] for r in diff_rows)
    return (f"\n\\* {n} verdict(s) differ from those of the Student-t interval of the same differences "
            "(`t_lo`, `t_hi`, `t_verdict` in the CSV): an interval end lies close to zero there, so read those "
            "verdicts as borderline (with 3 sequences, as in --quick, neither interval is to be trusted).\n") if n else ""


def write_study_tables(cells: dict, rows, cfg, out) -> dict:
    """Write ``study_cells.{csv,md}``, ``study_differences.{csv,md}``, ``study_verdicts.md`` and ``study.json``."""
    out = Path(out)
    boot = dict(cfg.bootstrap)
    cell_rows, diff_rows = study_tables(cells, rows, cfg.scenarios, cfg.seeds,
                                        resamples=int(boot.get("resamples", DEFAULT_RESAMPLES)),
                                        seed=int(boot.get("seed", 0)))
    cols = ["scenario", "row", "label", "n"] + [c for k in CELL_METRICS for c in (k, f"{k}_lo", f"{k}_hi")] + ["time_ms"]
    atomic_write_csv(out / "study_cells.csv", cell_rows, cols)
    atomic_write_csv(out / "study_differences.csv", diff_rows,
                     ["scenario", "row", "label", "metric", "n", "diff", "lo", "hi", "t_lo", "t_hi", "verdict",
                      "t_verdict"])
    note = (f"Means over sequences with 95 % percentile-bootstrap intervals ({boot.get('resamples', DEFAULT_RESAMPLES)}"
            f" resamples, seed {boot.get('seed', 0)}); differences are appearance − geometry on the same sequences "
            "(paired bootstrap). IDSW: fewer is better, so a negative difference helps.\n\n")
    atomic_write_text(out / "study_cells.md", f"**Study {cfg.name}: every row**\n\n" + note + cells_markdown(cell_rows))
    atomic_write_text(out / "study_differences.md", f"**Study {cfg.name}: appearance rows − geometry row**\n\n" + note
                      + diffs_markdown(diff_rows) + _diffs_footnote(diff_rows))
    atomic_write_text(out / "study_verdicts.md", f"**Study {cfg.name}: does appearance help?** Verdicts of "
                      f"{', '.join(DIFF_METRICS)} from the paired 95 % intervals (IDSW: fewer is better)\n\n"
                      + verdicts_markdown(diff_rows))
    data = {"config": cfg.to_dict(), "cells": cell_rows, "differences": diff_rows}
    atomic_write_json(out / "study.json", data)
    return data


def readme_markers(name: str) -> tuple[str, str]:
    """The two lines between which ``--readme`` writes the study ``name``'s block."""
    return f"<!-- reidmot study {name}: begin -->", f"<!-- reidmot study {name}: end -->"


def check_readme(path, name: str) -> None:
    """Refuse (one line, before any work) a ``--readme`` file without this study's two marker lines."""
    p = Path(path)
    if not p.is_file():
        raise FileNotFoundError(f"--readme {p}: no such file")
    text = p.read_text()
    begin, end = readme_markers(name)
    if text.count(begin) != 1 or text.count(end) != 1 or text.index(begin) > text.index(end):
        raise ValueError(f"--readme {p}: needs the lines '{begin}' and '{end}' (once each, in that order) "
                         "where the study's tables go")


def readme_block(data: dict, cfg, header: str = "") -> str:
    """The study's verdicts (per scenario and overall) and the overall paired differences, as Markdown."""
    diffs = data["differences"]
    overall = [r for r in diffs if r["scenario"] == "all"]
    geo = [r for r in data["cells"] if r["row"] == "giou"]
    geo_table = ("| Scenario | n | " + " | ".join(CELL_METRICS) + " |\n|" + "---|" * (len(CELL_METRICS) + 2) + "\n"
                 + "\n".join(f"| {r['scenario']} | {r['n']} | "
                             + " | ".join(_ci(r[k], r[f"{k}_lo"], r[f"{k}_hi"]) for k in CELL_METRICS) + " |"
                             for r in geo) + "\n")
    return (header + "**Verdicts** (HOTA, AssA, IDSW, IDF1 from the paired 95 % intervals; IDSW: fewer is better):\n\n"
            + verdicts_markdown(diffs) + "\n**All scenarios: appearance row − geometry row** (mean paired difference "
            "[95 % paired-bootstrap interval] and verdict):\n\n" + diffs_markdown(overall) + _diffs_footnote(overall)
            + "\n**The geometry row** (mean [95 % bootstrap interval] over sequences):\n\n" + geo_table)


def update_readme(path, name: str, block: str) -> None:
    """Replace the text between the study's marker lines of ``path`` by ``block`` (atomically)."""
    check_readme(path, name)
    p = Path(path)
    text = p.read_text()
    begin, end = readme_markers(name)
    i, j = text.index(begin) + len(begin), text.index(end)
    atomic_write_text(p, text[:i] + "\n" + block.rstrip("\n") + "\n" + text[j:])


def study_header(cfg, out: Path, runs: list[dict], n_cells: int) -> str:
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
