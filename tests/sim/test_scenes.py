"""Every shipped model, scene and task loads and steps without MuJoCo warnings; Pinocchio and MuJoCo agree
on anchor poses and spatial Jacobians for every hand."""

from pathlib import Path

import mujoco
import numpy as np
import pinocchio as pin
import pytest

from qproll.control.kinematics import HandKinematics
from qproll.control.plant import Command
from qproll.task.loading import load_task
from sim.build import build_model
from sim.plant import SimPlant

ROOT = Path(__file__).resolve().parents[2]
MODELS = ROOT / "sim" / "models" / "qphand"
HANDS = {"qphand.xml": 3, "qphand4.xml": 4, "qphand_wrist.xml": 3}
SCENES = sorted(MODELS.glob("scene*.xml"))
TASKS = sorted((ROOT / "problems").glob("*.yaml"))


def _warnings(d: mujoco.MjData) -> dict[str, int]:
    return {mujoco.mjtWarning(k).name: w.number for k, w in enumerate(d.warning) if w.number}


def test_every_hand_has_a_scene_and_a_task_uses_each_3_and_4_finger_hand():
    assert {s.name for s in SCENES} == {"scene.xml", "scene_qphand4.xml", "scene_qphand_wrist.xml"}
    used = {load_task(t).model_path().name for t in TASKS}
    assert {"qphand.xml", "qphand4.xml"} <= used


@pytest.mark.parametrize("scene", SCENES, ids=lambda p: p.name)
def test_scene_steps_under_random_controls(scene):
    """A bare hand scene (no actuators in the file) steps 1 s under random joint torques."""
    m = mujoco.MjModel.from_xml_path(str(scene))
    d = mujoco.MjData(m)
    rng = np.random.default_rng(0)
    for k in range(1000):
        if k % 50 == 0:
            d.qfrc_applied[:] = rng.uniform(-0.05, 0.05, m.nv)
        mujoco.mj_step(m, d)
    assert np.all(np.isfinite(d.qpos))
    assert _warnings(d) == {}


@pytest.mark.parametrize("task_file", TASKS, ids=lambda p: p.stem)
def test_task_steps_under_random_joint_targets(task_file):
    """The composed task scene: initial grasp, then 1 s of random joint targets anywhere in the joint
    range (new every 50 ms, with random rates); no MuJoCo warning, finite state."""
    task = load_task(task_file)
    plant = SimPlant(task)
    plant.reset()
    rng = np.random.default_rng(1)
    lo, hi = plant.index.joint_range.T
    for k in range(500):
        if k % 25 == 0:
            q = rng.uniform(lo, hi)
            dq = rng.uniform(-1.0, 1.0, q.size)
        plant.write(Command(t=plant.time, q_des=q, dq_des=dq))
        plant.step(0.002)
    assert np.all(np.isfinite(plant.data.qpos))
    assert plant.warnings() == {}
    plant.read()


def _mujoco_anchor(m, d, body):
    """Pose (4×4) and spatial Jacobian (6×nv, MR order (ω, v), v = ṗ − ω × p) of a body."""
    T = np.eye(4)
    T[:3, :3] = d.xmat[body].reshape(3, 3)
    T[:3, 3] = d.xpos[body]
    jacp, jacr = np.zeros((3, m.nv)), np.zeros((3, m.nv))
    mujoco.mj_jacBody(m, d, jacp, jacr, body)
    return T, np.vstack([jacr, jacp + np.cross(d.xpos[body], jacr.T).T])


@pytest.mark.parametrize("hand", sorted(HANDS), ids=str)
def test_pinocchio_matches_mujoco_on_the_hand_file(hand):
    path = MODELS / hand
    m = mujoco.MjModel.from_xml_path(str(path))
    d = mujoco.MjData(m)
    names = [m.joint(j).name for j in range(m.njnt)]
    anchors = [f"f{i}_anchor" for i in range(HANDS[hand])]
    kin = HandKinematics(path, anchors, joint_names=names)
    assert pin.buildModelFromMJCF(str(path)).nq == m.nq
    rng = np.random.default_rng(2)
    worst_T = worst_J = 0.0
    for _ in range(20):
        q = rng.uniform(m.jnt_range[:, 0], m.jnt_range[:, 1])
        d.qpos[:] = q
        mujoco.mj_kinematics(m, d)
        mujoco.mj_comPos(m, d)
        kin.update(q)
        for i, a in enumerate(anchors):
            T, J = _mujoco_anchor(m, d, mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_BODY, a))
            worst_T = max(worst_T, np.abs(T - kin.T_wa[i]).max())
            worst_J = max(worst_J, np.abs(J[:, m.jnt_dofadr] - kin.jacobian(i)).max())
    assert worst_T < 1e-12 and worst_J < 1e-12, (worst_T, worst_J)


@pytest.mark.parametrize("task_file", TASKS, ids=lambda p: p.stem)
def test_pinocchio_matches_the_composed_task_model(task_file):
    """HandKinematics.from_task (hand file + base pose + T_af0) against the plant's MuJoCo model: anchor
    and rest-frame poses, and anchor Jacobians on the hand joints."""
    task = load_task(task_file)
    m, idx = build_model(task)
    d = mujoco.MjData(m)
    kin = HandKinematics.from_task(task, joint_names=idx.joint_names)
    rng = np.random.default_rng(3)
    worst = 0.0
    for _ in range(10):
        q = rng.uniform(idx.joint_range[:, 0], idx.joint_range[:, 1])
        d.qpos[idx.hand_qpos_adr] = q
        mujoco.mj_kinematics(m, d)
        mujoco.mj_comPos(m, d)
        kin.update(q)
        for i in range(idx.n_fingers):
            T, J = _mujoco_anchor(m, d, idx.anchor_body[i])
            # with zero flexure deflection the tip body sits at the rest frame f0
            T_f0 = np.eye(4)
            T_f0[:3, :3] = d.xmat[idx.tip_body[i]].reshape(3, 3)
            T_f0[:3, 3] = d.xpos[idx.tip_body[i]]
            worst = max(
                worst,
                np.abs(T - kin.T_wa[i]).max(),
                np.abs(T_f0 - kin.T_wf0[i]).max(),
                np.abs(J[:, idx.hand_dof_adr] - kin.jacobian(i)).max(),
            )
    assert worst < 1e-12, worst


@pytest.mark.parametrize(
    ("task_name", "radius_m"),
    [
        ("cylinder_spin", 0.02),
        ("cylinder_spin", 0.04),
        ("free_cylinder_4f", 0.02),
        ("free_cylinder_4f", 0.04),
    ],
)
def test_hands_grasp_objects_of_40_to_80_mm(task_name, radius_m):
    """The 3- and 4-finger hands reach a 40 mm and an 80 mm cylinder: the initial grasp settles with
    every dome touching near its apex at the grip force (±5 %)."""
    task = load_task(ROOT / "problems" / f"{task_name}.yaml")
    task.object.shape.radius_m = radius_m
    plant = SimPlant(task, sensors=False)
    plant.reset()
    tr = plant.truth()
    f_n = -np.einsum("ij,ij->i", tr.F_con_w[:, 3:], tr.contact_normal_w)
    assert tr.in_contact.all()
    assert np.allclose(f_n, task.initial_grasp.grip_force_n, rtol=0.06), f_n
    assert np.all(tr.nu_f[:, 2] > 0.98)  # ν along the dome axis: contact within ~11° of the apex
    assert plant.warnings() == {}


def test_wrist_hand_runs_the_cylinder_task():
    """The 3-finger hand behind the 6-dof wrist, in the cylinder task: the grasp (solved on the finger
    joints, wrist at mid-range) settles at the grip force and rolling targets turn the cylinder."""
    from sim.bench import RollingScript

    task = load_task(ROOT / "problems" / "cylinder_spin.yaml")
    task.hand.model_file = "../sim/models/qphand/qphand_wrist.xml"
    plant = SimPlant(task, sensors=False)
    assert len(plant.joint_names) == 15 and plant.joint_names[0] == "wrist_x"
    plant.reset()
    tr0 = plant.truth()
    f_n = -np.einsum("ij,ij->i", tr0.F_con_w[:, 3:], tr0.contact_normal_w)
    assert np.allclose(f_n, task.initial_grasp.grip_force_n, rtol=0.06), f_n
    script = RollingScript(plant, amplitude_rad=0.2)
    for k in range(250):
        plant.write(Command(t=plant.time, q_des=script(0.002 * k), dq_des=np.zeros(15)))
        plant.step(0.002)
    assert plant.truth().env_q[0] - tr0.env_q[0] > 0.1
    assert plant.warnings() == {}


@pytest.mark.parametrize(
    "shape",
    [
        {"type": "ellipsoid", "semi_axes_m": [0.03, 0.03, 0.04]},
        {"type": "box", "half_sizes_m": [0.03, 0.03, 0.03], "edge_radius_m": 0.008},
    ],
    ids=lambda s: s["type"],
)
def test_other_object_shapes_are_grasped(shape):
    """Ellipsoid and rounded box (three slabs + twelve edge capsules) as free objects in the sphere task:
    every dome touches after settling, and 0.5 s later the object is still held (no MuJoCo warning)."""
    from qproll.task.schema import BoxShape, EllipsoidShape

    task = load_task(ROOT / "problems" / "sphere_reorient.yaml")
    task.object.shape = EllipsoidShape(**shape) if shape["type"] == "ellipsoid" else BoxShape(**shape)
    plant = SimPlant(task, sensors=False)
    plant.reset()
    z0 = plant.truth().T_wo[2, 3]
    plant.step(0.5)
    tr = plant.truth()
    assert tr.in_contact.all()
    assert abs(tr.T_wo[2, 3] - z0) < 1e-3
    assert plant.warnings() == {}


def test_prismatic_support():
    from qproll.task.schema import EnvironmentConfig

    task = load_task(ROOT / "problems" / "cylinder_spin.yaml")
    task.object.environment = EnvironmentConfig(type="prismatic", axis=[0, 0, 1], friction_loss=0.01)
    plant = SimPlant(task, sensors=False)
    plant.reset()
    tr = plant.truth()
    assert tr.in_contact.all() and tr.env_q.shape == (1,)
    assert abs(tr.env_q[0]) < 2e-3  # held by friction against its weight, sagging with the flexures
    assert np.allclose(tr.T_wo[:3, :3], np.eye(3))  # a slide does not rotate
    assert plant.warnings() == {}
