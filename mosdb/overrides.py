"""``--set FIELD=VALUE``: one parser of config overrides for every command that takes them.

A value is read by the field's annotated type: ``true``/``false`` for booleans, numbers for int and
float, text for str, and JSON for lists and tuples (``--set a_hidden_sizes=[64,64]``).
"""

from __future__ import annotations

import dataclasses
import json
import typing
from typing import Any


def parse_pairs(pairs: typing.Iterable[str]) -> dict[str, str]:
    """``["a=1", "b=x"]`` -> ``{"a": "1", "b": "x"}``; a pair without ``=`` raises ValueError."""
    out = {}
    for pair in pairs:
        key, sep, value = pair.partition("=")
        if not sep or not key.strip():
            raise ValueError(f"--set expects FIELD=VALUE, got {pair!r}")
        out[key.strip()] = value.strip()
    return out


def coerce_field(cls, name: str, text: str) -> Any:
    """``text`` as the value of dataclass ``cls``'s field ``name``; unknown fields list the valid ones."""
    hints = typing.get_type_hints(cls)
    if name not in hints:
        valid = ", ".join(f.name for f in dataclasses.fields(cls))
        raise ValueError(f"{cls.__name__} has no field {name!r}; fields: {valid}")
    kind = hints[name]
    origin = typing.get_origin(kind)
    if kind is bool:
        if text.lower() not in ("1", "0", "true", "false", "yes", "no"):
            raise ValueError(f"{name} expects true/false, got {text!r}")
        return text.lower() in ("1", "true", "yes")
    if origin in (list, tuple) or kind in (list, tuple):
        try:
            value = json.loads(text)
        except ValueError:
            raise ValueError(f"{name} expects a JSON list such as [64, 64], got {text!r}") from None
        if not isinstance(value, list):
            raise ValueError(f"{name} expects a JSON list such as [64, 64], got {text!r}")
        return tuple(value) if (origin or kind) is tuple else value
    if origin is typing.Union or type(kind).__name__ == "UnionType":  # X | None: the first non-None type
        kinds = [k for k in typing.get_args(kind) if k is not type(None)]
        if text.lower() == "none":
            return None
        kind = kinds[0]
    try:
        return kind(text)
    except (TypeError, ValueError):
        raise ValueError(f"{name} expects a {getattr(kind, '__name__', kind)}, got {text!r}") from None
