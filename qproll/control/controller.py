"""Controllers behind one interface: ``reset(obs)``, ``step(obs) → Command``, ``last_info``.

* :class:`QPController`: qproll's controller. Per tick: sensing → grasp state → rate equations → one QP in
  the joint rates (tasks and limits of :mod:`qproll.control.qp`) → elastic fallback if infeasible → safe hold if
  that fails → ruckig smoothing → joint targets (commanded rates integrated to positions, as in the
  paper).
* :class:`FeedforwardController`: the paper's controller as a baseline, θ̇ = (Π Ω_a J)⁺ (V_o* + Π β_ext)
  (min-norm Ω inversion, :func:`qproll.mechanics.rates.feedforward`), open loop (V_o* = V_ff) or with its pose
  feedback (V_o* = V_ff + K_p log(T_des T_wo⁻¹)).

Feedback (docs/controller.md): the object pose error from vision, the external-wrench error and the grip
force and contact location errors from tactile sensing, each with its gain from the task file.
"""

from __future__ import annotations

import atexit
import math
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from qproll.control.anchor import PoseAnchor
from qproll.control.kinematics import HandKinematics
from qproll.control.plant import Command, CommandMode, Observation
from qproll.control.qp.data import QPData, QPStatus, SolveResult
from qproll.control.qp.elastic import ElasticProblem
from qproll.control.qp.params import Sizes
from qproll.control.qp.problem import QPProblem
from qproll.control.qp.solvers import make_backend
from qproll.control.qp.tasks import W_CENTRING, W_GRIP, W_JOINT, W_OBJECT, W_WRENCH
from qproll.control.sensing import GraspSensing
from qproll.control.smoothing import CommandSmoother
from qproll.control.trajectory import DesiredMotion, WrenchGoal
from qproll.mechanics import lie, rates
from qproll.mechanics.contact import tangent_basis
from qproll.mechanics.errors import QprollError
from qproll.mechanics.grasp import GRAVITY_W
from qproll.mechanics.surfaces import Cylinder, Sphere
from qproll.mechanics_fast import RateSystemBuilder
from qproll.task.schema import TaskConfig

__all__ = ["FeedforwardController", "QPController", "TickInfo", "make_controller"]

# Ω_f&o counts as near-singular for the condensed form below this σ_min/σ_max; the full form is used.
NEAR_SINGULAR_REL = 1e-9
# γ of the soft limits' discrete barriers [1/s] (qproll.control.qp.limits): a violated friction, normal-force,
# cap or surface margin is recovered at γ|h| instead of within one tick
BARRIER_RATE_PER_S = 20.0
# σ_min of the condensed object matrix is evaluated every SIGMA_EVERY ticks on the compiled path (an SVD
# is a tenth of the tick; exact singularity is caught every tick by the non-finite check)
SIGMA_EVERY = 8


@dataclass
class TickInfo:
    """What one tick did (for logs and tests).

    Attributes:
        status: outcome (:class:`~qproll.control.qp.data.QPStatus`).
        relaxed_row_names: rows the elastic solve relaxed; relaxed_rows: their number.
        solve_time_s: solver wall time [s]; phases_s: wall time of each phase of the tick [s].
        V_o_des: object twist aimed for (feedforward + feedback); V_o_pred: predicted by the model for the
            commanded joint rates [rad/s, m/s].
        normal_force_n: predicted normal force per finger at t + Δt [N].
        friction_margin: predicted min over facets of μ_c λ_N − d·f per finger at t + Δt [N].
        cap_margin: predicted a_f·ν − cos(γ_max − margin) per finger at t + Δt [1].
        sigma_min: σ_min(Ω_f&o) at this tick.
        hold_reasons, notes: why the tick held; readings replaced by older ones.
        formulation: "condensed", "full", "feedforward" or "hold".
    """

    status: QPStatus
    relaxed_row_names: tuple[str, ...] = ()
    relaxed_rows: int = 0
    solve_time_s: float = 0.0
    phases_s: dict[str, float] = field(default_factory=dict)
    V_o_des: np.ndarray = field(default_factory=lambda: np.zeros(6))
    V_o_pred: np.ndarray = field(default_factory=lambda: np.zeros(6))
    normal_force_n: np.ndarray = field(default_factory=lambda: np.zeros(0))
    friction_margin: np.ndarray = field(default_factory=lambda: np.zeros(0))
    cap_margin: np.ndarray = field(default_factory=lambda: np.zeros(0))
    sigma_min: float = math.nan
    hold_reasons: tuple[str, ...] = ()
    notes: tuple[str, ...] = ()
    formulation: str = ""
    solver: str = ""


class _Base:
    """Shared parts: sensing, desired motion, feedback references, smoothing and the safe hold."""

    def __init__(self, task: TaskConfig, kinematics: HandKinematics):
        self.task = task
        self.kin = kinematics
        self.dt = 1.0 / task.loop.rate_hz
        self.sensing = GraspSensing(task, kinematics)
        self.n = self.sensing.n
        jl = task.hand.joint_limits
        self.q_min, self.q_max = kinematics.position_limits(jl.position_margin_rad)
        nq = kinematics.nq
        self.v_max = np.full(nq, jl.max_velocity_rad_s)
        self.a_max = np.full(nq, jl.max_acceleration_rad_s2)
        self.smoother = CommandSmoother(
            self.dt, self.v_max, self.a_max, jl.max_jerk_rad_s3, self.q_min, self.q_max
        )
        self.smoothing = task.controller.smoothing
        env = self.sensing.env
        self.joint_axis = env.S[:, 0].copy() if env.kind in ("hinge", "screw") else None
        # tracked environment-wrench component: the force along the joint axis
        self.e_axis = np.zeros(6)
        if env.k < 6:
            self.e_axis[3:] = env.axis_w
        self.wrench_goal_given = "wrench" in task.motion.model_fields_set
        self.gains = task.controller.gains
        self.motion: DesiredMotion | None = None
        self.anchor = PoseAnchor()
        self.wrench_goal: WrenchGoal | None = None
        self.t0 = 0.0
        self.seq = 0
        self.last_info: TickInfo | None = None
        self.dq_cmd = np.zeros(nq)
        self.predict_pose = True
        self._V_pred = np.zeros(6)  # object twist the model predicted at the last tick
        self._t_now = 0.0
        # the rate equations of the slow paths (reference assembly, full form, near-singular ticks), compiled
        # once per controller; its outputs are views of reused buffers, valid until the next build
        s = self.sensing
        self.rates = RateSystemBuilder(self.n, env.kind)
        self.rates.set_constants(
            s.surface, kinematics.T_af0, s.K_spr, s.fingertips, s.mass_kg, s.com_o, GRAVITY_W, env
        )

    def rate_system(self) -> tuple[list[rates.FingerTerms], rates.RateSystem]:
        """(terms, system) of the rate equations at the last sensed state (the builder's buffers: valid until
        the next call)."""
        s = self.sensing
        s.derive()
        return self.rates.build_arrays(s.T_wo, self.kin.T_wa, s.T_wf, s.p_w, s.n_w, s.F_w)

    # -- references -------------------------------------------------------------------------------
    def reset(self, obs: Observation) -> None:
        """Start a run at this observation: desired motion from the observed object pose, command state at
        the measured joint positions."""
        self.sensing.reset()
        sensed = self.sensing.update(obs)
        if len(sensed.hold_reasons) > len(sensed.lost_contact):
            raise QprollError("cannot start: " + "; ".join(sensed.hold_reasons))
        # A finger without a usable first tactile frame (a dropout) does not stop the start: the ticks
        # hold until its frames come.
        self.t0 = obs.t
        if sensed.lost_contact:  # the anchor poses were not updated: do it for the start state
            self.kin.update(obs.joints.q)
        s = self.sensing
        self.motion = DesiredMotion(
            self.task.motion, self.anchor.reset(s.T_wo, s.t_pose, obs.t), self.joint_axis
        )
        w = self.task.motion.wrench
        self.wrench_goal = WrenchGoal(w.target_n, w.rate_n_per_s, self.axis_force())
        self.smoother.reset(obs.joints.q)
        self.dq_cmd[:] = 0.0
        self.seq = 0
        self.last_info = None

    def update_anchor(self, t: float) -> None:
        """Re-anchor the desired motion on the mean of the vision frames so far (:mod:`qproll.control.anchor`)
        while fewer than its N frames are in; ``t`` is the observation time [s]."""
        a, s = self.anchor, self.sensing
        if not a.active:
            return
        a.advance(self._V_pred, t)
        if s.t_pose > a.t_frame:
            T0 = a.add(s.T_wo, s.t_pose, self._V_pred)
            self.motion = DesiredMotion(self.task.motion, T0, self.joint_axis)

    def axis_force(self) -> float:
        """Measured e·(−F_ext) = e·(ΣF_i + F_g) [N]: the along-axis force on the environment."""
        s = self.sensing
        return float(self.e_axis[3:] @ (s.total_force() + s.mass_kg * GRAVITY_W))

    def pose_feedback_inputs(self, t: float, pose_fresh: bool) -> tuple[np.ndarray, np.ndarray, float, float]:
        """(T_des, V_ff, k_p, age) for the desired twist; k_p = 0 without a fresh pose or feedback."""
        assert self.motion is not None
        T_des, V_ff = self.motion.sample(t)
        kp = self.gains.pose_kp_per_s if (pose_fresh and self._pose_feedback) else 0.0
        age = self.sensing.pose_age(self._t_now) if self.predict_pose else 0.0
        return T_des, V_ff, kp, age

    def desired_twist(self, t: float, pose_fresh: bool, out: np.ndarray) -> None:
        """V_o* = V_ff + K_p log(T_des T_wo⁻¹)^∨ (feedback only with a fresh pose) [rad/s, m/s].

        T_wo is the vision pose carried forward over its age (capture to now) with the object twist the
        model predicted at the last tick, T_wo ≈ exp([V̂_o] age) T_wo,meas: without it the pose feedback
        chases a pose that is a latency old and the object runs ahead by ≈ V·latency.
        """
        T_des, V_ff, kp, age = self.pose_feedback_inputs(t, pose_fresh)
        out[:] = V_ff
        if kp > 0.0:
            T_wo = lie.exp_se3(self._V_pred * age) @ self.sensing.T_wo
            out += kp * lie.log_se3(T_des @ lie.inv_pose(T_wo))

    _pose_feedback = True

    def desired_wrench_rate(self, t: float) -> float:
        """Ḟ* = ḟ_des + k (f_des − f_meas) with a wrench goal, else 0 (keep the present wrench) [N/s]."""
        if not self.wrench_goal_given or self.wrench_goal is None:
            return 0.0
        f_des, fdot = self.wrench_goal.sample(t)
        return fdot + self.gains.wrench_k_per_s * (f_des - self.axis_force())

    # -- output -----------------------------------------------------------------------------------
    def _command(self, obs: Observation, dtheta: np.ndarray, info: TickInfo, t_start: float) -> Command:
        t1 = time.perf_counter()
        notes: list[str] = []
        if self.smoothing:
            ok = self.smoother.step(dtheta)
        else:
            self.smoother.dq[:] = np.clip(dtheta, -self.v_max, self.v_max)
            self.smoother.q[:] = np.clip(self.smoother.q + self.dt * self.smoother.dq, self.q_min, self.q_max)
            ok = True
        notes += self.smoother.interventions
        mode = CommandMode.TRACK
        if not ok:
            info.status = QPStatus.SAFE_HOLD
            info.hold_reasons = (*info.hold_reasons, *self.smoother.interventions)
            mode = CommandMode.HOLD
        self.dq_cmd[:] = self.smoother.dq
        info.phases_s["smooth"] = time.perf_counter() - t1
        info.phases_s["total"] = time.perf_counter() - t_start
        self.seq += 1
        self.last_info = info
        return Command(obs.t, self.smoother.q.copy(), self.smoother.dq.copy(), mode, self.seq, notes)

    def _hold(
        self, obs: Observation, reasons: list[str], t_start: float, info: TickInfo | None = None
    ) -> Command:
        """The safe action: joint rates ramp to zero within the limits, positions stop."""
        if info is None:
            info = TickInfo(QPStatus.SAFE_HOLD)
        info.status = QPStatus.SAFE_HOLD
        info.hold_reasons = tuple(reasons)
        info.formulation = info.formulation or "hold"
        self._V_pred[:] = 0.0
        t1 = time.perf_counter()
        self.smoother.hold()
        self.dq_cmd[:] = self.smoother.dq
        info.phases_s["smooth"] = time.perf_counter() - t1
        info.phases_s["total"] = time.perf_counter() - t_start
        self.seq += 1
        self.last_info = info
        return Command(
            obs.t, self.smoother.q.copy(), self.smoother.dq.copy(), CommandMode.HOLD, self.seq, list(reasons)
        )


class QPController(_Base):
    """qproll's per-tick QP controller (module docstring).

    Args:
        task: the task.
        kinematics: the hand model in the plant's joint order.
        solver: backend name (default: the task's ``controller.solver.name``).
        assembly: "numpy" (reference), "compiled" or "auto" (default: the task's ``controller.assembly``).
        formulation: "condensed" (QP in θ̇; the full form only near singular grasps) or "full" (always).
    """

    def __init__(
        self,
        task: TaskConfig,
        kinematics: HandKinematics,
        solver: str | None = None,
        assembly: str | None = None,
        formulation: str = "condensed",
    ):
        super().__init__(task, kinematics)
        cfg = task.controller
        env = self.sensing.env
        self.sizes = Sizes(
            self.n, kinematics.nq, env.k, cfg.friction.facets, _surface_kind(self.sensing.surface)
        )
        self.problem = QPProblem(
            self.sizes, self.sensing.finger_names, self.q_min, self.q_max, self.v_max, self.a_max, self.dt
        )
        self._set_constants()
        # the readings land in the parameter vector directly (nothing copied per tick)
        P = self.problem.P
        self.sensing.bind(P.T_af, P.nu, P.F_a, P.T_wo)
        kinematics.bind(P.T_wa, P.J)
        name = solver or cfg.solver.name
        self.solver_name = name
        self._mk = lambda: make_backend(name, cfg.solver.tolerance, cfg.solver.time_limit_s)
        self.backend = self._mk()
        self.elastic_backend = self._mk()
        self._full_backend = None
        self._full_elastic = None
        self.formulation = formulation
        self.assembly = assembly or cfg.assembly
        self.assembly_note = ""
        if self.assembly in ("auto", "compiled"):
            from qproll.control.qp import codegen

            assembler, self.assembly_note = codegen.make_assembler(
                self.problem, required=self.assembly == "compiled"
            )
            if assembler is not None:
                self.problem.assembler = assembler
        self._recorder: _QPRecorder | None = None
        self._V_des = np.zeros(6)
        self._sigma, self._near_singular = math.nan, False
        lay = self.problem.hard.layout
        self._rows_friction, self._rows_normal = lay.ineq("friction"), lay.ineq("normal_force")
        self._rows_cap = lay.ineq("sensing_cap")

    # -- constants -------------------------------------------------------------------------------
    def _set_constants(self) -> None:
        P, cfg, fingers = self.problem.P, self.task.controller, self.task.hand.fingers
        w = cfg.weights
        P.w[W_OBJECT], P.w[W_WRENCH], P.w[W_JOINT] = w.object_twist, w.wrench_rate, w.joint_rate
        P.w[W_GRIP], P.w[W_CENTRING] = w.grip_force, w.contact_centring
        P.gain[:] = (cfg.gains.grip_force_k_per_s, cfg.gains.centring_k_per_s)
        m = cfg.friction.facets
        P.mu_c[0] = (1.0 - cfg.friction.margin) * cfg.friction.mu * math.cos(math.pi / m)
        P.barrier_rate[0] = BARRIER_RATE_PER_S
        P.fn_bounds[:] = (cfg.normal_force.min_n, cfg.normal_force.max_n)
        P.f_target[:] = cfg.normal_force.target_n
        for i, f in enumerate(fingers):
            P.cos_cap[i] = math.cos(max(f.fingertip.cap_half_angle_rad - cfg.cap_margin_rad, 0.0))
            P.axis_f[i] = f.fingertip.dome_axis
            P.nu_target[i] = f.fingertip.dome_axis
            P.radius[i] = f.fingertip.radius_m
            P.X_max[i, :3] = f.flexure.max_rotation_rad
            P.X_max[i, 3:] = f.flexure.max_translation_m
        env = self.sensing.env
        P.S[:] = env.S
        P.N[:] = env.N
        P.e_axis[:] = self.e_axis
        s = self.sensing
        P.K_spr[:] = s.K_spr
        P.T_af0[:] = self.kin.T_af0
        P.mg[:] = s.mass_kg * GRAVITY_W
        P.com_o[:] = s.com_o
        surf = s.surface
        if isinstance(surf, Cylinder):
            P.surf[:] = (surf.radius_m, surf.z_min_m, surf.z_max_m)
        elif isinstance(surf, Sphere):
            P.surf[:] = (surf.radius_m, 0.0, 0.0)

    # -- recording -------------------------------------------------------------------------------
    def record_qp(self, path: str | Path | None) -> None:
        """Record every tick's hard QP (and its solution) to ``path`` (one npz, written when the run
        ends, at exit, or by :meth:`close`); ``None`` stops recording and writes what was recorded."""
        if self._recorder is not None:
            self._recorder.flush()
            self._recorder = None
        if path is not None:
            self._recorder = _QPRecorder(Path(path), self.problem)

    def close(self) -> None:
        if self._recorder is not None:
            self._recorder.flush()

    # -- the tick -----------------------------------------------------------------------------------
    def _fill_raw(self, t: float, pose_fresh: bool) -> None:
        """The raw fields of P (what the compiled assembly reads) and the desired rates."""
        P, s = self.problem.P, self.sensing  # T_wa, J, T_af, ν, F^a, T_wo are bound to P (see __init__)
        if self.sizes.surface == "given":
            s.derive()
            R_o, t_o = s.T_wo[:3, :3], s.T_wo[:3, 3]
            for i in range(self.n):
                q_o = R_o.T @ (s.p_w[i] - t_o)
                P.S_o[i] = R_o @ s.surface.shape_operator(q_o) @ R_o.T
                g, grad = s.surface.usable_margin(q_o)
                P.g_surf[i] = g
                P.gradg_w[i] = R_o @ grad
        T_des, V_ff, kp, age = self.pose_feedback_inputs(t, pose_fresh)
        P.T_des[:] = T_des
        P.V_ff[:] = V_ff
        P.kp[0] = kp
        P.pose_age[0] = age
        P.V_pred[:] = self._V_pred
        P.Fdot_des[0] = self.desired_wrench_rate(t)
        P.Fdot_axis[:] = 0.0

    def _fill_params(self, terms: list[rates.FingerTerms], t: float, pose_fresh: bool) -> None:
        """All fields of P for the numpy reference: raw fields, then the physics from the mechanics."""
        self._fill_raw(t, pose_fresh)
        P, s = self.problem.P, self.sensing
        self.desired_twist(t, pose_fresh, self._V_des)
        P.V_des[:] = self._V_des
        R_o, t_o = s.T_wo[:3, :3], s.T_wo[:3, 3]
        for i, ft in enumerate(terms):
            P.K[i], P.W[i], P.C[i], P.S_o[i] = ft.K, ft.W, ft.C, ft.S_o
            P.p[i], P.nrm[i], P.f[i] = ft.p, ft.n, ft.f
            P.R_f[i] = s.T_wf[i, :3, :3]
            P.B[i] = tangent_basis(ft.n)
            # J_l⁻¹(X) Ad_{T_f0w} = K_spr⁻¹ Ad_{T_f0w}⁻ᵀ K_w (K_w = Ad_{T_f0w}ᵀ K_spr J_l⁻¹ Ad_{T_f0w})
            P.JinvAd[i] = np.linalg.solve(s.K_spr[i], np.linalg.solve(ft.Ad_f0w.T, ft.K))
            P.X[i] = ft.X
            g, grad = s.surface.usable_margin(R_o.T @ (ft.p - t_o))
            P.g_surf[i] = g
            P.gradg_w[i] = R_o @ grad

    def step(self, obs: Observation) -> Command:
        t_start = time.perf_counter()
        info = TickInfo(QPStatus.OPTIMAL, solver=self.solver_name)
        self._t_now = obs.t
        sensed = self.sensing.update(obs)
        self.update_anchor(obs.t)
        info.notes = tuple(sensed.notes)
        if self.seq == 0:
            info.notes = (*(n for n in (self.assembly_note, self.rates.note) if n), *info.notes)
        if not sensed.ok:
            return self._hold(obs, sensed.hold_reasons, t_start, info)
        t = obs.t - self.t0
        q = self.sensing.kin.q
        fast = (
            self.problem.assembler is not self.problem.reference_assembler and self.formulation == "condensed"
        )
        use_full = False
        if fast:
            self._fill_raw(t, sensed.pose_fresh)
            hard = self.problem.assemble(None, q, self.dq_cmd)
            L = self.problem.assembler.L
            self._V_des[:] = self.problem.assembler.V_des
            # a singular or non-finite physics solve shows in L and, through M, in H and g
            ok = math.isfinite(L.sum() + hard.H.sum() + hard.g.sum())
            if ok and self.seq % SIGMA_EVERY == 0:
                sv = np.linalg.svd(L, compute_uv=False)
                self._sigma = float(sv[-1])
                self._near_singular = sv[-1] < NEAR_SINGULAR_REL * sv[0]
            info.sigma_min = self._sigma
            ok = ok and not self._near_singular
            if not ok:
                info.notes = (*info.notes, "near-singular grasp: reference mechanics and the full QP")
                fast = False
            t_asm = time.perf_counter()
            info.phases_s["assemble"] = t_asm - t_start
        if not fast:
            try:
                terms, system = self.rate_system()
            except (QprollError, np.linalg.LinAlgError, ValueError) as e:
                return self._hold(obs, [f"grasp model failed: {e}"], t_start, info)
            t_phys = time.perf_counter()
            info.phases_s["physics"] = t_phys - t_start
            sv = np.linalg.svd(system.Omega_fo, compute_uv=False)
            info.sigma_min = float(sv[-1])
            self._fill_params(terms, t, sensed.pose_fresh)
            use_full = self.formulation == "full" or sv[-1] < NEAR_SINGULAR_REL * sv[0]
            try:
                hard = self.problem.assemble(system, q, self.dq_cmd, reference=True)
            except np.linalg.LinAlgError:
                use_full = True
            if use_full:
                hard = self.problem.assemble_full(system)
            t_asm = time.perf_counter()
            info.phases_s["assemble"] = t_asm - t_phys
        info.V_o_des = self._V_des.copy()
        if not self.problem.acceleration_ok:
            info.notes = (*info.notes, "acceleration limit gave way to a position/velocity limit")
        info.formulation = "full" if use_full else "condensed"
        backend, el_backend, elastic = self._backends(use_full)
        res = backend.solve(hard)
        info.solve_time_s = res.solve_time_s
        solved_qp, x = hard, res.x
        if res.status is QPStatus.INFEASIBLE:
            eq = elastic.fill(hard)
            res_e = el_backend.solve(eq)
            info.solve_time_s += res_e.solve_time_s
            if res_e.status is QPStatus.OPTIMAL:
                info.status = QPStatus.RELAXED
                names = elastic.relaxed_rows(res_e.x)
                info.relaxed_row_names, info.relaxed_rows = tuple(names), len(names)
                solved_qp, x = eq, res_e.x
                res = res_e
        info.phases_s["solve"] = time.perf_counter() - t_asm
        if self._recorder is not None:
            self._recorder.add(hard if not use_full else None, res, info)
        if res.status is not QPStatus.OPTIMAL or not math.isfinite(x.sum()):
            why = f"QP {res.status.value}" + (f" ({res.message})" if res.message else "")
            if res.status is QPStatus.INFEASIBLE:
                why += "; the elastic QP failed too"
            return self._hold(obs, [why], t_start, info)
        nq = self.sizes.nq
        dtheta = x[:nq].copy()
        self.problem.last_qp = solved_qp
        self.problem.x_prev[:] = dtheta
        s = self.sizes
        obj = x[s.zeta.start : s.zeta.start + 6] if use_full else self.problem.predict_object(dtheta)
        self._predictions(info, obj, dtheta if not use_full else x, solved_qp if not use_full else None)
        self._V_pred[:] = info.V_o_pred
        return self._command(obs, dtheta, info, t_start)

    def _backends(self, full: bool):
        if not full:
            return self.backend, self.elastic_backend, self.problem.elastic
        if self._full_backend is None:
            # the task's solver on both forms (daqp is exact on the full form with its equalities
            # eliminated: tests/controller/test_qp.py)
            self._full_backend = self._mk()
            self._full_elastic = (
                self._mk(),
                ElasticProblem(self.problem.full_qp, self.problem.elastic.soft, self.problem.row_names),
            )
        return self._full_backend, self._full_elastic[0], self._full_elastic[1]

    def _predictions(self, info: TickInfo, obj: np.ndarray, x: np.ndarray, qp: QPData | None) -> None:
        """Predicted V_o = Sζ (``obj`` = (ζ, λ̇)) and the per-finger margins at t + Δt, from the limit
        rows at the solution ``x`` (θ̇ of the condensed QP, or the full form's x)."""
        s, P, prob = self.sizes, self.problem.P, self.problem
        info.V_o_pred = P.S @ obj[: s.k]
        if qp is not None:
            hard = prob.hard
            Cx, l, u = hard.C @ x, hard.l, hard.u
        else:  # full form: evaluate the rows on x
            Cx, l, u = prob.full_qp.C @ x[: s.nx], prob.full_qp.l, prob.full_qp.u
        fr, nr, cr = self._rows_friction, self._rows_normal, self._rows_cap
        info.friction_margin = (u[fr] - Cx[fr]).reshape(s.n, s.facets).min(axis=1)
        info.normal_force_n = P.fn_bounds[0] - l[nr] + Cx[nr]
        info.cap_margin = Cx[cr] - l[cr]


def _surface_kind(surface) -> str:
    """The surface kinds the compiled assembly evaluates itself."""
    if isinstance(surface, Cylinder):
        return "cylinder"
    if isinstance(surface, Sphere):
        return "sphere"
    return "given"


class FeedforwardController(QPController):
    """The paper's Ω-inversion controller (module docstring), with or without its pose feedback.

    It shares the QP controller's grasp model: with the compiled assembly the condensation map gives
    V_o = S M_ζ θ̇ (+ S m₀,ζ) directly, and θ̇ = M_ζ⁺ (S⁺V_o* − m₀,ζ) is the min-norm inversion; with the
    numpy assembly :func:`qproll.mechanics.rates.feedforward` is called. The QP itself is never solved.
    """

    def __init__(
        self,
        task: TaskConfig,
        kinematics: HandKinematics,
        feedback: bool = False,
        assembly: str | None = None,
    ):
        super().__init__(task, kinematics, assembly=assembly)
        self._pose_feedback = feedback
        self.predict_pose = False  # the paper's feedback uses the vision pose as it comes
        self.solver_name = "none"
        self._S_pinv = np.linalg.pinv(self.sensing.env.S)

    def step(self, obs: Observation) -> Command:
        t_start = time.perf_counter()
        info = TickInfo(QPStatus.OPTIMAL, formulation="feedforward", solver="none")
        self._t_now = obs.t
        sensed = self.sensing.update(obs)
        self.update_anchor(obs.t)
        info.notes = tuple(sensed.notes)
        if not sensed.ok:
            return self._hold(obs, sensed.hold_reasons, t_start, info)
        t = obs.t - self.t0
        prob, P = self.problem, self.problem.P
        dtheta = None
        if prob.assembler is not prob.reference_assembler:
            self._fill_raw(t, sensed.pose_fresh)
            prob.assembler(P, prob.hard)
            self._V_des[:] = prob.assembler.V_des
            Z = P.Mmap[self.sizes.zeta]
            if np.isfinite(Z).all():
                zeta = self._S_pinv @ self._V_des - P.m0[self.sizes.zeta]
                dtheta = np.linalg.pinv(Z) @ zeta
        if dtheta is None:
            self.desired_twist(t, sensed.pose_fresh, self._V_des)
            try:
                _, system = self.rate_system()
                dtheta = rates.feedforward(None, self._V_des, self.kin.J, system=system)
            except (QprollError, np.linalg.LinAlgError, ValueError) as e:
                return self._hold(obs, [f"feedforward failed: {e}"], t_start, info)
        info.V_o_des = self._V_des.copy()
        info.phases_s["solve"] = time.perf_counter() - t_start
        if not np.all(np.isfinite(dtheta)):
            return self._hold(obs, ["feedforward returned non-finite joint rates"], t_start, info)
        self._V_pred[:] = self._V_des  # the object's motion for the anchor (open loop: as commanded)
        return self._command(obs, dtheta, info, t_start)


class _QPRecorder:
    """Collects the hard condensed QP of every tick; :meth:`flush` writes one npz with the ticks stacked
    (keys H, g, C, l, u, lb, ub: (T, …); x: solution or NaN; x_prev: the warm start; status; plus the
    layout, row names and soft rows so the elastic twin can be rebuilt)."""

    def __init__(self, path: Path, problem: QPProblem):
        self.path = path
        self.problem = problem
        self.rows: list[dict[str, np.ndarray]] = []
        self._x_prev = np.zeros(problem.sizes.nq)
        self._flushed = 0
        atexit.register(self.flush)

    def add(self, qp: QPData | None, res: SolveResult, info: TickInfo) -> None:
        if qp is None:
            return  # full-form ticks are not part of the condensed benchmark set
        d = qp.arrays()
        nq = self.problem.sizes.nq
        x = res.x[:nq].copy() if res.status is QPStatus.OPTIMAL else np.full(nq, np.nan)
        d["x"] = x
        d["x_prev"] = self._x_prev.copy()
        d["status"] = np.array(info.status.value)
        self.rows.append(d)
        if np.all(np.isfinite(x)):
            self._x_prev = x

    def flush(self) -> None:
        if not self.rows or len(self.rows) == self._flushed:
            return
        out = {k: np.stack([r[k] for r in self.rows]) for k in self.rows[0]}
        out.update(self.problem.layout_dict())
        self.path.parent.mkdir(parents=True, exist_ok=True)
        np.savez_compressed(self.path, **out)
        self._flushed = len(self.rows)


def make_controller(task: TaskConfig, kinematics: HandKinematics) -> QPController | FeedforwardController:
    """The controller the task asks for (``controller.kind``)."""
    kind = task.controller.kind
    if kind == "qp":
        return QPController(task, kinematics)
    return FeedforwardController(task, kinematics, feedback=kind == "feedforward+feedback")
