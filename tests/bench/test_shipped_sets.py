"""The shipped QP sets load, are small, carry their layout and provenance, and a shortened benchmark on
the default task's set gives right answers."""

from __future__ import annotations

import numpy as np
import pytest

from qproll.apps.bench_solvers.cli import DEFAULT_SETS_DIR, default_sets
from qproll.apps.bench_solvers.qpset import load_set
from qproll.apps.bench_solvers.record import SETS
from qproll.apps.bench_solvers.runner import run_benchmark
from qproll.apps.bench_solvers.settings import LEVELS

pytestmark = pytest.mark.filterwarnings("ignore:Converted matrix")


def test_every_spec_is_shipped_and_small():
    files = {p.stem: p for p in default_sets()}
    assert set(files) == {s.name for s in SETS}
    assert sum(p.stat().st_size for p in files.values()) < 2_000_000
    assert default_sets()[0].stem == "cylinder_spin"  # the default task first (it heads the report)
    for spec in SETS:
        s = load_set(files[spec.name])
        assert len(s) == spec.ticks
        assert s.meta["task"] == spec.task and s.meta["overrides"] == spec.overrides
        assert s.joint_rate_idx.size >= 9 and np.isfinite(s.P).all()
        assert np.all(s.l <= s.u)  # rows are well-formed (relaxed ticks are infeasible, not malformed)


def test_the_stressed_set_has_active_limits_and_relaxed_ticks():
    s = load_set(DEFAULT_SETS_DIR / "cylinder_spin_limits.npz")
    assert 0 < s.flags["relaxed"].sum() < len(s) // 4


def test_short_benchmark_on_the_default_task():
    s = load_set(DEFAULT_SETS_DIR / "cylinder_spin.npz").subset(slice(0, 20))
    rows = run_benchmark([s], ["daqp", "qpsolvers:quadprog"], ["cold", "warm"], [LEVELS["high"]], repeats=1)
    assert len(rows) == 19 * 4  # 2 paths × 2 modes
    for r in rows:
        assert r.ref_status == "optimal"
        assert r.success and r.flag_correct, f"{r.solver} {r.mode} tick {r.tick}: {r.status}"
        assert r.joint_rate_error <= 1e-8
