"""Checks shared by the command modules: optional dependencies and the torch device (one line, exit 2)."""

from __future__ import annotations

import importlib.util
from contextlib import contextmanager

INSTALL_HINT = "pip install -e '.[reid]' (or: make test, which installs it; see the README)"


class UsageError(ValueError):
    """A problem with the command line itself (printed as one line, exit code 2)."""


def missing_module(*names: str) -> str | None:
    """The first of ``names`` that cannot be imported (found without importing it), else ``None``."""
    import sys

    for name in names:
        if name in sys.modules:
            if sys.modules[name] is None:  # import blocked
                return name
            continue
        try:
            if importlib.util.find_spec(name) is None:
                return name
        except (ImportError, ValueError):
            return name
    return None


def parse_classes(text: str) -> tuple[str, ...]:
    """``--classes``: comma-separated class names (at least one; no empty name from a stray comma)."""
    classes = tuple(c.strip() for c in (text or "").split(",") if c.strip())
    if not classes:
        raise ValueError(f"--classes {text!r}: expected comma-separated class names (e.g. Pedestrian,Car)")
    return classes


def int_list(text: str, option: str) -> list[int]:
    """A comma-separated list of integers (``--window 1,10,50``); a bad item is one line naming ``option``."""
    try:
        return [int(x) for x in str(text).split(",")]
    except ValueError:
        raise ValueError(f"{option} {text!r}: expected comma-separated integers (e.g. 1,10,50)") from None


def need_torch(what: str) -> None:
    """A one-line error saying how to install the extra when torch is not installed."""
    mod = missing_module("torch", "torchvision")
    if mod is not None:
        raise UsageError(f"{what} needs '{mod}', which is not installed: {INSTALL_HINT}")


def register_missing(subparsers, name: str, module: str, help_text: str) -> None:
    """``reidmot <name> …`` when its dependency is missing: every invocation says how to install it (exit 2)."""
    import argparse
    import sys

    p = subparsers.add_parser(name, help=f"{help_text} (needs {module}: not installed)", add_help=True)
    p.add_argument("rest", nargs=argparse.REMAINDER, help=argparse.SUPPRESS)

    def run(args) -> int:
        print(f"reidmot {name}: needs '{module}', which is not installed: {INSTALL_HINT}", file=sys.stderr)
        return 2

    p.set_defaults(func=run)


def check_device(device: str) -> None:
    """``--device cuda`` (or ``cuda:N``) without a usable GPU is an error, not a traceback mid-run."""
    from reidmot.devices import check_device as check

    if str(device).startswith("cuda"):
        need_torch(f"--device {device}")  # with the install hint
    try:
        check(device, "--device")
    except ValueError as err:
        raise UsageError(str(err)) from None


def check_weights(path, what: str = "weights") -> None:
    """A weights/checkpoint file must exist and be readable by ``torch.load``: a missing, corrupt or truncated
    file is one line (before any work starts) instead of a torch traceback later."""
    if path is None:
        return
    from pathlib import Path

    from reidmot.detection.shipped import resolve_checkpoint

    p = Path(resolve_checkpoint(path))  # "sim-pedestrian": the packaged detector
    if not p.is_file():
        raise FileNotFoundError(f"{what} not found: {p}")
    if p.suffix == ".onnx":
        return
    need_torch(f"{what} {p}")
    import pickle

    import torch

    try:
        torch.load(p, map_location="cpu", weights_only=True)
    except Exception as err:  # torch raises RuntimeError, EOFError, KeyError, UnpicklingError… for a bad file
        text = str(err)
        if isinstance(err, pickle.UnpicklingError) and "Unsupported global" in text:
            return  # a legal file with objects the weights-only unpickler refuses: the model loader decides
        first = (text.strip().splitlines() or [""])[0]
        raise UsageError(f"{p}: not a readable torch {what} file (corrupt or truncated?): "
                         f"{type(err).__name__}: {first}") from None


@contextmanager
def rerun_recording(path, app_id: str):
    """``--rerun FILE.rrd`` around a run: yields the :class:`~reidmot.viz.rerun_log.RerunLogger` (``None`` without
    ``path``); a run that raises drops the partial recording, a run that ends moves it into place and prints it."""
    if not path:
        yield None
        return
    from reidmot.viz import rerun_logger

    rec = rerun_logger(path, app_id=app_id)
    try:
        yield rec
    except BaseException:
        rec.abort()
        raise
    print(f"rerun recording: {rec.close()}")
