"""``python -m qproll.bench_solvers [SET...] [options]``: the solver benchmark (same as ``qproll bench
solvers``)."""

from qproll.bench_solvers.cli import main

raise SystemExit(main())
