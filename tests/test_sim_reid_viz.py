"""ReID crop export (Market-1501 layout) and the visualisations."""

from __future__ import annotations

import json
import re

import numpy as np
import pytest

from reidmot.sim import SimConfig, export_reid_crops, simulate

NAME = re.compile(r"^(\d{4})_c(\d)s(\d+)_(\d{6})_(\d{2})\.jpg$")


@pytest.fixture(scope="module")
def sims(tmp_path_factory):
    root = tmp_path_factory.mktemp("reid")
    cfg = SimConfig(image_width=414, image_height=125, lidar_azimuth_res=1.0)
    a = simulate("long_occlusion", 60, 1, root, seq_name="0000", lidar=False, config=cfg)
    b = simulate("crossing", 12, 2, root, seq_name="0001", lidar=True, config=cfg)
    return root, a, b


def _parse(folder):
    out = []
    for p in sorted(folder.glob("*.jpg")):
        m = NAME.match(p.name)
        assert m, p.name
        out.append((int(m[1]), int(m[2]), int(m[3]), int(m[4])))
    return out


def test_market1501_layout(sims, tmp_path):
    root, a, b = sims
    counts = export_reid_crops(root, tmp_path / "market", min_height=16, stride=2)
    train = _parse(tmp_path / "market" / "bounding_box_train")
    query = _parse(tmp_path / "market" / "query")
    gallery = _parse(tmp_path / "market" / "bounding_box_test")
    assert counts["bounding_box_train"] == len(train) > 0 and len(query) > 0 and len(gallery) > 0
    assert {t[0] for t in train}.isdisjoint({q[0] for q in query} | {g[0] for g in gallery})
    assert {t[2] for t in train + query + gallery} <= {1, 2}
    # the standard protocol (ignore same id AND same camera) leaves a positive for every query
    for qid, qcam, qs, _f in query:
        assert any(g[0] == qid and not (g[1] == qcam and g[2] == qs) for g in gallery), (qid, qcam)
    from PIL import Image

    with Image.open(next((tmp_path / "market" / "query").glob("*.jpg"))) as im:
        assert im.size == (64, 128)
    ids = json.loads((tmp_path / "market" / "identities.json").read_text())["identities"]
    # look-alike pairs stay on one side of the split
    by_group = {}
    for i in ids:
        by_group.setdefault(i["group"], set()).add(i["split"])
    assert all(len(v) == 1 for v in by_group.values())


def test_export_from_a_result_is_deterministic(sims, tmp_path):
    _root, a, _b = sims
    c1 = export_reid_crops(a, tmp_path / "x", min_height=16)
    c2 = export_reid_crops([a], tmp_path / "y", min_height=16)
    assert c1 == c2
    names = sorted(p.name for p in (tmp_path / "x").rglob("*.jpg"))
    assert names == sorted(p.name for p in (tmp_path / "y").rglob("*.jpg"))


def test_tracking_video_and_bev_plot(sims, tmp_path):
    from reidmot.data import KittiTracking
    from reidmot.data.results import ResultRow, write_tracking_results
    from reidmot.viz import plot_bev_lidar, render_tracking_video

    root, _a, b = sims
    lab = KittiTracking(root).sequence("0001").labels()
    rows = [ResultRow(int(f), int(t) + 1, "Pedestrian", 0.0, b2, bx, 1.0)
            for f, t, b2, bx in zip(lab.frame, lab.track_id, lab.boxes2d, lab.boxes, strict=True)]
    res = write_tracking_results(tmp_path / "0001.txt", rows)
    gif = render_tracking_video(root / "training", "0001", res, tmp_path / "v.gif", max_frames=4)
    from PIL import Image

    with Image.open(gif) as im:
        assert im.n_frames == 4
        w, h = im.size
        assert w > h  # camera panel with the bird's-eye view beside it
    frame = np.asarray(Image.open(gif).convert("RGB"))
    assert frame.std() > 10
    png = plot_bev_lidar(root, "0001", 3, tmp_path / "bev.png", results_file=res)
    assert png.stat().st_size > 10_000
    mp4 = render_tracking_video(root, "0001", res, tmp_path / "v.mp4", max_frames=3)
    assert mp4.stat().st_size > 1000
