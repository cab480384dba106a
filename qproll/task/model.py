"""The task's mechanics objects, made in one place: the object's surface and signed distance, its
environment joint, and the initial contact targets (for the feasibility check and the plant alike).

The object is the solid the plant simulates: a box is a *rounded* box, the Minkowski sum of an inner box
(half sizes h − e) and a ball of the edge radius e (docs/sim.md §Composition), so its surface, signed
distance and contact normals are the rounded box's, edges and corners included.
"""

from __future__ import annotations

import math

import numpy as np

from qproll.mechanics.errors import InvalidInputError
from qproll.mechanics.grasp import EnvironmentJoint
from qproll.mechanics.surfaces import Cylinder, Ellipsoid, Sphere, Surface
from qproll.task.schema import (
    BoxShape,
    CylinderShape,
    EllipsoidShape,
    FingertipConfig,
    GraspContactConfig,
    Shape,
    SphereShape,
    TaskConfig,
)

__all__ = [
    "TIP_HINGE_ARMATURE",
    "contact_target",
    "environment_from_task",
    "initial_contacts",
    "object_sdf",
    "surface_from_task",
    "tip_inertia",
]

# Rotor-like inertia on the flexure hinges [kg·m²], a reflected inertia of the dome–flexure assembly: it
# raises the tip's rotational inertia so that the explicitly integrated rotational flexure modes stay
# stable at a 1 ms step (docs/sim.md §Stability). The plant's model and the time-step check both use it.
TIP_HINGE_ARMATURE = 2e-6
# Bisection steps for a box contact: the bracket [0, ‖h‖] shrinks below 1e-18 m (rounding decides).
_BISECTION_STEPS = 64


def surface_from_task(task: TaskConfig) -> Surface:
    """The object's surface in {o} as the controller models it; a cylinder's usable band becomes its I5
    margin. Boxes have no controller model (they are plant objects only)."""
    sh = task.object.shape
    if sh.type == "cylinder":
        band = sh.usable_half_length_m if sh.usable_half_length_m is not None else sh.half_length_m
        return Cylinder(sh.radius_m, -band, band)
    if sh.type == "sphere":
        return Sphere(sh.radius_m)
    if sh.type == "ellipsoid":
        return Ellipsoid(np.array(sh.semi_axes_m))
    raise InvalidInputError(f"the controller has no surface model for object shape {sh.type!r}")


def environment_from_task(task: TaskConfig) -> EnvironmentJoint:
    """The object's environment joint (axis and point in {w} [m], screw pitch [m/rad])."""
    env = task.object.environment
    return EnvironmentJoint(env.type, np.array(env.axis), np.array(env.point_m), env.pitch_m_per_rad)


def tip_inertia(fingertip: FingertipConfig) -> np.ndarray:
    """The fingertip's inertia on its flexure coordinates, ordered like K (ω, v): a solid ball of the
    dome's mass and radius about its centre plus :data:`TIP_HINGE_ARMATURE` for rotation, the mass for
    translation [kg·m², kg]."""
    m, r = fingertip.mass_kg, fingertip.radius_m
    return np.array([0.4 * m * r * r + TIP_HINGE_ARMATURE] * 3 + [m] * 3)


def object_sdf(shape: Shape, c_o: np.ndarray) -> float:
    """Signed distance [m] from the point ``c_o`` (object frame) to the object's surface, > 0 outside:
    :meth:`qproll.mechanics.surfaces.Surface.gap` for cylinders (lateral surface), spheres and ellipsoids,
    the rounded-box distance for boxes."""
    c_o = np.asarray(c_o, dtype=float)
    if isinstance(shape, BoxShape):
        e = shape.edge_radius_m
        d = np.abs(c_o) - (np.array(shape.half_sizes_m) - e)
        return float(np.linalg.norm(np.maximum(d, 0.0)) + min(d.max(), 0.0)) - e
    if isinstance(shape, CylinderShape):
        surface: Surface = Cylinder(shape.radius_m)
    elif isinstance(shape, EllipsoidShape):
        surface = Ellipsoid(np.array(shape.semi_axes_m))
    else:
        surface = Sphere(shape.radius_m)
    return surface.gap(c_o, 0.0)


def contact_target(shape: Shape, contact: GraspContactConfig) -> tuple[np.ndarray, np.ndarray]:
    """The initial contact point and the object's outward unit normal there, in {o} [m, -].

    Cylinder: at ``azimuth_rad`` about z and ``height_m`` along z. Other shapes: where the ray from the
    centre along ``direction`` leaves the surface. The normal is the gradient of :func:`object_sdf` there.
    """
    if isinstance(shape, CylinderShape):
        a = float(contact.azimuth_rad or 0.0)
        n = np.array([math.cos(a), math.sin(a), 0.0])
        return np.array([shape.radius_m * n[0], shape.radius_m * n[1], contact.height_m]), n
    d = np.array(contact.direction, dtype=float)
    d /= np.linalg.norm(d)
    if isinstance(shape, SphereShape):
        return shape.radius_m * d, d
    if isinstance(shape, EllipsoidShape):
        a = np.array(shape.semi_axes_m)
        p = d / math.sqrt(float(np.sum((d / a) ** 2)))
        n = p / a**2
        return p, n / np.linalg.norm(n)
    # Rounded box: its signed distance is convex and negative at the centre, so along the ray it has
    # one root; bisect for it. The gradient there points from the nearest inner-box point.
    lo, hi = 0.0, float(np.linalg.norm(shape.half_sizes_m))
    for _ in range(_BISECTION_STEPS):
        mid = 0.5 * (lo + hi)
        lo, hi = (mid, hi) if object_sdf(shape, mid * d) < 0.0 else (lo, mid)
    p = 0.5 * (lo + hi) * d
    core = np.array(shape.half_sizes_m) - shape.edge_radius_m
    n = p - np.clip(p, -core, core)
    return p, n / np.linalg.norm(n)


def initial_contacts(task: TaskConfig) -> tuple[np.ndarray, np.ndarray]:
    """The initial contact points and the object's outward normals there, in {w} at the task's object
    pose, one row per finger in the task's finger order, from ``initial_grasp.contacts`` ((n, 3) [m],
    (n, 3) [-])."""
    T_wo = task.object.pose.matrix()
    R_wo, p_wo = T_wo[:3, :3], T_wo[:3, 3]
    by_name = {c.finger: c for c in task.initial_grasp.contacts or []}
    p_w, n_w = np.zeros((len(task.hand.fingers), 3)), np.zeros((len(task.hand.fingers), 3))
    for i, f in enumerate(task.hand.fingers):
        p_o, n_o = contact_target(task.object.shape, by_name[f.name])
        p_w[i], n_w[i] = R_wo @ p_o + p_wo, R_wo @ n_o
    return p_w, n_w
