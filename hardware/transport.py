"""Non-blocking UDP endpoint for the hand protocol, with rejection counters and the address policy.

Address policy: the endpoint binds to 127.0.0.1 unless an address is given explicitly. If either the bound
address or the peer is not loopback, an HMAC key is mandatory (the endpoint refuses to start without
one), and every datagram is then signed and every unsigned or wrongly signed datagram is dropped. A key
may also be used on loopback.

Ordering: sequence numbers are tracked per (sender session, message type, stream) with serial-number
arithmetic (RFC 1982) so the 32-bit counter may wrap. A repeated sequence number is a duplicate, an older
one is out of order; both are rejected and counted, because the consumers want the *latest* reading and a
late joint command must never be applied after a newer one.
"""

from __future__ import annotations

import collections
import ipaddress
import os
import select
import socket
from dataclasses import dataclass, field

from hardware.protocol import (
    MAX_PACKET_BYTES,
    Message,
    Packet,
    ProtocolError,
    decode,
    encode,
    stream_of,
)
from qproll.mechanics.errors import QprollError

Address = tuple[str, int]
_SEQ_HALF = 1 << 31
_SEQ_MOD = 1 << 32
_WINDOW = 64  # remembered sequence numbers below the newest, to tell duplicates from late packets
_MAX_STREAMS = 256  # bound on tracked (session, type, stream) keys: forged sessions cannot grow memory


class TransportConfigError(QprollError, ValueError):
    """The endpoint's addresses or key are not acceptable (e.g. a non-loopback address without a key)."""


def is_loopback(host: str) -> bool:
    """True for ``localhost`` and loopback IP literals. Host names are not resolved (no DNS)."""
    if host == "localhost":
        return True
    try:
        return ipaddress.ip_address(host).is_loopback
    except ValueError:
        return False


@dataclass
class TransportCounters:
    """What the endpoint saw and did. ``rejected`` is keyed by reason (a ``ProtocolError.reason``, or
    ``duplicate``, ``out_of_order``, ``wrong_source``, ``wrong_session``)."""

    rx_datagrams: int = 0
    rx_accepted: int = 0
    rejected: collections.Counter = field(default_factory=collections.Counter)
    tx_datagrams: int = 0
    tx_bytes: int = 0
    tx_errors: int = 0

    @property
    def duplicates(self) -> int:
        return self.rejected["duplicate"]

    @property
    def out_of_order(self) -> int:
        return self.rejected["out_of_order"]

    @property
    def rx_rejected(self) -> int:
        return sum(self.rejected.values())

    def as_dict(self) -> dict:
        return {
            "rx_datagrams": self.rx_datagrams,
            "rx_accepted": self.rx_accepted,
            "rx_rejected": self.rx_rejected,
            "rejected_by_reason": dict(self.rejected),
            "tx_datagrams": self.tx_datagrams,
            "tx_bytes": self.tx_bytes,
            "tx_errors": self.tx_errors,
        }


class _SeqTracker:
    """Newest sequence number and a bitmask of the ``_WINDOW`` numbers below it, per stream key."""

    def __init__(self) -> None:
        self._state: collections.OrderedDict[tuple, tuple[int, int]] = collections.OrderedDict()

    def check(self, key: tuple, seq: int) -> str | None:
        """Record ``seq``; return None if it is new and newest, else ``duplicate``/``out_of_order``."""
        st = self._state.get(key)
        if st is None:
            self._state[key] = (seq, 1)
            if len(self._state) > _MAX_STREAMS:
                self._state.popitem(last=False)
            return None
        newest, mask = st
        diff = (seq - newest) % _SEQ_MOD
        self._state.move_to_end(key)
        if diff == 0:
            return "duplicate"
        if diff < _SEQ_HALF:  # newer
            mask = ((mask << diff) | 1) & ((1 << _WINDOW) - 1) if diff < _WINDOW else 1
            self._state[key] = (seq, mask)
            return None
        back = _SEQ_MOD - diff
        if back < _WINDOW and mask & (1 << back):
            return "duplicate"
        if back < _WINDOW:
            self._state[key] = (newest, mask | (1 << back))
        return "out_of_order"

    def forget(self) -> None:
        self._state.clear()


class UdpEndpoint:
    """One UDP socket speaking the hand protocol.

    Args:
        bind_host, bind_port: where to listen; port 0 lets the OS choose (see :attr:`address`).
        peer: where to send; ``None`` until :meth:`set_peer` (the hand learns its controller from HELLO).
        key: HMAC-SHA256 key; required when ``bind_host`` or ``peer`` is not loopback.
        session: this sender's session id (random if not given).
        accept_any_source: accept datagrams from any address (the hand before it has a controller);
            otherwise only from ``peer``.
    """

    def __init__(
        self,
        bind_host: str = "127.0.0.1",
        bind_port: int = 0,
        peer: Address | None = None,
        key: bytes | None = None,
        session: int | None = None,
        accept_any_source: bool = False,
    ) -> None:
        self._check_policy(bind_host, peer, key)
        self.key = key
        self.session = session if session is not None else int.from_bytes(os.urandom(4), "little")
        self.peer = peer
        self.accept_any_source = accept_any_source
        self.counters = TransportCounters()
        self._tx_seq: dict[tuple[int, int], int] = {}
        self._rx_seq = _SeqTracker()
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        try:
            self.sock.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 1 << 20)
            self.sock.bind((bind_host, bind_port))
            self.sock.setblocking(False)
        except OSError:
            self.sock.close()
            raise

    @staticmethod
    def _check_policy(bind_host: str, peer: Address | None, key: bytes | None) -> None:
        beyond = [h for h in [bind_host, peer[0] if peer else None] if h is not None and not is_loopback(h)]
        if beyond and key is None:
            raise TransportConfigError(
                f"address {beyond[0]} is beyond loopback: an HMAC key file is required "
                "(packets are then authenticated with HMAC-SHA256)"
            )

    @property
    def address(self) -> Address:
        """The bound (host, port)."""
        return self.sock.getsockname()

    @property
    def authenticated(self) -> bool:
        return self.key is not None

    def set_peer(self, peer: Address) -> None:
        """Send to ``peer`` from now on (and, unless ``accept_any_source``, accept only from it)."""
        self._check_policy(self.address[0], peer, self.key)
        self.peer = peer

    def new_session(self, session: int | None = None) -> int:
        """Start a new sender session (sequence numbers restart); returns its id."""
        self.session = session if session is not None else int.from_bytes(os.urandom(4), "little")
        self._tx_seq.clear()
        return self.session

    # -- sending ---------------------------------------------------------------------------------

    def encode_next(self, body: Message, t_capture: float) -> tuple[bytes, int]:
        """Encode ``body`` with the next sequence number of its stream; returns (datagram, seq)."""
        k = (int(body.TYPE), stream_of(body))
        seq = (self._tx_seq.get(k, 0) + 1) % _SEQ_MOD
        self._tx_seq[k] = seq
        return encode(body, session=self.session, seq=seq, t_capture=t_capture, key=self.key), seq

    def send_bytes(self, data: bytes, to: Address | None = None) -> bool:
        """Send one datagram to ``to`` (default the peer). False if there is nowhere to send or the
        OS refused (counted as a tx error; UDP gives no delivery guarantee anyway)."""
        dest = to or self.peer
        if dest is None:
            return False
        try:
            self.sock.sendto(data, dest)
        except OSError:
            self.counters.tx_errors += 1
            return False
        self.counters.tx_datagrams += 1
        self.counters.tx_bytes += len(data)
        return True

    def send(self, body: Message, t_capture: float, to: Address | None = None) -> int:
        """Encode and send ``body``; returns its sequence number."""
        data, seq = self.encode_next(body, t_capture)
        self.send_bytes(data, to)
        return seq

    # -- receiving -------------------------------------------------------------------------------

    def wait_readable(self, timeout_s: float) -> bool:
        """Block up to ``timeout_s`` [s] until a datagram is waiting."""
        r, _, _ = select.select([self.sock], [], [], max(0.0, timeout_s))
        return bool(r)

    def recv_datagrams(self, max_n: int = 1024) -> list[tuple[bytes, Address]]:
        """Drain up to ``max_n`` waiting datagrams without blocking (raw, not yet checked)."""
        out = []
        for _ in range(max_n):
            try:
                # One byte more than the limit so an oversized datagram is seen as such, not cut.
                data, addr = self.sock.recvfrom(MAX_PACKET_BYTES + 1)
            except (BlockingIOError, InterruptedError):
                break
            except OSError:
                # e.g. ICMP port unreachable reported on the socket: nothing to read.
                continue
            out.append((data, addr))
        return out

    def accept(self, data: bytes, addr: Address) -> Packet | None:
        """Check one raw datagram: source, parse (CRC, auth, fields), then order. None if rejected
        (and counted by reason)."""
        c = self.counters
        c.rx_datagrams += 1
        if not self.accept_any_source and self.peer is not None and addr != self.peer:
            c.rejected["wrong_source"] += 1
            return None
        try:
            pkt = decode(data, key=self.key)
        except ProtocolError as e:
            c.rejected[e.reason] += 1
            return None
        h = pkt.header
        verdict = self._rx_seq.check((h.session, int(h.msg_type), h.stream), h.seq)
        if verdict is not None:
            c.rejected[verdict] += 1
            return None
        c.rx_accepted += 1
        return pkt

    def reject(self, reason: str) -> None:
        """Count a rejection decided above the transport (e.g. ``wrong_session``)."""
        self.counters.rejected[reason] += 1

    def poll(self, max_n: int = 1024) -> list[tuple[Packet, Address]]:
        """Drain waiting datagrams and return the accepted ones with their source."""
        out = []
        for data, addr in self.recv_datagrams(max_n):
            pkt = self.accept(data, addr)
            if pkt is not None:
                out.append((pkt, addr))
        return out

    def close(self) -> None:
        self.sock.close()

    def __enter__(self) -> UdpEndpoint:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()
