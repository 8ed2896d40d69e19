"""Issue 14: every reproduction of a silent wrong answer, traceback or lost result, run end to end through the CLI
on a tiny synthetic KITTI layout (two sequences). Each must give the right number or one line and exit code 2."""

from __future__ import annotations

import json

import numpy as np
import pytest
from helpers_synth import make_dataset

from reidmot.cli import main


@pytest.fixture
def synth(tmp_path):
    root = tmp_path / "kitti"
    make_dataset(root, seq="0000", frames=30, people=3)
    make_dataset(root, seq="0001", frames=30, people=3, seed=1)
    return root, root / "detections"


def _run(synth, out, *extra, cmd="run", split="0000,0001", preset="paper"):
    root, det = synth
    return main([cmd, "--kitti-root", str(root), "--detections", str(det), "--split", split, "--preset", preset,
                 "--out", str(out), "--no-progress", *extra])


def _one_line_error(capsys, *needles):
    err = capsys.readouterr().err.strip()
    assert "Traceback" not in err
    lines = [ln for ln in err.splitlines() if "error:" in ln]
    assert len(lines) == 1, err
    for n in needles:
        assert n in lines[0], lines[0]
    return lines[0]


def _combined(out, name="metrics.json"):
    return json.loads((out / name).read_text())["pedestrian"]["COMBINED"]


# ---------------------------------------------------------------- evaluation and results
def test_eval_missing_result_file_is_an_error_listing_it(synth, tmp_path, capsys):
    out = tmp_path / "res"
    assert _run(synth, out) == 0
    full = _combined(out)
    (out / "data" / "0001.txt").unlink()
    root, _ = synth
    assert main(["eval", "--results", str(out), "--kitti-root", str(root)]) == 2
    _one_line_error(capsys, "missing", "0001", "--allow-missing")
    assert _combined(out) == full  # nothing was overwritten
    assert main(["eval", "--results", str(out), "--kitti-root", str(root), "--allow-missing"]) == 0
    assert _combined(out)["HOTA"] < full["HOTA"] - 10  # asked for explicitly: scored as an empty sequence


def test_eval_uses_the_recorded_split_and_never_overwrites_it(synth, tmp_path, capsys):
    out = tmp_path / "res"
    assert _run(synth, out, split="0001") == 0
    recorded = _combined(out)
    root, _ = synth
    # no --split: the recorded one (0001), not the old default "val"
    assert main(["eval", "--results", str(out), "--kitti-root", str(root)]) == 0
    assert _combined(out) == recorded and recorded["HOTA"] > 90
    assert main(["eval", "--results", str(out), "--kitti-root", str(root), "--split", "0000,0001"]) == 2
    _one_line_error(capsys, "0001", "--force-split")
    assert main(["eval", "--results", str(out), "--kitti-root", str(root), "--split", "0000,0001",
                 "--allow-missing", "--force-split"]) == 0
    assert _combined(out) == recorded  # metrics.json of the recorded split untouched
    assert (out / "metrics-0000_0001.json").is_file()
    assert _combined(out, "metrics-0000_0001.json")["HOTA"] < recorded["HOTA"]


def test_eval_validates_result_files_with_the_projects_reader(synth, tmp_path, capsys):
    out = tmp_path / "res"
    assert _run(synth, out) == 0
    root, _ = synth
    f = out / "data" / "0000.txt"
    good = f.read_text()
    lines = good.splitlines(keepends=True)
    tok = lines[4].split()
    tok[13] = "abc"  # x
    f.write_text("".join(lines[:4]) + " ".join(tok) + "\n" + "".join(lines[5:]))
    assert main(["eval", "--results", str(out), "--kitti-root", str(root)]) == 2
    _one_line_error(capsys, "0000.txt:5", "field 'x'", "'abc'")
    f.write_text(good[:-15])  # cut off in the middle of the last line
    assert main(["eval", "--results", str(out), "--kitti-root", str(root)]) == 2
    _one_line_error(capsys, f"0000.txt:{len(lines)}", "cut off")
    f.write_text(good.replace("\n", " 0\n", 1))  # 19 columns
    assert main(["eval", "--results", str(out), "--kitti-root", str(root)]) == 2
    _one_line_error(capsys, "0000.txt:1", "columns")


def test_eval_classes_typo_is_one_line(synth, tmp_path, capsys):
    out = tmp_path / "res"
    assert _run(synth, out, "--eval-classes", "pedestrain") == 2
    _one_line_error(capsys, "pedestrain", "pedestrian, car")
    assert not out.exists()  # refused before tracking


def test_failed_run_leaves_the_old_complete_folder(synth, tmp_path, capsys, monkeypatch):
    out = tmp_path / "res"
    assert _run(synth, out, preset="ab3dmot") == 0
    before = {p.name: p.read_bytes() for p in out.rglob("*") if p.is_file()}
    import reidmot.online.run as run_mod

    real = run_mod.track_sequence
    calls = []

    def fail_on_second(seq, *a, **k):
        calls.append(seq.name)
        if len(calls) == 2:
            raise OSError("disk full (simulated)")
        return real(seq, *a, **k)

    monkeypatch.setattr(run_mod, "track_sequence", fail_on_second)
    assert _run(synth, out, preset="paper") == 2
    assert "disk full" in capsys.readouterr().err
    after = {p.name: p.read_bytes() for p in out.rglob("*") if p.is_file()}
    assert after == before  # the old complete folder, not the new config.yaml beside old metrics
    monkeypatch.setattr(run_mod, "track_sequence", real)
    assert _run(synth, out, preset="paper") == 0
    cfg = (out / "config.yaml").read_text()
    assert "name: paper" in cfg and json.loads((out / "metrics.json").read_text())
    assert not list(tmp_path.glob(".res.*"))  # no staging folder left behind


def test_out_that_is_not_a_results_folder_is_refused(synth, tmp_path, capsys):
    out = tmp_path / "mine"
    out.mkdir()
    (out / "thesis.tex").write_text("precious")
    assert _run(synth, out) == 2
    _one_line_error(capsys, "not a results folder")
    assert (out / "thesis.tex").read_text() == "precious"


def test_inputs_are_checked_before_tracking(synth, tmp_path, capsys, monkeypatch):
    root, det = synth
    import reidmot.online.run as run_mod

    tracked = []
    real = run_mod.track_sequence
    monkeypatch.setattr(run_mod, "track_sequence", lambda seq, *a, **k: tracked.append(seq.name) or real(seq, *a, **k))
    (det / "0001.txt").rename(tmp_path / "0001.bak")
    assert _run(synth, tmp_path / "a") == 2
    _one_line_error(capsys, "missing", "0001.txt")
    assert tracked == [] and not (tmp_path / "a").exists()
    text = (tmp_path / "0001.bak").read_text().splitlines()
    row = text[7].split(",")
    row[11] = "nan"  # y of a box, line 8
    (det / "0001.txt").write_text("\n".join(text[:7] + [",".join(row)] + text[8:]) + "\n")
    assert _run(synth, tmp_path / "a") == 2
    _one_line_error(capsys, "0001.txt:8", "field 'y'", "non-finite")
    assert tracked == []
    (det / "0001.txt").write_text("\n".join(text) + "\n")
    (root / "training" / "calib" / "0001.txt").unlink()  # default projects coasting boxes through P2
    assert _run(synth, tmp_path / "a", preset="default") == 2
    _one_line_error(capsys, "calib", "0001.txt")
    assert tracked == []
    poses = tmp_path / "poses"
    poses.mkdir()
    (poses / "0000.txt").write_text("1 0 0 0 0 1 0 0 0 0 1 0\n" * 30)
    assert _run(synth, tmp_path / "b", "--poses", str(poses), "--split", "0000", preset="paper") == 0  # no ego-motion
    assert _run(synth, tmp_path / "c", "--poses", str(poses), "--ego-motion", "--set", "box2d_source=detection",
                split="0000,0001", preset="paper") == 2
    _one_line_error(capsys, "poses", "0001.txt")


# ---------------------------------------------------------------- score scale
def _probability_copy(det, dst):
    """The same detections with scores as probabilities (sigmoid of the logits), 12 decimals."""
    dst.mkdir()
    for f in det.glob("*.txt"):
        rows = []
        for line in f.read_text().splitlines():
            t = line.split(",")
            t[6] = f"{1 / (1 + np.exp(-float(t[6]))):.12f}"
            rows.append(",".join(t))
        (dst / f.name).write_text("\n".join(rows) + "\n")
    return dst


def test_default_means_the_same_for_a_probability_detector(synth, tmp_path, capsys):
    root, det = synth
    prob = _probability_copy(det, tmp_path / "prob")
    base = ["run", "--kitti-root", str(root), "--split", "0000,0001", "--preset", "default", "--no-progress",
            "--set", "output_min_score=5.0"]
    assert main([*base, "--detections", str(det), "--out", str(tmp_path / "logit")]) == 0
    assert "scores read as logit" in capsys.readouterr().out
    # scores all in [0, 1]: ambiguous, the user is asked to state the scale
    assert main([*base, "--detections", str(prob), "--out", str(tmp_path / "p")]) == 2
    _one_line_error(capsys, "--score-scale probability")
    assert main([*base, "--detections", str(prob), "--out", str(tmp_path / "p"), "--score-scale", "probability"]) == 0
    a, b = _combined(tmp_path / "logit"), _combined(tmp_path / "p")
    assert a["HOTA"] == pytest.approx(b["HOTA"], abs=1e-9) and a["IDSW"] == b["IDSW"]
    rows_a = [ln.split()[:2] for ln in (tmp_path / "logit" / "data" / "0000.txt").read_text().splitlines()]
    rows_b = [ln.split()[:2] for ln in (tmp_path / "p" / "data" / "0000.txt").read_text().splitlines()]
    assert rows_a == rows_b and len(rows_a) > 20
    # a logit file declared as probabilities: the first out-of-range line is named
    assert main([*base, "--detections", str(det), "--out", str(tmp_path / "q"), "--score-scale", "probability"]) == 2
    _one_line_error(capsys, "not a probability")


def test_scores_that_never_reach_a_threshold_warn(synth, tmp_path, capsys):
    assert _run(synth, tmp_path / "r", "--set", "output_min_score=9", preset="default") == 0
    err = capsys.readouterr().err
    assert err.count("no detection score reaches output_min_score=9.0") == 1
    assert err.count("reported no tracks") == 1
    assert err.count("no poses folder") == 1  # the no-poses warning once
    assert "Traceback" not in err and "warnings.warn" not in err and "\x1b" not in err


def test_python_api_without_scores_is_explicit():
    from reidmot.data import Detections3D
    from reidmot.tracking import Tracker, get_preset

    boxes = np.array([[0.0, 1.6, 10.0, 0.0, 0.8, 0.6, 1.75]])
    tracker = Tracker(get_preset("paper"))  # no score thresholds: scores not needed
    assert len(tracker.update(Detections3D(boxes))) == 1
    from helpers_synth import P2

    tracker = Tracker(get_preset("default"), P2=P2, image_size=(1242, 375))
    with pytest.raises(ValueError, match="without scores.*output_min_score=2.0"):
        tracker.update(Detections3D(boxes))
    tracker.update(Detections3D.empty())  # an empty frame needs no scores
    # probabilities are converted to the thresholds' unit (logits): 0.95 -> 2.94 >= 2.0 is reported
    d = Detections3D(boxes, scores=[0.95], score_scale="probability")
    assert d.scores[0] == pytest.approx(np.log(0.95 / 0.05))
    with pytest.raises(ValueError, match="not a probability"):
        Detections3D(boxes, scores=[2.5], score_scale="probability")
    tracker = Tracker(get_preset("default").replace(min_hits=1), P2=P2, image_size=(1242, 375))
    assert len(tracker.update(d)) == 1
    tracker = Tracker(get_preset("default").replace(min_hits=1), P2=P2, image_size=(1242, 375))
    assert len(tracker.update(Detections3D(boxes, scores=[0.95]))) == 0  # 0.95 as a logit is below 2.0


def test_tune_picks_thresholds_on_train_never_on_the_evaluated_split(synth, tmp_path, capsys):
    root, det = synth
    args = ["tune", "--kitti-root", str(root), "--detections", str(det), "--preset", "default", "--no-progress",
            "--out", str(tmp_path / "tune"), "--set", "ego_motion=false", "--values", "2,5,7.5,7.9"]
    assert main([*args, "--split", "0000", "--not-split", "0000,0001"]) == 2
    _one_line_error(capsys, "shares sequence(s) 0000")
    assert main([*args, "--split", "0000", "--not-split", "0001"]) == 0
    text = capsys.readouterr().out
    import yaml

    doc = yaml.safe_load((tmp_path / "tune" / "preset.yaml").read_text())
    assert doc["tuned"]["sequences"] == ["0000"] and doc["tuned"]["field"] == "output_min_score"
    scores = doc["tuned"]["scores"]
    assert set(scores) == {"2.0", "5.0", "7.5", "7.9"}
    assert doc["tuned"]["value"] == float(max(scores, key=scores.get))
    assert scores["2.0"] > scores["7.9"]  # 7.9 reports almost nothing
    assert doc["tracker"]["output_min_score"] == doc["tuned"]["value"] and "best output_min_score" in text
    preset = str(tmp_path / "tune" / "preset.yaml")
    base = ["run", "--kitti-root", str(root), "--detections", str(det), "--config", preset, "--no-progress"]
    assert main([*base, "--split", "0000,0001", "--out", str(tmp_path / "x")]) == 2
    _one_line_error(capsys, "tuned on sequence(s) 0000")
    assert main([*base, "--split", "0001", "--out", str(tmp_path / "y")]) == 0


# ---------------------------------------------------------------- command line and configuration
@pytest.mark.parametrize("item, needle", [
    ("max_age=eight", "max_age='eight': expected an integer"),
    ("geometry_threshold=abc", "geometry_threshold='abc': expected a number"),
    ("min_hits=three", "min_hits='three': expected an integer"),
    ("max_age=8.5", "max_age='8.5': expected an integer"),
    ("ego_motion=maybe", "ego_motion='maybe': expected true/false"),
    ("matcher=hungarain", "expected one of hungarian, greedy"),
    ("geometry_threshold=nan", "expected a number"),
    ("max_age=null", "expected an integer"),
    ("no_such_field=1", "unknown tracker parameter"),
])
def test_set_is_checked_by_declared_type(synth, tmp_path, capsys, item, needle):
    assert _run(synth, tmp_path / "o", "--set", item, cmd="track") == 2
    _one_line_error(capsys, needle)
    assert not (tmp_path / "o").exists()


def test_set_coerces_values(synth, tmp_path):
    out = tmp_path / "o"
    assert _run(synth, out, "--set", "output_min_score=none", "--set", "ego_motion=no", "--set", "max_age=8",
                cmd="track", preset="default") == 0
    import yaml

    cfg = yaml.safe_load((out / "config.yaml").read_text())["tracker"]
    assert cfg["output_min_score"] is None and cfg["ego_motion"] is False and cfg["max_age"] == 8


def test_coerce_field_covers_every_field_type():
    from dataclasses import fields

    from reidmot.tracking.config import TrackerConfig, coerce_field

    cfg = TrackerConfig()
    for f in fields(TrackerConfig):  # every field's own value, written as text, comes back unchanged
        v = getattr(cfg, f.name)
        text = "null" if v is None else str(v).lower() if isinstance(v, bool) else str(v)
        assert coerce_field(TrackerConfig, f.name, text) == v, f.name
    assert coerce_field(TrackerConfig, "birth_min_score", "1.5") == 1.5
    assert coerce_field(TrackerConfig, "birth_min_score", "~") is None
    assert coerce_field(TrackerConfig, "output_coasting", "off") is False
    assert coerce_field(TrackerConfig, "max_age", 8.0) == 8  # YAML 8.0 is a whole number
    with pytest.raises(ValueError, match="expected an integer"):
        coerce_field(TrackerConfig, "max_age", True)


def test_config_file_errors_are_one_line(synth, tmp_path, capsys):
    assert _run(synth, tmp_path / "o", "--config", str(tmp_path / "missing.yaml"), cmd="track") == 2
    _one_line_error(capsys, "missing.yaml", "not found")
    bad = tmp_path / "broken.yaml"
    bad.write_text("max_age: [1\nmin_hits: 2\n")
    assert _run(synth, tmp_path / "o", "--config", str(bad), cmd="track") == 2
    _one_line_error(capsys, "broken.yaml:2", "not valid YAML")
    bad.write_text("max_age: 8.5\n")
    assert _run(synth, tmp_path / "o", "--config", str(bad), cmd="track") == 2
    _one_line_error(capsys, "broken.yaml", "max_age=8.5")


def test_ctrl_c_is_one_line_and_resume_says_what_it_skipped(synth, tmp_path, capsys, monkeypatch):
    import reidmot.online.run as run_mod

    real = run_mod.track_sequence
    calls = []

    def interrupt_second(seq, *a, **k):
        calls.append(seq.name)
        if len(calls) == 2:
            raise KeyboardInterrupt
        return real(seq, *a, **k)

    monkeypatch.setattr(run_mod, "track_sequence", interrupt_second)
    out = tmp_path / "res"
    assert _run(synth, out) == 130
    err = capsys.readouterr().err.strip()
    assert err.splitlines() == ["reidmot run: interrupted; rerun with --resume to continue"]
    monkeypatch.setattr(run_mod, "track_sequence", real)
    assert _run(synth, out, "--resume") == 0
    text = capsys.readouterr().out
    assert "resume: skipped 1 sequence(s)" in text and "0000" in text
    assert _combined(out)["HOTA"] > 90


def test_sim_width_zero_is_one_line(tmp_path, capsys):
    assert main(["sim", "--scenario", "crossing", "--frames", "2", "--width", "0", "--out", str(tmp_path / "s")]) == 2
    _one_line_error(capsys, "--width")


def test_version_and_help(capsys):
    with pytest.raises(SystemExit) as e:
        main(["--version"])
    assert e.value.code == 0
    assert capsys.readouterr().out.startswith("reidmot 0.")


def test_unreadable_images_warn_once_naming_the_file(synth, tmp_path, capsys):
    from PIL import Image

    root, _ = synth
    img_dir = root / "training" / "image_02" / "0000"
    img_dir.mkdir(parents=True)
    buf = tmp_path / "frame.png"
    Image.fromarray(np.full((375, 1242, 3), 90, np.uint8)).save(buf)
    for f in range(30):
        (img_dir / f"{f:06d}.png").write_bytes(buf.read_bytes())
    (img_dir / "000003.png").write_bytes(buf.read_bytes()[:400])  # truncated
    (img_dir / "000005.png").write_text("not an image\n")  # a text file named .png
    assert _run(synth, tmp_path / "o", "--assoc", "two_step", "--reid-model", "color_histogram", split="0000") == 0
    err = capsys.readouterr().err
    lines = [ln for ln in err.splitlines() if "not a readable image" in ln]
    assert len(lines) == 1, err
    assert "000003.png" in lines[0] and "and 1 more" in lines[0]
    assert "Traceback" not in err and "warnings.warn" not in err


def test_video_has_a_title_and_legend_band(synth, tmp_path):
    from PIL import Image

    from reidmot.viz.video import render_tracking_video

    root, _ = synth
    out = tmp_path / "res"
    assert _run(synth, out, split="0000", cmd="track") == 0
    gif = render_tracking_video(root, "0000", out / "data" / "0000.txt", tmp_path / "v.gif", max_frames=3,
                                title="run 0: paper, geometry only (no appearance)")
    plain = render_tracking_video(root, "0000", out / "data" / "0000.txt", tmp_path / "p.gif", max_frames=3)
    with Image.open(gif) as a, Image.open(plain) as b:
        assert a.size[0] == b.size[0] and a.size[1] == b.size[1] + 20  # one more text line: the title
        band = np.asarray(a.convert("RGB"))[: a.size[1] - b.size[1] + 28]
    assert (band.max(axis=2) > 240).sum() > 200  # white title text is drawn at the output size


def test_warn_once_per_condition(caplog):
    import logging

    from reidmot.log import WarnOnce, get_logger

    warn = WarnOnce(get_logger("test"))
    with caplog.at_level(logging.WARNING, logger="reidmot"):
        assert warn("a", "first") and not warn("a", "again") and warn("b", "other")
    assert [r.getMessage() for r in caplog.records] == ["first", "other"]


def test_cli_warnings_are_one_line_without_source():
    import subprocess
    import sys

    code = ("import warnings\nfrom reidmot.log import get_logger, setup_cli_logging\nsetup_cli_logging()\n"
            "get_logger('x').warning('a condition\\nspread over two lines')\n"
            "warnings.warn('a library warning', UserWarning, stacklevel=1)\n")
    res = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=60)
    err = res.stderr.splitlines()
    assert err == ["warning: a condition spread over two lines", "warning: a library warning"], res.stderr


def _interrupt(argv, after_s: float, wait_for: str | None = None):
    """Run ``reidmot argv`` in its own process group and press Ctrl-C (SIGINT to the group) ``after_s`` seconds
    after it started (or after it printed a line containing ``wait_for``)."""
    import os
    import signal
    import subprocess
    import sys
    import time

    p = subprocess.Popen([sys.executable, "-m", "reidmot.cli", *argv], stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                         text=True, start_new_session=True, env=dict(os.environ, PYTHONUNBUFFERED="1"),
                         preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_DFL))
    seen = []
    if wait_for is not None:
        for line in p.stdout:
            seen.append(line)
            if wait_for in line:
                break
    time.sleep(after_s)
    os.killpg(p.pid, signal.SIGINT)
    out, err = p.communicate(timeout=120)
    return p.returncode, "".join(seen) + out, err


def test_real_ctrl_c_in_the_simulator_is_one_line(tmp_path):
    rc, _, err = _interrupt(["sim", "--frames", "200", "--out", str(tmp_path / "s"), "--quiet", "--workers", "2"], 6.0)
    assert rc == 130, err
    assert err.strip().splitlines() == ["reidmot sim: interrupted"]  # no worker tracebacks


@pytest.mark.shared
def test_real_ctrl_c_during_a_kitti_run_then_resume(shared_data, tmp_path):
    args = ["run", "--kitti-root", str(shared_data / "kitti" / "tracking"),
            "--detections", str(shared_data / "kitti" / "detections" / "pointrcnn_Pedestrian"),
            "--split", "val", "--preset", "ab3dmot", "--out", str(tmp_path / "res")]
    rc, _, err = _interrupt(args, 0.5, wait_for="tracker preset")  # printed once the inputs passed their checks
    assert rc == 130, err
    lines = err.strip().splitlines()
    assert lines[-1:] == ["reidmot run: interrupted; rerun with --resume to continue"]
    # besides it, only the one input note these files deserve (PointRCNN writes some yaws beyond ±π)
    assert len(lines) <= 2 and all("ry outside [-pi, pi) in" in ln for ln in lines[:-1]), err
    assert not (tmp_path / "res").exists()  # nothing half-written where the results go
    assert main([*args, "--resume", "--no-progress"]) == 0
    assert _combined(tmp_path / "res")["IDSW"] == 194  # the pinned ab3dmot number, after the interruption


def test_api_warns_when_probabilities_are_passed_as_logits(caplog):
    import logging

    from helpers_synth import P2

    from reidmot.data import Detections3D
    from reidmot.tracking import Tracker, get_preset
    from reidmot.tracking.tracker import SCORE_WATCH_FRAMES

    boxes = np.array([[0.0, 1.6, 10.0, 0.0, 0.8, 0.6, 1.75]])
    for scale, expect in (("logit", 1), ("probability", 0)):
        tracker = Tracker(get_preset("default"), P2=P2, image_size=(1242, 375))
        caplog.clear()
        with caplog.at_level(logging.WARNING, logger="reidmot"):
            for _ in range(SCORE_WATCH_FRAMES + 5):
                out = tracker.update(Detections3D(boxes, scores=[0.97], score_scale=scale))
        hits = [r for r in caplog.records if "reaches output_min_score=2.0" in r.getMessage()]
        assert len(hits) == expect, scale  # once, and only when nothing can ever be reported
        assert (len(out) == 0) == (scale == "logit")


def test_a_declared_score_scale_is_read_from_the_files(synth, tmp_path, capsys):
    from reidmot.data.detections import read_detections, read_score_scale_header, write_ab3dmot_detections

    root, det = synth
    prob = _probability_copy(det, tmp_path / "prob")
    for f in prob.glob("*.txt"):  # what `reidmot detect run --score-format probability` writes
        write_ab3dmot_detections(f, read_detections(f, classes=None), score_scale="probability")
    assert read_score_scale_header(prob / "0000.txt") == "probability"
    base = ["run", "--kitti-root", str(root), "--split", "0000,0001", "--preset", "default", "--no-progress",
            "--set", "output_min_score=5.0"]
    assert main([*base, "--detections", str(det), "--out", str(tmp_path / "logit")]) == 0
    assert main([*base, "--detections", str(prob), "--out", str(tmp_path / "p")]) == 0  # no --score-scale needed
    assert "scores read as probability" in capsys.readouterr().out
    # the writer keeps 6 decimals: near p = 1 a few mean scores land on the other side of 5.0
    assert _combined(tmp_path / "p")["HOTA"] == pytest.approx(_combined(tmp_path / "logit")["HOTA"], abs=1.5)
    assert main([*base, "--detections", str(prob), "--out", str(tmp_path / "q"), "--score-scale", "logit"]) == 2
    _one_line_error(capsys, "declares '# score_scale: probability'")


def test_no_progress_bar_escapes_when_not_a_terminal(synth, tmp_path, capfd):
    root, det = synth
    assert main(["run", "--kitti-root", str(root), "--detections", str(det), "--split", "0000,0001",
                 "--preset", "paper", "--out", str(tmp_path / "o")]) == 0  # no --no-progress: stderr is a pipe here
    cap = capfd.readouterr()
    assert "\r" not in cap.err and "\x1b" not in cap.err and "\x1b" not in cap.out
    # the config is printed once the inputs passed their checks, before the summary
    assert cap.out.index("tracker preset: paper") < cap.out.index("tracked 60 frames")


def test_eval_of_a_folder_without_config_needs_a_split(synth, tmp_path, capsys):
    out = tmp_path / "res"
    assert _run(synth, out, cmd="track") == 0
    (out / "config.yaml").unlink()
    root, _ = synth
    assert main(["eval", "--results", str(out), "--kitti-root", str(root)]) == 2
    _one_line_error(capsys, "no config.yaml", "--split")
    assert main(["eval", "--results", str(out), "--kitti-root", str(root), "--split", "0000,0001"]) == 0


@pytest.mark.parametrize("name, good", [("geometry_gating", "before"), ("recovery_update", "reinit"),
                                        ("recovery_tracks", "confirmed"), ("emb_threshold", "auto")])
def test_coerce_field_checks_the_choices_of_every_enum_field(name, good):
    """Review fix: the issue-10 enums (and emb_threshold's 'auto') were missing from FIELD_CHOICES, so --set
    and per_class accepted any word there and the error came later without the --set/per_class location."""
    from reidmot.tracking.config import TrackerConfig, coerce_field

    assert coerce_field(TrackerConfig, name, good) == good
    with pytest.raises(ValueError, match=rf"^--set {name}='bogus': expected .*one of .*{good}"):
        coerce_field(TrackerConfig, name, "bogus", where="--set ")


def test_track_classes_with_a_stray_comma_is_one_line(synth, tmp_path, capsys):
    """``--classes Pedestrian,`` (or ``,``) named an empty class ``''`` that was tracked (a second, empty tracker);
    ``track`` parses ``--classes`` as ``bag run`` does: empty names dropped, none at all one line."""
    assert _run(synth, tmp_path / "a", "--classes", ",", cmd="track") == 2
    _one_line_error(capsys, "--classes ','")
    assert _run(synth, tmp_path / "b", "--classes", "Pedestrian,", cmd="track") == 0
    out = capsys.readouterr().out
    assert "''" not in out and "detections_per_class" not in (tmp_path / "b" / "timing.json").read_text()


def test_study_integer_lists_name_the_option(synth, tmp_path, capsys):
    """``--window 1,x`` / ``--seeds 1,,2``: one line naming the option (it was int()'s bare "invalid literal")."""
    root, det = synth
    assert main(["study", "grid", "--kitti-root", str(root), "--detections", str(det), "--split", "0000",
                 "--window", "1,x", "--out", str(tmp_path / "g")]) == 2
    _one_line_error(capsys, "--window '1,x'")
    assert main(["study", "simulated", "--quick", "--seeds", "1,,2", "--out", str(tmp_path / "s")]) == 2
    _one_line_error(capsys, "--seeds '1,,2'")
    assert not (tmp_path / "g").exists() and not (tmp_path / "s").exists()
