"""The actor observation, defined once: global state + one-hot agent id, z-scored within the vector.

This is SafePO's construction (the one that produced the paper's data). The reader rebuilds actor
observations from stored states with this same function, so it must stay bit-identical to what the
environment hands the policy.
"""

from __future__ import annotations

import functools

import numpy as np

# Guards a constant vector (never seen on MuJoCo states, but a zero state would divide by zero).
_STD_FLOOR = np.float32(1e-8)


def actor_observations(states: np.ndarray, num_agents: int) -> np.ndarray:
    """Per-agent actor observations from global states.

    Args:
        states: float array of shape (..., state_dim).
        num_agents: number of agents n.

    Returns:
        float32 array of shape (..., n, state_dim + n): row i is z(state ⊕ onehot_i), where z
        subtracts the mean and divides by the standard deviation of that one row.
    """
    states = np.asarray(states, dtype=np.float32)
    state_dim = states.shape[-1]
    width = state_dim + num_agents
    # Every row holds the same multiset of values (the state, one 1 and n-1 zeros), so all agents
    # share one mean and one (population) variance, computed here in closed form on the state alone:
    # this runs every env step, where numpy's per-call overhead dominates.
    mean = (states.sum(axis=-1, keepdims=True) + 1.0) / width
    centered = states - mean
    var = ((centered * centered).sum(axis=-1, keepdims=True) + (1.0 - mean) ** 2
           + (num_agents - 1) * mean * mean) / width
    inv_std = 1.0 / np.maximum(np.sqrt(var), _STD_FLOOR)
    out = np.empty((*states.shape[:-1], num_agents, width), dtype=np.float32)
    out[..., :, :state_dim] = (centered * inv_std)[..., None, :]
    off = -mean * inv_std
    out[..., :, state_dim:] = off[..., None, :]
    rows, cols = _onehot_index(num_agents, state_dim)
    out[..., rows, cols] = off + inv_std
    return out


@functools.lru_cache(maxsize=64)
def _onehot_index(num_agents: int, state_dim: int) -> tuple[np.ndarray, np.ndarray]:
    agents = np.arange(num_agents)
    return agents, state_dim + agents


def joint_observation(states: np.ndarray, num_agents: int) -> np.ndarray:
    """The centralized baselines' input: every agent's actor observation, concatenated.

    states (..., S) -> float32 (..., n * (S + n)). DSRL-style exports and the OSRL baselines use it.
    """
    obs = actor_observations(states, num_agents)
    return obs.reshape(*obs.shape[:-2], obs.shape[-2] * obs.shape[-1])
