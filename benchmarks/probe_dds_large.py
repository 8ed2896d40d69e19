"""How many 1.8 MB PointCloud2 messages a subscriber on the same host receives, per subscriber QoS and Fast DDS
transport (default vs ``reidmot/ros/fastdds_localhost.xml`` on both sides). Publisher: reliable, keep last 10,
50 clouds at 10 Hz after discovery. Needs the ``ros`` extra; loopback only (localhost discovery, private domain).

    .venv/bin/python benchmarks/probe_dds_large.py
"""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

PROFILE = Path(__file__).resolve().parents[1] / "src" / "reidmot" / "ros" / "fastdds_localhost.xml"
N, POINTS = 50, 115_000  # 115k points x 16 bytes = 1.84 MB

PUB = f"""
import time, numpy as np, rclpy
from rclpy.qos import QoSProfile, ReliabilityPolicy
from sensor_msgs.msg import PointCloud2
from reidmot.ros import messages as M
rclpy.init(); n = rclpy.create_node("probe_pub")
pub = n.create_publisher(PointCloud2, "/probe/cloud", QoSProfile(depth=10, reliability=ReliabilityPolicy.RELIABLE))
t = time.time()
while pub.get_subscription_count() == 0 and time.time() - t < 30:
    rclpy.spin_once(n, timeout_sec=0.05)
time.sleep(0.5)
pts = np.random.default_rng(0).normal(size=({POINTS}, 4)).astype(np.float32)
for i in range({N}):
    pub.publish(M.serialize(M.points_to_cloud(pts, i + 1), M.POINTCLOUD2))
    time.sleep(0.1)
time.sleep(1.0)
"""


def run(reliability: str, profile: bool) -> int:
    """Messages received by a subscriber process (which starts the publisher process with the same environment)."""
    env = dict(os.environ)
    if profile:
        env["FASTRTPS_DEFAULT_PROFILES_FILE"] = env["FASTDDS_DEFAULT_PROFILES_FILE"] = str(PROFILE)
    code = f"""
import rclpy, subprocess, sys, time
from rclpy.qos import QoSProfile, ReliabilityPolicy
from sensor_msgs.msg import PointCloud2
got = []
rclpy.init(); n = rclpy.create_node("probe_sub")
rel = ReliabilityPolicy.{'BEST_EFFORT' if reliability == 'best_effort' else 'RELIABLE'}
n.create_subscription(PointCloud2, "/probe/cloud", lambda raw: got.append(1), QoSProfile(depth=5, reliability=rel), raw=True)
p = subprocess.Popen([sys.executable, "-c", {PUB!r}])
while p.poll() is None:
    rclpy.spin_once(n, timeout_sec=0.02)
print(len(got))
"""
    out = subprocess.run([sys.executable, "-c", code], env=env, capture_output=True, text=True, timeout=120)
    return int(out.stdout.strip().splitlines()[-1])


def main() -> None:
    os.environ.setdefault("ROS_DOMAIN_ID", str(150 + os.getpid() % 50))
    os.environ["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "LOCALHOST"
    print(f"{N} clouds of {POINTS * 16 / 1e6:.2f} MB at 10 Hz, reliable publisher")
    print("| subscriber | transport | received |\n|---|---|---|")
    for rel in ("best_effort", "reliable"):
        for prof in (False, True):
            print(f"| {rel} | {'fastdds_localhost.xml' if prof else 'Fast DDS default'} | {run(rel, prof)} / {N} |",
                  flush=True)


if __name__ == "__main__":
    main()
