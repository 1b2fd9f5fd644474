"""Speed benchmarks, run by ``make perf``. Targets live here, never in timed tests."""
