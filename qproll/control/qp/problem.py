"""The per-task QP: tasks, limits, parameters, the preallocated hard/elastic/full problems.

:class:`QPProblem` is built once per task. Each tick the caller fills :attr:`QPProblem.P` (the
parameter views) and calls :meth:`QPProblem.assemble` with the mechanics' rate system; the hard condensed
QP (decision variable θ̇) is then in :attr:`QPProblem.hard`, its elastic twin is filled on demand, and the
full formulation (decision variable x with E1–E6 as equalities) is available for reference and for
near-singular grasps.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from qproll.control.qp import assembly
from qproll.control.qp.data import Layout, QPData
from qproll.control.qp.elastic import ElasticProblem
from qproll.control.qp.limits import (
    JointAccelerationLimit,
    JointPositionLimit,
    JointVelocityLimit,
    Limit,
    box_bounds,
    default_limits,
)
from qproll.control.qp.params import ParamLayout, Sizes
from qproll.control.qp.tasks import Task, default_tasks
from qproll.mechanics.rates import RateSystem

__all__ = ["QPProblem"]


class NumpyAssembler:
    """The reference assembly: :func:`qproll.control.qp.assembly.condensed` on float parameters."""

    name = "numpy"
    computes_physics = False  # needs P's physics fields and the condensation map from the mechanics

    def __init__(self, tasks: list[Task], limits: list[Limit]):
        self.tasks, self.limits = tasks, limits

    def __call__(self, P, qp: QPData) -> None:
        H, g, C, l, u = assembly.condensed(P, self.tasks, self.limits)
        qp.H[:] = H
        qp.g[:] = g
        qp.C[:] = C
        qp.l[:] = l
        qp.u[:] = u


class QPProblem:
    """Everything the controller's QP needs, allocated once.

    Args:
        sizes: structure (fingers, joints, object dofs, facets).
        finger_names: for row names.
        q_min, q_max: joint position limits (already shrunk by any margin) [rad].
        v_max, a_max: joint velocity and acceleration limits [rad/s, rad/s²].
        dt: control period Δt [s].
        tasks, limits: the objective terms and row limits (default: all of them).
    """

    def __init__(
        self,
        sizes: Sizes,
        finger_names: Sequence[str],
        q_min: np.ndarray,
        q_max: np.ndarray,
        v_max: np.ndarray,
        a_max: np.ndarray,
        dt: float,
        tasks: list[Task] | None = None,
        limits: list[Limit] | None = None,
    ):
        self.sizes = sizes
        self.finger_names = list(finger_names)
        self.param_layout = ParamLayout(sizes)
        self.P = self.param_layout.numeric()
        self.P.dt[0] = dt
        assembly.init_condensation_map(self.P)
        self.tasks = default_tasks(sizes) if tasks is None else tasks
        self.limits = default_limits(sizes, self.finger_names) if limits is None else limits
        blocks, names, soft, r = [], [], [], 0
        for lim in self.limits:
            blocks.append((lim.name, r, r + lim.n_rows))
            names += lim.row_names
            if lim.soft:
                soft += range(r, r + lim.n_rows)
            r += lim.n_rows
        self.row_names = names
        self.n_in = r
        nq = sizes.nq
        self.hard = QPData(nq, 0, r, Layout(variables=[("dtheta", 0, nq)], ineq_rows=blocks))
        self.elastic = ElasticProblem(self.hard, np.array(soft, dtype=np.intp), names)
        full_layout = Layout(
            variables=sizes.variable_blocks(),
            eq_rows=[
                ("rate_equations", 0, 6 * sizes.n + 6),
                ("flexure_rate", 6 * sizes.n + 6, 12 * sizes.n + 6),
            ],
            ineq_rows=blocks,
        )
        self.full_qp = QPData(sizes.nx, 12 * sizes.n + 6, r, full_layout)
        self.joint_position = JointPositionLimit(q_min, q_max, dt)
        self.joint_velocity = JointVelocityLimit(np.broadcast_to(v_max, (nq,)).astype(float))
        self.joint_acceleration = JointAccelerationLimit(np.broadcast_to(a_max, (nq,)).astype(float), dt)
        self.P.q_lo[:], self.P.q_hi[:] = q_min, q_max
        self.P.v_max[:] = self.joint_velocity.v_max
        self.P.a_max[:] = a_max
        self.reference_assembler = NumpyAssembler(self.tasks, self.limits)
        self.assembler: NumpyAssembler | object = self.reference_assembler
        self.x_pred = np.zeros(sizes.nx)
        self.acceleration_ok = True
        self.last_qp: QPData = self.hard  # the QP solved at the last tick (hard, elastic or full)
        self.x_prev = np.full(nq, np.nan)  # its solution's joint rates (NaN until a tick succeeded)
        self._last_compiled = False

    def set_joint_limits(self, q_min: np.ndarray, q_max: np.ndarray) -> None:
        """Change the joint position limits [rad] (both assemblies)."""
        self.joint_position = JointPositionLimit(q_min, q_max, self.dt)
        self.P.q_lo[:], self.P.q_hi[:] = q_min, q_max

    @property
    def dt(self) -> float:
        return float(self.P.dt[0])

    def assemble(
        self, system: RateSystem | None, q: np.ndarray, dq_prev: np.ndarray, reference: bool = False
    ) -> QPData:
        """Hard condensed QP and joint bounds at this tick (parameters already set).

        With the compiled assembler (and not ``reference``) the raw fields of P suffice and ``system``
        is unused; the numpy reference needs the mechanics' ``system`` and P's physics fields.
        """
        asm = self.reference_assembler if reference else self.assembler
        self._last_compiled = asm.computes_physics
        if not asm.computes_physics:
            if system is None:
                raise ValueError("the numpy assembly needs the rate system")
            assembly.condensation_map(self.P, system)
        self.P.q[:] = q
        self.P.dq_prev[:] = dq_prev
        asm(self.P, self.hard)
        if asm.computes_physics:
            self.acceleration_ok = asm.conflicts[0] == 0.0
        else:
            lim = (self.joint_position, self.joint_velocity, self.joint_acceleration)
            self.acceleration_ok = box_bounds(*lim, q, dq_prev, self.hard.lb, self.hard.ub)
        return self.hard

    def assemble_full(self, system: RateSystem) -> QPData:
        """The full formulation at this tick (call after :meth:`assemble`, whose joint bounds it reuses)."""
        q = self.full_qp
        assembly.full(self.P, system, self.tasks, self.limits, q)
        q.lb[:] = -np.inf
        q.ub[:] = np.inf
        q.lb[: self.sizes.nq] = self.hard.lb
        q.ub[: self.sizes.nq] = self.hard.ub
        return q

    def predict_object(self, dtheta: np.ndarray) -> np.ndarray:
        """(ζ, λ̇) = M θ̇ + m₀ restricted to the object rows (available on both assembly paths)."""
        s = self.sizes
        rows = slice(s.zeta.start, s.zeta.start + 6)
        return self.P.Mmap[rows] @ dtheta + self.P.m0[rows]

    def predict(self, dtheta: np.ndarray) -> np.ndarray:
        """x = M θ̇ + m₀: every physics rate implied by the joint rates (a view, overwritten next call).

        Only after the numpy assembly: the compiled assembly keeps M's other rows to itself.
        """
        if self.assembler.computes_physics and self.assembler is not self.reference_assembler:
            if self._last_compiled:
                raise RuntimeError("predict() needs the numpy assembly; use predict_object()")
        np.matmul(self.P.Mmap, dtheta, out=self.x_pred)
        self.x_pred += self.P.m0
        return self.x_pred

    @property
    def layout(self) -> Layout:
        """Variable and row layout of the hard condensed QP."""
        return self.hard.layout

    def to_qpsolvers(self):
        """The QP solved at the last tick as a :class:`qpsolvers.Problem` (P, q, G, h, A, b, lb, ub)."""
        return self.last_qp.to_qpsolvers()

    def layout_dict(self) -> dict[str, np.ndarray]:
        """Variable/row layout of the hard QP, npz-compatible, with per-row names."""
        d = self.hard.layout.to_dict()
        d["row_names"] = np.array(self.row_names, dtype=str)
        d["soft_rows"] = self.elastic.soft.copy()
        return d
