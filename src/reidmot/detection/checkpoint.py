"""Loading OpenPCDet checkpoints strictly, and saving/resuming reidmot training checkpoints.

OpenPCDet's ``pointpillar_7728.pth`` is a ``torch.save`` dict whose ``model_state`` maps the
parameter names of :class:`reidmot.detection.pointpillars.PointPillars` (identical to OpenPCDet's:
no key mapping is needed) to tensors. Loading is strict: any missing, unexpected or mis-shaped key
raises :class:`CheckpointMismatchError` listing all of them.

reidmot's own checkpoints add ``"reidmot": {"format": ..., "config": PointPillarsConfig.to_dict()}``
plus the optimizer/scheduler state, epoch and iteration, so that training can resume and the
detector can rebuild a non-default architecture.
"""

from __future__ import annotations

import io
from collections.abc import Mapping
from pathlib import Path

import torch

from reidmot.data.atomic import atomic_write_bytes
from reidmot.detection.config import PointPillarsConfig

FORMAT = "reidmot-pointpillars-v1"

# Keys that OpenPCDet checkpoints may carry but that are not parameters of this implementation.
# (None today: the names are identical. Kept explicit so a future mapping is documented here.)
KEY_MAPPING: dict[str, str] = {}


class CheckpointMismatchError(ValueError):
    """A state dict that does not match the model (``missing``, ``unexpected``, ``mismatched`` keys)."""

    def __init__(self, source: str, missing: list[str], unexpected: list[str], mismatched: list[tuple]):
        self.missing, self.unexpected, self.mismatched = missing, unexpected, mismatched
        lines = [f"checkpoint {source} does not match the PointPillars model:"]
        if missing:
            lines.append(f"  missing keys ({len(missing)}): " + ", ".join(missing))
        if unexpected:
            lines.append(f"  unexpected keys ({len(unexpected)}): " + ", ".join(unexpected))
        if mismatched:
            lines.append(
                f"  mis-shaped keys ({len(mismatched)}): "
                + ", ".join(f"{k} (checkpoint {tuple(a)}, model {tuple(b)})" for k, a, b in mismatched)
            )
        super().__init__("\n".join(lines))


def read_checkpoint(path) -> dict:
    """``torch.load`` a checkpoint on the CPU (weights only; tensors, numbers, strings, dicts)."""
    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"checkpoint not found: {path}")
    try:
        obj = torch.load(path, map_location="cpu", weights_only=True)
    except Exception as err:  # pickle errors, truncated files…
        raise ValueError(f"cannot read checkpoint {path}: {err}") from err
    if not isinstance(obj, Mapping):
        raise ValueError(f"checkpoint {path} holds a {type(obj).__name__}, expected a dict")
    return dict(obj)


def extract_state_dict(ckpt: Mapping) -> dict[str, torch.Tensor]:
    """The model weights of a checkpoint: its ``model_state`` (OpenPCDet), ``state_dict``, or itself."""
    for key in ("model_state", "state_dict"):
        if key in ckpt and isinstance(ckpt[key], Mapping):
            state = ckpt[key]
            break
    else:
        state = ckpt
    state = {KEY_MAPPING.get(k, k): v for k, v in state.items()}
    # DataParallel / DistributedDataParallel prefixes
    if state and all(k.startswith("module.") for k in state):
        state = {k[len("module.") :]: v for k, v in state.items()}
    return state


def check_state_dict(
    model: torch.nn.Module, state: Mapping[str, torch.Tensor], source: str = "<state dict>"
) -> None:
    """Raise :class:`CheckpointMismatchError` unless ``state`` has exactly the model's keys and shapes."""
    expected = model.state_dict()
    missing = sorted(k for k in expected if k not in state)
    unexpected = sorted(k for k in state if k not in expected)
    mismatched = []
    for k in sorted(set(expected) & set(state)):
        v = state[k]
        shape = tuple(v.shape) if hasattr(v, "shape") else None
        if shape != tuple(expected[k].shape):
            mismatched.append((k, shape if shape is not None else (), tuple(expected[k].shape)))
    if missing or unexpected or mismatched:
        raise CheckpointMismatchError(source, missing, unexpected, mismatched)


def load_weights(model: torch.nn.Module, state_or_path, source: str | None = None) -> dict:
    """Load weights strictly into ``model`` from a path, a checkpoint dict or a bare state dict.

    Returns the checkpoint dict (for its extra entries).
    """
    if isinstance(state_or_path, (str, Path)):
        ckpt = read_checkpoint(state_or_path)
        source = source or str(state_or_path)
    else:
        ckpt = dict(state_or_path)
        source = source or "<state dict>"
    state = extract_state_dict(ckpt)
    check_state_dict(model, state, source)
    model.load_state_dict(state, strict=True)
    return ckpt


def config_from_checkpoint(ckpt: Mapping) -> PointPillarsConfig:
    """The model configuration stored by reidmot training, else OpenPCDet's KITTI default with OpenPCDet's
    own NMS overlap (``nms_overlap="openpcdet"``), so that its checkpoints give its boxes."""
    meta = ckpt.get("reidmot")
    if isinstance(meta, Mapping) and "config" in meta:
        return PointPillarsConfig.from_dict(dict(meta["config"]))
    return PointPillarsConfig(nms_overlap="openpcdet")


def save_training_checkpoint(
    path,
    model,
    cfg: PointPillarsConfig,
    optimizer=None,
    scheduler=None,
    epoch: int = 0,
    it: int = 0,
    extra: dict | None = None,
) -> Path:
    """Write a checkpoint atomically (OpenPCDet-compatible ``model_state`` key plus resume state)."""
    obj = {
        "model_state": {k: v.detach().cpu() for k, v in model.state_dict().items()},
        "optimizer_state": optimizer.state_dict() if optimizer is not None else None,
        "scheduler_state": scheduler.state_dict() if scheduler is not None else None,
        "epoch": int(epoch),
        "it": int(it),
        "reidmot": {"format": FORMAT, "config": cfg.to_dict(), **(extra or {})},
    }
    buf = io.BytesIO()
    torch.save(obj, buf)
    return atomic_write_bytes(path, buf.getvalue())
