"""The project's logger: one line per condition, written so that it never breaks a progress bar.

Library code logs through ``logging.getLogger(__name__)`` (a child of ``"reidmot"``); the command line calls
:func:`setup_cli_logging` once, which prints ``warning: <message>`` lines through ``tqdm.write`` (a running bar is
redrawn below the message) and no escape codes. :class:`WarnOnce` keeps one warning per condition within one run.
"""

from __future__ import annotations

import logging
import sys

LOGGER_NAME = "reidmot"


def get_logger(name: str = LOGGER_NAME) -> logging.Logger:
    return logging.getLogger(name if name.startswith(LOGGER_NAME) else f"{LOGGER_NAME}.{name}")


class _TqdmHandler(logging.Handler):
    """Writes each record as one line through ``tqdm.write`` (to stderr), so that progress bars survive."""

    def emit(self, record: logging.LogRecord) -> None:
        try:
            msg = self.format(record)
            try:
                from tqdm import tqdm

                tqdm.write(msg, file=sys.stderr)
            except ImportError:  # pragma: no cover - tqdm is a core dependency
                print(msg, file=sys.stderr)
        except Exception:  # pragma: no cover - logging must never raise
            self.handleError(record)


class _LevelPrefix(logging.Formatter):
    def format(self, record: logging.LogRecord) -> str:
        text = " ".join(str(record.getMessage()).split("\n"))  # one line per condition
        if record.levelno >= logging.ERROR:
            return f"error: {text}"
        if record.levelno >= logging.WARNING:
            return f"warning: {text}"
        return text


def setup_cli_logging(level: int = logging.INFO) -> logging.Logger:
    """Route the project's log records (and ``warnings.warn`` from libraries) to one-line stderr messages."""
    logger = logging.getLogger(LOGGER_NAME)
    if not any(isinstance(h, _TqdmHandler) for h in logger.handlers):
        h = _TqdmHandler()
        h.setFormatter(_LevelPrefix())
        logger.addHandler(h)
    logger.setLevel(level)  # records still propagate: the root logger has no handler in the CLI (no duplicates)
    logging.captureWarnings(True)
    wlog = logging.getLogger("py.warnings")
    if not any(isinstance(h, _TqdmHandler) for h in wlog.handlers):
        h = _TqdmHandler()
        h.setFormatter(_WarningsFormatter())
        wlog.addHandler(h)
    return logger


class _WarningsFormatter(logging.Formatter):
    """``warnings.warn`` from a third-party library: keep only the message, not the source line."""

    def format(self, record: logging.LogRecord) -> str:
        text = str(record.getMessage())
        # "path:line: Category: message\n  source line\n" -> "warning: message"
        first = text.strip().splitlines()[0] if text.strip() else text
        parts = first.split(": ", 2)
        return f"warning: {parts[2] if len(parts) == 3 else first}"


class WarnOnce:
    """One warning per condition (``key``) for the lifetime of this object (e.g. one run)."""

    def __init__(self, logger: logging.Logger | None = None):
        self.logger = logger or get_logger()
        self.seen: set = set()

    def __call__(self, key, message: str) -> bool:
        if key in self.seen:
            return False
        self.seen.add(key)
        self.logger.warning(message)
        return True
