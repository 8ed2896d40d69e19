"""The simulator study with the detector in the loop: does the answer to "does appearance help?" change when the
3D detections come from the shipped pedestrian PointPillars on the raw simulated LiDAR instead of the simulator's
detection noise model?

Two families of the same study (``reidmot.study``: its config, rows, tasks, cells, paired statistics and tables,
unchanged), on the same test sequences (same scenarios, seeds, frames, ground truth and camera images):

* ``noise model``: the study as it is (detections from the simulator's detector model);
* ``detector``: the same roots (hard links), their ``detections/0000.txt`` replaced by the shipped detector's
  output on the scans (``reidmot.detection.shipped``, ONNX Runtime, logit scores).

Every test sequence is simulated once, with camera images and LiDAR, under the study's root names and markers;
both families read the same ground truth, images and scans.

Printed (and written to ``OUT/detector_in_loop.md``; ``OUT/detector-tuned_in_loop.md`` with
``--detector-tracker``): each appearance row − the geometry baseline, both families side by side, mean paired
difference and its 95 % interval over the sequences, and the verdicts.

    .venv/bin/python benchmarks/study_detector_in_loop.py --out results/study_detector [--seeds 100-109]
        [--scenarios crossing,long_occlusion] [--frames 30] [--workers 1]
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path


def _seeds(text: str) -> list[int]:
    out: list[int] = []
    for part in text.split(","):
        a, _, b = part.partition("-")
        out.extend(range(int(a), int(b or a) + 1))
    return out


def _name(sc: str, seed: int, frames: int) -> str:
    return f"{sc}-s{seed}-f{frames}"  # the study's simulation root name (reidmot.study.plan)


def simulate_with_lidar(cfg, cache: Path, log=print) -> None:
    """Simulate every test sequence with camera images **and LiDAR** under the study's root names, with the
    study's ``done.json`` markers (so the study keeps these roots instead of simulating without LiDAR)."""
    from reidmot.data.atomic import atomic_write_json
    from reidmot.study.engine import read_json
    from reidmot.study.tasks import simulate_sequences

    for sc in cfg.scenarios:
        for seed in cfg.seeds:
            root = cache / _name(sc, seed, cfg.frames)
            want = {"scenario": sc, "seed": int(seed), "frames": cfg.frames}
            if read_json(root / "done.json") == want and (root / "training" / "velodyne" / "0000").is_dir():
                continue
            t0 = time.perf_counter()
            simulate_sequences(root, sc, cfg.frames, [seed], images=True, lidar=True, progress=False)
            atomic_write_json(root / "done.json", want)
            log(f"  simulated {root.name} in {time.perf_counter() - t0:.0f} s")


def detector_sim_roots(cfg, noise_cache: Path, det_cache: Path, log=print) -> dict:
    """The detector family's roots: each noise-model root hard-linked (same images, labels, scans, marker) with
    ``detections/0000.txt`` replaced by the shipped detector's detections on its scans. Returns per-sequence
    detector timings and detection counts."""
    import os
    import shutil

    from reidmot.data.atomic import atomic_write_json
    from reidmot.data.detections import write_ab3dmot_detections
    from reidmot.data.kitti import KittiTracking
    from reidmot.detection.shipped import shipped_detector

    det = shipped_detector(score_format="logit", threads=1)
    log(f"detector: {det!r}")
    info = {}
    for sc in cfg.scenarios:
        for seed in cfg.seeds:
            name = _name(sc, seed, cfg.frames)
            root, ref = det_cache / name, noise_cache / name
            want = {"scenario": sc, "seed": int(seed), "frames": cfg.frames}
            marker = root / "detector.json"
            if marker.is_file() and json.loads(marker.read_text()).get("want") == want:
                info[name] = json.loads(marker.read_text())
                continue
            if root.exists():
                shutil.rmtree(root)
            shutil.copytree(ref, root, copy_function=os.link)
            target = root / "detections" / "0000.txt"
            target.unlink()  # a hard link to the noise model's file: never written through
            seq = KittiTracking(root).sequence("0000")
            t0 = time.perf_counter()
            dets = det.detect_sequence(seq, range(cfg.frames), progress=False)
            seconds = time.perf_counter() - t0
            write_ab3dmot_detections(target, dets, score_scale="logit")
            rec = {"want": want, "detections": len(dets), "detect_ms_per_scan": 1000 * seconds / cfg.frames}
            atomic_write_json(marker, rec)
            info[name] = rec
            log(f"  {name}: {len(dets)} detections, {rec['detect_ms_per_scan']:.0f} ms/scan")
    return info


def side_by_side(noise: dict, detector: dict) -> str:
    """Markdown: every overall (all-scenario) difference of both families, one line per row and metric."""
    def overall(data):
        return {(d["label"], d["metric"]): d for d in data["differences"] if d["scenario"] in ("all", "ALL", None)
                or d.get("block") == "overall"}

    a, b = overall(noise), overall(detector)
    if not a:  # no pooled row: use every row
        a = {(d["label"], d["scenario"], d["metric"]): d for d in noise["differences"]}
        b = {(d["label"], d["scenario"], d["metric"]): d for d in detector["differences"]}
    lines = ["| row − baseline | metric | noise-model detections: diff [95 % CI] (verdict) | "
             "shipped detector: diff [95 % CI] (verdict) |", "|---|---|---|---|"]
    for key, d in a.items():
        e = b.get(key)
        def cell(r):
            return "–" if r is None else f"{r['diff']:+.2f} [{r['lo']:+.2f}, {r['hi']:+.2f}] ({r['verdict']})"
        label = " / ".join(str(k) for k in key[:-1])
        lines.append(f"| {label} | {key[-1]} | {cell(d)} | {cell(e)} |")
    return "\n".join(lines) + "\n"


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", type=Path, default=Path("results/study_detector"))
    ap.add_argument("--seeds", default="100-109", help="test seeds (the study's: 100-109)")
    ap.add_argument("--scenarios", default="crossing,long_occlusion")
    ap.add_argument("--frames", type=int, default=30)
    ap.add_argument("--workers", type=int, default=1)
    ap.add_argument("--detector-tracker", default=None,
                    help="TrackerConfig fields (JSON) for the detector family only, e.g. '{\"output_min_score\": 0.0}' "
                         "(the shipped detector's tuned threshold: its provenance 'tracker' record); the family is then "
                         "named detector-tuned")
    ap.add_argument("--stage", choices=("all", "noise"), default="all",
                    help="noise: only the noise-model family (needs no detector)")
    a = ap.parse_args()
    from reidmot.study.config import load_study_config
    from reidmot.study.simulated import run_study

    overrides = {"seeds": _seeds(a.seeds), "scenarios": a.scenarios.split(","), "frames": a.frames, "figures": None}
    t0 = time.perf_counter()
    noise_cfg = load_study_config(quick=True, overrides={**overrides, "name": "noise-model"}, figures=False)
    simulate_with_lidar(noise_cfg, a.out / "sim")
    noise = run_study(noise_cfg, a.out / "noise-model", workers=a.workers, sim_cache=a.out / "sim", progress=False)
    print(f"noise-model family: {time.perf_counter() - t0:.0f} s")
    if a.stage == "noise":
        return 0
    t1 = time.perf_counter()
    name, extra = "detector", {}
    if a.detector_tracker:
        name, extra = "detector-tuned", {"tracker": json.loads(a.detector_tracker)}
    det_cfg = load_study_config(quick=True, overrides={**overrides, "name": name, **extra}, figures=False)
    info = detector_sim_roots(det_cfg, a.out / "sim", a.out / "sim-detector")
    detector = run_study(det_cfg, a.out / name, workers=a.workers, sim_cache=a.out / "sim-detector",
                         progress=False)
    print(f"detector family: {time.perf_counter() - t1:.0f} s")
    table = side_by_side(noise, detector)
    ms = [r["detect_ms_per_scan"] for r in info.values()]
    head = (f"Study (quick rows) on {', '.join(overrides['scenarios'])} × seeds {a.seeds} × {a.frames} frames; "
            f"each appearance row − the geometry-only baseline, paired over the sequences; detector "
            f"{sum(ms) / len(ms):.0f} ms/scan (1 thread, mean over sequences)\n\n")
    from reidmot.data.atomic import atomic_write_text

    if extra:
        head = head.replace("; detector", f"; detector family with {a.detector_tracker}; detector")
    atomic_write_text(a.out / f"{name}_in_loop.md", head + table)
    print(head + table)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
