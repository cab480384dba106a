"""The QP-set format: round trips, qpsolvers compatibility, two-sided row recovery, the recorder."""

from __future__ import annotations

import numpy as np
import pytest
import qpsolvers

from qproll.apps.bench_solvers.qpset import QPSetRecorder, load_set, save_set

_ARRAYS = ("P", "q", "A", "b", "C", "l", "u", "lb", "ub", "x_prev", "t_s")


def _same(a, b):
    for key in _ARRAYS:
        np.testing.assert_array_equal(getattr(a, key), getattr(b, key), err_msg=key)
    assert a.var_names == b.var_names and a.eq_names == b.eq_names and a.ineq_names == b.ineq_names
    np.testing.assert_array_equal(a.joint_rate_idx, b.joint_rate_idx)
    assert set(a.flags) == set(b.flags)
    for k in a.flags:
        np.testing.assert_array_equal(a.flags[k], b.flags[k])


def test_npz_round_trip_is_exact(seq3, tmp_path):
    s = seq3.subset(slice(0, 8))
    s.x_prev[3] = np.arange(s.n, dtype=float)  # NaN rows and a real row must both survive
    back = load_set(save_set(s, tmp_path / "s.npz"))
    _same(s, back)
    assert back.name == s.name and back.meta["fingers"] == 3


def test_npz_stores_constant_parts_once(seq3, tmp_path):
    s = seq3.subset(slice(0, 8))
    path = save_set(s, tmp_path / "s.npz")
    with np.load(path) as z:
        assert z["b"].shape[0] == 1  # b = 0 at every tick
        assert z["A_vals"].shape == (8, z["A_rows"].size)  # A drifts
        assert z["A_rows"].size < s.n_eq * s.n  # only the union pattern is stored


def test_directory_round_trip_and_qpsolvers_load(seq3, tmp_path):
    s = seq3.subset(slice(0, 4))
    d = save_set(s, tmp_path / "dir")
    _same(s, load_set(d))
    pb = qpsolvers.Problem.load(str(d / "tick_00002.npz"))
    ref = s.to_problem(2)
    for key in ("P", "q", "G", "h", "A", "b", "lb", "ub"):
        np.testing.assert_array_equal(getattr(pb, key), getattr(ref, key), err_msg=key)


def test_qpsolvers_only_directory_recovers_two_sided_rows(seq3, tmp_path):
    s = seq3.subset(slice(0, 4))
    d = tmp_path / "plain"
    d.mkdir()
    for k in range(len(s)):
        s.to_problem(k).save(str(d / f"p{k:03d}.npz"))
    back = load_set(d)
    assert back.n_in == s.n_in  # the normal-force band rows (both sides finite) merged back into one row

    def canonical(C, l, u):
        # a row with only a lower side reads back as its negation with an upper side: normalise that
        flip = ~np.isfinite(u)
        rows = np.column_stack([np.where(flip[:, None], -C, C), np.where(flip, -u, l), np.where(flip, -l, u)])
        return sorted(map(tuple, rows + 0.0))

    for k in range(len(s)):
        assert canonical(s.C[k], s.l[k], s.u[k]) == canonical(back.C[k], back.l[k], back.u[k])


def test_frozen_matrices_keep_vectors(seq3):
    f = seq3.frozen_matrices(0)
    np.testing.assert_array_equal(f.A[7], seq3.A[0])
    np.testing.assert_array_equal(f.q[7], seq3.q[7])
    assert not np.array_equal(seq3.A[7], seq3.A[0])


def test_recorder_takes_controller_qpdata(tmp_path):
    from qproll.control.qp.data import QPData

    qp = QPData(3, 1, 2)
    rec = QPSetRecorder(tmp_path / "r.npz", ["theta_dot[0]", "theta_dot[1]", "s[0]"], meta={"task": "t"})
    for k in range(3):
        qp.H[...] = np.eye(3) * (k + 1)
        qp.g[...] = k
        qp.A[...] = [[1.0, 1.0, 0.0]]
        qp.b[...] = k
        qp.C[...] = np.eye(3)[:2]
        qp.u[...] = 1.0
        rec.append(qp, None if k == 0 else np.ones(3) * k, t_s=0.001 * k, relaxed=(k == 2))
    s = load_set(rec.close())
    assert len(s) == 3 and s.P[2, 0, 0] == 3.0 and np.isnan(s.x_prev[0]).all() and s.x_prev[2, 0] == 2.0
    np.testing.assert_array_equal(s.joint_rate_idx, [0, 1])
    np.testing.assert_array_equal(s.flags["relaxed"], [False, False, True])
    with pytest.raises(ValueError, match="dimensions"):
        rec.append(QPData(4, 1, 2), None, t_s=1.0)
