"""MOSDB shard schema v1: names, in-memory records and the rules every other module shares.

The on-disk layout is documented for outsiders in ``docs/format.md``; this module is its single
definition in code. Shapes: T steps of an episode, n agents, S global-state dim, d_i agent i's
local-observation dim, A_i agent i's action dim.
"""

from __future__ import annotations

import hashlib
import json
import sys
from dataclasses import dataclass, field
from functools import cache
from typing import Any

import numpy as np

FORMAT_NAME = "mosdb-shard"
FORMAT_VERSION = 1
SUPPORTED_VERSIONS = frozenset({1})

EPISODES_GROUP = "episodes"
PROVENANCE_GROUP = "provenance"
# Per-agent datasets live in subgroups keyed by agent name.
LOCAL_OBS_GROUP = "local_observations"
ACTIONS_GROUP = "actions"

# Root attributes a valid v1 shard must carry (others are optional extras).
REQUIRED_ROOT_ATTRS = (
    "format_name", "format_version", "task", "env_id", "suite", "num_agents", "agent_names", "state_dim",
    "obs_dims", "local_obs_dims", "action_dims", "action_low", "action_high", "episode_len",
    "velocity_threshold", "team_signal", "collector_algo", "cost_limit", "seed", "collector_extra",
    "library_versions", "num_episodes", "num_steps",
)
# Members of every /episodes/<i> group (the two per-agent ones are groups keyed by agent name).
EPISODE_KEYS = ("states", "rewards", "costs", "velocities", "terminated", "truncated", LOCAL_OBS_GROUP,
                ACTIONS_GROUP)
REQUIRED_EPISODE_ATTRS = (
    "length", "return", "cost_return", "agent_returns", "agent_cost_returns", "reset_seed", "iteration",
    "snapshot_id", "deterministic",
)
# /index/<name>: the episode attributes above as one (E,) or (E, n) dataset each, in episode order;
# a cache written by ShardWriter so opening a shard reads 9 datasets instead of 9 x E attributes.
INDEX_GROUP = "index"
INDEX_FIELDS: dict[str, type] = {
    "length": np.int64, "return": np.float64, "cost_return": np.float64, "agent_returns": np.float64,
    "agent_cost_returns": np.float64, "reset_seed": np.int64, "iteration": np.int64, "snapshot_id": np.int64,
    "deterministic": np.bool_,
}
# Team signal rules: "shared" = every agent gets the same per-step value (velocity tasks), the team
# value is that value (agent 0's); "sum" = per-agent signals (MOS Goal), the team value is their sum.
TEAM_SIGNAL_RULES = ("shared", "sum")


class ShardError(ValueError):
    """A shard that cannot be read or is not valid; the message names the file and the problem."""

    def __init__(self, path: Any, problem: str):
        self.path = str(path)
        self.problem = problem
        super().__init__(f"{self.path}: {problem}")


@dataclass
class CollectorInfo:
    """Who produced a shard's episodes."""

    algo: str
    """Collector algorithm, e.g. ``mappo-lag``, ``macpo``, ``random``."""
    cost_limit: float
    """The cost limit the collector was trained under."""
    seed: int
    """The collector run's seed."""
    extra: dict = field(default_factory=dict)
    """Anything else JSON-serializable (hyperparameters, host, ...)."""


@dataclass
class Episode:
    """One episode in memory, exactly what a shard stores per episode group."""

    states: np.ndarray
    """(T+1, S) float32: the initial global state, then the state after every step."""
    local_observations: list[np.ndarray]
    """Per agent (T+1, d_i) float32, aligned with ``states``."""
    actions: list[np.ndarray]
    """Per agent (T, A_i) float32: the action the environment executed."""
    rewards: np.ndarray
    """(T, n) float32 per-agent rewards."""
    costs: np.ndarray
    """(T, n) float32 per-agent costs."""
    velocities: np.ndarray
    """(T,) float32: the torso speed each step's cost was judged on."""
    terminated: np.ndarray
    """(T,) bool."""
    truncated: np.ndarray
    """(T,) bool."""
    reset_seed: int = -1
    iteration: int = -1
    """Collector training iteration that produced the episode (-1: unknown)."""
    snapshot_id: int = -1
    """Policy snapshot id (-1: unknown)."""
    deterministic: bool = False
    """True for an evaluation episode (mean action)."""
    source_shard: int = -1
    """Index into the ``provenance/sources`` list of a curated file (-1: not curated)."""
    source_episode: int = -1
    """Episode index inside that source shard (-1: not curated)."""

    @property
    def length(self) -> int:
        return int(self.rewards.shape[0])

    def content_hash(self) -> str:
        """sha256 (hex) of what the episode is: states, local observations, actions, rewards, costs,
        velocities and the end flags. Metadata (seed, iteration, snapshot, provenance) is left out,
        so two runs that replayed the same episode hash alike."""
        digest = hashlib.sha256()
        for array in (self.states, *self.local_observations, *self.actions, self.rewards, self.costs,
                      self.velocities, self.terminated, self.truncated):
            array = np.ascontiguousarray(array)
            digest.update(f"{array.dtype.str}{array.shape}".encode())
            digest.update(array.tobytes())
        return digest.hexdigest()

    @property
    def num_agents(self) -> int:
        return int(self.rewards.shape[1])


@dataclass(frozen=True)
class ShardLayout:
    """Per-task facts a shard records that the task registry does not hold (read off the env)."""

    local_obs_dims: tuple[int, ...]
    action_low: np.ndarray
    """(A,) joint action lower bound (agents' bounds concatenated)."""
    action_high: np.ndarray
    """(A,) joint action upper bound."""


def team_rule(suite: str) -> str:
    """Which team-signal rule a task suite follows (see ``TEAM_SIGNAL_RULES``)."""
    return "shared" if suite == "velocity" else "sum"


def team_signal(values: np.ndarray, rule: str) -> np.ndarray:
    """Team reward or cost from per-agent values (..., n) -> (...): the one place this rule lives.

    ``shared``: all agents receive the same value, so the team value is agent 0's (summing would
    count the one system reward n times). ``sum``: per-agent signals add up.
    """
    values = np.asarray(values)
    if rule == "shared":
        return values[..., 0]
    if rule == "sum":
        return values.sum(axis=-1)
    raise ValueError(f"unknown team signal rule {rule!r}; expected one of {TEAM_SIGNAL_RULES}")


@cache
def _task_layout(task: str) -> ShardLayout:
    from mosdb.envs import make_env

    env = make_env(task)
    try:
        agents = env.possible_agents
        low = np.concatenate([env.action_space(a).low for a in agents]).astype(np.float32)
        high = np.concatenate([env.action_space(a).high for a in agents]).astype(np.float32)
        dims = tuple(int(env.local_observation_spaces[a].shape[0]) for a in agents)
    finally:
        env.close()
    return ShardLayout(local_obs_dims=dims, action_low=low, action_high=high)


def task_layout(task: str) -> ShardLayout:
    """Local-observation dims and action bounds of a task, read once per process from its env."""
    return _task_layout(task)


def library_versions() -> dict[str, str]:
    """Versions of the packages that shape the data, recorded in every shard."""
    from importlib.metadata import PackageNotFoundError, version

    out = {"python": sys.version.split()[0]}
    for name in ("mosdb", "numpy", "h5py", "mujoco", "gymnasium", "gymnasium-robotics", "pettingzoo"):
        try:
            out[name] = version(name)
        except PackageNotFoundError:
            out[name] = "absent"
    return out


def decode_attr(value: Any) -> Any:
    """An HDF5 attribute as a plain Python value (bytes -> str, numpy scalars/arrays -> lists)."""
    if isinstance(value, bytes):
        return value.decode("utf-8")
    if isinstance(value, np.ndarray):
        return [decode_attr(v) for v in value.tolist()] if value.dtype.kind in "OSU" else value.tolist()
    if isinstance(value, np.generic):
        return value.item()
    return value


# Root attributes stored as JSON strings (nested values HDF5 attributes cannot hold).
JSON_ROOT_ATTRS = ("collector_extra", "library_versions")


def root_metadata(attrs: Any) -> dict[str, Any]:
    """Decode a shard's root attributes into a plain dict (JSON attrs parsed)."""
    out = {key: decode_attr(attrs[key]) for key in attrs}
    for key in JSON_ROOT_ATTRS:
        if isinstance(out.get(key), str):
            out[key] = json.loads(out[key])
    return out


def episode_name(index: int) -> str:
    """Name of episode ``index``'s group inside ``/episodes`` (readers order by the integer)."""
    return f"{index:06d}"
