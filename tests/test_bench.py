"""``mosdb bench``: a smoke grid end to end, resume after a kill, failure isolation, bad input."""

from __future__ import annotations

import csv
import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest
from click.testing import CliRunner

from benchmarks.results_io import read_eval_rows
from benchmarks.runner import BenchConfig, run_bench
from mosdb.cli.main import cli
from mosdb.data import build_demo_shard


@pytest.fixture(scope="module")
def swimmer_shard(tmp_path_factory) -> Path:
    path = tmp_path_factory.mktemp("data") / "swimmer.h5"
    return build_demo_shard(path, task="2x1Swimmer", episodes=8, seed=0, max_steps=60)


def _config(shard, out, **overrides) -> BenchConfig:
    fields = dict(algos=["bc-all"], tasks=["2x1Swimmer"], dataset=str(shard), seeds=[0], steps=40, eval_every=20,
                  eval_episodes=1, out=str(out), progress=False)
    fields.update(overrides)
    return BenchConfig(**fields)


def test_two_cell_grid_end_to_end_and_rerun_skips(swimmer_shard, tmp_path):
    outcomes = run_bench(_config(swimmer_shard, tmp_path, algos=["bc-all", "bc-safe"]))
    assert [o.status for o in outcomes] == ["finished", "finished"]
    for algo in ("bc-all", "bc-safe"):
        folder = tmp_path / "2x1Swimmer" / algo / "seed0"
        assert [r["step"] for r in read_eval_rows(folder)] == [20, 40]
        assert (folder / "done.json").exists() and (folder / "config.json").exists()
    again = run_bench(_config(swimmer_shard, tmp_path, algos=["bc-all", "bc-safe"]))
    assert [o.status for o in again] == ["skipped", "skipped"]


def test_failed_cell_leaves_the_others_intact(swimmer_shard, tmp_path, monkeypatch):
    # One cell's training raises; that cell records its failure, the other finishes.
    import benchmarks.runner as runner

    build_demo_shard(tmp_path / "data" / "3x1Hopper.h5", task="3x1Hopper", episodes=4, seed=0, max_steps=30)
    (tmp_path / "data" / "2x1Swimmer.h5").write_bytes(swimmer_shard.read_bytes())
    original = runner._train_cell

    def failing(cell, config, folder):
        if cell.task == "3x1Hopper":
            raise RuntimeError("boom in 3x1Hopper")
        return original(cell, config, folder)

    monkeypatch.setattr(runner, "_train_cell", failing)
    outcomes = run_bench(_config(tmp_path / "data" / "{task}.h5", tmp_path / "run", tasks=["3x1Hopper", "2x1Swimmer"]))
    status = {o.label: o for o in outcomes}
    assert status["3x1Hopper/bc-all/seed0"].status == "failed"
    assert "boom in 3x1Hopper" in status["3x1Hopper/bc-all/seed0"].message
    assert (tmp_path / "run" / "3x1Hopper" / "bc-all" / "seed0" / "error.txt").exists()
    assert status["2x1Swimmer/bc-all/seed0"].status == "finished"


def test_a_failed_cell_is_retried_from_its_checkpoint_then_recorded(swimmer_shard, tmp_path, monkeypatch):
    import benchmarks.runner as runner

    original, calls = runner._train_cell, []

    def flaky(cell, config, folder):
        calls.append(cell.label)
        if len(calls) == 1:
            raise RuntimeError("transient failure")
        return original(cell, config, folder)

    monkeypatch.setattr(runner, "_train_cell", flaky)
    [outcome] = run_bench(_config(swimmer_shard, tmp_path / "flaky"))
    assert outcome.status == "finished" and len(calls) == 2
    assert "attempt 1 of 2" in (tmp_path / "flaky" / "2x1Swimmer" / "bc-all" / "seed0" / "error.txt").read_text()

    def always(cell, config, folder):
        raise RuntimeError("permanent failure")

    monkeypatch.setattr(runner, "_train_cell", always)
    [outcome] = run_bench(_config(swimmer_shard, tmp_path / "broken", retries=2))
    assert outcome.status == "failed" and "after 3 attempts" in outcome.message
    log = (tmp_path / "broken" / "2x1Swimmer" / "bc-all" / "seed0" / "error.txt").read_text()
    assert [f"attempt {k} of 3:" in log for k in (1, 2, 3)] == [True] * 3


def test_two_cell_grid_on_a_local_ray_cluster_matches_the_local_run(swimmer_shard, tmp_path):
    ray = pytest.importorskip("ray", reason="the Ray test needs the ray extra (installed with '.[dev]')")
    local = run_bench(_config(swimmer_shard, tmp_path / "local", algos=["bc-all", "bc-safe"]))
    ray.init(num_cpus=2, include_dashboard=False, log_to_driver=False)
    try:
        remote = run_bench(_config(swimmer_shard, tmp_path / "ray", algos=["bc-all", "bc-safe"], backend="ray",
                                   num_cpus=1, num_gpus=0))
    finally:
        ray.shutdown()
    assert [o.status for o in local] == [o.status for o in remote] == ["finished", "finished"]
    for algo in ("bc-all", "bc-safe"):
        rows = [read_eval_rows(tmp_path / run / "2x1Swimmer" / algo / "seed0") for run in ("local", "ray")]
        assert [(r["step"], r["return_mean"], r["cost_mean"]) for r in rows[0]] == \
               [(r["step"], r["return_mean"], r["cost_mean"]) for r in rows[1]]


def test_resume_after_kill_continues_from_the_checkpoint(swimmer_shard, tmp_path):
    args = ["--algo", "bc-all", "--task", "2x1Swimmer", "--dataset", str(swimmer_shard), "--seeds", "0",
            "--steps", "400", "--eval-every", "20", "--eval-episodes", "1", "--out", str(tmp_path), "--quiet",
            "--no-report"]
    folder = tmp_path / "2x1Swimmer" / "bc-all" / "seed0"
    process = subprocess.Popen([sys.executable, "-m", "mosdb.cli.main", "bench", *args],
                               env={**os.environ, "PYTHONWARNINGS": "ignore"}, start_new_session=True)
    deadline = time.monotonic() + 240
    while time.monotonic() < deadline and len(read_eval_rows(folder)) < 2:
        time.sleep(0.2)
    os.killpg(process.pid, signal.SIGKILL)
    process.wait()
    killed_at = [r["step"] for r in read_eval_rows(folder)]
    assert len(killed_at) >= 2 and not (folder / "done.json").exists()

    result = CliRunner().invoke(cli, ["bench", *args])
    assert result.exit_code == 0, result.output
    steps = [r["step"] for r in read_eval_rows(folder)]
    assert steps == list(range(20, 401, 20))  # no duplicates, nothing lost
    with open(folder / "train_log.csv", newline="") as handle:
        logged = [int(row["step"]) for row in csv.DictReader(handle)]
    assert logged == list(range(1, 401))


def test_bad_input_is_reported(swimmer_shard, tmp_path):
    runner = CliRunner()
    unknown = runner.invoke(cli, ["bench", "--algo", "bc-everything", "--task", "2x1Swimmer",
                                  "--dataset", str(swimmer_shard), "--out", str(tmp_path)])
    assert unknown.exit_code != 0 and "valid: bc-all" in unknown.output
    task = runner.invoke(cli, ["bench", "--algo", "bc-all", "--task", "1x9Ant", "--dataset", str(swimmer_shard),
                               "--out", str(tmp_path)])
    assert task.exit_code != 0 and "valid tasks are" in task.output
    missing = runner.invoke(cli, ["bench", "--algo", "bc-all", "--task", "2x1Swimmer", "--dataset",
                                  str(tmp_path / "nope.h5"), "--out", str(tmp_path / "run"), "--quiet"])
    assert missing.exit_code == 1 and "neither an existing file" in missing.output
    assert not (tmp_path / "run").exists()  # refused before anything started


def test_rerun_with_another_config_is_refused_then_forced(swimmer_shard, tmp_path):
    from benchmarks.integrity import BenchIntegrityError

    assert [o.status for o in run_bench(_config(swimmer_shard, tmp_path))] == ["finished"]
    assert (tmp_path / "references" / "2x1Swimmer" / "zero.json").exists()  # the report's reference rows
    assert [o.status for o in run_bench(_config(swimmer_shard, tmp_path))] == ["skipped"]
    with pytest.raises(BenchIntegrityError, match=r"eval_episodes: 1 -> 2"):
        run_bench(_config(swimmer_shard, tmp_path, eval_episodes=2))
    forced = run_bench(_config(swimmer_shard, tmp_path, eval_episodes=2, force=True))
    assert [o.status for o in forced] == ["finished"]
    rows = read_eval_rows(tmp_path / "2x1Swimmer" / "bc-all" / "seed0")
    assert [r["episodes"] for r in rows] == [2, 2]  # the old rows went with the old config
    import json

    history = json.loads((tmp_path / "bench.json").read_text())["invocations"]
    assert len(history) == 3 and history[-1]["eval_episodes"] == 2


def test_a_second_bench_on_a_live_folder_is_refused(swimmer_shard, tmp_path, lock_holder):
    from benchmarks.integrity import BenchIntegrityError, folder_lock

    holder = lock_holder(tmp_path / "bench.lock")
    with pytest.raises(BenchIntegrityError, match="in use by another mosdb bench"):
        run_bench(_config(swimmer_shard, tmp_path))
    holder.kill()
    holder.wait()
    with folder_lock(tmp_path / "bench.lock", "x"):  # released when its holder died
        pass


@pytest.mark.parametrize("overrides,message", [
    ({"steps": -5}, "--steps must be >= 1"), ({"eval_every": 0}, "--eval-every"),
    ({"eval_episodes": 0}, "--eval-episodes"), ({"cost_limit": float("nan")}, "--cost-limit"),
    ({"seeds": [0, 0]}, "--seeds repeat"), ({"num_gpus": -1.0}, "--num-gpus"), ({"num_cpus": 0.0}, "--num-cpus"),
    ({"retries": -1}, "--retries")])
def test_numeric_options_are_range_checked_before_anything_starts(swimmer_shard, tmp_path, overrides, message):
    with pytest.raises(ValueError, match=message):
        run_bench(_config(swimmer_shard, tmp_path / "run", **overrides))
    assert not (tmp_path / "run").exists()


def test_a_dataset_of_another_task_is_refused(swimmer_shard, tmp_path):
    with pytest.raises(ValueError, match="holds 2x1Swimmer episodes"):
        run_bench(_config(swimmer_shard, tmp_path, tasks=["2x3HalfCheetah"]))


def test_dry_run_estimates_from_measured_step_times(swimmer_shard, tmp_path):
    from benchmarks.estimate import StepTimes, measured_step_times, plan

    times = StepTimes(train_ms={"bc-all": 2.0, "cdt": 100.0}, eval_s={("2x1Swimmer", "bc-all"): 0.5,
                                                                       ("2x3HalfCheetah", "cdt"): 1.5}, cells=2)
    config = _config(swimmer_shard, tmp_path / "run", algos=["bc-all", "cdt"])  # 40 steps, evaluated at 20, 40
    rows = {r["cell"]: r for r in plan(config, times)["cells"]}
    assert rows["2x1Swimmer/bc-all/seed0"]["cpu_s"] == pytest.approx(40 * 2.0 / 1000 + 2 * 1 * 0.5)
    # cdt: never measured on 2x1Swimmer, so its other task's seconds per episode; two return targets.
    assert rows["2x1Swimmer/cdt/seed0"]["cpu_s"] == pytest.approx(40 * 100.0 / 1000 + 2 * 2 * 1 * 1.5)
    run_bench(_config(swimmer_shard, tmp_path / "run"))
    after = plan(config, times)
    assert [r["status"] for r in after["cells"]] == ["done", "new"] and after["cells"][0]["cpu_s"] == 0.0
    assert measured_step_times().cells > 0  # the committed benchmark cells
    result = CliRunner().invoke(cli, ["bench", "--algo", "bc-all", "--task", "2x1Swimmer", "--dataset",
                                      str(swimmer_shard), "--out", str(tmp_path / "dry"), "--dry-run"])
    assert result.exit_code == 0 and "CPU-hours" in result.output and not (tmp_path / "dry").exists()


@pytest.mark.parametrize("damage,message", [("duplicate", "was already logged on line 2"), ("torn", "a torn row")])
def test_report_refuses_a_torn_or_duplicated_log(swimmer_shard, tmp_path, damage, message):
    run_bench(_config(swimmer_shard, tmp_path))
    log = tmp_path / "2x1Swimmer" / "bc-all" / "seed0" / "eval_log.csv"
    lines = log.read_text().splitlines(keepends=True)
    if damage == "duplicate":  # a second writer repeating a checkpoint's row
        log.write_text("".join(lines + [lines[1]]))
    else:  # a row cut mid-write
        log.write_text("".join(lines[:-1]) + lines[-1][: len(lines[-1]) // 2])
    result = CliRunner().invoke(cli, ["report", str(tmp_path), "--no-plots"])
    assert result.exit_code == 1 and message in result.output and "eval_log.csv" in result.output
    assert "Traceback" not in result.output
    # Resuming the cell (not strict) still reads the good rows.
    assert [r["step"] for r in read_eval_rows(log.parent)][:1] == [20]


def test_set_overrides_reach_the_algorithm_config_and_the_cell_identity(swimmer_shard, tmp_path):
    import json

    config = _config(swimmer_shard, tmp_path, algos=["bc-all", "bc-safe"],
                     overrides={"batch_size": "16", "bc-safe.a_hidden_sizes": "[16, 16]"})
    assert [o.status for o in run_bench(config)] == ["finished", "finished"]
    bc_all = json.loads((tmp_path / "2x1Swimmer" / "bc-all" / "seed0" / "config.json").read_text())
    bc_safe = json.loads((tmp_path / "2x1Swimmer" / "bc-safe" / "seed0" / "config.json").read_text())
    assert bc_all["batch_size"] == bc_safe["batch_size"] == 16
    assert bc_safe["a_hidden_sizes"] == [16, 16] and bc_all["a_hidden_sizes"] != [16, 16]
    cell = json.loads((tmp_path / "2x1Swimmer" / "bc-safe" / "seed0" / "cell.json").read_text())
    assert cell["config"]["overrides"] == {"batch_size": "16", "a_hidden_sizes": "[16, 16]"}
    from benchmarks.integrity import BenchIntegrityError

    with pytest.raises(BenchIntegrityError, match="overrides"):  # another override is another cell
        run_bench(_config(swimmer_shard, tmp_path, algos=["bc-all"], overrides={"batch_size": "32"}))


@pytest.mark.parametrize("overrides,message", [({"nope": "1"}, "no algorithm of the grid"),
                                               ({"cdt.embedding_dim": "64"}, "not in the grid"),
                                               ({"batch_size": "many"}, "expects a int")])
def test_bad_overrides_are_refused_before_anything_starts(swimmer_shard, tmp_path, overrides, message):
    with pytest.raises(ValueError, match=message):
        run_bench(_config(swimmer_shard, tmp_path / "run", overrides=overrides))
    assert not (tmp_path / "run").exists()


def test_several_cost_limits_run_one_benchmark_each(swimmer_shard, tmp_path):
    args = ["bench", "--algo", "bc-all", "--task", "2x1Swimmer", "--dataset", str(swimmer_shard), "--seeds", "0",
            "--steps", "20", "--eval-every", "10", "--eval-episodes", "1", "--out", str(tmp_path), "--quiet",
            "--no-report"]
    result = CliRunner().invoke(cli, [*args, "--cost-limit", "25,30"])
    assert result.exit_code == 0, result.output
    for limit in (25, 30):
        bench_json = json.loads((tmp_path / f"limit-{limit}" / "bench.json").read_text())
        assert bench_json["latest"]["cost_limit"] == limit
        assert (tmp_path / f"limit-{limit}" / "2x1Swimmer" / "bc-all" / "seed0" / "done.json").exists()
    for bad, message in (("25,25", "given twice"), ("25,-1", "positive"), (",", "comma-separated list")):
        refused = CliRunner().invoke(cli, [*args, "--cost-limit", bad])
        assert refused.exit_code == 2 and message in refused.output, refused.output
