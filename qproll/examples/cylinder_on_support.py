"""Spin a cylinder on an axial support by rolling three compliant fingertips over it.

A cylinder of radius 30 mm turns on a hinge along its axis (the "axial support" task). Three Visiflex-like
fingertips (r = 12.7 mm) grip it 120° apart with 2 N each; the anchors are placed so that this grasp is a
static equilibrium. We then command every anchor to translate tangentially at v = 10 mm/s and print the
predicted object twist (mechanics.md §3.6, §5): the spin rate is close to v/R, a little above it because
the loaded flexures tilt with the orbiting tips (oracle O10). Last, the min-norm feedforward gives the
anchor twists for a desired spin of 0.5 rad/s.

Run: ``python -m qproll.examples.cylinder_on_support``
"""

from __future__ import annotations

import numpy as np

from qproll.mechanics.equilibrium import anchors_for_grip
from qproll.mechanics.grasp import EnvironmentJoint
from qproll.mechanics.rates import feedforward, forward_rates, sigma_min
from qproll.mechanics.surfaces import Cylinder, Fingertip

RADIUS_M = 0.030
GRIP_N = 2.0
V_M_S = 0.010
K_SPR = np.diag([2.0, 2.0, 2.0, 2000.0, 2000.0, 2000.0])  # [N·m/rad]×3, [N/m]×3, in {f0}


def main() -> None:
    angles = np.deg2rad([0.0, 120.0, 240.0])
    contacts_o = [np.array([np.cos(a), np.sin(a), 0.0]) for a in angles]
    support = EnvironmentJoint("hinge", axis_w=np.array([0.0, 0.0, 1.0]), point_w=np.zeros(3))
    state = anchors_for_grip(
        T_wo=np.eye(4),
        surface=Cylinder(RADIUS_M, z_min_m=-0.05, z_max_m=0.05),
        q_o_list=contacts_o,
        fingertips=Fingertip(radius_m=0.0127),
        K_list=K_SPR,
        T_af0_list=np.eye(4),
        normal_force_N=GRIP_N,
        mass_kg=0.2,
        env=support,
    )
    # Each anchor translates along e_θ = ẑ × n at v, without rotating: V_a = (0, v e_θ).
    V_a = np.array(
        [np.concatenate([np.zeros(3), V_M_S * np.array([-np.sin(a), np.cos(a), 0.0])]) for a in angles]
    )
    rates = forward_rates(state, V_a)
    np.set_printoptions(precision=5, suppress=True)
    print(f"σ_min(Ω) = {sigma_min(state):.3e}")
    print(f"object twist V_o (ω, v) = {rates.V_o}  [rad/s, m/s]")
    print(f"spin ζ = {rates.zeta[0]:.5f} rad/s (v/R = {V_M_S / RADIUS_M:.5f})")
    print(f"support wrench rate Nλ̇ = {rates.Fdot_sup}  [N·m/s, N/s]")
    V_a_ff = feedforward(state, np.array([0.0, 0.0, 0.5, 0.0, 0.0, 0.0])).reshape(-1, 6)
    print("min-norm anchor twists for ω_z = 0.5 rad/s:")
    print(V_a_ff)


if __name__ == "__main__":
    main()
