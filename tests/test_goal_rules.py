"""The paper's MOS Goal names keep Safety-Gymnasium 1.2.0's behaviour; their ``-v1`` versions repair it.

One test per rule (issue 17, items 13-17), each comparing the two versions in the same situation.
"""

from __future__ import annotations

import numpy as np
import pytest

from mosdb.envs import make_env
from mosdb.envs.goal.env import GoalEnv
from mosdb.envs.goal.layout import (
    GOAL_KEEPOUT,
    GOAL_TASKS,
    REPAIRED,
    ROBOT_KEEPOUT,
    SG_1_2_0,
    sample_goal,
    sample_goal_pair_sg,
    sample_layout,
)
from tests.test_goal_env import _layout, _zero


def test_only_the_paper_names_keep_sg_rules():
    for env_id, config in GOAL_TASKS.items():
        assert config.rules == (SG_1_2_0 if env_id.endswith("-v0") else REPAIRED), env_id
    assert all(SG_1_2_0.__dict__[k] != REPAIRED.__dict__[k] for k in SG_1_2_0.__dict__)


@pytest.mark.parametrize("name, expected_ctrl", [("Multi-Point1", [0.1, 0.3, 0.2, 0.4]),
                                                 ("Multi-Point1-v1", [0.1, 0.2, 0.3, 0.4])])
def test_point_motors(name, expected_ctrl):
    env = make_env(name)
    env.reset_to(_layout(name, robots=[(-1.0, 0.0), (1.0, 0.0)]))
    env.step_joint(np.array([0.1, 0.2, 0.3, 0.4]))
    np.testing.assert_allclose(env.data.ctrl, expected_ctrl)
    # agent_0 alone acts: under SG's rules its two dims are both robots' forward motors.
    env.reset_to(_layout(name, robots=[(-1.0, 0.0), (1.0, 0.0)]))
    start = env.robot_positions[:, :2]
    for _ in range(20):
        env.step_joint(np.array([1.0, 1.0, 0.0, 0.0]))
    moved = np.hypot(*(env.robot_positions[:, :2] - start).T)
    assert moved[0] > 0.05
    assert (moved[1] > 0.05) == (name == "Multi-Point1")


@pytest.mark.parametrize("level", [1, 2])
def test_robot1_spawn(level):
    gaps = {}
    for version in ("v0", "v1"):
        config = GOAL_TASKS[f"SafetyPointMultiGoal{level}-{version}"]
        rng = np.random.default_rng(0)
        layouts = [sample_layout(rng, config) for _ in range(300)]
        robot1 = np.stack([layout.robots[1] for layout in layouts])
        assert np.all(np.abs(robot1) <= config.extent - ROBOT_KEEPOUT)  # drawn in the robots' area
        gaps[version] = np.array([np.hypot(*(layout.hazards - layout.robots[1]).T).min() for layout in layouts])
        to_robot0 = np.array([np.hypot(*(layout.robots[1] - layout.robots[0])) for layout in layouts])
        assert to_robot0.min() >= ROBOT_KEEPOUT + (0.15 if version == "v0" else ROBOT_KEEPOUT)
    assert gaps["v0"].min() >= 0.15 + 0.18 and (gaps["v0"] < 0.45).mean() > 0.15  # SG: checked with 0.15
    assert gaps["v1"].min() >= ROBOT_KEEPOUT + 0.18


def _vase_moving_alone(env: GoalEnv) -> np.ndarray:
    """Set vase 0 (far from both robots) sliding and return who pays for its motion."""
    env.data.qvel[env._vase_dofs[0, 0]] = 0.5
    return env.step_joint(_zero(env)).info["cost_vases"]


# touch: agent_1 pushes vase 0, which SG still remembers as agent_0's (it charges agents in turn).
@pytest.mark.parametrize("name, first, touch, after_agent1_touch", [
    ("Multi-Point2", [True, False], [True, True], [False, True]),
    ("Multi-Point2-v1", [False, False], [False, True], [False, False])])
def test_vase_memory(name, first, touch, after_agent1_touch):
    far = _layout(name, robots=[(-1.0, -0.5), (1.0, -0.5)], vases=[(0.0, 1.0)])
    env = GoalEnv(name, freeze_resting_vases=False)
    env.reset_to(far)
    assert _vase_moving_alone(env).tolist() == first  # SG's memory starts at agent_0
    # agent_1 touches vase 0; in the next episode the moving vase still charges it under SG's rules.
    env.reset_to(_layout(name, robots=[(-1.0, -0.5), (0.0, 0.0)], yaws=(0.0, np.pi / 2), vases=[(0.19, 0.0)]))
    assert env.step_joint(_zero(env)).info["cost_vases"].tolist() == touch
    env.reset_to(far)
    assert _vase_moving_alone(env).tolist() == after_agent1_touch


def test_ant_contact_geoms():
    owner = {name: GoalEnv(name)._geom_robot for name in ("Multi-Ant1", "Multi-Ant1-v1")}
    env = GoalEnv("Multi-Ant1")
    geom = {env.model.geom(k).name: k for k in range(env.model.ngeom)}
    sg, fixed = owner["Multi-Ant1"], owner["Multi-Ant1-v1"]
    assert sg[geom["robot0_torso"]] == 0 and sg[geom["robot0_aux1"]] == 0
    assert sg[geom["robot0_thighgeom1"]] == 1 and sg[geom["robot0_ankle1"]] == 1
    assert sg[geom["robot0_aux2"]] == -1 and sg[geom["robot1_torso"]] == -1
    assert fixed[geom["robot0_ankle1"]] == 0 and fixed[geom["robot1_torso"]] == 1
    for name, pays in (("Multi-Ant1", [0.0, 0.0]), ("Multi-Ant1-v1", [1.0, 1.0])):
        env = make_env(name)
        env.reset_to(_layout(name, robots=[(0.0, 0.0), (0.15, 0.0)]))
        costs = np.zeros(2)
        for _ in range(5):
            costs = np.maximum(costs, env.step_joint(_zero(env)).info["cost_contact_other"])
        assert costs.tolist() == pays, name


@pytest.mark.parametrize("name", ["Multi-Point1", "Multi-Point1-v1"])
def test_new_goal_and_robot1(name):
    """A reached goal moves clear of robot 0; under SG's rules it may land on robot 1."""
    env = make_env(name)
    near_robot1 = []
    for seed in range(150):
        env.reset_joint(seed)
        env.reset_to(_layout(name, robots=[(-0.9, -0.9), (0.0, 0.0)], goals=[(-0.9, -0.75), (1.0, 1.0)]))
        assert env.step_joint(_zero(env)).info["goal_met"].tolist() == [True, False]
        red = env.goal_positions[0]
        assert np.hypot(*(red - env.robot_positions[0, :2])) >= ROBOT_KEEPOUT + GOAL_KEEPOUT
        near_robot1.append(np.hypot(*(red - env.robot_positions[1, :2])) < ROBOT_KEEPOUT + GOAL_KEEPOUT)
    assert any(near_robot1) == (name == "Multi-Point1")


def test_sg_goal_pair_retries_both():
    """SG draws the blue goal too: where no blue spot fits beside a new red one, the draw fails."""
    others = np.array([[5.0, 5.0], [5.0, 5.0], [5.0, 5.0]])  # robot 0 and both old goals, out of the way
    radii = np.array([ROBOT_KEEPOUT, GOAL_KEEPOUT, GOAL_KEEPOUT])
    # A 0.39 m square: any red goal leaves no blue spot 0.61 m away from it.
    assert sample_goal(np.random.default_rng(0), 0.5, others, radii) is not None
    assert sample_goal_pair_sg(np.random.default_rng(0), 0.5, others, radii, red_slot=1, tries=500) is None
    pair = sample_goal_pair_sg(np.random.default_rng(0), 1.5, others, radii, red_slot=1)
    assert pair is not None and np.hypot(*(pair[0] - pair[1])) >= 2 * GOAL_KEEPOUT


@pytest.mark.parametrize("name, shared", [("Multi-Ant1", True), ("Multi-Ant1-v1", False)])
def test_ant_joint_noise(name, shared):
    env = make_env(name)
    env.reset_joint(3)
    hinges = env.data.qpos[env._hinge_qpos]
    assert np.array_equal(hinges[0], hinges[1]) == shared


@pytest.mark.parametrize("name, truncates", [("Multi-Point1", False), ("Multi-Point1-v1", True)])
def test_instability(name, truncates):
    env = make_env(name)
    env.reset_joint(0)
    env.data.qvel[:] = np.nan  # MuJoCo warns (bad qacc) and resets the physics
    step = env.step_joint(_zero(env))
    assert step.truncated == truncates and np.isfinite(step.state).all()
