"""Open one or many shards as one dataset: lazy episodes, per-episode attributes, flat arrays for views.

Opening reads only root and episode attributes (enough for returns, the filter and ``mosdb info``);
episode arrays are read when an episode is asked for or when a view is built. Every h5py failure
surfaces as :class:`ShardError` naming the file.
"""

from __future__ import annotations

import contextlib
import os
from collections.abc import Iterator, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import h5py
import numpy as np

from mosdb.data.schema import (
    ACTIONS_GROUP,
    EPISODES_GROUP,
    FORMAT_NAME,
    INDEX_FIELDS,
    INDEX_GROUP,
    LOCAL_OBS_GROUP,
    PROVENANCE_GROUP,
    SUPPORTED_VERSIONS,
    Episode,
    ShardError,
    root_metadata,
    team_signal,
)
from mosdb.envs.registry import TaskSpec, UnknownTaskError, get_task

# Shapes and names that must agree before shards can be read as one dataset.
_COMPATIBLE_KEYS = ("task", "num_agents", "agent_names", "state_dim", "local_obs_dims", "action_dims",
                    "team_signal")


@contextlib.contextmanager
def reading(path: Any, what: str) -> Iterator[None]:
    """Turn low-level HDF5 failures into a :class:`ShardError` that says what was being read."""
    try:
        yield
    except ShardError:
        raise
    except (OSError, KeyError, ValueError, TypeError, RuntimeError, IndexError) as exc:
        raise ShardError(path, f"{what}: {type(exc).__name__}: {exc}") from exc


def open_h5(path: str | os.PathLike) -> h5py.File:
    """Open a file read-only, or fail with a ShardError saying why it is not a readable HDF5 file."""
    path = Path(path)
    if not path.exists():
        raise ShardError(path, "no such file")
    if path.is_dir():
        raise ShardError(path, "is a folder, not a shard file")
    with reading(path, "cannot open as HDF5 (truncated, corrupt or not an HDF5 file)"):
        return h5py.File(path, "r")


def check_header(path: Any, metadata: dict[str, Any]) -> None:
    """Refuse files that are not MOSDB shards of a supported version."""
    name = metadata.get("format_name")
    if name != FORMAT_NAME:
        raise ShardError(path, f"not a MOSDB shard (format_name is {name!r}, expected {FORMAT_NAME!r})")
    version = metadata.get("format_version")
    if version not in SUPPORTED_VERSIONS:
        raise ShardError(path, f"unsupported format_version {version!r}; this MOSDB reads versions "
                         f"{sorted(SUPPORTED_VERSIONS)}")


def episode_names(path: Any, f: h5py.File) -> list[str]:
    """Episode group names in episode order (sorted by their integer value)."""
    if EPISODES_GROUP not in f:
        raise ShardError(path, f"missing the /{EPISODES_GROUP} group")
    names = list(f[EPISODES_GROUP].keys())
    bad = [n for n in names if not n.isdigit()]
    if bad:
        raise ShardError(path, f"episode group names must be integers, found {bad[:3]}")
    return sorted(names, key=int)


@dataclass
class EpisodeTable:
    """Per-episode attributes of a dataset, one row per episode. Shapes: E episodes, n agents."""

    lengths: np.ndarray
    """(E,) int64."""
    returns: np.ndarray
    """(E,) float64 team return."""
    cost_returns: np.ndarray
    """(E,) float64 team cost return."""
    agent_returns: np.ndarray
    """(E, n) float64."""
    agent_cost_returns: np.ndarray
    """(E, n) float64."""
    reset_seeds: np.ndarray
    iterations: np.ndarray
    snapshot_ids: np.ndarray
    deterministic: np.ndarray
    """(E,) bool."""
    shard: np.ndarray
    """(E,) int64: index of the shard (in the dataset's path list) holding the episode."""
    index_in_shard: np.ndarray
    """(E,) int64."""

    @property
    def starts(self) -> np.ndarray:
        """(E,) int64 offset of each episode's first step in the flat step arrays."""
        return np.concatenate([[0], np.cumsum(self.lengths)[:-1]]).astype(np.int64) if len(self.lengths) \
            else np.zeros(0, dtype=np.int64)


# EpisodeTable field <- episode attribute (and /index dataset) name.
_TABLE_FIELDS = {"lengths": "length", "returns": "return", "cost_returns": "cost_return",
                 "agent_returns": "agent_returns", "agent_cost_returns": "agent_cost_returns",
                 "reset_seeds": "reset_seed", "iterations": "iteration", "snapshot_ids": "snapshot_id",
                 "deterministic": "deterministic"}


def read_index(path: Any, f: h5py.File, num_episodes: int, n: int) -> dict[str, np.ndarray] | None:
    """The ``/index`` cache of episode attributes, or None when absent or not matching the episodes."""
    if INDEX_GROUP not in f:
        return None
    with reading(path, f"/{INDEX_GROUP}"):
        g = f[INDEX_GROUP]
        if any(name not in g for name in INDEX_FIELDS):
            return None
        columns = {name: g[name][()].astype(dtype) for name, dtype in INDEX_FIELDS.items()}
    if any(len(col) != num_episodes for col in columns.values()):
        return None
    if columns["agent_returns"].shape != (num_episodes, n) or columns["agent_cost_returns"].shape != (num_episodes, n):
        return None
    return columns


def read_attribute_columns(path: Any, f: h5py.File, names: list[str], n: int) -> dict[str, np.ndarray]:
    """The episode attributes of every episode group, read one group at a time (slow; the truth)."""
    E = len(names)
    columns = {name: np.zeros((E, n) if name.startswith("agent_") else E, dtype=dtype)
               for name, dtype in INDEX_FIELDS.items()}
    group = f[EPISODES_GROUP]
    for j, episode in enumerate(names):
        with reading(path, f"episode {episode} attributes"):
            attrs = group[episode].attrs
            for name, column in columns.items():
                column[j] = attrs[name]
    return columns


def _read_table(path: Any, f: h5py.File, names: list[str], n: int, shard: int) -> EpisodeTable:
    columns = read_index(path, f, len(names), n)
    if columns is None:
        columns = read_attribute_columns(path, f, names, n)
    E = len(names)
    return EpisodeTable(shard=np.full(E, shard, dtype=np.int64), index_in_shard=np.arange(E, dtype=np.int64),
                        **{field: columns[name] for field, name in _TABLE_FIELDS.items()})


def _concat_tables(tables: Sequence[EpisodeTable]) -> EpisodeTable:
    return EpisodeTable(**{k: np.concatenate([getattr(t, k) for t in tables])
                           for k in EpisodeTable.__dataclass_fields__})


def read_episode(path: Any, f: h5py.File, name: str, agent_names: Sequence[str]) -> Episode:
    """Read one episode group fully."""
    with reading(path, f"episode {name}"):
        g = f[EPISODES_GROUP][name]
        a = g.attrs
        return Episode(
            states=g["states"][()], rewards=g["rewards"][()], costs=g["costs"][()],
            local_observations=[g[LOCAL_OBS_GROUP][agent][()] for agent in agent_names],
            actions=[g[ACTIONS_GROUP][agent][()] for agent in agent_names],
            velocities=g["velocities"][()], terminated=g["terminated"][()], truncated=g["truncated"][()],
            reset_seed=int(a["reset_seed"]), iteration=int(a["iteration"]), snapshot_id=int(a["snapshot_id"]),
            deterministic=bool(a["deterministic"]), source_shard=int(a.get("source_shard", -1)),
            source_episode=int(a.get("source_episode", -1)))


class Dataset:
    """One or many shards of one task, read as a single dataset (episodes in path order).

    Attributes:
        paths: the shard files.
        spec: the task.
        metadata: the first shard's root attributes, with ``num_episodes``/``num_steps`` totalled.
        shard_metadata: every shard's root attributes.
        table: the per-episode attributes (:class:`EpisodeTable`).
    """

    def __init__(self, paths: Sequence[str | os.PathLike]):
        if not paths:
            raise ValueError("open_dataset needs at least one shard path")
        self.paths = [Path(p) for p in paths]
        self.shard_metadata: list[dict[str, Any]] = []
        self._names: list[list[str]] = []
        tables = []
        for k, path in enumerate(self.paths):
            with open_h5(path) as f, reading(path, "malformed shard header"):
                meta = root_metadata(f.attrs)
                check_header(path, meta)
                missing = [key for key in _COMPATIBLE_KEYS if key not in meta]
                if missing:
                    raise ShardError(path, f"missing root attributes {missing}")
                if self.shard_metadata:
                    first = self.shard_metadata[0]
                    diff = [key for key in _COMPATIBLE_KEYS if meta[key] != first[key]]
                    if diff:
                        raise ShardError(path, f"cannot be read together with {self.paths[0]}: they differ in "
                                         + ", ".join(f"{key} ({meta[key]!r} vs {first[key]!r})" for key in diff))
                names = episode_names(path, f)
                tables.append(_read_table(path, f, names, int(meta["num_agents"]), k))
            self.shard_metadata.append(meta)
            self._names.append(names)
        self.table = _concat_tables(tables)
        self.metadata = dict(self.shard_metadata[0])
        self.metadata["num_episodes"] = len(self.table.lengths)
        self.metadata["num_steps"] = int(self.table.lengths.sum())
        try:
            self.spec: TaskSpec = get_task(self.metadata["task"])
        except UnknownTaskError as exc:
            raise ShardError(self.paths[0], str(exc)) from None
        self.agent_names: list[str] = list(self.metadata["agent_names"])
        self.num_agents = int(self.metadata["num_agents"])
        self.team_rule = str(self.metadata["team_signal"])
        self._cache: dict[str, Any] = {}

    # -- episodes --------------------------------------------------------------------------------
    def __len__(self) -> int:
        return len(self.table.lengths)

    @property
    def num_steps(self) -> int:
        return int(self.table.lengths.sum())

    def episodes(self, indices: Sequence[int] | np.ndarray | None = None) -> Iterator[Episode]:
        """Yield every episode (or those at dataset ``indices``, in the order given), one at a time."""
        if indices is None:
            for k, path in enumerate(self.paths):
                with open_h5(path) as f:
                    for name in self._names[k]:
                        yield read_episode(path, f, name, self.agent_names)
            return
        indices = np.asarray(indices, dtype=np.int64)
        if indices.size and (indices.min() < 0 or indices.max() >= len(self)):
            raise IndexError(f"episode indices must lie in [0, {len(self)})")
        handles: dict[int, h5py.File] = {}  # each shard opened once, however the indices interleave
        try:
            for index in indices:
                k, j = int(self.table.shard[index]), int(self.table.index_in_shard[index])
                if k not in handles:
                    handles[k] = open_h5(self.paths[k])
                yield read_episode(self.paths[k], handles[k], self._names[k][j], self.agent_names)
        finally:
            for f in handles.values():
                f.close()

    def episode(self, index: int) -> Episode:
        """Read episode ``index`` (dataset order)."""
        if not -len(self) <= index < len(self):
            raise IndexError(f"episode index {index} out of range for {len(self)} episodes")
        index %= len(self)
        k, j = int(self.table.shard[index]), int(self.table.index_in_shard[index])
        with open_h5(self.paths[k]) as f:
            return read_episode(self.paths[k], f, self._names[k][j], self.agent_names)

    def episode_hashes(self) -> list[str]:
        """Every episode's :meth:`Episode.content_hash`, in dataset order (read once, then cached)."""
        if "hashes" not in self._cache:
            self._cache["hashes"] = [ep.content_hash() for ep in self.episodes()]
        return self._cache["hashes"]

    def duplicate_mask(self) -> np.ndarray:
        """(E,) bool: True for an episode whose content repeats an earlier one (the first copy is False)."""
        seen: set[str] = set()
        mask = np.zeros(len(self), dtype=bool)
        for i, digest in enumerate(self.episode_hashes()):
            mask[i] = digest in seen
            seen.add(digest)
        return mask

    def episode_lengths(self) -> np.ndarray:
        """(E,) int64."""
        return self.table.lengths

    def episode_returns(self) -> np.ndarray:
        """(E,) team return (see ``team_signal``)."""
        return self.table.returns

    def episode_cost_returns(self) -> np.ndarray:
        """(E,) team cost return."""
        return self.table.cost_returns

    def agent_returns(self) -> np.ndarray:
        """(E, n) per-agent returns."""
        return self.table.agent_returns

    def agent_cost_returns(self) -> np.ndarray:
        """(E, n) per-agent cost returns."""
        return self.table.agent_cost_returns

    def provenance(self, index: int = 0) -> dict[str, Any]:
        """The ``/provenance`` records of shard ``index`` (empty for raw shards)."""
        import json

        path = self.paths[index]
        with open_h5(path) as f, reading(path, "provenance"):
            if PROVENANCE_GROUP not in f:
                return {}
            g = f[PROVENANCE_GROUP]
            return {key: json.loads(g[key][()]) for key in g}

    # -- flat arrays (for views) -----------------------------------------------------------------
    def flat(self, key: str) -> Any:
        """All episodes' ``key`` concatenated (cached): ``states`` (N+E, S), ``local_observations``
        [(N+E, d_i)], ``actions`` [(N, A_i)], ``rewards``/``costs`` (N, n), ``velocities``,
        ``terminated``, ``truncated`` (N,). State-like arrays hold T+1 rows per episode."""
        if key not in self._cache:
            self._cache[key] = self._load(key)
        return self._cache[key]

    def _load(self, key: str) -> Any:
        lengths = self.table.lengths
        meta, n = self.metadata, self.num_agents
        plus = 1 if key in ("states", "local_observations") else 0
        rows = lengths + plus
        offsets = np.concatenate([[0], np.cumsum(rows)]).astype(np.int64)
        total = int(offsets[-1])
        if key == "states":
            outs = [np.zeros((total, int(meta["state_dim"])), dtype=np.float32)]
        elif key == "local_observations":
            outs = [np.zeros((total, int(d)), dtype=np.float32) for d in meta["local_obs_dims"]]
        elif key == "actions":
            outs = [np.zeros((total, int(d)), dtype=np.float32) for d in meta["action_dims"]]
        elif key in ("rewards", "costs"):
            outs = [np.zeros((total, n), dtype=np.float32)]
        elif key == "velocities":
            outs = [np.zeros(total, dtype=np.float32)]
        elif key in ("terminated", "truncated"):
            outs = [np.zeros(total, dtype=bool)]
        else:
            raise KeyError(f"unknown episode array {key!r}")
        e = 0
        for k, path in enumerate(self.paths):
            with open_h5(path) as f:
                group = f[EPISODES_GROUP]
                for name in self._names[k]:
                    with reading(path, f"episode {name}/{key}"):
                        g = group[name]
                        sources = [g[key][agent] for agent in self.agent_names] \
                            if key in (LOCAL_OBS_GROUP, ACTIONS_GROUP) else [g[key]]
                        for out, dset in zip(outs, sources, strict=True):
                            if dset.shape[0] != rows[e]:
                                raise ShardError(path, f"episode {name}/{key} has {dset.shape[0]} rows, "
                                                 f"its length attribute implies {rows[e]}")
                            dset.read_direct(out, dest_sel=np.s_[offsets[e]:offsets[e + 1]])
                    e += 1
        return outs if key in (LOCAL_OBS_GROUP, ACTIONS_GROUP) else outs[0]

    def team(self, values: np.ndarray) -> np.ndarray:
        """Team signal of per-agent values (..., n) under this dataset's rule."""
        return team_signal(values, self.team_rule)

    # -- views -----------------------------------------------------------------------------------
    def centralized(self):
        """The joint view (CTCE baselines, DSRL export): see :class:`CentralizedView`."""
        from mosdb.data.views import CentralizedView

        return CentralizedView(self)

    def per_agent(self, obs_mode: str = "state-id", cache_bytes: int | None = None):
        """The per-agent view (MOSDT): see :class:`PerAgentView` (``cache_bytes``: memory for
        precomputed actor observations; None: its default, 1 GiB)."""
        from mosdb.data.views import CACHE_BYTES, PerAgentView

        return PerAgentView(self, obs_mode, CACHE_BYTES if cache_bytes is None else cache_bytes)


def open_dataset(paths: str | os.PathLike | Sequence[str | os.PathLike]) -> Dataset:
    """Open one shard or several shards of the same task as one :class:`Dataset`."""
    if isinstance(paths, (str, os.PathLike)):
        paths = [paths]
    return Dataset(list(paths))
