# actuator_sim_node parameters (ROS params file; works under any namespace). See docs/nodes.md.
/**:
  ros__parameters:
    dt: 0.001                 # [s] control period = clock step
    substeps: 1               # RK4 steps per control period
    lockstep: true            # wait for the command of each step (false: free-running)
    lockstep_timeout: 2.0     # [s, wall] longest wait for a command
    realtime_factor: 1.0      # free-running speed relative to the wall clock
    link_model: point_mass    # plant: point_mass (exact) | paper (eq 39: singular at a vertical link)
    platform_inertia: body    # plant: body (exact) | paper (base-frame omega, diagonal inertia)
    plant_mass_scale: 1.0     # scales the plant's masses and inertias (model mismatch)
    plant_payload_scale: 1.0  # scales the plant's payload M and I on top (payload mismatch)
    speed_margin: 0.05        # plant speed limit = ckcm.v_max * (1 + speed_margin)
    noise_position: 0.0       # [m] std of the length sensor noise
    noise_velocity: 0.0       # [m/s] std of the rate sensor noise
    noise_force: 0.0          # [N] std of the force sensor noise
    noise_seed: 0
    command_latency: 0.0      # [s] rounded to whole steps
    marker_rate: 30.0         # [Hz, sim time]
