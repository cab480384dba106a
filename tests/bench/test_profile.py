"""The tick profile on the real controller and plant: every phase is measured on every tick and none is
negative (a nested timed call counted in its outer phase as well would drive "other" below zero)."""

from __future__ import annotations

import numpy as np
import pytest

from qproll.apps.bench_solvers.profile import PHASES, profile_tick
from qproll.apps.bench_solvers.record import PROBLEMS

pytestmark = pytest.mark.slow


@pytest.mark.parametrize("kind", ["qp", "feedforward"])
def test_phases_partition_the_tick(kind):
    ticks = 30
    p = profile_tick(PROBLEMS / "cylinder_spin.yaml", ticks=ticks, warmup=60, kind=kind)
    # the baseline has no QP workspace to update
    assert set(p.phases_us) == set(PHASES) - ({"solver update"} if kind == "feedforward" else set())
    for phase, v in p.phases_us.items():
        assert v.shape == (ticks,), phase
        assert v.min() >= 0.0, f"{phase}: {v.min()} µs"
    assert p.tick_us.shape == p.step_us.shape == (ticks,)
    assert np.median(p.phases_us["solve"]) > 0.0  # the QP solve, or the baseline's Ω inversion
    if kind == "qp":
        assert np.median(p.phases_us["solver update"]) > 0.0
        assert np.median(p.phases_us["assembly"]) > 0.0
