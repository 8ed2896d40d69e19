"""PointPillars training: targets, losses, augmentation, packed PFN, short training with resume, evaluation."""

from __future__ import annotations

import copy
import dataclasses
import math

import numpy as np
import pytest

torch = pytest.importorskip("torch")

from reidmot.detection.anchors import encode_boxes, generate_anchors  # noqa: E402
from reidmot.detection.checkpoint import read_checkpoint  # noqa: E402
from reidmot.detection.config import small_config  # noqa: E402
from reidmot.detection.detector import PointPillarsDetector  # noqa: E402
from reidmot.detection.losses import direction_targets, pointpillars_loss, sigmoid_focal_loss  # noqa: E402
from reidmot.detection.pillars import collate_pillars, pillarize  # noqa: E402
from reidmot.detection.pointpillars import PointPillars  # noqa: E402
from reidmot.detection.synthetic import ScannerConfig, write_synthetic_dataset  # noqa: E402
from reidmot.detection.targets import assign_targets, nearest_bev_iou  # noqa: E402
from reidmot.detection.train import (  # noqa: E402
    TrainConfig,
    augment,
    load_samples,
    precision_recall,
    prepare,
    train,
)

SCANNER = ScannerConfig(num_beams=24, azimuth_step=0.6)


def tiny_config(**kw):
    base = dict(x_range=(0.0, 10.24), y_half=5.12, layer_nums=(1, 1, 1), num_filters=(8, 8, 16),
                num_upsample_filters=(8, 8, 8), pfn_filters=(8,))
    base.update(kw)
    return small_config(**base)


@pytest.fixture(scope="module")
def synth_root(tmp_path_factory):
    root = tmp_path_factory.mktemp("synth")
    write_synthetic_dataset(root, num_sequences=2, num_frames=3, seed=3, x_max=9.0, num_clutter=4,
                            num_pedestrians=(2, 4), scanner=SCANNER)
    return root


def test_nearest_bev_iou_snaps_orientation():
    a = torch.tensor([[0.0, 0.0, 0.0, 4.0, 2.0, 1.0, 0.0]])
    b = torch.tensor([[0.0, 0.0, 0.0, 4.0, 2.0, 1.0, math.pi / 2 + 0.1], [0.0, 0.0, 0.0, 4.0, 2.0, 1.0, math.pi]])
    iou = nearest_bev_iou(a, b)
    np.testing.assert_allclose(iou.numpy(), [[4.0 / 12.0, 1.0]], atol=1e-6)


def test_assign_targets_thresholds_and_forced_match():
    cfg = small_config(classes=("Car", "Pedestrian"))
    anchors = generate_anchors(cfg)  # (ny, nx, 2, 2, 7)
    ped_anchor = anchors[40, 30, 1, 0]
    car_anchor = anchors[60, 90, 0, 1]
    gt = torch.stack([ped_anchor + torch.tensor([0.02, 0, 0, 0, 0, 0, 0.1]), car_anchor])
    labels, targets = assign_targets(anchors, gt, torch.tensor([2, 1]), cfg)
    lab = labels.view(anchors.shape[:4])
    tg = targets.view(*anchors.shape[:4], 7)
    assert lab[40, 30, 1, 0] == 2 and lab[60, 90, 0, 1] == 1
    # a class's anchors are matched to that class only
    assert lab[40, 30, 0, 0] != 2 and lab[60, 90, 1, 1] != 1
    np.testing.assert_allclose(tg[40, 30, 1, 0].numpy(), encode_boxes(gt[:1], ped_anchor[None])[0].numpy(), atol=1e-6)
    np.testing.assert_allclose(tg[60, 90, 0, 1].numpy(), 0, atol=1e-6)
    # far away: background; positives only where matched
    assert lab[0, 0].eq(0).all()
    assert set(lab.unique().tolist()) <= {-1, 0, 1, 2}
    # a box too small for any anchor to reach the threshold still gets its best anchor (forced)
    tiny = anchors[20, 20, 1, 0].clone()
    tiny[3:5] = 0.2
    labels, _ = assign_targets(anchors, tiny[None], torch.tensor([2]), cfg)
    assert (labels == 2).sum() >= 1
    labels, _ = assign_targets(anchors, torch.zeros((0, 7)), torch.zeros(0, dtype=torch.long), cfg)
    assert (labels == 0).all()


def test_losses_are_zero_for_perfect_box_predictions():
    cfg = small_config()
    anchors = generate_anchors(cfg).reshape(-1, 7)
    n = anchors.shape[0]
    labels = torch.zeros(1, n, dtype=torch.long)
    labels[0, :5] = 1
    labels[0, 5:10] = -1
    targets = torch.zeros(1, n, 7)
    targets[0, :5] = torch.tensor([0.1, -0.2, 0.05, 0.1, 0.0, -0.1, 0.3])
    dir_t = direction_targets(anchors[None], targets, cfg)
    dirs = torch.full((1, n, 2), -20.0)
    dirs.scatter_(-1, dir_t[..., None], 20.0)
    cls = torch.full((1, n, 1), -20.0)
    cls[0, :5] = 20.0
    loss, parts = pointpillars_loss(cls, targets.clone(), dirs, labels, targets, anchors, cfg)
    assert parts["loc"] < 1e-6 and parts["dir"] < 1e-6 and parts["cls"] < 1e-6 and parts["positives"] == 5
    # a heading off by pi has zero sin-difference loss but the direction loss catches it
    flipped = targets.clone()
    flipped[0, :5, 6] += math.pi
    _, parts = pointpillars_loss(cls, flipped, -dirs, labels, targets, anchors, cfg)
    assert parts["loc"] < 1e-6 and parts["dir"] > 1.0


def test_focal_loss_formula():
    logits = torch.tensor([2.0, -1.0])
    t = torch.tensor([1.0, 0.0])
    p = torch.sigmoid(logits)
    expected = torch.tensor([0.25 * (1 - p[0]) ** 2 * -torch.log(p[0]), 0.75 * p[1] ** 2 * -torch.log(1 - p[1])])
    np.testing.assert_allclose(sigmoid_focal_loss(logits, t, 0.25, 2.0).numpy(), expected.numpy(), rtol=1e-5)


def test_augmentation_keeps_points_in_boxes():
    rng = np.random.default_rng(0)
    box = np.array([[5.0, 1.0, -0.8, 0.8, 0.6, 1.7, 0.4]])
    local = rng.uniform(-0.5, 0.5, (200, 3)) * box[0, 3:6] * 0.9
    c, s = np.cos(0.4), np.sin(0.4)
    pts = np.column_stack([box[0, 0] + c * local[:, 0] - s * local[:, 1], box[0, 1] + s * local[:, 0] + c * local[:, 1],
                           box[0, 2] + local[:, 2], rng.random(200)]).astype(np.float32)
    for seed in range(5):
        p2, b2 = augment(pts, box, np.random.default_rng(seed), TrainConfig())
        d = p2[:, :2] - b2[0, :2]
        c, s = np.cos(-b2[0, 6]), np.sin(-b2[0, 6])
        u, v = c * d[:, 0] - s * d[:, 1], s * d[:, 0] + c * d[:, 1]
        assert (np.abs(u) <= b2[0, 3] / 2 + 1e-5).all() and (np.abs(v) <= b2[0, 4] / 2 + 1e-5).all()
        assert (np.abs(p2[:, 2] - b2[0, 2]) <= b2[0, 5] / 2 + 1e-5).all()
        np.testing.assert_allclose(p2[:, 3], pts[:, 3])


def test_packed_pfn_equals_dense():
    cfg = tiny_config()
    torch.manual_seed(0)
    rng = np.random.default_rng(0)
    pts = np.column_stack([rng.uniform(0, 10, 4000), rng.uniform(-5, 5, 4000), rng.uniform(-2, 0.5, 4000),
                           rng.random(4000)]).astype(np.float32)
    pts[:600, :2] = rng.normal([3, 1], 0.05, (600, 2))  # overfull pillars
    p = collate_pillars([pillarize(torch.from_numpy(pts[:2000]), cfg.point_cloud_range, cfg.voxel_size, 32, 5000),
                         pillarize(torch.from_numpy(pts[2000:]), cfg.point_cloud_range, cfg.voxel_size, 32, 5000, 1)])
    dense = PointPillars(cfg).vfe
    packed = copy.deepcopy(dense)
    dense.packed = False
    for mode in (True, False):
        dense.train(mode)
        packed.train(mode)
        a, b = packed(p), dense(p)
        np.testing.assert_allclose(a.detach().numpy(), b.detach().numpy(), atol=1e-5)
        na, nb = packed.pfn_layers[0].norm, dense.pfn_layers[0].norm
        np.testing.assert_allclose(na.running_var.numpy(), nb.running_var.numpy(), rtol=1e-5)
        np.testing.assert_allclose(na.running_mean.numpy(), nb.running_mean.numpy(), atol=1e-6)
        if mode:
            ga = torch.autograd.grad(a.square().sum(), packed.pfn_layers[0].linear.weight)[0]
            gb = torch.autograd.grad(b.square().sum(), dense.pfn_layers[0].linear.weight)[0]
            np.testing.assert_allclose(ga.numpy(), gb.numpy(), rtol=1e-3, atol=1e-3 * float(gb.abs().max()))


def test_precision_recall_matching():
    gt = [np.array([[0, 1.5, 10, 0, 0.8, 0.6, 1.7], [3, 1.5, 12, 0, 0.8, 0.6, 1.7]]), np.zeros((0, 7))]
    pred = [np.array([[0, 1.5, 10, 0, 0.8, 0.6, 1.7], [0.05, 1.5, 10, 0, 0.8, 0.6, 1.7], [8, 1.5, 12, 0, 1, 1, 1]]),
            np.array([[1, 1.5, 5, 0, 0.8, 0.6, 1.7]])]
    scores = [np.array([0.9, 0.8, 0.2]), np.array([0.6])]
    r = precision_recall(pred, scores, gt, 0.5, score_threshs=(0.1, 0.5))
    assert r["num_gt"] == 2 and r["num_pred"] == 4
    assert r["at"]["0.1"] == {"tp": 1, "fp": 3, "fn": 1, "precision": 0.25, "recall": 0.5}
    assert r["at"]["0.5"]["precision"] == pytest.approx(1 / 3)
    assert r["ap"] == pytest.approx(0.5)
    # a "don't care" box absorbs the prediction that matches it
    r = precision_recall(pred, scores, gt, 0.5, score_threshs=(0.1,),
                         ignore_boxes=[np.zeros((0, 7)), np.array([[1, 1.5, 5, 0, 0.8, 0.6, 1.7]])])
    assert r["num_pred"] == 3 and r["at"]["0.1"]["fp"] == 2


def test_count_points_in_boxes():
    from reidmot.detection.train import count_points_in_boxes

    pts = np.array([[1.0, 0.0, 0.0], [1.3, 0.0, 0.0], [1.0, 0.45, 0.0], [1.0, 0.0, 1.0]])
    boxes = np.array([[1.0, 0.0, 0.0, 0.8, 0.4, 1.0, 0.0], [1.0, 0.0, 0.0, 0.8, 0.4, 1.0, math.pi / 2]])
    assert count_points_in_boxes(pts, boxes).tolist() == [2, 1]


def test_short_training_resumes_and_detects(synth_root, tmp_path):
    samples = load_samples(synth_root)
    assert len(samples) == 6 and all(len(s.gt_names) for s in samples)
    cfg = tiny_config(max_pillars_train=3000)
    pts, boxes, labels = prepare(samples[0], cfg, np.random.default_rng(0), TrainConfig())
    assert len(boxes) >= 1 and (labels == 1).all() and pts.shape[1] == 4
    tcfg = TrainConfig(epochs=2, batch_size=3, seed=1)
    full = train(cfg, tcfg, samples, tmp_path / "full", progress=False)
    assert len(full["history"]) == 2 and "evaluation" not in full
    ckpt = read_checkpoint(tmp_path / "full" / "latest.pth")
    assert ckpt["epoch"] == 2 and ckpt["reidmot"]["format"] == "reidmot-pointpillars-v1"
    assert not (tmp_path / "full" / "checkpoint_epoch_1.pth").exists()
    # the same run interrupted after one epoch, then resumed, follows the same trajectory
    part = tmp_path / "part"
    first = train(cfg, tcfg, samples, part, progress=False, stop_after=1)
    assert first["epochs_done"] == 1 and read_checkpoint(part / "latest.pth")["epoch"] == 1
    again = train(cfg, tcfg, samples, part, progress=False, val_samples=samples[:2])
    assert [h["epoch"] for h in again["history"]] == [1, 2]
    for h_a, h_b in zip(again["history"], full["history"], strict=True):
        assert h_a["loss"] == pytest.approx(h_b["loss"], rel=1e-4)
    w_a = read_checkpoint(part / "latest.pth")["model_state"]
    w_b = ckpt["model_state"]
    for k in w_b:
        np.testing.assert_allclose(w_a[k].double().numpy(), w_b[k].double().numpy(), rtol=1e-3, atol=1e-5)
    assert "evaluation" in again and again["evaluation"]["num_gt"] > 0
    assert (part / "metrics.json").is_file()
    with pytest.raises(ValueError, match="different model config"):
        train(tiny_config(num_filters=(8, 8, 8)), tcfg, samples, part, progress=False)
    det = PointPillarsDetector(checkpoint=part / "latest.pth", classes=("Pedestrian",), score_thresh=0.0)
    assert det.cfg == dataclasses.replace(cfg, score_thresh=0.0)
    d = det.detect_scan(samples[0].points(), samples[0].calib, samples[0].image_size)
    assert len(d) > 0 and np.isfinite(d.boxes).all()


def test_loss_decreases_on_a_fixed_batch(synth_root):
    torch.manual_seed(0)
    samples = load_samples(synth_root)[:2]
    cfg = tiny_config()
    model = PointPillars(cfg).train()
    anchors = generate_anchors(cfg)
    from reidmot.detection.train import _batch_loss

    batch = [prepare(s, cfg, None, None) for s in samples]
    opt = torch.optim.AdamW(model.parameters(), lr=3e-3)
    losses = []
    for _ in range(12):
        loss, parts = _batch_loss(model, batch, anchors, cfg, "cpu")
        opt.zero_grad()
        loss.backward()
        opt.step()
        losses.append(parts["loss"])
    assert losses[-1] < 0.7 * losses[0]
