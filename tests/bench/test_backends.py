"""Every solver path returns answers the benchmark reads correctly, and no reported success is wrong.

One run of the runner per path (cold and warm, 19 ticks, one repeat) at the mid level (ε = 1e-6):

* multipliers, mapped back to the signed two-sided convention, match the reference's (a wrong sign or
  row order in an adapter would show here, not only as a low success rate);
* a tick the solver reports solved *and* the benchmark judges a success has joint rates within 1e-2
  rad/s of the reference — a generous bound: it catches wrong answers, not inaccuracy;
* on the infeasible tick, the direct APIs and quadprog do not report success.
"""

from __future__ import annotations

import numpy as np
import pytest

from qproll.apps.bench_solvers.backends import CASADI_PLUGINS, DIRECT, QPSOLVERS, available, make_backend
from qproll.apps.bench_solvers.reference import RefStatus, reference_solutions
from qproll.apps.bench_solvers.runner import run_benchmark
from qproll.apps.bench_solvers.settings import LEVELS

from ..optional import solver_cases
from .conftest import SEQ3_FEASIBLE_TICKS, SEQ3_INFEASIBLE_TICKS

# qpsolvers warns at each dense→sparse conversion, failed solve and osqp call; none is a result
pytestmark = pytest.mark.filterwarnings(
    "ignore:Converted matrix",
    "ignore:Clarabel",
    "ignore:OSQP exited",
    "ignore:The default value of raise_error",
)

# Every path the benchmark knows but casadi's HPIPM and HiGHS, which meet ε = 1e-6 on few of these ticks
# or none (14 and 0 of 36): the checks would have little or nothing to judge.
LABELS = [
    *DIRECT,
    *(f"qpsolvers:{s}" for s in QPSOLVERS),
    *(f"casadi:{p}" for p in CASADI_PLUGINS if p not in ("hpipm", "highs")),
]
PATHS = solver_cases(LABELS, set(available()).__contains__)
TRUSTED_ON_INFEASIBLE = ("daqp", "proxqp", "piqp", "clarabel", "qpsolvers:quadprog", "qpsolvers:daqp")


@pytest.fixture(scope="module")
def refs(seq4):
    return reference_solutions(seq4)


@pytest.mark.parametrize("label", PATHS)
def test_multipliers_match_reference(label, seq4, refs):
    b = make_backend(label, seq4, 1e-6)
    checked = 0
    for k in range(1, len(seq4)):
        sol = b.read(b.cold(k))
        ref = refs[k]
        if not sol.found or ref.status is not RefStatus.OPTIMAL:
            continue
        scale = 1.0 + max(np.abs(ref.y).max(), np.abs(ref.z).max(initial=0), np.abs(ref.z_box).max())
        for name, got, want in (("y", sol.y, ref.y), ("z", sol.z, ref.z), ("z_box", sol.z_box, ref.z_box)):
            assert np.abs(got - want).max(initial=0.0) <= 1e-3 * scale, f"{label} tick {k}: {name}"
        checked += 1
    assert checked >= 10, f"{label} solved only {checked} ticks at ε = 1e-6"


@pytest.mark.parametrize("label", PATHS)
def test_reported_successes_are_right(label, seq3):
    rows = run_benchmark([seq3], [label], ["cold", "warm"], [LEVELS["mid"]], repeats=1)
    feasible = [r for r in rows if r.ref_status == "optimal"]
    infeasible = [r for r in rows if r.ref_status == "infeasible"]
    assert (len(feasible), len(infeasible)) == (
        2 * SEQ3_FEASIBLE_TICKS,
        2 * SEQ3_INFEASIBLE_TICKS,
    )  # two modes
    successes = [r for r in feasible if r.success]
    # measured: every path succeeds on all 36, native proxqp on 34
    assert len(successes) >= 0.9 * len(feasible), f"{label}: {len(successes)} successes of {len(feasible)}"
    for r in successes:
        assert r.joint_rate_error <= 1e-2, f"{label} {r.mode} tick {r.tick}: θ̇ off by {r.joint_rate_error}"
        assert max(r.primal_residual, r.dual_residual, r.duality_gap) <= r.eps
    if label in TRUSTED_ON_INFEASIBLE:
        (cold,) = [r for r in infeasible if r.mode == "cold"]
        assert not cold.found, f"{label} reported a solution of an infeasible tick"


def test_fixed_mode_is_judged_on_frozen_matrices(seq3):
    rows = run_benchmark([seq3], ["daqp"], ["fixed"], [LEVELS["high"]], repeats=1)
    feasible = [r for r in rows if r.ref_status == "optimal"]
    assert len(feasible) == SEQ3_FEASIBLE_TICKS
    # daqp is exact on these problems: every feasible tick of the frozen twin is a success, to 1e-9
    assert all(r.success and r.joint_rate_error <= 1e-9 for r in feasible)
