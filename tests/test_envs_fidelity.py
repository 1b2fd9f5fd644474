"""MOS Velocity physics against Safety-Gymnasium 1.0.0's stack (gymnasium 0.28.1 v4 robots, mujoco 2.3.3).

``tests/data/sg_reference_probe.json`` holds the reference's reset state (seed 0) and first 12 states
under the open-loop probe of ``benchmarks/fidelity/probe.py``, recorded in the reference venv.
"""

import json
from pathlib import Path

import mujoco
import numpy as np
import pytest

from benchmarks.fidelity.probe import FIXTURE_STEPS, mosdb_trajectory
from mosdb.envs.velocity import VelocityEnv, legacy_contact_margins, normalize_free_quaternions

REFERENCE = json.loads((Path(__file__).parent / "data" / "sg_reference_probe.json").read_text())["states"]


@pytest.mark.parametrize("task,robot", [("2x4Ant", "Ant"), ("9l8Humanoid", "Humanoid")])
def test_reset_state_is_safety_gymnasiums(task, robot):
    ours = mosdb_trajectory(task, steps=0)[0]
    np.testing.assert_allclose(ours, REFERENCE[robot][0], rtol=0, atol=1e-12)


@pytest.mark.parametrize("task", ["2x4Ant", "9l8Humanoid"])
def test_stock_physics_keeps_the_unnormalized_quaternion(task):
    env = VelocityEnv(task, physics="stock")
    env.reset_joint(seed=0)
    assert abs(np.linalg.norm(env._mujoco_env.data.qpos[3:7]) - 1) > 1e-4
    env = VelocityEnv(task)
    env.reset_joint(seed=0)
    assert np.linalg.norm(env._mujoco_env.data.qpos[3:7]) == pytest.approx(1.0, abs=1e-15)


def test_hopper_probe_matches_reference_where_the_stock_margin_diverges():
    reference = np.asarray(REFERENCE["Hopper"])
    ours = mosdb_trajectory("3x1Hopper", steps=FIXTURE_STEPS)
    np.testing.assert_allclose(ours, reference, rtol=0, atol=1e-9)
    stock = mosdb_trajectory("3x1Hopper", physics="stock", steps=FIXTURE_STEPS)
    assert np.abs(stock - reference).max() > 1e-6  # the doubled margin shows within 12 steps


@pytest.mark.parametrize("task,robot", [("2x3HalfCheetah", "HalfCheetah"), ("2x1Swimmer", "Swimmer"),
                                        ("2x3Walker2d", "Walker2d")])
def test_other_robots_match_reference_probe(task, robot):
    ours = mosdb_trajectory(task, steps=FIXTURE_STEPS)
    np.testing.assert_allclose(ours, np.asarray(REFERENCE[robot]), rtol=0, atol=1e-9)


def test_legacy_margins_make_the_pair_sum_the_old_maximum():
    model = VelocityEnv("2x4Ant", physics="stock")._mujoco_env.model
    assert np.all(model.geom_margin == 0.01)
    legacy_contact_margins(model)
    assert np.all(model.geom_margin + model.geom_margin[0] == pytest.approx(0.01))
    assert np.all(VelocityEnv("2x4Ant")._mujoco_env.model.geom_margin == pytest.approx(0.005))


def test_legacy_margins_refuse_mixed_margins():
    model = mujoco.MjModel.from_xml_string(
        "<mujoco><worldbody><geom size='1 1 1' type='plane' margin='0.1'/>"
        "<body><freejoint/><geom size='0.1' margin='0.2'/></body></worldbody></mujoco>")
    with pytest.raises(ValueError, match="one margin"):
        legacy_contact_margins(model)


def test_normalize_free_quaternions_by_hand():
    model = mujoco.MjModel.from_xml_string(
        "<mujoco><worldbody><body><freejoint/><geom size='0.1'/></body>"
        "<body pos='1 0 0'><joint type='ball'/><geom size='0.1'/></body></worldbody></mujoco>")
    data = mujoco.MjData(model)
    data.qpos[:] = [1, 2, 3, 2, 0, 0, 0, 0, 0, 3, 4]
    assert normalize_free_quaternions(model, data)
    np.testing.assert_allclose(data.qpos, [1, 2, 3, 1, 0, 0, 0, 0, 0, 0.6, 0.8])
    assert not normalize_free_quaternions(model, data)


def test_unknown_physics_is_refused():
    with pytest.raises(ValueError, match="expected one of"):
        VelocityEnv("2x1Swimmer", physics="mujoco-2.1")
