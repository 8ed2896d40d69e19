"""The model zoo: every model builds, embeds (L2-normalised) and classifies; OSNet/MGN/ViT specifics."""

from __future__ import annotations

import numpy as np
import pytest

torch = pytest.importorskip("torch")

from reidmot.reid.mgn import MGNBackbone, _stripe_bounds  # noqa: E402
from reidmot.reid.models import (  # noqa: E402
    EMBEDDING_DIMS,
    MODEL_NAMES,
    BNNeckHead,
    build_model,
    interpolate_pos_embedding,
    load_model,
)
from reidmot.reid.osnet import OSNET_CHANNELS, build_osnet, load_torchreid_osnet  # noqa: E402


@pytest.mark.parametrize("i,name", list(enumerate(MODEL_NAMES)))
def test_every_model_builds_embeds_and_classifies(i, name):
    d = EMBEDDING_DIMS[i % len(EMBEDDING_DIMS)]  # every d is exercised across the zoo
    size = (64, 32)
    torch.manual_seed(0)
    m = build_model(name, embedding_dim=d, num_classes=5, input_size=size)
    assert m.input_size == size and m.embedding_dim == d
    x = torch.randn(2, 3, *size)
    m.train()
    f, logits = m(x, return_logits=True)
    assert f.shape == (2, d) and logits.shape == (2, 5)
    m.eval()
    with torch.no_grad():
        e = m(x)
    assert e.shape == (2, d) and e.dtype == torch.float32
    assert torch.allclose(e.norm(dim=1), torch.ones(2), atol=1e-5)
    assert m.num_parameters() > 0


@pytest.mark.parametrize("d", EMBEDDING_DIMS)
def test_bnneck_head_every_dimension(d):
    head = BNNeckHead(64, d, num_classes=7, scale=16.0)
    f = torch.randn(8, 64)
    emb, logits = head(f, return_logits=True)
    assert emb.shape == (8, d) and logits.shape == (8, 7)
    assert torch.allclose(emb.norm(dim=1), torch.ones(8), atol=1e-5)
    assert head.proj.bias is None and head.classifier is not None
    assert not head.bn.bias.requires_grad  # BNNeck: no shift
    assert logits.abs().max() <= 16.0 + 1e-4  # cosine classifier, bounded by its scale


def test_default_input_is_256x128_and_vit_position_embeddings_interpolated():
    m = build_model("vit_b_32", embedding_dim=128)
    assert m.input_size == (256, 128)
    assert m.backbone.grid == (8, 4) and m.backbone.pos_embedding.shape == (1, 1 + 32, 768)
    pos = torch.randn(1, 1 + 14 * 14, 8)
    new = interpolate_pos_embedding(pos, (14, 14), (16, 8))
    assert new.shape == (1, 1 + 128, 8) and torch.equal(new[:, 0], pos[:, 0])
    const = torch.ones(1, 1 + 4, 3)
    assert torch.allclose(interpolate_pos_embedding(const, (2, 2), (4, 2)), torch.ones(1, 9, 3), atol=1e-5)
    with pytest.raises(ValueError, match="multiple of the patch"):
        build_model("vit_b_16", input_size=(100, 50))


def test_mgn_structure():
    m = build_model("mgn", embedding_dim=128, input_size=(256, 128)).eval()
    bb = m.backbone
    assert isinstance(bb, MGNBackbone) and bb.out_features == 8 * 256
    t = bb.trunk(torch.zeros(1, 3, 256, 128))
    assert t.shape[2:] == (16, 8)
    assert bb.branch_global(t).shape[2:] == (8, 4)  # global branch keeps the stride
    assert bb.branch_p2(t).shape[2:] == (16, 8) and bb.branch_p3(t).shape[2:] == (16, 8)
    assert _stripe_bounds(16, 3) == [(0, 5), (5, 11), (11, 16)]
    assert _stripe_bounds(16, 2) == [(0, 8), (8, 16)]


def test_osnet_layout_matches_torchreid_key_names():
    net = build_osnet("osnet_x1_0", num_classes=751)
    keys = set(net.state_dict())
    for k in ("conv1.conv.weight", "conv2.0.conv2a.conv1.weight", "conv2.0.conv2d.3.conv2.weight",
              "conv2.0.gate.fc1.weight", "conv2.0.downsample.conv.weight", "conv2.2.0.conv.weight",
              "conv5.bn.running_var", "fc.0.weight", "fc.1.running_mean", "classifier.weight", "classifier.bias"):
        assert k in keys, k
    assert set(OSNET_CHANNELS) == {"osnet_x1_0", "osnet_x0_75", "osnet_x0_5", "osnet_x0_25"}


def test_real_osnet_checkpoints_load_strictly(shared_data):
    for fname, ncls in (("osnet_x0_25_market1501.pt", 751), ("osnet_x0_25_msmt17.pth", 1041)):
        path = shared_data / "reid" / "weights" / fname
        net = build_osnet("osnet_x0_25", num_classes=ncls)
        missing, skipped = load_torchreid_osnet(net, path)
        assert missing == [] and skipped == []  # everything, classifier included
        net0 = build_osnet("osnet_x0_25", num_classes=0)
        missing, skipped = load_torchreid_osnet(net0, path)
        assert missing == [] and sorted(skipped) == ["classifier.bias", "classifier.weight"]
        sd = torch.load(path, map_location="cpu", weights_only=False)
        got = net0.state_dict()
        assert all(torch.equal(got[k], v) for k, v in sd.items() if not k.startswith("classifier"))
    with pytest.raises(ValueError, match="shape mismatch"):
        load_torchreid_osnet(build_osnet("osnet_x0_5"), shared_data / "reid" / "weights" / "osnet_x0_25_market1501.pt")
    native = load_model("osnet_x0_25", weights=str(shared_data / "reid" / "weights" / "osnet_x0_25_market1501.pt"))
    assert native.config.head == "native" and native.embedding_dim == 512
    bnneck = build_model("osnet_x0_25", 256, pretrained=shared_data / "reid" / "weights" / "osnet_x0_25_msmt17.pth")
    assert bnneck.embedding_dim == 256


def test_pretrained_true_never_downloads(tmp_path, monkeypatch):
    monkeypatch.setattr(torch.hub, "get_dir", lambda: str(tmp_path))
    with pytest.raises(FileNotFoundError, match="never downloads"):
        build_model("resnet18", pretrained=True)
    # a local torchvision state dict is accepted
    import torchvision

    tv = torchvision.models.mobilenet_v3_small(weights=None)
    torch.save(tv.state_dict(), tmp_path / "mnv3.pth")
    m = build_model("mobilenet_v3_small", 128, pretrained=tmp_path / "mnv3.pth")
    assert torch.equal(m.backbone.features[0][0].weight, tv.features[0][0].weight)
    with pytest.raises(ValueError, match="not mobilenet_v2 weights"):
        build_model("mobilenet_v2", pretrained=tmp_path / "mnv3.pth")


def test_unknown_names_and_options():
    with pytest.raises(ValueError, match="unknown model"):
        build_model("alexnet")
    with pytest.raises(ValueError, match="native"):
        build_model("resnet18", head="native")
    with pytest.raises(RuntimeError, match="num_classes=0"):
        build_model("osnet_x0_25", 128, input_size=(64, 32))(torch.zeros(2, 3, 64, 32), return_logits=True)
    assert np.isfinite(build_model("osnet_x0_25", 128, input_size=(64, 32)).num_parameters())
