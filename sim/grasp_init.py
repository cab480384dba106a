"""Initial grasp: hand joint angles, flexure coordinates and object pose consistent with a squeezing grasp.

Route (docs/sim.md §Initial grasp):

1. Hand joints: ``initial_grasp.joint_angles_rad`` as given, or inverse kinematics on the MuJoCo model
   placing each rest dome centre at c = p + r n − (C_flex + C_servo) f n, where p, n are the contact point
   on the object and its outward normal, f = ``grip_force_n``, C_flex = R (K⁻¹)_tt Rᵀ the flexure's and
   C_servo = J kp⁻¹ Jᵀ the servos' compliance at the dome centre: after both yield to the grip force, the
   dome touches p. Fingers with more than three joints also align the dome axis with −n, at a lower
   weight. The joints start deflected by kp⁻¹ Jᵀ f n (the servos' static yield).
2. Flexure coordinates: each tip is translated (no rotation) out of the object along the contact normal
   until it just touches, so the initial contact force is the flexure's, without an impact.
3. The plant then settles the scene for ``settle_s`` with the servos holding the joint angles.
"""

from __future__ import annotations

import math

import mujoco
import numpy as np

from qproll.task.schema import GraspContactConfig, TaskConfig
from sim.build import SceneIndex

__all__ = ["contact_targets", "place_grasp", "solve_grasp_ik", "surface_point"]


def surface_point(task: TaskConfig, contact: GraspContactConfig) -> tuple[np.ndarray, np.ndarray]:
    """Contact point p [m] and unit outward normal n on the object surface, in {w}, at the task pose."""
    shape = task.object.shape
    T = task.object.pose.matrix()
    R, o = T[:3, :3], T[:3, 3]
    if contact.azimuth_rad is not None:
        if shape.type != "cylinder":
            raise ValueError(f"finger {contact.finger}: azimuth_rad is for cylinders; give 'direction'")
        c, s = math.cos(contact.azimuth_rad), math.sin(contact.azimuth_rad)
        p = np.array([shape.radius_m * c, shape.radius_m * s, contact.height_m])
        n = np.array([c, s, 0.0])
        return o + R @ p, R @ n
    if contact.direction is None:
        raise ValueError(f"finger {contact.finger}: give azimuth_rad or direction")
    d = np.asarray(contact.direction, dtype=float)
    d /= np.linalg.norm(d)
    if shape.type == "sphere":
        p, n = shape.radius_m * d, d
    elif shape.type == "ellipsoid":
        a = np.array(shape.semi_axes_m)
        p = d / math.sqrt(float(np.sum(d * d / (a * a))))
        n = p / (a * a)
        n /= np.linalg.norm(n)
    elif shape.type == "box":
        # Rounded box = points within edge_radius of the inner box; bisect along the ray.
        c_in = np.array(shape.half_sizes_m) - shape.edge_radius_m

        def dist(x: np.ndarray) -> float:
            return float(np.linalg.norm(x - np.clip(x, -c_in, c_in)))

        lo, hi = 0.0, float(np.linalg.norm(shape.half_sizes_m)) + shape.edge_radius_m
        for _ in range(80):
            mid = 0.5 * (lo + hi)
            lo, hi = (mid, hi) if dist(mid * d) < shape.edge_radius_m else (lo, mid)
        p = lo * d
        n = p - np.clip(p, -c_in, c_in)
        n /= np.linalg.norm(n)
    else:  # cylinder given a direction: radial point at the direction's height
        radial = np.array([d[0], d[1], 0.0])
        if np.linalg.norm(radial) < 1e-9:
            raise ValueError(f"finger {contact.finger}: direction along the cylinder axis")
        scale = shape.radius_m / np.linalg.norm(radial)
        p, n = d * scale, radial / np.linalg.norm(radial)
    return o + R @ p, R @ n


def contact_targets(task: TaskConfig) -> tuple[np.ndarray, np.ndarray]:
    """(p, n) per finger in task finger order, each (n_fingers, 3), from ``initial_grasp.contacts``."""
    by_name = {c.finger: c for c in task.initial_grasp.contacts or []}
    ps, ns = [], []
    for f in task.hand.fingers:
        if f.name not in by_name:
            raise ValueError(f"initial_grasp.contacts has no entry for finger {f.name!r}")
        p, n = surface_point(task, by_name[f.name])
        ps.append(p)
        ns.append(n)
    return np.array(ps), np.array(ns)


def _chain(m: mujoco.MjModel, body: int) -> set[int]:
    chain = set()
    while body > 0:
        chain.add(body)
        body = int(m.body_parentid[body])
    return chain


def _finger_joint_columns(m: mujoco.MjModel, idx: SceneIndex, i: int) -> np.ndarray:
    """Hand-joint indices (into q) that move finger i's anchor and no other finger's (a wrist or arm in
    front of the palm is shared, and is left where it is)."""
    own = _chain(m, int(idx.anchor_body[i]))
    for k in range(idx.n_fingers):
        if k != i:
            own -= _chain(m, int(idx.anchor_body[k]))
    cols = [k for k, a in enumerate(idx.hand_dof_adr) if int(m.dof_bodyid[a]) in own]
    return np.array(cols, dtype=int)


def solve_grasp_ik(
    m: mujoco.MjModel,
    d: mujoco.MjData,
    idx: SceneIndex,
    centres: np.ndarray,
    normals: np.ndarray,
    q0: np.ndarray,
    iterations: int = 200,
    axis_weight: float = 0.02,
) -> np.ndarray:
    """Joint angles placing each rest frame f0 at ``centres`` (n×3 [m]) — damped least squares with
    joint limits — and, for fingers with more than 3 joints, the dome axis (z of {f0}) along −normal
    (error weighted by ``axis_weight`` [m/rad]). Stops when no joint moves by more than 1e-11 rad in an
    iteration. Flexure coordinates are held at zero."""
    q = np.clip(q0.astype(float).copy(), idx.joint_range[:, 0], idx.joint_range[:, 1])
    jacp, jacr = np.zeros((3, m.nv)), np.zeros((3, m.nv))
    cols = [_finger_joint_columns(m, idx, i) for i in range(idx.n_fingers)]
    for i in range(idx.n_fingers):
        d.qpos[idx.flex_qpos_adr[i] : idx.flex_qpos_adr[i] + 6] = 0.0
    for _ in range(iterations):
        d.qpos[idx.hand_qpos_adr] = q
        mujoco.mj_kinematics(m, d)
        mujoco.mj_comPos(m, d)
        worst = 0.0
        for i in range(idx.n_fingers):
            b = int(idx.tip_body[i])
            e_p = centres[i] - d.xpos[b]
            mujoco.mj_jacBody(m, d, jacp, jacr, b)
            dof = idx.hand_dof_adr[cols[i]]
            Jp = jacp[:, dof]
            if len(dof) > 3:
                a = d.xmat[b].reshape(3, 3)[:, 2]
                e_r = np.cross(a, -normals[i])
                J = np.vstack([Jp, axis_weight * jacr[:, dof]])
                e = np.concatenate([e_p, axis_weight * e_r])
            else:
                J, e = Jp, e_p
            dq = J.T @ np.linalg.solve(J @ J.T + 1e-8 * np.eye(J.shape[0]), e)
            q[cols[i]] += np.clip(dq, -0.2, 0.2)
            worst = max(worst, float(np.abs(dq).max()))
        q = np.clip(q, idx.joint_range[:, 0], idx.joint_range[:, 1])
        if worst < 1e-11:
            break
    d.qpos[idx.hand_qpos_adr] = q
    mujoco.mj_kinematics(m, d)
    return q


def _compliance(
    m: mujoco.MjModel, d: mujoco.MjData, idx: SceneIndex, i: int
) -> tuple[np.ndarray, np.ndarray]:
    """(C_flex, C_servo) of finger i at the current joint angles, 3×3 in {w} [m/N]: displacement of the
    dome centre under a force through it, from the flexure (R (K⁻¹)_tt Rᵀ) and from the servos
    (J kp⁻¹ Jᵀ, J the dome centre's positional Jacobian); and the Jacobian J itself (3×n_finger)."""
    mujoco.mj_kinematics(m, d)
    mujoco.mj_comPos(m, d)
    b = int(idx.tip_body[i])
    R_wf0 = d.xmat[b].reshape(3, 3)  # flexure coordinates are zero here
    C_flex = R_wf0 @ np.linalg.inv(idx.K[i])[3:, 3:] @ R_wf0.T
    jacp = np.zeros((3, m.nv))
    mujoco.mj_jacBody(m, d, jacp, None, b)
    Jp = jacp[:, idx.hand_dof_adr[_finger_joint_columns(m, idx, i)]]
    return C_flex, Jp


def _touch(m: mujoco.MjModel, d: mujoco.MjData, idx: SceneIndex, passes: int = 3) -> None:
    """Translate each tip (flexure slides) out of the object along the contact normal until it touches."""
    for _ in range(passes):
        mujoco.mj_forward(m, d)
        for c in range(d.ncon):
            con = d.contact[c]
            g1, g2 = int(con.geom[0]), int(con.geom[1])
            i = max(idx.geom_finger[g1], idx.geom_finger[g2])
            if i < 0 or not (idx.geom_is_object[g1] or idx.geom_is_object[g2]) or con.dist >= 0.0:
                continue
            normal = con.frame[:3].copy()  # from geom1 to geom2
            out = normal if idx.geom_is_object[g1] else -normal  # object outward, into the dome
            a = int(idx.flex_qpos_adr[i])
            # The slides move along the axes of {f0} = {a}·T_af0.
            R_wa = d.xmat[idx.anchor_body[i]].reshape(3, 3)
            R_wf0 = R_wa @ idx.T_af0[i][:3, :3]
            d.qpos[a : a + 3] += R_wf0.T @ out * (-con.dist)


def place_grasp(m: mujoco.MjModel, d: mujoco.MjData, idx: SceneIndex, task: TaskConfig) -> np.ndarray:
    """Set the object pose, hand joints and flexure coordinates of the initial grasp in ``d``; return the
    joint angles the servos should hold."""
    mujoco.mj_resetData(m, d)
    # Object at its task pose (its joint coordinates are zero there by construction).
    ig = task.initial_grasp
    if ig.joint_angles_rad is not None:
        q = np.asarray(ig.joint_angles_rad, dtype=float)
        if q.shape != (len(idx.joint_names),):
            raise ValueError(
                f"initial_grasp.joint_angles_rad has {q.size} values, the hand has {len(idx.joint_names)} joints"
            )
        d.qpos[idx.hand_qpos_adr] = q
    else:
        # Command the joints so that, after the servos and flexures yield to the grip force f·n, each
        # dome touches its target: rest centre = p + r n − (C_flex + C_servo) f n.
        p, n = contact_targets(task)
        f = ig.grip_force_n
        r = idx.radius[:, None]
        q = solve_grasp_ik(m, d, idx, p + r * n, n, np.mean(idx.joint_range, axis=1))  # wrist at mid-range
        for _ in range(2):
            shift = np.zeros_like(p)
            for i in range(idx.n_fingers):
                C_flex, Jp = _compliance(m, d, idx, i)
                shift[i] = (C_flex + Jp @ Jp.T / idx.kp) @ (f * n[i])
            q = solve_grasp_ik(m, d, idx, p + r * n - shift, n, q)
        # Start from the yielded state: joints deflected by kp⁻¹ Jᵀ f n, so only the flexure is left to
        # compress (by _touch), and the settling starts near equilibrium.
        q_cmd = q.copy()
        for i in range(idx.n_fingers):
            _, Jp = _compliance(m, d, idx, i)
            cols = _finger_joint_columns(m, idx, i)
            q[cols] += Jp.T @ (f * n[i]) / idx.kp
        d.qpos[idx.hand_qpos_adr] = q
        q = q_cmd
    _touch(m, d, idx)
    d.ctrl[idx.actuator_id] = q
    mujoco.mj_forward(m, d)
    return q
