# inverse_dynamics_node parameters (ROS params file; works under any namespace). See docs/nodes.md.
/**:
  ros__parameters:
    kp_linear: 3600.0         # [1/s^2] position gain on x, y, z
    kd_linear: 120.0          # [1/s] velocity gain on x, y, z
    kp_angular: 3600.0        # [1/s^2] position gain on alpha, beta, gamma
    kd_angular: 120.0         # [1/s] velocity gain on alpha, beta, gamma
    control_period: 0.001     # [s] the period the gains must be stable at (= actuator_sim dt)
    feedback: true            # false: pure feedforward at the setpoint
    simplified: false         # true: the paper's eq 57 (velocity products dropped)
    midpoint: true            # dynamics at the predicted mid-step state (zero-order hold)
    link_model: point_mass    # point_mass (exact) | paper (eq 39: singular at a vertical link)
    platform_inertia: body    # body (exact) | paper (base-frame omega, diagonal inertia)
    state_timeout: 1.0        # [s, wall] actuator/state silence that counts as a fault
    setpoint_timeout: 0.1     # [s] setpoint silence after which the setpoint brakes to rest
    resume_ramp: 0.1          # [s] feedback ramp after a fault
    fk_tolerance: 1.0e-9      # [m] largest accepted forward-kinematics residual
