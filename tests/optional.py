"""Optional tools of the test suite: a test that needs one which is not installed is a reported skip that
names what is missing; anything else that goes wrong with the tool present is a failure."""

from __future__ import annotations

from collections.abc import Callable

import pytest

from qproll._codegen_cache import find_compiler
from qproll.control.qp.solvers import available_solvers
from qproll.task.schema import KNOWN_SOLVERS

__all__ = ["QPROLL_NATIVE_SOLVERS", "QPROLL_SOLVERS", "needs_compiler", "solver_cases"]

needs_compiler = pytest.mark.skipif(
    find_compiler() is None, reason="no C compiler (none of $CC, gcc, cc, clang): nothing can be compiled"
)

# Every solver name the controller takes: its own persistent backends, and each solver it knows through
# qpsolvers (installed or not).
QPROLL_NATIVE_SOLVERS = [s for s in available_solvers() if not s.startswith("qpsolvers:")]
QPROLL_SOLVERS = [*QPROLL_NATIVE_SOLVERS, *(f"qpsolvers:{s}" for s in KNOWN_SOLVERS)]

# The Python module each QP solver is imported from (qpsolvers imports the same), where it is not the
# solver's own name.
_MODULE = {
    "proxqp": "proxsuite",
    "gurobi": "gurobipy",
    "highs": "highspy",
    "hpipm": "hpipm_python",
    "qpswift": "qpSWIFT",
}


def _missing(label: str) -> str:
    """Why the solver path ``label`` (``name``, ``qpsolvers:name`` or ``casadi:name``) is not available."""
    api, _, name = label.rpartition(":")
    if api == "casadi":
        return f"{label}: casadi's conic plugin {name!r} does not load"
    return f"{label}: the package {_MODULE.get(name, name)!r} is not installed"


def solver_cases(labels: list[str], installed: Callable[[str], bool]) -> list:
    """One test parameter per solver path in ``labels``; those not ``installed`` skip, naming the missing
    package."""
    return [
        pytest.param(label, marks=pytest.mark.skipif(not installed(label), reason=_missing(label)))
        for label in labels
    ]
