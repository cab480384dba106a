"""SimPlant: the MuJoCo plant behind :class:`qproll.control.plant.Plant`.

Per physics step: one ``mj_step`` with the flexure law, the slip integral and the sensor captures inside
it (the engine plugin of :mod:`sim.flexure_plugin`): at a sensor's frame time the plugin copies the true
state into the sensor's ring slot, so ``step`` hands MuJoCo all the physics steps of a control tick in one
call, and the captures made meanwhile go to the sensor models (:mod:`sim.sensors`, which draw the noise)
after it. With ``capture="python"`` the plant instead stops MuJoCo at every frame time and captures from
Python (the reference the plugin's captures are tested against, bit for bit). Without a C compiler the
plant falls back to a Python loop that applies the law after each ``mj_step`` (:mod:`sim.flexure`, into
``qfrc_applied`` for the next step) and integrates the slip; the physics is the same. Contact data
(points, normals, forces) come from the step's collision pass, i.e. from the state at the start of the step
(one physics step, 1 ms, behind the poses).
:meth:`SimPlant.truth` recomputes everything consistently from the current state on a scratch copy, so
calling it never changes the simulation.

Frames and signs are those of :mod:`qproll.control.plant`: the tactile wrench is the wrench the fingertip applies
to the object, (m, f) in {a}; ν is the unit direction from the dome centre to the contact, in {f}.
"""

from __future__ import annotations

import hashlib
import math
import warnings
from dataclasses import dataclass
from pathlib import Path

import mujoco
import numpy as np

from qproll.control.plant import Command, CommandMode, Observation
from qproll.task.schema import TaskConfig
from sim.build import build_model
from sim.flexure import make_flexure_backend
from sim.flexure_plugin import CAPTURE_RING, capture_state, load_flexure_plugin, plugin_state
from sim.grasp_init import place_grasp
from sim.sensors import SensorSuite
from sim.servo import ServoCommand

__all__ = ["SimPlant", "SimTruth"]


@dataclass
class SimTruth:
    """Ground truth at one instant (for logs and tests). Per-finger arrays have the finger first.

    Attributes:
        t: plant time [s].
        T_wo: object pose (4×4); V_wo: object spatial twist (ω, v) [rad/s, m/s].
        env_q: object joint coordinates (hinge angle [rad], slide [m]; free: qpos (7)).
        q, dq: hand joint positions and rates.
        T_wa, T_wf, T_af: anchor pose, fingertip pose, fingertip in anchor (n×4×4).
        F_flex_w: wrench of the flexure on the tip, spatial (m about the world origin, f) [N·m, N].
        F_flex_f0: the same in {f0} coordinates (= −K log T_f0f).
        in_contact: dome touches the object.
        contact_point_w: contact point (MuJoCo's, mid-penetration) [m]; NaN without contact.
        contact_normal_w: object's outward unit normal there (points into the dome).
        nu_f: unit direction from the dome centre to the contact, in {f}.
        F_con_w: wrench the fingertip applies to the object from MuJoCo's contact forces, spatial [N·m, N].
        F_con_a: the same in the anchor frame {a} (the tactile sensor's frame and sign).
        penetration_m: deepest penetration of the dome into the object [m] (≥ 0).
        slip_m: accumulated ∫‖tangential relative velocity at the contact‖ dt since reset [m].
    """

    t: float
    T_wo: np.ndarray
    V_wo: np.ndarray
    env_q: np.ndarray
    q: np.ndarray
    dq: np.ndarray
    T_wa: np.ndarray
    T_wf: np.ndarray
    T_af: np.ndarray
    F_flex_w: np.ndarray
    F_flex_f0: np.ndarray
    in_contact: np.ndarray
    contact_point_w: np.ndarray
    contact_normal_w: np.ndarray
    nu_f: np.ndarray
    F_con_w: np.ndarray
    F_con_a: np.ndarray
    penetration_m: np.ndarray
    slip_m: np.ndarray


def _pose(xpos: np.ndarray, xmat: np.ndarray) -> np.ndarray:
    T = np.eye(4)
    T[:3, :3] = xmat.reshape(3, 3)
    T[:3, 3] = xpos
    return T


def _poses(xpos: np.ndarray, xmat: np.ndarray) -> np.ndarray:
    """(n, 4, 4) poses from MuJoCo's (n, 3) positions and (n, 9) rotation matrices."""
    T = np.tile(np.eye(4), (len(xpos), 1, 1))
    T[:, :3, :3] = xmat.reshape(-1, 3, 3)
    T[:, :3, 3] = xpos
    return T


def _cross(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """a × b over the last axis (numpy's cross costs ~15 µs per call on small arrays)."""
    a0, a1, a2 = a[..., 0], a[..., 1], a[..., 2]
    b0, b1, b2 = b[..., 0], b[..., 1], b[..., 2]
    return np.stack([a1 * b2 - a2 * b1, a2 * b0 - a0 * b2, a0 * b1 - a1 * b0], axis=-1)


_F8 = np.dtype(np.float64)
_HOLD = CommandMode.HOLD
_EYE4 = np.eye(4)
_TRUTH_CFLAGS = ("-O3", "-ffp-contract=off", "-fPIC", "-shared")
# what mj_forward reads: the scratch data for truth() gets this part of the current state
_TRUTH_STATE = mujoco.mjtState.mjSTATE_INTEGRATION


def _truth_function(nbody: int, ob: int, root: int, anchors, tips, T_af0: np.ndarray):
    """casadi Function ``qproll_truth``: MuJoCo's xpos, xmat, cvel, subtree_com (row-major, all bodies) and
    the flexure wrenches F_f0 (n×6) → T_wo (16), V_wo (6), T_wa, T_wf, T_af (16 each per finger) and
    F_flex_w (6 per finger), flat in C order: the kinematic fields of :class:`SimTruth`, by the formulas
    of :meth:`SimPlant.truth_reference`."""
    import casadi as ca

    n = len(anchors)
    xpos, xmat = ca.SX.sym("xpos", 3 * nbody), ca.SX.sym("xmat", 9 * nbody)
    cvel, com = ca.SX.sym("cvel", 6 * nbody), ca.SX.sym("subtree_com", 3 * nbody)
    F_f0 = ca.SX.sym("F_f0", 6 * n)

    def pose(b):
        R = ca.reshape(xmat[9 * b : 9 * b + 9], 3, 3).T  # MuJoCo's xmat is row-major
        return R, xpos[3 * b : 3 * b + 3]

    def flat(R, p):  # a 4×4 pose, row by row
        rows = [ca.horzcat(R[r, :], p[r]) for r in range(3)] + [ca.DM([[0.0, 0.0, 0.0, 1.0]])]
        return ca.reshape(ca.vertcat(*rows).T, -1, 1)

    R_o, p_o = pose(ob)
    w = cvel[6 * ob : 6 * ob + 3]
    # spatial v = v(c) − ω × c, with c the point cvel refers to (the subtree COM of the root)
    V = ca.vertcat(w, cvel[6 * ob + 3 : 6 * ob + 6] - ca.cross(w, com[3 * root : 3 * root + 3]))
    T_wa, T_wf, T_af, F_w = [], [], [], []
    for i in range(n):
        R_a, p_a = pose(anchors[i])
        R_f, p_f = pose(tips[i])
        T_wa.append(flat(R_a, p_a))
        T_wf.append(flat(R_f, p_f))
        T_af.append(flat(R_a.T @ R_f, R_a.T @ (p_f - p_a)))
        # {f0} → {w}: F_w = (R m + p × R f, R f) for T_wf0 = T_wa T_af0 = (R, p)
        R0 = R_a @ ca.DM(T_af0[i, :3, :3])
        p0 = R_a @ ca.DM(T_af0[i, :3, 3]) + p_a
        f_w = R0 @ F_f0[6 * i + 3 : 6 * i + 6]
        F_w.append(ca.vertcat(R0 @ F_f0[6 * i : 6 * i + 3] + ca.cross(p0, f_w), f_w))
    out = ca.densify(ca.vertcat(flat(R_o, p_o), V, *T_wa, *T_wf, *T_af, *F_w))
    return ca.Function("qproll_truth", [xpos, xmat, cvel, com, F_f0], [out])


class SimPlant:
    """The task's MuJoCo scene with position servos, exact flexures and simulated sensors.

    Args:
        task: the task (hand, object, environment, plant settings).
        seed: seed of the sensor noise (default ``task.plant.seed``); ``reset(seed)`` can change it.
        flexure_backend: where the flexure law runs: ``"auto"`` (the engine plugin when it can be built,
            else ``"compiled"``, else ``"numpy"``), ``"plugin"`` (inside ``mj_step``), or ``"compiled"``
            / ``"numpy"`` (from Python after each step; C or numpy). ``flexure_mode`` says which is used.
        sensors: false never samples the sensor models (observations then carry only the encoders; the
            tactile and vision readings stay invalid and stale) — for benchmarking the plant alone.
        track_slip: integrate the slip measure every physics step on the Python path (a contact scan per
            step); the plugin always integrates it.
        capture: where the sensors' true state is captured at their frame times: ``"auto"`` (in the
            plugin when it is used), ``"plugin"`` or ``"python"`` (MuJoCo stopped at each frame time, the
            reference). ``capture_mode`` says which is used.
    """

    def __init__(
        self,
        task: TaskConfig,
        seed: int | None = None,
        flexure_backend: str = "auto",
        sensors: bool = True,
        track_slip: bool = True,
        capture: str = "auto",
    ):
        if capture not in ("auto", "plugin", "python"):
            raise ValueError(f"capture must be 'auto', 'plugin' or 'python', got {capture!r}")
        self.task = task
        self._plugin = False
        if flexure_backend in ("auto", "plugin"):
            self._plugin, note = load_flexure_plugin()
            if not self._plugin and flexure_backend == "plugin":
                raise RuntimeError(f"the flexure plugin is not available: {note}")
            if not self._plugin:
                warnings.warn(
                    f"flexure plugin not available ({note}): the plant applies the law from Python, slower",
                    RuntimeWarning,
                    stacklevel=2,
                )
        self.model, self.index = build_model(task, flexure_plugin=self._plugin)
        self.data = mujoco.MjData(self.model)
        self._scratch = mujoco.MjData(self.model)
        if capture == "plugin" and not self._plugin:
            raise RuntimeError("plugin captures need the flexure plugin")
        self.capture_mode = "plugin" if self._plugin and capture != "python" else "python"
        # MuJoCo's arrays as views made once (each attribute access makes a new view)
        self._qpos, self._qvel = self.data.qpos, self.data.qvel
        idx = self.index
        self._seed = task.plant.seed if seed is None else seed
        self._use_sensors = sensors
        self._track_slip = track_slip
        # The Python law: the force itself on the Python path; with the plugin only the readings (F_f0,
        # T_f0f) for the sensors and truth(), its generalised force going to a private buffer.
        self.flexure = make_flexure_backend(
            idx.K, idx.flex_qpos_adr, idx.flex_dof_adr, "auto" if self._plugin else flexure_backend
        )
        self.flexure.bind(self.data.qpos, np.zeros(self.model.nv) if self._plugin else self.data.qfrc_applied)
        self.flexure_mode = "plugin" if self._plugin else self.flexure.name
        n = idx.n_fingers
        self._dt = float(self.model.opt.timestep)
        margin = task.hand.joint_limits.position_margin_rad
        self._q_lo = idx.joint_range[:, 0] + margin
        self._q_hi = idx.joint_range[:, 1] - margin
        self._dq_max = task.hand.joint_limits.max_velocity_rad_s
        nj = len(idx.joint_names)
        ids = np.asarray(idx.actuator_id)
        # the servos are added in joint order, so their controls are one contiguous slice (a view)
        if not np.array_equal(ids, np.arange(ids[0], ids[0] + ids.size)):
            raise RuntimeError("hand servos are not contiguous in the actuator list")
        self._servo = ServoCommand(
            np.stack([self._q_lo, np.full(nj, -self._dq_max)]),
            np.stack([self._q_hi, np.full(nj, self._dq_max)]),
            idx.kd / idx.kp,
            self.data.ctrl[ids[0] : ids[0] + ids.size],
        )
        # the applied targets (q_des; dq_des)
        self._des = np.zeros((2, nj))
        self._q_des, self._dq_des = self._des[0], self._des[1]
        # Addresses of the hand's joints in qpos / qvel as intp: MuJoCo's int32 addresses would be converted
        # on every read. (The flexure joints sit between the fingers' joints, so these are not one slice.)
        self._hand_qadr = np.array(idx.hand_qpos_adr, dtype=np.intp)
        self._hand_dadr = np.array(idx.hand_dof_adr, dtype=np.intp)
        # Preallocated per-finger buffers for the true tactile state.
        self._T_af = np.tile(np.eye(4), (n, 1, 1))
        self._T_af0 = np.ascontiguousarray(idx.T_af0)
        # The contact state of the last step for the tactile sensors: ν_f per finger (kept while a finger
        # has no contact) and the contact flags. With the plugin, views into its state (no per-frame work);
        # on the Python path, filled by a contact-list scan per frame.
        if self._plugin:
            self._slip_state, self._in_contact, self._nu_f = plugin_state(self.model, self.data, idx.tip_body)
            self._cap = capture_state(self.model, self.data, idx.tip_body)
        else:
            self._nu_f = np.zeros((n, 3))
            self._nu_f[:, 2] = 1.0
            self._in_contact = np.zeros(n, dtype=bool)
        self._T_wo = np.eye(4)
        # slip per finger [m], a plain list: the per-step update is scalar Python arithmetic
        self._slip = [0.0] * n
        self._body_root = self.model.body_rootid.copy()
        # finger of a (geom1, geom2) contact pair when it is a dome–object pair, −1 otherwise
        ng = self.model.ngeom
        self._pair_finger = np.full((ng, ng), -1, dtype=np.intp)
        for i, gd in enumerate(idx.dome_geom):
            self._pair_finger[gd, idx.object_geoms] = i
            self._pair_finger[idx.object_geoms, gd] = i
        # the same as a dict of (geom1, geom2) → finger, for the per-step slip loop
        self._pair_dict = {
            (int(a), int(b)): int(self._pair_finger[a, b])
            for a, b in zip(*np.nonzero(self._pair_finger >= 0), strict=True)
        }
        self._preload = np.zeros(6)
        if idx.preload_n > 0.0:
            self._preload[:3] = -idx.preload_n * np.asarray(idx.env_axis)
        self.sensors: SensorSuite | None = None
        self._hold_q: np.ndarray | None = None
        self._geom_is_object = idx.geom_is_object.tolist()
        self._f6 = np.zeros(6)
        self._state = np.empty(mujoco.mj_stateSize(self.model, _TRUTH_STATE))
        self._truth_eval = self._bind_truth()

    def _bind_truth(self):
        """The compiled kinematic fields of :meth:`truth`, bound to the scratch data's arrays, or None
        without a C compiler (then :meth:`truth_reference` serves)."""
        import casadi as ca

        from qproll._codegen_cache import bind_buffer, compile_or_reason

        m, idx, s = self.model, self.index, self._scratch
        ob = idx.object_body
        root = int(self._body_root[ob])
        anchors, tips, T_af0 = list(idx.anchor_body), list(idx.tip_body), np.ascontiguousarray(idx.T_af0)
        # keyed by what the generated code depends on, so a cache hit neither traces nor generates it
        h = hashlib.sha256(Path(__file__).read_bytes())
        h.update(f"{m.nbody},{ob},{root},{anchors},{tips}".encode() + T_af0.tobytes())
        lib, _ = compile_or_reason(
            lambda: _truth_function(m.nbody, ob, root, anchors, tips, T_af0),
            "qproll_truth",
            _TRUTH_CFLAGS,
            key=h.hexdigest()[:16],
        )
        if lib is None:
            return None
        fn = ca.external("qproll_truth", str(lib))
        n = idx.n_fingers
        self._truth_out = np.zeros(22 + 54 * n)
        ins = (s.xpos, s.xmat, s.cvel, s.subtree_com, self.flexure.F_f0)
        ev, self._truth_keepalive = bind_buffer(fn, ins, (self._truth_out,))
        return ev

    # ------------------------------------------------------------------------------------------------
    # Plant protocol

    @property
    def joint_names(self) -> tuple[str, ...]:
        return self.index.joint_names

    @property
    def n_fingers(self) -> int:
        return self.index.n_fingers

    @property
    def time(self) -> float:
        return float(self.data.time)

    def reset(self, seed: int | None = None) -> Observation:
        """Place the initial grasp (sim.grasp_init), settle it for ``initial_grasp.settle_s`` with the
        servos holding the grasp angles and the sensors running, and return the first observation.
        The plant clock keeps running through the settling: the observation is at t = settle_s."""
        if seed is not None:
            self._seed = seed
        m, d, idx = self.model, self.data, self.index
        q = place_grasp(m, d, idx, self.task)
        d.xfrc_applied[idx.object_body] = self._preload
        self._q_des[:] = q
        self._dq_des[:] = 0.0
        self._hold_q = None
        self._servo.controls(self._des)
        self._slip = [0.0] * idx.n_fingers
        if self._plugin:
            self._slip_state[:] = 0.0
        self.sensors = SensorSuite.from_task(self.task, np.random.default_rng(self._seed))
        self.flexure()
        self._sample_sensors()
        if self.capture_mode == "plugin":
            self._start_captures()
        self.step(self.task.initial_grasp.settle_s)
        return self.read()

    def _start_captures(self) -> None:
        """Hand the sensors' frame clocks to the plugin (captures on only with the sensors), and size the
        stretches of physics steps so that no ring overflows within one ``mj_step`` call."""
        sensors, cap = self.sensors, self._cap
        clocks = [s.clock for s in sensors.tactile] + [sensors.vision.clock]
        for row, c in zip(cap.clocks, clocks, strict=True):
            row[:] = (c.period_s, c.phase_s, c.k, c.next_due_s, 0.0)
        cap.header[:] = (1.0 if self._use_sensors else 0.0, 0.0)
        self._seen = [0] * len(clocks)
        self._seen_total = 0.0
        # per tactile sensor and slot: the slot, its X and its ν_f, as views made once
        self._slot_views = [[(r, r[1:7], r[23:26]) for r in rows] for rows in cap.tactile]
        # frames of one sensor in k steps ≤ k·dt·rate + 1, and ≤ k
        rate_dt = max(self._dt / c.period_s for c in clocks)
        self._chunk = max(1, int((CAPTURE_RING - 1) / min(1.0, rate_dt)))

    def read(self) -> Observation:
        """Encoders now, the newest delivered tactile and vision frames (each with its capture time)."""
        if self.sensors is None:
            raise RuntimeError("SimPlant.read() before reset()")
        # the indexed reads are new arrays: the encoders keep them without copying
        return self.sensors.observe(
            self.data.time, self._qpos[self._hand_qadr], self._qvel[self._hand_dadr], owned=True
        )

    def write(self, command: Command) -> Command:
        """Clamp the targets to the joint limits (shrunk by ``position_margin_rad``) and rates to
        ``max_velocity_rad_s``; HOLD holds the last applied position with zero rate. Returns the
        applied command with the interventions listed."""
        q_des, dq_des = command.q_des, command.dq_des
        if type(q_des) is not np.ndarray or q_des.dtype is not _F8:
            q_des = np.asarray(q_des, dtype=float)
        if type(dq_des) is not np.ndarray or dq_des.dtype is not _F8:
            dq_des = np.asarray(dq_des, dtype=float)
        shape = self._q_des.shape
        if q_des.shape != shape or dq_des.shape != shape:
            raise ValueError(
                f"command needs q_des and dq_des of shape {shape}, got {q_des.shape}, {dq_des.shape}"
            )
        servo = self._servo
        cmd = servo.cmd
        cmd[0] = q_des
        cmd[1] = dq_des
        notes: list[str] = list(command.interventions)
        mode = command.mode
        hold = mode is _HOLD
        if not hold:
            finite, n_clamped = servo()
            if not finite:
                notes.append("non-finite command replaced by HOLD")
                hold = True
            else:
                self._hold_q = None
                if n_clamped:
                    des = servo.des
                    for k in np.flatnonzero(des[0] != q_des):
                        notes.append(
                            f"{self.index.joint_names[k]}: q_des {q_des[k]:.4f} clamped to {des[0, k]:.4f}"
                        )
                    for k in np.flatnonzero(des[1] != dq_des):
                        notes.append(
                            f"{self.index.joint_names[k]}: dq_des {dq_des[k]:.4f} clamped to {des[1, k]:.4f}"
                        )
                self._des[:] = servo.des
        if hold:
            if self._hold_q is None:
                self._hold_q = self._q_des.copy()
            self._q_des[:] = self._hold_q
            self._dq_des[:] = 0.0
            self._servo.controls(self._des)
            mode = _HOLD
        applied = self._des.copy()
        # positional, in Command's field order (half the cost of keywords)
        return Command(command.t, applied[0], applied[1], mode, command.seq, notes)

    def step(self, duration_s: float) -> None:
        """Integrate round(duration/timestep) physics steps (at least one)."""
        n = max(1, round(duration_s / self._dt))
        if self.capture_mode == "plugin" and self._use_sensors:
            self._step_captured(n)
        elif self._plugin:  # without sensors: one mj_step call
            self._step_native(n)
        else:
            self._step_python(n)

    @property
    def slip_m(self) -> np.ndarray:
        """Accumulated slip per finger since reset [m] (see :class:`SimTruth`)."""
        return np.array(self._slip_state if self._plugin else self._slip)

    def _step_captured(self, n: int) -> None:
        """n physics steps with the law and the captures inside mj_step: one call (per stretch of at most
        ``_chunk`` steps), then the captures made go to the sensors."""
        m, d, chunk, header = self.model, self.data, self._chunk, self._cap.header
        while n > 0:
            k = min(n, chunk)
            mujoco.mj_step(m, d, k)
            n -= k
            if header[1] != self._seen_total:
                self._collect()

    def _collect(self) -> None:
        """The plugin's new captures to the sensors, each sensor's in capture order (the sensors draw the
        frames' noise from their own streams, so the order across sensors does not matter)."""
        cap, sensors, seen = self._cap, self.sensors, self._seen
        n = len(sensors.tactile)
        for j, made in enumerate(cap.clocks[:, 4].tolist()):
            made = int(made)
            if made - seen[j] > CAPTURE_RING:
                raise RuntimeError(f"sensor {j}: {made - seen[j]} captures overflowed the plugin's ring")
            for c in range(seen[j], made):
                slot = c % CAPTURE_RING
                if j < n:
                    s = sensors.tactile[j]
                    row, X, nu = self._slot_views[j][slot]
                    T_af = self._T_af0[j] @ row[7:23].reshape(4, 4) if s.needs_pose else None
                    s.capture(float(row[0]), T_af, nu, bool(row[26]), X)
                else:
                    row = cap.vision[slot]
                    T = _EYE4.copy()
                    T[:3, :3] = row[4:13].reshape(3, 3)
                    T[:3, 3] = row[1:4]
                    sensors.vision.capture(float(row[0]), T)
            seen[j] = made
        self._seen_total = float(cap.header[1])
        sensors.captured()

    def _step_native(self, n: int) -> None:
        """n physics steps with the law inside mj_step, the captures from Python: one call per stretch
        between sensor frames."""
        m, d = self.model, self.data
        sensors = self.sensors if self._use_sensors else None
        if sensors is None:
            mujoco.mj_step(m, d, n)
            return
        dt = self._dt
        while n > 0:
            # steps until the first step that ends at or after the next frame time (the Python path
            # samples after that step too); the margin absorbs rounding of t/dt
            k = min(n, max(1, math.ceil((sensors.next_due_s - d.time) / dt - 1e-6)))
            mujoco.mj_step(m, d, k)
            n -= k
            if d.time >= sensors.next_due_s:
                self._sample_sensors()

    def _step_python(self, n: int) -> None:
        m, d = self.model, self.data
        flex = self.flexure
        slip = self._track_slip
        sensors = self.sensors if self._use_sensors else None
        for _ in range(n):
            mujoco.mj_step(m, d)
            flex()
            if slip:
                self._accumulate_slip()
            if sensors is not None and d.time >= sensors.next_due_s:
                self._sample_sensors()

    def close(self) -> None:
        """Nothing to release (the model lives in memory)."""
        self.sensors = None

    # ------------------------------------------------------------------------------------------------
    # Internals

    def _scan_contact_list(self, d: mujoco.MjData, nu_f: np.ndarray, in_contact: np.ndarray) -> None:
        """Fill ν_f (n, 3; kept for fingers without contact) and the contact flags (n,) from the deepest
        dome–object contact of each finger in ``d``'s contact list."""
        in_contact[:] = False
        if d.ncon == 0:
            return
        con = d.contact
        pf, dome = self._pair_dict, self.index.dome_geom
        # Python scalars and a dict: a frame has a handful of contacts, and numpy's per-element access
        # would dominate.
        best: dict[int, tuple[float, int, bool]] = {}
        for c, ((g1, g2), dist) in enumerate(zip(con.geom.tolist(), con.dist.tolist(), strict=True)):
            i = pf.get((g1, g2))
            if i is not None and (i not in best or dist < best[i][0]):
                best[i] = (dist, c, g1 == dome[i])
        frame, xmat, tip = con.frame, d.xmat, self.index.tip_body
        for i, (_, c, dome_is_geom1) in best.items():
            # The contact normal points from geom1 to geom2; ν points from the dome into the object.
            nrm = frame[c, :3]
            nu_f[i] = xmat[tip[i]].reshape(3, 3).T @ (nrm if dome_is_geom1 else -nrm)
            in_contact[i] = True

    def _sample_sensors(self) -> None:
        if self.sensors is None or not self._use_sensors:
            return
        d, idx = self.data, self.index
        f = self.flexure
        if self._plugin:
            f()  # the readings of the current state (the plugin keeps none)
        else:
            self._scan_contact_list(d, self._nu_f, self._in_contact)
        np.matmul(self._T_af0, f.T_f0f, out=self._T_af)
        T = self._T_wo
        T[:3, :3] = d.xmat[idx.object_body].reshape(3, 3)
        T[:3, 3] = d.xpos[idx.object_body]
        self.sensors.sample(d.time, self._T_af, self._nu_f, self._in_contact, T, f.X_f0f)

    def _accumulate_slip(self) -> None:
        """slip_i += ‖tangential relative velocity‖·dt at finger i's dome–object contacts.

        The tangential rows of an elliptic-cone contact constraint are J·q̇ = the relative velocity of
        the two surfaces at the contact point along the contact tangents, which MuJoCo has already
        computed (``efc_vel``); summed over a finger's contact points (one for a smooth convex object).
        """
        d = self.data
        ncon = d.ncon
        if ncon == 0:
            return
        con = d.contact
        pf, slip, dt = self._pair_dict, self._slip, self._dt
        v = d.efc_vel.tolist()
        # A plain loop on Python scalars: a step has a handful of contacts, and numpy's per-call cost would
        # dominate.
        for (g1, g2), a in zip(con.geom.tolist(), con.efc_address.tolist(), strict=True):
            i = pf.get((g1, g2))
            if i is not None and a >= 0:
                v1, v2 = v[a + 1], v[a + 2]
                slip[i] += math.sqrt(v1 * v1 + v2 * v2) * dt

    # ------------------------------------------------------------------------------------------------
    # Ground truth and checks

    def truth(self) -> SimTruth:
        """Ground truth at the current state, recomputed consistently on a scratch copy of the data.

        The scratch data gets the current state (mj_setState of the integration state: everything
        mj_forward reads) and is brought forward; the kinematic fields are then one compiled evaluation
        on its arrays and the contact fields a loop on Python floats over its contact list. Without a C
        compiler this is :meth:`truth_reference`, which gives the same numbers (to rounding:
        tests/sim/test_contact_truth.py).
        """
        if self._truth_eval is None:
            return self.truth_reference()
        m, idx, s = self.model, self.index, self._scratch
        mujoco.mj_getState(m, self.data, self._state, _TRUTH_STATE)
        mujoco.mj_setState(m, s, self._state, _TRUTH_STATE)
        mujoco.mj_forward(m, s)
        if self._plugin:
            self.flexure()  # F_f0 of the current state (on the Python path it is already current)
        self._truth_eval()
        out = self._truth_out.copy()
        n = idx.n_fingers
        k = 22 + 16 * n
        T_wa = out[22:k].reshape(n, 4, 4)
        T_wf = out[k : k + 16 * n].reshape(n, 4, 4)
        return SimTruth(
            t=float(s.time),
            T_wo=out[:16].reshape(4, 4),
            V_wo=out[16:22],
            env_q=self._env_q(s),
            q=s.qpos[self._hand_qadr],
            dq=s.qvel[self._hand_dadr],
            T_wa=T_wa,
            T_wf=T_wf,
            T_af=out[k + 16 * n : k + 32 * n].reshape(n, 4, 4),
            F_flex_w=out[k + 32 * n :].reshape(n, 6),
            F_flex_f0=self.flexure.F_f0.copy(),
            slip_m=self.slip_m,
            **self._contact_truth_floats(s, T_wa, T_wf),
        )

    def _contact_truth_floats(
        self, s: mujoco.MjData, T_wa: np.ndarray, T_wf: np.ndarray
    ) -> dict[str, np.ndarray]:
        """:meth:`_contact_truth` on Python floats: a handful of contacts, each a few products, for which
        numpy's per-call cost would dominate."""
        m, idx = self.model, self.index
        n = idx.n_fingers
        nan3 = [math.nan] * 3
        point, normal = [nan3] * n, [nan3] * n
        F = [[0.0] * 6 for _ in range(n)]
        pen = [0.0] * n
        present = [False] * n
        f6 = self._f6
        con = s.contact
        pf, is_obj = self._pair_dict, self._geom_is_object
        for c, ((g1, g2), dist) in enumerate(zip(con.geom.tolist(), con.dist.tolist(), strict=True)):
            i = pf.get((g1, g2))
            if i is None:
                continue
            mujoco.mj_contactForce(m, s, c, f6)
            fr = con.frame[c].tolist()  # rows: normal (geom1 → geom2), tangents
            a, b, e = f6[0], f6[1], f6[2]
            sign = 1.0 if is_obj[g2] else -1.0
            fx = sign * (fr[0] * a + fr[3] * b + fr[6] * e)
            fy = sign * (fr[1] * a + fr[4] * b + fr[7] * e)
            fz = sign * (fr[2] * a + fr[5] * b + fr[8] * e)
            px, py, pz = con.pos[c].tolist()
            Fi = F[i]
            Fi[0] += py * fz - pz * fy
            Fi[1] += pz * fx - px * fz
            Fi[2] += px * fy - py * fx
            Fi[3] += fx
            Fi[4] += fy
            Fi[5] += fz
            if not present[i] or -dist > pen[i]:
                present[i] = True
                pen[i] = max(0.0, -dist)
                point[i] = [px, py, pz]
                normal[i] = [-sign * fr[0], -sign * fr[1], -sign * fr[2]]  # the object's outward normal
        # ν = R_wfᵀ (−n); {w} → {a}: f_a = Rᵀ f, m_a = Rᵀ (m − p × f) (R, p of T_wa), per finger on floats
        nu, F_a = [], []
        for Rf, Ta, (nx, ny, nz), (mx, my, mz, fx, fy, fz) in zip(
            T_wf.tolist(), T_wa.tolist(), normal, F, strict=True
        ):
            nu.append([-(Rf[0][k] * nx + Rf[1][k] * ny + Rf[2][k] * nz) for k in range(3)])
            px, py, pz = Ta[0][3], Ta[1][3], Ta[2][3]
            ux, uy, uz = mx - (py * fz - pz * fy), my - (pz * fx - px * fz), mz - (px * fy - py * fx)
            F_a.append(
                [Ta[0][k] * ux + Ta[1][k] * uy + Ta[2][k] * uz for k in range(3)]
                + [Ta[0][k] * fx + Ta[1][k] * fy + Ta[2][k] * fz for k in range(3)]
            )
        return {
            "in_contact": np.array(present),
            "contact_point_w": np.array(point),
            "contact_normal_w": np.array(normal),
            "nu_f": np.array(nu),
            "F_con_w": np.array(F),
            "F_con_a": np.array(F_a),
            "penetration_m": np.array(pen),
        }

    def truth_reference(self) -> SimTruth:
        """:meth:`truth` in numpy on a full copy of the data (the reference, and the path without a C
        compiler)."""
        m, idx = self.model, self.index
        s = self._scratch
        mujoco.mj_copyData(s, m, self.data)
        mujoco.mj_forward(m, s)
        n = idx.n_fingers
        ob = idx.object_body
        T_wo = _pose(s.xpos[ob], s.xmat[ob])
        V = np.empty(6)
        V[:3] = s.cvel[ob, :3]
        # spatial v = v(c) − ω × c, with c the point cvel refers to (the subtree COM of the root)
        V[3:] = s.cvel[ob, 3:] - _cross(V[:3], s.subtree_com[self._body_root[ob]])
        T_wa = _poses(s.xpos[idx.anchor_body], s.xmat[idx.anchor_body])
        T_wf = _poses(s.xpos[idx.tip_body], s.xmat[idx.tip_body])
        R_wa, p_wa = T_wa[:, :3, :3], T_wa[:, :3, 3]
        T_af = np.tile(np.eye(4), (n, 1, 1))
        T_af[:, :3, :3] = np.einsum("nji,njk->nik", R_wa, T_wf[:, :3, :3])
        T_af[:, :3, 3] = np.einsum("nji,nj->ni", R_wa, T_wf[:, :3, 3] - p_wa)
        if self._plugin:
            self.flexure()  # F_f0 of the current state (on the Python path it is already current)
        F_f0 = self.flexure.F_f0.copy()
        # {f0} → {w}: F_w = (R m + p × R f, R f) for T_wf0 = (R, p)
        T_wf0 = np.einsum("nij,njk->nik", T_wa, idx.T_af0)
        R0, p0 = T_wf0[:, :3, :3], T_wf0[:, :3, 3]
        f_w = np.einsum("nij,nj->ni", R0, F_f0[:, 3:])
        F_flex_w = np.concatenate([np.einsum("nij,nj->ni", R0, F_f0[:, :3]) + _cross(p0, f_w), f_w], axis=1)
        return SimTruth(
            t=float(s.time),
            T_wo=T_wo,
            V_wo=V,
            env_q=self._env_q(s),
            q=s.qpos[idx.hand_qpos_adr].copy(),
            dq=s.qvel[idx.hand_dof_adr].copy(),
            T_wa=T_wa,
            T_wf=T_wf,
            T_af=T_af,
            F_flex_w=F_flex_w,
            F_flex_f0=F_f0,
            slip_m=self.slip_m,
            **self._contact_truth(s, T_wa, T_wf),
        )

    def _contact_truth(self, s: mujoco.MjData, T_wa: np.ndarray, T_wf: np.ndarray) -> dict[str, np.ndarray]:
        """The contact fields of :class:`SimTruth` from the contact list of ``s`` (after ``mj_forward``),
        given the anchor and fingertip poses (n×4×4): per finger the contact wrench summed over its
        dome–object contacts, and the point, normal, ν_f and penetration of the deepest one."""
        m, idx = self.model, self.index
        n = idx.n_fingers
        point = np.full((n, 3), np.nan)
        normal = np.full((n, 3), np.nan)
        nu = np.full((n, 3), np.nan)
        F_con_w = np.zeros((n, 6))
        pen = np.zeros(n)
        present = np.zeros(n, dtype=bool)
        f6 = np.zeros(6)
        con = s.contact
        geom, pos, frames, dist = con.geom, con.pos, con.frame, con.dist
        for c in range(s.ncon):
            g1, g2 = geom[c]
            i = int(self._pair_finger[g1, g2])
            if i < 0:
                continue
            mujoco.mj_contactForce(m, s, c, f6)
            frame = frames[c].reshape(3, 3)
            obj_is_g2 = idx.geom_is_object[g2]
            f_obj = frame.T @ f6[:3] if obj_is_g2 else -(frame.T @ f6[:3])
            F_con_w[i, :3] += _cross(pos[c], f_obj)
            F_con_w[i, 3:] += f_obj
            if not present[i] or -dist[c] > pen[i]:
                present[i] = True
                pen[i] = max(0.0, -dist[c])
                out = -frame[0] if obj_is_g2 else frame[0]  # the object's outward normal
                point[i], normal[i] = pos[c], out
                nu[i] = T_wf[i, :3, :3].T @ (-out)
        R_wa, p_wa = T_wa[:, :3, :3], T_wa[:, :3, 3]
        # {w} → {a}: f_a = Rᵀ f, m_a = Rᵀ (m − p × f)
        F_con_a = np.concatenate(
            [
                np.einsum("nji,nj->ni", R_wa, F_con_w[:, :3] - _cross(p_wa, F_con_w[:, 3:])),
                np.einsum("nji,nj->ni", R_wa, F_con_w[:, 3:]),
            ],
            axis=1,
        )
        return {
            "in_contact": present,
            "contact_point_w": point,
            "contact_normal_w": normal,
            "nu_f": nu,
            "F_con_w": F_con_w,
            "F_con_a": F_con_a,
            "penetration_m": pen,
        }

    def _env_q(self, d: mujoco.MjData) -> np.ndarray:
        a = self.index.object_qpos_adr
        return d.qpos[a[0] : a[0] + 7].copy() if self.index.env_type == "free" else d.qpos[a].copy()

    def warnings(self) -> dict[str, int]:
        """MuJoCo's warnings since the last reset (``mj_resetData`` clears them), by name: count."""
        return {mujoco.mjtWarning(k).name: int(w.number) for k, w in enumerate(self.data.warning) if w.number}
