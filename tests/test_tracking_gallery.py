"""The lost-track gallery and the ambiguity-only appearance assignment (reidmot.tracking.gallery)."""

from __future__ import annotations

import numpy as np
import pytest

from reidmot.tracking.gallery import LostTrackGallery, ambiguity_assignment, ambiguous_pairs


def _unit(*v):
    v = np.asarray(v, dtype=np.float32)
    return v / np.linalg.norm(v)


def _gallery(**kw):
    args = {"keep_frames": 50, "threshold": 0.8, "max_speed_mps": 2.0, "frame_dt": 0.1, "slack_m": 0.5}
    return LostTrackGallery(**{**args, **kw})


def test_a_walkable_look_alike_retakes_the_lost_identity_and_leaves_the_gallery():
    g = _gallery()
    g.add(7, _unit(1, 0, 0), (0.0, 10.0), last_seen_frame=100)
    # 20 frames = 2 s later: reachable within 2 m/s · 2 s + 0.5 m = 4.5 m
    m = g.match(np.stack([_unit(0, 1, 0), _unit(1, 0.1, 0)]), np.array([[0.0, 10.0], [3.0, 12.0]]), frame=120)
    assert [(x.det, x.track_id, x.elapsed_frames) for x in m] == [(1, 7, 20)]
    assert m[0].similarity == pytest.approx(float(_unit(1, 0.1, 0) @ _unit(1, 0, 0)))
    assert len(g) == 0  # re-taken: cannot be re-taken twice


def test_too_far_to_walk_in_the_time_elapsed_is_refused():
    g = _gallery()
    g.add(7, _unit(1, 0, 0), (0.0, 10.0), last_seen_frame=100)
    # 5 frames = 0.5 s: at most 2·0.5 + 0.5 = 1.5 m; the detection is 3 m away
    assert g.match(_unit(1, 0, 0)[None], np.array([[3.0, 10.0]]), frame=105) == []
    assert len(g) == 1
    # the same place 15 frames later (1.5 s → 3.5 m): now walkable
    assert [x.track_id for x in g.match(_unit(1, 0, 0)[None], np.array([[3.0, 10.0]]), frame=115)] == [7]


def test_dissimilar_or_expired_lost_tracks_are_not_retaken():
    g = _gallery(keep_frames=30)
    g.add(1, _unit(1, 0, 0), (0.0, 10.0), last_seen_frame=0)
    assert g.match(_unit(0, 1, 0)[None], np.array([[0.0, 10.0]]), frame=10) == []  # similarity 0 < 0.8
    assert g.match(_unit(1, 0, 0)[None], np.array([[0.0, 10.0]]), frame=31) == []  # 31 frames > keep 30
    assert len(g) == 0  # expired


def test_one_to_one_by_the_largest_total_similarity():
    g = _gallery(threshold=0.5)
    g.add(1, _unit(1, 0, 0), (0.0, 10.0), last_seen_frame=0)
    g.add(2, _unit(1, 1, 0), (0.0, 10.0), last_seen_frame=0)
    # det 0 is closest to both; greedy would give det 0 → 1 and leave det 1 with 2 (sim .71) or nothing;
    # the total is largest with det 0 → 2 and det 1 → 1
    dets = np.stack([_unit(1, 0.9, 0), _unit(1, 0, 0)])
    m = g.match(dets, np.zeros((2, 2)) + [0.0, 10.0], frame=10)
    assert {(x.det, x.track_id) for x in m} == {(0, 2), (1, 1)}


def test_gallery_rows_are_averaged_and_bad_input_is_refused():
    g = _gallery()
    g.add(3, np.stack([_unit(1, 0, 0), _unit(0, 1, 0)]), (0.0, 0.0), last_seen_frame=0)
    m = g.match(_unit(1, 1, 0)[None], np.zeros((1, 2)), frame=1)
    assert [x.track_id for x in m] == [3] and m[0].similarity == pytest.approx(1.0, abs=1e-6)
    with pytest.raises(ValueError, match="non-zero"):
        g.add(4, np.zeros(3), (0, 0), 0)
    g.add(5, _unit(1, 0, 0), (0, 0), 0)
    with pytest.raises(ValueError, match="size 2, the gallery holds size 3"):
        g.add(6, _unit(1, 0), (0, 0), 0)
    with pytest.raises(ValueError, match="keep_frames"):
        LostTrackGallery(0, 0.5, 2.0)


def test_ambiguous_pairs_are_those_with_two_feasible_partners():
    feasible = np.array([[1, 0, 0],
                         [0, 1, 1],
                         [0, 0, 0],
                         [0, 1, 0]], dtype=bool)
    amb = ambiguous_pairs(feasible)
    # det 0 ↔ trk 0 is clear; det 1 has two tracks; trk 1 has two detections
    assert amb.tolist() == [[False, False, False], [False, True, True], [False, False, False], [False, True, False]]


def test_appearance_decides_only_the_ambiguous_pairs():
    aff = np.array([[0.9, -1.0, -1.0],
                    [-1.0, 0.6, 0.5],
                    [-1.0, 0.55, -1.0]])
    feasible = aff >= 0.0
    # appearance says det 1 is trk 2 and det 2 is trk 1 (geometry prefers det 1 ↔ trk 1)
    sim = np.array([[0.1, 0.0, 0.0],
                    [0.0, 0.2, 0.9],
                    [0.0, 0.8, 0.0]])
    pairs, by_app = ambiguity_assignment(aff, feasible, sim)
    assert pairs.tolist() == [[0, 0], [1, 2], [2, 1]]
    # det 0 ↔ trk 0 is unambiguous: taken although its similarity is only 0.1
    assert by_app.tolist() == [False, True, True]
    # without appearance: geometry alone (the most feasible pairs, then the best affinity)
    pairs, by_app = ambiguity_assignment(aff, feasible, None)
    assert pairs.tolist() == [[0, 0], [1, 2], [2, 1]] and not by_app.any()
    # an infeasible pair is never taken, however similar
    sim2 = sim.copy()
    sim2[2, 0] = 1.0
    pairs, _ = ambiguity_assignment(aff, feasible, sim2)
    assert [2, 0] not in pairs.tolist()


# ------------------------------------------------------------------- in the tracker (TrackerConfig options)


def _dets(xs, emb):
    from reidmot.data.detections import Detections3D

    b = np.array([[x, 1.65, 12.0, 0.0, 0.8, 0.6, 1.7] for x in xs], dtype=float)
    return Detections3D(b, scores=np.full(len(xs), 5.0), embeddings=np.asarray(emb, dtype=np.float32),
                        boxes2d=np.tile([1.0, 2.0, 30.0, 80.0], (len(xs), 1)))


def _run_hidden_person(gap: int, reappear_x: float, **cfg):
    """One person seen 8 frames, hidden ``gap`` frames (longer than max_age 3), seen again at ``reappear_x``."""
    from reidmot.tracking.config import get_preset
    from reidmot.tracking.tracker import Tracker

    config = get_preset("paper").replace(association="giou", min_hits=2, max_age=3, **cfg)
    trk = Tracker(config)
    e = _unit(1, 0, 0)[None]
    ids = []
    for f in range(8):
        ids += [o.track_id for o in trk.update(_dets([0.0 + 0.05 * f], e))]
    for _ in range(gap):
        trk.update(None)
    after = [o.track_id for o in trk.update(_dets([reappear_x], e))]
    return set(ids), after, trk


def test_a_person_hidden_longer_than_max_age_keeps_the_identity_through_the_gallery():
    before, after, trk = _run_hidden_person(20, 1.0, lost_gallery_frames=50, lost_gallery_threshold=0.8)
    assert before == {1} and after == [1] and trk.retaken == 1  # reported at once: it was confirmed before
    # without the gallery the same person is a new identity (and not yet confirmed: min_hits 2)
    before, after, trk = _run_hidden_person(20, 1.0)
    assert before == {1} and after in ([], [2]) and trk.retaken == 0


def test_the_gallery_refuses_a_reappearance_too_far_to_walk_or_too_late():
    # 20 frames = 2 s at ≤ 2.5 m/s + 1 m: 6 m reachable, 9 m not
    _, after, trk = _run_hidden_person(20, 9.0, lost_gallery_frames=50, lost_gallery_threshold=0.8)
    assert trk.retaken == 0 and 1 not in after
    _, after, trk = _run_hidden_person(60, 1.0, lost_gallery_frames=50, lost_gallery_threshold=0.8)
    assert trk.retaken == 0 and 1 not in after  # kept 50 frames only


def test_gallery_and_ambiguity_options_leave_the_config_digest_alone_at_their_defaults():
    from reidmot.tracking.config import get_preset

    cfg = get_preset("paper")
    assert "lost_gallery_frames" not in cfg.to_dict() and "appearance_when_ambiguous" not in cfg.to_dict()
    assert not cfg.replace(association="giou").uses_appearance
    assert cfg.replace(association="giou", lost_gallery_frames=30).uses_appearance
    assert cfg.replace(association="giou", appearance_when_ambiguous=True).uses_appearance
    with pytest.raises(ValueError, match="lost_gallery"):
        cfg.replace(lost_gallery_max_speed=0.0)


def test_ambiguity_only_association_swaps_a_crossing_pair_that_geometry_would_take_wrong():
    from reidmot.tracking.association import associate
    from reidmot.tracking.config import get_preset

    trk = np.array([[0.0, 1.65, 12.0, 0.0, 0.8, 0.6, 1.7], [0.5, 1.65, 12.0, 0.0, 0.8, 0.6, 1.7],
                    [8.0, 1.65, 12.0, 0.0, 0.8, 0.6, 1.7]])
    det = np.array([[0.05, 1.65, 12.0, 0.0, 0.8, 0.6, 1.7], [0.45, 1.65, 12.0, 0.0, 0.8, 0.6, 1.7],
                    [8.0, 1.65, 12.0, 0.0, 0.8, 0.6, 1.7]])
    # appearance: det 0 is track 1, det 1 is track 0 (they crossed); det 2 ↔ track 2 is far from the others
    sim = np.array([[0.1, 0.95, 0.0], [0.95, 0.1, 0.0], [0.0, 0.0, 0.05]])
    base = get_preset("paper").replace(association="giou", geometry_gating="before")
    geo, _ = associate(base, det, trk, None)
    assert sorted(map(tuple, geo.pairs.tolist())) == [(0, 0), (1, 1), (2, 2)]
    amb, _ = associate(base.replace(appearance_when_ambiguous=True), det, trk, sim)
    # the two ambiguous pairs follow appearance; the clear pair is kept although its similarity is 0.05
    assert sorted(map(tuple, amb.pairs.tolist())) == [(0, 1), (1, 0), (2, 2)]


def test_keep_frames_count_from_the_loss_and_the_walk_from_the_last_sighting():
    g = _gallery(keep_frames=10, max_speed_mps=1.0, slack_m=0.0)
    # last seen at frame 0, lost (deleted) at frame 29: re-takeable until frame 39, walking bound from frame 0
    g.add(1, _unit(1, 0, 0), (0.0, 10.0), last_seen_frame=0, lost_frame=29)
    assert g.match(_unit(1, 0, 0)[None], np.array([[3.5, 10.0]]), frame=35) != []  # 3.5 m in 3.5 s
    g.add(2, _unit(1, 0, 0), (0.0, 10.0), last_seen_frame=0, lost_frame=29)
    assert g.match(_unit(1, 0, 0)[None], np.array([[3.5, 10.0]]), frame=40) == []  # 11 frames after the loss
