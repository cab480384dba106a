"""Inequality limits of the per-tick QP, predicted one tick Δt ahead (mechanics.md §4, I1–I6).

Row limits yield l ≤ G x ≤ u over the physics variables x (written once for numeric and symbolic
parameters, see :mod:`qproll.control.qp.rows`). ``soft`` limits (tactile, friction, force regulation) get ℓ1
slacks in the elastic fallback; the others never do.

The soft limits are discrete barriers: for a margin h ≥ 0 (e.g. μ_c λ_N − d·f) the row is
h(t + Δt) ≥ (1 − γΔt) h(t), i.e. Δt ḣ ≥ −γΔt h(t) with γ = ``P.barrier_rate``. Far from the boundary
the margin may shrink at most at the rate γ; a violated margin (h < 0) is asked to recover at the
bounded rate γ|h| rather than all at once within one tick (which made small violations — sensor noise
— infeasible and let the elastic fallback trade the motion away). With γΔt = 1 this is the plain
one-tick prediction h(t + Δt) ≥ 0.

Joint limits (I3) act on θ̇ only and are box bounds, computed in numpy (:class:`JointPositionLimit`,
:class:`JointVelocityLimit`, :class:`JointAccelerationLimit`).
"""

from __future__ import annotations

import math
from abc import ABC, abstractmethod

import numpy as np

from qproll.control.qp import rows
from qproll.control.qp.params import Params, Sizes

__all__ = [
    "FlexureRangeLimit",
    "FrictionPyramidLimit",
    "JointAccelerationLimit",
    "JointPositionLimit",
    "JointVelocityLimit",
    "Limit",
    "NormalForceLimit",
    "ObjectSurfaceLimit",
    "SensingCapLimit",
    "box_bounds",
    "default_limits",
]

INF = math.inf


class Limit(ABC):
    """Rows l ≤ G x ≤ u; ``row_names`` names each row for reports."""

    name: str = ""
    soft: bool = False

    def __init__(self, sizes: Sizes, finger_names: list[str]):
        self.sizes = sizes
        self.finger_names = finger_names

    @property
    @abstractmethod
    def n_rows(self) -> int: ...

    @property
    @abstractmethod
    def row_names(self) -> list[str]: ...

    @abstractmethod
    def rows(self, P: Params) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(G, l, u)."""

    def _empty(self, P: Params):
        m = self.n_rows
        return (
            rows.zeros(P, (m, self.sizes.nx)),
            np.full(m, -INF, dtype=P.flat.dtype),
            np.full(m, INF, dtype=P.flat.dtype),
        )


class PerFingerLimit(Limit):
    """A limit of one row per finger, named ``name[finger]``."""

    @property
    def n_rows(self):
        return self.sizes.n

    @property
    def row_names(self):
        return [f"{self.name}[{f}]" for f in self.finger_names]


class FrictionPyramidLimit(Limit):
    """I1: inscribed m-facet pyramid, shrunk to μ_c = (1 − margin) μ cos(π/m), as a barrier on the margin
    h = μ_c λ_N − d_j·f (module docstring):

    .. math::  Δt(d_j·\\dot f − (n·f)(d_j·\\dot n) − μ_c \\dot λ_N) ≤ γΔt (μ_c λ_N − d_j·f),
       \\quad d_j = \\cos(2πj/m) t_1 + \\sin(2πj/m) t_2

    The (n·f)(d_j·ṅ) term is the rotation of the tangent directions with the normal.
    """

    name, soft = "friction", True

    def __init__(self, sizes, finger_names):
        super().__init__(sizes, finger_names)
        m = sizes.facets
        self._cs = [(math.cos(2 * math.pi * j / m), math.sin(2 * math.pi * j / m)) for j in range(m)]

    @property
    def n_rows(self):
        return self.sizes.n * self.sizes.facets

    @property
    def row_names(self):
        return [f"friction[{f},facet{j}]" for f in self.finger_names for j in range(self.sizes.facets)]

    def rows(self, P):
        G, l, u = self._empty(P)
        dt, mu = P.dt[0], P.mu_c[0]
        k = P.barrier_rate[0] * dt
        m = self.sizes.facets
        for i in range(self.sizes.n):
            t1, t2 = P.B[i][:, 0], P.B[i][:, 1]
            nf = P.nrm[i] @ P.f[i]
            ndot = rows.normal_rate(P, i)
            lam_dot = rows.lambda_n_rate(P, i)[0]
            lam = rows.lambda_n(P, i)
            for j, (c, s) in enumerate(self._cs):
                d = c * t1 + s * t2
                r = i * m + j
                G[r] = dt * (rows.fdot_force(P, i, d[None, :])[0] - nf * (d @ ndot) - mu * lam_dot)
                u[r] = k * (mu * lam - d @ P.f[i])
        return G, l, u


class NormalForceLimit(PerFingerLimit):
    """I2: f_min ≤ λ_N + Δt λ̇_N ≤ f_max [N], as barriers on λ_N − f_min and f_max − λ_N."""

    name, soft = "normal_force", True

    def rows(self, P):
        G, l, u = self._empty(P)
        dt = P.dt[0]
        for i in range(self.sizes.n):
            G[i] = dt * rows.lambda_n_rate(P, i)[0]
            lam = rows.lambda_n(P, i)
            k = P.barrier_rate[0] * dt
            l[i] = k * (P.fn_bounds[0] - lam)
            u[i] = k * (P.fn_bounds[1] - lam)
        return G, l, u


class SensingCapLimit(PerFingerLimit):
    """I4: the contact stays on the sensed cap, a_f·ν + (Δt/r) a_fᵀ R_fᵀ C ω_rel ≥ cos(γ_max − margin)
    (as a barrier on a_f·ν − cos(γ_max − margin))."""

    name, soft = "sensing_cap", True

    def rows(self, P):
        G, l, u = self._empty(P)
        dt = P.dt[0]
        for i in range(self.sizes.n):
            a = P.axis_f[i]
            coef = ((a @ P.R_f[i].T) @ P.C[i]) * (dt / P.radius[i])
            G[i] = rows.omega_rel(P, i, coef[None, :])[0]
            l[i] = (P.barrier_rate[0] * dt) * (P.cos_cap[i] - a @ P.nu[i])
        return G, l, u


class ObjectSurfaceLimit(PerFingerLimit):
    """I5: the contact stays on the usable object surface, g + Δt ∇g·(R_oᵀ C ω_rel) ≥ 0 [m] (as a barrier
    on g)."""

    name, soft = "object_surface", True

    def rows(self, P):
        G, l, u = self._empty(P)
        dt = P.dt[0]
        for i in range(self.sizes.n):
            coef = (P.gradg_w[i] @ P.C[i]) * dt
            G[i] = rows.omega_rel(P, i, coef[None, :])[0]
            l[i] = -(P.barrier_rate[0] * dt) * P.g_surf[i]
        return G, l, u


class FlexureRangeLimit(Limit):
    """I6: |X + Δt J_l⁻¹(X) Ad_{T_f0w}(V_f − V_a)| ≤ X_max per component, V_a = J θ̇ [rad, m]."""

    name, soft = "flexure_range", False

    @property
    def n_rows(self):
        return 6 * self.sizes.n

    @property
    def row_names(self):
        comp = ("wx", "wy", "wz", "vx", "vy", "vz")
        return [f"flexure_range[{f},{c}]" for f in self.finger_names for c in comp]

    def rows(self, P):
        G, l, u = self._empty(P)
        s = self.sizes
        dt = P.dt[0]
        for i in range(s.n):
            r = slice(6 * i, 6 * i + 6)
            JA = P.JinvAd[i] * dt
            G[r, s.vf(i)] = JA
            G[r, s.dtheta] = -(JA @ P.J[6 * i : 6 * i + 6])
            l[r] = -P.X_max[i] - P.X[i]
            u[r] = P.X_max[i] - P.X[i]
        return G, l, u


def default_limits(sizes: Sizes, finger_names: list[str]) -> list[Limit]:
    """I1, I2, I4, I5, I6 (I3 is :func:`box_bounds`)."""
    return [
        FrictionPyramidLimit(sizes, finger_names),
        NormalForceLimit(sizes, finger_names),
        SensingCapLimit(sizes, finger_names),
        ObjectSurfaceLimit(sizes, finger_names),
        FlexureRangeLimit(sizes, finger_names),
    ]


# --- I3: joint limits as bounds on θ̇ ------------------------------------------------------------------


class JointPositionLimit:
    """θ_min ≤ θ + Δt θ̇ ≤ θ_max [rad], i.e. (θ_min − θ)/Δt ≤ θ̇ ≤ (θ_max − θ)/Δt."""

    name = "joint_position"

    def __init__(self, q_min: np.ndarray, q_max: np.ndarray, dt: float):
        self.q_min, self.q_max, self.dt = q_min.copy(), q_max.copy(), dt
        self.q_min.flags.writeable = False
        self.q_max.flags.writeable = False

    def bounds(self, q: np.ndarray, lb: np.ndarray, ub: np.ndarray) -> None:
        np.subtract(self.q_min, q, out=lb)
        lb /= self.dt
        np.subtract(self.q_max, q, out=ub)
        ub /= self.dt


class JointVelocityLimit:
    """|θ̇| ≤ θ̇_max [rad/s]."""

    name = "joint_velocity"

    def __init__(self, v_max: np.ndarray):
        self.v_max = v_max.copy()
        self.v_max.flags.writeable = False

    def bounds(self, lb: np.ndarray, ub: np.ndarray) -> None:
        np.maximum(lb, -self.v_max, out=lb)
        np.minimum(ub, self.v_max, out=ub)


class JointAccelerationLimit:
    """|θ̇ − θ̇_prev| ≤ a_max Δt against the previous command [rad/s]."""

    name = "joint_acceleration"

    def __init__(self, a_max: np.ndarray, dt: float):
        self.step = a_max * dt
        self.step.flags.writeable = False

    def bounds(self, dq_prev: np.ndarray, lb: np.ndarray, ub: np.ndarray) -> None:
        np.maximum(lb, dq_prev - self.step, out=lb)
        np.minimum(ub, dq_prev + self.step, out=ub)


def box_bounds(
    pos: JointPositionLimit,
    vel: JointVelocityLimit,
    acc: JointAccelerationLimit,
    q: np.ndarray,
    dq_prev: np.ndarray,
    lb: np.ndarray,
    ub: np.ndarray,
) -> bool:
    """Intersect I3 into ``lb``, ``ub``; returns False if the acceleration limit had to give way.

    Position and velocity limits take precedence: where the acceleration band misses them, it is dropped
    for that joint; where the position limit itself is out of velocity reach (the joint is already past
    its limit), the joint moves back at the velocity limit.
    """
    pos.bounds(q, lb, ub)
    vel.bounds(lb, ub)
    ok = True
    lo_a, hi_a = dq_prev - acc.step, dq_prev + acc.step
    lb_a, ub_a = np.maximum(lb, lo_a), np.minimum(ub, hi_a)
    bad = lb_a > ub_a
    if bad.any():
        ok = False
        lb_a[bad], ub_a[bad] = lb[bad], ub[bad]
    lb[:], ub[:] = lb_a, ub_a
    past = lb > ub  # past a position limit beyond velocity reach
    if past.any():
        back = np.where(ub[past] < 0.0, -vel.v_max[past], vel.v_max[past])
        lb[past] = back
        ub[past] = back
    return ok
