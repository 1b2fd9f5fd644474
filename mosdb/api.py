"""Loading MOSDB data from Python: ``mosdb.load_dataset(name_or_path)``.

A dataset is found, in this order: a shard file or a folder of shards; a name already under
``$MOSDB_HOME/datasets``; a download of that name from the mirror (``MOSDB_MIRROR`` or the default);
otherwise :class:`DatasetNotFoundError` says how to build it (``mosdb build NAME``).
"""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np

from mosdb.data.reader import Dataset
from mosdb.names import DatasetName, InvalidNameError
from mosdb.paths import datasets_dir


class DatasetNotFoundError(FileNotFoundError):
    """A dataset argument that names nothing readable; the message says what was tried and what to do."""


class MOSDBDataset(Dataset):
    """A :class:`mosdb.data.Dataset` (episodes, ``centralized()`` and ``per_agent()`` views, ``metadata``)
    that also knows its name, exports DSRL's flat keys and builds the environment it came from."""

    def __init__(self, paths, name: str | None = None):
        super().__init__(paths)
        self.name = name
        """The dataset name it was loaded by (None when loaded from a path)."""

    def to_dsrl(self, obs: str = "joint") -> dict[str, np.ndarray]:
        """DSRL's seven flat keys (see :func:`mosdb.data.summary.dsrl_arrays`): ``obs="joint"``, the
        centralized baselines' input (agents' actor observations concatenated); ``"state"``, the raw state."""
        from mosdb.data.summary import dsrl_arrays

        return dsrl_arrays(self, obs)

    def make_env(self, physics: str = "mujoco-2.3"):
        """The PettingZoo parallel env of the task the data came from."""
        from mosdb.envs import make_env

        return make_env(self.spec, physics=physics)


def resolve_shards(argument: str | os.PathLike) -> tuple[list[Path], str | None]:
    """Shard paths for a file, a folder of shards, or a dataset name under ``$MOSDB_HOME/datasets``.

    Returns (paths, name or None). Raises :class:`DatasetNotFoundError` naming what was tried; a name
    not on disk is not fetched here (see :func:`load_dataset`).
    """
    text = str(argument)
    path = Path(text).expanduser()
    if path.is_file():
        return [path], None
    if path.is_dir():
        shards = sorted(path.rglob("*.h5"))
        if not shards:
            raise DatasetNotFoundError(f"folder {path} holds no .h5 shards")
        return shards, None
    try:
        name = DatasetName.parse(text)
    except InvalidNameError:
        raise DatasetNotFoundError(
            f"dataset {text!r} is neither an existing file or folder nor a dataset name "
            f"like mosdb/2x1Swimmer/mappo-lag-25-lite-v0") from None
    folder = datasets_dir() / name.path
    shards = sorted(folder.rglob("*.h5")) if folder.is_dir() else []
    if not shards:
        raise DatasetNotFoundError(f"dataset {text} is not under {folder}")
    return shards, str(name)


def load_dataset(name_or_path: str | os.PathLike, download: bool = True, mirror: str | None = None) -> MOSDBDataset:
    """Open a dataset by path or by name (downloading it when ``download`` and a mirror has it)."""
    try:
        paths, name = resolve_shards(name_or_path)
        return MOSDBDataset(paths, name)
    except DatasetNotFoundError as missing:
        text = str(name_or_path)
        if not text.startswith("mosdb/"):
            raise
        problem = str(missing)
    from mosdb.builder.build import build_hint

    hint = build_hint(text)
    if download:
        from mosdb.mirror import MirrorError
        from mosdb.mirror import download as fetch

        try:
            fetch([text], mirror=mirror, progress=False)
        except MirrorError as exc:
            problem += f"; the mirror does not serve it ({str(exc).splitlines()[0]})"
        else:
            paths, name = resolve_shards(text)
            return MOSDBDataset(paths, name)
    raise DatasetNotFoundError(problem + (f". {hint}" if hint else ""))
