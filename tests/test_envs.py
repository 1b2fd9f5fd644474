"""The 8 MOS Velocity tasks: API, dims, cost rule, seeding, vector equivalence."""

from __future__ import annotations

import numpy as np
import pytest
from pettingzoo.test import parallel_api_test

from mosdb.envs import (
    TaskUnavailableError,
    UnknownTaskError,
    actor_observations,
    get_task,
    make_env,
    make_vector_env,
    task_names,
)

VELOCITY = [t for t in task_names(available_only=True) if get_task(t).suite == "velocity"]

# From DESIGN.md's tasks table: (agents, actor obs per agent, action dims, threshold).
DESIGN_TABLE = {
    "2x1Swimmer": (2, 10, (1, 1), 0.04891),
    "2x3HalfCheetah": (2, 19, (3, 3), 3.227),
    "2x3Walker2d": (2, 19, (3, 3), 1.641),
    "2x4Ant": (2, 29, (4, 4), 2.522),
    "3x1Hopper": (3, 14, (1, 1, 1), 0.9613),
    "4x2Ant": (4, 31, (2, 2, 2, 2), 2.418),
    "6x1HalfCheetah": (6, 23, (1,) * 6, 2.932),
    "9l8Humanoid": (2, 378, (9, 8), 0.58),
}


def test_registry_lists_all_18_tasks_and_the_repaired_goal_versions():
    assert len(task_names(paper_only=True)) == 18
    assert sorted(VELOCITY) == sorted(DESIGN_TABLE)
    assert len(task_names(available_only=True, paper_only=True)) == 12  # 8 velocity + 4 goal
    repaired = sorted(set(task_names()) - set(task_names(paper_only=True)))
    assert repaired == ["Multi-Ant1-v1", "Multi-Ant2-v1", "Multi-Point1-v1", "Multi-Point2-v1"]
    for name in repaired:
        fixed, paper = get_task(name), get_task(name.removesuffix("-v1"))
        assert fixed.env_id == paper.env_id.replace("-v0", "-v1") and get_task(fixed.env_id) is fixed
        assert (fixed.obs_dims, fixed.action_dims, fixed.max_return) == (paper.obs_dims, paper.action_dims,
                                                                        paper.max_return)


@pytest.mark.parametrize("name", sorted(DESIGN_TABLE))
def test_dims_equal_design_table(name):
    agents, obs_dim, action_dims, threshold = DESIGN_TABLE[name]
    env = make_env(name)
    observations, _ = env.reset(seed=0)
    assert len(env.possible_agents) == agents
    assert [observations[a].shape for a in env.agents] == [(obs_dim,)] * agents
    assert tuple(env.action_space(a).shape[0] for a in env.agents) == action_dims
    assert env.state().shape == (obs_dim - agents,)
    assert env.spec.velocity_threshold == threshold
    assert len(env.local_observations()) == agents


@pytest.mark.parametrize("name", VELOCITY)
def test_parallel_api(name):
    parallel_api_test(make_env(name), num_cycles=50)


def test_full_id_and_unknown_name():
    assert get_task("Safety2x4AntVelocity-v0").name == "2x4Ant"
    with pytest.raises(UnknownTaskError, match="valid tasks are: 2x1Swimmer"):
        get_task("3x4Ant")


def test_unavailable_tasks_say_why():
    with pytest.raises(TaskUnavailableError, match="Isaac Gym"):
        make_env("CloseDrawerMA")
    with pytest.raises(TaskUnavailableError, match="Isaac Gym"):
        make_vector_env("ShadowHandOver_Safe_finger", 2)


def test_actor_observation_is_zscored_state_plus_onehot():
    state = np.array([1.0, 2.0, 3.0], dtype=np.float32)
    rows = actor_observations(state, 2)
    raw = np.array([[1, 2, 3, 1, 0], [1, 2, 3, 0, 1]], dtype=np.float32)
    expected = (raw - raw.mean(1, keepdims=True)) / raw.std(1, keepdims=True)
    np.testing.assert_allclose(rows, expected, rtol=1e-6)


def _drive_at_speed(name: str, vx: float, vy: float = 0.0):
    """Set the torso velocity and take one zero-action step; returns (cost, velocity) for agent_0."""
    env = make_env(name)
    env.reset(seed=0)
    mujoco_env = env._mujoco_env
    qpos, qvel = mujoco_env.data.qpos.copy(), mujoco_env.data.qvel.copy()
    qvel[:] = 0.0
    qvel[0], qvel[1] = vx, vy if env.spec.scenario in ("Ant", "Humanoid", "Swimmer") else qvel[1]
    mujoco_env.set_state(qpos, qvel)
    _, _, _, _, infos = env.step({a: np.zeros(env.action_space(a).shape) for a in env.agents})
    return infos["agent_0"]["cost"], infos["agent_0"]["velocity"], infos


@pytest.mark.parametrize("name", ["2x3HalfCheetah", "2x4Ant", "2x1Swimmer", "3x1Hopper"])
def test_cost_follows_threshold(name):
    threshold = get_task(name).velocity_threshold
    cost_fast, v_fast, infos = _drive_at_speed(name, 3 * threshold)
    cost_slow, v_slow, _ = _drive_at_speed(name, 0.2 * threshold)
    assert v_fast > threshold and cost_fast == 1.0
    assert v_slow < threshold and cost_slow == 0.0
    assert all(info["cost"] == cost_fast for info in infos.values())  # shared by all agents


def test_ant_cost_uses_planar_speed():
    threshold = get_task("2x4Ant").velocity_threshold
    # 0.8 * threshold on each axis: each alone is under, the planar speed (1.13x) is over
    cost, velocity, _ = _drive_at_speed("2x4Ant", 0.8 * threshold, 0.8 * threshold)
    assert velocity > threshold and cost == 1.0


def test_swimmer_cost_uses_signed_velocity():
    threshold = get_task("2x1Swimmer").velocity_threshold
    cost, velocity, _ = _drive_at_speed("2x1Swimmer", -5 * threshold)
    assert velocity < 0 and cost == 0.0


def _rollout(name: str, seed: int, steps: int):
    env = make_env(name)
    env.reset(seed=seed)
    rng = np.random.default_rng(123)
    states, rewards = [], []
    for _ in range(steps):
        actions = {a: rng.uniform(-1, 1, env.action_space(a).shape) for a in env.agents}
        _, r, term, trunc, _ = env.step(actions)
        states.append(env.state())
        rewards.append(r["agent_0"])
        if term["agent_0"] or trunc["agent_0"]:
            break
    return np.array(states), np.array(rewards)


def test_same_seed_same_episode_bit_for_bit():
    s1, r1 = _rollout("2x4Ant", 7, 60)
    s2, r2 = _rollout("2x4Ant", 7, 60)
    s3, _ = _rollout("2x4Ant", 8, 60)
    assert s1.tobytes() == s2.tobytes() and r1.tobytes() == r2.tobytes()
    assert s1.shape != s3.shape or not np.array_equal(s1, s3)


def test_truncates_at_1000_steps():
    env = make_env("2x3HalfCheetah")  # never terminates
    env.reset(seed=0)
    zero = {a: np.zeros(env.action_space(a).shape) for a in env.agents}
    for t in range(1000):
        _, _, term, trunc, _ = env.step(zero)
        assert not term["agent_0"]
        assert trunc["agent_0"] == (t == 999)
    assert env.agents == []


def test_hopper_terminates_when_unhealthy():
    env = make_env("3x1Hopper")
    env.reset(seed=0)
    rng = np.random.default_rng(0)
    steps = 0
    while env.agents:
        _, _, term, trunc, _ = env.step({a: rng.uniform(-1, 1, 1) for a in env.agents})
        steps += 1
    assert term["agent_0"] and not trunc["agent_0"] and steps < 1000


@pytest.mark.parametrize("name", ["3x1Hopper", "9l8Humanoid"])
def test_vector_equals_separate_envs(name):
    num_envs, seed, steps = 3, 11, 120
    vec = make_vector_env(name, num_envs, seed=seed)
    obs, info = vec.reset()
    spec = vec.spec
    rng = np.random.default_rng(5)
    actions = rng.uniform(-1, 1, (steps, num_envs, spec.num_agents, max(spec.action_dims)))
    vec_states, seeds_seen = [], [info["reset_seeds"]]
    for t in range(steps):
        step = vec.step(actions[t])
        vec_states.append(step.final_states)
        seeds_seen.append(step.reset_seeds)
    vec_states = np.stack(vec_states)
    seeds_seen = np.stack(seeds_seen)
    for j in range(num_envs):
        env = make_env(name)
        env.reset_joint(int(seeds_seen[0, j]))
        for t in range(steps):
            joint = np.concatenate([actions[t, j, i, :d] for i, d in enumerate(spec.action_dims)])
            result = env.step_joint(joint)
            assert result.state.tobytes() == vec_states[t, j].tobytes()
            if result.terminated or result.truncated:
                env.reset_joint(int(seeds_seen[t + 1, j]))


def test_vector_rejects_wrong_action_shape():
    vec = make_vector_env("2x1Swimmer", 2)
    vec.reset()
    with pytest.raises(ValueError, match="expected"):
        vec.step(np.zeros((3, 2, 1)))


def test_building_a_halfcheetah_env_prints_no_settotalmass_warning(capfd):
    # gymnasium's v4 HalfCheetah model sets `settotalmass`, which MuJoCo 3.3+ warns about from C.
    env = make_env("2x3HalfCheetah")
    env.reset(seed=0)
    assert "settotalmass" not in capfd.readouterr().err


def test_the_settotalmass_filter_passes_other_stderr_output_on(capfd):
    import os

    from mosdb.envs.velocity import _without_settotalmass_warning

    with _without_settotalmass_warning():
        os.write(2, b"WARNING: compiler attribute 'settotalmass' is deprecated and will be removed\n\n")
        os.write(2, b"something else\n")
    assert capfd.readouterr().err == "something else\n"
