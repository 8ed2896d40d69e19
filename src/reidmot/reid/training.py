"""ReID training (``reidmot reid train``): CE + batch-hard triplet on a BNNeck model, P×K batches.

Presets (:data:`PRESETS`; any field can be overridden):

* ``paper`` — the paper's recipe: AdamW, lr 1e-3, batch 32 (8 ids × 4), triplet margin 1.0, 400 epochs,
  10-epoch linear warm-up (from 0.1 × lr) then reduce-on-plateau (×0.1 after 10 epochs without improvement of
  the validation mAP, or of the training loss when there is no validation split).
* ``strong_baseline`` — Luo et al.'s "bag of tricks": Adam, lr 3.5e-4, weight decay 5e-4, batch 64 (16 × 4),
  margin 0.3, label smoothing 0.1, 120 epochs, 10-epoch warm-up, step decay ×0.1 at epochs 40 and 70.

Both use flip / pad-crop / random-erasing augmentation (:mod:`reidmot.reid.transforms`).

Honest model selection: ``val_fraction`` (default 0.1; at least 2 identities, none with fewer than 4 training
identities) of the *training* identities are held out (:func:`holdout_validation`) as a validation
query/gallery split; ``best.pt`` and the plateau schedule use its mAP. The test split (Market-1501's
query/gallery, KITTI-ReID's evaluation sequences) is evaluated once, at the end, with ``best.pt`` (``last.pt``
without validation) and written to ``test_metrics.json``. Every epoch writes,
atomically, ``<out_dir>/last.pt`` (model, optimiser, schedule, scaler, history, RNG state), ``best.pt`` when the
validation mAP improves, and ``metrics.csv`` (one row per epoch, ``val_*`` columns). ``resume=True`` (or a checkpoint path)
continues an interrupted run exactly where it stopped. ``amp=True`` trains with float16 autocast + gradient
scaling on CUDA (bfloat16 autocast on CPU).

Multi-GPU: launch the same command with ``torchrun --nproc_per_node=N -m reidmot.cli reid train …``; the
environment variables set by torchrun (``WORLD_SIZE``, ``RANK``, ``LOCAL_RANK``) switch on
DistributedDataParallel (NCCL on CUDA, Gloo on CPU); each rank takes every N-th P×K batch (the effective batch
is N × batch_size), and only rank 0 evaluates and writes files.
"""

from __future__ import annotations

import io
import json
import os
import time
from dataclasses import asdict, dataclass, fields
from pathlib import Path

import numpy as np
import torch
from tqdm import tqdm

from reidmot.data.atomic import atomic_write_bytes, atomic_write_csv
from reidmot.reid.datasets import ReIDImageDataset, load_reid_split
from reidmot.reid.embedder import TorchEmbedder
from reidmot.reid.evaluation import evaluate_embedder
from reidmot.reid.losses import ReIDLoss
from reidmot.reid.models import OSNET_MODELS, ReIDModel, build_model
from reidmot.reid.samplers import PKBatchSampler
from reidmot.reid.transforms import AugmentConfig, EvalTransform, TrainTransform
from reidmot.reid.weights import load_weights

PRESETS: dict[str, dict] = {
    "paper": dict(
        optimizer="adamw",
        lr=1e-3,
        weight_decay=5e-4,
        batch_size=32,
        num_instances=4,
        epochs=400,
        warmup_epochs=10,
        scheduler="plateau",
        plateau_patience=10,
        plateau_factor=0.1,
        margin=1.0,
        label_smoothing=0.0,
    ),
    "strong_baseline": dict(
        optimizer="adam",
        lr=3.5e-4,
        weight_decay=5e-4,
        batch_size=64,
        num_instances=4,
        epochs=120,
        warmup_epochs=10,
        scheduler="step",
        milestones=(40, 70),
        gamma=0.1,
        margin=0.3,
        label_smoothing=0.1,
    ),
}
CSV_COLUMNS = ("epoch", "lr", "loss", "ce", "triplet", "acc", "val_mAP", "val_rank1", "val_rank5", "val_rank10", "time_s")


@dataclass
class TrainConfig:
    """Every training knob (units: epochs, images, learning rate per step)."""

    data: str = ""
    data_format: str = "market"
    out_dir: str = "runs/reid"
    model: str = "resnet18"
    embedding_dim: int = 512
    pretrained: str | bool = False
    init: str | None = None
    input_size: tuple[int, int] = (256, 128)
    preset: str = "paper"
    optimizer: str = "adamw"
    lr: float = 1e-3
    weight_decay: float = 5e-4
    batch_size: int = 32
    num_instances: int = 4
    epochs: int = 400
    warmup_epochs: int = 10
    warmup_factor: float = 0.1
    scheduler: str = "plateau"
    milestones: tuple[int, ...] = (40, 70)
    gamma: float = 0.1
    plateau_patience: int = 10
    plateau_factor: float = 0.1
    min_lr: float = 1e-7
    margin: float = 1.0
    label_smoothing: float = 0.0
    classifier_scale: float = 16.0
    augment: bool = True
    amp: bool = False
    device: str = "cpu"
    seed: int = 0
    num_workers: int = 0
    eval_every: int = 1
    max_batches_per_epoch: int | None = None
    kitti_cache: str | None = None
    train_sequences: tuple[str, ...] = ()
    eval_sequences: tuple[str, ...] = ()
    eval_fraction: float = 0.0
    val_fraction: float = 0.1
    progress: bool = True

    @classmethod
    def from_preset(cls, preset: str = "paper", **overrides) -> TrainConfig:
        """The preset's values, then every override that is not ``None``."""
        if preset not in PRESETS:
            raise ValueError(f"unknown preset {preset!r}; choose from {', '.join(PRESETS)}")
        vals = dict(PRESETS[preset], preset=preset)
        known = {f.name for f in fields(cls)}
        for k, v in overrides.items():
            if k not in known:
                raise ValueError(f"unknown training option {k!r}")
            if v is not None:
                vals[k] = v
        cfg = cls(**vals)
        cfg.input_size = tuple(int(v) for v in cfg.input_size)
        cfg.milestones = tuple(int(v) for v in cfg.milestones)
        cfg.train_sequences = tuple(cfg.train_sequences)
        cfg.eval_sequences = tuple(cfg.eval_sequences)
        return cfg

    def to_dict(self) -> dict:
        d = asdict(self)
        for k, v in d.items():
            if isinstance(v, tuple):
                d[k] = list(v)
        return d


def holdout_validation(train_samples, fraction: float, seed: int = 0, num_pseudo_cams: int = 2):
    """Hold out ``fraction`` of the training identities (at least 2, leaving at least 2 for training; none when
    ``fraction`` is 0 or there are fewer than 4 identities) as a validation query/gallery split.

    Returns ``(train, val_query, val_gallery, val_pids)``: ``train`` relabelled ``0…C'-1``; validation samples keep
    their (training) identity; identities seen by one camera get contiguous pseudo-camera segments so that the
    Market protocol keeps temporally distant positives. Deterministic for a seed.
    """
    from reidmot.data.image_folder import query_gallery_split
    from reidmot.data.market1501 import ReIDSample, relabel
    from reidmot.reid.calibration import with_segment_cameras

    pids = sorted({s.pid for s in train_samples})
    n_val = 0
    if fraction > 0 and len(pids) >= 4:
        n_val = min(max(2, int(round(fraction * len(pids)))), len(pids) - 2)
    rng = np.random.default_rng([int(seed), 7919])
    val_pids = set(int(p) for p in rng.choice(pids, n_val, replace=False)) if n_val else set()
    rest = [s for s in train_samples if s.pid not in val_pids]
    val = [ReIDSample(s.path, s.pid + 1, s.camid) for s in train_samples if s.pid in val_pids]  # ids > 0
    q, g = query_gallery_split(with_segment_cameras(val, num_pseudo_cams)) if val else ([], [])
    train, _ = relabel(rest)
    return train, q, g, sorted(val_pids)


class LRSchedule:
    """Warm-up then step decay or reduce-on-plateau; the learning rate is set once per epoch."""

    def __init__(self, cfg: TrainConfig):
        if cfg.scheduler not in ("plateau", "step"):
            raise ValueError(f"scheduler must be 'plateau' or 'step', got {cfg.scheduler!r}")
        self.cfg = cfg
        self.plateau_scale = 1.0
        self.best = -float("inf")
        self.bad_epochs = 0

    def lr(self, epoch: int) -> float:
        c = self.cfg
        warm = 1.0
        if epoch < c.warmup_epochs:
            warm = c.warmup_factor + (1.0 - c.warmup_factor) * epoch / c.warmup_epochs
        if c.scheduler == "step":
            decay = c.gamma ** sum(epoch >= m for m in c.milestones)
            return c.lr * warm * decay
        return max(c.lr * warm * self.plateau_scale, c.min_lr)

    def observe(self, epoch: int, score: float) -> None:
        """Feed the epoch's score (higher is better); only the plateau schedule uses it, after warm-up."""
        if self.cfg.scheduler != "plateau" or epoch < self.cfg.warmup_epochs or not np.isfinite(score):
            return
        if score > self.best + 1e-4 * abs(self.best if np.isfinite(self.best) else 0.0):
            self.best, self.bad_epochs = score, 0
        else:
            self.bad_epochs += 1
            if self.bad_epochs > self.cfg.plateau_patience:
                self.plateau_scale *= self.cfg.plateau_factor
                self.bad_epochs = 0

    def state_dict(self) -> dict:
        return {"plateau_scale": self.plateau_scale, "best": self.best, "bad_epochs": self.bad_epochs}

    def load_state_dict(self, d: dict) -> None:
        self.plateau_scale, self.best, self.bad_epochs = d["plateau_scale"], d["best"], d["bad_epochs"]


def _dist_info() -> tuple[int, int, int]:
    world = int(os.environ.get("WORLD_SIZE", "1"))
    return world, int(os.environ.get("RANK", "0")), int(os.environ.get("LOCAL_RANK", "0"))


def _save(path: Path, obj) -> None:
    buf = io.BytesIO()
    torch.save(obj, buf)
    atomic_write_bytes(path, buf.getvalue())


def _write_csv(path: Path, history: list[dict]) -> None:
    atomic_write_csv(path, history, CSV_COLUMNS)


def init_from(model: ReIDModel, path) -> None:
    """Initialise ``model`` from a reidmot checkpoint or a Torchreid OSNet checkpoint (classifier skipped)."""
    from reidmot.reid.osnet import load_torchreid_osnet

    ck = load_weights(path)  # one-line error naming the file when unreadable
    if isinstance(ck, dict) and "model" in ck and "model_config" in ck:
        sd = {k: v for k, v in ck["model"].items() if "classifier" not in k}
        res = model.load_state_dict(sd, strict=False)
        missing = [k for k in res.missing_keys if "classifier" not in k]
        if missing or res.unexpected_keys:
            raise ValueError(
                f"{path}: does not match {model.config.name}/d={model.config.embedding_dim}: "
                f"missing {missing[:5]}, unexpected {res.unexpected_keys[:5]}"
            )
        return
    if model.config.name in OSNET_MODELS:
        load_torchreid_osnet(model.backbone.net, path)
        return
    raise ValueError(f"{path}: not a reidmot ReID checkpoint")


def train(cfg: TrainConfig, resume=False) -> dict:
    """Run training; returns ``{"history", "best_mAP" (validation), "test" (test metrics of the selected
    checkpoint, or ``None``), "last", "best", "metrics_csv", …}`` (paths as strings)."""
    world, rank, local_rank = _dist_info()
    distributed = world > 1
    if distributed:
        import torch.distributed as dist

        backend = "nccl" if torch.cuda.is_available() and cfg.device.startswith("cuda") else "gloo"
        dist.init_process_group(backend)
        device = torch.device(f"cuda:{local_rank}") if backend == "nccl" else torch.device("cpu")
        if backend == "nccl":
            torch.cuda.set_device(device)
    else:
        device = torch.device(cfg.device)
    is_main = rank == 0
    out = Path(cfg.out_dir)
    torch.manual_seed(cfg.seed)

    if distributed and not is_main:
        torch.distributed.barrier()  # rank 0 cuts the KITTI-ReID crops (if any) first
    split = load_reid_split(
        cfg.data,
        cfg.data_format,
        cache_dir=cfg.kitti_cache or (out / "kitti_reid"),
        train_sequences=cfg.train_sequences,
        eval_sequences=cfg.eval_sequences,
        eval_fraction=cfg.eval_fraction,
        progress=cfg.progress and is_main,
    )
    if distributed and is_main:
        torch.distributed.barrier()
    if not split.train:
        raise ValueError(f"{cfg.data}: no training images ({split.summary()})")
    # model selection and the plateau schedule use identities held out of the TRAINING set; the test split
    # (query/gallery) is evaluated once, at the end
    train_samples, val_query, val_gallery, val_pids = holdout_validation(split.train, cfg.val_fraction, cfg.seed)
    num_classes = len({s.pid for s in train_samples})
    model = build_model(
        cfg.model,
        cfg.embedding_dim,
        num_classes,
        cfg.pretrained,
        input_size=cfg.input_size,
        classifier_scale=cfg.classifier_scale,
    )
    if cfg.init:
        init_from(model, cfg.init)
    model.to(device)
    params = [p for p in model.parameters() if p.requires_grad]
    if cfg.optimizer == "adamw":
        opt = torch.optim.AdamW(params, lr=cfg.lr, weight_decay=cfg.weight_decay)
    elif cfg.optimizer == "adam":
        opt = torch.optim.Adam(params, lr=cfg.lr, weight_decay=cfg.weight_decay)
    elif cfg.optimizer == "sgd":
        opt = torch.optim.SGD(params, lr=cfg.lr, weight_decay=cfg.weight_decay, momentum=0.9, nesterov=True)
    else:
        raise ValueError(f"optimizer must be adamw, adam or sgd, got {cfg.optimizer!r}")
    sched = LRSchedule(cfg)
    use_cuda_amp = cfg.amp and device.type == "cuda"
    scaler = torch.amp.GradScaler("cuda", enabled=use_cuda_amp)
    criterion = ReIDLoss(cfg.margin, cfg.label_smoothing)

    history: list[dict] = []
    best_map, start_epoch = -1.0, 0
    resume_path = (out / "last.pt") if resume is True else (Path(resume) if resume else None)
    if resume_path is not None:
        if not resume_path.is_file():
            raise FileNotFoundError(f"no checkpoint to resume from: {resume_path}")
        ck = load_weights(resume_path)
        model.load_state_dict(ck["model"])
        opt.load_state_dict(ck["optimizer"])
        sched.load_state_dict(ck["scheduler"])
        scaler.load_state_dict(ck["scaler"])
        history, best_map, start_epoch = list(ck["history"]), float(ck["best_mAP"]), int(ck["epoch"]) + 1
        torch.set_rng_state(ck["torch_rng"])

    net = model
    if distributed:
        net = torch.nn.parallel.DistributedDataParallel(model, device_ids=[device] if device.type == "cuda" else None)
    transform = TrainTransform(cfg.input_size, AugmentConfig() if cfg.augment else AugmentConfig(0, 0, 0))
    dataset = ReIDImageDataset(train_samples, transform if cfg.augment else EvalTransform(cfg.input_size), cfg.seed)
    sampler = PKBatchSampler(
        [s.pid for s in train_samples], cfg.batch_size, cfg.num_instances, cfg.seed, rank, world, cfg.max_batches_per_epoch
    )
    has_eval = bool(val_query) and bool(val_gallery) and cfg.eval_every > 0
    last_path, best_path, csv_path = out / "last.pt", out / "best.pt", out / "metrics.csv"

    for epoch in range(start_epoch, cfg.epochs):
        t0 = time.perf_counter()
        lr = sched.lr(epoch)
        for g in opt.param_groups:
            g["lr"] = lr
        sampler.set_epoch(epoch)
        dataset.set_epoch(epoch)
        loader = torch.utils.data.DataLoader(
            dataset, batch_sampler=sampler, num_workers=cfg.num_workers, pin_memory=device.type == "cuda"
        )
        net.train()
        sums = {"loss": 0.0, "ce": 0.0, "triplet": 0.0, "acc": 0.0}
        n = 0
        bar = tqdm(loader, desc=f"epoch {epoch + 1}/{cfg.epochs}", leave=False,
                   disable=None if (cfg.progress and is_main) else True)  # None: off when not a terminal
        for x, y, _cam in bar:
            x, y = x.to(device, non_blocking=True), y.to(device, non_blocking=True)
            with torch.autocast(device.type, dtype=torch.float16 if device.type == "cuda" else torch.bfloat16, enabled=cfg.amp):
                f_norm, logits = net(x, return_logits=True)
            loss, parts = criterion(f_norm.float(), logits.float(), y)
            opt.zero_grad(set_to_none=True)
            scaler.scale(loss).backward()
            scaler.step(opt)
            scaler.update()
            sums["loss"] += float(loss.detach())
            for k in ("ce", "triplet", "acc"):
                sums[k] += float(parts[k])
            n += 1
            bar.set_postfix(loss=f"{sums['loss'] / n:.3f}")
        row = {"epoch": epoch + 1, "lr": lr, **{k: v / max(n, 1) for k, v in sums.items()}}
        if distributed:
            t = torch.tensor([row["loss"]], device=device)
            torch.distributed.all_reduce(t)
            row["loss"] = float(t) / world
        mAP = None
        if has_eval and ((epoch + 1) % cfg.eval_every == 0 or epoch + 1 == cfg.epochs):
            if is_main:
                m = evaluate_embedder(TorchEmbedder(model, device=str(device)), val_query, val_gallery, progress=cfg.progress)
                mAP = m.mAP
                row.update(val_mAP=m.mAP, val_rank1=m.rank(1), val_rank5=m.rank(5), val_rank10=m.rank(10))
            if distributed:
                t = torch.tensor([mAP if mAP is not None else float("nan")], device=device)
                torch.distributed.broadcast(t, 0)
                mAP = float(t)
        sched.observe(epoch, mAP if (mAP is not None and np.isfinite(mAP)) else -row["loss"])
        row["time_s"] = time.perf_counter() - t0
        history.append(row)
        if is_main:
            improved = mAP is not None and mAP > best_map
            if improved:
                best_map = float(mAP)
            ck = {
                "model_config": model.config.to_dict(),
                "model": model.state_dict(),
                "optimizer": opt.state_dict(),
                "scheduler": sched.state_dict(),
                "scaler": scaler.state_dict(),
                "epoch": epoch,
                "history": history,
                "best_mAP": best_map,
                "train_config": cfg.to_dict(),
                "torch_rng": torch.get_rng_state(),
            }
            _save(last_path, ck)
            if improved:
                _save(best_path, ck)
            _write_csv(csv_path, history)
            msg = f"epoch {epoch + 1}: loss {row['loss']:.4f} (ce {row['ce']:.3f}, tri {row['triplet']:.3f})"
            if mAP is not None:
                msg += f", val mAP {mAP:.4f}, val rank-1 {row['val_rank1']:.4f}"
            if cfg.progress:
                tqdm.write(msg)
    test = None
    if is_main and split.query and split.gallery:  # the test split, once, with the selected model
        sel = best_path if best_path.is_file() else last_path
        model.load_state_dict(load_weights(sel)["model"])
        m = evaluate_embedder(TorchEmbedder(model, device=str(device)), split.query, split.gallery, progress=False)
        test = {"checkpoint": str(sel), "mAP": m.mAP, "rank1": m.rank(1), "rank5": m.rank(5), "rank10": m.rank(10),
                "num_queries": m.num_queries}
        atomic_write_bytes(out / "test_metrics.json", json.dumps(test, indent=1).encode())
    if distributed:
        torch.distributed.barrier()
        torch.distributed.destroy_process_group()
    return {
        "history": history,
        "best_mAP": best_map,
        "test": test,
        "val_identities": len(val_pids),
        "last": str(last_path),
        "best": str(best_path) if best_path.is_file() else None,
        "metrics_csv": str(csv_path),
        "num_classes": num_classes,
        "split": split.summary(),
        "rank": rank,
    }
