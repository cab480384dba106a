"""Benchmarks of the plant alone: real-time factor under scripted joint targets, and the stable range of
flexure stiffness at the task's time step and integrator.

The script (:class:`RollingScript`) needs no controller: the joint targets that carry every anchor's
rest point around the object's axis by an angle α are solved once by inverse kinematics on a grid of α and
interpolated, so the anchors move tangentially and the domes roll the object.
"""

from __future__ import annotations

import itertools
import math
import time

import mujoco
import numpy as np
from mujoco import rollout

from qproll.control.kinematics import HandKinematics
from qproll.control.plant import Command
from qproll.task.initial_grasp import solve_grasp_ik
from qproll.task.schema import StiffnessConfig, TaskConfig
from sim.flexure import make_flexure_backend
from sim.plant import SimPlant

__all__ = [
    "RollingScript",
    "bench_ab",
    "bench_plant",
    "bench_sim",
    "format_table",
    "main",
    "plant_phases",
    "stiffness_is_stable",
]


def _rotation(axis: np.ndarray, angle: float) -> np.ndarray:
    a = axis / np.linalg.norm(axis)
    K = np.array([[0.0, -a[2], a[1]], [a[2], 0.0, -a[0]], [-a[1], a[0], 0.0]])
    return np.eye(3) + math.sin(angle) * K + (1.0 - math.cos(angle)) * (K @ K)


class RollingScript:
    """Joint targets q(α) that rotate the commanded rest points of all domes about the object axis by α.

    Built from a plant that has been reset (its servo targets are the grasp). The axis is the
    environment joint's (hinge, screw, prismatic) or, for a free object, the object's z axis through its
    centre. α(t) = amplitude · sin(2π t / period); targets are interpolated linearly on a grid of
    ``n_grid`` angles. For a screw the rest points also advance along the axis by pitch·α.
    """

    def __init__(self, plant: SimPlant, amplitude_rad: float = 0.3, period_s: float = 4.0, n_grid: int = 41):
        m, idx = plant.model, plant.index
        d = mujoco.MjData(m)
        mujoco.mj_copyData(d, m, plant.data)
        q0 = plant.data.ctrl[idx.actuator_id].copy()
        d.qpos[idx.hand_qpos_adr] = q0
        for a in idx.flex_qpos_adr:
            d.qpos[a : a + 6] = 0.0
        mujoco.mj_kinematics(m, d)
        rest = np.array([d.xpos[b] for b in idx.tip_body])
        if idx.env_type == "free":
            R_wo = d.xmat[idx.object_body].reshape(3, 3)
            axis, point = R_wo[:, 2].copy(), d.xpos[idx.object_body].copy()
        else:
            axis, point = np.asarray(idx.env_axis, dtype=float), np.asarray(idx.env_point, dtype=float)
        pitch = plant.task.object.environment.pitch_m_per_rad if idx.env_type == "screw" else 0.0
        # each rest point's dome axis (for fingers with more than 3 joints) turns with it
        normals = np.array([-d.xmat[b].reshape(3, 3)[:, 2] for b in idx.tip_body])
        self.angles = np.linspace(-amplitude_rad, amplitude_rad, n_grid)
        self.table = np.zeros((n_grid, len(q0)))
        mid = n_grid // 2
        kin = HandKinematics.from_task(plant.task, joint_names=plant.joint_names)
        q = q0.copy()
        # solve outward from α = 0 so each solve starts next to its neighbour
        for order in (range(mid, n_grid), range(mid, -1, -1)):
            q = q0.copy()
            for k in order:
                R = _rotation(axis, self.angles[k])
                c = (rest - point) @ R.T + point + pitch * self.angles[k] * axis
                q = solve_grasp_ik(kin, c, normals @ R.T, q)
                self.table[k] = q
        self.amplitude_rad = amplitude_rad
        self.period_s = period_s

    def alpha(self, t: float) -> float:
        """Commanded rotation of the rest points at time ``t`` [rad]."""
        return self.amplitude_rad * math.sin(2.0 * math.pi * t / self.period_s)

    def __call__(self, t: float) -> np.ndarray:
        """Joint targets at time ``t`` since the script started [rad]."""
        a = min(max(self.alpha(t), self.angles[0]), self.angles[-1])
        k = min(int(np.searchsorted(self.angles, a, side="right")) - 1, len(self.angles) - 2)
        w = (a - self.angles[k]) / (self.angles[k + 1] - self.angles[k])
        return (1.0 - w) * self.table[k] + w * self.table[k + 1]


def _without_captures(plant: SimPlant, state: np.ndarray) -> None:
    """Turn the plugin's sensor captures off in ``state`` (an mjSTATE_FULLPHYSICS vector of the plant's
    data), so that a replay from it is the physics alone (the captures change no physics)."""
    if plant.capture_mode != "plugin":
        return
    m, d = plant.model, plant.data
    # the plugin state is the last part of a full-physics state vector
    plugin = state[state.size - m.npluginstate :]
    if not np.array_equal(plugin, d.plugin_state):
        raise RuntimeError("the state vector does not end with the plugin state")
    plugin[plant._cap.header_adr] = 0.0  # captures enabled: no


class _ScriptedRun:
    """One plant under the rolling script, timed window by window (so two runs can be interleaved)."""

    def __init__(
        self,
        task: TaskConfig,
        seconds: float,
        sensors: bool,
        tick_s: float | None,
        flexure_backend: str,
        windows: int,
    ):
        self.task, self.sensors = task, sensors
        self.plant = plant = SimPlant(task, sensors=sensors, flexure_backend=flexure_backend)
        plant.reset()
        script = RollingScript(plant)
        self.tick = tick = tick_s if tick_s is not None else 1.0 / task.loop.rate_hz
        n_ticks = max(1, round(seconds / tick))
        self.targets = np.array([script(k * tick) for k in range(n_ticks)])
        self.dq = np.zeros(self.targets.shape[1])
        self.dt = plant.model.opt.timestep
        self.t_sim0 = plant.time
        self._spec = spec = mujoco.mjtState.mjSTATE_FULLPHYSICS
        self._start = np.empty(mujoco.mj_stateSize(plant.model, spec))  # a window's initial state
        self._replay_data = mujoco.MjData(plant.model)
        self.bare_rtf: list[float] = []
        self.replay_error = 0.0
        windows = max(1, min(windows, n_ticks))
        self.bounds = list(itertools.pairwise(np.linspace(0, n_ticks, windows + 1).round().astype(int)))
        self.rtf: list[float] = []
        self.rtf_cpu: list[float] = []
        self.us_step: list[float] = []
        self.wall = self.cpu = 0.0

    def window(self, j: int) -> None:
        """Window j of the run, timed; with the plugin, the same window is then replayed by
        ``mujoco.rollout`` from the state it started in and timed too (the physics alone, at the same
        moment of the machine)."""
        plant, targets, dq, tick, sensors = self.plant, self.targets, self.dq, self.tick, self.sensors
        a, b = self.bounds[j]
        replay = plant.flexure_mode == "plugin"
        if replay:
            m, d = plant.model, plant.data
            start = self._start
            mujoco.mj_getState(m, d, start, self._spec)
            _without_captures(plant, start)
            warm = d.qacc_warmstart.copy()
        t_a = plant.time
        w0, c0 = time.perf_counter(), time.process_time()
        for k in range(a, b):
            plant.write(Command(t=plant.time, q_des=targets[k], dq_des=dq))
            plant.step(tick)
            if sensors:
                plant.read()
        w, c = time.perf_counter() - w0, time.process_time() - c0
        self.wall, self.cpu = self.wall + w, self.cpu + c
        sim = plant.time - t_a
        self.rtf.append(sim / w)
        self.rtf_cpu.append(sim / c if c > 0 else math.inf)
        self.us_step.append(1e6 * w * self.dt / sim)
        if replay:
            bare, qpos = self._replay(start, warm, a, b)
            self.bare_rtf.append(sim / bare)
            self.replay_error = max(self.replay_error, float(np.abs(qpos - plant.data.qpos).max()))

    def _replay(self, state: np.ndarray, warmstart: np.ndarray, a: int, b: int) -> tuple[float, np.ndarray]:
        """Ticks a … b − 1 replayed open loop by ``mujoco.rollout`` from ``state``: per step ctrl = q_des
        as write() applies it (clamped to the limits; dq_des = 0), held for the tick, and the applied
        body wrenches (the screw's preload), which are not physics state. Returns (wall time of the
        rollout [s], final qpos)."""
        plant = self.plant
        m = plant.model
        per_tick = round(self.tick / self.dt)
        n_steps = (b - a) * per_tick
        control = np.tile(np.concatenate([plant.data.ctrl, plant.data.xfrc_applied.ravel()]), (n_steps, 1))
        a0 = int(plant.index.actuator_id[0])
        applied = np.minimum(np.maximum(self.targets[a:b], plant._q_lo), plant._q_hi)
        control[:, a0 : a0 + applied.shape[1]] = np.repeat(applied, per_tick, axis=0)
        spec_in = mujoco.mjtState.mjSTATE_CTRL | mujoco.mjtState.mjSTATE_XFRC_APPLIED
        states = np.empty((1, n_steps, state.size))
        w1 = time.perf_counter()
        rollout.rollout(
            m,
            self._replay_data,
            state[None],
            control[None],
            control_spec=int(spec_in),
            initial_warmstart=warmstart[None],
            state=states,
        )
        return time.perf_counter() - w1, states[0, -1, 1 : 1 + m.nq]

    def result(self) -> dict:
        plant, task, tick, dt, sensors = self.plant, self.task, self.tick, self.dt, self.sensors
        sim_s = plant.time - self.t_sim0
        wall, cpu, rtf, rtf_cpu, us_step = self.wall, self.cpu, self.rtf, self.rtf_cpu, self.us_step
        # Reference on the same machine at the same moments: the physics alone. With the plugin, each window
        # replayed open loop by mujoco.rollout right after it ran (every step in C, no Python between
        # steps); on the Python path, mj_step + the law for 1000 steps from the final state.
        m = plant.model
        if self.bare_rtf:
            bare = dt / float(np.median(self.bare_rtf))
            # the replay is the same run: its final joint coordinates are the plant's, window by window
            replay_error = self.replay_error
        else:
            d = mujoco.MjData(m)
            mujoco.mj_copyData(d, m, plant.data)
            idx = plant.index
            flex = make_flexure_backend(idx.K, idx.flex_qpos_adr, idx.flex_dof_adr, plant.flexure_mode)
            flex.bind(d.qpos, d.qfrc_applied)
            flex()
            w1 = time.perf_counter()
            for _ in range(1000):
                mujoco.mj_step(m, d)
                flex()
            bare = (time.perf_counter() - w1) / 1000
            replay_error = None
        return {
            "task": task.name,
            "sensors": sensors,
            "flexure_backend": plant.flexure_mode,
            "solver": task.plant.sim.solver,
            "timestep_s": dt,
            "tick_s": tick,
            "simulated_s": sim_s,
            "wall_s": wall,
            "real_time_factor": float(np.median(rtf)),
            "real_time_factor_best": max(rtf),
            "real_time_factor_windows": rtf,
            "cpu_s": cpu,
            "real_time_factor_cpu": float(np.median(rtf_cpu)),
            "us_per_physics_step": float(np.median(us_step)),
            "us_per_bare_mj_step": 1e6 * bare,
            "bare_real_time_factor": m.opt.timestep / bare,
            # per window: the plant's real-time factor over the physics alone of the same window
            "real_time_factor_vs_bare": float(np.median(np.array(rtf) / np.array(self.bare_rtf)))
            if self.bare_rtf
            else float(np.median(rtf)) * bare / dt,
            "bare_replay_error": replay_error,
            "warnings": plant.warnings(),
        }


def bench_sim(
    task: TaskConfig,
    seconds: float = 5.0,
    sensors: bool = True,
    tick_s: float | None = None,
    flexure_backend: str = "auto",
    windows: int = 5,
) -> dict:
    """Real-time factor of the plant alone (no controller) under :class:`RollingScript` targets.

    Per control tick (``tick_s``, default 1/loop.rate_hz): ``write`` the scripted target, ``step``, and
    (with ``sensors``) ``read`` the observation. The script is precomputed, so it costs only a table
    look-up. The ``seconds`` of simulated time are timed in ``windows`` equal windows: on a shared machine
    a neighbour's burst then spoils one window, not the figure.

    Returns: simulated seconds and wall seconds (all windows); ``real_time_factor``, the median over the
    windows of simulated time per wall-clock second, with ``real_time_factor_best`` and the per-window
    list; the same per CPU second of this process (``real_time_factor_cpu``); µs per physics step (median
    window); the physics alone, as a reference for the machine's speed at the same moments
    (``us_per_bare_mj_step``, ``bare_real_time_factor``: median over the windows): with the plugin each
    window replayed open loop by ``mujoco.rollout`` right after it ran, from the state it started in
    (``bare_replay_error``: the largest difference of a replay's final qpos from the plant's, 0 when the
    replay is exact), on the Python path 1000 steps of ``mj_step`` + the law from the final state;
    ``real_time_factor_vs_bare``, the median over the windows of the plant's real-time factor over its
    replay's (with the plugin; else the two medians' ratio); the flexure backend and constraint solver;
    and the MuJoCo warnings seen.
    ``flexure_backend`` as in :class:`~sim.plant.SimPlant`.
    """
    run = _ScriptedRun(task, seconds, sensors, tick_s, flexure_backend, windows)
    for j in range(len(run.bounds)):
        run.window(j)
    return run.result()


def bench_ab(
    a: tuple[TaskConfig, str],
    b: tuple[TaskConfig, str],
    seconds: float = 5.0,
    sensors: bool = True,
    windows: int = 10,
) -> tuple[dict, dict]:
    """:func:`bench_sim` of two plants, each given as (task, flexure backend), with their windows
    interleaved (a, b, b, a, a, b, …): on a machine whose speed drifts, both see the same moments."""
    runs = [_ScriptedRun(task, seconds, sensors, None, backend, windows) for task, backend in (a, b)]
    for j in range(len(runs[0].bounds)):
        for r in runs if j % 2 == 0 else runs[::-1]:
            r.window(j)
    return runs[0].result(), runs[1].result()


def bench_plant(
    task: TaskConfig, seconds: float = 5.0, flexure_backend: str = "auto", windows: int = 5
) -> dict:
    """:func:`bench_sim` without and with the sensor models; ``real_time_factor`` and
    ``real_time_factor_vs_bare`` map ``without_sensors`` / ``with_sensors`` to the two figures, and the
    two full results are kept under the same names."""
    runs = {
        f"{'with' if sensors else 'without'}_sensors": bench_sim(
            task, seconds, sensors, flexure_backend=flexure_backend, windows=windows
        )
        for sensors in (False, True)
    }
    return {
        "task": task.name,
        "real_time_factor": {k: r["real_time_factor"] for k, r in runs.items()},
        "real_time_factor_vs_bare": {k: r["real_time_factor_vs_bare"] for k, r in runs.items()},
        **runs,
    }


def plant_phases(task: TaskConfig, seconds: float = 4.0) -> dict:
    """Where a tick of the plant goes, with sensors: the rolling script's ticks timed call by call.

    Per 2 ms tick: ``write()``, ``step()`` without the sensor frames inside it, the sensor frames (the
    Python of their capture: with the plugin's captures, handing them to the sensor models, which draw
    the noise; averaged per tick), ``read()``, and the physics alone (the same ticks replayed by
    ``mujoco.rollout`` right after, per tick). Returns {phase: mean µs per tick} and the medians of
    write, step and read; the timers add a few calls per tick, so the total is a little above
    :func:`bench_sim`'s."""
    run = _ScriptedRun(task, seconds, True, None, "plugin", 1)
    plant, targets, dq, tick = run.plant, run.targets, run.dq, run.tick
    clock = time.perf_counter
    frames: list[float] = []
    # the frames' Python: the captures handed to the sensors (plugin captures) or taken from Python
    hook = "_collect" if plant.capture_mode == "plugin" else "_sample_sensors"
    sample = getattr(plant, hook)

    def timed_sample() -> None:
        t0 = clock()
        sample()
        frames.append(clock() - t0)

    setattr(plant, hook, timed_sample)
    m, d = plant.model, plant.data
    start = run._start
    mujoco.mj_getState(m, d, start, run._spec)
    _without_captures(plant, start)
    warm = d.qacc_warmstart.copy()
    n = len(targets)
    w, st, r = np.empty(n), np.empty(n), np.empty(n)
    for k in range(n):
        cmd = Command(t=plant.time, q_des=targets[k], dq_des=dq)
        t0 = clock()
        plant.write(cmd)
        t1 = clock()
        plant.step(tick)
        t2 = clock()
        plant.read()
        t3 = clock()
        w[k], st[k], r[k] = t1 - t0, t2 - t1, t3 - t2
    bare, _ = run._replay(start, warm, 0, n)
    delattr(plant, hook)
    f = sum(frames) / n
    us = 1e6
    return {
        "task": task.name,
        "mean_us": {
            "write": us * w.mean(),
            "step without frames": us * (st.mean() - f),
            "sensor frames": us * f,
            "read": us * r.mean(),
            "physics alone": us * bare / n,
        },
        "median_us": {"write": us * np.median(w), "step": us * np.median(st), "read": us * np.median(r)},
        "frames_per_tick": len(frames) / n,
    }


def stiffness_is_stable(
    task: TaskConfig, rotational_nm_per_rad: float, translational_n_per_m: float, seconds: float = 1.0
) -> bool:
    """True when the task's grasp with isotropic flexure stiffness (kr, kt) runs ``seconds`` of the rolling
    script without a MuJoCo warning, a non-finite state, or a fingertip that flies off (deflection beyond
    0.5 rad or 10 mm). MuJoCo reports an instability on stderr and in MUJOCO_LOG.TXT in the working
    directory."""
    t = task.model_copy(deep=True)
    for f in t.hand.fingers:
        f.flexure.stiffness = StiffnessConfig(
            rotational_nm_per_rad=[rotational_nm_per_rad] * 3,
            translational_n_per_m=[translational_n_per_m] * 3,
        )
    plant = SimPlant(t, sensors=False, track_slip=False)
    try:
        plant.reset()
        script = RollingScript(plant, n_grid=11)
        tick = 1.0 / t.loop.rate_hz
        dq = np.zeros(len(plant.joint_names))
        for k in range(round(seconds / tick)):
            plant.write(Command(t=plant.time, q_des=script(k * tick), dq_des=dq))
            plant.step(tick)
            q = plant.data.qpos
            if not np.all(np.isfinite(q)) or plant.warnings():
                return False
    except (ValueError, np.linalg.LinAlgError, FloatingPointError):
        return False
    idx = plant.index
    for a in idx.flex_qpos_adr:
        x = plant.data.qpos[a : a + 6]
        if np.abs(x[3:]).max() > 0.5 or np.abs(x[:3]).max() > 0.01:
            return False
    return True


def format_table(result: dict) -> str:
    """A :func:`bench_plant` result as a small text table."""
    lines = [
        f"{'task':20s} {'sensors':8s} {'flexure':8s} {'solver':7s} {'RTF':>6s} {'best':>6s} {'RTF/cpu':>8s} "
        f"{'µs/step':>8s} {'physics µs':>11s} {'×physics':>9s}"
    ]
    for key in ("without_sensors", "with_sensors"):
        r = result[key]
        lines.append(
            f"{r['task']:20s} {r['sensors']!s:8s} {r['flexure_backend']:8s} {r['solver']:7s} "
            f"{r['real_time_factor']:6.1f} {r['real_time_factor_best']:6.1f} {r['real_time_factor_cpu']:8.1f} "
            f"{r['us_per_physics_step']:8.1f} {r['us_per_bare_mj_step']:11.1f} "
            f"{r['real_time_factor_vs_bare']:9.2f} {r['warnings'] or ''}"
        )
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    """``python -m sim.bench problems/*.yaml``: real-time factors with and without sensors, per task."""
    import argparse

    from qproll.task.loading import load_task

    ap = argparse.ArgumentParser(prog="python -m sim.bench", description=main.__doc__)
    ap.add_argument("tasks", nargs="+")
    ap.add_argument("--seconds", type=float, default=5.0)
    ap.add_argument("--flexure-backend", default="auto", choices=["auto", "plugin", "compiled", "numpy"])
    ap.add_argument(
        "--phases", action="store_true", help="also time a tick with sensors call by call (plant_phases)"
    )
    ap.add_argument(
        "--baseline",
        action="store_true",
        help="also time the reference plant in this process: the law from Python after each step, Newton",
    )
    args = ap.parse_args(argv)
    for path in args.tasks:
        task = load_task(path)
        print(format_table(bench_plant(task, args.seconds, args.flexure_backend)))
        if args.phases:
            ph = plant_phases(task, args.seconds)
            print(
                "per tick with sensors, mean µs: "
                + ", ".join(f"{k} {v:.1f}" for k, v in ph["mean_us"].items())
                + f" ({ph['frames_per_tick']:.2f} frame captures per tick)"
            )
        if args.baseline:
            # the reference plant (law from Python after each step, Newton), windows interleaved with this one
            old = task.model_copy(deep=True)
            old.plant.sim.solver = "Newton"
            for sensors in (False, True):
                new_r, old_r = bench_ab(
                    (task, args.flexure_backend), (old, "compiled"), args.seconds, sensors
                )
                print(
                    f"interleaved, sensors {sensors}: this plant {new_r['real_time_factor']:.1f}x, the "
                    f"earlier one {old_r['real_time_factor']:.1f}x (median of {len(new_r['real_time_factor_windows'])} "
                    f"windows each; ratio {new_r['real_time_factor'] / old_r['real_time_factor']:.2f}; replayed "
                    f"physics alone {new_r['bare_real_time_factor']:.1f}x)"
                )
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
