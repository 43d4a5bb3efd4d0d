"""Tests of ckcm_ros.nodes: the executables as real processes, probed by a real rclpy node."""
