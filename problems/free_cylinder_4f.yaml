name: free_cylinder_4f
description: >
  The four-finger, sixteen-joint hand holds a free 50 mm cylinder (60 g, under gravity) by four
  fingertips at its mid-height and turns it about its vertical axis and back by rolling.
hand:
  model_file: ../sim/models/qphand/qphand4.xml
  base_pose: {position_m: [0.0, 0.0, 0.07]}
  servo: {kp_nm_per_rad: 20.0, kd_nms_per_rad: 0.2, gravity_compensation: true}
  fingers:
    - &finger
      name: f0
      anchor_body: f0_anchor
      T_af0: {position_m: [0.0, 0.0, -0.035], rpy_rad: [3.141592653589793, 0.0, 0.0]}
      fingertip: {radius_m: 0.0127, mass_kg: 0.007, friction: 1.0, cap_half_angle_rad: 1.2}
      flexure:
        stiffness: {rotational_nm_per_rad: [0.5, 0.5, 0.5], translational_n_per_m: [600.0, 600.0, 600.0]}
        damping_s: 0.01
    - {<<: *finger, name: f1, anchor_body: f1_anchor}
    - {<<: *finger, name: f2, anchor_body: f2_anchor}
    - {<<: *finger, name: f3, anchor_body: f3_anchor}
object:
  shape: {type: cylinder, radius_m: 0.025, half_length_m: 0.04, usable_half_length_m: 0.03}
  mass_kg: 0.06
  environment: {type: free}
  friction: 1.0
initial_grasp:
  contacts:
    - {finger: f0, azimuth_rad: 0.7853981633974483, height_m: 0.0}
    - {finger: f1, azimuth_rad: 2.356194490192345, height_m: 0.0}
    - {finger: f2, azimuth_rad: 3.9269908169872414, height_m: 0.0}
    - {finger: f3, azimuth_rad: 5.497787143782138, height_m: 0.0}
  grip_force_n: 1.5
  settle_s: 0.4
motion:
  waypoints:
    - {t_s: 0.0, rotation_rad: [0.0, 0.0, 0.0]}
    - {t_s: 3.0, rotation_rad: [0.0, 0.0, 0.3]}
    - {t_s: 6.0, rotation_rad: [0.0, 0.0, 0.0]}
plant:
  sim: {timestep_s: 0.001, integrator: implicitfast, contact_solref_s: 0.002}
