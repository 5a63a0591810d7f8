"""The decorator every stage config and scene record uses, and the ranges their fields share.

Configs are pydantic dataclasses: plain dataclasses to the code that uses them, validated
(unknown fields rejected, types and ranges checked, NaN and infinity refused) when built from a
scene file or ``--set``.
"""
from __future__ import annotations

from pathlib import Path
from typing import Annotated

import yaml
from pydantic import ConfigDict, Field, TypeAdapter, ValidationError
from pydantic.dataclasses import dataclass

from stages.errors import InputError

STRICT_FIELDS = ConfigDict(extra="forbid", validate_assignment=True, allow_inf_nan=False)

Fraction = Annotated[float, Field(ge=0, le=1)]
Latitude = Annotated[float, Field(ge=-90, le=90)]
"""WGS84 degrees."""
Longitude = Annotated[float, Field(ge=-180, le=180)]
ALTITUDE_RANGE_M = (-1000.0, 10000.0)
"""Heights above the WGS84 ellipsoid a road can have: from below the Dead Sea to above any pass."""
Altitude = Annotated[float, Field(ge=ALTITUDE_RANGE_M[0], le=ALTITUDE_RANGE_M[1])]
OpenAngle = Annotated[float, Field(gt=0, lt=180)]
"""Degrees strictly between 0 and 180 (a field of view, a triangulation angle)."""
AcuteAngle = Annotated[float, Field(gt=0, lt=90)]
"""Degrees strictly between 0 and 90 (a tilt, a depression below the horizon)."""


def stage_config(cls=None, /, *, frozen: bool = True):
    """``@stage_config`` turns a class into a frozen, validated dataclass that rejects unknown fields."""

    def wrap(c):
        return dataclass(c, frozen=frozen, config=STRICT_FIELDS)

    return wrap if cls is None else wrap(cls)


class FieldProblem(ValueError):
    """Raised by a record's cross-field check so the message blames ``field`` (relative to the record)."""

    def __init__(self, field: str, problem: str):
        self.field = field
        super().__init__(problem)


def _field_and_problem(error: dict) -> tuple[tuple, str]:
    """Where one pydantic error lies and what it says, in the user's words."""
    loc, cause = tuple(error["loc"]), error.get("ctx", {}).get("error")
    if isinstance(cause, FieldProblem):
        return (*loc, *cause.field.split(".")), str(cause)
    if error["type"] in ("unexpected_keyword_argument", "extra_forbidden"):
        return loc, "unknown field"
    problem = str(cause) if isinstance(cause, ValueError) else error["msg"]
    if isinstance(error.get("input"), (int, float, str)):
        given = repr(error["input"])
        problem += f", got {given if len(given) <= 60 else given[:57] + '...'}"
    return loc, problem


def describe_validation_error(exc: ValidationError, prefix: str = "") -> str:
    """The first problem of a pydantic error as ``field 'a.b': problem`` (one line); ``prefix``
    is the record's own place in the file (e.g. ``ego.overrides``)."""
    loc, problem = _field_and_problem(exc.errors()[0])
    where = ".".join(str(p) for p in ((prefix,) if prefix else ()) + loc) or "(top level)"
    more = f" (and {len(exc.errors()) - 1} more problem(s))" if len(exc.errors()) > 1 else ""
    return f"field '{where}': {problem}{more}"


def load_yaml(path: Path) -> dict:
    """A YAML mapping from ``path``, or an :class:`InputError` naming the file and the problem."""
    path = Path(path)
    try:
        text = path.read_text(encoding="utf-8")
    except FileNotFoundError:
        raise InputError(path, "no such file") from None
    except UnicodeDecodeError as exc:
        raise InputError(path, f"not UTF-8 text (byte {exc.start} is {exc.object[exc.start]:#04x})") from None
    except OSError as exc:
        raise InputError(path, f"cannot be read: {exc.strerror or exc}") from None
    try:
        data = yaml.safe_load(text)
    except yaml.YAMLError as exc:
        mark = getattr(exc, "problem_mark", None)
        where = f" at line {mark.line + 1}" if mark else ""
        raise InputError(path, f"not valid YAML{where}: {getattr(exc, 'problem', exc)}") from None
    if not isinstance(data, dict):
        raise InputError(path, "expected a mapping of fields at the top level")
    return data


def validate_record(path: Path, adapter: TypeAdapter, data: dict, prefix: str = ""):
    """Validate ``data`` read from ``path`` into a record, errors naming the file and the field."""
    try:
        return adapter.validate_python(data)
    except ValidationError as exc:
        raise InputError(path, describe_validation_error(exc, prefix)) from None
