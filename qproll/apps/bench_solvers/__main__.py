"""``python -m qproll.apps.bench_solvers [SET...] [options]``: the solver benchmark (same as ``qproll bench
solvers``)."""

from qproll.apps.bench_solvers.cli import main

raise SystemExit(main())
