"""Offline-algorithm fidelity: shared init of CDT and MOSDT, return bounds for negative returns."""

from __future__ import annotations

import numpy as np
import pytest
import torch
from torch import nn

from baselines.cdt import CDT, CDTConfig
from mosdb.data import CollectorInfo, ShardWriter, open_dataset
from mosdb.data.demo import synthetic_episode
from mosdb.envs import get_task
from mosdb.offline.augment import return_bounds
from mosdt.algorithm import MOSDTAlgorithm
from mosdt.config import MOSDTConfig
from mosdt.model import MOSDT

TINY = {"embed_dim": 32, "num_heads": 4, "seq_len": 4, "batch_size": 6, "warmup_steps": 5}


def test_mosdt_uses_cdts_initialisation():
    torch.manual_seed(0)
    cfg = MOSDTConfig(**TINY).resolved("2x3HalfCheetah", 1000)
    model = MOSDT(cfg, 19, (3, 3))
    linears = [m for m in model.modules() if isinstance(m, (nn.Linear, nn.Embedding))]
    assert linears
    for m in linears:
        assert m.weight.abs().max().item() < 6 * 0.02  # N(0, 0.02): nothing beyond 6 sigma
        if m.weight.numel() >= 500:
            assert m.weight.std().item() == pytest.approx(0.02, rel=0.2)
        if isinstance(m, nn.Linear) and m.bias is not None:
            assert torch.count_nonzero(m.bias) == 0
    time_embed = model.students[0].time_embed.weight
    # N(0, 0.02) over (1004, 32): norm 0.02 sqrt(32128) = 3.6; PyTorch's default N(0, 1) gives 179.
    assert time_embed.norm().item() == pytest.approx(0.02 * time_embed.numel() ** 0.5, rel=0.05)


def test_return_bounds_stay_above_a_negative_best_return():
    assert return_bounds(10.0) == (12.0, 2.0)  # OSRL's 1.2 x max and max / 6 for positive returns
    high, radius = return_bounds(-12.0)
    assert high == pytest.approx(-9.6) and high > -12.0 and radius == pytest.approx(1.6)
    assert return_bounds(5.0, max_reward=7.0, max_rew_decrease=0.5) == (7.0, 0.5)
    assert return_bounds(0.0)[1] > 0


@pytest.fixture(scope="module")
def negative_dataset(tmp_path_factory):
    spec = get_task("2x1Swimmer")
    rng = np.random.default_rng(0)
    path = tmp_path_factory.mktemp("neg") / "neg.h5"
    with ShardWriter(path, spec, CollectorInfo("mappo-lag", 25.0, 0)) as writer:
        for _ in range(6):
            ep = synthetic_episode(spec, 12, rng, cost_rate=0.3)
            ep.rewards[:] = -np.abs(ep.rewards) - 0.1
            writer.add(ep)
    return open_dataset(path)


def test_mosdt_and_cdt_set_up_on_data_whose_best_return_is_negative(negative_dataset):
    best = float(negative_dataset.episode_returns().max())
    assert best < 0
    mosdt = MOSDTAlgorithm(MOSDTConfig(update_steps=2, **TINY), negative_dataset.spec, negative_dataset)
    cdt = CDT(CDTConfig(update_steps=2, embedding_dim=32, num_heads=4, seq_len=4, batch_size=6),
              negative_dataset.spec, negative_dataset)
    for algo in (mosdt, cdt):
        assert algo.config.max_reward == pytest.approx(return_bounds(best)[0])
        assert algo.config.max_rew_decrease > 0
        batch = algo.sample(np.random.default_rng(0))
        losses = algo.update(batch)
        assert all(np.isfinite(float(v)) for v in losses.values())


@pytest.fixture(scope="module")
def low_cost_ant(tmp_path_factory):
    """Random 2x4Ant play: the torso hardly moves, so almost every step costs 0."""
    from mosdb.data import build_demo_shard

    path = build_demo_shard(tmp_path_factory.mktemp("ant") / "ant.h5", task="2x4Ant", episodes=4, seed=0,
                            max_steps=200)
    ds = open_dataset(path)
    assert ds.episode_cost_returns().max() <= 5
    return ds


def test_cpq_cost_critic_stays_bounded_on_low_cost_data(low_cost_ant):
    from baselines.cpq import CPQ, CPQConfig

    torch.manual_seed(0)
    small = [64, 64]
    algo = CPQ(CPQConfig(a_hidden_sizes=small, c_hidden_sizes=small, vae_hidden_size=64), low_cost_ant.spec,
               low_cost_ant)
    rng = np.random.default_rng(0)
    zero_grad_steps, losses = 0, []
    for _ in range(500):
        stats = algo.update(algo.sample(rng))
        losses.append(stats["cost_critic_loss"])
        grads = [p.grad for p in algo.actor.parameters() if p.grad is not None]
        zero_grad_steps += int(all(torch.count_nonzero(g) == 0 for g in grads))
    assert max(abs(v) for v in losses[-100:]) < 50.0
    assert stats["qc_ood"] < 10 * algo.qc_thres
    assert zero_grad_steps < 50  # the actor learns: Qc stays under the threshold on most batches


def test_coptidice_threshold_option():
    from baselines.coptidice import COptiDICE, COptiDICEConfig

    spec = get_task("2x1Swimmer")
    osrl = COptiDICE(COptiDICEConfig(cost_limit=25.0), spec)
    per_step = COptiDICE(COptiDICEConfig(cost_limit=25.0, cost_threshold="per-step"), spec)
    assert osrl.qc_thres == pytest.approx(25 * (1 - 0.99 ** 1000) / (0.01 * 1000))  # 2.5
    assert per_step.qc_thres == pytest.approx(0.025)
    with pytest.raises(ValueError, match="cost_threshold"):
        COptiDICEConfig(cost_threshold="episode")


@pytest.fixture(scope="module")
def goal_dataset(tmp_path_factory):
    from mosdb.data import build_demo_shard

    path = build_demo_shard(tmp_path_factory.mktemp("goal") / "g.h5", task="Multi-Point1", episodes=6, seed=0,
                            max_steps=40)
    return open_dataset(path)


def test_mosdt_per_agent_units_on_a_goal_task(goal_dataset):
    from mosdb.offline.augment import relabelled_copies
    from mosdt.algorithm import model_batch
    from mosdt.units import AgentUnits

    ds = goal_dataset
    assert ds.team_rule == "sum"
    algo = MOSDTAlgorithm(MOSDTConfig(update_steps=2, **TINY), ds.spec, ds)
    units = algo.units
    agent_best = ds.agent_returns().max(axis=0)
    assert units.rule == "sum" and units.threshold(25.0) == 12.5
    np.testing.assert_allclose(units.targets(units.team_best), agent_best)
    np.testing.assert_allclose(units.targets(units.team_best / 2), agent_best / 2)
    # Relabelling: the team's shifts, split equally between the two agents.
    team = relabelled_copies(ds.episode_cost_returns(), ds.episode_returns(), algo.config,
                             np.random.default_rng([algo.config.seed, 1]))
    np.testing.assert_allclose(algo.copies.d_return, team.d_return / 2, rtol=1e-6)
    np.testing.assert_allclose(algo.copies.d_cost, team.d_cost / 2, rtol=1e-6)
    # B compares agent i's own cost-to-go with its share of the limit.
    window = algo.copies.sample_windows(algo.sampler, np.random.default_rng(0))
    batch = model_batch(window, algo.config, threshold=12.5)
    expected = (np.swapaxes(window["costs_to_go"], 1, 2) > 12.5).astype(np.float32)
    np.testing.assert_array_equal(batch["costs"].numpy(), expected)
    # Evaluation hands each agent its own best return; velocity tasks keep the team's.
    policy = algo.policy()
    np.testing.assert_allclose(policy.target_return.numpy(), agent_best.astype(np.float32), rtol=1e-6)
    shared = AgentUnits("shared", 100.0, (100.0, 100.0))
    assert shared.threshold(25.0) == 25.0 and shared.targets(50.0).tolist() == [50.0, 50.0]
    with pytest.raises(ValueError, match="team_signal"):
        AgentUnits("max", 1.0, (1.0,))


def test_a_checkpoint_from_before_units_keeps_the_datasets_units(goal_dataset):
    algo = MOSDTAlgorithm(MOSDTConfig(update_steps=2, **TINY), goal_dataset.spec, goal_dataset)
    state = algo.extra_state()
    del state["units"]  # as saved before mosdt.units existed
    units = algo.units
    algo.load_extra_state(state)
    assert algo.units == units
    algo.update(algo.sample(np.random.default_rng(0)))
