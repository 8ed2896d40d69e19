"""The streaming Pipeline: one frame in, tracks out; the same answer as the KITTI runner; bad stamps rejected;
missing or late images fall back to geometry."""

from __future__ import annotations

import logging

import numpy as np
import pytest
from helpers_synth import make_dataset
from test_appearance_pipeline import CountingEmbedder, paint_images

from reidmot.data.detections import read_detections
from reidmot.data.kitti import KittiTracking
from reidmot.data.results import rows_from_tracks
from reidmot.online.appearance import AppearanceSettings, _read_image, appearance_hook_factory
from reidmot.online.pipeline import STAGES, Pipeline, SensorFrame, StampError
from reidmot.online.run import RunSettings, track_run
from reidmot.tracking.config import get_preset


@pytest.fixture
def dataset(tmp_path):
    root, det = make_dataset(tmp_path / "kitti", frames=30, people=3, seed=3, miss=0.0)
    paint_images(root, skip={5, 6})
    return root, det


def _stream(root, det, n=30):
    seq = KittiTracking(root).sequence("0000")
    dets = read_detections(det / "0000.txt")
    for f in range(n):
        yield f, dets[f], _read_image(seq.image_path(f))


def test_streaming_with_images_equals_the_kitti_runner(dataset, tmp_path, caplog):
    root, det = dataset
    cfg = get_preset("default").replace(association="two_step", memory="ema", min_hits=1, ego_motion=False)
    app = AppearanceSettings(model="color_histogram")
    track_run(RunSettings(kitti_root=str(root), detections=str(det), split="0000"), cfg, tmp_path / "run",
              frame_hook_factory=appearance_hook_factory(app, embedder=CountingEmbedder()), progress=False)
    expected = (tmp_path / "run" / "data" / "0000.txt").read_text().splitlines()

    calib = KittiTracking(root).sequence("0000").calibration()
    emb = CountingEmbedder()
    pipe = Pipeline(cfg, calib=calib, image_size=(1242, 375), embedder=emb, appearance=app)
    rows, statuses = [], []
    with caplog.at_level(logging.WARNING, logger="reidmot"):
        for f, d, img in _stream(root, det):
            res = pipe.step(SensorFrame(stamp=100.0 + 0.1 * f, detections=d, image=img))
            assert res.index == f and set(res.latency) == set(STAGES)
            rows.extend(rows_from_tracks(f, res.tracks))
            statuses.append(res.image_status)
    got = [r.format() for r in rows if np.all(np.isfinite(r.box2d))]
    assert got == expected
    assert emb.calls == 28  # one batched call per frame that has an image
    assert statuses[5] == statuses[6] == "none" and statuses.count("used") == 28
    assert pipe.info["images_missing"] == 2 and pipe.info["frames_geometry_only"] == 2
    assert sum("no camera image" in r.getMessage() for r in caplog.records) == 1  # one warning per condition
    assert pipe.stage_seconds["embed"] > 0 and pipe.stage_seconds["track"] > 0


def _warned(caplog, text):
    return [r.getMessage() for r in caplog.records if r.name.startswith("reidmot") and text in r.getMessage()]


def test_late_image_falls_back_to_geometry(dataset, caplog):
    root, det = dataset
    cfg = get_preset("paper").replace(association="two_step", min_hits=1)
    calib = KittiTracking(root).sequence("0000").calibration()
    emb = CountingEmbedder()
    pipe = Pipeline(cfg, calib=calib, embedder=emb, max_image_delay=0.05)
    frames = list(_stream(root, det, 3))
    with caplog.at_level(logging.WARNING, logger="reidmot"):
        late = pipe.step(SensorFrame(stamp=0.0, detections=frames[0][1], image=frames[0][2], image_stamp=0.06))
    assert len(_warned(caplog, "away from the LiDAR frame")) == 1
    assert late.image_status == "stale" and late.detections.embeddings is None and emb.calls == 0
    ok = pipe.step(SensorFrame(stamp=0.1, detections=frames[1][1], image=frames[1][2], image_stamp=0.14))
    assert ok.image_status == "used" and ok.detections.embeddings is not None and emb.calls == 1
    assert pipe.info["images_stale"] == 1


def test_duplicate_and_out_of_order_stamps_are_rejected_without_changing_state(dataset):
    root, det = dataset
    pipe = Pipeline(get_preset("paper").replace(min_hits=1))
    frames = list(_stream(root, det, 4))
    first = pipe.step(SensorFrame(stamp=1.0, detections=frames[0][1]))
    pipe.step(SensorFrame(stamp=1.1, detections=frames[1][1]))
    with pytest.raises(StampError, match=r"duplicate frame stamp 1\.100000000 s.*previous frame was at 1\.100000000"):
        pipe.step(SensorFrame(stamp=1.1, detections=frames[2][1]))
    with pytest.raises(StampError, match="out-of-order frame stamp 1.050000000"):
        pipe.step(SensorFrame(stamp=1.05, detections=frames[2][1]))
    with pytest.raises(StampError, match="not a finite"):
        pipe.step(SensorFrame(stamp=float("nan"), detections=frames[2][1]))
    assert pipe.frames == 2 and pipe.tracker.frame_count == 2
    res = pipe.step(SensorFrame(stamp=1.2, detections=frames[2][1]))
    assert res.index == 2 and {t.track_id for t in res.tracks} == {t.track_id for t in first.tracks}


def test_points_without_detector_warn_and_track_nothing(caplog):
    for _ in range(2):  # every pipeline warns once (a second one in the same process too)
        pipe = Pipeline(get_preset("paper"))
        caplog.clear()
        with caplog.at_level(logging.WARNING, logger="reidmot"):
            res = pipe.step(SensorFrame(stamp=0.0, points=np.zeros((10, 4), np.float32)))
            pipe.step(SensorFrame(stamp=0.1, points=np.zeros((10, 4), np.float32)))
        assert res.tracks == [] and len(res.detections) == 0
        assert len(_warned(caplog, "no detector")) == 1


def test_lost_frames_are_predicted_through_with_a_frame_period(dataset, caplog):
    root, det = dataset
    cfg = get_preset("paper").replace(min_hits=1)
    frames = list(_stream(root, det, 20))
    lost = {8, 9, 10}
    full = Pipeline(cfg)
    gappy = Pipeline(cfg, frame_period=0.1)
    plain = Pipeline(cfg)
    from reidmot.data.detections import Detections3D

    with caplog.at_level(logging.WARNING, logger="reidmot"):
        for f, d, _ in frames:
            a = full.step(SensorFrame(stamp=0.1 * f, detections=Detections3D.empty() if f in lost else d))
            if f in lost:
                continue
            b = gappy.step(SensorFrame(stamp=0.1 * f, detections=d))
            c = plain.step(SensorFrame(stamp=0.1 * f, detections=d))
            assert [(t.track_id, t.box.tolist(), t.age) for t in b.tracks] == \
                   [(t.track_id, t.box.tolist(), t.age) for t in a.tracks]
    assert gappy.info["frames_inserted"] == 3
    assert len(_warned(caplog, "stamps jumped by 4 frame periods")) == 1
    # without a frame period the gap is one step: the predicted boxes differ after it
    assert [t.box.tolist() for t in c.tracks] != [t.box.tolist() for t in a.tracks]


def test_detections_without_scores_are_refused_also_when_the_pipeline_embeds_them(dataset):
    """Review fix: the embedding step rebuilt the detections with the default score scale, so unscored
    detections (scores read 1.0) passed a config that filters on scores instead of being refused."""
    root, det = dataset
    cfg = get_preset("default").replace(association="two_step", ego_motion=False)  # output_min_score 2.0
    calib = KittiTracking(root).sequence("0000").calibration()
    f, d, img = next(iter(_stream(root, det, 1)))
    unscored = type(d)(d.boxes, None, d.labels, d.boxes2d, d.alphas)
    assert unscored.score_scale == "none"
    for embedder in (None, CountingEmbedder()):  # geometry only, and with the appearance branch
        pipe = Pipeline(cfg, calib=calib, image_size=(1242, 375), embedder=embedder)
        with pytest.raises(ValueError, match="detections without scores"):
            pipe.step(SensorFrame(stamp=0.0, detections=unscored, image=img))


class _UntrainedEmbedder(CountingEmbedder):
    trained = False
    name = "osnet_x0_25"


class _CalibratedEmbedder(CountingEmbedder):
    calibration = {"threshold": 0.625}


def test_pipeline_applies_the_runners_embedder_checks(dataset):
    """Review fix: the KITTI runner refuses an untrained embedder object and resolves emb_threshold 'auto' from
    its calibration; the Pipeline did neither (an untrained network was used silently, 'auto' failed later)."""
    root, det = dataset
    calib = KittiTracking(root).sequence("0000").calibration()
    cfg = get_preset("paper").replace(association="two_step", min_hits=1)
    with pytest.raises(ValueError, match="untrained appearance model 'osnet_x0_25'"):
        Pipeline(cfg, calib=calib, embedder=_UntrainedEmbedder())
    allowed = AppearanceSettings(model="osnet_x0_25", allow_untrained=True)
    Pipeline(cfg, calib=calib, embedder=_UntrainedEmbedder(), appearance=allowed)  # timing runs
    pipe = Pipeline(cfg.replace(emb_threshold="auto"), calib=calib, embedder=_CalibratedEmbedder())
    f, d, img = next(iter(_stream(root, det, 1)))
    pipe.step(SensorFrame(stamp=0.0, detections=d, image=img))
    assert pipe.tracker.config.emb_threshold == 0.625


def test_pipeline_without_classes_warns_that_per_class_settings_are_not_applied(caplog):
    """Review fix: Pipeline(classes=None) (bag replay, the ROS node) tracks every detection with the base settings;
    per_class overrides of a detected class (--set Car.max_age=2, default's Car appearance off) were ignored
    silently."""
    from reidmot.data.detections import Detections3D

    boxes = np.array([[0.0, 1.6, 10.0, 0.0, 4.0, 1.7, 1.5], [3.0, 1.7, 12.0, 0.0, 0.8, 0.6, 1.7]])
    dets = Detections3D(boxes, np.array([3.0, 3.0]), np.array(["Car", "Pedestrian"], dtype=object))
    cfg = get_preset("paper").with_class_override("Car", max_age=2).with_class_override("Pedestrian", max_age=10)
    pipe = Pipeline(cfg)
    with caplog.at_level(logging.WARNING, logger="reidmot"):
        pipe.step(SensorFrame(stamp=0.0, detections=dets))
        pipe.step(SensorFrame(stamp=0.1, detections=dets))  # once per class
        Pipeline(cfg, classes=("Car", "Pedestrian")).step(SensorFrame(stamp=0.0, detections=dets))
    msgs = _warned(caplog, "per_class settings")
    assert len(msgs) == 1 and "class Car: its per_class settings (max_age) are not applied" in msgs[0]
    # Pedestrian's override equals the base: nothing to say; with classes given, nothing either


def test_embedding_keeps_the_score_scale_of_unscored_detections(dataset):
    """Attaching embeddings must not turn detections without scores into scored ones (score 1.0 as a logit):
    the tracker's refusal of unscored detections under a score threshold has to survive the ReID branch."""
    from reidmot.data.detections import Detections3D

    root, det = dataset
    cfg = get_preset("paper").replace(association="two_step", min_hits=1, output_min_score=0.0)
    calib = KittiTracking(root).sequence("0000").calibration()
    _, d, img = next(iter(_stream(root, det, 1)))
    unscored = Detections3D(d.boxes, labels=d.labels)
    assert unscored.score_scale == "none"
    pipe = Pipeline(cfg, calib=calib, embedder=CountingEmbedder())
    with pytest.raises(ValueError, match="detections without scores"):
        pipe.step(SensorFrame(stamp=0.0, detections=unscored, image=img))
    assert pipe.tracker.frame_count == 1  # the embedder ran, then the tracker refused


def test_multiclass_pipeline_embeds_only_classes_with_appearance(dataset):
    """Review fix: Pipeline(classes=("Car", "Pedestrian")) cut and embedded car crops too (appearance is off for
    cars), then the multi-class tracker dropped them: wasted embedder time on the hot path."""
    from reidmot.data.detections import Detections3D

    root, det = dataset
    cfg = get_preset("paper").replace(association="two_step", min_hits=1)
    calib = KittiTracking(root).sequence("0000").calibration()
    _, d, img = next(iter(_stream(root, det, 1)))
    n = len(d)
    both = Detections3D(np.concatenate([d.boxes, d.boxes]), np.concatenate([d.scores, d.scores]),
                        np.array(["Pedestrian"] * n + ["Car"] * n, dtype=object))
    emb = CountingEmbedder()
    pipe = Pipeline(cfg, calib=calib, embedder=emb, classes=("Car", "Pedestrian"))
    pipe.step(SensorFrame(stamp=0.0, detections=both, image=img))
    assert n >= 2 and emb.crops == n and emb.calls == 1
    assert pipe.info["crops_embedded"] == n and pipe.info["crops_skipped"] == 0
