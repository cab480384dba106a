"""A scalar casadi symbol that numpy object arrays treat as a plain number.

casadi's SX converts a numpy array it meets in an operation into an SX matrix, so ``scalar * array``
would leave numpy; :class:`Sym` wraps one SX element and defines only scalar arithmetic, so numpy applies
it elementwise and the array code of :mod:`qproll.control.qp.rows`, :mod:`~qproll.control.qp.tasks` and
:mod:`~qproll.control.qp.limits` traces unchanged. Exact zeros and ones are folded while tracing.
"""

from __future__ import annotations

import casadi as ca

__all__ = ["Sym", "atan2", "cos", "fabs", "fmax", "fmin", "if_else", "sin", "sqrt", "to_sx"]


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

    def __pow__(self, o):
        if isinstance(o, (int, float)):
            return Sym(self.x**o)
        return NotImplemented

    def __neg__(self):
        return Sym(-self.x)

    def __pos__(self):
        return self


def to_sx(v) -> ca.SX:
    """A Sym, an SX scalar or a number as an SX scalar."""
    if isinstance(v, Sym):
        return v.x
    return v if isinstance(v, ca.SX) else ca.SX(float(v))


def _like(x: ca.SX, *args):
    """``x`` as its arguments are: a plain SX scalar where one of them is (code that traces over SX
    elements directly, such as sim's tactile formation through physics_sx.exp_se3), else a Sym."""
    return x if any(isinstance(a, ca.SX) for a in args) else Sym(x)


def sqrt(v):
    return _like(ca.sqrt(to_sx(v)), v)


def sin(v):
    return _like(ca.sin(to_sx(v)), v)


def cos(v):
    return _like(ca.cos(to_sx(v)), v)


def atan2(y, x):
    return _like(ca.atan2(to_sx(y), to_sx(x)), y, x)


def fabs(v):
    return _like(ca.fabs(to_sx(v)), v)


def if_else(cond, a, b):
    return _like(ca.if_else(cond, to_sx(a), to_sx(b)), a, b)


def fmax(a, b):
    return _like(ca.fmax(to_sx(a), to_sx(b)), a, b)


def fmin(a, b):
    return _like(ca.fmin(to_sx(a), to_sx(b)), a, b)
