"""``reidmot ros2``: run the tracker as a ROS 2 node (needs the ``ros`` extra: the ROS 2 Jazzy wheels).

Node settings are ROS parameters (``--ros-args -p max_age:=8 -p detections_topic:=/dets``, or
``--ros-args --params-file FILE``): every TrackerConfig field by its own name, plus the topics, QoS and
calibration parameters of :mod:`reidmot.ros.node` (docs/robot.md). ``--shipped-files params|launch`` prints the
path of the shipped parameter file or launch description (``ros2 launch "$(reidmot ros2 --shipped-files
launch)"``)."""

from __future__ import annotations

import argparse
import os
from pathlib import Path

import rclpy  # noqa: F401  (the optional extra: a missing one is reported by cli.py)

FASTDDS_PROFILE = Path(__file__).resolve().parents[1] / "ros" / "fastdds_localhost.xml"
SHIPPED = {"params": FASTDDS_PROFILE.with_name("reidmot_params.yaml"),
           "launch": FASTDDS_PROFILE.with_name("reidmot.launch.yaml")}


def cmd_ros2(args) -> int:
    if args.shipped_files:
        print(SHIPPED[args.shipped_files])
        return 0
    from reidmot.ros.node import main

    if args.fastdds_profile:
        for var in ("FASTDDS_DEFAULT_PROFILES_FILE", "FASTRTPS_DEFAULT_PROFILES_FILE"):
            os.environ.setdefault(var, str(FASTDDS_PROFILE))
    ros_args = ["--ros-args", *args.ros_args] if args.ros_args else []
    return main(args=["reidmot_tracker", *ros_args])


def register(sub) -> None:
    p = sub.add_parser("ros2", help="run the tracker as a ROS 2 node (needs reidmot[ros])",
                       description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--fastdds-profile", action="store_true",
                   help=f"use {FASTDDS_PROFILE.name} (32 MiB shared-memory segment + UDP on 127.0.0.1) unless "
                        "FASTDDS_DEFAULT_PROFILES_FILE is already set")
    p.add_argument("--shipped-files", choices=sorted(SHIPPED), default=None,
                   help="print the path of the shipped parameter YAML (params) or launch description (launch) and exit")
    p.add_argument("--ros-args", dest="ros_args", nargs=argparse.REMAINDER, default=None,
                   help="ROS arguments, last: --ros-args -p name:=value -r old:=new ...")
    p.set_defaults(func=cmd_ros2)
