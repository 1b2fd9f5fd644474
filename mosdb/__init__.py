"""MOSDB: datasets and benchmarks for multi-agent offline safe reinforcement learning."""

import os

# OpenMP threads that spin while waiting made 2-thread torch steps 10-100x slower whenever the other
# core was busy (measured on the 2-core development machine). A default only: it must be set before
# torch loads OpenMP, and every MOSDB entry point imports this package first.
os.environ.setdefault("OMP_WAIT_POLICY", "PASSIVE")

__version__ = "0.1.0"
