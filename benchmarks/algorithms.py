"""The benchmark's algorithm names, resolved once: ``name[:variant]`` -> builder, config, eval targets.

Baselines come from ``baselines.registry``; MOSDT from ``mosdt``. A variant after a colon selects an
ablation (``mosdt:no-cbe``); ``mosdt:local`` selects the local-observation mode.
"""

from __future__ import annotations

from dataclasses import dataclass, replace
from typing import Any

BASELINES = ("bc-all", "bc-safe", "bcq-lag", "bear-lag", "cpq", "coptidice", "cdt")
SEQUENCE_MODELS = ("cdt", "mosdt")
"""Return-conditioned models: evaluated at the dataset's max return and half of it (Appendix A.2)."""


@dataclass(frozen=True)
class AlgorithmChoice:
    name: str
    """As given, e.g. ``mosdt:no-cbe``."""
    base: str
    variant: str | None


def known_names() -> list[str]:
    from mosdt.config import VARIANTS

    return [*BASELINES, "mosdt", *(f"mosdt:{v}" for v in VARIANTS if v != "mosdt"), "mosdt:local"]


def parse_algorithm(name: str) -> AlgorithmChoice:
    """Check an algorithm name; unknown names list the valid ones."""
    if name not in known_names():
        raise ValueError(f"unknown algorithm {name!r}; valid: {', '.join(known_names())}")
    base, _, variant = name.partition(":")
    return AlgorithmChoice(name, base, variant or None)


def builder(choice: AlgorithmChoice):
    """The class :func:`mosdb.offline.train` builds the algorithm from."""
    if choice.base == "mosdt":
        from mosdt.algorithm import MOSDTAlgorithm

        return MOSDTAlgorithm
    from baselines.registry import get_algorithm

    return get_algorithm(choice.base)


def make_config(choice: AlgorithmChoice, task: str, steps: int, seed: int, cost_limit: float,
                overrides: dict[str, Any] | None = None):
    """The algorithm's default config for one benchmark cell."""
    cls = builder(choice).config_class
    fields: dict[str, Any] = {"update_steps": steps, "seed": seed, "cost_limit": cost_limit}
    if choice.base == "mosdt":
        fields["task"] = task
        if choice.variant == "local":
            fields["obs_mode"] = "local"
        elif choice.variant:
            fields["variant"] = choice.variant
    return replace(cls(), **fields, **(overrides or {}))


def evaluation_policies(choice: AlgorithmChoice, algo) -> list[tuple[str, Any]]:
    """(target label, policy) pairs evaluated at every checkpoint."""
    if choice.base in SEQUENCE_MODELS:
        best = float(algo.max_return)
        return [("max", algo.policy(target_return=best)), ("half", algo.policy(target_return=best / 2))]
    return [("", algo.policy())]


def count_params(choice: AlgorithmChoice, task: str) -> dict[str, int]:
    """Total and execution parameter counts of the algorithm (and variant) on a task."""
    if choice.base == "mosdt":
        from mosdt.params import count_parameters

        if choice.variant == "local":
            return count_parameters(task, obs_mode="local")
        return count_parameters(task, variant=choice.variant or "mosdt")
    from mosdb.offline import count_params as count_baseline

    return count_baseline(choice.base, task)
