"""The pieces the compiled assembly (qproll.control.qp.physics_sx) shares with the numpy mechanics, traced
over casadi symbols and evaluated by casadi against the numpy functions: skew, vee, W(F), the Lie-series
coefficients on both sides of their switch point, exp/log and J_l⁻¹, the tangent basis and the surfaces'
closed forms."""

from __future__ import annotations

import math

import casadi as ca
import numpy as np
import pytest

from qproll.control.qp import physics_sx
from qproll.control.qp.symbols import Sym, sqrt
from qproll.mechanics import lie
from qproll.mechanics.contact import TANGENT_SEED_SWITCH, tangent_basis
from qproll.mechanics.surfaces import Cylinder, Ellipsoid, Plane, Sphere, shape_operator_world, surface_kind

from .conftest import random_pose


def traced(fn, *args: np.ndarray) -> list[np.ndarray]:
    """``fn`` applied to symbolic copies of the float arrays ``args``, evaluated by casadi at ``args``."""
    syms, wrapped = [], []
    for a in args:
        a = np.asarray(a, dtype=float)
        x = ca.SX.sym("x", a.size)
        w = np.empty(a.size, dtype=object)
        for j in range(a.size):
            w[j] = Sym(x[j])
        syms.append(x)
        wrapped.append(w.reshape(a.shape))
    outs = fn(*wrapped)
    outs = outs if isinstance(outs, tuple) else (outs,)
    sx = [physics_sx.to_sx_matrix(np.asarray(o, dtype=object).reshape(-1, 1)) for o in outs]
    vals = ca.Function("twin", syms, sx)(*[np.asarray(a, dtype=float).reshape(-1) for a in args])
    vals = vals if isinstance(vals, (list, tuple)) else [vals]
    return [np.array(v).reshape(np.shape(o)) for v, o in zip(vals, outs, strict=True)]


def test_skew_vee_and_wrench_matrix_serve_symbols(rng):
    for _ in range(5):
        x, F = rng.normal(size=3), rng.normal(size=6)
        (S,) = traced(lie.skew, x)
        assert np.array_equal(S, lie.skew(x))
        (v,) = traced(lie.vee3, S)
        assert np.array_equal(v, lie.vee3(lie.skew(x)))
        (W,) = traced(lie.wrench_matrix, F)
        assert np.array_equal(W, lie.wrench_matrix(F))


@pytest.mark.parametrize("name", sorted(lie.SERIES))
def test_compiled_coefficients_switch_where_the_numpy_ones_do(name):
    """physics_sx evaluates each coefficient by lie's tables and switch point: the same numbers on both
    sides of SERIES_BELOW (to rounding of the VM's own sin/cos)."""
    s0 = lie.SERIES_BELOW
    thetas = np.concatenate([s0 * (1.0 + np.array([-1e-6, -1e-15, 0.0, 1e-15, 1e-6])), [1e-6, 0.3, 2.0, 3.0]])
    for theta in thetas:
        (got,) = traced(lambda t2: physics_sx._coef(name, sqrt(t2[0]), t2[0]), np.array([theta * theta]))
        want = lie._coef(name, math.sqrt(theta * theta))
        assert abs(float(got) - want) <= 2e-16 * abs(want), f"{name}({theta!r})"


@pytest.mark.parametrize("angle", [1e-7, 0.5, 0.999, 1.001, 2.0, 3.0])
def test_compiled_exp_log_and_jacobian_agree_with_lie(angle, rng):
    """exp, log (below π) and J_l⁻¹ of physics_sx against qproll.mechanics.lie, on both sides of the switch."""
    for _ in range(3):
        w = rng.normal(size=3)
        X = np.concatenate([angle * w / np.linalg.norm(w), rng.normal(scale=0.05, size=3)])
        R, p = traced(physics_sx.exp_se3, X)
        T = lie.exp_se3(X)
        assert np.abs(R - T[:3, :3]).max() < 1e-15 and np.abs(p - T[:3, 3]).max() < 1e-15
        (Xl,) = traced(lambda Rt: physics_sx.log_se3(Rt[:, :3], Rt[:, 3]), T[:3, :])
        assert np.abs(Xl - lie.log_se3(T)).max() < 1e-13 * max(1.0, 1.0 / (math.pi - angle))
        (Ji,) = traced(physics_sx.left_jacobian_inv, X)
        ref = lie.left_jacobian_se3_inv(X)
        assert np.abs(Ji - ref).max() < 1e-14 * np.abs(ref).max()


def test_exp_traces_over_plain_casadi_elements(rng):
    """physics_sx.exp_se3 also takes an object array of plain SX elements (sim's tactile formation traces
    it so) and gives lie's exponential on both sides of the switch point."""
    x = ca.SX.sym("X", 6)
    R, p = physics_sx.exp_se3(np.array([x[k] for k in range(6)], dtype=object))
    fn = ca.Function(
        "exp", [x], [ca.vertcat(*[ca.horzcat(*[R[r, k] for k in range(3)], p[r]) for r in range(3)])]
    )
    for angle in (0.3, 0.999, 1.001, 2.5):
        w = rng.normal(size=3)
        X = np.concatenate([angle * w / np.linalg.norm(w), rng.normal(scale=0.05, size=3)])
        assert np.abs(np.array(fn(X)) - lie.exp_se3(X)[:3]).max() < 1e-15


def test_compiled_tangent_basis_follows_the_numpy_rule(rng):
    """Both seeds of the rule, including normals just either side of |n_x| = TANGENT_SEED_SWITCH."""
    normals = [rng.normal(size=3) for _ in range(20)]
    for nx in (
        TANGENT_SEED_SWITCH - 1e-9,
        TANGENT_SEED_SWITCH + 1e-9,
        -TANGENT_SEED_SWITCH + 1e-9,
        1.0,
        -1.0,
    ):
        t = rng.normal(size=2)
        normals.append(np.array([nx, *(math.sqrt(1.0 - nx * nx) * t / np.linalg.norm(t))]))
    for n in normals:
        n = n / np.linalg.norm(n)
        (B,) = traced(physics_sx.tangent_basis, n)
        ref = tangent_basis(n)
        assert np.abs(B - ref).max() < 1e-15
        assert np.allclose(ref.T @ ref, np.eye(2), atol=1e-15) and np.allclose(
            np.cross(*ref.T), n, atol=1e-15
        )


SURFACES = [
    Plane(),
    Sphere(0.04),
    Cylinder(0.03, -0.02, 0.05),
    Cylinder(0.025),
    Ellipsoid(np.array([0.05, 0.04, 0.03])),
]


@pytest.mark.parametrize("surface", SURFACES, ids=lambda s: type(s).__name__)
def test_compiled_surface_fields_are_the_classes_closed_forms(surface, rng):
    """S_o (world), the usable margin and its world gradient at contact points near the surface (as the
    tactile reading gives them, not exactly on it), for every closed-form kind."""
    kind = surface_kind(surface)
    surf = np.array(physics_sx.surface_parameters(surface))
    for _ in range(8):
        T_wo = random_pose(rng, 0.05)
        q = surface.closest_point(rng.normal(size=3) * 0.05)
        q = q + 1e-4 * rng.normal(size=3)
        p = T_wo[:3, :3] @ q + T_wo[:3, 3]
        S_o, g, grad = traced(lambda T, pw: physics_sx.surface_fields(kind, surf, T, pw), T_wo, p)
        S_ref = shape_operator_world(surface, T_wo, q)
        g_ref, grad_ref = surface.usable_margin(q)
        assert np.abs(S_o - S_ref).max() <= 1e-12 * max(np.abs(S_ref).max(), 1.0)
        assert float(g) == g_ref or abs(float(g) - g_ref) < 1e-15
        assert np.abs(grad - T_wo[:3, :3] @ grad_ref).max() < 1e-15


def test_surface_fields_refuse_a_given_surface():
    with pytest.raises(ValueError, match="no closed form"):
        physics_sx.surface_fields("given", np.zeros(3), np.eye(4), np.zeros(3))
