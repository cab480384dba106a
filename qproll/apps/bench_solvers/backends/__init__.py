"""Solver paths by label: ``daqp`` (direct API), ``qpsolvers:daqp``, ``casadi:qpoases`` …

:func:`make_backend` builds one for a set and a tolerance; :func:`available` lists the labels whose
solver is installed here.
"""

from __future__ import annotations

from qproll.apps.bench_solvers.backends.base import MODES, Backend, RawSolution
from qproll.apps.bench_solvers.backends.direct import (
    ClarabelBackend,
    DaqpBackend,
    OsqpBackend,
    PiqpBackend,
    ProxqpBackend,
)
from qproll.apps.bench_solvers.backends.portable import CasadiBackend, QpsolversBackend
from qproll.apps.bench_solvers.qpset import QPSet

__all__ = [
    "CASADI_PLUGINS",
    "DIRECT",
    "MODES",
    "QPSOLVERS",
    "Backend",
    "RawSolution",
    "available",
    "make_backend",
]

DIRECT: dict[str, type[Backend]] = {
    "daqp": DaqpBackend,
    "proxqp": ProxqpBackend,
    "osqp": OsqpBackend,
    "piqp": PiqpBackend,
    "clarabel": ClarabelBackend,
}
QPSOLVERS = ("daqp", "proxqp", "osqp", "quadprog", "piqp", "clarabel")
CASADI_PLUGINS = ("qpoases", "osqp", "proxqp", "daqp", "qrqp", "hpipm", "highs")


def make_backend(label: str, qps: QPSet, eps: float) -> Backend:
    """The backend for ``label`` on ``qps`` at tolerance ``eps``."""
    api, _, name = label.rpartition(":")
    if api == "":
        if label not in DIRECT:
            raise ValueError(
                f"no direct API for {label!r} (quadprog is qpsolvers:quadprog); known: {sorted(DIRECT)}"
            )
        return DIRECT[label](qps, eps)
    if api == "qpsolvers":
        return QpsolversBackend(qps, eps, name)
    if api == "casadi":
        return CasadiBackend(qps, eps, name)
    raise ValueError(f"unknown solver path {api!r} in {label!r} (use '', 'qpsolvers:' or 'casadi:')")


def available() -> list[str]:
    """Every label whose solver imports here: direct APIs, qpsolvers names, casadi plugins that load."""
    import importlib

    out = []
    for name in DIRECT:
        module = {"proxqp": "proxsuite"}.get(name, name)
        try:
            importlib.import_module(module)
            out.append(name)
        except ImportError:
            pass
    try:
        import qpsolvers

        out += [f"qpsolvers:{s}" for s in QPSOLVERS if s in qpsolvers.available_solvers]
    except ImportError:
        pass
    try:
        import casadi

        out += [f"casadi:{p}" for p in CASADI_PLUGINS if casadi.has_conic(p)]
    except ImportError:
        pass
    return out
