"""The per-task QP: tasks, limits, parameters, the preallocated hard/elastic/full problems, and the choice
of formulation at each tick.

:class:`QPProblem` is built once per task. Each tick the caller's sensing has filled the raw readings
(:meth:`QPProblem.tick_inputs`, views of :attr:`QPProblem.P`) and the caller sets the reference inputs
(:meth:`QPProblem.set_reference`); :meth:`QPProblem.assemble_tick` then gives the tick's QP:

* **fast**: the compiled assembly computes the physics, the condensation map and the condensed QP from the
  raw fields in one call;
* **slow**: where the compiled assembly is not available or not trusted at this tick (a non-finite or
  near-singular object matrix), the caller's reference mechanics
  (:func:`qproll.mechanics.rates.finger_terms` + :func:`~qproll.mechanics.rates.assemble`) fill P's physics
  fields and the numpy assembly builds the condensed QP — or, where Ω_f&o is near-singular (or the full
  form is asked for), the full formulation (decision variable x with E1–E6 as equalities).

The hard condensed QP (decision variable θ̇) is in :attr:`QPProblem.hard`, its elastic twin is filled on
demand (:attr:`QPProblem.elastic`), the full form is :attr:`QPProblem.full_qp`.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass

import numpy as np
from scipy.linalg import lapack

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
from qproll.control.sensing import TickInputs
from qproll.mechanics import lie
from qproll.mechanics.contact import tangent_basis
from qproll.mechanics.rates import FingerTerms, RateSystem
from qproll.mechanics.surfaces import Surface

__all__ = ["FORMULATIONS", "NEAR_SINGULAR_REL", "SIGMA_EVERY", "QPProblem", "TickQP"]

FORMULATIONS = ("condensed", "full")
# Ω_f&o counts as near-singular for the condensed form below this σ_min/σ_max; the full form is used.
NEAR_SINGULAR_REL = 1e-9
# σ_min of the condensed object matrix is evaluated every SIGMA_EVERY ticks on the compiled path (an SVD
# is a tenth of the tick; exact singularity is caught every tick by the non-finite check)
SIGMA_EVERY = 8


@dataclass
class TickQP:
    """The QP of one tick, as :meth:`QPProblem.assemble_tick` chose it.

    Attributes:
        qp: the hard QP (:attr:`QPProblem.hard`, decision variable θ̇; or :attr:`QPProblem.full_qp`, x).
        formulation: "condensed" or "full".
        sigma_min: σ_min of the object matrix (the compiled path's L, or Ω_f&o), the latest evaluated.
        note: why the slow path ran at this tick, if it was not asked for ("" otherwise).
    """

    qp: QPData
    formulation: str
    sigma_min: float
    note: str = ""

    @property
    def full(self) -> bool:
        return self.formulation == "full"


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
        formulation: str = "condensed",
    ):
        if formulation not in FORMULATIONS:
            raise ValueError(f"formulation must be one of {FORMULATIONS}, got {formulation!r}")
        self.formulation = formulation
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
        self.V_des = np.zeros(6)  # the desired object twist V_o* of the last tick [rad/s, m/s]
        self._last_compiled = False
        self._ticks = 0
        self._sigma, self._near_singular = math.nan, False

    # -- per tick -----------------------------------------------------------------------------------
    def tick_inputs(self) -> TickInputs:
        """The raw readings' fields of P as a :class:`~qproll.control.sensing.TickInputs` (views): sensing
        that writes there feeds the compiled assembly with nothing copied."""
        P = self.P
        return TickInputs(T_wa=P.T_wa, J=P.J, T_af=P.T_af, nu=P.nu, F_a=P.F_a, T_wo=P.T_wo)

    def set_reference(
        self,
        T_des: np.ndarray,
        V_ff: np.ndarray,
        kp: float,
        pose_age_s: float,
        V_pred: np.ndarray,
        Fdot_des: float,
    ) -> None:
        """The tick's reference inputs: desired pose and feedforward twist, pose gain [1/s], age of the
        vision pose [s], the object twist predicted at the last tick (to carry the pose over its age), and
        the desired rate of the along-axis wrench on the environment [N/s]. V_o* follows from them
        (:meth:`desired_twist`, or inside the compiled assembly)."""
        P = self.P
        P.T_des[:] = T_des
        P.V_ff[:] = V_ff
        P.kp[0] = kp
        P.pose_age[0] = pose_age_s
        P.V_pred[:] = V_pred
        P.Fdot_des[0] = Fdot_des
        P.Fdot_axis[:] = 0.0

    def desired_twist(self) -> np.ndarray:
        """V_o* = V_ff + k_p log(T_des T̂_wo⁻¹)^∨, T̂_wo = exp([V_pred] age) T_wo, from P's reference inputs
        (numpy; the compiled assembly evaluates the same formula) [rad/s, m/s]. Written to :attr:`V_des`."""
        P = self.P
        self.V_des[:] = P.V_ff
        if P.kp[0] > 0.0:
            T_wo = lie.exp_se3(P.V_pred * P.pose_age[0]) @ P.T_wo
            self.V_des += P.kp[0] * lie.log_se3(P.T_des @ lie.inv_pose(T_wo))
        return self.V_des

    def set_surface_fields(self, surface: Surface, p_w: np.ndarray) -> None:
        """S_o, g and R_wo∇g at the contact points ``p_w`` (n×3) [m], for a surface the compiled assembly
        does not evaluate itself (``sizes.surface == "given"``)."""
        P = self.P
        R_o, t_o = P.T_wo[:3, :3], P.T_wo[:3, 3]
        for i in range(self.sizes.n):
            q_o = R_o.T @ (p_w[i] - t_o)
            P.S_o[i] = R_o @ surface.shape_operator(q_o) @ R_o.T
            g, grad = surface.usable_margin(q_o)
            P.g_surf[i] = g
            P.gradg_w[i] = R_o @ grad

    def set_physics(self, terms: Sequence[FingerTerms], T_wf: np.ndarray, surface: Surface) -> None:
        """P's physics fields from the reference mechanics' per-finger terms at this tick (the slow path);
        ``T_wf`` (n×4×4) are the fingertip poses."""
        P = self.P
        R_o, t_o = P.T_wo[:3, :3], P.T_wo[:3, 3]
        for i, ft in enumerate(terms):
            P.K[i], P.W[i], P.C[i], P.S_o[i] = ft.K, ft.W, ft.C, ft.S_o
            P.p[i], P.nrm[i], P.f[i] = ft.p, ft.n, ft.f
            P.R_f[i] = T_wf[i, :3, :3]
            P.B[i] = tangent_basis(ft.n)
            # J_l⁻¹(X) Ad_{T_f0w} = K_spr⁻¹ Ad_{T_f0w}⁻ᵀ K_w (K_w = Ad_{T_f0w}ᵀ K_spr J_l⁻¹ Ad_{T_f0w})
            P.JinvAd[i] = np.linalg.solve(P.K_spr[i], np.linalg.solve(ft.Ad_f0w.T, ft.K))
            P.X[i] = ft.X
            g, grad = surface.usable_margin(R_o.T @ (ft.p - t_o))
            P.g_surf[i] = g
            P.gradg_w[i] = R_o @ grad

    def reset(self) -> None:
        """Start a run: the σ_min check runs at the first tick and nothing of the last run's is kept."""
        self._ticks = 0
        self._sigma, self._near_singular = math.nan, False

    @property
    def compiled(self) -> bool:
        """Whether the compiled assembly is in use (else every tick takes the reference path)."""
        return self.assembler is not self.reference_assembler

    def assemble_tick(
        self, q: np.ndarray, dq_prev: np.ndarray, reference_rates: Callable[[], RateSystem]
    ) -> TickQP:
        """The QP of this tick (module docstring), after sensing and :meth:`set_reference`.

        Args:
            q, dq_prev: measured joint positions and the previous commanded rates [rad, rad/s].
            reference_rates: called only on the slow path: fills P's physics fields from the reference
                mechanics at the sensed grasp and returns the rate system.

        Raises:
            QprollError, numpy.linalg.LinAlgError, ValueError: from ``reference_rates`` (the grasp model
                failed).
        """
        self._ticks += 1
        note = ""
        if self.compiled and self.formulation == "condensed":
            hard = self.assemble(None, q, dq_prev)  # V_o* goes to self.V_des
            # a singular or non-finite physics solve shows in L and, through M, in H and g
            ok = self.assembler.finite
            if ok and (self._ticks - 1) % SIGMA_EVERY == 0:
                # LAPACK's SVD called directly: the same routine numpy's svd calls, at half its cost
                _, sv, _, info = lapack.dgesdd(self.assembler.L, compute_uv=0)
                self._sigma = float(sv[-1])
                # an SVD that did not converge (info > 0) is not trusted: the reference path decides
                self._near_singular = info != 0 or bool(sv[-1] < NEAR_SINGULAR_REL * sv[0])
            if ok and not self._near_singular:
                return TickQP(hard, "condensed", self._sigma)
            note = "near-singular grasp: reference mechanics and the full QP"
        system = reference_rates()
        self.desired_twist()
        self.P.V_des[:] = self.V_des
        sv = np.linalg.svd(system.Omega_fo, compute_uv=False)
        sigma = float(sv[-1])
        full = self.formulation == "full" or sv[-1] < NEAR_SINGULAR_REL * sv[0]
        if not full:
            try:
                hard = self.assemble(system, q, dq_prev, reference=True)
            except np.linalg.LinAlgError:
                full = True
        if full:
            self.joint_bounds(q, dq_prev)
            return TickQP(self.assemble_full(system), "full", sigma, note)
        return TickQP(hard, "condensed", sigma, note)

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
            self.joint_bounds(q, dq_prev)
        return self.hard

    def joint_bounds(self, q: np.ndarray, dq_prev: np.ndarray) -> None:
        """Bounds on θ̇ from the joint position, velocity and acceleration limits into ``hard.lb/ub``
        (numpy; the compiled assembly computes the same bounds itself)."""
        self.P.q[:] = q
        self.P.dq_prev[:] = dq_prev
        lim = (self.joint_position, self.joint_velocity, self.joint_acceleration)
        self.acceleration_ok = box_bounds(*lim, q, dq_prev, self.hard.lb, self.hard.ub)

    def assemble_full(self, system: RateSystem) -> QPData:
        """The full formulation at this tick (after :meth:`joint_bounds` or :meth:`assemble`, whose joint
        bounds it takes)."""
        q = self.full_qp
        assembly.full(self.P, system, self.tasks, self.limits, q)
        q.lb[:] = -np.inf
        q.ub[:] = np.inf
        q.lb[: self.sizes.nq] = self.hard.lb
        q.ub[: self.sizes.nq] = self.hard.ub
        return q

    def predict(self, dtheta: np.ndarray) -> np.ndarray:
        """x = M θ̇ + m₀: every physics rate implied by the joint rates (a view, overwritten next call).

        Only after the numpy assembly: the compiled assembly keeps M's other rows to itself.
        """
        if self.assembler.computes_physics and self.assembler is not self.reference_assembler:
            if self._last_compiled:
                raise RuntimeError("predict() needs the numpy assembly; use qproll.control.qp.predict")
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
