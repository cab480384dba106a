"""A small stand-in plant for the driver and emulator tests: first-order joint servos, synthetic sensors.

It implements ``qproll.control.plant.Plant`` so the emulator can serve it exactly as it will serve the MuJoCo
plant. It is *not* a model of rolling: the numbers only need to be deterministic, to move when the joints
move, and to come at realistic sensor rates.

* Joints (3 fingers × 3 joints): each servo follows ``dq = dq_des + (q_des − q)/tau_s``, with the rate
  clipped to ``max_rate_rad_s``, integrated with 1 ms sub-steps; targets are clamped to the hard limits.
* Tactile (every ``1/tactile_rate_hz``): finger i is in contact when its proximal joint is past
  ``contact_q_rad``; the normal force grows linearly past it; the fingertip deflects along the anchor z axis.
* Object (every ``1/vision_rate_hz``): a cylinder spinning about world z by an angle proportional to the
  mean of the distal joints of the fingers in contact (a crude "rolling" ratio).

:func:`fake_task` is the task the loop (``qproll.apps.loop.run_loop``) and its run log are given with it.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from qproll.control.plant import (
    Command,
    CommandMode,
    JointReading,
    ObjectPoseReading,
    Observation,
    TactileReading,
)
from qproll.task.schema import TaskConfig


def _rot_z(a: float) -> np.ndarray:
    c, s = np.cos(a), np.sin(a)
    T = np.eye(4)
    T[:2, :2] = [[c, -s], [s, c]]
    return T


class FakePlant:
    """First-order servo hand with synthetic tactile and vision readings (see the module docstring)."""

    N_FINGERS = 3
    JOINTS_PER_FINGER = 3

    def __init__(
        self,
        tau_s: float = 0.02,
        max_rate_rad_s: float = 6.0,
        tactile_rate_hz: float = 500.0,
        vision_rate_hz: float = 100.0,
        contact_q_rad: float = 0.3,
        contact_stiffness_n_rad: float = 20.0,
        rolling_ratio: float = 0.5,
        substep_s: float = 0.001,
    ) -> None:
        self.tau_s = tau_s
        self.max_rate_rad_s = max_rate_rad_s
        self.tactile_period_s = 1.0 / tactile_rate_hz
        self.vision_period_s = 1.0 / vision_rate_hz
        self.contact_q_rad = contact_q_rad
        self.k = contact_stiffness_n_rad
        self.rolling_ratio = rolling_ratio
        self.substep_s = substep_s
        n = self.N_FINGERS * self.JOINTS_PER_FINGER
        self._names = tuple(
            f"finger{i}_joint{k}" for i in range(self.N_FINGERS) for k in range(self.JOINTS_PER_FINGER)
        )
        self.joint_limits = (np.full(n, -1.5), np.full(n, 1.5))  # hard limits [rad]
        self.q_initial = np.tile([0.0, 0.5, 0.0], self.N_FINGERS)
        self.reset(0)

    # -- Plant interface -----------------------------------------------------------------------------

    @property
    def joint_names(self) -> tuple[str, ...]:
        return self._names

    @property
    def n_fingers(self) -> int:
        return self.N_FINGERS

    @property
    def time(self) -> float:
        return self._t

    def reset(self, seed: int | None = None) -> Observation:
        self._rng = np.random.default_rng(seed)
        self._t = 0.0
        self._q = self.q_initial.copy()
        self._dq = np.zeros_like(self._q)
        self._q_des = self._q.copy()
        self._dq_des = np.zeros_like(self._q)
        self._jseq = 0
        self._tseq = 0
        self._oseq = 0
        self._t_tact = -np.inf
        self._t_vis = -np.inf
        self._sample_sensors(force=True)
        return self.read()

    def read(self) -> Observation:
        return Observation(
            t=self._t,
            joints=JointReading(self._t, self._jseq, self._q.copy(), self._dq.copy()),
            tactile=list(self._tactile),
            object=self._object,
        )

    def write(self, command: Command) -> Command:
        lo, hi = self.joint_limits
        q = np.clip(np.asarray(command.q_des, float), lo, hi)
        dq = np.asarray(command.dq_des, float)
        if command.mode is CommandMode.HOLD:
            dq = np.zeros_like(dq)
        self._q_des, self._dq_des = q, dq
        ivs = [] if np.array_equal(q, command.q_des) else ["plant: q_des clamped to hard limits"]
        return Command(command.t, q.copy(), dq.copy(), command.mode, command.seq, ivs)

    def step(self, duration_s: float) -> None:
        n = max(1, round(duration_s / self.substep_s))
        h = duration_s / n
        for _ in range(n):
            dq = self._dq_des + (self._q_des - self._q) / self.tau_s
            self._dq = np.clip(dq, -self.max_rate_rad_s, self.max_rate_rad_s)
            self._q = self._q + h * self._dq
            self._t += h
        self._jseq += 1
        self._sample_sensors()

    def close(self) -> None:
        pass

    # -- synthetic sensors ----------------------------------------------------------------------------

    def _sample_sensors(self, force: bool = False) -> None:
        # Small tolerance so float accumulation of the sub-steps does not skip a frame.
        if force or self._t - self._t_tact >= self.tactile_period_s - 1e-9:
            self._t_tact = self._t
            self._tseq += 1
            self._tactile = [self._tactile_frame(i) for i in range(self.N_FINGERS)]
        if force or self._t - self._t_vis >= self.vision_period_s - 1e-9:
            self._t_vis = self._t
            self._oseq += 1
            q = self._q.reshape(self.N_FINGERS, self.JOINTS_PER_FINGER)
            contact = q[:, 1] > self.contact_q_rad
            angle = self.rolling_ratio * float(np.mean(q[contact, 2])) if np.any(contact) else 0.0
            T = _rot_z(angle)
            T[2, 3] = 0.05
            self._object = ObjectPoseReading(self._t, self._oseq, True, T)

    def _tactile_frame(self, i: int) -> TactileReading:
        q = self._q[i * self.JOINTS_PER_FINGER : (i + 1) * self.JOINTS_PER_FINGER]
        pen = q[1] - self.contact_q_rad
        contact = bool(pen > 0.0)
        fn = self.k * pen if contact else 0.0
        T_af = np.eye(4)
        T_af[2, 3] = 0.03 + 1e-4 * fn  # dome centre 30 mm along the anchor z axis, deflected by the load
        nu = np.array([np.sin(q[2]), 0.0, np.cos(q[2])])
        F = np.zeros(6)
        F[3:] = fn * nu
        return TactileReading(i, self._t, self._tseq, contact, True, T_af, nu, F)


def fake_task(rate_hz: float = 500.0, **loop: Any) -> TaskConfig:
    """The fake hand as a ``qproll.task.schema.TaskConfig``, for the loop and its run log only: three
    fingers (the hand has no model file, so nothing builds its kinematics), the cylinder turning about
    world z on a hinge, the loop at ``rate_hz`` [Hz] with the other ``loop`` settings given."""
    names = [f"finger{i}" for i in range(FakePlant.N_FINGERS)]
    return TaskConfig.model_validate(
        {
            "name": "fake_hand",
            "hand": {"model_file": "none", "fingers": [{"name": f, "anchor_body": f} for f in names]},
            "object": {
                "shape": {"type": "cylinder", "radius_m": 0.03, "half_length_m": 0.04},
                "mass_kg": 0.08,
                "environment": {"type": "hinge", "axis": [0.0, 0.0, 1.0], "point_m": [0.0, 0.0, 0.0]},
            },
            "initial_grasp": {
                "contacts": [
                    {"finger": f, "azimuth_rad": 2.0 * math.pi * i / len(names)} for i, f in enumerate(names)
                ]
            },
            "motion": {"waypoints": [{"t_s": 0.0, "angle_rad": 0.0}, {"t_s": 1.0, "angle_rad": 0.0}]},
            "loop": {"rate_hz": rate_hz, **loop},
        }
    )
