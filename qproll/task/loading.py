"""Loading task files: YAML to a validated TaskConfig, with errors that point to the file and line."""

from __future__ import annotations

from pathlib import Path

import yaml
from pydantic import ValidationError

from qproll.task.schema import ConfigError, TaskConfig, _path_str, validation_problems


def _line_index(node: yaml.Node, path: tuple = (), out: dict | None = None) -> dict:
    """Map key paths (tuples of keys and indices) to 1-based YAML line numbers."""
    out = {} if out is None else out
    out.setdefault(path, node.start_mark.line + 1)
    if isinstance(node, yaml.MappingNode):
        for k, v in node.value:
            key = k.value
            out[(*path, key)] = k.start_mark.line + 1
            _line_index(v, (*path, key), out)
    elif isinstance(node, yaml.SequenceNode):
        for i, v in enumerate(node.value):
            _line_index(v, (*path, i), out)
    return out


def _duplicate_keys(node: yaml.Node, path: tuple = ()) -> list[tuple[tuple, int]]:
    """Keys given twice in one mapping (YAML loaders silently keep the last one), with their lines."""
    out: list[tuple[tuple, int]] = []
    if isinstance(node, yaml.MappingNode):
        seen: set = set()
        for k, v in node.value:
            if k.value in seen and k.value != "<<":
                out.append(((*path, k.value), k.start_mark.line + 1))
            seen.add(k.value)
            out += _duplicate_keys(v, (*path, k.value))
    elif isinstance(node, yaml.SequenceNode):
        for i, v in enumerate(node.value):
            out += _duplicate_keys(v, (*path, i))
    return out


def parse_task(text: str, file: str = "<string>", base_dir: Path | None = None) -> TaskConfig:
    """Validate task YAML text; raises :class:`ConfigError` with file, key path and line."""
    try:
        node = yaml.compose(text)
        data = yaml.safe_load(text)
    except yaml.YAMLError as e:
        mark = getattr(e, "problem_mark", None)
        line = mark.line + 1 if mark is not None else None
        what = " ".join(
            str(x) for x in (getattr(e, "context", None), getattr(e, "problem", None)) if x
        ) or str(e)
        where = f" (column {mark.column + 1})" if mark is not None else ""
        raise ConfigError(file, [("", line, f"malformed YAML: {what}{where}")]) from None
    if not isinstance(data, dict):
        raise ConfigError(file, [("", 1, "expected a mapping of task sections at the top level")])
    lines = _line_index(node) if node is not None else {}
    dups = _duplicate_keys(node) if node is not None else []
    if dups:
        raise ConfigError(file, [(_path_str(p), line, "duplicate key (given twice)") for p, line in dups])
    try:
        task = TaskConfig.model_validate(data)
    except ValidationError as e:
        raise ConfigError(file, validation_problems(e, lines)) from None
    task._base_dir = base_dir if base_dir is not None else Path()
    task._file = file
    task._lines = lines
    return task


def load_task(path: str | Path) -> TaskConfig:
    """Load and validate a task file. Relative paths inside it are resolved against its folder."""
    p = Path(path)
    try:
        text = p.read_text()
    except OSError as e:
        raise ConfigError(str(p), [("", None, f"cannot read the task file: {e.strerror}")]) from None
    task = parse_task(text, str(p), p.parent.resolve())
    if not task.model_path().is_file():
        raise task.error(("hand", "model_file"), f"model file not found: {task.model_path()}")
    return task


def dump_task(task: TaskConfig, absolute_paths: bool = False) -> str:
    """The resolved task as YAML (every default filled in), for a run folder. With ``absolute_paths`` the
    hand model file is written as an absolute path, so the copy loads from any folder."""
    data = task.model_dump(mode="json")
    if absolute_paths:
        data["hand"]["model_file"] = str(task.model_path())
    return yaml.safe_dump(data, sort_keys=False, allow_unicode=True)
