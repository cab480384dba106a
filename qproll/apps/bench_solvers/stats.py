"""Aggregate the per-tick rows of one (set, solver path, mode, level) group.

Runtime aggregate (qpbenchmark's, with a shift on the scale of these problems):

.. math::
    \\mathrm{sgm}(t) = \\exp\\Big(\\frac1N \\sum_k \\log(\\max(t_k, 1\\,µs) + s)\\Big) - s, \\qquad s = 10\\,µs

where an unsuccessful tick counts as the time limit (1000 µs, the 1 kHz budget) so that failing fast is
no advantage; it is reported normalised to the best group of the same set and level (1.0 = fastest).
Median, p95 and p99 are of the measured runtimes of all ticks, successful or not.
"""

from __future__ import annotations

from collections import defaultdict
from collections.abc import Iterable, Sequence
from dataclasses import dataclass

import numpy as np

from qproll.apps.bench_solvers.runner import TickResult

__all__ = ["SHIFT_US", "TIME_LIMIT_US", "Summary", "shifted_geometric_mean", "summarise"]

SHIFT_US = 10.0
TIME_LIMIT_US = 1000.0


def shifted_geometric_mean(t: Sequence[float] | np.ndarray, shift: float = SHIFT_US) -> float:
    """exp(mean(log(t + shift))) − shift of runtimes t [µs] (each floored at 1 µs)."""
    a = np.maximum(np.asarray(t, dtype=float), 1.0)
    return float(np.exp(np.mean(np.log(a + shift))) - shift)


@dataclass
class Summary:
    """Figures of one (set, solver, api, mode, setting) group."""

    set: str
    solver: str
    api: str
    mode: str
    setting: str
    eps: float
    ticks: int
    success_rate: float
    flag_correct_rate: float
    found_rate: float
    median_us: float
    p95_us: float
    p99_us: float
    sgm_us: float
    sgm_normalised: float
    joint_rate_err_median: float
    joint_rate_err_p99: float
    joint_rate_err_max: float
    infeasible_ticks: int

    @property
    def label(self) -> str:
        return self.solver if self.api == "direct" else f"{self.api}:{self.solver}"


def _nanpct(v: np.ndarray, p: float) -> float:
    v = v[np.isfinite(v)]
    return float(np.percentile(v, p)) if v.size else np.nan


def summarise(rows: Iterable[TickResult], key_set: bool = True) -> list[Summary]:
    """One Summary per group; ``key_set=False`` pools all sets (the set column becomes "all")."""
    groups: dict[tuple, list[TickResult]] = defaultdict(list)
    for r in rows:
        groups[(r.set if key_set else "all", r.solver, r.api, r.mode, r.setting)].append(r)
    out = []
    for (set_name, solver, api, mode, setting), rs in groups.items():
        t = np.array([r.runtime_us for r in rs])
        ok = np.array([r.success for r in rs])
        err = np.array([r.joint_rate_error for r in rs])
        penalised = np.where(ok, t, np.maximum(t, TIME_LIMIT_US))
        out.append(
            Summary(
                set=set_name,
                solver=solver,
                api=api,
                mode=mode,
                setting=setting,
                eps=rs[0].eps,
                ticks=len(rs),
                success_rate=float(ok.mean()),
                flag_correct_rate=float(np.mean([r.flag_correct for r in rs])),
                found_rate=float(np.mean([r.found for r in rs])),
                median_us=float(np.median(t)),
                p95_us=float(np.percentile(t, 95)),
                p99_us=float(np.percentile(t, 99)),
                sgm_us=shifted_geometric_mean(penalised),
                sgm_normalised=np.nan,
                joint_rate_err_median=_nanpct(err, 50),
                joint_rate_err_p99=_nanpct(err, 99),
                joint_rate_err_max=_nanpct(err, 100),
                infeasible_ticks=sum(r.ref_status == "infeasible" for r in rs),
            )
        )
    best: dict[tuple[str, str], float] = {}
    for s in out:
        best[(s.set, s.setting)] = min(best.get((s.set, s.setting), np.inf), s.sgm_us)
    for s in out:
        s.sgm_normalised = s.sgm_us / best[(s.set, s.setting)]
    return out
