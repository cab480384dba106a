"""The hand's wire protocol: message dataclasses, packing and a parser that only raises its own error.

Layout (docs/protocol.md has the tables): every datagram is

    header (24 bytes) | payload (``payload_len`` bytes) | CRC32 (4 bytes) | [HMAC-SHA256 (32 bytes)]

all little-endian, with fixed-size payloads per message type (the joint-vector types scale with the
joint count they carry). The CRC32 (zlib) covers header and payload and catches transmission errors; the
optional HMAC-SHA256 trailer covers header, payload and CRC and authenticates the sender when the link
leaves loopback. The parser checks size, magic, version, flags, length, CRC, authentication, type and then
every payload field (enums, booleans, finite floats) before it builds a message, so a packet that decodes
is one that may be acted on. Sequence order is the transport's concern (it depends on history).
"""

from __future__ import annotations

import enum
import hashlib
import hmac
import math
import struct
import zlib
from dataclasses import dataclass
from typing import ClassVar

import numpy as np

from hardware.states import HandState, TerminationReason, WireMode
from qproll.mechanics.errors import QprollError

MAGIC = b"QH"
PROTOCOL_VERSION = 1
# One datagram must fit an Ethernet MTU without IP fragmentation (1500 − 20 IP − 8 UDP = 1472).
MAX_PACKET_BYTES = 1472
MAX_JOINTS = 32
MAX_FINGERS = 8
MAX_NAMES_BYTES = 512
HMAC_BYTES = 32
CRC_BYTES = 4

FLAG_AUTH = 0x01  # an HMAC-SHA256 trailer follows the CRC
_KNOWN_FLAGS = FLAG_AUTH

# magic, version, type, flags, stream, payload_len, session, seq, t_capture
HEADER = struct.Struct("<2sBBBBHIId")
_CRC = struct.Struct("<I")
HEADER_BYTES = HEADER.size  # 24
MIN_PACKET_BYTES = HEADER_BYTES + CRC_BYTES


class MsgType(enum.IntEnum):
    """Message types. Direction: H→C hand to controller, C→H controller to hand."""

    JOINT_STATE = 1  # H→C, every hand tick
    JOINT_COMMAND = 2  # C→H, every controller tick
    TACTILE_FRAME = 3  # H→C, one per finger per sensor frame; ``stream`` = finger index
    OBJECT_POSE = 4  # H→C, per vision frame
    HEARTBEAT = 5  # both ways, periodically
    ESTOP = 6  # C→H trigger or reset of the latched e-stop
    CONTROL = 7  # C→H lifecycle: HELLO, ACTIVATE, DEACTIVATE, RESET
    HAND_INFO = 8  # H→C reply to HELLO: joint names, hard limits, counts
    ACK = 9  # H→C reply to CONTROL and ESTOP


class ControlAction(enum.IntEnum):
    HELLO = 1  # the hand replies with HAND_INFO and adopts the sender as its controller
    ACTIVATE = 2  # IDLE/STOPPED → ACTIVE (refused while the e-stop is latched)
    DEACTIVATE = 3  # → IDLE, holding posture
    RESET = 4  # reset to the initial grasp (``arg`` = seed); the hand starts a new session


class EStopAction(enum.IntEnum):
    TRIGGER = 1
    RESET = 2  # explicit reset: the only way to clear the latch


class Role(enum.IntEnum):
    CONTROLLER = 1
    HAND = 2


class AckResult(enum.IntEnum):
    OK = 0
    REFUSED = 1  # e.g. ACTIVATE while the e-stop is latched


# --------------------------------------------------------------------------------------------------
# Errors: the parser raises these and nothing else. ``reason`` is the key of the rejection counters.


class ProtocolError(QprollError):
    """A datagram was rejected. ``reason`` is a short stable key used by the transport's counters."""

    reason: ClassVar[str] = "protocol"


class TruncatedPacket(ProtocolError):
    reason = "truncated"


class OversizedPacket(ProtocolError):
    reason = "oversized"


class BadMagic(ProtocolError):
    reason = "bad_magic"


class WrongVersion(ProtocolError):
    reason = "wrong_version"


class BadFlags(ProtocolError):
    reason = "bad_flags"


class BadLength(ProtocolError):
    reason = "bad_length"


class BadChecksum(ProtocolError):
    reason = "bad_crc"


class Unauthenticated(ProtocolError):
    """HMAC is required on this link and the packet carries none."""

    reason = "unauthenticated"


class BadSignature(ProtocolError):
    """The HMAC trailer does not match: forged or corrupted."""

    reason = "bad_hmac"


class UnexpectedAuth(ProtocolError):
    """The packet carries an HMAC but this endpoint has no key to check it."""

    reason = "unexpected_auth"


class UnknownType(ProtocolError):
    reason = "unknown_type"


class MalformedPayload(ProtocolError):
    reason = "malformed_payload"


# --------------------------------------------------------------------------------------------------
# Field helpers


def _finite(a: np.ndarray, what: str) -> np.ndarray:
    if not np.all(np.isfinite(a)):
        raise MalformedPayload(f"{what} contains NaN or inf")
    return a


def _f8(buf: bytes, offset: int, n: int, what: str) -> np.ndarray:
    return _finite(np.frombuffer(buf, dtype="<f8", count=n, offset=offset).astype(float), what)


def _bool(v: int, what: str) -> bool:
    if v not in (0, 1):
        raise MalformedPayload(f"{what} must be 0 or 1, got {v}")
    return bool(v)


def _enum(cls: type[enum.IntEnum], v: int, what: str):
    try:
        return cls(v)
    except ValueError:
        raise MalformedPayload(f"{what}: unknown value {v}") from None


def _zero(v: int, what: str) -> None:
    # Padding must be zero so a future version can give it a meaning without ambiguity.
    if v != 0:
        raise MalformedPayload(f"{what} (padding) must be 0, got {v}")


def _vec(x: np.ndarray, n: int, what: str) -> np.ndarray:
    a = np.asarray(x, dtype="<f8").reshape(-1)
    if a.shape != (n,):
        raise ValueError(f"{what} has {a.size} elements, expected {n}")
    return a


def _pose_rows(T: np.ndarray, what: str) -> bytes:
    """The top 3×4 of a homogeneous transform, row-major (the last row is implicit)."""
    T = np.asarray(T, dtype="<f8")
    if T.shape != (4, 4):
        raise ValueError(f"{what} has shape {T.shape}, expected (4, 4)")
    return np.ascontiguousarray(T[:3, :]).tobytes()


def _pose_from(buf: bytes, offset: int, what: str) -> np.ndarray:
    T = np.eye(4)
    T[:3, :] = _f8(buf, offset, 12, what).reshape(3, 4)
    return T


# --------------------------------------------------------------------------------------------------
# Messages. Each knows its type, its payload size, how to pack itself and how to parse a payload.


@dataclass
class JointState:
    """H→C. Joint positions ``q`` [rad] and rates ``dq`` [rad/s], the hand's state and the sequence
    number of the last joint command it applied (for command → state round-trip latency)."""

    TYPE: ClassVar[MsgType] = MsgType.JOINT_STATE
    _HEAD: ClassVar[struct.Struct] = struct.Struct("<HBBI")  # n_joints, state, reason, last_cmd_seq

    q: np.ndarray
    dq: np.ndarray
    state: HandState = HandState.IDLE
    reason: TerminationReason = TerminationReason.NONE
    last_cmd_seq: int = 0

    def pack_payload(self) -> bytes:
        head = (int(self.state), int(self.reason), self.last_cmd_seq)
        return _pack_joint_vectors(self._HEAD, head, self.q, self.dq, ("q", "dq"))

    @classmethod
    def parse_payload(cls, p: bytes, stream: int) -> JointState:
        (state, reason, last), q, dq = _parse_joint_vectors(p, cls._HEAD, ("q", "dq"))
        return cls(
            q=q,
            dq=dq,
            state=_enum(HandState, state, "hand state"),
            reason=_enum(TerminationReason, reason, "reason"),
            last_cmd_seq=last,
        )


@dataclass
class JointCommand:
    """C→H. Targets for the hand's position servos: ``q_des`` [rad], ``dq_des`` [rad/s]."""

    TYPE: ClassVar[MsgType] = MsgType.JOINT_COMMAND
    _HEAD: ClassVar[struct.Struct] = struct.Struct("<HBB")  # n_joints, mode, reason

    q_des: np.ndarray
    dq_des: np.ndarray
    mode: WireMode = WireMode.TRACK
    reason: TerminationReason = TerminationReason.NONE  # why HOLD/STOP (NONE while tracking)

    def pack_payload(self) -> bytes:
        head = (int(self.mode), int(self.reason))
        return _pack_joint_vectors(self._HEAD, head, self.q_des, self.dq_des, ("q_des", "dq_des"))

    @classmethod
    def parse_payload(cls, p: bytes, stream: int) -> JointCommand:
        (mode, reason), q_des, dq_des = _parse_joint_vectors(p, cls._HEAD, ("q_des", "dq_des"))
        return cls(
            q_des=q_des,
            dq_des=dq_des,
            mode=_enum(WireMode, mode, "command mode"),
            reason=_enum(TerminationReason, reason, "command reason"),
        )


@dataclass
class TactileFrame:
    """H→C. One Visiflex frame of finger ``finger`` (see ``qproll.control.plant.TactileReading`` for frames):
    ``T_af`` [m], ``nu_f`` unit direction in {f}, ``F_con_a`` (m, f) in {a} [N·m, N]."""

    TYPE: ClassVar[MsgType] = MsgType.TACTILE_FRAME
    _HEAD: ClassVar[struct.Struct] = struct.Struct("<BBBB")  # finger, in_contact, valid, pad
    SIZE: ClassVar[int] = 4 + 8 * (12 + 3 + 6)

    finger: int
    in_contact: bool
    valid: bool
    T_af: np.ndarray
    nu_f: np.ndarray
    F_con_a: np.ndarray

    def pack_payload(self) -> bytes:
        return (
            self._HEAD.pack(self.finger, int(self.in_contact), int(self.valid), 0)
            + _pose_rows(self.T_af, "T_af")
            + _vec(self.nu_f, 3, "nu_f").tobytes()
            + _vec(self.F_con_a, 6, "F_con_a").tobytes()
        )

    @classmethod
    def parse_payload(cls, p: bytes, stream: int) -> TactileFrame:
        _fixed(p, cls.SIZE)
        finger, contact, valid, pad = cls._HEAD.unpack_from(p)
        _zero(pad, "tactile pad")
        if finger >= MAX_FINGERS or finger != stream:
            raise MalformedPayload(f"tactile finger {finger} (header stream {stream})")
        return cls(
            finger=finger,
            in_contact=_bool(contact, "in_contact"),
            valid=_bool(valid, "valid"),
            T_af=_pose_from(p, 4, "T_af"),
            nu_f=_f8(p, 4 + 96, 3, "nu_f"),
            F_con_a=_f8(p, 4 + 120, 6, "F_con_a"),
        )


@dataclass
class ObjectPose:
    """H→C. Object pose from vision ``T_wo`` [m]; ``valid`` false when the tracker lost the object."""

    TYPE: ClassVar[MsgType] = MsgType.OBJECT_POSE
    _HEAD: ClassVar[struct.Struct] = struct.Struct("<BBH")  # valid, pad, pad
    SIZE: ClassVar[int] = 4 + 8 * 12

    valid: bool
    T_wo: np.ndarray

    def pack_payload(self) -> bytes:
        return self._HEAD.pack(int(self.valid), 0, 0) + _pose_rows(self.T_wo, "T_wo")

    @classmethod
    def parse_payload(cls, p: bytes, stream: int) -> ObjectPose:
        _fixed(p, cls.SIZE)
        valid, pad1, pad2 = cls._HEAD.unpack_from(p)
        _zero(pad1 | pad2, "object pad")
        return cls(valid=_bool(valid, "valid"), T_wo=_pose_from(p, 4, "T_wo"))


@dataclass
class Heartbeat:
    """Both ways. The sender's role and (for the hand) its state and the reason of a hold/stop."""

    TYPE: ClassVar[MsgType] = MsgType.HEARTBEAT
    _S: ClassVar[struct.Struct] = struct.Struct("<BBBB")  # role, state, reason, pad

    role: Role
    state: HandState = HandState.IDLE
    reason: TerminationReason = TerminationReason.NONE

    def pack_payload(self) -> bytes:
        return self._S.pack(int(self.role), int(self.state), int(self.reason), 0)

    @classmethod
    def parse_payload(cls, p: bytes, stream: int) -> Heartbeat:
        _fixed(p, cls._S.size)
        role, state, reason, pad = cls._S.unpack(p)
        _zero(pad, "heartbeat pad")
        return cls(
            role=_enum(Role, role, "role"),
            state=_enum(HandState, state, "hand state"),
            reason=_enum(TerminationReason, reason, "reason"),
        )


@dataclass
class EStop:
    """C→H. Trigger or explicitly reset the hand's latched e-stop, with a reason."""

    TYPE: ClassVar[MsgType] = MsgType.ESTOP
    _S: ClassVar[struct.Struct] = struct.Struct("<BBH")  # action, pad, reason

    action: EStopAction
    reason: TerminationReason = TerminationReason.ESTOP

    def pack_payload(self) -> bytes:
        return self._S.pack(int(self.action), 0, int(self.reason))

    @classmethod
    def parse_payload(cls, p: bytes, stream: int) -> EStop:
        _fixed(p, cls._S.size)
        action, pad, reason = cls._S.unpack(p)
        _zero(pad, "e-stop pad")
        return cls(
            action=_enum(EStopAction, action, "e-stop action"),
            reason=_enum(TerminationReason, reason, "reason"),
        )


@dataclass
class Control:
    """C→H. Lifecycle request; ``arg`` is the seed for RESET, otherwise 0."""

    TYPE: ClassVar[MsgType] = MsgType.CONTROL
    _S: ClassVar[struct.Struct] = struct.Struct("<BBHI")  # action, pad, pad, arg

    action: ControlAction
    arg: int = 0

    def pack_payload(self) -> bytes:
        return self._S.pack(int(self.action), 0, 0, self.arg)

    @classmethod
    def parse_payload(cls, p: bytes, stream: int) -> Control:
        _fixed(p, cls._S.size)
        action, pad1, pad2, arg = cls._S.unpack(p)
        _zero(pad1 | pad2, "control pad")
        return cls(action=_enum(ControlAction, action, "control action"), arg=arg)


@dataclass
class HandInfo:
    """H→C reply to HELLO: counts, the hand's tick rate [Hz], hard joint limits [rad], its initial
    posture [rad], its state and the joint names (UTF-8, newline-separated)."""

    TYPE: ClassVar[MsgType] = MsgType.HAND_INFO
    _HEAD: ClassVar[struct.Struct] = struct.Struct(
        "<HBBBBHd"
    )  # n_j, n_f, state, reason, pad, names_len, rate

    joint_names: tuple[str, ...]
    n_fingers: int
    rate_hz: float
    hard_min_rad: np.ndarray
    hard_max_rad: np.ndarray
    q_initial_rad: np.ndarray
    state: HandState = HandState.IDLE
    reason: TerminationReason = TerminationReason.NONE

    def pack_payload(self) -> bytes:
        n = len(self.joint_names)
        if any(not j or "\n" in j for j in self.joint_names):
            raise ValueError("joint names must be non-empty and contain no newline")
        names = "\n".join(self.joint_names).encode()
        return (
            self._HEAD.pack(n, self.n_fingers, int(self.state), int(self.reason), 0, len(names), self.rate_hz)
            + _vec(self.hard_min_rad, n, "hard_min_rad").tobytes()
            + _vec(self.hard_max_rad, n, "hard_max_rad").tobytes()
            + _vec(self.q_initial_rad, n, "q_initial_rad").tobytes()
            + names
        )

    @classmethod
    def parse_payload(cls, p: bytes, stream: int) -> HandInfo:
        h = cls._HEAD.size
        if len(p) < h:
            raise MalformedPayload("hand info shorter than its fixed part")
        n, nf, state, reason, pad, names_len, rate = cls._HEAD.unpack_from(p)
        _zero(pad, "hand info pad")
        if not 1 <= n <= MAX_JOINTS or nf > MAX_FINGERS or names_len > MAX_NAMES_BYTES:
            raise MalformedPayload(f"hand info counts out of range (joints {n}, fingers {nf})")
        if len(p) != h + 24 * n + names_len:
            raise MalformedPayload("hand info length does not match its counts")
        if not (math.isfinite(rate) and rate > 0.0):
            raise MalformedPayload(f"hand rate {rate} Hz")
        try:
            text = p[h + 24 * n :].decode("utf-8")
        except UnicodeDecodeError:
            raise MalformedPayload("joint names are not UTF-8") from None
        names = tuple(text.split("\n")) if text else ()
        if len(names) != n or not all(names):
            raise MalformedPayload(f"{len(names)} joint names for {n} joints")
        lo, hi = _f8(p, h, n, "hard_min_rad"), _f8(p, h + 8 * n, n, "hard_max_rad")
        if np.any(lo >= hi):
            raise MalformedPayload("hard_min_rad must be below hard_max_rad")
        return cls(
            joint_names=names,
            n_fingers=nf,
            rate_hz=rate,
            hard_min_rad=lo,
            hard_max_rad=hi,
            q_initial_rad=_f8(p, h + 16 * n, n, "q_initial_rad"),
            state=_enum(HandState, state, "hand state"),
            reason=_enum(TerminationReason, reason, "reason"),
        )


@dataclass
class Ack:
    """H→C. Reply to a CONTROL or ESTOP request: which (type, action, request seq), the result, the
    hand's state afterwards and its session id afterwards (RESET starts a new session)."""

    TYPE: ClassVar[MsgType] = MsgType.ACK
    _S: ClassVar[struct.Struct] = struct.Struct("<BBBBII")  # acked type, action, result, state, seq, session

    acked_type: MsgType
    action: int
    result: AckResult
    state: HandState
    acked_seq: int
    session: int

    def pack_payload(self) -> bytes:
        return self._S.pack(
            int(self.acked_type), self.action, int(self.result), int(self.state), self.acked_seq, self.session
        )

    @classmethod
    def parse_payload(cls, p: bytes, stream: int) -> Ack:
        _fixed(p, cls._S.size)
        t, action, result, state, seq, session = cls._S.unpack(p)
        acked = _enum(MsgType, t, "acked type")
        if acked not in (MsgType.CONTROL, MsgType.ESTOP):
            raise MalformedPayload(f"ack of {acked.name}")
        valid = ControlAction if acked is MsgType.CONTROL else EStopAction
        return cls(
            acked_type=acked,
            action=int(_enum(valid, action, "acked action")),
            result=_enum(AckResult, result, "ack result"),
            state=_enum(HandState, state, "hand state"),
            acked_seq=seq,
            session=session,
        )


Message = JointState | JointCommand | TactileFrame | ObjectPose | Heartbeat | EStop | Control | HandInfo | Ack
_PARSERS: dict[int, type] = {
    c.TYPE: c
    for c in (JointState, JointCommand, TactileFrame, ObjectPose, Heartbeat, EStop, Control, HandInfo, Ack)
}


def _fixed(p: bytes, size: int) -> None:
    if len(p) != size:
        raise MalformedPayload(f"payload of {len(p)} bytes, expected {size}")


def _pack_joint_vectors(
    head: struct.Struct, fields: tuple[int, ...], a: np.ndarray, b: np.ndarray, names: tuple[str, str]
) -> bytes:
    """A JOINT_STATE or JOINT_COMMAND payload: ``head`` (the joint count, then ``fields``), then the two
    joint vectors ``a`` and ``b``."""
    n = np.asarray(a).size
    return head.pack(n, *fields) + _vec(a, n, names[0]).tobytes() + _vec(b, n, names[1]).tobytes()


def _parse_joint_vectors(
    p: bytes, head: struct.Struct, names: tuple[str, str]
) -> tuple[tuple[int, ...], np.ndarray, np.ndarray]:
    """The inverse of :func:`_pack_joint_vectors`: (the head's fields after the joint count, a, b)."""
    h = head.size
    if len(p) < h:
        raise MalformedPayload("payload shorter than its fixed part")
    n, *fields = head.unpack_from(p)
    if not 1 <= n <= MAX_JOINTS:
        raise MalformedPayload(f"joint count {n} outside 1..{MAX_JOINTS}")
    if len(p) != h + 16 * n:
        raise MalformedPayload(f"payload of {len(p)} bytes does not match {n} joints")
    return tuple(fields), _f8(p, h, n, names[0]), _f8(p, h + 8 * n, n, names[1])


# --------------------------------------------------------------------------------------------------
# Packets


@dataclass(frozen=True)
class Header:
    """Common header. ``session`` is a random id of the sender's run, ``seq`` counts per (session,
    type, stream), ``t_capture`` is when the content was captured on the sender's clock [s]."""

    msg_type: MsgType
    flags: int
    stream: int
    payload_len: int
    session: int
    seq: int
    t_capture: float


@dataclass(frozen=True)
class Packet:
    header: Header
    body: Message


def stream_of(body: Message) -> int:
    """The header's stream byte: the finger for tactile frames, 0 otherwise."""
    return body.finger if isinstance(body, TactileFrame) else 0


def encode(body: Message, *, session: int, seq: int, t_capture: float, key: bytes | None = None) -> bytes:
    """Pack one message into a datagram; with ``key`` an HMAC-SHA256 trailer is appended.

    Raises ``ValueError`` when the message cannot be represented (bad shapes, too many joints, a
    non-finite capture time, a datagram larger than ``MAX_PACKET_BYTES``): the sender's bug, not a
    wire error.
    """
    payload = body.pack_payload()
    if not math.isfinite(t_capture):
        raise ValueError(f"t_capture {t_capture} is not finite")
    flags = FLAG_AUTH if key is not None else 0
    head = HEADER.pack(
        MAGIC,
        PROTOCOL_VERSION,
        int(body.TYPE),
        flags,
        stream_of(body),
        len(payload),
        session & 0xFFFFFFFF,
        seq & 0xFFFFFFFF,
        t_capture,
    )
    data = head + payload
    data += _CRC.pack(zlib.crc32(data))
    if key is not None:
        data += hmac.new(key, data, hashlib.sha256).digest()
    if len(data) > MAX_PACKET_BYTES:
        raise ValueError(f"datagram of {len(data)} bytes exceeds {MAX_PACKET_BYTES}")
    return data


def decode(data: bytes, *, key: bytes | None = None) -> Packet:
    """Parse one datagram. Raises a :class:`ProtocolError` subclass and nothing else.

    With ``key`` the packet must carry a valid HMAC trailer; without one it must carry none.
    """
    try:
        return _decode(bytes(data), key)
    except ProtocolError:
        raise
    except Exception as e:  # a parser bug must not escape as anything but a rejection
        raise MalformedPayload(f"unparseable packet ({type(e).__name__}: {e})") from None


def _decode(data: bytes, key: bytes | None) -> Packet:
    n = len(data)
    if n > MAX_PACKET_BYTES:
        raise OversizedPacket(f"{n} bytes > {MAX_PACKET_BYTES}")
    if n < MIN_PACKET_BYTES:
        raise TruncatedPacket(f"{n} bytes < {MIN_PACKET_BYTES}")
    magic, version, mtype, flags, stream, plen, session, seq, t_cap = HEADER.unpack_from(data)
    if magic != MAGIC:
        raise BadMagic(f"magic {magic!r}")
    if version != PROTOCOL_VERSION:
        raise WrongVersion(f"version {version}, this end speaks {PROTOCOL_VERSION}")
    if flags & ~_KNOWN_FLAGS:
        raise BadFlags(f"unknown flag bits 0x{flags:02x}")
    auth = bool(flags & FLAG_AUTH)
    expected = HEADER_BYTES + plen + CRC_BYTES + (HMAC_BYTES if auth else 0)
    if n < expected:
        raise TruncatedPacket(f"{n} bytes, header announces {expected}")
    if n > expected:
        raise BadLength(f"{n} bytes, header announces {expected}")
    body_end = HEADER_BYTES + plen
    (crc,) = _CRC.unpack_from(data, body_end)
    if zlib.crc32(data[:body_end]) != crc:
        raise BadChecksum("CRC32 mismatch")
    # Authentication is decided before the type or payload is looked at, so an unauthenticated
    # sender learns nothing from which rejection it gets.
    if key is not None:
        if not auth:
            raise Unauthenticated("HMAC required on this link")
        mac = hmac.new(key, data[: body_end + CRC_BYTES], hashlib.sha256).digest()
        if not hmac.compare_digest(mac, data[body_end + CRC_BYTES :]):
            raise BadSignature("HMAC-SHA256 mismatch")
    elif auth:
        raise UnexpectedAuth("packet carries an HMAC but no key is configured")
    try:
        mt = MsgType(mtype)
    except ValueError:
        raise UnknownType(f"message type {mtype}") from None
    if not math.isfinite(t_cap):
        raise MalformedPayload(f"t_capture {t_cap}")
    if mt is not MsgType.TACTILE_FRAME and stream != 0:
        raise MalformedPayload(f"stream {stream} on a {mt.name}")
    body = _PARSERS[mt].parse_payload(data[HEADER_BYTES:body_end], stream)
    return Packet(Header(mt, flags, stream, plen, session, seq, t_cap), body)


def read_key_file(path: str) -> bytes:
    """Read an HMAC key: the file's bytes with trailing whitespace removed, at least 32 bytes.

    The file must not be readable by group or others (it is a shared secret).
    """
    import os
    import stat

    st = os.stat(path)
    if st.st_mode & (stat.S_IRWXG | stat.S_IRWXO):
        raise PermissionError(f"key file {path} is accessible by group/others (chmod 600 it)")
    with open(path, "rb") as f:
        key = f.read().rstrip()
    if len(key) < 32:
        raise ValueError(f"key file {path} holds {len(key)} bytes; at least 32 are required")
    return key
