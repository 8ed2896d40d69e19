"""Progress bars draw only on a terminal: a log file or a pipe gets no carriage returns or escape codes."""

from __future__ import annotations

import io

import numpy as np
from PIL import Image

from reidmot.data.market1501 import ReIDSample


class _Pipe(io.StringIO):
    def isatty(self) -> bool:
        return False


class _Tty(io.StringIO):
    def isatty(self) -> bool:
        return True


class _MeanColour:
    embedding_dim = 3

    def embed(self, crops):
        return np.stack([c.reshape(-1, 3).mean(axis=0) for c in crops]).astype(np.float32)


def _samples(tmp_path, n=6):
    out = []
    for i in range(n):
        p = tmp_path / f"{i:04d}.png"
        Image.fromarray(np.full((16, 8, 3), 20 * i, np.uint8)).save(p)
        out.append(ReIDSample(str(p), i, 1))
    return out


def test_embedding_progress_is_silent_when_stderr_is_not_a_terminal(tmp_path, monkeypatch):
    from reidmot.reid.evaluation import extract_embeddings

    samples = _samples(tmp_path)
    pipe = _Pipe()
    monkeypatch.setattr("sys.stderr", pipe)
    emb = extract_embeddings(_MeanColour(), samples, batch_size=2, progress=True)
    assert emb.shape == (6, 3)
    assert pipe.getvalue() == ""  # no "\r", no escape codes in a log file
    tty = _Tty()
    monkeypatch.setattr("sys.stderr", tty)
    extract_embeddings(_MeanColour(), samples, batch_size=2, progress=True)
    assert "\r" in tty.getvalue()  # the same call draws its bar on a terminal


def test_bag_conversion_progress_is_silent_when_stderr_is_not_a_terminal(kitti_root, tmp_path, monkeypatch):
    """``reidmot bag from-kitti`` piped into a log file drew its bar (found by running the README's commands)."""
    import pytest

    pytest.importorskip("rosbags")
    from reidmot.ros.bag import kitti_to_bag

    pipe = _Pipe()
    monkeypatch.setattr("sys.stderr", pipe)
    kitti_to_bag(kitti_root, "0016", tmp_path / "bag", images=False, lidar=False, num_frames=5, progress=True)
    assert pipe.getvalue() == ""
    tty = _Tty()
    monkeypatch.setattr("sys.stderr", tty)
    kitti_to_bag(kitti_root, "0016", tmp_path / "bag2", images=False, lidar=False, num_frames=5, progress=True)
    assert "\r" in tty.getvalue()


def test_every_progress_bar_of_the_library_is_off_when_not_a_terminal():
    """Each ``tqdm(`` call in the package passes ``disable=`` (None: off when stderr is not a terminal)."""
    import re
    from pathlib import Path

    import reidmot

    missing = []
    for path in Path(reidmot.__file__).parent.rglob("*.py"):
        text = path.read_text()
        for m in re.finditer(r"\btqdm\(", text):
            depth, i = 1, m.end()
            while depth and i < len(text):
                depth += {"(": 1, ")": -1}.get(text[i], 0)
                i += 1
            if "disable=" not in text[m.end():i]:
                missing.append(f"{path.name}:{text[:m.start()].count(chr(10)) + 1}")
    assert not missing, f"tqdm without disable=: {missing}"
