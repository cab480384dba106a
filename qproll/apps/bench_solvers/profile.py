"""Where the time of one controller tick goes: the closed loop on the simulated plant, split by phase.

The simulated plant and the task's controller are built and started as every run is
(:mod:`qproll.apps.build`), and the controller runs unchanged: its parts are wrapped with timers on the
instance, so the phases are measured where the controller calls them:

| phase | what is timed |
|---|---|
| sensor read-out | ``plant.read()`` (encoders, tactile and vision frames) |
| grasp state | ``sensing.update`` (without the kinematics inside it) and the reference inputs (``_set_reference``); on the slow path also ``grasp_state``, the per-finger terms (K, W, C), the parameter fill and the desired twist |
| kinematics | ``kin.update`` (Pinocchio forward kinematics and Jacobians) |
| assembly | ``problem.assemble`` (condensation map, hard QP, joint bounds); Ω assembly when the reference mechanics run |
| solver update | the backend's matrix/vector update call (daqp, proxsuite, OSQP workspaces) |
| solve | the backend's solve call; for the baseline the Ω inversion (``rates.feedforward``, or the
  inline pseudo-inverse of the compiled path: the part of its step no other phase covers) |
| ruckig | ``smoother.step`` (command smoothing) |
| plant I/O | ``plant.write(command)`` |
| other | the rest of ``controller.step`` (σ_min check, predictions, bookkeeping) |

Each phase counts its own time only (a timed call inside another timed call is subtracted from the
outer one), so the phases add up to the tick. The simulation step itself (``plant.step``) is the plant's cost, not the controller's; it is reported
apart. The same loop with the task's controller kind set to ``feedforward`` (the paper's Ω-inversion
baseline) gives the baseline's cost. sim is imported by the builder only (qproll does not depend on it).
"""

from __future__ import annotations

import time
from collections import defaultdict
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

__all__ = ["PHASES", "TickProfile", "profile_markdown", "profile_tick"]

PHASES = (
    "sensor read-out",
    "grasp state",
    "kinematics",
    "assembly",
    "solver update",
    "solve",
    "ruckig",
    "plant I/O",
    "other",
)


@dataclass
class TickProfile:
    """Per-phase tick times [µs] of one controller on one task (arrays over the measured ticks)."""

    task: str
    controller: str
    solver: str
    phases_us: dict[str, np.ndarray] = field(default_factory=dict)
    step_us: np.ndarray = field(default_factory=lambda: np.zeros(0))
    tick_us: np.ndarray = field(default_factory=lambda: np.zeros(0))
    sim_step_us: np.ndarray = field(default_factory=lambda: np.zeros(0))

    def table(self) -> list[str]:
        """Markdown rows: phase | median | p99 | share of the median tick."""
        tot = float(np.median(self.tick_us)) if self.tick_us.size else np.nan
        lines = ["| phase | median µs | p99 µs | share |", "|---|---:|---:|---:|"]
        for ph in PHASES:
            v = self.phases_us.get(ph)
            if v is None or not v.size:
                continue
            med = float(np.median(v))
            lines.append(f"| {ph} | {med:.1f} | {np.percentile(v, 99):.1f} | {100 * med / tot:.0f}% |")
        lines.append(
            f"| **tick (read + step + write)** | **{tot:.1f}** | **{np.percentile(self.tick_us, 99):.1f}** | |"
        )
        lines.append(
            f"| controller.step alone | {np.median(self.step_us):.1f} | {np.percentile(self.step_us, 99):.1f} | |"
        )
        lines.append(
            f"| (simulation step, not the controller's) | {np.median(self.sim_step_us):.1f} | "
            f"{np.percentile(self.sim_step_us, 99):.1f} | |"
        )
        return lines


class _Timer:
    """Accumulates *self* time per phase within one tick: time spent in a wrapped call nested inside
    another wrapped call counts for the inner phase only, so phases add up to the tick."""

    def __init__(self) -> None:
        self.acc: dict[str, float] = defaultdict(float)
        self._children: list[float] = []  # time of nested wrapped calls, one entry per open call

    def wrap(self, phase: str, fn: Callable[..., Any]) -> Callable[..., Any]:
        acc, stack, clock = self.acc, self._children, time.perf_counter_ns

        def timed(*args: Any, **kwargs: Any) -> Any:
            stack.append(0.0)
            t0 = clock()
            try:
                return fn(*args, **kwargs)
            finally:
                elapsed = clock() - t0
                acc[phase] += elapsed - stack.pop()
                if stack:
                    stack[-1] += elapsed

        return timed


class _ModelProxy:
    """Stands in for a solver workspace object: its ``update`` and ``solve`` go through the timer."""

    def __init__(self, model: Any, timer: _Timer):
        self._model = model
        self.update = timer.wrap("solver update", model.update)
        self.solve = timer.wrap("solve", model.solve)

    def __getattr__(self, name: str) -> Any:
        return getattr(self._model, name)


class _CallableProxy:
    """A callable object (the compiled assembler) whose call is timed; attributes pass through."""

    def __init__(self, obj: Any, timed_call: Callable[..., Any]):
        self._obj = obj
        self._call = timed_call

    def __call__(self, *args: Any, **kwargs: Any) -> Any:
        return self._call(*args, **kwargs)

    def __getattr__(self, name: str) -> Any:
        return getattr(self._obj, name)


def _instrument_backend(backend: Any, timer: _Timer) -> bool:
    """Split a qproll.control.qp.solvers backend's solve into update/solve by proxying its workspace; False if
    the backend keeps no workspace object we know (then all of it counts as "solve")."""
    for attr in ("_model", "_qp", "_solver"):
        obj = getattr(backend, attr, None)
        if obj is not None and hasattr(obj, "update") and hasattr(obj, "solve") and not isinstance(obj, str):
            setattr(backend, attr, _ModelProxy(obj, timer))
            return True
    return False


def profile_tick(
    task_path: str | Path,
    ticks: int = 600,
    warmup: int = 100,
    kind: str | None = None,
    solver: str | None = None,
) -> TickProfile:
    """Run ``warmup + ticks`` closed-loop ticks of the task on the simulated plant and time each phase.

    Args:
        kind: controller kind override ("qp", "feedforward" = the Ω-inversion baseline, ...).
        solver: QP solver override (``controller.solver.name``).
    """
    from qproll.apps.build import build_run, make_sim_plant
    from qproll.mechanics import rates
    from qproll.task.loading import load_task

    task = load_task(task_path)
    updates: dict[str, Any] = {}
    if kind is not None:
        updates["kind"] = kind
    if solver is not None:
        updates["solver"] = task.controller.solver.model_copy(update={"name": solver})
    if updates:
        task = task.model_copy(update={"controller": task.controller.model_copy(update=updates)})
    timer = _Timer()
    # the mechanics are module functions the controller calls by attribute: wrapped for this run only
    patched = {
        "grasp_state": ("finger_terms", "grasp state"),
        "assembly": ("assemble", "assembly"),
        "solve": ("feedforward", "solve"),
    }
    originals = {fn: getattr(rates, fn) for fn, _ in patched.values()}
    for fn, phase in patched.values():
        setattr(rates, fn, timer.wrap(phase, originals[fn]))
    try:
        with build_run(task, plant_factory=make_sim_plant) as parts:
            parts.start()
            plant, ctl = parts.plant, parts.controller
            dt = 1.0 / task.loop.rate_hz
            s = ctl.sensing
            s.update = timer.wrap("sensing", s.update)
            s.grasp_state = timer.wrap("grasp state", s.grasp_state)
            s.kin.update = timer.wrap("kinematics", s.kin.update)
            ctl._set_reference = timer.wrap("fill", ctl._set_reference)
            problem = ctl.problem
            for name in ("set_physics", "desired_twist"):  # the slow path's parameter fill
                setattr(problem, name, timer.wrap("fill", getattr(problem, name)))
            problem.assemble = timer.wrap("assembly", problem.assemble)
            problem.assemble_full = timer.wrap("assembly", problem.assemble_full)
            asm = getattr(problem, "assembler", None)
            # the compiled assembler (the baseline calls it directly); the reference one is left alone,
            # since the controller tells the two apart by identity
            if asm is not None and asm is not getattr(problem, "reference_assembler", None):
                problem.assembler = _CallableProxy(
                    problem.assembler, timer.wrap("assembly", problem.assembler)
                )
            ctl.smoother.step = timer.wrap("ruckig", ctl.smoother.step)
            backend_split = False
            baseline = task.controller.kind != "qp"
            clock = time.perf_counter_ns
            out: dict[str, list[float]] = defaultdict(list)
            for k in range(warmup + ticks):
                if k == warmup and hasattr(ctl, "backend"):
                    # the workspace exists after the first solve; from here on split update and solve
                    backend_split = _instrument_backend(ctl.backend, timer)
                    ctl.backend.solve = timer.wrap("backend", ctl.backend.solve)
                timer.acc.clear()
                t0 = clock()
                obs = plant.read()
                t1 = clock()
                cmd = ctl.step(obs)
                t2 = clock()
                plant.write(cmd)
                t3 = clock()
                plant.step(dt)
                t4 = clock()
                if k < warmup:
                    continue
                a = timer.acc
                ph = {
                    "sensor read-out": t1 - t0,
                    "grasp state": a.get("sensing", 0.0) + a.get("fill", 0.0) + a.get("grasp state", 0.0),
                    "kinematics": a.get("kinematics", 0.0),
                    "assembly": a.get("assembly", 0.0),
                    "ruckig": a.get("ruckig", 0.0),
                    "plant I/O": t3 - t2,
                }
                if backend_split:  # the backend's own bookkeeping around update/solve stays in "other"
                    ph["solver update"] = a.get("solver update", 0.0)
                    ph["solve"] = a.get("solve", 0.0)
                else:  # whole backend call (or, for the baseline, the Ω inversion) as "solve"
                    ph["solve"] = a.get("backend", 0.0) + a.get("solve", 0.0)
                inside = sum(v for key, v in ph.items() if key not in ("sensor read-out", "plant I/O"))
                rest = (t2 - t1) - inside
                if baseline and not ph["solve"]:
                    # the baseline's inversion runs inline in its step: it is what the timed phases leave
                    ph["solve"], rest = rest, 0.0
                ph["other"] = rest
                for key, v in ph.items():
                    out[key].append(v * 1e-3)
                out["_step"].append((t2 - t1) * 1e-3)
                out["_tick"].append((t3 - t0) * 1e-3)
                out["_sim"].append((t4 - t3) * 1e-3)
    finally:
        for fn, original in originals.items():
            setattr(rates, fn, original)
    return TickProfile(
        task=task.name,
        controller=task.controller.kind,
        solver=task.controller.solver.name if task.controller.kind == "qp" else "none",
        phases_us={key: np.array(v) for key, v in out.items() if not key.startswith("_")},
        step_us=np.array(out["_step"]),
        tick_us=np.array(out["_tick"]),
        sim_step_us=np.array(out["_sim"]),
    )


def profile_markdown(task_path: str | Path, ticks: int = 600) -> tuple[str, dict[str, float]]:
    """The report section (the QP controller's tick by phase, and the Ω-inversion baseline's) and its
    headline figures [µs]: medians of the controller step and of the solve of each."""
    qp = profile_tick(task_path, ticks=ticks)
    base = profile_tick(task_path, ticks=ticks, kind="feedforward")
    lines = [
        f"## Tick profile: {qp.task} (closed loop on the simulated plant, {ticks} ticks)",
        "",
        f"QP controller (solver {qp.solver}):",
        "",
        *qp.table(),
        "",
        "Ω-inversion baseline (controller kind `feedforward`, min-norm θ̇ from Ω_f&o, no QP):",
        "",
        *base.table(),
    ]
    med = lambda v: float(np.median(v)) if v is not None and v.size else float("nan")  # noqa: E731
    figures = {
        "qp_step_us": med(qp.step_us),
        "qp_step_p99_us": float(np.percentile(qp.step_us, 99)),
        "qp_solver_us": med(qp.phases_us.get("solve")) + med(qp.phases_us.get("solver update", np.zeros(1))),
        "baseline_step_us": med(base.step_us),
        "baseline_step_p99_us": float(np.percentile(base.step_us, 99)),
        "baseline_inversion_us": med(base.phases_us.get("solve")),
        "solver": qp.solver,
        "task": qp.task,
    }
    return "\n".join(lines), figures
