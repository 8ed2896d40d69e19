"""The paper's ReID figures (reidmot.study.paper_figures): config validation, the quick figure tasks through the
engine, byte-identical reruns, the Pareto front, the domain part skipped when weights are absent."""

from __future__ import annotations

import copy
import csv
import hashlib
import warnings
from pathlib import Path

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from reidmot.reid.bench import pareto_front
from reidmot.study.figure_config import QUICK_FIGURES, TORCHREID_REFERENCE_MAP, load_figures_config
from reidmot.study.paper_figures import write_paper_figures
from reidmot.study.plan import build_figure_tasks


def _sim_name(sc, seed, frames):
    return f"sim/{sc}/{seed}/{frames}"


def _run_figures(cfg, out: Path):
    from reidmot.study.engine import Task, run_tasks
    from reidmot.study.tasks import simulate_task

    tasks, finished, info = build_figure_tasks(cfg, out, out / "sim", _sim_name)
    sims = [Task(_sim_name(sc, seed, f), simulate_task,
                 {"root": str(out / "sim" / f"{sc}-s{seed}-f{f}"), "scenario": sc, "seed": seed, "frames": f})
            for sc, seed, f in info["needs_sims"]]
    run_tasks(sims + tasks, backend="local", workers=1, already_done=finished, progress=False)
    return tasks, finished, info, write_paper_figures(cfg, out, log=lambda s: None)


def _read_csv(path):
    with open(path, newline="") as fh:
        return list(csv.DictReader(fh))


def _digests(folder: Path):
    return {p.name: hashlib.sha256(p.read_bytes()).hexdigest() for p in sorted(folder.glob("*.png"))
            + sorted(folder.glob("*.csv"))}


# ------------------------------------------------------------------------------------------- validation


@pytest.mark.parametrize(
    ("change", "field"),
    [
        (lambda d: d.update(colour="red"), "figures.colour"),
        (lambda d: d["train"].update(scenarios=["nowhere"]), "figures.train.scenarios"),
        (lambda d: d["train"].update(seeds=[1, 1]), "figures.train.seeds"),
        (lambda d: d["test"].update(frames=1), "figures.test.frames"),
        (lambda d: d["test"].update(seeds=[200]), "figures.train.seeds"),  # a training seed used as a test seed
        (lambda d: d.update(recipe="magic"), "figures.recipe"),
        (lambda d: d.update(epochs=0), "figures.epochs"),
        (lambda d: d.update(input_size=[64]), "figures.input_size"),
        (lambda d: d.update(zoo=["alexnet"]), "figures.zoo"),
        (lambda d: d["dims"].update(values=[100]), "figures.dims.values"),
        (lambda d: d["dims"].update(models=["alexnet"]), "figures.dims.models"),
        (lambda d: d.update(zoo=[], dims={"models": [], "values": []}), "figures.zoo"),
        (lambda d: d["domain"].update(weights={"duke": "x.pt"}), "figures.domain.weights"),
        (lambda d: d["domain"].update(finetune_epochs=-1), "figures.domain.finetune_epochs"),
        (lambda d: d["fps"].update(backends=["tensorrt"]), "figures.fps.backends"),
        (lambda d: d["fps"].update(threads=0), "figures.fps.threads"),
    ],
)
def test_config_errors_name_the_file_and_field(change, field):
    doc = copy.deepcopy(QUICK_FIGURES)
    change(doc)
    with pytest.raises(ValueError) as err:
        load_figures_config(doc, "study.yaml")
    msg = str(err.value)
    assert msg.startswith(f"study.yaml: field {field}:"), msg
    assert "\n" not in msg


def test_config_defaults_and_none():
    assert load_figures_config(None, "x.yaml") is None
    cfg = load_figures_config({"train": QUICK_FIGURES["train"], "test": QUICK_FIGURES["test"], "zoo": ["resnet18"]},
                              "x.yaml")
    assert cfg["recipe"] == "paper" and cfg["epochs"] == 3 and cfg["input_size"] == [64, 32]
    assert cfg["fps"] == {"backends": ["torch", "onnxruntime"], "threads": 1, "batch": 1, "iters": 20}
    assert cfg["domain"]["weights"] == {"market": None, "msmt17": None}


def test_published_reference_values_are_torchreid_model_zoo():
    # Torchreid MODEL_ZOO.md, same-domain ReID, osnet_x0_25: market1501 91.2 (75.0), msmt17 61.4 (29.5)
    assert TORCHREID_REFERENCE_MAP == {"market": 0.750, "msmt17": 0.295}


# ------------------------------------------------------------------------------------------ Pareto front


def _front_reference(points):
    """Brute force, formulated differently: i is on the front iff every point with a larger x has a smaller y and
    every other point with the same x has a y no larger."""
    front = []
    for i, (x, y) in enumerate(points):
        ok = all((x2 > x and y2 < y) or x2 < x or (x2 == x and y2 <= y)
                 for j, (x2, y2) in enumerate(points) if j != i)
        if ok:
            front.append(i)
    return front


@settings(max_examples=300, deadline=None)
@given(st.lists(st.tuples(st.integers(0, 6), st.integers(0, 6)), min_size=1, max_size=12))
def test_pareto_front_matches_brute_force(points):
    pts = [(float(x), float(y)) for x, y in points]
    front = pareto_front(pts)
    assert sorted(front) == _front_reference(pts)
    xs = [pts[i][0] for i in front]
    assert xs == sorted(xs)


# ------------------------------------------------------------------------------------ domain weights absent


def test_domain_part_skipped_with_one_warning(tmp_path):
    doc = copy.deepcopy(QUICK_FIGURES)
    missing = tmp_path / "no_such_weights.pt"
    doc["domain"]["weights"] = {"market": str(missing)}
    cfg = load_figures_config(doc, "quick")
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        tasks, finished, info = build_figure_tasks(cfg, tmp_path, tmp_path / "sim", _sim_name)
    msgs = [str(w.message) for w in caught if "domain" in str(w.message)]
    assert len(msgs) == 1 and str(missing) in msgs[0]
    names = {t.name for t in tasks}
    assert not any(n.startswith("figs/domain/") for n in names)
    assert {"figs/train/resnet18-d128", "figs/train/resnet18-d256", "figs/train/mobilenet_v3_small-d128",
            "figs/train/mobilenet_v3_small-d256", "figs/crops/train", "figs/crops/test"} <= names
    # no simulation task is made here: the caller adds them under the names given
    assert not any(n.startswith("sim/") for n in names)
    assert sorted(info["needs_sims"]) == [("crossing", 100, 30), ("crowd", 200, 30)]
    crops = next(t for t in tasks if t.name == "figs/crops/train")
    assert crops.deps == ("sim/crowd/200/30",) and crops.spec["test_fraction"] == 0.2
    assert next(t for t in tasks if t.name == "figs/crops/test").spec["test_fraction"] == 0.99


# ---------------------------------------------------------------------------------- end to end (quick)


@pytest.fixture(scope="module")
def quick_run(tmp_path_factory):
    out = tmp_path_factory.mktemp("figs")
    cfg = load_figures_config(QUICK_FIGURES, "quick")
    tasks, finished, info, written = _run_figures(cfg, out)
    return cfg, out, tasks, finished, written, _digests(out / "figures")


def test_quick_figures_written_with_expected_rows(quick_run):
    from reidmot.study.figure_config import domain_weights

    cfg, out, tasks, finished, written, _ = quick_run
    fdir = out / "figures"
    assert finished == 0
    assert sorted(p.name for p in written) == sorted(f"{n}.{e}" for n in ("fps_vs_map", "map_vs_dim", "domain_gap")
                                                     for e in ("png", "csv"))
    for p in written:
        assert p.stat().st_size > 0
        if p.suffix == ".png":
            assert p.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    points = [("resnet18", 128), ("mobilenet_v3_small", 128), ("resnet18", 256), ("mobilenet_v3_small", 256)]
    fps = _read_csv(fdir / "fps_vs_map.csv")
    assert sorted((r["backend"], r["model"], int(r["embedding_dim"])) for r in fps) == sorted(
        (b, m, d) for b in ("torch", "onnxruntime") for m, d in points)
    for b in ("torch", "onnxruntime"):
        rows = [r for r in fps if r["backend"] == b]
        pts = [(float(r["fps"]), float(r["sim_mAP"])) for r in rows]
        assert all(x > 0 for x, _ in pts) and all(0 <= y <= 1 for _, y in pts)
        # the CSV's Pareto column is the front of its own (rounded) points
        assert sorted(i for i, r in enumerate(rows) if r["pareto"] == "1") == sorted(pareto_front(pts))
    dims = _read_csv(fdir / "map_vs_dim.csv")
    assert sorted((r["model"], int(r["embedding_dim"])) for r in dims) == sorted(points)
    has_kitti = all(r["kitti_mAP"] != "" for r in dims)
    from reidmot.study.figure_config import kitti_root

    assert has_kitti == (kitti_root() is not None)
    dom = _read_csv(fdir / "domain_gap.csv")
    bars = [r["bar"] for r in dom]
    assert "simulator→simulator" in bars
    assert ("simulator→KITTI" in bars) == has_kitti
    if domain_weights(cfg, warn=lambda m: None):
        ref = next(r for r in dom if r["kind"] == "published")
        assert ref["bar"] == "Market-1501→Market-1501 (published reference)" and float(ref["mAP"]) == 0.75
        assert "Market-1501→simulator" in bars and "fine-tuned (1 ep.)→simulator" in bars
        direct = float(next(r["mAP"] for r in dom if r["bar"] == "Market-1501→simulator"))
        ft = next(r for r in dom if r["bar"] == "fine-tuned (1 ep.)→simulator")
        assert float(ft["delta"]) == pytest.approx(float(ft["mAP"]) - direct, abs=2e-4)
    else:
        assert not any(r["kind"] == "published" for r in dom)


def test_quick_figures_rerun_is_cached_and_byte_identical(quick_run):
    cfg, out, first_tasks, _, _, before = quick_run
    tasks, finished, _ = build_figure_tasks(cfg, out, out / "sim", _sim_name)
    assert tasks == [] and finished == len(first_tasks) >= 6
    fps_json = (out / "figures" / "fps.json").read_bytes()
    write_paper_figures(cfg, out, log=lambda s: None)
    assert (out / "figures" / "fps.json").read_bytes() == fps_json  # not re-timed
    assert _digests(out / "figures") == before
