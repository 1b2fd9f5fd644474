"""Write real task episodes into a shard and read them back through every path of the reader."""

from __future__ import annotations

import h5py
import numpy as np
import pytest

from mosdb.data import (
    CollectorInfo,
    Episode,
    ShardError,
    ShardWriter,
    open_dataset,
    team_signal,
    validate_shard,
)
from mosdb.envs import actor_observations, get_task, make_vector_env


def collect(task: str, num_episodes: int, seed: int, num_envs: int = 2) -> tuple[list[Episode], list[np.ndarray]]:
    """Random-action episodes from the vector env, with the actor observations the env handed out."""
    env = make_vector_env(task, num_envs, seed=seed)
    rng = np.random.default_rng(seed)
    obs, info = env.reset()
    n = env.spec.num_agents
    buf = [{"states": [info["states"][j]], "local": [[x[j] for x in info["local_observations"]]],
            "obs": [obs[j]], "actions": [], "r": [], "c": [], "v": [], "term": [], "trunc": [],
            "seed": int(info["reset_seeds"][j])} for j in range(num_envs)]
    episodes, env_obs = [], []
    while len(episodes) < num_episodes:
        actions = rng.uniform(env.action_low, env.action_high, size=(num_envs, n, env.max_action_dim))
        step = env.step(actions)
        for j, b in enumerate(buf):
            b["states"].append(step.final_states[j])
            b["local"].append([x[j] for x in step.final_local_observations])
            # Where the copy did not reset, this is the observation the env itself handed out.
            b["obs"].append(actor_observations(step.final_states[j], n) if step.done[j] else step.observations[j])
            b["actions"].append(actions[j])
            b["r"].append(step.rewards[j]), b["c"].append(step.costs[j]), b["v"].append(step.velocities[j])
            b["term"].append(step.terminated[j]), b["trunc"].append(step.truncated[j])
            if step.done[j]:
                acts = np.asarray(b["actions"], dtype=np.float32)
                episodes.append(Episode(
                    states=np.asarray(b["states"]), local_observations=[np.asarray([row[i] for row in b["local"]])
                                                                       for i in range(n)],
                    actions=[acts[:, i, :d] for i, d in enumerate(env.action_dims)],
                    rewards=np.asarray(b["r"]), costs=np.asarray(b["c"]), velocities=np.asarray(b["v"]),
                    terminated=np.asarray(b["term"]), truncated=np.asarray(b["trunc"]), reset_seed=b["seed"],
                    iteration=len(episodes), snapshot_id=7, deterministic=False))
                env_obs.append(np.asarray(b["obs"]))
                buf[j] = {"states": [step.states[j]], "local": [[x[j] for x in step.local_observations]],
                          "obs": [step.observations[j]], "actions": [], "r": [], "c": [], "v": [], "term": [],
                          "trunc": [], "seed": int(step.reset_seeds[j])}
    env.close()
    return episodes[:num_episodes], env_obs[:num_episodes]


@pytest.fixture(scope="module")
def hopper(tmp_path_factory):
    # Random actions make Hopper fall within tens of steps: real, terminated, short episodes.
    episodes, env_obs = collect("3x1Hopper", 5, seed=3)
    path = tmp_path_factory.mktemp("shards") / "hopper.h5"
    with ShardWriter(path, get_task("3x1Hopper"), CollectorInfo("random", 25.0, 3, {"note": "test"})) as w:
        for ep in episodes:
            w.add(ep)
    return path, episodes, env_obs


def test_round_trip_is_exact(hopper):
    path, episodes, _ = hopper
    assert not path.with_name(path.name + ".tmp").exists()
    summary = validate_shard(path)
    assert summary.num_episodes == 5 and summary.num_steps == sum(ep.length for ep in episodes)
    ds = open_dataset(path)
    assert len(ds) == 5 and ds.spec.name == "3x1Hopper"
    for ep, back in zip(episodes, ds.episodes(), strict=True):
        np.testing.assert_array_equal(back.states, ep.states.astype(np.float32))
        for a, b in zip(ep.local_observations, back.local_observations, strict=True):
            np.testing.assert_array_equal(b, a.astype(np.float32))
        for a, b in zip(ep.actions, back.actions, strict=True):
            np.testing.assert_array_equal(b, a)
        for key in ("rewards", "costs", "velocities", "terminated", "truncated"):
            np.testing.assert_array_equal(getattr(back, key), getattr(ep, key))
        assert (back.reset_seed, back.iteration, back.snapshot_id) == (ep.reset_seed, ep.iteration, 7)
    assert all(ep.terminated[-1] for ep in episodes)  # Hopper fell: terminated, not truncated
    np.testing.assert_allclose(ds.episode_returns(), [ep.rewards[:, 0].sum() for ep in episodes], rtol=1e-6)
    np.testing.assert_allclose(ds.episode_cost_returns(), [ep.costs[:, 0].sum() for ep in episodes])
    np.testing.assert_array_equal(ds.episode(-1).states, episodes[-1].states)


def test_metadata(hopper):
    path, _, _ = hopper
    meta = open_dataset(path).metadata
    assert meta["format_name"] == "mosdb-shard" and meta["format_version"] == 1
    assert (meta["task"], meta["collector_algo"], meta["cost_limit"], meta["seed"]) == ("3x1Hopper", "random", 25.0, 3)
    assert meta["agent_names"] == ["agent_0", "agent_1", "agent_2"] and meta["action_dims"] == [1, 1, 1]
    assert meta["collector_extra"] == {"note": "test"} and "h5py" in meta["library_versions"]
    assert meta["num_episodes"] == 5 and meta["team_signal"] == "shared"
    with h5py.File(path) as f:  # chunked and compressed on disk
        dset = f["episodes/000000/states"]
        assert dset.chunks is not None and dset.compression == "gzip"


def test_per_agent_view_matches_environment(hopper):
    path, episodes, env_obs = hopper
    view = open_dataset(path).per_agent()
    steps = np.concatenate([o[:-1] for o in env_obs])  # what the env handed the policy before each step
    nexts = np.concatenate([o[1:] for o in env_obs])
    np.testing.assert_array_equal(view.observations, steps)
    np.testing.assert_array_equal(view.next_observations, nexts)
    assert view.actions.shape == (view.num_steps, 3, 1) and view.action_mask.all()
    np.testing.assert_array_equal(view.rewards, np.concatenate([ep.rewards for ep in episodes]))
    local = open_dataset(path).per_agent("local")
    dims = [x.shape[1] for x in episodes[0].local_observations]
    assert local.observations.shape == (view.num_steps, 3, max(dims))
    assert local.observation_mask.sum(axis=1).tolist() == dims
    np.testing.assert_array_equal(local.observations[: episodes[0].length, 1, : dims[1]],
                                  episodes[0].local_observations[1][:-1])


def test_centralized_view(hopper):
    path, episodes, _ = hopper
    view = open_dataset(path).centralized()
    N = sum(ep.length for ep in episodes)
    assert view.observations.shape == (N, 11) and view.actions.shape == (N, 3)
    np.testing.assert_array_equal(view.observations, np.concatenate([ep.states[:-1] for ep in episodes]))
    np.testing.assert_array_equal(view.next_observations, np.concatenate([ep.states[1:] for ep in episodes]))
    np.testing.assert_array_equal(view.actions, np.concatenate([np.concatenate(ep.actions, 1) for ep in episodes]))
    np.testing.assert_array_equal(view.rewards, np.concatenate([ep.rewards[:, 0] for ep in episodes]))
    np.testing.assert_array_equal(view.terminals, np.concatenate([ep.terminated for ep in episodes]))
    np.testing.assert_array_equal(view.episode_lengths, [ep.length for ep in episodes])
    assert view.episode_starts[1] == episodes[0].length
    dsrl = view.to_dsrl()
    assert sorted(dsrl) == sorted(["observations", "next_observations", "actions", "rewards", "costs",
                                   "terminals", "timeouts"])


def test_many_shards_as_one(hopper, tmp_path):
    path, episodes, _ = hopper
    second = tmp_path / "second.h5"
    with ShardWriter(second, get_task("3x1Hopper"), CollectorInfo("random", 15.0, 4)) as w:
        w.add(episodes[0])
    ds = open_dataset([path, second])
    assert len(ds) == 6 and ds.num_steps == sum(ep.length for ep in episodes) + episodes[0].length
    assert ds.table.shard.tolist() == [0] * 5 + [1]
    np.testing.assert_array_equal(ds.episode(5).states, episodes[0].states)
    assert ds.centralized().num_steps == ds.num_steps
    other = tmp_path / "swimmer.h5"
    from mosdb.data import build_demo_shard

    build_demo_shard(other, episodes=1, max_steps=5)
    with pytest.raises(ShardError, match="differ in task"):
        open_dataset([path, other])


def test_team_signal_rule():
    values = np.array([[1.0, 1.0], [0.0, 0.0], [2.0, 3.0]])
    np.testing.assert_array_equal(team_signal(values, "shared"), [1.0, 0.0, 2.0])
    np.testing.assert_array_equal(team_signal(values, "sum"), [2.0, 0.0, 5.0])
    with pytest.raises(ValueError):
        team_signal(values, "mean")


def test_writer_rejects_wrong_shapes(tmp_path, hopper):
    _, episodes, _ = hopper
    bad = episodes[0]
    bad = Episode(**{**bad.__dict__, "actions": bad.actions[:2]})
    with pytest.raises(ShardError, match="agents"):
        with ShardWriter(tmp_path / "bad.h5", get_task("3x1Hopper"), CollectorInfo("x", 1.0, 0)) as w:
            w.add(bad)
    assert list(tmp_path.iterdir()) == []  # the failed write left nothing behind


def test_demo_shard_is_deterministic(tmp_path):
    from mosdb.data import build_demo_shard

    a = open_dataset(build_demo_shard(tmp_path / "a.h5", episodes=3, seed=5, max_steps=20))
    b = open_dataset(build_demo_shard(tmp_path / "b.h5", episodes=3, seed=5, max_steps=20))
    np.testing.assert_array_equal(a.episode_returns(), b.episode_returns())
    np.testing.assert_array_equal(a.centralized().observations, b.centralized().observations)
    assert all(ep.truncated[-1] for ep in a.episodes())
