"""The OSRL drop-in: a training script written against gymnasium.make, get_dataset, set_target_cost and
get_normalized_score alone, as OSRL's are."""

from __future__ import annotations

import gymnasium
import numpy as np
import pytest
import torch

from mosdb.data import build_demo_shard
from mosdb.envs.registry import task_names


@pytest.fixture(scope="module")
def shard(tmp_path_factory):
    return build_demo_shard(tmp_path_factory.mktemp("data") / "swimmer.h5", task="2x1Swimmer", episodes=4,
                            seed=0, max_steps=50)


def test_every_live_task_is_registered():
    import mosdb.osrl

    assert len(mosdb.osrl.REGISTERED) == len(task_names(available_only=True))
    assert "MOSDB/2x4Ant-v0" in gymnasium.registry and "MOSDB/Multi-Point1-v1" in gymnasium.registry


def test_an_osrl_style_script_runs_on_the_interface_alone(shard):
    torch.manual_seed(0)
    env = gymnasium.make("mosdb.osrl:MOSDB/2x1Swimmer-v0", dataset=str(shard))  # imports mosdb.osrl itself
    data = env.get_dataset()
    env.set_target_cost(20.0)
    assert set(data) == {"observations", "next_observations", "actions", "rewards", "costs", "terminals",
                         "timeouts"}
    obs, act = torch.as_tensor(data["observations"]), torch.as_tensor(data["actions"])
    assert obs.shape[1] == env.observation_space.shape[0] == 2 * (8 + 2)  # the baselines' joint view
    assert act.shape[1] == env.action_space.shape[0] == 2
    # OSRL's BC: an MLP regressing actions, a few hundred steps.
    policy = torch.nn.Sequential(torch.nn.Linear(obs.shape[1], 32), torch.nn.ReLU(), torch.nn.Linear(32, 2))
    optim = torch.optim.Adam(policy.parameters(), lr=1e-3)
    losses = []
    for _ in range(300):
        idx = torch.randint(0, len(obs), (64,))
        loss = ((policy(obs[idx]) - act[idx]) ** 2).mean()
        optim.zero_grad()
        loss.backward()
        optim.step()
        losses.append(loss.item())
    assert np.mean(losses[-50:]) < np.mean(losses[:50])
    # OSRL's rollout: team reward, info["cost"], until the env ends the episode.
    o, info = env.reset(seed=0)
    assert o.shape == env.observation_space.shape and info["cost"] == 0.0
    episode_return = episode_cost = 0.0
    steps = 0
    for _ in range(2000):
        with torch.no_grad():
            a = policy(torch.as_tensor(o, dtype=torch.float32)).clamp(-1, 1).numpy()
        o, r, terminated, truncated, info = env.step(a)
        episode_return, episode_cost, steps = episode_return + r, episode_cost + info["cost"], steps + 1
        if terminated or truncated:
            break
    assert steps == 1000  # Swimmer never terminates: the task's 1000 steps
    # DSRL's normalization by hand: episodes split at terminals | timeouts.
    ends = np.flatnonzero(data["terminals"] | data["timeouts"])
    returns = [seg.sum() for seg in np.split(data["rewards"], ends[:-1] + 1)]
    expected = ((episode_return - min(returns)) / (max(returns) - min(returns)), episode_cost / 20.0)
    np.testing.assert_allclose(env.get_normalized_score(episode_return, episode_cost), expected, rtol=1e-5)


def test_bad_input(shard):
    env = gymnasium.make("MOSDB/2x1Swimmer-v0", dataset=str(shard))
    env.reset(seed=0)
    with pytest.raises(ValueError, match="action must have shape"):
        env.step(np.zeros(3))
    with pytest.raises(ValueError, match="target cost must be a positive number"):
        env.set_target_cost(-1)
    other = gymnasium.make("MOSDB/2x3HalfCheetah-v0", dataset=str(shard))
    with pytest.raises(ValueError, match="holds 2x1Swimmer episodes"):
        other.get_dataset()
