"""What the controller aims for at each tick: the desired object motion and environment-wrench rate.

* The desired pose T_des(t) and feedforward twist V_ff(t) follow the task's motion
  (:class:`~qproll.control.trajectory.DesiredMotion`), anchored on the SE(3) mean of the first vision
  frames (:class:`~qproll.control.anchor.PoseAnchor`).
* Pose feedback (docs/controller.md): V_o* = V_ff + K_p log(T_des T̂_wo⁻¹)^∨ with a fresh vision pose. The
  QP controller carries the vision pose over its age with the object twist the model predicted at the last
  tick, T̂_wo = exp([V̂_o] age) T_wo,meas; the paper's feedback uses the pose as it comes (age 0).
* The wrench goal: Ḟ* = ḟ_des + k (f_des − f_meas) on the along-axis force the object applies to its
  environment, e·(−F_ext) = e·(ΣF_i + m g), when the task gives one; else 0 (keep the present wrench).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from qproll.control.anchor import PoseAnchor
from qproll.control.sensing import GraspSensing
from qproll.control.trajectory import DesiredMotion, WrenchGoal
from qproll.mechanics.grasp import GRAVITY_W
from qproll.task.schema import TaskConfig

__all__ = ["ObjectReference", "ReferenceSample"]


@dataclass
class ReferenceSample:
    """The reference of one tick: T_des (4×4), V_ff (6,) [rad/s, m/s], the pose gain k_p [1/s] (0 without
    a fresh pose or without feedback), the age of the vision pose to carry it over [s], and Ḟ* [N/s]."""

    T_des: np.ndarray
    V_ff: np.ndarray
    kp: float
    pose_age_s: float
    Fdot_des: float


class ObjectReference:
    """The desired motion and wrench goal of a run (module docstring).

    Args:
        task: the task (motion, wrench goal, gains).
        sensing: the controller's sensing (vision pose, contact wrenches).
        pose_feedback: whether V_o* includes the pose feedback term.
        carry_pose: carry the vision pose over its age with the predicted twist (the QP controller) or use
            it as it comes (the paper's feedback).
    """

    def __init__(self, task: TaskConfig, sensing: GraspSensing, pose_feedback: bool, carry_pose: bool):
        self.task = task
        self.sensing = sensing
        self.pose_feedback = pose_feedback
        self.carry_pose = carry_pose
        self.gains = task.controller.gains
        env = sensing.env
        self.joint_axis = env.S[:, 0].copy() if env.kind in ("hinge", "screw") else None
        # tracked environment-wrench component: the force along the joint axis
        self.e_axis = np.zeros(6)
        if env.k < 6:
            self.e_axis[3:] = env.axis_w
        self.wrench_goal_given = "wrench" in task.motion.model_fields_set
        self.anchor = PoseAnchor()
        self.motion: DesiredMotion | None = None
        self.wrench_goal: WrenchGoal | None = None
        self.t0 = 0.0

    def reset(self, t0: float) -> None:
        """Start at observation time ``t0`` [s] from the sensed object pose."""
        s = self.sensing
        self.t0 = t0
        self.motion = DesiredMotion(
            self.task.motion, self.anchor.reset(s.T_wo, s.t_pose, t0), self.joint_axis
        )
        w = self.task.motion.wrench
        self.wrench_goal = WrenchGoal(w.target_n, w.rate_n_per_s, self.axis_force())

    def update_anchor(self, t: float, V_pred: np.ndarray) -> None:
        """Re-anchor the desired motion on the mean of the vision frames so far (:mod:`qproll.control.anchor`)
        while fewer than its N frames are in; ``t`` is the observation time [s], ``V_pred`` the object
        twist the model predicted at the last tick."""
        a, s = self.anchor, self.sensing
        if not a.active:
            return
        a.advance(V_pred, t)
        if s.t_pose > a.t_frame:
            T0 = a.add(s.T_wo, s.t_pose, V_pred)
            self.motion = DesiredMotion(self.task.motion, T0, self.joint_axis)

    def axis_force(self) -> float:
        """Measured e·(−F_ext) = e·(ΣF_i + m g) [N]: the along-axis force on the environment."""
        s = self.sensing
        return float(self.e_axis[3:] @ (s.total_force() + s.mass_kg * GRAVITY_W))

    def sample(self, t_obs: float, pose_fresh: bool) -> ReferenceSample:
        """The reference at observation time ``t_obs`` [s]."""
        assert self.motion is not None, "reset() first"
        t = t_obs - self.t0
        T_des, V_ff = self.motion.sample(t)
        kp = self.gains.pose_kp_per_s if (pose_fresh and self.pose_feedback) else 0.0
        age = self.sensing.pose_age(t_obs) if self.carry_pose else 0.0
        return ReferenceSample(T_des, V_ff, kp, age, self.desired_wrench_rate(t))

    def desired_wrench_rate(self, t: float) -> float:
        """Ḟ* = ḟ_des + k (f_des − f_meas) with a wrench goal, else 0 [N/s]; ``t`` since the start [s]."""
        if not self.wrench_goal_given or self.wrench_goal is None:
            return 0.0
        f_des, fdot = self.wrench_goal.sample(t)
        return fdot + self.gains.wrench_k_per_s * (f_des - self.axis_force())
