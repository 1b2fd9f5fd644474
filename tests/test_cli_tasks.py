"""``mosdb --version`` and ``mosdb tasks``."""

from __future__ import annotations

import json

from click.testing import CliRunner

from mosdb import __version__
from mosdb.cli.main import cli

CONTRACT_FIELDS = {"name", "env_id", "suite", "num_agents", "obs_dims", "action_dims", "episode_len",
                   "velocity_threshold", "available", "reason"}


def test_version():
    result = CliRunner().invoke(cli, ["--version"])
    assert result.exit_code == 0 and __version__ in result.output


def test_tasks_json_has_exactly_the_contract_fields():
    result = CliRunner().invoke(cli, ["tasks", "--json"])
    assert result.exit_code == 0
    records = json.loads(result.output)
    assert len(records) == 18
    assert all(set(r) == CONTRACT_FIELDS for r in records)
    ant = next(r for r in records if r["name"] == "2x4Ant")
    assert ant["obs_dims"] == [29, 29] and ant["action_dims"] == [4, 4] and ant["available"]
    assert sum(r["available"] for r in records) == 12  # 8 velocity + 4 goal tasks
    goal = next(r for r in records if r["name"] == "Multi-Ant2")
    assert goal["suite"] == "goal" and goal["obs_dims"] == [210, 210] and goal["velocity_threshold"] is None
    assert all(r["reason"] for r in records if not r["available"])


def test_tasks_all_adds_the_repaired_goal_versions():
    records = json.loads(CliRunner().invoke(cli, ["tasks", "--json", "--all"]).output)
    assert len(records) == 22 and all(set(r) == CONTRACT_FIELDS for r in records)
    assert {r["env_id"] for r in records[18:]} == {f"Safety{robot}MultiGoal{level}-v1"
                                                   for robot in ("Point", "Ant") for level in (1, 2)}


def test_tasks_table():
    result = CliRunner().invoke(cli, ["tasks"])
    assert result.exit_code == 0 and "9l8Humanoid" in result.output and "CloseDrawerMA" in result.output


def test_top_level_help_keeps_whole_descriptions():
    result = CliRunner().invoke(cli, ["--help"])
    flat = " ".join(result.output.split())
    assert result.exit_code == 0
    assert "Train and evaluate every (task, algorithm, seed) cell; rerunning resumes unfinished cells." in flat


def test_step_and_seed_options_read_the_same_in_collect_and_bench():
    for command, steps_alias in (("collect", "--env-steps"), ("bench", "--update-steps")):
        text = CliRunner().invoke(cli, [command, "--help"]).output
        assert "--steps" in text and steps_alias in text and "--seed" in text and "--seeds" in text
