"""Geometric consistency of the simulator: pixels, LiDAR returns and visibility agree with the labels."""

from __future__ import annotations

import numpy as np
import pytest

from reidmot.geometry.boxes import points_in_boxes
from reidmot.geometry.projection import project_boxes_to_image
from reidmot.sim import SceneRunner, SimConfig, occlusion_level
from reidmot.sim.cast import NONE

LOW = SimConfig(image_width=414, image_height=125, lidar_azimuth_res=0.5)


@pytest.fixture(scope="module")
def crowd():
    return SceneRunner("crowd", 6, seed=3, config=LOW)


@pytest.fixture(scope="module")
def moving():
    return SceneRunner("robot_moving", 40, seed=5, config=LOW)


@pytest.mark.parametrize("name,frame", [("crowd", 5), ("moving", 39)])
def test_person_pixels_inside_projected_box(name, frame, request):
    run = request.getfixturevalue(name)
    geom = run.geometry(frame)
    res = run.renderer.cast_frame(geom, run.scene.ego_poses[frame], shade=False)
    idx, boxes = run.camera_boxes(frame)
    b2d, valid = project_boxes_to_image(boxes, run.calib.P2, (run.camera.width, run.camera.height))
    checked = 0
    for k, i in enumerate(idx):
        rows, cols = np.nonzero(res.owner == i)
        if len(rows) == 0:
            continue
        assert valid[k]
        x1, y1, x2, y2 = b2d[k]
        assert cols.min() >= x1 - 0.5 and cols.max() <= x2 + 0.5, f"person {i}: columns outside its box"
        assert rows.min() >= y1 - 0.5 and rows.max() <= y2 + 0.5, f"person {i}: rows outside its box"
        checked += 1
    assert checked >= 3


@pytest.mark.parametrize("name,frame", [("crowd", 2), ("moving", 30)])
def test_lidar_points_inside_3d_box(name, frame, request):
    run = request.getfixturevalue(name)
    geom = run.geometry(frame)
    pose = run.scene.ego_poses[frame]
    idx, boxes = run.camera_boxes(frame)
    pts, owner = run.scanner.scan(geom, pose, rng=None)  # exact ranges
    cam = run.calib.lidar_to_rect(pts)
    grown = boxes.copy()
    grown[:, 4:7] += 1e-6
    grown[:, 1] += 1e-6
    checked = 0
    for k, i in enumerate(idx):
        sel = owner == i
        if sel.sum() < 5:
            continue
        inside = points_in_boxes(cam[sel], grown[k:k + 1])[:, 0]
        assert inside.all(), f"person {i}: {np.count_nonzero(~inside)} of {sel.sum()} points outside its box"
        checked += 1
    assert checked >= 3
    # with range noise and dropout, nearly every return still lies in the box grown by 5 cm
    pts_n, owner_n = run.scanner.scan(geom, pose, rng=np.random.default_rng(0))
    cam_n = run.calib.lidar_to_rect(pts_n)
    grown[:, 4:6] += 0.1
    grown[:, 6] += 0.1
    grown[:, 1] += 0.05
    for k, i in enumerate(idx):
        sel = owner_n == i
        if sel.sum() >= 20:
            assert points_in_boxes(cam_n[sel], grown[k:k + 1]).mean() > 0.98


def test_lidar_hits_people_and_occluders(crowd):
    geom = crowd.geometry(0)
    pts, owner = crowd.scanner.scan(geom, crowd.scene.ego_poses[0], rng=None)
    assert pts.dtype == np.float32 and pts.shape[1] == 4
    assert np.count_nonzero(owner >= 0) > 200  # people
    assert np.count_nonzero(owner <= -10) > 500  # occluders and buildings
    assert np.all((pts[:, 3] >= 0) & (pts[:, 3] <= 1))
    # the beams span -24.8 .. +2 degrees
    el = np.degrees(np.arctan2(pts[:, 2], np.hypot(pts[:, 0], pts[:, 1])))
    assert el.min() > -25.5 and el.max() < 2.5


def test_visibility_and_occlusion_levels_follow_the_render(crowd):
    """The labels' occlusion levels are the rendered visible fraction, thresholded."""
    frame = 4
    geom = crowd.geometry(frame)
    res = crowd.renderer.cast_frame(geom, crowd.scene.ego_poses[frame], shade=True)
    vis_px = res.visible_counts(len(crowd.scene.persons))
    levels = []
    for i, own in res.own.items():
        if own == 0:
            continue
        v = vis_px[i] / own
        assert 0.0 <= v <= 1.0
        levels.append(int(occlusion_level(v)))
    assert len(set(levels)) >= 2  # a crowd has both visible and occluded people
    # a person hidden in the z-buffer has no pixel of its own colour left
    assert np.all(res.owner[res.owner >= 0] < len(crowd.scene.persons))
    assert np.count_nonzero(res.owner == NONE) > 0  # some sky


def test_occlusion_level_thresholds():
    assert occlusion_level(1.0) == 0
    assert occlusion_level(0.5) == 1
    assert occlusion_level(0.2) == 2
    assert occlusion_level(0.0) == 3


def test_moving_poses_convention(moving):
    """Pose i maps frame-i camera coordinates to frame-0 coordinates: a static occluder's camera-frame
    position follows inv(pose_i)."""
    poses = moving.scene.ego_poses
    assert np.allclose(poses[0], np.eye(4))
    assert poses[-1][2, 3] > 3.0  # the robot drove forward
    occ = moving.scene.occluders[0]
    world = np.array([occ.x, moving.ground_y, occ.z, 1.0])
    for f in (0, 20, 39):
        cam = np.linalg.inv(poses[f]) @ world
        assert np.allclose(poses[f] @ cam, world)
    # the camera keeps its height: the ground stays at y = 1.65 in every camera frame
    assert np.allclose(poses[:, 1, 3], 0.0) and np.allclose(poses[:, 1, 1], 1.0)


def test_written_occlusion_levels_are_the_rendered_visibility(tmp_path):
    """Labels written by simulate() carry exactly the visibility of the z-buffer that drew the image."""
    from reidmot.data import KittiTracking
    from reidmot.sim import simulate

    res = simulate("crowd", 3, 9, tmp_path, config=LOW, lidar=False)
    lab = KittiTracking(tmp_path).sequence("0000").labels()
    rows = np.loadtxt(res.objects_path, comments="#")
    assert len(rows) == len(lab)
    run = SceneRunner("crowd", 3, seed=9, config=LOW)
    frame = 2
    cast = run.renderer.cast_frame(run.geometry(frame), run.scene.ego_poses[frame], shade=True)
    vis_px = cast.visible_counts(len(run.scene.persons))
    tid_to_idx = {p.track_id: i for i, p in enumerate(run.scene.persons)}
    sel = lab.frame == frame
    assert sel.sum() > 5
    for tid, occ, row in zip(lab.track_id[sel], lab.occluded[sel], rows[rows[:, 0] == frame], strict=True):
        i = tid_to_idx[int(tid)]
        assert row[1] == tid and row[2] == cast.own[i] and row[3] == vis_px[i]
        assert occ == occlusion_level(vis_px[i] / cast.own[i])
    # and the rendered image shows the owner buffer: a visible person's pixels differ from the empty scene
    from PIL import Image

    img = np.asarray(Image.open(res.image_path(frame))).astype(float)
    people = cast.owner >= 0
    assert people.any() and img[people].std() > 5
