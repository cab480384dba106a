"""Checks of a task beyond its schema: solvers installed, and an initial grasp the hand can reach."""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from qproll.task.schema import (
    BoxShape,
    CylinderShape,
    EllipsoidShape,
    GraspContactConfig,
    SphereShape,
    TaskConfig,
)

# --------------------------------------------------------------------------------------------------
# Checks beyond the schema (used by ``qproll validate`` and ``qproll run``)

# Python module of each solver qproll drives directly; any other name is looked up in qpsolvers.
_SOLVER_MODULES = {
    "daqp": "daqp",
    "proxqp": "proxsuite",
    "osqp": "osqp",
    "quadprog": "quadprog",
    "piqp": "piqp",
    "clarabel": "clarabel",
}
# A dome centre may start this far outside the surface (the plant closes the gap while settling) [m].
GRASP_GAP_TOLERANCE_M = 0.002
# Inverse kinematics for contact targets: position tolerance [m].
GRASP_IK_TOLERANCE_M = 0.001


def solver_installed(name: str) -> bool:
    """Whether the QP solver ``name`` can be imported (without importing it)."""
    import importlib.util

    if name.startswith("qpsolvers:"):
        import qpsolvers

        return name.removeprefix("qpsolvers:") in qpsolvers.available_solvers
    module = _SOLVER_MODULES.get(name)
    if module is not None:
        return importlib.util.find_spec(module) is not None
    import qpsolvers

    return name in qpsolvers.available_solvers


def object_sdf(shape: Any, c_o: np.ndarray) -> float:
    """Signed distance [m] from the point ``c_o`` (object frame) to the object's surface, > 0 outside:
    :meth:`qproll.mechanics.surfaces.Surface.gap` for cylinders (lateral surface), spheres and ellipsoids, the
    rounded-box distance for boxes."""
    from qproll.mechanics.surfaces import Cylinder, Ellipsoid, Sphere

    if isinstance(shape, BoxShape):
        e = shape.edge_radius_m
        d = np.abs(c_o) - (np.array(shape.half_sizes_m) - e)
        return float(np.linalg.norm(np.maximum(d, 0.0)) + min(d.max(), 0.0)) - e
    if isinstance(shape, CylinderShape):
        surface = Cylinder(shape.radius_m)
    elif isinstance(shape, SphereShape):
        surface = Sphere(shape.radius_m)
    else:
        surface = Ellipsoid(np.array(shape.semi_axes_m))
    return surface.gap(np.asarray(c_o, dtype=float), 0.0)


def contact_target(shape: Any, contact: GraspContactConfig) -> tuple[np.ndarray, np.ndarray]:
    """The initial contact point and the object's outward normal there, in object coordinates [m, -].

    Cylinder: at ``azimuth_rad`` about z and ``height_m`` along z. Other shapes: where the ray from the
    centre along ``direction`` leaves the surface (for a box, on the face it leaves through).
    """
    if isinstance(shape, CylinderShape):
        a = float(contact.azimuth_rad or 0.0)
        n = np.array([math.cos(a), math.sin(a), 0.0])
        return np.array([shape.radius_m * n[0], shape.radius_m * n[1], contact.height_m]), n
    d = np.array(contact.direction, dtype=float)
    d /= np.linalg.norm(d)
    if isinstance(shape, SphereShape):
        return shape.radius_m * d, d
    if isinstance(shape, EllipsoidShape):
        a = np.array(shape.semi_axes_m)
        p = d / math.sqrt(float(np.sum((d / a) ** 2)))
        n = p / a**2
        return p, n / np.linalg.norm(n)
    h = np.array(shape.half_sizes_m)
    with np.errstate(divide="ignore"):
        s = np.where(np.abs(d) > 1e-12, h / np.abs(d), np.inf)
    k = int(np.argmin(s))
    n = np.zeros(3)
    n[k] = math.copysign(1.0, d[k])
    return s[k] * d, n


def check_initial_grasp(task: TaskConfig) -> np.ndarray:
    """Check with the hand kinematics that the fingers reach the object at the start; returns q₀ [rad].

    * ``joint_angles_rad``: one angle per model joint, inside the joint limits, and each dome centre within
      [−flexure range, +GRASP_GAP_TOLERANCE_M] of touching the object (signed distance minus r).
    * ``contacts``: damped least-squares inverse kinematics inside the joint limits puts each dome centre
      at p + (r − δ)n (δ = grip_force_n / normal stiffness, the flexure's pre-compression) to
      GRASP_IK_TOLERANCE_M, with the contact on the sensing cap: angle(ν, dome axis) ≤ cap half-angle.

    Raises :class:`ConfigError` at the offending key.
    """
    from qproll.control.kinematics import HandKinematics
    from qproll.mechanics.errors import InvalidInputError

    fingers = task.hand.fingers
    try:
        kin = HandKinematics.from_task(task)
    except InvalidInputError as e:
        for i, f in enumerate(fingers):
            if f"anchor body {f.anchor_body!r} is not in" in str(e):
                raise task.error(("hand", "fingers", i, "anchor_body"), str(e)) from None
        raise task.error(("hand", "model_file"), f"cannot load the hand model: {e}") from None
    except (RuntimeError, ValueError, OSError) as e:  # the model parser's own errors
        raise task.error(("hand", "model_file"), f"cannot load the hand model: {e}") from None
    T_wo = task.object.pose.matrix()
    R_wo, p_wo = T_wo[:3, :3], T_wo[:3, 3]
    lo, hi = kin.position_limits()
    grasp = task.initial_grasp
    if grasp.joint_angles_rad is not None:
        q = np.array(grasp.joint_angles_rad, dtype=float)
        loc = ("initial_grasp", "joint_angles_rad")
        if q.shape != (kin.nq,):
            raise task.error(loc, f"expected {kin.nq} angles (joints {list(kin.joint_names)}), got {q.size}")
        bad = np.flatnonzero((q < lo) | (q > hi))
        if bad.size:
            j = int(bad[0])
            raise task.error(
                (*loc, j), f"joint {kin.joint_names[j]} = {q[j]} rad is outside its limits [{lo[j]}, {hi[j]}]"
            )
        kin.update(q)
        for i, f in enumerate(fingers):
            c_o = R_wo.T @ (kin.T_wf0[i, :3, 3] - p_wo)
            gap = object_sdf(task.object.shape, c_o) - f.fingertip.radius_m
            if not -f.flexure.max_translation_m <= gap <= GRASP_GAP_TOLERANCE_M:
                raise task.error(
                    loc,
                    f"finger {f.name!r} does not touch the object at these joint angles: its dome is "
                    f"{gap * 1e3:+.1f} mm from the surface (allowed {-f.flexure.max_translation_m * 1e3:.1f} "
                    f"to {GRASP_GAP_TOLERANCE_M * 1e3:.1f} mm)",
                )
        return q
    # Contact targets: per finger, the dome centre (the {f0} origin at rest) must reach c*.
    by_name = {c.finger: (k, c) for k, c in enumerate(grasp.contacts or [])}
    targets, normals = np.zeros((len(fingers), 3)), np.zeros((len(fingers), 3))
    for i, f in enumerate(fingers):
        _, c = by_name[f.name]
        p_o, n_o = contact_target(task.object.shape, c)
        n_w = R_wo @ n_o
        k_n = float(np.mean(f.flexure.stiffness.K()[3:, 3:].diagonal()))
        delta = min(grasp.grip_force_n / k_n, 0.5 * f.flexure.max_translation_m)
        targets[i] = R_wo @ p_o + p_wo + (f.fingertip.radius_m - delta) * n_w
        normals[i] = n_w
    q = _solve_ik(kin, targets, lo, hi)
    kin.update(q)
    for i, f in enumerate(fingers):
        k, c = by_name[f.name]
        loc = ("initial_grasp", "contacts", k)
        miss = float(np.linalg.norm(kin.T_wf0[i, :3, 3] - targets[i]))
        if miss > GRASP_IK_TOLERANCE_M:
            raise task.error(
                loc,
                f"finger {f.name!r} cannot reach its initial contact within its joint limits: the closest "
                f"dome-centre position is {miss * 1e3:.1f} mm from the target",
            )
        nu_f0 = -(kin.T_wf0[i, :3, :3].T @ normals[i])
        angle = math.acos(max(-1.0, min(1.0, float(nu_f0 @ np.array(f.fingertip.dome_axis)))))
        if angle > f.fingertip.cap_half_angle_rad:
            raise task.error(
                loc,
                f"finger {f.name!r} reaches its initial contact, but off its sensing cap: the contact is "
                f"{angle:.2f} rad from the dome axis (cap half-angle {f.fingertip.cap_half_angle_rad} rad)",
            )
    return q


def _solve_ik(
    kin: Any,
    targets: np.ndarray,
    lo: np.ndarray,
    hi: np.ndarray,
    iters: int = 300,
    damping: float = 1e-2,
    max_step_rad: float = 0.1,
) -> np.ndarray:
    """Joint angles inside [lo, hi] that put each {f0} origin at ``targets`` (n×3) [m], by damped least
    squares from a few starts; returns the best found (the caller checks the residual).

    The {f0} origin c moves at ċ = v + ω × c = (J_v − [c] J_ω) θ̇ for the anchor's spatial twist (ω, v).
    """
    n = kin.n_fingers
    finite_lo = np.where(np.isfinite(lo), lo, -np.pi)
    finite_hi = np.where(np.isfinite(hi), hi, np.pi)
    best_q, best_err = None, math.inf
    for s in (0.5, 0.3, 0.7):
        q = (
            np.clip(finite_lo + s * (finite_hi - finite_lo), lo, hi)
            if s != 0.5
            else np.clip(np.zeros(kin.nq), lo, hi)
        )
        for _ in range(iters):
            kin.update(q)
            e = (targets - kin.T_wf0[:, :3, 3]).reshape(-1)
            err = float(np.abs(e).max())
            if err < 1e-7:
                break
            Jc = np.zeros((3 * n, kin.nq))
            for i in range(n):
                c = kin.T_wf0[i, :3, 3]
                J = kin.J[6 * i : 6 * i + 6]
                Jc[3 * i : 3 * i + 3] = J[3:] - np.cross(c[:, None], J[:3], axis=0)
            dq = Jc.T @ np.linalg.solve(Jc @ Jc.T + damping**2 * np.eye(3 * n), e)
            # Steps are capped: far from the target the linearisation is poor and a full step overshoots.
            q = np.clip(q + dq * min(1.0, max_step_rad / max(float(np.abs(dq).max()), 1e-300)), lo, hi)
        kin.update(q)
        err = float(np.linalg.norm((targets - kin.T_wf0[:, :3, 3]), axis=1).max())
        if err < best_err:
            best_q, best_err = q.copy(), err
        if err < GRASP_IK_TOLERANCE_M:
            break
    return best_q
