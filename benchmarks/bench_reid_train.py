"""Short CPU training check: does a small model trained for a few epochs beat the untrained network and the
colour-histogram descriptor on held-out identities?

Data: any Market-1501-layout folder (e.g. the simulator's ``reidmot sim … --reid-crops DIR``), or, with
``--synthetic DIR``, procedural identity crops written there first (:mod:`reidmot.reid.synthetic`).
Prints and (with ``--json``) writes: mAP / rank-1 of the untrained model, the colour histogram and the trained
model, and the per-epoch training loss.

    .venv/bin/reidmot sim --scenario crowd --frames 120 --seed 3 --out /tmp/simr --no-lidar --reid-crops /tmp/simr_reid
    .venv/bin/python benchmarks/bench_reid_train.py --data /tmp/simr_reid --epochs 10 --json /tmp/train_check.json
"""

from __future__ import annotations

import argparse
import json
import time

import torch

from reidmot.data.atomic import atomic_write_json
from reidmot.data.market1501 import Market1501
from reidmot.reid.embedder import ColorHistogramEmbedder, TorchEmbedder
from reidmot.reid.evaluation import evaluate_embedder
from reidmot.reid.models import build_model
from reidmot.reid.synthetic import write_synthetic_market
from reidmot.reid.training import TrainConfig, train


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--data", help="Market-1501-layout folder (train + query + gallery)")
    ap.add_argument("--synthetic", help="write procedural identities here and use them")
    ap.add_argument("--model", default="resnet18")
    ap.add_argument("--dim", type=int, default=128)
    ap.add_argument("--input-size", nargs=2, type=int, default=[64, 32])
    ap.add_argument("--epochs", type=int, default=10)
    ap.add_argument("--batch-size", type=int, default=32)
    ap.add_argument("--preset", default="paper")
    ap.add_argument("--augment", action="store_true", help="flip/pad-crop/erasing (slower to converge)")
    ap.add_argument("--threads", type=int, default=1)
    ap.add_argument("--out", default="/tmp/reid_train_check")
    ap.add_argument("--json")
    a = ap.parse_args()
    torch.set_num_threads(a.threads)
    data = a.data
    if a.synthetic:
        data = str(write_synthetic_market(a.synthetic, num_train_ids=32, num_test_ids=16, images_per_id=10,
                                          size=tuple(a.input_size)))
    if not data:
        ap.error("give --data or --synthetic")
    split = Market1501(data).split()
    size = tuple(a.input_size)
    torch.manual_seed(0)
    untrained = evaluate_embedder(TorchEmbedder(build_model(a.model, a.dim, input_size=size)), split.query,
                                  split.gallery, progress=False)
    hist = evaluate_embedder(ColorHistogramEmbedder(), split.query, split.gallery, progress=False)
    cfg = TrainConfig.from_preset(a.preset, data=data, out_dir=a.out, model=a.model, embedding_dim=a.dim,
                                  input_size=size, epochs=a.epochs, warmup_epochs=min(10, max(1, a.epochs // 5)),
                                  batch_size=a.batch_size, augment=a.augment, eval_every=a.epochs, progress=False)
    t0 = time.perf_counter()
    res = train(cfg)
    wall = time.perf_counter() - t0
    last = res["history"][-1]
    out = {
        "data": data, "split": split.summary(), "model": a.model, "embedding_dim": a.dim, "input_size": list(size),
        "epochs": a.epochs, "preset": a.preset, "augment": a.augment, "train_seconds": round(wall, 1),
        "loss": [round(r["loss"], 4) for r in res["history"]],
        "mAP": {"untrained": untrained.mAP, "color_histogram": hist.mAP, "trained": last["mAP"]},
        "rank1": {"untrained": untrained.rank(1), "color_histogram": hist.rank(1), "trained": last["rank1"]},
    }
    print(json.dumps(out, indent=2))
    if a.json:
        atomic_write_json(a.json, out)


if __name__ == "__main__":
    main()
