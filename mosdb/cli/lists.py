"""Comma-separated option values, parsed one way for every command (``--cost-limit 25,15,5``)."""

from __future__ import annotations

import click


def split_commas(text: str) -> list[str]:
    """The non-empty, stripped items of ``text`` (possibly none)."""
    return [item.strip() for item in str(text).split(",") if item.strip()]


def comma_list(text: str, kind=str, param_hint: str | None = None) -> list:
    """The items of ``text`` converted by ``kind``; a usage error for an empty list or a bad item."""
    items = split_commas(text)
    if not items:
        raise click.BadParameter(f"expected a value or a comma-separated list, got {text!r}", param_hint=param_hint)
    try:
        return [kind(t) for t in items]
    except ValueError as exc:
        raise click.BadParameter(str(exc), param_hint=param_hint) from exc
