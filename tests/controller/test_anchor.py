"""The desired motion's anchor: the SE(3) mean of the first vision frames, carried back to the start."""

from __future__ import annotations

import math

import numpy as np
import pytest

from qproll.control.anchor import ANCHOR_FRAMES, PoseAnchor
from qproll.control.controller import QPController
from qproll.control.kinematics import HandKinematics
from qproll.mechanics import lie


def test_frames_of_a_moving_object_are_carried_back_to_the_start(rng):
    """Exact frames of an object moving with a constant twist, delayed by a latency, give its start pose;
    a symmetric pair of noisy frames averages out to O(σ²)."""
    T0 = lie.exp_se3(rng.normal(size=6) * 0.3)
    V = np.array([0.1, -0.2, 0.8, 0.01, 0.02, -0.03])  # [rad/s, m/s]
    dt, latency, period = 0.002, 0.03, 1 / 30
    a = PoseAnchor(6)
    t0 = 1.0
    a.reset(T0, t0 - latency, t0)  # the start frame: captured at rest before t0
    t, T_anchor, k = t0, T0, 1
    while a.active:
        t += dt
        a.advance(V, t)
        t_cap = t0 + k * period - latency
        if t_cap + latency <= t:
            T_anchor = a.add(lie.exp_se3(V * max(t_cap - t0, 0.0)) @ T0, t_cap, V)
            k += 1
    np.testing.assert_allclose(T_anchor, T0, atol=1e-12)
    e = np.array([0.0, 0.0, 3e-3, 1e-4, 0.0, 0.0])
    b = PoseAnchor(2)
    b.reset(lie.exp_se3(e) @ T0, 0.0, 0.0)
    T_mean = b.add(lie.exp_se3(-e) @ T0, 0.0, np.zeros(6))
    assert np.linalg.norm(lie.log_se3(T_mean @ lie.inv_pose(T0))) < 1e-5  # O(|e|²) [rad, m]


def _plateau(task, names, seed: int, n_frames: int) -> float:
    """Mean hinge-angle error [rad] over the last 0.3 s of a 0.8 s hold at the start pose."""
    from sim.plant import SimPlant

    plant = SimPlant(task)
    obs = plant.reset(seed=seed)
    q0 = plant.truth().env_q[0]
    c = QPController(task, HandKinematics.from_task(task, joint_names=names))
    c.reference.anchor = PoseAnchor(n_frames)
    c.reset(obs)
    errs = []
    for k in range(400):
        obs = plant.read()
        plant.write(c.step(obs))
        plant.step(c.dt)
        if k >= 250:
            errs.append(plant.truth().env_q[0] - q0)
    plant.close()
    return float(np.mean(errs))


@pytest.mark.slow
def test_averaged_anchor_takes_the_first_frames_noise_out_of_the_plateau(cylinder_start):
    """Holding the start pose with vision noise on (σ per axis): the object settles where the anchor
    says, so the plateau error is the anchor's error, N(0, σ²/N) about the hinge axis with N frames. With
    N = ANCHOR_FRAMES every seed's plateau is within 3σ/√N (+0.5 mrad for the hinge friction and the
    0.3 s mean of the residual noise response), and the seeds' RMS is below the one-frame anchor's (measured
    plateaus, seeds 0–2: one frame −4.8, 6.4, 0.3 mrad; ten frames −0.8, 1.3, 0.6 mrad; bound 3.3 mrad)."""

    task0, names, _ = cylinder_start
    task = task0.model_copy(deep=True)
    task.plant.sim.vision.noise = True
    task.plant.sim.tactile.noise = True
    hold = task.motion.waypoints[0].model_copy(update={"t_s": 1.0})
    task.motion.waypoints = [task.motion.waypoints[0], hold]
    sigma = task.plant.sim.vision.rotation_noise_rad
    bound = 3 * sigma / math.sqrt(ANCHOR_FRAMES) + 5e-4  # [rad]
    one, avg = [], []
    for seed in (0, 1, 2):
        one.append(_plateau(task, names, seed, 1))
        avg.append(_plateau(task, names, seed, ANCHOR_FRAMES))
    assert max(abs(e) for e in avg) < bound, (avg, bound)
    assert np.sqrt(np.mean(np.square(avg))) < np.sqrt(np.mean(np.square(one))), (avg, one)
