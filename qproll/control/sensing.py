"""From an :class:`~qproll.control.plant.Observation` to the tick's raw grasp quantities, with explicit
handling of stale and invalid readings.

Per tick :meth:`GraspSensing.update` fills a :class:`TickInputs` from the measured joint angles (anchor poses
and Jacobians by forward kinematics), the latest usable tactile frame of each finger (fingertip pose T_af,
contact direction ν, contact wrench F^a) and the latest usable object pose. Nothing else is built per tick:
the compiled QP assembly reads these arrays directly. The world-frame quantities follow on request
(:meth:`GraspSensing.derive`), and a :class:`~qproll.mechanics.grasp.GraspState` only for the reference
mechanics (:meth:`GraspSensing.grasp_state`, the controller's slow paths and the tests):

* fingertip pose T_wf = T_wa T_af; contact point p = c + r R_wf ν; object normal n = −R_wf ν
  (it points into the dome); contact wrench F_con = Ad_{T_aw}ᵀ F^a (plant.py's sign and frame);
* a tactile frame is identified by its sequence number: a frame already taken is not checked again
  (frames come at 60 Hz, ticks at 500–1000 Hz);
* a reading is *usable* if it is valid, not stale, finite, and (tactile) in contact with a unit ν.
  An unusable reading is replaced by the last usable one while that is younger than its maximum age;
  after that the finger counts as having lost contact, and the tick must hold. A NaN never reaches the
  matrices.
* the object pose keeps being used up to ``max_pose_age_s``; beyond that it is still used for the
  geometry but flagged stale so the controller drops its pose feedback.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from qproll.control.finite import all_finite
from qproll.control.kinematics import HandKinematics
from qproll.control.plant import Observation
from qproll.mechanics.errors import InvalidInputError
from qproll.mechanics.grasp import GRAVITY_W, FingerState, GraspState
from qproll.mechanics.surfaces import Fingertip
from qproll.task.model import environment_from_task, surface_from_task
from qproll.task.schema import TaskConfig

__all__ = ["GraspSensing", "SensedGrasp", "TickInputs"]


@dataclass
class TickInputs:
    """The raw quantities of one tick, where sensing and the hand kinematics write them.

    Attributes:
        T_wa: anchor poses (n, 4, 4) and J: stacked spatial anchor Jacobians (6n, n_q), by forward
            kinematics at the measured joint angles.
        T_af: fingertip poses in the anchor frames (n, 4, 4), nu: contact directions ν in {f} (n, 3),
            F_a: contact wrenches F^a in {a} (n, 6) [N·m, N], from the latest usable tactile frames.
        T_wo: object pose (4, 4), from the latest usable vision frame.

    The QP controller makes these arrays views of its parameter vector (:meth:`QPProblem.tick_inputs
    <qproll.control.qp.problem.QPProblem.tick_inputs>`), so the compiled assembly reads them where sensing
    wrote them, with nothing copied per tick.
    """

    T_wa: np.ndarray
    J: np.ndarray
    T_af: np.ndarray
    nu: np.ndarray
    F_a: np.ndarray
    T_wo: np.ndarray

    @classmethod
    def zeros(cls, n: int, nq: int) -> TickInputs:
        """Inputs of their own (not views of anything) for n fingers and n_q joints."""
        eye = np.tile(np.eye(4), (n, 1, 1))
        return cls(eye, np.zeros((6 * n, nq)), eye.copy(), np.zeros((n, 3)), np.zeros((n, 6)), np.eye(4))


@dataclass
class SensedGrasp:
    """One tick's readings. The grasp is usable when ``hold_reasons`` is empty.

    Attributes:
        notes: readings that were replaced by older ones this tick (for the log).
        pose_fresh: the object pose is recent enough for pose feedback.
    """

    hold_reasons: list[str] = field(default_factory=list)
    notes: list[str] = field(default_factory=list)
    pose_fresh: bool = True
    lost_contact: list[str] = field(default_factory=list)  # fingers among the hold reasons

    @property
    def ok(self) -> bool:
        return not self.hold_reasons


# A tactile wrench beyond this is not a measurement [N, N·m].
MAX_SANE_WRENCH = 1e3


class GraspSensing:
    """Keeps the last usable reading of each sensor; per tick, fills :attr:`inputs`.

    After :meth:`update` the :class:`TickInputs` hold the tick's values (the kinematics is updated into
    them too); :attr:`T_af`, :attr:`nu`, :attr:`F_a` and :attr:`T_wo` are the same arrays. :meth:`derive`
    computes :attr:`T_wf`, :attr:`p_w`, :attr:`n_w`, :attr:`F_w` from them; :meth:`grasp_state` builds the
    :class:`~qproll.mechanics.grasp.GraspState` for the reference mechanics.

    Args:
        task: the task (object, fingers, stiffness, fingertips).
        kinematics: the hand model, in the plant's joint order (its outputs go to ``inputs``).
        inputs: where the tick's raw quantities go (default: arrays of its own).
        max_tactile_age_s: how long a finger may go without a usable tactile frame [s].
        max_pose_age_s: how long the object pose stays fresh for feedback [s].
    """

    def __init__(
        self,
        task: TaskConfig,
        kinematics: HandKinematics,
        inputs: TickInputs | None = None,
        max_tactile_age_s: float = 0.05,
        max_pose_age_s: float = 0.2,
    ):
        self.kin = kinematics
        self.n = len(task.hand.fingers)
        if kinematics.n_fingers != self.n:
            raise InvalidInputError(f"kinematics has {kinematics.n_fingers} anchors for {self.n} fingers")
        self.finger_names = [f.name for f in task.hand.fingers]
        self.surface = surface_from_task(task)
        self.env = environment_from_task(task)
        self.mass_kg = task.object.mass_kg
        self.com_o = np.array(task.object.com_m, dtype=float)
        self.fingertips = [
            Fingertip(f.fingertip.radius_m, np.array(f.fingertip.dome_axis), f.fingertip.cap_half_angle_rad)
            for f in task.hand.fingers
        ]
        self.radius = np.array([f.radius_m for f in self.fingertips])
        self.K_spr = [f.flexure.stiffness.K() for f in task.hand.fingers]
        self.max_tactile_age_s = max_tactile_age_s
        self.max_pose_age_s = max_pose_age_s
        n = self.n
        self.inputs = TickInputs.zeros(n, kinematics.nq) if inputs is None else inputs
        kinematics.bind(self.inputs.T_wa, self.inputs.J)
        self.T_af, self.nu, self.F_a, self.T_wo = (
            self.inputs.T_af,
            self.inputs.nu,
            self.inputs.F_a,
            self.inputs.T_wo,
        )
        self.T_wf = np.tile(np.eye(4), (n, 1, 1))
        self.p_w = np.zeros((n, 3))
        self.n_w = np.zeros((n, 3))
        self.F_w = np.zeros((n, 6))
        self._t_tactile = np.full(n, -math.inf)
        self._seq_tactile = [None] * n
        self._t_pose = -math.inf

    def reset(self) -> None:
        self._t_tactile[:] = -math.inf
        self._seq_tactile = [None] * self.n
        self._t_pose = -math.inf

    @staticmethod
    def _tactile_usable(r) -> bool:
        if not (r.valid and r.in_contact) or r.stale:
            return False
        # NaN fails every comparison below, so each test also rejects non-finite entries
        F = r.F_con_a
        if not (F @ F < MAX_SANE_WRENCH**2 and all_finite(r.T_af)):
            return False
        return abs(float(r.nu_f @ r.nu_f) - 1.0) < 1e-3

    def update(self, obs: Observation) -> SensedGrasp:
        """Take this observation's usable readings (see the module docstring for the policy) and update
        the kinematics. The derived world quantities follow from :meth:`derive`."""
        out = SensedGrasp()
        if obs.hold_reason:
            out.hold_reasons.append(f"plant asks to hold: {obs.hold_reason}")
        j = obs.joints
        if j.stale or j.q.shape != (self.kin.nq,) or not all_finite(j.q):
            out.hold_reasons.append("joint reading stale or invalid")
            return out
        if len(obs.tactile) != self.n:
            out.hold_reasons.append(f"{len(obs.tactile)} tactile readings for {self.n} fingers")
            return out
        for i, r in enumerate(obs.tactile):
            if r.seq == self._seq_tactile[i] and not r.stale:
                continue  # the frame already taken (tactile frames come at 60 Hz, ticks at 500 Hz)
            if self._tactile_usable(r):
                self.T_af[i] = r.T_af
                self.nu[i] = r.nu_f
                self.F_a[i] = r.F_con_a
                self._t_tactile[i] = r.t_capture
                self._seq_tactile[i] = r.seq
                continue
            age = obs.t - self._t_tactile[i]
            why = "no contact" if (r.valid and not r.stale and not r.in_contact) else "invalid or stale frame"
            name = self.finger_names[i]
            if age > self.max_tactile_age_s:
                out.lost_contact.append(name)
                out.hold_reasons.append(
                    f"finger {name} lost contact ({why}; last usable frame {age * 1e3:.0f} ms ago)"
                )
            else:
                out.notes.append(f"finger {name}: {why}, using the frame of {age * 1e3:.0f} ms ago")
        o = obs.object
        if o.valid and not o.stale and all_finite(o.T_wo):
            self.T_wo[:] = o.T_wo
            self._t_pose = o.t_capture
        elif self._t_pose == -math.inf:
            out.hold_reasons.append("no valid object pose yet")
        out.pose_fresh = obs.t - self._t_pose <= self.max_pose_age_s
        if not out.pose_fresh and self._t_pose > -math.inf:
            out.notes.append("object pose stale: pose feedback off")
        if out.hold_reasons:
            return out
        self.kin.update(j.q)
        return out

    def derive(self) -> None:
        """T_wf, p_w, n_w and F_w from the readings of the last :meth:`update`."""
        np.matmul(self.kin.T_wa, self.T_af, out=self.T_wf)
        for i in range(self.n):
            R = self.T_wf[i, :3, :3]
            d = R @ self.nu[i]
            self.n_w[i] = -d
            self.p_w[i] = self.T_wf[i, :3, 3] + self.radius[i] * d
            # F_w = Ad_{T_aw}ᵀ F^a: f = R_wa f^a, m = R_wa m^a + p_wa × f
            Ra, pa = self.kin.T_wa[i, :3, :3], self.kin.T_wa[i, :3, 3]
            f = Ra @ self.F_a[i, 3:]
            self.F_w[i, 3:] = f
            self.F_w[i, :3] = Ra @ self.F_a[i, :3] + np.cross(pa, f)

    def total_force(self) -> np.ndarray:
        """Σ_i f_i, the sum of the contact forces on the object (world) [N]."""
        return np.einsum("nij,nj->i", self.kin.T_wa[:, :3, :3], self.F_a[:, 3:])

    @property
    def t_pose(self) -> float:
        """Capture time of the object pose in use [s] (−∞ before the first valid frame)."""
        return self._t_pose

    def pose_age(self, t: float) -> float:
        """Age of the object pose in use at time ``t`` [s]."""
        return t - self._t_pose

    def grasp_state(self) -> GraspState:
        """The grasp state of the last :meth:`update` (copies), for the mechanics."""
        self.derive()
        fingers = [
            FingerState(
                self.kin.T_wa[i].copy(),
                self.kin.T_af0[i],
                self.T_wf[i].copy(),
                self.K_spr[i],
                self.fingertips[i],
                self.p_w[i].copy(),
                self.n_w[i].copy(),
                self.F_w[i].copy(),
            )
            for i in range(self.n)
        ]
        return GraspState(
            T_wo=self.T_wo.copy(),
            surface=self.surface,
            mass_kg=self.mass_kg,
            com_o=self.com_o,
            gravity_w=GRAVITY_W,
            env=self.env,
            fingers=fingers,
            check=False,
        )
