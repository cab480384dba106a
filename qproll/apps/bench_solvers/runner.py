"""Run solver paths × modes × accuracy levels over QP sets and judge every tick against its reference.

Modes (docs/solver-benchmark.md):

* **cold** — a new solver object at every tick (setup + solve timed), no initial guess;
* **warm** — one persistent object, all matrices and vectors of each tick handed to it, warm-started
  from its own previous solution (update + solve timed);
* **fixed** — the same on the set's frozen-matrix twin (:meth:`QPSet.frozen_matrices`): only vectors
  change (vector update + solve timed), judged against that twin's own references.

Tick 0 is the task-start tick in every mode (the persistent setup solves it untimed), so every mode is
judged on ticks 1 … N−1. Each sequence is run ``repeats`` times (once if the first run took longer than
:data:`REPEAT_BUDGET_S`); a tick's runtime is the median over the repeats (``runtime_min_us`` keeps the
minimum); solutions are those of the first repeat (the solvers are
deterministic). The garbage collector is off while timing.

Judgement of one tick at tolerance ε (residuals computed from the data, never taken from the solver):

* reference feasible: success = solver flag ∧ r_p ≤ ε ∧ r_d ≤ ε ∧ r_g ≤ ε; the flag was right when it
  agrees with "all three residuals ≤ ε";
* reference infeasible: success = flag right = the solver did not report a solution;
* joint-rate error = ‖θ̇ − θ̇_ref‖∞ [rad/s] for a reported solution and a certified reference.
"""

from __future__ import annotations

import gc
import time
import warnings
from collections.abc import Callable, Iterable, Sequence
from dataclasses import dataclass

import numpy as np

from qproll.apps.bench_solvers.backends import Backend, RawSolution, make_backend
from qproll.apps.bench_solvers.qpset import QPSet
from qproll.apps.bench_solvers.reference import Reference, RefStatus, reference_solutions
from qproll.apps.bench_solvers.residuals import kkt_residuals
from qproll.apps.bench_solvers.settings import Level

__all__ = ["COLUMNS", "REPEAT_BUDGET_S", "TickResult", "run_benchmark"]

REPEAT_BUDGET_S = 20.0  # a sequence whose first run took longer than this is not repeated


@dataclass
class TickResult:
    """One row of results.csv: one tick × solver path × mode × accuracy level."""

    set: str
    tick: int
    solver: str
    api: str
    mode: str
    setting: str
    eps: float
    ref_status: str
    found: bool
    status: str
    primal_residual: float
    dual_residual: float
    duality_gap: float
    success: bool
    flag_correct: bool
    joint_rate_error: float
    iterations: int
    runtime_us: float
    runtime_min_us: float
    n_var: int
    n_eq: int
    n_in: int


COLUMNS = tuple(TickResult.__dataclass_fields__)


def _judge(qps: QPSet, k: int, ref: Reference, sol: RawSolution, eps: float) -> dict:
    """The judged fields of one tick (see the module docstring)."""
    if ref.status is RefStatus.INFEASIBLE:
        res = kkt_residuals(qps.tick(k), sol.x, sol.y, sol.z, sol.z_box) if sol.found else None
        return {
            "primal_residual": res.primal if res else np.nan,
            "dual_residual": res.dual if res else np.nan,
            "duality_gap": res.gap if res else np.nan,
            "success": not sol.found,
            "flag_correct": not sol.found,
            "joint_rate_error": np.nan,
        }
    res = kkt_residuals(qps.tick(k), sol.x, sol.y, sol.z, sol.z_box)
    ok = res.within(eps)
    jr = qps.joint_rate_idx
    err = (
        float(np.max(np.abs(sol.x[jr] - ref.x[jr]), initial=0.0))
        if sol.found and ref.status is RefStatus.OPTIMAL and np.all(np.isfinite(sol.x))
        else np.nan
    )
    return {
        "primal_residual": res.primal,
        "dual_residual": res.dual,
        "duality_gap": res.gap,
        "success": bool(sol.found and ok),
        "flag_correct": bool(sol.found == ok),
        "joint_rate_error": err,
    }


def _try_setup(b: Backend) -> None:
    """The persistent setup on tick 0 (not timed). If the solver refuses tick 0 (e.g. quadprog on a
    singular Hessian), the path still runs: its timed calls then fail tick by tick, as they would in the
    loop, instead of the path vanishing from the results."""
    try:
        b.read(b.setup(0))
    except Exception:  # the solver's own refusal; each timed call reports its own failure
        pass


def _time_sequence(b: Backend, mode: str, N: int, repeats: int) -> tuple[np.ndarray, list[RawSolution]]:
    """Runtimes [µs] (repeats, N) and the first repeat's solutions of ``mode`` on ticks 1 … N−1."""
    call: Callable[[int], object] = getattr(b, mode)
    times = np.full((repeats, N), np.nan)
    sols: list[RawSolution] = [b.failed("not run")] * N
    clock = time.perf_counter_ns
    gc_was = gc.isenabled()
    gc.disable()
    try:
        with warnings.catch_warnings():  # qpsolvers warns at every dense→sparse conversion and failed solve
            warnings.simplefilter("ignore")
            t_seq = time.perf_counter()
            for rep in range(repeats):
                if rep and time.perf_counter() - t_seq > REPEAT_BUDGET_S:
                    break  # a slow path is timed once: its per-tick runtimes come from fewer repeats
                if mode != "cold":
                    _try_setup(b)
                for k in range(1, N):
                    t0 = clock()
                    try:
                        out = call(k)
                        t1 = clock()
                        sol = b.read(out)
                    except Exception as e:  # a solver raising is a failed tick, not a failed benchmark
                        t1 = clock()
                        sol = b.failed(f"raised {type(e).__name__}: {e}"[:120])
                        if mode != "cold":
                            # recover, as a controller would (not timed): a fresh object on the task-start
                            # tick; the next call hands it that tick's data as usual
                            _try_setup(b)
                    times[rep, k] = (t1 - t0) * 1e-3
                    if rep == 0:
                        sols[k] = sol
    finally:
        if gc_was:
            gc.enable()
    return times, sols


def run_benchmark(
    sets: Sequence[QPSet],
    labels: Iterable[str],
    modes: Iterable[str],
    levels: Iterable[Level],
    repeats: int = 3,
    log: Callable[[str], None] | None = None,
) -> list[TickResult]:
    """Every (set, solver path, mode, level) combination the path supports; one row per judged tick."""
    labels, modes, levels = list(labels), list(modes), list(levels)
    rows: list[TickResult] = []
    for qps in sets:
        N = len(qps)
        twins = {"cold": qps, "warm": qps, "fixed": qps.frozen_matrices(0) if "fixed" in modes else qps}
        refs = {"cold": reference_solutions(qps)}
        refs["warm"] = refs["cold"]
        if "fixed" in modes:
            refs["fixed"] = reference_solutions(twins["fixed"])
        for label in labels:
            for lv in levels:
                for mode in modes:
                    data = twins[mode]
                    try:
                        b = make_backend(label, data, lv.eps)
                    except Exception as e:
                        if log:
                            log(f"  {label}: not available ({type(e).__name__}: {str(e)[-160:]})")
                        break
                    if mode not in b.modes:
                        continue
                    t_start = time.perf_counter()
                    try:
                        times, sols = _time_sequence(b, mode, N, repeats)
                    except Exception as e:  # the persistent setup itself raised: the path cannot run
                        if log:
                            log(f"  {b.label} {mode}: setup raised {type(e).__name__}: {str(e)[-160:]}")
                        continue
                    for k in range(1, N):
                        sol, ref = sols[k], refs[mode][k]
                        rows.append(
                            TickResult(
                                set=qps.name,
                                tick=k,
                                solver=b.solver,
                                api=b.api,
                                mode=mode,
                                setting=lv.name,
                                eps=lv.eps,
                                ref_status=ref.status.value,
                                found=bool(sol.found),
                                status=sol.status,
                                iterations=sol.iterations,
                                runtime_us=float(np.nanmedian(times[:, k])),
                                runtime_min_us=float(np.nanmin(times[:, k])),
                                n_var=qps.n,
                                n_eq=qps.n_eq,
                                n_in=qps.n_in,
                                **_judge(data, k, ref, sol, lv.eps),
                            )
                        )
                    if log:
                        log(
                            f"  {qps.name} {b.label:20s} {mode:5s} {lv.name:4s} {time.perf_counter() - t_start:6.2f} s"
                        )
    return rows
