"""ckcm_ros: a 6-DOF closed-kinematic-chain end-effector (Nguyen & Pooran 1989) for ROS 2 Jazzy."""
