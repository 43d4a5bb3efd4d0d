"""Tests of ckcm_ros.ros: message conversion and the shared node plumbing."""
