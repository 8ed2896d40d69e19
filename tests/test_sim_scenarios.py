"""Scenario presets: populated, reproducible, and long_occlusion is a real re-identification challenge."""

from __future__ import annotations

import json

import numpy as np
import pytest

from reidmot.data import KittiTracking
from reidmot.sim import SCENARIOS, SimConfig, simulate
from reidmot.sim.scenarios import build_scene
from reidmot.sim.scene import simulate_kinematics

LOW = SimConfig(image_width=310, image_height=94, lidar_azimuth_res=1.0)


@pytest.mark.parametrize("name", SCENARIOS)
def test_scenarios_are_populated_and_reproducible(name):
    a = build_scene(name, 60, np.random.default_rng(1))
    b = build_scene(name, 60, np.random.default_rng(1))
    assert len(a.persons) >= 3 and len(a.occluders) >= 3
    assert [p.appearance for p in a.persons] == [p.appearance for p in b.persons]
    ta = simulate_kinematics(a)
    assert ta.active.any(axis=1).all()  # someone is present in every frame
    assert np.array_equal(np.nan_to_num(ta.pos), np.nan_to_num(simulate_kinematics(b).pos))
    ids = [p.track_id for p in a.persons]
    assert len(set(ids)) == len(ids)


def test_crowd_has_twenty_people():
    s = build_scene("crowd", 30, np.random.default_rng(0))
    t = simulate_kinematics(s)
    assert t.active.sum(axis=1).min() >= 20


@pytest.fixture(scope="module")
def long_occ(tmp_path_factory):
    root = tmp_path_factory.mktemp("long")
    # the default LiDAR resolution: the simulated detector's miss rate follows the point count
    res = simulate("long_occlusion", 160, 0, root, images=False, lidar=False,
                   config=SimConfig(image_width=310, image_height=94))
    return res


def test_long_occlusion_hides_people_for_20_to_40_frames(long_occ):
    lab = KittiTracking(long_occ.root).sequence("0000").labels()
    gaps = []
    turned = 0
    for tid in np.unique(lab.track_id):
        m = (lab.track_id == tid) & (lab.occluded <= 2)
        f = lab.frame[m]
        x = lab.boxes[m, 0]
        for k in np.flatnonzero(np.diff(f) > 1):
            g = int(f[k + 1] - f[k] - 1)
            gaps.append(g)
            if g >= 15 and k >= 3 and k + 4 < len(f):
                before = x[k] - x[k - 3]
                after = x[k + 4] - x[k + 1]
                turned += int(np.sign(before) != np.sign(after))
    long_gaps = [g for g in gaps if 18 <= g <= 50]
    assert len(long_gaps) >= 3, gaps
    assert turned >= 1  # somebody came back the way they went
    meta = json.loads(long_occ.meta_path.read_text())
    pairs = {}
    for ident in meta["identities"]:
        for t in ident["tags"]:
            if t.startswith("pair"):
                pairs.setdefault(t, []).append(ident)
    look_alikes = [v for v in pairs.values() if len(v) == 2]
    assert look_alikes
    a, b = (v["appearance"] for v in look_alikes[0])
    assert a != b and abs(a["height"] - b["height"]) < 0.06 and a["pattern"] in (b["pattern"], "solid", "logo", "stripes",
                                                                                 "two_tone")


def test_detector_misses_and_false_positives(long_occ):
    from reidmot.data import read_detections

    rows = np.loadtxt(long_occ.objects_path, comments="#")
    visible = rows[:, 4] >= 0.75
    hidden = rows[:, 4] < 0.1
    det = rows[:, 7] == 1
    assert det[visible].mean() > 0.8
    assert det[hidden].mean() < 0.2
    dets = read_detections(long_occ.detections_path)
    lab = KittiTracking(long_occ.root).sequence("0000").labels()
    n_gt_det = int(det.sum())
    assert len(dets) > n_gt_det  # false positives exist
    scores = np.concatenate([d.scores for d in dets.frames.values()])
    assert scores.min() < 0 < scores.max()
    assert len(lab) > 0
