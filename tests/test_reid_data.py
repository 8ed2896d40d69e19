"""ReID dataset indexes (no torch): Market-1501 reader, identity folders, pseudo-cameras, KITTI-ReID, histograms."""

from __future__ import annotations

import numpy as np
import pytest
from PIL import Image

from reidmot.data.errors import DataFormatError
from reidmot.data.image_folder import ImageFolderReID, assign_pseudo_cameras, query_gallery_split
from reidmot.data.kitti_reid import (
    PEDESTRIAN_ASPECT,
    KittiReIDFilter,
    build_kitti_reid,
    crop_boxes,
    crops_from_boxes3d,
    iter_sequence_crops,
    kitti_pid,
    normalize_aspect,
    read_identities,
)
from reidmot.data.market1501 import Market1501, ReIDSample, parse_market_name
from reidmot.reid.embedder import ColorHistogramEmbedder, build_embedder
from reidmot.reid.synthetic import make_identity_crops, write_synthetic_market


def _img(path, color):
    path.parent.mkdir(parents=True, exist_ok=True)
    Image.fromarray(np.full((16, 8, 3), color, np.uint8)).save(path)


def test_market_names_and_protocol_ids(tmp_path):
    assert parse_market_name("0001_c1s1_000151_01.jpg") == (1, 1)
    assert parse_market_name("-1_c3s2_000101_04.jpg") == (-1, 3)
    assert parse_market_name("1502_c6s4_002302_00.png") == (1502, 6)
    with pytest.raises(DataFormatError, match="file name"):
        parse_market_name("cat.jpg")
    for name in ("0002_c1s1_000451_03.jpg", "0002_c2s1_000551_01.jpg", "0007_c1s1_000001_00.jpg"):
        _img(tmp_path / "bounding_box_train" / name, 10)
    _img(tmp_path / "bounding_box_train" / "-1_c1s1_000001_00.jpg", 10)  # junk never trained on
    for name in ("0003_c1s1_000001_00.jpg", "-1_c2s1_000001_00.jpg", "0000_c3s1_000001_00.jpg",
                 "0003_c2s1_000002_00.jpg"):
        _img(tmp_path / "bounding_box_test" / name, 20)
    _img(tmp_path / "query" / "0003_c1s1_000009_00.jpg", 30)
    sp = Market1501(tmp_path).split()
    assert sorted({s.pid for s in sp.train}) == [0, 1]  # relabelled 0002 -> 0, 0007 -> 1
    assert len(sp.train) == 3
    assert sorted(s.pid for s in sp.gallery) == [-1, 0, 3, 3]  # junk and distractor kept for the protocol
    assert [(s.pid, s.camid) for s in sp.query] == [(3, 1)]
    with pytest.raises(FileNotFoundError):
        Market1501(tmp_path / "nope")


def test_reads_simulator_style_folder(tmp_path):
    root = write_synthetic_market(tmp_path / "syn", num_train_ids=3, num_test_ids=2, images_per_id=4,
                                  size=(32, 16))
    sp = Market1501(root).split()
    assert sp.num_train_pids == 3 and len(sp.train) == 12
    assert {s.pid for s in sp.query} == {4, 5} and len(sp.query) == 4  # one per (id, camera)
    assert not {s.pid for s in sp.query} & {s.pid for s in sp.train}


def test_pseudo_cameras_and_split():
    samples = [ReIDSample(f"{p}_{i}", p, 0) for p in (1, 2) for i in range(6)] + [ReIDSample("3_0", 3, 0)]
    cams = assign_pseudo_cameras(samples, 2)
    assert [s.camid for s in cams if s.pid == 1] == [1, 1, 1, 2, 2, 2]
    q, g = query_gallery_split(cams)
    assert sorted((s.pid, s.camid) for s in q) == [(1, 1), (1, 2), (2, 1), (2, 2)]
    assert len(q) + len(g) == len(samples)
    assert any(s.pid == 3 for s in g) and not any(s.pid == 3 for s in q)  # single-camera ids: gallery only
    q2, g2 = query_gallery_split(assign_pseudo_cameras(samples[:3], 2))  # segments of 2 and 1 samples
    assert [(s.camid) for s in q2] == [1] and sorted(s.camid for s in g2) == [1, 2]


def test_image_folder_dataset(tmp_path):
    for ident in ("alice", "bob", "carol"):
        for i in range(4):
            _img(tmp_path / ident / f"{i:03d}.png", 40 * i)
    ds = ImageFolderReID(tmp_path)
    assert ds.identity_names == ["alice", "bob", "carol"]
    sp = ds.split(eval_fraction=0.34)
    assert sp.num_train_pids == 2 and {s.pid for s in sp.query} == {3}
    assert all(s.camid in (1, 2) for s in sp.query + sp.gallery)
    with pytest.raises(FileNotFoundError):
        ImageFolderReID(tmp_path / "alice")  # no identity sub-folders


def test_crop_boxes_and_aspect():
    img = np.arange(20 * 30 * 3, dtype=np.uint8).reshape(20, 30, 3)
    c = crop_boxes(img, [[2.4, 3.6, 10.2, 15.0], [-5, -5, 100, 100], [7, 7, 7.2, 7.1]])
    assert c[0].shape == (11, 8, 3) and np.array_equal(c[0], img[4:15, 2:10])
    assert c[1].shape == (20, 30, 3)
    assert c[2].shape[0] >= 1 and c[2].shape[1] >= 1
    b = normalize_aspect([[10, 0, 30, 100]], 0.4)
    assert np.allclose(b, [[0, 0, 40, 100]])
    assert np.allclose(normalize_aspect([[1, 2, 3, 4]], None), [[1, 2, 3, 4]])
    with pytest.raises(ValueError):
        crop_boxes(img, [[np.nan, 0, 1, 1]])


def test_kitti_reid_crops_from_projected_3d_boxes(kitti_root):
    filt = KittiReIDFilter(min_height=0, max_occlusion=3, max_truncation=1.0)
    crops = list(iter_sequence_crops(kitti_root, "0016", frames=[2, 7, 12], filt=filt))
    assert len(crops) == 24
    assert {c.track_id for c in crops} == {5, 6, 7, 22, 23, 24, 25, 26}
    assert all(c.pid == kitti_pid("0016", c.track_id) for c in crops)
    for c in crops:
        h, w = c.image.shape[:2]
        assert abs(w / h - PEDESTRIAN_ASPECT) < 0.05 and h > 50
    strict = list(iter_sequence_crops(kitti_root, "0016", frames=[2, 7, 12]))
    assert 0 < len(strict) < 24  # default filters drop the occluded/small ones
    from reidmot.data import KittiTracking
    from reidmot.data.kitti_reid import read_image_rgb

    seq = KittiTracking(kitti_root).sequence("0016")
    lab = seq.labels().of_class("Pedestrian").in_frame(7)
    cs, b2d, valid = crops_from_boxes3d(read_image_rgb(seq.image_path(7)), lab.boxes, seq.calibration().P2)
    assert valid.all() and len(cs) == len(lab) and b2d.shape == (len(lab), 4)


def test_build_kitti_reid_writes_market_layout(kitti_root, tmp_path):
    filt = KittiReIDFilter(min_height=0, max_occlusion=3, max_truncation=1.0)
    counts = build_kitti_reid(kitti_root, tmp_path / "kr", train_sequences=["0001"], eval_sequences=["0016"],
                              filt=filt, progress=False)
    assert counts["bounding_box_train"] == 0  # sequence 0001 has no pedestrians in its 3 frames
    # 8 ids x 3 crops: pseudo-camera 1 = 2 crops (one is a query), pseudo-camera 2 = 1 crop (gallery only)
    assert counts["query"] == 8 and counts["bounding_box_test"] == 16
    sp = Market1501(tmp_path / "kr").split()
    assert {s.pid for s in sp.query} == {kitti_pid("0016", t) for t in (5, 6, 7, 22, 23, 24, 25, 26)}
    ids = read_identities(tmp_path / "kr" / "identities.csv")
    assert ids[kitti_pid("0016", 5)] == ("0016", 5)


def test_color_histogram_embedder():
    emb = ColorHistogramEmbedder()
    crops, pids, _ = make_identity_crops(4, 3, seed=1, size=(48, 24))
    e = emb.embed(crops)
    assert e.shape == (12, 256) and e.dtype == np.float32
    assert np.allclose(np.linalg.norm(e, axis=1), 1.0, atol=1e-5)
    assert np.array_equal(e, emb.embed(crops))  # deterministic
    assert emb.embed([]).shape == (0, 256)
    assert build_embedder("color_histogram").embedding_dim == 256
    with pytest.raises(ValueError, match="uint8"):
        emb.embed([np.zeros((4, 4, 3), np.float32)])
    with pytest.raises(ValueError, match="H, W, 3"):
        emb.embed([np.zeros((4, 4), np.uint8)])


def test_reads_the_simulators_reid_export(tmp_path):
    """The simulator's Market-style crops (reidmot.sim.export_reid_crops) are read by Market1501."""
    sim = pytest.importorskip("reidmot.sim")
    from reidmot.sim.simulate import SimConfig

    res = sim.simulate("crowd", 20, 1, tmp_path / "sim", images=True, lidar=False,
                       config=SimConfig(image_width=621, image_height=188))
    counts = sim.export_reid_crops(res, tmp_path / "reid", min_height=20, stride=2)
    sp = Market1501(tmp_path / "reid").split()
    assert len(sp.train) == counts["bounding_box_train"] > 0
    assert len(sp.query) == counts["query"] > 0 and len(sp.gallery) == counts["bounding_box_test"]
    assert not {s.pid for s in sp.query} & {s.pid for s in Market1501(tmp_path / "reid")._folder("bounding_box_train")}
    e = ColorHistogramEmbedder()
    from reidmot.data.kitti_reid import read_image_rgb
    from reidmot.eval.reid_metrics import evaluate_embeddings

    q = e.embed([read_image_rgb(s.path) for s in sp.query])
    g = e.embed([read_image_rgb(s.path) for s in sp.gallery])
    m = evaluate_embeddings(q, g, [s.pid for s in sp.query], [s.pid for s in sp.gallery],
                            [s.camid for s in sp.query], [s.camid for s in sp.gallery])
    assert m.num_valid_queries > 0 and 0 < m.mAP <= 1
