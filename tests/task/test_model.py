"""The task's mechanics objects: contact targets on the surface the plant simulates, with the signed
distance's gradient as their normal; surfaces and environment joints from the task."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from pydantic import TypeAdapter

from qproll.mechanics.errors import InvalidInputError
from qproll.mechanics.surfaces import Cylinder, Sphere
from qproll.task.loading import load_task
from qproll.task.model import (
    contact_target,
    environment_from_task,
    initial_contacts,
    object_sdf,
    surface_from_task,
)
from qproll.task.schema import BoxShape, GraspContactConfig, Shape, SphereShape

PROBLEMS = Path(__file__).parents[2] / "problems"

SHAPES = [
    {"type": "cylinder", "radius_m": 0.03, "half_length_m": 0.04},
    {"type": "sphere", "radius_m": 0.03},
    {"type": "ellipsoid", "semi_axes_m": [0.05, 0.04, 0.03]},
    {"type": "box", "half_sizes_m": [0.03, 0.02, 0.025], "edge_radius_m": 0.004},
]


def _sdf_gradient(shape, p: np.ndarray, h: float = 1e-7) -> np.ndarray:
    return np.array(
        [(object_sdf(shape, p + h * e) - object_sdf(shape, p - h * e)) / (2 * h) for e in np.eye(3)]
    )


@pytest.mark.parametrize("shape", SHAPES, ids=lambda s: s["type"])
def test_contact_target_is_on_the_surface_with_the_sdf_gradient_as_normal(shape):
    """For directions anywhere (a box's faces, rounded edges and corners included): signed distance 0 to
    1e-9 m, and the normal equals the central-difference gradient of the signed distance."""
    s = TypeAdapter(Shape).validate_python(shape)
    rng = np.random.default_rng(7)
    directions = [*rng.normal(size=(40, 3)), np.array([1.0, 1.0, 1.0]), np.array([1.0, -1.0, 0.0])]
    for d in directions:
        c = GraspContactConfig(
            finger="f", azimuth_rad=float(rng.uniform(0, 6.3)), height_m=0.01, direction=list(d)
        )
        p, n = contact_target(s, c)
        assert abs(object_sdf(s, p)) < 1e-9
        assert abs(np.linalg.norm(n) - 1.0) < 1e-12
        np.testing.assert_allclose(n, _sdf_gradient(s, p), atol=1e-6)
        if shape["type"] != "cylinder":  # on the ray from the centre
            np.testing.assert_allclose(np.cross(p, d), 0.0, atol=1e-15)
            assert p @ d > 0.0


def test_box_contacts_are_the_rounded_box_the_plant_builds():
    """Closed forms of the rounded box (inner box h − e plus a ball e): a face centre is the sharp face's
    centre; along a diagonal the point lies on the corner ball, e from the inner corner."""
    box = BoxShape(type="box", half_sizes_m=[0.03, 0.02, 0.025], edge_radius_m=0.004)
    h, e = np.array(box.half_sizes_m), box.edge_radius_m
    p, n = contact_target(box, GraspContactConfig(finger="f", direction=[0.0, -1.0, 0.0]))
    np.testing.assert_allclose(p, [0.0, -h[1], 0.0], atol=1e-15)
    np.testing.assert_allclose(n, [0.0, -1.0, 0.0])
    d = h / np.linalg.norm(h)  # towards the sharp corner, which the rounded box cuts off
    p, n = contact_target(box, GraspContactConfig(finger="f", direction=list(d)))
    corner = h - e
    assert np.linalg.norm(p - corner) == pytest.approx(e, abs=1e-12)
    np.testing.assert_allclose(n, (p - corner) / e, atol=1e-9)
    assert np.linalg.norm(p) < np.linalg.norm(h) - 1e-3  # well inside the sharp corner


def test_initial_contacts_follow_the_object_pose():
    """World-frame targets: p_w = R p_o + o, n_w = R n_o, in the task's finger order."""
    task = load_task(PROBLEMS / "sphere_reorient.yaml")
    task.object.pose.rpy_rad = [0.3, -0.2, 1.1]
    task.object.pose.position_m = [0.01, -0.02, 0.03]
    T = task.object.pose.matrix()
    p_w, n_w = initial_contacts(task)
    by_name = {c.finger: c for c in task.initial_grasp.contacts}
    for i, f in enumerate(task.hand.fingers):
        p_o, n_o = contact_target(task.object.shape, by_name[f.name])
        np.testing.assert_allclose(p_w[i], T[:3, :3] @ p_o + T[:3, 3], atol=1e-15)
        np.testing.assert_allclose(n_w[i], T[:3, :3] @ n_o, atol=1e-15)
        assert abs(object_sdf(task.object.shape, T[:3, :3].T @ (p_w[i] - T[:3, 3]))) < 1e-12


def test_surface_and_environment_from_task():
    task = load_task(PROBLEMS / "screw.yaml")
    surface = surface_from_task(task)
    band = task.object.shape.usable_half_length_m
    assert isinstance(surface, Cylinder) and (surface.z_min_m, surface.z_max_m) == (-band, band)
    env = environment_from_task(task)
    assert env.kind == "screw" and env.pitch_m_per_rad == task.object.environment.pitch_m_per_rad
    task.object.shape = SphereShape(type="sphere", radius_m=0.02)
    assert isinstance(surface_from_task(task), Sphere)
    task.object.shape = BoxShape(type="box", half_sizes_m=[0.03, 0.03, 0.03])
    with pytest.raises(InvalidInputError, match="no surface model"):
        surface_from_task(task)
