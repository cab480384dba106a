"""The desired object motion T_des(t), V_ff(t) and the desired environment wrench, from the task's
:class:`qproll.task.schema.MotionConfig`.

Times are measured from the start of the motion (the controller's reset) [s]; twists are spatial (world
frame, MR order (ω, v)).

* **Waypoints.** Each waypoint is a pose relative to the initial object pose T₀: for an object on a hinge
  or screw, ``angle_rad`` turns it about the joint's screw axis S, T_k = exp([S] angle) T₀; otherwise a
  rotation vector (world axes, about the object origin) and a translation, T_k = (exp([ω]) R₀, p₀ + Δp).
  Between waypoints the pose follows the constant-twist path T(t) = exp(s(τ) ξ_k) T_k with
  ξ_k = log(T_{k+1} T_k⁻¹)^∨ and minimum-jerk timing s(τ) = 10τ³ − 15τ⁴ + 6τ⁵, so V_ff = ṡ ξ_k. Before
  the first waypoint (if its time is positive) the path starts at T₀; after the last it holds.
* **Twist profile.** Piecewise-constant spatial twists V_k for durations d_k: T(t) = exp(V_k (t − t_k)) T_k.
* **Wrench goal.** The along-axis force the object should apply to the environment, â·(−f_ext) [N], ramps
  from its value at the start to ``target_n`` at ``rate_n_per_s`` (a step if the rate is 0).
"""

from __future__ import annotations

import math

import numpy as np

from qproll.mechanics import lie
from qproll.mechanics.errors import InvalidInputError, require_pose
from qproll.task.schema import MotionConfig

__all__ = ["DesiredMotion", "WrenchGoal", "min_jerk"]


# the series coefficients of f1, f2, f3 side by side, highest power first (one Horner loop for all three)
_F123 = tuple(zip(lie.SERIES["f1"], lie.SERIES["f2"], lie.SERIES["f3"], strict=True))


def _exp_coefficients(x: float) -> tuple[float, float, float]:
    """sin x/x, (1 − cos x)/x², (x − sin x)/x³ (:data:`qproll.mechanics.lie.SERIES`, series below its one
    switch point). Below it the three Horner sums of :func:`qproll.mechanics.lie.series` run in one loop:
    the same operations in the same order, a third of the interpreter's overhead."""
    if x < lie.SERIES_BELOW:
        x2 = x * x
        a = b = c = 0.0
        for c1, c2, c3 in _F123:
            a, b, c = a * x2 + c1, b * x2 + c2, c * x2 + c3
        return a, b, c
    return lie.closed_form("f1", x), lie.closed_form("f2", x), lie.closed_form("f3", x)


class _Screw:
    """exp(s ξ) for a fixed twist ξ and any s, from precomputed [ω], [ω]², [ω]v, [ω]²v (Rodrigues).

    The per-call arithmetic is on Python floats (a dozen products): for one 4×4 pose that costs a
    fraction of the small numpy products it replaces.
    """

    def __init__(self, xi: np.ndarray):
        w, v = xi[:3], xi[3:]
        self.theta = math.sqrt(float(w @ w))
        self.K = lie.skew(w)
        self.K2 = self.K @ self.K
        self._k = self.K.ravel().tolist()
        self._k2 = self.K2.ravel().tolist()
        self._v = v.tolist()
        self._kv = (self.K @ v).tolist()
        self._k2v = (self.K2 @ v).tolist()

    def exp(self, s: float, out: np.ndarray) -> np.ndarray:
        """exp([ξ] s) written into the 4×4 C-contiguous ``out`` (its last row must be (0, 0, 0, 1)) and
        returned."""
        a, b, c = _exp_coefficients(abs(s) * self.theta)
        sa, s2b, s3c = s * a, s * s * b, s * s * s * c
        k, k2, v, kv, k2v = self._k, self._k2, self._v, self._kv, self._k2v
        # R = I + s a [ω] + s² b [ω]², p = s v + s² b [ω]v + s³ c [ω]²v; the first three rows are the
        # first twelve entries (a slice of the flat view costs half of ``out[:3].flat``)
        out.reshape(-1)[:12] = (
            1.0 + sa * k[0] + s2b * k2[0],
            sa * k[1] + s2b * k2[1],
            sa * k[2] + s2b * k2[2],
            s * v[0] + s2b * kv[0] + s3c * k2v[0],
            sa * k[3] + s2b * k2[3],
            1.0 + sa * k[4] + s2b * k2[4],
            sa * k[5] + s2b * k2[5],
            s * v[1] + s2b * kv[1] + s3c * k2v[1],
            sa * k[6] + s2b * k2[6],
            sa * k[7] + s2b * k2[7],
            1.0 + sa * k[8] + s2b * k2[8],
            s * v[2] + s2b * kv[2] + s3c * k2v[2],
        )
        return out


def min_jerk(tau: float) -> tuple[float, float]:
    """s(τ) = 10τ³ − 15τ⁴ + 6τ⁵ and ds/dτ on τ ∈ [0, 1] (clamped outside)."""
    if tau <= 0.0:
        return 0.0, 0.0
    if tau >= 1.0:
        return 1.0, 0.0
    t2 = tau * tau
    return t2 * tau * (10.0 - 15.0 * tau + 6.0 * t2), 30.0 * t2 * (1.0 - 2.0 * tau + t2)


class DesiredMotion:
    """T_des(t) and V_ff(t) for one run (see the module docstring).

    Args:
        motion: the task's motion section.
        T_wo0: the object pose at the start [m].
        joint_axis: the environment joint's screw axis S (6,) for ``angle_rad`` waypoints, or None.
    """

    def __init__(self, motion: MotionConfig, T_wo0: np.ndarray, joint_axis: np.ndarray | None = None):
        T0 = require_pose(T_wo0, "initial object pose T_wo0").copy()
        self.T_wo0 = T0
        self._times: list[float] = []
        self._poses: list[np.ndarray] = []  # T_k at the start of each segment
        self._twists: list[np.ndarray] = []  # ξ_k (waypoints) or V_k (profile)
        self._min_jerk = motion.waypoints is not None
        if motion.waypoints is not None:
            times, poses = [], []
            for w in motion.waypoints:
                times.append(w.t_s)
                poses.append(self._waypoint_pose(w, T0, joint_axis))
            if times[0] > 0.0:
                times.insert(0, 0.0)
                poses.insert(0, T0)
            for k in range(len(times) - 1):
                self._times.append(times[k])
                self._poses.append(poses[k])
                self._twists.append(lie.log_se3(poses[k + 1] @ lie.inv_pose(poses[k])))
            self._times.append(times[-1])
            self._poses.append(poses[-1])
        else:
            t, T = 0.0, T0
            for seg in motion.twist_profile or []:
                V = np.array(seg.twist, dtype=float)
                self._times.append(t)
                self._poses.append(T)
                self._twists.append(V)
                T = lie.exp_se3(V * seg.duration_s) @ T
                t += seg.duration_s
            self._times.append(t)
            self._poses.append(T)
        self.duration_s = self._times[-1]
        self._screws = [_Screw(xi) for xi in self._twists]
        self._E = np.eye(4)

    @staticmethod
    def _waypoint_pose(w, T0: np.ndarray, joint_axis: np.ndarray | None) -> np.ndarray:
        if w.angle_rad is not None:
            if joint_axis is None:
                raise InvalidInputError("a waypoint gives angle_rad but the object has no hinge or screw")
            return lie.exp_se3(np.asarray(joint_axis, dtype=float) * w.angle_rad) @ T0
        T = T0.copy()
        if w.rotation_rad is not None:
            T[:3, :3] = lie.exp_so3(np.array(w.rotation_rad, dtype=float)) @ T0[:3, :3]
        T[:3, 3] = T0[:3, 3] + np.array(w.translation_m, dtype=float)
        return T

    def _segment(self, t: float) -> int:
        k = 0
        n = len(self._twists)
        while k + 1 < n and t >= self._times[k + 1]:
            k += 1
        return k

    def sample(self, t: float) -> tuple[np.ndarray, np.ndarray]:
        """(T_des(t), V_ff(t)) [m, (rad/s, m/s)]."""
        if not self._twists or t >= self.duration_s:
            return self._poses[-1].copy(), np.zeros(6)
        t = max(t, 0.0)
        k = self._segment(t)
        t0, t1 = self._times[k], self._times[k + 1]
        xi = self._twists[k]
        if self._min_jerk:
            s, ds = min_jerk((t - t0) / (t1 - t0))
            return self._screws[k].exp(s, self._E) @ self._poses[k], (ds / (t1 - t0)) * xi
        return self._screws[k].exp(t - t0, self._E) @ self._poses[k], xi.copy()

    def pose_error(self, t: float, T_wo: np.ndarray) -> np.ndarray:
        """log(T_des(t) T_wo⁻¹)^∨: the spatial twist that moves T_wo onto T_des in unit time."""
        T_des, _ = self.sample(t)
        return lie.log_se3(T_des @ lie.inv_pose(T_wo))


class WrenchGoal:
    """Desired along-axis force of the object on the environment, f*(t) [N], and its rate [N/s]."""

    def __init__(self, target_n: float, rate_n_per_s: float, f_start_n: float = 0.0):
        if not (math.isfinite(target_n) and math.isfinite(rate_n_per_s) and math.isfinite(f_start_n)):
            raise InvalidInputError("wrench goal values must be finite")
        self.target_n = float(target_n)
        self.rate = abs(float(rate_n_per_s))
        self.f_start_n = float(f_start_n)

    def sample(self, t: float) -> tuple[float, float]:
        """(f*(t), ḟ*(t)) [N, N/s]."""
        gap = self.target_n - self.f_start_n
        if self.rate == 0.0 or gap == 0.0:
            return self.target_n, 0.0
        t_end = abs(gap) / self.rate
        if t >= t_end:
            return self.target_n, 0.0
        sign = 1.0 if gap > 0.0 else -1.0
        return self.f_start_n + sign * self.rate * max(t, 0.0), sign * self.rate
