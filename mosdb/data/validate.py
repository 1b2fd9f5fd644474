"""The data contract of a shard, checked: used by the writer's tests, downloads and ``mosdb verify``.

``shard_problems`` lists everything wrong with a file (an empty list means valid);
``validate_shard`` raises one :class:`ShardError` naming the file and its problems. A foreign,
truncated or corrupt file gives a problem statement, never an h5py traceback.
"""

from __future__ import annotations

import os
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from mosdb.data.reader import (
    check_header,
    episode_names,
    open_h5,
    read_attribute_columns,
    read_index,
    reading,
)
from mosdb.data.schema import (
    ACTIONS_GROUP,
    EPISODE_KEYS,
    EPISODES_GROUP,
    INDEX_GROUP,
    LOCAL_OBS_GROUP,
    REQUIRED_EPISODE_ATTRS,
    REQUIRED_ROOT_ATTRS,
    TEAM_SIGNAL_RULES,
    ShardError,
    root_metadata,
    team_signal,
)
from mosdb.envs.registry import UnknownTaskError, get_task

__all__ = ["ShardError", "ShardSummary", "shard_problems", "validate_shard"]

# Actions are float32 copies of what the env executed; allow float32 rounding at the bounds.
_ACTION_TOL = 1e-5


@dataclass(frozen=True)
class ShardSummary:
    """What a valid shard holds."""

    path: str
    task: str
    format_version: int
    num_episodes: int
    num_steps: int


class _TooMany(Exception):
    pass


class _Problems(list):
    def __init__(self, limit: int):
        super().__init__()
        self.limit = limit

    def add(self, message: str) -> None:
        self.append(message)
        if len(self) >= self.limit:
            raise _TooMany


def _check_root(meta: dict, problems: _Problems) -> tuple | None:
    missing = [key for key in REQUIRED_ROOT_ATTRS if key not in meta]
    if missing:
        problems.add(f"missing root attributes {missing}")
        return None
    try:
        spec = get_task(str(meta["task"]))
    except UnknownTaskError as exc:
        problems.add(str(exc))
        return None
    n = int(meta["num_agents"])
    action_dims = [int(d) for d in meta["action_dims"]]
    for key, value, expected in (("num_agents", n, spec.num_agents),
                                 ("action_dims", action_dims, list(spec.action_dims)),
                                 ("state_dim", int(meta["state_dim"]), spec.state_dim)):
        if value != expected:
            problems.add(f"root attribute {key} is {value}, but task {spec.name} has {expected}")
    if len(meta["agent_names"]) != n or len(meta["local_obs_dims"]) != n:
        problems.add(f"agent_names and local_obs_dims must have {n} entries")
    low = np.asarray(meta["action_low"], dtype=np.float64)
    high = np.asarray(meta["action_high"], dtype=np.float64)
    if low.shape != (sum(action_dims),) or high.shape != low.shape or np.any(low > high):
        problems.add(f"action_low/action_high must be ({sum(action_dims)},) bounds with low <= high")
        low = high = None
    if meta["team_signal"] not in TEAM_SIGNAL_RULES:
        problems.add(f"team_signal is {meta['team_signal']!r}, expected one of {TEAM_SIGNAL_RULES}")
    for key in ("num_episodes", "num_steps"):  # readers allocate by them: 1e11 must not pass
        if not _is_count(meta[key]):
            problems.add(f"root attribute {key} is {meta[key]!r}, expected an integer in [0, 2**40)")
    if "cost_limit" in meta and not _is_limit(meta["cost_limit"]):
        problems.add(f"root attribute cost_limit is {meta['cost_limit']!r}, expected a finite number >= 0")
    return spec, n, action_dims, low, high


def _is_count(value) -> bool:
    try:
        number = float(value)
    except (TypeError, ValueError):
        return False
    return number.is_integer() and 0 <= number < 2**40


def _is_limit(value) -> bool:
    if isinstance(value, (str, bytes)):
        return False
    try:
        number = float(value)
    except (TypeError, ValueError):
        return False
    return bool(np.isfinite(number)) and number >= 0


def _check_index_lengths(f, meta: dict, problems: _Problems) -> None:
    """The episode lengths readers allocate by (cheap: one small dataset): (E,), each >= 1, summing
    to num_steps."""
    if INDEX_GROUP not in f or "length" not in f[INDEX_GROUP]:
        return
    lengths = np.asarray(f[INDEX_GROUP]["length"][()])
    episodes, steps = int(float(meta["num_episodes"])), int(float(meta["num_steps"]))
    if lengths.shape != (episodes,) or lengths.size and (lengths.min() < 1 or int(lengths.sum()) != steps):
        problems.add(f"/{INDEX_GROUP}/length must hold {episodes} lengths >= 1 summing to num_steps {steps}")


def root_problems(path: str | os.PathLike) -> list[str]:
    """What is wrong with a shard's root attributes and episode lengths alone (cheap: no episode is
    read); empty when fine. What readers check before they allocate."""
    return shard_problems(path, episodes=False)


def _expect(problems: _Problems, where: str, data: np.ndarray, shape: tuple, kind: str) -> bool:
    if data.shape != shape:
        problems.add(f"{where} has shape {data.shape}, expected {shape}")
        return False
    if data.dtype.kind != kind:
        problems.add(f"{where} has dtype {data.dtype}, expected {'bool' if kind == 'b' else 'float'}")
        return False
    if kind == "f" and not np.all(np.isfinite(data)):
        problems.add(f"{where} holds NaN or infinite values")
        return False
    return True


def _check_episode(f, name: str, meta: dict, layout: tuple, problems: _Problems) -> int:
    """Check one episode group; returns its length (0 when unusable)."""
    spec, n, action_dims, low, high = layout
    group = f[EPISODES_GROUP][name]
    where = f"episode {name}"
    missing = [key for key in REQUIRED_EPISODE_ATTRS if key not in group.attrs]
    if missing:
        problems.add(f"{where} lacks attributes {missing}")
        return 0
    T = int(group.attrs["length"])
    if T < 1:
        problems.add(f"{where} has length {T}; episodes need at least one step")
        return 0
    absent = [key for key in EPISODE_KEYS if key not in group]
    absent += [f"{sub}/{agent}" for sub in (LOCAL_OBS_GROUP, ACTIONS_GROUP) if sub in group
               for agent in meta["agent_names"] if agent not in group[sub]]
    if absent:
        problems.add(f"{where} lacks datasets {absent}")
        return T
    S = int(meta["state_dim"])
    ok = _expect(problems, f"{where}/states", group["states"][()], (T + 1, S), "f")
    offset = 0
    for i, agent in enumerate(meta["agent_names"]):
        d = int(meta["local_obs_dims"][i])
        _expect(problems, f"{where}/{LOCAL_OBS_GROUP}/{agent}", group[LOCAL_OBS_GROUP][agent][()], (T + 1, d), "f")
        actions = group[ACTIONS_GROUP][agent][()]
        a_dim = action_dims[i]
        if _expect(problems, f"{where}/{ACTIONS_GROUP}/{agent}", actions, (T, a_dim), "f") and low is not None:
            lo, hi = low[offset:offset + a_dim], high[offset:offset + a_dim]
            outside = (actions < lo - _ACTION_TOL) | (actions > hi + _ACTION_TOL)
            if outside.any():
                problems.add(f"{where}/{ACTIONS_GROUP}/{agent}: {int(outside.any(axis=1).sum())} actions "
                             f"outside the action space [{lo.min():g}, {hi.max():g}]")
        offset += a_dim
    rewards, costs = group["rewards"][()], group["costs"][()]
    ok &= _expect(problems, f"{where}/rewards", rewards, (T, n), "f")
    ok &= _expect(problems, f"{where}/costs", costs, (T, n), "f")
    _expect(problems, f"{where}/velocities", group["velocities"][()], (T,), "f")
    terminated, truncated = group["terminated"][()], group["truncated"][()]
    flags_ok = _expect(problems, f"{where}/terminated", terminated, (T,), "b")
    flags_ok &= _expect(problems, f"{where}/truncated", truncated, (T,), "b")
    if flags_ok:
        done = terminated | truncated
        if done[:-1].any() or not done[-1]:
            problems.add(f"{where}: terminated/truncated must be set at the last step and nowhere before")
    if not ok:
        return T
    for key, values in (("states", group["states"][()]), ("rewards", rewards), ("costs", costs)):
        if not np.all(np.isfinite(values)):
            problems.add(f"{where}/{key}: {int((~np.isfinite(values)).sum())} values are NaN or infinite")
    if spec.suite == "velocity" and (np.any(costs < 0) or np.any(costs > 1)):
        problems.add(f"{where}/costs: velocity-task costs must lie in [0, 1] per step")
    if meta["team_signal"] == "shared" and (np.any(rewards != rewards[:, :1]) or np.any(costs != costs[:, :1])):
        problems.add(f"{where}: team_signal is 'shared' but agents' rewards or costs differ")
    for attr, values in (("return", rewards), ("cost_return", costs)):
        expected = float(team_signal(values, meta["team_signal"]).sum(dtype=np.float64))
        stored = float(group.attrs[attr])
        if not abs(stored - expected) <= 1e-4 * max(1.0, abs(expected)):
            problems.add(f"{where}: attribute {attr} is {stored:g}, the steps sum to {expected:g}")
    return T


def _check_index(path, f, names: list[str], n: int, problems: _Problems) -> None:
    """The optional ``/index`` cache must agree with the episode attributes it caches."""
    if INDEX_GROUP not in f:
        return
    index = read_index(path, f, len(names), n)
    if index is None:
        problems.add(f"/{INDEX_GROUP} is incomplete or does not have one row per episode")
        return
    truth = read_attribute_columns(path, f, names, n)
    for name, column in truth.items():
        if not np.array_equal(index[name], column):
            problems.add(f"/{INDEX_GROUP}/{name} disagrees with the episodes' {name!r} attributes")


def shard_problems(path: str | os.PathLike, max_problems: int = 20, episodes: bool = True) -> list[str]:
    """Everything wrong with a shard (at most ``max_problems``); empty when it is valid.

    ``episodes=False`` stops after the root attributes and ``/index/length`` (:func:`root_problems`).
    """
    path = Path(path)
    problems = _Problems(max_problems)
    try:
        f = open_h5(path)
    except ShardError as exc:
        return [exc.problem]
    try:
        # The outer ``reading``: a corrupt link table or heap can fail anywhere (listing the episodes,
        # the index, closing); it is a problem of the file, not a crash of the validator.
        with reading(path, "the file's structure (corrupt data?)"), f:
            with reading(path, "root attributes"):
                meta = root_metadata(f.attrs)
            check_header(path, meta)
            with reading(path, "malformed root attributes"):
                layout = _check_root(meta, problems)
            if layout is None:
                return list(problems)
            if not episodes:
                if not problems:
                    with reading(path, f"/{INDEX_GROUP}/length"):
                        _check_index_lengths(f, meta, problems)
                return list(problems)
            names = episode_names(path, f)
            if [int(n) for n in names] != list(range(len(names))):
                problems.add(f"episode groups must be numbered 0..{len(names) - 1} without gaps")
            total = 0
            for name in names:
                with reading(path, f"episode {name} (corrupt data?)"):
                    total += _check_episode(f, name, meta, layout, problems)
            _check_index(path, f, names, int(meta["num_agents"]), problems)
            if int(meta["num_episodes"]) != len(names):
                problems.add(f"root num_episodes is {meta['num_episodes']}, the file holds {len(names)} episodes")
            if int(meta["num_steps"]) != total:
                problems.add(f"root num_steps is {meta['num_steps']}, the episode lengths sum to {total}")
    except _TooMany:
        problems.append(f"(stopped after {max_problems} problems)")
    except ShardError as exc:
        problems.append(exc.problem)
    return list(problems)


def validate_shard(path: str | os.PathLike) -> ShardSummary:
    """Check a shard against the v1 contract; raises :class:`ShardError` listing its problems."""
    problems = shard_problems(path)
    if problems:
        raise ShardError(path, "; ".join(problems))
    with open_h5(path) as f, reading(path, "root attributes"):
        meta = root_metadata(f.attrs)
    return ShardSummary(path=str(path), task=str(meta["task"]), format_version=int(meta["format_version"]),
                        num_episodes=int(meta["num_episodes"]), num_steps=int(meta["num_steps"]))
