"""KITTI readers: labels, calibration (both key styles), detection files, seqmaps, poses, errors."""

from __future__ import annotations

import numpy as np
import pytest
from helpers_parity import wrapped_angle_difference
from hypothesis import given, settings
from hypothesis import strategies as st

from reidmot.data import (
    DataFormatError,
    KittiTracking,
    parse_calibration,
    read_ab3dmot_detections,
    read_detections,
    read_kitti_detections,
    read_labels,
    read_poses,
    read_seqmap,
    write_ab3dmot_detections,
)
from reidmot.data.calibration import format_calibration
from reidmot.data.detections import Detections3D
from reidmot.geometry.frames import Calibration

CALIB_OBJECT = """P0: 7.215377e+02 0.000000e+00 6.095593e+02 0.000000e+00 0.000000e+00 7.215377e+02 1.728540e+02 0.000000e+00 0.000000e+00 0.000000e+00 1.000000e+00 0.000000e+00
P1: 7.215377e+02 0.000000e+00 6.095593e+02 -3.875744e+02 0.000000e+00 7.215377e+02 1.728540e+02 0.000000e+00 0.000000e+00 0.000000e+00 1.000000e+00 0.000000e+00
P2: 7.215377e+02 0.000000e+00 6.095593e+02 4.485728e+01 0.000000e+00 7.215377e+02 1.728540e+02 2.163791e-01 0.000000e+00 0.000000e+00 1.000000e+00 2.745884e-03
P3: 7.215377e+02 0.000000e+00 6.095593e+02 -3.395242e+02 0.000000e+00 7.215377e+02 1.728540e+02 2.199936e+00 0.000000e+00 0.000000e+00 1.000000e+00 2.729905e-03
R0_rect: 9.999239e-01 9.837760e-03 -7.445048e-03 -9.869795e-03 9.999421e-01 -4.278459e-03 7.402527e-03 4.351614e-03 9.999631e-01
Tr_velo_to_cam: 7.533745e-03 -9.999714e-01 -6.166020e-04 -4.069766e-03 1.480249e-02 7.280733e-04 -9.998902e-01 -7.631618e-02 9.998621e-01 7.523790e-03 1.480755e-02 -2.717806e-01
Tr_imu_to_velo: 9.999976e-01 7.553071e-04 -2.035826e-03 -8.086759e-01 -7.854027e-04 9.998898e-01 -1.482298e-02 3.195559e-01 2.024406e-03 1.482454e-02 9.998881e-01 -7.997231e-01
"""


def tracking_style(text: str) -> str:
    return (text.replace("R0_rect:", "R_rect").replace("Tr_velo_to_cam:", "Tr_velo_cam")
            .replace("Tr_imu_to_velo:", "Tr_imu_velo"))


def test_calibration_both_key_styles_agree():
    a = parse_calibration(CALIB_OBJECT)
    b = parse_calibration(tracking_style(CALIB_OBJECT))
    for name in ("P2", "R0_rect", "Tr_velo_to_cam", "Tr_imu_to_velo"):
        np.testing.assert_array_equal(getattr(a, name), getattr(b, name))
    assert a.P2[0, 3] == pytest.approx(44.85728)


def test_calibration_round_trip_and_lidar_camera_inverse():
    c = parse_calibration(CALIB_OBJECT)
    for style in ("object", "tracking"):
        c2 = parse_calibration(format_calibration(c, style))
        np.testing.assert_allclose(c2.velo_to_rect, c.velo_to_rect, atol=1e-12)
    pts = np.random.default_rng(0).uniform(-20, 20, (50, 3))
    np.testing.assert_allclose(c.rect_to_lidar(c.lidar_to_rect(pts)), pts, atol=1e-9)
    # LiDAR x forward maps to camera z forward
    assert c.lidar_to_rect(np.array([[10.0, 0, 0]]))[0, 2] == pytest.approx(10, abs=0.5)


def test_calibration_errors_name_line_and_field():
    bad = CALIB_OBJECT.replace("R0_rect: 9.999239e-01", "R0_rect: abc")
    with pytest.raises(DataFormatError, match=r":5: field 'R0_rect'"):
        parse_calibration(bad, "calib.txt")
    with pytest.raises(DataFormatError, match="P2"):
        parse_calibration("R0_rect: 1 0 0 0 1 0 0 0 1\n", "c.txt")
    with pytest.raises(DataFormatError, match="expected 12 numbers"):
        parse_calibration("P2: 1 2 3\n", "c.txt")


def test_boxes_camera_lidar_round_trip():
    c = parse_calibration(CALIB_OBJECT)
    cam = np.array([[1.0, 1.6, 10.0, 0.3, 0.8, 0.6, 1.7], [-3.0, 1.5, 20.0, -2.0, 4.0, 1.6, 1.5]])
    back = c.boxes_lidar_to_camera(c.boxes_camera_to_lidar(cam))
    np.testing.assert_allclose(back[:, [0, 2, 4, 5, 6]], cam[:, [0, 2, 4, 5, 6]], atol=1e-2)
    d = (back[:, 3] - cam[:, 3] + np.pi) % (2 * np.pi) - np.pi
    np.testing.assert_allclose(d, 0, atol=2e-2)


def write(tmp_path, name, text):
    p = tmp_path / name
    p.write_text(text)
    return p


def test_labels_all_columns_and_classes(tmp_path):
    p = write(tmp_path, "0000.txt",
              "0 -1 DontCare -1 -1 -10 100 120 150 200 -1 -1 -1 -1000 -1000 -1000 -10\n"
              "0 3 Pedestrian 0 1 -1.5 600 150 650 300 1.7 0.6 0.8 1.0 1.6 12.0 0.1\n"
              "1 4 Person 0 0 0.2 10 20 30 40 1.2 0.5 0.6 2.0 1.5 9.0 -0.3\n")
    lab = read_labels(p)
    assert len(lab) == 3 and list(lab.type) == ["DontCare", "Pedestrian", "Person"]
    assert lab.track_id[0] == -1 and lab.occluded[1] == 1
    np.testing.assert_allclose(lab.boxes[1], [1.0, 1.6, 12.0, 0.1, 0.8, 0.6, 1.7])
    np.testing.assert_allclose(lab.boxes2d[2], [10, 20, 30, 40])
    assert len(lab.in_frame(0).of_class("Pedestrian")) == 1


def test_label_errors(tmp_path):
    p = write(tmp_path, "bad.txt", "0 3 Pedestrian 0 1 -1.5 600 150 650 300 1.7 0.6 x 1.0 1.6 12.0 0.1\n")
    with pytest.raises(DataFormatError, match=r"bad.txt:1: field 'l'"):
        read_labels(p)
    p = write(tmp_path, "bad2.txt", "0 3 Alien 0 1 -1.5 600 150 650 300 1.7 0.6 0.8 1.0 1.6 12.0 0.1\n")
    with pytest.raises(DataFormatError, match="field 'type'"):
        read_labels(p)


AB_LINE = "3,1,600.0,150.0,650.0,300.0,4.5,1.7,0.6,0.8,1.0,1.6,12.0,0.1,-1.5"


def test_ab3dmot_detections_and_filters(tmp_path):
    p = write(tmp_path, "d.txt", AB_LINE + "\n" + AB_LINE.replace(",4.5,", ",-2.0,") + "\n"
              + AB_LINE.replace("3,1,", "5,2,") + "\n")
    sd = read_ab3dmot_detections(p)
    assert len(sd) == 2 and len(sd[3]) == 2 and len(sd[4]) == 0
    np.testing.assert_allclose(sd[3].boxes[0], [1.0, 1.6, 12.0, 0.1, 0.8, 0.6, 1.7])
    assert sd[3].alphas[0] == pytest.approx(-1.5)
    assert len(read_ab3dmot_detections(p, min_score=0.0)) == 1
    assert len(read_ab3dmot_detections(p, classes=None)) == 3
    assert len(read_detections(p, classes=("Car",))) == 1


@pytest.mark.parametrize("line, field", [
    (AB_LINE.replace(",0.8,", ",-0.8,"), "l"),
    (AB_LINE.replace(",1.7,", ",nan,"), "h"),
    (AB_LINE.replace("3,1,", "3,7,"), "type"),
    (AB_LINE.replace(",12.0,", ",twelve,"), "z"),
    (AB_LINE.replace("3,1,", "-1,1,"), "frame"),
])
def test_ab3dmot_detection_errors_name_the_field(tmp_path, line, field):
    p = write(tmp_path, "d.txt", AB_LINE + "\n" + line + "\n")
    with pytest.raises(DataFormatError, match=rf"d.txt:2: field '{field}'"):
        read_ab3dmot_detections(p)


def test_detection_frame_out_of_range(tmp_path):
    p = write(tmp_path, "d.txt", AB_LINE.replace("3,1,", "300,1,") + "\n")
    with pytest.raises(DataFormatError, match="beyond the sequence's last frame"):
        read_ab3dmot_detections(p, max_frame=100)


def test_detections_column_count(tmp_path):
    p = write(tmp_path, "d.txt", "1,2,3\n")
    with pytest.raises(DataFormatError, match="15 comma-separated"):
        read_ab3dmot_detections(p)


def test_kitti_score_detections(tmp_path):
    p = write(tmp_path, "k.txt", "2 -1 Pedestrian 0 0 -1.5 600 150 650 300 1.7 0.6 0.8 1.0 1.6 12.0 0.1 3.5\n"
                                 "2 -1 DontCare -1 -1 -10 1 2 3 4 -1 -1 -1 -1000 -1000 -1000 -10 0\n")
    sd = read_kitti_detections(p)
    assert len(sd) == 1 and sd[2].scores[0] == pytest.approx(3.5)
    assert len(read_detections(p)) == 1


def test_detections3d_validation():
    with pytest.raises(ValueError, match="non-positive size"):
        Detections3D(np.array([[0, 0, 5, 0, 0.0, 1, 1]]))
    with pytest.raises(ValueError, match="non-finite"):
        Detections3D(np.array([[np.nan, 0, 5, 0, 1, 1, 1]]))
    with pytest.raises(ValueError, match="shape"):
        Detections3D(np.zeros((2, 6)))
    assert len(Detections3D.empty()) == 0


finite = st.floats(-50, 50, allow_nan=False)
positive = st.floats(0.1, 10, allow_nan=False)


@settings(max_examples=40, deadline=None)
@given(st.lists(st.tuples(st.integers(0, 500), finite, finite, finite, finite, positive, positive, positive,
                          st.floats(-20, 20, allow_nan=False)), min_size=1, max_size=8))
def test_ab3dmot_write_read_round_trip(tmp_path_factory, rows):
    d = tmp_path_factory.mktemp("rt")
    frames = {}
    for f, x, y, z, ry, l, w, h, s in rows:
        frames.setdefault(f, []).append(([x, y, z, ry, l, w, h], s))
    dets = {f: Detections3D(np.array([b for b, _ in v]), scores=np.array([s for _, s in v]),
                            boxes2d=np.tile([1.0, 2.0, 3.0, 4.0], (len(v), 1)), alphas=np.zeros(len(v)))
            for f, v in frames.items()}
    write_ab3dmot_detections(d / "x.txt", dets)
    back = read_ab3dmot_detections(d / "x.txt")
    for f, det in dets.items():
        yaw = back[f].boxes[:, 3]
        assert np.all((yaw >= -np.pi) & (yaw < np.pi))  # read back wrapped to [-pi, pi)
        assert np.all(wrapped_angle_difference(yaw, det.boxes[:, 3]) <= 1e-3)  # the same yaw on the circle
        np.testing.assert_allclose(np.delete(back[f].boxes, 3, axis=1), np.delete(det.boxes, 3, axis=1), atol=1e-3)
        np.testing.assert_allclose(back[f].scores, det.scores, atol=1e-5)


def test_seqmap_and_poses(tmp_path):
    p = write(tmp_path, "evaluate_tracking.seqmap.mine", "0001 empty 000000 000447\n0006 empty 000000 000270\n")
    assert read_seqmap(p) == {"0001": (0, 447), "0006": (0, 270)}
    q = write(tmp_path, "poses.txt", "1 0 0 0 0 1 0 0 0 0 1 0\n1 0 0 0.5 0 1 0 0 0 0 1 2\n")
    poses = read_poses(q)
    assert poses.shape == (2, 4, 4) and poses[1, 2, 3] == 2.0
    with pytest.raises(DataFormatError, match="expected 12 numbers"):
        read_poses(write(tmp_path, "bad.txt", "1 0 0\n"))
    with pytest.raises(DataFormatError, match=r"nan.txt:2: field 'T\[1\]\[3\]': non-finite"):
        read_poses(write(tmp_path, "nan.txt", "1 0 0 0 0 1 0 0 0 0 1 0\n1 0 0 0 0 1 0 nan 0 0 1 0\n"))


def test_token_rows_skip_blank_and_comment_lines_and_check_the_count(tmp_path):
    from reidmot.data.errors import token_rows

    p = write(tmp_path, "t.txt", "# header\n\n1, 2 ,3\n  \n4,5,6\n7,8\n")
    rows = token_rows(p, (3,), "3 comma-separated columns", sep=",")
    assert next(rows) == (3, ["1", "2", "3"]) and next(rows) == (5, ["4", "5", "6"])
    with pytest.raises(DataFormatError, match=r"t.txt:6: expected 3 comma-separated columns, got 2 columns"):
        next(rows)


def test_oxts_errors_name_the_field(tmp_path):
    from reidmot.data.kitti import read_oxts

    row = ["49.0", "8.4", "112.0"] + ["0.1"] * 27
    assert read_oxts(write(tmp_path, "ok.txt", " ".join(row) + "\n")).shape == (1, 30)
    row[5] = "x"
    with pytest.raises(DataFormatError, match=r"bad.txt:1: field 'yaw': expected a number, got 'x'"):
        read_oxts(write(tmp_path, "bad.txt", " ".join(row) + "\n"))


def test_kitti_root_errors(tmp_path):
    with pytest.raises(FileNotFoundError, match="KITTI tracking root not found"):
        KittiTracking(tmp_path / "nope")
    (tmp_path / "empty").mkdir()
    with pytest.raises(FileNotFoundError, match="not a KITTI tracking root"):
        KittiTracking(tmp_path / "empty")


@pytest.mark.shared
def test_real_kitti_layout(kitti_root, shared_data):
    k = KittiTracking(kitti_root)
    assert len(k.sequences()) == 21
    assert k.split("val") == ["0001", "0006", "0008", "0010", "0012", "0013", "0014", "0015", "0016", "0018", "0019"]
    seqmap = shared_data / "kitti" / "splits" / "evaluate_tracking.seqmap.val"
    assert k.split(str(seqmap)) == k.split("val")
    seq = k.sequence("0016")
    lab = seq.labels()
    assert {"Pedestrian", "DontCare"} <= set(lab.type)
    assert seq.image_path(2).is_file()
    calib = seq.calibration()
    assert isinstance(calib, Calibration) and calib.Tr_imu_to_velo is not None
    with pytest.raises(FileNotFoundError, match="sequence 0099 not found"):
        k.sequence("0099")
    dets = read_detections(shared_data / "kitti" / "detections" / "pointrcnn_Pedestrian" / "0016.txt")
    assert dets.max_frame <= 208 and len(dets) > 100
    poses = read_poses(shared_data / "kitti" / "poses" / "orbslam3" / "0016.txt")
    np.testing.assert_allclose(poses[0], np.eye(4), atol=1e-6)


def test_atomic_writes_have_normal_permissions(tmp_path):
    import os
    import stat

    from reidmot.data.atomic import atomic_write_text

    p = atomic_write_text(tmp_path / "x.txt", "hello")
    mask = os.umask(0)
    os.umask(mask)
    assert stat.S_IMODE(p.stat().st_mode) == 0o666 & ~mask
    assert p.read_text() == "hello" and not list(tmp_path.glob(".x.txt.*"))


def test_tracking_results_round_trip_and_mean_score_filter(tmp_path):
    from reidmot.data.results import ResultRow, filter_by_mean_score, read_tracking_results, write_tracking_results

    rows = [ResultRow(f, tid, "Pedestrian", 0.1, np.array([1.0, 2.0, 30.0, 80.0]),
                      np.array([1.0, 1.6, 12.0, 0.2, 0.8, 0.6, 1.7]), score)
            for f, tid, score in [(0, 1, 3.0), (1, 1, 1.0), (0, 2, 0.5), (1, 2, 0.7)]]
    kept = filter_by_mean_score(rows, 1.5)
    assert {r.track_id for r in kept} == {1}  # mean 2.0 kept, mean 0.6 dropped
    write_tracking_results(tmp_path / "0000.txt", rows)
    back = read_tracking_results(tmp_path / "0000.txt")
    assert [(r.frame, r.track_id) for r in back] == [(0, 1), (0, 2), (1, 1), (1, 2)]
    np.testing.assert_allclose(back[0].box, rows[0].box, atol=1e-6)
    np.testing.assert_allclose(back[0].box2d, rows[0].box2d, atol=1e-4)
    assert back[0].score == pytest.approx(3.0)
    (tmp_path / "bad.txt").write_text("0 1 Pedestrian 0 0\n")
    with pytest.raises(DataFormatError, match="bad.txt:1"):
        read_tracking_results(tmp_path / "bad.txt")
    line = rows[0].format().split()
    line[14] = "inf"  # the y of the box
    (tmp_path / "inf.txt").write_text(" ".join(line) + "\n")
    with pytest.raises(DataFormatError, match=r"inf.txt:1: field 'y': non-finite"):
        read_tracking_results(tmp_path / "inf.txt")
    from reidmot.data.results import validate_tracking_results

    for col, value, field in ((0, "1.5", "frame"), (1, "2.5", "track_id")):  # never truncated to 1 / 2
        line = rows[0].format().split()
        line[col] = value
        (tmp_path / "frac.txt").write_text(" ".join(line) + "\n")
        for reader in (read_tracking_results, validate_tracking_results):
            with pytest.raises(DataFormatError, match=rf"frac.txt:1: field '{field}': expected .*integer"):
                reader(tmp_path / "frac.txt")
    line = rows[0].format().split()
    line[1] = "-1"  # a label file's DontCare id: shown by the reader, refused as a tracker result
    (tmp_path / "neg.txt").write_text(" ".join(line) + "\n")
    assert read_tracking_results(tmp_path / "neg.txt")[0].track_id == -1
    with pytest.raises(DataFormatError, match=r"neg.txt:1: field 'track_id': expected a non-negative integer"):
        validate_tracking_results(tmp_path / "neg.txt")


def test_atomic_write_csv_quotes_and_unions_columns(tmp_path):
    import csv

    from reidmot.data.atomic import atomic_write_csv

    p = atomic_write_csv(tmp_path / "t.csv", [{"label": "a, b", "x": 1}, {"label": "c", "y": None}])
    with open(p, newline="") as fh:
        rows = list(csv.DictReader(fh))
    assert rows == [{"label": "a, b", "x": "1", "y": ""}, {"label": "c", "x": "", "y": ""}]
