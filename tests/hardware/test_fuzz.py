"""Property tests of the packet parser: it raises only ``ProtocolError`` and never yields a command from
damaged input (random bytes, truncations, bit flips, valid headers over random payloads)."""

from __future__ import annotations

import struct
import zlib

import numpy as np
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from hardware import protocol as P
from hardware.testing import command_packet, sample_messages

KEY = b"z" * 32
SAMPLES = [P.encode(m, session=3, seq=9, t_capture=0.25) for m in sample_messages()]
SIGNED = [P.encode(m, session=3, seq=9, t_capture=0.25, key=KEY) for m in sample_messages()]
FUZZ = settings(max_examples=400, deadline=None, suppress_health_check=[HealthCheck.too_slow])


def _decode_or_error(data: bytes, key: bytes | None = None) -> P.Packet | None:
    """Decode; any exception other than ProtocolError fails the test (it propagates)."""
    try:
        return P.decode(data, key=key)
    except P.ProtocolError:
        return None


@FUZZ
@given(st.binary(max_size=2 * P.MAX_PACKET_BYTES))
def test_random_bytes_never_parse(data: bytes) -> None:
    assert _decode_or_error(data) is None
    assert _decode_or_error(data, KEY) is None


@FUZZ
@given(st.binary(min_size=0, max_size=64))
def test_random_bytes_after_a_valid_magic_and_version(tail: bytes) -> None:
    assert _decode_or_error(P.MAGIC + bytes([P.PROTOCOL_VERSION]) + tail) is None


@FUZZ
@given(st.sampled_from(range(len(SAMPLES))), st.data())
def test_every_truncation_is_rejected(i: int, data: st.DataObject) -> None:
    for pkts, key in ((SAMPLES, None), (SIGNED, KEY)):
        full = pkts[i]
        n = data.draw(st.integers(0, len(full) - 1))
        assert _decode_or_error(full[:n], key) is None


@FUZZ
@given(
    st.sampled_from(range(len(SAMPLES))), st.lists(st.integers(0, 10**6), min_size=1, max_size=3, unique=True)
)
def test_up_to_three_bit_flips_are_rejected(i: int, bits: list[int]) -> None:
    # CRC-32 has Hamming distance ≥ 4 at these lengths: every 1–3 bit error is detected.
    for pkts, key in ((SAMPLES, None), (SIGNED, KEY)):
        b = bytearray(pkts[i])
        for bit in {x % (len(b) * 8) for x in bits}:
            b[bit // 8] ^= 1 << (bit % 8)
        if bytes(b) != pkts[i]:
            assert _decode_or_error(bytes(b), key) is None


@FUZZ
@given(st.lists(st.integers(0, 10**6), min_size=1, max_size=40))
def test_any_bit_flips_of_a_signed_command_are_rejected(bits: list[int]) -> None:
    good = command_packet(KEY)
    b = bytearray(good)
    for bit in bits:
        bit %= len(b) * 8
        b[bit // 8] ^= 1 << (bit % 8)
    if bytes(b) != good:
        assert _decode_or_error(bytes(b), KEY) is None


@FUZZ
@given(
    st.integers(0, 255),
    st.integers(0, 255),
    st.binary(max_size=P.MAX_PACKET_BYTES - P.MIN_PACKET_BYTES),
    st.floats(allow_nan=True, allow_infinity=True),
)
def test_valid_envelope_over_random_payload(mtype: int, stream: int, payload: bytes, t: float) -> None:
    """A correct header and CRC around random payload bytes: the parser either rejects it or returns a
    message whose numbers are all finite and whose enums are valid (nothing else escapes)."""
    head = P.HEADER.pack(P.MAGIC, P.PROTOCOL_VERSION, mtype, 0, stream, len(payload), 1, 1, t)
    body = head + payload
    pkt = _decode_or_error(body + struct.pack("<I", zlib.crc32(body)))
    if pkt is None:
        return
    for v in vars(pkt.body).values():
        if isinstance(v, np.ndarray):
            assert np.all(np.isfinite(v))
    if isinstance(pkt.body, P.JointCommand):
        assert pkt.body.q_des.shape == pkt.body.dq_des.shape and 1 <= pkt.body.q_des.size <= P.MAX_JOINTS


@FUZZ
@given(st.binary(max_size=P.MAX_PACKET_BYTES - P.MIN_PACKET_BYTES))
def test_random_command_payload_on_an_authenticated_link_never_yields_a_command(payload: bytes) -> None:
    # Without the key nothing the sender can compute gets through: CRC-correct but unsigned → rejected.
    head = P.HEADER.pack(
        P.MAGIC, P.PROTOCOL_VERSION, int(P.MsgType.JOINT_COMMAND), 0, 0, len(payload), 1, 1, 0.0
    )
    body = head + payload
    assert _decode_or_error(body + struct.pack("<I", zlib.crc32(body)), KEY) is None
    forged = (
        P.HEADER.pack(
            P.MAGIC, P.PROTOCOL_VERSION, int(P.MsgType.JOINT_COMMAND), P.FLAG_AUTH, 0, len(payload), 1, 1, 0.0
        )
        + payload
    )
    forged += struct.pack("<I", zlib.crc32(forged))
    assert _decode_or_error(forged + bytes(32), KEY) is None
