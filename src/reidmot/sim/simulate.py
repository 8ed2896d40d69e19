"""``simulate(...)``: build a scenario, run it, and write a KITTI tracking sequence.

Output under ``out_root``::

    training/label_02/<seq>.txt                 ground truth (KITTI tracking, 17 columns)
    training/calib/<seq>.txt                    P0-P3, R0_rect, Tr_velo_to_cam
    training/image_02/<seq>/<frame:06d>.png     camera frames (``images=True``)
    training/velodyne/<seq>/<frame:06d>.bin     LiDAR scans, float32 x y z r (``lidar=True``)
    poses/<seq>.txt                             camera-to-frame-0 poses, one row-major 3x4 per frame
    detections/<seq>.txt                        simulated 3D detections, AB3DMOT 15-column format
    evaluate_tracking.seqmap.sim                one row per simulated sequence: ``seq empty 0 num_frames``
    sim/<seq>/meta.json                         scenario, seed, settings, identities and occluders
    sim/<seq>/objects.txt                       per label row: visibility, pixel and LiDAR point counts

Labels, detections, poses and calibration do not depend on ``images``/``lidar``: visibility comes
from a geometry-only camera pass and point counts from a geometry-only LiDAR pass over the camera's
field of view, and every random stream is derived from ``(seed, stream, frame)``.
"""

from __future__ import annotations

import json
from dataclasses import asdict, dataclass, field
from pathlib import Path

import numpy as np

from reidmot.data.atomic import atomic_write_bytes, atomic_write_text
from reidmot.data.calibration import write_calibration
from reidmot.data.detections import write_ab3dmot_detections
from reidmot.data.kitti import read_seqmap
from reidmot.geometry.boxes import wrap_angle
from reidmot.geometry.frames import transform_boxes
from reidmot.geometry.projection import project_boxes_to_image
from reidmot.sim.body import body_world, box_size
from reidmot.sim.camera import CameraRenderer, encode_png, make_lighting
from reidmot.sim.cast import FrameGeometry
from reidmot.sim.detector import DetectorConfig, detect_frame
from reidmot.sim.lidar import LidarNoise, LidarScanner, encode_velodyne
from reidmot.sim.rig import CameraModel, LidarModel, make_calibration
from reidmot.sim.scenarios import build_scene
from reidmot.sim.scene import CAMERA_HEIGHT, Scene, Trajectories, simulate_kinematics

# random streams (SeedSequence spawn keys)
_SCENE, _LIGHT, _DETECT, _IMAGE, _LIDAR = range(5)

SEQMAP_NAME = "evaluate_tracking.seqmap.sim"

# visible fraction -> KITTI occlusion level (0 fully visible, 1 partly, 2 largely occluded, 3 unknown/hidden)
OCCLUSION_THRESHOLDS = (0.75, 0.4, 0.1)
# fraction of the projected box outside the image -> KITTI tracking truncation level (0, 1, 2)
TRUNCATION_THRESHOLDS = (0.05, 0.5)


@dataclass
class SimConfig:
    """Sensor and output settings of the simulator (defaults: KITTI-like)."""

    image_width: int = 1242
    image_height: int = 375
    image_noise: float = 0.012
    png_compress_level: int = 1
    lidar_beams: int = 64
    lidar_fov_up: float = 2.0
    lidar_fov_down: float = -24.8
    lidar_azimuth_res: float = 0.18  # degrees per column
    lidar_max_range: float = 100.0
    lidar_noise: LidarNoise = field(default_factory=LidarNoise)
    detector: DetectorConfig = field(default_factory=DetectorConfig)
    max_label_range: float = 50.0  # no labels for people farther than this (metres)
    render_range: float = 80.0  # people farther than this are not drawn

    def camera(self) -> CameraModel:
        return CameraModel(self.image_width, self.image_height)

    def lidar(self) -> LidarModel:
        return LidarModel(self.lidar_beams, self.lidar_fov_up, self.lidar_fov_down, self.lidar_azimuth_res,
                          self.lidar_max_range)

    def to_dict(self) -> dict:
        return asdict(self)


@dataclass
class SimResult:
    """Where :func:`simulate` wrote a sequence."""

    root: Path  # out_root (holds training/, poses/, detections/)
    seq_name: str
    scenario: str
    seed: int
    num_frames: int
    label_path: Path
    calib_path: Path
    detections_path: Path
    poses_path: Path
    seqmap_path: Path
    meta_path: Path
    objects_path: Path
    image_dir: Path | None = None
    velodyne_dir: Path | None = None

    @property
    def split_root(self) -> Path:
        return self.root / "training"

    def image_path(self, frame: int) -> Path:
        return self.split_root / "image_02" / self.seq_name / f"{frame:06d}.png"

    def velodyne_path(self, frame: int) -> Path:
        return self.split_root / "velodyne" / self.seq_name / f"{frame:06d}.bin"


def _rng(seed: int, *key: int) -> np.random.Generator:
    return np.random.default_rng(np.random.SeedSequence(seed, spawn_key=tuple(key)))


def occlusion_level(visibility: np.ndarray) -> np.ndarray:
    """KITTI occlusion level from the visible fraction (see :data:`OCCLUSION_THRESHOLDS`)."""
    v = np.asarray(visibility)
    a, b, c = OCCLUSION_THRESHOLDS
    return np.where(v >= a, 0, np.where(v >= b, 1, np.where(v >= c, 2, 3))).astype(int)


def truncation_level(frac_out: np.ndarray) -> np.ndarray:
    f = np.asarray(frac_out)
    a, b = TRUNCATION_THRESHOLDS
    return np.where(f < a, 0, np.where(f < b, 1, 2)).astype(int)


class SceneRunner:
    """A scenario with its kinematics, sensors and per-frame geometry (shared by simulate, tests, benchmarks)."""

    def __init__(self, scenario: str, num_frames: int, seed: int, config: SimConfig | None = None):
        self.config = config or SimConfig()
        self.seed = int(seed)
        self.scene: Scene = build_scene(scenario, num_frames, _rng(seed, _SCENE))
        self.traj: Trajectories = simulate_kinematics(self.scene)
        self.camera = self.config.camera()
        self.calib = make_calibration(self.camera)
        self.ground_y = CAMERA_HEIGHT
        self.renderer = CameraRenderer(self.camera, self.ground_y, self.config.image_noise)
        self.scanner = LidarScanner(self.config.lidar())
        self.lighting = make_lighting(num_frames, _rng(seed, _LIGHT))
        self.sizes = np.array([box_size(p.appearance, p.sitting) for p in self.scene.persons]).reshape(-1, 3)

    @property
    def num_frames(self) -> int:
        return self.scene.num_frames

    def world_boxes(self, frame: int) -> tuple[np.ndarray, np.ndarray]:
        """``(person indices, world boxes (n, 7))`` of the people present in ``frame``."""
        idx = np.flatnonzero(self.traj.active[frame])
        pos = self.traj.pos[frame, idx]
        psi = self.traj.heading[frame, idx]
        l, w, h = self.sizes[idx].T if len(idx) else (np.zeros(0),) * 3
        boxes = np.column_stack([pos[:, 0], np.full(len(idx), self.ground_y), pos[:, 1], wrap_angle(-psi), l, w, h])
        return idx, boxes.reshape(-1, 7)

    def camera_boxes(self, frame: int) -> tuple[np.ndarray, np.ndarray]:
        """``(person indices, camera-frame boxes (n, 7))`` of frame ``frame``."""
        idx, wb = self.world_boxes(frame)
        return idx, transform_boxes(wb, np.linalg.inv(self.scene.ego_poses[frame])) if len(idx) else wb

    def geometry(self, frame: int) -> FrameGeometry:
        pose = self.scene.ego_poses[frame]
        idx = np.flatnonzero(self.traj.active[frame])
        persons, ground = [], []
        for i in idx:
            x, z = self.traj.pos[frame, i]
            if np.hypot(x - pose[0, 3], z - pose[2, 3]) > self.config.render_range:
                continue
            pl = self.scene.persons[i]
            app = pl.appearance
            bp = body_world(app, x, z, self.ground_y, self.traj.heading[frame, i], self.traj.phase[frame, i],
                            self.traj.speed[frame, i], pl.sitting)
            persons.append((int(i), app, bp))
            ground.append((x, z))
        return FrameGeometry(self.ground_y, self.scene.road, self.scene.occluders, persons,
                             np.array(ground, dtype=np.float64).reshape(-1, 2))


def _fmt(v: float) -> str:
    return f"{v:.6f}"


@dataclass
class _Job:
    run: SceneRunner
    images: bool
    lidar: bool
    img_dir: Path
    velo_dir: Path


_JOB: _Job | None = None  # the job a forked worker process inherits


def _frame(job: _Job, f: int) -> tuple[int, list[str], list[str], object]:
    """Everything about frame ``f``: writes its image and scan, returns label and object lines and detections."""
    run, cfg, seed = job.run, job.run.config, job.run.seed
    persons = run.scene.persons
    pose = run.scene.ego_poses[f]
    geom = run.geometry(f)
    P2 = run.calib.P2
    size = (run.camera.width, run.camera.height)
    cam = run.renderer.cast_frame(geom, pose, shade=job.images)
    visible = cam.visible_counts(len(persons))
    if job.lidar:
        scan, _owner, full = run.scanner.scan(geom, pose, _rng(seed, _LIDAR, f), cfg.lidar_noise, return_cast=True)
        c0, c1 = run.scanner.fov_cols
        o = full.owner[:, c0:c1].ravel()
        pts = np.bincount(o[o >= 0], minlength=len(persons))
        atomic_write_bytes(job.velo_dir / f"{f:06d}.bin", encode_velodyne(scan))
    else:
        front, _, _ = run.scanner.cast_frame(geom, pose, shade=False, front_only=True)
        pts = front.visible_counts(len(persons))
    if job.images:
        img = run.renderer.shade(cam, geom, pose, run.lighting, f, _rng(seed, _IMAGE, f))
        atomic_write_bytes(job.img_dir / f"{f:06d}.png", encode_png(img, cfg.png_compress_level))

    idx, boxes = run.camera_boxes(f)
    rows = []
    if len(idx):
        b2d, valid = project_boxes_to_image(boxes, P2, size)
        raw, raw_valid = project_boxes_to_image(boxes, P2, None)
        area_raw = np.where(raw_valid, (raw[:, 2] - raw[:, 0]) * (raw[:, 3] - raw[:, 1]), 1.0)
        area_in = np.where(valid, (b2d[:, 2] - b2d[:, 0]) * (b2d[:, 3] - b2d[:, 1]), 0.0)
        frac_out = 1.0 - np.clip(area_in / np.maximum(area_raw, 1e-9), 0.0, 1.0)
        dist = np.hypot(boxes[:, 0], boxes[:, 2])
        for k, i in enumerate(idx):
            own = cam.own.get(int(i), 0)
            if not valid[k] or own == 0 or boxes[k, 2] < 0.5 or dist[k] > cfg.max_label_range:
                continue
            rows.append((k, int(i), own, int(visible[i]), float(visible[i]) / own, int(pts[i]), float(frac_out[k]),
                         b2d[k]))
    rows.sort(key=lambda r: persons[r[1]].track_id)
    ped = [r for r in rows if persons[r[1]].label in ("Pedestrian", "Person")]
    det, detected = detect_frame(
        _rng(seed, _DETECT, f), cfg.detector,
        np.array([boxes[r[0]] for r in ped]).reshape(-1, 7),
        np.array([r[5] for r in ped], dtype=np.float64),
        np.array([r[4] for r in ped], dtype=np.float64),
        run.scene.occluders, run.ground_y, np.linalg.inv(pose), P2, size,
        # seated people (the Person distractor class) are sometimes taken for pedestrians
        gt_detect_scale=np.array([1.0 if persons[r[1]].label == "Pedestrian" else cfg.detector.person_rate for r in ped]),
    )
    det_of = {r[1]: bool(d) for r, d in zip(ped, detected, strict=True)}
    label_lines, object_lines = [], []
    for k, i, own, vis_px, vis, npts, fo, (x1, y1, x2, y2) in rows:
        pl = persons[i]
        x, y, z, ry, l, w, h = boxes[k]
        alpha = float(wrap_angle(ry - np.arctan2(x, z)))
        label_lines.append(" ".join([
            str(f), str(pl.track_id), pl.label, str(int(truncation_level(fo))), str(int(occlusion_level(vis))),
            _fmt(alpha), _fmt(x1), _fmt(y1), _fmt(x2), _fmt(y2), _fmt(h), _fmt(w), _fmt(l), _fmt(x), _fmt(y), _fmt(z),
            _fmt(float(wrap_angle(ry))),
        ]))
        object_lines.append(f"{f} {pl.track_id} {own} {vis_px} {vis:.4f} {npts} {fo:.4f} {int(det_of.get(i, False))}")
    return f, label_lines, object_lines, det


def _ignore_sigint() -> None:
    """Workers leave Ctrl-C to the parent, which stops the pool and reports it in one line."""
    import signal

    signal.signal(signal.SIGINT, signal.SIG_IGN)


def _frame_in_worker(f: int):
    return _frame(_JOB, f)


def simulate(
    scenario: str,
    num_frames: int,
    seed: int,
    out_root,
    seq_name: str = "0000",
    images: bool = True,
    lidar: bool = True,
    progress: bool = False,
    config: SimConfig | None = None,
    workers: int = 1,
) -> SimResult:
    """Simulate ``num_frames`` frames of ``scenario`` and write them as KITTI sequence ``seq_name``.

    Args:
        scenario: ``crossing``, ``crowd``, ``long_occlusion`` or ``robot_moving``.
        num_frames: sequence length (10 frames per second).
        seed: everything (scene, motion, appearance, lighting, noise, detections) follows from it;
            the same arguments give byte-identical files (whatever ``workers`` is).
        out_root: output folder; other sequences already there are kept (the seqmap is updated).
        seq_name: the sequence name (KITTI style, e.g. ``"0003"``).
        images: write camera frames (PNG).
        lidar: write LiDAR scans (``.bin``).
        progress: show a progress bar.
        config: sensor/detector settings (:class:`SimConfig`).
        workers: processes rendering frames in parallel (forked; 1 = in this process).
    """
    global _JOB
    cfg = config or SimConfig()
    out_root = Path(out_root)
    seq_name = str(seq_name)
    run = SceneRunner(scenario, num_frames, seed, cfg)
    split = out_root / "training"
    label_path = split / "label_02" / f"{seq_name}.txt"
    calib_path = split / "calib" / f"{seq_name}.txt"
    det_path = out_root / "detections" / f"{seq_name}.txt"
    poses_path = out_root / "poses" / f"{seq_name}.txt"
    seqmap_path = out_root / SEQMAP_NAME
    meta_dir = out_root / "sim" / seq_name
    img_dir = split / "image_02" / seq_name
    velo_dir = split / "velodyne" / seq_name
    for d, on in ((img_dir, images), (velo_dir, lidar)):
        if on:
            d.mkdir(parents=True, exist_ok=True)
        if d.is_dir():  # a rerun must not leave stale frames of an earlier run behind
            for old in d.iterdir():
                if old.suffix in (".png", ".bin") and old.stem.isdigit() and (not on or int(old.stem) >= num_frames):
                    old.unlink()
            if not on and not any(d.iterdir()):
                d.rmdir()

    job = _Job(run, images, lidar, img_dir, velo_dir)
    bar = None
    if progress:
        from tqdm import tqdm

        bar = tqdm(total=num_frames, desc=f"sim {scenario} {seq_name}", unit="frame", disable=None)
    results = []
    workers = max(1, int(workers))
    ctx = None
    if workers > 1 and num_frames > 1:
        import multiprocessing as mp

        if "fork" in mp.get_all_start_methods():
            ctx = mp.get_context("fork")
    if ctx is not None:
        _JOB = job
        try:
            with ctx.Pool(min(workers, num_frames), initializer=_ignore_sigint) as pool:
                for r in pool.imap(_frame_in_worker, range(num_frames), chunksize=2):
                    results.append(r)
                    if bar is not None:
                        bar.update(1)
        finally:
            _JOB = None
    else:
        for f in range(num_frames):
            results.append(_frame(job, f))
            if bar is not None:
                bar.update(1)
    if bar is not None:
        bar.close()
    results.sort(key=lambda r: r[0])
    label_lines = [ln for r in results for ln in r[1]]
    object_lines = [ln for r in results for ln in r[2]]
    dets = {r[0]: r[3] for r in results if len(r[3])}
    persons = run.scene.persons

    atomic_write_text(label_path, "\n".join(label_lines) + ("\n" if label_lines else ""))
    write_calibration(calib_path, run.calib)
    write_ab3dmot_detections(det_path, dets)
    atomic_write_text(poses_path, "".join(
        " ".join(f"{v:.9f}" for v in p[:3].ravel()) + "\n" for p in run.scene.ego_poses))
    seqmap = read_seqmap(seqmap_path) if seqmap_path.is_file() else {}
    seqmap[seq_name] = (0, num_frames)
    atomic_write_text(seqmap_path, "".join(f"{s} empty {a:06d} {b:06d}\n" for s, (a, b) in sorted(seqmap.items())))
    atomic_write_text(meta_dir / "objects.txt", "# frame track_id own_pixels visible_pixels visibility lidar_points "
                      "truncated_fraction detected\n" + "\n".join(object_lines) + ("\n" if object_lines else ""))
    meta = {
        "scenario": scenario,
        "seed": int(seed),
        "num_frames": int(num_frames),
        "seq_name": seq_name,
        "images": bool(images),
        "lidar": bool(lidar),
        "config": cfg.to_dict(),
        "identities": [
            {"track_id": p.track_id, "label": p.label, "spawn_frame": p.spawn_frame, "tags": list(p.tags),
             "box_lwh": [round(float(v), 4) for v in run.sizes[j]], "appearance": p.appearance.to_dict()}
            for j, p in enumerate(persons)
        ],
        "occluders": [asdict(o) for o in run.scene.occluders],
        "scene": run.scene.meta,
    }
    atomic_write_text(meta_dir / "meta.json", json.dumps(meta, indent=1, sort_keys=True) + "\n")
    return SimResult(
        root=out_root, seq_name=seq_name, scenario=scenario, seed=int(seed), num_frames=int(num_frames),
        label_path=label_path, calib_path=calib_path, detections_path=det_path, poses_path=poses_path,
        seqmap_path=seqmap_path, meta_path=meta_dir / "meta.json", objects_path=meta_dir / "objects.txt",
        image_dir=img_dir if images else None, velodyne_dir=velo_dir if lidar else None,
    )
