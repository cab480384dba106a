"""Jerk-limited smoothing of the commanded joint rates with ruckig, and the safe hold.

The QP (or the baseline) asks for joint rates θ̇*. ruckig's velocity interface moves the command state
(q_des, dq_des, ddq_des) towards θ̇* within per-joint velocity [rad/s], acceleration [rad/s²] and jerk
[rad/s³] limits, one control period at a time; the command positions are thereby the integral of the
commanded rates (the paper's "joint velocities integrated to positions"). ruckig does not guarantee
position limits, so positions are clamped afterwards and a clamped joint's rate is zeroed.

The safe hold is the same machinery with θ̇* = 0: the joint rates ramp to zero within the limits and the
positions stop. If ruckig itself fails, the command jumps to a standstill at the current command
position (clamped), which is always defined.
"""

from __future__ import annotations

import math

import numpy as np
from ruckig import ControlInterface, InputParameter, OutputParameter, Result, Ruckig

__all__ = ["CommandSmoother"]


class CommandSmoother:
    """Per-joint jerk-limited command state, one ruckig step per control tick.

    Args:
        dt: control period [s].
        v_max, a_max, j_max: per-joint limits [rad/s, rad/s², rad/s³] (scalars are broadcast).
        q_min, q_max: joint position limits the command is clamped to [rad].

    Attributes:
        q, dq, ddq: the current command state (views kept by the caller are overwritten in place).
        interventions: reasons of clamping or substitution in the last step (empty if none).
    """

    def __init__(self, dt: float, v_max, a_max, j_max, q_min: np.ndarray, q_max: np.ndarray):
        self.n = len(q_min)
        self.dt = float(dt)
        self.q_min = np.asarray(q_min, dtype=float).copy()
        self.q_max = np.asarray(q_max, dtype=float).copy()
        self.v_max = np.broadcast_to(np.asarray(v_max, dtype=float), (self.n,)).copy()
        self.a_max = np.broadcast_to(np.asarray(a_max, dtype=float), (self.n,)).copy()
        self.j_max = np.broadcast_to(np.asarray(j_max, dtype=float), (self.n,)).copy()
        self._otg = Ruckig(self.n, self.dt)
        self._inp = InputParameter(self.n)
        self._out = OutputParameter(self.n)
        self._inp.control_interface = ControlInterface.Velocity
        self._inp.max_velocity = self.v_max.tolist()
        self._inp.max_acceleration = self.a_max.tolist()
        self._inp.max_jerk = self.j_max.tolist()
        self._inp.target_acceleration = [0.0] * self.n
        # the limits as Python floats for the per-tick clamps
        self._v_lo, self._v_hi = (-self.v_max).tolist(), self.v_max.tolist()
        self._q_lo, self._q_hi = self.q_min.tolist(), self.q_max.tolist()
        self.q = np.zeros(self.n)
        self.dq = np.zeros(self.n)
        self.ddq = np.zeros(self.n)
        self.interventions: list[str] = []

    def reset(self, q: np.ndarray, dq: np.ndarray | None = None) -> None:
        """Start the command at joint positions ``q`` [rad] (and rates ``dq``, default 0)."""
        self.q[:] = np.clip(q, self.q_min, self.q_max)
        self.dq[:] = 0.0 if dq is None else np.clip(dq, -self.v_max, self.v_max)
        self.ddq[:] = 0.0
        self._write_state()

    def _write_state(self) -> None:
        self._inp.current_position = self.q.tolist()
        self._inp.current_velocity = self.dq.tolist()
        self._inp.current_acceleration = self.ddq.tolist()

    def step(self, dq_target: np.ndarray) -> bool:
        """Advance the command one period towards the joint rates ``dq_target`` [rad/s].

        Returns False if ruckig failed (the command then stops at the current position, see the module
        docstring); :attr:`interventions` says what was changed.
        """
        self.interventions.clear()
        # On Python floats: ruckig takes and returns lists, and for a handful of joints a list
        # comprehension of comparisons costs a fraction of the numpy calls (np.clip alone ~6 µs, and
        # min/max calls per joint ~8 µs for nine). ±inf are clamped to the limits and NaN, which fails
        # both comparisons, passes on, as np.clip does.
        target = [
            lo if x < lo else hi if x > hi else x
            for x, lo, hi in zip(dq_target.tolist(), self._v_lo, self._v_hi, strict=True)
        ]
        if not math.isfinite(sum(target)):
            self.interventions.append("non-finite rate target: holding")
            target = [0.0] * self.n
        self._inp.target_velocity = target
        try:
            res = self._otg.update(self._inp, self._out)
        except Exception as e:  # ruckig raises on some degenerate inputs; a hold is always defined
            res, err = None, repr(e)
        if res is not Result.Working and res is not Result.Finished:
            if res is not None:
                err = f"ruckig result {res}"
            self.interventions.append(f"smoother failed ({err}): stop at the current command")
            self.dq[:] = 0.0
            self.ddq[:] = 0.0
            np.clip(self.q, self.q_min, self.q_max, out=self.q)
            self._write_state()
            return False
        out = self._out
        q = out.new_position
        self.q[:] = q
        self.dq[:] = out.new_velocity
        self.ddq[:] = out.new_acceleration
        hit = [
            k
            for k, x, lo, hi in zip(range(self.n), q, self._q_lo, self._q_hi, strict=True)
            if x < lo or x > hi
        ]
        if hit:
            self.interventions.append(f"position limit clamp on joints {hit}")
            np.clip(self.q, self.q_min, self.q_max, out=self.q)
            self.dq[hit] = 0.0
            self.ddq[hit] = 0.0
            self._write_state()
        else:
            self._out.pass_to_input(self._inp)
        return True

    def hold(self) -> bool:
        """One period of the safe hold: rates ramp to zero within the limits."""
        return self.step(np.zeros(self.n))
