"""qproll.apps.revision: the commit and the modified files a report names, read from a scratch checkout."""

from __future__ import annotations

import shutil
import subprocess

import pytest

import qproll.apps.revision as revision

pytestmark = pytest.mark.skipif(shutil.which("git") is None, reason="needs the git command (optional tool)")


def _git(cwd, *args):
    return subprocess.run(["git", "-C", str(cwd), *args], capture_output=True, text=True, check=True).stdout


def test_commit_and_modified_files_of_a_checkout(tmp_path, monkeypatch):
    _git(tmp_path, "init", "-q")
    (tmp_path / "qproll").mkdir()
    (tmp_path / "qproll" / "a.py").write_text("x = 1\n")
    (tmp_path / "notes.txt").write_text("outside qproll/ and sim/\n")
    _git(tmp_path, "add", ".")
    _git(tmp_path, "-c", "user.name=t", "-c", "user.email=t@t", "commit", "-q", "-m", "first")
    monkeypatch.setattr(revision, "_ROOT", tmp_path)
    head = _git(tmp_path, "rev-parse", "HEAD").strip()
    assert revision.git_state() == {"commit": head, "modified_files": []}
    assert head.startswith(revision.git_revision()) and len(revision.git_revision()) >= 7
    (tmp_path / "qproll" / "a.py").write_text("x = 2\n")
    (tmp_path / "notes.txt").write_text("changed, but not code\n")
    # the status columns stay: " M" is modified in the tree, not staged
    assert revision.git_state()["modified_files"] == [" M qproll/a.py"]


def test_outside_a_checkout_nothing_is_claimed(tmp_path, monkeypatch):
    monkeypatch.setattr(revision, "_ROOT", tmp_path)
    monkeypatch.setenv("GIT_CEILING_DIRECTORIES", str(tmp_path.parent))
    assert revision.git_state() == {}
    assert revision.git_revision() == "unknown"
