"""``mosdb params``: total and execution parameter counts of every registered algorithm.

The registry maps an algorithm name to the module that counts its parameters; modules are imported
only when asked (the CLI must not import torch to start). A counting module exposes
``count_params(algo: str, spec: TaskSpec) -> {"total": int, "execution": int}``: total = every
trained network parameter, execution = those needed to act. New algorithms register with
:func:`register_params` or by an entry here (mosdt/ ships ``mosdt/params.py``).
"""

from __future__ import annotations

import importlib

BASELINES = ("bc-all", "bc-safe", "bcq-lag", "bear-lag", "cpq", "coptidice", "cdt")

PARAM_COUNTERS: dict[str, str] = {**{name: "baselines.params" for name in BASELINES}, "mosdt": "mosdt.params"}
"""Algorithm name -> module with ``count_params(algo, spec)``."""


def register_params(name: str, module: str) -> None:
    """Register (or replace) the counting module of algorithm ``name``."""
    PARAM_COUNTERS[name] = module


def algorithm_names() -> list[str]:
    return list(PARAM_COUNTERS)


def count_params(algo: str, task: str, **options) -> dict[str, int]:
    """{"total": int, "execution": int} for algorithm ``algo`` on ``task`` (short name or full id).

    ``options`` go to the counting module (MOSDT: ``variant``, ``obs_mode``).
    """
    from mosdb.envs import get_task

    if algo not in PARAM_COUNTERS:
        raise ValueError(f"unknown algorithm {algo!r}; known: {', '.join(PARAM_COUNTERS)}")
    spec = get_task(task)
    try:
        module = importlib.import_module(PARAM_COUNTERS[algo])
    except ModuleNotFoundError as exc:
        raise RuntimeError(f"cannot count parameters of {algo!r}: module {PARAM_COUNTERS[algo]!r} "
                           f"is not available ({exc})") from exc
    counts = module.count_params(algo, spec, **options)
    return {"total": int(counts["total"]), "execution": int(counts["execution"])}
