"""Loop timing of a controller against the emulator, and the reference loop used by the closed-loop tests.

:func:`run_benchmark` starts the emulator (fake plant) as a separate process on loopback and, for each
rate, runs the read → compute → write → step loop through :class:`hardware.driver.HandDriver` for a fixed
number of ticks. It reports, per rate: the achieved rate, the jitter of the tick wake-up (actual minus
scheduled) and of the period between consecutive commands (|Δt − T|) at p50/p99, deadline misses per 10 000 ticks (a tick whose ``step()`` was entered after its
deadline), and the round-trip latency command → the first joint state that echoes that command's
sequence number (p50/p99).

:func:`run_loop` is the loop itself, usable with any ``Plant`` (the fake plant stepped in simulated time,
or the driver stepped in real time), with :class:`SineController` as a stand-in for the real controller.
"""

from __future__ import annotations

import math
import os
import platform
import time
from dataclasses import dataclass

import numpy as np

from qproll.control.plant import Command, Observation, Plant


@dataclass
class SineController:
    """Stand-in controller: distal joints follow ``amplitude_rad · sin(2π f t)`` around the start posture.

    It reads the observation (joints, tactile, object) each tick like a real controller would, and
    returns position and rate targets [rad, rad/s].
    """

    amplitude_rad: float = 0.3
    frequency_hz: float = 1.0
    joints_per_finger: int = 3
    q0: np.ndarray | None = None

    def desired(self, t: float, n: int) -> tuple[np.ndarray, np.ndarray]:
        assert self.q0 is not None
        w = 2.0 * math.pi * self.frequency_hz
        mask = (np.arange(n) % self.joints_per_finger) == self.joints_per_finger - 1
        q = self.q0 + mask * self.amplitude_rad * math.sin(w * t)
        dq = mask * self.amplitude_rad * w * math.cos(w * t)
        return q, dq

    def step(self, t: float, obs: Observation) -> Command:
        if self.q0 is None:
            self.q0 = obs.joints.q.copy()
        q, dq = self.desired(t, obs.joints.q.size)
        return Command(obs.t, q, dq)


def object_yaw(obs: Observation) -> float:
    """Rotation of the object about world z [rad] from its pose reading."""
    T = obs.object.T_wo
    return math.atan2(T[1, 0], T[0, 0])


def run_loop(
    plant: Plant, rate_hz: float, duration_s: float, controller: SineController | None = None, seed: int = 0
) -> dict:
    """Run read → controller → write → step for ``duration_s`` [s] at ``rate_hz``; return a summary.

    The controller's time is the tick count × period (not the plant clock), so a real-time and a
    simulated run ask for the same motion. Summary: tracking RMS and max of measured vs desired joint
    positions [rad] (after the first 0.2 s), final object yaw [rad], whether any hold/stop was reported,
    the per-tick loop times and stale-reading counts.
    """
    ctrl = controller or SineController()
    dt = 1.0 / rate_hz
    n_ticks = round(duration_s * rate_hz)
    obs = plant.reset(seed)
    err, holds, stale = [], 0, 0
    t_wall = np.empty(n_ticks)
    for k in range(n_ticks):
        t_wall[k] = time.perf_counter()
        obs = plant.read()
        if obs.hold_reason is not None:
            holds += 1
        stale += int(obs.joints.stale) + sum(r.stale for r in obs.tactile) + int(obs.object.stale)
        t = k * dt
        if t >= 0.2:
            q_des_prev, _ = ctrl.desired(t - dt, obs.joints.q.size)
            err.append(obs.joints.q - q_des_prev)
        plant.write(ctrl.step(t, obs))
        plant.step(dt)
    e = np.asarray(err)
    obs = plant.read()
    return {
        "ticks": n_ticks,
        "tracking_rms_rad": float(np.sqrt(np.mean(e**2))) if e.size else float("nan"),
        "tracking_max_rad": float(np.abs(e).max()) if e.size else float("nan"),
        "final_object_yaw_rad": object_yaw(obs),
        "final_q_rad": obs.joints.q.tolist(),
        "hold_ticks": holds,
        "stale_readings": stale,
        "wall_s": float(t_wall[-1] - t_wall[0]) if n_ticks > 1 else 0.0,
    }


def _loop_timing(port: int, rate_hz: float, n_ticks: int, realtime_priority: int | None) -> dict:
    from hardware.driver import HandDriver

    drv = HandDriver({"hand_port": port, "rate_hz": rate_hz, "realtime_priority": realtime_priority})
    try:
        obs = drv.reset(0)
        ctrl = SineController(amplitude_rad=0.2)
        dt = 1.0 / rate_hz
        for k in range(n_ticks):
            obs = drv.read()
            drv.write(ctrl.step(k * dt, obs))
            drv.step(dt)
        st = drv.stats()
        lat = np.asarray(drv.step_lateness_s)[-n_ticks:]
        wall = drv.command_log[-1].t_local - drv.command_log[-n_ticks].t_local
        rtt = np.asarray(drv.rtt_s)
        t_cmd = np.array([r.t_local for r in drv.command_log[-n_ticks:] if r.desired_q is not None])
        dev = np.abs(np.diff(t_cmd) - dt)
        return {
            "rate_hz": rate_hz,
            "ticks": n_ticks,
            "achieved_rate_hz": (n_ticks - 1) / wall,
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


_ROUTINE = frozenset({"clamp_position", "limit_velocity", "limit_acceleration", "repeat", "recovered"})


def closed_loop_through_emulator(
    port: int, rate_hz: float, duration_s: float, realtime_priority: int | None = None, **hw: object
) -> dict:
    """:func:`run_loop` with :class:`SineController` through a driver to the emulator at ``port``.

    Returns the loop summary plus ``states_during_run`` (supervisor states up to the controller's last
    command), ``termination_reason`` and the driver's ``stats()``. Run it in its own process (``python -m
    hardware.bench loop ...``) when ``realtime_priority`` is set: SCHED_FIFO then stays in that process.
    """
    from hardware.driver import HandDriver

    drv = HandDriver({"hand_port": port, "rate_hz": rate_hz, "realtime_priority": realtime_priority, **hw})
    try:
        out = run_loop(drv, rate_hz, duration_s, SineController())
        rows = drv.command_log
        last = max(i for i, r in enumerate(rows) if r.desired_q is not None)
        out["states_during_run"] = sorted({r.state.value for r in rows[: last + 1]})
        out["termination_reason"] = drv.termination_reason.name
        out["stale_readings"] = int(out["stale_readings"])
        out["stats"] = drv.stats()
        out["interventions"] = [str(i) for i in drv.interventions if i.kind not in _ROUTINE][-50:]
        return out
    finally:
        drv.close()


def main(argv: list[str] | None = None) -> int:
    """``python -m hardware.bench [timing] [N_TICKS] [RT_PRIORITY]`` prints :func:`run_benchmark` as JSON;
    ``python -m hardware.bench loop PORT RATE_HZ DURATION_S [RT_PRIORITY]`` prints
    :func:`closed_loop_through_emulator` as JSON."""
    import json
    import sys

    a = list(sys.argv[1:] if argv is None else argv)
    if a and a[0] == "loop":
        rt = int(a[4]) if len(a) > 4 else None
        r = closed_loop_through_emulator(int(a[1]), float(a[2]), float(a[3]), rt)
        print(json.dumps(r, default=float))
        return 0
    if a and a[0] == "timing":
        a = a[1:]
    n = int(a[0]) if a else 10_000
    rt = int(a[1]) if len(a) > 1 else None
    print(json.dumps(run_benchmark(n_ticks=n, realtime_priority=rt), indent=2))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
