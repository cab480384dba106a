"""qproll: QP control of compliant in-hand multifingered rolling with tactile fingertips.

Conventions (see docs/mechanics.md): twists V = (ω, v), wrenches F = (m, f), both spatial (world frame)
unless a name says otherwise, so FᵀV is power. SI units throughout.
"""

__version__ = "0.1.0"
