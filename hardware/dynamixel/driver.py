"""The Dynamixel joint backend: the hand's joints as servos on a serial bus, behind the same supervisor.

:class:`DynamixelDriver` is a :class:`hardware.driver.HandDriver` whose joints are not in the hand's UDP
messages but on a Protocol 2.0 bus driven from here. The UDP link stays for what a servo bus does not carry:
the tactile frames and object poses of the sensor processes, and the hand's HELLO / ACTIVATE handshake
(docs/hardware.md). Everything the supervisor decides (clamps, rate limits, watchdog, stale policy, e-stop,
shutdown) is unchanged: only where the applied command goes and where the joint state comes from differ.

Start-up (``configure``): ping every servo of the servo map, torque off, write operating mode, return
delay, current, velocity and position limits (the position limits from the resolved hard limits and the
servo map's own, whichever is tighter), read every one back and refuse to start on a mismatch, check the
input voltage. ``activate``: the first state is read, goal positions are set to the commanded posture, and
torque goes on only when that posture is within ``torque_enable_tolerance_rad`` of the measured one.

Each tick: one sync write of goal positions (the applied command), one sync (or fast sync) read of
present current, velocity and position. In real time the two go out back to back as the command is
written, and the I/O thread collects the replies as they arrive: the exchange runs on the wire while the
controller computes or waits for its next period, instead of the controller waiting for it, and the
reading carries the time its request went out, so its age is what the supervisor and the controller see.
The line is half duplex: a command written while the exchange before it is still being answered is
held, and sent (the latest one) as soon as that exchange is collected or its time is up; the controller
never waits for the bus. In lockstep the read is one blocking exchange after the hand's clock has
advanced. A reply that times out, fails its CRC, comes from the wrong ID or
carries a status error is counted and named in the log with its servo and joint, its data discarded, and
the servos that failed are read again while the tick's budget (``retries``) lasts. A servo not read keeps
its last capture time, and the joint reading's capture time is the oldest of its servos': the supervisor
sees the age and applies its stale policy (hold, then stop). A status with the alert bit set makes the
backend read Hardware Error Status and the supervisor stops the hand (SERVO_FAULT), as does an input
voltage out of range (one servo's, in turn, every ``HEALTH_EVERY`` reads). On stop the servos hold the applied posture or
go limp (``on_stop``).
"""

from __future__ import annotations

import logging
import math
import time
from collections import Counter, deque
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import numpy as np

from hardware import protocol as P
from hardware.config import HardwareConfig
from hardware.driver import HandDriver, HardwareError
from hardware.dynamixel import control_table as T
from hardware.dynamixel import packets as D
from hardware.dynamixel.port import SerialBus
from hardware.dynamixel.servo_map import BusConfig, JointMap, load_bus_config
from hardware.dynamixel.servos import wire_time_s
from hardware.states import TerminationReason, WireMode
from hardware.supervisor import SupervisorOutput
from qproll.control.plant import JointReading

log = logging.getLogger("hardware.dynamixel")

HEALTH_EVERY = 5  # bus reads between reads of one servo's input voltage (the servos in turn)
_SETUP_TIMEOUT_S = 0.05  # per reply at start-up (not on the tick's budget) ...
_SETUP_TRIES = 5  # ... and tries per instruction
# In lockstep the emulator answers at once, all replies in one burst: this much wall-clock silence is a
# servo that does not answer, not a slow machine (the hand's clock stands still meanwhile).
_LOCKSTEP_SILENCE_S = 0.25


def _status_name(error: int) -> str:
    e = error & 0x7F
    return D.StatusError(e).name.lower() if e in D.StatusError._value2member_map_ else f"status error {e}"


@dataclass
class _Exchange:
    """A state read in flight: its IDs, when its request went out on the hand's clock [s], the local
    clock's deadline for its replies [s] and how many replies complete it."""

    ids: list[int]
    t_read: float
    deadline: float
    n_replies: int


class BusFault(HardwareError):
    """The bus did not answer as the start-up needs (a servo missing, a limit not taken)."""


class DynamixelDriver(HandDriver):
    """See the module docstring.

    Args:
        config: the task's ``plant.hardware`` section (``bus: dynamixel``, ``port``).
        bus: the servo map; default: the file ``config.servo_map`` names.
        clock: as for :class:`HandDriver`.
    """

    def __init__(
        self,
        config: HardwareConfig | dict[str, Any],
        bus: BusConfig | None = None,
        clock: Callable[[], float] = time.monotonic,
    ) -> None:
        super().__init__(config, clock)
        if self.cfg.port is None:
            raise HardwareError("plant.hardware.port (the serial device of the servo bus) is not set")
        if bus is None:
            if self.cfg.servo_map is None:
                raise HardwareError("no servo map given (plant.hardware.servo_map)")
            bus = load_bus_config(self.cfg.servo_map)
        self.bus_cfg = bus
        self.port: SerialBus | None = None
        self.map: JointMap | None = None
        self.bus_faults: Counter[str] = Counter()
        self.fault_log: list[dict] = []
        self._last_fault_log: dict[tuple[str, int], float] = {}
        self.torque_on = False
        self.bus_reads = 0
        self.models: dict[int, int] = {}
        self._inflight: _Exchange | None = None
        self._held: np.ndarray | None = None  # a command written while the line was busy [rad] ...
        self._t_held = 0.0  # ... and when it was written (local clock) [s]
        self.command_delay_s: deque[float] = deque(maxlen=200_000)  # write() → goals on the wire [s]
        self._t_exchange = -math.inf  # local clock when the last pipelined exchange went out [s]
        self._health_next = 0  # the servo whose input voltage is read next

    @classmethod
    def for_task(cls, task: Any) -> DynamixelDriver:
        """The backend of a task: its ``plant.hardware`` section and the servo map it names."""
        from hardware.dynamixel.servo_map import servo_map_path

        return cls(task.plant.hardware, load_bus_config(servo_map_path(task)))

    # -- lifecycle -------------------------------------------------------------------------------------

    def configure(self) -> None:
        if self._phase not in ("unconfigured", "closed"):
            return
        super().configure()
        try:
            self.map = JointMap(self.bus_cfg, self._info().joint_names)
            n = len(self.map.ids)
            self._servo_t = np.full(n, -math.inf)
            self._servo_q = np.zeros(n)
            self._servo_dq = np.zeros(n)
            self._position_ticks = np.full(n, float(T.CENTRE_TICKS))  # raw registers of the last good read
            self._velocity_units = np.zeros(n)
            self.current = np.zeros(n)
            self._bus_seq = -1
            self._inflight = self._held = None
            self.port = SerialBus(self.cfg.port, self.bus_cfg.baud_rate, self.clock)
            self._setup_servos()
        except BaseException:
            self._shutdown_io()
            raise

    def activate(self) -> None:
        super().activate()
        try:
            self.enable_torque(self._sup().last_applied)
        except HardwareError:
            with self._lock:
                self._note(self._sup().stop(TerminationReason.SERVO_FAULT, "torque not enabled"))
            self._phase = "inactive"
            raise

    def enable_torque(self, q_cmd: np.ndarray) -> None:
        """Set the goals to ``q_cmd`` [rad] and turn the torque on, only if a fresh state has been read and
        ``q_cmd`` is within ``torque_enable_tolerance_rad`` of it; raises :class:`HardwareError` otherwise
        (torque stays off)."""
        with self._lock:
            m = self._map()
            self._bus_cycle()
            age = self._hand_now() - float(np.min(self._servo_t))
            if not age <= self.cfg.stale_limit_joints_s:
                raise HardwareError(f"torque not enabled: no fresh joint state (age {age:.3f} s)")
            dev = np.abs(np.asarray(q_cmd, float) - self._servo_q)
            k = int(np.argmax(dev))
            tol = self.bus_cfg.torque_enable_tolerance_rad
            if dev[k] > tol:
                raise HardwareError(
                    f"torque not enabled: servo {m.ids[k]} ({m.joint_names[k]}) commanded "
                    f"{q_cmd[k]:.4f} rad, measured {self._servo_q[k]:.4f} rad ({dev[k]:.4f} > {tol} rad)"
                )
            self._write_goals(q_cmd)
            for i in m.ids:
                self._write_verified(i, "torque_enable", 1)
            self.torque_on = True

    def _shutdown_io(self) -> None:
        super()._shutdown_io()  # the I/O thread first: nothing else uses the port after this
        if self.port is not None:
            try:
                self._line_free()
                self._send_held()  # the last command written, if the line was busy then
                self._line_free()
                if self.torque_on and self.bus_cfg.on_stop == "torque_off":
                    self._torque_off()
            finally:
                self.port.close()
                self.port = None
                self._inflight = self._held = None

    # -- the bus ---------------------------------------------------------------------------------------

    def _map(self) -> JointMap:
        if self.map is None:
            raise HardwareError("the driver is not configured")
        return self.map

    def _port(self) -> SerialBus:
        if self.port is None:
            raise HardwareError("the bus is not open")
        return self.port

    def _fault(self, kind: str, dxl_id: int, detail: str = "") -> None:
        """Count a bus fault and log it with its servo and joint (a repeat within a second is counted,
        not logged again)."""
        m = self._map()
        self.bus_faults[kind] += 1
        self.bus_faults[f"{kind}:{dxl_id}"] += 1
        joint = m.joint_names[m.ids.index(dxl_id)] if dxl_id in m.ids else "?"
        now = self._now()
        last = self._last_fault_log.get((kind, dxl_id))
        if last is None or now - last >= 1.0:
            self._last_fault_log[(kind, dxl_id)] = now
            e = {"t": self._hand_now(), "kind": kind, "servo": dxl_id, "joint": joint, "detail": detail}
            self.fault_log.append(e)
            log.warning("bus %s: servo %d (%s) %s", kind, dxl_id, joint, detail)

    @property
    def _pipelined(self) -> bool:
        return not self.cfg.lockstep

    def _line_free(self) -> None:
        """Half duplex: the exchange in flight is collected (waiting for its replies until its deadline)
        before anything else is sent."""
        if self._inflight is not None:
            self._collect(wait=True)

    def _bus_request(
        self, pkt: bytes, n: int, reply_bytes: int, timeout_s: float
    ) -> list[D.Packet | D.BadPacket]:
        self._line_free()
        # In lockstep only a reply that never comes is a timeout: how busy the machine is must not matter.
        if self.cfg.lockstep:
            return self._port().transact(pkt, n, reply_bytes, _LOCKSTEP_SILENCE_S, burst=True)
        return self._port().transact(pkt, n, reply_bytes, timeout_s)

    def _one(self, pkt: bytes, dxl_id: int, reply_bytes: int, what: str) -> D.Packet | None:
        """One instruction to one servo with its reply checked (start-up); None on a fault (counted)."""
        for _ in range(_SETUP_TRIES):
            got = self._bus_request(pkt, 1, reply_bytes, _SETUP_TIMEOUT_S)
            r = self._check_reply(got[0] if got else None, dxl_id, what)
            if r is not None:
                return r
        return None

    def _check_reply(self, r: D.Packet | D.BadPacket | None, dxl_id: int, what: str) -> D.Packet | None:
        if r is None:
            self._fault("timeout", dxl_id, what)
            return None
        if isinstance(r, D.BadPacket):
            self._fault("crc" if r.why == "crc" else "bad_packet", dxl_id, f"{what}: {r.why}")
            return None
        if not r.is_status or r.dxl_id != dxl_id:
            self._fault("wrong_id", dxl_id, f"{what}: reply from ID {r.dxl_id}")
            return None
        assert r.error is not None
        if r.error & 0x7F:
            self._fault("status_error", dxl_id, f"{what}: {_status_name(r.error)}")
            return None
        if r.error & D.ALERT:
            self._on_alert(dxl_id)
        return r

    def _read(self, dxl_id: int, name: str) -> int | None:
        f = T.BY_NAME[name]
        r = self._one(D.read(dxl_id, f.address, f.size), dxl_id, 11 + f.size, f"read {name}")
        if r is None or len(r.params) != f.size:
            return None
        return T.to_int(r.params, f.signed)

    def _write_verified(self, dxl_id: int, name: str, value: int) -> None:
        """Write a field and read it back; :class:`BusFault` naming the servo when it does not hold."""
        f = T.BY_NAME[name]
        m = self._map()
        joint = m.joint_names[m.ids.index(dxl_id)]
        data = T.to_bytes(value, f.size, f.signed)
        if self._one(D.write(dxl_id, f.address, data), dxl_id, 11, f"write {name}") is None:
            raise BusFault(f"servo {dxl_id} ({joint}): writing {name} = {value} failed")
        back = self._read(dxl_id, name)
        if back != value:
            raise BusFault(f"servo {dxl_id} ({joint}): {name} reads back {back}, written {value}")

    def _setup_servos(self) -> None:
        m = self._map()
        sup = self._sup()
        for i, j in zip(m.ids, m.joint_names, strict=True):
            r = self._one(D.ping(i), i, 14, "ping")
            if r is None:
                raise BusFault(f"servo {i} ({j}) does not answer a ping")
            self.models[i] = T.to_int(r.params[:2], False)
        lo = sup.limits.hard_min.copy()
        hi = sup.limits.hard_max.copy()
        for k, s in enumerate(m.servos):
            if s.min_rad is not None:
                if s.min_rad < lo[k] or (s.max_rad is not None and s.max_rad > hi[k]):
                    raise BusFault(f"servo {s.id} ({s.joint}): servo map limits outside the hand's")
                lo[k] = s.min_rad
            if s.max_rad is not None:
                hi[k] = s.max_rad
        tmin, tmax = m.tick_limits(lo, hi)
        # Every goal is clamped to the joint limits here: in current-based position mode (multi-turn) the
        # firmware does not enforce its position limit registers, which hold one turn (0..4095) only.
        self._goal_lo, self._goal_hi = tmin, tmax
        b = self.bus_cfg
        one_turn = (tmin >= 0) & (tmax <= T.TICKS_PER_REV - 1)
        if b.operating_mode == "position" and not np.all(one_turn):
            k = int(np.flatnonzero(~one_turn)[0])
            raise BusFault(
                f"servo {m.ids[k]} ({m.joint_names[k]}): its joint range needs more than one servo turn "
                "(gear ratio): use operating_mode current_based_position"
            )
        rmin = np.clip(tmin, 0, T.TICKS_PER_REV - 1)
        rmax = np.clip(tmax, 0, T.TICKS_PER_REV - 1)
        for k, s in enumerate(m.servos):
            self._write_verified(s.id, "torque_enable", 0)
            self._write_verified(s.id, "operating_mode", b.mode_value)
            self._write_verified(s.id, "return_delay_time", b.return_delay_us // 2)
            cur = b.current_limit if s.current_limit is None else s.current_limit
            self._write_verified(s.id, "current_limit", cur)
            self._write_verified(s.id, "velocity_limit", b.velocity_limit)
            self._write_verified(s.id, "min_position_limit", int(rmin[k]))
            self._write_verified(s.id, "max_position_limit", int(rmax[k]))
        self._health(startup=True)

    def _health(self, startup: bool = False) -> None:
        """Input voltage against its range: out of it ⇒ stop (or refuse to start). At start-up every
        servo's; then one servo's per call, in turn, so that no tick pays for a read of them all."""
        m = self._map()
        if startup:
            which = list(range(len(m.ids)))
        else:
            which = [self._health_next]
            self._health_next = (self._health_next + 1) % len(m.ids)
        for i, j in ((m.ids[k], m.joint_names[k]) for k in which):
            v = self._read(i, "present_input_voltage")
            if v is None:
                continue  # counted as a fault; the joint state's age is what the supervisor watches
            volts = v / 10.0
            if not self.bus_cfg.min_voltage_v <= volts <= self.bus_cfg.max_voltage_v:
                lo, hi = self.bus_cfg.min_voltage_v, self.bus_cfg.max_voltage_v
                why = f"servo {i} ({j}): input voltage {volts:.1f} V outside [{lo}, {hi}] V"
                self._fault("voltage", i, f"{volts:.1f} V")
                if startup:
                    raise BusFault(why)
                self._note(self._sup().stop(TerminationReason.SERVO_FAULT, why))

    def _on_alert(self, dxl_id: int) -> None:
        """A status with the alert bit: read what the servo latched and stop the hand."""
        m = self._map()
        bits = self._read_raw_error(dxl_id)
        names = [e.name.lower() for e in T.HardwareError if bits is not None and bits & e] or ["unknown"]
        joint = m.joint_names[m.ids.index(dxl_id)]
        self._fault("hardware_error", dxl_id, ", ".join(names))
        why = f"servo {dxl_id} ({joint}) hardware error: {', '.join(names)}"
        if self.sup is not None and self._phase in ("active", "inactive", "configured"):
            self._note(self.sup.stop(TerminationReason.SERVO_FAULT, why))

    def _read_raw_error(self, dxl_id: int) -> int | None:
        # Not through _one: its reply has the alert bit again, which must not recurse.
        f = T.BY_NAME["hardware_error_status"]
        got = self._bus_request(D.read(dxl_id, f.address, 1), 1, 12, _SETUP_TIMEOUT_S)
        if got and isinstance(got[0], D.Packet) and got[0].dxl_id == dxl_id and len(got[0].params) == 1:
            return got[0].params[0]
        return None

    def _goal_packet(self, q: np.ndarray) -> bytes:
        """The sync write of goal positions for ``q`` [rad], clamped to the joint limits."""
        m = self._map()
        ticks = np.clip(m.ticks(q), self._goal_lo, self._goal_hi)
        f = T.BY_NAME["goal_position"]
        data = {i: T.to_bytes(int(t), 4, True) for i, t in zip(m.ids, ticks, strict=True)}
        return D.sync_write(f.address, f.size, data)

    def _write_goals(self, q: np.ndarray) -> None:
        self._line_free()
        pkt = self._goal_packet(q)
        self._port().send(pkt)
        self.command_delay_s.append(wire_time_s(len(pkt), self.bus_cfg.baud_rate))

    def _torque_off(self) -> None:
        f = T.BY_NAME["torque_enable"]
        m = self._map()
        self._line_free()
        self._port().send(D.sync_write(f.address, 1, {i: b"\x00" for i in m.ids}))
        self.torque_on = False

    def _bus_cycle(self) -> None:
        """Read present current, velocity and position of every servo (the lock held), retrying the ones
        that failed while ``retries`` lasts; updates each servo's capture time only from a good reply."""
        m = self._map()
        todo = list(m.ids)
        t_read = self._hand_now()
        for _ in range(1 + self.bus_cfg.retries):
            if not todo:
                break
            todo = self._read_state(todo, t_read)
            t_read = self._hand_now()
        self._after_read()

    def _after_read(self) -> None:
        """A state read is done: the health check in turn, and the joint reading from every servo's
        latest good values."""
        self.bus_reads += 1
        if self.bus_reads % HEALTH_EVERY == 0 and self._phase == "active":
            self._health()
        self._bus_seq += 1
        # The joint reading is as old as its oldest servo: a servo not read makes it stale, visibly.
        self._joints = JointReading(
            float(np.min(self._servo_t)), self._bus_seq, self._servo_q.copy(), self._servo_dq.copy()
        )

    def _state_request(self, ids: list[int]) -> tuple[bytes, int, int]:
        """The sync (or fast sync) read of the state block of ``ids``: packet, replies and reply bytes."""
        L = T.STATE_LENGTH
        pkt = D.sync_read(T.STATE_ADDRESS, L, ids, fast=self.bus_cfg.read == "fast_sync")
        if self.bus_cfg.read == "fast_sync":
            return pkt, 1, 11 + len(ids) * (L + 4)
        return pkt, len(ids), len(ids) * (11 + L)

    def _exchange(self, q: np.ndarray, t_written: float) -> None:
        """Real time, the lock held: the goals for ``q`` [rad] (written at ``t_written``, local clock [s])
        and the state request, back to back in one write; the replies are collected later
        (:meth:`_collect`)."""
        self._line_free()
        port = self._port()
        goals = self._goal_packet(q)
        ids = list(self._map().ids)
        pkt, n, reply_bytes = self._state_request(ids)
        t_read = self._hand_now()
        port.begin(goals + pkt)
        wire = wire_time_s(len(goals) + len(pkt) + reply_bytes, self.bus_cfg.baud_rate)
        self._t_exchange = self.clock()
        self.command_delay_s.append(
            self._t_exchange - t_written + wire_time_s(len(goals), self.bus_cfg.baud_rate)
        )
        self._inflight = _Exchange(ids, t_read, self._t_exchange + wire + self.bus_cfg.reply_timeout_s, n)

    def _collect(self, wait: bool) -> None:
        """The replies of the exchange in flight. Complete, or its deadline passed (or ``wait``: waiting
        for it), they are taken as one read, the failed servos read again while ``retries`` last;
        otherwise the exchange stays in flight."""
        x = self._inflight
        if x is None:
            return
        got = self._port().collect(x.n_replies, x.deadline if wait else -math.inf)
        if len(got) < x.n_replies and not wait and self.clock() < x.deadline:
            return
        self._inflight = None
        todo = self._take_state(x.ids, got, x.t_read)
        for _ in range(self.bus_cfg.retries):
            if not todo:
                break
            todo = self._read_state(todo, self._hand_now())
        self._after_read()

    def _read_state(self, ids: list[int], t_read: float) -> list[int]:
        """One blocking sync read of the state block of ``ids``; returns the IDs not read."""
        pkt, n, reply_bytes = self._state_request(ids)
        return self._take_state(
            ids, self._bus_request(pkt, n, reply_bytes, self.bus_cfg.reply_timeout_s), t_read
        )

    def _take_state(self, ids: list[int], replies: list[D.Packet | D.BadPacket], t_read: float) -> list[int]:
        """The replies of a state read of ``ids`` requested at ``t_read`` [s], each checked; the good
        values stored with that time. Returns the IDs not read."""
        m = self._map()
        L = T.STATE_LENGTH
        got: dict[int, bytes] = {}
        if self.bus_cfg.read == "fast_sync":
            r = replies[0] if replies else None
            if r is None:
                for i in ids:
                    self._fault("timeout", i, "fast sync read")
            elif isinstance(r, D.BadPacket):
                for i in ids:
                    self._fault("crc", i, "fast sync read")
            else:
                try:
                    segs = D.fast_sync_segments(r, L)
                except D.BadPacket:
                    segs = []
                    for i in ids:
                        self._fault("bad_packet", i, "fast sync read: short reply")
                seg_ids = [i for _, i, _, _ in segs]
                if any(i not in ids for i in seg_ids) or len(set(seg_ids)) < len(seg_ids):
                    # As for a sync read: an ID not asked or answering twice, and no segment is trusted.
                    for i in seg_ids:
                        self._fault("wrong_id", i, "fast sync read: segment not asked or repeated")
                    return list(ids)
                for err, i, data, ok in segs:
                    if not ok:
                        self._fault("crc", i, "fast sync read segment")
                    elif err & 0x7F:
                        self._fault("status_error", i, _status_name(err))
                    else:
                        if err & D.ALERT:
                            self._on_alert(i)
                        got[i] = data
                for i in ids:
                    if segs and i not in seg_ids:
                        self._fault("timeout", i, "fast sync read: no segment")
        else:
            bad: list[str] = []
            # Servos answer in the order of the ID list, a silent one skipped; when all answered, each reply
            # is in its own slot. A reply out of that order, from an ID not asked or from an ID that answers
            # twice (an ID collision, or a reply sent with another servo's ID) makes the whole read
            # untrustworthy: which reply is whose can no longer be told, so none is taken (the IDs are read
            # again while the tick's retries last).
            seen = Counter(r.dxl_id for r in replies if isinstance(r, D.Packet))
            exact = len(replies) == len(ids)
            accepted: list[D.Packet] = []
            last = -1
            trusted = True
            for k, r in enumerate(replies):
                if isinstance(r, D.BadPacket):
                    # Whose reply it was is unknown (its ID byte may be the damaged one): it is named after
                    # a servo found missing below.
                    bad.append("crc" if r.why == "crc" else "bad_packet")
                    continue
                pos = ids.index(r.dxl_id) if r.dxl_id in ids else -1
                if r.is_status and seen[r.dxl_id] == 1 and pos > last and (not exact or pos == k):
                    accepted.append(r)
                    last = pos
                else:
                    self._fault("wrong_id", r.dxl_id, "sync read: reply out of order, not asked or repeated")
                    trusted = False
            if not trusted:
                return list(ids)
            for r in accepted:
                if r.error is not None and r.error & 0x7F:
                    self._fault("status_error", r.dxl_id, _status_name(r.error))
                    continue
                if r.error is not None and r.error & D.ALERT:
                    self._on_alert(r.dxl_id)
                if len(r.params) == L:
                    got[r.dxl_id] = r.params
            pending = [i for i in ids if i not in got and seen[i] == 0]
            for k, i in enumerate(pending):
                self._fault(bad[k] if k < len(bad) else "timeout", i, "sync read")
        missing = []
        for i in ids:
            data = got.get(i)
            if data is None:
                missing.append(i)
                continue
            # the state block: present current (2 bytes), velocity (4), position (4)
            k = m.ids.index(i)
            self.current[k] = T.to_int(data[0:2], True)
            self._velocity_units[k] = T.to_int(data[2:6], True)
            self._position_ticks[k] = T.to_int(data[6:10], True)
            self._servo_t[k] = t_read
        self._servo_dq = m.dq(self._velocity_units)
        self._servo_q = m.q(self._position_ticks)
        return missing

    # -- hooks of the base driver ------------------------------------------------------------------------

    def _transmit(self, out: SupervisorOutput) -> None:
        if self.port is None or self.map is None:
            return
        if out.wire_mode is WireMode.STOP and self.bus_cfg.on_stop == "torque_off":
            if self.torque_on:
                self._torque_off()
            return
        if not (self._pipelined and self.torque_on):
            self._write_goals(out.command.q_des)
            return
        if self._inflight is not None:
            self._collect(wait=False)
        if self._inflight is None:
            self._held = None
            self._exchange(out.command.q_des, self.clock())
        else:
            # sent when the line is free (_io_ready, _periodic); a newer command replaces it
            self._held, self._t_held = out.command.q_des, self.clock()

    def _send_held(self) -> None:
        if self._inflight is None and self._held is not None and self.torque_on:
            q, self._held = self._held, None
            self._exchange(q, self._t_held)

    def _io_fds(self) -> list[int]:
        port = self.port
        return [port.fileno()] if self._inflight is not None and port is not None else []

    def _io_ready(self) -> None:
        # Replies have arrived: collected at once (a fresh reading for the controller's next read()),
        # and a held command goes out on the freed line.
        if self._inflight is not None and self.port is not None:
            self._collect(wait=False)
            self._send_held()

    def _periodic(self) -> None:
        # In lockstep the bus is read here, after the hand's clock has advanced. In real time every
        # command sent starts an exchange (_transmit) and the I/O thread collects it as its replies
        # arrive (_io_ready); here it collects one whose time is up, and reads the bus itself when no
        # command has gone out for more than a period (stopped).
        if self.map is not None and self._phase == "active":
            if self.cfg.lockstep:
                self._bus_cycle()
            elif self._inflight is not None:
                self._collect(wait=False)
                self._send_held()
            elif self.clock() - self._t_exchange >= 1.5 * self.cfg.period_s:
                self._bus_cycle()
        super()._periodic()

    def _wait_first_readings(self) -> None:
        with self._lock:
            self._bus_cycle()
        super()._wait_first_readings()

    def _on_packet(self, pkt: P.Packet) -> None:
        b = pkt.body
        if isinstance(b, P.JointState):
            # The joints come from the bus: a hand-side joint state gives only the hand's state and clock.
            if pkt.header.session != self._hand_session:
                return
            now = self.clock()
            self._offset_sample(pkt.header.t_capture - now, now)
            self._hand_status(b.state, b.reason)
            return
        if isinstance(b, P.Heartbeat) and not self.cfg.lockstep and pkt.header.session == self._hand_session:
            now = self.clock()
            self._offset_sample(pkt.header.t_capture - now, now)
        super()._on_packet(pkt)

    def measured_latency(self) -> dict[str, float]:
        """As the base driver's, but a goal has no echo on the bus: ``command_s`` is the median delay
        from ``write()`` until the goals have crossed the wire (held while the line was busy, then the
        sync write's wire time); the servo acts on a goal as it arrives."""
        with self._lock:
            d = float(np.median(self.command_delay_s)) if self.command_delay_s else math.nan
        return {**super().measured_latency(), "command_s": d}

    def stats(self) -> dict:
        s = super().stats()
        s["bus"] = {
            "faults": dict(self.bus_faults),
            "fault_events": self.fault_log[-200:],
            "reads": self.bus_reads,
            "bytes_out": self.port.bytes_out if self.port else None,
            "bytes_in": self.port.bytes_in if self.port else None,
            "models": self.models,
        }
        return s
