"""End-to-end tests of ``reidmot study grid`` and ``reidmot study simulated``."""

from __future__ import annotations

import json

from helpers_synth import make_dataset
from test_appearance_pipeline import paint_images

from reidmot.cli import main


def test_study_grid_on_synthetic_layout(tmp_path, capsys):
    root, det = make_dataset(tmp_path / "kitti", frames=25, people=3, seed=2, miss=0.1)
    paint_images(root, frames=25)
    out = tmp_path / "grid"
    rc = main(["study", "grid", "--kitti-root", str(root), "--detections", str(det), "--split", "0000",
               "--preset", "paper", "--assoc", "giou,emb,two_step", "--memory", "cma,window", "--window", "1,5",
               "--reid-model", "color_histogram", "--out", str(out)])
    assert rc == 0
    rows = json.loads((out / "table.json").read_text())
    assert [r["label"] for r in rows] == ["giou (geometry only)", "emb / cma", "emb / window N=1", "emb / window N=5",
                                          "two_step / cma", "two_step / window N=1", "two_step / window N=5"]
    assert all(0 <= r["HOTA"] <= 100 and r["time_ms"] > 0 for r in rows)
    assert (out / "table.md").read_text().startswith("| Assoc.")
    assert "two_step / cma" in capsys.readouterr().out


def test_study_simulated_with_colour_histogram(tmp_path, capsys):
    out = tmp_path / "study"
    rc = main(["study", "simulated", "--out", str(out), "--frames", "15", "--test-seeds", "5",
               "--reid-model", "color_histogram", "--memory", "ema", "--window", "1"])
    assert rc == 0
    rows = json.loads((out / "grid" / "table.json").read_text())
    assert {r["label"] for r in rows} == {"giou (geometry only)", "emb / ema", "wsum / ema", "two_step / ema"}
    assert "long_occlusion" in capsys.readouterr().out


def test_study_paper_table_rows_and_cli(tmp_path, capsys):
    import pytest

    torch = pytest.importorskip("torch")
    import torchvision

    from reidmot.study.paper_tables import paper_table_rows
    from reidmot.tracking.config import get_preset

    assert len(paper_table_rows(1)) == 10 and len(paper_table_rows(2)) == 13
    assert get_preset("paper_2_step").association == "two_step" and get_preset("paper_2_step").memory == "cma"
    assert get_preset("paper_window_50").window_size == 50 and get_preset("paper_ema").ema_alpha == 0.9
    torch.manual_seed(0)
    weights = tmp_path / "resnet18_backbone.pt"
    torch.save(torchvision.models.resnet18().state_dict(), weights)
    root, det = make_dataset(tmp_path / "kitti", frames=12, people=2, seed=2, miss=0.0)
    paint_images(root, frames=12)
    out = tmp_path / "t1"
    rc = main(["study", "paper-table", "--table", "1", "--kitti-root", str(root), "--detections", str(det),
               "--split", "0000", "--weights", f"resnet18={weights}", "--out", str(out)])
    assert rc == 0
    rows = json.loads((out / "table.json").read_text())
    assert [r["label"] for r in rows] == ["-- / giou", "ResNet18 / 2d_emb", "ResNet18 / w_sum", "ResNet18 / 2_step"]
    text = capsys.readouterr().out
    assert "skipped (no weights given): MGN(MN3s) / paper_2d_emb" in text
