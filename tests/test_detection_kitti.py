"""PointPillars end to end on the three real KITTI object scans (random weights: frames, shapes, consistency)."""

from __future__ import annotations

import numpy as np
import pytest

torch = pytest.importorskip("torch")

from reidmot.data.kitti_object import KittiObject, read_object_labels  # noqa: E402
from reidmot.detection.config import PointPillarsConfig  # noqa: E402
from reidmot.detection.detector import PointPillarsDetector, fov_mask, lidar_boxes_to_detections  # noqa: E402
from reidmot.detection.nms import bev_corners_lidar  # noqa: E402
from reidmot.geometry.boxes import wrap_angle  # noqa: E402
from reidmot.geometry.projection import project_boxes_to_image  # noqa: E402

pytestmark = [pytest.mark.shared, pytest.mark.filterwarnings("ignore:untrained detector allowed")]


@pytest.fixture(scope="module")
def kitti_object(shared_data):
    root = shared_data / "kitti" / "object"
    if not (root / "training" / "velodyne").is_dir():
        pytest.skip("KITTI object scans not available")
    return KittiObject(root)


def _iou2d(a, b):
    x1, y1 = max(a[0], b[0]), max(a[1], b[1])
    x2, y2 = min(a[2], b[2]), min(a[3], b[3])
    inter = max(0.0, x2 - x1) * max(0.0, y2 - y1)
    return inter / ((a[2] - a[0]) * (a[3] - a[1]) + (b[2] - b[0]) * (b[3] - b[1]) - inter)


def test_object_layout_reader_and_label_consistency(kitti_object):
    assert kitti_object.frames() == [0, 1, 2]
    lab = kitti_object.labels(0)
    assert list(lab.type).count("Pedestrian") == 1
    ped = lab.of_class("Pedestrian")
    np.testing.assert_allclose(ped.boxes[0], [1.84, 1.47, 8.41, 0.01, 1.20, 0.48, 1.89])
    calib = kitti_object.calibration(0)
    size = kitti_object.image_size(0)
    assert size == (1224, 370) or size[0] > 1000
    # the projected 3D label box agrees with the annotated 2D box
    b2d, valid = project_boxes_to_image(ped.boxes, calib.P2, image_size=size)
    assert valid[0] and _iou2d(b2d[0], ped.boxes2d[0]) > 0.7
    # the LiDAR scan has many points inside the label box once moved to the LiDAR frame
    pts = kitti_object.velodyne(0)
    box = calib.boxes_camera_to_lidar(ped.boxes)[0]
    local = pts[:, :2] - box[:2]
    c, s = np.cos(-box[6]), np.sin(-box[6])
    u, v = c * local[:, 0] - s * local[:, 1], s * local[:, 0] + c * local[:, 1]
    inside = (np.abs(u) <= box[3] / 2) & (np.abs(v) <= box[4] / 2) & (np.abs(pts[:, 2] - box[2]) <= box[5] / 2)
    assert inside.sum() > 100


def test_object_label_errors(tmp_path):
    from reidmot.data import DataFormatError

    p = tmp_path / "000000.txt"
    p.write_text("Pedestrian 0.00 0 -0.20 712.40 143.00 810.73 307.92 1.89 0.48 1.20 1.84 1.47 8.41\n")
    with pytest.raises(DataFormatError, match=r"000000.txt:1: expected 15"):
        read_object_labels(p)
    p.write_text("Pedestrian 0.00 0 -0.20 712.40 143.00 810.73 307.92 1.89 0.48 abc 1.84 1.47 8.41 0.01\n")
    with pytest.raises(DataFormatError, match="field 'l'"):
        read_object_labels(p)
    p.write_text("Walker 0.00 0 -0.20 712.40 143.00 810.73 307.92 1.89 0.48 1.2 1.84 1.47 8.41 0.01\n")
    with pytest.raises(DataFormatError, match="field 'type'"):
        read_object_labels(p)


def test_real_scans_end_to_end(kitti_object):
    torch.manual_seed(0)
    # random weights give scores ≈ sigmoid(-4.6); a zero threshold keeps 4096 boxes for NMS
    det = PointPillarsDetector(checkpoint=None, classes=None, score_thresh=0.0, backend="torch", allow_untrained=True)
    cfg: PointPillarsConfig = det.cfg
    r = cfg.point_cloud_range
    for f in kitti_object.frames():
        pts = kitti_object.velodyne(f)
        calib = kitti_object.calibration(f)
        size = kitti_object.image_size(f)
        assert pts.shape[0] > 100_000 and pts.dtype == np.float32
        # points used by the model all project into the image
        fov = fov_mask(pts, calib, size)
        assert 0.05 < fov.mean() < 0.5
        lidar, scores, labels = det.predict_lidar(pts, calib, size)
        assert 0 < len(lidar) <= cfg.nms_post_max
        assert np.isfinite(lidar).all() and np.isfinite(scores).all()
        assert (scores >= 0).all() and (scores <= 1).all() and set(labels) <= {0, 1, 2}
        assert (lidar[:, 3:6] > 0).all()
        # untrained residuals are tiny: boxes stay next to their anchors, inside the range
        assert (lidar[:, 0] > r[0] - 1).all() and (lidar[:, 0] < r[3] + 1).all()
        assert (np.abs(lidar[:, 1]) < r[4] + 1).all() and (lidar[:, 2] > r[2]).all() and (lidar[:, 2] < r[5]).all()
        # NMS at 0.01: kept boxes overlap by at most that much
        from reidmot.detection.nms import rotated_bev_iou

        iou = rotated_bev_iou(lidar, lidar)
        np.fill_diagonal(iou, 0)
        assert iou.max() <= cfg.nms_thresh + 1e-9
        dets = lidar_boxes_to_detections(lidar, scores, labels, cfg.class_names, calib, size)
        assert len(dets) > 0
        # camera frame: in front of the camera, heading/size conventions of boxes_lidar_to_camera
        assert (dets.boxes[:, 2] > 0).all()
        back = calib.boxes_camera_to_lidar(dets.boxes)
        idx = [int(np.argmin(np.abs(lidar[:, :3] - b[:3]).sum(1))) for b in back]
        np.testing.assert_allclose(back[:, :6], lidar[idx, :6], atol=1e-6)
        np.testing.assert_allclose(wrap_angle(back[:, 6] - lidar[idx, 6]), 0, atol=1e-6)
        np.testing.assert_allclose(dets.scores, scores[idx])
        # projections: clipped to the image, identical to projecting the camera boxes
        w, h = size
        assert (dets.boxes2d[:, [0, 2]] >= 0).all() and (dets.boxes2d[:, [0, 2]] <= w - 1).all()
        assert (dets.boxes2d[:, [1, 3]] >= 0).all() and (dets.boxes2d[:, [1, 3]] <= h - 1).all()
        ref, valid = project_boxes_to_image(dets.boxes, calib.P2, image_size=size)
        assert valid.all()
        np.testing.assert_allclose(dets.boxes2d, ref)
        # the centre of every kept box projects into the image
        centre = dets.boxes[:, :3] - np.column_stack([np.zeros(len(dets)), dets.boxes[:, 6] / 2, np.zeros(len(dets))])
        uv, _ = calib.rect_to_image(centre)
        assert ((uv[:, 0] >= 0) & (uv[:, 0] < w) & (uv[:, 1] >= 0) & (uv[:, 1] < h)).all()
        np.testing.assert_allclose(dets.alphas, wrap_angle(dets.boxes[:, 3] - np.arctan2(dets.boxes[:, 0], dets.boxes[:, 2])))
        # boxes outside the camera FOV were removed, not kept
        cam_all = calib.boxes_lidar_to_camera(lidar)
        assert len(dets) <= (cam_all[:, 2] > 0).sum()
        assert bev_corners_lidar(lidar).shape == (len(lidar), 4, 2)
    t = det.times.ms_per_scan()
    assert det.times.scans == 3 and t["network_ms"] > 0 and t["pillarize_ms"] > 0


def test_detect_scan_filters_classes(kitti_object, caplog):
    torch.manual_seed(1)
    det = PointPillarsDetector(classes=("Pedestrian",), score_thresh=0.0, backend="torch", allow_untrained=True)
    d = det.detect_scan(kitti_object.velodyne(0), kitti_object.calibration(0), kitti_object.image_size(0))
    assert len(d) > 0 and set(d.labels) == {"Pedestrian"}
    torch.manual_seed(1)
    logit = PointPillarsDetector(classes=("Pedestrian",), score_thresh=0.0, score_format="logit", backend="torch",
                                 allow_untrained=True)
    d2 = logit.detect_scan(kitti_object.velodyne(0), kitti_object.calibration(0), kitti_object.image_size(0))
    np.testing.assert_allclose(d2.boxes, d.boxes)
    np.testing.assert_allclose(d2.scores, np.log(d.scores / (1 - d.scores)), rtol=1e-6)
    import logging

    caplog.clear()
    with caplog.at_level(logging.WARNING, logger="reidmot"):  # through the project's logger
        PointPillarsDetector(allow_untrained=True)
    assert [r for r in caplog.records if r.name.startswith("reidmot") and "random weights" in r.getMessage()]
    with pytest.raises(ValueError, match="score_format"):
        PointPillarsDetector(score_format="raw", allow_untrained=True)
    with pytest.raises(ValueError, match="not predicted"):
        PointPillarsDetector(classes=("Tram",), allow_untrained=True)
