"""Warm start (issue 20): Pipeline.warm_up loads the compiled kernels and runs the embedder before the first frame."""

from __future__ import annotations

import json
import subprocess
import sys

import numpy as np
import pytest
from test_embed_on_demand import StripeEmbedder

from reidmot.data.detections import Detections3D
from reidmot.geometry.frames import Calibration
from reidmot.online.pipeline import Pipeline, SensorFrame
from reidmot.tracking.config import get_preset
from reidmot.tracking.warmup import warm_up_tracker

P2 = np.array([[700.0, 0.0, 600.0, 0.0], [0.0, 700.0, 180.0, 0.0], [0.0, 0.0, 1.0, 0.0]])


def test_warm_up_runs_tracker_and_embedder_once_and_leaves_the_pipeline_untouched():
    emb = StripeEmbedder()  # records the batch sizes it was given
    pipe = Pipeline(get_preset("paper_2_step"), calib=Calibration(P2=P2), image_size=(1242, 375), embedder=emb)
    first = pipe.warm_up()
    assert set(first) == {"tracker", "embedder", "detector", "total"} and first["total"] >= first["tracker"] > 0
    assert 1 in emb.batches and 8 in emb.batches  # a single crop and a full chunk
    n_batches = len(emb.batches)
    again = pipe.warm_up()
    assert again is first and len(emb.batches) == n_batches  # idempotent: nothing runs twice
    assert pipe.tracker is None and pipe.frames == 0 and pipe.info["crops_embedded"] == 0
    res = pipe.step(SensorFrame(stamp=0.0, detections=Detections3D(np.array([[0, 1.6, 10, 0, 0.8, 0.6, 1.7]]),
                                                                   scores=np.array([3.0]))))
    assert res.tracks[0].track_id == 1  # the real tracker starts from ID 1: the warm-up's tracks are not its own


@pytest.mark.parametrize("preset", ["default", "paper_2_step", "paper_w_sum", "paper_2d_emb", "paper_window_10"])
def test_warm_up_tracker_runs_every_association(preset):
    assert warm_up_tracker(get_preset(preset)) > 0


def test_warm_up_tracker_several_classes():
    assert warm_up_tracker(get_preset("default"), ("Car", "Pedestrian", "Cyclist"), P2=P2, image_size=(1242, 375)) > 0


def test_warm_up_calls_the_detectors_own_warm_up():
    class Detector:
        warmed = 0

        def warm_up(self):
            self.warmed += 1

    det = Detector()
    pipe = Pipeline(get_preset("default"), calib=Calibration(P2=P2), detector=det)
    pipe.warm_up()
    pipe.warm_up()
    assert det.warmed == 1


def test_warm_up_loads_the_compiled_kernels_in_a_fresh_process():
    pytest.importorskip("numba")
    code = (
        "import json; from reidmot.online.pipeline import Pipeline; from reidmot.tracking.config import get_preset\n"
        "Pipeline(get_preset('paper_2_step')).warm_up()\n"
        "from reidmot.geometry import _iou_numba as g; from reidmot.tracking import _kalman_numba as k\n"
        "print(json.dumps([len(g.overlaps.signatures), len(k.compact_update.signatures)]))\n"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True,
                         env={**__import__("os").environ, "REIDMOT_NO_NUMBA": ""})
    n_overlaps, n_kalman = json.loads(out.stdout.strip().splitlines()[-1])
    assert n_overlaps >= 1 and n_kalman >= 1
