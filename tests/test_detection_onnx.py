"""PointPillars without PyTorch (NumPy + ONNX Runtime): the same pillars and the same boxes as the PyTorch path."""

from __future__ import annotations

import subprocess
import sys

import numpy as np
import pytest

torch = pytest.importorskip("torch")
pytest.importorskip("onnxruntime")
pytest.importorskip("onnx")

from reidmot.detection.config import small_config  # noqa: E402
from reidmot.detection.detector import PointPillarsDetector  # noqa: E402
from reidmot.detection.onnx_detector import (  # noqa: E402
    OnnxPointPillarsDetector,
    export_detector_onnx,
    pillarize_numpy,
)
from reidmot.detection.pillars import pillarize  # noqa: E402
from reidmot.detection.pointpillars import PointPillars  # noqa: E402

RANGE = (0.0, -2.56, -3.0, 5.12, 2.56, 1.0)
VOXEL = (0.16, 0.16, 4.0)


def test_numpy_pillarisation_equals_the_torch_one():
    """Scan-order slots, first-appearance pillar order, the max_points/max_pillars cuts, out-of-range and NaN
    points dropped: every array identical."""
    rng = np.random.default_rng(3)
    pts = np.concatenate([rng.uniform([-1, -3, -3.5, 0], [6, 3, 1.5, 1], size=(3000, 4)),
                          np.tile([[1.0, 0.1, -1.0, 0.5]], (50, 1)) + rng.normal(0, 0.01, (50, 4))]).astype(np.float32)
    pts[7, 0] = np.nan
    pts = pts[rng.permutation(len(pts))]
    for max_points, max_pillars in ((32, 40000), (4, 100)):
        t = pillarize(torch.from_numpy(pts), RANGE, VOXEL, max_points, max_pillars)
        n = pillarize_numpy(pts, RANGE, VOXEL, max_points, max_pillars)
        assert len(t) == len(n[0]) > 10
        np.testing.assert_array_equal(t.points.numpy(), n[0])
        np.testing.assert_array_equal(t.num_points.numpy(), n[1])
        np.testing.assert_array_equal(t.coords.numpy(), n[2])
    empty = pillarize_numpy(np.zeros((0, 4), np.float32), RANGE, VOXEL)
    assert empty[0].shape == (0, 32, 4) and empty[2].shape == (0, 4)


@pytest.fixture(scope="module")
def simulated(tmp_path_factory):
    from reidmot.data.kitti import KittiTracking
    from reidmot.sim import simulate

    root = tmp_path_factory.mktemp("onnx_sim")
    simulate("crowd", 3, 650, root, images=False, lidar=True, progress=False)
    return KittiTracking(root).sequence("0000")


def test_exported_graph_is_the_network_and_its_decoding(tmp_path, simulated):
    """The graph's ``cls`` and ``boxes`` equal ``PointPillars.forward`` + ``decode`` on real pillars (1e-4), and it
    carries the model's configuration."""
    import onnxruntime as ort

    cfg = small_config(x_range=(0.0, 20.48), y_half=10.24, layer_nums=(1, 1, 1), num_filters=(8, 8, 16),
                       num_upsample_filters=(8, 8, 8), pfn_filters=(8,))
    torch.manual_seed(0)
    model = PointPillars(cfg).eval()
    export_detector_onnx(model, tmp_path / "m.onnx")
    session = ort.InferenceSession(str(tmp_path / "m.onnx"), providers=["CPUExecutionProvider"])
    p, n, c = pillarize_numpy(simulated.read_velodyne(0)[:, :4], cfg.point_cloud_range, cfg.voxel_size,
                              cfg.max_points_per_pillar, cfg.max_pillars_test)
    assert len(p) > 100
    cls, boxes = session.run(["cls", "boxes"], {"points": p, "num_points": n, "coords": c})
    from reidmot.detection.pillars import Pillars

    with torch.no_grad():
        ref_cls, box, dirs = model(Pillars(torch.from_numpy(p), torch.from_numpy(n), torch.from_numpy(c)), batch_size=1)
        ref_boxes = model.decode(box, dirs)
    np.testing.assert_allclose(cls, ref_cls.numpy(), atol=1e-4)
    np.testing.assert_allclose(boxes, ref_boxes.numpy(), atol=1e-4)
    assert OnnxPointPillarsDetector(tmp_path / "m.onnx").cfg == cfg


def test_shipped_onnx_detector_gives_the_shipped_torch_detectors_boxes(simulated):
    """The shipped .onnx is the shipped .pth: the same detections (as sets, 1e-4) on simulated scans, with a low
    score threshold so that many boxes are compared."""
    from reidmot.detection.shipped import SHIPPED_NAME, SHIPPED_ONNX

    ref = PointPillarsDetector(checkpoint=SHIPPED_NAME, classes=None, backend="torch", score_thresh=0.02)
    onnx = OnnxPointPillarsDetector(SHIPPED_ONNX, classes=None, score_format="logit", score_thresh=0.02)
    calib = simulated.calibration()
    total = 0
    for f in range(3):
        pts = simulated.read_velodyne(f)
        a = ref.detect_scan(pts, calib, (1242, 375))
        b = onnx.detect_scan(pts, calib, (1242, 375))
        assert len(a) == len(b)
        total += len(a)
        # as sets (near-ties may come in another order): every box of one has its twin in the other
        for boxes_a, boxes_b in ((a.boxes, b.boxes), (b.boxes, a.boxes)):
            for box in boxes_a:
                assert np.abs(boxes_b - box).max(axis=1).min() < 1e-4
        np.testing.assert_allclose(np.sort(np.log(a.scores / (1 - a.scores))), np.sort(b.scores), atol=1e-4)
    assert total > 10
    seqdets = onnx.detect_sequence(simulated, frames=[0], progress=False)
    assert len(seqdets[0]) == len(onnx.detect_scan(simulated.read_velodyne(0), calib, None))


def test_the_onnx_detector_never_imports_torch(tmp_path, simulated):
    """With torch made unimportable, the shipped ONNX detector still detects (what `demo --from-sensors` needs)."""
    from reidmot.detection.shipped import SHIPPED_ONNX

    code = ("import sys; sys.modules['torch'] = None\n"
            "from reidmot.data.kitti import KittiTracking\n"
            "from reidmot.detection.onnx_detector import OnnxPointPillarsDetector\n"
            f"seq = KittiTracking({str(simulated.root)!r}).sequence('0000')\n"
            f"det = OnnxPointPillarsDetector({str(SHIPPED_ONNX)!r})\n"
            "print(len(det.detect_scan(seq.read_velodyne(0), seq.calibration(), (1242, 375))))\n")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120)
    assert out.returncode == 0, out.stderr
    assert int(out.stdout.strip().splitlines()[-1]) > 0
