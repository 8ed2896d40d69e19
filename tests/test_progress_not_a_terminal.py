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
