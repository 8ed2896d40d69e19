"""One writer per results folder, with real processes: a second process that targets an ``--out`` in use is
refused at once (exit 2, one line naming the owner), a lock left by a killed process is taken over with one
warning, and two ``reidmot run`` processes started together on one ``--out`` leave one complete run."""

from __future__ import annotations

import json
import logging
import os
import signal
import subprocess
import sys
import time

import pytest
from helpers_synth import make_dataset

from reidmot.cli import main
from reidmot.data.lock import FolderInUseError, lock_path, results_folder_lock

HOLDER = """
import sys
from reidmot.data.lock import results_folder_lock
with results_folder_lock(sys.argv[1], "holder for the test"):
    print("locked", flush=True)
    sys.stdin.read()  # until the test closes stdin (or kills this process)
"""


def _reidmot(*args, timeout=120):
    return subprocess.run([sys.executable, "-m", "reidmot.cli", *map(str, args)], capture_output=True, text=True,
                          timeout=timeout, env={**os.environ, "PYTHONUNBUFFERED": "1"})


def _holder(path):
    proc = subprocess.Popen([sys.executable, "-c", HOLDER, str(path)], stdin=subprocess.PIPE, stdout=subprocess.PIPE,
                            text=True)
    assert proc.stdout.readline().strip() == "locked"
    return proc


@pytest.fixture
def synth(tmp_path):
    return make_dataset(tmp_path / "kitti", frames=40, people=4)


#: two configurations whose results differ on the synthetic scene
VARIANTS = {"paper": ["--preset", "paper"], "strict": ["--preset", "paper", "--set", "min_hits=6", "--set", "max_age=1"]}


def _run_args(root, det, out, variant):
    return ["run", "--kitti-root", root, "--detections", det, "--split", "0000", *VARIANTS[variant],
            "--out", out, "--no-progress"]


def test_a_second_process_is_refused_at_once_and_the_folder_is_untouched(synth, tmp_path):
    root, det = synth
    out = tmp_path / "res"
    assert main([str(a) for a in _run_args(root, det, out, "paper")]) == 0
    before = {p.relative_to(out): p.read_bytes() for p in out.rglob("*") if p.is_file()}
    holder = _holder(out)
    try:
        t0 = time.perf_counter()
        second = _reidmot(*_run_args(root, det, out, "strict"))
        waited = time.perf_counter() - t0
        lines = second.stderr.strip().splitlines()
        assert second.returncode == 2 and len(lines) == 1, second.stderr
        assert f"{out} is in use by pid {holder.pid}" in lines[0] and "holder for the test" in lines[0]
        assert waited < 30  # at once: no tracking was started (a start-up of the interpreter, not a run)
        evaluation = _reidmot("eval", "--results", out, "--kitti-root", root)  # an evaluation writes there too
        assert evaluation.returncode == 2 and "is in use by pid" in evaluation.stderr
        with pytest.raises(FolderInUseError, match=f"pid {holder.pid}"):  # the library refuses it as well
            with results_folder_lock(out):
                pass
    finally:
        holder.stdin.close()
        holder.wait(timeout=30)
    after = {p.relative_to(out): p.read_bytes() for p in out.rglob("*") if p.is_file()}
    assert after == before and not lock_path(out).exists()
    assert not (tmp_path / ".res.partial").exists()


def test_a_lock_left_by_a_killed_process_is_taken_over_with_one_warning(tmp_path, caplog):
    out = tmp_path / "res"
    holder = _holder(out)
    os.kill(holder.pid, signal.SIGKILL)
    holder.wait(timeout=30)
    assert json.loads(lock_path(out).read_text())["pid"] == holder.pid  # left behind
    with caplog.at_level(logging.WARNING, logger="reidmot"):
        with results_folder_lock(out, "the next run") as path:
            owner = json.loads(path.read_text())
            assert owner["pid"] == os.getpid() and owner["command"] == "the next run"
            with results_folder_lock(out):  # re-entrant within one thread (the command, then track_run)
                pass
            assert path.exists()
    hits = [r.getMessage() for r in caplog.records if "taking over the lock" in r.getMessage()]
    assert len(hits) == 1 and f"pid {holder.pid}" in hits[0]
    assert not lock_path(out).exists()


def test_another_thread_of_the_same_process_is_refused(tmp_path):
    import threading

    out = tmp_path / "res"
    errors = []

    def second():
        try:
            with results_folder_lock(out):
                pass
        except FolderInUseError as err:
            errors.append(str(err))

    with results_folder_lock(out):
        t = threading.Thread(target=second)
        t.start()
        t.join()
    assert len(errors) == 1 and "another thread" in errors[0]


def test_two_runs_started_together_leave_one_complete_run(synth, tmp_path):
    """Whatever the interleaving: each process either finishes or is refused with exit 2, and the folder holds
    one configuration's complete results (its config, its data and its metrics), never a mix or an emptied folder."""
    root, det = synth
    reference = {}
    for variant in VARIANTS:
        ref = tmp_path / f"ref_{variant}"
        assert main([str(a) for a in _run_args(root, det, ref, variant)]) == 0  # references, one at a time
        reference[(ref / "config.yaml").read_text()] = ((ref / "data" / "0000.txt").read_bytes(),
                                                        json.loads((ref / "metrics.json").read_text()))
    assert len({data for data, _ in reference.values()}) == 2  # the two configurations give different results
    out = tmp_path / "res"
    procs = [subprocess.Popen([sys.executable, "-m", "reidmot.cli", *map(str, _run_args(root, det, out, p))],
                              stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
             for p in VARIANTS]
    results = [(p.communicate(timeout=180)[1], p.returncode) for p in procs]
    for err, rc in results:
        assert rc == 0 or (rc == 2 and "is in use by pid" in err), err
    data, metrics = reference[(out / "config.yaml").read_text()]  # one of the two configurations, whole
    assert (out / "data" / "0000.txt").read_bytes() == data
    assert json.loads((out / "metrics.json").read_text()) == metrics
    assert (out / "timing.json").is_file() and not lock_path(out).exists()


def test_a_run_stopped_between_the_two_renames_of_its_swap_loses_nothing(synth, tmp_path, capsys):
    """``out`` → ``.out.old``, then ``.out.partial`` → ``out``: stopped in between, the previous run is put back
    (one warning) by the next command that reads the folder."""
    root, det = synth
    out = tmp_path / "res"
    assert main([str(a) for a in _run_args(root, det, out, "paper")]) == 0
    metrics = (out / "metrics.json").read_bytes()
    os.replace(out, tmp_path / ".res.old")
    capsys.readouterr()
    assert main(["eval", "--results", str(out), "--kitti-root", str(root)]) == 0
    assert "restored the previous results" in capsys.readouterr().err
    assert (out / "metrics.json").read_bytes() == metrics and not (tmp_path / ".res.old").exists()


def test_every_command_that_writes_an_out_folder_is_refused_while_it_is_in_use(tmp_path, capsys):
    """The lock is taken in one place for every command (cli.main): demo, study, detect, sim and reid write
    their --out through it as run does (each refused before it does any work)."""
    import argparse

    from reidmot.data.lock import command_output_lock

    out = tmp_path / "busy"
    holder = _holder(out)
    try:
        for argv in (["demo", "--out", str(out), "--frames", "5", "--no-video"],
                     ["study", "simulated", "--quick", "--out", str(out)],
                     ["sim", "--frames", "2", "--out", str(out)],
                     ["reid", "calibrate", "--model", "color_histogram", "--data", str(tmp_path), "--format", "folder",
                      "--output", str(out)]):
            capsys.readouterr()
            assert main(argv) == 2, argv
            err = capsys.readouterr().err
            assert f"is in use by pid {holder.pid}" in err and len(err.strip().splitlines()) == 1, err
        assert sorted(p.name for p in tmp_path.iterdir()) == [".busy.lock"]  # nothing was written
    finally:
        holder.stdin.close()
        holder.wait(timeout=30)
    a, b = tmp_path / "a", tmp_path / "b.json"
    with command_output_lock(argparse.Namespace(out=str(a), results=None, output=b, onnx="")) as paths:
        assert paths == [a, b] and lock_path(a).is_file() and lock_path(b).is_file()
    assert not lock_path(a).exists() and not lock_path(b).exists()
