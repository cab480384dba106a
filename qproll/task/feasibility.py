"""Checks of a task beyond its schema (``qproll validate``, ``qproll run``): the QP solver is installed, a
section another schema owns is valid, the task is physically possible, and the hand reaches the initial
grasp the plant will place."""

from __future__ import annotations

import math
from typing import TYPE_CHECKING

import numpy as np
from pydantic import BaseModel, ValidationError

from qproll.task.model import object_sdf
from qproll.task.physical import check_physical
from qproll.task.schema import TaskConfig

if TYPE_CHECKING:
    from qproll.control.kinematics import HandKinematics

__all__ = ["check_initial_grasp", "check_section", "check_task", "solver_installed"]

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


def check_section(task: TaskConfig, path: tuple[str, ...], schema: type[BaseModel], name: str) -> None:
    """Validate the free-form section at key ``path`` (e.g. ``plant.hardware``) with ``schema``, the
    model of the part that owns it (``name`` says which, in messages); raises :class:`ConfigError` at the
    offending keys."""
    data: object = task
    for key in path:
        data = getattr(data, key)
    try:
        schema.model_validate(data)
    except ValidationError as e:
        raise task.section_error(e, path, name) from None


def check_task(
    task: TaskConfig, kinematics: bool = True, hardware_schema: type[BaseModel] | None = None
) -> None:
    """Every check beyond the schema, raising :class:`ConfigError` located in the task file:

    * the QP solver is installed;
    * with ``hardware_schema`` (the hardware driver's own model, which qproll does not import), the
      ``plant.hardware`` section is valid;
    * the task is physically possible (:func:`qproll.task.physical.check_physical`);
    * with ``kinematics``, the hand model loads and reaches the initial grasp (:func:`check_initial_grasp`).
    """
    name = task.controller.solver.name
    if not solver_installed(name):
        raise task.error(("controller", "solver", "name"), f"QP solver {name!r} is not installed")
    if hardware_schema is not None:
        check_section(task, ("plant", "hardware"), hardware_schema, "hardware")
    check_physical(task)
    if kinematics:
        check_initial_grasp(task)


def check_initial_grasp(task: TaskConfig) -> np.ndarray:
    """Check with the hand kinematics that the fingers reach the object at the start; returns the joint
    angles the servos will hold [rad], in the model's joint order.

    * ``joint_angles_rad``: one angle per model joint, inside the joint limits, and each dome centre within
      [−flexure range, +GRASP_GAP_TOLERANCE_M] of touching the object (signed distance minus r).
    * ``contacts``: the plant's initial grasp (:func:`qproll.task.initial_grasp.grasp_from_contacts`)
      puts each dome centre at its commanded position to GRASP_IK_TOLERANCE_M, with the contact on the
      sensing cap: angle(ν, dome axis) ≤ cap half-angle.

    Raises :class:`ConfigError` at the offending key.
    """
    from qproll.control.kinematics import HandKinematics
    from qproll.mechanics.errors import InvalidInputError
    from qproll.task.initial_grasp import grasp_from_contacts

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
    grasp = task.initial_grasp
    if grasp.joint_angles_rad is not None:
        return _check_joint_angles(task, kin, np.array(grasp.joint_angles_rad, dtype=float))
    plan = grasp_from_contacts(task, kin)  # leaves kin at plan.q_cmd
    index = {c.finger: k for k, c in enumerate(grasp.contacts or [])}
    for i, f in enumerate(fingers):
        loc = ("initial_grasp", "contacts", index[f.name])
        miss = float(np.linalg.norm(kin.T_wf0[i, :3, 3] - plan.centres[i]))
        if miss > GRASP_IK_TOLERANCE_M:
            raise task.error(
                loc,
                f"finger {f.name!r} cannot reach its initial contact within its joint limits: the closest "
                f"dome-centre position is {miss * 1e3:.1f} mm from the target",
            )
        nu_f0 = -(kin.T_wf0[i, :3, :3].T @ plan.normals[i])
        angle = math.acos(max(-1.0, min(1.0, float(nu_f0 @ np.array(f.fingertip.dome_axis)))))
        if angle > f.fingertip.cap_half_angle_rad:
            raise task.error(
                loc,
                f"finger {f.name!r} reaches its initial contact, but off its sensing cap: the contact is "
                f"{angle:.2f} rad from the dome axis (cap half-angle {f.fingertip.cap_half_angle_rad} rad)",
            )
    return plan.q_cmd


def _check_joint_angles(task: TaskConfig, kin: HandKinematics, q: np.ndarray) -> np.ndarray:
    """``initial_grasp.joint_angles_rad``: the count, the joint limits, and each dome touching."""
    loc = ("initial_grasp", "joint_angles_rad")
    lo, hi = kin.position_limits()
    if q.shape != (kin.nq,):
        raise task.error(loc, f"expected {kin.nq} angles (joints {list(kin.joint_names)}), got {q.size}")
    bad = np.flatnonzero((q < lo) | (q > hi))
    if bad.size:
        j = int(bad[0])
        raise task.error(
            (*loc, j), f"joint {kin.joint_names[j]} = {q[j]} rad is outside its limits [{lo[j]}, {hi[j]}]"
        )
    T_wo = task.object.pose.matrix()
    R_wo, p_wo = T_wo[:3, :3], T_wo[:3, 3]
    kin.update(q)
    for i, f in enumerate(task.hand.fingers):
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
