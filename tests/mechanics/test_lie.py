"""Lie-group identities (Ad/ad/exp/log, left Jacobians) and oracle O1 of mechanics.md §6."""

from __future__ import annotations

import math
from decimal import Context, Decimal, localcontext

import numpy as np
import pytest
import scipy.linalg
from hypothesis import given, settings
from hypothesis import strategies as st
from hypothesis.extra.numpy import arrays

from qproll.mechanics import lie

TOL = 1e-12  # identities that hold to machine precision
JL_TOL = 1e-13  # closed-form left Jacobians against the matrix-exponential series

finite = st.floats(-3.0, 3.0, allow_nan=False, allow_infinity=False)
vec3 = arrays(np.float64, 3, elements=finite)
vec6 = arrays(np.float64, 6, elements=finite)


def hat6(X: np.ndarray) -> np.ndarray:
    M = np.zeros((4, 4))
    M[:3, :3] = lie.skew(X[:3])
    M[:3, 3] = X[3:]
    return M


def series_left_jacobian(A: np.ndarray) -> np.ndarray:
    """Σ A^k/(k+1)! via expm of the block matrix [[A, I], [0, 0]] (its upper-right block)."""
    n = A.shape[0]
    M = np.zeros((2 * n, 2 * n))
    M[:n, :n] = A
    M[:n, n:] = np.eye(n)
    return scipy.linalg.expm(M)[:n, n:]


def pose_from(w, p):
    return lie.make_pose(lie.exp_so3(w), p)


@settings(max_examples=60, deadline=None)
@given(vec6, vec6)
def test_O1_wrench_matrix_is_ad_transpose(F, V):
    assert np.allclose(lie.wrench_matrix(F) @ V, lie.ad(V).T @ F, atol=TOL * 100), "O1 tol 1e-10"


@settings(max_examples=60, deadline=None)
@given(vec3, vec3)
def test_skew_vee(x, y):
    assert np.allclose(lie.skew(x) @ y, np.cross(x, y), atol=TOL * 10)
    assert np.allclose(lie.vee3(lie.skew(x)), x, atol=0.0)


@settings(max_examples=60, deadline=None)
@given(vec3, vec3, vec3, vec3, vec6)
def test_adjoint_identities(w1, p1, w2, p2, V):
    T1, T2 = pose_from(w1, p1), pose_from(w2, p2)
    assert np.allclose(lie.Ad(T1 @ T2), lie.Ad(T1) @ lie.Ad(T2), atol=1e-11), "Ad homomorphism"
    assert np.allclose(lie.Ad(lie.inv_pose(T1)), np.linalg.inv(lie.Ad(T1)), atol=1e-11)
    assert np.allclose(lie.inv_pose(T1) @ T1, np.eye(4), atol=TOL * 10)
    # Ad_T ad_V Ad_T⁻¹ = ad_{Ad_T V}
    lhs = lie.Ad(T1) @ lie.ad(V) @ lie.Ad(lie.inv_pose(T1))
    assert np.allclose(lhs, lie.ad(lie.Ad(T1) @ V), atol=1e-10)
    # Ad_T V is the hat conjugation T [V] T⁻¹
    assert np.allclose(hat6(lie.Ad(T1) @ V), T1 @ hat6(V) @ lie.inv_pose(T1), atol=1e-10)


@settings(max_examples=60, deadline=None)
@given(vec6, vec6)
def test_ad_is_bracket(X, Y):
    bracket = hat6(X) @ hat6(Y) - hat6(Y) @ hat6(X)
    assert np.allclose(hat6(lie.ad(X) @ Y), bracket, atol=1e-11)


@settings(max_examples=80, deadline=None)
@given(vec6)
def test_exp_matches_expm_and_log_inverts(X):
    T = lie.exp_se3(X)
    assert np.allclose(T, scipy.linalg.expm(hat6(X)), atol=1e-11), "exp_se3 vs expm"
    theta = np.linalg.norm(X[:3])
    Xl = lie.log_se3(T)
    assert np.allclose(lie.exp_se3(Xl), T, atol=1e-11), "exp(log T) = T"
    if theta < np.pi - 1e-6:
        assert np.allclose(Xl, X, atol=1e-9), "log(exp X) = X inside the injectivity radius"


@pytest.mark.parametrize("theta", [0.0, 1e-12, 1e-8, 1e-4, 0.3, 0.999, 1.0, 1.001, 2.0, 3.0])
def test_exp_log_small_and_medium_angles(theta, rng):
    for _ in range(5):
        a = rng.normal(size=3)
        w = theta * a / np.linalg.norm(a)
        R = lie.exp_so3(w)
        assert np.allclose(R, scipy.linalg.expm(lie.skew(w)), atol=1e-15 + 1e-14)
        assert np.allclose(lie.log_so3(R), w, atol=1e-14 * max(1, 1 / max(np.pi - theta, 1e-3)))


@pytest.mark.parametrize("eps", [0.0, 1e-14, 1e-10, 1e-7, 1e-4, 1e-2])
def test_log_near_pi(eps, rng):
    for _ in range(10):
        a = rng.normal(size=3)
        a /= np.linalg.norm(a)
        w = (np.pi - eps) * a
        R = lie.exp_so3(w)
        wl = lie.log_so3(R)
        assert np.allclose(lie.exp_so3(wl), R, atol=1e-14), "exp(log R) = R near π"
        if eps > 0.0:
            assert np.allclose(wl, w, atol=1e-7), "log near π picks the right sign"
        assert abs(np.linalg.norm(wl) - (np.pi - eps)) < 1e-12


@pytest.mark.parametrize("theta", [0.0, 1e-9, 1e-5, 1e-3, 0.1, 0.5, 0.99, 1.0, 1.01, 2.0, 3.0])
def test_left_jacobians_vs_series(theta, rng):
    for _ in range(5):
        X = rng.normal(size=6)
        X[:3] *= theta / np.linalg.norm(X[:3])
        Jw = series_left_jacobian(lie.skew(X[:3]))
        assert np.abs(lie.left_jacobian_so3(X[:3]) - Jw).max() < JL_TOL, "SO(3) J_l vs series"
        Jse = series_left_jacobian(lie.ad(X))
        err = np.abs(lie.left_jacobian_se3(X) - Jse).max() / max(1.0, np.abs(Jse).max())
        assert err < JL_TOL, f"SE(3) J_l vs series: {err:.2e}"
        Ji = lie.left_jacobian_se3_inv(X)
        assert np.abs(Ji @ lie.left_jacobian_se3(X) - np.eye(6)).max() < JL_TOL, "J_l⁻¹ J_l = I"
        Jwi = lie.left_jacobian_so3_inv(X[:3])
        assert np.abs(Jwi @ Jw - np.eye(3)).max() < JL_TOL, "SO(3) J_l⁻¹ J_l = I"


def test_left_jacobian_inverse_series_small():
    """J_l⁻¹ = I − ½ad_X + (1/12)ad_X² − (1/720)ad_X⁴ (mechanics.md §1) for a small X."""
    X = 1e-3 * np.array([0.3, -0.5, 0.8, 1.0, 0.2, -0.7])
    A = lie.ad(X)
    A2 = A @ A
    ser = np.eye(6) - 0.5 * A + A2 / 12.0 - A2 @ A2 / 720.0
    assert np.abs(lie.left_jacobian_se3_inv(X) - ser).max() < 1e-16 + 1e-15


@settings(max_examples=60, deadline=None)
@given(vec6)
def test_left_jacobian_is_derivative_of_exp(X):
    """d/dt exp(X + tY) · exp(X)⁻¹ = [J_l(X) Y] (the defining property of the left Jacobian)."""
    Y = np.array([0.3, -0.2, 0.5, 0.1, 0.4, -0.6])
    h = 1e-6
    dT = (lie.exp_se3(X + h * Y) - lie.exp_se3(X - h * Y)) / (2 * h)
    S = dT @ lie.inv_pose(lie.exp_se3(X))
    V = np.concatenate([lie.vee3(S[:3, :3]), S[:3, 3]])
    assert np.allclose(V, lie.left_jacobian_se3(X) @ Y, atol=1e-7), "FD tol 1e-7"


def test_paper_order():
    V = np.arange(6.0)
    Vp = lie.to_paper_order(V)
    assert np.array_equal(Vp, [3, 4, 5, 0, 1, 2])
    assert np.array_equal(lie.from_paper_order(Vp), V)
    F = np.arange(6.0) + 10
    assert np.array_equal(lie.to_paper_order(F, kind="wrench"), F)
    Fm = np.array([0.1, 0.2, 0.3, 1.0, 2.0, 3.0])
    W = lie.wrench_matrix(Fm)
    Wp = lie.matrix_to_paper_order(W, rows="wrench")
    seed = np.block([[lie.skew(Fm[3:]), lie.skew(Fm[:3])], [np.zeros((3, 3)), lie.skew(Fm[3:])]])
    assert np.array_equal(Wp, seed), "W′ of the seed"
    assert np.allclose(Wp @ lie.to_paper_order(V), W @ V)
    M = np.arange(36.0).reshape(6, 6)
    assert np.allclose(lie.matrix_to_paper_order(M) @ lie.to_paper_order(V), lie.to_paper_order(M @ V))
    with pytest.raises(ValueError):
        lie.to_paper_order(V, kind="screw")


@settings(max_examples=60, deadline=None)
@given(vec6, st.floats(1e-9, 1.0))
def test_left_jacobian_closed_form_vs_series_random(X, scale):
    """Random X at random scales (through the Taylor branch near 0): closed forms vs the series."""
    X = X * scale
    J = lie.left_jacobian_se3(X)
    Jser = series_left_jacobian(lie.ad(X))
    assert np.abs(J - Jser).max() < JL_TOL * max(1.0, np.abs(Jser).max()), "J_l vs series"
    assert np.abs(lie.left_jacobian_se3_inv(X) @ J - np.eye(6)).max() < JL_TOL * max(
        1.0, np.abs(J).max() ** 2
    )


# --- the coefficient tables and their switch point ------------------------------------------------------

_DEC_TOL = Decimal(10) ** -70


def _dec_sin_cos(x: Decimal) -> tuple[Decimal, Decimal]:
    """sin x, cos x by their Taylor series (in the caller's decimal context)."""
    s, c, term, k = Decimal(0), Decimal(0), Decimal(1), 0
    while abs(term) >= _DEC_TOL:
        if k % 4 == 0:
            c += term
        elif k % 4 == 1:
            s += term
        elif k % 4 == 2:
            c -= term
        else:
            s -= term
        k += 1
        term = term * x / k
    return s, c


def exact_coefficient(name: str, theta: float) -> float:
    """f_n(θ) by its full Taylor series, e(θ) = 1/θ² − cot(θ/2)/(2θ) by its closed form, both in 60-digit
    decimals (their cancellation costs a few of the 60 digits, not of the 16 that are compared)."""
    with localcontext(Context(prec=60)):
        t = Decimal(theta)
        if name == "e":
            s, c = _dec_sin_cos(t / 2)
            return float(1 / t**2 - c / (2 * t * s))
        n = int(name[1])
        total, k, term = Decimal(0), 0, Decimal(1)
        while abs(term) >= _DEC_TOL:
            term = (-1) ** k * t ** (2 * k) / Decimal(math.factorial(2 * k + n))
            total += term
            k += 1
        return float(total)


# relative accuracy of the closed forms from the switch point up; f₄, f₅ and e still cancel there
CLOSED_FORM_RTOL = {"f1": 6e-16, "f2": 6e-16, "f3": 6e-16, "f4": 1e-14, "f5": 1e-14, "e": 1e-14}
SERIES_RTOL = 4e-16


@pytest.mark.parametrize("name", sorted(lie.SERIES))
def test_coefficients_on_both_sides_of_the_switch_point(name):
    """Each coefficient as the numpy functions evaluate it (series below SERIES_BELOW, closed form from it
    up) against the exact value, close to the switch point on both sides and across (0, 3]; and the
    truncated series is still exact to rounding at the switch point."""
    s0 = lie.SERIES_BELOW
    near = s0 * (1.0 + np.array([-1e-3, -1e-9, -1e-15, 0.0, 1e-15, 1e-9, 1e-3]))
    thetas = np.concatenate([near, np.geomspace(1e-8, 3.0, 60)])
    for theta in thetas:
        exact = exact_coefficient(name, theta)
        got = lie._coef(name, theta)
        rtol = SERIES_RTOL if theta < s0 else CLOSED_FORM_RTOL[name]
        assert abs(got - exact) <= rtol * abs(exact), f"{name}({theta!r}): {got!r} vs {exact!r}"
    at_switch = exact_coefficient(name, s0)
    assert abs(lie.series(name, s0 * s0) - at_switch) <= SERIES_RTOL * abs(at_switch)
