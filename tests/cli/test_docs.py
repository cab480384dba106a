"""The docs match the code: docs/tasks.md documents every key of the task schema (with the key path as the
schema has it); every module and name the docs cite exists; the README's library example runs and prints
what its comment says; the README links every doc once; no doc cites a commit."""

from __future__ import annotations

import contextlib
import importlib
import io
import re
import typing
from pathlib import Path

from pydantic import BaseModel

from qproll.task.schema import TaskConfig

ROOT = Path(__file__).parents[2]
DOC = ROOT / "docs" / "tasks.md"
README = ROOT / "README.md"
DOCS = sorted((ROOT / "docs").glob("*.md"))
# Sections documented once (a pose's keys are described in the pose paragraph).
LEAVES = {"T_af0", "base_pose", "pose"}


def _models(annotation) -> list[type[BaseModel]]:
    out = []
    for a in (annotation, *typing.get_args(annotation)):
        for b in (a, *typing.get_args(a)):
            if isinstance(b, type) and issubclass(b, BaseModel) and b not in out:
                out.append(b)
    return out


def _is_list(annotation) -> bool:
    return any(typing.get_origin(a) is list for a in (annotation, *typing.get_args(annotation)))


def schema_paths(model=TaskConfig, prefix: str = "") -> list[str]:
    paths = []
    for name, field in model.model_fields.items():
        key = prefix + name
        paths.append(key)
        subs = _models(field.annotation)
        if name in LEAVES or not subs:
            continue
        if len(subs) > 1:  # a tagged union: object.shape[cylinder].radius_m
            for sub in subs:
                tag = typing.get_args(sub.model_fields["type"].annotation)[0]
                paths += [f"{key}[{tag}].{n}" for n in sub.model_fields if n != "type"]
            paths.append(f"{key}.type")
        else:
            paths += schema_paths(subs[0], key + ("[]." if _is_list(field.annotation) else "."))
    return paths


def test_every_task_key_is_documented():
    text = DOC.read_text()
    missing = [p for p in schema_paths() if f"`{p}`" not in text]
    assert not missing, f"docs/tasks.md does not document {missing}"
    assert len(schema_paths()) > 100


# A dotted name of one of the three packages, not part of a longer dotted key (plant.sim.tactile) or a path.
NAME = re.compile(r"(?<![\w./])((?:qproll|sim|hardware)(?:\.[A-Za-z_]\w*)+)(?![\w/])")
FILE_SUFFIXES = (".md", ".json", ".py", ".npz", ".png", ".yaml", ".csv", ".txt")


def _resolves(name: str) -> bool:
    """``name`` is a module, or an attribute path inside the longest importable module prefix."""
    parts = name.split(".")
    for i in range(len(parts), 0, -1):
        try:
            obj = importlib.import_module(".".join(parts[:i]))
        except ModuleNotFoundError:
            continue
        for attr in parts[i:]:
            if not hasattr(obj, attr):
                return False
            obj = getattr(obj, attr)
        return True
    return False


def test_every_name_the_docs_cite_exists():
    from sim.flexure_plugin import PLUGIN_NAME  # a MuJoCo plugin's name, not a module

    names = {
        n
        for path in (README, *DOCS)
        for n in NAME.findall(path.read_text())
        if not n.endswith(FILE_SUFFIXES) and n != PLUGIN_NAME
    }
    assert len(names) > 50
    missing = sorted(n for n in names if not _resolves(n))
    assert not missing, f"the docs cite names that do not exist: {missing}"


def test_the_readme_library_example_runs_and_prints_its_comment():
    text = README.read_text()
    code = re.search(r"```python\n(.*?)```", text, re.S).group(1)
    out = io.StringIO()
    with contextlib.redirect_stdout(out):
        exec(compile(code, "README.md", "exec"), {})
    printed = float(re.search(r"\d+\.\d+", out.getvalue()).group())  # the spin rate ζ [rad/s]
    claimed = float(re.search(r"\(([0-9.]+) under load\)", code).group(1))  # the comment's figure [rad/s]
    assert abs(printed - claimed) < 1e-3, (printed, claimed)


def test_the_readme_links_every_doc_once():
    text = README.read_text()
    counts = {p.name: text.count(f"](docs/{p.name})") for p in DOCS}
    assert all(c == 1 for c in counts.values()), counts


def test_no_doc_cites_a_commit():
    commit = re.compile(r"\b(?=[0-9a-f]*[a-f])(?=[0-9a-f]*[0-9])[0-9a-f]{7,40}\b")
    found = {p.name: commit.findall(p.read_text()) for p in (README, *DOCS)}
    assert not any(found.values()), {k: v for k, v in found.items() if v}
