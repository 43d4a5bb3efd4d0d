# Machine parameters of one CKCM end-effector (Nguyen & Pooran 1989, eq 58 + documented defaults).
# A ROS 2 params file: every node reads it with  --ros-args --params-file config/ckcm_params.yaml
# SI units throughout (m, kg, s, rad). ckcm_ros.model.CkcmParams.from_yaml() loads the same file.
/**:
  ros__parameters:
    ckcm:
      m: 20.0  # [kg] total mass of one link (eq 42)
      m1: 4.4  # [kg] mass of the moving part of one link (eq 42)
      M: 30.0  # [kg] mass of the payload platform
      r_A: 0.7  # [m] radius of the payload platform joint circle (eq 3)
      r_B: 0.8  # [m] radius of the base platform joint circle (eq 4)
      theta_A: 0.5235987755982988  # [rad] angle between joints A1 and A2 (eq 2)
      theta_B: 1.6406094968746698  # [rad] angle between joints B1 and B2 (eq 2)
      l_s: 0.5  # [m] length of the stationary part of a link (eq 41, not in the paper)
      I: [4.21875, 4.21875, 8.4375]  # [kg m^2] principal inertias I1, I2, I3 of the payload platform (eq 24, not in the paper: a thin uniform 30 kg disc of radius 0.75 m, M r^2/4 and M r^2/2, 5 cm beyond the r_A = 0.7 m joint circle)
      g: [0.0, 0.0, -9.81]  # [m/s^2] gravity vector in the base frame {B}
      z_home: -0.6  # [m] home height of the payload centroid in {B} (negative: below the base)
      l_min: 0.35  # [m] shortest actuator length (stroke end)
      l_max: 1.35  # [m] longest actuator length (stroke end)
      v_max: 0.17  # [m/s] actuator speed limit (the paper's fastest case, 17 cm/s)
      a_max: 2.0  # [m/s^2] actuator acceleration limit
      j_max: 20.0  # [m/s^3] actuator jerk limit (motion generation: the rate of change of the actuator acceleration)
      f_max: 2000.0  # [N] actuator force limit
      joint_angle_max: 1.2217304763960306  # [rad] universal-joint angle limit, between a link and the normal of the platform it joins
      cond_max: 200.0  # [1] largest condition number accepted: kappa of the mechanism (unit-free) and cond(V) of the Euler angles (near-singular beyond)
