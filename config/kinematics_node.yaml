# kinematics_node parameters (ROS params file; works under any namespace). Generated defaults, see
# docs/nodes.md or `python -m ckcm_ros.tools.param_docs --markdown`. Use with
#   ckcm_kinematics --ros-args --params-file config/ckcm_params.yaml --params-file config/kinematics_node.yaml
/**:
  ros__parameters:
    mode: hold                # hold | teleop | autonomous (change at run time via set_parameters)
    rate: 1000.0              # [Hz] setpoint rate
    teleop_timeout: 0.1       # [s] master stream older than this is stale -> smooth stop
    master_max_future: 0.05   # [s] master poses stamped further ahead are rejected
    speed_fraction: 0.9       # fraction of ckcm.v_max used for planning / teleop
    accel_fraction: 0.9       # fraction of ckcm.a_max used for planning / teleop
    jerk_fraction: 0.9        # fraction of ckcm.j_max used for planning / teleop
    master_window: 0.02       # [s] teleop: master velocity = slope of the samples of this window
    master_jump: 0.0005       # [m] teleop: samples this far off a line are a step (target velocity 0)
    goal_tolerance: 1.0e-6    # [m, rad] a goal this close to the current one is acknowledged, not re-planned
    max_path_length: 1000     # [poses] largest accepted goal_path
    path_check_samples: 16    # workspace checks per straight segment
    ellipse_v_max: 0.17       # [m/s] peak actuator speed of ~/run_ellipse
