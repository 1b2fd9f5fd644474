"""Parameter counts of the baselines for ``mosdb params`` (see :mod:`mosdb.offline.params`)."""

from __future__ import annotations

import sys

from baselines.registry import get_algorithm


def count_params(algo: str, spec) -> dict[str, int]:
    """{"total", "execution"} of baseline ``algo`` with its default config on task ``spec``."""
    cls = get_algorithm(algo)
    return sys.modules[cls.__module__].count_params(spec, cls.config_class())
