name: screw
description: >
  Turn a screw (a 60 mm knob on a thread of 5 mm lead, right-handed: positive rotation about +z moves it
  out) into its thread by rolling three fingertips on it, while pressing it axially into the thread.
  The thread is self-locking (friction loss above the preload's back-driving torque) and a 1 N preload
  keeps it engaged.
hand:
  model_file: ../sim/models/qphand/qphand.xml
  base_pose: {position_m: [0.0, 0.0, 0.06]}
  servo: {kp_nm_per_rad: 20.0, kd_nms_per_rad: 0.2, gravity_compensation: true}
  fingers:
    - &finger
      name: f0
      anchor_body: f0_anchor
      T_af0: {position_m: [0.0, 0.0, -0.042], rpy_rad: [3.141592653589793, 0.0, 0.0]}
      fingertip: {radius_m: 0.0127, mass_kg: 0.007, friction: 1.0, cap_half_angle_rad: 1.2}
      flexure:
        stiffness: {rotational_nm_per_rad: [0.5, 0.5, 0.5], translational_n_per_m: [600.0, 600.0, 600.0]}
        damping_s: 0.01
    - {<<: *finger, name: f1, anchor_body: f1_anchor}
    - {<<: *finger, name: f2, anchor_body: f2_anchor}
object:
  shape: {type: cylinder, radius_m: 0.03, half_length_m: 0.04, usable_half_length_m: 0.03}
  mass_kg: 0.08
  environment:
    type: screw
    axis: [0, 0, 1]
    point_m: [0, 0, 0]
    pitch_m_per_rad: 0.00079577    # 5 mm lead / 2π
    friction_loss: 0.002           # thread friction [N·m]
    damping: 0.0005
    preload_n: 1.0
  friction: 1.0
initial_grasp:
  contacts:
    - {finger: f0, azimuth_rad: 0.0, height_m: 0.0}
    - {finger: f1, azimuth_rad: 2.0943951023931953, height_m: 0.0}
    - {finger: f2, azimuth_rad: 4.1887902047863905, height_m: 0.0}
  grip_force_n: 1.5
  settle_s: 0.3
motion:
  waypoints:
    - {t_s: 0.0, angle_rad: 0.0}
    - {t_s: 4.0, angle_rad: -0.4}
  wrench: {target_n: -1.0}   # the object pushes along −z, into the thread
plant:
  sim: {timestep_s: 0.001, integrator: implicitfast, contact_solref_s: 0.002}
