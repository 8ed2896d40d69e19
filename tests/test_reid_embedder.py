"""Embedders: torch and onnxruntime backends agree to 1e-4; one preprocessing path; the stable interface."""

from __future__ import annotations

import numpy as np
import pytest

torch = pytest.importorskip("torch")
pytest.importorskip("onnxruntime")

from reidmot.reid import build_embedder, build_model  # noqa: E402
from reidmot.reid.embedder import OnnxEmbedder, TorchEmbedder  # noqa: E402
from reidmot.reid.export import export_onnx  # noqa: E402
from reidmot.reid.transforms import (  # noqa: E402
    IMAGENET_MEAN,
    IMAGENET_STD,
    AugmentConfig,
    TrainTransform,
    preprocess_crops,
)


def _crops(n=5, seed=0):
    rng = np.random.default_rng(seed)
    return [rng.integers(0, 256, (int(rng.integers(20, 90)), int(rng.integers(10, 45)), 3), dtype=np.uint8)
            for _ in range(n)]


def test_preprocessing_is_resize_and_imagenet_normalisation():
    crop = np.full((10, 6, 3), 255, np.uint8)
    x = preprocess_crops([crop, crop[:5]], (8, 4))
    assert x.shape == (2, 3, 8, 4) and x.dtype == np.float32
    expect = (1.0 - IMAGENET_MEAN) / IMAGENET_STD
    assert np.allclose(x[0, :, 0, 0], expect, atol=1e-6)
    assert preprocess_crops([], (8, 4)).shape == (0, 3, 8, 4)
    with pytest.raises(ValueError, match="crop 1"):
        preprocess_crops([crop, crop[..., :2]], (8, 4))


def test_train_transform_is_seeded():
    crop = _crops(1)[0]
    t = TrainTransform((32, 16), AugmentConfig(flip_p=0.5, pad=4, erase_p=1.0))
    a = t(crop, np.random.default_rng(3))
    b = t(crop, np.random.default_rng(3))
    assert a.shape == (3, 32, 16) and np.array_equal(a, b)
    assert (a == 0).all(axis=0).any()  # an erased patch (mean colour = 0 after normalisation)


def _trained_bn_model(name):
    torch.manual_seed(0)
    model = build_model(name, embedding_dim=128, input_size=(64, 32))
    # non-trivial BN statistics so the check is not vacuous
    model.train()
    with torch.no_grad():
        model(torch.randn(8, 3, 64, 32))
    return model.eval()


@pytest.fixture(scope="module")
def osnet_onnx(tmp_path_factory):
    model = _trained_bn_model("osnet_x0_25")
    return model, export_onnx(model, tmp_path_factory.mktemp("onnx") / "osnet_x0_25.onnx")


@pytest.mark.parametrize("name", ["osnet_x0_25", "mgn", "resnet18"])
def test_onnx_backend_matches_torch(name, tmp_path, osnet_onnx):
    if name == "osnet_x0_25":
        model, path = osnet_onnx
    else:
        model = _trained_bn_model(name)
        path = export_onnx(model, tmp_path / f"{name}.onnx")
    te = TorchEmbedder(model)
    oe = OnnxEmbedder(path, num_threads=1)
    crops = _crops(5)
    a, b = te.embed(crops), oe.embed(crops)
    assert a.shape == b.shape == (5, 128) and b.dtype == np.float32
    assert np.abs(a - b).max() < 1e-4
    assert oe.input_size == (64, 32) and oe.embedding_dim == 128 and oe.name == name
    assert np.allclose(np.linalg.norm(b, axis=1), 1.0, atol=1e-5)
    assert np.abs(oe.embed(crops[:1]) - b[:1]).max() < 1e-4  # batch size does not matter


def test_embedder_interface_and_build_embedder(shared_data):
    weights = shared_data / "reid" / "weights" / "osnet_x0_25_market1501.pt"
    te = build_embedder("osnet_x0_25", weights=str(weights), batch_size=2, backend="torch")
    assert te.backend == "torch" and te.embedding_dim == 512 and te.input_size == (256, 128)
    crops = _crops(3)
    e = te.embed(crops)  # three crops in batches of two
    assert e.shape == (3, 512) and e.dtype == np.float32
    assert np.allclose(np.linalg.norm(e, axis=1), 1.0, atol=1e-5)
    assert te.embed([]).shape == (0, 512)
    assert np.allclose(te(crops[:1]), e[:1], atol=1e-5)
    oe = build_embedder("osnet_x0_25", weights=str(weights), backend="onnx", num_threads=1)
    assert np.abs(oe.embed(crops) - e).max() < 1e-4


def test_build_embedder_errors(tmp_path, osnet_onnx):
    with pytest.raises(ValueError, match="backend"):
        build_embedder("resnet18", backend="tensorrt")
    with pytest.raises(FileNotFoundError):
        build_embedder(str(tmp_path / "missing.onnx"), backend="onnx")
    path = str(osnet_onnx[1])
    # a .onnx model path implies the onnx backend, whatever backend is asked for
    assert build_embedder(path).backend == "onnx" and build_embedder(path, backend="torch").backend == "onnx"
    assert build_embedder(path, backend="onnx").embedding_dim == 128
    assert build_embedder("osnet_x0_25", weights=path).backend == "onnx"


def test_onnx_graph_optimisation_levels_agree_and_a_bad_level_is_refused(osnet_onnx):
    from reidmot.reid.embedder import OnnxEmbedder

    _, path = osnet_onnx
    rng = np.random.default_rng(3)
    crops = [rng.integers(0, 256, (int(h), 40, 3), dtype=np.uint8) for h in (60, 120, 90)]
    ref = OnnxEmbedder(path, num_threads=1).embed(crops)
    for level in ("none", "basic", "extended"):
        np.testing.assert_allclose(OnnxEmbedder(path, num_threads=1, graph_optimization=level).embed(crops), ref,
                                   atol=1e-5)
    with pytest.raises(ValueError, match="graph_optimization"):
        OnnxEmbedder(path, graph_optimization="fastest")


def test_embedder_factory_runs_the_network_at_the_settings_input_size():
    from reidmot.online.appearance import AppearanceSettings, EmbedderFactory

    st = AppearanceSettings(model="osnet_x0_25", backend="torch", allow_untrained=True, input_size=(128, 64))
    emb = EmbedderFactory(st).get()
    assert tuple(emb.input_size) == (128, 64)
    assert "input_size" not in AppearanceSettings(model="osnet_x0_25").describe()  # old runs' records unchanged
