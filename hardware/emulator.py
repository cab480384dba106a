"""Hand emulator: any ``qproll.control.plant.Plant`` served behind the wire protocol, with faults.

Run as a separate process (``python -m hardware.emulator TASK.yaml`` or ``--fake-plant``). Each hand tick
steps the plant by one period (the plant's own position servos do the tracking), sends a JOINT_STATE and
forwards each *new* tactile frame and object pose (new sequence number on the plant side, so the plant's
own sensor rates and latencies are kept). The ticks run in one of two ways:

* **real time** (the default, what a real hand does): on the emulator's wall-clock schedule. Readings are
  stamped on the hand's clock, the plant's clock plus however far the plant has fallen behind the wall
  clock since the last reset, so a busy machine ages readings honestly.
* **lockstep** (``EmulatorConfig.lockstep``, for tests and reproducible runs): the hand's clock is the
  plant's and it advances only when the controller asks, with its heartbeat: a controller HEARTBEAT
  stamped ``t`` makes the hand tick until the plant's clock reaches ``t``, then answer with its own
  heartbeat stamped with that clock. Every hand-side time (command watchdog, fault windows, link delays)
  is then on the plant's clock, so a slow machine makes a run slower but never different. In lockstep
  the heartbeats carry the clock and the emulated link damages only the traffic of the ticks (joint
  commands to the hand, the ticks' readings to the controller); requests are answered at once and
  followed by the hand's readings and clock, so the controller sees the state it asked for.

Hand-side behaviour, like a real hand's firmware:

* one controller at a time: the sender of the latest HELLO (from its session only);
* IDLE until ACTIVATE; in ACTIVE, no joint command for ``command_timeout_s`` ⇒ HOLD (hold the current
  position), still none after ``stop_after_s`` more ⇒ STOPPED (COMMAND_TIMEOUT) until the next ACTIVATE;
* a latched e-stop that persists across controller sessions (restarts) and is cleared only by an explicit
  ESTOP RESET; while latched the hand holds its posture and ignores commands and ACTIVATE.

Fault injection (:class:`FaultConfig`): loss, delay + jitter, duplication, reordering and corruption of
datagrams in either direction; per-finger tactile dropout; a frozen hand (keeps re-sending its last
datagrams verbatim and ignores commands); a dead hand (silent, ignores everything). In lockstep a dead or
frozen hand's time still passes: its clock heartbeat is the emulation's, not the hand's data.

Stdout protocol (for tests and the CLI): the first line is ``READY <host> <port>``; then one JSON object
per event (``hold``, ``stop``, ``estop``, ``activate``, ...); on exit a JSON ``summary`` line with counters.
The emulator stops by itself after ``max_duration_s``, after ``idle_exit_s`` without any datagram (both on
the wall clock), or on SIGTERM/SIGINT.
"""

from __future__ import annotations

import argparse
import heapq
import json
import math
import os
import random
import select
import signal
import sys
import time
from collections.abc import Callable
from pathlib import Path
from typing import Annotated, Any, Literal

import numpy as np
from pydantic import BaseModel, ConfigDict, Field

from hardware import protocol as P
from hardware.states import HandState, TerminationReason, WireMode
from hardware.transport import Address, TransportConfigError, UdpEndpoint
from qproll.control.plant import Command, CommandMode, Plant

Prob = Annotated[float, Field(ge=0.0, le=1.0)]
NonNeg = Annotated[float, Field(ge=0.0)]

_POLL_S = 0.05  # lockstep: how often [s] the stop conditions are checked while no datagram arrives


class FaultConfig(BaseModel):
    """Fault-injection switches. Probabilities are per datagram; times are on the hand's clock from the
    emulator's start (the wall clock in real time, the plant's in lockstep)."""

    model_config = ConfigDict(extra="forbid")

    loss: Prob = 0.0
    delay_s: NonNeg = 0.0  # fixed extra one-way delay
    jitter_s: NonNeg = 0.0  # extra delay uniform in [0, jitter_s]; larger than the period ⇒ reordering
    duplicate: Prob = 0.0
    reorder: Prob = 0.0  # a datagram is held back and released after the next one
    corrupt: Prob = 0.0  # one random bit flipped
    direction: Literal["both", "to_controller", "to_hand"] = "both"
    dropout_fingers: list[int] = Field(default_factory=list)  # tactile frames of these fingers are not sent
    dropout_after_s: NonNeg = 0.0
    dropout_duration_s: NonNeg = math.inf
    frozen_after_s: NonNeg | None = None
    dead_after_s: NonNeg | None = None
    seed: int = 0


class EmulatorConfig(BaseModel):
    """The emulated hand's link, rates and firmware timeouts."""

    model_config = ConfigDict(extra="forbid")

    host: str = "127.0.0.1"
    port: int = Field(47_100, ge=0, le=65_535)  # 0: any free port (printed on the READY line)
    key_file: Path | None = None
    rate_hz: Annotated[float, Field(gt=0.0)] = 1000.0  # hand tick: plant step + JOINT_STATE
    lockstep: bool = False  # the controller's heartbeats advance the hand's clock (module docstring)
    # ACTIVE without a command ⇒ HOLD. The hand's watchdog is the backstop for a dead controller process:
    # the driver's own watchdog reaches HOLD in ~15 ms at 500 Hz, so this is longer than that plus the
    # stalls of a busy controller process (its I/O thread waits for the GIL during long C calls).
    command_timeout_s: Annotated[float, Field(gt=0.0)] = 0.1
    stop_after_s: NonNeg = 0.2  # HOLD for this long without a command ⇒ STOPPED
    heartbeat_period_s: Annotated[float, Field(gt=0.0)] = 0.05  # real time; in lockstep once per advance
    max_duration_s: Annotated[float, Field(gt=0.0)] = 3600.0
    idle_exit_s: Annotated[float, Field(gt=0.0)] | None = None
    faults: FaultConfig = Field(default_factory=FaultConfig)
    realtime_priority: int | None = Field(None, ge=1, le=99)  # SCHED_FIFO for the hand loop


def plant_joint_limits(plant: Plant) -> tuple[np.ndarray, np.ndarray] | None:
    """The hard joint limits [rad] the hand reports in HAND_INFO: ``plant.joint_limits`` when the plant
    has it (the fake plant), else the MuJoCo joint ranges of a ``SimPlant`` (``index.joint_range``)."""
    lim = getattr(plant, "joint_limits", None)
    if lim is not None:
        return np.asarray(lim[0], float), np.asarray(lim[1], float)
    rng = getattr(getattr(plant, "index", None), "joint_range", None)
    if rng is not None:
        r = np.asarray(rng, float)
        return r[:, 0].copy(), r[:, 1].copy()
    return None


def _print_line(s: str) -> None:
    try:
        print(s, flush=True)
    except BrokenPipeError:
        pass  # whoever read our stdout has gone; the hand keeps its behaviour regardless


class _Link:
    """One direction of the faulty link: decides per datagram what arrives, when, and how many times."""

    def __init__(self, f: FaultConfig, active: bool, rng: random.Random) -> None:
        self.f, self.active, self.rng = f, active, rng
        self.heldback: tuple[bytes, Any] | None = None
        self.counts = {"lost": 0, "duplicated": 0, "reordered": 0, "corrupted": 0, "delayed": 0}

    def schedule(self, data: bytes, addr: Any, now: float) -> list[tuple[float, bytes, Any]]:
        """(release time, datagram, address) for each copy that will be delivered."""
        f, r = self.f, self.rng
        if not self.active:
            return [(now, data, addr)]
        if f.loss and r.random() < f.loss:
            self.counts["lost"] += 1
            return []
        if f.corrupt and r.random() < f.corrupt:
            self.counts["corrupted"] += 1
            b = bytearray(data)
            bit = r.randrange(len(b) * 8)
            b[bit // 8] ^= 1 << (bit % 8)
            data = bytes(b)
        copies = [data]
        if f.duplicate and r.random() < f.duplicate:
            self.counts["duplicated"] += 1
            copies.append(data)
        out = []
        if f.reorder and self.heldback is None and r.random() < f.reorder:
            self.counts["reordered"] += 1
            self.heldback = (data, addr)
            copies = copies[1:]
        for c in copies:
            d = f.delay_s + (r.uniform(0.0, f.jitter_s) if f.jitter_s else 0.0)
            if d > 0.0:
                self.counts["delayed"] += 1
            out.append((now + d, c, addr))
        if self.heldback is not None and copies:
            # Release the held-back datagram just after this one.
            hb, self.heldback = self.heldback, None
            out.append((out[-1][0] + 1e-6, hb[0], hb[1]))
        return out


class Emulator:
    """The emulated hand. ``run()`` serves until a stop condition; see the module docstring.

    Args:
        clock: the wall clock [s] (monotonic; injected for tests). In real time it is also the hand's
            clock; in lockstep it only bounds the process's life (``max_duration_s``, ``idle_exit_s``).
    """

    def __init__(
        self,
        plant: Plant,
        config: EmulatorConfig,
        out: Callable[[str], None] | None = None,
        joint_limits: tuple[np.ndarray, np.ndarray] | None = None,
        q_initial: np.ndarray | None = None,
        clock: Callable[[], float] = time.monotonic,
    ) -> None:
        self.plant = plant
        self.cfg = config
        self.period_s = 1.0 / config.rate_hz
        self._clock = clock
        self._out = out or _print_line
        key = P.read_key_file(str(config.key_file)) if config.key_file else None
        self.ep = UdpEndpoint(config.host, config.port, key=key, accept_any_source=True)
        f = config.faults
        rng = random.Random(f.seed)
        self.tx = _Link(f, f.direction in ("both", "to_controller"), rng)
        self.rx = _Link(f, f.direction in ("both", "to_hand"), rng)
        self._queue: list[tuple[float, int, str, bytes, Any]] = []  # (release, n, "tx"/"rx", data, addr)
        self._n = 0
        n = len(plant.joint_names)
        lim = joint_limits or plant_joint_limits(plant)
        self.hard_min, self.hard_max = (
            (np.asarray(lim[0], float), np.asarray(lim[1], float))
            if lim
            else (np.full(n, -np.pi), np.full(n, np.pi))
        )
        self.q_initial = q_initial
        self.state = HandState.IDLE
        self.reason = TerminationReason.NONE
        self.controller: Address | None = None
        self.controller_session: int | None = None
        self.events: list[dict] = []
        self.stats = {
            "commands_applied": 0,
            "commands_ignored": 0,
            "not_controller": 0,
            "overruns": 0,
            "ticks": 0,
        }
        self._stop = False
        self.servos: Any = None  # hardware.dynamixel.bus_server.PlantServos, when the joints are on a bus
        self.pty: Any = None  # ... and, in lockstep, the pseudo-terminal this loop serves them on

    def attach_bus(self, bus_cfg: Any, link: str | Path, faults: Any = None) -> None:
        """Serve the joints as Dynamixel servos on a pseudo-terminal linked at ``link`` (servo map
        ``bus_cfg``, a ``hardware.dynamixel.servo_map.BusConfig``): goal positions written on the bus
        are the hand's joint commands; the tactile frames and object poses still go out over UDP. In
        real time the servos answer from a process of their own (``PlantServos``), as servo firmware
        answers whatever the rest of the hand is doing; in lockstep this loop answers them."""
        from hardware.dynamixel.bus_server import PlantServos

        self.servos = PlantServos(
            self.plant, bus_cfg, self._bus_command, link, self._now, faults, process=not self.cfg.lockstep
        )
        self.pty = self.servos.pty

    # -- clocks ----------------------------------------------------------------------------------------

    def _now(self) -> float:
        """The hand's clock for its own timers [s]: the wall clock in real time; in lockstep the ticks
        run so far × the tick period (it moves only when the controller asks)."""
        return self.stats["ticks"] * self.period_s if self.cfg.lockstep else self._clock()

    def _lag(self, now: float) -> float:
        """What to add to a plant capture time to put it on the hand's clock [s]: in real time how far
        the plant has fallen behind the wall clock since the last reset; in lockstep nothing."""
        return 0.0 if self.cfg.lockstep else (now - self._t_epoch) - self.plant.time

    def _frozen(self, now: float) -> bool:
        f = self.cfg.faults
        return f.frozen_after_s is not None and now - self._t_start >= f.frozen_after_s

    def _dead(self, now: float) -> bool:
        f = self.cfg.faults
        return f.dead_after_s is not None and now - self._t_start >= f.dead_after_s

    # -- helpers ---------------------------------------------------------------------------------------

    def _event(self, name: str, **kw: Any) -> None:
        e = {"event": name, "t_wall": self._clock(), "t_hand": self._now(), "t_plant": self.plant.time, **kw}
        self.events.append(e)
        self._out(json.dumps(e))

    def _send(
        self, body: P.Message, t_capture: float, to: Address | None = None, *, tick: bool = False
    ) -> bytes | None:
        """Encode and send ``body``; returns the datagram (None without a destination). In real time
        everything crosses the emulated link; in lockstep only a tick's readings (``tick``) do."""
        dest = to or self.controller
        if dest is None:
            return None
        data, _ = self.ep.encode_next(body, t_capture)
        if tick or not self.cfg.lockstep:
            self._emit(data, dest)
        else:
            self.ep.send_bytes(data, dest)
        return data

    def _emit(self, data: bytes, dest: Address) -> None:
        now = self._now()
        for release, d, a in self.tx.schedule(data, dest, now):
            if release <= now:
                self.ep.send_bytes(d, a)
            else:
                self._n += 1
                heapq.heappush(self._queue, (release, self._n, "tx", d, a))

    def _release(self, now: float) -> None:
        """Deliver what the emulated link has held back until hand time ``now``."""
        while self._queue and self._queue[0][0] <= now:
            _, _, kind, d, a = heapq.heappop(self._queue)
            if kind == "tx":
                self.ep.send_bytes(d, a)
            else:
                self._handle(d, a)

    def _hold_here(self) -> None:
        q = self.plant.read().joints.q
        self.plant.write(Command(self.plant.time, q.copy(), np.zeros_like(q), CommandMode.HOLD))

    def _set_state(self, state: HandState, reason: TerminationReason, **kw: Any) -> None:
        if state is self.state and reason is self.reason:
            return
        self.state, self.reason = state, reason
        self._event(state.name.lower(), reason=reason.name, **kw)

    # -- incoming ----------------------------------------------------------------------------------------

    def _receive(self, data: bytes, addr: Address) -> None:
        """A datagram off the socket. It crosses the emulated link to the hand, except in lockstep, where
        only joint commands do and the controller's heartbeat is the clock."""
        if self.cfg.lockstep:
            body = self._peek(data)
            if isinstance(body, P.Heartbeat):
                self._clock_request(data, addr)
                return
            if not isinstance(body, P.JointCommand):
                self._handle(data, addr)
                return
        now = self._now()
        for release, d, a in self.rx.schedule(data, addr, now):
            if release <= now:
                self._handle(d, a)
            else:
                self._n += 1
                heapq.heappush(self._queue, (release, self._n, "rx", d, a))

    def _peek(self, data: bytes) -> P.Message | None:
        """What a datagram carries, without counting it (the endpoint checks it again when it is handled)."""
        try:
            return P.decode(data, key=self.ep.key).body
        except P.ProtocolError:
            return None

    def _from_controller(self, addr: Address, session: int) -> bool:
        if addr == self.controller and session == self.controller_session:
            return True
        self.stats["not_controller"] += 1
        self.ep.reject("not_controller")
        return False

    def _clock_request(self, data: bytes, addr: Address) -> None:
        pkt = self.ep.accept(data, addr)
        if pkt is None or not self._from_controller(addr, pkt.header.session):
            return
        self._t_last_rx = self._clock()
        self._advance_to(pkt.header.t_capture)

    def _handle(self, data: bytes, addr: Address) -> None:
        if self._dead(self._now()):
            return
        pkt = self.ep.accept(data, addr)
        if pkt is None:
            return
        h, b = pkt.header, pkt.body
        self._t_last_rx = self._clock()
        if isinstance(b, P.Control) and b.action is P.ControlAction.HELLO:
            self._adopt(addr, h.session)
            self._send(self._hand_info(), self.plant.time)
            return
        if not self._from_controller(addr, h.session) or self._frozen(self._now()):
            return
        if isinstance(b, P.JointCommand):
            self._command(b, h.seq)
        elif isinstance(b, P.Control):
            self._control(b, h.seq)
        elif isinstance(b, P.EStop):
            self._estop(b, h.seq)
        # Heartbeats only show that the controller is alive; the command watchdog wants commands.

    def _adopt(self, addr: Address, session: int) -> None:
        if (addr, session) != (self.controller, self.controller_session):
            self.controller, self.controller_session = addr, session
            self._event("controller", address=list(addr), session=session)
            if self.state not in (HandState.ESTOP,):
                # A new controller starts from IDLE; a latched e-stop stays latched.
                self._hold_here()
                self._set_state(HandState.IDLE, TerminationReason.NONE)

    def _hand_info(self) -> P.HandInfo:
        q0 = self.q_initial if self.q_initial is not None else self._q_at_start
        return P.HandInfo(
            tuple(self.plant.joint_names),
            self.plant.n_fingers,
            self.cfg.rate_hz,
            self.hard_min,
            self.hard_max,
            q0,
            self.state,
            self.reason,
        )

    def _ack(self, mtype: P.MsgType, action: int, seq: int, ok: bool) -> None:
        res = P.AckResult.OK if ok else P.AckResult.REFUSED
        self._send(P.Ack(mtype, action, res, self.state, seq, self.ep.session), self.plant.time)
        if self.cfg.lockstep:
            # The state the request caused, and the clock: nothing else would send them until the next tick.
            self._send_readings(self._now(), tick=False)
            self._send_clock()

    def _command(self, c: P.JointCommand, seq: int) -> None:
        if self.state not in (HandState.ACTIVE, HandState.HOLD):
            self.stats["commands_ignored"] += 1
            return
        if c.q_des.size != len(self.plant.joint_names):
            self.stats["commands_ignored"] += 1
            return
        self._t_last_cmd = self._now()
        self._last_cmd_seq = seq
        if c.mode is WireMode.STOP:
            self._hold_here()
            reason = (
                c.reason if c.reason is not TerminationReason.NONE else TerminationReason.CONTROLLER_REQUEST
            )
            self._set_state(HandState.STOPPED, reason, by="controller")
            return
        mode = CommandMode.HOLD if c.mode is WireMode.HOLD else CommandMode.TRACK
        self.plant.write(Command(self.plant.time, c.q_des, c.dq_des, mode, seq))
        self.stats["commands_applied"] += 1
        if self.state is HandState.HOLD:
            self._set_state(HandState.ACTIVE, TerminationReason.NONE, by="fresh command")

    def _bus_command(self, q_des: np.ndarray, dq_des: np.ndarray) -> None:
        """Goal positions from the servo bus: a joint command, under the same firmware rules."""
        if self.state not in (HandState.ACTIVE, HandState.HOLD):
            self.stats["commands_ignored"] += 1
            return
        self._t_last_cmd = self._now()
        self.plant.write(Command(self.plant.time, q_des, dq_des, CommandMode.TRACK))
        self.stats["commands_applied"] += 1
        if self.state is HandState.HOLD:
            self._set_state(HandState.ACTIVE, TerminationReason.NONE, by="fresh command")

    def _wait(self, timeout_s: float) -> bool:
        """Wait up to ``timeout_s`` [s] for a datagram or bus bytes; the bus is answered first (a sync write
        sent before a datagram is applied before it). Returns whether a datagram is waiting."""
        if self.pty is None:
            return self.ep.wait_readable(timeout_s)
        r, _, _ = select.select([self.ep.sock, self.pty], [], [], max(0.0, timeout_s))
        if self.pty in r:
            self.pty.on_readable()
            self.servos.apply_goal()
        self.pty.release()
        return self.ep.sock in r

    def _control(self, c: P.Control, seq: int) -> None:
        A = P.ControlAction
        ok = True
        if c.action is A.ACTIVATE:
            if self.state is HandState.ESTOP:
                ok = False
            else:
                self._hold_here()
                self._t_last_cmd = self._now()
                self._set_state(HandState.ACTIVE, TerminationReason.NONE)
        elif c.action is A.DEACTIVATE:
            if self.state is not HandState.ESTOP:
                self._hold_here()
                self._set_state(HandState.IDLE, TerminationReason.NONE)
        elif c.action is A.RESET:
            if self.state is HandState.ESTOP:
                ok = False  # the hand must not move while the e-stop is latched
            else:
                self.plant.reset(c.arg)
                if self.servos is not None:
                    self.servos.reset()
                self._t_epoch = self._now() - self.plant.time
                self._q_at_start = self.plant.read().joints.q.copy()
                self._hold_here()
                # A new session: the plant's clock restarted, old readings must not mix with new ones.
                self.ep.new_session()
                self._sent_seq = (-1, [-1] * self.plant.n_fingers)
                self._set_state(HandState.IDLE, TerminationReason.NONE)
                self._event("reset", seed=c.arg, session=self.ep.session)
        self._ack(P.MsgType.CONTROL, int(c.action), seq, ok)

    def _estop(self, e: P.EStop, seq: int) -> None:
        if e.action is P.EStopAction.TRIGGER:
            self._hold_here()
            self._set_state(HandState.ESTOP, e.reason)
        elif self.state is HandState.ESTOP:
            self._hold_here()
            self._set_state(HandState.IDLE, TerminationReason.NONE, by="explicit reset")
        self._ack(P.MsgType.ESTOP, int(e.action), seq, True)

    # -- the hand tick ----------------------------------------------------------------------------------

    def _tick(self, now: float) -> None:
        """One hand tick at hand time ``now`` [s]: the command watchdog, one plant step, the readings."""
        self.stats["ticks"] += 1
        if self.state is HandState.ACTIVE and now - self._t_last_cmd > self.cfg.command_timeout_s:
            self._hold_here()
            self._set_state(
                HandState.HOLD, TerminationReason.COMMAND_TIMEOUT, since_last_command_s=now - self._t_last_cmd
            )
            self._t_hold = now
        elif self.state is HandState.HOLD and now - self._t_hold > self.cfg.stop_after_s:
            self._set_state(
                HandState.STOPPED,
                TerminationReason.COMMAND_TIMEOUT,
                since_last_command_s=now - self._t_last_cmd,
            )
        if self.servos is not None:
            self.servos.apply_goal()
        self.plant.step(self.period_s)
        if self.servos is not None:
            self.servos.publish()
        if self._dead(now):
            if not self._was_dead:
                self._was_dead = True
                self._event("dead")
            return
        if self._frozen(now):
            if not self._was_frozen:
                self._was_frozen = True
                self._frozen_packets = list(self._last_tick_packets)
                self._event("frozen")
            for d in self._frozen_packets:
                if self.controller:
                    self._emit(d, self.controller)
            return
        sent = self._send_readings(now, tick=True)
        if not self.cfg.lockstep and now - self._t_hb >= self.cfg.heartbeat_period_s:
            self._t_hb = now
            sent.append(self._send(P.Heartbeat(P.Role.HAND, self.state, self.reason), now - self._t_epoch))
        self._last_tick_packets = [d for d in sent if d is not None]

    def _send_readings(self, now: float, tick: bool) -> list[bytes | None]:
        """The joint state and every tactile frame and object pose that is new since the last one sent,
        on the hand's clock; returns the datagrams."""
        obs = self.plant.read()
        j = obs.joints
        lag = self._lag(now)
        sent = [
            self._send(
                P.JointState(j.q, j.dq, self.state, self.reason, self._last_cmd_seq),
                j.t_capture + lag,
                tick=tick,
            )
        ]
        f = self.cfg.faults
        el = now - self._t_start
        dropout = f.dropout_after_s <= el < f.dropout_after_s + f.dropout_duration_s
        for r in obs.tactile:
            if r.seq == self._sent_seq[1][r.finger]:
                continue
            self._sent_seq[1][r.finger] = r.seq
            if dropout and r.finger in f.dropout_fingers:
                continue
            frame = P.TactileFrame(r.finger, r.in_contact, r.valid, r.T_af, r.nu_f, r.F_con_a)
            sent.append(self._send(frame, r.t_capture + lag, tick=tick))
        o = obs.object
        if o.seq != self._sent_seq[0]:
            self._sent_seq = (o.seq, self._sent_seq[1])
            sent.append(self._send(P.ObjectPose(o.valid, o.T_wo), o.t_capture + lag, tick=tick))
        return sent

    def _advance_to(self, t_plant: float) -> None:
        """Lockstep: hand ticks until the plant's clock reaches ``t_plant`` [s], then the clock heartbeat."""
        for _ in range(round((t_plant - self.plant.time) * self.cfg.rate_hz)):
            now = (self.stats["ticks"] + 1) * self.period_s
            self._release(now)
            self._tick(now)
        self._release(self._now())
        self._send_clock()

    def _send_clock(self) -> None:
        """Lockstep: the hand's heartbeat, stamped with the plant's clock (it tells the controller how far
        the hand has got; the emulated link never holds it back)."""
        self._send(P.Heartbeat(P.Role.HAND, self.state, self.reason), self.plant.time)

    # -- main loop --------------------------------------------------------------------------------------

    def begin(self) -> None:
        """Start the hand's clock and state (``run()`` calls it; tests may drive ``_tick()`` directly)."""
        self._t_wall0 = self._t_last_rx = self._clock()
        self._t_start = self._now()
        self._t_epoch = self._t_start - self.plant.time
        self._t_last_cmd = self._t_start
        self._t_hold = self._t_start
        self._t_hb = -math.inf
        self._last_cmd_seq = 0
        self._was_dead = self._was_frozen = False
        self._last_tick_packets: list[bytes] = []
        self._frozen_packets: list[bytes] = []
        self._q_at_start = self.plant.read().joints.q.copy()
        self._sent_seq = (-1, [-1] * self.plant.n_fingers)

    def run(self) -> dict:
        """Serve until a stop condition; returns the summary (also printed as the last line)."""
        from hardware.driver import set_realtime

        set_realtime(self.cfg.realtime_priority)
        self.begin()
        host, port = self.ep.address
        self._out(f"READY {host} {port}")
        try:
            if self.cfg.lockstep:
                self._serve_lockstep()
            else:
                self._serve_realtime()
        finally:
            self.ep.close()
            if self.servos is not None:
                self.servos.close()
        summary = self.summary()
        self._out(json.dumps(summary))
        return summary

    def _expired(self) -> bool:
        """A stop condition on the wall clock (``max_duration_s``, ``idle_exit_s``), announced as an event."""
        now = self._clock()
        if now - self._t_wall0 > self.cfg.max_duration_s:
            self._event("exit", why="max_duration_s")
            return True
        if self.cfg.idle_exit_s is not None and now - self._t_last_rx > self.cfg.idle_exit_s:
            self._event("exit", why="idle_exit_s")
            return True
        return False

    def _serve_realtime(self) -> None:
        next_tick = self._t_start + self.period_s
        while not self._stop and not self._expired():
            now = self._clock()
            wake = next_tick if not self._queue else min(next_tick, self._queue[0][0])
            if self._wait(wake - now):
                for data, addr in self.ep.recv_datagrams():
                    self._receive(data, addr)
            now = self._clock()
            self._release(now)
            if now >= next_tick:
                self._tick(now)
                next_tick += self.period_s
                behind = self._clock() - next_tick
                if behind > self.period_s:
                    # Late by more than a tick: the next ticks run back to back to catch up (the plant keeps
                    # real time); hopelessly late (machine stalled), resynchronise.
                    self.stats["overruns"] += 1
                    if behind > 50 * self.period_s:
                        next_tick = self._clock() + self.period_s

    def _serve_lockstep(self) -> None:
        # Nothing happens between datagrams: the controller's heartbeats run the ticks (_clock_request).
        while not self._stop and not self._expired():
            if self._wait(_POLL_S):
                for data, addr in self.ep.recv_datagrams():
                    self._receive(data, addr)

    def stop(self) -> None:
        self._stop = True

    def summary(self) -> dict:
        return {
            "event": "summary",
            "state": self.state.name,
            "reason": self.reason.name,
            "lockstep": self.cfg.lockstep,
            "transport": self.ep.counters.as_dict(),
            "faults_tx": self.tx.counts,
            "faults_rx": self.rx.counts,
            **self.stats,
            **({"bus": self.servos.stats()} if self.servos is not None else {}),
        }


def emulator_config_for_task(task: Any, **overrides: Any) -> EmulatorConfig:
    """The emulator settings that match a task's ``plant.hardware`` section: it listens where the driver
    will look (``hand_host``/``hand_port``, same key file), ticks once per physics step of the task's
    MuJoCo plant (``plant.sim.timestep_s``), runs in lockstep when the driver does and, when the driver is
    given ``realtime_priority``, runs SCHED_FIFO five levels above it."""
    from hardware.config import HardwareConfig

    hw = HardwareConfig.model_validate(task.plant.hardware)
    cfg = {
        "host": hw.hand_host,
        "port": hw.hand_port,
        "key_file": hw.key_file,
        "rate_hz": 1.0 / task.plant.sim.timestep_s,
        "lockstep": hw.lockstep,
        # A controller that runs real-time gets a hand above it, as firmware would be.
        "realtime_priority": None if hw.realtime_priority is None else min(99, hw.realtime_priority + 5),
    }
    cfg.update(overrides)
    return EmulatorConfig(**cfg)


def bus_config(servo_map: str | Path | None, task: Any = None) -> Any:
    """The servo map: the file ``servo_map``, else the one the task's ``plant.hardware.servo_map`` names
    (relative to the task file)."""
    from hardware.dynamixel.servo_map import load_bus_config, servo_map_path

    if servo_map is not None:
        return load_bus_config(servo_map)
    if task is None:
        raise ValueError("no servo map: give --servo-map")
    return load_bus_config(servo_map_path(task))


def bus_faults(text: str) -> Any:
    from hardware.dynamixel.servos import BusFaults

    return BusFaults.model_validate_json(text)


def serve(plant: Plant, cfg: EmulatorConfig, seed: int = 0, bus: tuple[Any, Any, Any] | None = None) -> dict:
    """Reset ``plant``, serve it until a stop condition (SIGTERM/SIGINT, max duration, idle), close it.
    ``bus``: (servo map, link path, bus faults) to serve the joints as Dynamixel servos (``attach_bus``)."""
    plant.reset(seed)
    emu = Emulator(plant, cfg)
    if bus is not None:
        emu.attach_bus(*bus)
    old = {s: signal.signal(s, lambda *_: emu.stop()) for s in (signal.SIGTERM, signal.SIGINT)}
    try:
        return emu.run()
    finally:
        for s, h in old.items():
            signal.signal(s, h)
        plant.close()


def main(argv: list[str] | None = None) -> int:
    """``python -m hardware.emulator [TASK.yaml | --fake-plant] [options]``."""
    ap = argparse.ArgumentParser(prog="python -m hardware.emulator", description=__doc__.split("\n")[0])
    ap.add_argument("task", nargs="?", help="task YAML whose MuJoCo plant is served")
    ap.add_argument("--fake-plant", action="store_true", help="serve the in-repo FakePlant instead of a task")
    ap.add_argument(
        "--host", default=None, help="bind address (default: the task's hand_host, else 127.0.0.1)"
    )
    ap.add_argument(
        "--port", type=int, default=None, help="UDP port (default: the task's hand_port, else 47100; 0: any)"
    )
    ap.add_argument(
        "--key-file", type=Path, default=None, help="HMAC-SHA256 key file (mandatory off loopback)"
    )
    ap.add_argument(
        "--rate-hz", type=float, default=None, help="hand tick (default: one physics step, else 1000)"
    )
    ap.add_argument(
        "--lockstep",
        action="store_true",
        default=None,
        help="advance only when the controller's heartbeat asks (default: the task's plant.hardware.lockstep)",
    )
    ap.add_argument("--command-timeout-s", type=float, default=0.1)
    ap.add_argument("--stop-after-s", type=float, default=0.2)
    ap.add_argument("--max-duration-s", type=float, default=3600.0)
    ap.add_argument("--idle-exit-s", type=float, default=None)
    ap.add_argument("--faults", default="{}", help="FaultConfig as JSON, e.g. '{\"loss\": 0.05}'")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument(
        "--bus", choices=("udp", "dynamixel"), default="udp", help="joints in UDP messages or on a servo bus"
    )
    ap.add_argument("--link", default=None, help="--bus dynamixel: where to link the bus's pseudo-terminal")
    ap.add_argument(
        "--servo-map", default=None, help="--bus dynamixel: servo map file (default: the task's servo_map)"
    )
    ap.add_argument("--bus-faults", default="{}", help="BusFaults as JSON, e.g. '{\"silent_ids\": [3]}'")
    ap.add_argument("--realtime-priority", type=int, default=None, help="SCHED_FIFO priority 1-99")
    a = ap.parse_args(argv)
    if bool(a.task) == a.fake_plant:
        ap.error("give exactly one of TASK.yaml or --fake-plant")
    if a.bus == "dynamixel" and a.link is None:
        ap.error("--bus dynamixel needs --link PATH")
    given = {
        k: v
        for k, v in {
            "host": a.host,
            "port": a.port,
            "key_file": a.key_file,
            "rate_hz": a.rate_hz,
            "lockstep": a.lockstep,
        }.items()
        if v is not None
    }
    common = {
        "command_timeout_s": a.command_timeout_s,
        "stop_after_s": a.stop_after_s,
        "max_duration_s": a.max_duration_s,
        "idle_exit_s": a.idle_exit_s,
        "faults": FaultConfig.model_validate_json(a.faults),
        "realtime_priority": a.realtime_priority,
    }
    if a.fake_plant:
        from hardware.fakeplant import FakePlant

        plant: Plant = FakePlant()
        cfg = EmulatorConfig(**common, **given)
    else:
        # the task's MuJoCo plant, built as every run builds it (sim and the builder are imported here,
        # so the emulator also runs where only the fake plant is wanted)
        from qproll.apps.build import make_sim_plant
        from qproll.task.loading import load_task

        task = load_task(a.task)
        plant = make_sim_plant(task)
        cfg = emulator_config_for_task(task, **common, **given)
    bus = None
    if a.bus == "dynamixel":
        bus = (bus_config(a.servo_map, None if a.fake_plant else task), a.link, bus_faults(a.bus_faults))
    try:
        serve(plant, cfg, a.seed, bus)
    except (TransportConfigError, PermissionError, ValueError) as e:
        print(f"python -m hardware.emulator: {e}", file=sys.stderr)
        return 2
    return 0


if __name__ == "__main__":
    os.environ.setdefault("OMP_NUM_THREADS", "1")
    sys.exit(main())
