"""The speed benchmarks' bf16 contenders run and report what they say (timings are not asserted:
speed targets live in ``make perf``, not in tests)."""

from __future__ import annotations

import math

from benchmarks.perf import baselines_perf, mosdt_perf


def test_baselines_perf_times_cdt_under_bf16_beside_fp32_and_osrl(tmp_path):
    results = baselines_perf.main(["--task", "2x3HalfCheetah", "--episodes", "1", "--steps", "2", "--warmup", "1",
                                   "--threads", "1", "--algos", "cdt", "--bf16"])
    r = results["cdt_vs_osrl"]
    assert r["steps_timed"] == 2 and r["bf16_gap_steps"] == 3
    assert r["bf16_ms"] > 0 and r["bf16_ratio"] > 0
    # bf16 keeps ~3 significant digits: a few steps from the same weights stay close to fp32's losses
    assert 0 < r["bf16_max_relative_loss_gap"] < 0.05


def test_mosdt_perf_adds_bf16_rows():
    rows = mosdt_perf.main(["--tasks", "2x3HalfCheetah", "--episodes", "1", "--rounds", "2", "--warmup", "1",
                            "--calls", "3", "--bf16"])
    (row,) = rows
    for key in ("step", "step_bf16"):
        assert set(row[key]) == {"mosdt", "cdt"}
        assert all(math.isfinite(v) and v > 0 for stats in row[key].values() for v in stats.values())


def test_the_perf_runner_refuses_a_module_it_does_not_run():
    import subprocess
    import sys

    result = subprocess.run([sys.executable, "-m", "benchmarks.perf", "gpu_perf"], capture_output=True, text=True)
    assert result.returncode == 1
    assert "valid: env_perf" in result.stderr and "python -m benchmarks.perf.gpu_perf" in result.stderr


def test_speed_probes_print_each_breakdown(capsys):
    from benchmarks.perf import speed_probes

    speed_probes.main(["--sections", "cdt,writer", "--steps", "1"])
    out = capsys.readouterr().out
    assert "GFLOP" in out and "fp32:" in out and "bf16:" in out and "matmul" in out
    assert "gzip on" in out and "gzip off" in out
