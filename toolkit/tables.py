"""Typed records from TOML tables: one place that checks keys and value types.

A configuration table (a pipeline file's `[recording]`, a datagen file's top
level) becomes a frozen dataclass. Unknown keys and values of the wrong type
are a `ConfigError` that names the file, the table and the key; ints are
accepted where a float is wanted. Range checks stay in each dataclass's
`__post_init__`, which runs here too.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Mapping
from typing import Any, TypeVar

from toolkit.errors import ConfigError

D = TypeVar("D")


def record_from_table(cls: type[D], raw: object, *, where: str, skip: tuple[str, ...] = ()) -> D:
    """`cls(**raw)` after checking `raw`'s keys against `cls`'s fields and each value's type against
    the field's default. `skip`: keys the caller converts itself (left out of the type check, passed
    through). ConfigError names `where` (e.g. "pipelines/demo.toml [recording]")."""
    if not isinstance(raw, Mapping):
        raise ConfigError(f"{where} must be a table, got {type(raw).__name__} {raw!r}")
    fields = {f.name: f for f in dataclasses.fields(cls)}  # type: ignore[arg-type]
    unknown = sorted(set(raw) - set(fields))
    if unknown:
        raise ConfigError(f"{where}: unknown key(s) {', '.join(unknown)}; known keys: {', '.join(fields)}")
    values: dict[str, Any] = {}
    for key, value in raw.items():
        if key not in skip:
            value = _checked(value, _default_of(fields[key]), f"{where} {key}")
        values[key] = value
    try:
        return cls(**values)
    except ConfigError as exc:
        raise ConfigError(f"{where}: {exc}") from exc


def _default_of(field: dataclasses.Field[Any]) -> Any:
    if field.default is not dataclasses.MISSING:
        return field.default
    if field.default_factory is not dataclasses.MISSING:
        return field.default_factory()
    return None


def _checked(value: Any, default: Any, where: str) -> Any:
    if default is None:
        return value
    expected = type(default)
    if expected is float and isinstance(value, int) and not isinstance(value, bool):
        return float(value)
    if expected is tuple and isinstance(value, list):
        return tuple(value)
    if not isinstance(value, expected) or (expected is int and isinstance(value, bool)):
        raise ConfigError(f"{where} must be {expected.__name__}, got {value!r}")
    return value
