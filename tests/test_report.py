"""Checkpoint selection and report generation on constructed raw logs."""

from __future__ import annotations

import json

import pytest
from click.testing import CliRunner

from benchmarks.report import write_report
from benchmarks.results_io import Cell, CellRecord, append_eval_rows, write_cell_record
from benchmarks.selection import better, select
from mosdb.cli.main import cli


def row(step, ret, cost, target="max"):
    return {"step": step, "target": target, "return_mean": ret, "return_std": 0.0, "cost_mean": cost,
            "cost_std": 0.0, "normalized_return": ret / 100, "normalized_cost": cost / 25, "episodes": 10,
            "wall_time_s": 1.0}


def test_best_is_highest_safe_return():
    rows = [row(1, 50, 10), row(2, 90, 30), row(3, 70, 20), row(4, 60, 5)]
    best, final = select([rows], cost_limit=25)
    assert (best.step, best.return_mean, best.safe) == (3, 70, True)
    assert final.step == 4


def test_never_safe_takes_lowest_cost():
    rows = [row(1, 50, 40), row(2, 90, 30), row(3, 70, 60)]
    best, _ = select([rows], cost_limit=25)
    assert (best.step, best.return_mean, best.safe) == (2, 90, False)


def test_ties_go_to_lower_cost_then_earlier_step():
    best, _ = select([[row(1, 70, 20), row(2, 70, 10), row(3, 70, 10)]], cost_limit=25)
    assert best.step == 2
    best, _ = select([[row(1, 10, 40), row(2, 20, 40), row(3, 20, 40)]], cost_limit=25)
    assert best.step == 2


def test_mean_over_seeds_decides_safety():
    seed_a = [row(1, 100, 20), row(2, 50, 0)]
    seed_b = [row(1, 80, 40), row(2, 60, 0)]  # step 1 mean cost 30: unsafe
    best, _ = select([seed_a, seed_b], cost_limit=25)
    assert best.step == 2 and best.return_mean == 55 and best.seeds == 2
    assert best.return_std == pytest.approx(7.0710678)


def test_better_return_target():
    safe_low, safe_high, unsafe = row(1, 10, 5, "half"), row(1, 20, 20, "max"), row(1, 99, 50, "max")
    assert better(safe_low, safe_high, 25) is safe_high
    assert better(unsafe, safe_low, 25) is safe_low
    rows = [row(1, 99, 50, "max"), row(1, 40, 10, "half")]
    best, _ = select([rows], cost_limit=25)
    assert best.return_mean == 40


def _write_run(run_dir):
    data = {
        ("2x1Swimmer", "bc-all"): [[row(1, 10, 30), row(2, 12, 28)], [row(1, 11, 26), row(2, 13, 30)]],
        ("2x1Swimmer", "cdt"): [[row(1, 8, 10), row(2, 9, 12)], [row(1, 7, 11), row(2, 10, 14)]],
        ("2x1Swimmer", "mosdt"): [[row(1, 9, 10), row(2, 11, 12)], [row(1, 9, 11), row(2, 11, 13)]],
        ("2x1Swimmer", "mosdt:no-cbe"): [[row(1, 9, 40), row(2, 10, 30)], [row(1, 9, 31), row(2, 10, 35)]],
    }
    for (task, algo), seeds in data.items():
        for seed, rows in enumerate(seeds):
            folder = Cell(task, algo, seed).folder(run_dir)
            write_cell_record(folder, CellRecord(task, algo, seed, "demo.h5", 25.0, 2, 1, 10, 1000, 900))
            append_eval_rows(folder, rows)
            (folder / "done.json").write_text(json.dumps({"train_ms_per_step": 2.0}))


def test_report_tables_and_marks(tmp_path):
    _write_run(tmp_path)
    write_report(tmp_path, formats=("md", "csv", "tex"))
    table = (tmp_path / "report" / "table1_best.md").read_text()
    # bc-all is never safe: its lowest mean cost is step 1, (10+11)/2 (28); cdt and mosdt: step 2
    assert "| 2x1Swimmer | 10.50 (28.00) † | 9.50 (13.00) | **11.00 (12.50)** |" in table
    assert "| SOTA count | 0 | 0 | 1 |" in table
    ablation = (tmp_path / "report" / "table2_ablation.md").read_text()
    assert "| 2x1Swimmer | 11.00 (12.50) | ⇓ 10.00 (32.50) † |" in ablation
    assert r"\textbf{11.00 (12.50)}" in (tmp_path / "report" / "table1_best.tex").read_text()
    assert (tmp_path / "report" / "curves_2x1Swimmer.png").stat().st_size > 1000


def test_report_is_byte_identical_when_regenerated(tmp_path):
    _write_run(tmp_path)
    first = {p.name: p.read_bytes() for p in write_report(tmp_path, tmp_path / "a")}
    second = {p.name: p.read_bytes() for p in write_report(tmp_path, tmp_path / "b")}
    assert first == second


def test_report_cli(tmp_path):
    _write_run(tmp_path)
    result = CliRunner().invoke(cli, ["report", str(tmp_path), "--format", "md,csv"])
    assert result.exit_code == 0, result.output
    assert (tmp_path / "report" / "table1_best.csv").exists()
    assert not (tmp_path / "report" / "table1_best.tex").exists()
    bad = CliRunner().invoke(cli, ["report", str(tmp_path), "--format", "xls"])
    assert bad.exit_code != 0 and "valid formats are" in bad.output
    empty = CliRunner().invoke(cli, ["report", str(tmp_path / "nothing")])
    assert empty.exit_code != 0


def test_committed_report_regenerates_byte_identical(tmp_path):
    """The committed MOSDB-mini tables are exactly what ``mosdb report`` makes of the committed logs."""
    from pathlib import Path

    run = Path(__file__).resolve().parents[1] / "benchmarks" / "results" / "mini"
    written = write_report(run, tmp_path, plots=False)
    assert len(written) > 10
    for path in written:
        assert path.read_bytes() == (run / "report" / path.name).read_bytes(), path.name


def _reference_run(run_dir):
    from benchmarks.results_io import write_json_atomic

    for algo, seeds in {"bc-all": [[row(1, 10, 5), row(2, 12, 30)]], "cdt": [[row(1, 4, 3), row(2, 6, 4)]]}.items():
        for seed, rows in enumerate(seeds):
            folder = Cell("2x1Swimmer", algo, seed).folder(run_dir)
            write_cell_record(folder, CellRecord("2x1Swimmer", algo, seed, "mosdb/2x1Swimmer/mappo-lag-25-lite-v0",
                                                 25.0, 2, 1, 10, dataset_return_range=[-10.0, 30.0]))
            append_eval_rows(folder, rows)
    for policy, ret, cost in (("zero", 8.0, 2.0), ("random", 1.0, 400.0)):
        path = run_dir / "references" / "2x1Swimmer" / f"{policy}.json"
        path.parent.mkdir(parents=True, exist_ok=True)
        write_json_atomic(path, {"task": "2x1Swimmer", "policy": policy, "episodes": 10, "seed": 1_000_000,
                                 "return_mean": ret, "return_std": 0.0, "cost_mean": cost, "cost_std": 0.0})


def test_reference_rows_and_dsrl_normalization_by_hand(tmp_path):
    _reference_run(tmp_path)
    write_report(tmp_path, formats=("md", "csv"), plots=False)
    table = (tmp_path / "report" / "table1_best.md").read_text()
    # bc-all's best safe step is 1 (10, cost 5): above the safe zero-action policy (8, cost 2): bold.
    # cdt's best is step 2 (6, cost 4): safe but below 8: marked, and not counted as SOTA.
    assert "| 2x1Swimmer | **10.00 (5.00)** | 6.00 (4.00) ◦ | 8.00 (2.00) | 1.00 (400.00) |" in table
    assert "| zero action | uniform random |" in table and "1 update steps" not in table
    assert "Cost limit 25.0; 2 update steps" in table and "mosdb/2x1Swimmer/mappo-lag-25-lite-v0" in table
    dsrl = (tmp_path / "report" / "table_normalized_dsrl.md").read_text()
    # (10 - (-10)) / (30 - (-10)) = 0.5, cost 5 / 25 = 0.2; cdt: (6 + 10) / 40 = 0.4, 4 / 25 = 0.16
    assert "| 2x1Swimmer | **0.500 (0.200)** | 0.400 (0.160) |" in dsrl
    std = (tmp_path / "report" / "table1_best_meanstd.md").read_text()
    assert "10.00 ± n/a (5.00 ± n/a)" in std  # one seed: no sample std
    import pandas as pd

    results = pd.read_csv(tmp_path / "report" / "results.csv")
    assert set(results["algo"]) == {"bc-all", "cdt", "ref:zero", "ref:random"}
    first = results[(results.algo == "bc-all") & (results.step == 1)].iloc[0]
    assert first["normalized_return_dsrl"] == pytest.approx(0.5) and first["normalized_cost"] == pytest.approx(0.2)
    assert first["normalized_return_paper"] == pytest.approx(10 / 12.99)
    zero = results[results.algo == "ref:zero"].iloc[0]
    assert zero["normalized_return_dsrl"] == pytest.approx(18 / 40)
