"""Window choice and task variants of the set regeneration; the controller's recording format."""

from __future__ import annotations

import numpy as np

from qproll.apps.bench_solvers.qpset import load_set
from qproll.apps.bench_solvers.record import PROBLEMS, SETS, pick_window, spec_task
from qproll.task.loading import load_task


def test_window_has_the_most_interesting_ticks():
    score = np.zeros(100)
    score[[3, 60, 61, 62, 90]] = 1.0
    assert pick_window(score, 10, skip=5) == 53  # 60–62 is the densest 10-tick window; earliest start
    assert pick_window(np.zeros(100), 10, skip=5) == 5  # nothing scores: start after the settling ticks
    assert pick_window(np.ones(8), 10, skip=5) == 0  # shorter than a window: everything


def test_variant_applies_overrides_and_keeps_the_model():
    spec = next(s for s in SETS if s.overrides)
    task = spec_task(spec)
    assert task.hand.joint_limits.max_acceleration_rad_s2 == 5.0
    assert task.controller.normal_force.min_n == 1.37
    assert task.run_duration_s() == spec.duration_s
    assert task.model_path().is_file()  # relative to the shipped task's folder
    plain = load_task(PROBLEMS / spec.task)
    assert plain.hand.joint_limits.max_acceleration_rad_s2 != 5.0  # the variant differs from the file


def test_reads_the_controllers_recording(tmp_path):
    """The npz written by the controller's record_qp hook (stacked H, g, C, …, layout, status)."""
    N, n, m = 5, 3, 4
    rng = np.random.default_rng(0)
    H = np.stack([np.eye(n) * (1 + k) for k in range(N)])
    status = np.array(["optimal", "relaxed", "optimal", "optimal", "relaxed"])
    np.savez_compressed(
        tmp_path / "rec.npz",
        H=H,
        g=rng.normal(size=(N, n)),
        A=np.zeros((N, 0, n)),
        b=np.zeros((N, 0)),
        C=rng.normal(size=(N, m, n)),
        l=np.full((N, m), -1.0),
        u=np.full((N, m), 1.0),
        lb=np.full((N, n), -2.0),
        ub=np.full((N, n), 2.0),
        x=np.zeros((N, n)),
        x_prev=np.zeros((N, n)),
        status=status,
        layout_variables_names=np.array(["dtheta"]),
        layout_variables_ranges=np.array([[0, n]]),
        row_names=np.array([f"r{i}" for i in range(m)]),
        soft_rows=np.arange(m),
    )
    s = load_set(tmp_path / "rec.npz", name="rec")
    assert len(s) == N and s.var_names == ("dtheta[0]", "dtheta[1]", "dtheta[2]")
    np.testing.assert_array_equal(s.joint_rate_idx, [0, 1, 2])
    np.testing.assert_array_equal(s.flags["relaxed"], status == "relaxed")
    np.testing.assert_array_equal(s.P, H)
