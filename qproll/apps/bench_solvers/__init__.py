"""Benchmark of QP solvers on the QPs qproll's controller actually solves (docs/solver-benchmark.md).

* :mod:`.qpset` — the QP-set format: :class:`QPSet`, :func:`load_set`, :func:`save_set`,
  :class:`QPSetRecorder` (what the controller's ``record_qp`` hook writes);
* :mod:`.synthetic` — structured synthetic sequences; :mod:`.reference` — certified references;
* :mod:`.residuals` — primal/dual residual and duality gap from the KKT conditions;
* :mod:`.backends` — solver paths (direct APIs, qpsolvers, casadi conic) in modes cold/warm/fixed;
* :mod:`.runner`, :mod:`.stats`, :mod:`.report` — timing and judging, aggregates, results.csv/report.md;
* :mod:`.cli` — :func:`main`, the ``qproll bench solvers`` command; :mod:`.record` — regenerating the
  shipped sets; :mod:`.profile` — one controller tick split by phase; :mod:`.instructions` — its
  instruction count under callgrind.
"""

from __future__ import annotations

from qproll.apps.bench_solvers.cli import main
from qproll.apps.bench_solvers.qpset import QPSet, QPSetRecorder, load_set, save_set

__all__ = ["QPSet", "QPSetRecorder", "load_set", "main", "save_set"]
