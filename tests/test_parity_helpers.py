"""The comparisons behind every backend-parity test: order among near-ties is free, every value is held to its
tolerance, and nothing is matched twice."""

from __future__ import annotations

import numpy as np
import pytest
from helpers_parity import assert_same_detections, assert_same_rows

from reidmot.data.detections import Detections3D


def _dets(seed=0, n=12):
    rng = np.random.default_rng(seed)
    boxes = np.column_stack([rng.uniform(-10, 10, n), rng.uniform(0, 2, n), rng.uniform(5, 40, n),
                             rng.uniform(-np.pi, np.pi, n), rng.uniform(0.4, 4, (n, 3))])
    scores = np.sort(rng.uniform(-2, 5, n))[::-1].copy()
    boxes2d = np.column_stack([rng.uniform(0, 600, n), rng.uniform(0, 150, n), rng.uniform(600, 1200, n),
                               rng.uniform(150, 370, n)])
    labels = np.array(["Pedestrian", "Car"] * (n // 2))
    return Detections3D(boxes, scores, labels, boxes2d=boxes2d)


def test_two_near_tied_detections_in_swapped_order_are_the_same_set():
    ref = _dets()
    got_scores = ref.scores.copy()
    got_scores[3] = got_scores[4] + 2e-8  # the fresh-install case: two scores 2e-8 apart, then swapped
    order = np.arange(len(ref))
    order[[3, 4]] = [4, 3]
    got = Detections3D(ref.boxes[order], got_scores[order], ref.labels[order], boxes2d=ref.boxes2d[order])
    near = Detections3D(ref.boxes, got_scores, ref.labels, boxes2d=ref.boxes2d)
    assert assert_same_detections(got, near, atol=1e-4) == 0.0
    shuffled = np.random.default_rng(1).permutation(len(ref))
    got = Detections3D(ref.boxes[shuffled] + 5e-5, ref.scores[shuffled], ref.labels[shuffled],
                       boxes2d=ref.boxes2d[shuffled])
    assert assert_same_detections(got, ref, atol=1e-4) == pytest.approx(5e-5)


def test_a_moved_box_a_changed_score_or_a_missing_detection_is_not_the_same():
    ref = _dets()
    for column in range(8):  # x, y, z, ry, l, w, h, score
        rows = np.column_stack([ref.boxes, ref.scores])
        rows[5, column] += 3e-4
        got = Detections3D(rows[:, :7], rows[:, 7], ref.labels, boxes2d=ref.boxes2d)
        with pytest.raises(AssertionError, match="no match within"):
            assert_same_detections(got, ref, atol=1e-4)
    with pytest.raises(AssertionError, match="detections"):
        assert_same_detections(ref.subset(np.arange(len(ref)) != 2), ref, atol=1e-4)
    relabelled = Detections3D(ref.boxes, ref.scores, ref.labels[::-1].copy(), boxes2d=ref.boxes2d)
    with pytest.raises(AssertionError):
        assert_same_detections(relabelled, ref, atol=1e-4)
    moved2d = ref.boxes2d.copy()
    moved2d[0, 2] += 1.0
    with pytest.raises(AssertionError, match="image boxes"):
        assert_same_detections(Detections3D(ref.boxes, ref.scores, ref.labels, boxes2d=moved2d), ref, atol=1e-4)


def test_yaw_is_compared_on_the_circle_and_rows_are_matched_one_to_one():
    a = np.array([[0.0, np.pi - 1e-6], [1.0, 0.5]])
    b = np.array([[0.0, -np.pi + 1e-6], [1.0, 0.5]])
    assert assert_same_rows(a, b, atol=1e-5, angle_columns=(1,)) == pytest.approx(2e-6)
    with pytest.raises(AssertionError):
        assert_same_rows(a, b, atol=1e-5)  # without the circle, 2π apart
    # two equal rows cannot both match one row of the other side
    with pytest.raises(AssertionError, match="no match"):
        assert_same_rows(np.array([[0.0], [0.0]]), np.array([[0.0], [1.0]]), atol=1e-3)
