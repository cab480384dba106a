"""A scalar casadi symbol that numpy object arrays treat as a plain number.

casadi's SX converts a numpy array it meets in an operation into an SX matrix, so ``scalar * array``
would leave numpy; :class:`Sym` wraps one SX element and defines only scalar arithmetic, so numpy applies
it elementwise and the array code of :mod:`qproll.control.qp.rows`, :mod:`~qproll.control.qp.tasks` and
:mod:`~qproll.control.qp.limits` traces unchanged. Exact zeros and ones are folded while tracing.
"""

from __future__ import annotations

import casadi as ca

__all__ = ["Sym", "atan2", "fabs", "fmax", "fmin", "if_else", "sqrt", "to_sx"]


def _sx(v):
    return v.x if isinstance(v, Sym) else v


class Sym:
    """One casadi SX expression."""

    __slots__ = ("x",)
    __array_priority__ = -1.0

    def __init__(self, x):
        self.x = x

    def __add__(self, o):
        if isinstance(o, (int, float)) and o == 0:
            return self
        if isinstance(o, (Sym, int, float)):
            return Sym(self.x + _sx(o))
        return NotImplemented

    __radd__ = __add__

    def __sub__(self, o):
        if isinstance(o, (int, float)) and o == 0:
            return self
        if isinstance(o, (Sym, int, float)):
            return Sym(self.x - _sx(o))
        return NotImplemented

    def __rsub__(self, o):
        if isinstance(o, (int, float)):
            return Sym(o - self.x) if o != 0 else Sym(-self.x)
        return NotImplemented

    def __mul__(self, o):
        if isinstance(o, (int, float)):
            if o == 0:
                return 0
            if o == 1:
                return self
            return Sym(self.x * o)
        if isinstance(o, Sym):
            return Sym(self.x * o.x)
        return NotImplemented

    __rmul__ = __mul__

    def __truediv__(self, o):
        if isinstance(o, (Sym, int, float)):
            return Sym(self.x / _sx(o))
        return NotImplemented

    def __rtruediv__(self, o):
        if isinstance(o, (int, float)):
            return Sym(o / self.x)
        return NotImplemented

    def __neg__(self):
        return Sym(-self.x)

    def __pos__(self):
        return self


def to_sx(v) -> ca.SX:
    """A Sym or a number as an SX scalar."""
    return v.x if isinstance(v, Sym) else ca.SX(float(v))


def sqrt(v):
    return Sym(ca.sqrt(to_sx(v)))


def atan2(y, x):
    return Sym(ca.atan2(to_sx(y), to_sx(x)))


def fabs(v):
    return Sym(ca.fabs(to_sx(v)))


def if_else(cond, a, b):
    return Sym(ca.if_else(cond, to_sx(a), to_sx(b)))


def fmax(a, b):
    return Sym(ca.fmax(to_sx(a), to_sx(b)))


def fmin(a, b):
    return Sym(ca.fmin(to_sx(a), to_sx(b)))
