"""References are certified by their residuals, agree with an independent exact solver, and detect
infeasible ticks."""

from __future__ import annotations

import numpy as np
import qpsolvers

from qproll.apps.bench_solvers.reference import CERTIFY_EPS, RefStatus, infeasibility, solve_reference


def test_references_certified_and_match_quadprog(seq3):
    for k in range(0, len(seq3), 3):
        if seq3.flags["infeasible"][k]:
            continue
        ref = solve_reference(seq3.tick(k))
        assert ref.status is RefStatus.OPTIMAL
        assert ref.residuals.worst() <= CERTIFY_EPS
        # quadprog (dual active set, no tolerance) as an independent check of the primal point
        sol = qpsolvers.solve_problem(seq3.to_problem(k), solver="quadprog")
        np.testing.assert_allclose(ref.x, sol.x, atol=1e-8)


def test_active_rows_are_found(seq4):
    """The 4-finger sequence has ticks with active friction rows; the reference multipliers show them."""
    active = [np.flatnonzero(np.abs(solve_reference(seq4.tick(k)).z) > 1e-9).size for k in range(len(seq4))]
    assert max(active) >= 1


def test_infeasible_tick_is_detected(seq3):
    ref = solve_reference(seq3.tick(10))
    assert ref.status is RefStatus.INFEASIBLE
    # the normal-force band was made empty by 0.5 N: the feasibility LP must need a relaxation of at
    # least part of it (the row is Δt n·ḟ ∈ [f_min − λ, f_max − λ], relaxation shared by both sides)
    assert ref.infeasibility > 0.1
    assert infeasibility(seq3.tick(9)) < 1e-9
