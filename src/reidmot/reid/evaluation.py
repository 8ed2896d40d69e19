"""ReID evaluation: embed query and gallery images with any :class:`~reidmot.reid.embedder.Embedder` and
score them with the Market-1501 protocol (:mod:`reidmot.eval.reid_metrics`: cosine similarity, same id *and*
camera removed, junk ``-1`` ignored, distractors ``0`` kept as negatives).

The paper's domain study maps to data sources: Market→Market (train and test on Market-1501), Market→KITTI
(a Market model on KITTI-ReID query/gallery), KITTI→KITTI (a model fine-tuned on KITTI-ReID training
sequences, tested on the validation sequences).
"""

from __future__ import annotations

import numpy as np
from tqdm import tqdm

from reidmot.data.kitti_reid import read_image_rgb
from reidmot.data.market1501 import ReIDSample
from reidmot.eval.reid_metrics import ReIDMetrics, evaluate_embeddings


def extract_embeddings(
    embedder, samples: list[ReIDSample], batch_size: int = 64, progress: bool = True, desc: str = "embedding"
) -> np.ndarray:
    """``(n, d)`` float32 embeddings of the images of ``samples`` (read as RGB), in order."""
    out = []
    for i in tqdm(range(0, len(samples), batch_size), desc=desc, disable=None if progress else True, leave=False):
        crops = [read_image_rgb(s.path) for s in samples[i : i + batch_size]]
        out.append(embedder.embed(crops))
    if not out:
        return np.zeros((0, embedder.embedding_dim), dtype=np.float32)
    return np.concatenate(out, axis=0)


def evaluate_embedder(
    embedder, query: list[ReIDSample], gallery: list[ReIDSample], batch_size: int = 64, progress: bool = True, max_rank: int = 50
) -> ReIDMetrics:
    """mAP / CMC of ``embedder`` on a query/gallery split."""
    if not query or not gallery:
        raise ValueError(f"evaluation needs a query and a gallery (got {len(query)} query, {len(gallery)} gallery images)")
    qf = extract_embeddings(embedder, query, batch_size, progress, "query")
    gf = extract_embeddings(embedder, gallery, batch_size, progress, "gallery")
    return evaluate_embeddings(
        qf,
        gf,
        [s.pid for s in query],
        [s.pid for s in gallery],
        [s.camid for s in query],
        [s.camid for s in gallery],
        max_rank=max_rank,
    )


def evaluate_arrays(embedder, crops, pids, camids, query_mask) -> ReIDMetrics:
    """Evaluate on in-memory crops: ``query_mask`` selects queries, the others form the gallery."""
    qm = np.asarray(query_mask, dtype=bool)
    emb = embedder.embed(list(crops))
    pids, camids = np.asarray(pids), np.asarray(camids)
    return evaluate_embeddings(emb[qm], emb[~qm], pids[qm], pids[~qm], camids[qm], camids[~qm])
