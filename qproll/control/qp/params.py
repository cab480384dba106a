"""The per-tick inputs of the QP assembly, as named views into one flat vector.

Everything the assembly reads at a tick (the mechanics' per-finger coefficients, the condensation map, the
desired rates, the task's weights and limits) lives in one contiguous float vector ``flat``; each field is a
reshaped view of it. Filling the fields fills ``flat``, which the compiled assembly reads zero-copy.

The same layout built over casadi symbols (:meth:`ParamLayout.symbolic`) gives the symbolic inputs from
which the compiled assembly is generated, so both paths read the very same fields.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

__all__ = ["ParamLayout", "Params", "Sizes"]


@dataclass(frozen=True)
class Sizes:
    """Problem structure: fingers n, joints n_q, object dofs k (6 = free), friction facets m, and the
    object surface kind (:func:`qproll.mechanics.surfaces.surface_kind`: "plane", "sphere", "cylinder" and
    "ellipsoid" the compiled assembly evaluates itself; "given": S_o and the usable margin are inputs)."""

    n: int
    nq: int
    k: int
    facets: int
    surface: str = "given"

    @property
    def nx(self) -> int:
        """Physics variables x = (θ̇, V_f1…V_fn, ζ, λ̇, Ḟ_1…Ḟ_n): n_q + 12n + 6."""
        return self.nq + 12 * self.n + 6

    # column blocks of x
    @property
    def dtheta(self) -> slice:
        return slice(0, self.nq)

    def vf(self, i: int) -> slice:
        return slice(self.nq + 6 * i, self.nq + 6 * i + 6)

    def wf(self, i: int) -> slice:
        """ω_f of finger i."""
        return slice(self.nq + 6 * i, self.nq + 6 * i + 3)

    @property
    def zeta(self) -> slice:
        a = self.nq + 6 * self.n
        return slice(a, a + self.k)

    @property
    def lamdot(self) -> slice:
        a = self.nq + 6 * self.n + self.k
        return slice(a, a + 6 - self.k)

    @property
    def z(self) -> slice:
        """The mechanics' unknowns (V_f…, ζ, λ̇), in :class:`qproll.mechanics.rates.RateSystem` order."""
        return slice(self.nq, self.nq + 6 * self.n + 6)

    def fdot(self, i: int) -> slice:
        a = self.nq + 6 * self.n + 6 + 6 * i
        return slice(a, a + 6)

    def fdot_force(self, i: int) -> slice:
        """ḟ (force part of Ḟ_i)."""
        a = self.nq + 6 * self.n + 6 + 6 * i + 3
        return slice(a, a + 3)

    def variable_blocks(self) -> list[tuple[str, int, int]]:
        out = [("dtheta", 0, self.nq)]
        out += [(f"V_f{i}", self.vf(i).start, self.vf(i).stop) for i in range(self.n)]
        out.append(("zeta", self.zeta.start, self.zeta.stop))
        if self.k < 6:
            out.append(("lambda_dot", self.lamdot.start, self.lamdot.stop))
        out += [(f"Fdot{i}", self.fdot(i).start, self.fdot(i).stop) for i in range(self.n)]
        return out


def _fields(s: Sizes) -> list[tuple[str, tuple[int, ...]]]:
    n, nq, k = s.n, s.nq, s.k
    return [
        # per finger, from the mechanics (qproll.mechanics.rates.FingerTerms) and sensing
        ("K", (n, 6, 6)),  # K_w [N·m/rad …]
        ("W", (n, 6, 6)),  # W(F_con)
        ("C", (n, 3, 3)),  # rolling map [m]
        ("S_o", (n, 3, 3)),  # object shape operator (world) [1/m]
        ("p", (n, 3)),  # contact point [m]
        ("nrm", (n, 3)),  # object outward normal
        ("f", (n, 3)),  # contact force [N]
        ("R_f", (n, 3, 3)),  # fingertip orientation
        ("nu", (n, 3)),  # contact direction in {f}
        ("B", (n, 3, 2)),  # tangent basis [t1 t2] at the contact
        ("JinvAd", (n, 6, 6)),  # J_l⁻¹(X) Ad_{T_f0w}
        ("X", (n, 6)),  # flexure deflection [rad, m]
        ("g_surf", (n,)),  # usable-surface margin g(q_o) [m]
        ("gradg_w", (n, 3)),  # R_wo ∇g
        ("f_target", (n,)),  # grip (normal-force) target [N]
        ("nu_target", (n, 3)),  # desired contact direction in {f} (the dome axis)
        # whole grasp
        ("J", (6 * n, nq)),  # stacked spatial anchor Jacobians
        ("Mmap", (s.nx, nq)),  # condensation x = Mmap θ̇ + m0
        ("m0", (s.nx,)),
        ("S", (6, k)),
        ("N", (6, 6 - k)),
        ("V_des", (6,)),  # desired object twist V_o* (feedforward + feedback)
        ("T_des", (4, 4)),  # desired object pose, and what the compiled assembly makes V_o* from:
        ("V_ff", (6,)),  # V_o* = V_ff + kp log(T_des (exp([V_pred] age) T_wo)⁻¹)^∨
        ("V_pred", (6,)),
        ("pose_age", (1,)),  # [s]
        ("kp", (1,)),  # pose gain, 0 without pose feedback [1/s]
        ("Fdot_des", (1,)),  # desired rate of the along-axis wrench on the environment [N/s]
        ("Fdot_axis", (6,)),  # rate of the joint-axis wrench (or Ḟ_ext of a free object)
        ("e_axis", (6,)),  # the tracked component: e·(−F_ext)
        # raw readings, from which the compiled assembly computes the physics fields above itself
        ("T_wa", (n, 4, 4)),  # anchor poses
        ("T_af", (n, 4, 4)),  # fingertip poses in the anchor frames (tactile)
        ("F_a", (n, 6)),  # tactile wrenches in {a}
        ("T_wo", (4, 4)),  # object pose
        ("K_spr", (n, 6, 6)),  # flexure stiffnesses in {f0}
        ("T_af0", (n, 4, 4)),  # flexure rest frames in {a}
        ("mg", (3,)),  # object weight m g [N]
        ("surf", (3,)),  # surface parameters (physics_sx.surface_parameters): cylinder (R, z_min, z_max),
        # sphere (R, 0, 0), ellipsoid (a1, a2, a3) [m]
        ("com_o", (3,)),  # centre of mass in {o} [m]
        # task constants (set once, kept in the vector so one compiled artefact serves any values)
        ("dt", (1,)),
        ("w", (5,)),  # weights: object twist, wrench rate, joint rate, grip force, centring
        ("gain", (2,)),  # grip-force and centring gains [1/s]
        ("mu_c", (1,)),  # (1 − margin) μ cos(π/m)
        ("barrier_rate", (1,)),  # γ of the soft limits' barriers [1/s] (qproll.control.qp.limits)
        ("fn_bounds", (2,)),  # f_min, f_max [N]
        ("cos_cap", (n,)),  # cos(γ_max − cap margin)
        ("axis_f", (n, 3)),  # dome axes a_f in {f}
        ("radius", (n,)),  # dome radii [m]
        ("X_max", (n, 6)),  # flexure range [rad, m]
        # joint limits (I3): positions and the previous command, limits [rad, rad/s, rad/s²]
        ("q", (nq,)),
        ("dq_prev", (nq,)),
        ("q_lo", (nq,)),
        ("q_hi", (nq,)),
        ("v_max", (nq,)),
        ("a_max", (nq,)),
    ]


class ParamLayout:
    """Offsets of every field in the flat vector."""

    def __init__(self, sizes: Sizes):
        self.sizes = sizes
        self.fields: dict[str, tuple[int, tuple[int, ...]]] = {}
        off = 0
        for name, shape in _fields(sizes):
            self.fields[name] = (off, shape)
            off += int(np.prod(shape))
        self.size = off

    def numeric(self) -> Params:
        """A zeroed float parameter set."""
        return Params(self, np.zeros(self.size))

    def symbolic(self):
        """(casadi SX vector, Params over an object array of its elements) for code generation."""
        import casadi as ca

        from qproll.control.qp.symbols import Sym

        sym = ca.SX.sym("p", self.size)
        elems = np.empty(self.size, dtype=object)
        for i in range(self.size):
            elems[i] = Sym(sym[i])
        return sym, Params(self, elems)


class Params:
    """Field views (attributes named as in the layout) into ``flat``."""

    def __init__(self, layout: ParamLayout, flat: np.ndarray):
        self.layout = layout
        self.sizes = layout.sizes
        self.flat = flat
        for name, (off, shape) in layout.fields.items():
            setattr(self, name, flat[off : off + int(np.prod(shape))].reshape(shape))

    @property
    def symbolic(self) -> bool:
        return self.flat.dtype == object
