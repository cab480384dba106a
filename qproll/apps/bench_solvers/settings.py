"""Named accuracy levels and each solver's settings at a level.

A level is one tolerance ε. A result is a success at that level when the solver reports success and the
primal residual, dual residual and duality gap (computed by :mod:`~qproll.apps.bench_solvers.residuals`) are
all ≤ ε. Each solver is asked for ε through its own settings (below, by the solver's own names, which
qpsolvers forwards unchanged), and relative tolerances are set to zero so that the solver stops on the
same absolute criterion the benchmark checks — as qpbenchmark does.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

__all__ = ["LEVELS", "MAX_ITER_PROXQP", "Level", "casadi_options", "qpsolvers_settings", "solver_settings"]


@dataclass(frozen=True)
class Level:
    """A named accuracy level: tolerance ``eps`` on all three residuals [row units]."""

    name: str
    eps: float


# proxsuite's defaults (10 000 outer × up to 1500 inner iterations) let an infeasible tick run for
# seconds (500 000 iterations seen: it does not flag these ticks infeasible); 200 × 50 bounds a tick to
# 10 000 and is far above what a feasible tick needs here. Every other solver keeps its own defaults.
MAX_ITER_PROXQP = 200
MAX_ITER_IN_PROXQP = 50

LEVELS: dict[str, Level] = {
    lv.name: lv for lv in (Level("low", 1e-3), Level("mid", 1e-6), Level("high", 1e-9))
}


def _with_duality_gap(eps: float) -> dict[str, Any]:
    """proxsuite and PIQP share these names: absolute tolerance ``eps`` on the residuals and on the
    duality gap, which they check only when asked to."""
    return {
        "eps_abs": eps,
        "eps_rel": 0.0,
        "check_duality_gap": True,
        "eps_duality_gap_abs": eps,
        "eps_duality_gap_rel": 0.0,
        "verbose": False,
    }


def solver_settings(solver: str, eps: float) -> dict[str, Any]:
    """Settings of ``solver`` (daqp, proxqp, osqp, piqp, clarabel, quadprog) for tolerance ``eps``."""
    if solver == "daqp":
        # eq_reduction forced on: with the default (automatic) a Model set up on the full form (singular
        # Hessian, equality rows) fell back to proximal iterations and stopped ~1e-2 rad/s off, where
        # daqp.solve on the same data is exact. dual_tol stays at its default 1e-12.
        return {"primal_tol": eps, "eq_reduction": 1}
    if solver == "proxqp":
        return {"max_iter": MAX_ITER_PROXQP, "max_iter_in": MAX_ITER_IN_PROXQP, **_with_duality_gap(eps)}
    if solver == "osqp":
        return {"eps_abs": eps, "eps_rel": 0.0, "polishing": True, "verbose": False}
    if solver == "piqp":
        return _with_duality_gap(eps)
    if solver == "clarabel":
        return {
            "tol_feas": eps,
            "tol_gap_abs": eps,
            "tol_gap_rel": 0.0,
            "presolve_enable": False,
            "verbose": False,
        }
    if solver == "quadprog":
        return {}  # no tolerance: Goldfarb–Idnani dual active set to machine precision
    raise ValueError(f"no settings known for solver {solver!r}")


def qpsolvers_settings(solver: str, eps: float) -> dict[str, Any]:
    """The settings passed through qpsolvers: :func:`solver_settings` without those its one-shot calls
    do not take (clarabel's presolve switch is only needed for ``update``, and with it off qpsolvers'
    infinite bound rows fail; proxsuite's one-shot ``solve`` has no ``max_iter_in``)."""
    drop = {"presolve_enable", "max_iter_in"}
    return {k: v for k, v in solver_settings(solver, eps).items() if k not in drop}


def casadi_options(plugin: str, eps: float) -> dict[str, Any]:
    """Options of casadi's ``conic`` plugin ``plugin`` for tolerance ``eps``."""
    base: dict[str, Any] = {"error_on_fail": False}
    if plugin == "qpoases":
        return base | {"printLevel": "none", "terminationTolerance": max(eps, 1e-14)}
    if plugin == "osqp":
        return base | {"osqp": {"eps_abs": eps, "eps_rel": 0.0, "polish": True, "verbose": False}}
    if plugin == "proxqp":  # (casadi's interface takes no max_iter_in)
        return base | {"proxqp": {"eps_abs": eps, "eps_rel": 0.0, "max_iter": MAX_ITER_PROXQP}}
    if plugin == "daqp":
        return base | {"daqp": {"primal_tol": eps}}
    if plugin == "qrqp":
        return base | {
            "max_iter": 200,
            "constr_viol_tol": eps,
            "dual_inf_tol": eps,
            "print_iter": False,
            "print_header": False,
            "print_info": False,
        }
    if plugin == "hpipm":
        # (the problem structure N/nx/nu/ng is added by the backend: one stage, all variables as states)
        return base | {
            "hpipm": {"iter_max": 200, "res_g_max": eps, "res_b_max": eps, "res_d_max": eps, "res_m_max": eps}
        }
    if plugin == "highs":
        # HiGHS never returned on some full-form ticks at 1e-9: its time limit [s] is the bound it offers
        return base | {
            "highs": {
                "primal_feasibility_tolerance": max(eps, 1e-10),
                "dual_feasibility_tolerance": max(eps, 1e-10),
                "output_flag": False,
                "time_limit": 0.1,
            }
        }
    raise ValueError(f"no options known for casadi conic plugin {plugin!r}")
