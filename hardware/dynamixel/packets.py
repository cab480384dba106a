"""Dynamixel Protocol 2.0 packets: CRC-16, byte stuffing, instruction and status packets, a stream parser.

Wire format (both directions)::

    FF FF FD 00 | ID | LEN_L LEN_H | INST | PARAMS (stuffed) | CRC_L CRC_H

``LEN`` counts INST, the stuffed PARAMS and the two CRC bytes. A status packet has INST = 0x55 and an ERROR
byte first among its parameters. The CRC-16 (polynomial 0x8005, initial value 0, not reflected) covers every
byte from the header to the last parameter, as sent (after stuffing). Stuffing: wherever ``FF FF FD``
appears after the header, an ``FD`` is inserted after it, so that a header never appears inside a packet.

A fast sync read is answered by one status packet from the broadcast ID whose parameters are, per servo,
``ERROR ID DATA… CRC_L CRC_H`` (the first ERROR is the packet's own error byte); :func:`fast_sync_segments`
splits it.
"""

from __future__ import annotations

import enum
from dataclasses import dataclass

HEADER = b"\xff\xff\xfd\x00"
BROADCAST_ID = 0xFE
MAX_ID = 0xFC
STATUS = 0x55
# The longest packet the parser accepts [bytes after the header]: far above any X-series reply, so a
# corrupted length byte cannot make the parser wait for kilobytes that will never come.
MAX_LENGTH = 1024


class Instruction(enum.IntEnum):
    PING = 0x01
    READ = 0x02
    WRITE = 0x03
    REG_WRITE = 0x04
    ACTION = 0x05
    FACTORY_RESET = 0x06
    REBOOT = 0x08
    SYNC_READ = 0x82
    SYNC_WRITE = 0x83
    FAST_SYNC_READ = 0x8A
    BULK_READ = 0x92
    BULK_WRITE = 0x93


class StatusError(enum.IntEnum):
    """The low 7 bits of a status packet's ERROR byte (a number, not flags)."""

    NONE = 0
    RESULT_FAIL = 1
    INSTRUCTION = 2
    CRC = 3
    DATA_RANGE = 4
    DATA_LENGTH = 5
    DATA_LIMIT = 6
    ACCESS = 7


ALERT = 0x80  # ERROR bit 7: a hardware error is latched; read Hardware Error Status (address 70)


def _crc_table() -> list[int]:
    table = []
    for i in range(256):
        c = i << 8
        for _ in range(8):
            c = ((c << 1) ^ 0x8005) if c & 0x8000 else (c << 1)
        table.append(c & 0xFFFF)
    return table


_TABLE = _crc_table()


def crc16(data: bytes | bytearray, crc: int = 0) -> int:
    """CRC-16 of ``data`` (poly 0x8005, MSB first), continuing from ``crc``."""
    for b in data:
        crc = ((crc << 8) ^ _TABLE[((crc >> 8) ^ b) & 0xFF]) & 0xFFFF
    return crc


def stuff(body: bytes, prefix: bytes = b"") -> bytes:
    """``body`` with an ``FD`` inserted after every ``FF FF FD``; ``prefix`` (the bytes before it in the
    packet that the search runs across, the INST byte) is not returned."""
    # An inserted FD follows an FD, so it never starts or completes another FF FF FD: one pass of
    # replace is the byte-by-byte rule. The prefix is at most two bytes, so every match ends in the body.
    return (prefix + body).replace(b"\xff\xff\xfd", b"\xff\xff\xfd\xfd")[len(prefix) :]


def unstuff(body: bytes) -> bytes:
    """The inverse of :func:`stuff`: the ``FD`` after every ``FF FF FD`` removed."""
    # Matches of FF FF FD FD cannot overlap, and a removal leaves FF FF FD, which the next byte cannot
    # extend into another match: one pass of replace is the byte-by-byte rule.
    return body.replace(b"\xff\xff\xfd\xfd", b"\xff\xff\xfd")


def encode(dxl_id: int, inst: int, params: bytes = b"") -> bytes:
    """One packet: header, ID, length, INST, the stuffed ``params``, CRC."""
    if not 0 <= dxl_id <= 0xFE:
        raise ValueError(f"ID {dxl_id} outside 0..254")
    body = stuff(bytes(params), bytes([inst]))
    n = len(body) + 3
    head = HEADER + bytes([dxl_id, n & 0xFF, n >> 8, inst]) + body
    c = crc16(head)
    return head + bytes([c & 0xFF, c >> 8])


def encode_status(dxl_id: int, error: int, params: bytes = b"") -> bytes:
    """A status packet from servo ``dxl_id``: ERROR byte, then ``params``."""
    return encode(dxl_id, STATUS, bytes([error]) + bytes(params))


def u16(x: int) -> bytes:
    return (x & 0xFFFF).to_bytes(2, "little")


def ping(dxl_id: int) -> bytes:
    return encode(dxl_id, Instruction.PING)


def read(dxl_id: int, address: int, length: int) -> bytes:
    return encode(dxl_id, Instruction.READ, u16(address) + u16(length))


def write(dxl_id: int, address: int, data: bytes) -> bytes:
    return encode(dxl_id, Instruction.WRITE, u16(address) + bytes(data))


def reboot(dxl_id: int) -> bytes:
    return encode(dxl_id, Instruction.REBOOT)


def sync_read(address: int, length: int, ids: list[int], fast: bool = False) -> bytes:
    inst = Instruction.FAST_SYNC_READ if fast else Instruction.SYNC_READ
    return encode(BROADCAST_ID, inst, u16(address) + u16(length) + bytes(ids))


def sync_write(address: int, length: int, data: dict[int, bytes]) -> bytes:
    """One packet writing ``length`` bytes at ``address`` of every servo in ``data`` (ID → bytes)."""
    p = bytearray(u16(address) + u16(length))
    for i, d in data.items():
        if len(d) != length:
            raise ValueError(f"sync write to ID {i}: {len(d)} bytes, expected {length}")
        p += bytes([i]) + bytes(d)
    return encode(BROADCAST_ID, Instruction.SYNC_WRITE, bytes(p))


def fast_sync_reply(segments: list[tuple[int, int, bytes]]) -> bytes:
    """The broadcast status packet of a fast sync read: ``segments`` are (error, ID, data) per servo, each
    followed by the CRC of the packet so far (its own bytes included), as each servo appends its part.
    The first segment's error is the packet's ERROR byte and the last segment's CRC is the packet's CRC.
    Not stuffed: the segment CRCs are of the bytes as sent (``dynamixel_sdk`` reads it the same way)."""
    if not segments:
        raise ValueError("a fast sync read reply needs at least one servo")
    n = 1 + sum(4 + len(d) for _, _, d in segments)
    pkt = bytearray(HEADER + bytes([BROADCAST_ID, n & 0xFF, n >> 8, STATUS]))
    for err, i, data in segments:
        pkt += bytes([err, i]) + bytes(data)
        c = crc16(pkt)
        pkt += bytes([c & 0xFF, c >> 8])
    return bytes(pkt)


@dataclass(frozen=True)
class Packet:
    """A received packet, parameters unstuffed. ``error`` is the status ERROR byte (None for an
    instruction packet); ``params`` follow it."""

    dxl_id: int
    inst: int
    params: bytes
    error: int | None = None
    raw: bytes = b""

    @property
    def is_status(self) -> bool:
        return self.inst == STATUS


class BadPacket(Exception):
    """A packet that framed but fails a check (CRC, length); ``raw`` holds its bytes."""

    def __init__(self, why: str, raw: bytes) -> None:
        super().__init__(why)
        self.why, self.raw = why, raw


class Parser:
    """Incremental packet framing over a byte stream (a serial port delivers packets in pieces).

    ``feed(data)`` returns, in order, every complete :class:`Packet` and :class:`BadPacket` it found;
    bytes before a header are dropped (counted in ``skipped``).
    """

    def __init__(self) -> None:
        self.buf = bytearray()
        self.skipped = 0

    def reset(self) -> None:
        self.buf.clear()

    def feed(self, data: bytes) -> list[Packet | BadPacket]:
        self.buf += data
        out: list[Packet | BadPacket] = []
        while True:
            i = self.buf.find(HEADER)
            if i < 0:
                # Keep a possible header start (up to 3 bytes) for the next chunk.
                keep = 3 if len(self.buf) > 3 else len(self.buf)
                self.skipped += len(self.buf) - keep
                del self.buf[: len(self.buf) - keep]
                return out
            if i:
                self.skipped += i
                del self.buf[:i]
            if len(self.buf) < 7:
                return out
            n = self.buf[5] | (self.buf[6] << 8)
            if n < 3 or n > MAX_LENGTH:
                out.append(BadPacket(f"length {n}", bytes(self.buf[:7])))
                del self.buf[:4]
                continue
            total = 7 + n
            if len(self.buf) < total:
                return out
            raw = bytes(self.buf[:total])
            del self.buf[:total]
            c = raw[-2] | (raw[-1] << 8)
            if crc16(raw[:-2]) != c:
                out.append(BadPacket("crc", raw))
                continue
            out.append(decode_framed(raw))

    def pending(self) -> int:
        return len(self.buf)


def decode_framed(raw: bytes) -> Packet:
    """A framed packet whose CRC has been checked, into a :class:`Packet`."""
    dxl_id, inst = raw[4], raw[7]
    if inst == STATUS:
        if len(raw) < 11:
            raise BadPacket("status packet without an error byte", raw)
        err = raw[8]
        # A broadcast status packet is a fast sync read reply, not stuffed (fast_sync_reply): kept as sent.
        params = raw[9:-2] if dxl_id == BROADCAST_ID else unstuff(raw[8:-2])[1:]
        return Packet(dxl_id, inst, params, err, raw)
    return Packet(dxl_id, inst, unstuff(raw[8:-2]), None, raw)


def decode(raw: bytes) -> Packet:
    """Exactly one packet in ``raw`` (raises :class:`BadPacket` otherwise)."""
    got = Parser().feed(raw)
    if len(got) != 1:
        raise BadPacket(f"{len(got)} packets", bytes(raw))
    if isinstance(got[0], BadPacket):
        raise got[0]
    return got[0]


def fast_sync_segments(pkt: Packet, length: int) -> list[tuple[int, int, bytes, bool]]:
    """Split a fast sync read reply into (error, ID, data, segment CRC ok) per servo, ``length`` data
    bytes each; raises :class:`BadPacket` when its size is not a whole number of segments."""
    raw = pkt.raw
    seg = 4 + length
    if pkt.error is None or (len(raw) - 8) % seg:
        raise BadPacket(f"not a fast sync read reply of {length}-byte segments", raw)
    out = []
    for pos in range(8, len(raw), seg):
        err, i, data = raw[pos], raw[pos + 1], raw[pos + 2 : pos + 2 + length]
        c = raw[pos + seg - 2] | (raw[pos + seg - 1] << 8)
        out.append((err, i, bytes(data), crc16(raw[: pos + seg - 2]) == c))
    return out
