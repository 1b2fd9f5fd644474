"""Stream episodes into a shard; the file appears under its final name only when complete.

Episodes are written to ``<name>.tmp`` as they arrive (memory stays bounded), the root counts are
set on close, and the file is fsynced and renamed. A process killed at any point leaves either the
previous complete shard or a ``.tmp`` file, which no reader, manifest or glob for ``*.h5`` takes
for a shard.
"""

from __future__ import annotations

import json
import os
from pathlib import Path
from typing import Any

import h5py
import numpy as np

from mosdb.data.schema import (
    ACTIONS_GROUP,
    EPISODES_GROUP,
    FORMAT_NAME,
    FORMAT_VERSION,
    INDEX_FIELDS,
    INDEX_GROUP,
    LOCAL_OBS_GROUP,
    PROVENANCE_GROUP,
    CollectorInfo,
    Episode,
    ShardError,
    ShardLayout,
    episode_name,
    library_versions,
    task_layout,
    team_rule,
    team_signal,
)
from mosdb.envs.registry import TaskSpec

# gzip is the one filter every HDF5 build reads; shuffle first makes float32 compress far better.
# Level 1: higher levels cost several times the CPU for a few percent of size.
_COMPRESSION = {"compression": "gzip", "compression_opts": 1, "shuffle": True}
_CHUNK_BYTES = 1 << 18


def temporary_path(path: Path) -> Path:
    """Where a shard is written before the rename."""
    return path.with_name(path.name + ".tmp")


def _chunks(shape: tuple[int, ...], itemsize: int) -> tuple[int, ...] | None:
    if shape[0] == 0:
        return None
    row = max(itemsize * int(np.prod(shape[1:], dtype=np.int64)), 1)
    return (max(1, min(shape[0], _CHUNK_BYTES // row)), *shape[1:])


def write_array(group: h5py.Group, name: str, data: np.ndarray, compress: bool = True) -> None:
    """One chunked, gzip-compressed dataset (empty arrays stay contiguous: HDF5 cannot chunk them)."""
    chunks = _chunks(data.shape, data.dtype.itemsize) if compress else None
    if chunks is None:
        group.create_dataset(name, data=data)
    else:
        group.create_dataset(name, data=data, chunks=chunks, **_COMPRESSION)


def fsync_path(path: Path) -> None:
    fd = os.open(path, os.O_RDONLY)
    try:
        os.fsync(fd)
    finally:
        os.close(fd)


class ShardWriter:
    """Context manager that writes one shard: ``with ShardWriter(path, spec, info) as w: w.add(ep)``.

    Args:
        path: final file name (``.h5``).
        spec: the task the episodes come from.
        collector: who collected them.
        layout: local-observation dims and action bounds; read off the task's env when None.
        provenance: extra JSON-serializable records stored under ``/provenance/<key>`` (the filter
            puts its config, report and sources there).
        compress: gzip the episode arrays (off only for scratch files).
    """

    def __init__(self, path: str | os.PathLike, spec: TaskSpec, collector: CollectorInfo,
                 layout: ShardLayout | None = None, provenance: dict[str, Any] | None = None,
                 compress: bool = True):
        self.path = Path(path)
        self.tmp_path = temporary_path(self.path)
        self.spec = spec
        self.collector = collector
        self.layout = layout if layout is not None else task_layout(spec.name)
        self.provenance = dict(provenance or {})
        self.compress = compress
        self.rule = team_rule(spec.suite)
        self.agent_names = [f"agent_{i}" for i in range(spec.num_agents)]
        self.num_episodes = 0
        self.num_steps = 0
        self._file: h5py.File | None = None
        self._episodes: h5py.Group | None = None
        self._index: dict[str, list] = {name: [] for name in INDEX_FIELDS}
        self.closed = False

    # -- lifecycle -------------------------------------------------------------------------------
    def __enter__(self) -> ShardWriter:
        self.open()
        return self

    def __exit__(self, exc_type, exc, tb) -> None:
        if exc_type is None:
            self.close()
        else:
            self.abort()

    def open(self) -> None:
        if self._file is not None:
            return
        self.path.parent.mkdir(parents=True, exist_ok=True)
        self._file = h5py.File(self.tmp_path, "w")
        self._episodes = self._file.create_group(EPISODES_GROUP)
        self._write_root_attrs()

    def close(self) -> Path:
        """Finish the file: set the counts, flush, fsync, rename; returns the final path.

        If finishing fails (a full disk, say), the partial file is removed and the error re-raised:
        nothing is left under the temporary name, and nothing under the final one.
        """
        if self.closed:
            return self.path
        try:
            return self._finish()
        except BaseException:
            self.abort()
            raise

    def _finish(self) -> Path:
        self.open()  # a shard with no episodes is still a valid (empty) shard
        f = self._file
        f.attrs["num_episodes"] = self.num_episodes
        f.attrs["num_steps"] = self.num_steps
        index = f.create_group(INDEX_GROUP)
        n = self.spec.num_agents
        for name, dtype in INDEX_FIELDS.items():
            empty = (0, n) if name.startswith("agent_") else (0,)
            values = np.asarray(self._index[name], dtype=dtype) if self._index[name] else np.zeros(empty, dtype)
            index.create_dataset(name, data=values)
        if self.provenance:
            group = f.require_group(PROVENANCE_GROUP)
            for key, value in self.provenance.items():
                # Datasets, not attributes: HDF5 attributes are limited to 64 KiB.
                group.create_dataset(key, data=json.dumps(value, sort_keys=True))
        f.flush()
        f.close()
        self._file = None
        fsync_path(self.tmp_path)
        os.replace(self.tmp_path, self.path)
        fsync_path(self.path.parent)  # make the rename itself durable
        self.closed = True
        return self.path

    def abort(self) -> None:
        """Drop the partial file (used when the ``with`` block raises, or finishing fails)."""
        try:
            if self._file is not None:
                self._file.close()
        except Exception:  # noqa: S110  (the file is being thrown away; its close error is not the story)
            pass
        finally:
            self._file = None
            self.tmp_path.unlink(missing_ok=True)
            self.closed = True

    # -- content ---------------------------------------------------------------------------------
    def _write_root_attrs(self) -> None:
        spec, info, attrs = self.spec, self.collector, self._file.attrs
        attrs["format_name"] = FORMAT_NAME
        attrs["format_version"] = FORMAT_VERSION
        attrs["task"] = spec.name
        attrs["env_id"] = spec.env_id
        attrs["suite"] = spec.suite
        attrs["num_agents"] = spec.num_agents
        attrs["agent_names"] = self.agent_names
        attrs["state_dim"] = spec.state_dim
        attrs["obs_dims"] = np.asarray(spec.obs_dims, dtype=np.int64)
        attrs["local_obs_dims"] = np.asarray(self.layout.local_obs_dims, dtype=np.int64)
        attrs["action_dims"] = np.asarray(spec.action_dims, dtype=np.int64)
        attrs["action_low"] = np.asarray(self.layout.action_low, dtype=np.float32)
        attrs["action_high"] = np.asarray(self.layout.action_high, dtype=np.float32)
        attrs["episode_len"] = spec.episode_len
        # NaN marks "no velocity cost" (HDF5 attributes have no None).
        attrs["velocity_threshold"] = np.nan if spec.velocity_threshold is None else spec.velocity_threshold
        attrs["team_signal"] = self.rule
        attrs["collector_algo"] = info.algo
        attrs["cost_limit"] = float(info.cost_limit)
        attrs["seed"] = int(info.seed)
        attrs["collector_extra"] = json.dumps(info.extra, sort_keys=True)
        attrs["library_versions"] = json.dumps(library_versions(), sort_keys=True)
        attrs["num_episodes"] = 0
        attrs["num_steps"] = 0

    def _check(self, ep: Episode) -> None:
        n, T = self.spec.num_agents, ep.length
        expected = {
            "states": (T + 1, self.spec.state_dim), "rewards": (T, n), "costs": (T, n),
            "velocities": (T,), "terminated": (T,), "truncated": (T,),
        }
        problems = [f"{key} has shape {np.shape(getattr(ep, key))}, expected {shape}"
                    for key, shape in expected.items() if np.shape(getattr(ep, key)) != shape]
        if len(ep.actions) != n or len(ep.local_observations) != n:
            problems.append(f"expected {n} agents' actions and local observations, got "
                            f"{len(ep.actions)} and {len(ep.local_observations)}")
        else:
            for i in range(n):
                if np.shape(ep.actions[i]) != (T, self.spec.action_dims[i]):
                    problems.append(f"actions of agent {i} have shape {np.shape(ep.actions[i])}, "
                                    f"expected {(T, self.spec.action_dims[i])}")
                if np.shape(ep.local_observations[i]) != (T + 1, self.layout.local_obs_dims[i]):
                    problems.append(f"local observations of agent {i} have shape "
                                    f"{np.shape(ep.local_observations[i])}, expected "
                                    f"{(T + 1, self.layout.local_obs_dims[i])}")
        if problems:
            raise ShardError(self.path, f"episode {self.num_episodes} does not fit task {self.spec.name}: "
                             + "; ".join(problems))

    def add(self, ep: Episode) -> None:
        """Append one episode (written to disk now)."""
        if self.closed:
            raise ShardError(self.path, "writer is closed")
        self.open()
        self._check(ep)
        group = self._episodes.create_group(episode_name(self.num_episodes))
        c = self.compress
        rewards = np.asarray(ep.rewards, dtype=np.float32)
        costs = np.asarray(ep.costs, dtype=np.float32)
        write_array(group, "states", np.asarray(ep.states, dtype=np.float32), c)
        local, actions = group.create_group(LOCAL_OBS_GROUP), group.create_group(ACTIONS_GROUP)
        for i, name in enumerate(self.agent_names):
            write_array(local, name, np.asarray(ep.local_observations[i], dtype=np.float32), c)
            write_array(actions, name, np.asarray(ep.actions[i], dtype=np.float32), c)
        write_array(group, "rewards", rewards, c)
        write_array(group, "costs", costs, c)
        write_array(group, "velocities", np.asarray(ep.velocities, dtype=np.float32), c)
        write_array(group, "terminated", np.asarray(ep.terminated, dtype=bool), c)
        write_array(group, "truncated", np.asarray(ep.truncated, dtype=bool), c)
        values = {
            "length": ep.length,
            # float64 sums of the float32 steps: the reader and validator recompute them the same way.
            "return": float(team_signal(rewards, self.rule).sum(dtype=np.float64)),
            "cost_return": float(team_signal(costs, self.rule).sum(dtype=np.float64)),
            "agent_returns": rewards.sum(axis=0, dtype=np.float64),
            "agent_cost_returns": costs.sum(axis=0, dtype=np.float64),
            "reset_seed": int(ep.reset_seed), "iteration": int(ep.iteration), "snapshot_id": int(ep.snapshot_id),
            "deterministic": bool(ep.deterministic),
        }
        attrs = group.attrs
        for name, value in values.items():
            attrs[name] = value
            self._index[name].append(value)
        if ep.source_shard >= 0:  # curated files only
            attrs["source_shard"] = int(ep.source_shard)
            attrs["source_episode"] = int(ep.source_episode)
        self.num_episodes += 1
        self.num_steps += ep.length
