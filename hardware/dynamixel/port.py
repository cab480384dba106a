"""Packet I/O on a serial port (a USB adapter, or the emulator's pseudo-terminal) for the joint backend.

qproll's own packets module, not ``dynamixel_sdk``'s packet handler, does the framing here, because the
backend needs what the SDK's group classes drop or fix: the ERROR byte of every servo's reply in a sync
read (its alert bit says a hardware error is latched), the reply of a wrong ID seen as such, a reply
timeout of a fraction of a tick (the SDK waits its packet time plus 34 ms, two and a half control periods at
500 Hz, and spins while it waits), and the segment CRCs of a fast sync read. pyserial opens the port.
"""

from __future__ import annotations

import select
import time
from collections.abc import Callable

from hardware.dynamixel import packets as D
from hardware.dynamixel.servos import wire_time_s


class SerialBus:
    """Half-duplex request/reply on ``path`` at ``baud`` bit/s."""

    def __init__(self, path: str, baud: int, clock: Callable[[], float] = time.monotonic) -> None:
        import serial  # pyserial, a dependency of dynamixel-sdk

        self.baud = baud
        self.clock = clock
        self.ser = serial.Serial(path, baud, timeout=0, write_timeout=1.0)
        self._parser = D.Parser()
        self._got: list[D.Packet | D.BadPacket] = []
        self.bytes_out = 0
        self.bytes_in = 0

    def send(self, pkt: bytes) -> None:
        """Send an instruction that gets no reply (a broadcast write)."""
        self.ser.write(pkt)
        self.bytes_out += len(pkt)

    def begin(self, pkt: bytes) -> None:
        """Start an exchange: drop bytes left from an earlier one (a late reply must not pass for this
        one's), then send ``pkt``; :meth:`collect` gathers the replies."""
        self.ser.reset_input_buffer()
        self._parser.reset()
        self._got = []
        self.send(pkt)

    def collect(self, n_replies: int, deadline: float, burst: bool = False) -> list[D.Packet | D.BadPacket]:
        """The replies of the exchange begun last, waiting until ``n_replies`` have come or the clock
        reaches ``deadline`` [s] (a deadline already past: only what has arrived, without waiting).
        ``burst`` (the emulator in lockstep writes an instruction's replies at once): the answer is
        complete when the bytes stop with no packet cut short, however few replies came."""
        fd = self.ser.fileno()
        while len(self._got) < n_replies:
            left = max(0.0, deadline - self.clock())
            r, _, _ = select.select([fd], [], [], left)
            if not r:
                break
            data = self.ser.read(self.ser.in_waiting or 1)
            self.bytes_in += len(data)
            self._got += self._parser.feed(data)
            if burst and self._parser.pending() == 0 and not select.select([fd], [], [], 0.0)[0]:
                break
        return list(self._got)

    def transact(
        self, pkt: bytes, n_replies: int, reply_bytes: int, timeout_s: float, burst: bool = False
    ) -> list[D.Packet | D.BadPacket]:
        """Send ``pkt`` and collect up to ``n_replies`` packets; waits at most the wire time of the request
        and of ``reply_bytes`` reply bytes plus ``timeout_s`` [s]."""
        self.begin(pkt)
        deadline = self.clock() + wire_time_s(len(pkt) + reply_bytes, self.baud) + timeout_s
        return self.collect(n_replies, deadline, burst)

    def fileno(self) -> int:
        return self.ser.fileno()

    def close(self) -> None:
        self.ser.close()
