# Stress scenarios of problems/cylinder_spin.yaml for `qproll compare` (qproll.apps.compare).
# Each scenario is a set of overrides of the task file (qproll.task.overrides: dotted key paths, [i] list
# indices, [*] every element), applied before the task is validated. Every run is simulated with the sensor
# noise on (seeded by plant.seed).
# The nominal motion is ±0.35 rad about the support axis over 7 s; in it each j0 joint turns ≈ 0.48 rad per
# radian of object rotation and the contact moves ≈ 0.71 rad over the dome per radian, so ±1.35 rad brings
# j0 to ≈ 0.65 rad (limit 0.7, 0.68 after the position margin) and the contact to ≈ 0.96 rad from the dome
# axis (the controller's cap bound is 1.2 − 0.1 = 1.1 rad).
scenarios:
  - name: nominal
    description: the task as shipped (±0.35 rad, 1.5 N grip, friction 1.0 on plant and 0.8 in the controller)
    overrides: {}

  - name: wide
    description: ±0.9 rad — the contacts roll ≈ 0.64 rad over the domes, j0 ≈ 0.43 rad
    overrides:
      motion.waypoints[1].angle_rad: 0.9
      motion.waypoints[2].angle_rad: -0.9

  - name: edge
    description: ±1.35 rad — contacts near the cap edge (≈ 0.96 of 1.1 rad), j0 within ≈ 0.04 rad of its limit
    overrides:
      motion.waypoints[1].angle_rad: 1.35
      motion.waypoints[2].angle_rad: -1.35

  - name: fast
    description: ±0.35 rad 5× faster (legs of 0.4, 0.8, 0.4 s; peak object rate ≈ 1.6 rad/s)
    overrides:
      motion.waypoints[1].t_s: 0.4
      motion.waypoints[2].t_s: 1.2
      motion.waypoints[3].t_s: 1.6

  - name: slippery
    description: plant friction 0.15 (object and domes; MuJoCo takes the larger) while the controller assumes 0.8
    overrides:
      object.friction: 0.15
      hand.fingers[*].fingertip.friction: 0.15

  - name: light_grip
    description: 0.5 N grip (initial grasp and the controller's target) instead of 1.5 N
    overrides:
      initial_grasp.grip_force_n: 0.5
      controller.normal_force.target_n: 0.5

  - name: hinge_drag
    description: the support's friction 20× (0.01 N·m) and damping 20× (0.01 N·m·s/rad), neither modelled by the controller
    overrides:
      object.environment.friction_loss: 0.01
      object.environment.damping: 0.01

  - name: poor_sensing
    description: vision 15 Hz, 0.1 s late, 3× noise; tactile 30 Hz, 0.03 s late, 3× noise, 5 % dropped frames
    overrides:
      plant.sim.vision.rate_hz: 15.0
      plant.sim.vision.latency_s: 0.1
      plant.sim.vision.rotation_noise_rad: 0.01
      plant.sim.vision.position_noise_m: 0.001
      plant.sim.tactile.rate_hz: 30.0
      plant.sim.tactile.latency_s: 0.03
      plant.sim.tactile.location_noise_rad: 0.03
      plant.sim.tactile.deflection_noise_rad: 0.0006
      plant.sim.tactile.deflection_noise_m: 1.5e-5
      plant.sim.tactile.dropout_probability: 0.05
