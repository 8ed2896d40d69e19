"""mAP / CMC with the Market-1501 protocol (NumPy), cross-checked against a brute-force reference."""

from __future__ import annotations

import numpy as np
import pytest

from reidmot.eval.reid_metrics import (
    brute_force_map,
    cosine_similarity,
    evaluate_embeddings,
    evaluate_rank,
    l2_normalize,
)


@pytest.mark.parametrize("seed", range(6))
def test_map_matches_brute_force_on_random_data(seed):
    rng = np.random.default_rng(seed)
    nq, ng, ids = 15, 60, 8
    qp = rng.integers(1, ids, nq)
    gp = rng.integers(-1, ids, ng)  # includes junk (-1) and distractors (0)
    qc, gc = rng.integers(1, 4, nq), rng.integers(1, 4, ng)
    sim = rng.standard_normal((nq, ng))
    sim[:, ::7] = 0.25  # ties, broken by gallery order in both implementations
    m = evaluate_rank(sim, qp, gp, qc, gc)
    ref = brute_force_map(sim, qp, gp, qc, gc)
    assert m.mAP == pytest.approx(ref, abs=1e-12)
    assert 0 < m.num_valid_queries <= nq


def test_protocol_removes_same_id_same_camera_and_junk():
    # query id 1 cam 1; gallery: same id same cam (removed), junk (removed), distractor, same id other cam
    sim = np.array([[0.9, 0.8, 0.7, 0.6]])
    gp = np.array([1, -1, 0, 1])
    gc = np.array([1, 2, 2, 2])
    m = evaluate_rank(sim, [1], gp, [1], gc)
    # ranked kept list: distractor (0.7), true match (0.6) -> AP = 1/2, rank-1 miss, rank-2 hit
    assert m.mAP == pytest.approx(0.5)
    assert m.cmc[0] == 0.0 and m.cmc[1] == 1.0
    assert m.rank(10) == 1.0


def test_query_without_valid_positive_is_skipped():
    sim = np.array([[0.9, 0.1], [0.2, 0.8]])
    gp, gc = np.array([1, 2]), np.array([1, 2])
    m = evaluate_rank(sim, [1, 2], gp, [1, 1], gc)  # query 0's only positive shares its camera
    assert m.num_valid_queries == 1 and m.mAP == pytest.approx(1.0)
    empty = evaluate_rank(sim, [1, 1], gp, [1, 1], gc[::-1] * 0 + 1)
    assert empty.num_valid_queries <= 1


def test_perfect_and_trapezoid_modes():
    rng = np.random.default_rng(0)
    ids = np.repeat(np.arange(1, 6), 4)
    cams = np.tile([1, 2, 1, 2], 5)
    emb = np.eye(5)[ids - 1] + 0.01 * rng.standard_normal((20, 5))
    m = evaluate_embeddings(emb, emb, ids, ids, cams, cams)
    assert m.mAP == pytest.approx(1.0) and m.rank(1) == 1.0
    t = evaluate_rank(cosine_similarity(emb, emb), ids, ids, cams, cams, ap_mode="trapezoid")
    assert t.mAP == pytest.approx(1.0)
    assert set(m.as_dict()) >= {"mAP", "rank1", "rank5", "rank10"}


def test_cosine_is_on_normalised_embeddings():
    a = np.array([[3.0, 0.0], [1.0, 1.0]])
    assert np.allclose(np.linalg.norm(l2_normalize(a), axis=1), 1.0)
    assert np.allclose(cosine_similarity(a, a * 7.0), cosine_similarity(a, a))


def test_bad_shapes_raise():
    with pytest.raises(ValueError, match="query_pids"):
        evaluate_rank(np.zeros((2, 3)), [1], [1, 2, 3], [1, 1], [1, 1, 1])
    with pytest.raises(ValueError, match="2-D"):
        evaluate_rank(np.zeros(3), [1], [1, 2, 3], [1], [1, 1, 1])
