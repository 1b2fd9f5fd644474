"""Bad input never lands silently: overwrite refusals, invalid inputs to the filter, NaN, duplicates."""

from __future__ import annotations

import h5py
import numpy as np
import pytest
from click.testing import CliRunner

from mosdb.cli.main import cli
from mosdb.data import ShardError, build_demo_shard, shard_problems
from mosdb.filter import filter_shards


@pytest.fixture
def shard(tmp_path):
    return build_demo_shard(tmp_path / "v.h5", episodes=6, seed=0, max_steps=20)


@pytest.mark.parametrize("command", ["export", "plot"])
def test_export_and_plot_never_overwrite_their_input(shard, command):
    before = shard.read_bytes()
    result = CliRunner().invoke(cli, [command, str(shard), "--out", str(shard)])
    assert result.exit_code == 1 and "input files" in result.output
    assert shard.read_bytes() == before


@pytest.mark.parametrize("command,suffix", [("export", ".h5"), ("plot", ".png")])
def test_export_and_plot_need_force_to_replace(shard, tmp_path, command, suffix):
    out = tmp_path / f"out{suffix}"
    out.write_bytes(b"keep me")
    result = CliRunner().invoke(cli, [command, str(shard), "--out", str(out)])
    assert result.exit_code == 1 and "--force" in result.output and out.read_bytes() == b"keep me"
    result = CliRunner().invoke(cli, [command, str(shard), "--out", str(out), "--force"])
    assert result.exit_code == 0, result.output
    assert out.read_bytes() != b"keep me"


@pytest.mark.parametrize("key", ["rewards", "costs", "states"])
def test_nan_is_a_validation_problem(shard, key):
    with h5py.File(shard, "r+") as f:
        data = f[f"episodes/000000/{key}"]
        values = data[()]
        values.flat[0] = np.nan
        data[...] = values
    assert any("NaN" in p for p in shard_problems(shard))


def test_filter_refuses_invalid_input_and_writes_nothing(shard, tmp_path):
    with h5py.File(shard, "r+") as f:
        f["episodes/000001/terminated"][0] = True  # a terminal flag mid-episode
    out = tmp_path / "curated.h5"
    with pytest.raises(ShardError, match="last step"):
        filter_shards([shard], out)
    assert not out.exists() and not list(tmp_path.glob("curated*"))


def test_filter_refuses_a_steering_return_attribute(shard, tmp_path):
    with h5py.File(shard, "r+") as f:
        f["episodes/000002"].attrs["return"] = 1e9
    with pytest.raises(ShardError, match="attribute return"):
        filter_shards([shard], tmp_path / "curated.h5")


def test_the_same_shard_twice_is_read_once(shard, tmp_path):
    result = filter_shards([shard, shard], tmp_path / "curated.h5")
    assert result.report.num_input == 6 and result.report.num_duplicates == 6
