"""Embeddings on demand (issue 20): the tracker asks for the embeddings it needs, in one batch per frame."""

from __future__ import annotations

import hashlib

import numpy as np
import pytest

from reidmot.data.detections import Detections3D
from reidmot.tracking.config import TrackerConfig, get_preset
from reidmot.tracking.embeddings import PRIORITY_ASSOCIATION, PRIORITY_BIRTH, PRIORITY_PERIODIC, FrameEmbeddings
from reidmot.tracking.multiclass import build_tracker
from reidmot.tracking.tracker import Tracker


def people(positions, dim=8, ids=None, scores=None, noise=0.0, rng=None):
    """One frame: a pedestrian box at each (x, z), with an identity embedding (unit vector ``ids[i]``)."""
    pos = np.asarray(positions, dtype=float).reshape(-1, 2)
    n = len(pos)
    boxes = np.column_stack([pos[:, 0], np.full(n, 1.6), pos[:, 1], np.zeros(n), np.full(n, 0.8), np.full(n, 0.6),
                             np.full(n, 1.7)])
    ids = np.arange(n) if ids is None else np.asarray(ids)
    emb = np.zeros((n, dim), dtype=np.float32)
    emb[np.arange(n), ids % dim] = 1.0
    if noise and n:
        emb += noise * rng.standard_normal(emb.shape).astype(np.float32)
        emb /= np.linalg.norm(emb, axis=1, keepdims=True)
    return Detections3D(boxes, scores=np.full(n, 3.0) if scores is None else np.asarray(scores, float),
                        embeddings=emb)


def crowd_sequence(frames=60, walkers=9, seed=0):
    """Walkers on crossing straight lines, some hidden for a few frames, noisy identity embeddings."""
    rng = np.random.default_rng(seed)
    start = np.column_stack([rng.uniform(-6, 6, walkers), rng.uniform(6, 20, walkers)])
    vel = rng.uniform(-0.12, 0.12, (walkers, 2))
    hidden = {int(w): set(range(int(a), int(a) + int(k))) for w, a, k in
              zip(rng.choice(walkers, walkers // 2, replace=False), rng.integers(5, frames - 10, walkers // 2),
                  rng.integers(2, 8, walkers // 2), strict=True)}
    seq = []
    for f in range(frames):
        vis = [w for w in range(walkers) if f not in hidden.get(w, ())]
        pos = start[vis] + f * vel[vis] + 0.25 * rng.standard_normal((len(vis), 2))
        seq.append(people(pos, dim=16, ids=np.array(vis), noise=0.15, rng=rng,
                          scores=rng.uniform(0.5, 6.0, len(vis))))
    return seq


def strip(d: Detections3D) -> tuple[Detections3D, np.ndarray]:
    rows = d.embeddings
    return Detections3D(d.boxes, scores=d.scores), rows


def run(cfg, seq, mode="precomputed", log=None, **kw):
    """Track ``seq``: embeddings attached (``precomputed``) or through an ``embed`` callable (``callable``)."""
    tracker = Tracker(cfg, **kw)
    out = []
    for f, d in enumerate(seq):
        if mode == "precomputed":
            tracks = tracker.update(d)
        else:
            dets, rows = strip(d)

            def embed(idx, _rows=rows, _f=f):
                if log is not None:
                    log.append((_f, np.asarray(idx).tolist()))
                return _rows[np.asarray(idx)]

            tracks = tracker.update(dets, embed=embed)
        out.append([(t.track_id, t.state, t.box.round(6).tolist()) for t in tracks])
    return out, tracker


def digest(out) -> str:
    return hashlib.sha256(repr(out).encode()).hexdigest()[:16]


CONFIGS = {
    "two_step_cma": get_preset("paper_2_step"),
    "two_step_window": get_preset("paper_window_10"),
    "wsum_cma": get_preset("paper_w_sum"),
    "emb_cma": get_preset("paper_2d_emb"),
}
#: the tracks of crowd_sequence() under each configuration, produced by the tracker BEFORE issue 20 (commit
#: df4d5fa, embeddings attached to the detections); the policy "every detection" must reproduce them
BEFORE_ISSUE_20 = {"two_step_cma": "69c0ae5d68ec19f7", "two_step_window": "26ab527a786ecaa9",
                   "wsum_cma": "bbc8394ef0c957ff", "emb_cma": "056c3f035277e509"}


@pytest.mark.parametrize("name", sorted(CONFIGS))
def test_every_detection_reproduces_the_tracker_before_issue_20(name):
    seq = crowd_sequence()
    cfg = CONFIGS[name].replace(emb_threshold=0.7)
    pre, _ = run(cfg, seq, "precomputed")
    via, tracker = run(cfg, seq, "callable")
    assert via == pre  # the same whether the embeddings come attached or from the embed callable
    assert digest(pre) == BEFORE_ISSUE_20[name]
    st = tracker.embed_stats
    assert st["crops"] == st["detections"] == sum(len(d) for d in seq[1:]) + len(seq[0])
    assert st["batches"] == st["frames"]  # one batch per frame with detections


def test_on_demand_asks_once_per_frame_and_only_for_what_it_uses():
    seq = crowd_sequence()
    cfg = CONFIGS["two_step_cma"].replace(emb_threshold=0.7, embed_policy="on_demand", embed_refresh_every=5)
    log = []
    _, tracker = run(cfg, seq, "callable", log=log)
    frames = [f for f, _ in log]
    assert len(frames) == len(set(frames))  # never two batches in a frame
    st = tracker.embed_stats
    assert 0 < st["crops"] < 0.7 * st["detections"]
    assert set(st["by_priority"]) <= {"association", "birth", "no_template", "returning", "near", "periodic"}
    assert st["by_priority"].get("association", 0) > 0 and st["by_priority"].get("periodic", 0) > 0


def test_periodic_refresh_of_isolated_tracks_every_k_frames():
    # two people 6 m apart walking steadily: after their births, each is embedded every 5th frame only
    cfg = get_preset("paper_2_step").replace(embed_policy="on_demand", embed_refresh_every=5, embed_refresh_near=1.0)
    seq = [people([[-3 + 0.05 * f, 10], [3 + 0.05 * f, 10]]) for f in range(16)]
    log = []
    _, tracker = run(cfg, seq, "callable", log=log)
    per_frame = dict((f, len(i)) for f, i in log)
    assert [per_frame.get(f, 0) for f in range(16)] == [2, 0, 0, 0, 0, 2, 0, 0, 0, 0, 2, 0, 0, 0, 0, 2]
    assert tracker.embed_stats["by_priority"] == {"birth": 2, "periodic": 6}


def test_tracks_near_each_other_are_refreshed_every_frame():
    cfg = get_preset("paper_2_step").replace(embed_policy="on_demand", embed_refresh_every=50, embed_refresh_near=1.0)
    seq = [people([[-0.3 + 0.05 * f, 10], [0.4 + 0.05 * f, 10]]) for f in range(8)]  # 0.7 m apart
    log = []
    run(cfg, seq, "callable", log=log)
    assert [len(i) for _, i in log] == [2] * 8
    far = cfg.replace(embed_refresh_near=0.5)  # 0.7 m is not near under a 0.5 m radius
    log = []
    run(far, seq, "callable", log=log)
    assert [f for f, _ in log] == [0]


def test_a_track_is_refreshed_when_another_detection_comes_near():
    cfg = get_preset("paper_2_step").replace(embed_policy="on_demand", embed_refresh_every=50, embed_refresh_near=1.0)
    seq = [people([[0.05 * f, 10]]) for f in range(3)] + [people([[0.15, 10], [0.75, 10]])]  # a newcomer 0.6 m away
    log = []
    _, tracker = run(cfg, seq, "callable", log=log)
    assert log == [(0, [0]), (3, [0, 1])]  # the track's own detection too, not only the newcomer's birth
    assert tracker.embed_stats["by_priority"] == {"birth": 2, "near": 1}


def test_leftovers_are_compared_only_with_tracks_that_have_a_template():
    cfg = get_preset("paper_2_step").replace(embed_policy="on_demand", embed_refresh_every=50, min_hits=1)
    tracker = Tracker(cfg)
    d0, _ = strip(people([[0.0, 10]]))
    tracker.update(d0, embed=lambda idx: np.full((len(idx), 8), np.nan, np.float32))  # no usable crop: no template
    d1, rows = strip(people([[2.0, 10]]))  # jumps: a leftover detection and a leftover track without a template
    tracker.update(d1, embed=lambda idx: rows[np.asarray(idx)])
    assert tracker.embed_stats["by_priority"] == {"birth": 2}  # asked as a birth only, never for association


def test_a_track_back_from_coasting_is_refreshed():
    cfg = get_preset("paper_2_step").replace(embed_policy="on_demand", embed_refresh_every=50, embed_refresh_near=None)
    seq = [people([[0.05 * f, 10]]) if f != 4 else people(np.zeros((0, 2))) for f in range(9)]
    log = []
    _, tracker = run(cfg, seq, "callable", log=log)
    assert [f for f, _ in log] == [0, 5]  # its birth, and its first frame after a missed one
    assert tracker.embed_stats["by_priority"] == {"birth": 1, "returning": 1}


def test_appearance_round_gets_its_leftovers_and_recovers_the_identity():
    # a person jumps 2 m (no geometric overlap with the prediction): only the appearance round can keep the ID
    cfg = get_preset("paper_2_step").replace(embed_policy="on_demand", embed_refresh_every=50, min_hits=1)
    seq = [people([[0.0, 10]]), people([[0.0, 10]]), people([[2.0, 10]])]
    log = []
    out, tracker = run(cfg, seq, "callable", log=log)
    assert log[-1] == (2, [0]) and tracker.embed_stats["by_priority"]["association"] == 1
    assert [t[0] for t in out[2]] == [1]  # the same track, matched by appearance
    base, _ = run(cfg.replace(embed_policy="all"), seq, "callable")
    assert [t[0] for t in base[2]] == [1]


def test_the_budget_serves_the_highest_priority_then_the_highest_score():
    fe = FrameEmbeddings(5, np.eye(5, dtype=np.float32), scores=np.array([1.0, 5.0, 3.0, 4.0, 2.0]), max_crops=3)
    fe.request([0, 1, 2], PRIORITY_PERIODIC)
    fe.request([3, 4], PRIORITY_BIRTH)
    fe.request([0], PRIORITY_ASSOCIATION)  # its best priority counts
    fe.resolve()
    assert fe.embedded.tolist() == [True, False, False, True, True]  # 0 (association), 3, 4 (births); no periodic
    assert fe.over_budget == 2 and fe.crops == 3 and fe.batches == 1
    assert np.isnan(fe.get([1])).all() and fe.batches == 1  # over budget: no second batch is made
    unbounded = FrameEmbeddings(3, np.eye(3, dtype=np.float32))
    unbounded.request([0], PRIORITY_BIRTH)
    unbounded.resolve()
    assert unbounded.get([2])[0, 2] == 1.0 and unbounded.batches == 2  # a late request is a second, counted batch


def test_tracker_budget_and_tracks_without_a_template_are_asked_for_next():
    cfg = get_preset("paper_2_step").replace(embed_policy="on_demand", embed_refresh_every=50, embed_refresh_near=None,
                                             embed_max_crops=1)
    seq = [people([[-4, 10], [0, 10], [4, 10]], scores=[1.0, 4.0, 2.0])] * 3
    log = []
    _, tracker = run(cfg, seq, "callable", log=log)
    assert log == [(0, [1]), (1, [2]), (2, [0])]  # births by score, then the tracks still without a template
    assert tracker.embed_stats["over_budget"] == 3
    assert tracker.embed_stats["by_priority"] == {"birth": 1, "no_template": 2}


def test_wsum_on_demand_skips_far_detections_that_cannot_start_a_track():
    cfg = get_preset("paper_w_sum").replace(embed_policy="on_demand", birth_min_score=2.0)
    seq = [people([[0, 10]]), people([[0.05, 10], [8, 10]], scores=[3.0, 1.0])]
    log = []
    run(cfg, seq, "callable", log=log)
    assert log == [(0, [0]), (1, [0])]  # the far, low-score detection is never cut or embedded


def test_multiclass_maps_each_class_to_the_frames_indices():
    cfg = get_preset("default").replace(association="two_step", embed_policy="all", box2d_source="detection",
                                        output_min_score=None)
    tracker = build_tracker(cfg, ("Car", "Pedestrian"))
    d = people([[0, 10], [3, 10], [6, 10]])
    dets = Detections3D(d.boxes, scores=d.scores, labels=np.array(["Pedestrian", "Car", "Pedestrian"], dtype=object))
    asked = []

    def embed(idx):
        asked.append(np.asarray(idx).tolist())
        return d.embeddings[np.asarray(idx)]

    tracker.update(dets, embed=embed)
    assert asked == [[0, 2]]  # only the pedestrians (appearance is off for cars), as indices of the whole frame
    assert tracker.last_frame_crops == 2


def test_embedding_consumers_can_ask_in_the_same_batch():
    cfg = get_preset("paper_2_step").replace(embed_policy="on_demand", embed_refresh_every=50)
    tracker = Tracker(cfg)
    seen = []

    def consumer(trk, fe, matches):
        seen.append(matches is None)
        fe.request(np.arange(fe.n), 5)

    tracker.embedding_consumers.append(consumer)
    for f in range(3):
        d, rows = strip(people([[-3 + 0.05 * f, 10], [3 + 0.05 * f, 10]]))
        tracker.update(d, embed=lambda idx, _r=rows: _r[np.asarray(idx)])
        assert tracker.frame_embeddings.crops == 2 and tracker.frame_embeddings.batches == 1
    assert seen == [False, False, False]  # on demand: asked after the (geometric round's) matches are known
    seen.clear()
    every = Tracker(cfg.replace(embed_policy="all"))
    every.embedding_consumers.append(consumer)
    every.update(d, embed=lambda idx, _r=rows: _r[np.asarray(idx)])
    assert seen == [True]  # every detection: asked before the association


def test_late_fields_are_left_out_of_to_dict_at_their_defaults():
    base = get_preset("paper_2_step")
    assert "embed_policy" not in base.to_dict()  # existing results folders, resume digests and study keys hold
    cfg = base.replace(embed_policy="on_demand", embed_max_crops=8)
    d = cfg.to_dict()
    assert d["embed_policy"] == "on_demand" and d["embed_max_crops"] == 8
    assert TrackerConfig.from_dict(d) == cfg
    for bad in ({"embed_policy": "some"}, {"embed_refresh_every": 0}, {"embed_refresh_near": 0.0},
                {"embed_max_crops": -1}):
        with pytest.raises(ValueError, match=next(iter(bad))):
            base.replace(**bad)


class StripeEmbedder:
    """Torch-free embedder: the mean colour of the crop (so people in different shirts differ); counts batches."""

    name, backend, embedding_dim, batch_size, trained = "stripe", "numpy", 3, 8, True

    def __init__(self):
        self.batches = []

    def embed(self, crops):
        self.batches.append(len(crops))
        out = np.array([c.reshape(-1, 3).mean(axis=0) + 1.0 for c in crops], dtype=np.float32).reshape(-1, 3)
        return out / np.linalg.norm(out, axis=1, keepdims=True)


def _pipeline_frames(n=12):
    from reidmot.online.pipeline import SensorFrame

    frames = []
    for f in range(n):
        d = people([[-3 + 0.05 * f, 10], [0 + 0.05 * f, 10], [3 + 0.05 * f, 10]])
        image = np.zeros((375, 1242, 3), dtype=np.uint8)
        for i, colour in enumerate(([200, 30, 30], [30, 200, 30], [30, 30, 200])):
            image[:, 300 + 300 * i: 340 + 300 * i] = colour
        frames.append(SensorFrame(stamp=0.1 * f, detections=Detections3D(d.boxes, scores=d.scores), image=image))
    return frames


P2 = np.array([[700.0, 0.0, 620.0, 0.0], [0.0, 700.0, 180.0, 0.0], [0.0, 0.0, 1.0, 0.0]])


def test_pipeline_embeds_in_one_batch_per_frame_what_the_tracker_asks_for():
    from reidmot.geometry.frames import Calibration
    from reidmot.online.appearance import embed_frame
    from reidmot.online.pipeline import Pipeline

    frames = _pipeline_frames()
    every = StripeEmbedder()
    pipe = Pipeline(get_preset("paper_2_step"), calib=Calibration(P2=P2), image_size=(1242, 375), embedder=every)
    res_all = [pipe.step(fr) for fr in frames]
    assert every.batches == [3] * len(frames) and [r.crops for r in res_all] == [3] * len(frames)
    # the same tracks as the tracker fed every detection's embedding up front (the pipeline before issue 20)
    ref = Tracker(get_preset("paper_2_step"))
    for fr, r in zip(frames, res_all, strict=True):
        rows, *_ = embed_frame(StripeEmbedder(), fr.image, fr.detections.boxes, P2, pipe.appearance)
        d = fr.detections
        tracks = ref.update(Detections3D(d.boxes, scores=d.scores, embeddings=rows))
        assert [(t.track_id, t.box.tolist()) for t in tracks] == [(t.track_id, t.box.tolist()) for t in r.tracks]
        assert np.array_equal(r.detections.embeddings, rows)

    lazy = StripeEmbedder()
    cfg = get_preset("paper_2_step").replace(embed_policy="on_demand", embed_refresh_every=4, embed_refresh_near=None)
    pipe = Pipeline(cfg, calib=Calibration(P2=P2), image_size=(1242, 375), embedder=lazy)
    res = [pipe.step(fr) for fr in frames]
    assert lazy.batches == [3, 3, 3]  # births at frame 0, then a periodic refresh of all three every 4 frames
    assert [r.crops for r in res] == [3, 0, 0, 0, 3, 0, 0, 0, 3, 0, 0, 0]
    assert pipe.info["crops_embedded"] == 9 and pipe.info["crops_not_requested"] == 27
    assert np.isnan(res[1].detections.embeddings if res[1].detections.embeddings is not None else np.nan).all()
    assert [t.track_id for t in res[-1].tracks] == [t.track_id for t in res_all[-1].tracks]


def test_pipeline_milliseconds_budget_becomes_a_crop_budget():
    from reidmot.geometry.frames import Calibration
    from reidmot.online.pipeline import Pipeline

    emb = StripeEmbedder()
    pipe = Pipeline(get_preset("paper_2_step"), calib=Calibration(P2=P2), image_size=(1242, 375), embedder=emb,
                    embed_budget_ms=2.0)
    pipe._seconds_per_crop = 0.001  # 1 ms per crop, as if measured by warm_up(): 2 crops fit
    res = pipe.step(_pipeline_frames(1)[0])
    assert emb.batches == [2] and res.crops == 2
    pipe._seconds_per_crop = 1.0  # one slow frame: still one crop, so the running mean is measured again
    res = pipe.step(_pipeline_frames(2)[1])
    assert emb.batches == [2, 1] and res.crops == 1 and pipe._seconds_per_crop < 1.0


def test_periodic_refreshes_over_budget_go_oldest_first():
    fe = FrameEmbeddings(3, np.eye(3, dtype=np.float32), scores=np.array([9.0, 1.0, 5.0]), max_crops=1)
    fe.request([0, 1, 2], PRIORITY_PERIODIC, rank=[2, 7, 3])  # frames since each track's last embedding
    fe.resolve()
    assert fe.embedded.tolist() == [False, True, False]
    # the tracker spreads the refreshes of tracks born together over the frames the budget allows
    cfg = get_preset("paper_2_step").replace(embed_policy="on_demand", embed_refresh_every=3, embed_refresh_near=None,
                                             embed_max_crops=2)
    seq = [people([[-4 + 0.05 * f, 10], [0 + 0.05 * f, 10], [4 + 0.05 * f, 10]], scores=[3.0, 2.0, 1.0])
           for f in range(8)]
    log = []
    run(cfg, seq, "callable", log=log)
    assert log == [(0, [0, 1]), (1, [2]), (3, [0, 1]), (4, [2]), (6, [0, 1]), (7, [2])]


def test_consumers_are_asked_once_per_frame_even_when_nothing_is_embedded():
    cfg = get_preset("paper_2_step").replace(embed_policy="on_demand", embed_refresh_every=50, embed_refresh_near=None)
    tracker = Tracker(cfg)
    calls = []
    tracker.embedding_consumers.append(lambda trk, fe, matches: calls.append(trk.frame_count))
    for f in range(4):
        d, rows = strip(people([[0.05 * f, 10]]))
        tracker.update(d, embed=lambda idx, _r=rows: _r[np.asarray(idx)])
    assert calls == [1, 2, 3, 4] and tracker.embed_stats["crops"] == 1  # frames 2–4 embed nothing


def test_ambiguity_only_two_step_on_demand_gets_its_embeddings():
    """appearance_when_ambiguous consults appearance inside the geometric stage, before the on-demand hook of
    ``two_step`` would run: on demand it is asked for before association, and tracks as with every detection."""
    cfg = get_preset("paper_2_step").replace(appearance_when_ambiguous=True)
    seq = crowd_sequence(frames=40)
    every, _ = run(cfg, seq, mode="callable")
    on_demand, tracker = run(cfg.replace(embed_policy="on_demand"), seq, mode="callable")
    assert tracker.embed_stats["embedded"] == tracker.embed_stats["detections"]
    assert digest(on_demand) == digest(every)
