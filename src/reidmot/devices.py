"""The torch device check shared by the command modules (``--device``) and the ROS node (``-p device:=``):
a ``cuda`` device without a usable GPU is one line before any work starts, not a torch traceback mid-run."""

from __future__ import annotations

import importlib.util


def check_device(device, name: str = "--device") -> None:
    """``ValueError`` (one line naming ``name``) for a malformed device or a CUDA device this machine lacks."""
    d = str(device)
    if not d.startswith("cuda"):
        if d not in ("cpu", "mps") and not d.startswith("cpu"):
            raise ValueError(f"{name} {d!r}: expected cpu, cuda or cuda:N")
        return
    if importlib.util.find_spec("torch") is None:
        raise ValueError(f"{name} {d} needs 'torch', which is not installed")
    import torch

    if not torch.cuda.is_available():
        raise ValueError(f"{name} {d}: no CUDA GPU is available (torch {torch.__version__}); use cpu")
    idx = d.split(":", 1)[1] if ":" in d else "0"
    if not idx.isdigit() or int(idx) >= torch.cuda.device_count():
        raise ValueError(f"{name} {d}: this machine has {torch.cuda.device_count()} CUDA device(s)")
