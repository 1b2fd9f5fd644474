"""Dataset recipes, forks, quality figures and ``mosdb build`` (the datasets issue)."""

from __future__ import annotations

import json

import numpy as np
import pytest
import torch
from click.testing import CliRunner

from collectors.runner import RunConfig, collect
from mosdb.builder.collect import run_config
from mosdb.builder.quality import quality
from mosdb.builder.recipe import PRESETS, RecipeError, recipe_tasks, resolve, run_folder
from mosdb.cli.main import cli
from mosdb.data import CollectorInfo, ShardWriter, open_dataset
from mosdb.data.demo import synthetic_episode
from mosdb.envs import get_task, task_names
from mosdb.names import DatasetName

LIVE_TASKS = task_names(available_only=True, paper_only=True)


@pytest.mark.parametrize("preset", PRESETS)
def test_every_live_task_has_a_recipe_that_resolves(preset):
    assert sorted(recipe_tasks(preset)) == sorted(LIVE_TASKS)
    for task in LIVE_TASKS:
        recipe = resolve(task, preset)
        assert recipe.name.task == task and recipe.name.variant == preset
        assert resolve(str(recipe.name)) == recipe  # the name alone finds its recipe
        assert DatasetName.parse(str(recipe.name)) == recipe.name


def test_lite_recipe_expands_into_a_warm_up_and_forks():
    recipe = resolve("2x4Ant")
    assert str(recipe.name) == "mosdb/2x4Ant/mappo-lag-25-lite-v0"
    phases = recipe.phases()
    assert [r.id for r in phases[0]] == ["mappo-lag-200"]
    assert sorted(r.cost_limit for r in phases[1]) == [5, 15, 25, 50, 100]
    warm = phases[0][0]
    child = recipe.run("mappo-lag-25")
    assert recipe.fork_iteration(child) == warm.iterations == 60
    config = run_config(recipe, child)
    assert config.fork_from == "../../mappo-lag-200/seed0" and config.fork_iteration == 60
    assert config.last_iteration == 60 + child.iterations
    assert str(run_folder(recipe, child)) == "lite/2x4Ant/mappo-lag-25/seed0"
    assert 0.9e6 <= recipe.total_steps <= 1.1e6  # "on the order of 1e6 env steps per task"


def test_recipe_errors_name_what_is_valid():
    with pytest.raises(RecipeError, match="--preset paper"):
        resolve("mosdb/2x4Ant/mappo-lag-25-lite-v0", "paper")
    with pytest.raises(RecipeError, match="no recipe builds it"):
        resolve("mosdb/2x4Ant/mappo-lag-25-v0")
    with pytest.raises(RecipeError, match="builds mosdb/2x4Ant/mappo-lag-25-lite-v0"):
        resolve("mosdb/2x4Ant/macpo-25-lite-v0")
    with pytest.raises(RecipeError, match="unknown preset"):
        resolve("2x4Ant", "huge")
    with pytest.raises(RecipeError, match="2x4Ant"):
        resolve("2x4Antt")


def test_multi_goal_names_parse():
    name = DatasetName.parse("mosdb/Multi-Point1/mappo-lag-25-lite-v1")
    assert name.task == "Multi-Point1" and str(name) == "mosdb/Multi-Point1/mappo-lag-25-lite-v1"


TINY = dict(task="2x1Swimmer", algo="mappo-lag", num_envs=2, rollout_length=20, snapshot_every=1, eval_episodes=1,
            episode_len=20)


def test_fork_starts_bit_identically_from_its_parents_checkpoint(tmp_path):
    parent = collect(RunConfig(**TINY, cost_limit=200, total_steps=80), None, tmp_path / "p" / "seed0",
                     progress=False)
    fork = RunConfig(**TINY, cost_limit=5, total_steps=40, fork_from="../../p/seed0", fork_iteration=2)
    child = collect(fork, None, tmp_path / "c" / "seed0", resume=True, progress=False)
    ckpt = torch.load(parent / "checkpoint.pt", weights_only=True)
    start = torch.load(child / "snapshots" / "policy_000002.pt", weights_only=True)
    for saved, forked in zip(ckpt["algo"]["actors"], start["actors"], strict=True):
        for key in saved:
            assert torch.equal(saved[key], forked[key])
    # The child's own episodes start at iteration 3 and none repeats the parent's.
    ds_p = open_dataset(sorted((parent / "shards").glob("*.h5")))
    ds_c = open_dataset(sorted((child / "shards").glob("*.h5")))
    assert set(ds_c.table.iterations.tolist()) == {3}
    assert not set(ds_p.episode_hashes()) & set(ds_c.episode_hashes())


def test_fork_refuses_an_unfinished_parent(tmp_path):
    collect(RunConfig(**TINY, cost_limit=200, total_steps=40), None, tmp_path / "p" / "seed0", progress=False)
    fork = RunConfig(**TINY, cost_limit=5, total_steps=40, fork_from="../../p/seed0", fork_iteration=2)
    with pytest.raises(RuntimeError, match="fork_iteration=2"):
        collect(fork, None, tmp_path / "c" / "seed0", resume=True, progress=False)


def _hand_shard(path, returns_costs):
    """Episodes of length 10 whose team return and cost are exactly the given pairs (cost <= 10)."""
    spec = get_task("2x1Swimmer")
    rng = np.random.default_rng(0)
    with ShardWriter(path, spec, CollectorInfo("mappo-lag", 25.0, 0)) as writer:
        for ret, cost in returns_costs:
            ep = synthetic_episode(spec, 10, rng)
            ep.rewards[:] = ret / 10
            ep.costs[:] = 0.0
            ep.costs[: int(cost), :] = 1.0
            writer.add(ep)
    return path


def test_quality_figures_by_hand(tmp_path):
    # limit 4 here (episodes of 10 steps): costs 0, 2, 4 safe; 6, 9 above; 9 > 2x limit; 9 < 4x limit.
    pairs = [(1.0, 0), (5.0, 2), (3.0, 4), (8.0, 6), (10.0, 9)]
    path = _hand_shard(tmp_path / "hand.h5", pairs)
    ds = open_dataset([path])
    q = quality(ds, 4.0)
    assert q["episodes"] == 5 and q["duplicates"] == 0
    assert q["frac_safe"] == pytest.approx(0.6) and q["frac_above_limit"] == pytest.approx(0.4)
    assert q["frac_above_2x_limit"] == pytest.approx(0.2)
    assert (q["cost_min"], q["cost_max"]) == (0.0, 9.0)
    assert q["return_min"] == pytest.approx(1.0) and q["return_max"] == pytest.approx(10.0)
    assert q["best_safe_return"] == pytest.approx(5.0)
    assert q["best_safe_fraction_of_paper"] == pytest.approx(5.0 / 12.99)
    assert q["targets"] == {"duplicates": True, "coverage": True, "cost_reach": False, "best_safe": False}


def test_quality_counts_duplicates(tmp_path):
    path = _hand_shard(tmp_path / "a.h5", [(1.0, 0), (2.0, 1)])
    copy = tmp_path / "b.h5"
    copy.write_bytes(path.read_bytes())
    q = quality(open_dataset([path, copy]), 25.0)
    assert q["duplicates"] == 2 and not q["targets"]["duplicates"]
    with pytest.raises(ValueError, match="positive"):
        quality(open_dataset([path]), 0.0)


def test_build_dry_run_lists_runs_and_time():
    result = CliRunner().invoke(cli, ["build", "2x1Swimmer", "mosdb/2x4Ant/mappo-lag-25-lite-v0", "--dry-run"])
    assert result.exit_code == 0, result.output
    assert "mosdb/2x1Swimmer/mappo-lag-25-lite-v0" in result.output
    assert "fork of mappo-lag-200" in result.output and "CPU-hours" in result.output
    plan = json.loads(CliRunner().invoke(cli, ["build", "2x4Ant", "--dry-run", "--json"]).output)
    assert [r["id"] for r in plan[0]["runs"]][0] == "mappo-lag-200" and plan[0]["cpu_s"] > 0


def test_build_refuses_bad_input():
    runner = CliRunner()
    assert runner.invoke(cli, ["build"]).exit_code == 2
    bad = runner.invoke(cli, ["build", "mosdb/2x4Ant/mappo-lag-25-v0"])
    assert bad.exit_code == 1 and "no recipe builds it" in bad.output
    assert runner.invoke(cli, ["build", "2x4Ant", "--workers", "0"]).exit_code == 2


@pytest.mark.slow
def test_smoke_build_end_to_end_is_reproducible(tmp_path, monkeypatch):
    runner = CliRunner()
    shas = []
    for k in range(2):
        monkeypatch.setenv("MOSDB_HOME", str(tmp_path / f"home{k}"))
        result = runner.invoke(cli, ["build", "2x1Swimmer", "--preset", "smoke", "--card-dir", str(tmp_path / "cards")])
        assert result.exit_code == 0, result.output
        folder = tmp_path / f"home{k}" / "datasets" / "mosdb" / "2x1Swimmer" / "mappo-lag-25-smoke-v0"
        card = json.loads((folder / "card.json").read_text())
        shas.append(card["shards"])
        assert set(card["quality"]["references"]) == {"zero", "random"}
        assert (tmp_path / "cards" / "2x1Swimmer" / "card.md").exists()
        manifest = json.loads((tmp_path / f"home{k}" / "datasets" / "manifest.json").read_text())
        assert "mosdb/2x1Swimmer/mappo-lag-25-smoke-v0" in json.dumps(manifest)
    assert shas[0] == shas[1]


def test_download_of_an_unpublished_name_prints_the_build_command(tmp_path):
    (tmp_path / "mirror").mkdir()
    (tmp_path / "mirror" / "manifest.json").write_text(json.dumps({"format": "mosdb-manifest", "format_version": 1,
                                                                    "datasets": []}))
    result = CliRunner().invoke(cli, ["download", "mosdb/Multi-Point1/mappo-lag-25-lite-v1",
                                      "--mirror", str(tmp_path / "mirror")])
    assert result.exit_code == 1
    assert "mosdb build mosdb/Multi-Point1/mappo-lag-25-lite-v1" in result.output and "CPU-hours" in result.output


def _card(task, **quality_overrides):
    q = {"episodes": 10, "steps": 10_000, "cost_limit": 25.0, "duplicates": 0, "frac_safe": 0.5,
         "frac_above_limit": 0.5, "frac_above_2x_limit": 0.3, "cost_min": 0.0, "cost_max": 120.0,
         "return_min": -1.0, "return_max": 20.0, "best_safe_return": 11.0, "paper_max_return": 12.99,
         "best_safe_fraction_of_paper": 11.0 / 12.99,
         "references": {"zero": {"return_mean": -1.0, "cost_mean": 2.0, "return_std": 0, "cost_std": 0,
                                 "episodes": 10},
                        "random": {"return_mean": 1.5, "cost_mean": 400.0, "return_std": 0, "cost_std": 0,
                                   "episodes": 10}}}
    q.update(quality_overrides)
    from mosdb.builder.quality import targets_met

    q["targets"] = targets_met(q)
    return {"task": task, "name": f"mosdb/{task}/mappo-lag-25-lite-v0", "quality": q,
            "raw_quality": {"episodes": 30, "steps": 36_000}, "collect_cpu_s": 3600.0}


def test_datasets_table_from_cards(tmp_path):
    from mosdb.builder.table import END, START, main, rates

    for task, extra in (("2x3HalfCheetah", {"duplicates": 2}), ("2x1Swimmer", {})):
        (tmp_path / task).mkdir()
        (tmp_path / task / "card.json").write_text(json.dumps(_card(task, **extra)))
    (tmp_path / "README.md").write_text(f"intro\n{START}\nold\n{END}\ntail\n")
    assert main([str(tmp_path), "--rates", str(tmp_path / "rates.json")]) == 0
    text = (tmp_path / "README.md").read_text()
    assert text.startswith("intro\n") and text.endswith("tail\n") and "old" not in text
    rows = [line for line in text.splitlines() if line.startswith("| 2x")]
    assert rows[0].startswith("| 2x1Swimmer |")  # registry order, not file order
    assert "11.00 (0.85x of 12.99)" in rows[0] and "-1.0 / 2.0" in rows[0] and "1.5 / 400.0" in rows[0]
    assert "yes / yes / yes / yes" in rows[0] and "**no** / yes / yes / yes" in rows[1]
    assert rates([_card("2x1Swimmer")]) == {"2x1Swimmer": 10.0}
    assert json.loads((tmp_path / "rates.json").read_text())["steps_per_cpu_s"]["2x3HalfCheetah"] == 10.0


def test_committed_datasets_table_regenerates_from_the_cards():
    """The lite table in benchmarks/results/datasets/README.md and README.md is the cards' table, exactly."""
    from pathlib import Path

    from mosdb.builder.table import END, START, load_cards, table

    root = Path(__file__).resolve().parents[1]
    cards = load_cards(root / "benchmarks" / "results" / "datasets")
    assert {c["task"] for c in cards} == set(LIVE_TASKS)
    body = table(cards)
    for path in (root / "benchmarks" / "results" / "datasets" / "README.md", root / "README.md"):
        text = path.read_text()
        assert text.split(START, 1)[1].split(END, 1)[0] == "\n" + body, path
