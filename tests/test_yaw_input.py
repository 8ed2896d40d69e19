"""Yaw read from any file is wrapped to [−π, π), with one warning per file whose yaw was outside: a detection
with ``ry = 100`` is tracked and written as ``100 − 32π``, never as 100 (or 93.72, one turn off)."""

from __future__ import annotations

import logging

import numpy as np
from helpers_synth import make_dataset

from reidmot.cli import main
from reidmot.data.detections import read_detections
from reidmot.data.kitti import read_labels
from reidmot.data.results import read_tracking_results
from reidmot.geometry.boxes import wrap_angle


def _set_yaw(det_file, rows, value):
    lines = det_file.read_text().splitlines()
    for i in rows:
        tok = lines[i].split(",")
        tok[13] = f"{value}"
        lines[i] = ",".join(tok)
    det_file.write_text("\n".join(lines) + "\n")


def test_a_detection_yaw_outside_the_range_is_wrapped_with_one_warning_per_file(tmp_path, capsys, caplog):
    root, det = make_dataset(tmp_path / "kitti", frames=25, people=3)
    det_file = det / "0000.txt"
    _set_yaw(det_file, range(0, 60, 3), 100.0)
    _set_yaw(det_file, [1], np.pi + 1e-4)  # π rounded up: wrapped, not worth a warning
    with caplog.at_level(logging.WARNING, logger="reidmot"):
        first = read_detections(det_file, classes=None)
        again = read_detections(det_file, classes=None)  # read twice in one run: still one warning
    warned = [r.getMessage() for r in caplog.records if "outside [-pi, pi)" in r.getMessage()]
    assert len(warned) == 1 and str(det_file) in warned[0] and "20 row(s)" in warned[0] and "line 1:" in warned[0]
    for d in (first, again):
        ry = np.concatenate([f.boxes[:, 3] for f in d.frames.values()])
        assert np.all(ry >= -np.pi) and np.all(ry < np.pi)
        assert np.isclose(ry, wrap_angle(100.0)).sum() == 20
    out = tmp_path / "res"
    capsys.readouterr()
    _set_yaw(det_file, [2], -100.0)  # the file changed: its warning is due again
    assert main(["run", "--kitti-root", str(root), "--detections", str(det), "--split", "0000", "--preset", "paper",
                 "--out", str(out), "--no-progress"]) == 0
    err = capsys.readouterr().err
    assert err.count("outside [-pi, pi)") == 1 and "in 1 file(s)" in err and f"{det_file}: 21 row(s)" in err
    rows = read_tracking_results(out / "data" / "0000.txt")
    assert rows and all(-np.pi <= r.box[3] < np.pi for r in rows)


def test_label_yaw_is_wrapped_and_dontcare_rows_are_left_alone(tmp_path, caplog):
    path = tmp_path / "0000.txt"
    path.write_text("0 0 Pedestrian 0 0 -10 100 100 120 160 1.7 0.6 0.8 1.0 1.6 10.0 7.0\n"
                    "0 -1 DontCare -1 -1 -10 0 0 10 10 -1 -1 -1 -1000 -1000 -1000 -10\n"
                    "1 0 Pedestrian 0 0 -10 100 100 120 160 1.7 0.6 0.8 1.0 1.6 10.0 0.5\n")
    with caplog.at_level(logging.WARNING, logger="reidmot"):
        table = read_labels(path)
    assert np.allclose(table.boxes[:, 3], [wrap_angle(7.0), -10.0, 0.5])
    warned = [r.getMessage() for r in caplog.records if "outside [-pi, pi)" in r.getMessage()]
    assert len(warned) == 1 and "1 row(s)" in warned[0] and "line 1:" in warned[0]
