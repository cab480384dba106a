"""Back ends imported by name: the simulator (``sim``), the hand driver (``hardware``) and the heavier qproll
modules are imported only by the command or run that needs them, so the dependency arrows stay one-way and
``qproll validate`` works without them."""

from __future__ import annotations

import importlib
from typing import Any

from qproll.mechanics.errors import QprollError


class BackendMissing(QprollError):
    """A back end (in sim, hardware or another qproll module) is not part of this installation."""


def import_backend(module: str, attr: str, what: str) -> Any:
    """``module.attr``, or :class:`BackendMissing` saying which back end ``what`` needs.

    Only a missing ``module`` (or one of its parent packages) counts as a missing back end; a module that
    is there but fails to import raises its own error.
    """
    try:
        mod = importlib.import_module(module)
    except ModuleNotFoundError as e:
        if e.name is not None and (module == e.name or module.startswith(e.name + ".")):
            raise BackendMissing(
                f"{what} needs {module}.{attr}, which is not part of this installation "
                f"(module {e.name!r} not found)."
            ) from None
        raise
    try:
        return getattr(mod, attr)
    except AttributeError:
        raise BackendMissing(f"{what} needs {module}.{attr}; {module} has no {attr!r}.") from None
