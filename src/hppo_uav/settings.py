"""One coercion of a setting's value to the type of its field, for every place settings arrive as
plain data: ``--set KEY=VALUE`` (YAML 1.1 reads ``2e1`` as text), ``--config`` files, config.json
and the ``world`` overrides. The type comes from the field's default: bool, int, float, str,
tuple or a mapping. Numbers must be finite; a whole number is required where the default is an int.
"""

from __future__ import annotations

import dataclasses
import math
import reprlib
from typing import Any

from hppo_uav.errors import UserError


def coerce(value: Any, default: Any, where: str) -> Any:
    """``value`` as the type of ``default`` ("1e-3" and 2e1 parse; inf, nan and True for a number do
    not), or a UserError naming ``where``. A default of None takes a number, text or null."""
    if isinstance(default, bool):
        if isinstance(value, bool):
            return value
        raise UserError(f"{where}: expected true or false, got {_show(value)}")
    if isinstance(default, (int, float)):
        return _number(value, where, whole=isinstance(default, int))
    if default is None:
        if value is None or isinstance(value, bool):
            return value
        if isinstance(value, str):
            try:
                return _number(value, where, whole=False)  # e.g. target_kl: 1e-2 (YAML reads it as text)
            except UserError:
                return value
        if isinstance(value, (int, float)):
            return _number(value, where, whole=False)
        return value
    if isinstance(default, tuple):
        if not isinstance(value, (list, tuple)):
            raise UserError(f"{where}: expected a list, got {_show(value)}")
        if default and all(isinstance(d, float) for d in default):
            return tuple(_number(v, f"{where}[{j}]", whole=False) for j, v in enumerate(value))
        return tuple(value)
    if isinstance(default, str):
        if not isinstance(value, str):
            raise UserError(f"{where}: expected text, got {_show(value)}")
        return value
    if isinstance(default, dict) and not isinstance(value, dict):
        raise UserError(f"{where}: expected a mapping, got {_show(value)}")
    return value


def _show(value: Any) -> str:
    return reprlib.repr(value)  # bounded: a value may be a huge (or, through a YAML alias, self-containing) tree


def _number(value: Any, where: str, whole: bool) -> int | float:
    if isinstance(value, str):
        try:
            value = float(value.strip())
        except ValueError:
            raise UserError(f"{where}: expected a number, got {_show(value)}") from None
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        raise UserError(f"{where}: expected a number, got {_show(value)}")
    if not math.isfinite(value):
        raise UserError(f"{where}: expected a finite number, got {_show(value)}")
    if whole:
        if float(value) != int(value):
            raise UserError(f"{where}: expected a whole number, got {_show(value)}")
        return int(value)
    return float(value)


def coerce_fields(cls: type, values: Any, where: str, skip: tuple[str, ...] = ()) -> dict[str, Any]:
    """The values of a dataclass's fields, each coerced to its field's type; unknown fields are named.
    Fields in ``skip`` (nested dataclasses the caller builds) pass unchanged."""
    if not isinstance(values, dict):
        raise UserError(f"{where}: expected a mapping, got {type(values).__name__}")
    fields = {f.name: f for f in dataclasses.fields(cls)}
    out: dict[str, Any] = {}
    for key, value in values.items():
        if key not in fields:
            raise UserError(f"{where}: unknown field {key} (known: {', '.join(fields)})")
        f = fields[key]
        if key in skip:
            out[key] = value
            continue
        if f.default is not dataclasses.MISSING:
            default = f.default
        elif f.default_factory is not dataclasses.MISSING:
            default = f.default_factory()
        else:  # no default: a number is what the project's required fields hold
            default = 0.0
        out[key] = coerce(value, default, f"{where}.{key}")
    return out


def bracket_depth(text: str) -> int:
    """The deepest nesting of YAML flow brackets in text (quotes and comments not told apart: an
    upper bound). Readers refuse deep text before parsing: PyYAML slows down and finally overflows
    the stack on it."""
    depth = deepest = 0
    for ch in text:
        if ch in "[{":
            depth += 1
            deepest = max(deepest, depth)
        elif ch in "]}":
            depth = max(0, depth - 1)
    return deepest
