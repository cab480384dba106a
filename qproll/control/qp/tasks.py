"""Objective terms of the per-tick QP: each a weighted least-squares residual w‖A x − b‖² over the physics
variables x (mechanics.md §4). Weights and gains are read from the parameter vector (``P.w``, ``P.gain``),
so they are the task file's values.

The rows are written once for numeric and symbolic parameters (see :mod:`qproll.control.qp.rows`).
"""

from __future__ import annotations

from abc import ABC, abstractmethod

import numpy as np

from qproll.control.qp import rows
from qproll.control.qp.params import Params, Sizes

__all__ = [
    "ContactCentringTask",
    "GripForceTask",
    "JointRateRegularizer",
    "ObjectTwistTask",
    "Task",
    "WrenchRateTask",
    "default_tasks",
]

# indices into P.w
W_OBJECT, W_WRENCH, W_JOINT, W_GRIP, W_CENTRING = range(5)


class Task(ABC):
    """A residual A x − b with weight ``P.w[weight_index]``."""

    name: str = ""
    weight_index: int = 0

    def __init__(self, sizes: Sizes):
        self.sizes = sizes

    @property
    @abstractmethod
    def n_rows(self) -> int: ...

    @abstractmethod
    def residual(self, P: Params) -> tuple[np.ndarray, np.ndarray]:
        """(A, b): the residual is A x − b."""

    def weight(self, P: Params):
        return P.w[self.weight_index]


class ObjectTwistTask(Task):
    """Track the desired object twist: ‖Sζ − V_o*‖², V_o* = V_ff + K_p log(T_des T_wo⁻¹)^∨ [rad/s, m/s]."""

    name, weight_index = "object_twist", W_OBJECT

    @property
    def n_rows(self) -> int:
        return 6

    def residual(self, P):
        A = rows.zeros(P, (6, self.sizes.nx))
        A[:, self.sizes.zeta] = P.S
        return A, P.V_des.copy()


class WrenchRateTask(Task):
    """Track the desired rate of the along-axis wrench on the environment:
    ‖e·(−Ḟ_ext) − Ḟ*‖², Ḟ_ext = Nλ̇ + Ḟ_axis (mechanics.md §5) [N/s]. Only with an environment joint."""

    name, weight_index = "wrench_rate", W_WRENCH

    @property
    def n_rows(self) -> int:
        return 1

    def residual(self, P):
        A = rows.zeros(P, (1, self.sizes.nx))
        A[0, self.sizes.lamdot] = -(P.e_axis @ P.N)
        b = P.Fdot_des + P.e_axis @ P.Fdot_axis
        return A, b


class JointRateRegularizer(Task):
    """ρ‖θ̇‖²: picks the least joint motion among equally good ones [rad/s]."""

    name, weight_index = "joint_rate", W_JOINT

    @property
    def n_rows(self) -> int:
        return self.sizes.nq

    def residual(self, P):
        nq = self.sizes.nq
        A = rows.zeros(P, (nq, self.sizes.nx))
        for j in range(nq):
            A[j, j] = 1.0
        return A, rows.zeros(P, (nq,))


class GripForceTask(Task):
    """Regulate each normal force to its target: ‖λ̇_N,i − k_f(λ*_i − λ_N,i)‖² [N/s]."""

    name, weight_index = "grip_force", W_GRIP

    @property
    def n_rows(self) -> int:
        return self.sizes.n

    def residual(self, P):
        n = self.sizes.n
        A = rows.zeros(P, (n, self.sizes.nx))
        b = rows.zeros(P, (n,))
        for i in range(n):
            A[i] = rows.lambda_n_rate(P, i)[0]
            b[i] = P.gain[0] * (P.f_target[i] - rows.lambda_n(P, i))
        return A, b


class ContactCentringTask(Task):
    """Move each contact towards its target on the dome: ‖ν̇_i − k_c (I − ννᵀ)(ν*_i − ν_i)‖² with
    ν̇ = R_fᵀ C ω_rel / r (mechanics.md §4, I4) [1/s]."""

    name, weight_index = "contact_centring", W_CENTRING

    @property
    def n_rows(self) -> int:
        return 3 * self.sizes.n

    def residual(self, P):
        n = self.sizes.n
        A = rows.zeros(P, (3 * n, self.sizes.nx))
        b = rows.zeros(P, (3 * n,))
        for i in range(n):
            coef = (P.R_f[i].T @ P.C[i]) * (1.0 / P.radius[i])
            A[3 * i : 3 * i + 3] = rows.omega_rel(P, i, coef)
            nu = P.nu[i]
            e = P.nu_target[i] - nu
            b[3 * i : 3 * i + 3] = P.gain[1] * (e - nu * (nu @ e))
        return A, b


def default_tasks(sizes: Sizes) -> list[Task]:
    """The controller's objective: object twist, wrench rate (with a joint), joint rates, grip, centring."""
    out: list[Task] = [ObjectTwistTask(sizes)]
    if sizes.k < 6:
        out.append(WrenchRateTask(sizes))
    out += [JointRateRegularizer(sizes), GripForceTask(sizes), ContactCentringTask(sizes)]
    return out
