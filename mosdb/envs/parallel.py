"""PettingZoo's parallel (dict) API, written once over a task's array path.

A task implements ``reset_joint(seed) -> state`` and ``step_joint(joint_action) -> JointStep``
(what the vector env and the collectors call) plus the per-agent infos; this base turns them into
``reset``/``step`` with dicts keyed by agent, and gives the actor observations.
"""

from __future__ import annotations

from dataclasses import dataclass

import gymnasium
import numpy as np
from pettingzoo.utils.env import ParallelEnv

from mosdb.envs.observation import actor_observations


@dataclass
class JointStep:
    """One step of the joint system, as arrays."""

    state: np.ndarray
    """float32 (state_dim,): the raw global state after the step."""
    reward: float
    cost: float
    velocity: float
    terminated: bool
    truncated: bool
    info: dict
    rewards: np.ndarray | None = None
    """float32 (n,) per-agent rewards where agents differ (goal tasks); None: ``reward`` for all."""
    costs: np.ndarray | None = None
    """float32 (n,) per-agent costs where agents differ (goal tasks); None: ``cost`` for all."""


class JointParallelEnv(ParallelEnv):
    """Dict API over the array path. Subclasses set ``possible_agents``, ``observation_spaces``,
    ``action_spaces`` and ``_state`` and implement ``reset_joint``, ``step_joint``,
    ``_reset_info`` and ``_agent_infos``."""

    possible_agents: list[str]
    _state: np.ndarray

    def observation_space(self, agent: str) -> gymnasium.spaces.Box:
        return self.observation_spaces[agent]

    def action_space(self, agent: str) -> gymnasium.spaces.Box:
        return self.action_spaces[agent]

    def reset(self, seed: int | None = None, options: dict | None = None):
        state = self.reset_joint(seed)
        self.agents = list(self.possible_agents)
        return self._split_observations(state), {agent: self._reset_info() for agent in self.agents}

    def step(self, actions: dict[str, np.ndarray]):
        missing = [a for a in self.agents if a not in actions]
        if missing:
            raise ValueError(f"actions missing for agents {missing}; expected one per agent in {self.agents}")
        result = self.step_joint(np.concatenate([np.ravel(actions[a]) for a in self.possible_agents]))
        agents = list(self.agents)
        if result.terminated or result.truncated:
            self.agents = []
        rewards = result.rewards if result.rewards is not None else [result.reward] * len(agents)
        return (self._split_observations(result.state),
                {a: float(r) for a, r in zip(agents, rewards, strict=False)},
                {a: result.terminated for a in agents},
                {a: result.truncated for a in agents},
                dict(zip(agents, self._agent_infos(result), strict=False)))

    def state(self) -> np.ndarray:
        """The raw global state, float32."""
        return self._state.copy()

    def reset_joint(self, seed: int | None = None) -> np.ndarray:  # pragma: no cover - abstract
        raise NotImplementedError

    def step_joint(self, joint_action: np.ndarray) -> JointStep:  # pragma: no cover - abstract
        raise NotImplementedError

    def _reset_info(self) -> dict:  # pragma: no cover - abstract
        raise NotImplementedError

    def _agent_infos(self, result: JointStep) -> list[dict]:  # pragma: no cover - abstract
        """One info dict per agent (in ``possible_agents`` order) for a step's result."""
        raise NotImplementedError

    def _split_observations(self, state: np.ndarray) -> dict[str, np.ndarray]:
        rows = actor_observations(state, len(self.possible_agents))
        return {agent: rows[i] for i, agent in enumerate(self.possible_agents)}
