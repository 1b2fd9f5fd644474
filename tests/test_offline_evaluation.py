"""Batched evaluation: per-episode team return/cost/length, determinism, views, normalization."""

from __future__ import annotations

import numpy as np
import pytest

from mosdb.envs import get_task, make_vector_env
from mosdb.offline import EvalResult, Policy, evaluate

TASK = "3x1Hopper"  # falls within ~100 steps under erratic actions: short episodes


class Scripted:
    """Deterministic erratic actions from the input (so a hopper falls quickly); records what it saw."""

    def __init__(self, view="centralized"):
        self.view = view
        self.spec = get_task(TASK)
        self.seen, self.observed = [], []

    def reset(self, num_envs):
        self.num_envs = num_envs

    def act(self, observations):
        self.seen.append(observations.shape)
        flat = observations.reshape(len(observations), -1)
        joint = np.sin(97.0 * flat[:, :3] + 1.0).astype(np.float32)  # (N, 3) = joint action of 3x1Hopper
        if self.view == "centralized":
            return joint
        return joint[:, :, None]  # per agent, padded to A_max = 1

    def observe(self, rewards, costs, done):
        self.observed.append((rewards.shape, costs.shape, done.shape))


def _manual(num_envs, seed):
    """The same episodes by hand: sum agent 0's reward and cost until each copy's first episode ends."""
    env = make_vector_env(TASK, num_envs, seed=seed, local_observations=False)
    policy = Scripted()
    _, info = env.reset()
    states = info["states"]
    ret, cost, length = np.zeros(num_envs), np.zeros(num_envs), np.zeros(num_envs, dtype=int)
    finished = np.zeros(num_envs, dtype=bool)
    out = [None] * num_envs
    while not finished.all():
        step = env.step(policy.act(states))
        assert np.all(step.rewards == step.rewards[:, :1])  # velocity tasks: one shared team reward
        ret += step.rewards[:, 0]
        cost += step.costs[:, 0]
        length += 1
        for j in np.flatnonzero(step.done & ~finished):
            out[j] = (ret[j], cost[j], length[j])
            finished[j] = True
        states = step.states
    env.close()
    return np.array(out)


def test_returns_costs_lengths_match_a_manual_rollout():
    policy = Scripted()
    assert isinstance(policy, Policy)
    result = evaluate(policy, TASK, num_episodes=3, seed=7)
    manual = _manual(3, 7)
    np.testing.assert_allclose(result.returns, manual[:, 0])
    np.testing.assert_allclose(result.costs, manual[:, 1])
    np.testing.assert_array_equal(result.lengths, manual[:, 2].astype(int))
    assert all(shape == (3, get_task(TASK).state_dim) for shape in policy.seen)
    assert all(o == ((3,), (3,), (3,)) for o in policy.observed)


def test_fewer_envs_than_episodes_and_determinism():
    two = evaluate(Scripted(), TASK, num_episodes=2, seed=3)
    three = evaluate(Scripted(), TASK, num_episodes=3, seed=3, num_envs=2)
    again = evaluate(Scripted(), TASK, num_episodes=3, seed=3, num_envs=2)
    assert len(three.returns) == 3
    # Copy 0 plays episodes 0 and 2, copy 1 plays episode 1: results are listed copy by copy.
    np.testing.assert_array_equal(three.returns[[0, 2]], two.returns)
    np.testing.assert_array_equal(three.returns, again.returns)
    np.testing.assert_array_equal(three.lengths, again.lengths)


@pytest.mark.parametrize("view", ["per-agent", "local"])
def test_per_agent_views(view):
    policy = Scripted(view)
    result = evaluate(policy, TASK, num_episodes=2, seed=0)
    spec = get_task(TASK)
    width = spec.obs_dims[0] if view == "per-agent" else None
    assert all(s[:2] == (2, spec.num_agents) for s in policy.seen)
    if width:
        assert all(s[2] == width for s in policy.seen)
    assert all(o == ((2, 3), (2, 3), (2,)) for o in policy.observed)
    assert len(result.returns) == 2


def test_normalization_and_summary():
    r = EvalResult(returns=np.array([100.0, 300.0]), costs=np.array([10.0, 40.0]), lengths=np.array([5, 7]),
                   max_return=200.0)
    np.testing.assert_allclose(r.normalized_returns(), [0.5, 1.5])
    np.testing.assert_allclose(r.normalized_costs(25.0), [0.4, 1.6])
    s = r.summary(25.0)
    assert s["return_mean"] == 200.0 and s["normalized_cost_mean"] == pytest.approx(1.0) and s["episodes"] == 2
    with pytest.raises(ValueError):
        r.normalized_costs(0.0)
    assert get_task(TASK).max_return == evaluate(Scripted(), TASK, 1).max_return
