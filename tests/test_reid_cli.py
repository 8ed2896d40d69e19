"""End-to-end: ``reidmot reid train | eval | export | bench`` (one test per sub-command)."""

from __future__ import annotations

import csv
import json

import pytest

torch = pytest.importorskip("torch")
pytest.importorskip("onnxruntime")

from reidmot.cli import main  # noqa: E402
from reidmot.reid.synthetic import write_synthetic_market  # noqa: E402


@pytest.fixture(scope="module")
def synth(tmp_path_factory):
    return write_synthetic_market(tmp_path_factory.mktemp("cli_synth"), num_train_ids=4, num_test_ids=3,
                                  images_per_id=4, size=(32, 16))


def test_cli_train_and_resume(synth, tmp_path, capsys):
    args = ["reid", "train", "--data", str(synth), "--out", str(tmp_path), "--model", "resnet18", "--dim", "128",
            "--input-size", "32", "16", "--batch-size", "8", "--num-instances", "4", "--warmup-epochs", "1",
            "--max-batches", "1", "--threads", "1", "--quiet"]
    assert main(args + ["--epochs", "1"]) == 0
    assert main(args + ["--epochs", "2", "--resume"]) == 0
    out = capsys.readouterr().out
    assert "trained 2 epochs" in out
    with open(tmp_path / "metrics.csv") as fh:
        rows = list(csv.DictReader(fh))
    assert [r["epoch"] for r in rows] == ["1", "2"] and all(r["val_mAP"] for r in rows)
    assert (tmp_path / "last.pt").is_file() and (tmp_path / "best.pt").is_file()
    # the trained checkpoint evaluates through the same CLI
    assert main(["reid", "eval", "--model", str(tmp_path / "last.pt"), "--data", str(synth), "--quiet",
                 "--threads", "1"]) == 0
    assert "mAP" in capsys.readouterr().out


def test_cli_eval_market_and_kitti(synth, tmp_path, shared_data, capsys):
    res = tmp_path / "results.csv"
    assert main(["reid", "eval", "--model", "color_histogram", "--data", str(synth), "--output",
                 str(tmp_path / "m.json"), "--results-csv", str(res), "--domain", "sim->sim", "--quiet"]) == 0
    m = json.loads((tmp_path / "m.json").read_text())
    assert 0 < m["mAP"] <= 1 and m["num_valid_queries"] > 0
    # Market -> KITTI: the real OSNet Market checkpoint on KITTI-ReID crops of validation sequence 0016
    weights = shared_data / "reid" / "weights" / "osnet_x0_25_market1501.pt"
    kitti = shared_data / "kitti" / "tracking"
    assert main(["reid", "eval", "--model", "osnet_x0_25", "--weights", str(weights), "--data", str(kitti),
                 "--format", "kitti", "--kitti-cache", str(tmp_path / "kr"), "--eval-seqs", "0016",
                 "--results-csv", str(res), "--domain", "market->kitti", "--quiet", "--threads", "1"]) == 0
    with open(res) as fh:
        rows = list(csv.DictReader(fh))
    assert [r["domain"] for r in rows] == ["sim->sim", "market->kitti"]
    assert float(rows[1]["mAP"]) > 0.5 and rows[1]["embedding_dim"] == "512"
    assert main(["reid", "eval", "--model", "color_histogram", "--data", str(kitti), "--format", "kitti"]) == 2


def test_cli_export(tmp_path, capsys):
    out = tmp_path / "m.onnx"
    assert main(["reid", "export", "--model", "osnet_x0_25", "--dim", "128", "--input-size", "64", "32",
                 "--onnx", str(out)]) == 0
    assert out.is_file() and "max |torch - onnx|" in capsys.readouterr().out


def test_cli_bench(tmp_path, capsys):
    maps = tmp_path / "maps.csv"
    maps.write_text("model,embedding_dim,mAP\nosnet_x0_25,128,0.5\nosnet_x0_25,256,0.55\n")
    assert main(["reid", "bench", "--models", "osnet_x0_25", "--dims", "128", "256", "--batches", "1", "2",
                 "--iters", "1", "--warmup", "0", "--threads", "1", "--input-size", "64", "32",
                 "--map-csv", str(maps), "--out", str(tmp_path), "--quiet"]) == 0
    with open(tmp_path / "bench_reid.csv") as fh:
        rows = list(csv.DictReader(fh))
    assert [r["embedding_dim"] for r in rows] == ["128", "256"]
    for r in rows:
        assert int(r["params"]) > 0
        for k in ("torch_fps_b1", "torch_fps_b2", "onnx_fps_b1", "onnx_fps_b2"):
            assert float(r[k]) > 0
    assert (tmp_path / "fps_vs_map.png").stat().st_size > 0 and (tmp_path / "map_vs_dim.png").stat().st_size > 0
    assert main(["reid", "bench", "--models", "alexnet"]) == 2


def test_cli_train_kitti_to_kitti_from_market(shared_data, tmp_path, capsys):
    """KITTI->KITTI fine-tuning from the real Market OSNet checkpoint (crops cut from real KITTI frames)."""
    out = tmp_path / "k2k"
    assert main(["reid", "train", "--data", str(shared_data / "kitti" / "tracking"), "--format", "kitti",
                 "--train-seqs", "0016", "--eval-seqs", "0016", "--out", str(out), "--model", "osnet_x0_25",
                 "--dim", "128", "--init", str(shared_data / "reid" / "weights" / "osnet_x0_25_market1501.pt"),
                 "--batch-size", "8", "--epochs", "1", "--warmup-epochs", "1", "--threads", "1", "--quiet"]) == 0
    assert "train 21 images / 8 ids" in capsys.readouterr().out
    assert len(list((out / "kitti_reid").glob("kitti-reid-*/identities.csv"))) == 1 and (out / "last.pt").is_file()


def test_cli_eval_of_an_untrained_model_is_seeded(synth, tmp_path):
    """The README quotes an untrained ResNet-18 as a baseline: the same command gives the same numbers."""
    def mAP(*extra):
        out = tmp_path / f"m{len(list(tmp_path.iterdir()))}.json"
        assert main(["reid", "eval", "--model", "resnet18", "--dim", "16", "--input-size", "32", "16", "--data",
                     str(synth), "--backend", "torch", "--threads", "1", "--quiet", "--output", str(out),
                     *extra]) == 0
        return json.loads(out.read_text())["mAP"]

    torch.manual_seed(123)
    first = mAP()
    torch.manual_seed(456)  # whatever ran before in the process
    assert mAP() == first
    assert mAP("--seed", "0") == first  # 0 is the default
    assert any(mAP("--seed", str(s)) != first for s in (1, 2, 3))
