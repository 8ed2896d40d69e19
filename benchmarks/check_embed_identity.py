"""Byte-identity check of the embedding policy "every detection" (issue 20): the same result files as before.

Runs a fixed set of tracking runs with the code found on ``PYTHONPATH`` (or the installed package), each through
the command line (``reidmot track``), and writes every result file under ``--out``; ``--compare REF`` then
compares each ``data/<seq>.txt`` with the same file of a reference folder made by the same script from the code
*before* the change (e.g. ``git archive <commit> src | tar -x -C /tmp/ref`` and
``PYTHONPATH=/tmp/ref/src python benchmarks/check_embed_identity.py --out /tmp/ref/out``).

Runs: KITTI val with the real PointRCNN detections (``default`` preset with the ORB-SLAM3 poses: geometry; and
``two_step``/EMA with OSNet x0.25, whose crops exist on the few frames that have images), and the simulator's
``crowd`` scene (images; 2-step cascade, weighted sum and appearance only, with the colour histogram and with
OSNet x0.25).

    .venv/bin/python benchmarks/check_embed_identity.py --out results/identity --compare /tmp/ref/out
"""

from __future__ import annotations

import argparse
import os
import subprocess
import sys
from pathlib import Path


def runs(shared: Path | None, sim_root: Path) -> dict[str, list[str]]:
    out: dict[str, list[str]] = {}
    osnet = None
    if shared is not None:
        kitti = ["--kitti-root", str(shared / "kitti/tracking"), "--detections",
                 str(shared / "kitti/detections/pointrcnn_Pedestrian"), "--split", "val",
                 "--poses", str(shared / "kitti/poses/orbslam3")]
        out["kitti_default"] = [*kitti, "--preset", "default"]
        w = shared / "reid/weights/osnet_x0_25_market1501.pt"
        if w.is_file():
            osnet = ["--reid-model", "osnet_x0_25", "--reid-weights", str(w), "--reid-backend", "onnx"]
            out["kitti_two_step_osnet"] = [*kitti, "--preset", "default", "--assoc", "two_step", "--memory", "ema",
                                           *osnet]
    sim = ["--kitti-root", str(sim_root), "--detections", str(sim_root / "detections"),
           "--split", str(sim_root / "evaluate_tracking.seqmap.sim")]
    for assoc in ("two_step", "wsum", "emb"):
        for mem in ("cma", "window"):
            out[f"sim_{assoc}_{mem}_hist"] = [*sim, "--preset", "paper", "--assoc", assoc, "--memory", mem,
                                              "--window", "10", "--reid-model", "color_histogram",
                                              "--emb-threshold", "0.8"]
    if osnet is not None:
        out["sim_two_step_osnet"] = [*sim, "--preset", "paper_2_step", *osnet, "--emb-threshold", "0.6"]
    return out


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", required=True)
    ap.add_argument("--frames", type=int, default=80)
    ap.add_argument("--compare", default=None, help="reference output folder of the same script")
    ap.add_argument("--only-compare", action="store_true")
    a = ap.parse_args()
    out = Path(a.out)
    from reidmot.data.shared import shared_data_dir

    shared = shared_data_dir()
    sim_root = out / "sim"
    if not a.only_compare:
        if not (sim_root / "detections" / "0000.txt").is_file():
            subprocess.run([sys.executable, "-m", "reidmot.cli", "sim", "--scenario", "crowd", "--frames",
                            str(a.frames), "--seed", "7", "--no-lidar", "--quiet", "--out", str(sim_root)], check=True)
        for name, args in runs(shared, sim_root).items():
            print(f"run {name}", flush=True)
            subprocess.run([sys.executable, "-m", "reidmot.cli", "track", *args, "--out", str(out / name),
                            "--no-progress"], check=True, env={**os.environ, "REIDMOT_CACHE_DIR": str(out / "cache")})
    if a.compare is None:
        return 0
    ref = Path(a.compare)
    same = differ = 0
    for f in sorted(ref.glob("*/data/*.txt")):
        mine = out / f.relative_to(ref)
        if mine.is_file() and mine.read_bytes() == f.read_bytes():
            same += 1
        else:
            differ += 1
            print(f"DIFFERENT: {mine} vs {f}")
    print(f"{same} result files byte-identical, {differ} different")
    return 0 if differ == 0 and same > 0 else 1


if __name__ == "__main__":
    sys.exit(main())
