"""Rollout storage for one iteration and GAE, vectorised over envs and agents.

Shapes: T rollout steps, N envs, n agents, O actor-observation dim, S global-state dim, A_max the
largest action dim. Step t's observation is ``obs[t]``; ``obs[T]`` is the one after the last step
(for the bootstrap value). ``dones[t]`` marks that the episode ended with step t, so ``obs[t+1]``
already belongs to the next episode (auto-reset) and nothing is bootstrapped across it.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np


def gae(rewards: np.ndarray, values: np.ndarray, dones: np.ndarray, gamma: float,
        lam: float) -> tuple[np.ndarray, np.ndarray]:
    """Generalised advantage estimation, as SafePO's ``compute_returns`` / ``compute_cost_returns``.

    Args:
        rewards: (T, ...) rewards or costs of each step.
        values: (T+1, ...) value predictions (denormalised) of ``obs[0..T]``.
        dones: (T, ...) or (T,) bool/0-1, broadcastable to ``rewards``: the episode ended at step t.
            Like SafePO (``use_proper_time_limits: False``), a time-limit end is not bootstrapped.
        gamma, lam: discount and GAE lambda.

    Returns:
        (advantages (T, ...), returns (T, ...)) with ``returns = advantages + values[:-1]``.
    """
    rewards = np.asarray(rewards, dtype=np.float64)
    values = np.asarray(values, dtype=np.float64)
    masks = 1.0 - np.asarray(dones, dtype=np.float64)
    while masks.ndim < rewards.ndim:
        masks = masks[..., None]
    advantages = np.zeros_like(rewards)
    running = np.zeros_like(rewards[0])
    for t in range(rewards.shape[0] - 1, -1, -1):
        delta = rewards[t] + gamma * values[t + 1] * masks[t] - values[t]
        running = delta + gamma * lam * masks[t] * running
        advantages[t] = running
    return advantages.astype(np.float32), (advantages + values[:-1]).astype(np.float32)


@dataclass
class Rollout:
    """One iteration's experience, all agents at once (numpy, float32)."""

    obs: np.ndarray
    """(T+1, N, n, O) actor observations."""
    states: np.ndarray
    """(T+1, N, S) raw global states (the critics see them z-scored: ``critic_inputs``)."""
    actions: np.ndarray
    """(T, N, n, A_max) raw sampled actions (before clipping; their log-probs drive the update)."""
    rewards: np.ndarray
    """(T, N, n)."""
    costs: np.ndarray
    """(T, N, n)."""
    dones: np.ndarray
    """(T, N) bool: terminated or truncated at step t."""

    @classmethod
    def empty(cls, steps: int, num_envs: int, num_agents: int, obs_dim: int, state_dim: int,
              max_action_dim: int) -> Rollout:
        shape = (steps, num_envs)
        return cls(
            obs=np.zeros((steps + 1, num_envs, num_agents, obs_dim), dtype=np.float32),
            states=np.zeros((steps + 1, num_envs, state_dim), dtype=np.float32),
            actions=np.zeros((*shape, num_agents, max_action_dim), dtype=np.float32),
            rewards=np.zeros((*shape, num_agents), dtype=np.float32),
            costs=np.zeros((*shape, num_agents), dtype=np.float32),
            dones=np.zeros(shape, dtype=bool),
        )

    @property
    def steps(self) -> int:
        return int(self.rewards.shape[0])

    @property
    def num_envs(self) -> int:
        return int(self.rewards.shape[1])

    def carry_over(self) -> None:
        """Start the next iteration from where this one stopped (SafePO ``after_update``)."""
        self.obs[0] = self.obs[-1]
        self.states[0] = self.states[-1]


def standardize(x: np.ndarray, eps: float) -> np.ndarray:
    """(x - mean) / (std + eps) over the whole array; torch's unbiased std, as SafePO uses."""
    x = np.asarray(x, dtype=np.float64)
    std = x.std(ddof=1) if x.size > 1 else 0.0
    return ((x - x.mean()) / (std + eps)).astype(np.float32)
