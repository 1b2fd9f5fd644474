"""Turns the vector env's steps into whole :class:`mosdb.data.Episode` records.

Each vector step is kept once, as its batch arrays (the vector env allocates them afresh every step,
so keeping references copies nothing); each env remembers where its open episode started. When a
step ends episodes, their rows are stacked once per group of envs that started together and sliced
per env. A step's next state is ``step.final_states`` (before any auto-reset; equal to ``states``
where the episode goes on), and the next episode opens on ``step.states`` /
``step.local_observations``. Rows no open episode needs any more are dropped.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from mosdb.data import Episode
from mosdb.envs.vector import VectorStep


@dataclass
class _Row:
    actions: np.ndarray
    """(N, sum A_i) executed joint actions."""
    rewards: np.ndarray
    costs: np.ndarray
    velocities: np.ndarray
    terminated: np.ndarray
    truncated: np.ndarray
    next_states: np.ndarray
    """(N, S) the state each step reached (before auto-reset)."""
    next_local: list[np.ndarray]
    """Per agent (N, d_i), likewise."""


class EpisodeRecorder:
    """Accumulates the episodes of a vector env.

    Args:
        action_dims: per-agent action dims (joint actions are split at their offsets).
        deterministic: flag written into every episode (evaluation with mean actions).
    """

    def __init__(self, action_dims: tuple[int, ...], deterministic: bool = False):
        self.action_dims = tuple(action_dims)
        self.offsets = np.concatenate([[0], np.cumsum(self.action_dims)]).astype(int)
        self.deterministic = deterministic
        self.rows: list[_Row] = []
        self.base = 0
        """Step index of ``rows[0]``."""
        self.t = 0
        """Steps recorded so far."""
        self.start = np.zeros(0, dtype=np.int64)
        self.first_states: list[np.ndarray] = []
        self.first_local: list[list[np.ndarray]] = []
        self.reset_seeds = np.zeros(0, dtype=np.int64)
        self.active = np.zeros(0, dtype=bool)
        """Envs still recorded (evaluation marks an env inactive once its episode is done)."""

    def begin(self, info: dict) -> None:
        """Open one episode per env from ``reset()``'s info (``states``, ``local_observations``, ``reset_seeds``)."""
        n = len(info["reset_seeds"])
        self.rows, self.base, self.t = [], 0, 0
        self.start = np.zeros(n, dtype=np.int64)
        self.first_states = [info["states"][j] for j in range(n)]
        self.first_local = [[obs[j] for obs in info["local_observations"]] for j in range(n)]
        self.reset_seeds = np.asarray(info["reset_seeds"], dtype=np.int64).copy()
        self.active = np.ones(n, dtype=bool)

    def open_lengths(self) -> np.ndarray:
        """(N,) steps taken so far in each env's open episode."""
        return self.t - self.start

    def record(self, joint_actions: np.ndarray, step: VectorStep, iteration: int,
               snapshot_id: int) -> list[Episode]:
        """Add one vector step; returns the episodes it finished (in env order).

        ``joint_actions`` (N, sum A_i) are the actions the env executed.
        """
        self.rows.append(_Row(joint_actions, step.rewards, step.costs, step.velocities, step.terminated,
                              step.truncated, step.final_states, step.final_local_observations))
        self.t += 1
        if not step.done.any():  # the common step: nothing ends, nothing to trim
            return []
        ended = np.flatnonzero(step.done & self.active)
        finished = []
        for start in np.unique(self.start[ended]):
            group = ended[self.start[ended] == start]
            finished += self._close(group, int(start), iteration, snapshot_id)
        for j in ended:
            self.start[j] = self.t
            self.first_states[j] = step.states[j]
            self.first_local[j] = [obs[j] for obs in step.local_observations]
            self.reset_seeds[j] = step.reset_seeds[j]
        finished.sort(key=lambda pair: pair[0])
        self._trim()
        return [ep for _, ep in finished]

    def _trim(self) -> None:
        needed = int(self.start[self.active].min()) if self.active.any() else self.t
        if needed > self.base:
            del self.rows[:needed - self.base]
            self.base = needed

    def _close(self, envs: np.ndarray, start: int, iteration: int, snapshot_id: int) -> list:
        rows = self.rows[start - self.base:]
        stack = lambda key: np.stack([getattr(r, key) for r in rows])  # noqa: E731  (T, N, ...)
        actions, rewards, costs = stack("actions"), stack("rewards"), stack("costs")
        velocities, terminated, truncated = stack("velocities"), stack("terminated"), stack("truncated")
        next_states = stack("next_states")
        next_local = [np.stack([r.next_local[i] for r in rows]) for i in range(len(self.action_dims))]
        out = []
        for j in envs:
            acts = actions[:, j].astype(np.float32)
            out.append((int(j), Episode(
                states=np.concatenate([self.first_states[j][None], next_states[:, j]]).astype(np.float32),
                local_observations=[np.concatenate([self.first_local[j][i][None], loc[:, j]]).astype(np.float32)
                                    for i, loc in enumerate(next_local)],
                actions=[acts[:, self.offsets[i]:self.offsets[i + 1]] for i in range(len(self.action_dims))],
                rewards=rewards[:, j].astype(np.float32), costs=costs[:, j].astype(np.float32),
                velocities=velocities[:, j].astype(np.float32), terminated=terminated[:, j].astype(bool),
                truncated=truncated[:, j].astype(bool), reset_seed=int(self.reset_seeds[j]),
                iteration=int(iteration), snapshot_id=int(snapshot_id), deterministic=self.deterministic)))
        return out
