"""The real hand's driver: ``qproll.control.plant.Plant`` over the wire protocol, behind the safety supervisor.

Lifecycle: ``configure()`` (open the link, HELLO → HAND_INFO, resolve limits) → ``activate()`` (ACTIVATE
→ ACK, wait for every sensor's first reading) → cyclic ``read()`` / ``write()`` / ``step()`` →
``deactivate()`` (shutdown trajectory to the safe posture, then DEACTIVATE) → ``close()``. ``reset(seed)``
runs whatever part of that is needed and asks the hand for its initial grasp.

Threads: a background I/O thread receives datagrams as they arrive (so ``read()`` returns the latest
readings without waiting), runs the supervisor's watchdog once per command period (a controller that is
late gets its last command repeated, then a hold, then a stop, all sent from this thread) and sends
heartbeats. ``write()`` filters and sends at once, from the caller's thread. One lock serialises the
supervisor, the readings and the socket.

Clocks: readings carry capture times on the hand's clock. The driver estimates the hand clock as
``local monotonic + offset``, where ``offset`` is the largest (least delayed) ``t_capture − t_receive`` of the
joint states of the last ~0.5 s, so a hand clock that falls behind is followed within that window. A reading's
age is ``hand_now − t_capture``: it grows when the hand stops sending (dead) and when it keeps re-sending
the same data (frozen), both of which make it stale.

Lockstep (``HardwareConfig.lockstep``, with the emulator in lockstep): the hand's clock is the only clock.
``step(dt)`` sends a heartbeat stamped with the hand's clock + ``dt``, waits for the hand's heartbeat saying
it got there, then runs the period's duties (stale policy, watchdog) at that time; the supervisor and
every reading's age use the hand's clock, and requests are sent once. There is no I/O thread: nothing
happens between the caller's calls, and the caller receives the datagrams while it waits for an answer.
The wall clock then only bounds those waits (``connect_timeout_s``).
"""

from __future__ import annotations

import json
import logging
import math
import os
import select
import sys
import threading
import time
from collections import deque
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from hardware import protocol as P
from hardware.config import HardwareConfig
from hardware.states import HandState, SupervisorState, TerminationReason, WireMode
from hardware.supervisor import Intervention, Limits, Supervisor, SupervisorOutput, shutdown_trajectory
from hardware.transport import UdpEndpoint
from qproll.control.plant import (
    Command,
    JointReading,
    ObjectPoseReading,
    Observation,
    TactileReading,
)
from qproll.mechanics.errors import QprollError

log = logging.getLogger("hardware.driver")

_OFFSET_BUCKET_S = 0.1  # hand-clock offset: max per bucket of this length [s] ...
_OFFSET_BUCKETS = 5  # ... over this many buckets
_RETRY_S = 0.1  # resend period of HELLO / CONTROL / ESTOP until acknowledged
_SPIN_S = 0.0004  # the last part of a wait is spent in short sleeps instead of one long one (less jitter)
_QUIET = frozenset({"clamp_position", "limit_velocity", "limit_acceleration", "repeat", "recovered"})


class HardwareError(QprollError):
    """The hand did not respond as the protocol requires, or refused a request."""


class EStopLatched(HardwareError):
    """The e-stop is latched (on the hand or in the driver); only ``reset_estop()`` clears it."""


@dataclass
class CommandLogRow:
    """Desired and applied commands side by side. ``desired_*`` is None for substitutes the watchdog
    sent on its own (repeat, hold, stop)."""

    t_local: float  # driver monotonic clock when it was sent [s]
    t_hand: float  # estimated hand clock [s]
    desired_q: np.ndarray | None
    desired_dq: np.ndarray | None
    applied_q: np.ndarray
    applied_dq: np.ndarray
    wire_mode: WireMode
    state: SupervisorState
    interventions: tuple[str, ...]
    t_applied: float = math.nan  # supervisor clock when it decided (the time its rate limits use) [s]


class HandDriver:
    """A hand behind the wire protocol, as a ``qproll.control.plant.Plant``.

    Args:
        config: a :class:`HardwareConfig` or the dict of the task's ``plant.hardware`` section.
        clock: monotonic wall clock [s] (injected for tests): the pacing of ``step()``, every wait for the
            hand and, in real time, the supervisor's clock.
    """

    def __init__(
        self, config: HardwareConfig | dict[str, Any], clock: Callable[[], float] = time.monotonic
    ) -> None:
        self.cfg = config if isinstance(config, HardwareConfig) else HardwareConfig.model_validate(config)
        self.clock = clock
        self._lock = threading.RLock()
        self._cv = threading.Condition(self._lock)
        self._phase = "unconfigured"  # → configured → active → inactive → closed
        self.ep: UdpEndpoint | None = None
        self.info: P.HandInfo | None = None
        self.sup: Supervisor | None = None
        self._thread: threading.Thread | None = None
        self._stop_io = threading.Event()
        self._hand_session: int | None = None
        self._acks: dict[tuple[int, int], P.Ack] = {}
        self._awaited: tuple[int, int] | None = None  # (type, seq) of the request waiting for its ACK
        self.hand_state = HandState.IDLE
        self.hand_reason = TerminationReason.NONE
        self.command_log: list[CommandLogRow] = []
        self.interventions: list[Intervention] = []  # changes only; every one is in command_log
        self._last_noted: dict[str, tuple[str, float]] = {}
        self.rtt_s: deque[float] = deque(maxlen=200_000)
        self.state_age_s: deque[float] = deque(maxlen=200_000)  # the joint reading's age at each read()
        self._pending_rtt: dict[int, float] = {}
        self.step_lateness_s: deque[float] = deque(maxlen=200_000)
        self.deadline_misses = 0
        self.steps = 0
        self.io_errors = 0
        self.command_log_dropped = 0
        self._next_deadline: float | None = None
        self._clear_readings()

    # -- lifecycle -------------------------------------------------------------------------------------

    @property
    def phase(self) -> str:
        return self._phase

    def configure(self) -> None:
        """Open the link, greet the hand, read its HAND_INFO and build the supervisor."""
        if self._phase not in ("unconfigured", "closed"):
            return
        key = P.read_key_file(str(self.cfg.key_file)) if self.cfg.key_file is not None else None
        self.info = None
        self.ep = UdpEndpoint(
            self.cfg.bind_host, self.cfg.bind_port, peer=(self.cfg.hand_host, self.cfg.hand_port), key=key
        )
        self._stop_io.clear()
        if not self.cfg.lockstep:
            # The I/O thread must get the GIL within a fraction of a period, not after the default 5 ms.
            sys.setswitchinterval(min(sys.getswitchinterval(), self.cfg.period_s / 4))
            self._thread = threading.Thread(target=self._io_loop, name="hand-driver-io", daemon=True)
            self._thread.start()
        try:
            deadline = self.clock() + self.cfg.connect_timeout_s
            with self._cv:
                while self.info is None:
                    self._send(P.Control(P.ControlAction.HELLO))
                    self._wait(_RETRY_S)
                    if self.clock() > deadline:
                        raise HardwareError(
                            f"no HAND_INFO from {self.cfg.hand_host}:{self.cfg.hand_port} "
                            f"within {self.cfg.connect_timeout_s} s"
                        )
                info = self.info
                limits = Limits.resolve(self.cfg, info.hard_min_rad, info.hard_max_rad)
                self.sup = Supervisor(limits, self.cfg, info.n_fingers, self._now)
                self._clear_readings()
                if info.state is HandState.ESTOP:
                    self._note(self.sup.estop("e-stop latched on the hand"))
            self._phase = "configured"
        except BaseException:
            self._shutdown_io()
            raise

    def activate(self) -> None:
        """Ask the hand to track, wait for every sensor's first reading, start the watchdog."""
        if self._phase == "unconfigured":
            self.configure()
        if self._phase == "active":
            return
        if self._phase not in ("configured", "inactive"):
            raise HardwareError(f"cannot activate from {self._phase}")
        set_realtime(self.cfg.realtime_priority)  # the caller's thread runs the control loop
        sup = self._sup()
        if sup.estopped:
            raise EStopLatched(f"cannot activate: {sup.reason_text}; call reset_estop() explicitly first")
        ack = self._request(P.Control(P.ControlAction.ACTIVATE))
        if ack.result is not P.AckResult.OK:
            raise EStopLatched("the hand refused ACTIVATE (its e-stop is latched)")
        self._wait_first_readings()
        with self._lock:
            sup.clear_stop()
            sup.start(self._joints.q)
            self._phase = "active"
            self._next_deadline = None

    def deactivate(self) -> None:
        """Move to the safe posture along the shutdown trajectory, then ask the hand to go idle."""
        if self._phase != "active":
            return
        sup = self._sup()
        with self._lock:
            can_move = sup.state not in (SupervisorState.ESTOP, SupervisorState.STOP)
            q0 = sup.last_applied
            L = sup.limits
            safe = np.asarray(
                self.cfg.safe_posture_rad
                if self.cfg.safe_posture_rad is not None
                else self.info.q_initial_rad,
                float,
            )
            safe = np.clip(safe, L.soft_min, L.soft_max)
        if can_move:
            try:
                self._move_to(q0, safe)
            except HardwareError as e:
                # Only a lockstep step() raises here: the hand no longer answers its clock.
                log.warning("shutdown motion cut short: %s", e)
        with self._lock:
            reached = np.allclose(sup.last_applied, safe, rtol=0.0, atol=1e-12)
            why = (
                "moved to the safe posture" if reached else "safe posture not reached (stopped where it was)"
            )
            self._note(sup.stop(TerminationReason.SHUTDOWN, f"deactivated: {why}"))
            self._send_output(sup.filter(Command(self.time, sup.last_applied, np.zeros(len(q0)))), None)
        try:
            self._request(P.Control(P.ControlAction.DEACTIVATE))
        except HardwareError as e:
            log.warning("hand did not acknowledge DEACTIVATE: %s", e)
        self._phase = "inactive"

    def _move_to(self, q0: np.ndarray, safe: np.ndarray) -> None:
        """The shutdown motion from ``q0`` to ``safe`` [rad] along the shutdown trajectory, through the same
        clamps and rate limits as any command, bounded by ``shutdown_timeout_s``."""
        sup = self._sup()
        L = sup.limits
        frac = self.cfg.shutdown_speed_fraction
        traj = shutdown_trajectory(q0, safe, frac * L.v_max, frac * L.a_max, self.cfg.period_s)
        t_end = self._now() + self.cfg.shutdown_timeout_s
        self._next_deadline = None
        stopped = (SupervisorState.ESTOP, SupervisorState.STOP)
        for q in traj:
            self.write(Command(self.time, q, np.zeros_like(q)))
            self.step(self.cfg.period_s)
            if self._now() > t_end or sup.state in stopped:
                break
        # A late tick (repeat) or a rate limit may leave the stream short of the end: keep asking for the
        # safe posture itself until it is applied exactly (bounded by shutdown_timeout_s).
        while (
            not np.array_equal(sup.last_applied, safe) and self._now() <= t_end and sup.state not in stopped
        ):
            self.write(Command(self.time, safe, np.zeros_like(safe)))
            self.step(self.cfg.period_s)

    def close(self) -> None:
        """Deactivate (safe posture) if active, stop the I/O thread and close the socket."""
        if self._phase == "closed":
            return
        try:
            if self._phase == "active":
                self.deactivate()
        finally:
            self._shutdown_io()
            self._phase = "closed"

    def __enter__(self) -> HandDriver:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    # -- Plant interface ---------------------------------------------------------------------------------

    @property
    def joint_names(self) -> tuple[str, ...]:
        return self._info().joint_names

    @property
    def n_fingers(self) -> int:
        return self._info().n_fingers

    @property
    def time(self) -> float:
        """Estimated hand clock [s]."""
        with self._lock:
            return self._hand_now()

    def reset(self, seed: int | None = None) -> Observation:
        """Bring the hand to its initial grasp (RESET on the hand), activate, return the first reading."""
        if self._phase in ("unconfigured", "closed"):
            self.configure()
        if self._sup().estopped:
            raise EStopLatched(
                f"cannot reset: {self._sup().reason_text}; call reset_estop() explicitly first"
            )
        if self._phase == "active":
            self.deactivate()
        # The new session is adopted as its ACK is received (_on_packet), before any reading of it.
        ack = self._request(P.Control(P.ControlAction.RESET, (seed or 0) & 0xFFFFFFFF))
        if ack.result is not P.AckResult.OK:
            raise HardwareError("the hand refused RESET")
        self._phase = "inactive"
        self.activate()
        return self.read()

    def read(self) -> Observation:
        """The latest readings, each with its capture time, sequence number and stale flag."""
        with self._lock:
            sup = self._sup()
            now = self._hand_now()
            j = self._joints
            if self._phase == "active" and math.isfinite(j.t_capture):
                self.state_age_s.append(now - j.t_capture)
            joints = JointReading(
                j.t_capture, j.seq, j.q.copy(), j.dq.copy(), now - j.t_capture > self.cfg.stale_limit_joints_s
            )
            tactile = [
                TactileReading(
                    r.finger,
                    r.t_capture,
                    r.seq,
                    r.in_contact,
                    r.valid,
                    r.T_af.copy(),
                    r.nu_f.copy(),
                    r.F_con_a.copy(),
                    now - r.t_capture > sup.tactile_limits_s[i],
                )
                for i, r in enumerate(self._tactile)
            ]
            o = self._object
            obj = ObjectPoseReading(
                o.t_capture, o.seq, o.valid, o.T_wo.copy(), now - o.t_capture > self.cfg.stale_limit_object_s
            )
            hold = sup.hold_reason
            if hold is None and self.hand_state not in (HandState.ACTIVE,) and self._phase == "active":
                hold = f"hand {self.hand_state.name.lower()}: {self.hand_reason.name.lower()}"
            return Observation(now, joints, tactile, obj, hold)

    def write(self, command: Command) -> Command:
        """Filter through the supervisor, send, and return the applied command."""
        if self._phase != "active":
            raise HardwareError(f"write() while {self._phase}; call activate() (or reset()) first")
        with self._lock:
            out = self._sup().filter(command)
            self._send_output(out, command)
            return out.command

    def step(self, duration_s: float) -> None:
        """Wait until the next tick deadline (``duration_s`` [s] after the previous one) on the wall clock.

        A call that arrives after its deadline counts as a deadline miss; if it is more than a whole period
        late the schedule restarts from now rather than trying to catch up with a burst. In lockstep the
        hand's clock is advanced by ``duration_s`` instead (:meth:`_step_lockstep`).
        """
        now = self.clock()
        if abs(duration_s - self.cfg.period_s) > 1e-9:
            self._adopt_period(duration_s)
        if self.cfg.lockstep:
            self.steps += 1
            self._step_lockstep(duration_s)
            return
        if self._next_deadline is None:
            self._next_deadline = now + duration_s
        target = self._next_deadline
        self.steps += 1
        if now > target:
            self.deadline_misses += 1
        else:
            _sleep_until(target, self.clock)
        late = self.clock() - target
        self.step_lateness_s.append(late)
        self._next_deadline = target + duration_s if late < duration_s else self.clock() + duration_s

    def _step_lockstep(self, duration_s: float) -> None:
        """Ask the hand to advance its clock by ``duration_s`` [s], wait until its heartbeat says it has,
        then run the period's duties at the new time."""
        tol = 0.5 / self._info().rate_hz  # the hand's clock moves in whole hand ticks
        deadline = self.clock() + self.cfg.connect_timeout_s
        with self._cv:
            target = self._hand_now() + duration_s
            self._send(P.Heartbeat(P.Role.CONTROLLER), target)
            while self._hand_now() < target - tol:
                left = deadline - self.clock()
                if left <= 0.0:
                    raise HardwareError(
                        f"the hand did not advance its clock to {target:.6f} s within "
                        f"{self.cfg.connect_timeout_s} s (lockstep)"
                    )
                self._wait(left)
            if self._hand_now() > target + tol:
                raise HardwareError(
                    f"the hand's clock is at {self._hand_now():.6f} s, past the {target:.6f} s it was asked "
                    "for: it keeps its own time (lockstep needs the emulator in lockstep mode)"
                )
            self._periodic()

    def _adopt_period(self, duration_s: float) -> None:
        # The loop's period is the command period: the watchdog and rate limits must use it, whatever
        # rate_hz the config said (the task's loop.rate_hz is the authority).
        if not (math.isfinite(duration_s) and duration_s > 0.0):
            raise ValueError(f"step duration {duration_s} s")
        with self._lock:
            log.info("command period %.6f s (config said %.6f s)", duration_s, self.cfg.period_s)
            self.cfg = self.cfg.model_copy(update={"rate_hz": 1.0 / duration_s})
            if self.sup is not None:
                self.sup.cfg = self.cfg
                self.sup.period_s = self.cfg.period_s

    # -- safety --------------------------------------------------------------------------------------------

    def estop(self, why: str = "e-stop requested by the controller") -> None:
        """Latch the e-stop here and on the hand. Only :meth:`reset_estop` clears it."""
        with self._lock:
            self._note(self._sup().estop(why))
            self._send_output(
                self._sup().filter(
                    Command(
                        self._hand_now(), self._sup().last_applied, np.zeros(len(self._sup().last_applied))
                    )
                ),
                None,
            )
        try:
            self._request(P.EStop(P.EStopAction.TRIGGER))
        except HardwareError as e:
            log.error("hand did not acknowledge the e-stop (still latched here): %s", e)

    def reset_estop(self) -> None:
        """Explicitly clear the e-stop latch on the hand and here. The hand is then IDLE: call activate()."""
        ack = self._request(P.EStop(P.EStopAction.RESET, TerminationReason.NONE))
        if ack.result is not P.AckResult.OK:
            raise HardwareError("the hand refused the e-stop reset")
        with self._lock:
            self._note(self._sup().reset_estop())
        if self._phase == "active":
            self._phase = "inactive"

    @property
    def termination_reason(self) -> TerminationReason:
        return self._sup().reason if self.sup else TerminationReason.NONE

    @property
    def supervisor_state(self) -> SupervisorState:
        return self._sup().state

    def stats(self) -> dict:
        """Link counters, timing and the supervisor's state, for the run log and the benchmark."""
        with self._lock:
            rtt = np.asarray(self.rtt_s)
            late = np.asarray(self.step_lateness_s)
            return {
                "transport": self.ep.counters.as_dict() if self.ep else {},
                "lockstep": self.cfg.lockstep,
                "supervisor_state": self.sup.state.value if self.sup else None,
                "termination_reason": self.termination_reason.name,
                "hand_state": self.hand_state.name,
                "steps": self.steps,
                "deadline_misses": self.deadline_misses,
                "rtt_s": _pct(rtt),
                "step_lateness_s": _pct(late),
                "interventions": len(self.interventions),
                "io_errors": self.io_errors,
                "command_log_rows": len(self.command_log),
                "command_log_dropped": self.command_log_dropped,
            }

    def measured_latency(self) -> dict[str, float]:
        """The hand's latency as this driver has seen it, in the terms of the task's ``plant.latency``
        [s]: ``state_s`` the median age of the joint reading at ``read()``; ``command_s`` the median round
        trip command → the first joint state that echoes it, less that age (the rest of the trip is the
        command's way to the hand and its taking effect there)."""
        with self._lock:
            age = float(np.median(self.state_age_s)) if self.state_age_s else math.nan
            rtt = float(np.median(self.rtt_s)) if self.rtt_s else math.nan
        return {"command_s": max(0.0, rtt - age), "state_s": age}

    def command_log_arrays(self) -> dict[str, np.ndarray]:
        """The command log as arrays (NaN where a substitute had no desired command), e.g. for ``np.savez``."""
        rows = self.command_log
        n = len(self._info().joint_names)
        nan = np.full(n, np.nan)
        return {
            "t_local": np.array([r.t_local for r in rows]),
            "t_hand": np.array([r.t_hand for r in rows]),
            "t_applied": np.array([r.t_applied for r in rows]),
            "desired_q": np.array([r.desired_q if r.desired_q is not None else nan for r in rows]).reshape(
                -1, n
            ),
            "desired_dq": np.array([r.desired_dq if r.desired_dq is not None else nan for r in rows]).reshape(
                -1, n
            ),
            "applied_q": np.array([r.applied_q for r in rows]).reshape(-1, n),
            "applied_dq": np.array([r.applied_dq for r in rows]).reshape(-1, n),
            "wire_mode": np.array([int(r.wire_mode) for r in rows], dtype=np.int8),
            "state": np.array([r.state.value for r in rows]),
            "interventions": np.array(["; ".join(r.interventions) for r in rows]),
        }

    def save_log(self, out_dir: str | Path) -> Path:
        """Write the driver's log into ``out_dir``: ``hardware_commands.npz`` (desired and applied commands
        side by side, every one sent, including the watchdog's substitutes), ``hardware.json`` (link
        counters, timing, supervisor state and every intervention change with its reason)."""
        out = Path(out_dir)
        out.mkdir(parents=True, exist_ok=True)
        np.savez_compressed(out / "hardware_commands.npz", **self.command_log_arrays())
        doc = self.stats()
        doc["intervention_events"] = [
            {"t": i.t, "kind": i.kind, "reason": i.reason} for i in self.interventions
        ]
        (out / "hardware.json").write_text(json.dumps(doc, indent=2))
        return out

    # -- internals -----------------------------------------------------------------------------------------

    def _info(self) -> P.HandInfo:
        if self.info is None:
            raise HardwareError("the driver is not configured (call configure() or reset())")
        return self.info

    def _sup(self) -> Supervisor:
        if self.sup is None:
            raise HardwareError("the driver is not configured (call configure() or reset())")
        return self.sup

    def _clear_readings(self) -> None:
        n = len(self.info.joint_names) if self.info else 0
        nf = self.info.n_fingers if self.info else 0
        never = -math.inf
        self._joints = JointReading(never, -1, np.zeros(n), np.zeros(n), True)
        self._tactile = [
            TactileReading(
                i, never, -1, False, False, np.eye(4), np.array([0.0, 0.0, 1.0]), np.zeros(6), True
            )
            for i in range(nf)
        ]
        self._object = ObjectPoseReading(never, -1, False, np.eye(4), True)
        self._t_hand: float | None = None  # lockstep: the hand's clock, from its latest heartbeat
        self._offset: float | None = None
        self._offset_buckets: deque[list[float]] = deque(maxlen=_OFFSET_BUCKETS)

    def _offset_sample(self, sample: float, now: float) -> None:
        # Max over the last _OFFSET_BUCKETS buckets of _OFFSET_BUCKET_S each: the least delayed sample of a
        # recent window, so a hand clock that jumps back (hand busy) is followed within the window.
        b = self._offset_buckets
        if not b or now - b[-1][0] >= _OFFSET_BUCKET_S:
            b.append([now, sample])
        elif sample > b[-1][1]:
            b[-1][1] = sample
        self._offset = max(v for _, v in b)

    def _hand_now(self) -> float:
        if self.cfg.lockstep:
            # Unknown until the hand's first heartbeat: the requests before it are stamped 0.
            return 0.0 if self._t_hand is None else self._t_hand
        now = self.clock()
        if self._offset is None:
            return now
        return now + self._offset

    def _now(self) -> float:
        """The supervisor's clock [s]: the wall clock, or in lockstep the hand's."""
        return self._hand_now() if self.cfg.lockstep else self.clock()

    def _send(self, body: P.Message, t_capture: float | None = None) -> int:
        """Send ``body`` stamped ``t_capture`` (default: the hand clock now); returns its sequence number."""
        assert self.ep is not None
        return self.ep.send(body, self._hand_now() if t_capture is None else t_capture)

    def _transmit(self, out: SupervisorOutput) -> None:
        """Send the applied command to the hand (a JOINT_COMMAND; a bus backend writes its servos)."""
        c = out.command
        body = P.JointCommand(
            c.q_des,
            c.dq_des,
            out.wire_mode,
            self._sup().reason if out.wire_mode is not WireMode.TRACK else TerminationReason.NONE,
        )
        t_local = self.clock()
        seq = self._send(body)
        self._pending_rtt[seq] = t_local
        if len(self._pending_rtt) > 4096:
            for k in list(self._pending_rtt)[:2048]:
                del self._pending_rtt[k]

    def _send_output(self, out: SupervisorOutput, desired: Command | None) -> None:
        c = out.command
        t_local = self.clock()
        self._transmit(out)
        self.command_log.append(
            CommandLogRow(
                t_local,
                self._hand_now(),
                None if desired is None else np.asarray(desired.q_des, float).copy(),
                None if desired is None else np.asarray(desired.dq_des, float).copy(),
                c.q_des,
                c.dq_des,
                out.wire_mode,
                self._sup().state,
                tuple(c.interventions),
                c.t,
            )
        )
        if len(self.command_log) > self.cfg.command_log_max_rows:
            # Bounded memory on long runs: the oldest half goes (the loop's own run log has every tick).
            n = len(self.command_log) // 2
            del self.command_log[:n]
            self.command_log_dropped += n
        self._note(out.interventions)

    def _note(self, ivs: list[Intervention]) -> None:
        # Every intervention is in the command log (with the command it shaped). Here the *changes* are
        # kept and logged: a repeat of the same (kind, reason) within a second is not logged again.
        for iv in ivs:
            last = self._last_noted.get(iv.kind)
            if last is not None and last[0] == iv.reason and iv.t - last[1] < 1.0:
                continue
            self._last_noted[iv.kind] = (iv.reason, iv.t)
            self.interventions.append(iv)
            if iv.kind in _QUIET:
                log.debug("%s", iv)
            else:
                log.warning("supervisor %s at t=%.4f: %s", iv.kind, iv.t, iv.reason)

    def _request(self, body: P.Control | P.EStop) -> P.Ack:
        """Send a CONTROL or ESTOP until its ACK arrives (UDP may lose either). In lockstep it is sent once:
        nothing loses it there, and a resend would depend on the wall clock."""
        deadline = self.clock() + self.cfg.connect_timeout_s
        retry_s = self.cfg.connect_timeout_s if self.cfg.lockstep else _RETRY_S
        with self._cv:
            while True:
                seq = self._send(body)
                key = (int(body.TYPE), seq)
                self._awaited = key
                t_retry = self.clock() + retry_s
                while key not in self._acks and self.clock() < t_retry:
                    self._wait(t_retry - self.clock())
                if key in self._acks:
                    return self._acks.pop(key)
                if self.clock() > deadline:
                    raise HardwareError(
                        f"no ACK for {type(body).__name__} {body} within {self.cfg.connect_timeout_s} s"
                    )

    def _wait_first_readings(self) -> None:
        deadline = self.clock() + self.cfg.connect_timeout_s
        with self._cv:
            while True:
                missing = []
                if self._joints.seq < 0:
                    missing.append("joint state")
                missing += [f"tactile[{r.finger}]" for r in self._tactile if r.seq < 0]
                if self._object.seq < 0:
                    missing.append("object pose")
                if self.hand_state not in (HandState.ACTIVE, HandState.HOLD):
                    # The ACK said ACTIVE, but a joint state sent before it may still be in flight: wait
                    # for the hand's own report, so the first observation does not say "hand idle". HOLD
                    # comes only after ACTIVE (the hand's watchdog, if this wait outlasted it): the stream
                    # that starts next is a fresh command, which brings the hand back.
                    missing.append("a joint state reporting ACTIVE")
                if self.cfg.lockstep and self._t_hand is None:
                    missing.append("the hand's clock (heartbeat)")
                if not missing:
                    return
                if self.clock() > deadline:
                    raise HardwareError(
                        f"no first reading of {', '.join(missing)} within {self.cfg.connect_timeout_s} s"
                    )
                self._wait(0.01)

    def _wait(self, timeout_s: float) -> None:
        """Wait (the lock held) up to ``timeout_s`` [s] for datagrams. In real time the I/O thread receives
        them and notifies; in lockstep there is no I/O thread and the caller receives them itself."""
        if not self.cfg.lockstep:
            self._cv.wait(timeout_s)
            return
        assert self.ep is not None
        if self.ep.wait_readable(timeout_s):
            self._receive()

    def _receive(self) -> None:
        assert self.ep is not None
        got = self.ep.poll()
        for pkt, _ in got:
            self._on_packet(pkt)
        if got:
            self._cv.notify_all()

    def _shutdown_io(self) -> None:
        self._stop_io.set()
        if self._thread is not None:
            self._thread.join(timeout=2.0)
            self._thread = None
        if self.ep is not None:
            self.ep.close()

    def _io_loop(self) -> None:
        set_realtime(self.cfg.realtime_priority)
        next_tick = self.clock() + self.cfg.period_s
        t_hb = -math.inf
        ep = self.ep
        assert ep is not None
        while not self._stop_io.is_set():
            period = self.cfg.period_s
            now = self.clock()
            extra = self._io_fds()
            try:
                ready = select.select([ep.sock, *extra], [], [], max(0.0, min(next_tick - now, period)))[0]
            except (OSError, ValueError):
                return  # socket closed under us during shutdown
            if ep.sock in ready:
                with self._cv:
                    self._receive()
            if any(fd in ready for fd in extra):
                with self._lock:
                    self._io_ready()
            now = self.clock()
            if now >= next_tick:
                next_tick += period
                if now - next_tick > period:
                    next_tick = now + period
                with self._lock:
                    try:
                        self._periodic()
                        if now - t_hb >= self.cfg.heartbeat_period_s:
                            t_hb = now
                            self._send(P.Heartbeat(P.Role.CONTROLLER))
                    except Exception:
                        # The watchdog must outlive a bug in one tick; the hand's own watchdog is the
                        # backstop if this keeps failing.
                        self.io_errors += 1
                        log.exception("driver I/O tick failed (%d so far)", self.io_errors)

    def _io_fds(self) -> list[int]:
        """File descriptors besides the hand's socket that the I/O thread wakes on (a bus backend's port
        while replies are awaited); read without the lock, so a change is seen within a period."""
        return []

    def _io_ready(self) -> None:
        """One of :meth:`_io_fds` is readable (the lock held)."""

    def _periodic(self) -> None:
        """Once per command period, the lock held: the readings' ages into the stale policy, and the
        watchdog's substitute command when one is due."""
        sup = self.sup
        if sup is not None and self._phase == "active":
            self._note(sup.update_sensor_ages(*self._ages()))
            out = sup.tick()
            if out is not None:
                self._send_output(out, None)

    def _ages(self) -> tuple[float, list[float], float]:
        now = self._hand_now()
        return (
            now - self._joints.t_capture,
            [now - r.t_capture for r in self._tactile],
            now - self._object.t_capture,
        )

    def _on_packet(self, pkt: P.Packet) -> None:
        h, b = pkt.header, pkt.body
        if isinstance(b, P.HandInfo):
            if self.info is None:
                self.info = b
                self._hand_session = h.session
            return
        if isinstance(b, P.Ack):
            # The hand state is taken from joint states and heartbeats only (ordered streams); an ACK can
            # overtake a joint state sent before it and would make the state flip back and forth.
            key = (int(b.acked_type), b.acked_seq)
            self._acks[key] = b
            reset = b.acked_type is P.MsgType.CONTROL and b.action == P.ControlAction.RESET
            if reset and key == self._awaited and b.result is P.AckResult.OK:
                # The new session's readings follow this ACK: adopt it here, before they are looked at.
                self._hand_session = b.session
                self._clear_readings()
            return
        if h.session != self._hand_session:
            self.ep.reject("wrong_session")  # readings from before a reset, or from a stale hand process
            return
        if isinstance(b, P.JointState):
            if self.info is not None and b.q.size != len(self.info.joint_names):
                self.ep.reject("wrong_joint_count")
                return
            now = self.clock()
            self._offset_sample(h.t_capture - now, now)
            self._joints = JointReading(h.t_capture, h.seq, b.q, b.dq)
            t_sent = self._pending_rtt.pop(b.last_cmd_seq, None)
            if t_sent is not None:
                self.rtt_s.append(now - t_sent)
            self._hand_status(b.state, b.reason)
        elif isinstance(b, P.TactileFrame):
            if b.finger < len(self._tactile):
                self._tactile[b.finger] = TactileReading(
                    b.finger, h.t_capture, h.seq, b.in_contact, b.valid, b.T_af, b.nu_f, b.F_con_a
                )
        elif isinstance(b, P.ObjectPose):
            self._object = ObjectPoseReading(h.t_capture, h.seq, b.valid, b.T_wo)
        elif isinstance(b, P.Heartbeat):
            self._t_hand = h.t_capture
            self._hand_status(b.state, b.reason)

    def _hand_status(self, state: HandState, reason: TerminationReason) -> None:
        prev = self.hand_state
        self.hand_state, self.hand_reason = state, reason
        sup = self.sup
        if sup is None:
            return
        if state is HandState.ESTOP and not sup.estopped:
            self._note(sup.estop(f"the hand reports its e-stop latched ({reason.name.lower()})"))
        elif state is HandState.STOPPED and prev is not HandState.STOPPED and self._phase == "active":
            self._note(sup.stop(TerminationReason.HAND_STOPPED, f"the hand stopped: {reason.name.lower()}"))


def set_realtime(priority: int | None) -> bool:
    """Run the calling thread under SCHED_FIFO at ``priority`` (1–99) when given; False if not permitted.

    For a real hand on a dedicated machine. Every loop here sleeps between ticks, so a FIFO thread does
    not starve the machine; it only stops ordinary processes from delaying the tick.
    """
    if priority is None or not hasattr(os, "sched_setscheduler"):
        return False
    try:
        os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(priority))
    except (PermissionError, OSError) as e:
        log.warning("SCHED_FIFO priority %d not set: %s", priority, e)
        return False
    return True


def _sleep_until(target: float, clock: Callable[[], float]) -> None:
    """Sleep to ``target`` on ``clock``: one coarse sleep, then short ones (Linux oversleeps ~50–100 µs)."""
    while True:
        rem = target - clock()
        if rem <= 0.0:
            return
        time.sleep(rem - _SPIN_S if rem > 2 * _SPIN_S else rem * 0.5 if rem > 5e-5 else 0.0)


def _pct(a: np.ndarray) -> dict[str, float]:
    if a.size == 0:
        return {"n": 0}
    return {
        "n": int(a.size),
        "mean": float(a.mean()),
        "p50": float(np.percentile(a, 50)),
        "p99": float(np.percentile(a, 99)),
        "max": float(a.max()),
    }
