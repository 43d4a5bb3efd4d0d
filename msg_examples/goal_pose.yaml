# Autonomous goal for the left arm (mode autonomous): 3 cm forward, 2 cm up, 5 deg yaw from home (z_home = -0.6 m).
# Send: ros2 topic pub --once /left/goal_pose geometry_msgs/msg/PoseStamped "$(cat $(ros2 pkg prefix ckcm_ros)/share/ckcm_ros/msg_examples/goal_pose.yaml)"
header:
  frame_id: left/ckcm_base
pose:
  position: {x: 0.03, y: 0.0, z: -0.58}
  orientation: {x: 0.0, y: 0.0, z: 0.04361938736533599, w: 0.9990482215818578}
