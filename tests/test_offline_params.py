"""``mosdb params``: every algorithm answers with integer total/execution; CDT equals the paper's Table 4."""

from __future__ import annotations

import json

import pytest
from click.testing import CliRunner

from mosdb.cli.main import cli
from mosdb.offline.params import BASELINES, PARAM_COUNTERS, count_params, register_params

TABLE_4_CDT = {  # millions, (TP, EP)
    "2x1Swimmer": (0.7315, 0.7287), "2x3HalfCheetah": (0.7377, 0.7326), "2x3Walker2d": (0.7377, 0.7326),
    "2x4Ant": (0.7436, 0.7359), "3x1Hopper": (0.7376, 0.7319), "4x2Ant": (0.7606, 0.7443),
    "6x1HalfCheetah": (0.7634, 0.7454), "9l8Humanoid": (0.9265, 0.8287),
}


def _params(*args):
    result = CliRunner().invoke(cli, ["params", *args])
    assert result.exit_code == 0, result.output
    return result.output


@pytest.mark.parametrize("task", sorted(TABLE_4_CDT))
def test_cdt_json_equals_table_4(task):
    out = json.loads(_params("--algo", "cdt", "--task", task, "--json"))
    assert isinstance(out["total"], int) and isinstance(out["execution"], int)
    assert (round(out["total"] / 1e6, 4), round(out["execution"] / 1e6, 4)) == TABLE_4_CDT[task]


def test_swimmer_prefixes_from_design():
    out = json.loads(_params("--algo", "cdt", "--task", "Safety2x1SwimmerVelocity-v0", "--json"))
    assert str(out["total"]).startswith("7315") and str(out["execution"]).startswith("7287")
    assert out["task"] == "2x1Swimmer"


@pytest.mark.parametrize("algo", BASELINES)
def test_every_baseline_answers(algo):
    out = json.loads(_params("--algo", algo, "--task", "2x3HalfCheetah", "--json"))
    assert set(out) == {"algo", "task", "total", "execution"}
    assert 0 < out["execution"] <= out["total"]
    assert "total" in _params("--algo", algo, "--task", "2x3HalfCheetah")


def test_unknown_task_and_algorithm():
    result = CliRunner().invoke(cli, ["params", "--algo", "cdt", "--task", "3x4Ant"])
    assert result.exit_code != 0 and "valid tasks are" in result.output
    result = CliRunner().invoke(cli, ["params", "--algo", "nope", "--task", "2x1Swimmer"])
    assert result.exit_code != 0


def test_registry_is_open(monkeypatch):
    monkeypatch.setitem(PARAM_COUNTERS, "dummy", "")
    register_params("dummy", "baselines.params")
    with pytest.raises(ValueError, match="unknown baseline"):  # baselines.params does not know "dummy"
        count_params("dummy", "2x1Swimmer")
    assert PARAM_COUNTERS["mosdt"] == "mosdt.params"
