"""The online tracker: life cycle, IDs, presets, ego-motion, appearance strategies and memories."""

from __future__ import annotations

import numpy as np
import pytest

from reidmot.data.detections import Detections3D
from reidmot.tracking.association import associate, greedy_assignment, solve
from reidmot.tracking.config import PRESETS, TrackerConfig, get_preset
from reidmot.tracking.memory import CumulativeMeanMemory, EMAMemory, WindowMemory, build_memory
from reidmot.tracking.tracker import Tracker


def ped(x, z, ry=0.0):
    return [x, 1.6, z, ry, 0.8, 0.6, 1.75]


def dets(*boxes, emb=None, scores=None):
    b = np.array(boxes, dtype=float).reshape(-1, 7)
    return Detections3D(b, scores=scores, embeddings=emb, boxes2d=np.tile([1.0, 2.0, 30.0, 80.0], (len(b), 1)))


def test_presets_reproduce_published_settings():
    a = get_preset("ab3dmot")
    assert (a.matcher, a.geometry_threshold, a.min_hits, a.max_age, a.box2d_source) == ("greedy", -0.4, 1, 4, "detection")
    p = get_preset("paper")
    assert (p.matcher, p.geometry_threshold, p.min_hits, p.max_age) == ("hungarian", 0.0, 5, 10)
    assert get_preset("ab3dmot_filtered").post_min_mean_score == pytest.approx(2.683133)
    for cfg in PRESETS.values():
        assert TrackerConfig.from_yaml(cfg.to_yaml()) == cfg


def test_config_validation():
    with pytest.raises(ValueError, match="association"):
        TrackerConfig(association="magic")
    with pytest.raises(ValueError, match="unknown tracker parameter"):
        get_preset("paper").replace(max_ages=3)
    with pytest.raises(ValueError, match="max_age"):
        TrackerConfig(max_age=0)
    with pytest.raises(ValueError, match="unknown tracker preset"):
        get_preset("nope")


def test_walker_keeps_one_id_and_velocity_is_learned():
    tr = Tracker(get_preset("paper"))
    ids = set()
    for f in range(20):
        out = tr.update(dets(ped(0.1 * f, 10.0)))
        ids |= {t.track_id for t in out}
    assert ids == {1}
    assert out[0].velocity[0] == pytest.approx(0.1, abs=0.02)
    assert out[0].state == "confirmed" and out[0].hits == 20


def test_min_hits_max_age_and_coasting_rule():
    cfg = get_preset("paper").replace(min_hits=3, max_age=3, output_initial_frames=False)
    tr = Tracker(cfg)
    seen = [len(tr.update(dets(ped(0, 10)))) for _ in range(3)]
    assert seen == [0, 0, 1]  # reported from the 3rd hit
    coast = [tr.update(None) for _ in range(4)]
    # coasting tracks are reported for max_age - 1 frames, then deleted
    assert [len(c) for c in coast] == [1, 1, 0, 0]
    assert coast[0][0].state == "coasting" and coast[0][0].time_since_update == 1
    assert tr.num_tracks == 0


def test_ab3dmot_warm_up_rule_reports_first_frames():
    tr = Tracker(get_preset("paper"))  # min_hits 5: frames 1..5 report every track
    assert len(tr.update(dets(ped(0, 10)))) == 1
    tr2 = Tracker(get_preset("paper").replace(output_initial_frames=False))
    assert len(tr2.update(dets(ped(0, 10)))) == 0


def test_ids_are_per_tracker_instance():
    a, b = Tracker(get_preset("ab3dmot")), Tracker(get_preset("ab3dmot"))
    a.update(dets(ped(0, 10), ped(5, 10)))
    out = b.update(dets(ped(0, 10)))
    assert [t.track_id for t in out] == [1]


def test_two_crossing_walkers_keep_their_ids():
    tr = Tracker(get_preset("paper").replace(min_hits=1))
    history = {}
    for f in range(30):
        out = tr.update(dets(ped(-3 + 0.2 * f, 10.0), ped(3 - 0.2 * f, 11.5)))
        for t in out:
            history.setdefault(t.track_id, []).append(t.box[2])
    assert len(history) == 2
    for zs in history.values():
        assert np.ptp(zs) < 0.5  # each id stays on its own lane


def test_orientation_flip_does_not_break_the_track():
    tr = Tracker(get_preset("paper").replace(min_hits=1))
    for f in range(6):
        tr.update(dets(ped(0.05 * f, 10.0, ry=0.1)))
    out = tr.update(dets(ped(0.3, 10.0, ry=0.1 + np.pi)))  # same box seen turned around
    assert [t.track_id for t in out] == [1]
    assert abs(((out[0].box[3] - 0.1) + np.pi / 2) % np.pi - np.pi / 2) < 0.05


def test_birth_and_output_score_filters():
    cfg = get_preset("paper").replace(min_hits=1, birth_min_score=1.0, output_min_score=3.0)
    tr = Tracker(cfg)
    out = tr.update(dets(ped(0, 10), ped(5, 10), scores=np.array([0.5, 2.0])))
    assert tr.num_tracks == 1 and out == []  # first too weak to start; second started but mean 2.0 < 3.0
    out = tr.update(dets(ped(5, 10), scores=np.array([6.0])))
    assert len(out) == 1 and out[0].score == pytest.approx(6.0)


def test_projection_box2d_needs_calibration_and_is_used():
    P2 = np.array([[700.0, 0, 600, 0], [0, 700, 180, 0], [0, 0, 1, 0]])
    with pytest.raises(ValueError, match="P2"):
        Tracker(get_preset("paper").replace(box2d_source="projection"))
    tr = Tracker(get_preset("paper").replace(box2d_source="projection"), P2=P2, image_size=(1242, 375))
    out = tr.update(dets(ped(0, 10)))
    x1, y1, x2, y2 = out[0].box2d
    assert x1 < 600 < x2 and y2 > 180


def test_ego_motion_compensation_keeps_static_person():
    """The robot drives forward 1 m/frame past a standing person: in camera coordinates the person
    approaches; with poses the tracker sees a static world object and predicts it correctly."""
    cfg = get_preset("paper").replace(min_hits=1, ego_motion=True, geometry_threshold=0.3)
    tr = Tracker(cfg)
    ids = set()
    for f in range(8):
        pose = np.eye(4)
        pose[2, 3] = 1.0 * f  # camera moves +z in the world
        out = tr.update(dets(ped(1.0, 20.0 - f)), pose=pose)
        ids |= {t.track_id for t in out}
        np.testing.assert_allclose(out[0].box[2], 20.0 - f, atol=0.3)
    assert ids == {1}
    assert np.linalg.norm(out[0].velocity) < 0.1


def test_greedy_matches_ab3dmot_rule():
    cost = np.array([[0.1, 0.2], [0.15, 0.9]])
    np.testing.assert_array_equal(greedy_assignment(cost), [[0, 0], [1, 1]])


@pytest.mark.parametrize("matcher", ["greedy", "hungarian"])
def test_solve_with_a_cost_bound_equals_the_boolean_rule(matcher):
    """``solve(cost, max_cost)`` (the greedy pass visits only the kept pairs) gives exactly the
    matches of ``solve(cost, cost <= max_cost)`` (AB3DMOT: assign on everything, then threshold),
    ties included (costs on a coarse grid)."""
    rng = np.random.default_rng(3)
    for _ in range(300):
        n, m = rng.integers(1, 7, 2)
        cost = rng.integers(0, 6, (n, m)) / 4.0 - 0.5
        bound = float(rng.choice([-0.5, 0.0, 0.25, 0.6, 2.0]))
        fast, rule = solve(cost, bound, matcher), solve(cost, cost <= bound, matcher)
        np.testing.assert_array_equal(fast.pairs, rule.pairs)
        np.testing.assert_array_equal(fast.unmatched_dets, rule.unmatched_dets)
        np.testing.assert_array_equal(fast.unmatched_trks, rule.unmatched_trks)


def unit(v):
    v = np.asarray(v, dtype=np.float32)
    return v / np.linalg.norm(v, axis=-1, keepdims=True)


@pytest.mark.parametrize("assoc", ["emb", "wsum", "two_step"])
def test_appearance_strategies_equal_geometry_without_embeddings(assoc):
    rng = np.random.default_rng(0)
    base = get_preset("paper").replace(min_hits=1)
    a, b = Tracker(base), Tracker(base.replace(association=assoc))
    for _f in range(25):
        n = rng.integers(0, 5)
        boxes = [ped(rng.uniform(-4, 4), rng.uniform(8, 14)) for _ in range(n)]
        d = dets(*boxes) if n else None
        oa, ob = a.update(d), b.update(d)
        assert [(t.track_id, tuple(t.box)) for t in oa] == [(t.track_id, tuple(t.box)) for t in ob]


def test_two_step_recovers_a_jumped_track_by_appearance():
    cfg = get_preset("paper").replace(min_hits=1, association="two_step", memory="cma")
    tr = Tracker(cfg)
    e = unit([[1, 0, 0, 0]])
    for _f in range(5):
        tr.update(dets(ped(0, 10), emb=e))
    # the person reappears 4 m away (no GIoU overlap); a different-looking person appears where it was
    out = tr.update(dets(ped(4, 10), ped(0, 10), emb=unit([[1, 0.05, 0, 0], [0, 1, 0, 0]])))
    by_id = {t.track_id: t.box[0] for t in out}
    assert by_id[1] == pytest.approx(0.0, abs=0.5)  # geometry keeps the nearby box
    g = Tracker(cfg.replace(association="giou"))
    for _f in range(5):
        g.update(dets(ped(0, 10), emb=e))
    tr2 = Tracker(cfg)
    for _f in range(5):
        tr2.update(dets(ped(0, 10), emb=e))
    out2 = tr2.update(dets(ped(4, 10), emb=unit([[1, 0.05, 0, 0]])))
    assert [t.track_id for t in out2] == [1] and out2[0].box[0] > 1.0  # recovered by appearance
    out3 = g.update(dets(ped(4, 10), emb=unit([[1, 0.05, 0, 0]])))
    assert 2 in {t.track_id for t in out3}  # geometry alone starts a new track


def test_two_step_distance_gate():
    cfg = get_preset("paper").replace(min_hits=1, association="two_step", two_step_max_distance=2.0)
    tr = Tracker(cfg)
    for _ in range(3):
        tr.update(dets(ped(0, 10), emb=unit([[1, 0]])))
    out = tr.update(dets(ped(4, 10), emb=unit([[1, 0]])))
    assert 1 not in {t.track_id for t in out if t.time_since_update == 0}


def test_wsum_and_emb_costs():
    cfg = get_preset("paper").replace(association="emb")
    boxes = np.array([ped(0, 10), ped(3, 10)])
    sim = np.array([[0.2, 0.95], [0.95, 0.1]])  # appearance says swap
    m, _ = associate(cfg, boxes, boxes, sim)
    assert sorted(map(tuple, m.pairs)) == [(0, 1), (1, 0)]
    m, _ = associate(cfg.replace(association="giou"), boxes, boxes, sim)
    assert sorted(map(tuple, m.pairs)) == [(0, 0), (1, 1)]
    m, _ = associate(cfg.replace(association="wsum", wsum_weight=0.5), boxes, boxes, sim)
    assert sorted(map(tuple, m.pairs)) == [(0, 0), (1, 1)]  # identical boxes beat appearance at w=0.5


def test_window_memory_is_fifo_max():
    m = WindowMemory(size=2)
    m.add(unit([[1, 0, 0]]), 1)
    m.update(np.array([0]), unit([[0, 1, 0]]))
    q = unit([[1, 0, 0], [0, 1, 0], [0, 0, 1]])
    np.testing.assert_allclose(m.similarity(q), [[1, 1, 0]], atol=1e-6)
    m.update(np.array([0]), unit([[0, 0, 1]]))  # evicts [1, 0, 0]
    np.testing.assert_allclose(m.similarity(q), [[0, 1, 1]], atol=1e-6)


def test_cma_and_ema_updates():
    e1, e2 = unit([[1, 0]]), unit([[0, 1]])
    c = CumulativeMeanMemory()
    c.add(e1, 1)
    c.update(np.array([0]), e2)
    np.testing.assert_allclose(c.templates[0], [0.5, 0.5], atol=1e-6)
    e = EMAMemory(alpha=0.9, convention="new")
    e.add(e1, 1)
    e.update(np.array([0]), e2)
    np.testing.assert_allclose(e.templates[0], [0.1, 0.9], atol=1e-6)
    o = EMAMemory(alpha=0.9, convention="old")
    o.add(e1, 1)
    o.update(np.array([0]), e2)
    np.testing.assert_allclose(o.templates[0], [0.9, 0.1], atol=1e-6)
    with pytest.raises(ValueError):
        build_memory("nope")


def test_missing_embeddings_give_nan_similarity():
    m = build_memory("cma")
    m.add(np.full((1, 3), np.nan, dtype=np.float32), 1)
    m.add(unit([[1, 0, 0]]), 1)
    s = m.similarity(unit([[1, 0, 0]]))
    assert np.isnan(s[0, 0]) and s[1, 0] == pytest.approx(1.0)
    m.keep(np.array([False, True]))
    assert len(m) == 1


def test_two_step_lazy_similarity_equals_full_matrix():
    rng = np.random.default_rng(4)
    cfg = get_preset("paper").replace(association="two_step", emb_threshold=0.5)
    for _ in range(20):
        det = np.array([ped(rng.uniform(-5, 5), rng.uniform(8, 14)) for _ in range(6)])
        trk = np.array([ped(rng.uniform(-5, 5), rng.uniform(8, 14)) for _ in range(5)])
        sim = rng.uniform(0, 1, (6, 5))
        sim[rng.random((6, 5)) < 0.2] = np.nan
        full, _ = associate(cfg, det, trk, sim)
        lazy, _ = associate(cfg, det, trk, lambda d, t, s=sim: s[np.ix_(d, t)])
        assert sorted(map(tuple, full.pairs)) == sorted(map(tuple, lazy.pairs))


def test_window_memory_subset_similarity_matches_full():
    m = WindowMemory(size=3)
    rng = np.random.default_rng(0)
    m.add(unit(rng.normal(size=(4, 8))), 4)
    m.update(np.array([0, 2]), unit(rng.normal(size=(2, 8))))
    q = unit(rng.normal(size=(3, 8)))
    np.testing.assert_allclose(m.similarity(q, tracks=np.array([2, 0])), m.similarity(q)[[2, 0]], atol=1e-6)


def test_ego_motion_rejects_frames_that_mix_posed_and_unposed():
    tr = Tracker(get_preset("paper").replace(ego_motion=True))
    tr.update(dets(ped(0, 10)), pose=np.eye(4))
    with pytest.raises(ValueError, match="frame 1 of this tracker has no pose"):
        tr.update(dets(ped(0, 10)))
    tr2 = Tracker(get_preset("paper").replace(ego_motion=True))
    tr2.update(dets(ped(0, 10)))
    with pytest.raises(ValueError, match="has a pose, but earlier frames had none"):
        tr2.update(dets(ped(0, 10)), pose=np.eye(4))


# ----------------------------------------------------------------- min_hits: confirmation (issue 10)
def _life(cfg, schedule):
    """Run one person through ``schedule`` (True = detected); per frame the reported (state, hits) or None."""
    tr = Tracker(cfg)
    seen = []
    for f, detected in enumerate(schedule):
        out = tr.update(dets(ped(0.05 * f, 10.0)) if detected else None)
        assert len(out) <= 1
        seen.append((out[0].state, out[0].hits) if out else None)
    return seen


def test_consecutive_min_hits_confirms_once_and_a_miss_does_not_reimpose_it():
    """The paper's rule: 7 matches, one miss, matches again — the track is reported on every frame
    from its 5th consecutive match on, coasting through the miss with its 7 hits."""
    cfg = get_preset("paper").replace(count_consecutive_hits=True, output_initial_frames=False)
    seen = _life(cfg, [True] * 7 + [False] + [True] * 3)
    assert seen[:4] == [None] * 4
    assert seen[4:7] == [("confirmed", 5), ("confirmed", 6), ("confirmed", 7)]
    assert seen[7] == ("coasting", 7)  # hits reported while coasting, output_coasting honoured
    assert seen[8:] == [("confirmed", 8), ("confirmed", 9), ("confirmed", 10)]
    no_coast = _life(cfg.replace(output_coasting=False), [True] * 7 + [False] + [True] * 3)
    assert no_coast[7] is None and no_coast[8] == ("confirmed", 8)


def test_consecutive_min_hits_resets_the_streak_on_a_miss():
    """3 matches, a miss, 3 matches: never 5 in a row, so never confirmed; AB3DMOT's rule (all
    matches) confirms at the 5th match overall."""
    schedule = [True] * 3 + [False] + [True] * 3
    cfg = get_preset("paper").replace(output_initial_frames=False)
    assert _life(cfg.replace(count_consecutive_hits=True), schedule) == [None] * 7
    total = _life(cfg, schedule)
    assert total[:5] == [None] * 5 and total[5:] == [("confirmed", 5), ("confirmed", 6)]
    tr = Tracker(cfg.replace(count_consecutive_hits=True))
    for detected in schedule:
        tr.update(dets(ped(0, 10.0)) if detected else None)
    assert tr.streak.tolist() == [3] and tr.hits.tolist() == [6] and tr.confirmed.tolist() == [False]


# ----------------------------------------------------------------- association semantics (issue 10)
TWO_BY_TWO = np.array([[0.905, 0.895], [1.0, 0.905]])  # assign-then-threshold keeps 1 pair, 2 are valid


@pytest.mark.parametrize("assoc", ["emb", "two_step"])
def test_appearance_threshold_is_applied_before_the_assignment(assoc):
    cfg = get_preset("paper").replace(association=assoc, emb_threshold=0.9)
    trk = np.array([ped(0, 10), ped(3, 10)])
    det = np.array([ped(20, 10), ped(23, 10)])  # no geometric overlap: appearance decides
    m, _ = associate(cfg, det, trk, TWO_BY_TWO)
    assert sorted(map(tuple, m.pairs)) == [(0, 0), (1, 1)]
    assert m.appearance_only.tolist() == [True, True]
    if assoc == "two_step":  # the lazy similarity (the tracker's path) agrees
        lazy, _ = associate(cfg, det, trk, lambda d, t: TWO_BY_TWO[np.ix_(d, t)])
        assert sorted(map(tuple, lazy.pairs)) == [(0, 0), (1, 1)]


def test_emb_similarity_threshold_is_honoured():
    cfg = get_preset("paper").replace(association="emb", emb_threshold=0.9)
    trk = np.array([ped(0, 10), ped(3, 10)])
    det = np.array([ped(20, 10), ped(23, 10)])
    m, _ = associate(cfg, det, trk, np.array([[0.95, 0.2], [0.3, 0.89]]))
    assert m.pairs.tolist() == [[0, 0]] and m.unmatched_dets.tolist() == [1] and m.unmatched_trks.tolist() == [1]
    m, _ = associate(cfg.replace(emb_threshold=0.85), det, trk, np.array([[0.95, 0.2], [0.3, 0.89]]))
    assert sorted(map(tuple, m.pairs)) == [(0, 0), (1, 1)]


def test_solve_gated_finds_the_most_feasible_pairs_then_the_least_cost():
    from itertools import permutations

    from reidmot.tracking.association import solve_gated

    rng = np.random.default_rng(7)
    for _ in range(200):
        n, m = (int(v) for v in rng.integers(1, 5, 2))
        cost = rng.uniform(-1, 1, (n, m))
        ok = rng.random((n, m)) < 0.5
        got = solve_gated(cost, ok, "hungarian")
        best = (0, 0.0)
        for perm in permutations(range(m), min(n, m)) if n <= m else permutations(range(n), m):
            pairs = list(zip(range(n), perm, strict=True)) if n <= m else list(zip(perm, range(m), strict=True))
            kept = [(d, t) for d, t in pairs if ok[d, t]]
            key = (len(kept), -sum(cost[d, t] for d, t in kept))
            best = max(best, key)
        assert len(got.pairs) == best[0]
        assert -cost[got.pairs[:, 0], got.pairs[:, 1]].sum() == pytest.approx(best[1])
        assert all(ok[d, t] for d, t in got.pairs)


def test_geometry_gating_before_assignment_is_an_option_and_presets_keep_ab3dmots_rule():
    # GIoU = [[0.151, 0.882], [-0.126, 0.345]], threshold 0.1: the best total over all pairs is
    # (0, 1) + (1, 0), and (1, 0) is then rejected (AB3DMOT); gated, both feasible pairs are kept.
    trk = np.array([ped(-0.17, 10), ped(0.47, 10)])
    det = np.array([ped(0.42, 10), ped(0.86, 10)])
    cfg = get_preset("paper").replace(geometry_threshold=0.1)
    assert all(get_preset(p).geometry_gating == "after" for p in ("ab3dmot", "ab3dmot_filtered", "paper", "default"))
    after, aff = associate(cfg, det, trk)
    before, _ = associate(cfg.replace(geometry_gating="before"), det, trk)
    np.testing.assert_allclose(aff, [[0.151, 0.882], [-0.126, 0.345]], atol=1e-3)
    assert after.pairs.tolist() == [[0, 1]]
    assert sorted(map(tuple, before.pairs)) == [(0, 0), (1, 1)]
    greedy = cfg.replace(matcher="greedy")  # greedy: the same either way
    assert associate(greedy, det, trk)[0].pairs.tolist() == associate(greedy.replace(geometry_gating="before"),
                                                                       det, trk)[0].pairs.tolist()


@pytest.mark.parametrize("base", ["paper", "ab3dmot", "default"])
def test_wsum_default_gates_never_match_a_detection_10m_away(base):
    cfg = get_preset(base).replace(association="wsum")
    trk = np.array([ped(0, 10)])
    for sim in (1.0, 0.99, 0.9, 0.5):
        m, _ = associate(cfg, np.array([ped(10, 10)]), trk, np.array([[sim]]))
        assert len(m.pairs) == 0
    m, _ = associate(cfg, np.array([ped(0.2, 10)]), trk, np.array([[0.5]]))
    assert m.pairs.tolist() == [[0, 0]]  # a plausible geometric match is kept
    # through the tracker: a person seen 5 frames, then a look-alike 10 m away starts a new track
    tr = Tracker(cfg.replace(min_hits=1, box2d_source="detection", output_min_score=None, birth_min_score=None))
    e = unit([[1.0, 0.0]])
    for _ in range(5):
        tr.update(dets(ped(0, 10), emb=e))
    tr.update(dets(ped(10, 10), emb=e))
    assert tr.ids.tolist() == [1, 2] and tr.tsu.tolist() == [1, 0]


def test_wsum_gates_are_named_parameters():
    cfg = get_preset("paper").replace(association="wsum")
    trk = np.array([ped(0, 10)])
    near = np.array([ped(0.2, 10)])
    m, _ = associate(cfg.replace(wsum_emb_gate=0.6), near, trk, np.array([[0.5]]))
    assert len(m.pairs) == 0  # the appearance gate rejects a geometric match that looks different
    far = np.array([ped(4, 10)])  # GIoU -0.67
    m, _ = associate(cfg.replace(wsum_geometry_gate=-0.7, wsum_cost_threshold=2.0), far, trk, np.array([[0.99]]))
    assert m.pairs.tolist() == [[0, 0]] and m.appearance_only.tolist() == [True]


def _static_person_recovered_4m_away(cfg, frames=8):
    tr = Tracker(cfg.replace(min_hits=1, association="two_step", memory="cma"))
    e = unit([[1, 0, 0, 0]])
    for _ in range(frames):
        tr.update(dets(ped(0, 10), emb=e))
    tr.update(None)
    out = tr.update(dets(ped(4, 10), emb=e))
    return tr, out


def test_appearance_only_recovery_kalman_update_or_reinit():
    tr, out = _static_person_recovered_4m_away(get_preset("paper").replace(recovery_update="kalman"))
    assert [t.track_id for t in out] == [1] and tr.last_matches.appearance_only.tolist() == [True]
    assert 1.0 < out[0].box[0] < 3.5 and out[0].velocity[0] > 0.1  # pulled part way, spurious velocity
    tr, out = _static_person_recovered_4m_away(get_preset("paper").replace(recovery_update="reinit"))
    assert [t.track_id for t in out] == [1]
    np.testing.assert_allclose(out[0].box, ped(4, 10), atol=1e-12)
    np.testing.assert_allclose(out[0].velocity, 0.0, atol=1e-12)
    np.testing.assert_allclose(tr.P[0], tr.kf.model.P0)
    # the next frames: the re-initialised track stays put, the Kalman-updated one drifts on
    for _ in range(3):
        out = tr.update(dets(ped(4, 10), emb=unit([[1, 0, 0, 0]])))
    assert abs(out[0].box[0] - 4.0) < 0.05


def test_recovery_only_for_confirmed_tracks_when_asked():
    cfg = get_preset("paper").replace(min_hits=3, association="two_step", output_initial_frames=False)
    e = unit([[1, 0, 0, 0]])
    for which, recovered in (("all", True), ("confirmed", False)):
        tr = Tracker(cfg.replace(recovery_tracks=which))
        tr.update(dets(ped(0, 10), emb=e))  # a 1-hit tentative track
        tr.update(dets(ped(4, 10), emb=e))
        assert (tr.ids.tolist() == [1]) is recovered
    tr = Tracker(cfg.replace(recovery_tracks="confirmed"))
    for _ in range(3):
        tr.update(dets(ped(0, 10), emb=e))
    tr.update(dets(ped(4, 10), emb=e))
    assert tr.ids.tolist() == [1] and tr.last_matches.stage.tolist() == [1]


def test_solve_gated_greedy_visits_only_feasible_pairs():
    from reidmot.tracking.association import solve_gated

    cost = np.array([[0.1, 0.2], [0.15, 0.9]])
    ok = np.array([[False, True], [True, True]])
    # ungated greedy would take (0, 0) first; gated it never sees it and takes (1, 0), then (0, 1)
    assert sorted(map(tuple, solve_gated(cost, ok, "greedy").pairs)) == [(0, 1), (1, 0)]
    rng = np.random.default_rng(5)
    for _ in range(100):  # with a cost bound as the feasibility, gated greedy equals AB3DMOT's greedy rule
        n, m = (int(v) for v in rng.integers(1, 6, 2))
        c = rng.uniform(0, 1, (n, m))
        gated, rule = solve_gated(c, c <= 0.5, "greedy"), solve(c, 0.5, "greedy")
        assert sorted(map(tuple, gated.pairs)) == sorted(map(tuple, rule.pairs))
