# One sample of the master-arm stream for the left arm (mode teleop). A master arm publishes such samples at
# 100-1000 Hz, each stamped with the time it was taken on the arm's clock; kinematics_node rejects a sample older
# than teleop_timeout or ahead of its clock by more than master_max_future. An unstamped sample (stamp 0, as here)
# is taken at its arrival time, so this file works with `ros2 topic pub` under sim time too. A smooth simulated
# master: `ros2 run ckcm_ros ckcm_master_sim --ros-args -r __ns:=/left -r /clock:=/left/clock
# -p use_sim_time:=true -p frame_prefix:=left/`.
# Send: ros2 topic pub -r 100 /left/master/pose geometry_msgs/msg/PoseStamped "$(cat $(ros2 pkg prefix ckcm_ros)/share/ckcm_ros/msg_examples/master_pose.yaml)"
header:
  frame_id: left/ckcm_base
pose:
  position: {x: 0.01, y: -0.02, z: -0.61}
  orientation: {x: 0.0, y: 0.0261769483078731, z: 0.0, w: 0.9996573249755573}
