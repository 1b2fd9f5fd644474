"""Collector fidelity: per-run seeds, SafePO's KL under --faithful, raw env actions, filter de-duplication."""

import json

import h5py
import numpy as np
import pytest
import torch

from collectors.macpo import MacpoConfig, gaussian_kl
from collectors.mappo_lag import MappoLagConfig
from collectors.runner import RunConfig, collect
from mosdb.data import open_dataset
from mosdb.filter import filter_shards
from mosdb.seeding import derive_seed

TINY = dict(task="2x1Swimmer", algo="mappo-lag", total_steps=2 * 2 * 20, num_envs=2, rollout_length=20, snapshot_every=1,
            eval_episodes=1, episode_len=20)


def _run(tmp_path, name, config=None, **fields):
    run = RunConfig(**{**TINY, **fields})
    return collect(run, config, tmp_path / name, progress=False)


def _shards(run_dir):
    return sorted((run_dir / "shards").glob("*.h5"))


def test_run_seed_depends_on_algorithm_and_cost_limit():
    seeds = {RunConfig("2x1Swimmer", algo, cost_limit=c, seed=0).run_seed
             for algo in ("mappo-lag", "macpo") for c in (25.0, 15.0, 5.0)}
    assert len(seeds) == 6
    assert RunConfig("2x1Swimmer", "macpo", 25.0, seed=3).run_seed == derive_seed(3, "macpo", "25")
    assert derive_seed(0, "a") == derive_seed(0, "a") != derive_seed(1, "a")


def test_runs_at_different_limits_record_no_common_training_episode(tmp_path):
    a = open_dataset(_shards(_run(tmp_path, "d25", cost_limit=25.0)))
    b = open_dataset(_shards(_run(tmp_path, "d5", cost_limit=5.0)))
    train = lambda ds: {h for h, det in zip(ds.episode_hashes(), ds.table.deterministic, strict=True)  # noqa: E731
                        if not det}
    assert train(a) and train(b)
    assert not train(a) & train(b)


def test_filter_drops_exact_duplicates_and_reports_them(tmp_path):
    run_dir = _run(tmp_path, "run")
    shards = _shards(run_dir)
    copy = tmp_path / "copy.h5"
    copy.write_bytes(shards[0].read_bytes())
    n_first = len(open_dataset([shards[0]]))
    result = filter_shards([*shards, copy], tmp_path / "out.h5", seed=0)
    assert result.report.num_duplicates == n_first
    assert result.report.num_input == len(open_dataset(shards))
    out = open_dataset([tmp_path / "out.h5"])
    assert len(set(out.episode_hashes())) == len(out)


def test_content_hash_ignores_metadata_but_not_data(tmp_path):
    ds = open_dataset(_shards(_run(tmp_path, "run")))
    ep = ds.episode(0)
    digest = ep.content_hash()
    ep.iteration, ep.reset_seed = 99, 12345
    assert ep.content_hash() == digest
    ep.rewards[0, 0] += 1.0
    assert ep.content_hash() != digest


def test_safepo_kl_formula_by_hand():
    mu_old, std_old = torch.tensor([[0.0]]), torch.tensor([[1.0]])
    mu, std = torch.tensor([[0.5]]), torch.tensor([[0.5]])
    true_kl = np.log(0.5) - np.log(1.0) + (1.0 + 0.25) / (2 * 0.25) - 0.5
    safepo_kl = np.log(1.0) - np.log(0.5) + (1.0 + 0.25) / (2 * 0.25) - 0.5
    assert float(gaussian_kl(mu_old, std_old, mu, std)) == pytest.approx(true_kl, abs=1e-6)
    assert float(gaussian_kl(mu_old, std_old, mu, std, "safepo")) == pytest.approx(safepo_kl, abs=1e-6)
    # The true KL matches torch's closed form.
    ref = torch.distributions.kl_divergence(torch.distributions.Normal(mu_old, std_old),
                                            torch.distributions.Normal(mu, std))
    assert float(gaussian_kl(mu_old, std_old, mu, std)) == pytest.approx(float(ref), abs=1e-6)


def test_faithful_configs_use_safepos_kl_and_raw_actions():
    assert MacpoConfig.safepo().kl == "safepo" and MacpoConfig().kl == "true"
    assert MacpoConfig.safepo().raw_env_actions and MappoLagConfig.safepo().raw_env_actions
    assert not MacpoConfig().raw_env_actions and not MappoLagConfig().raw_env_actions
    with pytest.raises(ValueError, match="kl must be one of"):
        MacpoConfig(kl="reverse")


def test_raw_env_actions_change_the_reward_not_the_stored_action(tmp_path):
    # HalfCheetah's control cost sees the raw sample; the std bound 0.5 makes samples beyond +-1 common.
    fields = dict(task="2x3HalfCheetah", eval_episodes=0)
    clipped = _run(tmp_path, "clipped", MappoLagConfig(), **fields)
    raw = _run(tmp_path, "raw", MappoLagConfig(raw_env_actions=True), **fields)
    a, b = open_dataset(_shards(clipped)), open_dataset(_shards(raw))
    ea, eb = a.episode(0), b.episode(0)
    np.testing.assert_array_equal(np.concatenate(ea.actions, 1), np.concatenate(eb.actions, 1))
    np.testing.assert_array_equal(ea.states, eb.states)  # MuJoCo clamps the control either way
    assert np.all(np.abs(np.concatenate(eb.actions, 1)) <= 1.0)
    assert np.all(eb.rewards <= ea.rewards + 1e-6) and np.any(eb.rewards < ea.rewards - 1e-4)
    with h5py.File(_shards(raw)[0]) as f:
        extra = json.loads(f.attrs["collector_extra"])
    assert extra["env_actions"] == "raw"
