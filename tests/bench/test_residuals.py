"""The residual functions on problems whose solution and multipliers are known in closed form."""

from __future__ import annotations

import numpy as np
import pytest
import qpsolvers

from qproll.apps.bench_solvers.residuals import kkt_residuals, primal_residual


def _qp(P, q, A=None, b=None, C=None, l=None, u=None, lb=None, ub=None):
    n = len(q)
    return {
        "P": np.asarray(P, float),
        "q": np.asarray(q, float),
        "A": np.zeros((0, n)) if A is None else np.asarray(A, float),
        "b": np.zeros(0) if b is None else np.asarray(b, float),
        "C": np.zeros((0, n)) if C is None else np.asarray(C, float),
        "l": np.zeros(0) if l is None else np.asarray(l, float),
        "u": np.zeros(0) if u is None else np.asarray(u, float),
        "lb": np.full(n, -np.inf) if lb is None else np.asarray(lb, float),
        "ub": np.full(n, np.inf) if ub is None else np.asarray(ub, float),
    }


def test_projection_onto_halfplane_is_exact():
    # min |x − (1, 2)|² s.t. x1 + x2 ≤ 1  →  x* = (0, 1), z = 2 (2(x − c) + z·(1, 1) = 0)
    qp = _qp(2 * np.eye(2), [-2.0, -4.0], C=[[1.0, 1.0]], l=[-np.inf], u=[1.0])
    r = kkt_residuals(qp, np.array([0.0, 1.0]), np.zeros(0), np.array([2.0]), np.zeros(2))
    assert r.primal == 0.0 and r.dual < 1e-15 and r.gap < 1e-15


def test_each_residual_measures_its_own_violation():
    qp = _qp(2 * np.eye(2), [-2.0, -4.0], C=[[1.0, 1.0]], l=[-np.inf], u=[1.0])
    x, z = np.array([0.0, 1.0]), np.array([2.0])
    # infeasible point: r_p is the row's excess
    assert kkt_residuals(qp, x + np.array([0.25, 0.0]), np.zeros(0), z, np.zeros(2)).primal == pytest.approx(
        0.25
    )
    # wrong multiplier: r_d = |Δz|, and the gap sees u·Δz
    r = kkt_residuals(qp, x, np.zeros(0), z + 0.5, np.zeros(2))
    assert r.dual == pytest.approx(0.5) and r.gap == pytest.approx(0.5)
    # a multiplier on the lower side, which is −∞: dual infeasible even if stationarity could hold
    r = kkt_residuals(qp, x, np.zeros(0), np.array([-1.0]), np.zeros(2))
    assert r.dual >= 1.0


def test_equality_and_box_conventions():
    # min ½|x|² − x1 s.t. x1 + x2 = 2, x2 ≤ 0.25  →  x* = (1.75, 0.25) with the bound active;
    # stationarity x1 − 1 + y = 0, x2 + y + zb2 = 0 → y = −0.75, zb2 = +0.5 (upper side, positive)
    P, q = np.eye(2), np.array([-1.0, 0.0])
    x, y, zb2 = np.array([1.75, 0.25]), -0.75, 0.5
    qp = _qp(P, q, A=[[1.0, 1.0]], b=[2.0], ub=[np.inf, 0.25])
    r = kkt_residuals(qp, x, np.array([y]), np.zeros(0), np.array([0.0, zb2]))
    assert r.primal < 1e-15 and r.dual < 1e-15 and r.gap < 1e-15
    # the same multiplier pushing on the (missing) lower bound is caught
    assert kkt_residuals(qp, x, np.array([y]), np.zeros(0), np.array([0.0, -zb2])).dual > 0.5


def test_non_finite_input_is_infinite_residual():
    qp = _qp(np.eye(1), [0.0])
    r = kkt_residuals(qp, np.array([np.nan]), np.zeros(0), np.zeros(0), np.zeros(1))
    assert r.primal == r.dual == r.gap == np.inf


def test_agrees_with_qpsolvers_on_the_one_sided_form(seq3):
    """Our two-sided residuals equal qpsolvers' Solution metrics on G = [C; −C] for perturbed points."""
    rng = np.random.default_rng(0)
    for k in (1, 5, 15):
        tick, pb = seq3.tick(k), seq3.to_problem(k)
        sol = qpsolvers.solve_problem(pb, solver="quadprog")
        assert sol.found
        up, lo = np.isfinite(seq3.u[k]), np.isfinite(seq3.l[k])
        z_sign = np.zeros(seq3.n_in)
        z_sign[up] += sol.z[: up.sum()]
        z_sign[lo] -= sol.z[up.sum() :]
        for scale in (0.0, 1e-3):
            dx = scale * rng.normal(size=seq3.n)
            sol.x = sol.x + dx
            ours = kkt_residuals(tick, sol.x, sol.y, z_sign, sol.z_box)
            assert ours.primal == pytest.approx(sol.primal_residual(), rel=1e-9, abs=1e-12)
            assert ours.dual == pytest.approx(sol.dual_residual(), rel=1e-9, abs=1e-12)
            assert ours.gap == pytest.approx(sol.duality_gap(), rel=1e-9, abs=1e-9)


def test_primal_residual_ignores_infinite_sides():
    qp = _qp(np.eye(2), [0.0, 0.0], C=[[1.0, 0.0]], l=[-np.inf], u=[np.inf], lb=[-np.inf, 0.0])
    assert primal_residual(qp, np.array([1e9, 0.0])) == 0.0
    assert primal_residual(qp, np.array([0.0, -0.3])) == pytest.approx(0.3)
