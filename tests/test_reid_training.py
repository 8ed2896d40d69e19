"""Training pieces: batch-hard triplet loss, P×K sampler, LR schedule, checkpoint/resume, and a short CPU run
that must lower the loss and beat both the untrained network and the colour histogram on held-out identities."""

from __future__ import annotations

import csv

import numpy as np
import pytest

torch = pytest.importorskip("torch")

from reidmot.data.market1501 import Market1501  # noqa: E402
from reidmot.reid.embedder import ColorHistogramEmbedder, TorchEmbedder  # noqa: E402
from reidmot.reid.evaluation import evaluate_embedder  # noqa: E402
from reidmot.reid.losses import batch_hard_triplet_loss, pairwise_euclidean  # noqa: E402
from reidmot.reid.models import build_model, model_from_checkpoint  # noqa: E402
from reidmot.reid.samplers import PKBatchSampler  # noqa: E402
from reidmot.reid.synthetic import write_synthetic_market  # noqa: E402
from reidmot.reid.training import PRESETS, LRSchedule, TrainConfig, train  # noqa: E402


def test_batch_hard_triplet_matches_brute_force():
    g = torch.Generator().manual_seed(0)
    x = torch.nn.functional.normalize(torch.randn(12, 8, generator=g), dim=1)
    y = torch.tensor([0, 0, 0, 1, 1, 1, 2, 2, 3, 3, 3, 4])  # id 4 has no positive: excluded
    d = torch.cdist(x, x)
    assert torch.allclose(pairwise_euclidean(x), d, atol=1e-3)  # sqrt of rounding error at d=0
    terms = []
    for i in range(12):
        pos = [d[i, j] for j in range(12) if j != i and y[j] == y[i]]
        neg = [d[i, j] for j in range(12) if y[j] != y[i]]
        if pos:
            terms.append(max(0.0, float(max(pos) - min(neg) + 1.0)))
    assert float(batch_hard_triplet_loss(x, y, margin=1.0)) == pytest.approx(np.mean(terms), abs=1e-5)
    assert float(batch_hard_triplet_loss(x, torch.zeros(12, dtype=torch.long))) == 0.0  # no negatives


def test_pk_sampler():
    labels = np.repeat(np.arange(10), [2, 3, 4, 5, 6, 8, 1, 4, 4, 12])
    s = PKBatchSampler(labels, batch_size=16, num_instances=4, seed=3)
    batches = list(s)
    assert len(batches) == len(s) > 0
    draws = [d for b in batches for _, d in b]
    assert len(set(draws)) == len(draws)  # unique draw ids seed the augmentation
    for b in batches:
        ids = labels[[i for i, _ in b]]
        assert len(b) == 16 and sorted(np.unique(ids, return_counts=True)[1].tolist()) == [4, 4, 4, 4]
    assert list(PKBatchSampler(labels, 16, 4, seed=3)) == batches  # deterministic
    s.set_epoch(1)
    assert list(s) != batches
    r0 = list(PKBatchSampler(labels, 16, 4, seed=3, rank=0, world_size=2))
    r1 = list(PKBatchSampler(labels, 16, 4, seed=3, rank=1, world_size=2))
    assert len(r0) == len(r1) and r0 == batches[0 : 2 * len(r0) : 2] and r1 == batches[1 : 2 * len(r1) : 2]
    with pytest.raises(ValueError, match="identities"):
        PKBatchSampler(np.zeros(10), 16, 4)
    with pytest.raises(ValueError, match="K"):
        PKBatchSampler(labels, 16, 1)


def test_presets_and_schedules():
    p = TrainConfig.from_preset("paper")
    assert (p.optimizer, p.lr, p.batch_size, p.epochs, p.warmup_epochs, p.scheduler, p.margin) == (
        "adamw", 1e-3, 32, 400, 10, "plateau", 1.0)
    s = TrainConfig.from_preset("strong_baseline", epochs=None, lr=1e-4)
    assert s.optimizer == "adam" and s.lr == 1e-4 and s.epochs == PRESETS["strong_baseline"]["epochs"]
    sched = LRSchedule(TrainConfig.from_preset("strong_baseline"))
    assert sched.lr(0) == pytest.approx(3.5e-5) and sched.lr(10) == pytest.approx(3.5e-4)
    assert sched.lr(45) == pytest.approx(3.5e-5) and sched.lr(80) == pytest.approx(3.5e-6)
    pl = LRSchedule(TrainConfig.from_preset("paper", warmup_epochs=1, plateau_patience=2))
    for e, score in enumerate([0.1, 0.5, 0.5, 0.5, 0.5]):
        pl.observe(e, score)
    assert pl.lr(5) == pytest.approx(1e-4)  # reduced once after 3 epochs without improvement
    with pytest.raises(ValueError, match="unknown training option"):
        TrainConfig.from_preset("paper", colour=1)


@pytest.fixture(scope="module")
def synth(tmp_path_factory):
    return write_synthetic_market(tmp_path_factory.mktemp("synth"), num_train_ids=12, num_test_ids=16,
                                  images_per_id=8, seed=0, size=(48, 24))


def test_checkpoint_and_resume_continue_exactly(synth, tmp_path):
    kw = dict(data=str(synth), model="resnet18", embedding_dim=128, input_size=(32, 16), batch_size=8,
              warmup_epochs=1, max_batches_per_epoch=2, eval_every=0, progress=False)
    full = train(TrainConfig.from_preset("paper", out_dir=str(tmp_path / "a"), epochs=2, **kw))
    train(TrainConfig.from_preset("paper", out_dir=str(tmp_path / "b"), epochs=1, **kw))
    resumed = train(TrainConfig.from_preset("paper", out_dir=str(tmp_path / "b"), epochs=2, **kw), resume=True)
    assert [round(r["loss"], 5) for r in resumed["history"]] == [round(r["loss"], 5) for r in full["history"]]
    with open(tmp_path / "b" / "metrics.csv") as fh:
        rows = list(csv.DictReader(fh))
    assert [r["epoch"] for r in rows] == ["1", "2"]
    m = model_from_checkpoint(tmp_path / "b" / "last.pt", num_classes=0)
    a = model_from_checkpoint(tmp_path / "a" / "last.pt", num_classes=0)
    for (k, v), (_, w) in zip(m.state_dict().items(), a.state_dict().items(), strict=True):
        assert torch.allclose(v.float(), w.float(), atol=1e-5), k
    assert not list((tmp_path / "b").glob("*.tmp"))  # atomic writes leave no temporaries


def test_short_cpu_training_beats_untrained_and_histogram(synth, tmp_path):
    """resnet18, d=128, 48x24 crops, 12 training ids x 8 images, 4 epochs; 16 held-out ids for query/gallery."""
    split = Market1501(synth).split()
    torch.manual_seed(0)
    untrained = evaluate_embedder(TorchEmbedder(build_model("resnet18", 128, input_size=(48, 24))), split.query,
                                  split.gallery, progress=False).mAP
    hist = evaluate_embedder(ColorHistogramEmbedder(), split.query, split.gallery, progress=False).mAP
    cfg = TrainConfig.from_preset("paper", data=str(synth), out_dir=str(tmp_path), model="resnet18",
                                  embedding_dim=128, input_size=(48, 24), epochs=4, warmup_epochs=1,
                                  batch_size=24, augment=False, eval_every=4, val_fraction=0.0, progress=False)
    res = train(cfg)
    losses = [r["loss"] for r in res["history"]]
    trained = res["test"]["mAP"]  # the test split, evaluated once with the selected checkpoint
    assert res["val_identities"] == 0 and res["test"]["checkpoint"].endswith("last.pt")  # no validation: last
    print(f"\nloss {losses[0]:.3f} -> {losses[-1]:.3f}; mAP trained {trained:.3f}, untrained {untrained:.3f}, "
          f"colour histogram {hist:.3f}")
    assert losses[-1] < 0.5 * losses[0]
    assert trained > untrained + 0.05 and trained > hist + 0.05


def test_model_selection_uses_held_out_training_identities_and_test_once(synth, tmp_path, monkeypatch):
    import reidmot.reid.training as T
    from reidmot.reid.training import holdout_validation

    split = Market1501(synth).split()
    tr, q, g, val_pids = holdout_validation(split.train, 0.1, seed=0)
    assert len(val_pids) == 2 and q and g  # 10 % of 12 ids, at least 2
    assert not {s.path for s in tr} & {s.path for s in q + g}
    assert sorted({s.pid for s in tr}) == list(range(10))  # relabelled for the classifier
    assert holdout_validation(split.train, 0.1, seed=0)[3] == val_pids
    assert holdout_validation(split.train, 0.0)[3] == [] and len(holdout_validation(split.train, 0.0)[0]) == len(split.train)
    calls = []
    real = T.evaluate_embedder
    monkeypatch.setattr(T, "evaluate_embedder", lambda e, qq, gg, **k: calls.append({s.path for s in qq + gg})
                        or real(e, qq, gg, **k))
    cfg = TrainConfig.from_preset("paper", data=str(synth), out_dir=str(tmp_path), model="resnet18", embedding_dim=32,
                                  input_size=(32, 16), epochs=2, warmup_epochs=1, batch_size=8,
                                  max_batches_per_epoch=1, augment=False, progress=False)
    res = train(cfg)
    test_paths = {s.path for s in split.query + split.gallery}
    val_paths = {s.path for s in q + g}
    assert [c == val_paths for c in calls] == [True, True, False] and calls[-1] == test_paths
    assert res["test"]["checkpoint"].endswith("best.pt") and (tmp_path / "test_metrics.json").is_file()
