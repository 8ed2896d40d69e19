"""Appearance memory per track (NumPy only): fixed window gallery, cumulative mean, EMA.

Every memory keeps the templates of all tracks in arrays and answers ``similarity(emb) -> (T, n)``
(cosine similarity between each track's memory and each detection's L2-normalised embedding) in one
matrix product. Tracks with no stored embedding, and detections without an embedding (NaN rows),
give NaN similarities: the association treats NaN as "no appearance information".

* ``window`` (paper: fixed-window gallery): the ``N`` most recent embeddings (FIFO); the similarity
  is the maximum over the gallery.
* ``cma``: the cumulative mean ``μ_t = (n-1)/n μ_{t-1} + f/n`` of all matched embeddings.
* ``ema``: ``e_t = α f + (1 - α) e_{t-1}`` — the paper's convention, ``α`` weighs the NEW detection
  (paper α = 0.9). ``ema_convention="old"`` puts α on the old template instead
  (``e_t = α e_{t-1} + (1 - α) f``, as in DeepSORT-style trackers, typically α = 0.9).

Templates (cma/ema) are re-normalised to unit length before the similarity is taken.
"""

from __future__ import annotations

import numpy as np


def _normalize(v: np.ndarray) -> np.ndarray:
    n = np.linalg.norm(v, axis=-1, keepdims=True)
    with np.errstate(invalid="ignore", divide="ignore"):
        return np.where(n > 0, v / n, np.nan)


class AppearanceMemory:
    """Templates of ``T`` tracks. Subclasses define the storage and the update rule."""

    kind = "base"

    def __init__(self, dim: int | None = None):
        self.dim = dim
        self._n = 0

    def __len__(self) -> int:
        return self._n

    # -- life cycle, mirrored on the tracker's track arrays --------------------------------------
    def add(self, embeddings: np.ndarray | None, count: int) -> None:
        """Append ``count`` new tracks initialised with ``embeddings (count, d)`` (NaN rows: none)."""
        raise NotImplementedError

    def keep(self, mask: np.ndarray) -> None:
        """Keep only the tracks where ``mask`` is true (track deletion)."""
        raise NotImplementedError

    def update(self, track_idx: np.ndarray, embeddings: np.ndarray) -> None:
        """Fold matched detections' embeddings ``(k, d)`` into tracks ``track_idx (k,)``."""
        raise NotImplementedError

    def similarity(self, embeddings: np.ndarray, tracks: np.ndarray | None = None) -> np.ndarray:
        """Cosine similarity ``(T, n)`` between every track (or the ``tracks`` given) and every detection."""
        raise NotImplementedError

    def _ensure_dim(self, embeddings: np.ndarray | None) -> None:
        if embeddings is not None and embeddings.size and self.dim is None:
            self.dim = embeddings.shape[1]
            self._init_storage()

    def _init_storage(self) -> None:
        raise NotImplementedError


class _TemplateMemory(AppearanceMemory):
    """One template per track (``cma`` and ``ema``)."""

    def __init__(self, dim: int | None = None):
        super().__init__(dim)
        self.templates = np.zeros((0, dim or 0), dtype=np.float32)
        self.counts = np.zeros(0, dtype=np.int64)

    def _init_storage(self):
        self.templates = np.full((self._n, self.dim), np.nan, dtype=np.float32)

    def add(self, embeddings, count):
        self._ensure_dim(embeddings)
        if self.dim is None:
            self._n += count
            self.counts = np.concatenate([self.counts, np.zeros(count, dtype=np.int64)])
            self.templates = np.zeros((self._n, 0), dtype=np.float32)
            return
        new = np.full((count, self.dim), np.nan, dtype=np.float32)
        if embeddings is not None:
            new[:] = embeddings
        has = np.all(np.isfinite(new), axis=1)
        self.templates = np.concatenate([self.templates, new])
        self.counts = np.concatenate([self.counts, has.astype(np.int64)])
        self._n += count

    def keep(self, mask):
        self.templates = self.templates[mask]
        self.counts = self.counts[mask]
        self._n = int(np.count_nonzero(mask))

    def update(self, track_idx, embeddings):
        self._ensure_dim(embeddings)
        if self.dim is None or len(track_idx) == 0:
            return
        e = embeddings.astype(np.float32)
        ok = np.all(np.isfinite(e), axis=1)
        idx, e = track_idx[ok], e[ok]
        first = self.counts[idx] == 0
        self.counts[idx] += 1
        old = self.templates[idx]
        new = np.where(first[:, None], e, self._combine(old, e, self.counts[idx]))
        self.templates[idx] = new

    def _combine(self, old, new, counts):
        raise NotImplementedError

    def similarity(self, embeddings, tracks: np.ndarray | None = None):
        n_rows = self._n if tracks is None else len(tracks)
        if self.dim is None or embeddings is None or n_rows == 0:
            return np.full((n_rows, 0 if embeddings is None else len(embeddings)), np.nan)
        t = _normalize(self.templates if tracks is None else self.templates[tracks])
        return t.astype(np.float32) @ embeddings.astype(np.float32).T


class CumulativeMeanMemory(_TemplateMemory):
    """``cma``: the mean of all matched embeddings, ``μ_t = (n-1)/n μ_{t-1} + f/n``."""

    kind = "cma"

    def _combine(self, old, new, counts):
        n = counts[:, None].astype(np.float32)
        return (n - 1) / n * old + new / n


class EMAMemory(_TemplateMemory):
    """``ema``: ``e_t = α f + (1-α) e_{t-1}`` (``convention="new"``, the paper's) or
    ``e_t = α e_{t-1} + (1-α) f`` (``convention="old"``)."""

    kind = "ema"

    def __init__(self, alpha: float = 0.9, convention: str = "new", dim: int | None = None):
        if not 0.0 <= alpha <= 1.0:
            raise ValueError(f"ema alpha must be in [0, 1], got {alpha}")
        if convention not in ("new", "old"):
            raise ValueError(f"ema convention must be 'new' (alpha on the detection) or 'old', got {convention!r}")
        super().__init__(dim)
        self.alpha = alpha
        self.convention = convention

    def _combine(self, old, new, counts):
        a = self.alpha if self.convention == "new" else 1.0 - self.alpha
        return a * new + (1.0 - a) * old


class WindowMemory(AppearanceMemory):
    """``window``: the ``size`` most recent embeddings per track (FIFO); similarity = max over the gallery."""

    kind = "window"

    def __init__(self, size: int = 1, dim: int | None = None):
        if size < 1:
            raise ValueError(f"window size must be >= 1, got {size}")
        super().__init__(dim)
        self.size = size
        self.gallery = np.zeros((0, size, dim or 0), dtype=np.float32)
        self.filled = np.zeros((0, size), dtype=bool)
        self.head = np.zeros(0, dtype=np.int64)  # next slot to write (ring buffer)

    def _init_storage(self):
        self.gallery = np.zeros((self._n, self.size, self.dim), dtype=np.float32)
        self.filled = np.zeros((self._n, self.size), dtype=bool)

    def add(self, embeddings, count):
        self._ensure_dim(embeddings)
        d = self.dim or 0
        g = np.zeros((count, self.size, d), dtype=np.float32)
        f = np.zeros((count, self.size), dtype=bool)
        if embeddings is not None and d:
            ok = np.all(np.isfinite(embeddings), axis=1)
            g[ok, 0] = embeddings[ok]
            f[ok, 0] = True
        self.gallery = np.concatenate([self.gallery, g]) if self._n else g
        self.filled = np.concatenate([self.filled, f]) if self._n else f
        self.head = np.concatenate([self.head, f[:, 0].astype(np.int64) % self.size])
        self._n += count

    def keep(self, mask):
        self.gallery = self.gallery[mask]
        self.filled = self.filled[mask]
        self.head = self.head[mask]
        self._n = int(np.count_nonzero(mask))

    def update(self, track_idx, embeddings):
        self._ensure_dim(embeddings)
        if self.dim is None or len(track_idx) == 0:
            return
        ok = np.all(np.isfinite(embeddings), axis=1)
        idx, e = track_idx[ok], embeddings[ok].astype(np.float32)
        slot = self.head[idx]
        self.gallery[idx, slot] = e
        self.filled[idx, slot] = True
        self.head[idx] = (slot + 1) % self.size

    def similarity(self, embeddings, tracks: np.ndarray | None = None):
        """Max cosine similarity over each track's gallery; only filled slots are multiplied.

        ``tracks`` optionally restricts the rows to those track indices (e.g. the leftovers of the
        first round of the 2-step cascade), so a large ``N`` costs only where it is needed.
        """
        n_rows = self._n if tracks is None else len(tracks)
        if self.dim is None or embeddings is None or n_rows == 0 or len(embeddings) == 0:
            return np.full((n_rows, 0 if embeddings is None else len(embeddings)), np.nan)
        gallery = self.gallery if tracks is None else self.gallery[tracks]
        filled = self.filled if tracks is None else self.filled[tracks]
        counts = filled.sum(axis=1)
        out = np.full((n_rows, len(embeddings)), np.nan, dtype=np.float32)
        has = counts > 0
        if not has.any():
            return out
        sims = gallery[filled] @ embeddings.astype(np.float32).T  # (K, n): filled slots only, grouped by track
        starts = np.concatenate([[0], np.cumsum(counts)[:-1]])[has]
        out[has] = np.maximum.reduceat(sims, starts, axis=0)
        return out


def build_memory(kind: str, window_size: int = 1, ema_alpha: float = 0.9, ema_convention: str = "new") -> AppearanceMemory:
    """Build an appearance memory by name: ``window``, ``cma`` or ``ema``."""
    if kind == "window":
        return WindowMemory(window_size)
    if kind == "cma":
        return CumulativeMeanMemory()
    if kind == "ema":
        return EMAMemory(ema_alpha, ema_convention)
    raise ValueError(f"unknown appearance memory {kind!r}: use window, cma or ema")
