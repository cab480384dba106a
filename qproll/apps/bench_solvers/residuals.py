"""Optimality conditions of one QP at a candidate primal-dual point, computed here from the data.

For the two-sided form of :mod:`qproll.apps.bench_solvers.qpset` with multipliers y (equalities), z (rows of
C) and z_box (bounds), each signed: positive when the upper side is active, negative for the lower side,

.. math::
    L(x, y, z, z_{box}) = \\tfrac12 x^T P x + q^T x + y^T (A x - b) + z_+^T (C x - u) + z_-^T (l - C x)
        + z_{box,+}^T (x - ub) + z_{box,-}^T (lb - x)

with z₊ = max(z, 0), z₋ = max(−z, 0). The three residuals follow qpsolvers/qpbenchmark (the same numbers
as for the one-sided form G = [C; −C]):

* primal residual r_p = max(‖Ax − b‖∞, ‖(Cx − u)₊‖∞, ‖(l − Cx)₊‖∞, ‖(x − ub)₊‖∞, ‖(lb − x)₊‖∞),
* dual residual r_d = ‖Px + q + Aᵀy + Cᵀz + z_box‖∞, and also the size of any multiplier pushing on a
  side that does not exist (z₊ on u = +∞, z₋ on l = −∞), which a one-sided form would see as z < 0,
* duality gap r_g = |xᵀPx + qᵀx + bᵀy + uᵀz₊ − lᵀz₋ + ubᵀz_box,₊ − lbᵀz_box,₋| (infinite sides
  skipped: their multipliers are zero at any dual-feasible point).

All three are absolute, in the units of the rows (mixed: rad/s, N/s, ...), as in qpbenchmark.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

__all__ = ["Residuals", "kkt_residuals", "primal_residual"]


@dataclass(frozen=True)
class Residuals:
    """Primal residual, dual residual and duality gap (see the module docstring)."""

    primal: float
    dual: float
    gap: float

    def within(self, eps: float) -> bool:
        """True when all three are ≤ eps."""
        return self.primal <= eps and self.dual <= eps and self.gap <= eps

    def worst(self) -> float:
        return max(self.primal, self.dual, self.gap)


def _pos(v: np.ndarray) -> float:
    return float(np.max(v, initial=0.0))


def primal_residual(qp: dict[str, np.ndarray], x: np.ndarray) -> float:
    """r_p of x for the tick arrays ``qp`` (keys P, q, A, b, C, l, u, lb, ub)."""
    Cx = qp["C"] @ x
    with np.errstate(invalid="ignore"):
        return max(
            float(np.max(np.abs(qp["A"] @ x - qp["b"]), initial=0.0)),
            _pos(Cx - qp["u"]),
            _pos(qp["l"] - Cx),
            _pos(x - qp["ub"]),
            _pos(qp["lb"] - x),
        )


def _side_terms(z: np.ndarray, lo: np.ndarray, hi: np.ndarray) -> tuple[float, float]:
    """(Σ hi·z₊ − Σ lo·z₋ over finite sides, worst multiplier on a missing side)."""
    zp, zm = np.maximum(z, 0.0), np.maximum(-z, 0.0)
    fin_hi, fin_lo = np.isfinite(hi), np.isfinite(lo)
    term = float(hi[fin_hi] @ zp[fin_hi] - lo[fin_lo] @ zm[fin_lo])
    bad = max(float(np.max(zp[~fin_hi], initial=0.0)), float(np.max(zm[~fin_lo], initial=0.0)))
    return term, bad


def kkt_residuals(
    qp: dict[str, np.ndarray], x: np.ndarray, y: np.ndarray, z: np.ndarray, z_box: np.ndarray
) -> Residuals:
    """Residuals of (x, y, z, z_box) for the tick arrays ``qp``; non-finite input gives inf."""
    if not (
        np.all(np.isfinite(x))
        and np.all(np.isfinite(y))
        and np.all(np.isfinite(z))
        and np.all(np.isfinite(z_box))
    ):
        return Residuals(np.inf, np.inf, np.inf)
    P, q = qp["P"], qp["q"]
    Px = P @ x
    stat = Px + q + qp["A"].T @ y + qp["C"].T @ z + z_box
    t_rows, bad_rows = _side_terms(z, qp["l"], qp["u"])
    t_box, bad_box = _side_terms(z_box, qp["lb"], qp["ub"])
    dual = max(float(np.max(np.abs(stat), initial=0.0)), bad_rows, bad_box)
    gap = abs(float(x @ Px + q @ x + qp["b"] @ y) + t_rows + t_box)
    return Residuals(primal_residual(qp, x), dual, gap)
