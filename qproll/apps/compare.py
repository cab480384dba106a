"""Side-by-side comparison of controllers on stress scenarios, closed loop in simulation.

A **scenario** is a named set of overrides of the task file, applied to the task's YAML data before it is
validated. An override is ``"dotted.key.path": value``; a path segment may carry list indices,
``motion.waypoints[1].angle_rad``, negative ones counting from the end (``[-1]``), or ``[*]`` for every
element (``hand.fingers[*].fingertip.friction``). A missing mapping key is created (the schema then
rejects a misspelt one, naming it); an index out of range, indexing a scalar or a mapping, or a malformed
path raises :class:`OverrideError` naming the path. Scenarios are listed in YAML files,
``problems/compare/<task>.yaml``:

.. code-block:: yaml

    scenarios:
      - name: low_friction
        description: plant friction 0.3 while the controller assumes 0.8
        overrides: {object.friction: 0.3, "hand.fingers[*].fingertip.friction": 0.3}

:func:`compare` runs every (scenario × controller × seed) closed loop on the simulated plant with its
sensor noise on (seeded by ``plant.seed``), built and run as ``qproll run`` builds and runs it
(:mod:`qproll.apps.build`, :mod:`qproll.apps.run`), and returns one record per run (the run
summary plus a short diagnosis of how a lost grasp was lost). :func:`aggregate` reduces them per
(scenario, controller). :func:`main` is the command line (``python -m qproll.apps.compare``): a Markdown table
on stdout, ``compare.json`` and ``compare.md`` in ``--out``.

``sim`` is imported by the run builder only (the dependency arrow stays sim → qproll).
"""

from __future__ import annotations

import argparse
import concurrent.futures as cf
import datetime as _dt
import json
import math
import multiprocessing as mp
import re
import shutil
import subprocess
import sys
import time
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import yaml

from qproll.mechanics.errors import QprollError
from qproll.task.loading import parse_task
from qproll.task.schema import ConfigError, TaskConfig

__all__ = [
    "CONTROLLERS",
    "OverrideError",
    "Scenario",
    "aggregate",
    "apply_overrides",
    "compare",
    "default_scenario_file",
    "load_scenarios",
    "main",
    "markdown_table",
    "parse_path",
    "run_one",
    "scenario_task",
]

CONTROLLERS = ("qp", "feedforward", "feedforward+feedback")
# Sensor noise is on in every comparison run (a scenario may change its size, not switch it off), and the
# plant is the simulated one whatever the task file says.
_FIXED = {"plant.kind": "sim", "plant.sim.tactile.noise": True, "plant.sim.vision.noise": True}
# Keys a scenario may not set: compare sets them per run.
_RESERVED = ("controller.kind", "plant.seed", *_FIXED)


class OverrideError(QprollError, ValueError):
    """An override path that cannot be applied to the task data (the message names the path)."""


# --------------------------------------------------------------------------------------------------
# Overrides

_SEGMENT = re.compile(r"([A-Za-z_][A-Za-z0-9_]*)((?:\[(?:-?\d+|\*)\])*)")
_INDEX = re.compile(r"\[(-?\d+|\*)\]")


def parse_path(path: str) -> list[str | int]:
    """``"a.b[1].c[*]"`` → ``["a", "b", 1, "c", "*"]`` (mapping keys are str, list indices int, ``"*"``
    every element). Raises :class:`OverrideError` on a malformed path."""
    if not isinstance(path, str) or not path:
        raise OverrideError(f"override path {path!r}: expected a non-empty dotted key path")
    out: list[str | int] = []
    for seg in path.split("."):
        m = _SEGMENT.fullmatch(seg)
        if m is None:
            raise OverrideError(
                f"override path {path!r}: malformed segment {seg!r} (expected key, key[i] or key[*])"
            )
        out.append(m.group(1))
        for idx in _INDEX.findall(m.group(2)):
            out.append("*" if idx == "*" else int(idx))
    return out


def _where(tokens: Sequence[str | int]) -> str:
    s = ""
    for t in tokens:
        s += f"[{t}]" if isinstance(t, int) or t == "*" else ("." if s else "") + t
    return s


def _set(node: Any, tokens: Sequence[str | int], value: Any, path: str, done: list[str | int]) -> None:
    head, rest = tokens[0], tokens[1:]
    here = _where([*done, head])
    if isinstance(head, str) and head != "*":
        if not isinstance(node, dict):
            raise OverrideError(
                f"override path {path!r}: {_where(done) or '<root>'} is a {type(node).__name__}, "
                f"not a mapping, so it has no key {head!r}"
            )
        if not rest:
            node[head] = value
            return
        if head not in node or node[head] is None:
            if not isinstance(rest[0], str) or rest[0] == "*":
                raise OverrideError(f"override path {path!r}: {here} does not exist, so it cannot be indexed")
            node[head] = {}
        _set(node[head], rest, value, path, [*done, head])
        return
    if not isinstance(node, list):
        raise OverrideError(
            f"override path {path!r}: {_where(done)} is a {type(node).__name__}, not a list, "
            "so it cannot be indexed"
        )
    indices = range(len(node)) if head == "*" else [head]
    for i in indices:
        assert isinstance(i, int)
        if not -len(node) <= i < len(node):
            raise OverrideError(
                f"override path {path!r}: index {i} is out of range ({_where(done)} has {len(node)} elements)"
            )
        if rest:
            _set(node[i], rest, value, path, [*done, i])
        else:
            node[i] = value


def apply_overrides(data: Mapping[str, Any], overrides: Mapping[str, Any]) -> dict[str, Any]:
    """A copy of the task data with every override applied, in order.

    The copy shares nothing with ``data``, and YAML aliases are undone first: fingers written with a
    merge key (``{<<: *finger, name: f1}``) share their nested mappings after loading, and an override of
    one finger must not change the others.
    """
    out = json.loads(json.dumps(data))
    for path, value in overrides.items():
        _set(out, parse_path(path), json.loads(json.dumps(value)), path, [])
    return out


# --------------------------------------------------------------------------------------------------
# Scenarios


@dataclass(frozen=True)
class Scenario:
    """A named set of task overrides (``{"dotted.path": value}``), with what it stresses."""

    name: str
    overrides: Mapping[str, Any] = field(default_factory=dict)
    description: str = ""

    def __post_init__(self) -> None:
        if not re.fullmatch(r"[A-Za-z0-9_.+-]+", self.name):
            raise OverrideError(f"scenario name {self.name!r}: use letters, digits and _ . + - only")
        for path in self.overrides:
            parse_path(path)
            if path in _RESERVED:
                raise OverrideError(
                    f"scenario {self.name!r}: override {path!r} is set by the comparison itself"
                )


def load_scenarios(path: str | Path) -> list[Scenario]:
    """The scenarios of a YAML file ``{scenarios: [{name, description?, overrides?}, ...]}``."""
    p = Path(path)
    data = yaml.safe_load(p.read_text())
    items = data.get("scenarios") if isinstance(data, dict) else None
    if not isinstance(items, list) or not items:
        raise OverrideError(f"{p}: expected a non-empty list under the key 'scenarios'")
    out: list[Scenario] = []
    for k, s in enumerate(items):
        if not isinstance(s, dict) or "name" not in s or set(s) - {"name", "description", "overrides"}:
            raise OverrideError(
                f"{p}: scenarios[{k}] must be a mapping with 'name' and optionally 'description', "
                f"'overrides' (got {s!r})"
            )
        out.append(Scenario(str(s["name"]), dict(s.get("overrides") or {}), str(s.get("description", ""))))
    names = [s.name for s in out]
    dup = sorted({n for n in names if names.count(n) > 1})
    if dup:
        raise OverrideError(f"{p}: scenario names given twice: {dup}")
    return out


def default_scenario_file(task_path: str | Path) -> Path:
    """``problems/compare/<task file stem>.yaml`` next to the task file."""
    p = Path(task_path)
    return p.parent / "compare" / f"{p.stem}.yaml"


def scenario_task(
    task_path: str | Path,
    scenario: Scenario,
    controller: str | None = None,
    seed: int | None = None,
    duration_s: float | None = None,
) -> TaskConfig:
    """The task file with the scenario's overrides (and the simulated plant with its sensor noise on, the
    controller kind, the seed and the duration) applied, validated like a task file. A schema error is a :class:`ConfigError`
    naming the scenario and the key path."""
    p = Path(task_path)
    try:
        data = yaml.safe_load(p.read_text())
    except (OSError, yaml.YAMLError) as e:
        raise ConfigError(str(p), [("", None, f"cannot read the task file: {e}")]) from None
    ov: dict[str, Any] = {**scenario.overrides, **_FIXED}
    if controller is not None:
        ov["controller.kind"] = controller
    if seed is not None:
        ov["plant.seed"] = int(seed)
    if duration_s is not None:
        ov["loop.duration_s"] = float(duration_s)
    data = apply_overrides(data, ov)
    label = f"{p} [scenario {scenario.name}]"
    task = parse_task(yaml.safe_dump(data, sort_keys=False), label, p.parent.resolve())
    if not task.model_path().is_file():
        raise task.error(("hand", "model_file"), f"model file not found: {task.model_path()}")
    return task


# --------------------------------------------------------------------------------------------------
# One run


def _diagnose(log: Mapping[str, np.ndarray], joint_range: np.ndarray) -> dict[str, Any]:
    """What the log says about the contacts: the joints' closest approach to their limits over the run,
    and for a run whose grasp failed, when and at which finger, and the state just before.

    ``first_failure`` is the first tick with a finger out of contact, below the normal-force floor or
    beyond the slip bound (time from the loop's start [s], fingers, what), and over the 0.1 s before it,
    per finger: the minimum normal force [N], the maximum friction usage ‖f_t‖/(μλ_N) (μ the
    controller's), the maximum cap angle [rad], the slip [mm]; the commanded joint targets' closest
    approach to the limits [rad] and the controller's statuses.
    """
    q = log["q"]
    out: dict[str, Any] = {}
    if q.shape[0] == 0:
        return out
    lo, hi = joint_range[:, 0], joint_range[:, 1]
    margin = np.minimum(q - lo, hi - q)
    out["min_joint_margin_rad"] = float(margin.min())
    j = int(np.unravel_index(np.argmin(margin), margin.shape)[1])
    out["closest_joint"] = str(log["joint_names"][j])
    t = log["t_s"] - log["t_s"][0]
    fn, slip = log["normal_force_n"], log["slip_m"]
    bad = (
        ~log["in_contact"]
        | (fn < float(log["min_normal_force_n_criterion"]))
        | (slip > float(log["max_slip_m_criterion"]))
    )
    rows = np.flatnonzero(bad.any(axis=1))
    if rows.size == 0:
        return out
    k = int(rows[0])
    names = [str(s) for s in log["finger_names"]]
    dt = float(log["dt_s"])
    w = slice(max(0, k - round(0.1 / dt)), k + 1)
    fingers = [names[i] for i in np.flatnonzero(bad[k])]
    what = []
    for i in np.flatnonzero(bad[k]):
        if not log["in_contact"][k, i]:
            what.append(f"{names[i]} out of contact")
        elif fn[k, i] < float(log["min_normal_force_n_criterion"]):
            what.append(f"{names[i]} normal force {fn[k, i]:.3f} N")
        else:
            what.append(f"{names[i]} slip {1e3 * slip[k, i]:.2f} mm")
    qd = log["q_des"][w]
    qmargin = np.minimum(qd - lo, hi - qd)
    status = log["qp_status"][w]
    status_names = [str(s) for s in log["qp_status_names"]]
    codes, counts = np.unique(status, return_counts=True)
    with np.errstate(invalid="ignore"):
        out["first_failure"] = {
            "t_s": float(t[k]),
            "fingers": fingers,
            "what": "; ".join(what),
            "window_s": float(t[k] - t[w.start]),
            "min_normal_force_n": np.round(np.nanmin(fn[w], axis=0), 3).tolist(),
            "max_friction_usage": np.round(
                np.nanmax(np.nan_to_num(log["friction_usage"][w]), axis=0), 3
            ).tolist(),
            "max_cap_angle_rad": np.round(np.nanmax(log["cap_angle_rad"][w], axis=0), 3).tolist(),
            "slip_mm": np.round(1e3 * slip[k], 3).tolist(),
            "min_cmd_joint_margin_rad": float(np.round(qmargin.min(), 4)),
            "cmd_joint_at_limit": str(log["joint_names"][int(np.argmin(qmargin.min(axis=0)))]),
            "qp_status": {status_names[c]: int(n) for c, n in zip(codes, counts, strict=True)},
        }
    return out


def _axis_force(log: Mapping[str, np.ndarray], task: TaskConfig) -> dict[str, Any]:
    """The force the object applies to its environment along the joint axis, a·(Σᵢ fᵢ + m g) [N], from
    the plant's contact forces (the fingers' wrench on the object; the preload, applied to the object
    by the plant, is not part of it — as in the controller's measure): its median over the last 10 % of
    the run, and the task's goal (``motion.wrench.target_n``, None when the task gives none)."""
    n = log["t_s"].shape[0]
    if n == 0 or task.object.environment.type == "free":
        return {}
    a = np.asarray(log["environment_axis"], dtype=float)
    f = log["F_con"][:, :, 3:].sum(axis=1) + task.object.mass_kg * np.array([0.0, 0.0, -9.81])
    tail = f[n - max(1, n // 10) :] @ a
    goal = task.motion.wrench.target_n if "wrench" in task.motion.model_fields_set else None
    return {"axis_force_n": float(np.median(tail)), "axis_force_goal_n": goal}


_KEEP = (
    "success",
    "grasp_maintained",
    "end_reason",
    "message",
    "failures",
    "duration_s",
    "ticks",
    "first_contact_loss_s",
    "tracking_rms_rad",
    "tracking_rms_m",
    "final_error_rad",
    "max_error_rad",
    "max_slip_m",
    "min_normal_force_n",
    "max_normal_force_n",
    "max_friction_usage",
    "max_cap_angle_rad",
    "min_sigma_min",
    "qp_status_counts",
    "qp_relaxed_ticks",
    "tick_time_us",
    "deadline_misses",
    "wall_time_s",
)


def run_one(
    task_path: str | Path,
    scenario: Scenario,
    controller: str,
    seed: int,
    duration_s: float | None = None,
    log_dir: Path | None = None,
    keep_log: str = "failures",
) -> dict[str, Any]:
    """One closed-loop run in simulation; returns its record (the summary's figures, the diagnosis).

    Built, started and run as ``qproll run`` does it (:func:`qproll.apps.build.build_run`,
    :func:`qproll.apps.run.run_and_summarize`). With ``log_dir``, the run folder (``task.yaml``,
    ``log.npz``, ``summary.json``) is kept there for ``keep_log="all"`` runs, or ``"failures"`` (grasp
    lost or not a success), or never (``"none"``).
    """
    from qproll.apps.build import build_run
    from qproll.apps.run import run_and_summarize, write_results, write_task_file

    task = scenario_task(task_path, scenario, controller, seed, duration_s)
    record: dict[str, Any] = {"scenario": scenario.name, "controller": controller, "seed": int(seed)}
    t_build = time.perf_counter()
    with build_run(task) as parts:
        _, reference = parts.start()
        record["setup_s"] = time.perf_counter() - t_build
        outcome = run_and_summarize(task, parts.plant, parts.controller, reference)
        joint_range = np.asarray(parts.plant.index.joint_range)  # the plant's (MuJoCo's) joint limits
    summary = outcome.summary
    record.update({k: summary[k] for k in _KEEP})
    record.update(_diagnose(outcome.arrays, joint_range))
    record.update(_axis_force(outcome.arrays, task))
    keep = keep_log == "all" or (keep_log == "failures" and not summary["success"])
    if log_dir is not None and keep:
        d = log_dir / f"{scenario.name}__{controller.replace('+', '_')}__s{seed}"
        write_task_file(d, task)
        write_results(d, outcome)
        record["run_dir"] = str(d)
    return record


def _run_job(args: tuple) -> dict[str, Any]:
    """Worker entry: a run, or its error as a record (one broken run must not lose the others)."""
    task_path, scenario, controller, seed, duration_s, log_dir, keep_log = args
    try:
        return run_one(task_path, scenario, controller, seed, duration_s, log_dir, keep_log)
    except Exception as e:  # recorded and counted as a failed run, with the reason
        return {
            "scenario": scenario.name,
            "controller": controller,
            "seed": int(seed),
            "success": False,
            "grasp_maintained": False,
            "end_reason": "setup_error",
            "message": f"{type(e).__name__}: {e}",
        }


# --------------------------------------------------------------------------------------------------
# The comparison


def _seed_list(seeds: int | Iterable[int]) -> list[int]:
    return list(range(seeds)) if isinstance(seeds, int) else [int(s) for s in seeds]


def compare(
    task_path: str | Path,
    controllers: Sequence[str] = CONTROLLERS,
    seeds: int | Iterable[int] = 10,
    scenarios: Sequence[Scenario] | None = None,
    duration_s: float | None = None,
    jobs: int = 1,
    log_dir: Path | None = None,
    keep_log: str = "failures",
    progress: Any = None,
) -> list[dict[str, Any]]:
    """Run every (scenario × controller × seed) closed loop in simulation; one record per run.

    Args:
        task_path: the task file.
        controllers: ``controller.kind`` values to compare.
        seeds: the sensor-noise seeds (``plant.seed``), or a count N for seeds 0…N−1.
        scenarios: default: :func:`default_scenario_file`'s scenarios.
        duration_s: run length for every run (default: each scenario's task duration).
        jobs: worker processes (runs are independent; each builds its own plant and controller).
        log_dir, keep_log: where run folders are kept, and which (see :func:`run_one`).
        progress: called with each finished record (and the number done, and the total).

    Every scenario's task is validated before any run starts, so a bad override fails at once.
    Records come back in (scenario, controller, seed) order whatever order the runs finished in.
    """
    for c in controllers:
        if c not in CONTROLLERS:
            raise OverrideError(f"unknown controller {c!r}; expected one of {', '.join(CONTROLLERS)}")
    if scenarios is None:
        scenarios = load_scenarios(default_scenario_file(task_path))
    for s in scenarios:
        scenario_task(task_path, s, controllers[0] if controllers else None, 0, duration_s)
    job_args = [
        (str(task_path), s, c, seed, duration_s, log_dir, keep_log)
        for s in scenarios
        for c in controllers
        for seed in _seed_list(seeds)
    ]
    records: list[dict[str, Any] | None] = [None] * len(job_args)
    if jobs <= 1:
        for i, a in enumerate(job_args):
            records[i] = _run_job(a)
            if progress is not None:
                progress(records[i], i + 1, len(job_args))
    else:
        # spawn: a fresh interpreter per worker (MuJoCo and the compiled assembly are not fork-safe to
        # share); the workers die with the pool.
        ctx = mp.get_context("spawn")
        with cf.ProcessPoolExecutor(max_workers=jobs, mp_context=ctx) as pool:
            futures = {pool.submit(_run_job, a): i for i, a in enumerate(job_args)}
            for done, fut in enumerate(cf.as_completed(futures), start=1):
                i = futures[fut]
                records[i] = fut.result()
                if progress is not None:
                    progress(records[i], done, len(job_args))
    return [r for r in records if r is not None]


# --------------------------------------------------------------------------------------------------
# Aggregation and reports


def _vals(records: Sequence[Mapping[str, Any]], key: str) -> list[float]:
    out = []
    for r in records:
        v = r.get(key)
        if v is not None and math.isfinite(float(v)):
            out.append(float(v))
    return out


def aggregate(records: Sequence[Mapping[str, Any]]) -> list[dict[str, Any]]:
    """Per (scenario, controller), in first-seen order, recomputed from the run records:

    runs; grasp maintained and success counts; median and max of ``tracking_rms_rad`` (over the runs
    that have one, lost grasps included: a run that ended early is judged on the ticks it ran);
    min over runs of ``min_normal_force_n``; max of ``max_slip_m`` and ``max_friction_usage``; ticks with
    a relaxed QP and with a safe hold, summed over runs, and the runs with any safe hold; median over
    runs of the median tick time [µs] and of the end-of-run axial force [N]; the end reasons counted; the seeds whose grasp failed.
    """
    groups: dict[tuple[str, str], list[Mapping[str, Any]]] = {}
    for r in records:
        groups.setdefault((r["scenario"], r["controller"]), []).append(r)
    out = []
    for (scen, ctrl), rs in groups.items():
        track = _vals(rs, "tracking_rms_rad")
        fmin = _vals(rs, "min_normal_force_n")
        slip = _vals(rs, "max_slip_m")
        usage = _vals(rs, "max_friction_usage")
        axf = _vals(rs, "axis_force_n")
        tick = [float(r["tick_time_us"]["median"]) for r in rs if (r.get("tick_time_us") or {}).get("median")]
        holds = [int((r.get("qp_status_counts") or {}).get("safe_hold", 0)) for r in rs]
        ends: dict[str, int] = {}
        for r in rs:
            ends[r["end_reason"]] = ends.get(r["end_reason"], 0) + 1
        out.append(
            {
                "scenario": scen,
                "controller": ctrl,
                "runs": len(rs),
                "grasp_maintained": sum(bool(r["grasp_maintained"]) for r in rs),
                "success": sum(bool(r["success"]) for r in rs),
                "tracking_rms_rad_median": float(np.median(track)) if track else None,
                "tracking_rms_rad_max": max(track) if track else None,
                "min_normal_force_n": min(fmin) if fmin else None,
                "max_slip_m": max(slip) if slip else None,
                "max_friction_usage": max(usage) if usage else None,
                "qp_relaxed_ticks": sum(int(r.get("qp_relaxed_ticks") or 0) for r in rs),
                "safe_hold_ticks": sum(holds),
                "runs_with_safe_hold": sum(h > 0 for h in holds),
                "tick_time_us_median": float(np.median(tick)) if tick else None,
                "axis_force_n_median": float(np.median(axf)) if axf else None,
                "axis_force_goal_n": rs[0].get("axis_force_goal_n"),
                "end_reasons": ends,
                "grasp_failed_seeds": [r["seed"] for r in rs if not r["grasp_maintained"]],
            }
        )
    return out


def _f(x: Any, scale: float = 1.0, digits: int = 3) -> str:
    return "–" if x is None else f"{x * scale:.{digits}g}"


def markdown_table(rows: Sequence[Mapping[str, Any]]) -> str:
    """The aggregate as a Markdown table (one row per scenario × controller)."""
    head = (
        "| scenario | controller | grasp kept | success | tracking RMS median / max [rad] | "
        "min λ_N [N] | max slip [mm] | max friction usage | axial force [N] (goal) | relaxed / held ticks | "
        "tick median [µs] |\n"
        "|---|---|---|---|---|---|---|---|---|---|---|\n"
    )
    lines = []
    for a in rows:
        lines.append(
            f"| {a['scenario']} | {a['controller']} | {a['grasp_maintained']}/{a['runs']} | "
            f"{a['success']}/{a['runs']} | {_f(a['tracking_rms_rad_median'])} / {_f(a['tracking_rms_rad_max'])} | "
            f"{_f(a['min_normal_force_n'])} | {_f(a['max_slip_m'], 1e3)} | {_f(a['max_friction_usage'])} | "
            f"{_f(a.get('axis_force_n_median'))} ({_f(a.get('axis_force_goal_n'))}) | "
            f"{a['qp_relaxed_ticks']} / {a['safe_hold_ticks']} | {_f(a['tick_time_us_median'], digits=4)} |"
        )
    return head + "\n".join(lines) + "\n"


def _git_state() -> dict[str, Any]:
    """The commit of the code that ran and whether the working tree differed from it."""
    git = shutil.which("git")
    if git is None:
        return {}
    repo = Path(__file__).resolve().parents[2]
    try:
        head = subprocess.run(
            [git, "-C", str(repo), "rev-parse", "HEAD"], capture_output=True, text=True, timeout=10
        ).stdout.strip()
        dirty = subprocess.run(
            [git, "-C", str(repo), "status", "--porcelain", "qproll", "sim"],
            capture_output=True,
            text=True,
            timeout=10,
        ).stdout.strip()
    except (OSError, subprocess.SubprocessError):
        return {}
    return {"commit": head, "modified_files": dirty.splitlines()}


def _scenario_md(scenarios: Sequence[Scenario]) -> str:
    lines = ["| scenario | what it stresses | overrides |", "|---|---|---|"]
    for s in scenarios:
        ov = ", ".join(f"`{k}: {json.dumps(v)}`" for k, v in s.overrides.items()) or "–"
        lines.append(f"| {s.name} | {s.description.strip()} | {ov} |")
    return "\n".join(lines) + "\n"


# --------------------------------------------------------------------------------------------------
# Command line


def add_arguments(p: argparse.ArgumentParser) -> None:
    """The options of ``qproll compare`` (for a subcommand parser)."""
    p.add_argument("task", help="task file (YAML)")
    p.add_argument(
        "--controllers",
        default=",".join(CONTROLLERS),
        help="comma-separated controller kinds (default: all three)",
    )
    p.add_argument("--seeds", type=int, default=10, help="seeds 0…N−1 per scenario and controller")
    p.add_argument("--scenarios", default=None, help="comma-separated scenario names (default: all)")
    p.add_argument(
        "--scenario-file", default=None, help="scenario YAML (default: problems/compare/<task>.yaml)"
    )
    p.add_argument("--duration", type=float, default=None, help="run length [s] (default: the task's)")
    p.add_argument("--jobs", type=int, default=1, help="worker processes (default 1)")
    p.add_argument("--out", default=None, help="output folder (default runs/compare_<time>_<task>)")
    p.add_argument(
        "--keep-logs",
        choices=("failures", "all", "none"),
        default="failures",
        help="run folders kept under OUT/runs (default: runs that did not succeed)",
    )
    p.add_argument("--quiet", action="store_true", help="no per-run progress lines")


def cmd_compare(args: argparse.Namespace) -> int:
    """Run the comparison and write ``compare.json`` and ``compare.md``; exit code 0 (2 on bad input)."""
    task_path = Path(args.task)
    controllers = [c.strip() for c in args.controllers.split(",") if c.strip()]
    scen_file = Path(args.scenario_file) if args.scenario_file else default_scenario_file(task_path)
    try:
        scenarios = load_scenarios(scen_file)
        if args.scenarios:
            wanted = [s.strip() for s in args.scenarios.split(",") if s.strip()]
            known = {s.name: s for s in scenarios}
            missing = [w for w in wanted if w not in known]
            if missing:
                raise OverrideError(f"{scen_file}: no scenario named {missing}; it has {sorted(known)}")
            scenarios = [known[w] for w in wanted]
    except (OSError, OverrideError) as e:
        print(f"qproll compare: {e}", file=sys.stderr)
        return 2
    stamp = _dt.datetime.now(_dt.timezone.utc).strftime("%Y%m%d-%H%M%S")
    out = Path(args.out) if args.out else Path("runs") / f"compare_{stamp}_{task_path.stem}"
    out.mkdir(parents=True, exist_ok=True)

    def progress(r: Mapping[str, Any], done: int, total: int) -> None:
        if args.quiet:
            return
        tr = r.get("tracking_rms_rad")
        print(
            f"[{done}/{total}] {r['scenario']} {r['controller']} seed {r['seed']}: "
            f"grasp {'kept' if r['grasp_maintained'] else 'LOST'}, "
            f"{'success' if r['success'] else 'failed'} ({r['end_reason']}), tracking RMS {_f(tr)} rad",
            file=sys.stderr,
            flush=True,
        )

    code = _git_state()  # the code as the runs start (others may change it meanwhile)
    t0 = time.perf_counter()
    try:
        records = compare(
            task_path,
            controllers,
            args.seeds,
            scenarios,
            args.duration,
            args.jobs,
            log_dir=out / "runs",
            keep_log=args.keep_logs,
            progress=progress,
        )
    except (ConfigError, OverrideError) as e:
        print(f"qproll compare: {e}", file=sys.stderr)
        return 2
    rows = aggregate(records)
    table = markdown_table(rows)
    meta = {
        "task": str(task_path),
        "scenario_file": str(scen_file),
        "controllers": controllers,
        "seeds": _seed_list(args.seeds),
        "duration_s": args.duration,
        "jobs": args.jobs,
        "date_utc": stamp,
        "wall_time_s": time.perf_counter() - t0,
        **code,
    }
    doc = {
        "meta": meta,
        "scenarios": [
            {"name": s.name, "description": s.description, "overrides": dict(s.overrides)} for s in scenarios
        ],
        "aggregate": rows,
        "runs": records,
    }
    (out / "compare.json").write_text(json.dumps(doc, indent=2, allow_nan=False, default=str) + "\n")
    md = (
        f"# Comparison: {task_path.stem}\n\n"
        f"{len(records)} runs ({len(scenarios)} scenarios × {len(controllers)} controllers × "
        f"{len(meta['seeds'])} seeds), sensor noise on, commit {meta.get('commit', '?')[:10]}"
        f"{' (with uncommitted changes)' if meta.get('modified_files') else ''}, {stamp} UTC.\n\n"
        f"{table}\n## Scenarios\n\n{_scenario_md(scenarios)}"
    )
    (out / "compare.md").write_text(md)
    print(table)
    print(f"written: {out / 'compare.json'}, {out / 'compare.md'}")
    return 0


def main(argv: Sequence[str] | None = None) -> int:
    """``python -m qproll.apps.compare TASK.yaml [--controllers a,b] [--seeds N] [--scenarios x,y] …``"""
    p = argparse.ArgumentParser(
        prog="qproll compare", description="Compare controllers on stress scenarios (simulation)."
    )
    add_arguments(p)
    return cmd_compare(p.parse_args(argv))


if __name__ == "__main__":
    sys.exit(main())
