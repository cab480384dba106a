"""Controllers behind one interface (:class:`~qproll.control.plant.Controller`): ``reset(obs)``,
``step(obs) → Command``, ``last_info``.

* :class:`QPController`: qproll's controller. Per tick, as named phases: **sense** (the readings into the
  tick's inputs, :mod:`qproll.control.sensing`) → **reference** (desired motion, pose feedback and wrench
  goal, :mod:`qproll.control.reference`) → **assemble** (one QP in the joint rates from the tasks and limits
  of :mod:`qproll.control.qp`: the compiled path, or the reference mechanics on the slow path —
  :meth:`QPProblem.assemble_tick <qproll.control.qp.problem.QPProblem.assemble_tick>` chooses) →
  **solve** (elastic fallback if infeasible, safe hold if that fails) → **predict** (object twist and
  per-finger margins at t + Δt) → **smooth** (ruckig) → joint targets (commanded rates integrated to
  positions, as in the paper).
* :class:`FeedforwardController`: the paper's controller as a baseline, θ̇ = (Π Ω_a J)⁺ (V_o* + Π β_ext)
  (min-norm Ω inversion), open loop (V_o* = V_ff) or with its pose feedback (V_o* = V_ff + K_p
  log(T_des T_wo⁻¹)). It shares the QP controller's sensing, reference and grasp model (the condensation
  map of :class:`~qproll.control.qp.problem.QPProblem`) and builds no QP solver.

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

from qproll.control.finite import all_finite
from qproll.control.kinematics import HandKinematics
from qproll.control.latency import JointPredictor
from qproll.control.plant import Command, CommandMode, Observation
from qproll.control.qp.data import QPData, QPStatus, SolveResult
from qproll.control.qp.elastic import ElasticProblem
from qproll.control.qp.params import Sizes
from qproll.control.qp.physics_sx import surface_parameters
from qproll.control.qp.predict import Prediction, Predictor, predict_numpy
from qproll.control.qp.problem import QPProblem, TickQP
from qproll.control.qp.solvers import make_backend
from qproll.control.qp.tasks import W_CENTRING, W_GRIP, W_JOINT, W_OBJECT, W_WRENCH
from qproll.control.reference import ObjectReference
from qproll.control.sensing import GraspSensing, SensedGrasp
from qproll.control.smoothing import CommandSmoother
from qproll.mechanics import rates
from qproll.mechanics.errors import QprollError
from qproll.mechanics.grasp import GRAVITY_W
from qproll.mechanics.surfaces import surface_kind
from qproll.task.model import environment_from_task, surface_from_task
from qproll.task.schema import TaskConfig

__all__ = ["FeedforwardController", "QPController", "TickInfo", "make_controller"]

# γ of the soft limits' discrete barriers [1/s] (qproll.control.qp.limits): a violated friction,
# normal-force, cap or surface margin is recovered at γ|h| instead of within one tick
BARRIER_RATE_PER_S = 20.0
# errors of the reference mechanics that make a tick hold (a degenerate grasp, not a bug)
_MODEL_ERRORS = (QprollError, np.linalg.LinAlgError, ValueError)


def _frozen(a: np.ndarray) -> np.ndarray:
    a.setflags(write=False)
    return a


# TickInfo's defaults, shared and read-only: a tick that reaches them replaces them, so none is allocated
_ZERO6 = _frozen(np.zeros(6))
_EMPTY = _frozen(np.zeros(0))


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
        sigma_min: σ_min of the object matrix: Ω_f&o on the reference path, the condensed L on the compiled
            path (evaluated every :data:`~qproll.control.qp.problem.SIGMA_EVERY` ticks; the latest value).
        hold_reasons, notes: why the tick held; what else happened (readings replaced by older ones, the
            slow path taken, a limit that gave way).
        formulation: "condensed", "full", "feedforward" or "hold".
        solver: the QP backend ("none" for the baseline).
    """

    status: QPStatus
    relaxed_row_names: tuple[str, ...] = ()
    relaxed_rows: int = 0
    solve_time_s: float = 0.0
    phases_s: dict[str, float] = field(default_factory=dict)
    V_o_des: np.ndarray = field(default_factory=lambda: _ZERO6)
    V_o_pred: np.ndarray = field(default_factory=lambda: _ZERO6)
    normal_force_n: np.ndarray = field(default_factory=lambda: _EMPTY)
    friction_margin: np.ndarray = field(default_factory=lambda: _EMPTY)
    cap_margin: np.ndarray = field(default_factory=lambda: _EMPTY)
    sigma_min: float = math.nan
    hold_reasons: tuple[str, ...] = ()
    notes: tuple[str, ...] = ()
    formulation: str = ""
    solver: str = ""


class _ControllerBase:
    """What both controllers share: the QP problem's parameters and grasp model, sensing into them, the
    reference, smoothing, the reference mechanics of the slow paths, and the safe hold.

    Args:
        task: the task.
        kinematics: the hand model in the plant's joint order.
        assembly: "numpy" (reference), "compiled" or "auto" (default: the task's ``controller.assembly``).
        formulation: "condensed" or "full" (:class:`~qproll.control.qp.problem.QPProblem`).
        pose_feedback, carry_pose: see :class:`~qproll.control.reference.ObjectReference`.
    """

    solver_name = "none"

    def __init__(
        self,
        task: TaskConfig,
        kinematics: HandKinematics,
        assembly: str | None,
        formulation: str,
        pose_feedback: bool,
        carry_pose: bool,
    ):
        self.task = task
        self.kin = kinematics
        self.dt = 1.0 / task.loop.rate_hz
        cfg = task.controller
        jl = task.hand.joint_limits
        self.q_min, self.q_max = kinematics.position_limits(jl.position_margin_rad)
        nq = kinematics.nq
        self.v_max = np.full(nq, jl.max_velocity_rad_s)
        self.a_max = np.full(nq, jl.max_acceleration_rad_s2)
        fingers = task.hand.fingers
        self.n = len(fingers)
        k = environment_from_task(task).k
        kind = surface_kind(surface_from_task(task))
        self.sizes = Sizes(self.n, nq, k, cfg.friction.facets, kind)
        self.problem = QPProblem(
            self.sizes,
            [f.name for f in fingers],
            self.q_min,
            self.q_max,
            self.v_max,
            self.a_max,
            self.dt,
            formulation=formulation,
        )
        # sensing writes the readings where the compiled assembly reads them (nothing copied per tick)
        self.sensing = GraspSensing(task, kinematics, inputs=self.problem.tick_inputs())
        self.reference = ObjectReference(task, self.sensing, pose_feedback, carry_pose)
        # the constants before the compiled assembler: it copies them into the generated code's key
        self._set_constants()
        self.smoother = CommandSmoother(
            self.dt, self.v_max, self.a_max, jl.max_jerk_rad_s3, self.q_min, self.q_max
        )
        self.smoothing = cfg.smoothing
        self.joint_predictor = JointPredictor.for_task(task)  # the latency plant.latency tells of
        self.assembly = assembly or cfg.assembly
        self.assembly_note = ""
        if self.assembly in ("auto", "compiled"):
            from qproll.control.qp import codegen

            assembler, self.assembly_note = codegen.make_assembler(
                self.problem, required=self.assembly == "compiled"
            )
            if assembler is not None:
                self.problem.assembler = assembler
        self.seq = 0
        self.last_info: TickInfo | None = None
        self.dq_cmd = np.zeros(nq)
        self._V_pred = np.zeros(6)  # object twist the model predicted at the last tick

    @property
    def t0(self) -> float:
        """Observation time of the start [s]."""
        return self.reference.t0

    # -- phases shared by both controllers ----------------------------------------------------------
    def reset(self, obs: Observation) -> None:
        """Start a run at this observation: desired motion from the observed object pose, command state at
        the measured joint positions."""
        self.sensing.reset()
        sensed = self.sensing.update(obs)
        if len(sensed.hold_reasons) > len(sensed.lost_contact):
            raise QprollError("cannot start: " + "; ".join(sensed.hold_reasons))
        # A finger without a usable first tactile frame (a dropout) does not stop the start: the ticks
        # hold until its frames come.
        if sensed.lost_contact:  # the anchor poses were not updated: do it for the start state
            self.kin.update(obs.joints.q)
        self.reference.reset(obs.t)
        self.problem.reset()
        self.smoother.reset(obs.joints.q)
        self.dq_cmd[:] = 0.0
        self._V_pred[:] = 0.0
        self.seq = 0
        self.last_info = None

    def _sense(self, obs: Observation, info: TickInfo) -> SensedGrasp:
        """Phase *sense*: the readings into the tick's inputs; the reference re-anchored."""
        sensed = self.sensing.update(self.joint_predictor(obs, self.smoother.q))
        self.reference.update_anchor(obs.t, self._V_pred)
        info.notes = tuple(sensed.notes)
        return sensed

    def _set_reference(self, obs: Observation, sensed: SensedGrasp) -> None:
        """Phase *reference*: the tick's desired motion into the QP problem's inputs."""
        r = self.reference.sample(obs.t, sensed.pose_fresh)
        self.problem.set_reference(r.T_des, r.V_ff, r.kp, r.pose_age_s, self._V_pred, r.Fdot_des)
        if self.sizes.surface == "given" and self.problem.compiled:
            self.sensing.derive()
            self.problem.set_surface_fields(self.sensing.surface, self.sensing.p_w)

    def reference_rates(self, fill_params: bool = True) -> rates.RateSystem:
        """The rate equations by the reference mechanics at the sensed grasp (the slow paths); with
        ``fill_params``, P's physics fields are filled from them (what the numpy QP assembly reads)."""
        state = self.sensing.grasp_state()
        terms = rates.finger_terms(state)
        system = rates.assemble(state, terms=terms)
        if fill_params:
            self.problem.set_physics(terms, self.sensing.T_wf, self.sensing.surface)
        return system

    def _command(self, obs: Observation, dtheta: np.ndarray, info: TickInfo, t_start: float) -> Command:
        """Phase *smooth*: the commanded joint rates through ruckig (or the plain clamp) to targets."""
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

    def _set_constants(self) -> None:
        """The task's constant fields of P (weights, gains, limits, the grasp's constants)."""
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
        s = self.sensing
        env = s.env
        P.S[:] = env.S
        P.N[:] = env.N
        P.e_axis[:] = self.reference.e_axis
        P.K_spr[:] = s.K_spr
        P.T_af0[:] = self.kin.T_af0
        P.mg[:] = s.mass_kg * GRAVITY_W
        P.com_o[:] = s.com_o
        P.surf[:] = surface_parameters(s.surface)


class QPController(_ControllerBase):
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
        super().__init__(task, kinematics, assembly, formulation, pose_feedback=True, carry_pose=True)
        cfg = task.controller
        name = solver or cfg.solver.name
        self.solver_name = name
        time_limit_s = cfg.solver.time_limit_s if task.plant.real_time else 0.0
        self._mk = lambda: make_backend(name, cfg.solver.tolerance, time_limit_s)
        self.backend = self._mk()
        self.elastic_backend = self._mk()
        self._full_backend = None
        self._full_elastic = None
        self._recorder: _QPRecorder | None = None
        self.predictor = Predictor(self.sizes, self.problem.P, self.problem.hard)
        # what the first tick reports of the fast path: the assembly's fallback, else a kinematics fallback
        # of its own (a joint Pinocchio models but the compiled kinematics do not)
        self._start_notes = tuple(n for n in (self.assembly_note or kinematics.kinematics_note,) if n)

    @property
    def formulation(self) -> str:
        return self.problem.formulation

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
    def step(self, obs: Observation) -> Command:
        t_start = time.perf_counter()
        info = TickInfo(QPStatus.OPTIMAL, solver=self.solver_name)
        sensed = self._sense(obs, info)
        if self.seq == 0 and self._start_notes:
            info.notes = (*self._start_notes, *info.notes)
        if not sensed.ok:
            return self._hold(obs, sensed.hold_reasons, t_start, info)
        self._set_reference(obs, sensed)
        try:
            tick = self.problem.assemble_tick(self.kin.q, self.dq_cmd, self.reference_rates)
        except _MODEL_ERRORS as e:
            return self._hold(obs, [f"grasp model failed: {e}"], t_start, info)
        t_asm = time.perf_counter()
        info.phases_s["assemble"] = t_asm - t_start
        info.sigma_min = tick.sigma_min
        info.formulation = tick.formulation
        info.V_o_des = self.problem.V_des.copy()
        if tick.note:
            info.notes = (*info.notes, tick.note)
        if not self.problem.acceleration_ok:
            info.notes = (*info.notes, "acceleration limit gave way to a position/velocity limit")
        res, solved_qp = self._solve(tick, info)
        info.phases_s["solve"] = time.perf_counter() - t_asm
        x = res.x
        solved = res.status is QPStatus.OPTIMAL and all_finite(x)
        if not solved:
            info.status = QPStatus.SAFE_HOLD  # recorded as what the tick did
        if self._recorder is not None:
            self._recorder.add(None if tick.full else tick.qp, res, info)
        if not solved:
            why = f"QP {res.status.value}" + (f" ({res.message})" if res.message else "")
            if res.status is QPStatus.INFEASIBLE:
                why += "; the elastic QP failed too"
            return self._hold(obs, [why], t_start, info)
        dtheta = x[: self.sizes.nq].copy()
        self.problem.last_qp = solved_qp
        self.problem.x_prev[:] = dtheta
        self._predict(info, tick, x, dtheta)
        self._V_pred[:] = info.V_o_pred
        return self._command(obs, dtheta, info, t_start)

    def _solve(self, tick: TickQP, info: TickInfo) -> tuple[SolveResult, QPData]:
        """Phase *solve*: the hard QP; if infeasible, its elastic twin (soft rows relaxed at a cost)."""
        backend, el_backend, elastic = self._backends(tick.full)
        res = backend.solve(tick.qp)
        info.solve_time_s = res.solve_time_s
        if res.status is not QPStatus.INFEASIBLE:
            return res, tick.qp
        eq = elastic.fill(tick.qp)
        res_e = el_backend.solve(eq)
        info.solve_time_s += res_e.solve_time_s
        if res_e.status is not QPStatus.OPTIMAL:
            return res, tick.qp
        info.status = QPStatus.RELAXED
        names = elastic.relaxed_rows(res_e.x)
        info.relaxed_row_names, info.relaxed_rows = tuple(names), len(names)
        return res_e, eq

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

    def _predict(self, info: TickInfo, tick: TickQP, x: np.ndarray, dtheta: np.ndarray) -> None:
        """Phase *predict*: V_o = Sζ and the per-finger margins at t + Δt, from the limit rows at the
        solution (θ̇ of the condensed QP: :mod:`qproll.control.qp.predict`; or the full form's x)."""
        if tick.full:
            s, prob = self.sizes, self.problem
            obj = x[s.zeta.start : s.zeta.start + 6]
            q = prob.full_qp
            flat = predict_numpy(s, prob.P, obj, q.C, q.l, q.u, x[: s.nx], self.predictor.rows)
            p = Prediction(flat, s.n)
        else:
            p = self.predictor(dtheta)
        info.V_o_pred = p.V_o_pred
        info.friction_margin = p.friction_margin
        info.normal_force_n = p.normal_force_n
        info.cap_margin = p.cap_margin


class FeedforwardController(_ControllerBase):
    """The paper's Ω-inversion controller (module docstring), with or without its pose feedback.

    With the compiled assembly the condensation map gives V_o = S M_ζ θ̇ (+ S m₀,ζ) directly, and
    θ̇ = M_ζ⁺ (S⁺V_o* − m₀,ζ) is the min-norm inversion; otherwise (no compiler, the numpy assembly, or a
    non-finite map) :func:`qproll.mechanics.rates.feedforward` inverts the reference mechanics' Ω. No QP is
    solved and no solver is built.
    """

    def __init__(
        self,
        task: TaskConfig,
        kinematics: HandKinematics,
        feedback: bool = False,
        assembly: str | None = None,
    ):
        # the paper's feedback uses the vision pose as it comes (no carrying over its age)
        super().__init__(task, kinematics, assembly, "condensed", pose_feedback=feedback, carry_pose=False)
        self._S_pinv = np.linalg.pinv(self.sensing.env.S)

    def step(self, obs: Observation) -> Command:
        t_start = time.perf_counter()
        info = TickInfo(QPStatus.OPTIMAL, formulation="feedforward", solver="none")
        sensed = self._sense(obs, info)
        if not sensed.ok:
            return self._hold(obs, sensed.hold_reasons, t_start, info)
        self._set_reference(obs, sensed)
        prob, P = self.problem, self.problem.P
        dtheta = None
        if prob.compiled:
            prob.assembler(P, prob.hard)  # the condensation map's object rows and V_o* (into prob.V_des)
            Z = P.Mmap[self.sizes.zeta]
            if all_finite(Z):
                zeta = self._S_pinv @ prob.V_des - P.m0[self.sizes.zeta]
                dtheta = np.linalg.pinv(Z) @ zeta
        if dtheta is None:
            try:
                system = self.reference_rates(fill_params=False)
                V_des = prob.desired_twist()
                dtheta = rates.feedforward(None, V_des, self.kin.J, system=system)
            except _MODEL_ERRORS as e:
                return self._hold(obs, [f"feedforward failed: {e}"], t_start, info)
        info.V_o_des = prob.V_des.copy()
        info.phases_s["solve"] = time.perf_counter() - t_start
        if not all_finite(dtheta):
            return self._hold(obs, ["feedforward returned non-finite joint rates"], t_start, info)
        self._V_pred[:] = prob.V_des  # the object's motion for the anchor (open loop: as commanded)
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
        solved = info.status in (QPStatus.OPTIMAL, QPStatus.RELAXED)
        x = res.x[:nq].copy() if solved else np.full(nq, np.nan)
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
