"""MOSDB benchmarks: the runner, evaluation reports and speed benchmarks (``benchmarks.perf``)."""
