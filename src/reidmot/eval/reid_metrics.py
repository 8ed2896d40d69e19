"""Re-identification metrics (NumPy): mAP and CMC with the Market-1501 protocol.

Protocol (Zheng et al., ICCV 2015, and the official evaluation code):

* similarity is the cosine similarity of L2-normalised embeddings (higher = more similar);
* for each query, gallery entries that have the query's identity **and** the query's camera are removed
  (they are the same-camera "junk" views);
* gallery entries with identity ``-1`` ("junk" detections: bad boxes, body fragments) are removed for every
  query; identity ``0`` ("distractors": false detections) stays in the gallery as a negative;
* a query with no remaining positive is skipped (it counts in neither mAP nor CMC);
* AP is the area under the precision/recall curve computed as the mean of the precisions at each true match
  (the "non-interpolated" AP used by Torchreid and most papers; ``ap_mode="trapezoid"`` gives the official
  Market-1501 MATLAB variant).

All functions take plain arrays and return Python floats / NumPy arrays; nothing here depends on torch.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

JUNK_ID = -1
DISTRACTOR_ID = 0


def l2_normalize(x: np.ndarray, eps: float = 1e-12) -> np.ndarray:
    """Rows of ``x (n, d)`` divided by their Euclidean norm (rows of zeros stay zero)."""
    x = np.asarray(x, dtype=np.float64)
    n = np.linalg.norm(x, axis=1, keepdims=True)
    return x / np.maximum(n, eps)


def cosine_similarity(query: np.ndarray, gallery: np.ndarray) -> np.ndarray:
    """Cosine similarity ``(nq, ng)`` of two embedding sets (normalised here, so raw features are fine)."""
    q = l2_normalize(query)
    g = l2_normalize(gallery)
    if q.shape[1] != g.shape[1]:
        raise ValueError(f"query and gallery embeddings differ in size: {q.shape[1]} vs {g.shape[1]}")
    return q @ g.T


@dataclass
class ReIDMetrics:
    """mAP and CMC of one evaluation. ``cmc[k-1]`` is the rank-k accuracy (fraction in [0, 1])."""

    mAP: float
    cmc: np.ndarray
    num_valid_queries: int
    num_queries: int
    num_gallery: int
    ap: np.ndarray = field(repr=False, default_factory=lambda: np.zeros(0))

    def rank(self, k: int) -> float:
        """Rank-``k`` accuracy; beyond the gallery length the last CMC value."""
        if len(self.cmc) == 0:
            return float("nan")
        return float(self.cmc[min(k, len(self.cmc)) - 1])

    def as_dict(self) -> dict:
        return {
            "mAP": float(self.mAP),
            "rank1": self.rank(1),
            "rank5": self.rank(5),
            "rank10": self.rank(10),
            "num_valid_queries": int(self.num_valid_queries),
            "num_queries": int(self.num_queries),
            "num_gallery": int(self.num_gallery),
        }


def _check_1d(name: str, a, n: int) -> np.ndarray:
    a = np.asarray(a)
    if a.ndim != 1 or a.shape[0] != n:
        raise ValueError(f"{name} must have shape ({n},), got {a.shape}")
    return a.astype(np.int64)


def evaluate_rank(
    similarity: np.ndarray,
    query_pids,
    gallery_pids,
    query_camids,
    gallery_camids,
    max_rank: int = 50,
    ap_mode: str = "mean_precision",
) -> ReIDMetrics:
    """mAP and CMC from a query×gallery similarity matrix (Market-1501 protocol, see the module doc).

    Args:
        similarity: ``(nq, ng)``, higher means more similar (e.g. :func:`cosine_similarity`).
        query_pids, gallery_pids: identity labels; gallery ``-1`` is junk, ``0`` a distractor.
        query_camids, gallery_camids: camera ids (KITTI-ReID uses pseudo-cameras).
        max_rank: length of the returned CMC curve (shorter if the gallery is shorter).
        ap_mode: ``"mean_precision"`` (default) or ``"trapezoid"`` (official MATLAB code).
    """
    sim = np.asarray(similarity, dtype=np.float64)
    if sim.ndim != 2:
        raise ValueError(f"similarity must be 2-D (nq, ng), got shape {sim.shape}")
    nq, ng = sim.shape
    qp = _check_1d("query_pids", query_pids, nq)
    gp = _check_1d("gallery_pids", gallery_pids, ng)
    qc = _check_1d("query_camids", query_camids, nq)
    gc = _check_1d("gallery_camids", gallery_camids, ng)
    if ap_mode not in ("mean_precision", "trapezoid"):
        raise ValueError(f"ap_mode must be 'mean_precision' or 'trapezoid', got {ap_mode!r}")
    max_rank = max(1, min(max_rank, ng))
    # stable sort (descending similarity): ties keep gallery order, so results are deterministic
    order = np.argsort(-sim, axis=1, kind="stable")
    matches = gp[order] == qp[:, None]  # (nq, ng)
    remove = ((gp[order] == qp[:, None]) & (gc[order] == qc[:, None])) | (gp[order] == JUNK_ID)
    keep = ~remove
    aps, cmcs = [], []
    for i in range(nq):
        m = matches[i][keep[i]]
        if not m.any():
            continue
        hit = np.cumsum(m)
        cmc = (hit >= 1).astype(np.float64)
        cmcs.append(cmc[:max_rank] if len(cmc) >= max_rank else np.pad(cmc, (0, max_rank - len(cmc)), mode="edge"))
        num_rel = m.sum()
        ranks = np.nonzero(m)[0] + 1.0  # 1-based positions of the true matches
        precision_at_hits = np.arange(1, num_rel + 1) / ranks
        if ap_mode == "mean_precision":
            aps.append(precision_at_hits.mean())
        else:
            # official: ap += (1/num_rel) * (old_precision + precision) / 2 at every hit
            old_prec = np.where(ranks > 1, np.arange(0, num_rel) / np.maximum(ranks - 1, 1), 1.0)
            aps.append(float(np.sum((old_prec + precision_at_hits) / 2.0) / num_rel))
    if not aps:
        return ReIDMetrics(float("nan"), np.zeros(0), 0, nq, ng, np.zeros(0))
    ap = np.asarray(aps)
    return ReIDMetrics(float(ap.mean()), np.mean(cmcs, axis=0), len(aps), nq, ng, ap)


def evaluate_embeddings(
    query_emb, gallery_emb, query_pids, gallery_pids, query_camids, gallery_camids, max_rank: int = 50
) -> ReIDMetrics:
    """:func:`evaluate_rank` on cosine similarities of (normalised here) embeddings."""
    return evaluate_rank(
        cosine_similarity(query_emb, gallery_emb),
        query_pids,
        gallery_pids,
        query_camids,
        gallery_camids,
        max_rank,
    )


def brute_force_map(similarity, query_pids, gallery_pids, query_camids, gallery_camids) -> float:
    """Reference mAP by the textbook definition, one query and one rank at a time (slow; for tests).

    AP = (1/R) Σ_k P(k)·rel(k) over the filtered ranked list, where R is the number of positives.
    """
    sim = np.asarray(similarity, dtype=np.float64)
    aps = []
    for i in range(sim.shape[0]):
        cand = [
            j
            for j in range(sim.shape[1])
            if gallery_pids[j] != JUNK_ID and not (gallery_pids[j] == query_pids[i] and gallery_camids[j] == query_camids[i])
        ]
        # sort by similarity (desc), ties by gallery index
        cand.sort(key=lambda j: (-sim[i, j], j))
        rel = [gallery_pids[j] == query_pids[i] for j in cand]
        R = sum(rel)
        if R == 0:
            continue
        s, hits = 0.0, 0
        for k, r in enumerate(rel, 1):
            if r:
                hits += 1
                s += hits / k
        aps.append(s / R)
    return float(np.mean(aps)) if aps else float("nan")
