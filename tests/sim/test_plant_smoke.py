"""The cylinder task builds, grasps and steps: contacts hold the grip force, sensors deliver frames."""

from pathlib import Path

import numpy as np

from qproll.control.plant import Command, Plant
from qproll.task.loading import load_task
from qproll.task.schema import InitialGraspConfig
from sim.plant import SimPlant

PROBLEMS = Path(__file__).resolve().parents[2] / "problems"


def test_cylinder_grasp_settles_at_the_grip_force():
    task = load_task(PROBLEMS / "cylinder_spin.yaml")
    plant = SimPlant(task)
    assert isinstance(plant, Plant)
    obs = plant.reset()
    tr = plant.truth()
    assert tr.in_contact.all()
    f_n = -np.einsum("ij,ij->i", tr.F_con_w[:, 3:], tr.contact_normal_w)
    # the IK aims at grip_force_n through the flexure + servo compliance; settling leaves it within 5 %
    assert np.allclose(f_n, task.initial_grasp.grip_force_n, rtol=0.05), f_n
    assert all(r.valid and r.in_contact for r in obs.tactile)
    applied = plant.write(Command(t=plant.time, q_des=tr.q, dq_des=np.zeros_like(tr.q)))
    assert applied.interventions == []
    plant.step(0.1)
    assert plant.warnings() == {}


def test_initial_grasp_from_joint_angles_matches_the_contact_targets():
    """``joint_angles_rad`` (here: the angles the contact-target route commands) gives the same settled
    grasp: every dome touches, grip force within 2 % of the contact-target route's."""
    task = load_task(PROBLEMS / "sphere_reorient.yaml")
    a = SimPlant(task, sensors=False)
    a.reset()
    q_cmd = a.data.ctrl[a.index.actuator_id].copy()
    f_a = np.linalg.norm(a.truth().F_con_w[:, 3:], axis=1)
    ig = task.initial_grasp
    task.initial_grasp = InitialGraspConfig(
        joint_angles_rad=q_cmd.tolist(), grip_force_n=ig.grip_force_n, settle_s=ig.settle_s
    )
    b = SimPlant(task, sensors=False)
    b.reset()
    tr = b.truth()
    assert tr.in_contact.all()
    assert np.allclose(np.linalg.norm(tr.F_con_w[:, 3:], axis=1), f_a, rtol=0.02)
    assert b.warnings() == {}


def test_reset_is_repeatable():
    """Two resets of the same plant (same seed) give the same state and the same first observation."""
    plant = SimPlant(load_task(PROBLEMS / "cylinder_spin.yaml"))
    o1 = plant.reset(seed=7)
    q1 = plant.data.qpos.copy()
    plant.step(0.05)
    o2 = plant.reset(seed=7)
    assert np.array_equal(plant.data.qpos, q1)
    assert all(np.array_equal(a.F_con_a, b.F_con_a) for a, b in zip(o1.tactile, o2.tactile, strict=True))
    o3 = plant.reset(seed=8)
    assert not all(np.array_equal(a.F_con_a, b.F_con_a) for a, b in zip(o1.tactile, o3.tactile, strict=True))


def test_joint_readings_own_their_arrays():
    """Each read() gives joint arrays of its own: not MuJoCo's state, not the previous reading's."""
    plant = SimPlant(load_task(PROBLEMS / "cylinder_spin.yaml"))
    a = plant.reset().joints
    plant.step(0.002)
    b = plant.read().joints
    d = plant.data
    for x in (a.q, a.dq, b.q, b.dq):
        assert x.flags.writeable and x.flags.owndata
        assert not (np.shares_memory(x, d.qpos) or np.shares_memory(x, d.qvel))
    assert not np.shares_memory(a.q, b.q) and not np.shares_memory(a.dq, b.dq)
    np.testing.assert_array_equal(b.q, d.qpos[plant.index.hand_qpos_adr])
    np.testing.assert_array_equal(b.dq, d.qvel[plant.index.hand_dof_adr])
