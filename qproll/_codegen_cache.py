"""Compile a casadi Function to a shared library once, and cache it outside the source tree.

The generated C is compiled with the system C compiler (``$CC``, else ``gcc``, else ``cc``) into
``$XDG_CACHE_HOME/qproll/codegen`` (default ``~/.cache/qproll/codegen``). The file name carries a hash of
the generated source, the casadi version and the compiler command, so a changed function, casadi or flag
never loads a stale library. Writes are concurrency-safe: each process compiles into its own temporary
file in the cache directory and moves it into place with an atomic rename.

Flags: ``-O1`` by default, which keeps the compile time of large generated functions (thousands of
scalar operations) to seconds; pass ``-O3`` for small ones, where it costs little more (measured for the
rate function of :mod:`qproll.mechanics_fast`, see :data:`qproll.mechanics_fast.FLAGS`).
``-ffp-contract=off`` keeps the arithmetic free of fused multiply-adds, so results do not depend on the
CPU the library happens to be compiled on.

Typical use (per task, never per tick)::

    fn = casadi.Function("qp_rows", [...], [...])
    compiled, note = load_compiled(fn)
    if compiled is None:
        ...  # fall back, and log ``note``
    buf, ev = compiled.buffer()
"""

from __future__ import annotations

import hashlib
import os
import shutil
import subprocess
import tempfile
import time
from collections.abc import Sequence
from pathlib import Path

import casadi as ca

__all__ = ["DEFAULT_FLAGS", "cache_dir", "compile_function", "compile_or_reason", "load_compiled"]

DEFAULT_FLAGS = ("-O1", "-ffp-contract=off", "-fPIC", "-shared")
COMPILE_TIMEOUT_S = 120.0


def cache_dir() -> Path:
    """Where compiled libraries are kept: ``$XDG_CACHE_HOME/qproll/codegen`` or ``~/.cache/qproll/codegen``."""
    base = os.environ.get("XDG_CACHE_HOME") or str(Path.home() / ".cache")
    return Path(base) / "qproll" / "codegen"


def _compiler() -> str | None:
    cc = os.environ.get("CC")
    if cc:
        return shutil.which(cc) or (cc if os.path.isfile(cc) and os.access(cc, os.X_OK) else None)
    return shutil.which("gcc") or shutil.which("cc")


def compile_or_reason(
    fn: ca.Function | Sequence[ca.Function],
    name: str | None = None,
    flags: tuple[str, ...] = DEFAULT_FLAGS,
) -> tuple[Path | None, str]:
    """Generate C for ``fn`` (one Function, or several into one library), compile it or find it in the
    cache; return (library path, note).

    The path is ``None`` when there is no C compiler or the compilation fails; the note then says why
    (for the caller's log). ``name`` is the file stem (default: the first function's name); the C symbols
    are the functions' names.
    """
    fns = [fn] if isinstance(fn, ca.Function) else list(fn)
    stem = name or fns[0].name()
    with tempfile.TemporaryDirectory(prefix="qproll_codegen_") as tmp:
        c_name = "generated.c"  # the generator wants an identifier; the stem names the library
        gen = ca.CodeGenerator(c_name, {"with_header": False})
        for f in fns:
            gen.add(f)
        gen.generate(tmp + os.sep)
        c_file = Path(tmp) / c_name
        source = c_file.read_bytes()
        cc = _compiler()
        if cc is None:
            return None, f"no C compiler found (CC={os.environ.get('CC', '')!r}, gcc, cc)"
        key = hashlib.sha256(source + ca.__version__.encode() + " ".join((cc, *flags)).encode()).hexdigest()
        target = cache_dir() / f"{stem}_{key[:16]}.so"
        if target.is_file():
            return target, f"cached {target.name}"
        t0 = time.perf_counter()
        try:
            target.parent.mkdir(parents=True, exist_ok=True)
            fd, part = tempfile.mkstemp(prefix=f".{target.name}.", dir=target.parent)
            os.close(fd)
            try:
                subprocess.run(
                    [cc, *flags, str(c_file), "-o", part, "-lm"],
                    check=True,
                    capture_output=True,
                    timeout=COMPILE_TIMEOUT_S,
                )
                os.replace(part, target)  # atomic: a concurrent compile of the same source is identical
            finally:
                if os.path.exists(part):
                    os.unlink(part)
        except subprocess.CalledProcessError as e:
            err = e.stderr.decode(errors="replace").strip().splitlines()
            return None, f"C compilation of {stem} failed ({cc}): {err[-1] if err else e}"
        except (OSError, subprocess.SubprocessError) as e:
            return None, f"C compilation of {stem} failed ({cc}): {e}"
    return target, f"compiled {target.name} in {time.perf_counter() - t0:.1f} s"


def compile_function(
    fn: ca.Function | Sequence[ca.Function], name: str | None = None, flags: tuple[str, ...] = DEFAULT_FLAGS
) -> Path | None:
    """The cached shared library of ``fn`` (compiled on first use), or ``None`` if it cannot be built."""
    return compile_or_reason(fn, name, flags)[0]


def load_compiled(
    fn: ca.Function | Sequence[ca.Function],
    name: str | None = None,
    flags: tuple[str, ...] = DEFAULT_FLAGS,
    symbol: str | None = None,
) -> tuple[ca.Function | None, str]:
    """(``casadi.external`` of the compiled function ``symbol`` (default: the first), note), or
    (None, why not)."""
    path, note = compile_or_reason(fn, name, flags)
    if path is None:
        return None, note
    sym = symbol or (fn.name() if isinstance(fn, ca.Function) else fn[0].name())
    try:
        return ca.external(sym, str(path)), note
    except RuntimeError as e:
        return None, f"loading {sym} from {path.name} failed: {e}"
