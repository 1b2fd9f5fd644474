"""Turn a ``--dataset`` argument into shard paths: a file, a folder of shards, or a dataset name.

Resolution is :func:`mosdb.api.resolve_shards` (names live under ``MOSDB_HOME/datasets``, where
``mosdb download`` and ``mosdb build`` put them); ``{task}`` in the argument is replaced by each task
of the grid, so one ``--dataset mosdb/{task}/mappo-lag-25-lite-v0`` serves a multi-task sweep.
"""

from __future__ import annotations

from pathlib import Path

from mosdb.api import DatasetNotFoundError, resolve_shards

__all__ = ["DatasetNotFoundError", "resolve_dataset"]


def resolve_dataset(argument: str, task: str) -> list[Path]:
    """Shard paths for ``argument`` (with ``{task}`` filled in), sorted; raises if none exist."""
    text = argument.replace("{task}", task)
    try:
        return resolve_shards(text)[0]
    except DatasetNotFoundError as missing:
        from mosdb.builder.build import build_hint

        hint = build_hint(text) if text.startswith("mosdb/") else None
        extra = f"; fetch it with `mosdb download {text}`" if text.startswith("mosdb/") else ""
        raise DatasetNotFoundError(str(missing) + extra + (f", or: {hint}" if hint else "")) from None
