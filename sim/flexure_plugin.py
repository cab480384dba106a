"""The flexure law and the slip measure inside ``mj_step``: the MuJoCo engine plugin ``qproll.flexure``.

With the law applied from Python, every physics step costs a round trip into the interpreter (evaluate
the law, write ``qfrc_applied``, scan the contacts for slip). As an engine plugin (sim/native/
flexure_plugin.c) the same law runs in MuJoCo's passive-force stage and the slip integral after the
constraint solve, so the plant can hand MuJoCo many steps at once (``mj_step(m, d, nstep)``).

The law is not written twice: the plugin's C is compiled together with the casadi-generated C of the
one-finger law of :mod:`sim.flexure`, through the project's compiled-code cache
(:mod:`qproll._codegen_cache`), against the headers and library of the installed ``mujoco`` package.
Without a C compiler (or if the build fails) :func:`load_flexure_plugin` says why and the plant falls
back to applying the law from Python.

Physics: identical to the Python path. The Python path evaluates the law after each step from the new
``qpos`` and applies it during the next; the plugin evaluates it at the start of that next step from the
same ``qpos``. The slip integral reads the same ``efc_vel`` (the relative contact velocity at the start of
the step).
"""

from __future__ import annotations

import functools
import os
from dataclasses import dataclass
from importlib import resources
from pathlib import Path

import mujoco
import numpy as np

from qproll._codegen_cache import compile_or_reason

__all__ = [
    "CAPTURE_RING",
    "PLUGIN_NAME",
    "CaptureState",
    "attach_flexure_plugin",
    "capture_state",
    "load_flexure_plugin",
    "plugin_state",
    "set_flexure_parameters",
]

PLUGIN_NAME = "qproll.flexure"
# Body user data of a fingertip: K (36, column-major) then the object body id (sim/native/flexure_plugin.c).
_NUSER = 37
_LAW_NAME = "qproll_flexure_law"
# The sensor captures in the plugin state (sim/native/flexure_plugin.c): ring slots per sensor, and the
# sizes of a clock, a tactile slot and a vision slot.
CAPTURE_RING = 16
_STATE_PER_TIP, _HEADER, _CLOCK, _TACTILE_SLOT, _VISION_SLOT = 5, 2, 5, 27, 13
# -O3: the law runs every physics step; no fused multiply-adds, as in the rest of the compiled code
_CFLAGS = ("-O3", "-ffp-contract=off", "-fPIC", "-shared")


def _mujoco_paths() -> tuple[Path, Path]:
    """(include directory, shared library) of the installed mujoco package."""
    pkg = Path(mujoco.__file__).parent
    libs = sorted(pkg.glob("libmujoco.so*")) + sorted(pkg.glob("libmujoco*.dylib"))
    if not libs or not (pkg / "include" / "mujoco" / "mujoco.h").is_file():
        raise FileNotFoundError(f"the mujoco package at {pkg} ships no headers or no libmujoco")
    return pkg / "include", libs[0]


@functools.cache
def load_flexure_plugin() -> tuple[bool, str]:
    """Build (once, cached on disk) and register the ``qproll.flexure`` plugin in this process.

    Returns (available, note): the note says where the library came from, or why it is not available.
    Memoised: MuJoCo registers a plugin name once per process.
    """
    from sim.flexure import _casadi_function

    try:
        include, lib = _mujoco_paths()
    except FileNotFoundError as e:
        return False, str(e)
    law = _casadi_function(1, _LAW_NAME)
    shim = resources.files("sim").joinpath("native/flexure_plugin.c").read_text()
    # the library file name carries MuJoCo's version, so the cache key changes with it
    flags = (*_CFLAGS, f"-I{include}", f"-DQP_FLEXURE_SZ_W={law.sz_w()}")
    so, note = compile_or_reason(
        law, "qproll_flexure_plugin", flags, extra_c=shim, link=(str(lib), f"-Wl,-rpath,{lib.parent}")
    )
    if so is None:
        return False, note
    try:
        mujoco.mj_loadPluginLibrary(os.fspath(so))
    # MuJoCo raises its own error types; whichever it is, the plugin is not available
    except Exception as e:
        return False, f"loading {so.name} failed: {e}"
    return True, note


def attach_flexure_plugin(spec: mujoco.MjSpec, tip_bodies: list[str]) -> None:
    """Make the fingertip bodies ``tip_bodies`` (each with its 6 flexure joints) the plugin's, one instance
    for all, with room for its parameters in their body user data; :func:`set_flexure_parameters` fills
    them in the compiled model.

    Call :func:`load_flexure_plugin` first (compiling the spec needs the registered plugin).
    """
    spec.activate_plugin(PLUGIN_NAME)
    plugin = spec.add_plugin(name="flexure", plugin_name=PLUGIN_NAME, active=True)
    spec.nuser_body = max(int(spec.nuser_body), _NUSER)
    for name in tip_bodies:
        b = spec.body(name)
        b.plugin = plugin
        b.plugin.name = "flexure"
        b.plugin.active = True


def set_flexure_parameters(
    model: mujoco.MjModel, tip_body: np.ndarray, K: np.ndarray, object_body: int
) -> None:
    """Store each fingertip's K (n×6×6 in {f0}, column-major) and the object's body id in its body user
    data, where the plugin reads them every step (written after compilation, when the ids are known)."""
    for b, Ki in zip(tip_body, np.asarray(K, dtype=float), strict=True):
        model.body_user[b, :36] = Ki.T.ravel()
        model.body_user[b, 36] = object_body


def plugin_state(
    model: mujoco.MjModel, data: mujoco.MjData, tip_body: np.ndarray
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Views into ``data.plugin_state``, fingers ordered like ``tip_body``, as of the last physics step:
    (slip integral [m] (n,), contact present (n,) as 0/1, ν_f (n, 3): the unit normal of the deepest
    dome–object contact from the dome into the object, in the fingertip frame {f}). ν_f keeps its last
    value while a finger has no contact; after a reset it is the dome apex (0, 0, 1)."""
    inst = int(model.body_plugin[tip_body[0]])
    if inst < 0 or np.any(model.body_plugin[tip_body] != inst):
        raise ValueError("the fingertip bodies do not share one qproll.mechanics.flexure instance")
    adr, num = int(model.plugin_stateadr[inst]), int(model.plugin_statenum[inst])
    tips = np.flatnonzero(model.body_plugin == inst)  # state slots are in body-id order
    n = len(tip_body)
    if num != _state_size(n) or len(tips) != n:
        raise ValueError(f"the flexure plugin holds {num} state slots for {n} fingertips")
    if not np.array_equal(tips, np.asarray(tip_body)):
        raise ValueError("fingertip bodies must be numbered in finger order")
    st = data.plugin_state[adr : adr + num]
    return st[:n], st[n : 2 * n], st[2 * n : 5 * n].reshape(n, 3)


def _state_size(n: int) -> int:
    return _STATE_PER_TIP * n + _HEADER + _CLOCK * (n + 1) + CAPTURE_RING * (_TACTILE_SLOT * n + _VISION_SLOT)


@dataclass(frozen=True)
class CaptureState:
    """Views into the plugin's sensor captures (sim/native/flexure_plugin.c), n fingertips.

    Attributes:
        header: (2,) captures enabled (0/1), captures made in total.
        clocks: (n + 1, 5) per sensor (the tactile sensors in finger order, then vision): period [s],
            phase [s], grid index k, next due time [s], captures made.
        tactile: (n, CAPTURE_RING, 27) per slot: capture time [s], X = log(T_f0f) (ω, v) [rad, m],
            T_f0f (4×4, row-major), ν_f (3), contact (0/1).
        vision: (CAPTURE_RING, 13) per slot: capture time [s], the object's xpos (3) and xmat (9).
        header_adr: index of ``header[0]`` in ``data.plugin_state``.
    """

    header: np.ndarray
    clocks: np.ndarray
    tactile: np.ndarray
    vision: np.ndarray
    header_adr: int


def capture_state(model: mujoco.MjModel, data: mujoco.MjData, tip_body: np.ndarray) -> CaptureState:
    """Views into ``data.plugin_state`` of the plugin's sensor captures (:class:`CaptureState`)."""
    plugin_state(model, data, tip_body)  # checks the layout
    inst = int(model.body_plugin[tip_body[0]])
    n = len(tip_body)
    adr = int(model.plugin_stateadr[inst]) + _STATE_PER_TIP * n
    st = data.plugin_state[adr : adr + _state_size(n) - _STATE_PER_TIP * n]
    a = _HEADER + _CLOCK * (n + 1)
    b = a + CAPTURE_RING * _TACTILE_SLOT * n
    return CaptureState(
        st[:_HEADER],
        st[_HEADER:a].reshape(n + 1, _CLOCK),
        st[a:b].reshape(n, CAPTURE_RING, _TACTILE_SLOT),
        st[b:].reshape(CAPTURE_RING, _VISION_SLOT),
        adr,
    )
