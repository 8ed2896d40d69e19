"""Review fix: the paired-comparison and grid runners decide per class whether a row needs embeddings.

A row whose base fields say ``giou`` but whose Pedestrian override says ``two_step`` is an appearance row for a
pedestrian run; both runners looked at the base fields only, so it ran without embeddings (geometry alone),
silently, and its numbers were reported as the appearance row's."""

from __future__ import annotations

from helpers_synth import make_dataset
from test_appearance_pipeline import paint_images

from reidmot.online.appearance import AppearanceSettings
from reidmot.online.run import RunSettings
from reidmot.study.grid import GridRow, run_grid
from reidmot.study.paired import per_sequence_metrics
from reidmot.tracking.config import get_preset


def _setup(tmp_path):
    root, det = make_dataset(tmp_path / "kitti", frames=20, people=3, seed=3, miss=0.0)
    paint_images(root, frames=20)
    cfg = get_preset("paper").replace(association="giou", min_hits=1, name="ped_two_step") \
        .with_class_override("Pedestrian", association="two_step")
    assert not cfg.uses_appearance and cfg.for_class("Pedestrian").uses_appearance
    return RunSettings(kitti_root=str(root), detections=str(det), split="0000"), cfg


def test_paired_runner_embeds_for_a_class_override_with_appearance(tmp_path):
    settings, cfg = _setup(tmp_path)
    cache = tmp_path / "cache"
    per_sequence_metrics({"synth": settings}, {"row": cfg}, tmp_path / "out",
                         AppearanceSettings(model="color_histogram", cache_dir=str(cache)), log=lambda s: None)
    assert len(list(cache.glob("0000-*.npz"))) == 1  # the embeddings were computed (and cached) for the row


def test_grid_runner_embeds_for_a_class_override_with_appearance(tmp_path):
    settings, cfg = _setup(tmp_path)
    cache = tmp_path / "cache"
    res = run_grid([GridRow("row", cfg)], settings, tmp_path / "out",
                   AppearanceSettings(model="color_histogram", cache_dir=str(cache)), log=lambda s: None)
    assert len(res) == 1 and len(list(cache.glob("0000-*.npz"))) == 1


def test_paired_difference_refuses_unpaired_values():
    """Review fix: one baseline value against three others broadcast to a 'paired' mean of 3 pairs."""
    import pytest

    from reidmot.study.paired import paired_difference

    with pytest.raises(ValueError, match="1 baseline values but 3 paired values"):
        paired_difference([1.0], [2.0, 3.0, 4.0])
    d = paired_difference([1.0, 2.0, 4.0], [2.0, 4.0, 5.0])
    assert d["n"] == 3 and d["mean"] == 4.0 / 3.0 and d["lo"] < d["mean"] < d["hi"]


class _CalibratedCounting:
    """color-histogram embedder whose calibration record counts how often it is read."""

    def __init__(self):
        from reidmot.reid.embedder import ColorHistogramEmbedder

        self.inner, self.reads = ColorHistogramEmbedder(), 0

    @property
    def calibration(self):
        self.reads += 1
        return {"threshold": 0.5}

    def embed(self, crops):
        return self.inner.embed(crops)


def test_grid_resolves_an_auto_threshold_once_per_row(tmp_path):
    """Review fix: run_grid resolved 'auto' twice per row (a check loop, then again before each run)."""
    settings, cfg = _setup(tmp_path)
    emb = _CalibratedCounting()
    res = run_grid([GridRow("row", cfg.replace(emb_threshold="auto"))], settings, tmp_path / "out",
                   AppearanceSettings(model="color_histogram"), embedder=emb, log=lambda s: None)
    assert len(res) == 1 and emb.reads == 1
