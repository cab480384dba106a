"""pytest-benchmark entries: a shortened benchmark that fails only on wrong answers, never on speed.

With ``--benchmark-disable`` (the project default) each runs once; ``pytest tests/bench
--benchmark-enable`` records timings for comparison between runs.
"""

from __future__ import annotations

from qproll.apps.bench_solvers.runner import run_benchmark
from qproll.apps.bench_solvers.settings import LEVELS

from .conftest import SEQ3_FEASIBLE_TICKS, SEQ3_INFEASIBLE_TICKS


def test_daqp_warm_sequence(benchmark, seq3):
    rows = benchmark(run_benchmark, [seq3], ["daqp"], ["warm"], [LEVELS["high"]], 1)
    assert len(rows) == SEQ3_FEASIBLE_TICKS + SEQ3_INFEASIBLE_TICKS
    feasible = [r for r in rows if r.ref_status == "optimal"]
    assert len(feasible) == SEQ3_FEASIBLE_TICKS
    assert all(r.success and r.joint_rate_error <= 1e-9 for r in feasible)
    assert all(r.flag_correct for r in rows)


def test_proxqp_fixed_sequence(benchmark, seq3):
    rows = benchmark(run_benchmark, [seq3], ["proxqp"], ["fixed"], [LEVELS["mid"]], 1)
    successes = [r for r in rows if r.success and r.ref_status == "optimal"]
    # measured: 13 of the 18 feasible ticks meet ε = 1e-6 on the frozen matrices
    assert len(successes) >= SEQ3_FEASIBLE_TICKS // 2
    assert all(r.joint_rate_error <= 1e-2 for r in successes)
