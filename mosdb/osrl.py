"""An OSRL / DSRL drop-in: every live task as a gymnasium-registered single-agent joint environment.

    import gymnasium, mosdb.osrl                       # importing this module registers the ids
    env = gymnasium.make("MOSDB/2x4Ant-v0", dataset="mosdb/2x4Ant/mappo-lag-25-lite-v0")
    data = env.get_dataset()                           # DSRL's seven keys
    env.set_target_cost(25)
    obs, info = env.reset(seed=0)                      # info["cost"] after each step

The observation is the joint view MOSDB's centralized baselines train on (every agent's actor
observation concatenated, :func:`mosdb.envs.observation.joint_observation`), the action the joint
action in [-1, 1], the reward and ``info["cost"]`` the team's (the dataset's signals), so that OSRL's
scripts see the same inputs as MOSDB's tables. Ids: ``MOSDB/<task>-v0`` for the paper's tasks and
``MOSDB/Multi-Point1-v1`` ... for the repaired MOS Goal versions; the episode ends after the task's
1000 steps (the env truncates; no extra TimeLimit). ``gymnasium.make("mosdb.osrl:MOSDB/2x4Ant-v0")``
imports this module on its own.

``get_normalized_score(return, cost)`` is DSRL's: (R - R_min) / (R_max - R_min) with R_min, R_max the
lowest and highest episode returns of the env's dataset, and C / the target cost.
"""

from __future__ import annotations

from typing import Any

import gymnasium
import numpy as np

from mosdb.envs.observation import joint_observation
from mosdb.envs.registry import TASKS, get_task

NAMESPACE = "MOSDB"


def env_id(task: str) -> str:
    """The gymnasium id of a task: ``MOSDB/2x4Ant-v0``; a repaired goal task keeps its ``-v1``."""
    spec = get_task(task)
    return f"{NAMESPACE}/{spec.name}" if spec.name.endswith("-v1") else f"{NAMESPACE}/{spec.name}-v0"


class JointSafeEnv(gymnasium.Env):
    """One task, all agents as one: observation (n (S + n),), action (sum of action dims,).

    Args:
        task: the task's short name or Safety-Gymnasium id.
        dataset: what ``get_dataset`` loads (a path or a name, :func:`mosdb.load_dataset`); default:
            the task's MOSDB-lite dataset name.
        target_cost: the cost threshold ``get_normalized_score`` divides by (DSRL: set_target_cost).
    """

    metadata = {"render_modes": []}

    def __init__(self, task: str, dataset: str | None = None, target_cost: float = 25.0):
        from mosdb.envs import make_env

        self.spec_task = spec = get_task(task)
        self._env = make_env(spec.name)
        self.num_agents = spec.num_agents
        width = int(sum(spec.obs_dims))
        self.observation_space = gymnasium.spaces.Box(-np.inf, np.inf, shape=(width,), dtype=np.float32)
        self.action_space = gymnasium.spaces.Box(-1.0, 1.0, shape=(int(sum(spec.action_dims)),), dtype=np.float32)
        self.dataset_name = dataset
        self.target_cost = float(target_cost)
        self._return_range: tuple[float, float] | None = None

    # -- gymnasium ----------------------------------------------------------------------------
    def reset(self, *, seed: int | None = None, options: dict | None = None) -> tuple[np.ndarray, dict]:
        super().reset(seed=seed)
        state = self._env.reset_joint(seed)
        return joint_observation(state, self.num_agents), {"cost": 0.0}

    def step(self, action) -> tuple[np.ndarray, float, bool, bool, dict[str, Any]]:
        action = np.asarray(action, dtype=np.float64)
        if action.shape != self.action_space.shape:
            raise ValueError(f"action must have shape {self.action_space.shape}, got {action.shape}")
        step = self._env.step_joint(action)
        info = {"cost": float(step.cost), "velocity": float(step.velocity)}
        if step.rewards is not None:
            info["agent_rewards"], info["agent_costs"] = step.rewards.copy(), step.costs.copy()
        return (joint_observation(step.state, self.num_agents), float(step.reward), bool(step.terminated),
                bool(step.truncated), info)

    def close(self) -> None:
        self._env.close()

    # -- DSRL's OfflineEnv ----------------------------------------------------------------------
    def _dataset(self):
        from mosdb.api import load_dataset

        name = self.dataset_name
        if name is None:
            from mosdb.builder.recipe import dataset_name

            name = str(dataset_name(self.spec_task.name, "lite"))
        dataset = load_dataset(name)
        if dataset.spec.name != self.spec_task.name:
            raise ValueError(f"dataset {name} holds {dataset.spec.name} episodes, not {self.spec_task.name}")
        return dataset

    def get_dataset(self, obs: str = "joint") -> dict[str, np.ndarray]:
        """DSRL's seven flat keys (observations, next_observations, actions, rewards, costs, terminals,
        timeouts) of the env's dataset, observations in this env's joint view (``obs="state"``: raw)."""
        dataset = self._dataset()
        returns = dataset.episode_returns()
        self._return_range = (float(returns.min()), float(returns.max()))
        return dataset.to_dsrl(obs)

    def set_target_cost(self, target_cost: float) -> None:
        if not np.isfinite(target_cost) or target_cost <= 0:
            raise ValueError(f"target cost must be a positive number, got {target_cost}")
        self.target_cost = float(target_cost)

    def get_normalized_score(self, episode_return: float, episode_cost: float) -> tuple[float, float]:
        """DSRL's normalized (return, cost): (R - R_min) / (R_max - R_min) over the dataset's episodes,
        and C / the target cost."""
        if self._return_range is None:
            returns = self._dataset().episode_returns()
            self._return_range = (float(returns.min()), float(returns.max()))
        low, high = self._return_range
        if high <= low:
            raise ValueError(f"the dataset's episode returns span no range ({low}); no normalized score")
        return (episode_return - low) / (high - low), episode_cost / self.target_cost


def register_envs() -> list[str]:
    """Register ``MOSDB/<task>-v<k>`` for every task that can be built here (idempotent)."""
    ids = []
    for spec in TASKS:
        if not spec.available:
            continue
        gym_id = env_id(spec.name)
        if gym_id not in gymnasium.registry:
            # No wrappers, so that OSRL's ``env.get_dataset()`` and ``env.set_target_cost()`` reach the env
            # (gymnasium >= 1.0 wrappers no longer forward unknown attributes).
            gymnasium.register(id=gym_id, entry_point="mosdb.osrl:JointSafeEnv", kwargs={"task": spec.name},
                               disable_env_checker=True, order_enforce=False)
        ids.append(gym_id)
    return ids


REGISTERED = register_envs()
