"""PointPillars' whole network on ONNX Runtime / OpenVINO: equal to the PyTorch path, selected by ``backend``."""

from __future__ import annotations

import importlib.util

import numpy as np
import pytest
import torch
from helpers_parity import assert_same_detections

from reidmot.detection.config import small_config
from reidmot.detection.detector import PointPillarsDetector, fov_mask, resolve_backend
from reidmot.detection.pillars import pillarize
from reidmot.detection.pointpillars import PointPillars
from reidmot.detection.runtime import NetworkRunner, export_onnx

pytest.importorskip("onnxruntime")
ONNX_BACKENDS = ["onnxruntime"] + (["openvino"] if importlib.util.find_spec("openvino") else [])
TOL = 1e-4


def realistic(model: PointPillars, seed: int = 0) -> PointPillars:
    """Random weights with non-trivial BatchNorm statistics (the running ones of a trained model)."""
    g = torch.Generator().manual_seed(seed)
    for m in model.modules():
        if isinstance(m, (torch.nn.BatchNorm1d, torch.nn.BatchNorm2d)):
            m.running_mean.copy_(torch.rand(m.running_mean.shape, generator=g) * 0.2 - 0.1)
            m.running_var.copy_(torch.rand(m.running_var.shape, generator=g) + 0.5)
            m.weight.data.copy_(torch.rand(m.weight.shape, generator=g) + 0.5)
            m.bias.data.copy_(torch.rand(m.bias.shape, generator=g) * 0.2 - 0.1)
    return model.eval()


def synthetic_points(cfg, n: int = 6000, seed: int = 0) -> np.ndarray:
    rng = np.random.default_rng(seed)
    r = cfg.point_cloud_range
    pts = np.column_stack([rng.uniform(r[0], r[3], n), rng.uniform(r[1], r[4], n), rng.uniform(r[2], r[5], n),
                           rng.uniform(0, 1, n)]).astype(np.float32)
    return np.concatenate([pts, pts[:2000] + 0.01]).astype(np.float32)  # crowded pillars (> 32 points)


def pillars_of(cfg, pts):
    return pillarize(torch.from_numpy(pts), cfg.point_cloud_range, cfg.voxel_size, cfg.max_points_per_pillar,
                     cfg.max_pillars_test)


@pytest.fixture(scope="module")
def small():
    torch.manual_seed(0)
    cfg = small_config()
    model = realistic(PointPillars(cfg))
    return model, export_onnx(model)


@pytest.mark.parametrize("backend", ONNX_BACKENDS)
def test_whole_network_equals_pytorch(small, backend):
    model, graph = small
    runner = NetworkRunner(model, backend, threads=1, onnx=graph)
    for seed in (0, 1):
        pillars = pillars_of(model.cfg, synthetic_points(model.cfg, seed=seed))
        with torch.no_grad():
            want = model(pillars, batch_size=1)
        got = runner(pillars)
        assert [tuple(g.shape) for g in got] == [tuple(w.shape) for w in want]
        for g, w in zip(got, want, strict=True):
            assert float((g - w).abs().max()) <= TOL
            assert float(w.abs().max()) > 1e-2  # not trivially zero


@pytest.mark.parametrize("backend", ONNX_BACKENDS)
def test_detector_backend_gives_the_same_detections(small, backend):
    from reidmot.geometry.frames import Calibration

    model, _ = small
    state = {"model_state": model.state_dict()}
    tr = np.array([[0.0, -1.0, 0.0, 0.0], [0.0, 0.0, -1.0, 0.0], [1.0, 0.0, 0.0, 0.0]])
    calib = Calibration(P2=np.array([[700.0, 0, 600, 0], [0, 700, 180, 0], [0, 0, 1, 0]]), Tr_velo_to_cam=tr)
    pts = synthetic_points(model.cfg, seed=3)
    dets = {}
    for b in ("torch", backend):
        det = PointPillarsDetector(state, classes=None, config=model.cfg, score_thresh=0.0, backend=b)
        assert det.backend == b and det.network().backend == b
        dets[b] = det.detect_scan(pts, calib, (1242, 375))
    ref, got = dets["torch"], dets[backend]
    assert len(ref) > 10
    # the same detections as a set: two whose scores differ by ~1e-8 may come out in either order
    assert_same_detections(got, ref, atol=TOL)


def test_backend_selection():
    want = "openvino" if importlib.util.find_spec("openvino") else "onnxruntime"
    assert resolve_backend("auto", "cpu") == want
    assert resolve_backend("auto", "cuda") == "torch"
    assert resolve_backend("torch", "cpu") == "torch"
    with pytest.raises(ValueError, match="CPU only"):
        resolve_backend("onnxruntime", "cuda")
    with pytest.raises(ValueError, match="backend"):
        resolve_backend("tensorrt", "cpu")
    with pytest.raises(ValueError, match="backend"):
        NetworkRunner(PointPillars(small_config()), "tensorrt")


@pytest.mark.shared
def test_real_scan_kitti_model_equals_pytorch(shared_data):
    from reidmot.data.kitti_object import KittiObject

    root = shared_data / "kitti" / "object"
    if not (root / "training" / "velodyne").is_dir():
        pytest.skip("KITTI object scans not available")
    kitti_object = KittiObject(root)
    torch.manual_seed(0)
    model = realistic(PointPillars())
    graph = export_onnx(model)
    f = kitti_object.frames()[0]
    pts = kitti_object.velodyne(f)
    pts = pts[fov_mask(pts, kitti_object.calibration(f), kitti_object.image_size(f))]
    pillars = pillars_of(model.cfg, np.ascontiguousarray(pts[:, :4]))
    with torch.no_grad():
        want = model(pillars, batch_size=1)
    for backend in ONNX_BACKENDS:
        got = NetworkRunner(model, backend, onnx=graph)(pillars)
        for g, w in zip(got, want, strict=True):
            assert float((g - w).abs().max()) <= TOL, backend


def test_a_missing_runtime_is_refused_when_the_detector_is_built(monkeypatch):
    """``--detector-backend openvino`` without OpenVINO: a one-line ValueError when the detector is built (before
    any scan), not an ImportError at the first scan."""
    import importlib.util

    real = importlib.util.find_spec
    monkeypatch.setattr(importlib.util, "find_spec", lambda name, *a: None if name in ("openvino", "onnxruntime")
                        else real(name, *a))
    for backend, extra in (("openvino", "openvino"), ("onnxruntime", "reid")):
        with pytest.raises(ValueError, match=rf"needs {backend}, which is not installed: pip install 'reidmot\[{extra}\]'"):
            resolve_backend(backend, "cpu")
    assert resolve_backend("auto", "cpu") == "torch" and resolve_backend("torch", "cpu") == "torch"
