"""The detector interface and the precomputed-detections detector (NumPy only)."""

from __future__ import annotations

import numpy as np
import pytest

from reidmot.data import Detections3D, KittiTracking, SequenceDetections, write_ab3dmot_detections
from reidmot.detection import Detector, PrecomputedDetections


def test_precomputed_reads_real_pointrcnn_files(shared_data):
    dets_dir = shared_data / "kitti" / "detections" / "pointrcnn_Pedestrian"
    seq = KittiTracking(shared_data / "kitti" / "tracking").sequence("0016")
    det = PrecomputedDetections(dets_dir)
    assert isinstance(det, Detector)
    all_frames = det.detect_sequence(seq)
    assert len(all_frames) > 0 and all_frames.max_frame < seq.num_frames()
    some = det.detect_sequence(seq, frames=[2, 7])
    assert set(some.frames) <= {2, 7}
    for f, d in some.frames.items():
        np.testing.assert_array_equal(d.boxes, all_frames[f].boxes)
        assert set(d.labels) == {"Pedestrian"}
    high = PrecomputedDetections(dets_dir, min_score=2.0).detect_sequence(seq)
    assert len(high) < len(all_frames)


def test_precomputed_round_trip_and_errors(tmp_path):
    from reidmot.data.kitti import Sequence

    boxes = np.array([[1.0, 1.6, 10.0, 0.3, 0.8, 0.6, 1.7], [-2.0, 1.6, 15.0, -1.0, 4.0, 1.7, 1.5]])
    frames = {3: Detections3D(boxes, scores=np.array([0.9, 0.4]), labels=np.array(["Pedestrian", "Car"], dtype=object),
                              boxes2d=np.array([[10, 20, 30, 80], [100, 120, 200, 160.0]]), alphas=np.zeros(2))}
    write_ab3dmot_detections(tmp_path / "0004.txt", SequenceDetections(frames))
    seq = Sequence(tmp_path, "0004")
    ped = PrecomputedDetections(tmp_path).detect_sequence(seq)
    assert len(ped) == 1 and ped[3].labels[0] == "Pedestrian"
    np.testing.assert_allclose(ped[3].boxes, boxes[:1], atol=1e-4)
    both = PrecomputedDetections(tmp_path, classes=None).detect_sequence(seq)
    assert len(both) == 2
    with pytest.raises(FileNotFoundError, match="detection file not found"):
        PrecomputedDetections(tmp_path).detect_sequence(Sequence(tmp_path, "0005"))
    assert "PrecomputedDetections(" in repr(PrecomputedDetections(tmp_path))
