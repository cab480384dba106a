"""The emulated servo bus in real time answers whatever the physics loop is doing: its servos run in a
process of their own, so a reply does not wait for a physics step, even one that holds its process's GIL
for tens of milliseconds.

The emulator here (a separate process) steps a fake plant whose every step spins in Python for
``STEP_S``; a client on the bus measures sync-read round trips. A reply that waited for the physics would
take half a step on average; the bound is a fifth of a step, far above what a loaded machine adds to the
0.7 ms wire time, and only the median is bounded (no single reply is timed against a limit).
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from hardware.dynamixel import control_table as T
from hardware.dynamixel import packets as D
from hardware.dynamixel.port import SerialBus
from hardware.testing import fake_servo_map

pytestmark = pytest.mark.slow
STEP_S = 0.05  # each physics step: Python holding the GIL this long [s]

_EMULATOR = """
import signal, sys, time
from hardware.dynamixel.servo_map import load_bus_config
from hardware.emulator import Emulator, EmulatorConfig
from hardware.fakeplant import FakePlant

class SlowPhysics(FakePlant):
    def step(self, duration_s):
        t_end = time.perf_counter() + float(sys.argv[3])
        while time.perf_counter() < t_end:  # the physics loop's own Python: the GIL is held
            pass
        super().step(duration_s)

plant = SlowPhysics()
plant.reset(0)
emu = Emulator(plant, EmulatorConfig(port=0, max_duration_s=120.0))
emu.attach_bus(load_bus_config(sys.argv[1]), sys.argv[2])
signal.signal(signal.SIGTERM, lambda *_: emu.stop())
emu.run()
"""


def test_servo_replies_do_not_wait_for_a_slow_physics_step(tmp_path: Path) -> None:
    link = tmp_path / "ttyDXL"
    smap = fake_servo_map(tmp_path / "servos.yaml")
    env = dict(os.environ, OMP_NUM_THREADS="1")
    emu = subprocess.Popen(
        [sys.executable, "-c", _EMULATOR, str(smap), str(link), str(STEP_S)],
        stdout=subprocess.PIPE,
        text=True,
        env=env,
    )
    try:
        assert emu.stdout is not None and emu.stdout.readline().startswith("READY")
        t_ready = time.monotonic()
        bus = SerialBus(str(link), 4_000_000)
        ids = list(range(1, 10))
        for i in ids:  # Return Delay Time 0, as the backend sets it (the factory's 500 µs each otherwise)
            assert (
                len(bus.transact(D.write(i, T.BY_NAME["return_delay_time"].address, b"\0"), 1, 11, 1.0)) == 1
            )
        pkt = D.sync_read(T.STATE_ADDRESS, T.STATE_LENGTH, ids)
        rtt, positions = [], []
        rng = np.random.default_rng(0)
        for _ in range(60):
            time.sleep(rng.uniform(0.0, STEP_S))  # requests at every phase of the physics step
            t0 = time.monotonic()
            got = bus.transact(pkt, len(ids), len(ids) * (11 + T.STATE_LENGTH), 1.0)
            rtt.append(time.monotonic() - t0)
            assert [r.dxl_id for r in got] == ids and all(r.error == 0 for r in got)
            positions.append([T.to_int(r.params[6:10], True) for r in got])
        bus.close()
    finally:
        emu.terminate()
        out, _ = emu.communicate(timeout=20)
    served_s = time.monotonic() - t_ready
    summary = json.loads(out.strip().splitlines()[-1])
    print(
        f"\nsync read of 9 servos, physics step {STEP_S * 1e3:.0f} ms: median {np.median(rtt) * 1e3:.2f} ms"
    )
    assert np.median(rtt) < STEP_S / 5, rtt
    # The replies carry the plant's state as its loop publishes it: the middle joints at 0.5 rad.
    want = [2048, 2048 + round(0.5 / T.RAD_PER_TICK), 2048] * 3
    assert all(p == want for p in positions)
    # ... and the physics really was that slow: a twentieth of the steps of its 1 kHz schedule.
    assert summary["event"] == "summary" and 0 < summary["ticks"] < 2.0 * served_s / STEP_S
