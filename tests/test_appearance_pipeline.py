"""The appearance branch of the pipeline: crops, one batched embed call per frame, cache, warnings, timing."""

from __future__ import annotations

import json
import logging

import numpy as np
import pytest
from helpers_synth import make_dataset
from PIL import Image

from reidmot.cli import main
from reidmot.data.kitti import KittiTracking
from reidmot.online.appearance import AppearanceSettings, appearance_hook_factory, cut_detection_crops
from reidmot.online.run import RunSettings, track_run
from reidmot.reid.embedder import ColorHistogramEmbedder
from reidmot.tracking.config import get_preset

COLOURS = [(220, 30, 30), (30, 200, 40), (40, 60, 220)]


def paint_images(root, seq="0000", frames=30, skip=()):
    """Draw each labelled person as a coloured rectangle (its identity colour) on a grey image."""
    lab = KittiTracking(root).sequence(seq).labels()
    d = root / "training" / "image_02" / seq
    d.mkdir(parents=True, exist_ok=True)
    for f in range(frames):
        if f in skip:
            continue
        img = np.full((375, 1242, 3), 110, dtype=np.uint8)
        rows = lab.in_frame(f)
        for tid, (x1, y1, x2, y2) in zip(rows.track_id, rows.boxes2d, strict=True):
            img[int(y1):int(y2), int(x1):int(x2)] = COLOURS[tid % 3]
        Image.fromarray(img).save(d / f"{f:06d}.png")


class CountingEmbedder:
    def __init__(self):
        self.inner = ColorHistogramEmbedder()
        self.calls = 0
        self.crops = 0

    def embed(self, crops):
        self.calls += 1
        self.crops += len(crops)
        return self.inner.embed(crops)


@pytest.fixture
def dataset(tmp_path):
    root, det = make_dataset(tmp_path / "kitti", frames=30, people=3, seed=3, miss=0.0)
    paint_images(root, skip={5, 6})
    return root, det


def test_one_batched_call_per_frame_cache_and_warning(dataset, tmp_path, caplog):
    root, det = dataset
    settings = RunSettings(kitti_root=str(root), detections=str(det), split="0000")
    app = AppearanceSettings(model="color_histogram", cache_dir=str(tmp_path / "cache"))
    emb = CountingEmbedder()
    cfg = get_preset("paper").replace(association="two_step", min_hits=1)
    with caplog.at_level(logging.WARNING, logger="reidmot"):  # one line through the project's logger
        timing = track_run(settings, cfg, tmp_path / "a", frame_hook_factory=appearance_hook_factory(app, embedder=emb),
                           progress=False)
    msgs = [r.getMessage() for r in caplog.records if "no readable image" in r.getMessage()]
    assert len(msgs) == 1 and "2 of 30" in msgs[0]  # one warning for the sequence
    assert emb.calls == 28  # one batched call per frame with an image and detections
    assert emb.crops > 50
    seq_timing = timing["sequences"]["0000"]
    assert seq_timing["stage_seconds"]["embed"] > 0 and "project_crop" in seq_timing["stage_seconds"]
    assert timing["total_ms_per_frame"] > 1000 * timing["tracker_seconds"] / timing["frames"]
    # a different association setting reuses the cached embeddings: the network is not invoked
    emb2 = CountingEmbedder()
    track_run(settings, cfg.replace(association="wsum"), tmp_path / "b",
              frame_hook_factory=appearance_hook_factory(app, embedder=emb2), progress=False)
    assert emb2.calls == 0
    info = json.loads((tmp_path / "b" / "timing.json").read_text())["sequences"]["0000"]["appearance"]
    assert info["cached"] is True


def test_appearance_without_images_equals_geometry(tmp_path, caplog):
    root, det = make_dataset(tmp_path / "kitti", frames=25, people=3, seed=1)
    settings = RunSettings(kitti_root=str(root), detections=str(det), split="0000")
    base = get_preset("paper").replace(min_hits=1)
    track_run(settings, base, tmp_path / "geo", progress=False)
    for assoc in ("emb", "wsum", "two_step"):
        caplog.clear()
        with caplog.at_level(logging.WARNING, logger="reidmot"):
            track_run(settings, base.replace(association=assoc), tmp_path / assoc,
                      frame_hook_factory=appearance_hook_factory(AppearanceSettings(model="color_histogram")),
                      progress=False)
        assert any("no readable image" in r.getMessage() for r in caplog.records)
        assert (tmp_path / assoc / "data" / "0000.txt").read_bytes() == (tmp_path / "geo" / "data" / "0000.txt").read_bytes()


def test_crops_skip_tiny_invalid_and_mostly_outside_boxes():
    img = np.zeros((100, 200, 3), dtype=np.uint8)
    boxes = np.array([[10, 10, 50, 90], [0, 0, 3, 3], [np.nan] * 4, [195, 10, 260, 90]])
    crops, used = cut_detection_crops(img, boxes, np.array([True, True, False, True]), min_h=16, min_w=6)
    assert used.tolist() == [True, False, False, False] and crops[0].shape[:2] == (80, 40)


def test_cli_track_with_reid_model(dataset, tmp_path, capsys):
    root, det = dataset
    out = tmp_path / "cli"
    rc = main(["run", "--kitti-root", str(root), "--detections", str(det), "--split", "0000", "--preset", "paper",
               "--assoc", "two_step", "--memory", "ema", "--reid-model", "color_histogram", "--out", str(out),
               "--no-progress"])
    assert rc == 0
    text = capsys.readouterr().out
    assert "embed" in text and "COMBINED" in text


def test_embedding_cache_key_follows_boxes_images_and_crop_settings(dataset):
    """A cached embedding file is reused only for the same boxes, images and crop settings."""
    import dataclasses
    import os

    from reidmot.data.detections import SequenceDetections, read_detections
    from reidmot.online.appearance import cache_key

    root, det = dataset
    seq = KittiTracking(root).sequence("0000")
    dets = read_detections(det / "0000.txt", classes=None)
    app = AppearanceSettings(model="color_histogram")
    k0 = cache_key(app, seq, dets, 30)
    assert cache_key(app, seq, read_detections(det / "0000.txt", classes=None), 30) == k0
    frame = min(f for f, d in dets.frames.items() if len(d))
    moved = dict(dets.frames)
    boxes = moved[frame].boxes.copy()
    boxes[0, 0] += 0.5  # one box moved half a metre: other crops, other embeddings
    moved[frame] = dataclasses.replace(moved[frame], boxes=boxes)
    assert cache_key(app, seq, SequenceDetections(moved), 30) != k0
    assert cache_key(app, seq, dets, 29) != k0
    assert cache_key(dataclasses.replace(app, min_crop_height=app.min_crop_height + 1), seq, dets, 30) != k0
    img = seq.root / "image_02" / "0000" / "000001.png"
    os.utime(img, ns=(10**18, 10**18 + 100))
    k1 = cache_key(app, seq, dets, 30)
    os.utime(img, ns=(10**18, 10**18 + 200))  # rewritten within the same second, same size
    assert cache_key(app, seq, dets, 30) != k1
    (seq.root / "image_02" / "0000" / "000000.png").unlink()  # an image gone: other crops
    assert cache_key(app, seq, dets, 30) != k0


def test_multiclass_run_embeds_only_classes_with_appearance(dataset, tmp_path):
    """Review fix: in a Car + Pedestrian run (appearance off for cars) car crops are neither cut nor embedded,
    so the embedder sees exactly the crops of the pedestrian-only run, and the cache keeps the two apart."""
    root, det = dataset
    lines = (det / "0000.txt").read_text().splitlines()
    cars = [",".join([p[0], "2"] + p[2:]) for p in (ln.split(",") for ln in lines)]  # same boxes, labelled Car
    mixed = tmp_path / "mixed"
    mixed.mkdir()
    (mixed / "0000.txt").write_text("\n".join(lines + cars) + "\n")
    cfg = get_preset("paper").replace(association="two_step", min_hits=1)
    assert not cfg.for_class("Car").uses_appearance and cfg.for_class("Pedestrian").uses_appearance
    ped = CountingEmbedder()
    track_run(RunSettings(kitti_root=str(root), detections=str(det), split="0000"), cfg, tmp_path / "p",
              frame_hook_factory=appearance_hook_factory(AppearanceSettings(model="color_histogram"), embedder=ped),
              progress=False)
    both = CountingEmbedder()
    app = AppearanceSettings(model="color_histogram", cache_dir=str(tmp_path / "cache"))
    timing = track_run(RunSettings(kitti_root=str(root), detections=str(mixed), split="0000",
                                   classes=("Car", "Pedestrian")), cfg, tmp_path / "m",
                       frame_hook_factory=appearance_hook_factory(app, embedder=both), progress=False)
    assert ped.crops > 50 and both.crops == ped.crops and both.calls == ped.calls
    info = timing["sequences"]["0000"]["appearance"]
    assert info["crops_embedded"] == ped.crops and info["crops_skipped"] == 0
    # the embedded classes are part of the cache key: an all-classes embedding is never served for a subset
    from reidmot.online.appearance import cache_key
    from reidmot.online.run import check_inputs, sequence_lengths

    kitti = KittiTracking(root)
    ms = RunSettings(kitti_root=str(root), detections=str(mixed), split="0000", classes=("Car", "Pedestrian"))
    dets = check_inputs(ms, cfg, kitti, sequence_lengths(kitti, "0000")).detections["0000"]
    seq = kitti.sequence("0000")
    assert cache_key(app, seq, dets, 30) != cache_key(app, seq, dets, 30, embed_labels=("Pedestrian",))
