"""The fast rate equations (qproll.mechanics_fast) against finger_terms/assemble (the reference).

Agreement is asserted per array, relative to the array's largest entry: |fast − ref| ≤ 1e-12·max|ref|
(an all-zero reference must be reproduced exactly). The random states cover every branch of the
reference: flexure rotations of 0, below and above the series switch (θ = 1), above π/2 (the log's
axis from the symmetric part) and near π; contact normals on both sides of the tangent-basis switch;
every surface the compiled function evaluates itself and one it does not.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from qproll._codegen_cache import compile_or_reason
from qproll.mechanics import rates
from qproll.mechanics.errors import ContactError
from qproll.mechanics.flexure import spring_wrench
from qproll.mechanics.grasp import EnvironmentJoint, FingerState, GraspState
from qproll.mechanics.lie import exp_se3, inv_pose
from qproll.mechanics.surfaces import Cylinder, Ellipsoid, Fingertip, ImplicitSurface, Plane, Sphere
from qproll.mechanics_fast import RateSystemBuilder

from .conftest import random_grasp, random_pose, random_rotation, random_spd

RTOL = 1e-12
KINDS = ("free", "hinge", "screw", "prismatic")
ANGLES = (0.0, 1e-7, 0.05, 0.9, 1.2, 2.0, 3.0)  # flexure rotation angles [rad]


class ScaledSphere(Sphere):
    """A Sphere subclass with another shape operator: must be evaluated by the surface, not inline."""

    def shape_operator(self, q_o):
        return 0.5 * super().shape_operator(q_o)


def implicit_sphere(R: float) -> ImplicitSurface:
    return ImplicitSurface(
        lambda x: float(x @ x) / R**2 - 1.0, lambda x: 2.0 * x / R**2, lambda x: 2.0 * np.eye(3) / R**2
    )


SURFACES = (
    Sphere(0.04),
    Cylinder(0.03),
    Ellipsoid(np.array([0.05, 0.04, 0.03])),
    Plane(),
    implicit_sphere(0.035),
    ScaledSphere(0.045),
)


def env_of(kind: str, rng: np.random.Generator) -> EnvironmentJoint:
    if kind == "free":
        return EnvironmentJoint()
    return EnvironmentJoint(kind, rng.normal(size=3), rng.normal(size=3) * 0.02, 0.003)


def random_state(rng: np.random.Generator, n: int, kind: str, surface, angles) -> GraspState:
    """Contacts on the surface, dome centres at p + r n, flexure deflections of the given rotation angles
    (random axes, a few mm of translation) and F_con from the flexure law; not an equilibrium (the rate
    equations do not need one)."""
    T_wo = random_pose(rng, 0.05)
    R_o, t_o = T_wo[:3, :3], T_wo[:3, 3]
    fingers = []
    for i in range(n):
        d = rng.normal(size=3)
        if i == 0:
            d = R_o.T @ np.array([1.0, 0.05, -0.05])  # world normal near x: the other tangent basis
        q = surface.closest_point(0.06 * d / np.linalg.norm(d)) if not isinstance(surface, Plane) else None
        if q is None:
            q = np.array([*rng.normal(size=2) * 0.02, 0.0])
        p = R_o @ q + t_o
        nrm = R_o @ surface.normal(q)
        tip = Fingertip(0.0127, tuple(rng.normal(size=3)))
        T_wf = np.eye(4)
        T_wf[:3, :3] = random_rotation(rng)
        T_wf[:3, 3] = p + tip.radius_m * nrm
        axis = rng.normal(size=3)
        X = np.concatenate([angles[i] * axis / np.linalg.norm(axis), rng.normal(size=3) * 0.003])
        T_wf0 = T_wf @ inv_pose(exp_se3(X))
        T_af0 = random_pose(rng, 0.02)
        K = random_spd(rng)
        F = spring_wrench(T_wf0, T_wf, K)
        fingers.append(FingerState(T_wf0 @ inv_pose(T_af0), T_af0, T_wf, K, tip, p, nrm, F))
    return GraspState(
        T_wo=T_wo,
        surface=surface,
        mass_kg=float(rng.uniform(0.0, 0.3)),
        com_o=rng.normal(size=3) * 0.005,
        gravity_w=np.array([0.0, 0.0, -9.81]),
        env=env_of(kind, rng),
        fingers=fingers,
        check=False,
    )


def assert_close(fast: np.ndarray, ref: np.ndarray, what: str) -> None:
    assert fast.shape == ref.shape, what
    assert np.all(np.isfinite(fast)), what
    if ref.size == 0:
        return
    scale = float(np.abs(ref).max())
    err = float(np.abs(fast - ref).max())
    assert err <= RTOL * scale, f"{what}: max error {err:.3e}, relative {err / max(scale, 1e-300):.3e}"


def assert_same_rates(terms, system, state: GraspState) -> None:
    ref_terms = rates.finger_terms(state)
    ref = rates.assemble(state, terms=ref_terms)
    for name in ("Omega_fo", "Omega_a", "D", "S", "N", "W_g"):
        assert_close(getattr(system, name), getattr(ref, name), name)
    assert len(system.terms) == len(terms) == state.n_fingers
    for i, (t, r) in enumerate(zip(terms, ref_terms, strict=True)):
        for name in r.__dataclass_fields__:
            assert_close(getattr(t, name), getattr(r, name), f"finger {i} {name}")


def stacked(state: GraspState) -> list[np.ndarray]:
    return [np.array([getattr(f, a) for f in state.fingers]) for a in ("T_wa", "T_wf", "p_w", "n_w", "F_con")]


@pytest.mark.parametrize("kind", KINDS)
@pytest.mark.parametrize("n", [1, 2, 3, 4])
def test_compiled_matches_reference(n: int, kind: str) -> None:
    builder = RateSystemBuilder(n, kind)
    assert builder.backend == "compiled", builder.note
    rng = np.random.default_rng(1000 * n + KINDS.index(kind))
    # one builder, many states: each build must overwrite everything the previous one wrote
    for j, surface in enumerate(SURFACES):
        angles = [ANGLES[(j + i) % len(ANGLES)] for i in range(n)]
        state = random_state(rng, n, kind, surface, angles)
        terms, system = builder.build(state)
        assert_same_rates(terms, system, state)


@pytest.mark.parametrize("kind", ["free", "screw"])
def test_build_arrays_matches_reference(kind: str) -> None:
    rng = np.random.default_rng(7)
    n = 3
    for backend in ("compiled", "interpreted", "numpy"):
        builder = RateSystemBuilder(n, kind, backend=backend)
        for surface in SURFACES:
            state = random_state(rng, n, kind, surface, ANGLES[2:5])
            builder.set_constants_from_state(state)
            terms, system = builder.build_arrays(state.T_wo, *stacked(state))
            assert_same_rates(terms, system, state)


def test_every_flexure_angle_and_both_tangent_bases() -> None:
    """All angles on every finger of a 4-finger free grasp, on a sphere whose contacts cover |n_x| ≥ 0.9."""
    builder = RateSystemBuilder(4, "free")
    rng = np.random.default_rng(3)
    seen_x = seen_other = 0
    for a in ANGLES:
        state = random_state(rng, 4, "free", Sphere(0.04), [a] * 4)
        nx = np.array([abs(f.n_w[0]) for f in state.fingers])
        seen_x += int(np.sum(nx >= 0.9))
        seen_other += int(np.sum(nx < 0.9))
        assert_same_rates(*builder.build(state), state)
    assert seen_x > 0 and seen_other > 0


def test_approximate_stiffness_matches_reference() -> None:
    """exact=False (J_l⁻¹ := I) against finger_terms(exact=False)."""
    builder = RateSystemBuilder(3, "hinge", exact=False)
    state = random_state(np.random.default_rng(5), 3, "hinge", Cylinder(0.03), [0.3, 1.5, 2.5])
    terms, system = builder.build(state)
    ref_terms = rates.finger_terms(state, exact=False)
    assert_close(system.Omega_fo, rates.assemble(state, exact=False, terms=ref_terms).Omega_fo, "Omega_fo")
    for t, r in zip(terms, ref_terms, strict=True):
        assert_close(t.K, r.K, "K")
    assert np.abs(terms[2].K - rates.finger_terms(state)[2].K).max() > 1e-3 * np.abs(terms[2].K).max()


def test_numpy_backend_is_the_reference() -> None:
    state = random_state(
        np.random.default_rng(11), 2, "prismatic", Ellipsoid(np.array([0.05, 0.04, 0.03])), [0.1, 2.2]
    )
    builder = RateSystemBuilder(2, "prismatic", backend="numpy")
    assert builder.backend == "numpy"
    terms, system = builder.build(state)
    ref = rates.assemble(state)
    np.testing.assert_array_equal(system.Omega_fo, ref.Omega_fo)
    np.testing.assert_array_equal(terms[1].C, ref.terms[1].C)


class Concave(Sphere):
    """The inside of a sphere of the fingertip's radius: a conforming contact (no rolling map)."""

    def shape_operator(self, q_o):
        return -super().shape_operator(q_o)


@pytest.mark.parametrize("backend", ["compiled", "interpreted", "numpy"])
def test_conforming_contact_names_the_finger(backend: str) -> None:
    rng = np.random.default_rng(2)
    state = random_state(rng, 3, "hinge", Concave(0.0127), [0.1, 0.2, 0.3])
    with pytest.raises(ContactError, match="conforming contact at finger 0"):
        rates.finger_terms(state)
    with pytest.raises(ContactError, match="conforming contact at finger 0"):
        RateSystemBuilder(3, "hinge", backend=backend).build(state)


def test_fallback_without_compiler(monkeypatch, tmp_path) -> None:
    """No compiler (CC names a missing command, empty cache): casadi's interpreter runs the same graph,
    the note says why; "compiled" raises."""
    monkeypatch.delenv("QPROLL_CACHE", raising=False)  # it would take precedence
    monkeypatch.setenv("XDG_CACHE_HOME", str(tmp_path))
    monkeypatch.setenv("CC", str(tmp_path / "no-such-cc"))
    builder = RateSystemBuilder(3, "hinge")
    assert builder.backend == "interpreted"
    assert "not available" in builder.note and "no C compiler" in builder.note
    rng = np.random.default_rng(4)
    for surface in SURFACES[:2] + SURFACES[-1:]:
        state = random_state(rng, 3, "hinge", surface, [0.1, 1.3, 2.9])
        assert_same_rates(*builder.build(state), state)
    with pytest.raises(RuntimeError, match="no C compiler"):
        RateSystemBuilder(3, "hinge", backend="compiled")


def test_fallback_when_compilation_fails(monkeypatch, tmp_path) -> None:
    """A compiler that fails: the interpreter is used, the note carries the failure, no file is left."""
    monkeypatch.delenv("QPROLL_CACHE", raising=False)  # it would take precedence
    monkeypatch.setenv("XDG_CACHE_HOME", str(tmp_path))
    monkeypatch.setenv("CC", "false")
    builder = RateSystemBuilder(2, "free")
    assert builder.backend == "interpreted"
    assert "compilation" in builder.note and "failed" in builder.note
    assert list((tmp_path / "qproll" / "codegen").iterdir()) == []


def test_cache_is_keyed_by_source(monkeypatch, tmp_path) -> None:
    """A second compile of the same function is a cache hit; another function gets another file."""
    import casadi as ca

    monkeypatch.delenv("QPROLL_CACHE", raising=False)  # it would take precedence
    monkeypatch.setenv("XDG_CACHE_HOME", str(tmp_path))
    x = ca.SX.sym("x", 2)
    f1 = ca.Function("qproll_test_f", [x], [ca.sin(x) * 2.0])
    f2 = ca.Function("qproll_test_f", [x], [ca.cos(x) * 2.0])
    p1, note1 = compile_or_reason(f1)
    if p1 is None:
        pytest.skip(f"no working C compiler here: {note1}")
    p1b, note1b = compile_or_reason(f1)
    p2, _ = compile_or_reason(f2)
    assert p1b == p1 and note1b.startswith("cached")
    assert p2 != p1 and p2 is not None
    ext = ca.external("qproll_test_f", str(p2))
    assert float(ext(np.array([0.3, 0.0]))[0]) == pytest.approx(2.0 * math.cos(0.3), abs=1e-15)


def test_feedforward_from_the_builder() -> None:
    """rates.feedforward on the builder's system gives the joint rates of the reference."""
    state = random_grasp(2, n=3)
    J = np.random.default_rng(6).normal(size=(18, 9))
    V_des = np.array([0.1, -0.2, 0.3, 0.01, 0.0, -0.02])
    _, system = RateSystemBuilder(3, state.env.kind).build(state)
    ref = rates.feedforward(state, V_des, J)
    fast = rates.feedforward(None, V_des, J, system=system)
    assert np.abs(fast - ref).max() <= 1e-9 * np.abs(ref).max()


def test_outside_the_bundle_fixed_object_five_fingers() -> None:
    """A size outside the shared library (5 fingers) on a "fixed" joint (k = 0, S empty, N = I₆)."""
    builder = RateSystemBuilder(5, "fixed")
    assert builder.backend == "compiled", builder.note
    rng = np.random.default_rng(9)
    state = random_state(rng, 5, "free", Ellipsoid(np.array([0.05, 0.04, 0.03])), list(ANGLES[1:6]))
    state.env = EnvironmentJoint("fixed")
    assert_same_rates(*builder.build(state), state)
