"""One snapshot of a grasp: object, environment joint, and per finger anchor, flexure, tip and contact.

Frames and signs (docs/mechanics.md §1): all vectors are world-frame; F_con is the wrench the fingertip
applies to the object (= the flexure wrench on the fingertip, §3.2), n_w is the object's outward normal at
the contact, F_ext is the wrench of the environment on the object, all (m, f) about the world origin.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field

import numpy as np

from qproll.mechanics.errors import (
    ContactError,
    InvalidInputError,
    require_finite,
    require_pose,
    require_shape,
    require_spd,
)
from qproll.mechanics.flexure import spring_wrench
from qproll.mechanics.lie import skew
from qproll.mechanics.surfaces import Fingertip, Surface, contact_on_object

__all__ = [
    "GRAVITY_W",
    "EnvironmentJoint",
    "FingerState",
    "GraspState",
    "ObjectLoad",
    "grasp_from_poses",
    "gravity_wrench",
]

# Gravity in the world frame [m/s²]: the one value the controller, the equilibrium solver and the plant share.
GRAVITY_W = np.array([0.0, 0.0, -9.81])
GRAVITY_W.flags.writeable = False

JOINT_KINDS = ("free", "hinge", "screw", "prismatic", "fixed")


@dataclass
class EnvironmentJoint:
    """The joint between the object and the world (mechanics.md §5); a fixed support.

    Attributes:
        kind: "free" (no joint, S = I₆), "hinge", "screw", "prismatic", or "fixed" (object held, S empty;
            used to ask for the support wrench at a given object pose).
        axis_w: joint axis â (world), normalised on construction.
        point_w: a point q on the axis (world) [m].
        pitch_m_per_rad: screw pitch h = lead/2π [m/rad]; axial velocity hζ.

    Derived: ``S`` (6×k twist basis, V_o = Sζ), ``N`` (6×(6−k) orthonormal basis of null(Sᵀ), the support
    wrench is F_sup = Nλ). Any joint-axis wrench F_axis (friction, preload, a desired torque, Sᵀ F_axis = τ)
    is an input of the rate equations, given as its rate Ḟ_axis (default 0).
    """

    kind: str = "free"
    axis_w: np.ndarray = field(default_factory=lambda: np.array([0.0, 0.0, 1.0]))
    point_w: np.ndarray = field(default_factory=lambda: np.zeros(3))
    pitch_m_per_rad: float = 0.0
    _S: np.ndarray = field(init=False, repr=False, compare=False)
    _N: np.ndarray = field(init=False, repr=False, compare=False)

    def __post_init__(self) -> None:
        if self.kind not in JOINT_KINDS:
            raise InvalidInputError(f"environment joint kind must be one of {JOINT_KINDS}, got {self.kind!r}")
        a = require_shape(self.axis_w, (3,), "environment joint axis_w")
        if np.linalg.norm(a) < 1e-9:
            raise InvalidInputError("environment joint axis_w must be a nonzero vector")
        a = a / np.linalg.norm(a)
        q = require_shape(self.point_w, (3,), "environment joint point_w")
        h = float(require_finite(self.pitch_m_per_rad, "environment joint pitch_m_per_rad"))
        self.axis_w, self.point_w, self.pitch_m_per_rad = a, q, h
        if self.kind == "free":
            S = np.eye(6)
        elif self.kind == "fixed":
            S = np.zeros((6, 0))
        elif self.kind == "prismatic":
            S = np.concatenate([np.zeros(3), a])[:, None]
        else:
            v = np.cross(q, a) + (h * a if self.kind == "screw" else 0.0)
            S = np.concatenate([a, v])[:, None]
        k = S.shape[1]
        if k == 6:
            N = np.zeros((6, 0))
        elif k == 0:
            N = np.eye(6)
        else:
            N = np.linalg.svd(S.T)[2][k:].T.copy()
        S.flags.writeable = False
        N.flags.writeable = False
        self._S, self._N = S, N

    @property
    def S(self) -> np.ndarray:
        """6×k twist basis of the joint (world): V_o = Sζ."""
        return self._S

    @property
    def N(self) -> np.ndarray:
        """6×(6−k) orthonormal basis of null(Sᵀ): the support wrench is F_sup = Nλ."""
        return self._N

    @property
    def k(self) -> int:
        """Degrees of freedom of the joint."""
        return self._S.shape[1]


def gravity_wrench(mass_kg: float, gravity_w: np.ndarray, com_w: np.ndarray) -> np.ndarray:
    """F_g = (c × mg, mg): the object's weight at its centre of mass c (world) [N·m, N] (mechanics.md §3.5)."""
    mg = mass_kg * gravity_w
    return np.concatenate([np.cross(com_w, mg), mg])


@dataclass(frozen=True)
class ObjectLoad:
    """What loads the object besides the fingers (mechanics.md §3.5, §5): its weight at the centre of mass,
    and its joint to the world with the wrench given there. Its fields are the keyword arguments
    ``**load`` of :func:`~qproll.mechanics.equilibrium.anchors_for_grip` and
    :func:`~qproll.mechanics.equilibrium.static_equilibrium`; the defaults are resolved on construction.

    Attributes:
        mass_kg: object mass m [kg].
        com_o: centre of mass in {o} [m] (default the origin of {o}).
        gravity_w: g [m/s²] (default :data:`GRAVITY_W`).
        env: the joint to the world (default free).
        F_ext: free object only: the given wrench of the environment on the object [N·m, N] (default 0).
        F_axis: with a joint only: the given joint-axis wrench [N·m, N] (default 0); the support adds Nλ.
    """

    mass_kg: float = 0.0
    com_o: np.ndarray | None = None
    gravity_w: np.ndarray | None = None
    env: EnvironmentJoint | None = None
    F_ext: np.ndarray | None = None
    F_axis: np.ndarray | None = None

    def __post_init__(self) -> None:
        env = EnvironmentJoint() if self.env is None else self.env
        if env.kind == "free" and self.F_axis is not None:
            raise InvalidInputError("F_axis is for an environment joint; give F_ext for a free object")
        if env.kind != "free" and self.F_ext is not None:
            raise InvalidInputError(
                "with an environment joint give F_axis (the support wrench is solved for)"
            )
        resolved = {
            "mass_kg": float(require_finite(self.mass_kg, "object mass_kg")),
            "com_o": np.zeros(3) if self.com_o is None else require_shape(self.com_o, (3,), "com_o"),
            "gravity_w": GRAVITY_W
            if self.gravity_w is None
            else require_shape(self.gravity_w, (3,), "gravity_w"),
            "env": env,
        }
        for name, value in resolved.items():
            object.__setattr__(self, name, value)

    @property
    def F_given(self) -> np.ndarray:
        """The given wrench: F_ext for a free object, F_axis with a joint (default 0) [N·m, N]."""
        F, name = (self.F_ext, "F_ext") if self.env.kind == "free" else (self.F_axis, "F_axis")
        return np.zeros(6) if F is None else require_shape(F, (6,), name)

    def F_g(self, T_wo: np.ndarray) -> np.ndarray:
        """The gravity wrench with the object at pose T_wo [N·m, N]."""
        return gravity_wrench(self.mass_kg, self.gravity_w, T_wo[:3, :3] @ self.com_o + T_wo[:3, 3])


@dataclass
class FingerState:
    """One finger: anchor and flexure rest frame, fingertip pose, contact and contact wrench (world).

    Attributes:
        T_wa: anchor pose (last link of the finger).
        T_af0: flexure rest frame in the anchor frame.
        T_wf: fingertip pose; its origin is the dome centre [m].
        K_spr: 6×6 SPD flexure stiffness in {f0}, MR ordering [N·m/rad, N/m].
        fingertip: the dome geometry.
        p_w: contact point [m]; n_w: object's outward unit normal there.
        F_con: wrench the fingertip applies to the object, (m, f) about the world origin [N·m, N].
    """

    T_wa: np.ndarray
    T_af0: np.ndarray
    T_wf: np.ndarray
    K_spr: np.ndarray
    fingertip: Fingertip
    p_w: np.ndarray
    n_w: np.ndarray
    F_con: np.ndarray

    @property
    def T_wf0(self) -> np.ndarray:
        """Flexure rest frame in the world, T_wa T_af0."""
        return self.T_wa @ self.T_af0

    def validate(self, finger: int | None = None) -> None:
        """Raise :class:`InvalidInputError` naming the quantity and the finger on malformed input."""
        self.T_wa = require_pose(self.T_wa, "anchor pose T_wa", finger)
        self.T_af0 = require_pose(self.T_af0, "flexure rest frame T_af0", finger)
        self.T_wf = require_pose(self.T_wf, "fingertip pose T_wf", finger)
        K = require_shape(self.K_spr, (6, 6), "flexure stiffness K_spr", finger)
        self.K_spr = require_spd(K, "flexure stiffness K_spr", finger)
        if not isinstance(self.fingertip, Fingertip):
            raise InvalidInputError(f"fingertip of finger {finger} must be a Fingertip")
        self.p_w = require_shape(self.p_w, (3,), "contact point p_w", finger)
        n = require_shape(self.n_w, (3,), "contact normal n_w", finger)
        if abs(np.linalg.norm(n) - 1.0) > 1e-6:
            raise InvalidInputError(f"contact normal n_w of finger {finger} is not a unit vector: {n}")
        self.n_w = n
        self.F_con = require_shape(self.F_con, (6,), "contact wrench F_con", finger)


@dataclass
class GraspState:
    """A grasp snapshot (mechanics.md §4: what the sensors give at one tick).

    Attributes:
        T_wo: object pose. surface: object shape in {o}.
        mass_kg: object mass m [kg]; com_o: centre of mass in {o} [m]; gravity_w: g [m/s²].
        env: joint between object and world.
        fingers: the fingers in contact.
        F_ext: wrench of the environment on the object (world) [N·m, N]. ``None`` means "whatever balances
            the fingers and gravity", −(ΣF_con + F_g).
        check: validate every quantity on construction (switch off only for states built from already
            validated parts, e.g. inside a solver loop).
        contact_tol_m: the largest |gap| and contact-point mismatch accepted by the check [m]; ``None``
            skips the contact check.
    """

    T_wo: np.ndarray
    surface: Surface
    mass_kg: float
    com_o: np.ndarray
    gravity_w: np.ndarray
    env: EnvironmentJoint
    fingers: list[FingerState]
    F_ext: np.ndarray | None = None
    check: bool = field(default=True, repr=False, compare=False)
    contact_tol_m: float | None = field(default=2e-3, repr=False, compare=False)

    def __post_init__(self) -> None:
        if self.check:
            self.validate()
        if self.F_ext is None:
            self.F_ext = -(sum((f.F_con for f in self.fingers), np.zeros(6)) + self.F_g)

    def validate(self) -> None:
        """Check every quantity; raise :class:`InvalidInputError` or :class:`ContactError` naming it."""
        self.T_wo = require_pose(self.T_wo, "object pose T_wo")
        if not isinstance(self.surface, Surface):
            raise InvalidInputError(f"surface must be a Surface, got {type(self.surface).__name__}")
        m = float(require_finite(self.mass_kg, "object mass_kg"))
        if m < 0.0:
            raise InvalidInputError(f"object mass_kg must be nonnegative, got {m}")
        self.mass_kg = m
        self.com_o = require_shape(self.com_o, (3,), "object centre of mass com_o")
        self.gravity_w = require_shape(self.gravity_w, (3,), "gravity_w")
        if not isinstance(self.env, EnvironmentJoint):
            raise InvalidInputError("env must be an EnvironmentJoint")
        if len(self.fingers) < 1:
            raise InvalidInputError("a grasp needs at least one finger")
        for i, f in enumerate(self.fingers):
            f.validate(i)
        if self.F_ext is not None:
            self.F_ext = require_shape(self.F_ext, (6,), "external wrench F_ext")
        if self.contact_tol_m is not None:
            self.check_contacts(self.contact_tol_m)

    def check_contacts(self, tol_m: float) -> None:
        """Raise :class:`ContactError` if a fingertip does not touch the surface at its p_w, n_w."""
        for i, f in enumerate(self.fingers):
            c = f.T_wf[:3, 3]
            r = f.fingertip.radius_m
            _, _, gap = contact_on_object(self.surface, self.T_wo, c, r)
            if not abs(gap) <= tol_m:
                raise ContactError(
                    f"fingertip of finger {i} is not touching the surface: gap {gap * 1e3:.3f} mm "
                    f"(tolerance {tol_m * 1e3:.3f} mm)"
                )
            mismatch = float(np.linalg.norm(c - r * f.n_w - f.p_w))
            if not mismatch <= tol_m:
                raise ContactError(
                    f"contact point p_w of finger {i} is {mismatch * 1e3:.3f} mm from the dome point "
                    f"c − r n of its fingertip (tolerance {tol_m * 1e3:.3f} mm)"
                )

    @property
    def n_fingers(self) -> int:
        return len(self.fingers)

    @property
    def com_w(self) -> np.ndarray:
        """Centre of mass in the world [m]."""
        return self.T_wo[:3, :3] @ self.com_o + self.T_wo[:3, 3]

    @property
    def F_g(self) -> np.ndarray:
        """Gravity wrench on the object, (c × mg, mg) [N·m, N] (mechanics.md §3.5)."""
        return gravity_wrench(self.mass_kg, self.gravity_w, self.com_w)

    @property
    def net_wrench(self) -> np.ndarray:
        """ΣF_con + F_ext + F_g: zero in static equilibrium [N·m, N]."""
        return sum((f.F_con for f in self.fingers), np.zeros(6)) + self.F_ext + self.F_g

    def contact_moment_residuals(self) -> np.ndarray:
        """‖m_i − p_i × f_i‖ per finger: zero for a pure force at the contact [N·m]."""
        return np.array([np.linalg.norm(f.F_con[:3] - skew(f.p_w) @ f.F_con[3:]) for f in self.fingers])

    def gaps(self) -> np.ndarray:
        """Signed gap of each fingertip to the surface [m]."""
        return np.array(
            [
                contact_on_object(self.surface, self.T_wo, f.T_wf[:3, 3], f.fingertip.radius_m)[2]
                for f in self.fingers
            ]
        )


def _per_finger(x, n: int, name: str) -> list:
    if isinstance(x, Fingertip) or (isinstance(x, np.ndarray) and x.ndim == 2):
        return [x] * n
    xs = list(x)
    if len(xs) != n:
        raise InvalidInputError(f"{name} has {len(xs)} entries for {n} fingers")
    return xs


def grasp_from_poses(
    T_wo: np.ndarray,
    surface: Surface,
    T_wa_list: Sequence[np.ndarray],
    T_af0_list: Sequence[np.ndarray] | np.ndarray,
    T_wf_list: Sequence[np.ndarray],
    K_list: Sequence[np.ndarray] | np.ndarray,
    fingertips: Sequence[Fingertip] | Fingertip,
    mass_kg: float = 0.0,
    com_o: np.ndarray | None = None,
    gravity_w: np.ndarray | None = None,
    env: EnvironmentJoint | None = None,
    F_ext: np.ndarray | None = None,
    contact_tol_m: float | None = 2e-3,
) -> GraspState:
    """Build a consistent :class:`GraspState` from poses.

    p_w and n_w are the closest object point to each dome centre and the outward normal there; F_con is
    the flexure law F_spr(T_wf0, T_wf) (mechanics.md §3.1–3.2). A single ``T_af0``, ``K`` or
    ``Fingertip`` is shared by all fingers. ``F_ext=None`` balances the fingers and gravity. The state
    is a static equilibrium only if the poses are (see :mod:`qproll.mechanics.equilibrium`).
    """
    n = len(T_wa_list)
    T_af0s = _per_finger(T_af0_list, n, "T_af0_list")
    Ks = _per_finger(K_list, n, "K_list")
    tips = _per_finger(fingertips, n, "fingertips")
    if len(T_wf_list) != n:
        raise InvalidInputError(f"T_wf_list has {len(T_wf_list)} entries for {n} fingers")
    T_wo = require_pose(T_wo, "object pose T_wo")
    load = ObjectLoad(mass_kg, com_o, gravity_w, env)
    fingers = []
    for i in range(n):
        T_wa = require_pose(T_wa_list[i], "anchor pose T_wa", i)
        T_af0 = require_pose(T_af0s[i], "flexure rest frame T_af0", i)
        T_wf = require_pose(T_wf_list[i], "fingertip pose T_wf", i)
        K = require_spd(
            require_shape(Ks[i], (6, 6), "flexure stiffness K_spr", i), "flexure stiffness K_spr", i
        )
        p, nn, _ = contact_on_object(surface, T_wo, T_wf[:3, 3], tips[i].radius_m)
        F = spring_wrench(T_wa @ T_af0, T_wf, K)
        fingers.append(FingerState(T_wa, T_af0, T_wf, K, tips[i], p, nn, F))
    return GraspState(
        T_wo=T_wo,
        surface=surface,
        mass_kg=load.mass_kg,
        com_o=load.com_o,
        gravity_w=load.gravity_w,
        env=load.env,
        fingers=fingers,
        F_ext=F_ext,
        contact_tol_m=contact_tol_m,
    )
