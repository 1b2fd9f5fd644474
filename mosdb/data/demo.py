"""A small real shard from a seeded scripted policy, for tests and examples of other modules.

Each episode plays a sinusoidal gait (one random phase per action dim) plus uniform noise, with
an amplitude drawn per episode, so returns and costs spread over the plane as a collector's would.
"""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np

from mosdb.data.schema import CollectorInfo, Episode
from mosdb.data.writer import ShardWriter
from mosdb.envs import get_task, make_env


def _per_agent(values: list, n: int) -> np.ndarray:
    """(T,) shared or (T, n) per-agent step values -> (T, n) float32."""
    array = np.asarray(values, dtype=np.float32)
    return np.repeat(array[:, None], n, axis=1) if array.ndim == 1 else array


def rollout_demo_episode(env, rng: np.random.Generator, max_steps: int | None, iteration: int = 0) -> Episode:
    """One episode of the scripted policy in a :class:`VelocityEnv`; cut (truncated) at ``max_steps``."""
    spec = env.spec
    agents = env.possible_agents
    low = np.concatenate([env.action_space(a).low for a in agents]).astype(np.float64)
    high = np.concatenate([env.action_space(a).high for a in agents]).astype(np.float64)
    center, half = (high + low) / 2, (high - low) / 2
    amplitude, noise = rng.uniform(0.0, 1.0), rng.uniform(0.0, 0.5)
    omega, phases = rng.uniform(0.1, 0.5), rng.uniform(0, 2 * np.pi, size=low.shape)
    seed = int(rng.integers(0, 2**31 - 1))
    states, local = [env.reset_joint(seed).copy()], [env.local_observations()]
    actions, rewards, costs, velocities, terminated, truncated = [], [], [], [], [], []
    limit = spec.episode_len if max_steps is None else min(max_steps, spec.episode_len)
    for t in range(limit):
        raw = amplitude * np.sin(omega * t + phases) + noise * rng.uniform(-1, 1, size=low.shape)
        joint = np.clip(center + half * raw, low, high)
        step = env.step_joint(joint)
        states.append(step.state.copy())
        local.append(env.local_observations())
        actions.append(joint.astype(np.float32))
        # Goal tasks report per-agent values; velocity tasks one shared value.
        rewards.append(step.reward if getattr(step, "rewards", None) is None else step.rewards)
        costs.append(step.cost if getattr(step, "costs", None) is None else step.costs)
        velocities.append(step.velocity)
        terminated.append(step.terminated)
        truncated.append(step.truncated or (t == limit - 1 and not step.terminated))
        if step.terminated or step.truncated:
            break
    n, T = spec.num_agents, len(rewards)
    offsets = np.concatenate([[0], np.cumsum(spec.action_dims)])
    joint_actions = np.stack(actions)
    return Episode(
        states=np.stack(states), local_observations=[np.stack([row[i] for row in local]) for i in range(n)],
        actions=[joint_actions[:, offsets[i]:offsets[i + 1]] for i in range(n)],
        rewards=_per_agent(rewards, n), costs=_per_agent(costs, n),
        velocities=np.asarray(velocities, dtype=np.float32), terminated=np.asarray(terminated, dtype=bool),
        truncated=np.asarray(truncated, dtype=bool)[:T], reset_seed=seed, iteration=iteration,
        snapshot_id=iteration, deterministic=False)


def build_demo_shard(path: str | os.PathLike, task: str = "2x1Swimmer", episodes: int = 8, seed: int = 0,
                     max_steps: int | None = 50, cost_limit: float = 25.0) -> Path:
    """Write a shard of ``episodes`` scripted episodes of ``task`` to ``path``; same seed, same bytes
    of episode data. Episodes are cut at ``max_steps`` (None: the task's full length)."""
    spec = get_task(task)
    rng = np.random.default_rng(seed)
    env = make_env(task)
    info = CollectorInfo(algo="demo", cost_limit=cost_limit, seed=seed,
                         extra={"policy": "sinusoid+uniform noise", "max_steps": max_steps})
    try:
        with ShardWriter(path, spec, info) as writer:
            for e in range(episodes):
                writer.add(rollout_demo_episode(env, rng, max_steps, iteration=e))
    finally:
        env.close()
    return Path(path)


def synthetic_episode(spec, length: int, rng: np.random.Generator, layout=None, return_scale: float = 1.0,
                      cost_rate: float = 0.1, terminated: bool = False) -> Episode:
    """An episode of random numbers with the task's shapes (for unit tests and benchmarks, no physics).

    Rewards are ``return_scale * U(0, 1)`` per step (shared by all agents), costs are Bernoulli
    (``cost_rate``) and the last step is terminated or truncated.
    """
    from mosdb.data.schema import task_layout

    layout = layout if layout is not None else task_layout(spec.name)
    n, T = spec.num_agents, length
    low, high = layout.action_low, layout.action_high
    offsets = np.concatenate([[0], np.cumsum(spec.action_dims)])
    joint = rng.uniform(low, high, size=(T, len(low))).astype(np.float32)
    reward = (return_scale * rng.random(T)).astype(np.float32)
    cost = (rng.random(T) < cost_rate).astype(np.float32)
    done = np.zeros(T, dtype=bool)
    done[-1] = True
    return Episode(
        states=rng.standard_normal((T + 1, spec.state_dim), dtype=np.float32),
        local_observations=[rng.standard_normal((T + 1, d), dtype=np.float32) for d in layout.local_obs_dims],
        actions=[joint[:, offsets[i]:offsets[i + 1]] for i in range(n)],
        rewards=np.repeat(reward[:, None], n, axis=1), costs=np.repeat(cost[:, None], n, axis=1),
        velocities=rng.random(T, dtype=np.float32), terminated=done if terminated else np.zeros(T, dtype=bool),
        truncated=np.zeros(T, dtype=bool) if terminated else done, reset_seed=int(rng.integers(2**31 - 1)))
