"""Where the real reference data lives (``../shared/data`` beside the project by default).

Override with the environment variable ``REIDMOT_SHARED_DATA``. Nothing under it is ever copied into
the project; tests and benchmarks skip cleanly when it is absent.
"""

from __future__ import annotations

import os
from pathlib import Path

ENV_VAR = "REIDMOT_SHARED_DATA"
_PROJECT_ROOT = Path(__file__).resolve().parents[3]


def shared_data_dir() -> Path | None:
    """The shared data folder, or ``None`` when it does not exist."""
    env = os.environ.get(ENV_VAR)
    candidates = [Path(env)] if env else [_PROJECT_ROOT.parent / "shared" / "data", Path.cwd().parent / "shared" / "data"]
    for c in candidates:
        if c.is_dir():
            return c
    return None
