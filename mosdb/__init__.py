"""MOSDB: datasets and benchmarks for multi-agent offline safe reinforcement learning."""

__version__ = "0.1.0"
