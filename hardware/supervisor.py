"""Safety supervisor between the controller and the hand: pure logic, no sockets, the clock injected.

Per command (``filter``): reject non-finite or wrongly shaped commands, clamp positions to the soft
limits, then limit the applied command stream's velocity and acceleration (a step in the desired
position is followed at the limits and may overshoot it by about v_max²/(2·a_max), never past the soft
limits: shaping the motion is the controller's job, bounding it is the supervisor's). Per period (``tick``): the
command watchdog TRACK → REPEAT (the last applied command re-timed, at most ``max_repeats`` times) → HOLD (rates
ramp to zero under the acceleration limit) → STOP, with a :class:`TerminationReason`. Per sensor update
(``update_sensor_ages``): the stale-sensor policy (hold or stop). A latched e-stop that only
:meth:`Supervisor.reset_estop` clears. :func:`shutdown_trajectory` plans the move to the safe posture.

Every intervention comes back with its reason as an :class:`Intervention`; the driver logs them and keeps
desired and applied commands side by side.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field

import numpy as np

from hardware.config import HardwareConfig
from hardware.states import SupervisorState, TerminationReason, WireMode
from qproll.control.plant import Command, CommandMode


@dataclass(frozen=True)
class Intervention:
    """One thing the supervisor did to the command stream, at supervisor time ``t`` [s]."""

    t: float
    kind: str  # clamp_position | limit_velocity | limit_acceleration | invalid | repeat | hold | stop | estop | resume | stale | fresh
    reason: str

    def __str__(self) -> str:
        return f"{self.kind}: {self.reason}"


@dataclass(frozen=True)
class Limits:
    """Resolved per-joint limits: hard and soft positions [rad], velocity [rad/s], acceleration [rad/s²]."""

    hard_min: np.ndarray
    hard_max: np.ndarray
    soft_min: np.ndarray
    soft_max: np.ndarray
    v_max: np.ndarray
    a_max: np.ndarray

    @classmethod
    def resolve(cls, cfg: HardwareConfig, hand_min: np.ndarray, hand_max: np.ndarray) -> Limits:
        """Combine the config with the hand's own hard limits (from HAND_INFO).

        Raises ``ValueError`` when a configured limit lies outside the hand's hard limits or when the
        lengths do not match the hand's joint count.
        """
        n = len(hand_min)
        hmin, hmax = np.asarray(hand_min, float), np.asarray(hand_max, float)
        if cfg.hard_min_rad is not None:
            cmin, cmax = _n(cfg.hard_min_rad, n, "hard_min_rad"), _n(cfg.hard_max_rad, n, "hard_max_rad")
            if np.any(cmin < hmin) or np.any(cmax > hmax):
                raise ValueError("configured hard limits exceed the hand's own hard limits")
            hmin, hmax = cmin, cmax
        if cfg.soft_min_rad is not None:
            smin, smax = _n(cfg.soft_min_rad, n, "soft_min_rad"), _n(cfg.soft_max_rad, n, "soft_max_rad")
        else:
            smin, smax = hmin + cfg.soft_margin_rad, hmax - cfg.soft_margin_rad
        if np.any(smin < hmin) or np.any(smax > hmax) or np.any(smin >= smax):
            raise ValueError("soft limits must lie strictly inside the hard limits (check soft_margin_rad)")
        return cls(
            hmin,
            hmax,
            smin,
            smax,
            _n(cfg.max_velocity_rad_s, n, "max_velocity_rad_s"),
            _n(cfg.max_acceleration_rad_s2, n, "max_acceleration_rad_s2"),
        )


def _n(x: float | Sequence[float], n: int, what: str) -> np.ndarray:
    a = np.broadcast_to(np.asarray(x, float), (n,)) if np.ndim(x) == 0 else np.asarray(x, float)
    if a.shape != (n,):
        raise ValueError(f"{what} has {a.size} entries for {n} joints")
    return np.array(a, dtype=float)


@dataclass
class SupervisorOutput:
    """What to send: the applied command, its wire mode, and the interventions that shaped it."""

    command: Command
    wire_mode: WireMode
    interventions: list[Intervention] = field(default_factory=list)


class Supervisor:
    """Filters the controller's command stream. Not thread-safe: the driver serialises the calls.

    Args:
        limits: resolved joint limits.
        cfg: the watchdog and stale-sensor settings are read from it.
        n_fingers: number of tactile sensors.
        clock: monotonic time [s]; injected so tests can drive it.
    """

    def __init__(
        self, limits: Limits, cfg: HardwareConfig, n_fingers: int, clock: Callable[[], float]
    ) -> None:
        self.limits = limits
        self.cfg = cfg
        self.n_fingers = n_fingers
        self.clock = clock
        self.period_s = cfg.period_s
        tl = cfg.stale_limit_tactile_s
        self.tactile_limits_s = _n(tl, n_fingers, "stale_limit_tactile_s")
        n = len(limits.soft_min)
        self._q = np.zeros(n)  # last applied position target
        self._v = np.zeros(n)  # velocity of the applied stream
        self._dq = np.zeros(n)  # last applied rate target
        self._t_applied = 0.0
        self._t_fresh = 0.0
        self._t_sent = 0.0
        self._repeats = 0
        self._wd = SupervisorState.TRACK  # watchdog: TRACK, REPEAT, HOLD or STOP
        self._t_hold = 0.0
        self._estop = False
        self.reason = TerminationReason.NONE
        self.reason_text = ""
        self.stale: list[str] = []  # names of the sensors that are stale now
        self._t_stale = 0.0
        self._seq = 0
        self.started = False
        # Between activation and the controller's first command the stream holds the activation posture
        # (keeping the hand's own watchdog fed) without escalating: the controller is not late, it has not
        # started. ``first_command_timeout_s`` bounds that wait.
        self._armed = False
        self._t_armed = 0.0

    # -- state -------------------------------------------------------------------------------------

    @property
    def state(self) -> SupervisorState:
        """ESTOP beats STOP beats HOLD (watchdog or stale sensor) beats REPEAT beats TRACK."""
        if self._estop:
            return SupervisorState.ESTOP
        if self._wd in (SupervisorState.STOP, SupervisorState.HOLD, SupervisorState.REPEAT):
            return self._wd
        if self.stale:
            return SupervisorState.HOLD
        return SupervisorState.TRACK

    @property
    def hold_reason(self) -> str | None:
        """What the controller is told (``Observation.hold_reason``), or None while tracking."""
        s = self.state
        if s is SupervisorState.TRACK:
            return None
        if s is SupervisorState.REPEAT:
            return None  # transient: the controller is merely late, it should carry on
        if self.stale and s is SupervisorState.HOLD:
            return f"hold: stale {', '.join(self.stale)}"
        return f"{s.value}: {self.reason.name.lower()} ({self.reason_text})"

    @property
    def last_applied(self) -> np.ndarray:
        return self._q.copy()

    def start(self, q_measured: np.ndarray) -> None:
        """Begin tracking from the measured posture (the applied stream starts there at rest)."""
        now = self.clock()
        self._q = np.clip(np.asarray(q_measured, float), self.limits.hard_min, self.limits.hard_max)
        self._v[:] = 0.0
        self._dq[:] = 0.0
        self._t_applied = self._t_fresh = self._t_sent = now
        self._repeats = 0
        if self._wd is not SupervisorState.STOP:
            self._wd = SupervisorState.TRACK
        self.started = True
        self._armed, self._t_armed = True, now

    def clear_stop(self) -> None:
        """Leave STOP (after an explicit re-activation). The e-stop latch is not touched."""
        if self._wd is SupervisorState.STOP:
            self._wd = SupervisorState.HOLD
            self._t_hold = self.clock()
            if not self._estop:
                self.reason, self.reason_text = TerminationReason.NONE, ""

    # -- e-stop ------------------------------------------------------------------------------------

    def estop(self, why: str, reason: TerminationReason = TerminationReason.ESTOP) -> list[Intervention]:
        """Latch the e-stop. Idempotent."""
        if self._estop:
            return []
        self._estop = True
        self.reason, self.reason_text = reason, why
        return [Intervention(self.clock(), "estop", why)]

    @property
    def estopped(self) -> bool:
        return self._estop

    def reset_estop(self) -> list[Intervention]:
        """Explicitly clear the latch. The stream then HOLDs until a fresh command arrives."""
        if not self._estop:
            return []
        self._estop = False
        now = self.clock()
        self._wd, self._t_hold = SupervisorState.HOLD, now
        self._t_fresh = now
        self.reason, self.reason_text = TerminationReason.NONE, ""
        return [Intervention(now, "estop", "reset explicitly; holding until a fresh command")]

    def stop(self, reason: TerminationReason, why: str) -> list[Intervention]:
        """Enter STOP (terminal until :meth:`clear_stop`)."""
        if self._wd is SupervisorState.STOP or self._estop:
            return []
        self._wd = SupervisorState.STOP
        self.reason, self.reason_text = reason, why
        return [Intervention(self.clock(), "stop", f"{reason.name.lower()}: {why}")]

    # -- command path ------------------------------------------------------------------------------

    def filter(self, desired: Command) -> SupervisorOutput:
        """Turn the controller's desired command into the applied one."""
        now = self.clock()
        ivs: list[Intervention] = []
        n = len(self._q)
        q_d = np.asarray(desired.q_des, float).reshape(-1)
        dq_d = np.asarray(desired.dq_des, float).reshape(-1)
        valid = (
            q_d.shape == (n,)
            and dq_d.shape == (n,)
            and np.all(np.isfinite(q_d))
            and np.all(np.isfinite(dq_d))
        )
        if self._estop or self._wd is SupervisorState.STOP:
            return self._stop_output(now, ivs)
        if not valid:
            # Not a fresh command: the watchdog keeps counting, so a stream of bad commands ends in STOP.
            ivs.append(
                Intervention(now, "invalid", f"non-finite or wrongly shaped command (expected {n} joints)")
            )
            return self._substitute(now, ivs)
        self._t_fresh = now
        self._repeats = 0
        self._armed = False
        if self._wd is not SupervisorState.TRACK:
            # Back from a few repeats is routine jitter ("recovered", logged quietly); from HOLD it is news.
            kind = "resume" if self._wd is SupervisorState.HOLD else "recovered"
            ivs.append(Intervention(now, kind, f"fresh command after {self._wd.value}"))
            self._wd = SupervisorState.TRACK
            if not self.stale:
                self.reason, self.reason_text = TerminationReason.NONE, ""
        if self.stale or desired.mode is CommandMode.HOLD:
            if self.stale:
                ivs.append(Intervention(now, "hold", f"stale {', '.join(self.stale)}"))
            return self._hold_output(now, ivs, desired.seq)
        return self._track_output(now, q_d, dq_d, ivs, desired.seq)

    def tick(self) -> SupervisorOutput | None:
        """Run the watchdog once per period; returns a substitute command to send, or None."""
        now = self.clock()
        if not self.started:
            return None
        if self._estop or self._wd is SupervisorState.STOP:
            return self._stop_output(now, []) if now - self._t_sent >= 0.9 * self.period_s else None
        if self._armed:
            if now - self._t_armed > self.cfg.first_command_timeout_s:
                self._armed = False
                ivs = self.stop(
                    TerminationReason.COMMAND_TIMEOUT,
                    f"no first command within {self.cfg.first_command_timeout_s} s",
                )
                return self._stop_output(now, ivs)
            if now - self._t_sent >= 0.9 * self.period_s:
                return self._hold_output(now, [], self._seq)
            return None
        late = now - self._t_fresh > self.cfg.late_after_s
        if not late:
            if self.stale and now - self._t_sent >= 0.9 * self.period_s:
                return self._hold_output(now, [], self._seq)
            return None
        if now - self._t_sent < 0.9 * self.period_s:
            return None  # something went out this period already
        return self._substitute(now, [])

    def _substitute(self, now: float, ivs: list[Intervention]) -> SupervisorOutput:
        """No fresh command: repeat (bounded), then hold, then stop."""
        if self._wd is SupervisorState.TRACK:
            self._wd = SupervisorState.REPEAT
            self._repeats = 0
        if self._wd is SupervisorState.REPEAT:
            if self._repeats < self.cfg.max_repeats and not self.stale:
                self._repeats += 1
                ivs.append(
                    Intervention(
                        now, "repeat", f"command late: repeat {self._repeats}/{self.cfg.max_repeats}"
                    )
                )
                return self._repeat_output(now, ivs)
            self._wd, self._t_hold = SupervisorState.HOLD, now
            self.reason = TerminationReason.COMMAND_TIMEOUT
            self.reason_text = (
                f"no fresh command for {now - self._t_fresh:.4f} s after {self._repeats} repeats"
            )
            ivs.append(Intervention(now, "hold", self.reason_text))
        if self._wd is SupervisorState.HOLD and now - self._t_hold > self.cfg.hold_before_stop_s:
            ivs += self.stop(
                TerminationReason.COMMAND_TIMEOUT,
                f"no fresh command for {now - self._t_fresh:.4f} s (held {now - self._t_hold:.4f} s)",
            )
            return self._stop_output(now, ivs)
        return self._hold_output(now, ivs, self._seq)

    # -- sensors -----------------------------------------------------------------------------------

    def update_sensor_ages(
        self, joints_age_s: float, tactile_ages_s: Sequence[float], object_age_s: float
    ) -> list[Intervention]:
        """Apply the stale-sensor policy to the readings' ages [s] (∞ when never received)."""
        now = self.clock()
        ivs: list[Intervention] = []
        if joints_age_s > self.cfg.hand_lost_after_s:
            ivs += self.stop(TerminationReason.HAND_LOST, f"no joint state for {_age(joints_age_s)}")
        stale = []
        if joints_age_s > self.cfg.stale_limit_joints_s:
            stale.append("joints")
        for i, (a, lim) in enumerate(zip(tactile_ages_s, self.tactile_limits_s, strict=True)):
            if a > lim:
                stale.append(f"tactile[{i}]")
        if object_age_s > self.cfg.stale_limit_object_s:
            stale.append("object")
        if stale and not self.stale:
            self._t_stale = now
        if stale != self.stale:
            ivs.append(
                Intervention(now, "stale" if stale else "fresh", ", ".join(stale) or "all sensors fresh")
            )
        self.stale = stale
        if stale:
            if self.cfg.stale_policy == "stop":
                ivs += self.stop(TerminationReason.STALE_SENSOR, f"stale {', '.join(stale)}")
            elif now - self._t_stale > self.cfg.stale_stop_after_s:
                ivs += self.stop(
                    TerminationReason.STALE_SENSOR,
                    f"stale {', '.join(stale)} for {now - self._t_stale:.3f} s",
                )
            elif self.reason is TerminationReason.NONE:
                self.reason, self.reason_text = TerminationReason.STALE_SENSOR, ", ".join(stale)
        elif self.reason is TerminationReason.STALE_SENSOR and self._wd is SupervisorState.TRACK:
            self.reason, self.reason_text = TerminationReason.NONE, ""
        return ivs

    # -- outputs -----------------------------------------------------------------------------------

    def _dt(self, now: float) -> float:
        # Jittery arrivals must not turn into huge rate estimates: bound dt around the nominal period.
        return min(max(now - self._t_applied, 0.5 * self.period_s), 4.0 * self.period_s)

    def _track_output(
        self, now: float, q_d: np.ndarray, dq_d: np.ndarray, ivs: list[Intervention], seq: int
    ) -> SupervisorOutput:
        L = self.limits
        dt = self._dt(now)
        q_c = np.clip(q_d, L.soft_min, L.soft_max)
        if np.any(q_c != q_d):
            j = np.flatnonzero(q_c != q_d)
            ivs.append(Intervention(now, "clamp_position", f"joints {j.tolist()} clamped to soft limits"))
        v_req = (q_c - self._q) / dt
        v_lo = np.maximum(-L.v_max, self._v - L.a_max * dt)
        v_hi = np.minimum(L.v_max, self._v + L.a_max * dt)
        v = np.clip(v_req, v_lo, v_hi)
        if np.any(v != v_req):
            j = np.flatnonzero(v != v_req)
            by_acc = np.any(np.abs(v_req[j]) <= L.v_max[j])
            kind = "limit_acceleration" if by_acc else "limit_velocity"
            ivs.append(Intervention(now, kind, f"joints {j.tolist()} rate-limited"))
        # Where no rate limit bit, apply the (clamped) target itself: q_prev + ((q_c − q_prev)/dt)·dt is not
        # q_c in floating point, and the stream should land exactly where it was sent.
        q = np.where(v == v_req, q_c, np.clip(self._q + v * dt, L.soft_min, L.soft_max))
        dq = np.clip(dq_d, -L.v_max, L.v_max)
        if np.any(v != v_req):
            dq = v  # the feedforward rate must agree with the rate actually applied
        return self._commit(now, q, (q - self._q) / dt, dq, WireMode.TRACK, ivs, seq)

    def _hold_output(self, now: float, ivs: list[Intervention], seq: int) -> SupervisorOutput:
        """Hold: the applied rate ramps to zero under the acceleration limit, then the position holds."""
        L = self.limits
        dt = self._dt(now)
        dv = np.minimum(np.abs(self._v), L.a_max * dt)
        v = self._v - np.sign(self._v) * dv
        q = np.clip(self._q + v * dt, L.soft_min, L.soft_max)
        return self._commit(now, q, v, v.copy(), WireMode.HOLD, ivs, seq)

    def _repeat_output(self, now: float, ivs: list[Intervention]) -> SupervisorOutput:
        # The last command again, re-timed: the same rate target, its position target advanced at the
        # stream's rate. Freezing the position target instead would be an instant stop of the target,
        # i.e. an unbounded deceleration demand on the servos; HOLD then ramps the rate down.
        L = self.limits
        dt = self._dt(now)
        q = np.clip(self._q + self._v * dt, L.soft_min, L.soft_max)
        return self._commit(now, q, (q - self._q) / dt, self._dq.copy(), WireMode.TRACK, ivs, self._seq)

    def _stop_output(self, now: float, ivs: list[Intervention]) -> SupervisorOutput:
        if not ivs:
            kind = "estop" if self._estop else "stop"
            why = self.reason_text if self._estop else f"{self.reason.name.lower()}: {self.reason_text}"
            ivs = [Intervention(now, kind, why)]
        return self._commit(
            now,
            self._q.copy(),
            np.zeros_like(self._v),
            np.zeros_like(self._dq),
            WireMode.STOP,
            ivs,
            self._seq,
        )

    def _commit(
        self,
        now: float,
        q: np.ndarray,
        v: np.ndarray,
        dq: np.ndarray,
        mode: WireMode,
        ivs: list[Intervention],
        seq: int,
    ) -> SupervisorOutput:
        self._q, self._v, self._dq = q, v, dq
        self._t_applied = self._t_sent = now
        self._seq = seq
        cmd = Command(
            t=now,
            q_des=q.copy(),
            dq_des=dq.copy(),
            mode=CommandMode.TRACK if mode is WireMode.TRACK else CommandMode.HOLD,
            seq=seq,
            interventions=[str(i) for i in ivs],
        )
        return SupervisorOutput(cmd, mode, ivs)


def _age(a: float) -> str:
    return "ever" if math.isinf(a) else f"{a:.3f} s"


def shutdown_trajectory(
    q_start: np.ndarray,
    q_safe: np.ndarray,
    v_max: np.ndarray,
    a_max: np.ndarray,
    period_s: float,
) -> np.ndarray:
    """Joint targets [rad] every ``period_s`` [s] from ``q_start`` to ``q_safe``, shape (N, n_joints).

    A straight line in joint space timed by a trapezoidal profile of the path parameter s ∈ [0, 1],
    scaled so that no joint exceeds its ``v_max`` [rad/s] or ``a_max`` [rad/s²]; starts and ends at rest.
    The last row is exactly ``q_safe``.
    """
    q0, q1 = np.asarray(q_start, float), np.asarray(q_safe, float)
    d = np.abs(q1 - q0)
    if not np.any(d > 1e-12):
        return q1[None, :].copy()
    moving = d > 1e-12
    sv = float(np.min(v_max[moving] / d[moving]))  # max ds/dt
    sa = float(np.min(a_max[moving] / d[moving]))  # max d²s/dt²
    if sv * sv / sa >= 1.0:  # triangular: the cruise rate is never reached
        ta = math.sqrt(1.0 / sa)
        T, sv = 2.0 * ta, sa * ta
    else:
        ta = sv / sa
        T = 1.0 / sv + ta
    t = np.arange(1, math.ceil(T / period_s) + 1) * period_s
    t = np.minimum(t, T)
    s = np.where(
        t < ta,
        0.5 * sa * t**2,
        np.where(t > T - ta, 1.0 - 0.5 * sa * (T - t) ** 2, 0.5 * sa * ta**2 + sv * (t - ta)),
    )
    s[-1] = 1.0
    return q0 + s[:, None] * (q1 - q0)
