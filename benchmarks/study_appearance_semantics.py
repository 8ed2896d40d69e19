"""Measure the appearance-association semantics of issue 10 on the simulator (paired over sequences).

Validation sequences (seeds never used for the README's test table), scenarios long_occlusion and
crowd, a ResNet-18 trained on other simulated sequences (``reidmot study simulated`` step 1):

    PYTHONPATH=src python benchmarks/study_appearance_semantics.py --weights results/study/reid/best.pt \
        --out results/semantics --seeds 300,301,302,303,304,305 --frames 150

Prints the mean per-sequence HOTA / AssA / IDSW of each configuration and the paired differences
(95 % t-intervals) of each choice against its alternative; writes ``comparisons.json``.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

from reidmot.online.appearance import AppearanceSettings
from reidmot.online.run import RunSettings
from reidmot.study.paired import compare, per_sequence_metrics
from reidmot.study.simulated import simulate_sequences
from reidmot.tracking.config import get_preset


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--weights", required=True)
    ap.add_argument("--model", default="resnet18")
    ap.add_argument("--out", required=True)
    ap.add_argument("--scenarios", default="long_occlusion,crowd")
    ap.add_argument("--seeds", default="300,301,302,303,304,305")
    ap.add_argument("--frames", type=int, default=150)
    args = ap.parse_args()
    out = Path(args.out)
    seeds = [int(s) for s in args.seeds.split(",")]
    datasets = {}
    for sc in args.scenarios.split(","):
        root = out / "sim" / sc
        if not (root / "evaluate_tracking.seqmap.sim").is_file():
            simulate_sequences(root, sc, args.frames, seeds, images=True)
        datasets[sc] = RunSettings(kitti_root=str(root), detections=str(root / "detections"),
                                   split=str(root / "evaluate_tracking.seqmap.sim"))
    app = AppearanceSettings(model=args.model, weights=args.weights, cache_dir=str(out / "embed-cache"))
    p = get_preset("paper")
    two = p.replace(association="two_step", memory="cma")
    emb = p.replace(association="emb", memory="cma")
    wsum = p.replace(association="wsum", memory="cma")
    configs = {
        "giou": p,
        "two_step kalman/all": two,
        "two_step reinit/all": two.replace(recovery_update="reinit"),
        "two_step kalman/confirmed": two.replace(recovery_tracks="confirmed"),
        "two_step reinit/confirmed": two.replace(recovery_update="reinit", recovery_tracks="confirmed"),
        "emb kalman/all": emb,
        "emb reinit/all": emb.replace(recovery_update="reinit"),
        "wsum gates default": wsum,
        "wsum + emb gate 0.9": wsum.replace(wsum_emb_gate=0.9),
        "wsum geometry gate off": wsum.replace(wsum_geometry_gate=-1.0),
    }
    res = per_sequence_metrics(datasets, configs, out / "runs", app)
    pairs = [
        ("two_step kalman/all", "two_step reinit/all"),
        ("two_step kalman/confirmed", "two_step reinit/confirmed"),
        ("two_step kalman/all", "two_step kalman/confirmed"),
        ("two_step reinit/all", "two_step reinit/confirmed"),
        ("emb kalman/all", "emb reinit/all"),
        ("wsum gates default", "wsum + emb gate 0.9"),
        ("wsum gates default", "wsum geometry gate off"),
        ("giou", "two_step kalman/all"),
        ("giou", "two_step reinit/confirmed"),
        ("giou", "wsum gates default"),
    ]
    report = {"per_sequence": res, "comparisons": {}}
    for a, b in pairs:
        c = compare(res, a, b)
        report["comparisons"][f"{b} - {a}"] = c
        print(f"{b:28s} − {a:28s} " + "  ".join(
            f"{k} {v['mean']:+6.2f} [{v['lo']:+6.2f}, {v['hi']:+6.2f}]" for k, v in c.items()) + f"  (n={c['HOTA']['n']})")
    (out / "comparisons.json").write_text(json.dumps(report, indent=1))


if __name__ == "__main__":
    main()
