"""``reidmot ros2`` ends on SIGINT/SIGTERM with exit 130/143, quickly and without a traceback — also while a frame
is being tracked (a stand-in for a long PointPillars inference: the pipeline's step sleeps 30 s). The benchmark
``benchmarks/ros_publisher_check.py --sigint-runs 30`` repeats this 30 times with real frames; here a few runs."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import textwrap
import time
from pathlib import Path

import pytest

pytest.importorskip("rclpy")
pytest.importorskip("diagnostic_msgs")

#: the node with a pipeline whose step blocks, and one frame submitted as soon as it is ready
SLOW_NODE = textwrap.dedent("""
    import sys, time
    import numpy as np
    from reidmot.online.pipeline import Pipeline
    def slow(self, frame):
        print("inference started", flush=True)
        time.sleep(30)
    Pipeline.step = slow
    from reidmot.ros import node as N
    from reidmot.ros.sync import SyncedFrame
    from reidmot.data.detections import Detections3D
    init = N.TrackerNode.__init__
    def init_then_submit(self, **kw):
        init(self, **kw)
        if "--busy" in sys.argv:
            self.worker.submit(SyncedFrame(1, Detections3D(np.zeros((0, 7)), scores=np.zeros(0)), None, None, None))
        print("node ready", flush=True)
    N.TrackerNode.__init__ = init_then_submit
    sys.exit(N.main(args=[a for a in sys.argv if a != "--busy"]))
""")


def _env():
    env = dict(os.environ, ROS_DOMAIN_ID=str(200 + os.getpid() % 30), ROS_AUTOMATIC_DISCOVERY_RANGE="LOCALHOST",
               RMW_IMPLEMENTATION="rmw_fastrtps_cpp")
    env.pop("ROS_LOCALHOST_ONLY", None)
    src = str(Path(__file__).resolve().parents[1] / "src")
    env["PYTHONPATH"] = src + os.pathsep + env.get("PYTHONPATH", "")
    return env


def run_and_signal(sig: int, busy: bool, tmp_path) -> tuple[int, float, str]:
    ns = f"/reidmot_shutdown_{os.getpid()}"
    log = tmp_path / f"node_{sig}_{busy}.log"
    with open(log, "w") as out:
        proc = subprocess.Popen([sys.executable, "-c", SLOW_NODE, "reidmot_tracker", *(["--busy"] if busy else []),
                                 "--ros-args", "-p", f"detections_topic:={ns}/dets", "-p", "box2d_source:=detection",
                                 "-p", f"markers_topic:={ns}/m", "-p", f"tracks_topic:={ns}/t",
                                 "-p", f"status_topic:={ns}/s", "-p", f"diagnostics_topic:={ns}/d"],
                                stdout=out, stderr=subprocess.STDOUT, env=_env())
        try:
            want = "inference started" if busy else "node ready"
            end = time.monotonic() + 120
            while want not in log.read_text() and time.monotonic() < end:
                assert proc.poll() is None, log.read_text()
                time.sleep(0.05)
            assert want in log.read_text(), log.read_text()
            t0 = time.monotonic()
            proc.send_signal(sig)
            rc = proc.wait(timeout=30)
            return rc, time.monotonic() - t0, log.read_text()
        finally:
            if proc.poll() is None:
                proc.kill()
                proc.wait()


@pytest.mark.parametrize(("sig", "busy", "code"), [(signal.SIGINT, True, 130), (signal.SIGTERM, True, 143),
                                                    (signal.SIGINT, False, 130)])
def test_a_signal_ends_the_node_with_its_exit_code_quickly_and_without_a_traceback(sig, busy, code, tmp_path):
    rc, took, text = run_and_signal(sig, busy, tmp_path)
    assert rc == code, text
    assert "Traceback" not in text and "RCLError" not in text, text
    assert "reidmot ros2: frames received" in text, text  # the summary is printed on the way out
    # 2 s is the requirement (benchmarks/ros_publisher_check.py checks it 30 times); the suite allows for CI load
    assert took < 5.0, f"exit took {took:.2f} s\n{text}"
    if busy:
        assert "'shutdown': 1" in text, text  # the frame in progress is counted as dropped at shutdown
