"""The comparison's runs: every (scenario × controller × seed) closed loop in simulation, one record
each, in worker processes when asked."""

from __future__ import annotations

import concurrent.futures as cf
import multiprocessing as mp
import time
from collections.abc import Iterable, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from qproll.apps.build import build_run
from qproll.apps.compare.diagnosis import axis_force, diagnose
from qproll.apps.compare.scenarios import (
    CONTROLLERS,
    Scenario,
    default_scenario_file,
    load_scenarios,
    scenario_task,
)
from qproll.apps.run import run_and_summarize, write_results, write_task_file
from qproll.task.overrides import OverrideError

__all__ = ["compare", "run_one", "seed_list"]

# The summary's figures a comparison record keeps.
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
    record.update(diagnose(outcome.arrays, joint_range))
    record.update(axis_force(outcome.arrays, task))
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


def seed_list(seeds: int | Iterable[int]) -> list[int]:
    """The seeds themselves, or 0…N−1 for a count N."""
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
        for seed in seed_list(seeds)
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
