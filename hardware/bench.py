"""The stand-in controller, run through the loop every run uses, and the link-timing benchmark built on it.

:func:`run_stand_in` runs a controller (default :class:`SineController`) on any ``Plant`` through
:func:`qproll.apps.loop.run_loop`: the fake plant stepped in simulated time, or the driver against the
emulator, in real time or in lockstep.

:func:`run_benchmark` starts the emulator (fake plant, real time) as a separate process on loopback and, for
each rate, runs the stand-in through :class:`hardware.driver.HandDriver` for a fixed number of ticks. It
measures the link and the driver's pacing, from the driver's own counters, per rate: the achieved rate, the
jitter of the tick wake-up (actual minus scheduled) and of the period between consecutive commands
(|Δt − T|) at p50/p99, deadline misses per 10 000 ticks (a tick whose ``step()`` was entered after its
deadline), and the round-trip latency command → the first joint state that echoes that command's sequence
number (p50/p99).
"""

from __future__ import annotations

import math
import os
import platform
from pathlib import Path

import numpy as np

from qproll.apps.loop import LoopResult
from qproll.control.plant import Command, Controller, Observation, Plant
from qproll.task.schema import TaskConfig


class SineController:
    """Stand-in controller: the distal joints follow ``amplitude_rad · sin(2π f t)`` around the posture of the
    first observation, ``t`` on the plant's clock since then; position and rate targets [rad, rad/s]."""

    def __init__(self, amplitude_rad: float = 0.3, frequency_hz: float = 1.0, joints_per_finger: int = 3):
        self.amplitude_rad = amplitude_rad
        self.frequency_hz = frequency_hz
        self.joints_per_finger = joints_per_finger

    def reset(self, obs: Observation) -> None:
        self._q0 = obs.joints.q.copy()
        self._t0 = obs.t
        k = self.joints_per_finger
        self._distal = (np.arange(self._q0.size) % k) == k - 1

    def step(self, obs: Observation) -> Command:
        w = 2.0 * math.pi * self.frequency_hz
        t = obs.t - self._t0
        q = self._q0 + self._distal * self.amplitude_rad * math.sin(w * t)
        dq = self._distal * self.amplitude_rad * w * math.cos(w * t)
        return Command(obs.t, q, dq)


def run_stand_in(
    plant: Plant,
    task: TaskConfig,
    n_ticks: int,
    controller: Controller | None = None,
    seed: int = 0,
    deactivate: bool = False,
) -> tuple[LoopResult, dict[str, np.ndarray]]:
    """Reset ``plant`` and ``controller`` (default :class:`SineController`), run ``n_ticks`` ticks of
    ``task``'s loop with :func:`qproll.apps.loop.run_loop`; return its result and the run log's arrays.
    The plant stays active afterwards (for the caller's own checks) unless ``deactivate``, as a run does.

    The reference is the object's start pose at rest: a stand-in follows joint targets, not an object
    motion, so the logged tracking errors measure how far the object moved.
    """
    from qproll.apps.loop import run_loop
    from qproll.apps.runlog import RunLog

    ctrl = controller if controller is not None else SineController()
    obs = plant.reset(seed)
    ctrl.reset(obs)
    T_wo0, V_wo0 = obs.object.T_wo.copy(), np.zeros(6)
    log = RunLog.for_task(task, n_ticks, list(plant.joint_names))
    result = run_loop(plant, ctrl, lambda t: (T_wo0, V_wo0), log, task, n_ticks, deactivate=deactivate)
    return result, log.finish()


def _loop_timing(port: int, rate_hz: float, n_ticks: int, realtime_priority: int | None) -> dict:
    from hardware.driver import HandDriver
    from hardware.fakeplant import fake_task

    drv = HandDriver({"hand_port": port, "rate_hz": rate_hz, "realtime_priority": realtime_priority})
    try:
        # The link is measured, not the run: the loop rides out the supervisor's holds to the last tick.
        task = fake_task(rate_hz, hold_timeout_s=n_ticks / rate_hz)
        result, _ = run_stand_in(drv, task, n_ticks, SineController(amplitude_rad=0.2))
        st = drv.stats()
        lat = np.asarray(drv.step_lateness_s)
        rtt = np.asarray(drv.rtt_s)
        t_cmd = np.array([r.t_local for r in drv.command_log if r.desired_q is not None])
        dev = np.abs(np.diff(t_cmd) - 1.0 / rate_hz)
        return {
            "rate_hz": rate_hz,
            "ticks": result.ticks,
            "end_reason": result.end_reason.value,
            "achieved_rate_hz": (t_cmd.size - 1) / (t_cmd[-1] - t_cmd[0]),
            "jitter_p50_us": float(np.percentile(lat, 50) * 1e6),
            "jitter_p99_us": float(np.percentile(lat, 99) * 1e6),
            "jitter_max_us": float(lat.max() * 1e6),
            "period_jitter_p50_us": float(np.percentile(dev, 50) * 1e6),
            "period_jitter_p99_us": float(np.percentile(dev, 99) * 1e6),
            "deadline_misses_per_10k": 1e4 * st["deadline_misses"] / st["steps"],
            "rtt_p50_us": float(np.percentile(rtt, 50) * 1e6),
            "rtt_p99_us": float(np.percentile(rtt, 99) * 1e6),
            "rtt_samples": int(rtt.size),
            "commands_sent": st["transport"]["tx_datagrams"],
            "rx_rejected": st["transport"]["rejected_by_reason"],
            "supervisor_state": st["supervisor_state"],
        }
    finally:
        drv.close()


def run_benchmark(
    rates_hz: tuple[float, ...] = (500.0, 1000.0), n_ticks: int = 10_000, realtime_priority: int | None = None
) -> dict:
    """Loop timing against the emulator (fake plant, 2 kHz hand tick, separate process) on loopback.

    Returns ``{"machine": {...}, "results": [per-rate dict, ...]}``; see the module docstring for the
    figures. ``n_ticks`` per rate (10 000 ⇒ 20 s at 500 Hz, 10 s at 1 kHz). ``realtime_priority`` runs the
    driver's threads and the emulator under SCHED_FIFO (needs the privilege; restores nothing else).
    """
    from hardware.process import EmulatorProcess

    results = []
    for rate in rates_hz:
        emu_rate = max(2.0 * rate, 1000.0)
        budget = n_ticks / rate + 30.0
        args = ["--fake-plant", "--rate-hz", str(emu_rate)]
        if realtime_priority is not None:
            args += ["--realtime-priority", str(realtime_priority)]
        with EmulatorProcess(args, max_duration_s=budget) as emu:
            r = _loop_timing(emu.port, rate, n_ticks, realtime_priority)
            summary = emu.stop()
        r["emulator_rate_hz"] = emu_rate
        r["emulator_overruns"] = (summary or {}).get("overruns")
        results.append(r)
    return {
        "machine": {
            "python": platform.python_version(),
            "platform": platform.platform(),
            "cpus": os.cpu_count(),
            "load_average_1_5_15": list(os.getloadavg()),
            "realtime_priority": realtime_priority,
        },
        "results": results,
    }


def measure_latency(task: TaskConfig, n_ticks: int = 2500) -> dict[str, float]:
    """The hand's command and state latency [s] (``HandDriver.measured_latency``) as its driver sees it,
    the stand-in run for ``n_ticks`` ticks through the task's ``plant.hardware`` (the hand or its
    emulator, on the UDP link or the servo bus), in real time as the hand will run."""
    from qproll.apps.build import make_plant

    drv = make_plant(task.model_copy(update={"plant": task.plant.model_copy(update={"kind": "hardware"})}))
    try:
        # The latency is measured, not the run: the loop rides out the supervisor's holds to the last tick.
        loop = task.loop.model_copy(update={"hold_timeout_s": n_ticks / task.loop.rate_hz})
        run_stand_in(
            drv, task.model_copy(update={"loop": loop}), n_ticks, SineController(0.05), deactivate=True
        )
        return drv.measured_latency()
    finally:
        drv.close()


def record_latency(servo_map: Path, latency: dict[str, float]) -> None:
    """Write ``latency`` as the ``latency`` block of the hardware file ``servo_map`` (its other lines,
    comments included, are kept; a ``latency`` block already there is replaced)."""
    lines = servo_map.read_text().splitlines()
    out, skip = [], False
    for ln in lines:
        if ln.startswith("latency:"):
            skip = True
            continue
        if skip and ln.startswith((" ", "\t")):
            continue
        skip = False
        out.append(ln)
    out += [
        "latency:  # measured by its driver (python -m hardware.bench latency) [s]",
        f"  command_s: {latency['command_s']:.6f}",
        f"  state_s: {latency['state_s']:.6f}",
    ]
    servo_map.write_text("\n".join(out) + "\n")


def _latency_main(a: list[str]) -> int:
    """``python -m hardware.bench latency TASK.yaml [N_TICKS] [--write]``: measure the latency through the
    task's ``plant.hardware`` (start the emulator first, or have the hand up), print it as JSON and, with
    ``--write``, record it in the hardware file the task names (``plant.hardware.servo_map``)."""
    import json

    from qproll.task.loading import load_task

    write = "--write" in a
    a = [x for x in a if x != "--write"]
    task = load_task(a[0])
    if write and task.plant.hardware.get("servo_map") is None:
        raise SystemExit("--write needs the hardware file the task names (plant.hardware.servo_map)")
    lat = measure_latency(task, int(a[1]) if len(a) > 1 else 2500)
    print(json.dumps({**lat, "load_average_1_5_15": list(os.getloadavg())}))
    if write:
        from hardware.dynamixel.servo_map import load_bus_config, servo_map_path

        path = servo_map_path(task)
        record_latency(path, lat)
        load_bus_config(path)  # what was written still reads as a hardware file
        print(f"recorded in {path}")
    return 0


def main(argv: list[str] | None = None) -> int:
    """``python -m hardware.bench [timing] [N_TICKS] [RT_PRIORITY]`` prints :func:`run_benchmark` as JSON;
    ``python -m hardware.bench latency TASK.yaml [N_TICKS] [--write]`` measures the hand's latency."""
    import json
    import sys

    a = list(sys.argv[1:] if argv is None else argv)
    if any(x in ("-h", "--help") for x in a):
        print(main.__doc__)
        return 0
    if a and a[0] == "latency":
        return _latency_main(a[1:])
    if a and a[0] == "timing":
        a = a[1:]
    n = int(a[0]) if a else 10_000
    rt = int(a[1]) if len(a) > 1 else None
    print(json.dumps(run_benchmark(n_ticks=n, realtime_priority=rt), indent=2))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
