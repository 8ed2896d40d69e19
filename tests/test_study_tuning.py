"""Issue 19: the tuned family (budget, seeds, tune tasks), replication blocks and the seed-overlap refusals."""

from __future__ import annotations

import csv
import json

import pytest

from reidmot.cli import main
from reidmot.study.config import TUNED_GEOMETRY, load_study_config, study_rows
from reidmot.study.tuning import GEOMETRY_SPACE, describe_space, design_space, parse_design, sample_trials


def test_trials_are_deterministic_equal_in_number_and_inside_the_space():
    a = sample_trials(GEOMETRY_SPACE, 12, 0, "tuned__giou")
    assert a == sample_trials(GEOMETRY_SPACE, 12, 0, "tuned__giou") and len(a) == 12 and a[0] == {}
    assert a != sample_trials(GEOMETRY_SPACE, 12, 1, "tuned__giou")
    for t in a[1:]:
        assert set(t) == set(GEOMETRY_SPACE) and 1 <= t["min_hits"] <= 6 and 2 <= t["max_age"] <= 30
        lo, hi = {"giou_3d": (-0.8, 0.3), "iou_3d": (0.01, 0.4), "dist_3d": (-3.0, -0.5)}[t["geometry_metric"]]
        assert lo <= t["geometry_threshold"] <= hi  # the threshold's range follows the metric drawn
    space = design_space("two_step/window", (0.8, 0.99))
    assert set(space) == {"emb_threshold", "two_step_max_distance", "recovery_tracks", "recovery_update",
                          "window_size"}
    draws = sample_trials(space, 40, 0, "r")
    assert all(0.8 <= t["emb_threshold"] <= 0.99 for t in draws[1:])
    assert {t["two_step_max_distance"] is None for t in draws[1:]} == {True, False}  # "maybe": both occur
    assert sample_trials(design_space("ambiguous/cma"), 16, 0, "r") == [{}]  # nothing of its own to tune
    assert "max_age: integer in [2, 30]" in describe_space(GEOMETRY_SPACE)
    with pytest.raises(ValueError, match="unknown design"):
        parse_design("two_step/lstm")


def _write(tmp_path, text):
    p = tmp_path / "study.yaml"
    p.write_text(text)
    return p


@pytest.mark.parametrize(("text", "message"), [
    ("seeds: [1, 2]\nreplication_seeds: [2, 3]\n", r"field replication_seeds: seeds \[2\] are also in seeds"),
    ("seeds: [1, 2]\nvalidation_seeds: [1]\n", r"field validation_seeds: seeds \[1\] are also in seeds"),
    ("seeds: [1]\nreplication_seeds: [5]\nvalidation_seeds: [5]\n",
     r"field validation_seeds: seeds \[5\] are also in replication_seeds"),
    ("seeds: [1]\nreplication_seeds: [5]\nmodels: [{label: r, model: resnet18, train: {seeds: [5]}}]\n",
     r"field models\[0\].train.seeds: seeds \[5\] are replication seeds"),
    ("seeds: [1]\nvalidation_seeds: [7]\nmodels: [{label: r, model: resnet18, train: {seeds: [7]}}]\n",
     r"field models\[0\].train.seeds: seeds \[7\] are validation seeds"),
    ("seeds: [1]\nreplication_seeds: [5]\nmodels: [{label: h, model: color_histogram, calibrate: {seeds: [5]}}]\n",
     r"field models\[0\].calibrate.seeds: seeds \[5\] are replication seeds"),
    ("seeds: [1]\nmodels: [{label: r, model: resnet18, train: {epochs: 1}}]\n",
     r"field models\[0\].train.seeds: must list the seeds"),
    ("tuning: {trials: 4}\n", r"field tuning: needs validation_seeds"),
    ("validation_seeds: [9]\ntuning: {trials: 0}\n", r"field tuning.trials: must be an integer ≥ 1"),
    ("validation_seeds: [9]\ntuning: {designs: [gallery/lstm]}\n", r"field tuning.designs: unknown design"),
    ("validation_seeds: [9]\ntuning: {emb_range: [0.9, 0.8]}\n", r"field tuning.emb_range"),
    ("statistics: {interval: wald}\n", r"field statistics.interval: one of t, bca, percentile"),
])
def test_overlapping_seeds_and_bad_tuning_are_refused_naming_the_field(tmp_path, text, message):
    with pytest.raises(ValueError, match=message):
        load_study_config(_write(tmp_path, text), quick=True)


def test_calibration_may_use_validation_seeds():
    cfg = load_study_config(None, quick=True, overrides={
        "validation_seeds": [7], "models": [{"label": "h", "model": "color_histogram", "calibrate": {"seeds": [7]}}]})
    assert cfg.validation_seeds == (7,)


def test_the_tuned_study_config_declares_fresh_disjoint_seeds():
    from pathlib import Path

    cfg = load_study_config(Path(__file__).resolve().parents[1] / "docs" / "study_tuned.yaml")
    # seeds used while the project was developed: the old test seeds, the ReID training seeds, the validation
    # seeds of docs/association.md and issue 20, the simulator examples
    development = set(range(100, 110)) | {200, 201, 202} | set(range(300, 306)) | {0, 1, 3, 5, 7}
    blocks = [set(cfg.seeds), set(cfg.replication_seeds), set(cfg.validation_seeds)]
    assert not any(b & development for b in blocks) and len(set().union(*blocks)) == sum(map(len, blocks))
    rows = study_rows(cfg)
    assert {r.family for r in rows} == {"paper", "tuned"}
    assert all(r.baseline == TUNED_GEOMETRY for r in rows if r.family == "tuned")
    assert all(r.baseline == "giou" for r in rows if r.family == "paper")


@pytest.fixture(scope="module")
def tuned_study(tmp_path_factory):
    tmp = tmp_path_factory.mktemp("tuned")
    cfg = tmp / "study.yaml"
    cfg.write_text("name: t\nframes: 12\nscenarios: [crossing]\nseeds: [41, 42, 43]\nreplication_seeds: [44, 45, 46]\n"
                   "validation_seeds: [47]\nassociations: [giou, two_step]\nmemories: [cma]\n"
                   "models: [{label: hist, model: color_histogram}]\nbootstrap: {resamples: 500, seed: 0}\n"
                   "tuning: {trials: 3, designs: [two_step/cma, gallery/cma], emb_range: [0.8, 0.99]}\n"
                   "reid_eval: false\n")
    out = tmp / "o"
    assert main(["study", "simulated", "--config", str(cfg), "--out", str(out), "--no-progress"]) == 0
    return cfg, out


def test_tuned_rows_are_tuned_on_validation_seeds_and_their_cells_use_the_best_trial(tuned_study, capsys):
    cfg, out = tuned_study
    geo = json.loads((out / "tuning" / TUNED_GEOMETRY / "done.json").read_text())
    trials = list(csv.DictReader((out / "tuning" / TUNED_GEOMETRY / "trials.csv").open()))
    assert geo["trials"] == len(trials) == 3 and geo["sequences"] == 1
    best = max(range(3), key=lambda i: (float(trials[i]["HOTA"]), -i))
    assert geo["best_trial"] == best and geo["validation"]["HOTA"] == pytest.approx(float(trials[best]["HOTA"]))
    # only the validation sequence was simulated for tuning: no test or replication seed ran in a trial
    assert not (out / "tuning" / TUNED_GEOMETRY / "runs").exists()
    assert not (out / "test_crops").exists() and not (out / "models" / "hist" / "test_reid.json").exists()
    ts = json.loads((out / "tuning" / "tuned__hist__two_step_cma" / "done.json").read_text())
    for k, v in geo["best"].items():  # built on the tuned geometry
        if k in ("geometry_metric", "geometry_threshold", "matcher", "min_hits", "max_age", "box2d_source"):
            assert ts["best"][k] == v
    assert ts["best"]["association"] == "two_step"
    cell = json.loads((out / "cells" / "crossing" / "seed41" / "tuned__hist__two_step_cma.json").read_text())
    assert cell["emb_threshold"] == ts["best"]["emb_threshold"]
    assert cell["IDSW_per100"] == pytest.approx(100 * cell["IDSW"] / cell["gt_identities"])


def test_tuned_study_tables_have_families_blocks_holm_and_replication(tuned_study):
    from scipy import stats

    from reidmot.study.statistics import holm

    cfg, out = tuned_study
    diffs = list(csv.DictReader((out / "study_differences.csv").open()))
    assert {d["block"] for d in diffs} == {"test", "replication"}
    assert {d["family"] for d in diffs} == {"geometry", "paper", "tuned"}
    cells = {}
    for p in out.glob("cells/crossing/seed*/*.json"):
        c = json.loads(p.read_text())
        cells[(c["seed"], c["row"])] = c
    # every p-value recomputed with SciPy from the cells, Holm within (block, family, scenario, metric)
    fams = {}
    for d in diffs:
        seeds = (41, 42, 43) if d["block"] == "test" else (44, 45, 46)
        x = [cells[(s, d["row"])][d["metric"]] - cells[(s, d["baseline"])][d["metric"]] for s in seeds]
        if max(x) != min(x):
            assert float(d["p"]) == pytest.approx(stats.ttest_1samp(x, 0.0).pvalue, rel=1e-6)
        fams.setdefault((d["block"], d["family"], d["scenario"], d["metric"]), []).append(d)
    for members in fams.values():
        adj = holm([float(d["p"]) for d in members])
        assert [float(d["p_holm"]) for d in members] == pytest.approx(adj, rel=1e-6)
    rep = list(csv.DictReader((out / "study_replication.csv").open()))
    assert len(rep) == sum(d["block"] == "test" for d in diffs)
    for r in rep:
        same = r["verdict_test"] == r["verdict_replication"]
        assert r["replication"].startswith("replicated") == same
    md = (out / "study_verdicts.md").read_text()
    assert "| tuned | gallery / cma [hist] (tuned) |" in md and "| geometry | geometry (tuned) |" in md
