"""Real-data checks: the Torchreid OSNet x0.25 Market-1501 checkpoint on real KITTI and Market-1501 crops."""

from __future__ import annotations

import itertools

import numpy as np
import pytest

torch = pytest.importorskip("torch")

from reidmot.data import KittiTracking  # noqa: E402
from reidmot.data.kitti_reid import crops_from_boxes3d, read_image_rgb  # noqa: E402
from reidmot.data.market1501 import parse_market_name  # noqa: E402
from reidmot.eval.reid_metrics import evaluate_embeddings  # noqa: E402
from reidmot.reid import build_embedder  # noqa: E402

FRAMES = (2, 7, 12)


@pytest.fixture(scope="module")
def osnet_market(shared_data):
    return build_embedder("osnet_x0_25", weights=str(shared_data / "reid" / "weights" / "osnet_x0_25_market1501.pt"))


@pytest.fixture(scope="module")
def kitti_crops(kitti_root):
    """The 24 crops of sequence 0016, frames 2/7/12, cut from the **3D** ground-truth boxes projected by P2."""
    seq = KittiTracking(kitti_root).sequence("0016")
    lab = seq.labels().of_class("Pedestrian")
    P2 = seq.calibration().P2
    crops, frames, tids = [], [], []
    for f in FRAMES:
        rows = lab.in_frame(f)
        cs, _, valid = crops_from_boxes3d(read_image_rgb(seq.image_path(f)), rows.boxes, P2)
        assert valid.all()
        crops += cs
        frames += [f] * len(cs)
        tids += rows.track_id.tolist()
    assert len(crops) == 24 and sorted(set(tids)) == [5, 6, 7, 22, 23, 24, 25, 26]
    return crops, np.array(frames), np.array(tids)


def test_osnet_kitti_rank1_across_frames(osnet_market, kitti_crops):
    crops, frames, tids = kitti_crops
    emb = osnet_market.embed(crops)
    assert emb.shape == (24, 512)
    rank1 = {}
    for a, b in itertools.permutations(FRAMES, 2):  # every ordered frame pair: queries in a, gallery in b
        q, g = frames == a, frames == b
        best = (emb[q] @ emb[g].T).argmax(axis=1)
        rank1[(a, b)] = float(np.mean(tids[g][best] == tids[q]))
    assert min(rank1.values()) >= 0.875, rank1  # at most one of the 8 identities wrong on any frame pair
    # the same numbers through the Market protocol (frames as cameras): rank-1 over all queries
    m = evaluate_embeddings(emb, emb, tids, tids, frames, frames)
    assert m.rank(1) >= 0.85 and m.mAP > 0.8


def test_market_pair_of_identity_0001(osnet_market, shared_data, kitti_crops):
    paths = sorted((shared_data / "reid" / "market1501-sample" / "query").glob("*.jpg"))
    assert [parse_market_name(p) for p in paths] == [(1, 1), (1, 6)]
    m = osnet_market.embed([read_image_rgb(p) for p in paths])
    others = osnet_market.embed(kitti_crops[0])
    pair = float(m[0] @ m[1])
    assert pair > float((m @ others.T).max())
    assert pair > 0.6


def test_osnet_calibrated_threshold_below_paper_value(osnet_market, kitti_crops, shared_data, tmp_path):
    """Calibrated on a validation set disjoint from KITTI (procedural synthetic identities), OSNet x0.25 Market's
    threshold for a 1 % false-match rate is below the paper's 0.9, and it is what ``emb_threshold: auto`` uses."""
    import shutil

    from reidmot.data.market1501 import Market1501
    from reidmot.online.appearance import AppearanceSettings, resolve_emb_threshold
    from reidmot.reid.calibration import calibrate_embedder, write_calibration
    from reidmot.reid.synthetic import write_synthetic_market
    from reidmot.tracking.config import get_preset

    data = write_synthetic_market(tmp_path / "val", num_train_ids=10, num_test_ids=10, images_per_id=6, size=(64, 128))
    sp = Market1501(data).split()
    from reidmot.data.market1501 import ReIDSample

    samples = [ReIDSample(s.path, s.pid + 1000, s.camid) for s in sp.train] + sp.query + sp.gallery
    rec = calibrate_embedder(osnet_market, samples, 0.01)
    assert rec["num_identities"] == 20 and rec["false_match_rate_reached"] <= 0.01
    assert rec["threshold"] < 0.9, rec["threshold"]
    weights = tmp_path / "osnet_x0_25_market1501.pt"
    shutil.copy(shared_data / "reid" / "weights" / "osnet_x0_25_market1501.pt", weights)
    write_calibration(rec, "osnet_x0_25", str(weights), plot=False)
    cfg = resolve_emb_threshold(get_preset("paper_2_step").replace(emb_threshold="auto"),
                                AppearanceSettings(model="osnet_x0_25", weights=str(weights)))
    assert cfg.emb_threshold == rec["threshold"]
    # on the real KITTI crops, the calibrated threshold accepts more same-identity cross-frame pairs than 0.9
    crops, frames, tids = kitti_crops
    emb = osnet_market.embed(crops)
    S = emb @ emb.T
    cross = frames[:, None] != frames[None, :]
    same = S[cross & (tids[:, None] == tids[None, :])]
    assert np.mean(same >= rec["threshold"]) > np.mean(same >= 0.9)
