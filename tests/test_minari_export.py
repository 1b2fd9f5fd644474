"""``mosdb export --format minari``: a Minari dataset that Minari itself loads, with the same episodes."""

from __future__ import annotations

import numpy as np
import pytest
from click.testing import CliRunner

from mosdb.cli.main import cli
from mosdb.data import build_demo_shard, open_dataset
from mosdb.envs.observation import joint_observation

minari = pytest.importorskip("minari", reason="Minari export needs the minari extra (installed with '.[dev]')")


@pytest.fixture(scope="module")
def shard(tmp_path_factory):
    return build_demo_shard(tmp_path_factory.mktemp("data") / "swimmer.h5", task="2x1Swimmer", episodes=3, seed=0,
                            max_steps=40)


def test_round_trip_through_minari(shard, tmp_path, monkeypatch):
    root = tmp_path / "minari"
    result = CliRunner().invoke(cli, ["export", str(shard), "--format", "minari", "--out", str(root),
                                      "--id", "mosdb/2x1Swimmer/demo-25-v0"])
    assert result.exit_code == 0, result.output
    monkeypatch.setenv("MINARI_DATASETS_PATH", str(root))
    loaded = minari.load_dataset("mosdb/2x1Swimmer/demo-25-v0")
    ds = open_dataset(shard)
    view = ds.centralized()
    assert loaded.total_episodes == len(ds) and loaded.total_steps == ds.num_steps
    for k, episode in enumerate(loaded.iterate_episodes()):
        start, length = int(view.episode_starts[k]), int(view.episode_lengths[k])
        states = np.concatenate([view.observations[start:start + length],
                                 view.next_observations[start + length - 1:start + length]])
        np.testing.assert_allclose(episode.observations, joint_observation(states, 2), rtol=1e-6)
        np.testing.assert_allclose(episode.actions, view.actions[start:start + length], rtol=1e-6)
        np.testing.assert_allclose(episode.rewards, view.rewards[start:start + length], rtol=1e-6)
        np.testing.assert_allclose(episode.infos["cost"][1:], view.costs[start:start + length])
        assert episode.truncations[-1] == view.timeouts[start + length - 1]
    assert type(loaded.recover_environment().unwrapped).__name__ == "JointSafeEnv"
    again = CliRunner().invoke(cli, ["export", str(shard), "--format", "minari", "--out", str(root),
                                     "--id", "mosdb/2x1Swimmer/demo-25-v0"])
    assert again.exit_code != 0 and "already there" in again.output
    assert not list(root.glob(".partial-*"))  # nothing half-written left behind
