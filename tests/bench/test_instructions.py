"""The instruction-count replay: every replayed tick, and only those, runs inside the one
``functools.reduce`` call that callgrind is told to collect."""

from __future__ import annotations

import functools
from types import SimpleNamespace

import pytest

from qproll.apps.bench_solvers import instructions
from qproll.apps.bench_solvers.record import PROBLEMS
from qproll.control.controller import FeedforwardController, QPController

pytestmark = pytest.mark.slow  # a closed-loop recording on the simulated plant


@pytest.mark.parametrize(("kind", "cls"), [("qp", QPController), ("feedforward", FeedforwardController)])
def test_replayed_ticks_run_inside_one_reduce_call(kind, cls, monkeypatch):
    seen = {"calls": 0, "open": 0, "inside": 0, "outside": 0}
    real_reduce, real_step = functools.reduce, cls.step

    def reduce(*args):
        seen["calls"] += 1
        seen["open"] += 1
        try:
            return real_reduce(*args)
        finally:
            seen["open"] -= 1

    def step(self, obs):
        seen["inside" if seen["open"] else "outside"] += 1
        return real_step(self, obs)

    monkeypatch.setattr(instructions, "functools", SimpleNamespace(reduce=reduce))
    monkeypatch.setattr(cls, "step", step)
    assert instructions.replay(PROBLEMS / "cylinder_spin.yaml", kind, ticks=6, warmup=3) == 6
    assert seen["calls"] == 1 and seen["inside"] == 6
    # outside it: the warm-up (and, for the QP controller, the recorded closed-loop run's 6 ticks)
    assert seen["outside"] == 3 + (6 if kind == "qp" else 0)
