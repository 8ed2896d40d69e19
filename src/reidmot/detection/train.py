"""Training and evaluation of PointPillars on KITTI-style LiDAR data (object or tracking layout).

Data: each *sample* is one scan with its ground truth. Labels (camera frame, bottom centre) are
converted to LiDAR boxes ``[x, y, z, dx, dy, dz, heading]`` through the calibration; classes not in
the model (``DontCare``, ``Van``, ``Person``…) are dropped. As in OpenPCDet's KITTI setting, only
points inside the camera's field of view are used (``fov_points_only``).

Augmentation (training only, in this order, as OpenPCDet): random flip about the x axis (p = 0.5),
a random rotation about z in ``rot_range``, a random global scaling in ``scale_range``; then points
outside the range are removed, boxes with no BEV corner inside the range are dropped, the points are
shuffled and pillarised with ``max_pillars_train``. (OpenPCDet's ground-truth database sampling is
not implemented.)

Optimisation: AdamW (decoupled weight decay, as OpenPCDet's ``adam_onecycle`` with ``true_wd``),
one-cycle learning rate (``lr / div_factor`` → ``lr`` over ``pct_start`` of the steps, then cosine
annealing to ``lr / div_factor / 1e4``) with β₁ cycled 0.95 → 0.85, gradient-norm clipping at 10.
Checkpoints are written atomically after every epoch (``latest.pth`` and ``checkpoint_epoch_<e>.pth``);
training resumes from ``latest.pth`` with the same per-epoch random streams, so an interrupted and
resumed run follows the same schedule.
"""

from __future__ import annotations

import json
import math
import time
from collections.abc import Iterable, Sequence
from dataclasses import asdict, dataclass
from pathlib import Path

import numpy as np
import torch
from tqdm import tqdm

from reidmot.data.atomic import atomic_write_json
from reidmot.data.kitti import KittiTracking, read_velodyne
from reidmot.data.kitti_object import KittiObject
from reidmot.detection.anchors import generate_anchors
from reidmot.detection.checkpoint import read_checkpoint, save_training_checkpoint
from reidmot.detection.config import PointPillarsConfig
from reidmot.detection.detector import PointPillarsDetector, fov_mask
from reidmot.detection.losses import pointpillars_loss
from reidmot.detection.nms import bev_corners_lidar
from reidmot.detection.pillars import collate_pillars, pillarize
from reidmot.detection.pointpillars import PointPillars
from reidmot.detection.targets import assign_targets
from reidmot.geometry.frames import Calibration
from reidmot.geometry.iou import bev_iou

DEFAULT_IMAGE_SIZE = (1242, 375)


# ---------------------------------------------------------------------------------------------- data
@dataclass
class Sample:
    """One labelled scan, loaded lazily.

    Attributes:
        velodyne: path of the ``.bin`` scan (LiDAR frame).
        calib: calibration of the frame.
        gt_boxes_camera: ``(m, 7)`` ``[x, y, z, ry, l, w, h]`` camera-frame labels.
        gt_names: ``(m,)`` class names.
        image_size: ``(width, height)`` of the image (for the FOV crop).
        name: ``"<seq>/<frame>"`` or ``"<frame>"`` for messages.
    """

    velodyne: Path
    calib: Calibration
    gt_boxes_camera: np.ndarray
    gt_names: np.ndarray
    image_size: tuple[int, int]
    name: str

    def points(self) -> np.ndarray:
        return read_velodyne(self.velodyne)

    def gt_lidar(self, class_names: Sequence[str]) -> tuple[np.ndarray, np.ndarray]:
        """LiDAR boxes and 1-based class indices of the labels whose class the model predicts."""
        keep = np.isin(self.gt_names, list(class_names))
        boxes = self.gt_boxes_camera[keep]
        if len(boxes) == 0:
            return np.zeros((0, 7)), np.zeros(0, dtype=np.int64)
        lidar = self.calib.boxes_camera_to_lidar(boxes)
        labels = np.array([list(class_names).index(n) + 1 for n in self.gt_names[keep]], dtype=np.int64)
        return lidar, labels


def detect_layout(root) -> str:
    """``"object"`` (``label_2``/``velodyne/<frame>.bin``) or ``"tracking"`` (``label_02``)."""
    root = Path(root)
    for base in (root / "training", root):
        if (base / "label_2").is_dir():
            return "object"
        if (base / "label_02").is_dir():
            return "tracking"
    raise FileNotFoundError(f"{root}: no KITTI object (label_2/) or tracking (label_02/) labels found")


def object_samples(root, frames: Iterable[int] | None = None) -> list[Sample]:
    """Samples of a KITTI object layout (frames with a label file and a scan)."""
    ds = KittiObject(root)
    wanted = ds.frames() if frames is None else [int(f) for f in frames]
    out = []
    for f in wanted:
        if not (ds.has_labels(f) and ds.velodyne_path(f).is_file()):
            continue
        lab = ds.labels(f)
        out.append(Sample(ds.velodyne_path(f), ds.calibration(f), lab.boxes, lab.type,
                          ds.image_size(f) or DEFAULT_IMAGE_SIZE, f"{f:06d}"))
    return out


def tracking_samples(root, sequences: Iterable[str] | None = None, frames: Iterable[int] | None = None,
                     ) -> list[Sample]:
    """Samples of a KITTI tracking layout (``label_02`` + ``velodyne/<seq>/<frame>.bin``)."""
    ds = KittiTracking(root)
    seqs = ds.sequences() if sequences is None else [ds.sequence(s).name for s in sequences]
    out = []
    for name in seqs:
        seq = ds.sequence(name)
        if not seq.has_labels():
            continue
        labels = seq.labels()
        calib = seq.calibration()
        vdir = seq.root / "velodyne" / seq.name
        if not vdir.is_dir():
            continue
        avail = sorted(int(p.stem) for p in vdir.glob("*.bin") if p.stem.isdigit())
        if frames is not None:
            keep = {int(f) for f in frames}
            avail = [f for f in avail if f in keep]
        size = None
        for f in avail:
            lab = labels.in_frame(f)
            if size is None:
                p = seq.image_path(f)
                if p.is_file():
                    from PIL import Image

                    with Image.open(p) as im:
                        size = im.size
            out.append(Sample(seq.velodyne_path(f), calib, lab.boxes, lab.type, size or DEFAULT_IMAGE_SIZE,
                              f"{seq.name}/{f:06d}"))
    return out


def load_samples(root, layout: str = "auto", sequences=None, frames=None) -> list[Sample]:
    """Samples of either layout (``layout`` ``auto`` picks by the label folder)."""
    layout = detect_layout(root) if layout == "auto" else layout
    if layout == "object":
        return object_samples(root, frames)
    if layout == "tracking":
        return tracking_samples(root, sequences, frames)
    raise ValueError(f"unknown layout {layout!r}: use auto, object or tracking")


# ---------------------------------------------------------------------------------------------- augmentation
@dataclass(frozen=True)
class TrainConfig:
    """Optimisation and augmentation settings (defaults: OpenPCDet's KITTI PointPillars recipe)."""

    epochs: int = 80
    batch_size: int = 4
    lr: float = 0.003
    weight_decay: float = 0.01
    pct_start: float = 0.4
    div_factor: float = 10.0
    moms: tuple[float, float] = (0.95, 0.85)
    grad_clip: float = 10.0
    seed: int = 0
    augment: bool = True
    flip: bool = True
    rot_range: tuple[float, float] = (-math.pi / 4, math.pi / 4)
    scale_range: tuple[float, float] = (0.95, 1.05)
    max_iters_per_epoch: int | None = None
    cache_points: bool = True  # keep the FOV-cropped scans in memory between epochs
    num_threads: int | None = None  # torch CPU threads for this run (None: leave torch's setting)


def rotate_z(xy: np.ndarray, angle: float) -> np.ndarray:
    c, s = math.cos(angle), math.sin(angle)
    return np.column_stack([c * xy[:, 0] - s * xy[:, 1], s * xy[:, 0] + c * xy[:, 1]])


def augment(points: np.ndarray, boxes: np.ndarray, rng: np.random.Generator, tcfg: TrainConfig):
    """World flip (y → −y), rotation about z and global scaling of points ``(n, 4)`` and LiDAR boxes ``(m, 7)``."""
    points, boxes = points.copy(), boxes.copy()
    if tcfg.flip and rng.random() < 0.5:
        points[:, 1] = -points[:, 1]
        boxes[:, 1] = -boxes[:, 1]
        boxes[:, 6] = -boxes[:, 6]
    angle = rng.uniform(*tcfg.rot_range)
    points[:, :2] = rotate_z(points[:, :2], angle)
    if len(boxes):
        boxes[:, :2] = rotate_z(boxes[:, :2], angle)
        boxes[:, 6] += angle
    scale = rng.uniform(*tcfg.scale_range)
    points[:, :3] *= scale
    boxes[:, :6] *= scale
    return points, boxes


def boxes_in_range(boxes: np.ndarray, pc_range) -> np.ndarray:
    """Boxes with at least one BEV corner inside the x–y range (OpenPCDet ``min_num_corners=1``)."""
    if len(boxes) == 0:
        return np.zeros(0, dtype=bool)
    c = bev_corners_lidar(boxes)
    inside = (c[..., 0] >= pc_range[0]) & (c[..., 0] <= pc_range[3]) & (c[..., 1] >= pc_range[1]) & (
        c[..., 1] <= pc_range[4])
    return inside.any(axis=1)


def load_points(sample: Sample, cfg: PointPillarsConfig) -> np.ndarray:
    """The scan's points the model uses: ``num_point_features`` columns, FOV-cropped when configured."""
    pts = sample.points()[:, : cfg.num_point_features]
    if cfg.fov_points_only:
        pts = pts[fov_mask(pts, sample.calib, sample.image_size)]
    return pts


def prepare(sample: Sample, cfg: PointPillarsConfig, rng: np.random.Generator | None, tcfg: TrainConfig | None,
            points: np.ndarray | None = None):
    """Points and targets of one sample ready for pillarisation (augmented when ``rng`` is given).

    ``points`` may pass the result of :func:`load_points` (e.g. cached) to skip reading the scan.
    """
    pts = load_points(sample, cfg) if points is None else points
    boxes, labels = sample.gt_lidar(cfg.class_names)
    if rng is not None and tcfg is not None and tcfg.augment:
        pts, boxes = augment(pts, boxes, rng, tcfg)
    r = cfg.point_cloud_range
    m = (pts[:, 0] >= r[0]) & (pts[:, 0] <= r[3]) & (pts[:, 1] >= r[1]) & (pts[:, 1] <= r[4]) & (
        pts[:, 2] >= r[2]) & (pts[:, 2] <= r[5])
    pts = pts[m]
    keep = boxes_in_range(boxes, r)
    boxes, labels = boxes[keep], labels[keep]
    if rng is not None:
        pts = pts[rng.permutation(len(pts))]
    return pts.astype(np.float32), boxes, labels


# ---------------------------------------------------------------------------------------------- training
def _batch_loss(model: PointPillars, batch, anchors_grid, cfg: PointPillarsConfig, device):
    pillars, labels, targets = [], [], []
    for b, (pts, boxes, lab) in enumerate(batch):
        pillars.append(pillarize(torch.from_numpy(pts), cfg.point_cloud_range, cfg.voxel_size,
                                 cfg.max_points_per_pillar, cfg.max_pillars_train, batch_index=b))
        l, t = assign_targets(anchors_grid, torch.as_tensor(boxes, dtype=torch.float32),
                              torch.as_tensor(lab), cfg)
        labels.append(l)
        targets.append(t)
    p = collate_pillars(pillars).to(device)
    cls, box, dirs = model(p, batch_size=len(batch))
    return pointpillars_loss(cls, box, dirs, torch.stack(labels).to(device), torch.stack(targets).to(device),
                             model.anchors, cfg)


def train(cfg: PointPillarsConfig, tcfg: TrainConfig, samples: list[Sample], out_dir, *,
          val_samples: list[Sample] | None = None, resume: bool = True, device="cpu", progress: bool = True,
          eval_class: str = "Pedestrian", stop_after: int | None = None) -> dict:
    """Train and checkpoint into ``out_dir``; returns a summary (losses per epoch, evaluation).

    ``out_dir/latest.pth`` is resumed when present and ``resume`` is true. ``out_dir/train_log.json``
    holds the per-epoch mean losses; ``out_dir/metrics.json`` the held-out evaluation.
    ``stop_after`` ends this call after that many epochs (the schedule still spans ``tcfg.epochs``;
    a later call resumes), e.g. to split a long run into shorter jobs.
    """
    if not samples:
        raise ValueError("no training samples (need labels and velodyne scans)")
    threads_before = torch.get_num_threads()
    if tcfg.num_threads:
        torch.set_num_threads(int(tcfg.num_threads))
    try:
        return _train(cfg, tcfg, samples, out_dir, val_samples, resume, device, progress, eval_class, stop_after)
    finally:
        torch.set_num_threads(threads_before)


def _train(cfg, tcfg, samples, out_dir, val_samples, resume, device, progress, eval_class, stop_after) -> dict:
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    device = torch.device(device)
    torch.manual_seed(tcfg.seed)
    model = PointPillars(cfg).to(device)
    anchors_grid = generate_anchors(cfg)
    iters = math.ceil(len(samples) / tcfg.batch_size)
    if tcfg.max_iters_per_epoch:
        iters = min(iters, tcfg.max_iters_per_epoch)
    total_steps = max(1, iters * tcfg.epochs)
    opt = torch.optim.AdamW(model.parameters(), lr=tcfg.lr, betas=(tcfg.moms[0], 0.99), weight_decay=tcfg.weight_decay)
    sched = torch.optim.lr_scheduler.OneCycleLR(
        opt, max_lr=tcfg.lr, total_steps=total_steps, pct_start=tcfg.pct_start, div_factor=tcfg.div_factor,
        base_momentum=tcfg.moms[1], max_momentum=tcfg.moms[0], cycle_momentum=True, anneal_strategy="cos")
    start_epoch, history = 0, []
    latest = out_dir / "latest.pth"
    if resume and latest.is_file():
        ckpt = read_checkpoint(latest)
        stored = ckpt.get("reidmot", {}).get("config")
        if stored is not None and PointPillarsConfig.from_dict(dict(stored)) != cfg:
            raise ValueError(f"{latest} was trained with a different model config; use another --out or --no-resume")
        model.load_state_dict(ckpt["model_state"])
        opt.load_state_dict(ckpt["optimizer_state"])
        sched.load_state_dict(ckpt["scheduler_state"])
        start_epoch = int(ckpt["epoch"])
        history = json.loads(ckpt.get("reidmot", {}).get("history", "[]"))
    t_start = time.perf_counter()
    cache: dict[int, np.ndarray] = {}

    def points_of(i: int) -> np.ndarray:
        if not tcfg.cache_points:
            return load_points(samples[i], cfg)
        if i not in cache:
            cache[i] = load_points(samples[i], cfg)
        return cache[i]

    end_epoch = tcfg.epochs if stop_after is None else min(tcfg.epochs, start_epoch + int(stop_after))
    for epoch in range(start_epoch, end_epoch):
        model.train()
        rng = np.random.default_rng([tcfg.seed, epoch])
        torch.manual_seed(tcfg.seed * 100003 + epoch)
        order = rng.permutation(len(samples))
        sums: dict[str, float] = {}
        bar = tqdm(range(iters), desc=f"train epoch {epoch + 1}/{tcfg.epochs}", disable=None if progress else True, unit="it")
        for it in bar:
            idx = order[it * tcfg.batch_size:(it + 1) * tcfg.batch_size]
            batch = [prepare(samples[i], cfg, rng, tcfg, points_of(i)) for i in idx]
            loss, parts = _batch_loss(model, batch, anchors_grid, cfg, device)
            opt.zero_grad(set_to_none=True)
            loss.backward()
            torch.nn.utils.clip_grad_norm_(model.parameters(), tcfg.grad_clip)
            opt.step()
            sched.step()
            model.global_step += 1
            for k, v in parts.items():
                sums[k] = sums.get(k, 0.0) + v
            bar.set_postfix(loss=f"{parts['loss']:.3f}", lr=f"{sched.get_last_lr()[0]:.2e}")
        history.append({"epoch": epoch + 1, **{k: v / iters for k, v in sums.items()},
                        "lr": sched.get_last_lr()[0]})
        extra = {"history": json.dumps(history), "train_config": json.dumps(asdict(tcfg))}
        save_training_checkpoint(out_dir / f"checkpoint_epoch_{epoch + 1}.pth", model, cfg, opt, sched,
                                 epoch + 1, (epoch + 1) * iters, extra)
        save_training_checkpoint(latest, model, cfg, opt, sched, epoch + 1, (epoch + 1) * iters, extra)
        prev = out_dir / f"checkpoint_epoch_{epoch}.pth"
        if prev.is_file():
            prev.unlink()  # keep the latest epoch only (latest.pth duplicates it)
    summary = {"epochs": tcfg.epochs, "epochs_done": len(history), "iters_per_epoch": iters, "train_samples": len(samples),
               "train_seconds_this_run": time.perf_counter() - t_start, "history": history,
               "train_config": asdict(tcfg), "model_config": cfg.to_dict()}
    atomic_write_json(out_dir / "train_log.json", summary)
    if val_samples and len(history) >= tcfg.epochs:
        det = PointPillarsDetector.from_model(model, classes=None)
        summary["evaluation"] = evaluate(det, val_samples, class_name=eval_class, progress=progress)
        atomic_write_json(out_dir / "metrics.json", summary["evaluation"])
    return summary


# ---------------------------------------------------------------------------------------------- evaluation
def precision_recall(pred_boxes: list[np.ndarray], pred_scores: list[np.ndarray], gt_boxes: list[np.ndarray],
                     iou_thresh: float = 0.5, score_threshs: Sequence[float] = (0.1, 0.3, 0.5),
                     ignore_boxes: list[np.ndarray] | None = None) -> dict:
    """Greedy BEV-IoU matching per frame (camera-frame boxes): precision/recall at score thresholds and AP.

    A prediction is a true positive if its BEV IoU with a not yet matched ground-truth box of its frame
    is ≥ ``iou_thresh`` (predictions visited by decreasing score). AP is the area under the
    precision–recall curve with precision made monotone (all-point interpolation).
    ``ignore_boxes`` (per frame) are "don't care" regions: an unmatched prediction overlapping one at
    ``iou_thresh`` or more counts neither as a true nor as a false positive.
    """
    records = []  # (score, tp)
    n_gt = sum(len(g) for g in gt_boxes)
    ignore_boxes = ignore_boxes if ignore_boxes is not None else [np.zeros((0, 7))] * len(gt_boxes)
    for pb, ps, gb, ib in zip(pred_boxes, pred_scores, gt_boxes, ignore_boxes, strict=True):
        order = np.argsort(-ps, kind="stable")
        iou = bev_iou(pb[order], gb) if len(pb) and len(gb) else np.zeros((len(pb), len(gb)))
        ign = bev_iou(pb[order], ib).max(axis=1) >= iou_thresh if len(pb) and len(ib) else np.zeros(len(pb), bool)
        used = np.zeros(len(gb), dtype=bool)
        for r, i in enumerate(order):
            tp = False
            if len(gb):
                cand = np.where(used, -1.0, iou[r])
                j = int(np.argmax(cand))
                if cand[j] >= iou_thresh:
                    used[j] = True
                    tp = True
            if not tp and ign[r]:
                continue
            records.append((float(ps[i]), tp))
    records.sort(key=lambda x: -x[0])
    scores = np.array([r[0] for r in records])
    tps = np.array([r[1] for r in records], dtype=bool)
    out = {"num_gt": int(n_gt), "num_pred": int(len(records)), "iou_thresh": iou_thresh, "at": {}}
    for t in score_threshs:
        m = scores >= t
        tp = int(tps[m].sum())
        fp = int(m.sum() - tp)
        out["at"][f"{t:g}"] = {
            "tp": tp, "fp": fp, "fn": int(n_gt - tp),
            "precision": tp / max(tp + fp, 1), "recall": tp / max(n_gt, 1),
        }
    if len(records) and n_gt:
        ctp = np.cumsum(tps)
        prec = ctp / np.arange(1, len(tps) + 1)
        rec = ctp / n_gt
        prec = np.maximum.accumulate(prec[::-1])[::-1]
        r_prev = np.concatenate([[0.0], rec[:-1]])
        out["ap"] = float(np.sum((rec - r_prev) * prec))
    else:
        out["ap"] = 0.0
    return out


#: ground truth of these classes is "don't care" when evaluating the key class (KITTI's convention)
SIMILAR_CLASSES = {"Pedestrian": ("Person", "Person_sitting"), "Car": ("Van",)}


def count_points_in_boxes(points: np.ndarray, boxes_lidar: np.ndarray) -> np.ndarray:
    """Number of points ``(n, 3+)`` inside each LiDAR box ``(m, 7)`` (yaw-rotated, gravity centre)."""
    out = np.zeros(len(boxes_lidar), dtype=np.int64)
    for k, b in enumerate(boxes_lidar):
        d = points[:, :2] - b[:2]
        c, s = math.cos(-b[6]), math.sin(-b[6])
        u, v = c * d[:, 0] - s * d[:, 1], s * d[:, 0] + c * d[:, 1]
        out[k] = int(((np.abs(u) <= b[3] / 2) & (np.abs(v) <= b[4] / 2) & (np.abs(points[:, 2] - b[2]) <= b[5] / 2)).sum())
    return out


def _bev_distance(boxes_camera: np.ndarray) -> np.ndarray:
    """Ground-plane distance (metres) of camera-frame boxes from the camera: ``sqrt(x² + z²)``."""
    return np.hypot(boxes_camera[:, 0], boxes_camera[:, 2]) if len(boxes_camera) else np.zeros(0)


def _band_results(preds, scores, gts, ignored, edges, iou_thresh) -> dict:
    """Precision/recall/AP per distance band ``[edges[k], edges[k + 1])`` (metres from the camera, BEV).

    In a band, ground truth of the band counts; ground truth of the other bands is "don't care" (a
    detection just across the edge of its box is neither a hit nor a false positive); predictions count
    in the band of their own centre.
    """
    out = {}
    for lo, hi in zip(edges[:-1], edges[1:], strict=True):
        bp, bs, bg, bi = [], [], [], []
        for p, sc, g, ig in zip(preds, scores, gts, ignored, strict=True):
            dp, dg = _bev_distance(p), _bev_distance(g)
            keep_p = (dp >= lo) & (dp < hi)
            keep_g = (dg >= lo) & (dg < hi)
            bp.append(p[keep_p])
            bs.append(sc[keep_p])
            bg.append(g[keep_g])
            bi.append(np.concatenate([ig.reshape(-1, 7), g[~keep_g]]))
        out[f"{lo:g}-{hi:g}"] = precision_recall(bp, bs, bg, iou_thresh, ignore_boxes=bi)
    return out


def evaluate(detector: PointPillarsDetector, samples: list[Sample], class_name: str = "Pedestrian",
             iou_thresh: float = 0.5, progress: bool = True, min_points: int = 0,
             distance_bands: Sequence[float] | None = None, also_min_points: Sequence[int] = ()) -> dict:
    """Detect in ``samples`` and score ``class_name`` against the labels at BEV IoU ``iou_thresh``.

    Ground truth outside the model's x–y range is not counted; ground truth with fewer than
    ``min_points`` LiDAR points inside its box, and boxes of the neighbouring class (``Person`` for
    ``Pedestrian``, ``Van`` for ``Car``) are "don't care" (neither missed nor, when detected, a false
    positive). Boxes are compared in the camera frame (so this also checks the
    LiDAR → camera conversion of the outputs). ``distance_bands`` (increasing edges in metres, BEV
    distance from the camera) adds ``"bands"``: the same scores per band (see :func:`_band_results`).
    ``also_min_points``: the same scores for each of these ``min_points`` values too, from the same
    detections (one detection pass), under ``"by_min_points"``.
    """
    if distance_bands is not None:
        edges = [float(e) for e in distance_bands]
        if len(edges) < 2 or any(b <= a for a, b in zip(edges[:-1], edges[1:], strict=True)):
            raise ValueError(f"distance bands must be at least two increasing edges, got {distance_bands}")
    rules = [int(min_points), *(int(m) for m in also_min_points)]
    cfg = detector.cfg
    preds, scores = [], []
    gts: dict[int, list] = {m: [] for m in rules}
    ignored: dict[int, list] = {m: [] for m in rules}
    for s in tqdm(samples, desc="evaluate", disable=None if progress else True, unit="scan"):
        pts = s.points()
        d = detector.detect_scan(pts, s.calib, s.image_size)
        d = d.subset(d.labels == class_name)
        preds.append(d.boxes)
        scores.append(d.scores)
        g = s.gt_boxes_camera[s.gt_names == class_name]
        if len(g):
            g = g[boxes_in_range(s.calib.boxes_camera_to_lidar(g), cfg.point_cloud_range)]
        inside = count_points_in_boxes(pts, s.calib.boxes_camera_to_lidar(g)) if any(rules) and len(g) else None
        # KITTI's neighbouring classes: a detection of a seated Person (or of a Van as a Car) is not an error
        similar = s.gt_boxes_camera[np.isin(s.gt_names, SIMILAR_CLASSES.get(class_name, ()))]
        for m in rules:
            few = inside < m if (m > 0 and inside is not None) else np.zeros(len(g), dtype=bool)
            gts[m].append(g[~few])
            ignored[m].append(np.concatenate([g[few], similar]))

    def score(m: int) -> dict:
        res = precision_recall(preds, scores, gts[m], iou_thresh, ignore_boxes=ignored[m])
        if distance_bands is not None:
            res["bands"] = _band_results(preds, scores, gts[m], ignored[m], edges, iou_thresh)
        res.update({"class": class_name, "frames": len(samples), "min_points": m,
                    "ignored_gt": int(sum(len(i) for i in ignored[m])), "latency_ms": detector.times.ms_per_scan()})
        return res

    res = score(rules[0])
    if also_min_points:
        res["by_min_points"] = {str(m): score(m) for m in rules[1:]}
    return res
