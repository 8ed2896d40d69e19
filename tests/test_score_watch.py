"""The tracker's early score warning (``Tracker._watch_scores``) names the trap it is for, probabilities passed
as logits, and stays quiet on logit scores that merely start low: the README's ``default`` run on PointRCNN
printed "nothing is reported" for 4 of the 11 KITTI val sequences while all of them were reported."""

from __future__ import annotations

import logging

import numpy as np
from helpers_synth import P2

from reidmot.data import Detections3D
from reidmot.tracking import Tracker, get_preset
from reidmot.tracking.tracker import SCORE_WATCH_FRAMES


def _warnings(caplog, scores_per_frame):
    tracker = Tracker(get_preset("default"), P2=P2, image_size=(1242, 375))
    boxes = np.array([[0.0, 1.6, 10.0, 0.0, 0.8, 0.6, 1.75], [3.0, 1.6, 14.0, 0.0, 0.8, 0.6, 1.75]])
    caplog.clear()
    with caplog.at_level(logging.WARNING, logger="reidmot"):
        for s in scores_per_frame:
            tracker.update(Detections3D(boxes, scores=s, score_scale="logit"))
    return [r.getMessage() for r in caplog.records if "reaches output_min_score" in r.getMessage()]


def test_low_logits_at_the_start_are_not_reported_as_nothing_reported(caplog):
    n = SCORE_WATCH_FRAMES + 5
    assert _warnings(caplog, [[-0.8, 1.9]] * n) == []  # a negative score: logits, not probabilities
    assert _warnings(caplog, [[1.2, 1.9]] * n) == []  # above 1: logits
    hits = _warnings(caplog, [[0.2, 0.97]] * n)  # all in [0, 1], never ≥ 2.0: probabilities passed as logits
    assert len(hits) == 1 and "all in [0, 1]" in hits[0]


def test_the_readme_default_run_on_pointrcnn_gives_no_false_alarm(kitti_root, shared_data, caplog):
    from reidmot.data import read_detections

    rec = read_detections(shared_data / "kitti" / "detections" / "pointrcnn_Pedestrian" / "0018.txt")
    first = [rec[f].scores for f in range(rec.max_frame + 1) if len(rec[f])][:SCORE_WATCH_FRAMES]
    assert max(float(s.max()) for s in first) < 2.0  # the condition that used to warn
    tracker = Tracker(get_preset("default"), P2=P2, image_size=(1242, 375))
    reported = 0
    with caplog.at_level(logging.WARNING, logger="reidmot"):
        for f in range(rec.max_frame + 1):
            reported += len(tracker.update(Detections3D(rec[f].boxes, scores=rec[f].scores, score_scale="logit")))
    assert reported > 0
    assert not [r for r in caplog.records if "reaches output_min_score" in r.getMessage()]
