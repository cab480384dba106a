"""Object surfaces and the hemispherical fingertip (docs/mechanics.md §2).

A :class:`Surface` lives in object-frame coordinates {o}. It answers the three questions the contact model
asks: the closest surface point to a fingertip centre, the unit outward normal there, and the shape operator
(Weingarten map) S with dn = S dx along the surface [1/m] (mechanics.md §2.2). S is symmetric, has n in its
null space, and is PSD on the tangent plane for a convex body.

Surfaces with an orthogonal parametrisation x(u₁, u₂) also expose it (with first and second derivatives) so
that the metric M, curvature form K and torsion form T of mechanics.md §2.3 can be computed by
:func:`metric`, :func:`curvature_form` and :func:`torsion_form`.
"""

from __future__ import annotations

import math
from abc import ABC, abstractmethod
from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np

from qproll.mechanics.errors import ContactError, InvalidInputError, require_finite

__all__ = [
    "Cylinder",
    "Ellipsoid",
    "Fingertip",
    "ImplicitSurface",
    "Plane",
    "Sphere",
    "Surface",
    "contact_on_object",
    "curvature_form",
    "metric",
    "shape_operator_world",
    "surface_kind",
    "torsion_form",
]

_I3 = np.eye(3)
_EZ = np.array([0.0, 0.0, 1.0])


def _require_positive(x: float, name: str) -> float:
    x = float(require_finite(x, name))
    if not x > 0.0:
        raise InvalidInputError(f"{name} must be positive, got {x}")
    return x


class Surface(ABC):
    """A smooth surface bounding an object, in object coordinates {o} [m]."""

    @abstractmethod
    def closest_point(self, c_o: np.ndarray) -> np.ndarray:
        """The surface point q_o closest to the point c_o (e.g. a fingertip centre) [m]."""

    @abstractmethod
    def normal(self, q_o: np.ndarray) -> np.ndarray:
        """Unit outward normal n_o at the surface point q_o."""

    @abstractmethod
    def shape_operator(self, q_o: np.ndarray) -> np.ndarray:
        """Shape operator S_o at q_o (3×3, object frame, dn = S dx) [1/m]."""

    def gap(self, c_o: np.ndarray, radius: float) -> float:
        """Signed gap between a sphere of centre c_o and radius r and the surface [m].

        gap = n·(c − q) − r: positive when apart, negative when the sphere penetrates (mechanics.md §2.2).
        """
        q = self.closest_point(c_o)
        return float(self.normal(q) @ (c_o - q)) - radius

    def usable_margin(self, q_o: np.ndarray) -> tuple[float, np.ndarray]:
        """g(q_o) ≥ 0 on the usable part of the surface, and ∇g (object frame) [m, 1] (mechanics.md I5).

        The whole surface is usable unless a subclass restricts it.
        """
        return math.inf, np.zeros(3)


def contact_on_object(
    surface: Surface, T_wo: np.ndarray, c_w: np.ndarray, radius: float
) -> tuple[np.ndarray, np.ndarray, float]:
    """Contact of a sphere (centre c_w, radius r) with the object at pose T_wo, in world coordinates.

    Returns (p_w, n_w, gap): the closest object point, the object's outward normal there and the signed
    gap [m, 1, m].
    """
    R, t = T_wo[:3, :3], T_wo[:3, 3]
    c_o = R.T @ (c_w - t)
    q = surface.closest_point(c_o)
    n_o = surface.normal(q)
    gap = float(n_o @ (c_o - q)) - radius
    return R @ q + t, R @ n_o, gap


def shape_operator_world(surface: Surface, T_wo: np.ndarray, q_o: np.ndarray) -> np.ndarray:
    """S_o in world coordinates, R_wo S R_woᵀ [1/m]."""
    R = T_wo[:3, :3]
    return R @ surface.shape_operator(q_o) @ R.T


# --- §2.3: metric, curvature and torsion forms from an orthogonal parametrisation -----------------------


def metric(surface: Surface, u: np.ndarray) -> np.ndarray:
    """M = diag(‖x_u₁‖, ‖x_u₂‖) [m] (mechanics.md §2.3)."""
    _, x1, x2, *_ = surface.parametrisation(u)  # type: ignore[attr-defined]
    return np.diag([np.linalg.norm(x1), np.linalg.norm(x2)])


def curvature_form(surface: Surface, u: np.ndarray) -> np.ndarray:
    """K_ji = e_j·(∂n/∂u_i)/‖x_u_i‖ = −n·x_{u_j u_i}/(‖x_u_j‖‖x_u_i‖) [1/m] (mechanics.md §2.3).

    The second form uses n·x_u_j = 0, so no derivative of n is needed.
    """
    _, x1, x2, x11, x12, x22 = surface.parametrisation(u)  # type: ignore[attr-defined]
    a, b = np.linalg.norm(x1), np.linalg.norm(x2)
    n = np.cross(x1, x2) / (a * b)
    return -np.array([[n @ x11 / (a * a), n @ x12 / (a * b)], [n @ x12 / (a * b), n @ x22 / (b * b)]])


def torsion_form(surface: Surface, u: np.ndarray) -> np.ndarray:
    """T_i = e₂·(∂e₁/∂u_i)/‖x_u_i‖ = e₂·x_{u₁u_i}/(‖x_u₁‖‖x_u_i‖) [1/m] (mechanics.md §2.3).

    ∂e₁/∂u_i differs from x_{u₁u_i}/‖x_u₁‖ only along e₁, which e₂ does not see.
    """
    _, x1, x2, x11, x12, _ = surface.parametrisation(u)  # type: ignore[attr-defined]
    a, b = np.linalg.norm(x1), np.linalg.norm(x2)
    e2 = x2 / b
    return np.array([e2 @ x11 / (a * a), e2 @ x12 / (a * b)])


# --- concrete surfaces ---------------------------------------------------------------------------------


class Plane(Surface):
    """The plane z = 0 of {o}, outward normal +z. Parametrisation u = (x, y)."""

    def closest_point(self, c_o: np.ndarray) -> np.ndarray:
        return np.array([c_o[0], c_o[1], 0.0])

    def normal(self, q_o: np.ndarray) -> np.ndarray:
        return _EZ.copy()

    def shape_operator(self, q_o: np.ndarray) -> np.ndarray:
        return np.zeros((3, 3))

    def parametrisation(self, u: np.ndarray) -> tuple[np.ndarray, ...]:
        """(x, x_u₁, x_u₂, x_u₁u₁, x_u₁u₂, x_u₂u₂) [m]."""
        z = np.zeros(3)
        return np.array([u[0], u[1], 0.0]), np.array([1.0, 0, 0]), np.array([0, 1.0, 0]), z, z, z

    def coordinates(self, q_o: np.ndarray) -> np.ndarray:
        """u of the surface point q_o."""
        return np.array([q_o[0], q_o[1]])


class Sphere(Surface):
    """Sphere of radius ρ [m] centred at the origin of {o}.

    Parametrisation u = (longitude, latitude): x = ρ(cos u₂ cos u₁, cos u₂ sin u₁, sin u₂), for which
    M = diag(ρ cos u₂, ρ), K = I/ρ, T = [tan(u₂)/ρ, 0] (mechanics.md §2.3).
    """

    def __init__(self, radius_m: float):
        self.radius_m = _require_positive(radius_m, "Sphere radius_m")

    def closest_point(self, c_o: np.ndarray) -> np.ndarray:
        d = float(np.linalg.norm(c_o))
        if d < 1e-12 * self.radius_m:
            raise ContactError("the point is at the sphere's centre: the closest point is not unique")
        return c_o * (self.radius_m / d)

    def normal(self, q_o: np.ndarray) -> np.ndarray:
        return q_o / np.linalg.norm(q_o)

    def shape_operator(self, q_o: np.ndarray) -> np.ndarray:
        n = self.normal(q_o)
        return (_I3 - np.outer(n, n)) / self.radius_m

    def gap(self, c_o: np.ndarray, radius: float) -> float:
        return float(np.linalg.norm(c_o)) - self.radius_m - radius

    def parametrisation(self, u: np.ndarray) -> tuple[np.ndarray, ...]:
        """(x, x_u₁, x_u₂, x_u₁u₁, x_u₁u₂, x_u₂u₂) [m]."""
        r = self.radius_m
        c1, s1, c2, s2 = math.cos(u[0]), math.sin(u[0]), math.cos(u[1]), math.sin(u[1])
        x = r * np.array([c2 * c1, c2 * s1, s2])
        x1 = r * np.array([-c2 * s1, c2 * c1, 0.0])
        x2 = r * np.array([-s2 * c1, -s2 * s1, c2])
        x11 = r * np.array([-c2 * c1, -c2 * s1, 0.0])
        x12 = r * np.array([s2 * s1, -s2 * c1, 0.0])
        return x, x1, x2, x11, x12, -x

    def coordinates(self, q_o: np.ndarray) -> np.ndarray:
        """u = (longitude, latitude) of the direction of q_o [rad]."""
        n = q_o / np.linalg.norm(q_o)
        return np.array([math.atan2(n[1], n[0]), math.asin(max(-1.0, min(1.0, n[2])))])


class Cylinder(Surface):
    """Lateral surface of the cylinder of radius R [m] about the z axis of {o}.

    Contact search treats the side as infinite; the usable axial band z_min ≤ q_z ≤ z_max enters only as
    :meth:`usable_margin` (the I5 constraint of mechanics.md §4). Parametrisation u = (θ, z):
    M = diag(R, 1), K = diag(1/R, 0), T = 0.
    """

    def __init__(self, radius_m: float, z_min_m: float = -math.inf, z_max_m: float = math.inf):
        self.radius_m = _require_positive(radius_m, "Cylinder radius_m")
        if math.isnan(z_min_m) or math.isnan(z_max_m) or not z_min_m < z_max_m:
            raise InvalidInputError(
                f"Cylinder needs z_min_m < z_max_m, got z_min_m={z_min_m}, z_max_m={z_max_m}"
            )
        self.z_min_m = float(z_min_m)
        self.z_max_m = float(z_max_m)

    def closest_point(self, c_o: np.ndarray) -> np.ndarray:
        d = math.hypot(c_o[0], c_o[1])
        if d < 1e-12 * self.radius_m:
            raise ContactError("the point is on the cylinder's axis: the closest point is not unique")
        s = self.radius_m / d
        return np.array([c_o[0] * s, c_o[1] * s, c_o[2]])

    def normal(self, q_o: np.ndarray) -> np.ndarray:
        d = math.hypot(q_o[0], q_o[1])
        return np.array([q_o[0] / d, q_o[1] / d, 0.0])

    def shape_operator(self, q_o: np.ndarray) -> np.ndarray:
        n = self.normal(q_o)
        S = _I3 - np.outer(n, n)
        S[2, 2] = 0.0
        return S / self.radius_m

    def gap(self, c_o: np.ndarray, radius: float) -> float:
        return math.hypot(c_o[0], c_o[1]) - self.radius_m - radius

    def usable_margin(self, q_o: np.ndarray) -> tuple[float, np.ndarray]:
        """g = min(q_z − z_min, z_max − q_z) [m] and its gradient."""
        lo, hi = q_o[2] - self.z_min_m, self.z_max_m - q_o[2]
        return (float(lo), _EZ.copy()) if lo <= hi else (float(hi), -_EZ)

    def parametrisation(self, u: np.ndarray) -> tuple[np.ndarray, ...]:
        """(x, x_u₁, x_u₂, x_u₁u₁, x_u₁u₂, x_u₂u₂) [m]."""
        R, c, s = self.radius_m, math.cos(u[0]), math.sin(u[0])
        z = np.zeros(3)
        x = np.array([R * c, R * s, u[1]])
        return x, np.array([-R * s, R * c, 0.0]), _EZ.copy(), np.array([-R * c, -R * s, 0.0]), z, z

    def coordinates(self, q_o: np.ndarray) -> np.ndarray:
        """u = (θ, z) of the surface point q_o [rad, m]."""
        return np.array([math.atan2(q_o[1], q_o[0]), q_o[2]])


class ImplicitSurface(Surface):
    """The surface φ(x) = 0 of {o}, with φ < 0 inside; ``grad`` and ``hess`` are ∇φ and ∇²φ.

    n = ∇φ/‖∇φ‖ and S = P∇²φP/‖∇φ‖ with P = I − nnᵀ (mechanics.md §2.2). The closest point to c solves the
    Lagrange conditions q − c + λ∇φ(q) = 0, φ(q) = 0 by Newton's method, started from a Newton projection
    of c onto the surface along ∇φ.
    """

    def __init__(
        self,
        phi: Callable[[np.ndarray], float],
        grad: Callable[[np.ndarray], np.ndarray],
        hess: Callable[[np.ndarray], np.ndarray],
        tol_m: float = 1e-13,
        max_iter: int = 50,
    ):
        self.phi, self.grad, self.hess = phi, grad, hess
        self.tol_m = tol_m
        self.max_iter = max_iter

    def normal(self, q_o: np.ndarray) -> np.ndarray:
        g = self.grad(q_o)
        return g / np.linalg.norm(g)

    def shape_operator(self, q_o: np.ndarray) -> np.ndarray:
        g = self.grad(q_o)
        gn = np.linalg.norm(g)
        n = g / gn
        P = _I3 - np.outer(n, n)
        return P @ self.hess(q_o) @ P / gn

    def _project(self, c: np.ndarray) -> np.ndarray:
        q = np.array(c, dtype=float)
        for _ in range(self.max_iter):
            g = self.grad(q)
            step = self.phi(q) / (g @ g)
            q = q - step * g
            if abs(step) * np.linalg.norm(g) < self.tol_m:
                break
        return q

    def closest_point(self, c_o: np.ndarray) -> np.ndarray:
        c = require_finite(c_o, "point for the closest-point search")
        q = self._project(c)
        g = self.grad(q)
        lam = -float((q - c) @ g) / float(g @ g)
        for _ in range(self.max_iter):
            g = self.grad(q)
            r = np.concatenate([q - c + lam * g, [self.phi(q)]])
            Jm = np.zeros((4, 4))
            Jm[:3, :3] = _I3 + lam * self.hess(q)
            Jm[:3, 3] = g
            Jm[3, :3] = g
            try:
                d = np.linalg.solve(Jm, -r)
            except np.linalg.LinAlgError:
                break
            # Keep q on the surface branch nearest c: never let a step grow by more than the distance.
            scale = max(np.linalg.norm(q - c), self.tol_m)
            if np.linalg.norm(d[:3]) > scale:
                d *= scale / np.linalg.norm(d[:3])
            q, lam = q + d[:3], lam + d[3]
            if np.linalg.norm(d[:3]) < self.tol_m:
                q = self._project(q)
                return q
        raise ContactError(f"closest-point search on the implicit surface did not converge from {c}")


class Ellipsoid(ImplicitSurface):
    """Ellipsoid Σ x_i²/a_i² = 1 with semi-axes a [m] along the axes of {o}.

    The closest point to c is q_i = a_i² c_i/(a_i² + t), with t the root of
    h(t) = Σ a_i² c_i²/(a_i² + t)² − 1, which is decreasing on t > −min a_i²; found by safeguarded Newton.
    """

    def __init__(self, semi_axes_m: np.ndarray):
        a = require_finite(semi_axes_m, "Ellipsoid semi_axes_m")
        if a.shape != (3,) or np.any(a <= 0.0):
            raise InvalidInputError(f"Ellipsoid semi_axes_m must be 3 positive lengths, got {a}")
        self.semi_axes_m = a
        a2 = a * a
        inv2 = 1.0 / a2
        super().__init__(
            phi=lambda x: float(x @ (inv2 * x)) - 1.0,
            grad=lambda x: 2.0 * inv2 * x,
            hess=lambda x: np.diag(2.0 * inv2),
        )
        self._a2 = a2

    def closest_point(self, c_o: np.ndarray) -> np.ndarray:
        c = require_finite(c_o, "point for the closest-point search")
        a2 = self._a2
        w = a2 * c * c

        def h(t: float) -> tuple[float, float]:
            d = a2 + t
            return float(np.sum(w / d**2)) - 1.0, float(-2.0 * np.sum(w / d**3))

        # h is convex and decreasing, so Newton started left of the root (h > 0) increases monotonically
        # to it. Outside the ellipsoid h(0) > 0; inside, halve towards −min a² until h > 0.
        t, lo = 0.0, -float(a2.min())
        for _ in range(60):
            if h(t)[0] >= 0.0:
                break
            t = 0.5 * (t + lo)
        else:
            raise ContactError(f"closest point on the ellipsoid is not unique for the centre point {c}")
        for _ in range(100):
            val, der = h(t)
            step = -val / der
            t += step
            if abs(step) <= 1e-15 * max(1.0, abs(t)):
                break
        return a2 * c / (a2 + t)


_KINDS = {Plane: "plane", Sphere: "sphere", Cylinder: "cylinder", Ellipsoid: "ellipsoid"}


def surface_kind(surface: Surface) -> str:
    """The closed-form kind of a surface: "plane", "sphere", "cylinder" or "ellipsoid" for exactly those
    classes, "given" for anything else.

    The exact type decides, not ``isinstance``: a subclass may override the shape operator or the usable
    margin, so only the class itself may be replaced by its closed forms (as the compiled assembly does).
    """
    return _KINDS.get(type(surface), "given")


@dataclass(frozen=True)
class Fingertip:
    """Hemispherical compliant fingertip (Visiflex dome), in its frame {f} whose origin is the dome centre.

    Attributes:
        radius_m: dome radius r [m] (Visiflex: 12.7 mm).
        dome_axis_f: unit axis a_f of the dome in {f}; the pole is at r·a_f.
        cap_half_angle_rad: half angle γ_max of the sensed cap about a_f [rad] (mechanics.md I4).
    """

    radius_m: float = 0.0127
    dome_axis_f: tuple[float, float, float] | np.ndarray = (0.0, 0.0, 1.0)
    cap_half_angle_rad: float = math.radians(60.0)
    _axis: np.ndarray = field(init=False, repr=False, compare=False)

    def __post_init__(self) -> None:
        _require_positive(self.radius_m, "Fingertip radius_m")
        a = require_finite(self.dome_axis_f, "Fingertip dome_axis_f")
        if a.shape != (3,) or np.linalg.norm(a) < 1e-12:
            raise InvalidInputError(f"Fingertip dome_axis_f must be a nonzero 3-vector, got {a}")
        g = float(require_finite(self.cap_half_angle_rad, "Fingertip cap_half_angle_rad"))
        if not 0.0 < g <= math.pi:
            raise InvalidInputError(f"Fingertip cap_half_angle_rad must be in (0, π], got {g}")
        object.__setattr__(self, "_axis", a / np.linalg.norm(a))

    @property
    def axis_f(self) -> np.ndarray:
        """The unit dome axis a_f in {f}."""
        return self._axis

    @property
    def surface(self) -> Sphere:
        """The dome as a :class:`Sphere` in {f} (for the §2.3 parametrised form)."""
        return Sphere(self.radius_m)

    def shape_operator_world(self, n_w: np.ndarray) -> np.ndarray:
        """S_f = (I − nnᵀ)/r for the object normal n at the contact (the dome's own normal is −n) [1/m]."""
        return (_I3 - np.outer(n_w, n_w)) / self.radius_m

    def contact_direction(self, T_wf: np.ndarray, n_w: np.ndarray) -> np.ndarray:
        """ν = −R_wfᵀ n: the unit direction from the dome centre to the contact, in {f}."""
        return -(T_wf[:3, :3].T @ n_w)

    def center_from_contact(self, p_w: np.ndarray, n_w: np.ndarray) -> np.ndarray:
        """Dome centre c = p + r n for a contact at p with object normal n [m]."""
        return p_w + self.radius_m * n_w

    def cap_margin(self, nu_f: np.ndarray) -> float:
        """a_f·ν − cos γ_max: nonnegative when the contact is on the sensed cap."""
        return float(self._axis @ nu_f) - math.cos(self.cap_half_angle_rad)
