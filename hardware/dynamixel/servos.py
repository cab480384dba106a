"""Emulated X-series servos on one bus: control tables, the instructions of Protocol 2.0, status packets,
the wire time of every exchange, and fault injection. No I/O: :class:`ServoBus.handle` takes the bytes of
one instruction packet and returns the replies with the time each would finish arriving.

Like the firmware: a packet with a bad CRC is ignored (no reply, nothing applied); an EEPROM field written
with torque on is an access error; a goal position outside the position limits is a data limit error and
is not applied; a latched hardware error sets the alert bit (bit 7) of every status and turns the torque
off until a reboot. Broadcast instructions other than ping get no reply.
"""

from __future__ import annotations

import random
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Annotated

from pydantic import BaseModel, ConfigDict, Field

from hardware.dynamixel import control_table as T
from hardware.dynamixel import packets as D

Prob = Annotated[float, Field(ge=0.0, le=1.0)]
NonNeg = Annotated[float, Field(ge=0.0)]
BITS_PER_BYTE = 10  # start + 8 data + stop
_ID = T.BY_NAME["id"].address
_RETURN_DELAY = T.BY_NAME["return_delay_time"].address


class BusFaults(BaseModel):
    """Faults of the emulated bus. Times are on the bus clock from its start [s]."""

    model_config = ConfigDict(extra="forbid")

    silent_ids: list[int] = Field(default_factory=list)  # these servos stop answering ...
    silent_after_s: NonNeg = 0.0  # ... from this time on
    corrupt: Prob = 0.0  # per reply: one bit flipped
    wrong_id: Prob = 0.0  # per reply: sent with the ID of another servo (an ID collision)
    hardware_error: dict[int, int] = Field(default_factory=dict)  # ID → Hardware Error Status bits ...
    hardware_error_after_s: NonNeg = 0.0  # ... latched from this time on
    input_voltage_v: float | None = None  # reported by every servo instead of 12 V
    latency_s: NonNeg = 0.0  # extra delay of every reply
    seed: int = 0


def wire_time_s(n_bytes: int, baud: int) -> float:
    """Time [s] to send ``n_bytes`` at ``baud`` bit/s."""
    return n_bytes * BITS_PER_BYTE / baud


class Servo:
    """One servo's control table and state."""

    def __init__(self, dxl_id: int, model_number: int = 1030) -> None:
        self.table = bytearray(T.TABLE_SIZE)
        for f in T.FIELDS:
            self.set(f.name, f.default)
        self.set("id", dxl_id)
        self.set("model_number", model_number)
        self.set("baud_rate", 6)  # 4 Mbaud, as a fast hand is configured
        self.set("min_position_limit", 0)
        self.set("max_position_limit", 4095)
        self.set("present_position", T.CENTRE_TICKS)
        self.set("goal_position", T.CENTRE_TICKS)
        self.hardware_error = 0
        self.reboots = 0

    @property
    def id(self) -> int:
        return self.table[_ID]  # one byte, read on every reply: without the field lookup

    def get(self, name: str) -> int:
        f = T.BY_NAME[name]
        return T.to_int(self.table[f.address : f.address + f.size], f.signed)

    def set(self, name: str, value: int) -> None:
        f = T.BY_NAME[name]
        self.table[f.address : f.address + f.size] = T.to_bytes(value, f.size, f.signed)

    @property
    def torque(self) -> bool:
        return bool(self.table[T.BY_NAME["torque_enable"].address])

    def latch(self, bits: int) -> None:
        """A hardware error: latched, torque off (as the firmware's shutdown does)."""
        self.hardware_error |= bits
        self.set("hardware_error_status", self.hardware_error)
        self.set("torque_enable", 0)

    def reboot(self) -> None:
        self.hardware_error = 0
        self.set("hardware_error_status", 0)
        self.set("torque_enable", 0)
        self.reboots += 1

    def error_byte(self, status: int) -> int:
        return status | (D.ALERT if self.hardware_error else 0)

    def read(self, address: int, length: int) -> tuple[int, bytes]:
        if address + length > T.TABLE_SIZE or length == 0:
            return D.StatusError.DATA_RANGE, b""
        return 0, bytes(self.table[address : address + length])

    def write(self, address: int, data: bytes) -> int:
        """Write ``data`` at ``address``; returns the status error (0: written)."""
        if address + len(data) > T.TABLE_SIZE or not data:
            return D.StatusError.DATA_RANGE
        one = T.BY_ADDRESS.get(address)
        if one is not None and one.size == len(data):
            touched = [one]  # the common case, one whole field, without a scan of the table
        else:
            touched = [
                f for f in T.FIELDS if f.address < address + len(data) and address < f.address + f.size
            ]
        covered = sum(f.size for f in touched)
        if not touched or covered != len(data) or touched[0].address != address:
            return D.StatusError.DATA_LENGTH  # part of a field, or bytes between fields
        if any(not f.writable for f in touched):
            return D.StatusError.ACCESS
        if self.torque and any(f.eeprom for f in touched):
            return D.StatusError.ACCESS
        goal = T.BY_NAME["goal_position"]
        if any(f is goal for f in touched) and self.get("operating_mode") == T.OperatingMode.POSITION:
            # Only single-turn position mode enforces the position limits (the others are multi-turn).
            g = T.to_int(data[goal.address - address : goal.address - address + 4], True)
            if not self.get("min_position_limit") <= g <= self.get("max_position_limit"):
                return D.StatusError.DATA_LIMIT
        if self.hardware_error and any(f.name == "torque_enable" for f in touched) and data[0]:
            return D.StatusError.RESULT_FAIL  # torque stays off until a reboot
        self.table[address : address + len(data)] = data
        return 0


@dataclass
class Reply:
    """A reply's bytes and the bus time [s] when its last byte has arrived."""

    t_done: float
    data: bytes


@dataclass
class BusStats:
    instructions: int = 0
    replies: int = 0
    bad_instructions: int = 0
    corrupted_replies: int = 0
    wrong_id_replies: int = 0
    silent: int = 0
    goal_writes: int = 0
    counts: dict[str, int] = field(default_factory=dict)


class ServoBus:
    """Servos on one bus at ``baud`` bit/s.

    Args:
        refresh: called before each instruction is handled, to bring the present values up to date.
        on_goal: called after goal positions were written (the IDs written).
        on_torque: called after a torque enable changed (the IDs).
    """

    def __init__(
        self,
        ids: list[int],
        baud: int,
        faults: BusFaults | None = None,
        refresh: Callable[[], None] | None = None,
        on_goal: Callable[[list[int]], None] | None = None,
        on_torque: Callable[[list[int]], None] | None = None,
    ) -> None:
        self.servos = {i: Servo(i) for i in ids}
        self.baud = baud
        self.faults = faults or BusFaults()
        self._rng = random.Random(self.faults.seed)
        self._refresh = refresh or (lambda: None)
        self._on_goal = on_goal or (lambda ids: None)
        self._on_torque = on_torque or (lambda ids: None)
        self.stats = BusStats()
        self.t0 = 0.0

    def _silent(self, i: int, now: float) -> bool:
        f = self.faults
        return i in f.silent_ids and now - self.t0 >= f.silent_after_s

    def _apply_time_faults(self, now: float) -> None:
        f = self.faults
        if f.hardware_error and now - self.t0 >= f.hardware_error_after_s:
            for i, bits in f.hardware_error.items():
                s = self.servos.get(i)
                if s is not None and (s.hardware_error & bits) != bits and s.reboots == 0:
                    s.latch(bits)
        if f.input_voltage_v is not None:
            for s in self.servos.values():
                s.set("present_input_voltage", round(f.input_voltage_v * 10))

    def _status(self, s: Servo, err: int, params: bytes = b"") -> bytes:
        dxl_id = s.id
        if self.faults.wrong_id and self._rng.random() < self.faults.wrong_id:
            others = [i for i in self.servos if i != dxl_id] or [(dxl_id + 1) % 0xFD]
            dxl_id = self._rng.choice(others)
            self.stats.wrong_id_replies += 1
        pkt = D.encode_status(dxl_id, s.error_byte(err), params)
        return self._damage(pkt)

    def _damage(self, pkt: bytes) -> bytes:
        if self.faults.corrupt and self._rng.random() < self.faults.corrupt:
            b = bytearray(pkt)
            bit = self._rng.randrange(len(b) * 8)
            b[bit // 8] ^= 1 << (bit % 8)
            self.stats.corrupted_replies += 1
            return bytes(b)
        return pkt

    def _delay_s(self, s: Servo) -> float:
        return s.table[_RETURN_DELAY] * 2e-6 + self.faults.latency_s

    def handle(self, pkt: D.Packet | D.BadPacket, t_end: float) -> list[Reply]:
        """Answer one received packet whose last byte arrived at bus time ``t_end`` [s]."""
        if isinstance(pkt, D.BadPacket) or pkt.is_status:
            self.stats.bad_instructions += int(isinstance(pkt, D.BadPacket))
            return []  # a corrupted instruction is ignored, as the firmware does
        self.stats.instructions += 1
        name = D.Instruction(pkt.inst).name if pkt.inst in D.Instruction._value2member_map_ else hex(pkt.inst)
        self.stats.counts[name] = self.stats.counts.get(name, 0) + 1
        self._refresh()
        self._apply_time_faults(t_end)
        bcast = pkt.dxl_id == D.BROADCAST_ID
        targets = list(self.servos.values()) if bcast else [s for s in [self.servos.get(pkt.dxl_id)] if s]
        targets = [s for s in targets if not self._silent(s.id, t_end)]
        out: list[Reply] = []
        t = t_end

        def send(s: Servo, data: bytes) -> None:
            nonlocal t
            t = t + self._delay_s(s) + wire_time_s(len(data), self.baud)
            out.append(Reply(t, data))
            self.stats.replies += 1

        inst, p = pkt.inst, pkt.params
        if inst == D.Instruction.PING:
            for s in targets:
                send(s, self._status(s, 0, D.u16(s.get("model_number")) + bytes([s.get("firmware_version")])))
        elif inst in (D.Instruction.READ, D.Instruction.WRITE) and not bcast:
            for s in targets:
                if len(p) < 2 + (2 if inst == D.Instruction.READ else 1):
                    send(s, self._status(s, D.StatusError.DATA_LENGTH))
                    continue
                addr = p[0] | (p[1] << 8)
                if inst == D.Instruction.READ:
                    err, data = s.read(addr, p[2] | (p[3] << 8))
                    send(s, self._status(s, err, data))
                else:
                    err = self._write(s, addr, p[2:])
                    send(s, self._status(s, err))
        elif inst == D.Instruction.REBOOT and not bcast:
            for s in targets:
                send(s, self._status(s, 0))
                s.reboot()
                self._on_torque([s.id])
        elif inst in (D.Instruction.SYNC_READ, D.Instruction.FAST_SYNC_READ) and bcast and len(p) >= 4:
            addr, length = p[0] | (p[1] << 8), p[2] | (p[3] << 8)
            asked = [self.servos[i] for i in p[4:] if i in self.servos and not self._silent(i, t_end)]
            if inst == D.Instruction.SYNC_READ:
                for s in asked:
                    err, data = s.read(addr, length)
                    send(s, self._status(s, err, data))
            elif asked:
                segs = []
                for s in asked:
                    err, data = s.read(addr, length)
                    segs.append((s.error_byte(err), s.id, data if not err else bytes(length)))
                # One packet; each servo appends its segment after its own return delay.
                t += sum(self._delay_s(s) for s in asked)
                send(asked[-1], self._damage(D.fast_sync_reply(segs)))
        elif inst == D.Instruction.SYNC_WRITE and bcast and len(p) >= 4:
            addr, length = p[0] | (p[1] << 8), p[2] | (p[3] << 8)
            written = []
            for k in range(4, len(p) - length, length + 1):
                s = self.servos.get(p[k])
                if s is not None and not self._silent(s.id, t_end):
                    if self._write(s, addr, p[k + 1 : k + 1 + length], notify=False) == 0:
                        written.append(s.id)
            self._notify(addr, length, written)
        return out

    def _write(self, s: Servo, addr: int, data: bytes, notify: bool = True) -> int:
        err = s.write(addr, data)
        if err == 0 and notify:
            self._notify(addr, len(data), [s.id])
        return err

    def _notify(self, addr: int, length: int, ids: list[int]) -> None:
        if not ids:
            return
        goal, torque = T.BY_NAME["goal_position"], T.BY_NAME["torque_enable"]
        if addr <= goal.address < addr + length:
            self.stats.goal_writes += 1
            self._on_goal(ids)
        if addr <= torque.address < addr + length:
            self._on_torque(ids)
