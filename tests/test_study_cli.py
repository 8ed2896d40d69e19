"""End-to-end tests of ``reidmot study grid`` and ``reidmot study simulated``."""

from __future__ import annotations

import json

import pytest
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


@pytest.fixture(scope="session")
def trained_resnet18(tmp_path_factory):
    """A ResNet-18 (d=128, input 32×16) trained for a few P×K batches by the project's own training code on
    synthetic identity crops: tiny, but its BNNeck head is trained (not a random network)."""
    pytest.importorskip("torch")
    from reidmot.reid.synthetic import write_synthetic_market
    from reidmot.reid.training import TrainConfig, train

    tmp = tmp_path_factory.mktemp("trained_r18")
    data = write_synthetic_market(tmp / "data", num_train_ids=4, num_test_ids=2, images_per_id=4, size=(32, 16))
    cfg = TrainConfig.from_preset("paper", data=str(data), out_dir=str(tmp / "run"), model="resnet18",
                                  embedding_dim=128, input_size=(32, 16), batch_size=8, num_instances=4, epochs=1,
                                  warmup_epochs=1, max_batches_per_epoch=2, eval_every=0, augment=False,
                                  progress=False)
    return train(cfg)["last"]


def test_study_paper_table_rows_and_cli(tmp_path, capsys, trained_resnet18):
    pytest.importorskip("torch")
    from reidmot.study.paper_tables import paper_table_rows
    from reidmot.tracking.config import get_preset

    assert len(paper_table_rows(1)) == 10 and len(paper_table_rows(2)) == 13
    assert get_preset("paper_2_step").association == "two_step" and get_preset("paper_2_step").memory == "cma"
    assert get_preset("paper_window_50").window_size == 50 and get_preset("paper_ema").ema_alpha == 0.9
    weights = trained_resnet18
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


def test_study_paper_table_refuses_backbone_only_weights(tmp_path, capsys):
    """Backbone-only weights leave the BNNeck head random: refused before any row runs, unless allowed."""
    torch = pytest.importorskip("torch")
    import torchvision

    weights = tmp_path / "resnet18_backbone.pt"
    torch.save(torchvision.models.resnet18().state_dict(), weights)
    root, det = make_dataset(tmp_path / "kitti", frames=6, people=2, seed=2, miss=0.0)
    out = tmp_path / "t1"
    args = ["study", "paper-table", "--table", "1", "--kitti-root", str(root), "--detections", str(det),
            "--split", "0000", "--weights", f"resnet18={weights}", "--out", str(out)]
    assert main(args) == 2
    err = capsys.readouterr().err
    assert "untrained appearance model" in err and "backbone-only" in err and len(err.strip().splitlines()) == 1
    assert not out.exists() or not any(out.iterdir())  # refused before the geometry row ran
