"""The one initial-grasp IK (on the hand kinematics): it reaches its commanded dome centres, its servo
yield matches finite differences, the joint order is the caller's, and the plant places exactly its
angles, which put the MuJoCo model's rest frames on the same centres."""

from __future__ import annotations

from pathlib import Path

import mujoco
import numpy as np
import pytest

from qproll.control.kinematics import HandKinematics
from qproll.task.feasibility import check_initial_grasp
from qproll.task.initial_grasp import finger_joints, grasp_from_contacts
from qproll.task.loading import load_task
from sim.grasp_init import place_grasp
from sim.plant import SimPlant

PROBLEMS = Path(__file__).parents[2] / "problems"
SHIPPED = ["cylinder_spin", "screw", "sphere_reorient", "free_cylinder_4f"]


def _centres(kin: HandKinematics, q: np.ndarray) -> np.ndarray:
    kin.update(q)
    return kin.T_wf0[:, :3, 3].copy()


@pytest.mark.parametrize("name", SHIPPED)
def test_grasp_reaches_its_centres_and_yields_like_finite_differences(name):
    """The IK puts every rest dome centre on its commanded position (1e-12 m); the commanded centre is
    p + r n − (C_flex + C_servo) f n, pressing into the object by more than the flexure's share f/k; the
    start angles are q_cmd + kp⁻¹ Jᵀ f n with J the centre's Jacobian by central differences, on each
    finger's own joints only."""
    task = load_task(PROBLEMS / f"{name}.yaml")
    kin = HandKinematics.from_task(task)
    g = grasp_from_contacts(task, kin)
    np.testing.assert_allclose(_centres(kin, g.q_cmd), g.centres, rtol=0, atol=1e-12)
    f = task.initial_grasp.grip_force_n
    kp = task.hand.servo.kp_nm_per_rad
    cols = finger_joints(kin)
    expected = g.q_cmd.copy()
    for i, fc in enumerate(task.hand.fingers):
        r = fc.fingertip.radius_m
        k = fc.flexure.stiffness.translational_n_per_m[0]
        depth = (g.contacts[i] + r * g.normals[i] - g.centres[i]) @ g.normals[i]
        assert f / k < depth < 1.5 * f / k  # the servos add a little to the flexure's compliance
        J = np.zeros((3, kin.nq))
        for j in cols[i]:
            dq = np.zeros(kin.nq)
            dq[j] = 1e-6
            J[:, j] = (_centres(kin, g.q_cmd + dq)[i] - _centres(kin, g.q_cmd - dq)[i]) / 2e-6
        expected += J.T @ (f * g.normals[i]) / kp
    np.testing.assert_allclose(g.q_start, expected, rtol=0, atol=1e-9)


def test_shared_joints_stay_mid_range_and_belong_to_no_finger():
    """Behind a wrist, the wrist joints move every finger: no finger owns them and the grasp leaves them
    at the middle of their range."""
    task = load_task(PROBLEMS / "cylinder_spin.yaml")
    task.hand.model_file = "../sim/models/qphand/qphand_wrist.xml"
    kin = HandKinematics.from_task(task)
    cols = finger_joints(kin)
    wrist = [j for j, n in enumerate(kin.joint_names) if n.startswith("wrist")]
    assert len(wrist) == 6 and not set(wrist) & set(np.concatenate(cols).tolist())
    assert all(len(c) == 3 for c in cols)
    g = grasp_from_contacts(task, kin)
    np.testing.assert_array_equal(g.q_cmd[wrist], 0.5 * (kin.q_min + kin.q_max)[wrist])
    np.testing.assert_allclose(_centres(kin, g.q_cmd), g.centres, rtol=0, atol=1e-12)


def test_joint_order_is_the_callers():
    """In a permuted joint order (as a plant may list its joints) the solution is the same, permuted."""
    task = load_task(PROBLEMS / "free_cylinder_4f.yaml")
    model = HandKinematics.from_task(task)
    order = np.random.default_rng(3).permutation(model.nq)
    permuted = HandKinematics.from_task(task, joint_names=[model.joint_names[k] for k in order])
    a, b = grasp_from_contacts(task, model), grasp_from_contacts(task, permuted)
    np.testing.assert_allclose(b.q_cmd, a.q_cmd[order], rtol=0, atol=1e-12)
    np.testing.assert_allclose(b.q_start, a.q_start[order], rtol=0, atol=1e-12)


def test_four_joint_fingers_face_the_object():
    """Fingers with four joints also turn the dome axis along −n: the contact is at the apex."""
    task = load_task(PROBLEMS / "free_cylinder_4f.yaml")
    kin = HandKinematics.from_task(task)
    g = grasp_from_contacts(task, kin)
    kin.update(g.q_cmd)
    axes = kin.T_wf0[:, :3, 2]  # the dome axis, +z of {f0}
    assert np.all(np.einsum("ij,ij->i", axes, -g.normals) > np.cos(1e-3))


@pytest.mark.parametrize("name", SHIPPED)
def test_the_plant_places_the_angles_validate_checks(name):
    """The sim plant holds the angles ``qproll validate`` checked, starts from the yielded angles, and at
    the commanded angles MuJoCo's own rest frames sit on the commanded dome centres (1e-9 m)."""
    task = load_task(PROBLEMS / f"{name}.yaml")
    q_checked = check_initial_grasp(task)
    plant = SimPlant(task, sensors=False)
    m, d, idx = plant.model, plant.data, plant.index
    kin = HandKinematics.from_task(task, joint_names=idx.joint_names)
    g = grasp_from_contacts(task, kin)
    model_order = [HandKinematics.from_task(task).joint_names.index(n) for n in idx.joint_names]
    np.testing.assert_allclose(q_checked[model_order], g.q_cmd, rtol=0, atol=1e-12)
    q_servo = place_grasp(m, d, idx, task)
    np.testing.assert_array_equal(q_servo, g.q_cmd)
    np.testing.assert_array_equal(d.qpos[idx.hand_qpos_adr], g.q_start)
    np.testing.assert_allclose(kin.q_min, idx.joint_range[:, 0])
    np.testing.assert_allclose(kin.q_max, idx.joint_range[:, 1])
    scratch = mujoco.MjData(m)
    scratch.qpos[idx.hand_qpos_adr] = g.q_cmd
    mujoco.mj_kinematics(m, scratch)
    np.testing.assert_allclose(scratch.xpos[idx.tip_body], g.centres, rtol=0, atol=1e-9)
