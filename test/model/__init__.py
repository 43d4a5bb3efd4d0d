"""Tests of ckcm_ros.model: physics against physics, no ROS."""
