"""The tick profile on the real controller and plant: phases are non-negative and add up to the tick."""

from __future__ import annotations

import numpy as np
import pytest

from qproll.apps.bench_solvers.profile import PHASES, profile_tick
from qproll.apps.bench_solvers.record import PROBLEMS

pytestmark = pytest.mark.slow


@pytest.mark.parametrize("kind", ["qp", "feedforward"])
def test_phases_partition_the_tick(kind):
    p = profile_tick(PROBLEMS / "cylinder_spin.yaml", ticks=30, warmup=60, kind=kind)
    assert set(p.phases_us) <= set(PHASES)
    total = sum(p.phases_us.values())
    # read + step + write is exactly the sum of the phases (each counts its own time only); the clock
    # reads between phases cost well under a microsecond each
    np.testing.assert_allclose(total, p.tick_us, atol=1.0)
    inner = {k: v for k, v in p.phases_us.items() if k not in ("other",)}
    assert all(np.all(v >= 0.0) for v in inner.values())
    assert np.median(p.phases_us["solve"]) > 0.0  # the QP solve, or the baseline's Ω inversion
    if kind == "qp":
        assert np.median(p.phases_us["solver update"]) > 0.0
        assert np.median(p.phases_us["assembly"]) > 0.0
