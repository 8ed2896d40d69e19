"""Parity with OpenPCDet's KITTI pipeline: its field-of-view point filter and its float32 NMS overlap.

Every expected value below is worked out by hand from the formulas (see the comments), not recorded
from reidmot's own output.
"""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from reidmot.detection.checkpoint import config_from_checkpoint
from reidmot.detection.config import PointPillarsConfig
from reidmot.detection.detector import fov_mask
from reidmot.detection.nms import nms_rotated_bev, rotated_bev_iou
from reidmot.geometry.frames import Calibration

pytest.importorskip("numba")

# P2 with a large offset along the optical axis (KITTI's is 2.7 mm) so that the two rules differ visibly
P2 = np.array([[700.0, 0.0, 600.0, 40.0], [0.0, 700.0, 180.0, 0.0], [0.0, 0.0, 1.0, 0.1]])
TR = np.array([[0.0, -1.0, 0.0, 0.0], [0.0, 0.0, -1.0, 0.0], [1.0, 0.0, 0.0, 0.0]])  # lidar (x fwd, y left, z up)
SIZE = (1200, 375)


def lidar(rect_xyz):
    """Rectified camera point (x, y, z) → LiDAR point (z, -x, -y) for TR."""
    x, y, z = rect_xyz
    return [z, -x, -y, 0.5]


def test_fov_filter_divides_by_the_rectified_z_like_openpcdet():
    calib = Calibration(P2=P2, Tr_velo_to_cam=TR)
    pts = np.array([
        # u = (700 x + 600 z + 40) / z: x = 5965/700, z = 10 → 12005 / 10 = 1200.5 ≥ 1200: outside;
        # exact u = 12005 / (10 + 0.1) = 1188.6: inside
        lidar((5965 / 700, 0.0, 10.0)),
        # z = -0.05: OpenPCDet's depth q[2] - P2[2, 3] = -0.05 < 0: outside; exact depth 0.05,
        # u = (600·(-0.05) + 40) / 0.05 = 200, v = (700·0.02 + 180·(-0.05)) / 0.05 = 100: inside
        lidar((0.0, 0.02, -0.05)),
        lidar((0.0, 0.0, 10.0)),  # u = 604, v = 180 under both rules: inside
        lidar((0.0, 0.0, -5.0)),  # behind the camera under both: outside
    ], dtype=np.float32)
    assert fov_mask(pts, calib, SIZE).tolist() == [False, False, True, False]
    uv, depth = calib.rect_to_image(calib.lidar_to_rect(pts))  # the exact projection, kept elsewhere
    exact = (uv[:, 0] >= 0) & (uv[:, 0] < SIZE[0]) & (uv[:, 1] >= 0) & (uv[:, 1] < SIZE[1]) & (depth >= 0)
    assert exact.tolist() == [True, True, True, False]
    assert uv[0, 0] == pytest.approx(12005 / 10.1)


# --------------------------------------------------------------------------- NMS overlap
def test_openpcdet_overlap_counts_corners_within_one_centimetre():
    # 2 m × 1 m boxes side by side with a 5 mm gap: exact IoU 0. OpenPCDet: every corner of each box is
    # within 1 cm of the other (|u| = 1 < 1.01, |v| = 0.505 < 0.51), no edges cross properly, so the
    # polygon is the 2 m × 5 mm gap: 0.01 m² / (2 + 2 - 0.01) = 0.0025063
    a = [0.0, 0.0, 0.0, 2.0, 1.0, 1.0, 0.0]
    b = [0.0, 1.005, 0.0, 2.0, 1.0, 1.0, 0.0]
    assert rotated_bev_iou([a], [b], overlap="exact")[0, 0] == pytest.approx(0.0, abs=1e-9)
    assert rotated_bev_iou([a], [b], overlap="openpcdet")[0, 0] == pytest.approx(0.01 / 3.99, abs=1e-6)
    # a corner 5 mm outside the other box, nothing else: a single vertex, area 0 (a 45° diamond whose
    # left corner is at x = 1.005, the right edge of a 2 m square at x = 1)
    diamond = [1.005 + np.sqrt(2), 0.0, 0.0, 2.0, 2.0, 1.0, np.pi / 4]
    square = [0.0, 0.0, 0.0, 2.0, 2.0, 1.0, 0.0]
    assert rotated_bev_iou([square], [diamond], overlap="openpcdet")[0, 0] == pytest.approx(0.0, abs=1e-7)


def test_openpcdet_overlap_on_ordinary_cases():
    square = [1.0, 2.0, 0.0, 2.0, 2.0, 1.0, 0.0]
    turned = [1.0, 2.0, 0.0, 2.0, 2.0, 1.0, np.pi / 4]
    # identical: 8 coincident corner vertices, area 4: IoU 1
    # turned by 45° about the same centre: the regular octagon 4 · 2(√2 - 1) = 3.3137 m², IoU √2 / 2
    # half overlap along x (shift 1 m): 2 m², IoU 2 / 6
    half = [2.0, 2.0, 0.0, 2.0, 2.0, 1.0, 0.0]
    got = rotated_bev_iou([square], [square, turned, half], overlap="openpcdet")[0]
    np.testing.assert_allclose(got, [1.0, np.sqrt(0.5), 1 / 3], atol=2e-6)
    with pytest.raises(ValueError, match="overlap"):
        rotated_bev_iou([square], [square], overlap="fast")


def test_nms_suppresses_a_neighbour_within_one_centimetre_only_in_openpcdet_mode():
    # 4 m × 0.2 m boxes with an 8 mm gap: OpenPCDet's overlap is the 4 m × 8 mm gap,
    # 0.032 / (0.8 + 0.8 - 0.032) = 0.020408 > 0.01, so the second box is suppressed; exact IoU 0 keeps it
    a = [0.0, 0.0, 0.0, 4.0, 0.2, 1.0, 0.0]
    b = [0.0, 0.208, 0.0, 4.0, 0.2, 1.0, 0.0]
    assert rotated_bev_iou([a], [b], overlap="openpcdet")[0, 0] == pytest.approx(0.032 / 1.568, abs=1e-6)
    assert nms_rotated_bev([a, b], [0.9, 0.8], 0.01, overlap="openpcdet").tolist() == [0]
    assert nms_rotated_bev([a, b], [0.9, 0.8], 0.01, overlap="exact").tolist() == [0, 1]
    assert nms_rotated_bev([a, b], [0.8, 0.9], 0.01, overlap="openpcdet").tolist() == [1]
    # 3 cm apart: outside the margin, both kept in either mode
    far = [0.0, 0.23, 0.0, 4.0, 0.2, 1.0, 0.0]
    assert nms_rotated_bev([a, far], [0.9, 0.8], 0.01, overlap="openpcdet").tolist() == [0, 1]


box = st.tuples(st.floats(-3, 3), st.floats(-3, 3), st.just(0.0), st.floats(0.3, 3), st.floats(0.3, 3),
                st.just(1.0), st.floats(-4, 4))


@settings(max_examples=60, deadline=None)
@given(st.lists(box, min_size=1, max_size=4), st.lists(box, min_size=1, max_size=4))
def test_openpcdet_overlap_is_never_below_the_exact_one(a, b):
    exact = rotated_bev_iou(a, b, overlap="exact")
    opc = rotated_bev_iou(a, b, overlap="openpcdet")
    assert np.all(opc >= exact - 2e-5)  # float32 rounding
    # and the margin only adds thin slivers: away from contact the two agree to float32 precision
    assert np.all(opc <= exact + 0.05)


def test_openpcdet_checkpoints_default_to_openpcdet_overlap():
    assert PointPillarsConfig().nms_overlap == "exact"
    assert config_from_checkpoint({"model_state": {}, "global_step": 1}).nms_overlap == "openpcdet"
    ours = PointPillarsConfig(score_thresh=0.2).to_dict()
    assert config_from_checkpoint({"model_state": {}, "reidmot": {"config": ours}}).nms_overlap == "exact"
    with pytest.raises(ValueError, match="nms_overlap"):
        PointPillarsConfig(nms_overlap="fast")
