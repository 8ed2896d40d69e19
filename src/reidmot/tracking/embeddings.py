"""Embeddings on demand: one frame's appearance requests, resolved in one batch within a budget (NumPy only).

The tracker does not need an embedding for every detection: ``two_step`` compares only the detections its
geometric round left over, and the memory of a track that geometry matches without doubt gains little from one
more embedding. So the tracker *asks* for the embeddings it needs. :class:`FrameEmbeddings` collects one frame's
requests (detection indices, each with a priority), then :meth:`FrameEmbeddings.resolve` calls the source once, for
the requested detections not embedded yet, highest priority first within the budget (``max_crops``), and caches the
rows for the rest of the frame.

The source is either a callable ``embed(indices) -> (k, d)`` float32 (L2-normalised rows, NaN = no embedding,
e.g. a crop too small: the streaming pipeline cuts and embeds exactly those crops, in one batch), or the frame's
precomputed ``(n, d)`` array (the KITTI runner and the study, with cached embeddings: the rows not requested
stay hidden, so the tracker behaves as if only those had been embedded).

Priorities (smaller first; within one, by rank, highest first: the detection score, or for periodic refreshes
the frames since the track's last embedding; then by index). A consumer outside the tracker
(for example a gallery of lost tracks) requests with its own priority the same way.
"""

from __future__ import annotations

import numpy as np

#: the detections the appearance round of the association compares (needed now to decide identities)
PRIORITY_ASSOCIATION = 0
#: a detection that may start a track (the new track's first template)
PRIORITY_BIRTH = 1
#: a matched track without any template yet
PRIORITY_NO_TEMPLATE = 2
#: a matched track back from coasting (unmatched in the previous frame)
PRIORITY_RETURNING = 3
#: a matched track with another detection or track near it (identities may mix)
PRIORITY_NEAR = 4
#: another consumer's requests (e.g. a lost-track gallery), after the tracker's own needs
PRIORITY_CONSUMER = 5
#: the periodic refresh of a confidently matched track's memory
PRIORITY_PERIODIC = 6

PRIORITY_NAMES = {PRIORITY_ASSOCIATION: "association", PRIORITY_BIRTH: "birth", PRIORITY_NO_TEMPLATE: "no_template",
                  PRIORITY_RETURNING: "returning", PRIORITY_NEAR: "near", PRIORITY_CONSUMER: "consumer",
                  PRIORITY_PERIODIC: "periodic"}


class FrameEmbeddings:
    """The embeddings of one frame's detections, computed on demand and cached for the frame.

    Args:
        n: number of detections in the frame.
        source: ``embed(indices) -> (k, d)`` or an ``(n, d)`` array of precomputed rows.
        scores: ``(n,)`` detection scores (ties within a priority: higher score first).
        max_crops: the most detections embedded in this frame (``None``: no budget).

    ``request(indices, priority)`` before ``resolve()``; ``rows`` is the ``(n, d)`` float32 matrix with NaN for the
    detections not embedded (``None`` until something was embedded); ``embedded`` is the mask of the detections
    whose row is finite. ``resolve`` may be called again after more requests (a second batch: counted in
    ``batches``), and does nothing when nothing new was asked for.
    """

    def __init__(self, n: int, source, scores: np.ndarray | None = None, max_crops: int | None = None):
        self.n = int(n)
        self.source = source
        self.scores = np.zeros(self.n) if scores is None else np.asarray(scores, dtype=np.float64)
        self.max_crops = None if max_crops is None else max(int(max_crops), 0)
        self._priority = np.full(self.n, np.iinfo(np.int64).max, dtype=np.int64)  # best priority asked per det
        self._rank = self.scores.copy()  # order within a priority, higher first (the score unless told otherwise)
        self.requested = np.zeros(self.n, dtype=bool)
        self.computed = np.zeros(self.n, dtype=bool)  # handed to the source (embedded or found without a crop)
        self.rows: np.ndarray | None = None
        self.batches = 0
        self.resolved = False  # resolve() was called (even if nothing was asked for)
        self.over_budget = 0  # requests left out by the budget
        self.by_priority: dict[int, int] = {}  # detections computed per (best) priority

    @property
    def embedded(self) -> np.ndarray:
        if self.rows is None:
            return np.zeros(self.n, dtype=bool)
        return self.computed & np.all(np.isfinite(self.rows), axis=1)

    @property
    def crops(self) -> int:
        """Detections handed to the source this frame (the crops cut and embedded)."""
        return int(self.computed.sum())

    def request(self, indices, priority: int, rank=None) -> None:
        """Ask for ``indices`` at ``priority``; ``rank`` (one number per index, higher first) orders them within
        the priority when the budget cannot serve all (default: the detection score)."""
        idx = np.asarray(indices, dtype=np.int64).ravel()
        if len(idx):
            self.requested[idx] = True
            better = priority < self._priority[idx]
            if rank is not None and better.any():
                self._rank[idx[better]] = np.asarray(rank, dtype=np.float64).ravel()[better]
            np.minimum.at(self._priority, idx, int(priority))

    def request_all(self, priority: int = PRIORITY_ASSOCIATION) -> None:
        self.request(np.arange(self.n), priority)

    def resolve(self) -> np.ndarray | None:
        """Embed the requested detections not computed yet (one call of the source), within the budget."""
        self.resolved = True
        todo = np.flatnonzero(self.requested & ~self.computed)
        if len(todo) == 0:
            return self.rows
        if self.max_crops is not None:
            room = max(self.max_crops - self.crops, 0)
            if len(todo) > room:
                order = np.lexsort((todo, -self._rank[todo], self._priority[todo]))
                self.over_budget += len(todo) - room
                todo = np.sort(todo[order[:room]])
                if len(todo) == 0:
                    return self.rows
        got = self._compute(todo)
        if self.rows is None:
            self.rows = np.full((self.n, got.shape[1]), np.nan, dtype=np.float32)
        self.rows[todo] = got
        self.computed[todo] = True
        self.batches += 1
        for p in self._priority[todo].tolist():
            self.by_priority[p] = self.by_priority.get(p, 0) + 1
        return self.rows

    def _compute(self, idx: np.ndarray) -> np.ndarray:
        if callable(self.source):
            got = np.asarray(self.source(idx), dtype=np.float32)
            if got.ndim != 2 or got.shape[0] != len(idx):
                raise ValueError(f"embed({len(idx)} indices) returned shape {got.shape}: expected ({len(idx)}, d)")
            return got
        return np.asarray(self.source, dtype=np.float32)[idx]

    def get(self, indices) -> np.ndarray:
        """Rows of ``indices`` (requested and resolved now if needed; NaN where no embedding could be had)."""
        idx = np.asarray(indices, dtype=np.int64)
        self.request(idx, PRIORITY_CONSUMER)
        rows = self.resolve()
        if rows is None:
            return np.full((len(idx), 0), np.nan, dtype=np.float32)
        out = rows[idx].copy()
        out[~self.computed[idx]] = np.nan
        return out
