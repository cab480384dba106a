"""Flexure law and its rate: oracles O2 and O3 of mechanics.md §6."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from qproll.mechanics import lie
from qproll.mechanics.flexure import deflection, spring_wrench, spring_wrench_rate, world_stiffness

from .conftest import random_pose, random_spd

O2_RTOL = 1e-8  # relative error of (S) against central differences, h = 1e-6 (mechanics.md: ~1e-9)
O3_TOL = 1e-8


def deflected(rng, T_wf0, rot=0.08, trans=0.003):
    X = np.concatenate([rng.normal(size=3) * rot, rng.normal(size=3) * trans])
    return T_wf0 @ lie.exp_se3(X), X


@settings(max_examples=25, deadline=None)
@given(st.integers(0, 2**31 - 1))
def test_O2_spring_wrench_rate_fd(seed):
    rng = np.random.default_rng(seed)
    T_wf0 = random_pose(rng)
    T_wf, X = deflected(rng, T_wf0)
    K = random_spd(rng)
    assert np.allclose(deflection(T_wf0, T_wf), X, atol=1e-12)
    V_a, V_f = rng.normal(size=6), rng.normal(size=6)
    h = 1e-6

    def F(t):
        return spring_wrench(lie.exp_se3(t * V_a) @ T_wf0, lie.exp_se3(t * V_f) @ T_wf, K)

    fd = (F(h) - F(-h)) / (2 * h)
    exact = spring_wrench_rate(T_wf0, T_wf, K, V_a, V_f)
    err = np.linalg.norm(exact - fd) / np.linalg.norm(fd)
    assert err < O2_RTOL, f"O2 exact J_l⁻¹: relative error {err:.2e}"


def test_O2_small_deflection_approximation_is_first_order():
    """With J_l⁻¹ := I the rate error is of order ‖X‖ (≈10% at 0.05–0.1 rad)."""
    rng = np.random.default_rng(4)
    T_wf0 = random_pose(rng)
    K = np.diag([3.0, 3.0, 3.0, 2000.0, 2000.0, 2000.0])
    V_a, V_f = np.zeros(6), np.array([1.0, -0.5, 0.3, 0.0, 0.0, 0.0])
    errs = []
    for s in (0.01, 0.02, 0.08):
        T_wf = T_wf0 @ lie.exp_se3(np.array([s, -s, 0.5 * s, 0, 0, 0]))
        e = spring_wrench_rate(T_wf0, T_wf, K, V_a, V_f, exact=True)
        a = spring_wrench_rate(T_wf0, T_wf, K, V_a, V_f, exact=False)
        errs.append(np.linalg.norm(a - e) / np.linalg.norm(e))
    assert errs[1] / errs[0] == pytest.approx(2.0, rel=0.05), "error ∝ ‖X‖"
    assert 0.02 < errs[2] < 0.2


def test_world_stiffness_properties(rng):
    T_wf0 = random_pose(rng)
    K = random_spd(rng)
    Kw0 = world_stiffness(T_wf0, T_wf0, K)
    assert np.allclose(Kw0, Kw0.T, atol=1e-9), "symmetric at zero deflection"
    A = lie.Ad(lie.inv_pose(T_wf0))
    assert np.allclose(Kw0, A.T @ K @ A, atol=1e-9)
    T_wf, _ = deflected(rng, T_wf0)
    Kw = world_stiffness(T_wf0, T_wf, K)
    assert np.abs(Kw - Kw.T).max() > 1e-3, "not symmetric with J_l⁻¹ kept"
    assert np.allclose(world_stiffness(T_wf0, T_wf, K, exact=False), A.T @ K @ A)


def test_spring_wrench_sign():
    """Pulling the tip along +x of {f0} gives a restoring force along −x."""
    K = np.diag([1.0, 1, 1, 1000, 1000, 1000])
    T_wf = lie.make_pose(np.eye(3), np.array([0.001, 0, 0]))
    F = spring_wrench(np.eye(4), T_wf, K)
    assert np.allclose(F, [0, 0, 0, -1.0, 0, 0], atol=1e-12)


@settings(max_examples=25, deadline=None)
@given(st.integers(0, 2**31 - 1))
def test_O3_wrench_fixed_in_moving_body(seed):
    """F(t) = Ad_{T(t)⁻¹}ᵀ F_b with T(t) = exp(tV)T₀ ⇒ Ḟ = −ad_VᵀF = −W(F)V."""
    rng = np.random.default_rng(seed)
    T0, F_b, V = random_pose(rng), rng.normal(size=6), rng.normal(size=6)
    h = 1e-6

    def F(t):
        return lie.Ad(lie.inv_pose(lie.exp_se3(t * V) @ T0)).T @ F_b

    fd = (F(h) - F(-h)) / (2 * h)
    assert np.abs(fd + lie.wrench_matrix(F(0.0)) @ V).max() < O3_TOL * max(1, np.abs(fd).max())
