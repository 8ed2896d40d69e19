"""Write the shipped pedestrian detector (src/reidmot/detection/weights/) from a finished training run.

    .venv/bin/python scripts/ship_detector.py --train WORKDIR/train --commit COMMIT \
        [--heldout-eval WORKDIR/heldout_eval.json] [--tune WORKDIR/tune/preset.yaml]

The checkpoint keeps the model weights, the architecture and the training history (no optimiser or scheduler
state: ``optimizer_state`` is ``None``); the provenance JSON beside it records the commands, the seeds, the commit
of the simulator and training code, the file's SHA-256 and, when given, the held-out evaluation.
"""

from __future__ import annotations

import argparse
import hashlib
import io
import json
from pathlib import Path

import torch

from reidmot.data.atomic import atomic_write_bytes, atomic_write_json
from reidmot.detection.shipped import SHIPPED_CHECKPOINT, SHIPPED_NAME, SHIPPED_ONNX, SHIPPED_PROVENANCE

TUNE_COMMAND = (
    "reidmot detect run --data WORKDIR/sim --checkpoint sim-pedestrian --out WORKDIR/valdets --split "
    "0100,0101,0102,0103 --score-format logit --detector-backend torch && reidmot tune --kitti-root WORKDIR/sim "
    "--detections WORKDIR/valdets --split 0100,0101,0102,0103 --poses WORKDIR/sim/poses --preset default "
    "--field output_min_score --values=-1,0,0.5,1,1.5,2 --not-split 0000 --out WORKDIR/tune")
TRAIN_SEEDS = list(range(500, 540))
VALIDATION_SEEDS = list(range(600, 604))
HELDOUT_SEEDS = list(range(610, 626))


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--train", required=True, type=Path, help="the training folder (latest.pth, train_log.json)")
    ap.add_argument("--commit", required=True, help="commit of the simulator and training code the run used")
    ap.add_argument("--heldout-eval", type=Path, default=None, help="detect eval --json of the held-out scans")
    ap.add_argument("--tune", type=Path, default=None,
                    help="reidmot tune's preset.yaml (output_min_score) on the validation seeds' detections")
    a = ap.parse_args()
    ckpt = torch.load(a.train / "latest.pth", map_location="cpu", weights_only=True)
    log = json.loads((a.train / "train_log.json").read_text())
    if log["epochs_done"] != log["epochs"]:
        raise SystemExit(f"{a.train}: training not finished ({log['epochs_done']}/{log['epochs']} epochs)")
    slim = {"model_state": ckpt["model_state"], "optimizer_state": None, "scheduler_state": None,
            "epoch": ckpt["epoch"], "it": ckpt["it"], "reidmot": ckpt["reidmot"]}
    buf = io.BytesIO()
    torch.save(slim, buf)
    data = buf.getvalue()
    atomic_write_bytes(SHIPPED_CHECKPOINT, data)
    from reidmot.detection.checkpoint import config_from_checkpoint, load_weights
    from reidmot.detection.onnx_detector import export_detector_onnx
    from reidmot.detection.pointpillars import PointPillars

    model = PointPillars(config_from_checkpoint(slim))
    load_weights(model, slim)
    graph = export_detector_onnx(model, SHIPPED_ONNX)
    script = Path(__file__).with_name("train_shipped_detector.sh")
    prov = {
        "name": SHIPPED_NAME,
        "file": SHIPPED_CHECKPOINT.name,
        "sha256": hashlib.sha256(data).hexdigest(),
        "bytes": len(data),
        "onnx": {"file": SHIPPED_ONNX.name, "sha256": hashlib.sha256(graph).hexdigest(), "bytes": len(graph),
                 "made_by": "reidmot.detection.onnx_detector.export_detector_onnx (network + box decoding)"},
        "commit": a.commit,
        "command": "scripts/train_shipped_detector.sh WORKDIR  # runs 'reidmot sim' and 'reidmot detect train':\n"
                   + script.read_text(),
        "seeds": {"train": TRAIN_SEEDS, "validation": VALIDATION_SEEDS, "heldout": HELDOUT_SEEDS},
        "data": "40 training sequences x 40 frames (scenarios crossing/crowd/long_occlusion/robot_moving cycled), "
                "every 4th frame: 400 scans; validation 4 x 10 scans; held-out evaluation 16 sequences x 40 frames",
        "model_config": log["model_config"],
        "train_config": log["train_config"],
        "train_seconds": log["train_seconds_this_run"],
        "history": log["history"],
        "validation": json.loads((a.train / "metrics.json").read_text()) if (a.train / "metrics.json").is_file()
        else None,
        "heldout": {"command": "scripts/eval_shipped_detector.sh WORKDIR",
                    "evaluation": json.loads(a.heldout_eval.read_text()) if a.heldout_eval else None},
    }
    if a.tune is not None:  # the tracker's output threshold for this detector (logits), tuned on validation seeds
        import yaml

        tune = yaml.safe_load(a.tune.read_text())["tuned"]
        prov["tracker"] = {"output_min_score": tune["value"], "metric": tune["metric"], "base": tune["base"],
                           "scores": tune["scores"],
                           "tuned_on": "validation seeds 600-603 (sequences 0100-0103 of the training root)",
                           "command": TUNE_COMMAND}
    atomic_write_json(SHIPPED_PROVENANCE, prov)
    print(f"wrote {SHIPPED_CHECKPOINT} ({len(data)} bytes) and {SHIPPED_PROVENANCE}")


if __name__ == "__main__":
    main()
