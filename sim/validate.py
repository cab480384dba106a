"""Model check: does the MuJoCo plant move the way the quasistatic rate equations (the paper's Eq. 1) say?

In the settled initial grasp of the task's plant, each *motion* drives the hand joints at a small constant
rate θ̇ (ramped in and out smoothly through the position servos) and records the ground truth at every
physics step of a measurement window in the constant-rate phase. From the recorded poses and wrenches:

.. math::
    \\xi_k = \\log(T(t_k)\\,T(t_m)^{-1})^\\vee \\approx V\\,(t_k - t_m)
        \\quad\\Rightarrow\\quad V = \\text{least-squares slope of } \\xi_k

(exact for a constant spatial twist V) gives the measured object twist V_o and anchor twists V_aᵢ, and the
least-squares slope of the flexure wrenches Fᵢ(t_k) (world, (m, f) about the world origin) gives Ḟᵢ. The
prediction is :func:`qproll.mechanics.rates.forward_rates` at the grasp state of the window's middle sample t_m
(built from the true poses with :func:`qproll.mechanics.grasp.grasp_from_poses`) driven by the measured anchor twists.

Errors are relative, in norms that weigh rotation and translation through the object's characteristic
length L (its radius), with twists taken at the object centre c and wrench moments about c:

.. math::
    e_V = \\frac{\\| (L(ω̂ - ω),\\; \\hat v_c - v_c) \\|}{\\| (Lω, v_c) \\|},\\qquad
    e_{\\dot F} = \\frac{\\| (\\hat{\\dot m}_c - \\dot m_c)/L,\\; \\hat{\\dot f} - \\dot f \\|}
        {\\| (\\dot m_c / L,\\; \\dot f) \\|}\\ \\text{(all fingers stacked)}

with hats on the prediction. docs/model-check.md reports the figures and explains the gaps.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import Any, TypedDict

import mujoco
import numpy as np

from qproll.control.plant import Command
from qproll.mechanics.grasp import EnvironmentJoint, GraspState, grasp_from_poses
from qproll.mechanics.lie import inv_pose, log_se3
from qproll.mechanics.rates import forward_rates
from qproll.mechanics.surfaces import Fingertip
from qproll.task.model import surface_from_task
from qproll.task.schema import TaskConfig
from sim.plant import SimPlant, SimTruth

__all__ = ["AnchorMotion", "ModelCheckReport", "MotionReport", "check_model", "default_motions"]


@dataclass(frozen=True)
class AnchorMotion:
    """A constant hand-joint rate θ̇ [rad/s] (plant joint order) held during a motion, and its name."""

    name: str
    dq_rad_s: np.ndarray


class MotionReport(TypedDict):
    """Figures of one motion (plain floats and lists: JSON-serialisable).

    Attributes:
        object_twist_rel_error: e_V of the module docstring.
        contact_wrench_rate_rel_error: e_Ḟ against the flexure wrenches' rates (the model's F_con).
        finger_wrench_rate_rel_error: e_Ḟ per finger (large where a finger's own rate is small).
        contact_force_rate_rel_error: e_Ḟ against the rates of MuJoCo's contact wrenches (which differ from
            the flexure's by the tip's weight, inertia and flexure damping).
        object_twist_measured, object_twist_predicted: spatial V_o (ω, v) [rad/s, m/s].
        object_speed_measured: ‖ω‖ [rad/s] and the speed of the object centre [m/s].
        anchor_speed_m_s: speed of each rest dome centre p_f0 [m/s].
        sigma_min: σ_min(Ω_f&o) at the window's middle state.
        window_s: first and last sample time of the measurement window [s].
        min_normal_force_n: smallest contact normal force (flexure law) at the window's middle [N].
        slip_m: per finger, the plant's slip measure accumulated over the motion [m].
    """

    name: str
    object_twist_rel_error: float
    contact_wrench_rate_rel_error: float
    finger_wrench_rate_rel_error: list[float]
    contact_force_rate_rel_error: float
    object_twist_measured: list[float]
    object_twist_predicted: list[float]
    object_speed_measured: dict[str, float]
    anchor_speed_m_s: list[float]
    sigma_min: float
    window_s: list[float]
    min_normal_force_n: float
    slip_m: list[float]


class ModelCheckReport(TypedDict):
    """The whole check: the largest errors over the motions and the per-motion figures.

    ``hold_object_twist`` is the object's drift (‖ω‖ [rad/s], centre speed [m/s]) over the same timeline
    with the anchors held still, for which Eq. 1 predicts zero: the floor below which a motion's twist
    comparison means nothing.
    """

    task: str
    object_twist_rel_error: float
    contact_wrench_rate_rel_error: float
    motions: list[MotionReport]
    hold_object_twist: dict[str, float]
    settings: dict[str, Any]


def _characteristic_length(task: TaskConfig) -> float:
    shape = task.object.shape
    if shape.type == "ellipsoid":
        return float(max(shape.semi_axes_m))
    if shape.type == "box":
        return float(max(shape.half_sizes_m))
    return float(shape.radius_m)


def _environment(task: TaskConfig) -> EnvironmentJoint:
    env = task.object.environment
    return EnvironmentJoint(
        kind=env.type,
        axis_w=np.array(env.axis),
        point_w=np.array(env.point_m),
        pitch_m_per_rad=env.pitch_m_per_rad,
    )


def _fingertips(task: TaskConfig) -> list[Fingertip]:
    return [
        Fingertip(f.fingertip.radius_m, tuple(f.fingertip.dome_axis), f.fingertip.cap_half_angle_rad)
        for f in task.hand.fingers
    ]


# --------------------------------------------------------------------------------------------------
# Motions


def _f0_point_jacobians(plant: SimPlant) -> tuple[np.ndarray, np.ndarray]:
    """Rest dome centres p_f0,i (n×3) [m] and their velocity Jacobians w.r.t. the hand joints (3n×n_h)."""
    m, idx = plant.model, plant.index
    d = mujoco.MjData(m)
    mujoco.mj_copyData(d, m, plant.data)
    mujoco.mj_kinematics(m, d)
    mujoco.mj_comPos(m, d)
    n, nh = idx.n_fingers, len(idx.joint_names)
    points = np.zeros((n, 3))
    J = np.zeros((3 * n, nh))
    jacp = np.zeros((3, m.nv))
    for i, b in enumerate(idx.anchor_body):
        R, p = d.xmat[b].reshape(3, 3), d.xpos[b]
        points[i] = p + R @ idx.T_af0[i][:3, 3]
        mujoco.mj_jac(m, d, jacp, None, points[i], int(b))
        J[3 * i : 3 * i + 3] = jacp[:, idx.hand_dof_adr]
    return points, J


def default_motions(plant: SimPlant, speed_m_s: float = 0.005) -> list[AnchorMotion]:
    """The check's standard motions at the plant's current (settled) state.

    Each is the least-squares joint rate that moves the rest dome centres p_f0,i at the given velocities:

    * ``roll_<finger>``: that finger's p_f0 moves at ``speed_m_s`` along t = â × nᵢ (tangential about the
      environment axis â, nᵢ the object normal at its contact), the other fingers' stay still;
    * ``rotate_all``: every p_f0 moves as if rigidly attached to the object turning about the environment
      axis (through its point), plus the screw's axial feed h·ω for a screw, the fastest at ``speed_m_s``;
    * for a free object, ``translate_all``: every p_f0 moves at ``speed_m_s`` along â.
    """
    task = plant.task
    env = task.object.environment
    axis, point = np.array(env.axis), np.array(env.point_m)
    truth = plant.truth()
    points, J = _f0_point_jacobians(plant)
    n = plant.index.n_fingers
    names = plant.index.finger_names
    J_pinv = np.linalg.pinv(J, rcond=1e-6)
    motions = []
    for i in range(n):
        nrm = truth.contact_normal_w[i]
        if not np.all(np.isfinite(nrm)):
            raise RuntimeError(f"finger {names[i]} is not in contact in the settled grasp")
        t = np.cross(axis, nrm)
        v = np.zeros((n, 3))
        v[i] = speed_m_s * t / np.linalg.norm(t)
        motions.append(AnchorMotion(f"roll_{names[i]}", J_pinv @ v.ravel()))
    centre = point if env.type != "free" else truth.T_wo[:3, 3]
    lever = np.cross(axis, points - centre)
    omega = speed_m_s / max(float(np.linalg.norm(lever, axis=1).max()), 1e-9)
    v = omega * lever + (omega * env.pitch_m_per_rad * axis if env.type == "screw" else 0.0)
    motions.append(AnchorMotion("rotate_all", J_pinv @ v.ravel()))
    if env.type == "free":
        v = np.tile(speed_m_s * axis, (n, 1))
        motions.append(AnchorMotion("translate_all", J_pinv @ v.ravel()))
    return motions


# --------------------------------------------------------------------------------------------------
# Measurement


def _rate_profile(t: float, ramp_s: float) -> tuple[float, float]:
    """(s, ṡ) of the joint-rate scale: ṡ rises from 0 to 1 over ``ramp_s`` as (1 − cos)/2, then holds."""
    if t >= ramp_s:
        return t - 0.5 * ramp_s, 1.0
    a = math.pi * t / ramp_s
    return 0.5 * (t - ramp_s * math.sin(a) / math.pi), 0.5 * (1.0 - math.cos(a))


def _slope(t: np.ndarray, y: np.ndarray) -> np.ndarray:
    """Least-squares slope dy/dt of samples y (k×…) at times t (k)."""
    tc = t - t.mean()
    return np.tensordot(tc, y - y.mean(axis=0), axes=(0, 0)) / float(tc @ tc)


def _twist_slope(t: np.ndarray, T: np.ndarray, T_mid: np.ndarray) -> np.ndarray:
    """Spatial twist (ω, v) fitted to poses T_k: slope of log(T_k T_mid⁻¹)^∨ [rad/s, m/s]."""
    Ti = inv_pose(T_mid)
    return _slope(t, np.array([log_se3(Tk @ Ti) for Tk in T]))


def _twist_at(V: np.ndarray, c: np.ndarray, L: float) -> np.ndarray:
    """(Lω, v + ω × c): the twist as the velocity of point c, rotation weighted by length L."""
    return np.concatenate([L * V[:3], V[3:] + np.cross(V[:3], c)])


def _wrench_at(F: np.ndarray, c: np.ndarray, L: float) -> np.ndarray:
    """((m − c × f)/L, f): the wrench with moments about c, weighted by 1/L (n×6 → n×6)."""
    F = np.atleast_2d(F)
    return np.concatenate([(F[:, :3] - np.cross(c, F[:, 3:])) / L, F[:, 3:]], axis=1)


def _rel(err: np.ndarray, ref: np.ndarray) -> float:
    d = float(np.linalg.norm(ref))
    return float(np.linalg.norm(err)) / d if d > 0.0 else math.inf


@dataclass
class _Record:
    t: np.ndarray
    T_wo: np.ndarray
    T_wa: np.ndarray  # k×n×4×4
    F_flex: np.ndarray  # k×n×6
    F_con: np.ndarray  # k×n×6
    mid: SimTruth
    slip_m: np.ndarray  # per finger, accumulated over the motion [m]


def _run(plant: SimPlant, dq: np.ndarray, ramp_s: float, hold_s: float, window_s: float) -> _Record:
    """Reset to the settled grasp, drive θ̇ = dq·ṡ(t) and record the truth over the last ``window_s``."""
    plant.reset()
    slip0 = plant.truth().slip_m
    idx = plant.index
    # After reset the servo targets are the held grasp angles: ctrl = q_des + (kd/kp)·0.
    q0 = plant.data.ctrl[idx.actuator_id].copy()
    dt = float(plant.model.opt.timestep)
    n_steps = round((ramp_s + hold_s) / dt)
    n_window = round(window_s / dt)
    t0 = plant.time
    rec_t, rec_T_wo, rec_T_wa, rec_F, rec_C, truths = [], [], [], [], [], []
    for k in range(n_steps):
        s, sd = _rate_profile(plant.time - t0, ramp_s)
        plant.write(Command(t=plant.time, q_des=q0 + s * dq, dq_des=sd * dq))
        plant.step(dt)
        if k >= n_steps - n_window:
            tr = plant.truth()
            truths.append(tr)
            rec_t.append(tr.t)
            rec_T_wo.append(tr.T_wo)
            rec_T_wa.append(tr.T_wa)
            rec_F.append(tr.F_flex_w)
            rec_C.append(tr.F_con_w)
    return _Record(
        np.array(rec_t),
        np.array(rec_T_wo),
        np.array(rec_T_wa),
        np.array(rec_F),
        np.array(rec_C),
        truths[len(truths) // 2],
        truths[-1].slip_m - slip0,
    )


def _grasp_state(task: TaskConfig, plant: SimPlant, tr: SimTruth) -> GraspState:
    """The model's grasp state: measured poses, the task's parameters (what the controller knows)."""
    obj = task.object
    return grasp_from_poses(
        tr.T_wo,
        surface_from_task(task),
        list(tr.T_wa),
        [f.T_af0.matrix() for f in task.hand.fingers],
        list(tr.T_wf),
        [f.flexure.stiffness.K() for f in task.hand.fingers],
        _fingertips(task),
        mass_kg=obj.mass_kg,
        com_o=np.array(obj.com_m),
        gravity_w=np.array(plant.model.opt.gravity),
        env=_environment(task),
    )


def _evaluate(task: TaskConfig, plant: SimPlant, name: str, rec: _Record, L: float) -> MotionReport:
    k_mid = len(rec.t) // 2
    V_o = _twist_slope(rec.t, rec.T_wo, rec.T_wo[k_mid])
    n = rec.T_wa.shape[1]
    V_a = np.array([_twist_slope(rec.t, rec.T_wa[:, i], rec.T_wa[k_mid, i]) for i in range(n)])
    Fdot = _slope(rec.t, rec.F_flex)  # n×6
    Cdot = _slope(rec.t, rec.F_con)
    state = _grasp_state(task, plant, rec.mid)
    rates = forward_rates(state, V_a)
    c = rec.mid.T_wo[:3, 3]
    meas, pred = _twist_at(V_o, c, L), _twist_at(rates.V_o, c, L)
    Fm, Fp, Cm = _wrench_at(Fdot, c, L), _wrench_at(rates.Fdot, c, L), _wrench_at(Cdot, c, L)
    f_n = [-float(np.dot(f.F_con[3:], f.n_w)) for f in state.fingers]
    return MotionReport(
        name=name,
        object_twist_rel_error=_rel(pred - meas, meas),
        contact_wrench_rate_rel_error=_rel(Fp - Fm, Fm),
        finger_wrench_rate_rel_error=[_rel(Fp[i] - Fm[i], Fm[i]) for i in range(n)],
        contact_force_rate_rel_error=_rel(Fp - Cm, Cm),
        object_twist_measured=V_o.tolist(),
        object_twist_predicted=rates.V_o.tolist(),
        object_speed_measured={
            "omega_rad_s": float(np.linalg.norm(V_o[:3])),
            "v_centre_m_s": float(np.linalg.norm(meas[3:])),
        },
        anchor_speed_m_s=[
            float(np.linalg.norm(V_a[i, 3:] + np.cross(V_a[i, :3], state.fingers[i].T_wf0[:3, 3])))
            for i in range(n)
        ],
        sigma_min=float(rates.sigma_min),
        window_s=[float(rec.t[0]), float(rec.t[-1])],
        min_normal_force_n=min(f_n),
        slip_m=rec.slip_m.tolist(),
    )


def check_model(
    task: TaskConfig,
    motions: Sequence[AnchorMotion] | None = None,
    *,
    speed_m_s: float = 0.005,
    ramp_s: float = 0.05,
    hold_s: float = 0.2,
    window_s: float = 0.1,
    plant_factory: Callable[[TaskConfig], SimPlant] | None = None,
) -> ModelCheckReport:
    """Compare the plant's object twists and flexure-wrench rates with Eq. 1 over slow anchor motions.

    Args:
        task: the task whose plant (``sim.plant.SimPlant``) is checked; its object must be smooth.
        motions: joint-rate directions to apply; default :func:`default_motions` at ``speed_m_s`` [m/s].
        ramp_s: smooth ramp of the joint rate from 0 to θ̇ [s].
        hold_s: time at constant rate after the ramp [s]; the last ``window_s`` of it is measured.
        plant_factory: builds the plant from the task (default ``SimPlant(task, sensors=False)``).

    Returns:
        A JSON-serialisable report: ``object_twist_rel_error`` and ``contact_wrench_rate_rel_error`` (the
        largest over the motions), per-motion figures in ``motions``, and ``hold_object_twist``, the object
        drift with the anchors held still (for which Eq. 1 predicts zero).
    """
    if not 0.0 < window_s <= hold_s:
        raise ValueError(f"need 0 < window_s ≤ hold_s, got {window_s}, {hold_s}")
    make = plant_factory or (lambda t: SimPlant(t, sensors=False))
    plant = make(task)
    plant.reset()
    if motions is None:
        motions = default_motions(plant, speed_m_s)
    L = _characteristic_length(task)
    reports = []
    for mo in motions:
        rec = _run(plant, np.asarray(mo.dq_rad_s, dtype=float), ramp_s, hold_s, window_s)
        reports.append(_evaluate(task, plant, mo.name, rec, L))
    hold = _run(plant, np.zeros(len(plant.index.joint_names)), ramp_s, hold_s, window_s)
    V_hold = _twist_slope(hold.t, hold.T_wo, hold.T_wo[len(hold.t) // 2])
    c = hold.mid.T_wo[:3, 3]
    return ModelCheckReport(
        task=task.name,
        object_twist_rel_error=max(r["object_twist_rel_error"] for r in reports),
        contact_wrench_rate_rel_error=max(r["contact_wrench_rate_rel_error"] for r in reports),
        motions=reports,
        hold_object_twist={
            "omega_rad_s": float(np.linalg.norm(V_hold[:3])),
            "v_centre_m_s": float(np.linalg.norm(V_hold[3:] + np.cross(V_hold[:3], c))),
        },
        settings={
            "speed_m_s": speed_m_s,
            "ramp_s": ramp_s,
            "hold_s": hold_s,
            "window_s": window_s,
            "characteristic_length_m": L,
            "timestep_s": float(plant.model.opt.timestep),
        },
    )
