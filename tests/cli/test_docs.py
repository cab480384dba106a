"""docs/tasks.md documents every key of the task schema (with the key path as the schema has it)."""

from __future__ import annotations

import typing
from pathlib import Path

from pydantic import BaseModel

from qproll.task.schema import TaskConfig

DOC = Path(__file__).parents[2] / "docs" / "tasks.md"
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
