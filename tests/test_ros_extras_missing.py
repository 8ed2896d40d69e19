"""Without the bag/ros/viz extras the commands still exist and say which extra to install (exit 2), before any
work starts."""

from __future__ import annotations

import subprocess
import sys

CODE = """
import sys
for name in ("rosbags", "rclpy", "rerun"):
    sys.modules[name] = None  # any import of these now fails
from reidmot.cli import main
assert main(["bag", "run", "--bag", "b", "--detections-topic", "/d", "--out", "o"]) == 2
assert main(["ros2", "--ros-args", "-p", "max_age:=3"]) == 2
assert main(["sim", "--out", sys.argv[1] + "/s", "--frames", "2", "--format", "rosbag2"]) == 2
assert main(["sim", "--out", sys.argv[1] + "/s", "--frames", "2", "--rerun", sys.argv[1] + "/x.rrd"]) == 2
assert main(["demo", "--out", sys.argv[1] + "/d", "--frames", "2", "--rerun", sys.argv[1] + "/y.rrd"]) == 2
print("ok")
"""


def test_missing_extras_name_the_extra(tmp_path):
    res = subprocess.run([sys.executable, "-c", CODE, str(tmp_path)], capture_output=True, text=True, timeout=120)
    assert res.returncode == 0, res.stdout + res.stderr
    err = res.stderr
    assert "reidmot bag: needs 'rosbags', which is not installed: pip install 'reidmot[bag]'" in err
    assert "reidmot ros2: needs 'rclpy', which is not installed: pip install 'reidmot[ros]'" in err
    assert "--format rosbag2 needs rosbags, which is not installed: pip install 'reidmot[bag]'" in err
    assert err.count("--rerun needs rerun") == 2 and "pip install 'reidmot[viz]'" in err
    assert not (tmp_path / "s").exists() and not (tmp_path / "d").exists()  # refused before simulating
