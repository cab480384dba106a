"""Surfaces: closest points, normals, shape operators (finite differences) and §2.3 forms."""

from __future__ import annotations

import math

import numpy as np
import pytest

from qproll.mechanics import lie
from qproll.mechanics.errors import ContactError, InvalidInputError
from qproll.mechanics.surfaces import (
    Cylinder,
    Ellipsoid,
    Fingertip,
    ImplicitSurface,
    Plane,
    Sphere,
    contact_on_object,
    curvature_form,
    metric,
    shape_operator_world,
    surface_kind,
    torsion_form,
)

FD_TOL = 1e-7  # central differences, h = 1e-6 m, on curvatures of order 10–100 1/m
GEOM_TOL = 1e-12  # closest points and normals [m, 1]


def torus() -> ImplicitSurface:
    """A torus (R0 = 0.05, a = 0.02): a nonconvex implicit test surface."""
    R0, a = 0.05, 0.02

    def phi(x):
        return (math.hypot(x[0], x[1]) - R0) ** 2 + x[2] ** 2 - a * a

    def grad(x):
        rho = math.hypot(x[0], x[1])
        k = 2 * (rho - R0) / rho
        return np.array([k * x[0], k * x[1], 2 * x[2]])

    def hess(x):
        rho = math.hypot(x[0], x[1])
        e = np.array([x[0], x[1], 0.0]) / rho
        H = np.zeros((3, 3))
        H[:2, :2] = 2 * (1 - R0 / rho) * np.eye(2)
        H += 2 * R0 / rho * np.outer(e, e)
        H[2, 2] = 2.0
        return H

    return ImplicitSurface(phi, grad, hess)


SURFACES = {
    "plane": Plane(),
    "sphere": Sphere(0.04),
    "cylinder": Cylinder(0.03, -0.05, 0.05),
    "ellipsoid": Ellipsoid([0.05, 0.035, 0.025]),
    "torus": torus(),
}


def sample_points(surface, rng, k=6):
    out = []
    for _ in range(k):
        c = rng.normal(size=3) * 0.03
        if isinstance(surface, ImplicitSurface) and not isinstance(surface, Ellipsoid):
            c = np.array([0.05 + 0.03 * rng.normal(), 0.01 * rng.normal(), 0.03 * rng.normal()])
        out.append((c, surface.closest_point(c)))
    return out


@pytest.mark.parametrize("name", list(SURFACES))
def test_closest_point_is_stationary(name, rng):
    """c − q ∥ n(q) and q is on the surface; nearby surface points are not closer."""
    s = SURFACES[name]
    for c, q in sample_points(s, rng):
        n = s.normal(q)
        assert abs(np.linalg.norm(n) - 1.0) < GEOM_TOL
        assert np.linalg.norm(np.cross(c - q, n)) < 1e-12, "c − q parallel to n"
        for t in np.linalg.svd(np.outer(n, n))[0][:, 1:].T:
            q2 = s.closest_point(q + 1e-4 * t)
            assert np.linalg.norm(c - q2) >= np.linalg.norm(c - q) - 1e-15


@pytest.mark.parametrize("name", list(SURFACES))
def test_shape_operator_fd(name, rng):
    """dn = S dx along the surface, Sn = 0, S symmetric; central differences with h = 1e-6."""
    s = SURFACES[name]
    h = 1e-6
    for _, q in sample_points(s, rng):
        n = s.normal(q)
        S = s.shape_operator(q)
        assert np.allclose(S, S.T, atol=1e-12) and np.abs(S @ n).max() < 1e-10
        B = np.linalg.svd(np.outer(n, n))[0][:, 1:]
        for t in B.T:
            dn = (s.normal(s.closest_point(q + h * t)) - s.normal(s.closest_point(q - h * t))) / (2 * h)
            assert np.abs(dn - S @ t).max() < FD_TOL * max(1.0, np.abs(S).max()), name


def test_shape_operator_world_and_contact(rng):
    s = SURFACES["ellipsoid"]
    T = lie.make_pose(lie.exp_so3(rng.normal(size=3)), rng.normal(size=3) * 0.1)
    c_o = np.array([0.06, 0.02, 0.01])
    c_w = T[:3, :3] @ c_o + T[:3, 3]
    p_w, n_w, gap = contact_on_object(s, T, c_w, 0.005)
    q = s.closest_point(c_o)
    assert np.allclose(p_w, T[:3, :3] @ q + T[:3, 3], atol=GEOM_TOL)
    assert np.allclose(n_w, T[:3, :3] @ s.normal(q), atol=GEOM_TOL)
    assert abs(gap - s.gap(c_o, 0.005)) < GEOM_TOL
    Sw = shape_operator_world(s, T, q)
    assert np.allclose(Sw, T[:3, :3] @ s.shape_operator(q) @ T[:3, :3].T, atol=1e-12)


def test_special_case_gaps():
    assert abs(Sphere(0.04).gap(np.array([0.0, 0.05, 0.0]), 0.01)) < GEOM_TOL
    assert abs(Cylinder(0.03).gap(np.array([0.0, 0.04, 7.0]), 0.01)) < GEOM_TOL
    assert abs(Plane().gap(np.array([3.0, 1.0, -0.01]), 0.01) + 0.02) < GEOM_TOL
    g, grad = Cylinder(0.03, 0.0, 0.1).usable_margin(np.array([0.03, 0.0, 0.09]))
    assert abs(g - 0.01) < GEOM_TOL and np.allclose(grad, [0, 0, -1])


@pytest.mark.parametrize(
    "surface,u,M,K,T",
    [
        (
            Sphere(0.04),
            (0.3, 0.5),
            np.diag([0.04 * math.cos(0.5), 0.04]),
            np.eye(2) / 0.04,
            [math.tan(0.5) / 0.04, 0.0],
        ),
        (Cylinder(0.03), (1.1, 0.2), np.diag([0.03, 1.0]), np.diag([1 / 0.03, 0.0]), [0.0, 0.0]),
        (Plane(), (0.1, 0.2), np.eye(2), np.zeros((2, 2)), [0.0, 0.0]),
    ],
)
def test_parametrised_forms(surface, u, M, K, T):
    """The §2.3 examples: sphere M = diag(ρ cos lat, ρ), K = I/ρ, T = [tan(lat)/ρ, 0]; cylinder."""
    u = np.array(u)
    assert np.allclose(metric(surface, u), M, atol=1e-14)
    assert np.allclose(curvature_form(surface, u), K, atol=1e-12)
    assert np.allclose(torsion_form(surface, u), T, atol=1e-12)
    x, x1, x2, *_ = surface.parametrisation(u)
    n = np.cross(x1, x2)
    n /= np.linalg.norm(n)
    assert np.allclose(n, surface.normal(x), atol=1e-14), "e₁ × e₂ is the outward normal"
    assert np.allclose(surface.coordinates(x), u, atol=1e-14)
    # K is the shape operator in the (e₁, e₂) basis
    E = np.stack([x1 / np.linalg.norm(x1), x2 / np.linalg.norm(x2)], axis=1)
    assert np.allclose(E.T @ surface.shape_operator(x) @ E, K, atol=1e-12)


def test_parametrisation_second_derivatives_fd():
    h = 1e-5
    for s, u in [(Sphere(0.04), np.array([0.3, 0.5])), (Cylinder(0.03), np.array([1.1, 0.2]))]:
        _, x1, x2, x11, x12, x22 = s.parametrisation(u)
        e1, e2 = np.array([h, 0.0]), np.array([0.0, h])
        d1 = [
            (a - b) / (2 * h)
            for a, b in zip(s.parametrisation(u + e1), s.parametrisation(u - e1), strict=True)
        ]
        d2 = [
            (a - b) / (2 * h)
            for a, b in zip(s.parametrisation(u + e2), s.parametrisation(u - e2), strict=True)
        ]
        assert np.allclose(d1[0], x1, atol=1e-10) and np.allclose(d2[0], x2, atol=1e-10)
        assert np.allclose(d1[1], x11, atol=1e-10) and np.allclose(d2[1], x12, atol=1e-10)
        assert np.allclose(d2[2], x22, atol=1e-10)


def test_fingertip():
    tip = Fingertip()
    assert tip.radius_m == 0.0127
    n = np.array([0.0, 0.0, 1.0])
    assert np.allclose(tip.shape_operator_world(n), np.diag([1, 1, 0]) / 0.0127)
    T = np.eye(4)
    assert np.allclose(tip.contact_direction(T, -tip.axis_f), tip.axis_f)
    assert tip.cap_margin(tip.axis_f) > 0 and tip.cap_margin(-tip.axis_f) < 0
    assert np.allclose(tip.center_from_contact(np.zeros(3), n), [0, 0, 0.0127])


@pytest.mark.parametrize(
    "make,word",
    [
        (lambda: Sphere(-1.0), "radius_m"),
        (lambda: Sphere(float("nan")), "radius_m"),
        (lambda: Cylinder(0.03, 0.1, 0.0), "z_min_m"),
        (lambda: Ellipsoid([0.1, -0.1, 0.1]), "semi_axes_m"),
        (lambda: Ellipsoid([0.1, np.inf, 0.1]), "semi_axes_m"),
        (lambda: Fingertip(radius_m=0.0), "radius_m"),
        (lambda: Fingertip(dome_axis_f=(0, 0, 0)), "dome_axis_f"),
        (lambda: Fingertip(cap_half_angle_rad=-1.0), "cap_half_angle_rad"),
    ],
)
def test_bad_surface_input(make, word):
    with pytest.raises(InvalidInputError, match=word):
        make()


def test_degenerate_closest_point():
    with pytest.raises(ContactError):
        Sphere(0.04).closest_point(np.zeros(3))
    with pytest.raises(ContactError):
        Cylinder(0.04).closest_point(np.array([0.0, 0.0, 0.3]))


def test_ellipsoid_matches_generic_implicit_search(rng):
    e = Ellipsoid([0.05, 0.035, 0.025])
    generic = ImplicitSurface(e.phi, e.grad, e.hess)
    for _ in range(10):
        c = rng.normal(size=3) * 0.06
        if e.phi(c) < 0.2:  # the generic search is meant for points outside or near the surface
            continue
        assert np.allclose(e.closest_point(c), generic.closest_point(c), atol=1e-12)


def test_surface_kind_is_decided_by_the_exact_class():
    """A subclass may change the shape operator, so only the class itself gets its closed-form kind."""

    class FlatterSphere(Sphere):
        def shape_operator(self, q_o: np.ndarray) -> np.ndarray:
            return 0.5 * super().shape_operator(q_o)

    class BandedEllipsoid(Ellipsoid):
        pass

    assert surface_kind(Plane()) == "plane"
    assert surface_kind(Sphere(0.04)) == "sphere"
    assert surface_kind(Cylinder(0.03, -0.01, 0.01)) == "cylinder"
    assert surface_kind(Ellipsoid(np.array([0.05, 0.04, 0.03]))) == "ellipsoid"
    assert surface_kind(FlatterSphere(0.04)) == "given"
    assert surface_kind(BandedEllipsoid(np.array([0.05, 0.04, 0.03]))) == "given"
    assert surface_kind(torus()) == "given"
