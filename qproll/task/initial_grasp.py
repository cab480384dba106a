"""The initial grasp from contact targets: the joint angles the servos hold and the angles the hand starts
from, by inverse kinematics on the hand model (docs/sim.md §Initial grasp). The plant places its grasp
with these angles and ``qproll validate`` checks the same angles.

Each rest dome centre is commanded to

.. math::  c = p + r n − (C_{flex} + C_{servo}) f n,

with p, n the contact target and the object's outward normal there, r the dome radius, f =
``grip_force_n``, C_flex = R (K⁻¹)_tt Rᵀ the flexure's and C_servo = J kp⁻¹ Jᵀ the servos' compliance at the
dome centre (J its positional Jacobian over the finger's own joints): after both yield to the grip force,
the dome touches p. The hand starts from the yielded angles q + kp⁻¹ Jᵀ f n, so that only the flexure is
left to compress.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from qproll.control.kinematics import HandKinematics
from qproll.task.model import initial_contacts
from qproll.task.schema import TaskConfig

__all__ = ["InitialGrasp", "finger_joints", "grasp_from_contacts", "solve_grasp_ik"]

# Passes of the compliance correction: the compliances depend on the solved angles (two passes leave the
# commanded dome centres within 0.3 µm of their fixed point on the shipped tasks).
_COMPLIANCE_PASSES = 2


@dataclass(frozen=True)
class InitialGrasp:
    """The solved initial grasp, joint vectors in the kinematics' joint order.

    Attributes:
        q_cmd: joint angles the servos hold [rad].
        q_start: joint angles the hand starts from: q_cmd yielded by the servos under the grip [rad].
        centres: commanded rest dome centres c (n×3, {w}) [m].
        contacts: contact targets p (n×3, {w}) [m].
        normals: the object's outward unit normals n there (n×3, {w}).
    """

    q_cmd: np.ndarray
    q_start: np.ndarray
    centres: np.ndarray
    contacts: np.ndarray
    normals: np.ndarray


def finger_joints(kin: HandKinematics) -> list[np.ndarray]:
    """Per finger, the joints (indices into q) that move its anchor and no other finger's. A wrist or an
    arm in front of the palm is shared and belongs to none. A 1-dof joint moves an anchor exactly when
    its Jacobian column is non-zero (a hinge's ω, a slide's v is its unit axis)."""
    q = np.clip(np.zeros(kin.nq), kin.q_min, kin.q_max)
    kin.update(q)
    moves = np.any(kin.J.reshape(kin.n_fingers, 6, kin.nq) != 0.0, axis=1)
    return [np.flatnonzero(moves[i] & ~np.delete(moves, i, axis=0).any(axis=0)) for i in range(kin.n_fingers)]


def _centre_jacobian(kin: HandKinematics, i: int, cols: np.ndarray) -> np.ndarray:
    """Positional Jacobian (3×len(cols)) of finger i's rest dome centre c at the current angles: c moves
    at v + ω × c for the anchor's spatial twist (ω, v)."""
    c = kin.T_wf0[i, :3, 3]
    J = kin.jacobian(i)[:, cols]
    return J[3:] - np.cross(c[:, None], J[:3], axis=0)


def solve_grasp_ik(
    kin: HandKinematics,
    centres: np.ndarray,
    normals: np.ndarray,
    q0: np.ndarray,
    dome_axes: np.ndarray | None = None,
    iterations: int = 200,
    axis_weight: float = 0.02,
) -> np.ndarray:
    """Joint angles inside the joint limits that put each rest dome centre ({f0} origin) at ``centres``
    (n×3, {w}) [m], each finger on its own joints (:func:`finger_joints`; shared joints keep their value
    from ``q0``) by damped least squares. Fingers with more than three own joints also turn their dome
    axis (``dome_axes`` in {f0}, default +z) along −``normals``, the error weighted by ``axis_weight``
    [m/rad]. Stops when no joint moves by more than 1e-11 rad in an iteration; returns the angles found
    (the caller checks the residual)."""
    axes = np.tile([0.0, 0.0, 1.0], (kin.n_fingers, 1)) if dome_axes is None else np.asarray(dome_axes)
    lo, hi = kin.position_limits()
    cols = finger_joints(kin)
    q = np.clip(np.asarray(q0, dtype=float).copy(), lo, hi)
    for _ in range(iterations):
        kin.update(q)
        worst = 0.0
        for i, own in enumerate(cols):
            if own.size == 0:
                continue
            e = centres[i] - kin.T_wf0[i, :3, 3]
            J = _centre_jacobian(kin, i, own)
            if own.size > 3:
                a = kin.T_wf0[i, :3, :3] @ axes[i]
                e = np.concatenate([e, axis_weight * np.cross(a, -normals[i])])
                J = np.vstack([J, axis_weight * kin.jacobian(i)[:3, own]])
            dq = J.T @ np.linalg.solve(J @ J.T + 1e-8 * np.eye(J.shape[0]), e)
            # Steps are capped: far from the target the linearisation is poor and a full step overshoots.
            q[own] += np.clip(dq, -0.2, 0.2)
            worst = max(worst, float(np.abs(dq).max()))
        q = np.clip(q, lo, hi)
        if worst < 1e-11:
            break
    kin.update(q)
    return q


def grasp_from_contacts(task: TaskConfig, kin: HandKinematics) -> InitialGrasp:
    """The initial grasp for ``initial_grasp.contacts``: inverse kinematics onto the contact targets, then
    :data:`_COMPLIANCE_PASSES` corrections for the flexure and servo compliance under the grip force,
    starting with shared joints (a wrist) at the middle of their range. ``kin`` is the hand in the joint
    order the caller wants (e.g. the plant's); it is left at ``q_cmd``."""
    fingers = task.hand.fingers
    p, n = initial_contacts(task)
    f = task.initial_grasp.grip_force_n
    kp = task.hand.servo.kp_nm_per_rad
    r = np.array([fc.fingertip.radius_m for fc in fingers])[:, None]
    axes = np.array([fc.fingertip.dome_axis for fc in fingers])
    C_tt = [np.linalg.inv(fc.flexure.stiffness.K())[3:, 3:] for fc in fingers]
    cols = finger_joints(kin)
    lo, hi = kin.position_limits()
    mid = np.where(np.isfinite(lo) & np.isfinite(hi), 0.5 * (lo + hi), np.clip(0.0, lo, hi))
    centres = p + r * n
    q = solve_grasp_ik(kin, centres, n, mid, axes)
    for _ in range(_COMPLIANCE_PASSES):
        centres = p + r * n
        for i in range(len(fingers)):
            R = kin.T_wf0[i, :3, :3]
            Jc = _centre_jacobian(kin, i, cols[i])
            centres[i] -= (R @ C_tt[i] @ R.T + Jc @ Jc.T / kp) @ (f * n[i])
        q = solve_grasp_ik(kin, centres, n, q, axes)
    q_start = q.copy()
    for i in range(len(fingers)):
        q_start[cols[i]] += _centre_jacobian(kin, i, cols[i]).T @ (f * n[i]) / kp
    return InitialGrasp(q_cmd=q, q_start=q_start, centres=centres, contacts=p, normals=n)
