"""Flat views of a dataset for training: centralized (CTCE baselines) and per agent (MOSDT).

Shapes: N steps in the dataset, E episodes, n agents, S state dim, O = S + n actor-observation dim,
A joint action dim, A_max the largest agent action dim. States are kept once, T+1 rows per episode
(``state_rows`` maps a step to its row; the next state is the row after), so observations and next
observations are gathered on demand instead of being stored twice.
"""

from __future__ import annotations

from functools import cached_property

import numpy as np

from mosdb.envs.observation import actor_observations

OBS_MODES = ("state-id", "local")
CACHE_BYTES = 1 << 30
"""Default memory the per-agent view may spend on precomputed actor observations."""
_CHUNK_ROWS = 1 << 16


class StepView:
    """What every view shares: per-step flags and episode bookkeeping."""

    kind = "base"

    def __init__(self, dataset):
        self.dataset = dataset
        self.spec = dataset.spec
        self.num_agents = dataset.num_agents
        table = dataset.table
        self.episode_lengths: np.ndarray = table.lengths.astype(np.int64)
        """(E,) int64."""
        self.episode_starts: np.ndarray = table.starts
        """(E,) int64: first step of each episode in the flat arrays."""
        self.episode_returns: np.ndarray = table.returns
        """(E,) team returns."""
        self.episode_cost_returns: np.ndarray = table.cost_returns
        """(E,) team cost returns."""
        self.num_steps = int(self.episode_lengths.sum())
        self.step_episode: np.ndarray = np.repeat(np.arange(len(self.episode_lengths)), self.episode_lengths)
        """(N,) int64 episode of each step."""
        self.terminals: np.ndarray = dataset.flat("terminated")
        """(N,) bool: the episode ended in a terminal state at this step."""
        self.timeouts: np.ndarray = dataset.flat("truncated")
        """(N,) bool: the episode was cut off (time limit) at this step."""

    def __len__(self) -> int:
        return self.num_steps

    @property
    def num_episodes(self) -> int:
        return len(self.episode_lengths)

    def state_rows(self, steps: np.ndarray) -> np.ndarray:
        """Row of each step's state in the (N+E)-row state arrays; ``+1`` gives the next state."""
        return steps + np.take(self.step_episode, steps)

    def observations_at(self, rows: np.ndarray) -> np.ndarray:  # pragma: no cover - abstract
        raise NotImplementedError

    @cached_property
    def observations(self) -> np.ndarray:
        """Observation of every step (materialized on first use)."""
        return self.observations_at(self.state_rows(np.arange(self.num_steps)))

    @cached_property
    def next_observations(self) -> np.ndarray:
        """Observation after every step (the true next state, also at episode ends)."""
        return self.observations_at(self.state_rows(np.arange(self.num_steps)) + 1)


class CentralizedView(StepView):
    """The joint view: global state, joint action, team reward and cost.

    Attributes: ``observations`` (N, S), ``next_observations`` (N, S), ``actions`` (N, A),
    ``rewards`` (N,), ``costs`` (N,), ``terminals`` (N,), ``timeouts`` (N,), plus the episode arrays.
    """

    kind = "centralized"

    def __init__(self, dataset):
        super().__init__(dataset)
        self.states: np.ndarray = dataset.flat("states")
        """(N+E, S) float32: every episode's T+1 states."""
        actions = dataset.flat("actions")
        self.actions: np.ndarray = np.concatenate(actions, axis=1) if len(actions) > 1 else actions[0]
        """(N, A) float32 joint actions (agents' actions concatenated in agent order)."""
        self.rewards: np.ndarray = dataset.team(dataset.flat("rewards")).astype(np.float32)
        """(N,) team reward."""
        self.costs: np.ndarray = dataset.team(dataset.flat("costs")).astype(np.float32)
        """(N,) team cost."""

    def observations_at(self, rows: np.ndarray) -> np.ndarray:
        """(*rows.shape, S) states at the given state rows."""
        return np.take(self.states, rows, axis=0)

    def to_dsrl(self) -> dict[str, np.ndarray]:
        """DSRL's seven flat keys (``observations`` ... ``timeouts``), float32 and bool."""
        return {"observations": self.observations, "next_observations": self.next_observations,
                "actions": self.actions, "rewards": self.rewards, "costs": self.costs,
                "terminals": self.terminals, "timeouts": self.timeouts}


class PerAgentView(StepView):
    """What MOSDT reads: per-agent observations, padded actions, per-agent rewards and costs.

    ``obs_mode="state-id"``: observations are actor observations rebuilt from the stored states by
    :func:`mosdb.envs.actor_observations` (state ⊕ one-hot, z-scored), (N, n, O), bit-identical to
    what the environment hands a policy; precomputed once when they fit in ``cache_bytes``
    (``cache_bytes=0``: rebuilt per batch). ``obs_mode="local"``: each agent's stored local observation,
    zero-padded to the largest local dim, (N, n, D_max), with ``observation_mask`` (n, D_max).

    Attributes: ``actions`` (N, n, A_max) zero-padded, ``action_mask`` (n, A_max) bool,
    ``rewards`` (N, n), ``costs`` (N, n), ``terminals``/``timeouts`` (N,), the episode arrays.
    """

    kind = "per-agent"

    def __init__(self, dataset, obs_mode: str = "state-id", cache_bytes: int = CACHE_BYTES):
        if obs_mode not in OBS_MODES:
            raise ValueError(f"unknown obs_mode {obs_mode!r}; expected one of {OBS_MODES}")
        super().__init__(dataset)
        n = self.num_agents
        self.obs_mode = obs_mode
        action_dims = [int(d) for d in dataset.metadata["action_dims"]]
        self.max_action_dim = max(action_dims)
        self.action_mask = np.zeros((n, self.max_action_dim), dtype=bool)
        self.actions = np.zeros((self.num_steps, n, self.max_action_dim), dtype=np.float32)
        for i, (d, a) in enumerate(zip(action_dims, dataset.flat("actions"), strict=True)):
            self.action_mask[i, :d] = True
            self.actions[:, i, :d] = a
        self.rewards: np.ndarray = dataset.flat("rewards")
        self.costs: np.ndarray = dataset.flat("costs")
        self.cache: np.ndarray | None = None
        """(N+E, n, O) actor observations of every state row, when they fit in ``cache_bytes``."""
        if obs_mode == "state-id":
            self.states: np.ndarray = dataset.flat("states")
            dim = int(dataset.metadata["state_dim"]) + n
            self.observation_mask = np.ones((n, dim), dtype=bool)
            if self.states.shape[0] * n * dim * 4 <= cache_bytes:
                # Rebuilding observations dominates a sampled batch; computing them once (with the same
                # function, so bit-identical) turns sampling into a gather. Chunks bound the temporaries.
                self.cache = np.empty((self.states.shape[0], n, dim), dtype=np.float32)
                for lo in range(0, self.states.shape[0], _CHUNK_ROWS):
                    self.cache[lo:lo + _CHUNK_ROWS] = actor_observations(self.states[lo:lo + _CHUNK_ROWS], n)
        else:
            local = dataset.flat("local_observations")
            dims = [x.shape[1] for x in local]
            self.observation_mask = np.zeros((n, max(dims)), dtype=bool)
            self.local = np.zeros((local[0].shape[0], n, max(dims)), dtype=np.float32)
            """(N+E, n, D_max) padded local observations."""
            for i, x in enumerate(local):
                self.local[:, i, :dims[i]] = x
                self.observation_mask[i, :dims[i]] = True
        self.observation_dim = self.observation_mask.shape[1]

    def observations_at(self, rows: np.ndarray) -> np.ndarray:
        """(*rows.shape, n, O) per-agent observations at the given state rows."""
        if self.obs_mode == "state-id":
            if self.cache is not None:
                return np.take(self.cache, rows, axis=0)
            return actor_observations(np.take(self.states, rows, axis=0), self.num_agents)
        return np.take(self.local, rows, axis=0)
