"""Driver and emulator on the wall clock, as on a real hand: what only real time shows. A controller process
that dies (the hand's own watchdog is the backstop) and a controller thread that stalls (the driver's I/O
thread takes over), each a separate emulator process on loopback.

Two processes share a busy machine here, so what is checked is what the protocol promises whatever the
machine does: the order of the steps, their reasons and counts, never earlier than configured, paced never
faster than the wall clock. Stale limits are generous, so that a slow machine's late readings cannot
stand in for the fault under test. The exact timings are tested on injected clocks (test_supervisor,
test_emulator_unit) and in lockstep (test_emulator).
"""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time

import numpy as np
import pytest

from hardware.bench import run_stand_in
from hardware.driver import HandDriver
from hardware.fakeplant import fake_task
from hardware.process import EmulatorProcess
from hardware.states import SupervisorState, TerminationReason, WireMode
from hardware.testing import HoldController
from qproll.apps.loop import EndReason

pytestmark = pytest.mark.slow
RATE = 500.0
DT = 1.0 / RATE
# Limits far beyond any stall of a loaded machine (and beyond the faults tested): readings this old are
# stale, an answer this late is missing.
PATIENT = {
    "connect_timeout_s": 30.0,
    "stale_limit_joints_s": 2.0,
    "stale_limit_tactile_s": 2.0,
    "stale_limit_object_s": 2.0,
    "stale_stop_after_s": 5.0,
    "hand_lost_after_s": 5.0,
}

_CONTROLLER = """
import json, sys, numpy as np
from hardware.driver import HandDriver
from qproll.control.plant import Command
d = HandDriver({"hand_port": int(sys.argv[1]), "rate_hz": 500.0, **json.loads(sys.argv[2])})
q = d.reset(0).joints.q.copy()
for k in range(10**9):
    d.read(); d.write(Command(d.time, q, np.zeros_like(q))); d.step(0.002)
    if k == 50:
        print("TRACKING", flush=True)
"""


def test_hand_holds_then_stops_when_the_controller_process_dies() -> None:
    timeout_s, stop_after_s = 0.05, 0.2
    args = ["--fake-plant", "--command-timeout-s", str(timeout_s), "--stop-after-s", str(stop_after_s)]
    with EmulatorProcess(args, max_duration_s=60.0) as emu:
        ctl = subprocess.Popen(
            [sys.executable, "-c", _CONTROLLER, str(emu.port), json.dumps(PATIENT)],
            stdout=subprocess.PIPE,
            text=True,
            env=dict(os.environ, OMP_NUM_THREADS="1"),
        )
        try:
            assert ctl.stdout is not None and ctl.stdout.readline().strip() == "TRACKING"
            t_kill = time.monotonic()
            ctl.send_signal(signal.SIGKILL)  # no shutdown, no goodbye: the packets just stop
            ctl.wait(timeout=10)
            stop = emu.wait_event("stopped", 10.0)
        finally:
            if ctl.poll() is None:
                ctl.kill()
                ctl.wait(timeout=10)
    assert stop is not None, "the hand did not stop by itself"
    hold = [e for e in emu.events[: emu.events.index(stop)] if e["event"] == "hold"][-1]
    print(
        f"\nhand watchdog: hold {hold['since_last_command_s'] * 1e3:.2f} ms after the last command "
        f"({(hold['t_wall'] - t_kill) * 1e3:.2f} ms after the kill), stop {stop['since_last_command_s'] * 1e3:.2f} ms "
        f"({(stop['t_wall'] - t_kill) * 1e3:.2f} ms); configured {timeout_s * 1e3:.0f} / "
        f"{(timeout_s + stop_after_s) * 1e3:.0f} ms"
    )
    assert hold["reason"] == stop["reason"] == "COMMAND_TIMEOUT"
    # Measured by the hand from the last command it received: never early.
    assert hold["since_last_command_s"] > timeout_s
    assert stop["since_last_command_s"] > hold["since_last_command_s"] + stop_after_s - 1e-9


def test_driver_io_thread_takes_over_a_stalled_controller() -> None:
    """The controller thread stalls (no write, no step) while the driver lives: its I/O thread repeats the
    last command ``max_repeats`` times, holds, then stops, each no earlier than configured."""
    with EmulatorProcess(["--fake-plant", "--command-timeout-s", "5.0"], max_duration_s=60.0) as emu:
        d = HandDriver(
            {"hand_port": emu.port, "rate_hz": RATE, "max_repeats": 5, "hold_before_stop_s": 0.1, **PATIENT}
        )
        try:
            n = 100
            result, log = run_stand_in(d, fake_task(RATE, hold_timeout_s=5.0), n, HoldController())
            # Paced by the wall clock, never faster: tick k starts at least k - 1 periods after the first (a
            # late tick is followed by a shorter one that catches up with the schedule).
            assert result.end_reason is EndReason.COMPLETED and result.ticks == n
            assert np.all(
                log["tick_start_wall_s"][1:] - log["tick_start_wall_s"][0] >= np.arange(n - 1) * DT - 1e-6
            )
            t_last = max(r.t_applied for r in d.command_log if r.desired_q is not None)
            stopped = emu.wait_event("stopped", 10.0)  # the stall: the test's thread does nothing but wait
            assert stopped is not None and stopped["reason"] == "COMMAND_TIMEOUT"
            rows = [r for r in d.command_log if r.t_applied > t_last]
            first: dict[SupervisorState, float] = {}
            for r in rows:
                first.setdefault(r.state, r.t_applied - t_last)
            repeats = [r for r in rows if any(i.startswith("repeat") for i in r.interventions)]
            late = d.cfg.late_after_s
            print(
                f"\ndriver watchdog after the last fresh command: repeat {first[SupervisorState.REPEAT] * 1e3:.2f} ms, "
                f"hold {first[SupervisorState.HOLD] * 1e3:.2f} ms, stop {first[SupervisorState.STOP] * 1e3:.2f} ms "
                f"(configured {late * 1e3:.1f}, +5 x {DT * 1e3:.0f}, +100 ms)"
            )
            assert all(r.desired_q is None for r in rows) and len(repeats) == 5
            assert [r.state for r in rows[:5]] == [SupervisorState.REPEAT] * 5 and rows[
                5
            ].state is SupervisorState.HOLD
            assert first[SupervisorState.REPEAT] > late
            assert first[SupervisorState.STOP] - first[SupervisorState.HOLD] > 0.1
            assert d.termination_reason is TerminationReason.COMMAND_TIMEOUT
            assert d.read().hold_reason.startswith("stop: command_timeout")
            assert {r.wire_mode for r in rows} == {WireMode.TRACK, WireMode.HOLD, WireMode.STOP}
        finally:
            d.close()
