"""The study's tables: every cell a mean over sequences with its 95 % interval, every compared row its paired
difference to its family's baseline on the same sequences, with the raw interval, the Holm-adjusted p-value
and the corrected verdict (:mod:`reidmot.study.statistics`), per block of test seeds (``test``, ``replication``)
and whether the two blocks agree. Per scenario and ``all`` (every scenario's sequences pooled). Written as CSV
and Markdown (and JSON), atomically; the README block and its header.
"""

from __future__ import annotations

import json
from pathlib import Path

from reidmot.data.atomic import atomic_write_csv, atomic_write_json, atomic_write_text
from reidmot.study.config import TUNED_GEOMETRY, study_rows
from reidmot.study.engine import read_json
from reidmot.study.statistics import (
    DEFAULT_INTERVAL,
    DEFAULT_RESAMPLES,
    DIFF_METRICS,
    IDSW_RATE,
    SEQUENCE_METRICS,
    bca_interval,
    bootstrap_mean,
    holm,
    mean_interval,
    replication,
    t_interval,
    t_test_p,
    verdict,
    verdict_from_p,
)

ALL = "all"
#: the two blocks of test seeds: ``test`` (the config's seeds) and ``replication`` (its replication_seeds)
TEST, REPLICATION = "test", "replication"


def collect_cells(cell_paths: dict) -> dict:
    """``{(scenario, seed, row_id): record}`` from the cells' result files; a missing one is an error."""
    missing = [str(p) for p in cell_paths.values() if not Path(p).is_file()]
    if missing:
        raise FileNotFoundError(f"{len(missing)} study cell(s) have no result: {', '.join(missing[:5])}")
    return {k: json.loads(Path(p).read_text()) for k, p in cell_paths.items()}


def _groups(scenarios, seeds):
    """``[(group, [(scenario, seed), ...])]``: each scenario's seeds, then every sequence pooled."""
    groups = [(sc, [(sc, s) for s in seeds]) for sc in scenarios]
    if len(scenarios) > 1:
        groups.append((ALL, [(sc, s) for sc in scenarios for s in seeds]))
    return groups


def _blocks(cfg_or_seeds, replication_seeds=()) -> list[tuple[str, tuple[int, ...]]]:
    seeds = tuple(cfg_or_seeds)
    return [(TEST, seeds)] + ([(REPLICATION, tuple(replication_seeds))] if replication_seeds else [])


def comparisons(rows) -> list[tuple[str, object, str]]:
    """``[(family, row, baseline row id)]``: every appearance row against its family's geometry row, and the tuned
    geometry against the paper's geometry (family ``geometry``) when both are there."""
    ids = {r.row_id for r in rows}
    out = [(r.family, r, r.baseline) for r in rows if r.model is not None]
    tuned_geo = next((r for r in rows if r.model is None and r.family == "tuned"), None)
    if tuned_geo is not None and "giou" in ids:
        out.insert(0, ("geometry", tuned_geo, "giou"))
    return out


def study_tables(cells: dict, rows, scenarios, seeds, resamples: int = DEFAULT_RESAMPLES, seed: int = 0,
                 replication_seeds=(), interval: str = DEFAULT_INTERVAL, alpha: float = 0.05):
    """``(cell_rows, diff_rows, replication_rows)``: flat dicts, one per (block, group, row), per (block, group,
    compared row, metric) and per (group, compared row, metric) of the test block.

    A difference is ``row − its baseline`` on the same sequences: its mean, its ``interval`` (``lo``/``hi``), the
    t-test p-value and Holm's adjusted p-value within its family (block × family × group × metric: every row
    compared with the same baseline on the same sequences and metric); ``verdict_raw`` from the interval,
    ``verdict`` from the adjusted p-value. The percentile-bootstrap, BCa and t bounds stand beside
    (``boot_*``, ``bca_*``, ``t_*``).
    """
    cell_rows, diff_rows = [], []
    pairs = comparisons(rows)
    for block, block_seeds in _blocks(seeds, replication_seeds):
        for group, seqs in _groups(scenarios, block_seeds):
            for row in rows:
                rec = {"block": block, "scenario": group, "row": row.row_id, "label": row.label,
                       "family": row.family, "n": len(seqs)}
                for k in SEQUENCE_METRICS:
                    b = mean_interval([cells[(sc, s, row.row_id)][k] for sc, s in seqs], interval,
                                      resamples=resamples, seed=seed)
                    rec.update({k: b["mean"], f"{k}_lo": b["lo"], f"{k}_hi": b["hi"]})
                rec["time_ms"] = sum(cells[(sc, s, row.row_id)]["time_ms"] for sc, s in seqs) / len(seqs)
                cell_rows.append(rec)
            for family, row, baseline in pairs:
                for k in DIFF_METRICS:
                    d = [cells[(sc, s, row.row_id)][k] - cells[(sc, s, baseline)][k] for sc, s in seqs]
                    iv = mean_interval(d, interval, resamples=resamples, seed=seed)
                    boot = bootstrap_mean(d, resamples=resamples, seed=seed)
                    bca = bca_interval(d, resamples=resamples, seed=seed)
                    t = t_interval(d)
                    diff_rows.append({"block": block, "family": family, "scenario": group, "row": row.row_id,
                                      "label": row.label, "baseline": baseline, "metric": k, "n": iv["n"],
                                      "diff": iv["mean"], "lo": iv["lo"], "hi": iv["hi"], "interval": interval,
                                      "p": t_test_p(d), "verdict_raw": verdict(k, iv),
                                      "boot_lo": boot["lo"], "boot_hi": boot["hi"], "bca_lo": bca["lo"],
                                      "bca_hi": bca["hi"], "t_lo": t["lo"], "t_hi": t["hi"]})
    _holm_verdicts(diff_rows, alpha)
    return cell_rows, diff_rows, _replication_rows(diff_rows)


def _holm_verdicts(diff_rows: list[dict], alpha: float) -> None:
    families: dict[tuple, list[dict]] = {}
    for r in diff_rows:
        families.setdefault((r["block"], r["family"], r["scenario"], r["metric"]), []).append(r)
    for members in families.values():
        for r, p in zip(members, holm([r["p"] for r in members]), strict=True):
            r["family_size"] = len(members)
            r["p_holm"] = p
            r["verdict"] = verdict_from_p(r["metric"], r["diff"], p, alpha)


def _replication_rows(diff_rows: list[dict]) -> list[dict]:
    rep = {(r["family"], r["scenario"], r["row"], r["metric"]): r for r in diff_rows if r["block"] == REPLICATION}
    out = []
    for r in diff_rows:
        if r["block"] != TEST:
            continue
        other = rep.get((r["family"], r["scenario"], r["row"], r["metric"]))
        out.append({"family": r["family"], "scenario": r["scenario"], "row": r["row"], "label": r["label"],
                    "metric": r["metric"], "diff_test": r["diff"], "verdict_test": r["verdict"],
                    "diff_replication": None if other is None else other["diff"],
                    "verdict_replication": None if other is None else other["verdict"],
                    "replication": "no replication block" if other is None else replication(r["verdict"],
                                                                                            other["verdict"])})
    return out


def _ci(mean, lo, hi, signed=False) -> str:
    f = "{:+.2f}" if signed else "{:.2f}"
    if lo != lo:  # nan: one sequence
        return f.format(mean)
    return f"{f.format(mean)} [{f.format(lo)}, {f.format(hi)}]"


_HEADS = {IDSW_RATE: "IDSW / 100 ids"}


def _head(k: str) -> str:
    return _HEADS.get(k, k)


def cells_markdown(cell_rows) -> str:
    head = ("| Block | Scenario | Row | n | " + " | ".join(map(_head, SEQUENCE_METRICS)) + " | Time (ms/frame) |\n|"
            + "---|" * (len(SEQUENCE_METRICS) + 5) + "\n")
    body = [f"| {r['block']} | {r['scenario']} | {r['label']} | {r['n']} | "
            + " | ".join(_ci(r[k], r[f"{k}_lo"], r[f"{k}_hi"]) for k in SEQUENCE_METRICS) + f" | {r['time_ms']:.2f} |"
            for r in cell_rows]
    return head + "\n".join(body) + "\n"


def _p(p) -> str:
    return "" if p != p else (f"{p:.3f}" if p >= 0.001 else "<0.001")


def diffs_markdown(diff_rows, with_block: bool = True) -> str:
    """Each compared row's differences: mean [raw interval], Holm-adjusted p and the corrected verdict."""
    by = {}
    for r in diff_rows:
        by.setdefault((r["block"], r["family"], r["scenario"], r["label"], r["baseline"], r["n"]), {})[r["metric"]] = r
    lead = "| Block " if with_block else ""
    head = (lead + "| Family | Scenario | Row − baseline | n | " + " | ".join(map(_head, DIFF_METRICS)) + " |\n|"
            + "---|" * (len(DIFF_METRICS) + 4 + with_block) + "\n")
    body = [(f"| {block} " if with_block else "") + f"| {fam} | {sc} | {label} − {base} | {n} | " + " | ".join(
        f"{_ci(m[k]['diff'], m[k]['lo'], m[k]['hi'], signed=True)} p<sub>Holm</sub> {_p(m[k]['p_holm'])} "
        f"**{m[k]['verdict']}**" for k in DIFF_METRICS) + " |"
        for (block, fam, sc, label, base, n), m in by.items()]
    return head + "\n".join(body) + "\n"


def summarise_verdicts(verdicts: dict[str, str]) -> str:
    """One phrase for a row in one scenario from its per-metric verdicts (``{metric: verdict}``):
    the common verdict when all agree, else each verdict with the metrics that gave it."""
    kinds = list(dict.fromkeys(verdicts.values()))
    if len(kinds) == 1:
        return kinds[0]
    return "; ".join(f"{k}: {', '.join(m for m, v in verdicts.items() if v == k)}" for k in kinds)


def verdicts_markdown(diff_rows, replication_rows=None) -> str:
    """Rows × scenarios (and ``all``) of the test block: each compared row's corrected verdicts per scenario, and,
    with ``replication_rows``, whether the replication block agrees (``✓`` all metrics replicated, else the
    metrics that did not)."""
    test = [r for r in diff_rows if r["block"] == TEST]
    scen = list(dict.fromkeys(r["scenario"] for r in test))
    table: dict[tuple, dict[str, dict[str, str]]] = {}
    for r in test:
        table.setdefault((r["family"], r["label"]), {}).setdefault(r["scenario"], {})[_head(r["metric"])] = r["verdict"]
    rep: dict[tuple, list[str]] = {}
    for r in replication_rows or []:
        if r["replication"] == "not replicated":
            rep.setdefault((r["family"], r["label"], r["scenario"]), []).append(r["metric"])

    def cell(fam, label, sc, per):
        if sc not in per:
            return ""
        text = summarise_verdicts(per[sc])
        if replication_rows:
            bad = rep.get((fam, label, sc))
            text += f" (not replicated: {', '.join(map(_head, bad))})" if bad else " ✓"
        return text

    head = "| Family | Row | " + " | ".join(scen) + " |\n|" + "---|" * (len(scen) + 2) + "\n"
    body = [f"| {fam} | {label} | " + " | ".join(cell(fam, label, sc, per) for sc in scen) + " |"
            for (fam, label), per in table.items()]
    return head + "\n".join(body) + "\n"


def _note(cfg, interval: str, alpha: float) -> str:
    boot = dict(cfg.bootstrap)
    name = {"t": "Student-t", "bca": "BCa bootstrap", "percentile": "percentile bootstrap"}[interval]
    return (f"Means over sequences with 95 % {name} intervals; a difference is a row − its family's baseline on the "
            f"same sequences (paired), with the raw 95 % interval, the t-test p-value adjusted by Holm within each "
            f"family (block × family × scenario × metric) and the verdict at family-wise α = {alpha:g}. The CSV also "
            f"holds the percentile-bootstrap and BCa bounds ({boot.get('resamples', DEFAULT_RESAMPLES)} resamples, "
            f"seed {boot.get('seed', 0)}). IDSW and IDSW / 100 ids (identity switches per 100 ground-truth "
            "identities): fewer is better, so a negative difference helps.\n\n")


DIFF_COLUMNS = ["block", "family", "scenario", "row", "label", "baseline", "metric", "n", "diff", "lo", "hi",
                "interval", "p", "family_size", "p_holm", "verdict_raw", "verdict", "boot_lo", "boot_hi", "bca_lo",
                "bca_hi", "t_lo", "t_hi"]
REPLICATION_COLUMNS = ["family", "scenario", "row", "label", "metric", "diff_test", "verdict_test",
                       "diff_replication", "verdict_replication", "replication"]


def write_study_tables(cells: dict, rows, cfg, out) -> dict:
    """Write ``study_cells.{csv,md}``, ``study_differences.{csv,md}``, ``study_replication.csv``,
    ``study_verdicts.md`` and ``study.json``."""
    out = Path(out)
    boot = dict(cfg.bootstrap)
    stats = dict(cfg.statistics)
    cell_rows, diff_rows, rep_rows = study_tables(
        cells, rows, cfg.scenarios, cfg.seeds, resamples=int(boot.get("resamples", DEFAULT_RESAMPLES)),
        seed=int(boot.get("seed", 0)), replication_seeds=cfg.replication_seeds, interval=stats["interval"],
        alpha=float(stats["alpha"]))
    cols = (["block", "scenario", "row", "label", "family", "n"]
            + [c for k in SEQUENCE_METRICS for c in (k, f"{k}_lo", f"{k}_hi")] + ["time_ms"])
    atomic_write_csv(out / "study_cells.csv", cell_rows, cols)
    atomic_write_csv(out / "study_differences.csv", diff_rows, DIFF_COLUMNS)
    atomic_write_csv(out / "study_replication.csv", rep_rows, REPLICATION_COLUMNS)
    note = _note(cfg, stats["interval"], float(stats["alpha"]))
    atomic_write_text(out / "study_cells.md", f"**Study {cfg.name}: every row**\n\n" + note + cells_markdown(cell_rows))
    atomic_write_text(out / "study_differences.md", f"**Study {cfg.name}: each row − its family's baseline**\n\n"
                      + note + diffs_markdown(diff_rows))
    atomic_write_text(out / "study_verdicts.md", f"**Study {cfg.name}: does appearance help?** Corrected verdicts "
                      f"of {', '.join(map(_head, DIFF_METRICS))} on the test seeds"
                      + (" (✓: the replication seeds agree on every metric)" if cfg.replication_seeds else "")
                      + "\n\n" + verdicts_markdown(diff_rows, rep_rows if cfg.replication_seeds else None))
    data = {"config": cfg.to_dict(), "cells": cell_rows, "differences": diff_rows, "replication": rep_rows}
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
    """The study's corrected verdicts (per family and scenario, with replication), the pooled differences of
    the test block with their raw intervals and Holm-adjusted p-values, and the geometry rows, as Markdown."""
    diffs = data["differences"]
    rep = data.get("replication") if cfg.replication_seeds else None
    test = [r for r in diffs if r["block"] == TEST]
    overall = [r for r in test if r["scenario"] == ALL] or test
    geo = [r for r in data["cells"] if r["row"] in ("giou", TUNED_GEOMETRY)]
    metrics = SEQUENCE_METRICS
    geo_table = ("| Block | Scenario | Row | n | " + " | ".join(map(_head, metrics)) + " |\n|"
                 + "---|" * (len(metrics) + 4) + "\n"
                 + "\n".join(f"| {r['block']} | {r['scenario']} | {r['label']} | {r['n']} | "
                             + " | ".join(_ci(r[k], r[f"{k}_lo"], r[f"{k}_hi"]) for k in metrics) + " |"
                             for r in geo) + "\n")
    stats = dict(cfg.statistics)
    return (header + f"**Verdicts on the test seeds** ({', '.join(map(_head, DIFF_METRICS))}; Holm-corrected within "
            f"each family at α = {stats['alpha']:g}"
            + ("; ✓: the replication seeds give the same verdict on every metric" if rep else "") + "):\n\n"
            + verdicts_markdown(diffs, rep)
            + f"\n**{'All scenarios' if any(r['scenario'] == ALL for r in test) else 'Test seeds'}: row − its "
              f"family's baseline** (mean paired difference [raw 95 % {stats['interval']} interval], Holm-adjusted "
              "p, corrected verdict):\n\n" + diffs_markdown(overall, with_block=False)
            + "\n**The geometry rows** (mean [95 % interval] over sequences):\n\n" + geo_table)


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
    if cfg.replication_seeds:
        lines[0] += (f" Test seeds {_seed_range(cfg.seeds)}; replication seeds {_seed_range(cfg.replication_seeds)} "
                     "(a second disjoint block: ✓ when both blocks give the same verdict).")
    if cfg.tuning is not None:
        lines.append(tuning_summary(cfg, out))
    for m in cfg.models:
        # a model the study neither trains nor calibrates has no done.json of its own (an old one is stale)
        done = (read_json(out / "models" / m.label / "done.json") or {}) if (m.train or m.calibrate) else {}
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


def _seed_range(seeds) -> str:
    seeds = list(seeds)
    if seeds == list(range(seeds[0], seeds[0] + len(seeds))) and len(seeds) > 2:
        return f"{seeds[0]}–{seeds[-1]}"
    return ", ".join(map(str, seeds))


def tuning_summary(cfg, out: Path) -> str:
    """The tuned family's budget and outcome: trials per row, validation seeds, each row's best overrides and its
    validation HOTA against its starting point (from ``OUT/tuning/<row>/done.json``)."""
    from reidmot.study.tuning import GEOMETRY_SPACE

    t = cfg.tuning
    lines = [f"\n**Tuned family**: every row tuned on validation seeds {_seed_range(cfg.validation_seeds)} of "
             f"{', '.join(cfg.scenarios)} ({len(cfg.validation_seeds) * len(cfg.scenarios)} sequences, never a test "
             f"or replication seed) by random search with the same budget, {t['trials']} trials per row (the first "
             f"its starting point; seed {t['seed']}), objective mean HOTA. Geometry searched "
             f"{', '.join(GEOMETRY_SPACE)} from preset `{cfg.preset}`; each appearance row its own fields only, on "
             f"top of the tuned geometry (similarity range {t['emb_range'][0]:g}–{t['emb_range'][1]:g})."]
    for row in study_rows(cfg):
        if row.tune is None:
            continue
        done = read_json(out / "tuning" / row.row_id / "done.json")
        if not done:
            continue
        start = done["start_validation"]["HOTA"]
        lines.append(f"- {row.label}: validation HOTA {start:.2f} → {done['validation']['HOTA']:.2f} (trial "
                     f"{done['best_trial']} of {done['trials']}: "
                     + (", ".join(f"{k} {v}" for k, v in done["best_overrides"].items()) or "the starting point")
                     + ")")
    return "\n".join(lines)
