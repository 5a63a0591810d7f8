"""The decorator every stage config and scene record uses.

Configs are pydantic dataclasses: plain dataclasses to the code that uses them, validated
(unknown fields rejected, types checked) when built from a scene file.
"""
from __future__ import annotations

from pathlib import Path

import yaml
from pydantic import ConfigDict, TypeAdapter, ValidationError
from pydantic.dataclasses import dataclass

from stages.errors import InputError

STRICT_FIELDS = ConfigDict(extra="forbid", validate_assignment=True)


def stage_config(cls=None, /, *, frozen: bool = True):
    """``@stage_config`` turns a class into a frozen, validated dataclass that rejects unknown fields."""

    def wrap(c):
        return dataclass(c, frozen=frozen, config=STRICT_FIELDS)

    return wrap if cls is None else wrap(cls)


def describe_validation_error(exc: ValidationError) -> str:
    """The first problem of a pydantic error as ``field 'a.b': problem`` (one line)."""
    first = exc.errors()[0]
    where = ".".join(str(p) for p in first["loc"]) or "(top level)"
    problem = first["msg"]
    if first["type"] in ("unexpected_keyword_argument", "extra_forbidden"):
        problem = "unknown field"
    more = f" (and {len(exc.errors()) - 1} more problem(s))" if len(exc.errors()) > 1 else ""
    return f"field '{where}': {problem}{more}"


def load_yaml(path: Path) -> dict:
    """A YAML mapping from ``path``, or an :class:`InputError` naming the file and the problem."""
    path = Path(path)
    if not path.is_file():
        raise InputError(path, "no such file")
    try:
        data = yaml.safe_load(path.read_text())
    except yaml.YAMLError as exc:
        mark = getattr(exc, "problem_mark", None)
        where = f" at line {mark.line + 1}" if mark else ""
        raise InputError(path, f"not valid YAML{where}: {getattr(exc, 'problem', exc)}") from None
    if not isinstance(data, dict):
        raise InputError(path, "expected a mapping of fields at the top level")
    return data


def validate_record(path: Path, adapter: TypeAdapter, data: dict):
    """Validate ``data`` read from ``path`` into a record, errors naming the file and the field."""
    try:
        return adapter.validate_python(data)
    except ValidationError as exc:
        raise InputError(path, describe_validation_error(exc)) from None
