"""UDP endpoint on loopback: address policy, counters by reason, duplicates and out-of-order packets."""

from __future__ import annotations

import time

import numpy as np
import pytest
from pydantic import ValidationError

from hardware import protocol as P
from hardware.config import HardwareConfig
from hardware.transport import TransportConfigError, UdpEndpoint, _SeqTracker, is_loopback


def _drain(ep: UdpEndpoint, n: int, timeout_s: float = 2.0) -> list:
    out, t_end = [], time.monotonic() + timeout_s
    while ep.counters.rx_datagrams < n and time.monotonic() < t_end:
        ep.wait_readable(0.05)
        out += ep.poll()
    return out


def test_loopback_detection() -> None:
    assert (
        is_loopback("127.0.0.1")
        and is_loopback("127.3.2.1")
        and is_loopback("localhost")
        and is_loopback("::1")
    )
    assert not is_loopback("0.0.0.0") and not is_loopback("192.0.2.1") and not is_loopback("hand.local")


def test_refuses_beyond_loopback_without_a_key() -> None:
    # The check happens before any socket is made: nothing is bound or sent beyond loopback here.
    with pytest.raises(TransportConfigError):
        UdpEndpoint(bind_host="0.0.0.0")
    with pytest.raises(TransportConfigError):
        UdpEndpoint(peer=("192.0.2.1", 47100))
    with UdpEndpoint() as ep, pytest.raises(TransportConfigError):
        ep.set_peer(("192.0.2.1", 47100))
    with pytest.raises(ValidationError):
        HardwareConfig(hand_host="192.0.2.1")
    assert HardwareConfig(hand_host="192.0.2.1", key_file="/k").key_file is not None
    assert HardwareConfig().bind_host == "127.0.0.1"


def test_counts_duplicates_out_of_order_and_reasons() -> None:
    with UdpEndpoint() as rx, UdpEndpoint(peer=None) as tx:
        rx.set_peer(tx.address)
        tx.set_peer(rx.address)
        hb = P.Heartbeat(P.Role.CONTROLLER)
        pk = [P.encode(hb, session=7, seq=s, t_capture=0.0) for s in range(6)]
        for i in (1, 2, 2, 4, 3, 5, 5, 0):  # dup 2, late 3, dup 5, late 0
            tx.send_bytes(pk[i])
        tx.send_bytes(b"garbage")
        tx.send_bytes(pk[1][:-1])
        tx.send_bytes(P.encode(hb, session=7, seq=9, t_capture=0.0, key=b"k" * 32))
        got = _drain(rx, 11)
        assert [p.header.seq for p, _ in got] == [1, 2, 4, 5]
        c = rx.counters
        assert c.duplicates == 2 and c.out_of_order == 2
        assert c.rejected["truncated"] == 2 and c.rejected["unexpected_auth"] == 1
        assert c.rx_accepted == 4 and c.rx_rejected == 7


def test_wrong_source_is_rejected() -> None:
    with UdpEndpoint() as rx, UdpEndpoint() as friend, UdpEndpoint() as stranger:
        rx.set_peer(friend.address)
        stranger.set_peer(rx.address)
        stranger.send(P.Heartbeat(P.Role.CONTROLLER), 0.0)
        _drain(rx, 1)
        assert rx.counters.rejected["wrong_source"] == 1 and rx.counters.rx_accepted == 0


def test_hmac_link_drops_unsigned_and_forged() -> None:
    key = b"s" * 32
    with (
        UdpEndpoint(key=key) as rx,
        UdpEndpoint(key=key) as good,
        UdpEndpoint() as plain,
        UdpEndpoint(key=b"f" * 32) as forger,
    ):
        rx.accept_any_source = True
        for ep in (good, plain, forger):
            ep.set_peer(rx.address)
        cmd = P.JointCommand(np.zeros(3), np.zeros(3))
        good.send(cmd, 0.0)
        plain.send(cmd, 0.0)
        forger.send(cmd, 0.0)
        got = _drain(rx, 3)
        assert len(got) == 1 and got[0][1] == good.address
        assert rx.counters.rejected["unauthenticated"] == 1 and rx.counters.rejected["bad_hmac"] == 1


def test_sequence_tracker_wraps_around() -> None:
    t = _SeqTracker()
    k = (1, 1, 0)
    assert t.check(k, 2**32 - 2) is None
    assert t.check(k, 2**32 - 1) is None
    assert t.check(k, 0) is None  # wrapped: newer
    assert t.check(k, 2**32 - 1) == "duplicate"
    assert t.check(k, 5) is None
    assert t.check(k, 3) == "out_of_order"
    assert t.check(k, 3) == "duplicate"
