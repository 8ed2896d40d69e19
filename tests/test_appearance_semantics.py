"""Tests that fail when the appearance/tracking behaviour is wrong (issue 10, section 5): AB3DMOT's
noise constants as literals, the EMA convention, CMA with several embeddings, the two-step distance
gate, embeddings aligned with their detections when crops are skipped, and a study row that
differs from geometry when appearance is informative."""

from __future__ import annotations

import json

import numpy as np
import pytest
from helpers_synth import P2
from PIL import Image

from reidmot.data.calibration import write_calibration
from reidmot.data.detections import Detections3D, write_ab3dmot_detections
from reidmot.geometry.boxes import boxes_to_kitti_hwlxyzr
from reidmot.geometry.frames import Calibration
from reidmot.geometry.projection import project_boxes_to_image
from reidmot.tracking.config import TrackerConfig, get_preset
from reidmot.tracking.kalman import CompactKalman, KalmanModel
from reidmot.tracking.memory import CumulativeMeanMemory, EMAMemory, build_memory
from reidmot.tracking.tracker import Tracker


def ped(x, z, ry=0.0):
    return [x, 1.6, z, ry, 0.8, 0.6, 1.75]


def unit(v):
    v = np.asarray(v, dtype=np.float32)
    return v / np.linalg.norm(v, axis=-1, keepdims=True)


def dets(*boxes, emb=None):
    b = np.array(boxes, dtype=float).reshape(-1, 7)
    return Detections3D(b, embeddings=emb, boxes2d=np.tile([1.0, 2.0, 30.0, 80.0], (len(b), 1)))


# ----------------------------------------------------------------- AB3DMOT's Kalman constants, literally
# AB3DMOT_libs/kalman_filter.py (xinshuoweng/AB3DMOT): filterpy's defaults P = Q = R = I, then
#   kf.P[7:, 7:] *= 1000.; kf.P *= 10.; kf.Q[7:, 7:] *= 0.01   (R stays I)
AB3DMOT_P0 = np.diag([10.0, 10.0, 10.0, 10.0, 10.0, 10.0, 10.0, 10000.0, 10000.0, 10000.0])
AB3DMOT_Q = np.diag([1.0, 1.0, 1.0, 1.0, 1.0, 1.0, 1.0, 0.01, 0.01, 0.01])
AB3DMOT_R = np.eye(7)


def test_kalman_noise_constants_are_ab3dmots_literal_values():
    m = KalmanModel()
    np.testing.assert_array_equal(m.P0, AB3DMOT_P0)
    np.testing.assert_array_equal(m.Q, AB3DMOT_Q)
    np.testing.assert_array_equal(m.R, AB3DMOT_R)
    np.testing.assert_array_equal(CompactKalman().cov0, [10.0, 0.0, 10000.0, 10.0])


def test_tracker_runs_ab3dmots_noise_model():
    """The tracker's own covariances: P0 at birth, F P0 Fᵀ + Q after one prediction, and the first
    update of a track seen twice at the same place (literal numbers, no model fields)."""
    tr = Tracker(get_preset("ab3dmot"))
    tr.update(dets(ped(0, 10)))
    np.testing.assert_array_equal(tr.P[0], AB3DMOT_P0)
    tr.update(None)
    F = np.eye(10)
    F[0, 7] = F[1, 8] = F[2, 9] = 1.0
    np.testing.assert_allclose(tr.P[0], F @ AB3DMOT_P0 @ F.T + AB3DMOT_Q)
    # position block after predict: a = 10 + 10000 + 1 = 10011, b = 10000, c = 10000.01;
    # a measurement 1 m further in x: gain a/(a+1) on x, b/(a+1) on vx
    tr2 = Tracker(get_preset("ab3dmot"))
    tr2.update(dets(ped(0, 10)))
    tr2.update(dets(ped(1, 10)))
    assert tr2.x[0, 0] == pytest.approx(10011 / 10012)
    assert tr2.x[0, 7] == pytest.approx(10000 / 10012)


# ----------------------------------------------------------------- memories
def test_ema_default_convention_weighs_the_new_detection():
    """The paper's EMA, e_t = α f + (1 − α) e_{t−1} with α = 0.9, is the default everywhere."""
    e1, e2 = unit([[1, 0]]), unit([[0, 1]])
    for mem in (EMAMemory(), EMAMemory(alpha=0.9), build_memory("ema"), build_memory("ema", ema_alpha=0.9)):
        mem.add(e1, 1)
        mem.update(np.array([0]), e2)
        np.testing.assert_allclose(mem.templates[0], [0.1, 0.9], atol=1e-6)
    assert TrackerConfig().ema_convention == "new" and get_preset("paper_ema").ema_convention == "new"
    tr = Tracker(get_preset("paper_ema").replace(min_hits=1))
    tr.update(dets(ped(0, 10), emb=e1))
    tr.update(dets(ped(0, 10), emb=e2))
    np.testing.assert_allclose(tr.memory.templates[0], [0.1, 0.9], atol=1e-6)


def test_cma_is_the_mean_of_all_embeddings_not_a_running_half():
    """With three embeddings the cumulative mean is (e1 + e2 + e3)/3, where a fixed 0.5/0.5 average
    would give e3/2 + (e1 + e2)/4; and four: a quarter each."""
    e = unit(np.eye(4))
    c = CumulativeMeanMemory()
    c.add(e[:1], 1)
    c.update(np.array([0]), e[1:2])
    c.update(np.array([0]), e[2:3])
    np.testing.assert_allclose(c.templates[0], [1 / 3, 1 / 3, 1 / 3, 0], atol=1e-6)
    c.update(np.array([0]), e[3:4])
    np.testing.assert_allclose(c.templates[0], [0.25, 0.25, 0.25, 0.25], atol=1e-6)
    tr = Tracker(get_preset("paper_2_step").replace(min_hits=1))
    for i in range(3):
        tr.update(dets(ped(0, 10), emb=e[i:i + 1]))
    np.testing.assert_allclose(tr.memory.templates[0], [1 / 3, 1 / 3, 1 / 3, 0], atol=1e-6)


# ----------------------------------------------------------------- two-step distance gate: the accepting case
def test_two_step_distance_gate_accepts_within_and_rejects_beyond():
    e = unit([[1, 0]])
    for gate, recovered in ((5.0, True), (3.0, False), (None, True)):
        cfg = get_preset("paper").replace(min_hits=1, association="two_step", two_step_max_distance=gate)
        tr = Tracker(cfg)
        for _ in range(3):
            tr.update(dets(ped(0, 10), emb=e))
        tr.update(dets(ped(4, 10), emb=e))  # 4 m away: no overlap, same appearance
        assert (tr.ids.tolist() == [1]) is recovered, gate
        assert tr.last_matches.stage.tolist() == ([1] if recovered else [])


# ----------------------------------------------------------------- embeddings stay aligned with detections
class ColumnEmbedder:
    """Embeds a crop as (mean red, 1): the red channel of the test image encodes the image column."""

    def embed(self, crops):
        return np.array([[c[..., 0].mean() / 255.0, 1.0] for c in crops], dtype=np.float32)


class _Seq:
    def __init__(self, root, image):
        self.root, self.name, self._image = root, "0000", image

    def calibration(self):
        return Calibration(P2=P2)

    def image_path(self, frame):
        return self._image


def test_embeddings_stay_aligned_with_detections_when_crops_are_skipped(tmp_path):
    from reidmot.data.kitti_reid import normalize_aspect
    from reidmot.online.appearance import AppearanceSettings, compute_sequence_embeddings, cut_detection_crops

    img = np.zeros((375, 1242, 3), dtype=np.uint8)
    img[..., 0] = (np.arange(1242) * 255 // 1241).astype(np.uint8)[None, :]
    img[..., 1] = 80
    path = tmp_path / "000000.png"
    Image.fromarray(img).save(path)
    boxes = np.array([ped(-3, 10), ped(0, -5), ped(1, 200), ped(3, 10), ped(-1, 12)])  # 1: behind, 2: tiny
    settings = AppearanceSettings(model="test")
    emb, _, info = compute_sequence_embeddings(ColumnEmbedder(), _Seq(tmp_path, path), {0: Detections3D(boxes)}, 1,
                                               settings)
    rows = emb[0]
    assert rows.shape == (5, 2) and info["crops_skipped"] == 2 and info["crops_embedded"] == 3
    assert np.isnan(rows[1]).all() and np.isnan(rows[2]).all()
    # each kept row is the embedding of that detection's own crop
    b2, valid = project_boxes_to_image(boxes, P2, (1242, 375))
    b2[valid] = normalize_aspect(b2[valid], settings.crop_aspect)
    for i in (0, 3, 4):
        crops, used = cut_detection_crops(img, b2[i:i + 1], valid[i:i + 1], 16, 6)
        assert used[0]
        np.testing.assert_allclose(rows[i], ColumnEmbedder().embed(crops)[0], atol=1e-6)
    assert rows[0, 0] < rows[4, 0] < rows[3, 0]  # left to right in the image


# ----------------------------------------------------------------- a study row differs when appearance informs
COLOURS = [(220, 30, 30), (30, 200, 40)]


def _jump_dataset(root, frames=40):
    """Two people. Person 0 stands at x = −2, is hidden (no label, no detection) for frames 15–17 and
    reappears 3.5 m to the right: geometry cannot bridge the jump, its colour can. Person 1 stands
    still far away. Images paint each labelled person in its colour on grey."""
    calib = Calibration(P2=P2)
    split = root / "training"
    write_calibration(split / "calib" / "0000.txt", calib)
    lines, det = [], {}
    img_dir = split / "image_02" / "0000"
    img_dir.mkdir(parents=True)
    for f in range(frames):
        present = [(0, ped(-2.0 if f < 15 else 1.5, 10.0))] if not 15 <= f <= 17 else []
        present.append((1, ped(-4.5, 16.0)))
        boxes = np.array([b for _, b in present])
        b2, valid = project_boxes_to_image(boxes, P2, (1242, 375))
        raw = boxes_to_kitti_hwlxyzr(boxes)
        img = np.full((375, 1242, 3), 110, dtype=np.uint8)
        for (tid, _), bb, r in zip(present, b2, raw, strict=True):
            h, w, l, x, y, z, ry = r
            lines.append(f"{f} {tid} Pedestrian 0 0 0.0 {bb[0]:.2f} {bb[1]:.2f} {bb[2]:.2f} {bb[3]:.2f} "
                         f"{h:.3f} {w:.3f} {l:.3f} {x:.3f} {y:.3f} {z:.3f} {ry:.3f}")
            img[int(bb[1]):int(bb[3]), int(bb[0]):int(bb[2])] = COLOURS[tid]
        Image.fromarray(img).save(img_dir / f"{f:06d}.png")
        det[f] = Detections3D(boxes, scores=np.full(len(boxes), 5.0), boxes2d=b2, alphas=np.zeros(len(boxes)))
    (split / "label_02").mkdir(parents=True)
    (split / "label_02" / "0000.txt").write_text("\n".join(lines) + "\n")
    write_ab3dmot_detections(root / "detections" / "0000.txt", det)
    return root, root / "detections"


def test_study_appearance_row_differs_from_geometry_when_appearance_is_informative(tmp_path):
    from reidmot.cli import main

    root, det = _jump_dataset(tmp_path / "kitti")
    out = tmp_path / "grid"
    rc = main(["study", "grid", "--kitti-root", str(root), "--detections", str(det), "--split", "0000",
               "--preset", "paper", "--assoc", "giou,two_step", "--memory", "cma",
               "--reid-model", "color_histogram", "--out", str(out)])
    assert rc == 0
    rows = {r["label"]: r for r in json.loads((out / "table.json").read_text())}
    geo, app = rows["giou (geometry only)"], rows["two_step / cma"]
    assert app["IDSW"] < geo["IDSW"] and app["AssA"] > geo["AssA"] + 10.0  # the colour bridges the jump
