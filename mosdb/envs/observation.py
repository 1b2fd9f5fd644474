"""The actor observation, defined once: global state + one-hot agent id, z-scored within the vector.

This is SafePO's construction (the one that produced the paper's data). The reader rebuilds actor
observations from stored states with this same function, so it must stay bit-identical to what the
environment hands the policy.
"""

from __future__ import annotations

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
    lead = states.shape[:-1]
    state_dim = states.shape[-1]
    out = np.zeros((*lead, num_agents, state_dim + num_agents), dtype=np.float32)
    out[..., :state_dim] = states[..., None, :]
    out[..., np.arange(num_agents), state_dim + np.arange(num_agents)] = 1.0
    mean = out.mean(axis=-1, keepdims=True)
    std = out.std(axis=-1, keepdims=True)
    return (out - mean) / np.maximum(std, _STD_FLOOR)
