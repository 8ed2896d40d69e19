"""``make demo`` / ``reidmot demo``: simulate a scene, track it, evaluate it, render a video.

Needs no download and no torch: the simulator writes a KITTI-layout sequence (camera images,
LiDAR scans, ground truth, simulated 3D detections); the geometry-only tracker and the 2-step
cascade with a colour-histogram appearance descriptor track it; TrackEval scores both.
"""

from __future__ import annotations

import time
from pathlib import Path

from reidmot.eval.kitti import format_table
from reidmot.online.appearance import AppearanceSettings, appearance_hook_factory
from reidmot.online.run import RunSettings, evaluate_run, track_run
from reidmot.tracking.config import get_preset

DEMO_KEYS = ("HOTA", "DetA", "AssA", "MOTA", "IDSW", "IDF1")


def run_demo(out: Path, frames: int = 120, seed: int = 0, scenario: str = "long_occlusion",
             preset: str = "default", video: bool = True, images: bool = True, lidar: bool = True,
             rerun=None, from_sensors: bool = False) -> dict:
    """Run the whole demo under ``out``; returns ``{run name: combined metrics}``. Every frame goes through the
    streaming :class:`~reidmot.online.pipeline.Pipeline` (via :func:`track_run`); ``rerun`` (a ``.rrd`` path)
    records the ReID run's frames. ``from_sensors``: the detections come from the shipped pedestrian
    PointPillars on the simulated LiDAR scans (:mod:`reidmot.detection.shipped`; needs onnxruntime, the ``lidar``
    extra, and no torch)
    instead of the simulator's detection noise model."""
    from reidmot.sim import simulate

    out = Path(out)
    rec = None
    if rerun is not None:
        from reidmot.viz import rerun_logger

        rec = rerun_logger(rerun, app_id="reidmot demo")
    t0 = time.perf_counter()
    print(f"[1/4] simulating scenario '{scenario}' ({frames} frames, seed {seed}) → {out / 'sim'}")
    import sys

    sim = simulate(scenario, frames, seed, out / "sim", seq_name="0000", images=images, lidar=lidar,
                   progress=sys.stderr.isatty())
    print(f"      done in {time.perf_counter() - t0:.1f} s")
    settings = RunSettings(kitti_root=str(sim.root), detections=str(sim.root / "detections"),
                           split=str(sim.root / "evaluate_tracking.seqmap.sim"), poses=str(sim.root / "poses"))
    base = get_preset(preset)
    detector = None
    if from_sensors:  # raw LiDAR → the shipped PointPillars (ONNX Runtime when installed) → logit scores
        from dataclasses import replace

        from reidmot.detection.shipped import shipped_detector, shipped_provenance

        detector = shipped_detector(score_format="logit", threads=1)
        settings = replace(settings, detections=None, score_scale="logit")
        print(f"      detector: {detector!r} (the shipped pedestrian PointPillars on the simulated LiDAR scans)")
        # the preset's score threshold is on PointRCNN's logit scale; the detector's own, tuned on its validation
        # seeds, is in its provenance record
        tuned = shipped_provenance().get("tracker", {}).get("output_min_score", "preset")
        if tuned != "preset":
            base = base.replace(output_min_score=tuned)
            print(f"      output_min_score {tuned} (tuned for this detector on its validation seeds, see "
                  f"docs/detection.md)")
    runs = {
        f"{preset}, geometry only (no appearance)": (base.replace(association="giou"), None),
        f"{preset} + appearance (2-step ReID, colour histogram)": (
            base.replace(association="two_step", memory="ema", emb_threshold=0.9),
            appearance_hook_factory(AppearanceSettings(model="color_histogram"), settings),
        ),
    }
    results = {}
    from reidmot.tracking.warmup import warm_up_tracker

    print("[2/4] tracking")
    # warm start: the compiled kernels are loaded (or compiled, on a fresh install) before the first timed frame,
    # so the first run's frame rate is not that of the compiler (it read "geometry only: 9 frames/s" before)
    warm = sum(warm_up_tracker(cfg) for cfg, _ in runs.values())
    print(f"      warm-up (numba kernels loaded/compiled, every tracker stage run once): {warm:.2f} s")
    for i, (name, (cfg, hook)) in enumerate(runs.items()):
        run_dir = out / "runs" / f"run{i}"
        observe = rec.kitti_observer if (rec is not None and i == len(runs) - 1) else None
        timing = track_run(settings, cfg, run_dir, detector=detector, frame_hook_factory=hook, progress=False,
                           log=lambda s: None, frame_observer_factory=observe)
        ms = timing["ms_per_frame"]
        crops = ms.get("project_crop", 0.0) + ms.get("embed", 0.0)
        print(f"      {name}: tracker alone (association, Kalman, life cycle) {timing['tracker_fps']:.0f} frames/s; "
              f"per frame {timing['total_ms_per_frame']:.2f} ms with crops + embedding ({crops:.2f} ms of it)")
        results[name] = run_dir
    if detector is not None:
        t = detector.times.ms_per_scan()
        print(f"      detector per scan ({detector.times.scans} scans, 1 thread): {t['total_ms']:.0f} ms "
              f"(FOV crop + pillars {t['pillarize_ms']:.0f}, network {t['network_ms']:.0f}, "
              f"post-processing {t['postprocess_ms']:.0f})")
    if rec is not None:
        print(f"      rerun recording: {rec.close()}")
    print("[3/4] evaluating (TrackEval, KITTI 2D box, pedestrian)")
    table = {}
    for name, run_dir in results.items():
        m = evaluate_run(run_dir, settings.kitti_root, settings.split)["pedestrian"]["COMBINED"]
        table[name] = m
    print(format_table(table, keys=DEMO_KEYS, title=f"simulated '{scenario}' sequence, {frames} frames"))
    if video:
        from reidmot.viz import render_tracking_video

        print("[4/4] rendering the annotated video")
        for i, name in enumerate(results):
            path = render_tracking_video(sim.root / "training", "0000", results[name] / "data" / "0000.txt",
                                         out / f"demo_run{i}.gif", title=f"run {i}: {name}")
            print(f"      {name}: {path}")
    print(f"demo finished in {time.perf_counter() - t0:.1f} s; everything is under {out}")
    return table
