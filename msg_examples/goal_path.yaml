# Autonomous path for the left arm (mode autonomous): four waypoints around home, each reached rest-to-rest.
# Send: ros2 topic pub --once /left/goal_path geometry_msgs/msg/PoseArray "$(cat $(ros2 pkg prefix ckcm_ros)/share/ckcm_ros/msg_examples/goal_path.yaml)"
header:
  frame_id: left/ckcm_base
poses:
  - position: {x: 0.04, y: 0.0, z: -0.6}
    orientation: {x: 0.0, y: 0.0, z: 0.0, w: 1.0}
  - position: {x: 0.0, y: 0.03, z: -0.57}
    orientation: {x: 0.0, y: 0.0, z: 0.0, w: 1.0}
  - position: {x: -0.04, y: 0.0, z: -0.6}
    orientation: {x: 0.0436193873653, y: 0.0, z: 0.0, w: 0.9990482215819}
  - position: {x: 0.0, y: 0.0, z: -0.6}
    orientation: {x: 0.0, y: 0.0, z: 0.0, w: 1.0}
