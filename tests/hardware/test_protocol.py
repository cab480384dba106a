"""Wire protocol: round trips, sizes, and each rejection reason (malformed, truncated, forged, ...)."""

from __future__ import annotations

import struct
import zlib

import numpy as np
import pytest

from hardware import protocol as P
from hardware.testing import N, command_packet, sample_messages

KEY = b"k" * 32


def _reseal(data: bytes, key: bytes | None = None) -> bytes:
    """Recompute the CRC (and HMAC) of an edited packet, so only the edited field is wrong."""
    import hashlib
    import hmac

    (plen,) = struct.unpack_from("<H", data, 6)
    body = data[: P.HEADER_BYTES + plen]
    out = body + struct.pack("<I", zlib.crc32(body))
    if key is not None:
        out += hmac.new(key, out, hashlib.sha256).digest()
    return out


@pytest.mark.parametrize("key", [None, KEY], ids=["plain", "hmac"])
@pytest.mark.parametrize("msg", sample_messages(), ids=lambda m: type(m).__name__)
def test_round_trip(msg: P.Message, key: bytes | None) -> None:
    data = P.encode(msg, session=0xDEADBEEF, seq=2**32 - 1, t_capture=12.5, key=key)
    pkt = P.decode(data, key=key)
    assert pkt.header.msg_type is msg.TYPE
    assert pkt.header.session == 0xDEADBEEF and pkt.header.seq == 2**32 - 1 and pkt.header.t_capture == 12.5
    assert type(pkt.body) is type(msg)
    for name, v in vars(msg).items():
        w = getattr(pkt.body, name)
        if isinstance(v, np.ndarray):
            np.testing.assert_array_equal(np.asarray(w), v)
        else:
            assert w == v, name


def test_sizes_match_the_document() -> None:
    # docs/protocol.md: header 24, CRC 4, HMAC 32; payloads 8+16n, 4+16n, 172, 100, 4, 4, 8, 16+24n+names, 12.
    sizes = {
        P.MsgType.JOINT_STATE: 8 + 16 * N,
        P.MsgType.JOINT_COMMAND: 4 + 16 * N,
        P.MsgType.TACTILE_FRAME: 172,
        P.MsgType.OBJECT_POSE: 100,
        P.MsgType.HEARTBEAT: 4,
        P.MsgType.ESTOP: 4,
        P.MsgType.CONTROL: 8,
        P.MsgType.HAND_INFO: 16 + 24 * N + len("\n".join(f"j{i}" for i in range(N))),
        P.MsgType.ACK: 12,
    }
    assert P.HEADER_BYTES == 24
    for m in sample_messages():
        assert len(m.pack_payload()) == sizes[m.TYPE]
        assert len(P.encode(m, session=1, seq=1, t_capture=0.0)) == 24 + sizes[m.TYPE] + 4
        assert len(P.encode(m, session=1, seq=1, t_capture=0.0, key=KEY)) == 24 + sizes[m.TYPE] + 4 + 32


def _raises(data: bytes, err: type[P.ProtocolError], key: bytes | None = None) -> None:
    with pytest.raises(err) as e:
        P.decode(data, key=key)
    assert e.value.reason == err.reason


def test_truncated_and_oversized() -> None:
    good = command_packet()
    for n in (0, 1, 10, P.MIN_PACKET_BYTES - 1):
        _raises(good[:n], P.TruncatedPacket)
    for n in range(P.MIN_PACKET_BYTES, len(good)):
        with pytest.raises(P.ProtocolError):
            P.decode(good[:n])
    _raises(good + b"\0", P.BadLength)
    _raises(b"\0" * (P.MAX_PACKET_BYTES + 1), P.OversizedPacket)


def test_header_fields() -> None:
    good = command_packet()
    _raises(b"XX" + good[2:], P.BadMagic)
    _raises(_reseal(good[:2] + bytes([P.PROTOCOL_VERSION + 1]) + good[3:]), P.WrongVersion)
    _raises(_reseal(good[:4] + bytes([0x80]) + good[5:]), P.BadFlags)
    _raises(_reseal(good[:3] + bytes([200]) + good[4:]), P.UnknownType)
    _raises(_reseal(good[:5] + bytes([1]) + good[6:]), P.MalformedPayload)  # stream on a command
    nan_t = good[:16] + struct.pack("<d", float("nan")) + good[24:]
    _raises(_reseal(nan_t), P.MalformedPayload)


def test_crc_detects_every_single_bit_flip() -> None:
    good = command_packet()
    for bit in range(len(good) * 8):
        b = bytearray(good)
        b[bit // 8] ^= 1 << (bit % 8)
        with pytest.raises(P.ProtocolError):
            P.decode(bytes(b))


def test_payload_checks() -> None:
    good = command_packet()
    h = P.HEADER_BYTES
    q0 = h + 4
    nan = good[:q0] + struct.pack("<d", float("nan")) + good[q0 + 8 :]
    _raises(_reseal(nan), P.MalformedPayload)
    inf = good[:q0] + struct.pack("<d", float("inf")) + good[q0 + 8 :]
    _raises(_reseal(inf), P.MalformedPayload)
    bad_mode = good[: h + 2] + bytes([9]) + good[h + 3 :]
    _raises(_reseal(bad_mode), P.MalformedPayload)
    too_many = good[:h] + struct.pack("<H", N + 1) + good[h + 2 :]
    _raises(_reseal(too_many), P.MalformedPayload)
    zero = good[:h] + struct.pack("<H", 0) + good[h + 2 :]
    _raises(_reseal(zero), P.MalformedPayload)
    tf = P.encode(sample_messages()[3], session=1, seq=1, t_capture=0.0)
    _raises(_reseal(tf[: h + 1] + bytes([2]) + tf[h + 2 :]), P.MalformedPayload)  # bool must be 0/1
    _raises(_reseal(tf[:h] + bytes([1]) + tf[h + 1 :]), P.MalformedPayload)  # finger ≠ header stream
    _raises(_reseal(tf[: h + 3] + bytes([1]) + tf[h + 4 :]), P.MalformedPayload)  # padding ≠ 0


def test_authentication() -> None:
    signed = command_packet(KEY)
    assert isinstance(P.decode(signed, key=KEY).body, P.JointCommand)
    _raises(command_packet(), P.Unauthenticated, key=KEY)  # unsigned on an authenticated link
    _raises(command_packet(b"x" * 32), P.BadSignature, key=KEY)  # forged: signed with another key
    _raises(signed, P.UnexpectedAuth)  # signed, but this end has no key
    # Editing a field and recomputing the CRC does not help without the key.
    edited = bytearray(signed)
    edited[P.HEADER_BYTES + 4] ^= 0x01
    _raises(_reseal(bytes(edited[: -P.HMAC_BYTES])) + bytes(P.HMAC_BYTES), P.BadSignature, key=KEY)
    # A replayed trailer from another packet does not verify either.
    other = command_packet(KEY, seq=2)
    _raises(signed[: -P.HMAC_BYTES] + other[-P.HMAC_BYTES :], P.BadSignature, key=KEY)


def test_encode_refuses_what_it_cannot_represent() -> None:
    with pytest.raises(ValueError):
        P.encode(P.JointCommand(np.zeros(3), np.zeros(2)), session=0, seq=0, t_capture=0.0)
    with pytest.raises(ValueError):
        P.encode(
            P.JointCommand(np.zeros(P.MAX_JOINTS + 60), np.zeros(P.MAX_JOINTS + 60)),
            session=0,
            seq=0,
            t_capture=0.0,
        )
    with pytest.raises(ValueError):
        P.encode(sample_messages()[1], session=0, seq=0, t_capture=float("nan"))


def test_key_file_rules(tmp_path) -> None:
    import os

    p = tmp_path / "k"
    p.write_bytes(b"short")
    os.chmod(p, 0o600)
    with pytest.raises(ValueError):
        P.read_key_file(str(p))
    p.write_bytes(b"a" * 40 + b"\n")
    assert P.read_key_file(str(p)) == b"a" * 40
    os.chmod(p, 0o644)
    with pytest.raises(PermissionError):
        P.read_key_file(str(p))
