# Stress scenarios of problems/screw.yaml for `qproll compare` (qproll.apps.compare); see cylinder_spin.yaml
# for the override syntax. The nominal motion turns the knob −0.4 rad in 4 s (5 mm lead,
# 0.32 mm of travel) with a wrench goal of −1 N along the axis (+z): the object presses into the thread.
scenarios:
  - name: nominal
    description: the task as shipped (−0.4 rad in 4 s, thread friction 0.002 N·m, 1 N preload, wrench goal −1 N, pressing in)
    overrides: {}

  - name: long_turn
    description: −1.2 rad in 6 s — contacts ≈ 0.85 rad over the domes, j0 ≈ 0.57 rad (limit 0.68)
    overrides:
      motion.waypoints[1].t_s: 6.0
      motion.waypoints[1].angle_rad: -1.2

  - name: fast
    description: −0.4 rad in 1.2 s (peak ≈ 0.63 rad/s)
    overrides:
      motion.waypoints[1].t_s: 1.2

  - name: tight_thread
    description: thread friction 4× (0.008 N·m) and 3 N preload, the wrench goal as shipped
    overrides:
      object.environment.friction_loss: 0.008
      object.environment.preload_n: 3.0

  - name: strong_push
    description: wrench goal −2 N (press in twice as hard; gravity gives −0.785 N, the fingers carry the rest through friction)
    overrides:
      motion.wrench.target_n: -2.0

  - name: slippery
    description: plant friction 0.3 (object and domes) while the controller assumes 0.8
    overrides:
      object.friction: 0.3
      hand.fingers[*].fingertip.friction: 0.3

  - name: slippery_known
    description: plant friction 0.3 and the controller told so (controller.friction.mu 0.3)
    overrides:
      object.friction: 0.3
      hand.fingers[*].fingertip.friction: 0.3
      controller.friction.mu: 0.3

  - name: light_grip
    description: 0.5 N grip (initial grasp and the controller's target) instead of 1.5 N
    overrides:
      initial_grasp.grip_force_n: 0.5
      controller.normal_force.target_n: 0.5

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

  # A wrench goal of +1 N along +z: the object pushing its environment outward, the fingers lifting the
  # knob against the thread (≈ 1.8 N through friction, gravity included). Where friction cannot give
  # the goal, the goal must yield and the grasp be kept.
  - name: pull_out
    description: wrench goal +1 N (lifts the knob out of the thread)
    overrides:
      motion.wrench.target_n: 1.0

  - name: pull_out_slippery_known
    description: wrench goal +1 N; plant friction 0.3 and the controller told so
    overrides:
      motion.wrench.target_n: 1.0
      object.friction: 0.3
      hand.fingers[*].fingertip.friction: 0.3
      controller.friction.mu: 0.3

  - name: pull_out_light_grip
    description: wrench goal +1 N; 0.5 N grip
    overrides:
      motion.wrench.target_n: 1.0
      initial_grasp.grip_force_n: 0.5
      controller.normal_force.target_n: 0.5

  - name: pull_out_poor_sensing
    description: wrench goal +1 N; sensing as in poor_sensing
    overrides:
      motion.wrench.target_n: 1.0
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
