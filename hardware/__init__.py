"""Real-hand driver: wire protocol, safety supervisor, transport and emulator.

* ``hardware.protocol``: message dataclasses, ``encode``/``decode`` (CRC32, optional HMAC-SHA256), the
  ``ProtocolError`` hierarchy. Byte layout: docs/protocol.md.
* ``hardware.transport``: ``UdpEndpoint``, non-blocking UDP with rejection counters and the loopback policy.
* ``hardware.config``: ``HardwareConfig``, the task's ``plant.hardware`` section.
* ``hardware.supervisor``: ``Supervisor`` (clamps, rate limits, watchdog, stale policy, e-stop) and
  ``shutdown_trajectory``; pure logic with an injected clock.
* ``hardware.driver``: ``HandDriver``, the ``qproll.control.plant.Plant`` of the real hand.
* ``hardware.emulator``: the hand emulator (``python -m hardware.emulator``), in real time or in lockstep
  with the driver, fault injection.
* ``hardware.fakeplant``: a small stand-in ``Plant`` for tests and its task; ``hardware.process``: run the
  emulator as a child process; ``hardware.bench``: a stand-in controller through the loop every run uses,
  and loop timing against the emulator; ``hardware.testing``: test helpers.
"""
