"""The node executables of one arm: thin ROS shells around ckcm_ros.model."""
