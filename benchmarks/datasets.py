"""Turn a ``--dataset`` argument into shard paths: a file, a folder of shards, or a dataset name.

A name (``mosdb/2x1Swimmer/mappo-lag-25-v0``) resolves under ``MOSDB_HOME/datasets`` where
``mosdb download`` puts it. ``{task}`` in the argument is replaced by each task of the grid, so one
``--dataset mosdb/{task}/mixed-25-v0`` serves a multi-task sweep.
"""

from __future__ import annotations

from pathlib import Path

from mosdb.names import DatasetName, InvalidNameError
from mosdb.paths import datasets_dir


class DatasetNotFoundError(FileNotFoundError):
    """The dataset argument names nothing readable; the message says what was tried."""


def resolve_dataset(argument: str, task: str) -> list[Path]:
    """Shard paths for ``argument`` (with ``{task}`` filled in), sorted; raises if none exist."""
    text = argument.replace("{task}", task)
    path = Path(text).expanduser()
    if path.is_file():
        return [path]
    if path.is_dir():
        shards = sorted(path.rglob("*.h5"))
        if not shards:
            raise DatasetNotFoundError(f"folder {path} holds no .h5 shards")
        return shards
    try:
        name = DatasetName.parse(text)
    except InvalidNameError:
        raise DatasetNotFoundError(
            f"dataset {text!r} is neither an existing file or folder nor a dataset name "
            f"like mosdb/2x1Swimmer/mappo-lag-25-v0") from None
    folder = datasets_dir() / name.path
    shards = sorted(folder.rglob("*.h5")) if folder.is_dir() else []
    if not shards:
        from mosdb.builder.build import build_hint

        hint = build_hint(text)
        raise DatasetNotFoundError(f"dataset {text} is not under {folder}; fetch it with `mosdb download {text}`"
                                   + (f", or: {hint}" if hint else ""))
    return shards
