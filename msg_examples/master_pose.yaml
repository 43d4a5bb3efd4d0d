# One sample of the master-arm stream for the left arm (mode teleop). A master arm publishes such samples at
# 100-1000 Hz, each stamped with the time it was taken on the arm's clock; kinematics_node rejects a sample older
# than teleop_timeout or ahead of its clock by more than master_max_future. In the standard set-up
# (use_sim_time:=true) that clock is the arm's simulated /left/clock, which `ros2 topic pub` cannot stamp with:
# stream with `python3 -m ckcm_ros.tools.master_sim --ros-args -r __ns:=/left -r /clock:=/left/clock
# -p use_sim_time:=true -p frame_prefix:=left/` instead. Published as it is (stamp 0) the sample is rejected as
# stale, which shows the check; for nodes on wall time (use_sim_time:=false) add `stamp: now` to the header.
# Send: ros2 topic pub -r 100 /left/master/pose geometry_msgs/msg/PoseStamped "$(cat msg_examples/master_pose.yaml)"
header:
  frame_id: left/ckcm_base
pose:
  position: {x: 0.01, y: -0.02, z: -0.61}
  orientation: {x: 0.0, y: 0.0261769483078731, z: 0.0, w: 0.9996573249755573}
