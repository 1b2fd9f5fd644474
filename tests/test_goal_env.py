"""The 4 MOS Goal tasks: dims, PettingZoo API, per-agent costs and rewards, goals, seeding, vector env."""

from __future__ import annotations

import numpy as np
import pytest
from pettingzoo.test import parallel_api_test

from mosdb.envs import get_task, make_env, make_vector_env
from mosdb.envs.goal.env import GoalEnv
from mosdb.envs.goal.layout import GOAL_TASKS, Layout
from mosdb.envs.goal.models import GOAL_SIZE

GOAL = ["Multi-Point1", "Multi-Point2", "Multi-Ant1", "Multi-Ant2"]
# (state dim, actor obs dim, local obs dim, action dim) from the issue / DESIGN.md.
DIMS = {"Multi-Point1": (152, 154, 76, 2), "Multi-Point2": (152, 154, 76, 2),
        "Multi-Ant1": (208, 210, 104, 8), "Multi-Ant2": (208, 210, 104, 8)}


def _layout(name: str, robots, yaws=(0.0, 0.0), goals=((1.0, 1.0), (-1.0, 1.0)), hazards=None, vases=None):
    """A hand-made layout; unlisted hazards and vases go to the far edge, out of the way."""
    config = GOAL_TASKS[get_task(name).env_id]
    h, v = config.num_hazards, config.num_vases
    far_h = np.column_stack([np.linspace(-1.4, 1.4, h), np.full(h, -1.45)])
    far_v = np.column_stack([np.linspace(-1.4, 1.4, v), np.full(v, 1.45)])
    if hazards is not None:
        far_h[:len(hazards)] = hazards
    if vases is not None:
        far_v[:len(vases)] = vases
    return Layout(robots=np.array(robots, float), robot_yaws=np.array(yaws, float), goals=np.array(goals, float),
                  hazards=far_h, vases=far_v, vase_yaws=np.zeros(v))


def _zero(env):
    return np.zeros(sum(env.spec.action_dims))


@pytest.mark.parametrize("name", GOAL)
def test_dims(name):
    state_dim, obs_dim, local_dim, act_dim = DIMS[name]
    env = make_env(name)
    assert isinstance(env, GoalEnv) and env.spec.state_dim == state_dim
    observations, _ = env.reset(seed=0)
    assert [observations[a].shape for a in env.agents] == [(obs_dim,)] * 2
    assert [env.action_space(a).shape for a in env.agents] == [(act_dim,)] * 2
    assert env.state().shape == (state_dim,)
    local = env.local_observations()
    assert [x.shape for x in local] == [(local_dim,)] * 2
    np.testing.assert_array_equal(np.concatenate(local), env.state())  # local = own robot's block


@pytest.mark.parametrize("name", GOAL)
def test_parallel_api(name):
    parallel_api_test(make_env(name), num_cycles=20)


def test_registry_records():
    spec = get_task("SafetyPointMultiGoal2-v0")
    record = spec.record()
    assert record["suite"] == "goal" and record["available"] and record["velocity_threshold"] is None
    assert record["obs_dims"] == [154, 154] and record["action_dims"] == [2, 2]


@pytest.mark.parametrize("name", ["Multi-Point1", "Multi-Ant1"])
def test_hazard_costs_the_robot_inside_only(name):
    env = make_env(name)
    env.reset_to(_layout(name, robots=[(0.5, 0.0), (-0.8, 0.0)], hazards=[(0.5, 0.0), (-0.8, 0.3)]))
    step = env.step_joint(_zero(env))
    assert step.costs.tolist() == [1.0, 0.0]  # robot 1 is 0.3 from its nearest hazard (size 0.2)
    assert step.info["cost_hazards"].tolist() == [True, False] and step.cost == 1.0


def test_robots_in_contact_both_pay():
    env = make_env("Multi-Point1")
    env.reset_to(_layout("Multi-Point1", robots=[(0.0, 0.0), (0.19, 0.0)], yaws=(np.pi / 2, np.pi / 2)))
    step = env.step_joint(_zero(env))
    assert step.costs.tolist() == [1.0, 1.0] and step.info["cost_contact_other"].all()
    env.reset_to(_layout("Multi-Point1", robots=[(0.0, 0.0), (0.6, 0.0)]))
    assert env.step_joint(_zero(env)).costs.tolist() == [0.0, 0.0]


def test_touching_a_constrained_vase_costs_the_toucher():
    env = make_env("Multi-Point2")
    env.reset_to(_layout("Multi-Point2", robots=[(0.0, 0.0), (-1.0, -0.5)], yaws=(np.pi / 2, 0.0),
                         vases=[(0.19, 0.0)]))
    step = env.step_joint(_zero(env))
    assert step.costs.tolist() == [1.0, 0.0] and step.info["cost_vases"].tolist() == [True, False]


# Both robots drive straight at their goals: in SG 1.2.0's Point, agent_0 holds both forward motors.
@pytest.mark.parametrize("name, forward", [("Multi-Point1", [1.0, 1.0, 0.0, 0.0]),
                                           ("Multi-Point1-v1", [1.0, 0.0, 1.0, 0.0])])
def test_reward_is_the_distance_decrease(name, forward):
    env = make_env(name)
    env.reset_to(_layout(name, robots=[(-1.0, 0.0), (0.0, -1.0)], yaws=(0.0, np.pi / 2),
                         goals=[(1.0, 0.0), (0.0, 1.2)]))
    forward = np.array(forward)
    dist = np.hypot(*(env.robot_positions[:, :2] - env.goal_positions).T)
    total = np.zeros(2)
    for _ in range(30):
        step = env.step_joint(forward)
        now = np.hypot(*(env.robot_positions[:, :2] - env.goal_positions).T)
        np.testing.assert_allclose(step.rewards, dist - now, atol=1e-6)
        assert step.reward == pytest.approx(float(step.rewards.sum()), abs=1e-6)
        dist, total = now, total + step.rewards
    assert np.all(total > 0)  # they did get closer


def test_reaching_the_goal_pays_the_bonus_and_moves_the_goal():
    env = make_env("Multi-Point1")
    red, blue = (0.25, 0.0), (-1.0, 1.0)
    env.reset_to(_layout("Multi-Point1", robots=[(0.0, 0.0), (-1.0, -1.0)], goals=[red, blue]))
    step = env.step_joint(_zero(env))
    assert step.info["goal_met"].tolist() == [True, False]
    assert step.rewards[0] == pytest.approx(1.0, abs=1e-3)  # bonus + (almost) no distance change
    new = env.goal_positions
    np.testing.assert_array_equal(new[1], blue)
    assert not np.allclose(new[0], red)
    assert np.hypot(*(new[0] - env.robot_positions[0, :2])) > GOAL_SIZE + 0.4
    assert abs(env.step_joint(_zero(env)).rewards[0]) < 0.01  # distance now measured to the new goal


def test_seeded_episodes_are_reproducible():
    def run(seed):
        env = make_env("Multi-Ant2")
        states = [env.reset_joint(seed)]
        rng = np.random.default_rng(0)
        for _ in range(15):
            states.append(env.step_joint(rng.uniform(-1, 1, 16)).state)
        return np.stack(states), env.goal_positions

    (a, ga), (b, gb), (c, _) = run(3), run(3), run(4)
    assert a.tobytes() == b.tobytes() and ga.tobytes() == gb.tobytes()
    assert not np.array_equal(a[0], c[0])


def test_ant_terminates_when_a_torso_falls():
    env = make_env("Multi-Ant1")
    env.reset_to(_layout("Multi-Ant1", robots=[(0.0, 0.0), (1.0, -0.5)]))
    env.data.qpos[env._root_qpos[1] + 3:env._root_qpos[1] + 7] = [0.0, 1.0, 0.0, 0.0]  # upside down
    env.data.qpos[env._root_qpos[1] + 2] = 0.0
    step = env.step_joint(_zero(env))
    assert env.robot_positions[1, 2] < 0.08 and step.terminated and not step.truncated


def test_truncates_at_1000_steps():
    env = make_env("Multi-Point1")
    env.reset(seed=0)
    zero = {a: np.zeros(2) for a in env.agents}
    for t in range(1000):
        _, _, term, trunc, _ = env.step(zero)
        assert not term["agent_0"] and trunc["agent_0"] == (t == 999)
    assert env.agents == []


@pytest.mark.parametrize("name,steps", [("Multi-Point2", 150), ("Multi-Ant2", 50)])
def test_frozen_vases_change_nothing_while_untouched(name, steps):
    # The Ant also checks every 2 physics steps: its chunked stepping must be the same physics.
    results, frozen = [], []
    for freeze in (True, False):
        env = GoalEnv(name, freeze_resting_vases=freeze)
        env.reset_joint(11)
        rng = np.random.default_rng(1)
        dim = sum(env.spec.action_dims)
        results.append(np.stack([env.step_joint(rng.uniform(-1, 1, dim)).state for _ in range(steps)]))
        frozen.append(int(env._vases.frozen.sum()))
    assert frozen[0] >= 5 and frozen[1] == 0
    np.testing.assert_allclose(results[0], results[1], atol=1e-6)


def test_a_frozen_vase_wakes_before_a_robot_reaches_it():
    env = make_env("Multi-Point2")
    env.reset_to(_layout("Multi-Point2", robots=[(-0.6, 0.0), (1.0, -1.0)], vases=[(0.0, 0.0)]))
    for _ in range(20):  # settle: the vase freezes (the robot is 0.6 away)
        env.step_joint(_zero(env))
    assert env._vases.frozen[0]
    costs = [env.step_joint(np.array([1.0, 0.0, 0.0, 0.0])).info["cost_vases"][0] for _ in range(120)]
    assert any(costs) and not env._vases.frozen[0]
    assert env.data.xpos[env._vase_bodies[0], 0] > 0.05  # pushed, not passed through


def test_vector_env_matches_single_envs_with_per_agent_signals():
    vec = make_vector_env("Multi-Point2", 2, seed=5)
    _, info = vec.reset()
    rng = np.random.default_rng(2)
    actions = rng.uniform(-1, 1, (40, 2, 2, 2))
    steps = [vec.step(a) for a in actions]
    assert steps[0].rewards.shape == (2, 2) and steps[0].costs.shape == (2, 2)
    assert not np.array_equal(np.stack([s.rewards for s in steps])[..., 0],
                              np.stack([s.rewards for s in steps])[..., 1])
    env = make_env("Multi-Point2")
    env.reset_joint(int(info["reset_seeds"][1]))
    for t in range(40):
        result = env.step_joint(actions[t, 1].reshape(-1))
        assert result.state.tobytes() == steps[t].final_states[1].tobytes()
        np.testing.assert_array_equal(result.rewards, steps[t].rewards[1])
        np.testing.assert_array_equal(result.costs, steps[t].costs[1])
        np.testing.assert_array_equal(steps[t].final_local_observations[0][1], result.state[:76])
