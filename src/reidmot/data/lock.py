"""One writer per results folder: a lock file beside the folder names its owner (pid, host, command).

``with results_folder_lock(out, "reidmot run"):`` holds ``<parent>/.<name>.lock`` for the block. A second process
that asks for the same folder is refused at once with :class:`FolderInUseError` (an ``OSError``: the command line
prints it as one line, exit 2), naming the owner. The lock is an exclusive ``flock`` on that file, so the kernel
releases it when its process dies however it dies: a lock file left by a dead process is taken over with one
warning that names the dead owner.

The lock sits beside the folder, not in it: a run writes ``.<name>.partial`` and swaps it in by renaming, which
would carry a lock inside the folder away. Within one thread the lock is re-entrant (``reidmot run`` locks the
folder for the command and :func:`~reidmot.online.run.track_run` locks it again); another thread of the same
process is refused like another process.
"""

from __future__ import annotations

import contextlib
import fcntl
import json
import os
import socket
import sys
import threading
import time
from pathlib import Path

from reidmot.log import get_logger

_LOG = get_logger(__name__)
_HELD: dict[str, tuple[int, int, int]] = {}  # lock path -> (fd, owning thread id, depth)
_HELD_GUARD = threading.Lock()


class FolderInUseError(OSError):
    """Another process (or thread) is writing the folder."""


def lock_path(out) -> Path:
    """The lock file of results folder (or output file) ``out``: ``<parent>/.<name>.lock``."""
    out = Path(out).absolute()
    return out.parent / f".{out.name}.lock"


def _command_line() -> str:
    return " ".join([Path(sys.argv[0]).name, *sys.argv[1:]]) if sys.argv and sys.argv[0] else "python"


def _read_owner(fd: int) -> dict:
    try:
        os.lseek(fd, 0, os.SEEK_SET)
        data = b""
        while chunk := os.read(fd, 65536):
            data += chunk
        owner = json.loads(data.decode("utf-8")) if data.strip() else {}
        return owner if isinstance(owner, dict) else {}
    except (OSError, ValueError):
        return {}


def _describe(owner: dict) -> str:
    if not owner:
        return "an unknown process"
    return (f"pid {owner.get('pid', '?')} on {owner.get('host', '?')} ({owner.get('command', '?')}, "
            f"since {owner.get('started', '?')})")


def _acquire(path: Path, out: Path, command: str) -> int:
    """Open and lock ``path``; returns its descriptor. Retries when the file was replaced meanwhile (its
    previous owner removed it between our open and our lock)."""
    path.parent.mkdir(parents=True, exist_ok=True)
    for _ in range(100):
        fd = os.open(path, os.O_RDWR | os.O_CREAT, 0o644)
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            owner = _read_owner(fd)
            os.close(fd)
            raise FolderInUseError(f"{out} is in use by {_describe(owner)}: wait for it to finish or choose another "
                                   f"--out (lock file {path})") from None
        except BaseException:
            os.close(fd)
            raise
        try:
            same = os.stat(path).st_ino == os.fstat(fd).st_ino
        except FileNotFoundError:
            same = False
        if not same:  # the owner released and removed it after our open: lock the new file instead
            os.close(fd)
            continue
        stale = _read_owner(fd)
        if stale:
            _LOG.warning(f"{out}: taking over the lock of {_describe(stale)}, which ended without releasing it "
                         f"({path})")
        owner = {"pid": os.getpid(), "host": socket.gethostname(), "command": command or _command_line(),
                 "started": time.strftime("%Y-%m-%dT%H:%M:%S%z")}
        os.ftruncate(fd, 0)
        os.lseek(fd, 0, os.SEEK_SET)
        os.write(fd, (json.dumps(owner) + "\n").encode("utf-8"))
        os.fsync(fd)
        return fd
    raise FolderInUseError(f"{out}: could not take the lock file {path} (it keeps being replaced)")


def _release(path: Path, fd: int) -> None:
    try:
        os.unlink(path)  # before unlocking: a waiting process then finds the file gone and creates a new one
    except FileNotFoundError:
        pass
    finally:
        fcntl.flock(fd, fcntl.LOCK_UN)
        os.close(fd)


@contextlib.contextmanager
def results_folder_lock(out, command: str | None = None):
    """Hold the lock of results folder ``out`` for the ``with`` block (see the module's docstring).

    Raises :class:`FolderInUseError` at once when another process or thread holds it.
    """
    out = Path(out)
    path = lock_path(out)
    key = str(path)
    me = threading.get_ident()
    with _HELD_GUARD:
        held = _HELD.get(key)
        if held is not None:
            fd, thread, depth = held
            if thread != me:
                raise FolderInUseError(f"{out} is in use by another thread of this process (pid {os.getpid()}): "
                                       "one writer per results folder")
            _HELD[key] = (fd, thread, depth + 1)
        else:
            _HELD[key] = (_acquire(path, out, command or _command_line()), me, 1)
    try:
        yield path
    finally:
        with _HELD_GUARD:
            fd, thread, depth = _HELD[key]
            if depth > 1:
                _HELD[key] = (fd, thread, depth - 1)
            else:
                del _HELD[key]
                _release(path, fd)


#: the command-line options that name a folder (or file) a command writes: ``--out``; ``--results`` of ``reidmot
#: eval`` (metrics go into it); ``--output`` and ``--onnx`` of the ``reid`` commands (a JSON, an exported model)
OUTPUT_OPTIONS = ("out", "results", "output", "onnx")


@contextlib.contextmanager
def command_output_lock(args, command: str | None = None):
    """Lock every output a parsed command line names (:data:`OUTPUT_OPTIONS`) for the whole command: the command
    line's one place for :func:`results_folder_lock`, so every command that writes a folder or file (run, track,
    eval, demo, tune, study, detect, reid, bag, sim) has one writer at a time, refused before any model is loaded."""
    paths = []
    for name in OUTPUT_OPTIONS:
        value = getattr(args, name, None)
        if isinstance(value, (str, os.PathLike)) and str(value):
            paths.append(Path(value))
    with contextlib.ExitStack() as stack:
        for p in paths:
            stack.enter_context(results_folder_lock(p, command))
        yield paths
