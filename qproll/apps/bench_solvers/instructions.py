"""Instructions per controller tick, counted by callgrind: a figure the machine's load does not move.

Wall and CPU times on a shared machine move by 2× from one run to the next; the number of instructions a
tick executes does not. :func:`replay` records a closed-loop run of the task (QP controller, default
solver, simulated plant, as ``qproll bench tick`` does), warms the chosen controller up, resets it and
replays the recorded observations inside one call of the C function ``functools.reduce``, so that

    valgrind --tool=callgrind --collect-atstart=no --toggle-collect=functools_reduce \\
        python -m qproll.apps.bench_solvers.instructions TASK.yaml --controller qp

counts the replayed ticks and nothing else (imports, the recording, the warm-up and the plant run outside
it); the total divided by ``--ticks`` is the instructions per tick. Instruction counts are not times
(a cache miss costs more than an add), so they complement the timed benchmark, they do not replace it.
"""

from __future__ import annotations

import functools
from functools import partial
from pathlib import Path

__all__ = ["main", "replay"]


def replay(task_path: str | Path, controller: str = "qp", ticks: int = 300, warmup: int = 100) -> int:
    """Replay ``ticks`` recorded observations through the controller (``"qp"``: daqp; ``"feedforward"``:
    the Ω-inversion baseline) inside one ``functools.reduce`` call, after ``warmup`` ticks and a reset;
    returns the number of ticks replayed."""
    from qproll.apps.bench_tick import record_observations
    from qproll.apps.build import build_controller
    from qproll.control.controller import FeedforwardController, QPController
    from qproll.task.loading import load_task

    task = load_task(task_path)
    observations, names = record_observations(task, max(ticks, warmup))
    make = {
        "qp": partial(QPController, solver="daqp"),
        "feedforward": partial(FeedforwardController, feedback=False),
    }[controller]
    c = build_controller(task, names, make)[1]
    c.reset(observations[0])
    for obs in observations[1 : warmup + 1]:
        c.step(obs)
    c.reset(observations[0])
    # the counted region: every tick runs inside this one C call
    return functools.reduce(lambda n, obs: (c.step(obs), n + 1)[1], observations[1 : ticks + 1], 0)


def main(argv: list[str] | None = None) -> int:
    """``python -m qproll.apps.bench_solvers.instructions TASK.yaml [--controller qp|feedforward]``."""
    import argparse

    ap = argparse.ArgumentParser(prog="python -m qproll.apps.bench_solvers.instructions", description=__doc__)
    ap.add_argument("task")
    ap.add_argument("--controller", choices=("qp", "feedforward"), default="qp")
    ap.add_argument("--ticks", type=int, default=300)
    ap.add_argument("--warmup", type=int, default=100)
    args = ap.parse_args(argv)
    n = replay(args.task, args.controller, args.ticks, args.warmup)
    print(f"{n} ticks replayed; callgrind's total / {n} = instructions per tick")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
