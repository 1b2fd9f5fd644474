"""MOSDB: datasets and benchmarks for multi-agent offline safe reinforcement learning."""

import os

# OpenMP threads that spin while waiting made 2-thread torch steps 10-100x slower whenever the other
# core was busy (measured on the 2-core development machine). A default only: it must be set before
# torch loads OpenMP, and every MOSDB entry point imports this package first.
os.environ.setdefault("OMP_WAIT_POLICY", "PASSIVE")

__version__ = "0.1.0"


def load_dataset(name_or_path, download: bool = True, mirror: str | None = None):
    """Open a dataset by path or name (see :func:`mosdb.api.load_dataset`); imported lazily so that
    ``import mosdb`` stays light."""
    from mosdb.api import load_dataset as load

    return load(name_or_path, download=download, mirror=mirror)
