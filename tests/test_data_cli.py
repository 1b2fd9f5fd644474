"""``mosdb filter / info / verify / plot / export`` through click's CliRunner."""

from __future__ import annotations

import json

import h5py
import numpy as np
import pytest
from click.testing import CliRunner

from mosdb.cli.main import cli
from mosdb.data import build_demo_shard, open_dataset


@pytest.fixture(scope="module")
def demo(tmp_path_factory):
    root = tmp_path_factory.mktemp("cli")
    return [build_demo_shard(root / f"demo{k}.h5", episodes=12, seed=k, max_steps=40) for k in range(2)]


def run(*args):
    result = CliRunner().invoke(cli, [str(a) for a in args])
    return result


@pytest.mark.parametrize("command", ["filter", "info", "verify", "plot", "export"])
def test_help(command):
    result = run(command, "--help")
    assert result.exit_code == 0 and "Usage" in result.output


def test_info_json(demo):
    result = run("info", demo[0], "--json")
    assert result.exit_code == 0, result.output
    record = json.loads(result.output)
    for key in ("task", "format_version", "episodes", "steps", "return", "cost", "cost_limit", "collector_algo"):
        assert key in record
    assert record["task"] == "2x1Swimmer" and record["episodes"] == 12 and record["steps"] == 480
    assert set(record["return"]) >= {"min", "max", "mean", "std"}
    assert record["cost_limit"] == 25.0 and record["collector"]["algo"] == "demo"
    text = run("info", demo[0])
    assert text.exit_code == 0 and "2x1Swimmer" in text.output and "episodes    12" in text.output


def test_verify(demo, tmp_path):
    assert run("verify", *demo).exit_code == 0
    bad = tmp_path / "bad.h5"
    bad.write_bytes(b"garbage")
    result = run("verify", demo[0], bad)
    assert result.exit_code == 1
    assert "FAIL" in result.output and str(bad) in result.output and "Traceback" not in result.output
    records = json.loads(run("verify", demo[0], bad, "--json").output)
    assert [r["ok"] for r in records] == [True, False]


def test_info_on_a_bad_file_is_one_line(tmp_path):
    bad = tmp_path / "bad.h5"
    bad.write_bytes(b"garbage")
    result = run("info", bad)
    assert result.exit_code == 1 and "Error:" in result.output and str(bad) in result.output
    assert result.exception is None or isinstance(result.exception, SystemExit)


def test_filter_then_info(demo, tmp_path):
    out = tmp_path / "curated.h5"
    result = run("filter", *demo, "--out", out, "--cost-bins", 3, "--reward-bins", 3, "--max-per-bin", 3,
                 "--min-per-bin", 0, "--seed", 1)
    assert result.exit_code == 0, result.output
    assert "kept" in result.output and out.exists()
    assert run("verify", out).exit_code == 0
    record = json.loads(run("info", out, "--json").output)
    assert record["provenance"]["filter"]["seed"] == 1 and len(record["provenance"]["sources"]) == 2
    again = run("filter", *demo, "--out", out)
    assert again.exit_code != 0 and "--force" in again.output
    report = json.loads(run("filter", *demo, "--out", out, "--force", "--json", "--cost-bins", 3,
                            "--reward-bins", 3, "--max-per-bin", 3, "--min-per-bin", 0, "--seed", 1).output)
    assert report["num_kept"] == record["episodes"]


def test_plot(demo, tmp_path):
    out = tmp_path / "scatter.png"
    result = run("plot", demo[0], "--out", out)
    assert result.exit_code == 0, result.output
    assert out.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


def test_export_dsrl(demo, tmp_path):
    out = tmp_path / "flat.hdf5"
    result = run("export", demo[0], "--format", "dsrl", "--obs", "state", "--out", out)
    assert result.exit_code == 0, result.output
    view = open_dataset(demo[0]).centralized()
    with h5py.File(out) as f:
        # What DSRL's loader does: read every top-level dataset, split at terminals | timeouts.
        data = {key: f[key][()] for key in f}
    assert sorted(data) == sorted(["observations", "next_observations", "actions", "rewards", "costs",
                                   "terminals", "timeouts"])
    np.testing.assert_array_equal(data["observations"], view.observations)
    assert data["observations"].dtype == np.float32 and data["actions"].shape == (480, 2)
    ends = np.flatnonzero(data["terminals"] | data["timeouts"])
    np.testing.assert_array_equal(ends + 1, np.cumsum(view.episode_lengths))
    np.testing.assert_allclose(np.add.reduceat(data["rewards"], view.episode_starts), view.episode_returns,
                               rtol=1e-5)


def test_export_dsrl_defaults_to_the_baselines_joint_observation(demo, tmp_path):
    from mosdb.envs.observation import joint_observation

    out = tmp_path / "joint.hdf5"
    assert run("export", demo[0], "--out", out).exit_code == 0
    view = open_dataset(demo[0]).centralized()
    with h5py.File(out) as f:
        assert f["observations"].shape == (480, 20) and f.attrs["observations"] == "joint"
        np.testing.assert_array_equal(f["observations"][()], joint_observation(view.observations, 2))


def test_plot_colours_by_source_run(tmp_path):
    from mosdb.data import build_demo_shard, open_dataset
    from mosdb.data.summary import episode_sources

    shards = []
    for run, seed in (("mappo-lag-25", 0), ("mappo-lag-5", 1)):
        folder = tmp_path / run / "seed0" / "shards"
        folder.mkdir(parents=True)
        shards.append(build_demo_shard(folder / "it000001-000001.h5", episodes=4, seed=seed, max_steps=20))
    pooled = open_dataset(shards)
    assert episode_sources(pooled) == ["mappo-lag-25/seed0"] * 4 + ["mappo-lag-5/seed0"] * 4
    curated = tmp_path / "curated.h5"
    assert CliRunner().invoke(cli, ["filter", *map(str, shards), "--out", str(curated), "--min-per-bin", "0"]).exit_code == 0
    labels = episode_sources(open_dataset(curated))
    assert set(labels) <= {"mappo-lag-25/seed0", "mappo-lag-5/seed0"} and len(labels) == len(open_dataset(curated))
    result = CliRunner().invoke(cli, ["plot", str(curated), "--out", str(tmp_path / "s.png"), "--color-by", "source"])
    assert result.exit_code == 0 and (tmp_path / "s.png").read_bytes()[:4] == b"\x89PNG"


def test_info_over_pooled_shards_names_every_limit_and_collector(tmp_path):
    import h5py

    from mosdb.data import build_demo_shard

    a = build_demo_shard(tmp_path / "a.h5", episodes=3, seed=0, max_steps=20)
    b = build_demo_shard(tmp_path / "b.h5", episodes=3, seed=1, max_steps=20)
    with h5py.File(b, "r+") as f:
        f.attrs["cost_limit"], f.attrs["seed"], f.attrs["collector_algo"] = 5.0, 7, "macpo"
    record = json.loads(CliRunner().invoke(cli, ["info", str(a), str(b), "--json"]).output)
    assert record["source_cost_limits"] == [5.0, 25.0] and record["cost_limit"] == 25.0
    assert record["collector_algo"] == "demo+macpo" and record["collector_seed"] == [0, 7]
    text = CliRunner().invoke(cli, ["info", str(a), str(b)]).output
    assert "the largest of 5, 25" in text and "seeds 0, 7" in text
