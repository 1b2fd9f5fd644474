"""MOSDT execution: the key/value cache gives the actions of a full recompute, agent by agent."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from mosdt.config import MOSDTConfig
from mosdt.model import MOSDT
from mosdt.policy import MOSDTPolicy

OBS, ACTIONS, K, ENVS, STEPS = 5, (2, 1, 2), 3, 2, 9


@pytest.fixture(autouse=True, scope="module")
def _one_thread():
    """Tiny tensors: one thread is several times faster than two on a busy 2-core machine."""
    threads = torch.get_num_threads()
    torch.set_num_threads(1)
    yield
    torch.set_num_threads(threads)


def tiny_model(variant: str = "mosdt", student_layers: int = 1) -> MOSDT:
    torch.manual_seed(0)
    cfg = MOSDTConfig(task="3x1Hopper", variant=variant, embed_dim=32, num_heads=4, seq_len=K, episode_len=20,
                      student_layers=student_layers, teacher_layers=1).resolved()
    return MOSDT(cfg, OBS, ACTIONS)


def rollout(policy: MOSDTPolicy, seed: int = 0, perturb: tuple[int, int] | None = None):
    """Drive the policy with random observations, rewards and costs; env 1's episode ends at step 3.

    Returns actions (STEPS, ENVS, n, A) and per-env episodes of what the policy saw.
    """
    rng = np.random.default_rng(seed)
    n = len(ACTIONS)
    policy.reset(ENVS)
    actions, episodes = [], [[{"obs": [], "actions": [], "rewards": []}] for _ in range(ENVS)]
    for t in range(STEPS):
        obs = rng.normal(size=(ENVS, n, OBS)).astype(np.float32)
        if perturb is not None and t == perturb[0]:
            obs[:, perturb[1]] += 1.0
        act = policy.act(obs)
        rewards, costs = rng.normal(size=(ENVS, n)), rng.integers(0, 2, size=(ENVS, n)).astype(float)
        done = np.array([False, t == 3])
        policy.observe(rewards, costs, done)
        actions.append(act)
        for e in range(ENVS):
            ep = episodes[e][-1]
            ep["obs"].append(obs[e]), ep["actions"].append(act[e]), ep["rewards"].append(rewards[e])
            if done[e]:
                episodes[e].append({"obs": [], "actions": [], "rewards": []})
    return np.stack(actions), episodes


def banded_recompute(model: MOSDT, episode: dict, target: float) -> np.ndarray:
    """Actions (T, n, A) from running each student over the whole episode with the banded mask."""
    cfg, k = model.cfg, model.cfg.tokens_per_step
    T = len(episode["obs"])
    obs = torch.tensor(np.stack(episode["obs"])).transpose(0, 1)[None]  # (1, n, T, O)
    actions = torch.tensor(np.stack(episode["actions"])).transpose(0, 1)[None]
    rewards = np.stack(episode["rewards"]).T  # (n, T)
    returns = (target - np.concatenate([np.zeros((rewards.shape[0], 1)), np.cumsum(rewards, 1)[:, :-1]], 1))
    returns = torch.tensor(returns * cfg.reward_scale, dtype=torch.float32)[None]
    costs = torch.zeros_like(returns)  # B = 0 throughout
    position = torch.arange(k * T)
    gap = position[:, None] - position[None, :]
    band = (gap >= 0) & (gap <= k * K - 2)
    timesteps = torch.arange(T)[None]
    with torch.no_grad():
        if len(model.students) == 1:
            means = model.students[0](returns, costs, obs, actions, timesteps, attn_mask=band)[1].mean
        else:
            means = torch.cat([s(returns[:, i : i + 1], costs[:, i : i + 1], obs[:, i : i + 1], actions[:, i : i + 1],
                                 timesteps, attn_mask=band)[1].mean for i, s in enumerate(model.students)], 1)
    return (means.clamp(-1, 1) * model.action_mask[None, :, None])[0].transpose(0, 1).numpy()


@pytest.mark.parametrize("variant,layers", [("mosdt", 1), ("mosdt", 2), ("no-ps", 2), ("partial-ps", 1),
                                            ("no-se", 2), ("no-psfp", 1), ("no-pst", 2), ("no-pse", 1)])
def test_cached_actions_equal_the_full_recompute(variant, layers):
    model = tiny_model(variant, layers)
    cached, episodes = rollout(MOSDTPolicy(model, target_return=50.0))
    for e in range(ENVS):
        start = 0
        for episode in episodes[e]:
            if not episode["obs"]:
                continue
            T = len(episode["obs"])
            reference = banded_recompute(model, episode, 50.0)
            np.testing.assert_allclose(cached[start : start + T, e], reference, atol=1e-5)
            start += T
    if layers == 1:  # one layer: also exactly the last-K-steps recompute of CDT's rollout
        window, _ = rollout(MOSDTPolicy(model, target_return=50.0, use_cache=False))
        np.testing.assert_allclose(cached, window, atol=1e-5)


@pytest.mark.parametrize("variant", ["mosdt", "no-ps", "partial-ps", "no-psfp", "no-pst", "no-pse"])
def test_each_agents_action_depends_on_its_own_inputs_only(variant):
    model = tiny_model(variant, 2)
    base, _ = rollout(MOSDTPolicy(model, 50.0))
    moved, _ = rollout(MOSDTPolicy(model, 50.0), perturb=(2, 1))  # agent 1's observation at step 2
    np.testing.assert_array_equal(base[:, :, [0, 2]], moved[:, :, [0, 2]])
    assert not np.allclose(base[2:, :, 1], moved[2:, :, 1])
    # agent 1's own controller (policy over agents=[1]) acts exactly as the joint policy's row 1
    rng = np.random.default_rng(1)
    joint, alone = MOSDTPolicy(model, 50.0), MOSDTPolicy(model, 50.0, agents=[1])
    joint.reset(1), alone.reset(1)
    for _ in range(5):
        obs, r = rng.normal(size=(1, 3, OBS)).astype(np.float32), rng.normal(size=(1, 3))
        np.testing.assert_allclose(joint.act(obs)[:, 1:2], alone.act(obs[:, 1:2]), atol=1e-6)
        joint.observe(r, r, np.zeros(1, bool)), alone.observe(r[:, 1:2], r[:, 1:2], np.zeros(1, bool))
