"""Solver backends: the same QPs give the same solutions; failures become statuses, not exceptions."""

from __future__ import annotations

import numpy as np
import pytest

from qproll.control.qp.data import QPData, QPStatus
from qproll.control.qp.solvers import make_backend
from qproll.task.feasibility import solver_installed

from ..optional import QPROLL_NATIVE_SOLVERS, QPROLL_SOLVERS, solver_cases

SOLVERS = solver_cases(QPROLL_SOLVERS, solver_installed)
# Solver-specific accuracy on these small, well-conditioned problems (ADMM is looser).
TOL = {"osqp": 1e-4, "qpsolvers:osqp": 1e-4, "proxqp": 1e-5, "qpsolvers:proxqp": 1e-5}
TOL |= {"qpsolvers:clarabel": 1e-5, "qpsolvers:piqp": 1e-5}


def random_qp(rng, n=8, n_eq=2, n_in=10) -> QPData:
    qp = QPData(n, n_eq, n_in)
    L = rng.normal(size=(n, n))
    qp.H[:] = L @ L.T + 0.5 * np.eye(n)
    qp.g[:] = rng.normal(size=n)
    qp.A[:] = rng.normal(size=(n_eq, n))
    x0 = rng.normal(size=n) * 0.1  # a feasible point
    qp.b[:] = qp.A @ x0
    qp.C[:] = rng.normal(size=(n_in, n))
    Cx = qp.C @ x0
    qp.l[:] = Cx - rng.uniform(0.01, 0.5, n_in)
    qp.u[:] = Cx + rng.uniform(0.01, 0.5, n_in)
    qp.l[::3] = -np.inf
    qp.lb[:] = x0 - 0.3
    qp.ub[:] = x0 + 0.3
    qp.ub[1] = np.inf
    return qp


def reference(qp: QPData) -> np.ndarray:
    b = make_backend("daqp", tolerance=1e-12)
    r = b.solve(qp)
    assert r.status is QPStatus.OPTIMAL
    return r.x.copy()


@pytest.mark.parametrize("name", SOLVERS)
def test_backend_matches_reference_over_a_sequence(name, rng):
    """One persistent object solves a drifting sequence (updated, warm-started) like a cold reference."""
    backend = make_backend(name, time_limit_s=1.0)
    qp = random_qp(rng)
    base = qp.copy()
    for k in range(5):
        qp.g[:] = base.g + 0.05 * k * rng.normal(size=qp.n)
        qp.H[:] = base.H + 0.01 * k * np.eye(qp.n)
        qp.C[:] = base.C + 0.01 * k * rng.normal(size=base.C.shape)
        # keep x0-style feasibility: widen by the change
        qp.l[:] = base.l - 0.1 * k
        qp.u[:] = base.u + 0.1 * k
        r = backend.solve(qp)
        assert r.status is QPStatus.OPTIMAL, r.message
        x_ref = reference(qp)
        tol = TOL.get(name, 1e-6)
        np.testing.assert_allclose(r.x, x_ref, atol=tol * max(1.0, np.abs(x_ref).max()))
        eq, ineq = qp.residuals(r.x)
        assert eq < 10 * tol and ineq < 10 * tol
        assert r.solve_time_s > 0.0


@pytest.mark.parametrize("name", SOLVERS)
def test_infeasible_is_reported(name, rng):
    """Two rows that contradict each other: the status says infeasible. The native proxsuite backend
    instead stops at its iteration cap: its infeasibility thresholds are set to 1e-12, since the defaults
    flag feasible per-tick QPs."""
    qp = random_qp(rng, n_in=4)
    qp.C[1] = qp.C[0]
    qp.l[0], qp.u[0] = 1.0, 2.0
    qp.l[1], qp.u[1] = -2.0, -1.0
    r = make_backend(name, time_limit_s=1.0).solve(qp)
    assert r.status is (QPStatus.TIME_LIMIT if name == "proxqp" else QPStatus.INFEASIBLE), r.message


@pytest.mark.parametrize("name", solver_cases(QPROLL_NATIVE_SOLVERS, solver_installed))
def test_non_finite_data_is_no_solution(name, rng):
    """A NaN in the data of a working backend gives a failed status, neither a solution nor an exception:
    daqp returns a non-finite point (a solver error), proxsuite and OSQP run to their iteration caps."""
    backend = make_backend(name, time_limit_s=1.0)
    qp = random_qp(rng)
    assert backend.solve(qp).status is QPStatus.OPTIMAL
    qp.g[0] = np.nan
    r = backend.solve(qp)
    assert r.status is (QPStatus.SOLVER_ERROR if name == "daqp" else QPStatus.TIME_LIMIT), r.message


def test_to_qpsolvers_round_trip(rng):
    import qpsolvers

    qp = random_qp(rng)
    prob = qp.to_qpsolvers()
    sol = qpsolvers.solve_problem(prob, solver="daqp")
    np.testing.assert_allclose(sol.x, reference(qp), atol=1e-6)


def test_unknown_solver_name():
    with pytest.raises(ValueError, match="no solver"):
        make_backend("no-such-solver")
