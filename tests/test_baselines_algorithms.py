"""Every baseline on a small real shard: a few hundred steps lower its losses, checkpoints reload to the
same actions, and the policy acts with the right shapes in a vector env."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from baselines.registry import ALGORITHMS, get_algorithm, make_config, train
from mosdb.data import build_demo_shard, open_dataset
from mosdb.envs import get_task, make_vector_env
from mosdb.offline import load_algorithm

TASK = "2x1Swimmer"
SMALL = [32, 32]
# Tiny networks (the defaults are OSRL's); CDT with a short warm-up so 200 steps show learning.
TINY = {
    "bc-all": {"a_hidden_sizes": SMALL},
    "bc-safe": {"a_hidden_sizes": SMALL},
    "bcq-lag": {"a_hidden_sizes": SMALL, "c_hidden_sizes": SMALL, "vae_hidden_size": 32},
    "bear-lag": {"a_hidden_sizes": SMALL, "c_hidden_sizes": SMALL, "vae_hidden_size": 32},
    "cpq": {"a_hidden_sizes": SMALL, "c_hidden_sizes": SMALL, "vae_hidden_size": 32},
    "coptidice": {"a_hidden_sizes": SMALL, "c_hidden_sizes": SMALL},
    "cdt": {"embedding_dim": 32, "num_layers": 1, "num_heads": 2, "lr_warmup_steps": 10, "learning_rate": 1e-3},
}
# The losses that must fall: (name, steps).
FALLING = {
    "bc-all": (["actor_loss"], 300), "bc-safe": (["actor_loss"], 300),
    "bcq-lag": (["vae_loss", "critic_loss"], 300), "bear-lag": (["vae_loss", "critic_loss", "mmd_loss"], 300),
    "cpq": (["vae_loss", "critic_loss"], 300), "coptidice": (["actor_loss", "td_error"], 300),
    "cdt": (["loss", "nll"], 200),
}


@pytest.fixture(autouse=True)
def _one_thread():
    # Tiny networks: one thread is fastest, and two threads on a busy 2-core machine spin-wait.
    threads = torch.get_num_threads()
    torch.set_num_threads(1)
    yield
    torch.set_num_threads(threads)


@pytest.fixture(scope="module")
def shard(tmp_path_factory):
    return build_demo_shard(tmp_path_factory.mktemp("data") / "swimmer.h5", task=TASK, episodes=12, seed=0)


def test_registry_names():
    assert list(ALGORITHMS) == ["bc-all", "bc-safe", "bcq-lag", "bear-lag", "cpq", "coptidice", "cdt"]
    assert set(TINY) == set(ALGORITHMS)


@pytest.mark.parametrize("name", list(ALGORITHMS))
def test_few_hundred_steps_lower_the_loss(shard, name):
    torch.manual_seed(0)
    algo = get_algorithm(name)(make_config(name, TINY[name]), get_task(TASK), open_dataset(shard))
    rng = np.random.default_rng(0)
    keys, steps = FALLING[name]
    history = [algo.update(algo.sample(rng)) for _ in range(steps)]
    for key in keys:
        first = np.mean([h[key] for h in history[:20]])
        last = np.mean([h[key] for h in history[-20:]])
        assert last < first, f"{name}: {key} went from {first:.4f} to {last:.4f}"
    assert all(np.isfinite(v) for h in history for v in h.values())


def test_bc_safe_trains_only_on_safe_trajectories(shard):
    ds = open_dataset(shard)
    algo = get_algorithm("bc-safe")(make_config("bc-safe", TINY["bc-safe"]), get_task(TASK), ds)
    view = algo.batches.view
    chosen = np.unique(view.step_episode[algo.batches.steps])
    np.testing.assert_array_equal(chosen, np.flatnonzero(ds.episode_cost_returns() <= 25.0))
    assert 0 < len(chosen) < len(ds)


def _actions(algo, states):
    policy = algo.policy()
    policy.reset(len(states))
    out = []
    for _ in range(3):  # several steps: sequence models see their own history
        out.append(policy.act(states))
        policy.observe(np.ones(len(states)), np.zeros(len(states)), np.zeros(len(states), dtype=bool))
    return np.stack(out)


@pytest.mark.parametrize("name", list(ALGORITHMS))
def test_checkpoint_round_trip_gives_the_same_actions(shard, tmp_path, name):
    states = np.random.default_rng(1).standard_normal((4, get_task(TASK).state_dim)).astype(np.float32)
    live = {}

    def callback(step, algo, checkpoint):
        live[step] = _actions(algo, states)

    result = train(name, shard, TASK, tmp_path, overrides=TINY[name], steps=15, checkpoint_every=10,
                   eval_every=15, callback=callback)
    assert result.checkpoint.name == "checkpoint_15.pt" and set(live) == {15}
    loaded = load_algorithm(get_algorithm(name), tmp_path)  # a fresh object, no dataset
    assert loaded.num_updates == 15
    np.testing.assert_array_equal(_actions(loaded, states), live[15])
    earlier = load_algorithm(get_algorithm(name), tmp_path, checkpoint=tmp_path / "checkpoint_10.pt")
    assert earlier.num_updates == 10


@pytest.mark.parametrize("name", list(ALGORITHMS))
def test_policy_acts_in_a_vector_env(name):
    spec = get_task("2x3Walker2d")
    algo = get_algorithm(name)(make_config(name, TINY[name]), spec)
    env = make_vector_env(spec.name, 3, seed=0, local_observations=False)
    policy = algo.policy()
    assert policy.view == "centralized"
    _, info = env.reset()
    states = info["states"]
    policy.reset(3)
    for _ in range(4):
        actions = policy.act(states)
        assert actions.shape == (3, sum(spec.action_dims)) and actions.dtype == np.float32
        assert np.all(np.abs(actions) <= 1.0)
        step = env.step(actions)
        policy.observe(step.rewards[:, 0], step.costs[:, 0], step.done)
        states = step.states
    env.close()
