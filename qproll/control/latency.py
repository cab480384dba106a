"""Joint readings predicted forward over the hand's latency, from the commands already sent.

A command written at t takes effect ``command_s`` later and a joint reading is ``state_s`` old when it
arrives (``plant.latency`` of the task: what the hand's driver measures, and what the simulated plant
models). The position servos follow their targets closely, so between the reading's capture time t_c and
the moment this tick's command takes effect the joints move by what the targets already in flight moved:

    q̂ = q(t_c) + q_cmd(last sent) − q_cmd(in force at t_c),

the command in force at t_c being the last one sent at or before t_c − command_s. Rates are kept as
read. With no latency the readings pass through untouched.
"""

from __future__ import annotations

import dataclasses
from collections import deque

import numpy as np

from qproll.control.plant import Observation


class JointPredictor:
    """See the module docstring. ``command_s``, ``state_s``: the latencies [s]."""

    def __init__(self, command_s: float = 0.0, state_s: float = 0.0, keep: int = 256) -> None:
        self.command_s = float(command_s)
        self.state_s = float(state_s)
        self.active = self.command_s > 0.0 or self.state_s > 0.0
        self._sent: deque[tuple[float, np.ndarray]] = deque(maxlen=keep)
        self._t_last: float | None = None

    @classmethod
    def for_task(cls, task: object) -> JointPredictor:
        lat = task.plant.hand_latency(task._base_dir)  # type: ignore[attr-defined]
        return cls(lat.command_s, lat.state_s)

    def __call__(self, obs: Observation, q_last_sent: np.ndarray) -> Observation:
        """``obs`` with its joint positions predicted; ``q_last_sent`` [rad] is the command sent at the
        previous call (the controller's command state before this tick)."""
        if not self.active:
            return obs
        if self._t_last is not None and obs.t <= self._t_last:
            self._sent.clear()  # a new run: the clock started again
        elif self._t_last is not None:
            self._sent.append((self._t_last, np.array(q_last_sent, float)))
        self._t_last = obs.t
        if not self._sent:
            return obs
        t_in_force = obs.joints.t_capture - self.command_s
        q_then = None
        for t, q in self._sent:
            if t <= t_in_force:
                q_then = q
            else:
                break
        if q_then is None:
            return obs  # the reading is older than every command kept: nothing to add
        q = obs.joints.q + (self._sent[-1][1] - q_then)
        return dataclasses.replace(obs, joints=dataclasses.replace(obs.joints, q=q))
