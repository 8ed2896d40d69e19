"""ROS 2 integration (optional extras ``reidmot[bag]``, ``reidmot[ros]``): rosbag2 replay and writing with ``rosbags`` (no ROS
install needed), MarkerArray output, and an rclpy node. Everything runs the one streaming
:class:`~reidmot.online.pipeline.Pipeline`."""
