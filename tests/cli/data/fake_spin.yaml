# A short cylinder spin for runs against the fake plant and controller of tests/cli/fakes.py.
name: fake_spin
hand:
  model_file: hand3.xml
  base_pose: {position_m: [0.0, 0.0, 0.06]}
  fingers:
    - name: f0
      anchor_body: f0_anchor
      T_af0: {position_m: [0.0, 0.0, -0.042], rpy_rad: [3.141592653589793, 0.0, 0.0]}
    - name: f1
      anchor_body: f1_anchor
      T_af0: {position_m: [0.0, 0.0, -0.042], rpy_rad: [3.141592653589793, 0.0, 0.0]}
    - name: f2
      anchor_body: f2_anchor
      T_af0: {position_m: [0.0, 0.0, -0.042], rpy_rad: [3.141592653589793, 0.0, 0.0]}
object:
  shape: {type: cylinder, radius_m: 0.03, half_length_m: 0.04, usable_half_length_m: 0.03}
  mass_kg: 0.08
  environment: {type: hinge, axis: [0, 0, 1], point_m: [0, 0, 0]}
initial_grasp:
  contacts:
    - {finger: f0, azimuth_rad: 0.0}
    - {finger: f1, azimuth_rad: 2.0943951023931953}
    - {finger: f2, azimuth_rad: 4.1887902047863905}
  grip_force_n: 1.5
motion:
  waypoints:
    - {t_s: 0.0, angle_rad: 0.0}
    - {t_s: 0.6, angle_rad: 0.3}
    - {t_s: 1.0, angle_rad: 0.2}
loop: {rate_hz: 200.0}
