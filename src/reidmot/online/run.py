"""Track whole KITTI-layout datasets and evaluate them.

Results folder (one per run)::

    <out>/config.yaml     the exact TrackerConfig and run settings
    <out>/data/<seq>.txt  KITTI tracking rows (what TrackEval reads)
    <out>/timing.json     per-stage ms/frame and the tracker's frames/s (file I/O excluded)
    <out>/metrics.json    per sequence and combined (after evaluation)
    <out>/metrics.csv       (the first class; metrics_<class>.csv for each of several classes)
    <out>/evaluators.json  {class: the evaluator that produced its numbers}

Everything is written atomically, by one writer at a time (:func:`~reidmot.data.lock.results_folder_lock`: a
second process that targets the folder is refused at once); with ``resume`` a sequence whose result file was
written under the same configuration is not tracked again.
"""

from __future__ import annotations

import hashlib
import json
import os
import re
import time
from collections.abc import Callable
from dataclasses import asdict, dataclass, field
from pathlib import Path

import numpy as np
import yaml

from reidmot.data.atomic import atomic_write_json, atomic_write_text
from reidmot.data.detections import (
    Detections3D,
    SequenceDetections,
    detection_folders,
    logit,
    merge_sequence_detections,
    one_yaw_warning,
    read_detections,
    read_score_scale_header,
)
from reidmot.data.kitti import KittiTracking, Sequence, read_poses, read_seqmap
from reidmot.data.lock import results_folder_lock
from reidmot.data.results import (
    drop_rows_without_box2d,
    filter_by_mean_score,
    rows_from_tracks,
    validate_tracking_results,
    write_tracking_results,
)
from reidmot.log import WarnOnce, get_logger
from reidmot.tracking.config import TrackerConfig
from reidmot.tracking.multiclass import appearance_classes, needs_projection, uses_appearance, uses_ego_motion

#: seconds between KITTI (and simulated) frames: 10 Hz
FRAME_PERIOD = 0.1

_LOG = get_logger(__name__)


@dataclass
class RunSettings:
    """What to track: data locations and options beyond the tracker's own configuration.

    Attributes:
        kitti_root: KITTI tracking root (holding ``training/``) or a split folder.
        detections: folder with one detection file per sequence (AB3DMOT or KITTI+score format),
            a parent of one ``*_<Class>`` folder per class, or ``Class=DIR,…`` (see
            :func:`reidmot.data.detections.detection_folders`); ``None`` when a detector object is given
            to :func:`track_run`.
        split: split name (``val``, ``train``…), seqmap path or comma-separated sequence list.
        classes: detection classes to keep; with several, each class is tracked by its own tracker
            (settings from ``TrackerConfig.per_class``) in the same pass.
        min_score: drop detections below this score when reading (``None``: keep all).
        poses: folder with per-sequence pose files (``<seq>.txt``, 3×4 per line) for ego-motion.
        score_scale: the scale of the detection files' scores: ``logit`` (PointRCNN), ``probability`` (in
            [0, 1]) or ``auto`` (logit when any score lies outside [0, 1]; scores all in [0, 1] are an error
            that asks for the scale). Scores are held as logits, the unit of every score threshold.
    """

    kitti_root: str
    detections: str | None
    split: str = "val"
    classes: tuple[str, ...] = ("Pedestrian",)
    min_score: float | None = None
    poses: str | None = None
    score_scale: str = "auto"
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
    classes: tuple[str, ...] | None = None,
    frame_observer: Callable | None = None,
) -> SequenceOutput:
    """Run a fresh tracker (:func:`~reidmot.tracking.multiclass.build_tracker` for ``classes``) over
    frames ``0 … num_frames−1`` of one sequence.

    ``frame_hook(frame, detections) -> detections`` may attach embeddings (appearance pipeline);
    its time is not counted as tracker time. Every frame goes through one
    :class:`~reidmot.online.pipeline.Pipeline` (stamp ``frame × FRAME_PERIOD``);
    ``frame_observer(FrameResult)`` sees each frame's result (e.g. the rerun logger).
    """
    if detections.max_frame >= num_frames:
        raise ValueError(
            f"{detections.path}: detections reach frame {detections.max_frame} but sequence {seq.name} "
            f"has {num_frames} frames (0…{num_frames - 1})"
        )
    P2, image_size = None, None
    if needs_projection(config, classes):
        P2 = seq.calibration().P2
        image_size = _image_size(seq)
    from reidmot.geometry.frames import Calibration
    from reidmot.online.pipeline import Pipeline, SensorFrame

    pipeline = Pipeline(config, calib=None if P2 is None else Calibration(P2=P2), image_size=image_size,
                        classes=classes)
    rows = []
    frames = range(num_frames)
    if progress:
        from tqdm import tqdm

        frames = tqdm(frames, desc=f"track {seq.name}", unit="frame", leave=False, disable=None)
    for f in frames:
        dets = detections[f]
        if frame_hook is not None:
            dets = frame_hook(f, dets)
        pose = poses[f] if (poses is not None and f < len(poses)) else None
        res = pipeline.step(SensorFrame(stamp=f * FRAME_PERIOD, detections=dets, pose=pose, index=f))
        rows.extend(rows_from_tracks(f, res.tracks))
        if frame_observer is not None:
            frame_observer(res)
    t_total = pipeline.stage_seconds["track"]
    tracker = pipeline.tracker
    rows = _post_filter(rows, config, classes)
    rows = drop_rows_without_box2d(rows)
    return SequenceOutput(rows, num_frames, t_total, dict(tracker.stage_seconds), len(detections))


def _post_filter(rows: list, config: TrackerConfig, classes: tuple[str, ...] | None) -> list:
    """AB3DMOT's offline mean-score filter, with each class's own threshold (``post_min_mean_score``)."""
    if classes is None or len(classes) == 1:
        cfg = config if classes is None else config.for_class(classes[0])
        return filter_by_mean_score(rows, cfg.post_min_mean_score)
    thresholds = {c: config.for_class(c).post_min_mean_score for c in classes}
    if all(t is None for t in thresholds.values()):
        return rows
    kept = {id(r) for c, t in thresholds.items()
            for r in filter_by_mean_score([r for r in rows if r.label == c], t)}
    return [r for r in rows if id(r) in kept]


def _image_size(seq: Sequence):
    """``(width, height)`` of the sequence's first readable image, else KITTI's 1242×375 (an unreadable file
    is skipped with a warning naming it)."""
    d = seq.root / "image_02" / seq.name
    if d.is_dir():
        from PIL import Image

        for p in sorted(d.iterdir()):
            if p.suffix.lower() in (".png", ".jpg"):
                try:
                    with Image.open(p) as im:
                        return im.size
                except (OSError, ValueError, SyntaxError) as err:
                    _LOG.warning(f"{p}: not a readable image ({' '.join(str(err).split())}): skipped")
    return (1242, 375)


def _config_digest(config: TrackerConfig, settings: RunSettings) -> str:
    blob = json.dumps({"tracker": config.to_dict(), "run": asdict(settings)}, sort_keys=True, default=str)
    return hashlib.sha256(blob.encode()).hexdigest()[:16]


class RunInputError(ValueError):
    """An input of a run is missing or malformed (raised before any sequence is tracked)."""


SCORE_SCALES = ("auto", "logit", "probability")


@dataclass
class CheckedInputs:
    """What :func:`check_inputs` read and resolved, so that tracking reads nothing twice."""

    detections: dict  # {seq: SequenceDetections} (empty with a detector object)
    poses: dict  # {seq: (n, 4, 4) array} (only with ego_motion and a poses folder)
    score_scale: str  # "logit" or "probability" (of the detection files; stored as logits in memory)
    max_score: float | None  # the highest detection score (logits), None without detections
    warnings: list = field(default_factory=list)


def _resolve_score_scale(requested: str, detections: dict, where: str, declared: dict | None = None) -> str:
    """``logit`` / ``probability``: ``requested`` unless ``auto``. With ``auto``: the scale the files declare
    (``# score_scale:`` header, e.g. ``reidmot detect run``), else logits when any score lies outside [0, 1];
    scores that all lie in [0, 1] are ambiguous (an error that says what to state)."""
    if requested not in SCORE_SCALES:
        raise RunInputError(f"score scale {requested!r}: expected one of {', '.join(SCORE_SCALES)}")
    kinds = sorted(set((declared or {}).values()))
    if len(kinds) > 1:
        raise RunInputError(f"{where}: the detection files declare different score scales ({', '.join(kinds)})")
    if kinds and requested not in ("auto", kinds[0]):
        f = next(iter(declared))
        raise RunInputError(f"{f}: declares '# score_scale: {kinds[0]}' but --score-scale {requested} was given")
    if requested != "auto":
        return requested
    if kinds:
        return kinds[0]
    lo, hi, n = np.inf, -np.inf, 0
    for sd in detections.values():
        for d in sd.frames.values():
            if len(d):
                lo, hi, n = min(lo, float(d.scores.min())), max(hi, float(d.scores.max())), n + len(d)
    if n == 0 or lo < 0.0 or hi > 1.0:
        return "logit"
    raise RunInputError(
        f"{where}: all {n} detection scores lie in [0, 1] ({lo:.3g} … {hi:.3g}), so the score scale cannot be told "
        "from the files: state it with --score-scale probability (or logit); score thresholds are logits "
        "(PointRCNN's scale) and probabilities are converted with ln(p / (1 − p))")


def check_inputs(settings: RunSettings, config: TrackerConfig, kitti: KittiTracking, lengths: dict,
                 detector=None, appearance: bool = False) -> CheckedInputs:
    """Check (and read) every input of a run before any sequence is tracked.

    Detection files of every sequence (read and validated line by line, frames within the sequence), every
    sequence's calibration (parsed: ``P2`` when a 2D box is projected or appearance is on, also ``R0_rect`` and
    ``Tr_velo_to_cam`` with a LiDAR detector), the pose files (one pose per frame) with
    ``ego_motion``, the image folders with appearance (a missing folder is a warning: geometry decides there),
    the scans with a detector. Every missing file is listed in one error.
    """
    missing: list[str] = []
    notes: list[str] = []
    names = list(lengths)
    classes = tuple(settings.classes) if settings.classes else None
    seqs = {name: kitti.sequence(name) for name in names}
    if detector is None:
        if settings.detections is None:
            raise RunInputError("no detections folder and no detector given")
        folders = detection_folders(settings.detections, classes)
        missing += [str(d / f"{n}.txt") for d in folders for n in names if not (d / f"{n}.txt").is_file()]
    else:
        for n, seq in seqs.items():
            d = seq.root / "velodyne" / n
            if not d.is_dir():
                missing.append(f"{d}/ (LiDAR scans for the detector)")
    calib_keys: tuple[str, ...] = ()
    if needs_projection(config, classes) or appearance:
        calib_keys = ("P2",)
    if detector is not None:  # LiDAR scans: points into the camera frame, boxes into the image
        calib_keys = ("P2", "R0_rect", "Tr_velo_to_cam")
    if calib_keys:
        missing += [str(s.calib_path) for s in seqs.values() if not s.calib_path.is_file()]
    use_poses = uses_ego_motion(config, classes) and settings.poses is not None
    if use_poses:
        pdir = Path(settings.poses)
        missing += [str(pdir / f"{n}.txt") for n in names if not (pdir / f"{n}.txt").is_file()]
    if missing:
        shown = missing[:12] + ([f"… and {len(missing) - 12} more"] if len(missing) > 12 else [])
        raise FileNotFoundError(f"{len(missing)} input file(s) missing: " + ", ".join(shown))
    if calib_keys:  # every sequence's calibration parsed now, not when its sequence is reached
        from reidmot.data.calibration import read_calibration

        for s in seqs.values():
            read_calibration(s.calib_path, required=calib_keys)
    if appearance:
        no_images = [n for n, s in seqs.items() if not (s.root / "image_02" / n).is_dir()]
        if no_images:
            notes.append(f"appearance is on but {len(no_images)} of {len(names)} sequence(s) have no image folder "
                         f"under {kitti.split_root / 'image_02'} ({', '.join(no_images)}): geometry decides there")
    detections = {}
    if detector is None:
        with one_yaw_warning():  # the files with a yaw outside [-pi, pi) named in one warning
            for n, num in lengths.items():
                detections[n] = merge_sequence_detections(
                    [read_detections(d / f"{n}.txt", classes=keep, min_score=None, max_frame=num - 1)
                     for d, keep in folders.items()])
    declared = {}
    if detector is None:
        for d in folders:
            for n in lengths:
                p = d / f"{n}.txt"
                head = read_score_scale_header(p)
                if head is not None:
                    declared[str(p)] = head
    scale = _resolve_score_scale(settings.score_scale, detections, str(settings.detections), declared)
    max_score = None
    for n, sd in detections.items():
        sd = to_logit_scale(sd, scale)
        if settings.min_score is not None:
            sd = _drop_below(sd, settings.min_score, scale)
        detections[n] = sd
        for d in sd.frames.values():
            if len(d):
                m = float(d.scores.max())
                max_score = m if max_score is None else max(max_score, m)
    poses = {}
    if use_poses:
        for n, num in lengths.items():
            pose_file = Path(settings.poses) / f"{n}.txt"
            poses[n] = read_poses(pose_file)
            if len(poses[n]) < num:
                raise ValueError(f"{pose_file}: {len(poses[n])} poses for the {num} frames of sequence {n} "
                                 "(ego-motion compensation needs one pose per frame)")
    if max_score is not None:
        configs = [config] if classes is None else [config.for_class(c) for c in classes]
        for key in ("birth_min_score", "output_min_score", "post_min_mean_score"):
            thr = min((t for t in (getattr(c, key) for c in configs) if t is not None), default=None)
            if thr is not None and max_score < thr:
                notes.append(f"no detection score reaches {key}={thr} (the highest is {max_score:.3f} as a logit, "
                             f"scores read as {scale}): nothing will be reported; check the score scale "
                             "(--score-scale) or tune the thresholds (reidmot tune)")
    return CheckedInputs(detections, poses, scale, max_score, notes)


def to_logit_scale(sd: SequenceDetections, scale: str) -> SequenceDetections:
    """The detections with their scores in logits (the unit of every score threshold)."""
    if scale == "logit":
        return sd
    frames = {f: Detections3D(d.boxes, d.scores, d.labels, d.boxes2d, d.alphas, d.embeddings, source=d.source,
                              score_scale=scale) for f, d in sd.frames.items()}
    return SequenceDetections(frames, sd.path)


def _drop_below(sd: SequenceDetections, min_score: float, scale: str) -> SequenceDetections:
    """``--min-score`` is in the unit of the file; the scores in memory are logits."""
    thr = float(logit(min_score)) if scale == "probability" else min_score
    frames = {f: d.subset(d.scores >= thr) for f, d in sd.frames.items()}
    return SequenceDetections({f: d for f, d in frames.items() if len(d)}, sd.path)


def _staging_dir(out: Path) -> Path:
    return out.parent / f".{out.name}.partial"


def _is_results_folder(out: Path) -> bool:
    """``out`` may be replaced: it does not exist, is empty, or is a results folder this project wrote."""
    if not out.exists():
        return True
    if not out.is_dir():
        return False
    entries = {p.name for p in out.iterdir()}
    return not entries or bool(entries & {"config.yaml", "state.json"})


def _prepare_staging(out: Path, stage: Path, digest: str, resume: bool, log) -> dict:
    """A clean staging folder, or (``resume``) the one an interrupted run left, or a copy of ``out``'s
    sequences written with the same configuration. Returns the sequences already done."""
    import shutil

    def state_of(folder: Path) -> dict | None:
        p = folder / "state.json"
        if not p.is_file():
            return None
        try:
            return json.loads(p.read_text())
        except (OSError, ValueError):
            return None

    if resume:
        st = state_of(stage)
        if st is not None and st.get("digest") == digest:
            return st.get("sequences", {})
        st = state_of(out)
        if st is not None and st.get("digest") == digest:
            if stage.exists():
                shutil.rmtree(stage)
            (stage / "data").mkdir(parents=True)
            done = {}
            for name, info in st.get("sequences", {}).items():
                src = out / "data" / f"{name}.txt"
                if src.is_file():
                    shutil.copy2(src, stage / "data" / src.name)
                    done[name] = info
            return done
        if st is not None or state_of(stage) is not None:
            log(f"resume: {out} was written with another configuration; tracking all sequences again")
    if stage.exists():
        shutil.rmtree(stage)
    stage.mkdir(parents=True)
    return {}


def _restore_interrupted_swap(out: Path, log) -> None:
    """A run stopped between the two renames of :func:`_swap_in` leaves ``.<out>.old`` and no ``out``: put the
    previous complete run back before anything else reads the folder."""
    old = out.parent / f".{out.name}.old"
    if old.is_dir() and not out.exists():
        os.replace(old, out)
        _LOG.warning(f"{out}: restored the previous results from {old} (a run was stopped while swapping them)")


def _swap_in(stage: Path, out: Path) -> None:
    """Replace ``out`` by the complete ``stage`` folder (two renames; the old folder is removed after)."""
    import shutil

    old = out.parent / f".{out.name}.old"
    if old.exists():
        shutil.rmtree(old)
    if out.exists():
        os.replace(out, old)
    os.replace(stage, out)
    if old.exists():
        shutil.rmtree(old)


def track_run(
    settings: RunSettings,
    config: TrackerConfig,
    out_dir,
    detector=None,
    frame_hook_factory: Callable | None = None,
    resume: bool = False,
    progress: bool = True,
    log: Callable[[str], None] = print,
    frame_observer_factory: Callable | None = None,
    before_commit: Callable[[Path], None] | None = None,
    on_checked: Callable[[CheckedInputs], None] | None = None,
) -> dict:
    """Track every sequence of the split and write the results folder. Returns the timing summary.

    Every input is checked first (:func:`check_inputs`); the folder is then written under
    ``.<out>.partial`` beside ``out`` and swapped in only when complete, so ``out`` always holds either the
    previous complete run or the new one. An interrupted or failed run leaves the partial folder, which
    ``resume`` continues.

    Args:
        detector: optional object with ``detect_sequence(seq, frames) -> SequenceDetections``
            (e.g. PointPillars) used instead of detection files.
        frame_hook_factory: optional ``f(seq, detections, num_frames) -> frame_hook`` (see
            :func:`track_sequence`); a hook with a ``stage_seconds`` dict (e.g. the appearance branch's
            projection/cropping and embedding times) has it added to the sequence's timing.
        frame_observer_factory: optional ``f(seq) -> observer(FrameResult)`` called for every frame
            (e.g. :meth:`reidmot.viz.rerun_log.RerunLogger.kitti_observer`).
        before_commit: ``f(staging_folder)`` run on the complete staging folder before it is swapped in
            (e.g. the evaluation of ``reidmot run``, so that metrics and results are replaced together).
        on_checked: ``f(checked_inputs)`` called once the inputs passed their checks (e.g. to print the config).
    """
    with results_folder_lock(out_dir):  # one writer per results folder (refused at once when in use)
        return _track_run_locked(settings, config, out_dir, detector, frame_hook_factory, resume, progress, log,
                                 frame_observer_factory, before_commit, on_checked)


def _track_run_locked(settings, config, out_dir, detector, frame_hook_factory, resume, progress, log,
                      frame_observer_factory, before_commit, on_checked) -> dict:
    out = Path(out_dir)
    _restore_interrupted_swap(out, log)
    warn = WarnOnce(_LOG)
    kitti = KittiTracking(settings.kitti_root)
    lengths = sequence_lengths(kitti, settings.split)
    if not _is_results_folder(out):
        raise RunInputError(f"--out {out} exists and is not a results folder (no config.yaml): "
                            "choose a new or empty folder")
    checked = check_inputs(settings, config, kitti, lengths, detector=detector,
                           appearance=frame_hook_factory is not None
                           and uses_appearance(config, tuple(settings.classes) if settings.classes else None))
    for note in checked.warnings:
        warn(note, note)
    if uses_ego_motion(config, tuple(settings.classes) if settings.classes else None) and settings.poses is None:
        warn("no-poses", f"preset {config.name!r} compensates ego-motion but no poses folder was given "
                         "(--poses DIR): tracking in the camera frame")
    if on_checked is not None:
        on_checked(checked)
    digest = _config_digest(config, settings)
    stage = _staging_dir(out)
    done = _prepare_staging(out, stage, digest, resume, log)
    atomic_write_text(stage / "config.yaml", yaml.safe_dump(
        {"tracker": config.to_dict(), "run": asdict(settings), "score_scale": checked.score_scale,
         "digest": digest}, sort_keys=False))
    seq_iter = list(lengths.items())
    skipped = [name for name, _ in seq_iter
               if name in done and done[name].get("inputs") == _input_stamp(settings, name)
               and (stage / "data" / f"{name}.txt").is_file()]
    if resume and skipped:
        log(f"resume: skipped {len(skipped)} sequence(s) already written with this configuration and "
            f"unchanged inputs: {', '.join(skipped)}")
    if progress:
        from tqdm import tqdm

        seq_iter = tqdm(seq_iter, desc="sequences", unit="seq", disable=None)
    per_seq = {k: v for k, v in done.items() if k in skipped}
    classes = tuple(settings.classes) if settings.classes else None
    for name, n in seq_iter:
        inputs = _input_stamp(settings, name)
        if name in skipped:
            continue
        seq = kitti.sequence(name)
        detect_seconds = None
        if detector is not None:  # its scores are in the scale the run settings state (e.g. probabilities)
            t_det = time.perf_counter()
            dets = to_logit_scale(detector.detect_sequence(seq, range(n)), checked.score_scale)
            detect_seconds = time.perf_counter() - t_det  # end-to-end timing includes the detector
        else:
            dets = checked.detections[name]
        poses = checked.poses.get(name) if uses_ego_motion(config, classes) else None
        hook = None
        if frame_hook_factory is not None:  # only the classes whose appearance is on are cut and embedded
            embed_labels = appearance_classes(config, classes)
            hook = (frame_hook_factory(seq, dets, n) if embed_labels is None
                    else frame_hook_factory(seq, dets, n, embed_labels=embed_labels))
        observer = frame_observer_factory(seq) if frame_observer_factory is not None else None
        res = track_sequence(seq, dets, config, n, poses=poses, frame_hook=hook, progress=progress,
                             frame_observer=observer, classes=classes)
        stage_seconds = dict(res.stage_seconds)
        if detect_seconds is not None:
            stage_seconds["detect"] = detect_seconds
        extra_info = {}
        if hook is not None and hasattr(hook, "stage_seconds"):
            stage_seconds.update(hook.stage_seconds)
            extra_info = dict(getattr(hook, "info", {}))
        write_tracking_results(stage / "data" / f"{name}.txt", res.rows)
        per_seq[name] = {
            "frames": n, "detections": res.num_detections, "tracker_seconds": res.tracker_seconds,
            "stage_seconds": stage_seconds, "rows": len(res.rows), "inputs": inputs,
            **({"appearance": extra_info} if extra_info else {}),
            **({"detections_per_class": _count_labels(dets, classes)} if classes and len(classes) > 1 else {}),
        }
        atomic_write_json(stage / "state.json", {"digest": digest, "sequences": per_seq})
    atomic_write_json(stage / "state.json", {"digest": digest, "sequences": per_seq})
    _warn_empty_classes(per_seq, classes, settings, log)
    timing = summarise_timing(per_seq)
    atomic_write_json(stage / "timing.json", timing)
    if sum(v.get("rows", 0) for v in per_seq.values()) == 0:
        warn("no-tracks", f"the run reported no tracks at all ({timing['detections']} detections in "
                          f"{timing['frames']} frames, preset {config.name!r}): check the score scale and the "
                          "score thresholds (output_min_score, birth_min_score, post_min_mean_score)")
    if before_commit is not None:
        before_commit(stage)
    _swap_in(stage, out)
    return timing


def _count_labels(dets: SequenceDetections, classes) -> dict[str, int]:
    counts = dict.fromkeys(classes, 0)
    for d in dets.frames.values():
        for label in d.labels.tolist():
            counts[label] = counts.get(label, 0) + 1
    return counts


def _warn_empty_classes(per_seq: dict, classes, settings: RunSettings, log) -> None:
    """Several classes read from one folder: a class without a single detection in the whole run is most
    likely the wrong folder (e.g. pointrcnn_Pedestrian holds no cars); say so once."""
    if not classes or len(classes) < 2:
        return
    for c in classes:
        counts = [v["detections_per_class"].get(c, 0) for v in per_seq.values() if "detections_per_class" in v]
        if counts and sum(counts) == 0:
            msg = (f"class {c}: no detections in any sequence of --detections {settings.detections} "
                   "(a folder per class? see reidmot.data.detections.detection_folders)")
            _LOG.warning(msg)


def _input_stamp(settings: RunSettings, name: str) -> list:
    """Size and modification time of a sequence's detection and pose files: a resumed run re-tracks a
    sequence whose inputs changed since it was written."""
    stamp = []
    det_folders = []
    if settings.detections:
        try:
            det_folders = list(detection_folders(settings.detections, settings.classes or None))
        except (FileNotFoundError, ValueError):
            det_folders = []
    for folder in (*det_folders, settings.poses):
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


EVAL_CLASSES = ("pedestrian", "car", "cyclist")  # Kitti2DBox (car, pedestrian) and its cyclist extension (eval/kitti.py)


def _recorded_run(out_dir) -> dict:
    """The ``run`` section of a results folder's ``config.yaml`` (``{}`` without the file or the section)."""
    p = Path(out_dir) / "config.yaml"
    if not p.is_file():
        return {}
    try:
        data = yaml.safe_load(p.read_text()) or {}
    except yaml.YAMLError as err:
        raise ValueError(f"{p}: not valid YAML ({str(err).splitlines()[0]})") from None
    run = data.get("run") if isinstance(data, dict) else None
    return run if isinstance(run, dict) else {}


def recorded_split(out_dir) -> str | None:
    """The split a results folder was tracked on (``run.split`` of its ``config.yaml``), or ``None``."""
    split = _recorded_run(out_dir).get("split")
    return None if split is None else str(split)


def recorded_eval_classes(out_dir) -> tuple[str, ...] | None:
    """The evaluation classes (``pedestrian``, ``car``, ``cyclist``) of the detection classes a results folder
    tracked (``run.classes`` of its ``config.yaml``), or ``None`` when the folder does not record them."""
    tracked = _recorded_run(out_dir).get("classes")
    if not tracked:
        return None
    return tuple(str(c).lower() for c in tracked if str(c).lower() in EVAL_CLASSES)


def check_eval_classes(classes, tracked, where) -> None:
    """An evaluation class that was not tracked would score zeros (every ground-truth object missed): an error
    naming the tracked classes. ``tracked`` are detection classes (``Car``) or evaluation classes (``car``);
    ``None`` (unknown) accepts anything."""
    if tracked is None:
        return
    tracked = tuple(dict.fromkeys(str(c).lower() for c in tracked))
    untracked = [c for c in classes if c not in tracked]
    if untracked:
        shown = ", ".join(tracked) if tracked else "no evaluable class"
        raise ValueError(f"{where}: --eval-classes {','.join(untracked)}: not tracked by this run (it tracked "
                         f"{shown}); its metrics would be zeros: evaluate one of the tracked classes")


def _split_tag(split: str) -> str:
    return re.sub(r"[^A-Za-z0-9._-]+", "_", Path(str(split)).name.replace("evaluate_tracking.seqmap.", "")).strip("_")


def evaluate_run(out_dir, kitti_root, split: str | None = None, classes=("pedestrian",), allow_missing: bool = False,
                 force_split: bool = False, log: Callable[[str], None] | None = None) -> dict:
    """Evaluate a results folder and write ``metrics.json`` / ``metrics.csv`` beside it.

    ``split=None`` evaluates the split recorded in the folder's ``config.yaml``. Another split (other sequences)
    is an error unless ``force_split``; its metrics go to ``metrics-<split>.json`` / ``.csv`` and never replace
    those of the recorded split. ``metrics.json`` holds the recorded evaluation (the recorded split, every tracked
    class): an evaluation of some of the tracked classes goes beside it (``metrics-car.json``), and a class the run
    did not track is an error naming the tracked ones. Every result file is read with the project's reader first (file, line and
    field of a bad value, a cut-off last line, frames beyond the sequence); a missing result file is an error
    listing them all unless ``allow_missing`` (then it counts as a sequence without tracks).
    """
    with results_folder_lock(out_dir):  # not while a run is writing (or swapping in) the folder
        return _evaluate_run_locked(out_dir, kitti_root, split, classes, allow_missing, force_split, log)


def _evaluate_run_locked(out_dir, kitti_root, split, classes, allow_missing, force_split, log) -> dict:
    from reidmot.eval.kitti import evaluate_kitti, metrics_to_csv

    out = Path(out_dir)
    _restore_interrupted_swap(out, log)
    data = out / "data"
    if not data.is_dir():
        raise FileNotFoundError(f"no results in {out} (expected {data}/<seq>.txt)")
    bad = [c for c in classes if c not in EVAL_CLASSES]
    if bad:
        raise ValueError(f"unknown evaluation class(es) {', '.join(map(repr, bad))}: "
                         f"reidmot evaluates {', '.join(EVAL_CLASSES)}")
    kitti = KittiTracking(kitti_root)
    recorded = recorded_split(out)
    tracked = recorded_eval_classes(out)
    check_eval_classes(classes, tracked, f"{out / 'config.yaml'}")
    if split is None:
        if recorded is None:
            raise ValueError(f"{out} has no config.yaml recording its split: give --split")
        split = recorded
    lengths = sequence_lengths(kitti, split)
    name = "metrics"
    if recorded is not None and str(split) != recorded:
        rec_seqs = sorted(sequence_lengths(kitti, recorded)) if _split_resolvable(kitti, recorded) else None
        if rec_seqs != sorted(lengths):
            if not force_split:
                raise ValueError(f"{out} was tracked on split {recorded!r} (config.yaml) but --split {split!r} was "
                                 "asked for: leave --split out to evaluate the recorded split, or add --force-split "
                                 f"(writes metrics-{_split_tag(split)}.json)")
            name = f"metrics-{_split_tag(split)}"
    if tracked is not None and set(classes) != set(tracked):  # not the recorded evaluation: beside it
        name = f"{name}-{'-'.join(classes)}"
    missing = [s for s in lengths if not (data / f"{s}.txt").is_file()]
    if missing and not allow_missing:
        raise FileNotFoundError(f"{len(missing)} result file(s) missing in {data}: {', '.join(missing)} "
                                "(--allow-missing scores them as sequences without tracks)")
    for s, n in lengths.items():
        if s not in missing:
            validate_tracking_results(data / f"{s}.txt", n)
    if missing:
        _LOG.warning(f"{len(missing)} result file(s) missing in {data} scored as sequences without tracks: "
                     f"{', '.join(missing)}")
    metrics = evaluate_kitti(data, kitti.split_root / "label_02", lengths, classes=classes)
    atomic_write_json(out / f"{name}.json", metrics)
    first = next(iter(metrics.values()))
    atomic_write_text(out / f"{name}.csv", metrics_to_csv(first))
    if log is not None:
        log(f"metrics: {out / (name + '.json')}, {out / (name + '.csv')}")
    # several classes (issue 15): one CSV per class and the evaluator behind each class's numbers
    from reidmot.eval.kitti import evaluator_name

    if len(metrics) > 1:
        for cls, table in metrics.items():
            atomic_write_text(out / f"{name}_{cls}.csv", metrics_to_csv(table))
    evaluators = out / "evaluators.json"  # merged: an evaluation of fewer classes keeps the others' entries
    try:
        known = json.loads(evaluators.read_text()) if evaluators.is_file() else {}
    except (OSError, ValueError):
        known = {}
    known = known if isinstance(known, dict) else {}
    atomic_write_json(evaluators, {**known, **{cls: evaluator_name(cls) for cls in metrics}})
    return metrics


def _split_resolvable(kitti: KittiTracking, split: str) -> bool:
    try:
        kitti.split(split)
        return True
    except (FileNotFoundError, ValueError):
        return False
