"""Which code produced a report: the git commit of this checkout, and whether the tree differed from it."""

from __future__ import annotations

import shutil
import subprocess
from pathlib import Path
from typing import Any

__all__ = ["git_revision", "git_state"]

# The checkout this package sits in (qproll/apps/ → the repository root).
_ROOT = Path(__file__).resolve().parents[2]


def _git(*args: str) -> str | None:
    """The output of ``git -C <root> args``, or None without git or outside a checkout."""
    git = shutil.which("git")
    if git is None:
        return None
    try:
        r = subprocess.run([git, "-C", str(_ROOT), *args], capture_output=True, text=True, timeout=10)
    except (OSError, subprocess.SubprocessError):
        return None
    return r.stdout if r.returncode == 0 else None


def git_state() -> dict[str, Any]:
    """``{"commit": full hash, "modified_files": git status lines of qproll/ and sim/}``, or ``{}`` when
    the commit is unknown."""
    head = (_git("rev-parse", "HEAD") or "").strip()
    if not head:
        return {}
    # porcelain lines keep their leading status columns (" M path": modified, not staged)
    dirty = _git("status", "--porcelain", "--", "qproll", "sim") or ""
    return {"commit": head, "modified_files": [line for line in dirty.splitlines() if line]}


def git_revision() -> str:
    """The short hash of the checked-out commit, or "unknown"."""
    return (_git("rev-parse", "--short", "HEAD") or "").strip() or "unknown"
