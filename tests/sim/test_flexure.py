"""The plant's flexures realise F = −K log(T_f0f) exactly: backends, static stiffness, finite deflection."""

from pathlib import Path

import mujoco
import numpy as np
import pytest

from qproll.mechanics.flexure import spring_wrench
from qproll.mechanics.lie import Ad, exp_se3, inv_pose, log_se3
from qproll.task.loading import load_task
from qproll.task.schema import StiffnessConfig
from sim.build import build_model, build_spec
from sim.flexure import (
    CompiledFlexure,
    NumpyFlexure,
    flexure_coordinates,
    flexure_pose,
    flexure_terms,
)

from ..optional import needs_compiler

PROBLEMS = Path(__file__).resolve().parents[2] / "problems"

# A full SPD stiffness with rotation–translation coupling [N·m/rad, N/rad; N/rad, N/m].
K_FULL = np.array(
    [
        [0.6, 0.05, 0.0, 0.0, 2.0, 0.5],
        [0.05, 0.5, 0.02, -2.0, 0.0, 0.0],
        [0.0, 0.02, 0.4, 0.3, 0.0, 0.0],
        [0.0, -2.0, 0.3, 650.0, 20.0, 0.0],
        [2.0, 0.0, 0.0, 20.0, 600.0, -10.0],
        [0.5, 0.0, 0.0, 0.0, -10.0, 500.0],
    ]
)


def _task_with_full_K():
    task = load_task(PROBLEMS / "cylinder_spin.yaml")
    for f in task.hand.fingers:
        f.flexure.stiffness = StiffnessConfig(matrix=K_FULL.tolist())
    return task


def _pose(d, b):
    T = np.eye(4)
    T[:3, :3] = d.xmat[b].reshape(3, 3)
    T[:3, 3] = d.xpos[b]
    return T


def test_full_K_is_positive_definite():
    assert np.linalg.eigvalsh(K_FULL).min() > 0.0


@needs_compiler
@pytest.mark.parametrize("scale", [1e-9, 0.05, 0.5, 1.2])
def test_backends_match_the_reference(scale):
    rng = np.random.default_rng(3)
    K = np.array([K_FULL, 2.0 * K_FULL, K_FULL + np.eye(6)])
    qadr = np.array([1, 9, 17])
    qpos = np.zeros(25)
    qpos[1:] = scale * rng.uniform(-1.0, 1.0, 24) * np.tile([0.01, 0.01, 0.01, 1.0, 1.0, 1.0, 0, 0], 3)
    out_c, out_n = np.zeros(25), np.zeros(25)
    comp, nump = CompiledFlexure(K, qadr, qadr), NumpyFlexure(K, qadr, qadr)
    comp.bind(qpos, out_c)
    nump.bind(qpos, out_n)
    comp()
    nump()
    for i, a in enumerate(qadr):
        tau, F = flexure_terms(qpos[a : a + 6], K[i])
        tol = 1e-12 * max(1.0, np.abs(tau).max())
        assert np.abs(out_c[a : a + 6] - tau).max() <= tol
        assert np.abs(out_n[a : a + 6] - tau).max() <= tol
        assert np.allclose(comp.F_f0[i], F, rtol=0, atol=tol)
        T = flexure_pose(qpos[a : a + 6])
        X = log_se3(T)
        for b in (comp, nump):  # the readings: pose and deflection X = log(T_f0f)^∨
            assert np.allclose(b.T_f0f[i], T, rtol=0, atol=1e-15)
            assert np.allclose(b.R_f0f[i], T[:3, :3], rtol=0, atol=1e-15)
            assert np.allclose(b.s_f0f[i], T[:3, 3], rtol=0, atol=1e-15)
            assert np.allclose(b.X_f0f[i], X, rtol=0, atol=1e-15 * max(1.0, np.abs(X).max()))
    # entries that are not flexure coordinates are never written
    mask = np.ones(25, dtype=bool)
    for a in qadr:
        mask[a : a + 6] = False
    assert not out_c[mask].any() and not out_n[mask].any()


def test_chart_round_trip():
    q = np.array([0.002, -0.001, 0.003, 0.3, -0.2, 0.5])
    assert np.allclose(flexure_coordinates(flexure_pose(q)), q, atol=1e-15)


@needs_compiler
def test_finite_deflection_wrench_equals_the_controller_law():
    """At 0.1 rad and 2 mm of deflection, the generalised force the plant applies is J_qᵀ of exactly
    qproll.mechanics.flexure.spring_wrench: mapped back through MuJoCo's own tip Jacobian, the wrenches agree."""
    task = _task_with_full_K()
    m, idx = build_model(task)
    d = mujoco.MjData(m)
    comp = CompiledFlexure(idx.K, idx.flex_qpos_adr, idx.flex_dof_adr)
    comp.bind(d.qpos, d.qfrc_applied)
    d.qpos[idx.hand_qpos_adr] = [0.1, 0.2, 1.4] * 3
    rng = np.random.default_rng(0)
    worst = 0.0
    for i in range(idx.n_fingers):
        w = rng.normal(size=3)
        v = rng.normal(size=3)
        X = np.concatenate([0.1 * w / np.linalg.norm(w), 0.002 * v / np.linalg.norm(v)])
        a = idx.flex_qpos_adr[i]
        d.qpos[a : a + 6] = flexure_coordinates(exp_se3(X))
    mujoco.mj_forward(m, d)
    comp()
    jacp, jacr = np.zeros((3, m.nv)), np.zeros((3, m.nv))
    for i in range(idx.n_fingers):
        b = idx.tip_body[i]
        T_wf0 = _pose(d, idx.anchor_body[i]) @ idx.T_af0[i]
        T_wf = _pose(d, b)
        F_model = spring_wrench(T_wf0, T_wf, idx.K[i])
        mujoco.mj_jacBody(m, d, jacp, jacr, b)
        dofs = slice(idx.flex_dof_adr[i], idx.flex_dof_adr[i] + 6)
        # spatial twist (ω, v) with v = ṗ − ω × p of the tip from its 6 flexure rates
        J = np.vstack([jacr[:, dofs], jacp[:, dofs] + np.cross(d.xpos[b], jacr[:, dofs].T).T])
        F_plant = np.linalg.solve(J.T, d.qfrc_applied[dofs])
        worst = max(worst, np.abs(F_plant - F_model).max() / np.abs(F_model).max())
        # the deflection really is finite: the first-order (joint-spring) chart would be off by ~‖X‖
        X_joint = d.qpos[idx.flex_qpos_adr[i] : idx.flex_qpos_adr[i] + 6]
        assert np.abs(-idx.K[i] @ X_joint - comp.F_f0[i]).max() > 1e-3 * np.abs(comp.F_f0[i]).max()
    assert worst < 1e-9, worst


def _fixed_anchor_model(task):
    """The task's scene with the hand joints and servos removed: anchors fixed in the world, fingertips
    exactly as built for the plant."""
    spec = build_spec(task)
    hand_joints = [a.target for a in spec.actuators]
    for a in list(spec.actuators):
        spec.delete(a)
    for name in hand_joints:
        spec.delete(spec.joint(name))
    m = spec.compile()
    m.opt.disableflags |= mujoco.mjtDisableBit.mjDSBL_CONTACT | mujoco.mjtDisableBit.mjDSBL_GRAVITY
    return m


@needs_compiler
def test_static_stiffness_matches_K():
    """Apply six known wrenches to a fingertip (anchor fixed, contacts and gravity off), let it settle,
    and invert the compliance: K_measured = F X⁻¹ agrees with the configured full 6×6 K to 1e-6."""
    task = _task_with_full_K()
    _, idx = build_model(task)
    m = _fixed_anchor_model(task)
    d = mujoco.MjData(m)
    tip = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_BODY, "f0_tip")
    anchor = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_BODY, "f0_anchor")
    qadr = [
        m.jnt_qposadr[mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_JOINT, f"{f}_flex_s0")]
        for f in idx.finger_names
    ]
    dadr = [
        m.jnt_dofadr[mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_JOINT, f"{f}_flex_s0")]
        for f in idx.finger_names
    ]
    comp = CompiledFlexure(idx.K, np.array(qadr), np.array(dadr))
    comp.bind(d.qpos, d.qfrc_applied)
    K = idx.K[0]
    # Columns: wrenches in {f0} that deflect ≈ 0.05 rad / 1 mm along each coordinate.
    F_f0 = K @ np.diag([0.05, 0.05, 0.05, 1e-3, 1e-3, 1e-3])
    X = np.zeros((6, 6))
    mujoco.mj_forward(m, d)
    T_wf0 = _pose(d, anchor) @ idx.T_af0[0]
    for k in range(6):
        mujoco.mj_resetData(m, d)
        # the same wrench as a spatial world wrench, applied as (force, torque about the tip's COM)
        F_w = Ad(inv_pose(T_wf0)).T @ F_f0[:, k]
        for _ in range(1500):
            mujoco.mj_kinematics(m, d)
            d.xfrc_applied[tip, :3] = F_w[3:]
            d.xfrc_applied[tip, 3:] = F_w[:3] - np.cross(d.xpos[tip], F_w[3:])
            comp()
            mujoco.mj_step(m, d)
        assert np.abs(d.qvel).max() < 1e-10
        mujoco.mj_kinematics(m, d)
        X[:, k] = log_se3(inv_pose(T_wf0) @ _pose(d, tip))
    K_meas = F_f0 @ np.linalg.inv(X)
    err = np.abs(K_meas - K).max() / np.abs(K).max()
    assert err < 1e-6, err
    # every block, relative to its own scale (the rotational block is 1000× smaller than the translational)
    for rows, cols in [(slice(0, 3), slice(0, 3)), (slice(0, 3), slice(3, 6)), (slice(3, 6), slice(3, 6))]:
        assert np.abs(K_meas[rows, cols] - K[rows, cols]).max() < 1e-6 * np.abs(K[rows, cols]).max()


@pytest.mark.parametrize("coupled", [True, False], ids=["tendons (coupled K)", "joint damping (diagonal K)"])
def test_damping_realises_D(coupled):
    """The damping acting on the flexure joint rates is D = damping_s·K, with a coupled K (fixed tendons)
    and a diagonal one (joint damping)."""
    task = _task_with_full_K() if coupled else load_task(PROBLEMS / "cylinder_spin.yaml")
    m, idx = build_model(task)
    assert m.ntendon == (6 * idx.n_fingers if coupled else 0)
    d = mujoco.MjData(m)
    rng = np.random.default_rng(1)
    d.qvel[:] = rng.normal(size=m.nv)
    mujoco.mj_forward(m, d)
    for i in range(idx.n_fingers):
        # joint order (ṡ, θ̇) → MR order (ω, v), which is V^f0 of the tip at zero deflection
        s = np.r_[3:6, 0:3] + idx.flex_dof_adr[i]
        assert np.allclose(d.qfrc_damper[s], -idx.D[i] @ d.qvel[s], rtol=1e-12, atol=1e-12)
        assert np.abs(d.qfrc_damper[s]).max() > 1e-3


@needs_compiler
def test_plant_runs_the_same_with_either_backend():
    """The numpy fallback inside the plant: 0.2 s of the settled cylinder grasp ends in the same state as
    with the compiled law (1e-9 m or rad; the two differ by rounding only)."""
    from sim.plant import SimPlant

    task = load_task(PROBLEMS / "cylinder_spin.yaml")
    a = SimPlant(task, flexure_backend="compiled", sensors=False)
    b = SimPlant(task, flexure_backend="numpy", sensors=False)
    assert (a.flexure.name, b.flexure.name) == ("compiled", "numpy")
    a.reset()
    b.reset()
    a.step(0.2)
    b.step(0.2)
    assert np.abs(a.data.qpos - b.data.qpos).max() < 1e-9
