# One sample of the master-arm stream for the left arm (mode teleop); a real master publishes this at 100-1000 Hz
# with header.stamp set to the time of the sample (a single sample is followed, then the stream goes stale and
# the platform stops smoothly after teleop_timeout).
# Send at 100 Hz: ros2 topic pub -r 100 /left/master/pose geometry_msgs/msg/PoseStamped "$(cat msg_examples/master_pose.yaml)"
header:
  frame_id: left/ckcm_base
pose:
  position: {x: 0.01, y: -0.02, z: -0.61}
  orientation: {x: 0.0, y: 0.0261769483078731, z: 0.0, w: 0.9996573249755573}
