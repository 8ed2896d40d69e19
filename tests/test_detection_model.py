"""PointPillars: OpenPCDet names/shapes, strict loading, pillarisation, anchors, coder, NMS."""

from __future__ import annotations

import math

import numpy as np
import pytest

torch = pytest.importorskip("torch")

from reidmot.detection.anchors import decode_boxes, encode_boxes, generate_anchors  # noqa: E402
from reidmot.detection.checkpoint import CheckpointMismatchError, load_weights  # noqa: E402
from reidmot.detection.config import PointPillarsConfig, small_config  # noqa: E402
from reidmot.detection.nms import nms_rotated_bev, rotated_bev_iou  # noqa: E402
from reidmot.detection.pillars import pillarize  # noqa: E402
from reidmot.detection.pointpillars import PointPillars  # noqa: E402


def _bn(out, prefix, c):
    for name in ("weight", "bias", "running_mean", "running_var"):
        out[f"{prefix}.{name}"] = (c,)
    out[f"{prefix}.num_batches_tracked"] = ()


def openpcdet_shapes() -> dict[str, tuple]:
    """Names and shapes of OpenPCDet's KITTI ``pointpillar.yaml`` model_state, written out by hand."""
    s: dict[str, tuple] = {"global_step": (1,), "vfe.pfn_layers.0.linear.weight": (64, 10)}
    _bn(s, "vfe.pfn_layers.0.norm", 64)
    for i, (n, cin, c) in enumerate([(3, 64, 64), (5, 64, 128), (5, 128, 256)]):
        s[f"backbone_2d.blocks.{i}.1.weight"] = (c, cin, 3, 3)
        _bn(s, f"backbone_2d.blocks.{i}.2", c)
        for k in range(n):
            s[f"backbone_2d.blocks.{i}.{4 + 3 * k}.weight"] = (c, c, 3, 3)
            _bn(s, f"backbone_2d.blocks.{i}.{5 + 3 * k}", c)
    for i, (c, stride) in enumerate([(64, 1), (128, 2), (256, 4)]):
        s[f"backbone_2d.deblocks.{i}.0.weight"] = (c, 128, stride, stride)
        _bn(s, f"backbone_2d.deblocks.{i}.1", 128)
    for name, c in (("conv_cls", 18), ("conv_box", 42), ("conv_dir_cls", 12)):
        s[f"dense_head.{name}.weight"] = (c, 384, 1, 1)
        s[f"dense_head.{name}.bias"] = (c,)
    return s


def random_state(shapes, seed=0):
    g = torch.Generator().manual_seed(seed)
    out = {}
    for k, shape in shapes.items():
        if k.endswith("num_batches_tracked") or k == "global_step":
            out[k] = torch.tensor(7, dtype=torch.long).reshape(shape)
        elif k.endswith("running_var"):
            out[k] = torch.rand(shape, generator=g) + 0.5
        else:
            out[k] = torch.randn(shape, generator=g) * 0.05
    return out


@pytest.fixture(scope="module")
def kitti_model():
    return PointPillars(PointPillarsConfig())


def test_state_dict_matches_openpcdet_names_and_shapes(kitti_model):
    expected = openpcdet_shapes()
    got = {k: tuple(v.shape) for k, v in kitti_model.state_dict().items()}
    assert got == expected


def test_strict_load_of_openpcdet_style_checkpoint(kitti_model, tmp_path):
    state = random_state(openpcdet_shapes())
    path = tmp_path / "pointpillar_7728.pth"
    torch.save({"model_state": state, "epoch": 80, "it": 1000, "version": "pcdet+0.3.0"}, path)
    ckpt = load_weights(kitti_model, path)
    assert ckpt["epoch"] == 80
    sd = kitti_model.state_dict()
    for k, v in state.items():
        assert torch.equal(sd[k], v), k


def test_mismatched_checkpoint_lists_every_bad_key(kitti_model):
    state = random_state(openpcdet_shapes())
    del state["dense_head.conv_dir_cls.bias"]
    state["dense_head.conv_extra.weight"] = torch.zeros(3)
    state["dense_head.conv_cls.weight"] = torch.zeros(6, 384, 1, 1)  # a one-class head
    with pytest.raises(CheckpointMismatchError) as info:
        load_weights(kitti_model, {"model_state": state}, source="bad.pth")
    err = info.value
    assert err.missing == ["dense_head.conv_dir_cls.bias"]
    assert err.unexpected == ["dense_head.conv_extra.weight"]
    assert [m[0] for m in err.mismatched] == ["dense_head.conv_cls.weight"]
    msg = str(err)
    assert (
        "bad.pth" in msg
        and "missing keys (1)" in msg
        and "(6, 384, 1, 1)" in msg
        and "(18, 384, 1, 1)" in msg
    )


def _reference_pillars(points, rng_min, vs, grid, max_points, max_pillars):
    """Straightforward loop implementation of spconv's VoxelGenerator semantics."""
    pillars, order = {}, []
    for p in points:
        ix = int(np.floor((p[0] - rng_min[0]) / vs[0]))
        iy = int(np.floor((p[1] - rng_min[1]) / vs[1]))
        iz = int(np.floor((p[2] - rng_min[2]) / vs[2]))
        if not (0 <= ix < grid[0] and 0 <= iy < grid[1] and 0 <= iz < grid[2]):
            continue
        key = (iy, ix)
        if key not in pillars:
            if len(order) >= max_pillars:
                continue
            pillars[key] = []
            order.append(key)
        if len(pillars[key]) < max_points:
            pillars[key].append(p)
    return order, pillars


def test_pillarize_matches_reference_loop():
    rng = np.random.default_rng(1)
    # clustered points so that some pillars overflow max_points
    centres = rng.uniform([0, -2, -2], [4, 2, 0], size=(30, 3))
    pts = np.concatenate(
        [
            centres[rng.integers(0, 30, 2000)] + rng.normal(0, 0.05, (2000, 3)),
            rng.uniform([-1, -3, -4], [5, 3, 2], size=(500, 3)),
        ]
    )
    pts = np.column_stack([pts, rng.random(len(pts))]).astype(np.float32)
    pr, vs = (0.0, -2.56, -3.0, 3.84, 2.56, 1.0), (0.16, 0.16, 4.0)
    out = pillarize(torch.from_numpy(pts), pr, vs, max_points=8, max_pillars=150)
    order, ref = _reference_pillars(pts, pr[:3], vs, (24, 32, 1), 8, 150)
    assert len(out) == len(order) == 150
    for i, key in enumerate(order):
        assert tuple(out.coords[i, 2:].tolist()) == key
        n = len(ref[key])
        assert int(out.num_points[i]) == n
        np.testing.assert_array_equal(out.points[i, :n].numpy(), np.array(ref[key]))
        assert not out.points[i, n:].any()
    assert (out.coords[:, 1] == 0).all() and (out.coords[:, 0] == 0).all()


def test_pillar_feature_offsets():
    """The 10 PFN inputs: raw point, offset to the pillar mean, offset to the pillar centre."""
    cfg = small_config()
    model = PointPillars(cfg)
    vfe = model.vfe
    captured = {}
    layer = vfe.pfn_layers[0]

    def hook(module, inputs, output):
        captured["x"] = inputs[0].detach().clone()

    layer.linear.register_forward_hook(hook)
    x0, y0 = cfg.point_cloud_range[0], cfg.point_cloud_range[1]
    pts = torch.tensor([[x0 + 0.17, y0 + 0.33, -1.0, 0.5], [x0 + 0.30, y0 + 0.35, 0.0, 0.1]])
    pillars = pillarize(pts, cfg.point_cloud_range, cfg.voxel_size, cfg.max_points_per_pillar, 10)
    assert pillars.coords[0].tolist() == [0, 0, 2, 1]
    vfe.eval()
    mean = pts[:, :3].mean(0)
    centre = torch.tensor([x0 + 0.16 * 1.5, y0 + 0.16 * 2.5, -1.0])
    outputs = []
    for packed in (False, True):
        vfe.packed = packed
        outputs.append(vfe(pillars))
        f = captured["x"][0] if not packed else captured["x"]  # dense (P, S, 10) or packed (M, 10)
        np.testing.assert_allclose(f[:2, :4].numpy(), pts.numpy(), atol=1e-6)
        np.testing.assert_allclose(f[:2, 4:7].numpy(), (pts[:, :3] - mean).numpy(), atol=1e-6)
        np.testing.assert_allclose(f[:2, 7:10].numpy(), (pts[:, :3] - centre).numpy(), atol=1e-5)
        if not packed:
            assert not f[2:].any()  # padding slots are zero
        else:
            assert f.shape[0] == 2
    np.testing.assert_allclose(outputs[0].detach().numpy(), outputs[1].detach().numpy(), atol=1e-6)


def test_kitti_anchor_layout():
    cfg = PointPillarsConfig()
    a = generate_anchors(cfg)
    assert a.shape == (248, 216, 3, 2, 7)
    assert cfg.num_anchors_per_location == 6 and cfg.feature_map_size == (216, 248)
    np.testing.assert_allclose(a[0, 0, 0, 0].numpy(), [0, -39.68, -1.0, 3.9, 1.6, 1.56, 0.0], atol=1e-5)
    np.testing.assert_allclose(
        a[-1, -1, 2, 1].numpy(), [69.12, 39.68, 0.265, 1.76, 0.6, 1.73, 1.57], atol=1e-5
    )
    np.testing.assert_allclose(a[0, 1, 1, 0, 0].item(), 69.12 / 215, atol=1e-5)
    # the head's flattened order is (y, x, class, rotation)
    flat = a.reshape(-1, 7)
    np.testing.assert_allclose(flat[6 * 217 + 2 + 1].numpy(), a[1, 1, 1, 1].numpy())


def test_box_coder_round_trip():
    g = torch.Generator().manual_seed(0)
    anchors = torch.tensor([[10.0, 2.0, -1.0, 3.9, 1.6, 1.56, 0.0], [5.0, -3.0, 0.265, 0.8, 0.6, 1.73, 1.57]])
    boxes = anchors + torch.randn(2, 7, generator=g) * torch.tensor([0.5, 0.5, 0.2, 0.1, 0.1, 0.1, 1.0])
    codes = encode_boxes(boxes, anchors)
    np.testing.assert_allclose(decode_boxes(codes, anchors).numpy(), boxes.numpy(), atol=1e-5)
    np.testing.assert_allclose(
        codes[0, 0].item(), (boxes[0, 0] - 10.0).item() / math.hypot(3.9, 1.6), rtol=1e-5
    )


def test_direction_decoding_picks_the_bin():
    cfg = small_config()
    model = PointPillars(cfg)
    n = model.anchors.shape[0]
    box = torch.zeros(1, n, 7)
    box[0, :, 6] = 0.3  # residual heading; anchors have 0 or 1.57
    dirs = torch.zeros(1, n, 2)
    dirs[0, :, 1] = 1.0  # bin 1: heading in [offset + pi, offset + 2 pi)
    heading = model.decode(box, dirs)[0, :, 6]
    off = cfg.dir_offset
    assert ((heading >= off + math.pi - 1e-5) & (heading < off + 2 * math.pi + 1e-5)).all()
    expected = torch.where(model.anchors[:, 6] > 1, 1.87 + math.pi, 0.3 + 2 * math.pi)  # the axis, in bin 1
    np.testing.assert_allclose(heading.numpy(), expected.numpy(), atol=1e-5)


def _shapely_iou(a, b):
    from shapely.geometry import Polygon

    def poly(x):
        c, s = math.cos(x[6]), math.sin(x[6])
        pts = [
            (x[0] + c * u - s * v, x[1] + s * u + c * v)
            for u, v in (
                (x[3] / 2, x[4] / 2),
                (-x[3] / 2, x[4] / 2),
                (-x[3] / 2, -x[4] / 2),
                (x[3] / 2, -x[4] / 2),
            )
        ]
        return Polygon(pts)

    pa, pb = poly(a), poly(b)
    inter = pa.intersection(pb).area
    return inter / (pa.area + pb.area - inter)


def _random_boxes(rng, n, spread=6.0):
    return np.column_stack(
        [
            rng.uniform(0, spread, n),
            rng.uniform(-spread / 2, spread / 2, n),
            np.zeros(n),
            rng.uniform(0.5, 4, n),
            rng.uniform(0.4, 2, n),
            np.ones(n),
            rng.uniform(-np.pi, np.pi, n),
        ]
    )


def test_rotated_bev_iou_matches_shapely():
    pytest.importorskip("shapely")
    rng = np.random.default_rng(2)
    a, b = _random_boxes(rng, 12), _random_boxes(rng, 9)
    iou = rotated_bev_iou(a, b)
    ref = np.array([[_shapely_iou(x, y) for y in b] for x in a])
    np.testing.assert_allclose(iou, ref, atol=1e-9)
    assert (ref > 0.05).sum() > 5


def test_nms_matches_brute_force():
    rng = np.random.default_rng(3)
    boxes = _random_boxes(rng, 200, spread=15.0)
    scores = rng.random(200)
    for thresh in (0.01, 0.3):
        keep = nms_rotated_bev(boxes, scores, thresh)
        iou = rotated_bev_iou(boxes, boxes)
        ref, alive = [], np.ones(200, bool)
        for i in np.argsort(-scores):
            if alive[i]:
                ref.append(i)
                alive &= ~(iou[i] > thresh)
        assert keep.tolist() == ref
    assert len(nms_rotated_bev(boxes, scores, 0.01, pre_max=50, post_max=5)) == 5
    assert nms_rotated_bev(np.zeros((0, 7)), np.zeros(0), 0.1).shape == (0,)


def test_forward_shapes_small_model():
    torch.manual_seed(0)
    cfg = small_config(classes=("Car", "Pedestrian"))
    model = PointPillars(cfg).eval()
    rng = np.random.default_rng(0)
    pts = np.column_stack(
        [rng.uniform(0, 30, (3000, 2)) * [1, 1] - [0, 15], rng.uniform(-2, 0, 3000), rng.random(3000)]
    ).astype(np.float32)
    p = pillarize(torch.from_numpy(pts), cfg.point_cloud_range, cfg.voxel_size, 32, cfg.max_pillars_test)
    with torch.no_grad():
        cls, box, dirs = model(p, batch_size=1)
    nx, ny = cfg.feature_map_size
    n = nx * ny * cfg.num_anchors_per_location
    assert cls.shape == (1, n, 2) and box.shape == (1, n, 7) and dirs.shape == (1, n, 2)
    assert model.anchors.shape == (n, 7)
    assert torch.isfinite(cls).all() and torch.isfinite(box).all()
