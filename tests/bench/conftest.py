"""Shared fixtures of the solver-benchmark tests: small synthetic sequences, built once per session."""

from __future__ import annotations

import pytest

from qproll.apps.bench_solvers.qpset import QPSet
from qproll.apps.bench_solvers.synthetic import synthetic_sequence

# seq3's ticks the benchmark judges (1–19: tick 0 is the untimed setup), of which tick 10 is infeasible
SEQ3_FEASIBLE_TICKS, SEQ3_INFEASIBLE_TICKS = 18, 1


@pytest.fixture(scope="session")
def seq3() -> QPSet:
    """20 ticks, 3 fingers (51 variables, 42 equalities, 18 two-sided rows), tick 10 infeasible."""
    return synthetic_sequence(20, 3, seed=4, infeasible_ticks=(10,), with_x_prev=False)


@pytest.fixture(scope="session")
def seq4() -> QPSet:
    """20 ticks, 4 fingers, with active friction rows (seed 1 around t = 0.1 s)."""
    return synthetic_sequence(20, 4, seed=1, with_x_prev=True).subset(slice(0, 20))
