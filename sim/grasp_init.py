"""Initial grasp: hand joint angles, flexure coordinates and object pose consistent with a squeezing grasp.

Route (docs/sim.md §Initial grasp):

1. Hand joints: ``initial_grasp.joint_angles_rad`` as given, or the angles that
   :func:`qproll.task.initial_grasp.grasp_from_contacts` solves on the hand model for the contact targets
   and the grip force (the servos hold q_cmd; the hand starts from the servos' static yield q_start).
2. Flexure coordinates: each tip is translated (no rotation) out of the object along the contact normal
   until it just touches, so the initial contact force is the flexure's, without an impact.
3. The plant then settles the scene for ``settle_s`` with the servos holding the joint angles.
"""

from __future__ import annotations

import mujoco
import numpy as np

from qproll.control.kinematics import HandKinematics
from qproll.task.initial_grasp import grasp_from_contacts
from qproll.task.schema import TaskConfig
from sim.build import SceneIndex

__all__ = ["place_grasp"]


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
        grasp = grasp_from_contacts(task, HandKinematics.from_task(task, joint_names=idx.joint_names))
        d.qpos[idx.hand_qpos_adr] = grasp.q_start
        q = grasp.q_cmd
    _touch(m, d, idx)
    d.ctrl[idx.actuator_id] = q
    mujoco.mj_forward(m, d)
    return q
