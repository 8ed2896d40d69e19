"""Track whole KITTI-layout datasets and evaluate them.

Results folder (one per run)::

    <out>/config.yaml     the exact TrackerConfig and run settings
    <out>/data/<seq>.txt  KITTI tracking rows (what TrackEval reads)
    <out>/timing.json     per-stage ms/frame and the tracker's frames/s (file I/O excluded)
    <out>/metrics.json    per sequence and combined (after evaluation)
    <out>/metrics.csv

Everything is written atomically; with ``resume`` a sequence whose result file was written under
the same configuration is not tracked again.
"""

from __future__ import annotations

import hashlib
import json
import time
import warnings
from collections.abc import Callable
from dataclasses import asdict, dataclass, field
from pathlib import Path

import numpy as np
import yaml

from reidmot.data.atomic import atomic_write_json, atomic_write_text
from reidmot.data.detections import SequenceDetections, read_detections
from reidmot.data.kitti import KittiTracking, Sequence, read_poses, read_seqmap
from reidmot.data.results import (
    drop_rows_without_box2d,
    filter_by_mean_score,
    rows_from_tracks,
    write_tracking_results,
)
from reidmot.tracking.config import TrackerConfig
from reidmot.tracking.tracker import Tracker


@dataclass
class RunSettings:
    """What to track: data locations and options beyond the tracker's own configuration.

    Attributes:
        kitti_root: KITTI tracking root (holding ``training/``) or a split folder.
        detections: folder with one detection file per sequence (AB3DMOT or KITTI+score format),
            or ``None`` when a detector object is given to :func:`track_run`.
        split: split name (``val``, ``train``…), seqmap path or comma-separated sequence list.
        classes: detection classes to keep.
        min_score: drop detections below this score when reading (``None``: keep all).
        poses: folder with per-sequence pose files (``<seq>.txt``, 3×4 per line) for ego-motion.
    """

    kitti_root: str
    detections: str | None
    split: str = "val"
    classes: tuple[str, ...] = ("Pedestrian",)
    min_score: float | None = None
    poses: str | None = None
    extra: dict = field(default_factory=dict)


@dataclass
class SequenceOutput:
    rows: list
    num_frames: int
    tracker_seconds: float
    stage_seconds: dict
    num_detections: int


def sequence_lengths(kitti: KittiTracking, split: str) -> dict[str, int]:
    """``{seq: number of frames}`` for a split; a seqmap's ``end`` column wins when present."""
    seqs = kitti.split(split)
    seqmap = kitti.seqmap(split)
    lengths = {s: end for s, (_, end) in read_seqmap(seqmap).items()} if seqmap is not None else {}
    out = {}
    for s in seqs:
        seq = kitti.sequence(s)
        out[seq.name] = lengths.get(seq.name) or seq.num_frames()
    return out


def track_sequence(
    seq: Sequence,
    detections: SequenceDetections,
    config: TrackerConfig,
    num_frames: int,
    poses: np.ndarray | None = None,
    frame_hook: Callable | None = None,
    progress: bool = False,
) -> SequenceOutput:
    """Run a fresh :class:`Tracker` over frames ``0 … num_frames−1`` of one sequence.

    ``frame_hook(frame, detections) -> detections`` may attach embeddings (appearance pipeline);
    its time is not counted as tracker time.
    """
    if detections.max_frame >= num_frames:
        raise ValueError(
            f"{detections.path}: detections reach frame {detections.max_frame} but sequence {seq.name} "
            f"has {num_frames} frames (0…{num_frames - 1})"
        )
    P2, image_size = None, None
    if config.box2d_source != "detection":
        P2 = seq.calibration().P2
        image_size = _image_size(seq)
    tracker = Tracker(config, P2=P2, image_size=image_size)
    rows = []
    t_total = 0.0
    frames = range(num_frames)
    if progress:
        from tqdm import tqdm

        frames = tqdm(frames, desc=f"track {seq.name}", unit="frame", leave=False)
    for f in frames:
        dets = detections[f]
        if frame_hook is not None:
            dets = frame_hook(f, dets)
        pose = poses[f] if (poses is not None and f < len(poses)) else None
        t0 = time.perf_counter()
        tracks = tracker.update(dets, pose=pose)
        t_total += time.perf_counter() - t0
        rows.extend(rows_from_tracks(f, tracks))
    rows = filter_by_mean_score(rows, config.post_min_mean_score)
    rows = drop_rows_without_box2d(rows)
    return SequenceOutput(rows, num_frames, t_total, dict(tracker.stage_seconds), len(detections))


def _image_size(seq: Sequence):
    """``(width, height)`` of the sequence's images if any is present, else KITTI's 1242×375."""
    d = seq.root / "image_02" / seq.name
    if d.is_dir():
        for p in sorted(d.iterdir()):
            if p.suffix.lower() in (".png", ".jpg"):
                from PIL import Image

                with Image.open(p) as im:
                    return im.size
    return (1242, 375)


def _config_digest(config: TrackerConfig, settings: RunSettings) -> str:
    blob = json.dumps({"tracker": config.to_dict(), "run": asdict(settings)}, sort_keys=True, default=str)
    return hashlib.sha256(blob.encode()).hexdigest()[:16]


def track_run(
    settings: RunSettings,
    config: TrackerConfig,
    out_dir,
    detector=None,
    frame_hook_factory: Callable | None = None,
    resume: bool = False,
    progress: bool = True,
    log: Callable[[str], None] = print,
) -> dict:
    """Track every sequence of the split and write the results folder. Returns the timing summary.

    Args:
        detector: optional object with ``detect_sequence(seq, frames) -> SequenceDetections``
            (e.g. PointPillars) used instead of detection files.
        frame_hook_factory: optional ``f(seq, detections, num_frames) -> frame_hook`` (see
            :func:`track_sequence`); a hook with a ``stage_seconds`` dict (e.g. the appearance branch's
            projection/cropping and embedding times) has it added to the sequence's timing.
    """
    out = Path(out_dir)
    kitti = KittiTracking(settings.kitti_root)
    lengths = sequence_lengths(kitti, settings.split)
    digest = _config_digest(config, settings)
    state_path = out / "state.json"
    done: dict = {}
    if resume and state_path.is_file():
        state = json.loads(state_path.read_text())
        if state.get("digest") == digest:
            done = state.get("sequences", {})
        else:
            log(f"resume: {out} was written with another configuration; tracking all sequences again")
    out.mkdir(parents=True, exist_ok=True)
    atomic_write_text(out / "config.yaml", yaml.safe_dump(
        {"tracker": config.to_dict(), "run": asdict(settings), "digest": digest}, sort_keys=False))
    seq_iter = list(lengths.items())
    if progress:
        from tqdm import tqdm

        seq_iter = tqdm(seq_iter, desc="sequences", unit="seq")
    per_seq = dict(done)
    warned_no_poses = False
    for name, n in seq_iter:
        inputs = _input_stamp(settings, name)
        if name in done and done[name].get("inputs") == inputs and (out / "data" / f"{name}.txt").is_file():
            continue
        seq = kitti.sequence(name)
        detect_seconds = None
        if detector is not None:
            t_det = time.perf_counter()
            dets = detector.detect_sequence(seq, range(n))
            detect_seconds = time.perf_counter() - t_det  # end-to-end timing includes the detector
        else:
            if settings.detections is None:
                raise ValueError("no detections folder and no detector given")
            det_path = Path(settings.detections) / f"{name}.txt"
            dets = read_detections(det_path, classes=settings.classes, min_score=settings.min_score, max_frame=n - 1)
        poses = None
        if config.ego_motion and settings.poses is None:
            if not warned_no_poses:
                warnings.warn(f"preset {config.name!r} compensates ego-motion but no poses folder was given "
                              "(--poses DIR): tracking in the camera frame", stacklevel=2)
                log(f"warning: no --poses: ego-motion compensation of preset {config.name!r} is off")
                warned_no_poses = True
        elif config.ego_motion:
            pose_file = Path(settings.poses) / f"{name}.txt"
            if not pose_file.is_file():
                raise FileNotFoundError(f"pose file not found: {pose_file}")
            poses = read_poses(pose_file)
            if len(poses) < n:
                raise ValueError(f"{pose_file}: {len(poses)} poses for the {n} frames of sequence {name} "
                                 "(ego-motion compensation needs one pose per frame)")
        hook = frame_hook_factory(seq, dets, n) if frame_hook_factory is not None else None
        res = track_sequence(seq, dets, config, n, poses=poses, frame_hook=hook, progress=progress)
        stage_seconds = dict(res.stage_seconds)
        if detect_seconds is not None:
            stage_seconds["detect"] = detect_seconds
        extra_info = {}
        if hook is not None and hasattr(hook, "stage_seconds"):
            stage_seconds.update(hook.stage_seconds)
            extra_info = dict(getattr(hook, "info", {}))
        write_tracking_results(out / "data" / f"{name}.txt", res.rows)
        per_seq[name] = {
            "frames": n, "detections": res.num_detections, "tracker_seconds": res.tracker_seconds,
            "stage_seconds": stage_seconds, "rows": len(res.rows), "inputs": inputs,
            **({"appearance": extra_info} if extra_info else {}),
        }
        atomic_write_json(state_path, {"digest": digest, "sequences": per_seq})
    timing = summarise_timing(per_seq)
    atomic_write_json(out / "timing.json", timing)
    return timing


def _input_stamp(settings: RunSettings, name: str) -> list:
    """Size and modification time of a sequence's detection and pose files: a resumed run re-tracks a
    sequence whose inputs changed since it was written."""
    stamp = []
    for folder in (settings.detections, settings.poses):
        p = Path(folder) / f"{name}.txt" if folder else None
        if p is not None and p.is_file():
            st = p.stat()
            stamp.append([str(p), st.st_size, st.st_mtime_ns])
    return stamp


def summarise_timing(per_seq: dict) -> dict:
    frames = sum(v["frames"] for v in per_seq.values())
    dets = sum(v["detections"] for v in per_seq.values())
    secs = sum(v["tracker_seconds"] for v in per_seq.values())
    stages: dict[str, float] = {}
    for v in per_seq.values():
        for k, s in v.get("stage_seconds", {}).items():
            stages[k] = stages.get(k, 0.0) + s
    return {
        "frames": frames,
        "detections": dets,
        "tracker_seconds": secs,
        "tracker_fps": frames / secs if secs > 0 else float("inf"),
        "detections_per_second": dets / secs if secs > 0 else float("inf"),
        "ms_per_frame": {k: 1000.0 * s / max(frames, 1) for k, s in stages.items()},
        # the paper's "Time" column: tracker + projection/cropping + embedding, per frame
        "total_ms_per_frame": 1000.0 * (secs + stages.get("project_crop", 0.0) + stages.get("embed", 0.0))
        / max(frames, 1),
        # like with like against the paper's GIoU row (PointPillars included): detector + tracker + ReID, per frame;
        # None when the detections were read from files
        "end_to_end_ms_per_frame": (1000.0 * (secs + stages.get("project_crop", 0.0) + stages.get("embed", 0.0)
                                              + stages["detect"]) / max(frames, 1)) if "detect" in stages else None,
        "sequences": per_seq,
    }


def evaluate_run(out_dir, kitti_root, split: str, classes=("pedestrian",)) -> dict:
    """Evaluate a results folder and write ``metrics.json`` / ``metrics.csv`` beside it."""
    from reidmot.eval.kitti import evaluate_kitti, metrics_to_csv

    out = Path(out_dir)
    data = out / "data"
    if not data.is_dir():
        raise FileNotFoundError(f"no results in {out} (expected {data}/<seq>.txt)")
    kitti = KittiTracking(kitti_root)
    lengths = sequence_lengths(kitti, split)
    metrics = evaluate_kitti(data, kitti.split_root / "label_02", lengths, classes=classes)
    atomic_write_json(out / "metrics.json", metrics)
    first = next(iter(metrics.values()))
    atomic_write_text(out / "metrics.csv", metrics_to_csv(first))
    return metrics
