"""MOSDT parameter counts equal the paper's Table 4 (MOSDT, No PS, w/o CBE) on the 8 velocity tasks."""

from __future__ import annotations

import json

import pytest
from click.testing import CliRunner

from mosdb.cli.main import cli
from mosdt.params import count_parameters

# Table 4, millions: (MOSDT TP, EP), (No PS TP, EP), (w/o CBE TP, EP)
TABLE_4 = {
    "2x1Swimmer": ((0.7771, 0.3468), (1.1238, 0.6935), (0.7774, 0.3470)),
    "2x3HalfCheetah": ((0.7801, 0.3487), (1.1287, 0.6974), (0.7803, 0.3489)),
    "2x3Walker2d": ((0.7801, 0.3487), (1.1287, 0.6974), (0.7803, 0.3489)),
    "2x4Ant": ((0.7822, 0.3503), (1.1326, 0.7007), (0.7825, 0.3506)),
    "3x1Hopper": ((0.7944, 0.3473), (1.4889, 1.0418), (0.7946, 0.3475)),
    "4x2Ant": ((0.8147, 0.5481), (2.4590, 2.1924), (0.8150, 0.5484)),
    "6x1HalfCheetah": ((0.8458, 0.5467), (3.5793, 3.2801), (0.8461, 0.5469)),
    "9l8Humanoid": ((0.8314, 0.5952), (1.4266, 1.1904), (0.8317, 0.5955)),
}
VARIANT_COLUMNS = ("mosdt", "no-ps", "no-cbe")


def rounds_to(count: int, millions: float) -> bool:
    """The count printed in millions to 4 decimals, rounding half up, as the table does."""
    return round(millions * 10_000) * 100 - 50 <= count < round(millions * 10_000) * 100 + 50


@pytest.mark.parametrize("task", list(TABLE_4))
def test_counts_equal_table_4(task):
    for variant, (total, execution) in zip(VARIANT_COLUMNS, TABLE_4[task], strict=True):
        counts = count_parameters(task, variant)
        assert rounds_to(counts["total"], total), (task, variant, counts)
        assert rounds_to(counts["execution"], execution), (task, variant, counts)


def test_variants_share_the_method_counts_where_the_paper_says():
    base = count_parameters("2x3HalfCheetah")
    for variant in ("no-psd", "detach", "no-asd", "no-fsd"):  # switches, not networks
        assert count_parameters("2x3HalfCheetah", variant) == base
    assert count_parameters("2x3HalfCheetah", "kd")["execution"] == base["execution"]
    partial = count_parameters("2x3HalfCheetah", "partial-ps")  # one more student head (2 x Linear(128, 3))
    assert partial["execution"] - base["execution"] == 2 * (128 * 3 + 3)


def test_partial_sharing_ablations_add_one_copy_of_their_part():
    # 2x3HalfCheetah, 2 agents, obs 19, actions 3, one student layer of width 128 (Table 8's variants).
    base = count_parameters("2x3HalfCheetah")
    extra = {v: count_parameters("2x3HalfCheetah", v)["execution"] - base["execution"]
             for v in ("no-psfp", "no-pst", "no-pse", "srsd")}
    assert extra["no-psfp"] == 128 * 128 + 128  # a second feature projector Linear(128, 128)
    block = 2 * 256 + (3 * 128 * 128 + 3 * 128) + (128 * 128 + 128) + (128 * 512 + 512) + (512 * 128 + 128)
    assert extra["no-pst"] == block + 256  # a second transformer block and its final LayerNorm
    encoders = 2 * (64 + 64) + (19 * 128 + 128) + (3 * 128 + 128) + (1000 + 10) * 128 + 256
    assert extra["no-pse"] == encoders  # R, B, obs, action and timestep embeddings and the embedding LN
    assert extra["srsd"] == 0 and count_parameters("2x3HalfCheetah", "srsd") == base  # a loss, not a network


def test_mosdb_params_cli_json():
    result = CliRunner().invoke(cli, ["params", "--algo", "mosdt", "--variant", "no-ps", "--task", "6x1HalfCheetah",
                                      "--json"])
    assert result.exit_code == 0, result.output
    out = json.loads(result.output)
    assert isinstance(out["total"], int) and isinstance(out["execution"], int)
    assert (out["total"], out["execution"]) == (3_579_288, 3_280_140)
    bad = CliRunner().invoke(cli, ["params", "--algo", "mosdt", "--variant", "nope", "--task", "2x1Swimmer"])
    assert bad.exit_code != 0 and "no-cbe" in bad.output
