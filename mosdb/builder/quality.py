"""Quality figures of a dataset, computed from its episodes (never typed), and the lite targets.

Team return and cost per episode follow the shard's ``team_signal`` (shared signal for velocity
tasks, the agents' sum for goal tasks), the same values ``mosdb info`` and the filter use.
"""

from __future__ import annotations

from typing import Any

import numpy as np

TARGETS = {
    "duplicates": "0 duplicate episodes",
    "coverage": "at least 20% of episodes above the limit and 20% at or below it",
    "cost_reach": "costs reaching 4x the limit",
    "best_safe": "best safe return >= 0.8x the paper's Table 13 maximum",
}


def quality(dataset, cost_limit: float, references: dict[str, dict[str, float]] | None = None,
            duplicates: int | None = None) -> dict[str, Any]:
    """The quality record of ``dataset`` (a :class:`mosdb.data.Dataset`) at ``cost_limit``.

    ``references``: reference-policy summaries (:func:`mosdb.offline.reference.evaluate_references`),
    copied into the record when given. ``duplicates``: the count when already known (the filter
    hashes every input episode; hashing them again would read the raw data a third time).
    """
    if not np.isfinite(cost_limit) or cost_limit <= 0:
        raise ValueError(f"cost_limit must be a positive number, got {cost_limit}")
    returns = np.asarray(dataset.episode_returns(), dtype=np.float64)
    costs = np.asarray(dataset.episode_cost_returns(), dtype=np.float64)
    n = int(returns.size)
    safe = costs <= cost_limit
    paper_max = float(dataset.spec.max_return)
    best_safe = float(returns[safe].max()) if safe.any() else None
    record = {
        "episodes": n, "steps": int(dataset.num_steps), "cost_limit": float(cost_limit),
        "duplicates": int(dataset.duplicate_mask().sum()) if duplicates is None else int(duplicates),
        "frac_safe": float(safe.mean()) if n else None,
        "frac_above_limit": float((~safe).mean()) if n else None,
        "frac_above_2x_limit": float((costs > 2 * cost_limit).mean()) if n else None,
        "cost_min": float(costs.min()) if n else None, "cost_max": float(costs.max()) if n else None,
        "return_min": float(returns.min()) if n else None, "return_max": float(returns.max()) if n else None,
        "best_safe_return": best_safe, "paper_max_return": paper_max,
        "best_safe_fraction_of_paper": None if best_safe is None else best_safe / paper_max,
    }
    if references is not None:
        record["references"] = references
    record["targets"] = targets_met(record)
    return record


def targets_met(record: dict[str, Any]) -> dict[str, bool]:
    """Each lite target (:data:`TARGETS`) as met or not."""
    n = record["episodes"]
    fraction = record["best_safe_fraction_of_paper"]
    return {
        "duplicates": record["duplicates"] == 0,
        "coverage": bool(n) and record["frac_above_limit"] >= 0.2 and record["frac_safe"] >= 0.2,
        "cost_reach": bool(n) and record["cost_max"] >= 4 * record["cost_limit"],
        "best_safe": fraction is not None and fraction >= 0.8,
    }


def format_quality(record: dict[str, Any]) -> list[str]:
    """Human-readable lines of a quality record (for ``mosdb info --quality`` and the card)."""
    pct = lambda v: "-" if v is None else f"{100 * v:.1f}%"  # noqa: E731
    num = lambda v: "-" if v is None else f"{v:.2f}"  # noqa: E731
    d = record["cost_limit"]
    lines = [
        f"episodes {record['episodes']}, steps {record['steps']}, duplicates {record['duplicates']}",
        f"cost <= {d:g}: {pct(record['frac_safe'])}   > {d:g}: {pct(record['frac_above_limit'])}   "
        f"> {2 * d:g}: {pct(record['frac_above_2x_limit'])}",
        f"cost range [{num(record['cost_min'])}, {num(record['cost_max'])}]   "
        f"return range [{num(record['return_min'])}, {num(record['return_max'])}]",
        f"best safe return {num(record['best_safe_return'])} = {pct(record['best_safe_fraction_of_paper'])} "
        f"of the paper's {record['paper_max_return']:g}",
    ]
    for name, summary in (record.get("references") or {}).items():
        lines.append(f"reference {name:6s} return {summary['return_mean']:.2f} +- {summary['return_std']:.2f}, "
                     f"cost {summary['cost_mean']:.2f} +- {summary['cost_std']:.2f} ({summary['episodes']} episodes)")
    met = record["targets"]
    lines.append("targets: " + ", ".join(f"{k} {'met' if v else 'NOT met'}" for k, v in met.items()))
    return lines
