"""The multi-seed study: task engine, `reidmot study simulated --quick` end to end (local, process pool, Ray),
resumability, embeddings computed once per (model, sequence), tables with intervals and verdicts."""

from __future__ import annotations

import csv
import json
import math
from pathlib import Path

import pytest

from reidmot.cli import main
from reidmot.study.config import load_study_config, study_rows
from reidmot.study.engine import Task, run_tasks
from reidmot.study.statistics import DIFF_METRICS, HELPS, HURTS, verdict
from reidmot.study.tables import study_tables, summarise_verdicts, verdicts_markdown

FRAMES = "10"  # the --quick grid (2 scenarios × 3 seeds × 4 rows) on 10-frame sequences keeps the test short


def _append(spec):
    with open(spec["log"], "a") as fh:
        fh.write(spec["name"] + "\n")
    return {"name": spec["name"]}


def _threads(spec):
    import os

    import torch

    return {"omp": os.environ.get("OMP_NUM_THREADS"), "torch": torch.get_num_threads()}


def test_process_pool_tasks_run_on_one_thread_each(monkeypatch):
    """``--workers 2``: each worker process uses one thread (two 2-thread trainings on 2 cores ran several times
    slower than one thread each)."""
    pytest.importorskip("torch")
    monkeypatch.delenv("OMP_NUM_THREADS", raising=False)
    res = run_tasks([Task(f"t{i}", _threads, {}) for i in range(2)], workers=2, progress=False)
    assert [r for r in res.values()] == [{"omp": "1", "torch": 1}] * 2


def test_run_tasks_runs_dependencies_first(tmp_path):
    log = tmp_path / "order.txt"
    mk = lambda n, deps=(): Task(n, _append, {"log": str(log), "name": n}, tuple(deps))  # noqa: E731
    # "a" depends on "z" (sorted last among the ready ones), "m" on a task not in the list (already finished)
    res = run_tasks([mk("a", ["z"]), mk("b", ["a"]), mk("z"), mk("m", ["done-before"])], progress=False)
    order = log.read_text().split()
    assert sorted(res) == ["a", "b", "m", "z"] and order.index("z") < order.index("a") < order.index("b")
    with pytest.raises(RuntimeError, match="cycle"):
        run_tasks([mk("p", ["q"]), mk("q", ["p"])], progress=False)
    with pytest.raises(ValueError, match="address"):
        run_tasks([mk("x")], backend="local", address="ray://somewhere:10001", progress=False)


def _cells_csv(out: Path, drop=("time_ms",)):
    return [{k: v for k, v in r.items() if k not in drop} for r in csv.DictReader((out / "study_cells.csv").open())]


@pytest.fixture(scope="module")
def quick_study(tmp_path_factory):
    out = tmp_path_factory.mktemp("study") / "quick"
    assert main(["study", "simulated", "--quick", "--frames", FRAMES, "--out", str(out), "--no-progress"]) == 0
    return out


def test_quick_study_tables(quick_study):
    out = quick_study
    cfg = load_study_config(out / "study_config.yaml", quick=True)
    assert cfg.scenarios == ("crossing", "long_occlusion") and cfg.seeds == (100, 101, 102) and cfg.frames == 10
    rows = study_rows(cfg)
    assert [r.row_id for r in rows] == ["giou", "hist__emb_cma", "hist__wsum_cma", "hist__two_step_cma"]
    cells = sorted(out.glob("cells/*/seed*/*.json"))
    assert len(cells) == 2 * 3 * 4
    # embeddings computed once per (model, sequence): one appearance cell per sequence filled the cache
    recs = [json.loads(p.read_text()) for p in cells]
    for sc in cfg.scenarios:
        for seed in cfg.seeds:
            flags = [r["embeddings_cached"] for r in recs if r["scenario"] == sc and r["seed"] == seed]
            assert sorted(flags, key=str) == [False, None, True, True]
    assert len(list((out / "embed-cache").glob("*.npz"))) == 6
    data = json.loads((out / "study.json").read_text())
    assert {(c["scenario"], c["row"]) for c in data["cells"]} == {
        (sc, r.row_id) for sc in ("crossing", "long_occlusion", "all") for r in rows}
    for c in data["cells"]:
        assert c["n"] == (6 if c["scenario"] == "all" else 3)
        assert c["HOTA_lo"] <= c["HOTA"] <= c["HOTA_hi"]
    # every appearance row × scenario (and all) × {HOTA, AssA, IDSW, IDF1}, with a verdict from its interval
    diffs = data["differences"]
    assert len(diffs) == 3 * 3 * len(DIFF_METRICS)
    for d in diffs:
        assert d["lo"] <= d["diff"] <= d["hi"] and d["interval"] == "t" and d["block"] == "test"
        assert d["verdict_raw"] == verdict(d["metric"], d)  # the raw verdict: the t interval
        assert d["p_holm"] >= d["p"] and d["family_size"] == 3  # three appearance rows per family
    md = (out / "study_differences.md").read_text()
    assert "| test | paper | all | two_step / cma [hist] − giou | 6 |" in md and "fewer is better" in md
    verdicts = (out / "study_verdicts.md").read_text().splitlines()
    assert verdicts[2] == "| Family | Row | crossing | long_occlusion | all |" and len(verdicts) == 4 + 3
    # the figure: a PNG and the CSV of exactly the plotted differences
    png = out / "figures" / "paired_differences.png"
    assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    plotted = list(csv.DictReader(png.with_suffix(".csv").open()))
    assert len(plotted) == len(diffs) and {r["verdict"] for r in plotted} == {d["verdict"] for d in diffs}


def test_quick_study_resumes_without_recomputing(quick_study, capsys):
    out = quick_study
    stamps = {p: p.stat().st_mtime_ns for p in out.glob("cells/*/seed*/*.json")}
    names = ("study_cells.csv", "study_cells.md", "study_differences.md", "figures/paired_differences.png",
             *(f"figures/{f}.{x}" for f in ("fps_vs_map", "map_vs_dim", "domain_gap") for x in ("png", "csv")))
    before = {n: (out / n).read_bytes() for n in names}
    capsys.readouterr()
    assert main(["study", "simulated", "--quick", "--frames", FRAMES, "--out", str(out), "--no-progress"]) == 0
    # 6 simulations + 24 cells + the test crops + the colour histogram's mAP on them + the paper's figures
    # (2 simulations of 30 frames and 9 tasks: crop exports, trainings with their evaluations, the domain part)
    assert "0 task(s) to run, 43 already finished" in capsys.readouterr().out
    assert {p: p.stat().st_mtime_ns for p in stamps} == stamps
    assert {n: (out / n).read_bytes() for n in before} == before


def test_quick_study_process_pool_gives_the_same_numbers(quick_study, tmp_path):
    out = tmp_path / "pool"
    assert main(["study", "simulated", "--quick", "--frames", FRAMES, "--out", str(out), "--workers", "2",
                 "--sim-cache", str(quick_study / "sim"), "--no-progress", "--no-figures"]) == 0
    assert _cells_csv(out) == _cells_csv(quick_study)
    assert (out / "study_differences.csv").read_bytes() == (quick_study / "study_differences.csv").read_bytes()


@pytest.mark.ray
@pytest.mark.xdist_group("ray")  # never beside the cluster of the --address test (make test: --dist loadgroup)
def test_quick_study_on_ray_gives_the_same_numbers(request, tmp_path):
    pytest.importorskip("ray")  # before the shared grid is built: skips at no cost without the study extra
    quick_study = request.getfixturevalue("quick_study")
    out = tmp_path / "ray"
    assert main(["study", "simulated", "--quick", "--frames", FRAMES, "--out", str(out), "--backend", "ray",
                 "--workers", "2", "--sim-cache", str(quick_study / "sim"),
                 "--embed-cache", str(quick_study / "embed-cache"), "--no-progress", "--no-figures"]) == 0
    assert len(list(out.glob("cells/*/seed*/*.json"))) == 24
    assert _cells_csv(out) == _cells_csv(quick_study)
    assert (out / "study_differences.csv").read_bytes() == (quick_study / "study_differences.csv").read_bytes()


def test_study_tables_pair_sequences_and_flip_idsw():
    cfg = load_study_config(None, quick=True, overrides={"scenarios": ["crossing"], "seeds": [1, 2, 3, 4]})
    rows = study_rows(cfg)
    geo, emb = rows[0].row_id, rows[1].row_id
    base_hota = [40.0, 70.0, 55.0, 62.0]  # large spread between sequences, shared by both rows
    cells = {}
    for i, seed in enumerate(cfg.seeds):
        for r in rows:
            better = r.row_id == emb
            cells[("crossing", seed, r.row_id)] = {
                "HOTA": base_hota[i] + (2.0 + 0.1 * i if better else 0.0), "DetA": 50.0, "AssA": 50.0, "MOTA": 50.0,
                "IDSW": 10.0 - (3.0 if better else 0.0) + i, "IDF1": 60.0 - (1.0 + 0.1 * i if better else 0.0),
                "time_ms": 1.0}
            cells[("crossing", seed, r.row_id)]["IDSW_per100"] = 10 * cells[("crossing", seed, r.row_id)]["IDSW"]
    cell_rows, diffs, _ = study_tables(cells, rows, cfg.scenarios, cfg.seeds, resamples=2000)
    by = {(d["row"], d["metric"]): d for d in diffs}
    assert by[(emb, "HOTA")]["diff"] == pytest.approx(2.15) and by[(emb, "HOTA")]["verdict"] == HELPS
    assert by[(emb, "IDSW")]["diff"] == pytest.approx(-3.0) and by[(emb, "IDSW")]["verdict"] == HELPS
    assert by[(emb, "IDF1")]["verdict"] == HURTS
    assert by[(emb, "AssA")]["diff"] == 0.0 and by[(emb, "AssA")]["verdict"] == "no detectable effect"
    md = verdicts_markdown(diffs)
    assert md.splitlines()[2] == ("| paper | emb / cma [hist] | helps: HOTA, IDSW, IDSW / 100 ids; no detectable effect: "
                                  "AssA; hurts: IDF1 |")
    # Holm within the family (the three appearance rows on HOTA): the p-value of the one real difference × 3
    from scipy import stats

    d = [cells[("crossing", s, emb)]["HOTA"] - cells[("crossing", s, geo)]["HOTA"] for s in cfg.seeds]
    assert by[(emb, "HOTA")]["p"] == pytest.approx(stats.ttest_1samp(d, 0.0).pvalue, rel=1e-9)
    assert by[(emb, "HOTA")]["p_holm"] == pytest.approx(min(1.0, 3 * by[(emb, "HOTA")]["p"]), rel=1e-9)
    assert by[(rows[2].row_id, "HOTA")]["p_holm"] == 1.0  # no difference at all
    geo_row = next(c for c in cell_rows if c["row"] == geo)
    assert geo_row["HOTA"] == pytest.approx(sum(base_hota) / 4) and geo_row["n"] == 4
    assert geo_row["HOTA_lo"] < geo_row["HOTA"] < geo_row["HOTA_hi"]
    assert not math.isnan(by[(emb, "HOTA")]["t_lo"]) and by[(emb, "HOTA")]["verdict_raw"] == HELPS


def test_ray_backend_without_ray_is_one_line_before_any_work(tmp_path, capsys, monkeypatch):
    import sys

    monkeypatch.setitem(sys.modules, "ray", None)  # as if Ray were not installed
    out = tmp_path / "o"
    assert main(["study", "simulated", "--quick", "--backend", "ray", "--out", str(out), "--no-progress"]) == 2
    assert 'pip install -e ".[study]"' in capsys.readouterr().err
    assert not out.exists()


def test_the_full_study_config_loads():
    cfg = load_study_config(Path(__file__).resolve().parents[1] / "docs" / "study_full.yaml")
    assert cfg.scenarios == ("crossing", "crowd", "long_occlusion", "robot_moving") and len(cfg.seeds) == 10
    assert [m.label for m in cfg.models] == ["hist", "r18-paper", "r18-strong"]
    assert {m.train["recipe"] for m in cfg.models if m.train} == {"paper", "strong_baseline"}
    assert cfg.tracker == {"emb_threshold": "auto"} and cfg.models[0].calibrate["seeds"] == [200, 201, 202]
    # at least 100 training identities: 3 seeds × 4 scenarios (crossing 15, crowd 34, long_occlusion 8,
    # robot_moving 13 identities per seed, measured) ≈ 210, 80 % of which are trained on
    assert all(len(m.train["seeds"]) * len(m.train["scenarios"]) == 12 for m in cfg.models if m.train)
    assert not any(set(m.train["seeds"]) & set(cfg.seeds) for m in cfg.models if m.train)
    assert len(study_rows(cfg)) == 1 + 3 * 5 * 3  # giou + (emb, wsum, two_step) × (cma, ema, window 1/10/50) × models


def test_summarise_verdicts():
    assert summarise_verdicts({"HOTA": HELPS, "AssA": HELPS, "IDSW": HELPS, "IDF1": HELPS}) == HELPS
    assert summarise_verdicts({"HOTA": HURTS, "IDSW": HELPS}) == "hurts: HOTA; helps: IDSW"


def test_study_config_errors_name_file_and_field(tmp_path, capsys):
    bad = tmp_path / "study.yaml"
    bad.write_text("scenarios: [crossing]\nseeds: [1, 2]\nmodel: resnet18\n")
    assert main(["study", "simulated", "--config", str(bad), "--out", str(tmp_path / "o")]) == 2
    err = capsys.readouterr().err
    assert str(bad) in err and "model" in err
    bad.write_text("scenarios: [crossing, mall]\n")
    with pytest.raises(ValueError, match=r"study.yaml: field scenarios: unknown scenario\(s\) mall"):
        load_study_config(bad)
    bad.write_text("seeds: [1, 2]\nmodels: [{label: r18, model: resnet18, train: {seeds: [2, 3]}}]\n")
    with pytest.raises(ValueError, match=r"field models\[0\].train.seeds: seeds \[2\] are test seeds"):
        load_study_config(bad)
    bad.write_text("tracker: {bogus_gate: 1}\n")
    with pytest.raises(ValueError, match=r"study.yaml: field tracker: unknown tracker parameter\(s\): bogus_gate"):
        load_study_config(bad)
    bad.write_text("tracker: {max_age: 3}\nassociations: [giou, two_step]\nmemories: [ema]\n")
    rows = study_rows(load_study_config(bad, quick=True))
    assert [r.config.max_age for r in rows] == [3, 3] and rows[1].config.memory == "ema"
    bad.write_text("associations: [emb, two_step]\n")
    with pytest.raises(ValueError, match="field associations: must include giou"):
        load_study_config(bad)
    assert not (tmp_path / "o").exists()


# ------------------------------------------------------------------ review fixes: study seams
def test_study_emb_threshold_auto_resolved_per_model_or_refused_at_load(tmp_path):
    """``tracker: {emb_threshold: auto}``: each model row takes its model's calibrated threshold (the cells
    built TrackerConfig with 'auto' unresolved and failed in the worker, after simulating); a model without a
    calibration is an error naming the field when the config is loaded."""
    from reidmot.tracking.tracker import Tracker

    bad = tmp_path / "study.yaml"
    bad.write_text("tracker: {emb_threshold: auto}\nmodels: [{label: hist, model: color_histogram}]\n")
    with pytest.raises(ValueError, match=r"study.yaml: field models\[0\]: hist: emb_threshold auto .*calibration"):
        load_study_config(bad, quick=True)
    w = tmp_path / "w.pt"
    w.write_bytes(b"weights")
    (tmp_path / "w.pt.calibration.json").write_text(json.dumps({"threshold": 0.7}))
    bad.write_text(f"tracker: {{emb_threshold: auto}}\nmodels: [{{label: m, model: resnet18, weights: {w}}}]\n")
    rows = study_rows(load_study_config(bad, quick=True))
    assert [r.config.emb_threshold for r in rows[1:]] == [0.7] * (len(rows) - 1)
    assert rows[0].config.emb_threshold == "auto" and rows[0].config.association == "giou"
    Tracker(rows[0].config)  # geometry only: the threshold is never read, so 'auto' is not refused there
    with pytest.raises(ValueError, match="resolve"):
        Tracker(rows[0].config.replace(association="two_step"))


def test_study_refuses_an_untrained_model_before_simulating(tmp_path, capsys):
    cfg = tmp_path / "study.yaml"
    cfg.write_text("scenarios: [crossing]\nseeds: [100]\nmodels: [{label: r18, model: resnet18}]\n")
    out = tmp_path / "o"
    assert main(["study", "simulated", "--config", str(cfg), "--frames", "5", "--out", str(out), "--no-progress"]) == 2
    assert "untrained appearance model" in capsys.readouterr().err
    assert not (out / "sim").exists() and not (out / "cells").exists()


def test_run_tasks_takes_the_ready_task_of_highest_priority_first(tmp_path):
    """A free slot takes the highest-priority ready task: the training chain is not queued behind the cells."""
    log = tmp_path / "order.txt"
    mk = lambda n, deps=(), p=0: Task(n, _append, {"log": str(log), "name": n}, tuple(deps), priority=p)  # noqa: E731
    run_tasks([mk("cell/a"), mk("cell/b"), mk("sim/train", p=2), mk("train", ["sim/train"], p=1),
               mk("cell/c", ["train"])], progress=False)
    assert log.read_text().split() == ["sim/train", "train", "cell/a", "cell/b", "cell/c"]


def test_study_calibrates_the_models_it_trains_and_cells_use_that_threshold(tmp_path):
    """``emb_threshold: auto`` with a model the study trains (calibrated on its training seeds' held-out
    identities) and an untrained one with ``calibrate:`` (crops of other seeds): each appearance cell runs with
    its own model's threshold, written in the cell."""
    cfg = tmp_path / "study.yaml"
    cfg.write_text(
        "frames: 20\nscenarios: [crowd]\nseeds: [100]\ntracker: {emb_threshold: auto}\n"
        "associations: [giou, two_step]\nmemories: [cma]\nwindows: [10]\nbootstrap: {resamples: 200, seed: 0}\n"
        "models:\n"
        "  - {label: hist, model: color_histogram, calibrate: {scenarios: [crowd], seeds: [300], frames: 20}}\n"
        "  - {label: r18, model: resnet18, dim: 32, train: {scenarios: [crowd], seeds: [300], frames: 20, epochs: 1,"
        " input_size: [32, 16], warmup_epochs: 1, plateau_patience: 2}}\n")
    out = tmp_path / "o"
    assert main(["study", "simulated", "--config", str(cfg), "--out", str(out), "--no-progress"]) == 0
    thresholds = {}
    for label in ("hist", "r18"):
        done = json.loads((out / "models" / label / "done.json").read_text())
        cal = json.loads(Path(done["calibration"]).read_text())
        assert cal["threshold"] == done["threshold"] and cal["false_match_rate"] == 0.01
        thresholds[label] = done["threshold"]
    assert thresholds["hist"] != thresholds["r18"]
    # an interrupted training (done.json not yet written) resumes from last.pt instead of starting again
    last = out / "models" / "r18" / "reid" / "last.pt"
    stamp = last.stat().st_mtime_ns
    (out / "models" / "r18" / "done.json").unlink()
    assert main(["study", "simulated", "--config", str(cfg), "--out", str(out), "--no-progress"]) == 0
    assert last.stat().st_mtime_ns == stamp and json.loads((out / "models" / "r18" / "done.json").read_text())[
        "threshold"] == thresholds["r18"]
    # the trained model: calibrated on the held-out query/gallery identities of its training crops only
    r18_cal = json.loads((out / "models" / "r18" / "calibration.json").read_text())
    held_out = {p.name.split("_")[0] for d in ("query", "bounding_box_test")
                for p in (out / "models" / "r18" / "train_crops" / d).glob("*.jpg")}
    assert r18_cal["identities"] == "held-out validation" and r18_cal["num_identities"] == len(held_out - {"0000"})
    # the training sequence came from the shared sim cache (one simulation, used by both models)
    assert (out / "sim" / "crowd-s300-f20" / "done.json").is_file()
    for label in ("hist", "r18"):
        cell = json.loads((out / "cells" / "crowd" / "seed100" / f"{label}__two_step_cma.json").read_text())
        assert cell["emb_threshold"] == thresholds[label]
    assert json.loads((out / "cells" / "crowd" / "seed100" / "giou.json").read_text())["emb_threshold"] is None
    # each model's mAP on the test sequence's identities (exported once), in the README header
    test_ids = {p.name.split("_")[0] for p in (out / "test_crops" / "query").glob("*.jpg")}
    for label in ("hist", "r18"):
        ev = json.loads((out / "models" / label / "test_reid.json").read_text())
        assert ev["identities"] == len(test_ids) > 2 and 0 < ev["mAP"] <= 1 and ev["num_queries"] >= len(test_ids)
    from reidmot.study.tables import study_header

    runs = json.loads((out / "runs.json").read_text())["runs"]
    header = study_header(load_study_config(cfg), out, runs, 3)
    hist_ev = json.loads((out / "models" / "hist" / "test_reid.json").read_text())
    assert f"mAP {100 * hist_ev['mAP']:.1f}" in header and f"similarity threshold {thresholds['r18']:.3f}" in header


def test_study_calibrate_section_errors(tmp_path):
    bad = tmp_path / "study.yaml"
    bad.write_text("seeds: [1, 2]\nmodels: [{label: h, model: color_histogram, calibrate: {seeds: [2, 3]}}]\n")
    with pytest.raises(ValueError, match=r"field models\[0\].calibrate.seeds: seeds \[2\] are test seeds"):
        load_study_config(bad)
    bad.write_text("seeds: [1]\nmodels: [{label: r, model: resnet18, train: {seeds: [5]}, calibrate: {seeds: [6]}}]\n")
    with pytest.raises(ValueError, match=r"field models\[0\].calibrate: a model the study trains"):
        load_study_config(bad)
    bad.write_text("seeds: [1]\nmodels: [{label: h, model: color_histogram, calibrate: {seeds: [6], fmr: 0.1}}]\n")
    with pytest.raises(ValueError, match=r"field models\[0\].calibrate: unknown key\(s\) fmr"):
        load_study_config(bad)


def _free_port() -> int:
    import socket

    with socket.socket() as sock:
        sock.bind(("127.0.0.1", 0))
        return sock.getsockname()[1]


@pytest.mark.ray
@pytest.mark.xdist_group("ray")
def test_quick_study_on_an_existing_ray_cluster_via_address(request, tmp_path):
    """``--backend ray --address HOST:PORT``: the grid runs on a cluster started beforehand (``ray start
    --head``), which is left running afterwards, with the same numbers as the local grid."""
    import shutil
    import signal
    import subprocess
    import sys
    import time

    pytest.importorskip("ray")
    ray_cli = Path(sys.executable).with_name("ray")
    if not ray_cli.is_file():
        ray_cli = shutil.which("ray")
    if not ray_cli:
        pytest.skip("the ray command is not installed")
    quick_study = request.getfixturevalue("quick_study")
    port = _free_port()
    tmp = Path("/tmp") / f"rt{port}"  # short: Ray's socket paths are limited to 107 characters
    head = subprocess.Popen([str(ray_cli), "start", "--head", "--block", f"--port={port}", "--num-cpus=2",
                             "--include-dashboard=false", "--disable-usage-stats", f"--temp-dir={tmp}"],
                            stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, start_new_session=True)
    try:
        out = tmp_path / "cluster"
        deadline = time.time() + 60
        while True:  # the head needs a few seconds before it takes a driver
            try:
                rc = main(["study", "simulated", "--quick", "--frames", FRAMES, "--out", str(out), "--backend", "ray",
                           "--address", f"127.0.0.1:{port}", "--workers", "2", "--sim-cache", str(quick_study / "sim"),
                           "--no-progress", "--no-figures"])
                break
            except Exception:  # noqa: BLE001 - connection refused while the head starts
                if time.time() > deadline or head.poll() is not None:
                    raise
                time.sleep(2)
        assert rc == 0
        assert head.poll() is None  # the run connected to the cluster and did not shut it down
        # the driver (this process) and the task workers logged into the cluster's own session folder
        logs = tmp / "session_latest" / "logs"
        assert list(logs.glob("python-core-driver-*")) and list(logs.glob("python-core-worker-*"))
        assert _cells_csv(out) == _cells_csv(quick_study)
        assert (out / "study_differences.csv").read_bytes() == (quick_study / "study_differences.csv").read_bytes()
    finally:
        import os

        os.killpg(head.pid, signal.SIGTERM)
        try:
            head.wait(30)
        except subprocess.TimeoutExpired:
            os.killpg(head.pid, signal.SIGKILL)
        shutil.rmtree(tmp, ignore_errors=True)


def test_study_readme_block_written_between_markers_and_stable_on_rerun(quick_study, tmp_path, capsys):
    """``--readme FILE``: the verdicts and the overall paired differences replace the text between the study's
    marker lines (the rest of the file untouched); a rerun from the cache leaves the file byte-identical; a file
    without the markers is refused before any work."""
    readme = tmp_path / "README.md"
    readme.write_text("# title\n\nbefore\n<!-- reidmot study quick: begin -->\nold text\n"
                      "<!-- reidmot study quick: end -->\nafter\n")
    out = tmp_path / "q"
    args = ["study", "simulated", "--quick", "--frames", FRAMES, "--out", str(out), "--sim-cache",
            str(quick_study / "sim"), "--embed-cache", str(quick_study / "embed-cache"), "--no-progress",
            "--no-figures", "--readme", str(readme)]
    assert main(args) == 0
    text = readme.read_text()
    assert text.startswith("# title\n\nbefore\n<!-- reidmot study quick: begin -->\n") and text.endswith(
        "<!-- reidmot study quick: end -->\nafter\n") and "old text" not in text
    diffs = list(csv.DictReader((out / "study_differences.csv").open()))
    overall = [r for r in diffs if r["scenario"] == "all" and r["metric"] == "HOTA"]
    assert len(overall) == 3
    from reidmot.study.tables import _p

    for r in overall:  # each overall HOTA difference, with its raw interval, Holm p and verdict, is in the block
        assert (f"{float(r['diff']):+.2f} [{float(r['lo']):+.2f}, {float(r['hi']):+.2f}] p<sub>Holm</sub> "
                f"{_p(float(r['p_holm']))} **{r['verdict']}**") in text
    assert "| Family | Row | crossing | long_occlusion | all |" in text and "2 scenarios (crossing, long_occlusion)" in text
    runs = json.loads((out / "runs.json").read_text())["runs"]
    assert f"Computed in {runs[0]['wall_s'] / 60:.0f} min of wall time over 1 run(s) ({runs[0]['tasks_run']} tasks" in text
    # the figure is copied beside the README (docs/figures/study-quick/) and linked from the block
    copy = tmp_path / "docs" / "figures" / "study-quick" / "paired_differences.png"
    assert copy.read_bytes() == (out / "figures" / "paired_differences.png").read_bytes()
    assert "![paired_differences](docs/figures/study-quick/paired_differences.png)" in text
    assert main(args) == 0  # rerun: nothing computed, README unchanged
    assert readme.read_text() == text and len(json.loads((out / "runs.json").read_text())["runs"]) == 2
    readme.write_text("no markers\n")
    out2 = tmp_path / "q2"
    capsys.readouterr()
    assert main([*args[:6], str(out2), *args[7:]]) == 2
    assert "needs the lines '<!-- reidmot study quick: begin -->'" in capsys.readouterr().err and not out2.exists()


def test_study_figures_section_wired_and_checked_against_the_test_seeds(tmp_path):
    bad = tmp_path / "study.yaml"
    bad.write_text("seeds: [100, 101]\nfigures: {train: {scenarios: [crowd], seeds: [101], frames: 30},"
                   " test: {scenarios: [crowd], seeds: [100], frames: 30}, zoo: [resnet18]}\n")
    with pytest.raises(ValueError, match=r"study.yaml: field figures.train.seeds: seeds \[101\] are test seeds"):
        load_study_config(bad)
    bad.write_text("figures: {bogus: 1}\n")
    with pytest.raises(ValueError, match=r"study.yaml: field figures.bogus: unknown field"):
        load_study_config(bad)
    assert load_study_config(bad, figures=False).figures is None  # --no-figures: the section is not even read
    full = load_study_config(Path(__file__).resolve().parents[1] / "docs" / "study_full.yaml")
    assert len(full.figures["zoo"]) == 9 and full.figures["dims"]["values"] == [128, 256, 512, 1024, 2048]
    from reidmot.study.plan import build_study_tasks

    tasks, _, _ = build_study_tasks(load_study_config(quick=True, overrides={"frames": 10}), tmp_path / "o")
    sims = {t.name: t.spec["root"] for t in tasks if t.name.startswith("sim/")}
    crops = {t.name: t for t in tasks if t.name.startswith("figs/crops/")}
    # the figures' simulations are the study's own tasks (frames in the name when they differ from the study's)
    assert crops["figs/crops/train"].deps == ("sim/crowd/200/f30",) and crops["figs/crops/test"].deps == (
        "sim/crossing/100/f30",)
    assert sims["sim/crowd/200/f30"].endswith("crowd-s200-f30") and sims["sim/crossing/100"].endswith("crossing-s100-f10")
    tasks, _, _ = build_study_tasks(load_study_config(quick=True), tmp_path / "o")
    # same frames: the figures' test sequence IS the study's test simulation (one task, one root)
    assert [t.name for t in tasks].count("sim/crossing/100") == 1 and not any(t.name.endswith("/f30") for t in tasks)


def test_a_task_with_a_finished_result_of_the_same_key_does_no_work(tmp_path):
    """A task submitted although its result exists (e.g. by another driver) returns the stored record; a result
    of another key (or a torn file) is redone."""
    from reidmot.study.engine import finished_result
    from reidmot.study.tasks import export_crops_task

    out = tmp_path / "crops"
    out.mkdir()
    (out / "done.json").write_text(json.dumps({"key": "k1", "counts": {"query": 3}}))
    spec = {"out": str(out), "key": "k1", "roots": [str(tmp_path / "no-such-simulation")], "test_fraction": 0.5}
    assert export_crops_task(spec) == {"key": "k1", "counts": {"query": 3}}  # no export attempted
    with pytest.raises(FileNotFoundError, match="no-such-simulation"):
        export_crops_task({**spec, "key": "k2"})
    from reidmot.study.tasks import direct_eval_task, kitti_crops_task, train_point_task

    for task in (kitti_crops_task, train_point_task, direct_eval_task):  # the figures' tasks: the same rule
        assert task({"out": str(out), "key": "k1"}) == {"key": "k1", "counts": {"query": 3}}
    (out / "done.json").write_text('{"key": "k1", "cou')
    assert finished_result(out / "done.json", "k1") is None
