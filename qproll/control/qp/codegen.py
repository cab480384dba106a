"""The compiled assembly: physics (:mod:`qproll.control.qp.physics_sx`) and the condensed QP
(:func:`qproll.control.qp.assembly.condensed`, traced over casadi symbols) generated as C, compiled once, cached,
and called through casadi's zero-copy buffer interface.

The one input is the parameter vector ``P.flat`` (its raw and task fields; the physics fields are
computed inside); the task's constant fields (:data:`CONSTANT_FIELDS`) are built in and keyed. The outputs
are written straight into the hard QP's arrays and the condensation map:

    H (n_q×n_q), g, Cᵀ (n_q×m, i.e. C row-major), l, u, the object rows (ζ, λ̇) of Mmap and m₀, L (6×6), V_o*,
    lb, ub (joint bounds I3), the number of joints whose acceleration band gave way, and the sum of the
    entries of H, g and L (finite iff all of them are: the caller's finiteness test)

The artefact is built on first use in the project's compiled-code cache (:mod:`qproll._codegen_cache`:
``$QPROLL_CACHE/codegen``, default ``~/.cache/qproll/codegen``), keyed by the problem structure, the
generating source, the casadi version, the compiler and the flags, so a cache hit costs no tracing.
Without a C compiler, :func:`make_assembler` returns None and says so; the numpy assembly is then used.
"""

from __future__ import annotations

import hashlib
import math
import sys
from pathlib import Path

import casadi as ca
import numpy as np

from qproll import _codegen_cache
from qproll.control.qp import assembly, limits, params, physics_sx, rows, symbols, tasks
from qproll.control.qp.data import QPData
from qproll.control.qp.params import ParamLayout, Params
from qproll.mechanics import contact, lie

__all__ = ["CompiledAssembler", "build_function", "compile_function", "make_assembler"]

# everything the generated code depends on, the parameter layout included
_SOURCES = (assembly, limits, params, physics_sx, rows, symbols, tasks, lie, contact, sys.modules[__name__])
_CFLAGS = ("-O2", "-fPIC", "-shared")
_COMPILE_TIMEOUT_S = 900.0  # -O2 on the whole condensed QP: tens of seconds on a loaded 2-core machine


# Fields that are constants of the task (hand, flexures, environment joint): their values are built into
# the generated code, so the compiler folds their zeros and ones (a diagonal stiffness, a rest frame
# rotated by π, S = I₆ for a free object). Weights, gains and limits stay run-time parameters.
CONSTANT_FIELDS = ("S", "N", "K_spr", "T_af0", "radius", "axis_f", "surf", "com_o")


def _key(problem) -> str:
    h = hashlib.sha256()
    h.update(f"{problem.sizes!r}".encode())  # the cache adds casadi's version, the compiler and flags
    for name in CONSTANT_FIELDS:
        h.update(np.ascontiguousarray(getattr(problem.P, name)).tobytes())
    h.update(",".join(f"{t.__class__.__name__}" for t in problem.tasks).encode())
    h.update(",".join(f"{lim.__class__.__name__}" for lim in problem.limits).encode())
    for mod in _SOURCES:
        h.update(Path(mod.__file__).read_bytes())
    return h.hexdigest()[:16]


def build_function(problem) -> ca.Function:
    """The symbolic assembly as a casadi Function of P.flat (see the module docstring)."""
    layout: ParamLayout = problem.param_layout
    sym, P = layout.symbolic()
    for name in CONSTANT_FIELDS:
        getattr(P, name)[...] = getattr(problem.P, name)
    L = physics_sx.fill_physics(P)
    H, g, C, l, u = assembly.condensed(P, problem.tasks, problem.limits)
    lb, ub, conflicts = physics_sx.joint_bounds(P)
    # only the object rows (ζ, λ̇) of the condensation map leave the function: the other rows are used
    # inside it only, and leaving them out lets casadi drop what no output needs
    obj = _object_rows(problem.sizes)
    outs = [
        H,
        g,
        C.T,
        l,
        u,
        P.Mmap[obj].T,
        P.m0[obj],
        L,
        P.V_des,
        lb,
        ub,
        np.array([conflicts], dtype=object),
    ]
    sx = [ca.densify(physics_sx.to_sx_matrix(o[:, None] if o.ndim == 1 else o)) for o in outs]
    # the sum of every entry of H, g and L: non-finite iff one of them is (a singular or non-finite
    # physics solve shows in L and, through M, in H and g), so one number tells the caller
    sx.append(sum(ca.sum1(ca.vec(m)) for m in (sx[0], sx[1], sx[7])))
    return ca.Function(
        "qproll_assembly",
        [sym],
        sx,
        ["p"],
        ["H", "g", "Ct", "l", "u", "Mt", "m0", "L", "V_des", "lb", "ub", "conflicts", "check"],
    )


def _object_rows(sizes) -> slice:
    """Rows of x holding (ζ, λ̇), contiguous."""
    return slice(sizes.zeta.start, sizes.zeta.start + 6)


def compile_function(problem) -> Path:
    """Generate, compile and cache the assembly (traced only on a cache miss); returns the library's path.

    Raises:
        RuntimeError: no C compiler ("no C compiler ..."), or the compilation failed.
    """
    lib, note = _codegen_cache.compile_or_reason(
        lambda: build_function(problem),
        "qproll_assembly",
        _CFLAGS,
        key=_key(problem),
        timeout_s=_COMPILE_TIMEOUT_S,
    )
    if lib is None:
        raise RuntimeError(note)
    return lib


class CompiledAssembler:
    """Calls the compiled assembly with zero-copy buffers bound to the problem's arrays."""

    name = "compiled"
    computes_physics = True  # fills P.Mmap and P.m0 itself, from the raw fields

    def __init__(self, problem, library: Path):
        self.problem = problem
        self.library = library
        self.fn = ca.external("qproll_assembly", str(library))
        hard: QPData = problem.hard
        P: Params = problem.P
        self._L = np.zeros((6, 6))
        self.V_des = problem.V_des  # V_o* straight into the problem's
        self.conflicts = np.zeros(1)
        self.check = np.zeros(1)
        # C and Mmap are row-major, which is the column-major layout of their transposes
        obj = _object_rows(problem.sizes)
        self._outs = [hard.H, hard.g, hard.C, hard.l, hard.u, P.Mmap[obj], P.m0[obj], self._L, self.V_des]
        self._outs += [hard.lb, hard.ub, self.conflicts, self.check]
        self._buf, self._eval = self.fn.buffer()
        self._buf.set_arg(0, memoryview(P.flat))
        for j, a in enumerate(self._outs):
            assert a.flags.c_contiguous
            self._buf.set_res(j, memoryview(a.reshape(-1)))

    @property
    def L(self) -> np.ndarray:
        """The condensed object matrix L of the last call (see :mod:`qproll.control.qp.physics_sx`)."""
        return self._L

    @property
    def finite(self) -> bool:
        """Whether H, g and L of the last call are finite (one output of the generated code)."""
        return math.isfinite(self.check[0])

    def __call__(self, P: Params, qp: QPData) -> None:
        self._eval()


def make_assembler(problem, required: bool = False) -> tuple[CompiledAssembler | None, str]:
    """The compiled assembler (built or loaded from the cache), or (None, why) if it cannot be built.

    Raises:
        RuntimeError: ``required`` and it cannot be built.
    """
    try:
        return CompiledAssembler(problem, compile_function(problem)), ""
    except (RuntimeError, OSError) as e:
        if required:
            raise
        return None, f"compiled assembly unavailable ({e}); using the numpy assembly"
